//! The explicit reference: classical fourth-order Runge–Kutta with a fixed step on
//! (q, v), the accelerations and joint forces solved from the acceleration-level system at every
//! stage ([`crate::system::System::accelerations`]). It is the same equations the implicit
//! methods solve, integrated by the simplest method whose error is easy to reason about.
//!
//! Output samples that fall between steps are obtained by shortening the step that crosses
//! them, so every sample is an RK4 state (no interpolation error).

use super::{Counters, Observer, StepFailure};
use crate::dae::TetherDae;

/// Fraction of RK4's stability limit (|hλ| ≤ 2.78 on the real axis, 2.83 on the imaginary
/// axis) that [`proposed_step`] uses against the stiffest-element bound.
pub const STEP_SAFETY: f64 = 0.9;

/// A step that should be stable: `STEP_SAFETY · 2.78 / ω_max`, with ω_max the bound on the
/// largest eigenvalue from [`crate::system::System::stiffest_rate`]; capped at 1 ms, which
/// also resolves the bodies' motion (rad/s-scale) and the tethered system's lowest mode.
pub fn proposed_step(dae: &TetherDae) -> f64 {
    let w = dae.system.stiffest_rate();
    (STEP_SAFETY * 2.78 / w).min(1e-3)
}

/// Growth of the total energy beyond which the run is declared unstable: the models are
/// passive (undamped or damped, no external forces), so energy can only grow by integration
/// error; a factor 10 over the initial value is far beyond any accurate step.
pub const ENERGY_GROWTH_LIMIT: f64 = 10.0;

/// Integrates from the DAE's consistent initial state with step `h`, calling `observe` at
/// each output time (the first must be 0).
pub fn integrate(
    dae: &TetherDae,
    h: f64,
    output_times: &[f64],
    observe: &mut Observer,
) -> Result<Counters, (Counters, StepFailure)> {
    let sys = &dae.system;
    let l = dae.layout;
    let (nq, nv) = (l.nq, l.nv);
    let n = nq + nv;
    let mut counters = Counters::default();
    let fail = |t: f64, reason: String| StepFailure { time: t, reason };
    if !(h > 0.0 && h.is_finite()) {
        return Err((
            counters,
            fail(
                0.0,
                format!("the RK4 step must be positive and finite, got {h}"),
            ),
        ));
    }
    let mut y = dae.initial_state().map_err(|e| (counters, fail(0.0, e)))?;
    let mut x: Vec<f64> = y[..n].to_vec();
    let mut work = sys.workspace();
    let mut acc = vec![0.0; nv];
    let mut lambda = vec![0.0; l.nc];
    let mut k = [vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    let mut stage = vec![0.0; n];
    let energy = |x: &[f64]| {
        let (ke, pe) = sys.energy(&x[..nq], &x[nq..]);
        ke + pe
    };
    let e0 = energy(&x);
    let length_scale = sys
        .bodies
        .iter()
        .map(|b| b.half_extents.norm())
        .fold(0.0, f64::max);

    // Derivative of (q, v): (N(q) v, a(q, v)); also fills `lambda`.
    let mut derivative = |x: &[f64],
                          out: &mut [f64],
                          acc: &mut [f64],
                          lambda: &mut [f64],
                          counters: &mut Counters|
     -> Result<(), String> {
        let (q, v) = x.split_at(nq);
        sys.position_rates(q, v, &mut out[..nq]);
        sys.accelerations(q, v, &mut work, acc, lambda).map_err(|e| {
            format!("{e}: the RK4 step h = {h:.3e} s is probably unstable (proposed stable step {:.3e} s)", proposed_step(dae))
        })?;
        out[nq..].copy_from_slice(acc);
        counters.residual_evaluations += 1;
        Ok(())
    };

    let mut t = 0.0;
    let mut next_out = 0;
    let write_sample = |x: &[f64], acc: &[f64], lambda: &[f64], y: &mut Vec<f64>| {
        y[..n].copy_from_slice(x);
        if l.constrained {
            y[l.a()..l.a() + nv].copy_from_slice(acc);
            y[l.lambda()..].copy_from_slice(lambda);
        }
    };
    while next_out < output_times.len() {
        let target = output_times[next_out];
        if t >= target - 1e-12 * h.max(target.abs()) {
            // Sample here: refresh a and λ at this state for the output.
            derivative(&x, &mut k[0], &mut acc, &mut lambda, &mut counters)
                .map_err(|e| (counters, fail(t, e)))?;
            write_sample(&x, &acc, &lambda, &mut y);
            observe(target, &y);
            next_out += 1;
            continue;
        }
        let dt = h.min(target - t);
        for s in 0..4 {
            let c = [0.0, 0.5, 0.5, 1.0][s];
            if s == 0 {
                stage.copy_from_slice(&x);
            } else {
                for i in 0..n {
                    stage[i] = x[i] + c * dt * k[s - 1][i];
                }
            }
            derivative(&stage, &mut k[s], &mut acc, &mut lambda, &mut counters)
                .map_err(|e| (counters, fail(t, e)))?;
        }
        for i in 0..n {
            x[i] += dt / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
        }
        t += dt;
        counters.steps += 1;
        if x.iter().any(|v| !v.is_finite()) {
            return Err((counters, fail(t, format!("the state became non-finite: the step h = {h:.3e} s is unstable (proposed stable step {:.3e} s)", proposed_step(dae)))));
        }
        // Cheap instability checks every 64 steps: energy growth and joint drift.
        if counters.steps % 64 == 0 {
            let e = energy(&x);
            if e.abs() > ENERGY_GROWTH_LIMIT * e0.abs().max(1e-12) && e.abs() > 1e-9 {
                return Err((counters, fail(t, format!("the energy grew from {e0:.6e} J to {e:.6e} J: the step h = {h:.3e} s is unstable (proposed stable step {:.3e} s)", proposed_step(dae)))));
            }
            let (phi, _) = sys.constraint_violation(&x[..nq], &x[nq..]);
            if phi > 0.01 * length_scale {
                return Err((counters, fail(t, format!("the joint residual grew to {phi:.3e} m: the step h = {h:.3e} s is unstable"))));
            }
        }
    }
    Ok(counters)
}
