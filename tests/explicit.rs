//! The error-controlled explicit method (lib/src/integrate/dopri5.rs): convergence with rtol on a
//! smooth taut case, agreement with the fixed-step RK4 reference on a shipped scenario, its work
//! on one fixed run, and Hairer's stiffness detection.

mod common;

use std::ops::ControlFlow;

use common::{scenario, six_combinations, spin_assembly, undamped};
use tether_dae::config::IntegratorKind;
use tether_dae::dae::TetherDae;
use tether_dae::integrate::{dopri5, tolerances, Counters, SolveOptions, StepFailure};
use tether_dae::solve::Solution;
use tether_dae::system::System;
use tether_dae::{solve_system, Config};

type Samples = Vec<(f64, Vec<f64>)>;

fn dae_of(config: &Config) -> TetherDae {
    TetherDae::new(System::new(config).expect("shipped scenario assembles"))
}

/// Options for `method` over `t_end` with samples every `interval`, at `rtol` with the absolute
/// tolerances following it (rtol × 1e-2 m, rtol × 1 m/s, as the shipped scenarios).
fn options(
    config: &Config,
    method: IntegratorKind,
    rtol: f64,
    t_end: f64,
    interval: f64,
) -> SolveOptions {
    SolveOptions {
        integrator: method,
        t_end,
        output_interval: interval,
        rtol,
        atol_position: 1e-2 * rtol,
        atol_velocity: rtol,
        ..SolveOptions::from_config(config)
    }
}

fn run_dopri5(
    dae: &TetherDae,
    options: &SolveOptions,
) -> (Result<Counters, (Counters, StepFailure)>, Samples) {
    let times = options.output_times();
    let mut samples = Vec::new();
    let result = dopri5::integrate(
        dae,
        options,
        &times,
        &mut |t, y| samples.push((t, y.to_vec())),
        &mut |_| ControlFlow::Continue(()),
    );
    (result, samples)
}

/// Largest error over the samples and the unknowns (q, v), each in units of its kind's scale:
/// positions 1 cm, velocities 1 cm/s (slopes, quaternions, rates as
/// [`tolerances::absolute_tolerances`] scales them).
fn scaled_error(dae: &TetherDae, run: &Samples, reference: &Samples) -> f64 {
    let scale = tolerances::absolute_tolerances(dae, 1e-2, 1e-2, 1.0);
    let n = dae.layout.n_differential();
    assert_eq!(run.len(), reference.len(), "sample counts differ");
    let mut worst = 0.0f64;
    for ((t, y), (tr, yr)) in run.iter().zip(reference) {
        assert!((t - tr).abs() < 1e-12, "sample times differ: {t} vs {tr}");
        for i in 0..n {
            worst = worst.max((y[i] - yr[i]).abs() / scale[i]);
        }
    }
    worst
}

