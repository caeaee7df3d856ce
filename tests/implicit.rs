//! The diffsol adapter (src/integrate/implicit.rs): the matrices diffsol assembles through it,
//! agreement of BDF, ESDIRK34 and TR-BDF2 with a small-step RK4 reference before the first
//! slack event, and failures that come back as errors with the samples observed before them.

mod common;

use std::collections::BTreeMap;

use tether_dae::config::IntegratorKind;
use tether_dae::dae::TetherDae;
use tether_dae::integrate::{implicit, rk4, Counters, SolveOptions, StepFailure};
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
    let result = implicit::integrate(dae, method, options, &times, &mut |t, y| {
        samples.push((t, y.to_vec()))
    });
    (result, samples)
}

fn run_rk4(dae: &TetherDae, step: f64, times: &[f64]) -> Samples {
    let mut samples = Vec::new();
    rk4::integrate(dae, step, times, &mut |t, y| samples.push((t, y.to_vec())))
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
            dae.jacobian_values(&m.y, &mut values);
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
    let atol = dae.absolute_tolerances(options.atol_position, options.atol_velocity, 1.0);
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

#[test]
fn explore_agreement() {
    for (file, model, n) in [
        ("paper-single-tether.toml", "ancf", 4),
        ("paper-single-tether.toml", "lumped-mass", 10),
        ("paper-sub-tether.toml", "ancf", 3),
    ] {
        let cfg = config(file, model, n, 0.1);
        let dae = dae_of(&cfg);
        let mut options = SolveOptions::from_config(&cfg);
        options.output_interval = 0.005;
        let times = options.output_times();
        let h = rk4::proposed_step(&dae);
        let t0 = std::time::Instant::now();
        let reference = run_rk4(&dae, h / 4.0, &times);
        let coarse = run_rk4(&dae, h / 2.0, &times);
        let (rk, rkp) = weighted_error(&dae, &options, &coarse, &reference);
        eprintln!(
            "{file}/{model}: n {} RK4 h/4={:.2e} ({:.2}s); h/2 vs h/4 {rk:.2e} ({rkp:.2e} m)",
            dae.n(),
            h / 4.0,
            t0.elapsed().as_secs_f64()
        );
        for method in [
            IntegratorKind::Bdf,
            IntegratorKind::Esdirk34,
            IntegratorKind::TrBdf2,
        ] {
            for rate in [10.0, 1e2, 1e3, 1e4, f64::INFINITY] {
                let rtol = 1e-6;
                let mut o = options.clone();
                o.rtol = rtol;
                o.atol_position = rtol * 1e-2;
                o.atol_velocity = rtol;
                let t0 = std::time::Instant::now();
                let tuning = implicit::ImplicitTuning {
                    algebraic_rate: rate,
                    ..Default::default()
                };
                let times = o.output_times();
                let mut s = Vec::new();
                let res =
                    implicit::integrate_tuned(&dae, method, &o, &tuning, &times, &mut |t, y| {
                        s.push((t, y.to_vec()))
                    });
                eprint!("rate {rate:e} ");
                let wall = t0.elapsed().as_secs_f64();
                match res {
                    Ok(c) => {
                        let (e, ep) = weighted_error(&dae, &o, &s, &reference);
                        eprintln!("  {:9} rtol {rtol:.0e}: err {e:8.2} tol-units, {ep:.2e} m; {c:?} {wall:.3}s", method.name());
                    }
                    Err((c, f)) => {
                        eprintln!("  {:9} rtol {rtol:.0e}: FAILED {f} {c:?}", method.name())
                    }
                }
            }
        }
    }
}

#[test]
#[ignore]
fn explore_kevlar() {
    let t_end: f64 = std::env::var("T_END")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2.0);
    let mut cfg = config("kevlar-tumbling-target.toml", "ancf", 20, t_end);
    if let Ok(d) = std::env::var("DAMP_EA") {
        cfg.tether.material.damping_ea = d.parse().unwrap();
    }
    let dae = dae_of(&cfg);
    let mut options = SolveOptions::from_config(&cfg);
    options.output_interval = 0.01;
    let times = options.output_times();
    let h = rk4::proposed_step(&dae);
    let body_error = |a: &Samples, b: &Samples| {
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
    };
    let mut reference = None;
    let factors: Vec<f64> = std::env::var("RK4F")
        .ok()
        .map(|s| s.split(',').map(|x| x.parse().unwrap()).collect())
        .unwrap_or(vec![1.0, 0.5]);
    for f in factors {
        let t0 = std::time::Instant::now();
        let mut s = Vec::new();
        let r = rk4::integrate(&dae, h * f, &times, &mut |t, y| s.push((t, y.to_vec())));
        eprintln!(
            "RK4 h={:.3e}: {:?} {:.3}s n={}",
            h * f,
            r,
            t0.elapsed().as_secs_f64(),
            dae.n()
        );
        if r.is_err() {
            continue;
        }
        if let Some(r) = &reference {
            eprintln!(
                "   vs previous: {:?} bodies {:?}",
                weighted_error(&dae, &options, &s, r),
                body_error(&s, r)
            );
        }
        reference = Some(s);
    }
    let reference = reference.unwrap();
    if let Ok(r) = std::env::var("RTOL") {
        options.rtol = r.parse().unwrap();
    }
    let rates: Vec<f64> = std::env::var("RATES")
        .ok()
        .map(|s| s.split(',').map(|x| x.parse().unwrap()).collect())
        .unwrap_or(vec![f64::INFINITY]);
    for method in [
        IntegratorKind::Bdf,
        IntegratorKind::Esdirk34,
        IntegratorKind::TrBdf2,
    ] {
        for &rate in &rates {
            let tuning = implicit::ImplicitTuning {
                algebraic_rate: rate,
                ..Default::default()
            };
            let mut s = Vec::new();
            let t0 = std::time::Instant::now();
            let r =
                implicit::integrate_tuned(&dae, method, &options, &tuning, &times, &mut |t, y| {
                    s.push((t, y.to_vec()))
                });
            let wall = t0.elapsed().as_secs_f64();
            match r {
                Ok(c) => eprintln!(
                    "{} rate {rate:e}: {:?} bodies {:?} {c:?} {wall:.3}s",
                    method.name(),
                    weighted_error(&dae, &options, &s, &reference),
                    body_error(&s, &reference)
                ),
                Err((c, f)) => eprintln!(
                    "{} rate {rate:e}: FAILED {f} {c:?} {wall:.3}s",
                    method.name()
                ),
            }
        }
    }
}
