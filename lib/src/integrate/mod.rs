//! Integrators over the [`TetherDae`] interface: the explicit fixed-step RK4 reference
//! ([`rk4`]), the error-controlled explicit Dormand–Prince 5(4) ([`dopri5`]), diffsol's
//! implicit BDF, ESDIRK34 and TR-BDF2 and the tableaus of [`tableaus`] ([`implicit`]), and the
//! automatic switch between DOPRI5 and ESDIRK547 ([`auto`]).
//!
//! All report each output sample through an observer as soon as it is computed, so a run that
//! fails part-way still hands over everything up to the failure, and all return the same
//! [`Counters`] and, on failure, a [`StepFailure`] saying when and why. The step observer can
//! end a run early ([`StepObserver`]): all then return `Ok` with the counters so far.

pub mod auto;
pub mod dopri5;
pub mod implicit;
pub mod reduced_lu;
pub mod rk4;
pub mod tableaus;
pub mod tolerances;

use std::ops::ControlFlow;

use crate::config::{ErrorNorm, IntegratorKind};
use crate::dae::TetherDae;

/// Integrator settings (SI units).
#[derive(Debug, Clone, PartialEq)]
pub struct SolveOptions {
    /// Method.
    pub integrator: IntegratorKind,
    /// Time of the initial state, s: 0, or the time of the state a run restarts from
    /// ([`crate::output::state`]). The DAE is autonomous, so the integrator runs over
    /// τ ∈ [0, t_end − t_start] and [`crate::solve_system_into`] reports every output time,
    /// statistic and failure at t = t_start + τ (output samples at t_start + kΔ and t_end).
    pub t_start: f64,
    /// End time, s.
    pub t_end: f64,
    /// RK4 fixed step, s (`None`: proposed from the stiffest element, see [`rk4::proposed_step`]).
    pub step: Option<f64>,
    /// Implicit methods and DOPRI5: relative tolerance.
    pub rtol: f64,
    /// Implicit methods and DOPRI5: absolute tolerance on positions, m (slopes, quaternions and angular
    /// quantities are scaled by the element length or body size, see
    /// [`tolerances::absolute_tolerances`]).
    pub atol_position: f64,
    /// Implicit methods and DOPRI5: absolute tolerance on velocities, m/s.
    pub atol_velocity: f64,
    /// Largest number of steps.
    pub max_steps: usize,
    /// BDF: largest order (`None`: 5).
    pub max_order: Option<usize>,
    /// Implicit methods and DOPRI5: what the error test weighs.
    pub norm: ErrorNorm,
    /// `auto`: its implicit method ([`auto`]).
    pub auto_implicit: IntegratorKind,
    /// Interval between output samples, s.
    pub output_interval: f64,
}

impl SolveOptions {
    /// The options a scenario asks for.
    pub fn from_config(config: &crate::Config) -> SolveOptions {
        SolveOptions {
            integrator: config.solver.integrator,
            t_start: 0.0,
            t_end: config.solver.t_end,
            step: config.solver.step,
            rtol: config.solver.rtol,
            atol_position: config.solver.atol_position,
            atol_velocity: config.solver.atol_velocity,
            max_steps: config.solver.max_steps,
            max_order: config.solver.max_order,
            norm: config.solver.norm,
            auto_implicit: config.solver.auto_implicit,
            output_interval: config.output.interval,
        }
    }

    /// The error-controlled methods' tolerances and step limit, checked: rtol and both
    /// absolute tolerances positive and finite, max_steps at least 1.
    pub fn check_tolerances(&self) -> Result<(), String> {
        let positive = |x: f64| x > 0.0 && x.is_finite();
        if !positive(self.rtol) {
            return Err(format!(
                "rtol must be positive and finite, got {}",
                self.rtol
            ));
        }
        if !positive(self.atol_position) || !positive(self.atol_velocity) {
            return Err(format!(
                "atol_position and atol_velocity must be positive and finite, got {} and {}",
                self.atol_position, self.atol_velocity
            ));
        }
        if self.max_steps == 0 {
            return Err("max_steps must be at least 1".into());
        }
        Ok(())
    }

    /// Output times 0, Δ, 2Δ, …, t_end (t_end always included), as a list.
    pub fn output_times(&self) -> Vec<f64> {
        let grid = self.output_grid();
        (0..grid.len()).map(|k| grid.at(k)).collect()
    }

