//! The error-controlled explicit method: Dormand & Prince's 5(4) pair (DOPRI5) on the same
//! state x = (q, v) and the same equations as the fixed-step [`super::rk4`] reference, the
//! accelerations and joint forces solved from the acceleration-level system at every stage
//! ([`crate::system::System::accelerations`]).
//!
//! # The method
//!
//! Seven stages, the last evaluated at the new state (FSAL: f(x_{n+1}) is the next step's first
//! stage, six evaluations per step), the fifth-order solution propagated, the difference to the
//! embedded fourth-order one the error estimate (J. R. Dormand and P. J. Prince, "A family of
//! embedded Runge–Kutta formulae", J. Comput. Appl. Math. 6 (1980) 19–26; the coefficients of
//! Hairer, Nørsett & Wanner, *Solving Ordinary Differential Equations I*, 2nd ed., Sec. II.5,
//! Table 5.2, and of their code `dopri5`):
//!
//! ```text
//!   k_i = f(t + c_i h, x + h Σ_{j<i} a_ij k_j),  x_{n+1} = x + h Σ_j a_7j k_j,
//!   err = h Σ_j e_j k_j,                          e = b − b̂.
//! ```
//!
//! # Error test and step size (Sec. II.4)
//!
//! The error is the root mean square over (q, v) of err_i / (atol_i + rtol·max(|x_i|, |x_{n+1,i}|))
//! with the implicit methods' tolerances ([`crate::config::ErrorNorm`]): `state`, the per-kind
//! absolute tolerances of [`tolerances::absolute_tolerances`] with `rtol`; `motion`, the weights
//! rtol × [`tolerances::motion_scales`] and no |x| term. A step is accepted when err ≤ 1. The next
//! step is h·fac with the PI controller of Sec. IV.2 (Gustafsson's, as in `dopri5`):
//! fac = 0.9 · err^(−0.7/5) · err_prev^(0.4/5), limited to [0.2, 10] (err_prev the previous
//! accepted step's error, at least 1e-4); a rejected step is retried at
//! max(0.2, 0.9 · err^(−1/5)) times its size, and the step after a rejection does not grow.
//! The first step is Hairer's starting-step heuristic (Sec. II.4, "Starting step size"):
//! h₀ = 0.01 ‖x₀‖ / ‖f₀‖, an explicit Euler step to estimate the second derivative, and
//! h = min(100 h₀, (0.01 / max(‖f₀‖, ‖f′‖))^(1/5)), in the same norm.
//!
//! Steps land exactly on every load breakpoint ([`TetherDae::breakpoints`]) and on t_end: a
//! step that would reach within 1 % of its size of the next stop, or pass it, is shortened to
//! end there (the step after it is the one the controller proposed before the shortening, or
//! more).
//!
//! # Dense output
//!
//! Shampine's fourth-order continuous extension (Hairer, Nørsett & Wanner, Sec. II.6, and
//! `dopri5`'s `CONTD5`), with θ = (t − t_n)/h:
//!
//! ```text
//!   x(t_n + θh) = x_n + θ(Δ + (1 − θ)(h k₁ − Δ + θ(Δ − h k₇ − (h k₁ − Δ) + (1 − θ) h Σ d_j k_j))),
//!   Δ = x_{n+1} − x_n,
//! ```
//!
//! exact at both ends and C¹ across steps. It is each step's [`DenseOutput`] (the joint forces
//! inside a step solved at the interpolated state, as RK4's) and gives the output samples
//! between steps. The steps follow the accuracy, not the motion's time scale, so extrema are
//! located inside them ([`DenseOutput::ends_suffice`] is false).
//!
//! # Stiffness detection (Sec. IV.2)
//!
//! After each accepted step, ρ = ‖k₇ − k₆‖ / ‖x_{n+1} − X₆‖ (X₆ the sixth stage's state, at the
//! same time as x_{n+1}; Euclidean norms over (q, v), as in `dopri5`) estimates the dominant
//! eigenvalue of the Jacobian, and h·ρ > 3.25 says that the step sits on the boundary of the
//! method's stability region (≈ 3.3 on the negative real axis). Fifteen such steps in a row —
//! not interrupted by six in a row below it — say that the problem looks stiff: the time of the
//! first such verdict is [`Counters::stiffness_detected_at`], and every step with h·ρ > 3.25 is
//! counted in [`Counters::stiff_steps`]. The run goes on (an explicit method on a stiff
//! problem is slow, not wrong).
//!
//! The threshold is calibrated on the negative real axis. Near the imaginary axis DOPRI5's
//! stability region is much smaller (|R(z)| = 1 at |z| ≈ 1.0 on the axis, 2.0 at 91°, 2.6 at
//! 95°), so steps held there by almost undamped oscillations are stability-limited without
//! reaching h·ρ = 3.25, and the test does not fire: on the taut Kevlar tether (axial modes with
//! damping ratios ~1e-3, 20 ANCF elements, 0.02 s) a tenfold tighter rtol (1e-4 → 1e-5) took 137
//! → 143 steps, with h·ρ at a median 1.6 and a 95th percentile 2.8, and no detection
//! (`tests/explicit.rs`). It does fire where the limiting modes are damped (the paper's soft
//! tether with 3 ANCF elements at rtol 1e-6, from 0.021 s).

