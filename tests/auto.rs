//! The automatic integrator (lib/src/integrate/auto.rs): where it switches, that a switch keeps
//! the samples, events, true peaks and controller updates continuous, that a rerun is bit for
//! bit the same, and its work on one fixed run.

mod common;

use common::{model_path, scenario, within_work_band};
use tether_dae::config::IntegratorKind;
use tether_dae::integrate::SolveOptions;
use tether_dae::solve::Solution;
use tether_dae::{solve_dae, Config};

fn run(config: &Config, method: IntegratorKind, rtol: f64, t_end: f64) -> Solution {
    let options = SolveOptions {
        integrator: method,
        t_end,
        rtol,
        atol_position: 1e-2 * rtol,
        atol_velocity: rtol,
        step: None,
        ..SolveOptions::from_config(config)
    };
    solve_dae(config, &options).expect("the run completes")
}

/// Largest |a − b| of the target's position (m) and |ω| (rad/s) over the common samples.
fn sample_errors(a: &Solution, b: &Solution) -> (f64, f64) {
    assert_eq!(a.trajectory.records.len(), b.trajectory.records.len());
    let (mut position, mut omega) = (0.0f64, 0.0f64);
    for (x, y) in a.trajectory.records.iter().zip(&b.trajectory.records) {
        assert_eq!(x.t, y.t, "the samples fall on the same times");
        for k in 0..3 {
            position = position.max((x.target_position[k] - y.target_position[k]).abs());
        }
        omega = omega.max((x.target_omega_norm - y.target_omega_norm).abs());
    }
    (position, omega)
}

/// `a`'s samples within `position` (m) and `omega` (rad/s) of `b`'s and its true peak tension
/// within `peak` relative.
fn assert_agrees(a: &Solution, b: &Solution, position: f64, omega: f64, peak: f64) {
    let (dx, dw) = sample_errors(a, b);
    assert!(dx < position && dw < omega, "{dx:e} m, {dw:e} rad/s");
    let (pa, pb) = (
        a.statistics.peak_tension.value,
        b.statistics.peak_tension.value,
    );
    assert!((pa - pb).abs() <= peak * pb, "peak {pa} N against {pb} N");
}

#[test]
fn on_the_damped_taut_tether_auto_hands_over_to_esdirk547_at_once_and_stays() {
    // Stiff from the start: DOPRI5's 15 steps at its stability limit (the overdamped highest
    // segment modes of the 1 % damped cable) take 2.1e-4 s (measured), then ESDIRK547 runs to
    // the end and never finds DOPRI5 cheaper. The run is ESDIRK547's from there, so it agrees
    // with ESDIRK547 alone to the tolerance (the file's 50 elements, 1 s, rtol 1e-5; asserted
    // 1e-5 m and rtol × the target's initial 0.4 rad/s = 4e-6 rad/s).
    let config = scenario("kevlar-taut-damped.toml", "ancf", 10, 50);
    let auto = run(&config, IntegratorKind::Auto, 1e-5, 1.0);
    let esdirk = run(&config, IntegratorKind::Esdirk547, 1e-5, 1.0);
    eprintln!(
        "auto {} steps, ESDIRK547 {} steps, differences {:?}",
        auto.statistics.counters.steps,
        esdirk.statistics.counters.steps,
        sample_errors(&auto, &esdirk)
    );
    let switches = &auto.statistics.switches;
    assert_eq!(switches.len(), 1, "{switches:?}");
    assert_eq!(switches[0].to, "esdirk547");
    assert!(switches[0].time < 1e-3, "{switches:?}");
    assert_agrees(&auto, &esdirk, 1e-5, 4e-6, 1e-3);
    // Work pinned (this run): the implicit phase's steps within ±25 %.
    let steps = auto.statistics.counters.steps;
    assert!(within_work_band(steps, AUTO_DAMPED_STEPS), "{steps} steps");
}