/// DOPRI5's global error against a tight reference (DOPRI5 at rtol 1e-11) falls in proportion to
/// rtol on smooth taut runs: the paper's single tether as a dumbbell and as 3 ANCF elements,
/// undamped and spun at 1 rad/s so that it never goes slack (the start of the RK4 order test in
/// tests/dynamics.rs), 0.5 s. An error-per-step controller on a fifth-order method with a
/// fourth-order estimate gives tolerance proportionality (Hairer, Nørsett & Wanner, Sec. II.4):
/// each tenfold tightening should cut the error about tenfold. Measured from rtol 1e-6 to 1e-7
/// to 1e-8: dumbbell 8.0 and 12.1, ANCF 10.3 and 14.8; the check asks for a factor in [5, 30].
/// The reference is tight enough: its own error, extrapolated at that rate, is 1e-3 of the
/// rtol-1e-8 run's (and on the dumbbell it is within 7e-10 units of RK4 at an eighth of its
/// proposed step).
#[test]
fn dopri5_error_falls_in_proportion_to_rtol_on_a_smooth_taut_run() {
    let cases = six_combinations(4, 3);
    for name in [
        "paper-single-tether.toml/dumbbell",
        "paper-single-tether.toml/ancf",
    ] {
        let config = &cases.iter().find(|(n, _)| n == name).unwrap().1;
        let config = spin_assembly(&undamped(config), 1.0);
        let dae = dae_of(&config);
        let at = |rtol: f64| options(&config, IntegratorKind::Dopri5, rtol, 0.5, 0.05);
        let (r, reference) = run_dopri5(&dae, &at(1e-11));
        r.unwrap_or_else(|(_, f)| panic!("{name} reference: {f}"));
        let errors: Vec<f64> = [1e-6, 1e-7, 1e-8]
            .iter()
            .map(|&rtol| {
                let (r, s) = run_dopri5(&dae, &at(rtol));
                let c = r.unwrap_or_else(|(_, f)| panic!("{name} rtol {rtol}: {f}"));
                let e = scaled_error(&dae, &s, &reference);
                eprintln!(
                    "{name} rtol {rtol:.0e}: error {e:.3e} units, {} steps",
                    c.steps
                );
                e
            })
            .collect();
        for w in errors.windows(2) {
            let factor = w[0] / w[1];
            assert!(
                (5.0..=30.0).contains(&factor),
                "{name}: a tenfold tighter rtol cut the error by {factor:.2} ({errors:?})"
            );
        }
    }
}

fn solve(config: &Config, o: &SolveOptions) -> Solution {
    solve_system(System::new(config).unwrap(), o)
        .unwrap_or_else(|e| panic!("{}: {e}", o.integrator.name()))
}

/// Largest differences of the target's position (m) and angular velocity (rad/s) between two
/// runs' samples.
fn target_differences(a: &Solution, b: &Solution) -> (f64, f64) {
    let (ra, rb) = (&a.trajectory.records, &b.trajectory.records);
    assert_eq!(ra.len(), rb.len(), "sample counts differ");
    let (mut dp, mut dw) = (0.0f64, 0.0f64);
    for (x, y) in ra.iter().zip(rb) {
        for k in 0..3 {
            dp = dp.max((x.target_position[k] - y.target_position[k]).abs());
            dw = dw.max((x.target_omega[k] - y.target_omega[k]).abs());
        }
    }
    (dp, dw)
}

/// DOPRI5 against RK4 at its proposed step, on two shipped starts:
/// - the paper's single tether as shipped (3 ANCF elements, rtol 1e-6), 0.3 s, through the
///   taut→slack event at 0.129 s: measured target differences 1.0e-9 m and 2.5e-9 rad/s, the
///   same 8 located tether events; bounds 1e-8 m, 2.5e-8 rad/s, equal event counts;
/// - the tumbling Kevlar target with the dumbbell model, 2 s at rtol 1e-8, whose true peak
///   (30.47 N at 0.0478 s) is a snap load inside a step: measured 5.7e-9 m, 4.3e-8 rad/s, peaks
///   4e-6 apart relative and 1.4e-6 s apart in time; bounds 5e-8 m, 4e-7 rad/s, 1e-4 relative,
///   1e-4 s.
#[test]
fn dopri5_agrees_with_rk4_at_its_proposed_step() {
    let paper = tether_dae::scenario::load(&common::model_path("paper-single-tether.toml"))
        .expect("shipped scenario loads");
    let tumbling = scenario("kevlar-tumbling-target.toml", "dumbbell", 5, 5);
    for (name, config, t_end, rtol, (pos, omega), events, peak) in [
        ("paper", &paper, 0.3, 1e-6, (1e-8, 2.5e-8), true, 1e-6),
        (
            "tumbling dumbbell",
            &tumbling,
            2.0,
            1e-8,
            (5e-8, 4e-7),
            false,
            1e-4,
        ),
    ] {
        let rk4 = solve(
            config,
            &options(config, IntegratorKind::Rk4, rtol, t_end, 0.01),
        );
        let d5 = solve(
            config,
            &options(config, IntegratorKind::Dopri5, rtol, t_end, 0.01),
        );
        let (dp, dw) = target_differences(&d5, &rk4);
        let (p, q) = (d5.statistics.peak_tension, rk4.statistics.peak_tension);
        let (e, f) = (
            &d5.statistics.tether_events.events,
            &rk4.statistics.tether_events.events,
        );
        eprintln!(
            "{name}: target {dp:.2e} m, {dw:.2e} rad/s; peak {p:?} vs {q:?}; {} vs {} events; {} vs {} steps",
            e.len(),
            f.len(),
            d5.statistics.counters.steps,
            rk4.statistics.counters.steps
        );
        assert!(dp < pos && dw < omega, "{name}: {dp:.3e} m, {dw:.3e} rad/s");
        assert!(
            (p.value - q.value).abs() <= peak * q.value && (p.time - q.time).abs() <= 1e-4,
            "{name}: peak {p:?} against RK4's {q:?}"
        );
        if events {
            assert_eq!(e.len(), f.len(), "{name}: tether events");
        }
    }
}