use super::rk4::{energy_check, EnergyCheck, Samples, ENERGY_GROWTH_LIMIT};
use super::tolerances;
use super::{
    Counters, DenseOutput, Observer, OutputTimes, SolveOptions, StepFailure, StepObserver,
};
use crate::dae::TetherDae;

/// Nodes c_i.
const C: [f64; 7] = [0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0];

/// Coefficients a_ij (row i, j < i); row 7 is the fifth-order solution's weights b.
const A: [[f64; 6]; 7] = [
    [0.0; 6],
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];

/// Error weights e = b − b̂ (over the seven stages; e₂ = 0).
const E: [f64; 7] = [
    71.0 / 57600.0,
    0.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];

/// Shampine's dense-output weights d (over the seven stages; d₂ = 0).
const D: [f64; 7] = [
    -12715105075.0 / 11282082432.0,
    0.0,
    87487479700.0 / 32700410799.0,
    -10690763975.0 / 1880347072.0,
    701980252875.0 / 199316789632.0,
    -1453857185.0 / 822651844.0,
    69997945.0 / 29380423.0,
];

/// Safety factor of the step-size controller.
pub const SAFETY: f64 = 0.9;
/// Smallest and largest step-size ratio.
pub const FACTOR_LIMITS: (f64, f64) = (0.2, 10.0);
/// The PI controller's exponents: err^(−α) err_prev^β with α = 0.7/5, β = 0.4/5 (Sec. IV.2).
pub const PI_EXPONENTS: (f64, f64) = (0.7 / 5.0, 0.4 / 5.0);
/// h·ρ above which a step is taken to be stability-limited (Hairer's 3.25).
pub const STIFF_H_RHO: f64 = 3.25;
/// Stability-limited steps in a row that make the problem look stiff.
pub const STIFF_STEPS_IN_A_ROW: usize = 15;
/// Steps in a row below [`STIFF_H_RHO`] that reset the count.
pub const NON_STIFF_RESET: usize = 6;

/// Solves for λ at time t and an interpolated state x (into the last argument).
type SolveInside<'b> = dyn FnMut(f64, &[f64], &mut [f64]) + 'b;

/// The continuous extension of one accepted step, in Hairer's form
/// x(t₀ + θh) = r₁ + θ(r₂ + (1 − θ)(r₃ + θ(r₄ + (1 − θ) r₅))), with the joint forces of the two
/// ends (and the means to solve for them inside).
struct Dense<'a, 'b> {
    t0: f64,
    t1: f64,
    /// r₁ … r₅.
    cont: &'a [Vec<f64>; 5],
    lambda0: &'a [f64],
    lambda1: &'a [f64],
    solve: &'a mut SolveInside<'b>,
    sample: &'a mut [f64],
    /// The joint forces solved inside this step so far, by time: the step's observers (the
    /// tension's extrema and the snap loads' own) ask for the same times, and each solve costs
    /// an acceleration solve.
    memo: &'a mut Memo,
    /// h·ρ of the step (stiffness detection), when ρ could be estimated.
    stability: Option<f64>,
    /// The counters after the step.
    work: Counters,
}