    /// The same output times computed one at a time: what [`crate::solve_system_into`] uses, so
    /// that a run stores nothing per sample.
    pub fn output_grid(&self) -> OutputTimes<'static> {
        self.output_grid_after(0.0)
    }

    /// The output times of a run that starts at t₀ = `t_start` (s) on the integrator's clock
    /// τ = t − t₀ from 0 to `t_end` (here τ_end): 0, then the times of the uninterrupted run's
    /// grid k·Δ after t₀ (t₀ within 1e-9·Δ of a grid time counts as on it), and τ_end. A restart
    /// from any state samples where the run it continues would have.
    pub fn output_grid_after(&self, t_start: f64) -> OutputTimes<'static> {
        let interval = self.output_interval;
        let on_grid = (t_start / interval).round() * interval;
        let phase = if (t_start - on_grid).abs() <= 1e-9 * interval {
            interval
        } else {
            (t_start / interval).ceil() * interval - t_start
        };
        // Grid times phase + j·Δ strictly before τ_end (within 1e-9·Δ), then τ_end itself;
        // saturates (rather than overflows) for an interval far below t_end.
        let room = self.t_end - phase;
        let inner = if phase == interval {
            // From a grid time: Δ, 2Δ, …, nΔ before τ_end.
            let n = (self.t_end / interval).floor() as usize;
            if self.t_end - n as f64 * interval > 1e-9 * interval {
                n
            } else {
                n.saturating_sub(1)
            }
        } else if room < -1e-9 * interval {
            0
        } else {
            let j = (room / interval).floor() as usize;
            let last = phase + j as f64 * interval;
            if self.t_end - last > 1e-9 * interval {
                j.saturating_add(1)
            } else {
                j
            }
        };
        OutputTimes::Grid {
            interval,
            phase,
            t_end: self.t_end,
            len: inner.saturating_add(2),
        }
    }
}

/// The output times of a run, non-decreasing, the first 0: a list, or a uniform grid computed
/// one time at a time. Lists convert with `.into()` (`&times`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OutputTimes<'a> {
    /// Given times.
    List(&'a [f64]),
    /// 0, φ, φ + Δ, φ + 2Δ, … and t_end as the last of `len` (see
    /// [`SolveOptions::output_grid_after`]; φ = Δ from the start of a run).
    Grid {
        /// Δ, s.
        interval: f64,
        /// φ, the first time after 0, s.
        phase: f64,
        /// The last time, s.
        t_end: f64,
        /// Number of times.
        len: usize,
    },
}

impl OutputTimes<'_> {
    /// Number of times.
    pub fn len(&self) -> usize {
        match *self {
            OutputTimes::List(t) => t.len(),
            OutputTimes::Grid { len, .. } => len,
        }
    }

    /// Whether there is none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The `k`-th time, s (`k < len()`).
    pub fn at(&self, k: usize) -> f64 {
        match *self {
            OutputTimes::List(t) => t[k],
            OutputTimes::Grid {
                interval,
                phase,
                t_end,
                len,
            } => {
                if k + 1 == len {
                    t_end
                } else if k == 0 {
                    0.0
                } else if phase == interval {
                    k as f64 * interval
                } else {
                    phase + (k - 1) as f64 * interval
                }
            }
        }
    }

    /// The last time, s.
    pub fn last(&self) -> Option<f64> {
        (!self.is_empty()).then(|| self.at(self.len() - 1))
    }

    /// Whether the times are finite and non-decreasing and the first is 0 (a grid: by its
    /// interval and end).
    pub fn check(&self) -> Result<(), String> {
        match self.len() {
            0 => return Err("no output times".into()),
            _ if self.at(0) != 0.0 => {
                return Err(format!(
                    "the first output time must be 0, got {}",
                    self.at(0)
                ))
            }
            _ => {}
        }
        let ordered = match *self {
            OutputTimes::List(t) => {
                t.iter().all(|t| t.is_finite()) && t.windows(2).all(|w| w[1] >= w[0])
            }
            OutputTimes::Grid {
                interval, t_end, ..
            } => interval > 0.0 && interval.is_finite() && t_end >= 0.0 && t_end.is_finite(),
        };
        if ordered {
            Ok(())
        } else {
            Err("output times must be finite and non-decreasing".into())
        }
    }
}

impl<'a> From<&'a [f64]> for OutputTimes<'a> {
    fn from(t: &'a [f64]) -> Self {
        OutputTimes::List(t)
    }
}

impl<'a> From<&'a Vec<f64>> for OutputTimes<'a> {
    fn from(t: &'a Vec<f64>) -> Self {
        OutputTimes::List(t)
    }
}

impl<'a, const N: usize> From<&'a [f64; N]> for OutputTimes<'a> {
    fn from(t: &'a [f64; N]) -> Self {
        OutputTimes::List(t)
    }
}

