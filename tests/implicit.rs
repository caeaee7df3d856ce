//! The diffsol adapter (lib/src/integrate/implicit.rs): the matrices diffsol assembles through it,
//! agreement of BDF, ESDIRK34 and TR-BDF2 with a small-step RK4 reference before the first
//! slack event, and failures that come back as errors with the samples observed before them.

mod common;

use std::collections::BTreeMap;
use std::ops::ControlFlow;

use tether_dae::config::IntegratorKind;
use tether_dae::dae::TetherDae;
use tether_dae::integrate::{implicit, rk4, tolerances, Counters, SolveOptions, StepFailure};
use tether_dae::scenario::{load_with, Overrides};
use tether_dae::system::System;
use tether_dae::Config;

fn config(file: &str, model: &str, elements: usize, t_end: f64) -> Config {
    let ov = Overrides {
        model: Some(model.into()),
        lumped_points: Some(elements),
        ancf_elements: Some(elements),
        t_end: Some(t_end),
        ..Overrides::default()
    };
    load_with(&common::model_path(file), &ov).expect("shipped scenario loads")
}

fn dae_of(config: &Config) -> TetherDae {
    TetherDae::new(System::new(config).expect("shipped scenario assembles"))
}

type Samples = Vec<(f64, Vec<f64>)>;

fn run_implicit(
    dae: &TetherDae,
    method: IntegratorKind,
    options: &SolveOptions,
) -> (Result<Counters, (Counters, StepFailure)>, Samples) {
    let times = options.output_times();
    let mut samples = Vec::new();
    let result = implicit::integrate(
        dae,
        method,
        options,
        &times,
        &mut |t, y| samples.push((t, y.to_vec())),
        &mut |_| ControlFlow::Continue(()),
    );
    (result, samples)
}

const IMPLICIT: [IntegratorKind; 5] = IntegratorKind::IMPLICIT;

fn run_rk4(dae: &TetherDae, step: f64, times: &[f64]) -> Samples {
    let mut samples = Vec::new();
    rk4::integrate(
        dae,
        step,
        usize::MAX,
        times,
        &mut |t, y| samples.push((t, y.to_vec())),
        &mut |_| ControlFlow::Continue(()),
    )
    .expect("RK4 reference runs");
    samples
}

#[test]
fn diffsol_sees_our_jacobian_and_mass_entry_for_entry() {
    let cases = [
        ("paper-single-tether.toml", "ancf", 4),
        ("paper-sub-tether.toml", "ancf", 3),
        ("paper-single-tether.toml", "lumped-mass", 6),
        ("paper-single-tether.toml", "dumbbell", 1),
    ];
    for (file, model, n) in cases {
        let cfg = config(file, model, n, 0.05);
        let dae = dae_of(&cfg);
        let options = SolveOptions::from_config(&cfg);
        for steps in [0, 25] {
            let m = implicit::diffsol_matrices(&dae, &options, steps).expect("BDF steps");
            assert!(
                steps == 0 || m.t > 0.0,
                "{file}/{model}: no progress after {steps} steps"
            );
            // Ours, at the same state.
            let p = dae.pattern();
            let mut values = vec![0.0; p.nnz()];
            dae.jacobian_values(0.0, &m.y, &mut values);
            let ours: BTreeMap<(usize, usize), f64> = p.entries().zip(values).collect();
            let theirs: BTreeMap<(usize, usize), f64> =
                m.jacobian.iter().map(|&(i, j, v)| ((i, j), v)).collect();
            // Same structure (including entries that are zero at this state) and the same
            // values to the bit: diffsol must hold exactly what the assembly wrote.
            assert_eq!(
                ours.len(),
                theirs.len(),
                "{file}/{model}: pattern sizes differ"
            );
            for (k, v) in &ours {
                let w = theirs.get(k).unwrap_or_else(|| {
                    panic!("{file}/{model}: entry {k:?} missing in diffsol's Jacobian")
                });
                assert!(
                    v.to_bits() == w.to_bits(),
                    "{file}/{model}: J{k:?} ours {v} diffsol {w}"
                );
            }
            let mut mass: BTreeMap<(usize, usize), f64> = BTreeMap::new();
            for &(i, j, v) in dae.mass() {
                *mass.entry((i, j)).or_insert(0.0) += v;
            }
            let theirs: BTreeMap<(usize, usize), f64> =
                m.mass.iter().map(|&(i, j, v)| ((i, j), v)).collect();
            assert_eq!(mass, theirs, "{file}/{model}: mass matrices differ");
            // The algebraic unknowns are exactly the zero rows of the mass matrix.
            for i in 0..dae.n() {
                let row_empty = !theirs.keys().any(|&(r, _)| r == i);
                assert_eq!(
                    row_empty,
                    dae.is_algebraic(i),
                    "{file}/{model}: unknown {i}"
                );
            }
            eprintln!("{file}/{model} after {steps} steps (t = {:.3e} s): n = {}, nnz(J) = {}, nnz(M) = {}", m.t, dae.n(), ours.len(), theirs.len());
        }
    }
}