/// Joint forces solved at times inside one step, at most [`Memo::CAPACITY`] of them (the
/// latest replace the oldest).
#[derive(Debug, Default)]
struct Memo {
    times: Vec<f64>,
    lambda: Vec<f64>,
    next: usize,
}

impl Memo {
    const CAPACITY: usize = 16;

    fn clear(&mut self) {
        self.times.clear();
        self.lambda.clear();
        self.next = 0;
    }

    fn get(&self, t: f64, out: &mut [f64]) -> bool {
        let n = out.len();
        match self.times.iter().position(|&s| s == t) {
            Some(i) => {
                out.copy_from_slice(&self.lambda[i * n..(i + 1) * n]);
                true
            }
            None => false,
        }
    }

    fn put(&mut self, t: f64, lambda: &[f64]) {
        let n = lambda.len();
        if self.times.len() < Self::CAPACITY {
            self.times.push(t);
            self.lambda.extend_from_slice(lambda);
        } else {
            let i = self.next;
            self.times[i] = t;
            self.lambda[i * n..(i + 1) * n].copy_from_slice(lambda);
            self.next = (i + 1) % Self::CAPACITY;
        }
    }
}

impl DenseOutput for Dense<'_, '_> {
    fn interval(&self) -> (f64, f64) {
        (self.t0, self.t1)
    }

    fn state_at(&mut self, t: f64, out: &mut [f64]) {
        let s = ((t - self.t0) / (self.t1 - self.t0)).clamp(0.0, 1.0);
        let s1 = 1.0 - s;
        let [r1, r2, r3, r4, r5] = self.cont;
        for (i, o) in out.iter_mut().enumerate() {
            *o = r1[i] + s * (r2[i] + s1 * (r3[i] + s * (r4[i] + s1 * r5[i])));
        }
    }

    fn stability(&self) -> Option<f64> {
        self.stability
    }

    fn work(&self) -> Option<Counters> {
        Some(self.work)
    }

    fn joint_forces_at(&mut self, t: f64, lambda: &mut [f64]) {
        if t <= self.t0 {
            lambda.copy_from_slice(self.lambda0);
        } else if t >= self.t1 {
            lambda.copy_from_slice(self.lambda1);
        } else if !self.memo.get(t, lambda) {
            let x = std::mem::take(&mut self.sample);
            self.state_at(t, x);
            (self.solve)(t, x, lambda);
            self.sample = x;
            self.memo.put(t, lambda);
        }
    }
}

/// The error test's weights over (q, v): (atol_i, rtol) with the weight of unknown i
/// atol_i + rtol·max(|x_i|, |x_new,i|) (see the module documentation).
pub fn error_weights(dae: &TetherDae, options: &SolveOptions) -> (Vec<f64>, f64) {
    let (mut atol, rtol) = tolerances::error_weights(dae, options, f64::INFINITY);
    atol.truncate(dae.layout.n_differential());
    (atol, rtol)
}

fn check_options(options: &SolveOptions, times: &OutputTimes) -> Result<(), String> {
    options.check_tolerances()?;
    times.check()
}