/// The work of one fixed run, pinned within ±25 % (tests/common::within_work_band): the paper's
/// single tether as shipped (3 ANCF elements, rtol 1e-6), 0.3 s. Measured when the test was
/// written: 277 accepted steps, 12 rejected, 1,765 residual evaluations (six per step attempt,
/// the Hairer starting step's one, and one per output sample inside a step).
#[test]
fn dopri5_work_on_the_paper_start_is_pinned() {
    let config = tether_dae::scenario::load(&common::model_path("paper-single-tether.toml"))
        .expect("shipped scenario loads");
    let o = options(&config, IntegratorKind::Dopri5, 1e-6, 0.3, 0.01);
    let c = solve(&config, &o).statistics.counters;
    eprintln!("{c:?}");
    assert!(
        common::within_work_band(c.steps, 277)
            && common::within_work_band(c.residual_evaluations, 1765),
        "{c:?} against pinned 277 steps, 1765 residual evaluations"
    );
    assert!(
        c.rejected_steps > 0 && c.rejected_steps < c.steps / 5,
        "{c:?}"
    );
    assert_eq!(
        (
            c.jacobian_evaluations,
            c.factorisations,
            c.newton_iterations
        ),
        (0, 0, 0)
    );
}

/// Hairer's stiffness detection (Sec. IV.2: h·ρ > 3.25 on 15 steps in a row):
/// - the paper's single tether as shipped (3 ANCF elements, rtol 1e-6), 0.3 s: the steps sit on
///   the stability boundary of the damped element modes and it fires (measured at 0.021 s, 125
///   of 277 steps above 3.25);
/// - the same tether as a dumbbell, slack from 0.129 s on, 1 s: no step is near the boundary
///   (measured 0 of 13) and it does not fire;
/// - the taut Kevlar file (20 ANCF elements, 0.02 s): the steps are stability-limited (a tenfold
///   tighter rtol, 1e-4 → 1e-5, took 137 → 143 steps, measured) but the test does not fire, and this pins that limitation: the tether's axial modes are almost undamped (ζ ~ 1e-3),
///   their eigenvalues within a fraction of a degree of the imaginary axis, where DOPRI5's
///   stability region ends at h|λ| ≈ 1–2 (|R(z)| = 1 at |z| = 1.0 on the axis, 2.0 at 91°, 2.6
///   at 95°) instead of 3.3 on the negative real axis; measured h·ρ median 1.6, 95th percentile
///   2.8.
#[test]
fn stiffness_detection_fires_on_damped_element_modes_not_on_a_slack_dumbbell() {
    let paper = tether_dae::scenario::load(&common::model_path("paper-single-tether.toml"))
        .expect("shipped scenario loads");
    let c = solve(
        &paper,
        &options(&paper, IntegratorKind::Dopri5, 1e-6, 0.3, 0.1),
    )
    .statistics
    .counters;
    eprintln!("paper ANCF: {c:?}");
    let t = c
        .stiffness_detected_at
        .unwrap_or_else(|| panic!("paper ANCF: no stiffness detected: {c:?}"));
    assert!(t > 0.0 && t < 0.3 && c.stiff_steps >= 15, "{c:?}");

    let dumbbell = scenario("paper-single-tether.toml", "dumbbell", 4, 3);
    let c = solve(
        &dumbbell,
        &options(&dumbbell, IntegratorKind::Dopri5, 1e-6, 1.0, 0.1),
    )
    .statistics
    .counters;
    eprintln!("paper dumbbell: {c:?}");
    assert_eq!(c.stiffness_detected_at, None, "{c:?}");
    assert!(c.stiff_steps < 15, "{c:?}");

    let kevlar = scenario("kevlar-taut-rotating.toml", "ancf", 5, 20);
    let steps: Vec<Counters> = [1e-4, 1e-5]
        .iter()
        .map(|&rtol| {
            let c = solve(
                &kevlar,
                &options(&kevlar, IntegratorKind::Dopri5, rtol, 0.02, 0.01),
            )
            .statistics
            .counters;
            eprintln!("taut Kevlar rtol {rtol:.0e}: {c:?}");
            c
        })
        .collect();
    // Stability-limited: a tenfold tighter rtol changes the step count by less than 20 %.
    assert!(
        (steps[1].steps as f64) < 1.2 * steps[0].steps as f64,
        "{steps:?}"
    );
    assert!(
        steps.iter().all(|c| c.stiffness_detected_at.is_none()),
        "{steps:?}"
    );
}