/// Largest error of `run` against `reference` over the differential unknowns (q, v) at the
/// common output times, in units of the local tolerance atol_i + rtol·|y_i|, and the largest
/// absolute position error (m).
fn weighted_error(
    dae: &TetherDae,
    options: &SolveOptions,
    run: &Samples,
    reference: &Samples,
) -> (f64, f64) {
    let atol =
        tolerances::absolute_tolerances(dae, options.atol_position, options.atol_velocity, 1.0);
    let nd = dae.layout.n_differential();
    let (mut worst, mut worst_position) = (0.0f64, 0.0f64);
    assert_eq!(run.len(), reference.len(), "sample counts differ");
    for ((t, y), (tr, yr)) in run.iter().zip(reference) {
        assert!((t - tr).abs() < 1e-12, "sample times differ: {t} vs {tr}");
        for i in 0..nd {
            let e = (y[i] - yr[i]).abs();
            worst = worst.max(e / (atol[i] + options.rtol * yr[i].abs()));
            if i < dae.layout.nq && atol[i] == options.atol_position {
                worst_position = worst_position.max(e);
            }
        }
    }
    (worst, worst_position)
}

/// Options with tolerances scaled from one relative tolerance: atol_position = 0.01·rtol m,
/// atol_velocity = rtol m/s (the shipped scenarios use rtol 1e-6, 1e-8 m, 1e-6 m/s).
fn with_rtol(options: &SolveOptions, rtol: f64) -> SolveOptions {
    SolveOptions {
        rtol,
        atol_position: 0.01 * rtol,
        atol_velocity: rtol,
        ..options.clone()
    }
}

/// BDF, ESDIRK34 and TR-BDF2 against a small-step RK4 over 0.1 s, before the first slack event
/// (≈ 0.129 s, validation/NOTES.md, "Slack and taut events"), where solutions converge and can be compared component by component.
///
/// Tolerance: each accepted step keeps the RMS of the local error estimate over the unknowns
/// below one tolerance unit (atol_i + rtol·|y_i|). The largest component can exceed the RMS by
/// up to √n (10–17 here), and the global error is the local errors accumulated over 10²–10³
/// steps, so global errors of 10–10³ tolerance units are what tolerance control means; the bound
/// is 10³ at the scenarios' rtol = 1e-6 (measured: 34–481). That the error is *controlled* is checked by
/// tolerance proportionality: tightening rtol tenfold must cut the absolute error at least in
/// half (measured factors 0.1–0.25). The RK4 reference runs at a quarter (an eighth for the
/// sub-tether) of the proposed stable step; halving it changes the result by < 0.4 (12 for the
/// sub-tether at a quarter) tolerance units, so its own error is below 1/15 of that.
#[test]
fn implicit_methods_agree_with_rk4_before_the_first_slack_event() {
    let cases = [
        ("paper-single-tether.toml", "ancf", 3, 4.0),
        ("paper-single-tether.toml", "ancf", 4, 4.0),
        ("paper-single-tether.toml", "lumped-mass", 10, 4.0),
        ("paper-sub-tether.toml", "ancf", 3, 8.0),
    ];
    for (file, model, n, refine) in cases {
        let cfg = config(file, model, n, 0.1);
        let dae = dae_of(&cfg);
        let mut options = SolveOptions::from_config(&cfg);
        options.output_interval = 0.005;
        let times = options.output_times();
        assert_eq!(times.len(), 21);
        let reference = run_rk4(&dae, rk4::proposed_step(&dae) / refine, &times);
        for method in IMPLICIT {
            let mut absolute = Vec::new();
            for rtol in [1e-6, 1e-7] {
                let o = with_rtol(&options, rtol);
                let (result, samples) = run_implicit(&dae, method, &o);
                let counters =
                    result.unwrap_or_else(|(_, f)| panic!("{file}/{model}/{}: {f}", method.name()));
                let (err, err_position) = weighted_error(&dae, &o, &samples, &reference);
                eprintln!(
                    "{file}/{model} n={n} {:9} rtol {rtol:.0e}: {err:7.2} tolerance units, positions {err_position:.2e} m; {counters:?}",
                    method.name()
                );
                if rtol == 1e-6 {
                    assert!(
                        err < 1e3,
                        "{file}/{model}/{}: error {err} tolerance units at rtol {rtol}",
                        method.name()
                    );
                }
                assert!(
                    err > 0.0,
                    "identical to RK4: the comparison is not comparing anything"
                );
                assert!(counters.steps > 0 && counters.residual_evaluations > counters.steps);
                assert!(
                    counters.jacobian_evaluations > 0
                        && counters.factorisations > 0
                        && counters.newton_iterations >= counters.steps
                );
                absolute.push(err * rtol);
            }
            let ratio = absolute[1] / absolute[0];
            assert!(
                ratio < 0.5,
                "{file}/{model}/{}: rtol 1e-7 vs 1e-6 cut the error only by {ratio:.2}",
                method.name()
            );
        }
    }
}

