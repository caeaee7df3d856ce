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

fn run_implicit(dae: &TetherDae, method: IntegratorKind, options: &SolveOptions) -> (Result<Counters, (Counters, StepFailure)>, Samples) {
    let times = options.output_times();
    let mut samples = Vec::new();
    let result = implicit::integrate(dae, method, options, &times, &mut |t, y| samples.push((t, y.to_vec())));
    (result, samples)
}

fn run_rk4(dae: &TetherDae, step: f64, times: &[f64]) -> Samples {
    let mut samples = Vec::new();
    rk4::integrate(dae, step, times, &mut |t, y| samples.push((t, y.to_vec()))).expect("RK4 reference runs");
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
            assert!(steps == 0 || m.t > 0.0, "{file}/{model}: no progress after {steps} steps");
            // Ours, at the same state.
            let p = dae.pattern();
            let mut values = vec![0.0; p.nnz()];
            dae.jacobian_values(&m.y, &mut values);
            let ours: BTreeMap<(usize, usize), f64> = p.entries().zip(values).collect();
            let theirs: BTreeMap<(usize, usize), f64> = m.jacobian.iter().map(|&(i, j, v)| ((i, j), v)).collect();
            // Same structure (including entries that are zero at this state) and the same
            // values to the bit: diffsol must hold exactly what the assembly wrote.
            assert_eq!(ours.len(), theirs.len(), "{file}/{model}: pattern sizes differ");
            for (k, v) in &ours {
                let w = theirs.get(k).unwrap_or_else(|| panic!("{file}/{model}: entry {k:?} missing in diffsol's Jacobian"));
                assert!(v.to_bits() == w.to_bits(), "{file}/{model}: J{k:?} ours {v} diffsol {w}");
            }
            let mut mass: BTreeMap<(usize, usize), f64> = BTreeMap::new();
            for &(i, j, v) in dae.mass() {
                *mass.entry((i, j)).or_insert(0.0) += v;
            }
            let theirs: BTreeMap<(usize, usize), f64> = m.mass.iter().map(|&(i, j, v)| ((i, j), v)).collect();
            assert_eq!(mass, theirs, "{file}/{model}: mass matrices differ");
            // The algebraic unknowns are exactly the zero rows of the mass matrix.
            for i in 0..dae.n() {
                let row_empty = !theirs.keys().any(|&(r, _)| r == i);
                assert_eq!(row_empty, dae.is_algebraic(i), "{file}/{model}: unknown {i}");
            }
            eprintln!("{file}/{model} after {steps} steps (t = {:.3e} s): n = {}, nnz(J) = {}, nnz(M) = {}", m.t, dae.n(), ours.len(), theirs.len());
        }
    }
}