/// Integrates `dae` from its consistent initial state with DOPRI5 at `options.rtol`,
/// `atol_position`, `atol_velocity` and `norm`, at most `options.max_steps` steps (accepted
/// and rejected), calling `observe` at each output time (the first must be 0) and `on_step`
/// after every accepted step (which can end the run there, see [`StepObserver`]).
///
/// Fails (with the counters so far and the time reached) on invalid options, an acceleration
/// solve that fails at an accepted state, a non-finite state, the joint residual beyond
/// [`crate::system::System::joint_drift_limit`], energy growth as RK4's test, too many steps,
/// or a step size that falls below the resolution of t (a failed stage solve or a non-finite
/// error estimate rejects the step instead).
pub fn integrate<'t>(
    dae: &TetherDae,
    options: &SolveOptions,
    output_times: impl Into<OutputTimes<'t>>,
    observe: &mut Observer,
    on_step: &mut StepObserver,
) -> Result<Counters, (Counters, StepFailure)> {
    let output_times = output_times.into();
    let mut counters = Counters::default();
    let fail = |t: f64, reason: String| StepFailure { time: t, reason };
    check_options(options, &output_times).map_err(|e| (counters, fail(0.0, e)))?;
    let sys = &dae.system;
    let l = dae.layout;
    let (nq, nv) = (l.nq, l.nv);
    let n = nq + nv;
    let (atol, rtol) = error_weights(dae, options);
    let inaccurate = "the solution is not accurate; tighten rtol";

    let mut y = dae.initial_state().map_err(|e| (counters, fail(0.0, e)))?;
    let mut x: Vec<f64> = y[..n].to_vec();
    let mut work = sys.workspace();
    let mut acc = vec![0.0; nv];
    let mut lambda = vec![0.0; l.nc];
    // a and λ of the initial step's trial stage (the samples have their own).
    let (mut acc_s, mut lambda_s) = (acc.clone(), lambda.clone());
    let mut samples = Samples::new(output_times, n, &acc, &lambda);
    // λ at the step's start (the previous step's end), and what solves for λ inside a step.
    let mut lambda0 = lambda.clone();
    let mut dense_work = sys.workspace();
    let mut dense_sample = vec![0.0; n];
    let mut memo = Memo::default();
    let mut solve_inside = |t: f64, x: &[f64], lambda: &mut [f64]| {
        let (q, v) = x.split_at(nq);
        if sys
            .joint_forces(dae.time_origin + t, q, v, &mut dense_work, lambda)
            .is_err()
        {
            lambda.iter_mut().for_each(|l| *l = f64::NAN);
        }
    };
    // k[0] holds f(x_n) on entry to a step; k[6] receives f(x_{n+1}).
    let mut k: [Vec<f64>; 7] = std::array::from_fn(|_| vec![0.0; n]);
    let mut cont: [Vec<f64>; 5] = std::array::from_fn(|_| vec![0.0; n]);
    let mut stage = vec![0.0; n];
    let mut stage6 = vec![0.0; n];
    let mut x_new = vec![0.0; n];
    // Read only where the energy is conserved (no loads, no moving reel: the same at every t).
    let energy = |x: &[f64]| {
        let (ke, pe) = sys.energy(dae.time_origin, &x[..nq], &x[nq..]);
        ke + pe
    };
    let e0 = energy(&x);
    let energy_check = energy_check(dae, &x);

    // Derivative of (q, v) at time t: (N(q) v, a(t, q, v)); also fills `acc` and `lambda`.
    let mut derivative = |t: f64,
                          x: &[f64],
                          out: &mut [f64],
                          acc: &mut [f64],
                          lambda: &mut [f64],
                          counters: &mut Counters|
     -> Result<(), String> {
        let (q, v) = x.split_at(nq);
        sys.position_rates(q, v, &mut out[..nq]);
        counters.residual_evaluations += 1;
        sys.accelerations(dae.time_origin + t, q, v, &mut work, acc, lambda)?;
        out[nq..].copy_from_slice(acc);
        Ok(())
    };
    let write_sample = |x: &[f64], acc: &[f64], lambda: &[f64], y: &mut Vec<f64>| {
        y[..n].copy_from_slice(x);
        if l.constrained {
            y[l.a()..l.a() + nv].copy_from_slice(acc);
            y[l.lambda()..].copy_from_slice(lambda);
        }
    };
    // RMS of v_i / (atol_i + rtol·max(|a_i|, |b_i|)).
    let rms = |v: &mut dyn FnMut(usize) -> f64, a: &[f64], b: &[f64]| {
        let s: f64 = (0..n)
            .map(|i| {
                let w = atol[i] + rtol * a[i].abs().max(b[i].abs());
                (v(i) / w).powi(2)
            })
            .sum();
        (s / n as f64).sqrt()
    };

    let t_end = output_times.last().unwrap_or(0.0);
    // The loads' breakpoints, then t_end: every one a step ends on.
    let mut stops = dae.breakpoints(t_end);
    stops.push(t_end);
    let mut next_stop = 0;
    // A step below 100 ulp of t_end can no longer advance t reliably.
    let h_min = (100.0 * f64::EPSILON * t_end.abs()).max(1e-14);
    let mut t = 0.0;

    derivative(t, &x, &mut k[0], &mut acc, &mut lambda, &mut counters)
        .map_err(|e| (counters, fail(t, e)))?;
    while !samples.done() && output_times.at(samples.next) <= 0.0 {
        write_sample(&x, &acc, &lambda, &mut y);
        observe(output_times.at(samples.next), &y);
        samples.next += 1;
    }
    if samples.done() {
        return Ok(counters);
    }

    // Hairer's starting step: h₀ = 0.01‖x₀‖/‖f₀‖, an Euler step for ‖f′‖, then
    // h = min(100 h₀, (0.01 / max(‖f₀‖, ‖f′‖))^(1/5)).
    let mut h = {
        let d0 = rms(&mut |i| x[i], &x, &x);
        let d1 = rms(&mut |i| k[0][i], &x, &x);
        let h0 = if d0 < 1e-5 || d1 < 1e-5 {
            1e-6
        } else {
            0.01 * d0 / d1
        }
        .min(t_end);
        for i in 0..n {
            stage[i] = x[i] + h0 * k[0][i];
        }
        let (first, rest) = k.split_at_mut(1);
        let d2 = match derivative(
            h0,
            &stage,
            &mut rest[0],
            &mut acc_s,
            &mut lambda_s,
            &mut counters,
        ) {
            Ok(()) => rms(&mut |i| rest[0][i] - first[0][i], &x, &x) / h0,
            Err(_) => f64::INFINITY,
        };
        let d12 = d1.max(d2);
        let h1 = if d12 <= 1e-15 {
            (h0 * 1e-3).max(1e-6)
        } else {
            (0.01 / d12).powf(0.2)
        };
        (100.0 * h0).min(h1).min(t_end)
    };
    let (alpha, beta) = PI_EXPONENTS;
    let mut err_prev: f64 = 1e-4;
    let mut rejected_last = false;
    let (mut stiff_run, mut non_stiff_run) = (0usize, 0usize);
    // Why the last step was rejected, for the step-size failure.
    let mut last_rejection = String::new();

    while !samples.done() {
        if counters.steps + counters.rejected_steps >= options.max_steps {
            return Err((
                counters,
                fail(
                    t,
                    format!(
                        "reached the maximum number of steps ({}, accepted and rejected); raise solver.max_steps",
                        options.max_steps
                    ),
                ),
            ));
        }
        let stop = stops[next_stop];
        let (hs, t_new, landing) = if t + 1.01 * h >= stop {
            (stop - t, stop, true)
        } else {
            (h, t + h, false)
        };
        if hs < h_min {
            return Err((
                counters,
                fail(
                    t,
                    format!(
                        "the step size fell below {h_min:.3e} s at t = {:.9} s{}: {inaccurate} or the problem is too stiff for an explicit method",
                        dae.time_origin + t,
                        if last_rejection.is_empty() {
                            String::new()
                        } else {
                            format!(" (last rejection: {last_rejection})")
                        }
                    ),
                ),
            ));
        }
        lambda0.copy_from_slice(&lambda);
        // Stages 2..7 (stage 7 at x_{n+1}, which fills `acc` and `lambda` at the new state).
        let mut solved = Ok(());
        for s in 1..7 {
            let (done, rest) = k.split_at_mut(s);
            let target = if s == 6 { &mut x_new } else { &mut stage };
            for i in 0..n {
                let mut sum = 0.0;
                for (j, kj) in done.iter().enumerate() {
                    sum += A[s][j] * kj[i];
                }
                target[i] = x[i] + hs * sum;
            }
            if s == 5 {
                stage6.copy_from_slice(&stage);
            }
            let at = if s == 6 { t_new } else { t + C[s] * hs };
            let state = if s == 6 { &x_new } else { &stage };
            solved = derivative(
                at,
                state,
                &mut rest[0],
                &mut acc,
                &mut lambda,
                &mut counters,
            );
            if solved.is_err() {
                break;
            }
        }
        let err = match &solved {
            Ok(()) => {
                let e = rms(
                    &mut |i| hs * (0..7).map(|j| E[j] * k[j][i]).sum::<f64>(),
                    &x,
                    &x_new,
                );
                if e.is_finite() {
                    e
                } else {
                    last_rejection = "non-finite error estimate".into();
                    f64::INFINITY
                }
            }
            Err(e) => {
                last_rejection = format!("a stage's acceleration solve failed: {e}");
                f64::INFINITY
            }
        };
        if err > 1.0 {
            counters.rejected_steps += 1;
            let (lo, _) = FACTOR_LIMITS;
            let fac = if err.is_finite() {
                (SAFETY * err.powf(-0.2)).max(lo)
            } else {
                lo
            };
            h = hs * fac;
            rejected_last = true;
            // The rejected stages overwrote `acc` and `lambda`: those of x_n again.
            lambda.copy_from_slice(&lambda0);
            continue;
        }
        counters.steps += 1;
        if x_new.iter().any(|v| !v.is_finite()) {
            return Err((
                counters,
                fail(t_new, format!("the state became non-finite: {inaccurate}")),
            ));
        }

        // Stiffness detection: h·ρ, ρ = ‖k₇ − k₆‖ / ‖x_{n+1} − X₆‖.
        let (num, den) = (0..n).fold((0.0, 0.0), |(a, b), i| {
            (
                a + (k[6][i] - k[5][i]).powi(2),
                b + (x_new[i] - stage6[i]).powi(2),
            )
        });
        let stability = (den > 0.0).then(|| hs * (num / den).sqrt());
        if let Some(h_rho) = stability {
            if h_rho > STIFF_H_RHO {
                counters.stiff_steps += 1;
                non_stiff_run = 0;
                stiff_run += 1;
                if stiff_run == STIFF_STEPS_IN_A_ROW && counters.stiffness_detected_at.is_none() {
                    counters.stiffness_detected_at = Some(t_new);
                }
            } else {
                non_stiff_run += 1;
                if non_stiff_run == NON_STIFF_RESET {
                    stiff_run = 0;
                }
            }
        }

        // The next step (PI control).
        let (lo, hi) = FACTOR_LIMITS;
        let mut fac = if err > 0.0 {
            (SAFETY * err.powf(-alpha) * err_prev.powf(beta)).clamp(lo, hi)
        } else {
            hi
        };
        if rejected_last {
            fac = fac.min(1.0);
        }
        err_prev = err.max(1e-4);
        rejected_last = false;
        h = if landing { (hs * fac).max(h) } else { hs * fac };
        let landed = landing;
        if landing {
            next_stop += 1;
        }

        // The continuous extension: r₁ = x_n, r₂ = Δ, r₃ = h k₁ − Δ, r₄ = Δ − h k₇ − r₃,
        // r₅ = h Σ d_j k_j.
        for i in 0..n {
            let delta = x_new[i] - x[i];
            let bspl = hs * k[0][i] - delta;
            cont[0][i] = x[i];
            cont[1][i] = delta;
            cont[2][i] = bspl;
            cont[3][i] = delta - hs * k[6][i] - bspl;
            cont[4][i] = hs * (0..7).map(|j| D[j] * k[j][i]).sum::<f64>();
        }
        memo.clear();
        let mut dense = Dense {
            t0: t,
            t1: t_new,
            cont: &cont,
            lambda0: &lambda0,
            lambda1: &lambda,
            solve: &mut solve_inside,
            sample: &mut dense_sample,
            memo: &mut memo,
            stability,
            work: counters,
        };
        let flow = on_step(&mut dense);
        samples
            .step(
                t_new,
                hs,
                (&x_new, &acc, &lambda),
                &mut dense,
                &mut derivative,
                &write_sample,
                &mut y,
                observe,
                &mut counters,
            )
            .map_err(|f| (counters, f))?;
        if flow.is_break() {
            return Ok(counters);
        }
        t = t_new;
        std::mem::swap(&mut x, &mut x_new);
        k.swap(0, 6);
        if landed && dae.control_period.is_some() {
            // A controller may have changed its command at this stop (the step observer ran):
            // the next step starts from f at the new command, not the last stage's.
            derivative(t, &x, &mut k[0], &mut acc, &mut lambda, &mut counters)
                .map_err(|e| (counters, fail(t, e)))?;
        }
        if t >= t_end {
            samples.finish((&x, &acc, &lambda), &write_sample, &mut y, observe);
        }
        // The joint residual after every step (as the implicit methods), the energy every 64.
        let (phi, _) = sys.constraint_violation(&x[..nq], &x[nq..]);
        let limit = sys.joint_drift_limit();
        if phi > limit || phi.is_nan() {
            return Err((
                counters,
                fail(
                    t,
                    format!(
                        "the joint residual grew to {phi:.3e} m (limit {limit:.3e} m, 1 % of the larger body's half-diagonal): {inaccurate}"
                    ),
                ),
            ));
        }
        if counters.steps % 64 == 0 {
            let e = energy(&x);
            let grew = match energy_check {
                EnergyCheck::Passive => {
                    e.abs() > ENERGY_GROWTH_LIMIT * e0.abs().max(1e-12) && e.abs() > 1e-9
                }
                EnergyCheck::Orbit(scale) => (e - e0).abs() > (ENERGY_GROWTH_LIMIT - 1.0) * scale,
                EnergyCheck::Off => false,
            };
            if grew {
                return Err((
                    counters,
                    fail(
                        t,
                        format!("the energy grew from {e0:.6e} J to {e:.6e} J: {inaccurate}"),
                    ),
                ));
            }
        }
    }
    Ok(counters)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tableau's order conditions up to order 5 for the propagated solution (b = row 7 of
    /// A, the simplifying conditions checked through Σ a_ij = c_i), order 4 for the embedded
    /// one (b̂ = b − e), and FSAL.
    #[test]
    fn the_tableau_satisfies_its_order_conditions() {
        for i in 0..7 {
            let row: f64 = A[i].iter().sum();
            assert!(
                (row - C[i]).abs() < 1e-14,
                "row {i}: Σ a = {row}, c = {}",
                C[i]
            );
        }
        let b: Vec<f64> = (0..7).map(|j| if j < 6 { A[6][j] } else { 0.0 }).collect();
        let bhat: Vec<f64> = (0..7).map(|j| b[j] - E[j]).collect();
        for (w, order) in [(&b, 5), (&bhat, 4)] {
            for p in 1..=order {
                let s: f64 = (0..7).map(|j| w[j] * C[j].powi(p - 1)).sum();
                assert!(
                    (s - 1.0 / p as f64).abs() < 1e-14,
                    "order {order} weights: Σ b c^{} = {s}",
                    p - 1
                );
            }
        }
        // A fifth-order condition beyond the quadrature ones: Σ b_i a_ij c_j³ = 1/20.
        let s: f64 = (0..7)
            .map(|i| {
                let inner: f64 = (0..6).map(|j| A[i][j] * C[j].powi(3)).sum();
                b[i] * inner
            })
            .sum();
        assert!((s - 1.0 / 20.0).abs() < 1e-14, "Σ b a c³ = {s}");
    }
}