/// With max_steps = 3 every method stops with an error saying so, at the time it reached, and
/// the caller keeps what was observed before (here only t = 0). With a larger budget that runs
/// out part-way, the samples observed before the failure are exactly those of a complete run.
#[test]
fn running_out_of_steps_is_an_error_with_the_samples_before_it() {
    let cfg = config("paper-single-tether.toml", "ancf", 3, 0.05);
    let dae = dae_of(&cfg);
    let mut options = SolveOptions::from_config(&cfg);
    options.output_interval = 0.001;
    for method in IMPLICIT {
        // A budget that runs out part-way: 40 steps, or half of what a complete run takes.
        let (full, _) = run_implicit(&dae, method, &options);
        let part_way = (full.expect("a complete run").steps / 2).clamp(4, 40);
        for max_steps in [3, part_way] {
            let o = SolveOptions {
                max_steps,
                ..options.clone()
            };
            let (result, samples) = run_implicit(&dae, method, &o);
            let (counters, failure) = result.expect_err("the step budget is too small for 0.05 s");
            eprintln!(
                "{} max_steps {max_steps}: {failure}; {} samples; {counters:?}",
                method.name(),
                samples.len()
            );
            assert!(
                failure.reason.contains("maximum number of steps"),
                "{}",
                failure.reason
            );
            assert_eq!(counters.steps, max_steps);
            assert!(
                failure.time > 0.0 && failure.time < o.t_end,
                "time reached {}",
                failure.time
            );
            assert!(
                !samples.is_empty() && samples[0].0 == 0.0,
                "the initial state is always observed"
            );
            let last = samples.last().unwrap().0;
            assert!(
                last <= failure.time && last > failure.time - o.output_interval,
                "last sample {last} vs failure at {}",
                failure.time
            );
            if max_steps == part_way {
                assert!(
                    samples.len() > 1,
                    "{}: no sample passed in {part_way} steps",
                    method.name()
                );
                let (full, all) = run_implicit(&dae, method, &options);
                full.expect("a complete run");
                for (a, b) in samples.iter().zip(&all) {
                    assert_eq!(a, b, "a partial run's samples must be the complete run's");
                }
            }
        }
    }
}

#[test]
fn invalid_options_are_errors_not_panics() {
    let cfg = config("paper-single-tether.toml", "lumped-mass", 4, 0.01);
    let dae = dae_of(&cfg);
    let options = SolveOptions::from_config(&cfg);
    let times = options.output_times();
    let bad = [
        SolveOptions {
            rtol: 0.0,
            ..options.clone()
        },
        SolveOptions {
            rtol: f64::NAN,
            ..options.clone()
        },
        SolveOptions {
            atol_position: -1e-8,
            ..options.clone()
        },
        SolveOptions {
            atol_velocity: f64::INFINITY,
            ..options.clone()
        },
        SolveOptions {
            max_steps: 0,
            ..options.clone()
        },
    ];
    for o in &bad {
        let mut seen = 0;
        let r = implicit::integrate(
            &dae,
            IntegratorKind::Bdf,
            o,
            &times,
            &mut |_, _| seen += 1,
            &mut |_| ControlFlow::Continue(()),
        );
        let (_, f) = r.expect_err("invalid options");
        assert_eq!((f.time, seen), (0.0, 0), "{f}");
    }
    for t in [
        vec![],
        vec![0.001, 0.002],
        vec![0.0, 0.002, 0.001],
        vec![0.0, f64::NAN],
    ] {
        let r = implicit::integrate(
            &dae,
            IntegratorKind::Esdirk34,
            &options,
            &t,
            &mut |_, _| {},
            &mut |_| ControlFlow::Continue(()),
        );
        assert!(r.is_err(), "output times {t:?} accepted");
    }
    let r = implicit::integrate(
        &dae,
        IntegratorKind::Rk4,
        &options,
        &times,
        &mut |_, _| {},
        &mut |_| ControlFlow::Continue(()),
    );
    assert!(r.is_err(), "rk4 is not an implicit method");
    let r = implicit::integrate_tuned(
        &dae,
        IntegratorKind::TrBdf2,
        &options,
        &implicit::ImplicitTuning {
            algebraic_rate: -1.0,
            ..Default::default()
        },
        &times,
        &mut |_, _| {},
        &mut |_| ControlFlow::Continue(()),
    );
    assert!(r.is_err(), "negative algebraic rate accepted");
}