/// Work done by an integrator.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Counters {
    /// Accepted steps.
    pub steps: usize,
    /// Rejected steps (error test or Newton failures).
    pub rejected_steps: usize,
    /// Of those, Newton (nonlinear solver) convergence failures.
    pub newton_failures: usize,
    /// Residual (right-hand side) evaluations.
    pub residual_evaluations: usize,
    /// Jacobian evaluations.
    pub jacobian_evaluations: usize,
    /// Matrix factorisations.
    pub factorisations: usize,
    /// Newton iterations (implicit methods).
    pub newton_iterations: usize,
    /// DOPRI5: accepted steps whose h·ρ (Hairer's estimate of the step times the dominant
    /// eigenvalue, see [`dopri5`]) exceeded 3.25, i.e. steps held at the boundary of the
    /// method's stability region; 0 for the other methods.
    pub stiff_steps: usize,
    /// DOPRI5: time (s) at which Hairer's stiffness detection first found the problem stiff
    /// (15 stability-limited steps in a row, see [`dopri5`]); `None` if it never did, and for
    /// the other methods. [`dopri5::integrate`] gives it on its own time τ,
    /// [`crate::solve_system_into`] (and so the statistics) at t_start + τ.
    pub stiffness_detected_at: Option<f64>,
}

/// Why and when an integration stopped early.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("integration stopped at t = {time:.6} s: {reason}")]
pub struct StepFailure {
    /// Time reached, s.
    pub time: f64,
    /// What went wrong.
    pub reason: String,
}

/// Receives (t, y) at each output time, in order.
pub type Observer<'a> = dyn FnMut(f64, &[f64]) + 'a;

/// The solution over one accepted step [t₀, t₁], as the integrator's dense output.
pub trait DenseOutput {
    /// Start and end of the step, s.
    fn interval(&self) -> (f64, f64);
    /// Positions and velocities (q, v) at t ∈ [t₀, t₁] into `qv` (length nq + nv).
    fn state_at(&mut self, t: f64, qv: &mut [f64]);
    /// The joint forces λ (length nc, N) at t ∈ [t₀, t₁] into `lambda`: the integrator's own
    /// (the implicit methods' algebraic unknowns, interpolated; RK4's at the step's ends, and
    /// solved for from the interpolated state inside the step).
    fn joint_forces_at(&mut self, t: f64, lambda: &mut [f64]);
    /// True when the steps are short enough beside the motion that extrema are located from
    /// the values at the step ends (RK4 at its stability limit), so that nothing needs to be
    /// evaluated inside a step; false for steps that follow the solution's accuracy.
    fn ends_suffice(&self) -> bool {
        false
    }
    /// DOPRI5: h·ρ of this step, Hairer's estimate of the step times the dominant eigenvalue
    /// ([`dopri5`]); `None` for the other methods.
    fn stability(&self) -> Option<f64> {
        None
    }
    /// The integrator's work up to and including this step (DOPRI5 and the implicit methods;
    /// the implicit methods' residual and Jacobian counts are not in it, see [`auto`]).
    fn work(&self) -> Option<Counters> {
        None
    }
}

/// Receives every accepted step's dense output, in order (for quantities located on the
/// solution between output samples, such as true tension peaks), and says whether to go on.
///
/// `ControlFlow::Break(())` ends the run after this step: the output samples the step covers
/// are still observed, then the integrator returns `Ok` with its counters so far. The caller
/// that asked for the stop knows where it was (the step's [`DenseOutput::interval`]).
pub type StepObserver<'a> = dyn FnMut(&mut dyn DenseOutput) -> ControlFlow<()> + 'a;

/// Runs `options.integrator` on `dae` from its consistent initial state, calling `observe` at
/// each of `output_times` (the first must be 0) and `on_step` after every accepted step, until
/// the last output time or until `on_step` asks to stop. The automatic integrator's switches
/// go into `switches` ([`auto`]; times on the integrator's τ).
pub fn integrate<'t>(
    dae: &TetherDae,
    options: &SolveOptions,
    output_times: impl Into<OutputTimes<'t>>,
    observe: &mut Observer,
    on_step: &mut StepObserver,
    switches: &mut Vec<auto::Switch>,
) -> Result<Counters, (Counters, StepFailure)> {
    let output_times = output_times.into();
    match options.integrator {
        IntegratorKind::Rk4 => {
            let step = options.step.unwrap_or_else(|| rk4::proposed_step(dae));
            rk4::integrate(dae, step, options.max_steps, output_times, observe, on_step)
        }
        IntegratorKind::Dopri5 => dopri5::integrate(dae, options, output_times, observe, on_step),
        IntegratorKind::Auto => {
            auto::integrate(dae, options, output_times, observe, on_step, switches)
        }
        method => implicit::integrate(dae, method, options, output_times, observe, on_step),
    }
}