/// Accepted steps of `auto` on the damped taut case above (50 elements, 1 s, rtol 1e-5),
/// measured when the test was written.
const AUTO_DAMPED_STEPS: usize = 52;

#[test]
fn a_switch_keeps_samples_events_and_peaks_on_the_solution() {
    // The paper's single tether (ANCF, 7 elements, the file's rtol 1e-6) over 2 s: DOPRI5 finds it stiff at once,
    // ESDIRK547 takes over, and once the tether has gone slack (first slack 0.129 s) the
    // explicit method is cheaper again (measured switch at 1.65 s). Against an RK4 run at
    // 2e-5 s: every sample within 1e-5 m and 1e-5 rad/s, the true peak within 0.1 %, the same
    // slack and taut events within 5e-4 s (measured: the first slack 1.4e-6 s from RK4's, the
    // largest of the 10 differences 1.6e-4 s, the accuracy of rtol 1e-6 on slack-taut
    // dynamics rather than the switches': ESDIRK547 alone 1.3e-4 s, DOPRI5 alone 1.5e-4 s).
    let config = scenario("paper-single-tether.toml", "ancf", 10, 7);
    let auto = run(&config, IntegratorKind::Auto, 1e-6, 2.0);
    let switches = &auto.statistics.switches;
    assert!(switches.len() >= 2, "{switches:?}");
    assert_eq!(switches[0].to, "esdirk547");
    assert_eq!(switches[1].to, "dopri5");
    let mut rk4_options = SolveOptions {
        integrator: IntegratorKind::Rk4,
        t_end: 2.0,
        step: Some(2e-5),
        ..SolveOptions::from_config(&config)
    };
    rk4_options.max_steps = 1_000_000;
    let rk4 = solve_dae(&config, &rk4_options).expect("RK4 completes");
    assert_agrees(&auto, &rk4, 1e-5, 1e-5, 1e-3);
    let (ea, er) = (
        &auto.statistics.tether_events.events,
        &rk4.statistics.tether_events.events,
    );
    assert_eq!(ea.len(), er.len(), "{ea:?}\n{er:?}");
    let worst = ea
        .iter()
        .zip(er)
        .map(|(a, r)| (a.time - r.time).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "largest event time difference {worst:e} s over {} events",
        ea.len()
    );
    for (a, r) in ea.iter().zip(er) {
        assert_eq!(a.kind, r.kind);
        assert!((a.time - r.time).abs() < 5e-4, "{a:?} against {r:?}");
    }
}

#[test]
fn a_rerun_switches_at_the_same_steps_bit_for_bit() {
    let config = scenario("paper-single-tether.toml", "ancf", 10, 7);
    let a = run(&config, IntegratorKind::Auto, 1e-6, 2.0);
    let b = run(&config, IntegratorKind::Auto, 1e-6, 2.0);
    assert_eq!(a.statistics.switches, b.statistics.switches);
    assert_eq!(a.statistics.counters, b.statistics.counters);
    assert_eq!(a.trajectory.records, b.trajectory.records);
}

#[test]
fn a_controller_runs_on_across_the_switches() {
    // The damped taut Kevlar file with a reel at the chaser and the tension law holding
    // 2,900 N (10 ms period; gain 8e-7 m/s per N, about 1/(EA/L · 0.5 s)) over 0.5 s: auto
    // switches to ESDIRK547 within the first millisecond and the controller's later updates
    // restart it; the deployed length the commands give and the tension at the end agree with
    // ESDIRK547 alone at rtol 1e-8 (asserted 1e-6 m and 0.1 %).
    let path = model_path("kevlar-taut-damped.toml");
    let text = std::fs::read_to_string(&path).expect("shipped file reads")
        + "\n[reel]\ncapacity = 200.0\n\n[control]\nperiod = 0.01\nlaw = \"tension\"\nset_point = 2900.0\ngain = 8e-7\nmax_rate = 0.5\n";
    let config = tether_dae::scenario::parse(&text, &path).expect("the controlled file parses");
    let auto = run(&config, IntegratorKind::Auto, 1e-6, 0.5);
    let reference = run(&config, IntegratorKind::Esdirk547, 1e-8, 0.5);
    assert!(!auto.statistics.switches.is_empty());
    let last = |s: &Solution| s.trajectory.records.last().cloned().unwrap();
    let (a, b) = (last(&auto), last(&reference));
    assert!(
        (a.deployed_length - b.deployed_length).abs() < 1e-6,
        "{} m against {} m",
        a.deployed_length,
        b.deployed_length
    );
    assert!(
        (a.tension_chaser - b.tension_chaser).abs() < 1e-3 * b.tension_chaser,
        "{} N against {} N",
        a.tension_chaser,
        b.tension_chaser
    );
    eprintln!(
        "controlled: {} m, {} N; reference {} m, {} N",
        a.deployed_length, a.tension_chaser, b.deployed_length, b.tension_chaser
    );
}