/// Largest differences of the two bodies' positions (m) and angular velocities (rad/s).
fn body_error(dae: &TetherDae, a: &Samples, b: &Samples) -> (f64, f64) {
    let (mut dx, mut dw) = (0.0f64, 0.0f64);
    for ((_, ya), (_, yb)) in a.iter().zip(b) {
        for body in &dae.system.bodies {
            for k in 0..3 {
                dx = dx.max((ya[body.qoff + k] - yb[body.qoff + k]).abs());
                let i = dae.layout.v() + body.voff + 3 + k;
                dw = dw.max((ya[i] - yb[i]).abs());
            }
        }
    }
    (dx, dw)
}

/// The stiff case of the paper (Section 4.4, Kevlar, 20 ANCF elements): the implicit methods
/// against RK4 at its proposed step over 0.2 s, on the bodies' motion (the axial vibration the
/// L-stable methods damp is not compared). Bound: 10⁻⁵ m and 10⁻⁵ rad/s, i.e. within
/// rtol = 10⁻⁶ of the 100 m separation and ten times the velocity tolerance per metre of body
/// size (measured over 1 s: ≤ 4·10⁻⁶ m, ≤ 1.3·10⁻⁶ rad/s). RK4 at the proposed step and at half
/// of it agree on these to 2·10⁻¹¹.
#[test]
fn kevlar_bodies_follow_rk4() {
    let cfg = config("kevlar-tumbling-target.toml", "ancf", 20, 0.2);
    let dae = dae_of(&cfg);
    let mut options = SolveOptions::from_config(&cfg);
    options.output_interval = 0.01;
    let times = options.output_times();
    let reference = run_rk4(&dae, rk4::proposed_step(&dae), &times);
    for method in IMPLICIT {
        let t0 = std::time::Instant::now();
        let (result, samples) = run_implicit(&dae, method, &options);
        let counters = result.unwrap_or_else(|(_, f)| panic!("{}: {f}", method.name()));
        let (dx, dw) = body_error(&dae, &samples, &reference);
        eprintln!(
            "kevlar {:9}: bodies |Δx| {dx:.2e} m |Δω| {dw:.2e} rad/s; {counters:?}; {:.3} s",
            method.name(),
            t0.elapsed().as_secs_f64()
        );
        assert!(
            dx < 1e-5 && dw < 1e-5,
            "{}: bodies differ from RK4 by {dx:.2e} m, {dw:.2e} rad/s",
            method.name()
        );
    }
}

