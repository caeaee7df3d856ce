//! Implicit integrators against the explicit RK4 reference, on every model × configuration
//! combination and on the stiff Kevlar case. Horizons include the first taut→slack transition
//! of the paper-like start (t ≈ 0.129 s) but stop before the ANCF cable's buckled motion makes
//! every trajectory sensitive to small changes (validation/NOTES.md, "Sensitivity of the
//! buckled paper cable").

mod common;

use common::{scenario, six_combinations};
use tether_dae::config::IntegratorKind;
use tether_dae::integrate::{rk4, SolveOptions};
use tether_dae::solve::Record;
use tether_dae::system::System;
use tether_dae::{dae::TetherDae, solve_dae, Config};

fn run(
    config: &Config,
    method: IntegratorKind,
    t_end: f64,
    rtol: f64,
    step: Option<f64>,
) -> (Vec<Record>, tether_dae::solve::Statistics) {
    let mut o = SolveOptions::from_config(config);
    o.integrator = method;
    o.t_end = t_end;
    o.output_interval = t_end / 50.0;
    o.rtol = rtol;
    o.atol_position = 1e-2 * rtol;
    o.atol_velocity = rtol;
    o.step = step;
    let s = solve_dae(config, &o)
        .unwrap_or_else(|e| panic!("{} on {}: {e}", method.name(), config.name));
    (s.trajectory.records, s.statistics)
}

/// Largest differences: target position (m), target ω (rad/s), chaser tension relative to the
/// reference's peak tension.
fn differences(a: &[Record], b: &[Record]) -> (f64, f64, f64) {
    let peak = b.iter().map(|r| r.tension_chaser.abs()).fold(0.0, f64::max);
    let mut d = (0.0f64, 0.0f64, 0.0f64);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert!((x.t - y.t).abs() < 1e-12);
        for k in 0..3 {
            d.0 = d.0.max((x.target_position[k] - y.target_position[k]).abs());
            d.1 = d.1.max((x.target_omega[k] - y.target_omega[k]).abs());
        }
        d.2 = d.2.max((x.tension_chaser - y.tension_chaser).abs() / peak);
    }
    d
}

#[test]
fn bdf_and_esdirk34_match_rk4_on_all_six_combinations() {
    for (name, config) in six_combinations(6, 4) {
        let dae = TetherDae::new(System::new(&config).unwrap());
        let h = rk4::proposed_step(&dae) / 4.0;
        let (reference, _) = run(&config, IntegratorKind::Rk4, 0.3, 1e-6, Some(h));
        for method in [IntegratorKind::Bdf, IntegratorKind::Esdirk34] {
            let (records, stats) = run(&config, method, 0.3, 1e-7, None);
            let (dp, dw, dt) = differences(&records, &reference);
            eprintln!(
                "{name} {}: {} steps; vs RK4 h = {h:.2e}: position {dp:.2e} m, ω {dw:.2e} rad/s, tension {dt:.2e} of peak",
                method.name(),
                stats.counters.steps
            );
            // rtol 1e-7 on states of size ~3 m, ~0.3 rad/s; the taut→slack kink at 0.129 s
            // costs the implicit methods local accuracy there. Bounds: 1e-5 m (3e-6 relative
            // to the 2.8 m position), 1e-4 rad/s (3e-4 of |ω|), tension 2 % of its peak (the
            // tension is a derivative quantity with kinks at every slack transition).
            assert!(
                dp < 1e-5 && dw < 1e-4 && dt < 2e-2,
                "{name} {}: {dp} m, {dw} rad/s, {dt}",
                method.name()
            );
        }
    }
}