#[test]
fn the_estimate_of_the_dominant_rate_is_the_dumbbells_axial_frequency() {
    // The paper's single tether as a dumbbell, 1 cm stretched, at rest: the fastest motion is
    // the axial one, ω = √(k (1/m₁ + 1/m₂)) with k = EA/L = 4.456e7 · 1.9635e-5 / 2.25 =
    // 388.9 N/m and m = 10, 3.5 kg: 12.25 rad/s (the transverse and rotational stiffness
    // from the 3.9 N tension is a hundred times smaller). Six power iterations on J²: within 1 %.
    let config = scenario("paper-single-tether.toml", "dumbbell", 10, 7);
    let dae = tether_dae::dae::TetherDae::from_config(&config).expect("assembles");
    let options = SolveOptions::from_config(&config);
    let (q, v) = dae.system.initial_state();
    let x = [q, v].concat();
    let mut direction = Vec::new();
    let (rho, evaluations) =
        tether_dae::integrate::auto::dominant_rate(&dae, &options, 0.0, &x, &mut direction);
    let k = 4.456e7 * std::f64::consts::PI * 0.005f64.powi(2) / 4.0 / 2.25;
    let omega = (k * (1.0 / 10.0 + 1.0 / 3.5)).sqrt();
    let rho = rho.expect("the estimate exists");
    assert!(
        (rho - omega).abs() < 1e-2 * omega,
        "{rho} against {omega} rad/s"
    );
    assert_eq!(
        evaluations,
        1 + 2 * tether_dae::integrate::auto::POWER_ITERATIONS
    );
}

#[test]
fn dopri5_held_by_undamped_waves_hands_over_on_a_trial() {
    // The undamped taut rotating Kevlar tether (uniform-stretch start, 20 elements, the file's
    // rtol 3e-7) over 0.5 s: DOPRI5 resolves the axial waves the start rings, step by step,
    // without ever holding 15 steps at its stability limit, so no stiffness test fires; after
    // its 500 steps the trial hands over to ESDIRK547, which damps them and stays (measured:
    // 3,080 steps in all against DOPRI5's 5,253 alone). Within 1e-5 m and 1e-5 rad/s of
    // ESDIRK547 alone.
    let config = scenario("kevlar-taut-rotating.toml", "ancf", 10, 20);
    let auto = run(&config, IntegratorKind::Auto, 3e-7, 0.5);
    let switches = &auto.statistics.switches;
    assert_eq!(switches.len(), 1, "{switches:?}");
    assert_eq!(switches[0].to, "esdirk547");
    assert!(
        switches[0]
            .reason
            .starts_with("a trial after 500 DOPRI5 steps"),
        "{switches:?}"
    );
    let esdirk = run(&config, IntegratorKind::Esdirk547, 3e-7, 0.5);
    assert_agrees(&auto, &esdirk, 1e-5, 1e-5, 1e-2);
    let steps = auto.statistics.counters.steps;
    assert!(within_work_band(steps, 3080), "{steps} steps");
}
