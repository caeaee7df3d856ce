//! The analytic sparse Jacobian of the DAE residual against central finite differences, at
//! random states of every model and configuration, with slack and taut segments present.

mod common;

use common::{six_combinations, Lcg};
use tether_dae::dae::TetherDae;
use tether_dae::system::System;

/// A random state near y0: positions moved by up to 2 cm (segments of 0.1–0.56 m stretched by
/// 1 cm at the start, so some go slack and some stay taut), velocities by up to 0.3 m/s, the
/// algebraic unknowns arbitrarily; the quaternion is left off unit norm on purpose.
fn perturbed(dae: &TetherDae, y0: &[f64], rng: &mut Lcg) -> Vec<f64> {
    let l = dae.layout;
    y0.iter()
        .enumerate()
        .map(|(i, yi)| {
            let scale = if i < l.nq {
                0.02
            } else if i < l.n_differential() {
                0.3
            } else {
                1.0
            };
            yi + scale * rng.next()
        })
        .collect()
}

/// Dense copy of the analytic Jacobian.
fn dense_jacobian(dae: &TetherDae, y: &[f64]) -> Vec<Vec<f64>> {
    let n = dae.n();
    let p = dae.pattern();
    let mut values = vec![0.0; p.nnz()];
    dae.jacobian_values(y, &mut values);
    let mut out = vec![vec![0.0; n]; n];
    for ((r, c), v) in p.entries().zip(&values) {
        out[r][c] = *v;
    }
    out
}

#[test]
fn analytic_jacobian_matches_finite_differences_for_all_models() {
    for (name, config) in six_combinations(4, 3) {
        let system = System::new(&config).unwrap();
        let dae = TetherDae::new(system);
        let n = dae.n();
        let y0 = dae.initial_state().unwrap();
        let mut rng = Lcg(12345);
        for trial in 0..3 {
            let y = perturbed(&dae, &y0, &mut rng);
            let jac = dense_jacobian(&dae, &y);
            let mut fplus = vec![0.0; n];
            let mut fminus = vec![0.0; n];
            let mut worst: f64 = 0.0;
            for c in 0..n {
                // Central differences: truncation O(h²·F'''), round-off O(ε·|F|/h); h = 1e-6
                // relative to the unknown's size gives ~1e-8 relative accuracy.
                let h = 1e-6 * y[c].abs().max(1e-2);
                let mut yp = y.clone();
                yp[c] += h;
                dae.residual(&yp, &mut fplus);
                let mut ym = y.clone();
                ym[c] -= h;
                dae.residual(&ym, &mut fminus);
                for r in 0..n {
                    let fd = (fplus[r] - fminus[r]) / (2.0 * h);
                    let row_scale = jac[r].iter().fold(1.0f64, |m, x| m.max(x.abs()));
                    let err = (fd - jac[r][c]).abs() / row_scale;
                    worst = worst.max(err);
                    assert!(
                        err < 1e-6,
                        "{name} trial {trial}: J[{r}][{c}] analytic {} vs finite differences {fd} (relative to row scale {row_scale})",
                        jac[r][c]
                    );
                }
            }
            eprintln!(
                "{name} trial {trial}: n = {n}, nnz = {}, worst relative error {worst:.2e}",
                dae.pattern().nnz()
            );
        }
    }
}

#[test]
fn random_states_cover_slack_and_taut_segments() {
    // The Jacobian test above is only meaningful for the tension-only springs if its random
    // states include both branches: check that on the lumped-mass single-tether case.
    let (_, config) = six_combinations(4, 3).into_iter().nth(1).unwrap();
    let system = System::new(&config).unwrap();
    let dae = TetherDae::new(system);
    let y0 = dae.initial_state().unwrap();
    let mut rng = Lcg(12345);
    let (mut slack, mut taut) = (0, 0);
    for _ in 0..3 {
        let y = perturbed(&dae, &y0, &mut rng);
        let (q, v) = dae.positions_velocities(&y);
        for k in 0..dae.system.springs.len() {
            let t = dae
                .system
                .tension(&tether_dae::system::TensionProbe::Spring(k), q, v);
            if t > 0.0 {
                taut += 1
            } else {
                slack += 1
            }
        }
    }
    assert!(slack > 0 && taut > 0, "slack {slack}, taut {taut}");
}