#[test]
fn implicit_methods_match_rk4_on_the_stiff_kevlar_case() {
    // Kevlar (Table 6), 10 ANCF elements, 0.5 s. Pointwise chaser-end tension is not compared:
    // it rings at the tether's lightly damped axial modes (47 Hz – 1 kHz here), which the
    // L-stable SDIRK methods filter at large steps and which BDF orders 3–5 amplify (measured:
    // 71 % of the peak for BDF at rtol 1e-6). What converges is its effect on the bodies: the
    // chaser's displacement integrates the tension twice.
    let config = scenario("kevlar-tumbling-target.toml", "ancf", 10, 10);
    let dae = TetherDae::new(System::new(&config).unwrap());
    let h = rk4::proposed_step(&dae);
    let (reference, rs) = run(&config, IntegratorKind::Rk4, 0.5, 1e-6, Some(h));
    let chaser_disp =
        reference.last().unwrap().chaser_position[0] - reference[0].chaser_position[0];
    let target_disp = reference
        .iter()
        .map(|r| (r.target_position[0] - reference[0].target_position[0]).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "Kevlar RK4: target moves by up to {target_disp:.2e} m, chaser by {chaser_disp:.2e} m"
    );
    for method in [
        IntegratorKind::Bdf,
        IntegratorKind::Esdirk34,
        IntegratorKind::TrBdf2,
    ] {
        let (records, stats) = run(&config, method, 0.5, 1e-6, None);
        let (dp, dw, _) = differences(&records, &reference);
        let dc = records
            .iter()
            .zip(&reference)
            .map(|(a, b)| {
                (0..3)
                    .map(|k| (a.chaser_position[k] - b.chaser_position[k]).abs())
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        eprintln!(
            "Kevlar {}: {} steps (RK4 {} steps); target position {dp:.2e} m, ω {dw:.2e} rad/s, chaser position {dc:.2e} m of {chaser_disp:.2e} m travelled",
            method.name(),
            stats.counters.steps,
            rs.counters.steps
        );
        // The target (8 t, centre at x = 103.75 m) moves by up to 2.8e-4 m in 0.5 s and spins at
        // 0.1 rad/s; the chaser (500 kg) is tugged by 2.9e-3 m. Bounds on the target: 1e-6 m,
        // 0.35 % of its displacement and 1e-8 of its coordinate (far tighter than the
        // rtol 1e-6 · 103.75 m = 1e-4 m per step the error test allows on that coordinate;
        // measured 0.8–4.2e-7 m), and 1e-6 rad/s, 1e-5 of |ω| (measured 1.5–5.4e-7 rad/s);
        // on the chaser 2 % of its displacement (measured 0.03–0.17 %).
        assert!(
            dp < 1e-6 && dw < 1e-6 && dc < 2e-2 * chaser_disp.abs(),
            "{}: {dp} m, {dw} rad/s, chaser {dc} m",
            method.name()
        );
    }
}

#[test]
fn every_implicit_method_runs_every_shipped_scenario() {
    // Each file in models/ with its own model and discretisation, 0.2 s (Kevlar: 0.5 s), each
    // implicit method at the file's tolerances (and BDF order cap): completes, and the joints
    // stay closed.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 3);
    for file in files {
        let config = tether_dae::scenario::load(&file).unwrap();
        for method in IntegratorKind::IMPLICIT {
            let mut o = SolveOptions::from_config(&config);
            o.integrator = method;
            o.t_end = if config.name.contains("kevlar") {
                0.5
            } else {
                0.2
            };
            o.output_interval = o.t_end / 10.0;
            let s = solve_dae(&config, &o)
                .unwrap_or_else(|e| panic!("{} {}: {e}", file.display(), method.name()));
            eprintln!(
                "{} {}: {} steps, largest joint residual {:.1e} m",
                config.name,
                method.name(),
                s.statistics.counters.steps,
                s.statistics.max_constraint_residual
            );
            // 1 µm, or 1e-7 of a tether longer than 10 m (the Kevlar cases at rtol 1e-5).
            let bound = 1e-6 * (config.tether.length / 10.0).max(1.0);
            assert!(
                s.statistics.max_constraint_residual < bound,
                "joints open by {:.2e} m (bound {bound:.1e} m)",
                s.statistics.max_constraint_residual
            );
        }
    }
}