/// The failures come back as errors with the time reached: too few steps, and invalid
/// tolerances; the samples before a failure stay with the caller.
#[test]
fn dopri5_failures_are_errors_with_the_samples_before_them() {
    let config = tether_dae::scenario::load(&common::model_path("paper-single-tether.toml"))
        .expect("shipped scenario loads");
    let dae = dae_of(&config);
    let o = options(&config, IntegratorKind::Dopri5, 1e-6, 0.3, 0.01);
    let (r, samples) = run_dopri5(
        &dae,
        &SolveOptions {
            max_steps: 40,
            ..o.clone()
        },
    );
    let (c, f) = r.expect_err("40 steps do not reach 0.3 s");
    assert!(f.reason.contains("maximum number of steps (40"), "{f}");
    assert_eq!(c.steps + c.rejected_steps, 40, "{c:?}");
    assert!(f.time > 0.0 && f.time < 0.3, "{f}");
    assert!(!samples.is_empty() && samples.iter().all(|(t, _)| *t <= f.time));
    for bad in [
        SolveOptions {
            rtol: 0.0,
            ..o.clone()
        },
        SolveOptions {
            atol_velocity: f64::NAN,
            ..o.clone()
        },
        SolveOptions {
            max_steps: 0,
            ..o.clone()
        },
    ] {
        let (r, samples) = run_dopri5(&dae, &bad);
        let (_, f) = r.expect_err("invalid options");
        assert_eq!(f.time, 0.0);
        assert!(samples.is_empty(), "{f}");
    }
}

/// `tether simulate --integrator dopri5` runs and its summary.json reports the method and the
/// stiffness detection's counts (the paper's start as shipped, 0.1 s: detected at 0.021 s).
#[test]
fn simulate_with_dopri5_reports_the_stiffness_detection_in_the_summary() {
    let dir = common::temp_path("explicit", "simulate");
    let (code, stdout, stderr) = common::tether(&[
        "simulate",
        "models/paper-single-tether.toml",
        "--integrator",
        "dopri5",
        "--t-end",
        "0.1",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(stdout.contains("dopri5"), "{stdout}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let st = &summary["statistics"];
    assert_eq!(summary["status"], "completed");
    assert_eq!(st["integrator"], "dopri5");
    assert!(st["steps"].as_u64().unwrap() > 0, "{st}");
    assert!(st["stiff_steps"].as_u64().unwrap() >= 15, "{st}");
    let t = st["stiffness_detected_at"].as_f64().expect("detected");
    assert!(t > 0.0 && t < 0.1, "{st}");
    let _ = std::fs::remove_dir_all(&dir);
}