/// Measurement (run with `--ignored --nocapture`): the Kevlar case over 5 s, RK4 at its proposed
/// step and at 1.2× (close to its stability limit: 1.5× and 2× blow up within 10 ms) against
/// the implicit methods, with wall times. Checked: every run completes and the bodies agree
/// with RK4 to 10⁻⁴ m and 10⁻⁴ rad/s (10⁻³ of the spin): ESDIRK34 and TR-BDF2 at rtol 10⁻⁶ damp
/// the 10⁴ rad/s axial vibration that RK4 resolves, which shifts the slow motion by ~10⁻⁵ rad/s
/// over 5 s (measured 8–9·10⁻⁶ rad/s; BDF, which resolves it, 7·10⁻⁷).
#[test]
#[ignore]
fn kevlar_five_seconds_measurement() {
    let cfg = config("kevlar-tumbling-target.toml", "ancf", 20, 5.0);
    let dae = dae_of(&cfg);
    let mut options = SolveOptions::from_config(&cfg);
    options.output_interval = 0.01;
    let times = options.output_times();
    let h = rk4::proposed_step(&dae);
    let mut reference = None;
    for factor in [1.2, 1.0] {
        let t0 = std::time::Instant::now();
        let mut samples = Vec::new();
        let counters = rk4::integrate(
            &dae,
            h * factor,
            usize::MAX,
            &times,
            &mut |t, y| samples.push((t, y.to_vec())),
            &mut |_| ControlFlow::Continue(()),
        )
        .unwrap_or_else(|(_, f)| panic!("RK4 at {factor}× the proposed step: {f}"));
        let wall = t0.elapsed().as_secs_f64();
        if let Some(r) = &reference {
            let (dx, dw) = body_error(&dae, &samples, r);
            eprintln!("   RK4 1.2× vs 1×: bodies {dx:.2e} m {dw:.2e} rad/s");
        }
        eprintln!(
            "kevlar 5 s RK4 h = {:.3e} s: {counters:?}; {wall:.3} s",
            h * factor
        );
        reference = Some(samples);
    }
    let reference = reference.unwrap();
    for method in IMPLICIT {
        for rate in [f64::INFINITY, 10.0] {
            let tuning = implicit::ImplicitTuning {
                algebraic_rate: rate,
                ..Default::default()
            };
            let t0 = std::time::Instant::now();
            let mut samples = Vec::new();
            let result = implicit::integrate_tuned(
                &dae,
                method,
                &options,
                &tuning,
                &times,
                &mut |t, y| samples.push((t, y.to_vec())),
                &mut |_| ControlFlow::Continue(()),
            );
            let wall = t0.elapsed().as_secs_f64();
            let counters = result.unwrap_or_else(|(_, f)| panic!("{}: {f}", method.name()));
            let (dx, dw) = body_error(&dae, &samples, &reference);
            let (err, _) = weighted_error(&dae, &options, &samples, &reference);
            eprintln!(
                "kevlar 5 s {:9} rate {rate:e}: bodies {dx:.2e} m {dw:.2e} rad/s, all (q, v) {err:.0} tolerance units; {counters:?}; {wall:.3} s",
                method.name()
            );
            assert!(
                dx < 1e-4 && dw < 1e-4,
                "{}: bodies differ by {dx:.2e} m, {dw:.2e} rad/s",
                method.name()
            );
        }
    }
}

/// Measurement (run with `--ignored --nocapture`): the joint forces λ of the implicit methods
/// against RK4's (solved exactly from the acceleration-level system at each sample), with the
/// algebraic unknowns left out of the Newton convergence test (rate ∞, as before the vendored
/// `error_atol`) and weighted at the fundamental rate ω₁ (the default). Taut Kevlar start,
/// 10 elements, 0.5 s, rtol 1e-6.
#[test]
#[ignore]
fn newton_weights_of_the_joint_forces_measurement() {
    let cfg = config("kevlar-taut-rotating.toml", "ancf", 10, 0.5);
    let dae = dae_of(&cfg);
    let mut options = SolveOptions::from_config(&cfg);
    options.rtol = 1e-6;
    options.atol_position = 1e-8;
    options.atol_velocity = 1e-6;
    options.output_interval = 0.01;
    let times = options.output_times();
    let reference = run_rk4(&dae, rk4::proposed_step(&dae) / 4.0, &times);
    let l = dae.layout;
    let lambda_error = |samples: &Samples| {
        let scale = reference
            .iter()
            .flat_map(|(_, y)| y[l.lambda()..].iter())
            .fold(0.0f64, |a, x| a.max(x.abs()));
        samples
            .iter()
            .zip(&reference)
            .flat_map(|((_, a), (_, b))| a[l.lambda()..].iter().zip(&b[l.lambda()..]))
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
            / scale
    };
    for method in IMPLICIT {
        for rate in [f64::INFINITY, dae.system.fundamental_rate()] {
            let tuning = implicit::ImplicitTuning {
                algebraic_rate: rate,
                ..implicit::ImplicitTuning::for_dae(&dae)
            };
            let mut samples = Vec::new();
            let counters = implicit::integrate_tuned(
                &dae,
                method,
                &options,
                &tuning,
                &times,
                &mut |t, y| samples.push((t, y.to_vec())),
                &mut |_| ControlFlow::Continue(()),
            )
            .unwrap_or_else(|(_, f)| panic!("{}: {f}", method.name()));
            let (dx, dw) = body_error(&dae, &samples, &reference);
            eprintln!(
                "{:9} Newton rate {rate:9.3e}: λ error {:.2e} (of max |λ|), bodies {dx:.2e} m {dw:.2e} rad/s; {} steps, {} Newton iterations",
                method.name(),
                lambda_error(&samples),
                counters.steps,
                counters.newton_iterations
            );
        }
    }
}
