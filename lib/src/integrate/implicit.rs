//! The implicit integrators: diffsol's variable-order BDF (order capped by
//! [`SolveOptions::max_order`]), ESDIRK34, TR-BDF2, and Kennedy & Carpenter's ESDIRK4(3)6L\[2\]SA
//! and ESDIRK5(4)7L\[2\]SA ([`super::tableaus`]) on the DAE M_y ẏ = F(y) of [`TetherDae`], with
//! its analytic sparse Jacobian and a sparse LU (faer). diffsol is the vendored 0.19.0 with the
//! patch that `vendor/README.md` describes.
//!
//! # The adapter
//!
//! diffsol's equation traits are implemented directly on a thin wrapper around `&TetherDae`
//! (no closures): the right-hand side F is a `NonLinearOp` whose `jacobian_sparsity()` is the
//! DAE's recorded [`Pattern`] (structural, so entries that are
//! zero right now, such as a slack segment, are kept) and whose `jacobian_inplace()` runs the
//! assembly straight into the value array of diffsol's `FaerSparseMat` — no allocation, no
//! probing. The mass is a `LinearOp` with its own pattern, `gemv_inplace` (y = M·x + β·y) over
//! its entries and a `matrix_inplace` that copies the stored values (diffsol's default would
//! build it column by column with n products). The initial condition is the DAE's consistent
//! y₀; there is no root function and no output function. After every accepted step the
//! solver's interpolant is handed to the caller as a [`DenseOutput`] (true tension peaks).
//!
//! # Tolerances and the algebraic unknowns
//!
//! diffsol's error norm is the root mean square over all unknowns of e_i / (atol_i + rtol·|y_i|)
//! (`squared_norm` in diffsol-la). Two weightings ([`crate::config::ErrorNorm`]):
//! - `state` (default): diffsol's formula with the per-kind atol of
//!   [`tolerances::absolute_tolerances`] (which follow rtol unless the scenario sets them).
//!   Measured on the taut Kevlar case (50 elements): the norm is dominated by the axial (x)
//!   components of the tether's node velocities and slope rates, whose weights are set by the
//!   atol term (atol_velocity, and atol_velocity / l_e for slope rates), not by rtol·|y|: with a
//!   fixed atol, tightening rtol barely changes the step (the stall of ESDIRK34 reported in
//!   issue 8), and the steps follow the tether's axial waves (element-level waves in the first
//!   0.02 s, the 47–480 Hz tether modes later), which also carry the tension peaks.
//! - `motion`: rtol × [`tolerances::motion_scales`] with diffsol's rtol 0 (no |y| term: the
//!   weights do not depend on where the origin is). Steps follow the bodies and the 10.9 Hz
//!   system mode (20–30× longer steps on the taut Kevlar case), the tether's axial waves are
//!   damped, the peaks they carry come out 1–5 % low.
//!
//! The algebraic unknowns (a, λ) are left out of the local error test (weight 0, vendored
//! diffsol's `error_atol`, as IDA's suppressalg) and weighted in the Newton convergence test:
//! the accelerations at `atol_velocity · algebraic_rate` (per unit of the velocity they drive),
//! the joint forces that times the lightest body mass, with [`ImplicitTuning::algebraic_rate`]
//! the tethered system's fundamental axial rate ω₁ by default. With weight zero they still
//! count in the mean, so the effective error tolerance on (q, v) is looser by
//! √(n / n_differential) ≈ 1.25 for the ANCF models.
//!
//! # Which method
//!
//! The work–precision measurements are in docs/performance.md, from
//! `compare-integrators`. In short: on a lightly damped stiff tether (Kevlar) BDF needs
//! `max_order = 2` (orders 3–5 are not A-stable next to the imaginary axis, where the almost
//! undamped axial modes lie, and the error test then holds h at ~3e-5 s); the L-stable ESDIRKs
//! damp what they do not resolve; on the paper's soft tether BDF is the fastest.
//!
//! # diffsol details this adapter works around
//!
//! - Without algebraic unknowns but with a non-identity mass (the dumbbell and lumped-mass
//!   models, mass diag(I, M)) diffsol initialises ẏ₀ to F(y₀) instead of M⁻¹F(y₀). ESDIRK34 and
//!   TR-BDF2 use ẏ₀ as their explicit first stage and BDF as its first predictor, so the adapter
//!   replaces it by the true derivative (the DAE's mass solve) and recomputes the initial step.
//! - `max_number_timesteps` defaults to 5,000; it is set from [`SolveOptions::max_steps`].
//! - The default minimum step is machine epsilon in absolute terms, which lets a failing run
//!   grind on steps that no longer advance t; it is raised to the resolution of t.
//! - diffsol's consistent-initialisation solve builds the algebraic columns of its Jacobian by
//!   colouring, through `jac_mul_inplace`; each product here assembles the whole Jacobian, so
//!   the initialisation costs ~13 Jacobian evaluations (counted in
//!   [`Counters::jacobian_evaluations`]); the steps themselves use `jacobian_inplace` only.
//! - `FaerSparseLU` panics (instead of returning an error) when faer's factorisation fails,
//!   which happens only for a *structurally* singular matrix (a numerically zero pivot gives
//!   inf/NaN and a Newton failure instead). M − c·J is structurally non-singular for every
//!   model the scenarios can build (the joint rows couple a and λ through G), so this is not
//!   reachable from a scenario file; the solve still runs under `catch_unwind`, and such a
//!   panic comes back as a [`StepFailure`] with the time reached and everything observed so far
//!   kept (a unit test factors the singular mass to check this). A panic raised by the caller's
//!   own observer is passed on unchanged.

use std::cell::{Cell, RefCell};
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};

use diffsol::error::DiffsolError;
use diffsol::op::OpStatistics;
use diffsol::vector::VectorCommon;
use diffsol::{
    ConstantOp, FaerContext, FaerSparseMat, FaerVec, LinearOp, Matrix, NonLinearOp,
    NonLinearOpJacobian, OdeBuilder, OdeEquations, OdeEquationsRef, OdeSolverMethod,
    OdeSolverOptions, OdeSolverProblem, OdeSolverState, OdeSolverStopReason, Op, Tableau,
    UnitCallable, Vector,
};
use faer::sparse::{SparseColMat, SymbolicSparseColMat};

use super::reduced_lu::{LayoutGuard, ReducedLu};
use super::tolerances;
use super::{
    Counters, DenseOutput, Observer, OutputTimes, SolveOptions, StepFailure, StepObserver,
};
use crate::config::IntegratorKind;
use crate::dae::{Pattern, TetherDae};

type Mat = FaerSparseMat<f64>;
type Vec64 = FaerVec<f64>;
/// The Newton systems' linear solver: the position and velocity rows eliminated, the reduced
/// (a, λ) system factored by faer's sparse LU ([`super::reduced_lu`]); diffsol's
/// `FaerSparseLU` on the full matrix without joints, for the consistent-initialisation solve,
/// and with [`ImplicitTuning::reduced_lu`] off.
type Lu = ReducedLu;

/// Solver settings beyond [`SolveOptions`], with the values [`integrate`] uses by default.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImplicitTuning {
    /// Rate (1/s) that turns the velocity tolerance into the Newton-test tolerance on the
    /// accelerations (and, times the lightest body mass, on the joint forces), see
    /// [`tolerances::absolute_tolerances`]; the local error test leaves them out whatever this is.
    /// `f64::INFINITY` leaves them out of the Newton test too (the behaviour before the vendored
    /// `error_atol`). [`ImplicitTuning::for_dae`] (what [`integrate`] uses) sets the fundamental
    /// axial rate ω₁; `Default` keeps ∞.
    ///
    /// Measured (`tests/implicit.rs`, `newton_weights_of_the_joint_forces_measurement`: taut
    /// Kevlar start, 10 elements, 0.5 s, rtol 1e-6, against RK4 at h/4): weighting them at ω₁
    /// instead of ∞ leaves the joint-force error where it is (0.7–1 % of max |λ| for BDF,
    /// ESDIRK34, TR-BDF2, 0.3 % for ESDIRK436: the axial waves in λ the L-stable methods damp;
    /// 3.4e-4 → 1.6e-4 for ESDIRK547), cuts the bodies' errors 1–20× (ESDIRK34 3.1e-7 → 8.3e-8 m,
    /// 1.4e-6 → 1.6e-7 rad/s; ESDIRK547 1.9e-9 → 9.7e-11 m) and costs 60–70 % more Newton
    /// iterations.
    pub algebraic_rate: f64,
    /// Newton iterations per nonlinear solve (diffsol default 10, kept: 4 changed nothing
    /// measurable).
    pub max_newton_iterations: usize,
    /// Steps between refreshes of the Newton matrix M − c·J with the same J. Default 50
    /// (diffsol's 20). A Newton convergence failure refreshes it anyway, so a longer interval
    /// only saves factorisations: on the Kevlar case (BDF, 1 s) 50/100 instead of 20/50 cut
    /// factorisations 1,949 → 907, Jacobians 477 → 229 and wall time by 28%; on the paper
    /// single and sub-tether ANCF cases by 2% and 8%; ESDIRK34 and TR-BDF2 were unchanged.
    pub update_jacobian_after_steps: usize,
    /// Steps between evaluations of J = ∂F/∂y. Default 100 (diffsol's 50), see above.
    pub update_rhs_jacobian_after_steps: usize,
    /// Relative step change |h/h_J − 1| that refreshes M − c·J (diffsol default 0.3, kept).
    pub threshold_to_update_jacobian: f64,
    /// ESDIRKs and TR-BDF2: after an accepted step whose implicit stages took more than this
    /// many Newton iterations each on average, J is evaluated again at the new state (the
    /// vendored diffsol's `sdirk_jacobian_refresh_iterations`). `None` (the `Default`): never
    /// for that reason. [`ImplicitTuning::for_method`] sets [`JACOBIAN_REFRESH_ITERATIONS`] for
    /// the ESDIRKs.
    pub jacobian_refresh_iterations: Option<f64>,
    /// With `jacobian_refresh_iterations`: the least number of steps since J was last
    /// evaluated before a slow step evaluates it again (default 0).
    pub jacobian_refresh_min_steps: usize,
    /// ESDIRKs and TR-BDF2: when a stage after the first implicit one fails to converge,
    /// evaluate J at the state of the stage before it and solve the stage again, once (the
    /// vendored diffsol's `sdirk_stage_jacobian_refresh`): a Jacobian that follows the rotation
    /// within a step. Off by default; [`ImplicitTuning::for_method`] turns it on for the ESDIRKs
    /// (with [`JACOBIAN_REFRESH_RATE`] and the extrapolated predictor, see there). Measured
    /// alone (the rate refresh and the predictor off) on the
    /// taut Kevlar case with the `motion` norm over 20 s (`examples/newton_refresh.rs`):
    /// ESDIRK547 at rtol 1e-6 2,330 → 1,081 steps (2,942 → 699 rejected), 3.81 → 1.40 s, the
    /// target's |ω| at 20 s 7.6e-5 rad/s from the reference instead of 1.1e-5 (the motion norm
    /// lets the longer steps err more); ESDIRK436 at 1e-8 3.25 → 2.60 s. With the `state` norm,
    /// where stages rarely fail, it changes almost nothing (33,901 → 33,895 residuals over 2 s).
    pub stage_jacobian_refresh: bool,
    /// ESDIRKs and TR-BDF2: the Newton contraction rate of a stage above which J is evaluated
    /// again, at that stage's state for the stages after it, or at the new state after the
    /// step (the vendored diffsol's `sdirk_jacobian_refresh_rate`; the rate is the mean
    /// contraction of the stage's Newton updates, 0 for a stage converged in one iteration).
    /// `None` (the `Default`): never for that reason. [`ImplicitTuning::for_method`] sets
    /// [`JACOBIAN_REFRESH_RATE`] for the ESDIRKs.
    pub jacobian_refresh_rate: Option<f64>,
    /// The Newton convergence tolerance, in the weighted RMS norm of the Newton test (diffsol's
    /// `nonlinear_solver_tolerance`, default 0.2, kept). Measured on the settled damped Kevlar
    /// case (ESDIRK547, rtol 1e-5, 20 s, a Jacobian at every step with the stage retry,
    /// `examples/newton_refresh.rs` with `NTOL`): 0.05 and 0.02 make the stages fail to
    /// converge (2,379 and 3,073 Newton failures, 1,969 and 2,384 steps, against 32 and 778 at
    /// 0.2); 0.5 takes 1,022 steps at 15.0 residuals per step against 778 at 21.9.
    pub newton_tolerance: f64,
    /// ESDIRKs and TR-BDF2: start each stage's Newton iteration from the vendored diffsol's
    /// `sdirk_extrapolated_predictor` (the first implicit stage from the derivatives at both
    /// ends of the last step, the later ones by quadratic extrapolation through well separated
    /// earlier stages) instead of the linear extrapolation through the two stages before it.
    pub extrapolated_predictor: bool,
    /// Solve the Newton systems with the position and velocity rows eliminated
    /// ([`super::reduced_lu`]; default true). Off: diffsol's `FaerSparseLU` on the full matrix.
    /// Both solve the same systems to round-off; the reduced solve is the faster (measured on
    /// the taut Kevlar case, see the module docs of [`super::reduced_lu`]).
    pub reduced_lu: bool,
}

/// Newton iterations per implicit stage, on average over an accepted ESDIRK step, above which
/// J is evaluated again at the new state ([`ImplicitTuning::jacobian_refresh_iterations`]).
///
/// With a fresh J a stage converges in about 2 iterations; diffsol's modified Newton keeps J
/// for up to `update_rhs_jacobian_after_steps` steps, and on a rotating stiff tether J then
/// lags the rotation and a stage takes 2.5–4. Measured with the final settings (this limit and
/// [`JACOBIAN_REFRESH_MIN_STEPS`]) against the refresh off, in one process each (`cargo run
/// --release --example newton_refresh -- FILE T RTOL METHOD`; residual evaluations, Jacobians,
/// wall time): taut Kevlar case over 2 s at rtol 1e-6, ESDIRK547 42,643 → 33,901, 41 → 65,
/// 1.96 → 1.56 s; ESDIRK436 23,678 → 15,427, 1.31 → 0.71 s; ESDIRK34 15,704 → 12,065, 0.73 →
/// 0.57 s. Tumbling Kevlar case over 1 s, ESDIRK547: at rtol 1e-6 133,033 → 117,522, 2.50 →
/// 2.23 s; at 1e-7 216,250 → 194,320, 4.06 → 3.63 s. The paper's single tether over 5 s,
/// ESDIRK547: 29,004 → 21,796, 0.37 → 0.28 s. The paper's sub-tether case over 2 s, ESDIRK547,
/// is the one that loses: 93,880 → 98,149 residuals, 1.93 → 2.03 s (its steps are set by
/// ~600 slack/taut switches per second, not by the rotation).
/// Not for TR-BDF2 (same command, with `2.5 10` against `none 10`): on the tumbling case over
/// 1 s it took 806 Jacobians instead of 502 and 2.74 s instead of 1.91 s, on the taut case over
/// 2 s 1.12 s instead of 1.29 s; a loss where the snaps are, so it stays off there.
pub const JACOBIAN_REFRESH_ITERATIONS: f64 = 2.5;

/// Least number of steps since J was evaluated before a slow step evaluates it again
/// ([`ImplicitTuning::jacobian_refresh_min_steps`] of [`ImplicitTuning::for_method`]). Where
/// the stages converge slowly because the state jumps (the tumbling case's snaps) rather than
/// turns, a fresh J does not help for long: there (ESDIRK547, rtol 1e-7, 1 s) the refresh alone
/// took 3,589 Jacobians instead of 902, at 10 steps 964, for the same wall time (3.54–3.73 s);
/// on the taut case 10 changes nothing (65 Jacobians, 33,901 residuals).
pub const JACOBIAN_REFRESH_MIN_STEPS: usize = 10;

/// Newton contraction rate of an ESDIRK stage above which J is evaluated again
/// ([`ImplicitTuning::jacobian_refresh_rate`] of [`ImplicitTuning::for_method`], which also
/// turns on the stage retry and the extrapolated predictor for the ESDIRKs).
///
/// On a rotating stiff tether the axial stiffness turns with the assembly, and a Jacobian from
/// the step's start lags the later stages; how slowly a stage's modified Newton iteration
/// contracts measures that lag directly, whatever the step. The predictor matters as much:
/// upstream's first implicit stage starts from `h·y'_n`, an error of order h² in the stage
/// that a taut tether (axial stiffness ≈ 10⁵ times its geometric stiffness) turns into a
/// Newton failure once the step grows. Measured with `examples/newton_refresh.rs` (ESDIRK547;
/// steps, rejected, residuals, Jacobians): on the settled damped Kevlar case (rtol 1e-5, 20 s)
/// the iteration refresh alone 1,163 / 1,322 / 26,087 / 1,034; with the stage retry, this rate
/// and the predictor 525 / 0 / 9,470 / 1,463 (rate 0.05: 680 / 1 / 11,212 / 2,031; 0.1: 969 /
/// 2 / 15,415 / 1,111; 0.15: 589 / 8 / 12,126 / 1,062); a Jacobian at every step with the
/// stage retry and upstream's predictor 778 / 32 / 17,062 / 928. On the undamped case (rtol
/// 1e-6, 2 s) 2,777 / 8 / 33,901 / 65 against 2,789 / 7 / 34,571 / 50: the stages there
/// contract fast and the refresh rarely fires. The step counts move by up to 2× between
/// neighbouring settings (the embedded error estimate carries the stages' Newton errors), so
/// no setting is tuned finer than this.
pub const JACOBIAN_REFRESH_RATE: f64 = 0.07;

impl ImplicitTuning {
    /// The settings [`integrate`] uses for `dae`: the defaults, with the algebraic unknowns'
    /// Newton weights at the rate of the tethered system's fundamental axial mode
    /// ([`crate::system::System::fundamental_rate`]).
    pub fn for_dae(dae: &TetherDae) -> ImplicitTuning {
        ImplicitTuning {
            algebraic_rate: dae.system.fundamental_rate(),
            ..ImplicitTuning::default()
        }
    }

    /// [`ImplicitTuning::for_dae`] with the Jacobian refresh on slow Newton convergence for the
    /// ESDIRKs ([`JACOBIAN_REFRESH_ITERATIONS`], [`JACOBIAN_REFRESH_MIN_STEPS`]): what
    /// [`integrate`] uses for `method`.
    pub fn for_method(dae: &TetherDae, method: IntegratorKind) -> ImplicitTuning {
        let esdirk = matches!(
            method,
            IntegratorKind::Esdirk34 | IntegratorKind::Esdirk436 | IntegratorKind::Esdirk547
        );
        ImplicitTuning {
            jacobian_refresh_iterations: esdirk.then_some(JACOBIAN_REFRESH_ITERATIONS),
            jacobian_refresh_min_steps: JACOBIAN_REFRESH_MIN_STEPS,
            jacobian_refresh_rate: esdirk.then_some(JACOBIAN_REFRESH_RATE),
            stage_jacobian_refresh: esdirk,
            extrapolated_predictor: esdirk,
            ..ImplicitTuning::for_dae(dae)
        }
    }
}

impl Default for ImplicitTuning {
    fn default() -> Self {
        ImplicitTuning {
            algebraic_rate: f64::INFINITY,
            max_newton_iterations: 10,
            update_jacobian_after_steps: 50,
            update_rhs_jacobian_after_steps: 100,
            threshold_to_update_jacobian: 0.3,
            jacobian_refresh_iterations: None,
            jacobian_refresh_min_steps: 0,
            stage_jacobian_refresh: false,
            jacobian_refresh_rate: None,
            newton_tolerance: 0.2,
            extrapolated_predictor: false,
            reduced_lu: true,
        }
    }
}

/// Integrates `dae` from its consistent initial state with `method` (BDF, ESDIRK34 or
/// TR-BDF2), calling `observe(t, y)` at each of `output_times` (non-decreasing, the first 0) as
/// soon as the solver has passed it, with the default [`ImplicitTuning`], and `on_step` after
/// every accepted step (which can end the run there, see [`StepObserver`]).
///
/// Every failure — a diffsol error (too many steps, Newton failures, error-test failures, step
/// too small), invalid options, or a panic inside the solver — comes back as
/// `Err((counters so far, StepFailure { time reached, reason }))`; the samples observed before it
/// stay with the caller.
pub fn integrate<'t>(
    dae: &TetherDae,
    method: IntegratorKind,
    options: &SolveOptions,
    output_times: impl Into<OutputTimes<'t>>,
    observe: &mut Observer,
    on_step: &mut StepObserver,
) -> Result<Counters, (Counters, StepFailure)> {
    integrate_tuned(
        dae,
        method,
        options,
        &ImplicitTuning::for_method(dae, method),
        output_times,
        observe,
        on_step,
    )
}

/// [`integrate`] with explicit solver settings.
pub fn integrate_tuned<'t>(
    dae: &TetherDae,
    method: IntegratorKind,
    options: &SolveOptions,
    tuning: &ImplicitTuning,
    output_times: impl Into<OutputTimes<'t>>,
    observe: &mut Observer,
    on_step: &mut StepObserver,
) -> Result<Counters, (Counters, StepFailure)> {
    let output_times = output_times.into();
    let fail = |time: f64, reason: String| (Counters::default(), StepFailure { time, reason });
    check_inputs(method, options, tuning, &output_times).map_err(|r| fail(0.0, r))?;
    // Every linear solver diffsol sets up during this run learns the layout from this guard.
    let _layout = LayoutGuard::new(tuning.reduced_lu.then_some(dae.layout));
    let equations = Equations::new(dae).map_err(|r| fail(0.0, r))?;
    let problem =
        build_problem(equations, options, tuning, &output_times).map_err(|e| fail(0.0, e))?;
    let equations = &problem.eqn;

    let mut progress = Progress::default();
    let result = guarded(&mut progress, |progress| {
        run_method(
            &problem,
            dae,
            method,
            &output_times,
            observe,
            on_step,
            progress,
        )
    });
    let mut counters = progress.solver;
    equations.add_counts(&mut counters);
    let result = result.map_err(|reason| StepFailure {
        time: progress.t,
        reason,
    });
    match result {
        Ok(()) if equations.pattern_mismatch.get() => Err((
            counters,
            StepFailure {
                time: progress.t,
                reason: "diffsol's Jacobian storage does not hold the DAE's pattern".into(),
            },
        )),
        Ok(()) => Ok(counters),
        Err(f) => Err((counters, f)),
    }
}

/// The Jacobian and mass matrices as diffsol holds them, at the state reached after `steps`
/// BDF steps (0: the initial state), as (row, column, value) in diffsol's storage order, with
/// that state. For checking the adapter: these are the matrices the Newton iteration is built
/// from.
#[derive(Debug, Clone)]
pub struct DiffsolMatrices {
    /// Time of the state, s.
    pub t: f64,
    /// The state.
    pub y: Vec<f64>,
    /// The solver's time derivative of the state (at step 0: the initial derivative the methods
    /// start from, M_y·ẏ = F(y) on the differential rows).
    pub dy: Vec<f64>,
    /// ∂F/∂y as assembled by diffsol through the adapter.
    pub jacobian: Vec<(usize, usize, f64)>,
    /// The mass matrix as assembled by diffsol through the adapter.
    pub mass: Vec<(usize, usize, f64)>,
}

/// See [`DiffsolMatrices`].
pub fn diffsol_matrices(
    dae: &TetherDae,
    options: &SolveOptions,
    steps: usize,
) -> Result<DiffsolMatrices, StepFailure> {
    let fail = |time: f64, reason: String| StepFailure { time, reason };
    let _layout = LayoutGuard::new(Some(dae.layout));
    let equations = Equations::new(dae).map_err(|r| fail(0.0, r))?;
    let times = [0.0, options.t_end];
    let problem = build_problem(
        equations,
        options,
        &ImplicitTuning::default(),
        &(&times).into(),
    )
    .map_err(|e| fail(0.0, e))?;
    let state =
        consistent_state(dae, &problem, problem.bdf_state::<Lu>()).map_err(|e| fail(0.0, e))?;
    let mut solver = problem
        .bdf_solver::<Lu>(state)
        .map_err(|e| fail(0.0, e.to_string()))?;
    solver
        .set_stop_time(options.t_end)
        .map_err(|e| fail(0.0, e.to_string()))?;
    for _ in 0..steps {
        match solver.step() {
            Ok(OdeSolverStopReason::TstopReached) => break,
            Ok(_) => {}
            Err(e) => return Err(fail(solver.state().t, e.to_string())),
        }
    }
    let t = solver.state().t;
    let y = slice(solver.state().y).to_vec();
    let dy = slice(solver.state().dy).to_vec();
    let triplets = |m: &Mat| {
        let (idx, val) = m.triplet_iter();
        idx.zip(val)
            .map(|((i, j), v)| (i, j, v))
            .collect::<Vec<_>>()
    };
    let jacobian = solver
        .jacobian()
        .map(|m| triplets(&m))
        .ok_or_else(|| fail(t, "no Jacobian".into()))?;
    let mass = solver
        .mass()
        .map(|m| triplets(&m))
        .ok_or_else(|| fail(t, "no mass".into()))?;
    Ok(DiffsolMatrices {
        t,
        y,
        dy,
        jacobian,
        mass,
    })
}

fn check_inputs(
    method: IntegratorKind,
    options: &SolveOptions,
    tuning: &ImplicitTuning,
    times: &OutputTimes,
) -> Result<(), String> {
    if let IntegratorKind::Rk4 | IntegratorKind::Dopri5 | IntegratorKind::Auto = method {
        return Err(format!(
            "{} is not an implicit method (use integrate::{})",
            method.name(),
            method.name()
        ));
    }
    options.check_tolerances()?;
    if tuning.algebraic_rate.is_nan() || tuning.algebraic_rate <= 0.0 {
        return Err(format!(
            "algebraic_rate must be positive, got {}",
            tuning.algebraic_rate
        ));
    }
    if tuning.max_newton_iterations == 0 {
        return Err("max_newton_iterations must be at least 1".into());
    }
    if let Some(k) = tuning
        .jacobian_refresh_iterations
        .filter(|k| !(*k >= 1.0 && k.is_finite()))
    {
        return Err(format!(
            "jacobian_refresh_iterations must be at least 1 and finite, got {k}"
        ));
    }
    times.check()
}

fn build_problem<'d>(
    equations: Equations<'d>,
    options: &SolveOptions,
    tuning: &ImplicitTuning,
    times: &OutputTimes,
) -> Result<OdeSolverProblem<Equations<'d>>, String> {
    let dae = equations.dae;
    // The local error test leaves the algebraic unknowns out (weight 0, as IDA's suppressalg);
    // the Newton test weighs them with `atol` (vendored diffsol's `error_atol`, vendor/README.md).
    // (With the motion norm the algebraic rate plays no part: both are rtol × scale, rtol 0.)
    let (atol, rtol) = tolerances::error_weights(dae, options, tuning.algebraic_rate);
    let (mut error_atol, _) = tolerances::error_weights(dae, options, f64::INFINITY);
    for (i, e) in error_atol.iter_mut().enumerate() {
        if dae.is_algebraic(i) {
            *e = f64::INFINITY;
        }
    }
    let mut problem = OdeBuilder::<Mat>::new()
        .rtol(rtol)
        .atol(atol)
        .build_from_eqn(equations)
        .map_err(|e| e.to_string())?;
    problem.error_atol = Some(Vec64::from_slice(&error_atol, FaerContext::default()));
    let t_end = times.last().unwrap_or(0.0);
    problem.ode_options = OdeSolverOptions {
        max_number_timesteps: options.max_steps,
        max_nonlinear_solver_iterations: tuning.max_newton_iterations,
        // t carries ~16 digits: a step below 100 ulp of t_end can no longer advance it reliably.
        min_timestep: (100.0 * f64::EPSILON * t_end.abs()).max(1e-14),
        update_jacobian_after_steps: tuning.update_jacobian_after_steps,
        update_rhs_jacobian_after_steps: tuning.update_rhs_jacobian_after_steps,
        threshold_to_update_jacobian: tuning.threshold_to_update_jacobian,
        bdf_max_order: options.max_order,
        sdirk_jacobian_refresh_iterations: tuning.jacobian_refresh_iterations,
        sdirk_jacobian_refresh_min_steps: tuning.jacobian_refresh_min_steps,
        sdirk_stage_jacobian_refresh: tuning.stage_jacobian_refresh,
        sdirk_jacobian_refresh_rate: tuning.jacobian_refresh_rate,
        nonlinear_solver_tolerance: tuning.newton_tolerance,
        sdirk_extrapolated_predictor: tuning.extrapolated_predictor,
        ..OdeSolverOptions::default()
    };
    Ok(problem)
}

/// Solver statistics and time reached, kept outside the unwinding closure.
#[derive(Default)]
struct Progress {
    solver: Counters,
    t: f64,
    /// Whether control is in the caller's observer (whose panics are the caller's own and are
    /// passed on unchanged).
    in_observer: bool,
}

impl Progress {
    fn observe(&mut self, observe: &mut Observer, t: f64, y: &[f64]) {
        self.set_in_observer(true);
        observe(t, y);
        self.set_in_observer(false);
    }

    /// Control passes to the caller (whose panics print as usual) or back to the solver
    /// (whose panics become errors, so the panic hook stays quiet).
    fn set_in_observer(&mut self, yes: bool) {
        self.in_observer = yes;
        QUIET_PANICS.with(|q| q.set(!yes));
    }
}

thread_local! {
    /// Whether a panic on this thread is raised inside the solver, where [`guarded`] turns it
    /// into an error message: the panic hook then prints nothing (the error says it all).
    static QUIET_PANICS: Cell<bool> = const { Cell::new(false) };
}

/// Wraps the process's panic hook once so that it stays silent for panics [`guarded`]
/// reports as errors, and prints everything else as before.
fn quiet_solver_panics() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET_PANICS.with(Cell::get) {
                previous(info);
            }
        }));
    });
}

/// Runs `f`, turning a panic raised outside the caller's observer into an error message.
fn guarded(
    progress: &mut Progress,
    f: impl FnOnce(&mut Progress) -> Result<(), String>,
) -> Result<(), String> {
    quiet_solver_panics();
    QUIET_PANICS.with(|q| q.set(true));
    let outcome = catch_unwind(AssertUnwindSafe(|| f(progress)));
    QUIET_PANICS.with(|q| q.set(false));
    match outcome {
        Ok(result) => result,
        Err(payload) if progress.in_observer => resume_unwind(payload),
        Err(payload) => Err(format!("the solver panicked: {}", panic_message(&payload))),
    }
}

fn run_method<'d>(
    problem: &OdeSolverProblem<Equations<'d>>,
    dae: &TetherDae,
    method: IntegratorKind,
    times: &OutputTimes,
    observe: &mut Observer,
    on_step: &mut StepObserver,
    progress: &mut Progress,
) -> Result<(), String> {
    match method {
        IntegratorKind::Bdf => {
            let state = consistent_state(dae, problem, problem.bdf_state::<Lu>())?;
            let solver = problem.bdf_solver::<Lu>(state).map_err(|e| e.to_string())?;
            drive(solver, dae, times, observe, on_step, progress)
        }
        IntegratorKind::Esdirk34
        | IntegratorKind::TrBdf2
        | IntegratorKind::Esdirk436
        | IntegratorKind::Esdirk547 => {
            let tableau = match method {
                IntegratorKind::Esdirk34 => Tableau::esdirk34(),
                IntegratorKind::TrBdf2 => Tableau::tr_bdf2(),
                IntegratorKind::Esdirk436 => super::tableaus::esdirk436l2sa(),
                _ => super::tableaus::esdirk547l2sa(),
            };
            let state = consistent_state(
                dae,
                problem,
                problem.rk_state_and_consistent::<Lu>(&tableau),
            )?;
            let solver = problem
                .sdirk_solver::<Lu, _>(state, tableau)
                .map_err(|e| e.to_string())?;
            drive(solver, dae, times, observe, on_step, progress)
        }
        IntegratorKind::Rk4 | IntegratorKind::Dopri5 | IntegratorKind::Auto => {
            Err(format!("{} is not an implicit method", method.name()))
        }
    }
}

/// Replaces diffsol's ẏ₀ = F(y₀) by M⁻¹F(y₀) when the mass is non-singular and not the
/// identity (no algebraic unknowns), and recomputes the initial step from it.
fn consistent_state<'d, S: OdeSolverState<Vec64>>(
    dae: &TetherDae,
    problem: &OdeSolverProblem<Equations<'d>>,
    state: Result<S, DiffsolError>,
) -> Result<S, String> {
    let mut state = state.map_err(|e| format!("initial state: {e}"))?;
    if !dae.layout.constrained {
        let l = dae.layout;
        {
            let s = state.as_mut();
            let y = slice(s.y).to_vec();
            let t0 = *s.t;
            let dy = slice_mut(s.dy);
            dae.residual(t0, &y, dy);
            dae.system.mass_solve(&mut dy[l.v()..l.v() + l.nv]);
        }
        state.set_step_size(problem.h0, &problem.atol, problem.rtol, &problem.eqn, 1);
    }
    Ok(state)
}

/// Steps to the last output time, observing each output time as soon as it is passed.
fn drive<'a, Eqn, S>(
    mut solver: S,
    dae: &TetherDae,
    times: &OutputTimes,
    observe: &mut Observer,
    on_step: &mut StepObserver,
    progress: &mut Progress,
) -> Result<(), String>
where
    Eqn: OdeEquations<T = f64, V = Vec64, M = Mat, C = FaerContext> + 'a,
    S: OdeSolverMethod<'a, Eqn>,
{
    let t_end = times.at(times.len() - 1);
    let mut next = 0;
    let y0 = slice(solver.state().y).to_vec();
    while next < times.len() && times.at(next) <= 0.0 {
        progress.observe(observe, times.at(next), &y0);
        next += 1;
    }
    if next == times.len() {
        return Ok(());
    }
    let mut y = Vec64::zeros(y0.len(), FaerContext::default());
    // The loads' breakpoints, then t_end: each a stop the solver lands on, so that no step
    // passes over a burn between two of its evaluations.
    let mut stops = dae
        .breakpoints(t_end)
        .into_iter()
        .chain(std::iter::once(t_end));
    let mut stop = stops.next().unwrap_or(t_end);
    solver.set_stop_time(stop).map_err(|e| e.to_string())?;
    let mut dense_buffer = Vec64::zeros(y0.len(), FaerContext::default());
    let nqv = dae.layout.n_differential();
    loop {
        let t0 = progress.t;
        let reason = solver.step();
        progress.t = solver.state().t;
        progress.solver = solver_counters(solver.get_statistics());
        let reason = reason.map_err(describe)?;
        if dae.layout.constrained {
            let (q, v) = dae.positions_velocities(slice(solver.state().y));
            let (phi, _) = dae.system.constraint_violation(q, v);
            let limit = dae.system.joint_drift_limit();
            if phi > limit || phi.is_nan() {
                return Err(format!(
                    "the joint residual grew to {phi:.3e} m (limit {limit:.3e} m, 1 % of the larger body's half-diagonal): the solution is not accurate; tighten rtol"
                ));
            }
        }
        progress.set_in_observer(true);
        let flow = on_step(&mut SolverDense {
            solver: &solver,
            t0,
            t1: progress.t,
            buffer: &mut dense_buffer,
            n: nqv,
            lambda: if dae.layout.constrained {
                dae.layout.lambda()
            } else {
                dae.layout.n()
            },
            work: progress.solver,
            _eqn: std::marker::PhantomData,
        });
        progress.set_in_observer(false);
        while next < times.len() && times.at(next) <= progress.t {
            solver
                .interpolate_inplace(times.at(next), &mut y)
                .map_err(|e| e.to_string())?;
            progress.observe(observe, times.at(next), slice(&y));
            next += 1;
        }
        let at_stop = matches!(reason, OdeSolverStopReason::TstopReached);
        if at_stop && dae.control_period.is_some() {
            // A controller may have changed its command at this stop (the step observer ran):
            // the solver starts again from here, with a and λ consistent with the new command
            // and ẏ from it (BDF from order 1, the ESDIRKs' first stage from the new ẏ).
            restart_at_stop(&mut solver, dae)?;
        }
        if flow.is_break() || (at_stop && stop >= t_end) || next == times.len() {
            return Ok(());
        }
        if at_stop {
            stop = stops.next().unwrap_or(t_end);
            solver.set_stop_time(stop).map_err(|e| e.to_string())?;
        }
    }
}

/// Sets the solver's state at its stop time τ to (q, v) with consistent a and λ and
/// ẏ = F(τ, y) (M⁻¹F on the velocities without joints), as [`consistent_state`] does at the
/// start: diffsol reinitialises on the next step.
fn restart_at_stop<'a, Eqn, S>(solver: &mut S, dae: &TetherDae) -> Result<(), String>
where
    Eqn: OdeEquations<T = f64, V = Vec64, M = Mat, C = FaerContext> + 'a,
    S: OdeSolverMethod<'a, Eqn>,
{
    let l = dae.layout;
    let s = solver.state_mut();
    let tau = *s.t;
    let y = {
        let y = slice(s.y);
        let (q, v) = dae.positions_velocities(y);
        dae.state_at(tau, q, v)?
    };
    slice_mut(s.y).copy_from_slice(&y);
    let dy = slice_mut(s.dy);
    let mut f = vec![0.0; y.len()];
    dae.residual(tau, &y, &mut f);
    if l.constrained {
        dy[..l.n_differential()].copy_from_slice(&f[..l.n_differential()]);
    } else {
        dy.copy_from_slice(&f);
        dae.system.mass_solve(&mut dy[l.v()..l.v() + l.nv]);
    }
    Ok(())
}

/// A diffsol solver's interpolant over its last step.
struct SolverDense<'s, 'a, Eqn, S> {
    solver: &'s S,
    t0: f64,
    t1: f64,
    buffer: &'s mut Vec64,
    n: usize,
    /// Offset of λ in y (y's length when there are no joints).
    lambda: usize,
    /// diffsol's counters after the step ([`solver_counters`]).
    work: Counters,
    _eqn: std::marker::PhantomData<&'a Eqn>,
}

impl<'a, Eqn, S> SolverDense<'_, 'a, Eqn, S>
where
    Eqn: OdeEquations<T = f64, V = Vec64, M = Mat, C = FaerContext> + 'a,
    S: OdeSolverMethod<'a, Eqn>,
{
    fn interpolate(&mut self, t: f64) -> &[f64] {
        let t = t.clamp(self.t0, self.t1);
        if self.solver.interpolate_inplace(t, self.buffer).is_err() {
            // Only a time outside the step can fail, and t is clamped into it.
            self.buffer.copy_from(self.solver.state().y);
        }
        slice(self.buffer)
    }
}

impl<'a, Eqn, S> DenseOutput for SolverDense<'_, 'a, Eqn, S>
where
    Eqn: OdeEquations<T = f64, V = Vec64, M = Mat, C = FaerContext> + 'a,
    S: OdeSolverMethod<'a, Eqn>,
{
    fn interval(&self) -> (f64, f64) {
        (self.t0, self.t1)
    }

    fn work(&self) -> Option<Counters> {
        Some(self.work)
    }

    fn state_at(&mut self, t: f64, qv: &mut [f64]) {
        let n = self.n;
        qv.copy_from_slice(&self.interpolate(t)[..n]);
    }

    fn joint_forces_at(&mut self, t: f64, lambda: &mut [f64]) {
        let at = self.lambda;
        lambda.copy_from_slice(&self.interpolate(t)[at..]);
    }
}

fn describe(e: DiffsolError) -> String {
    use diffsol::error::OdeSolverError as E;
    match &e {
        DiffsolError::OdeSolverError(E::TooManyTimesteps { num_steps, .. }) => {
            format!("reached the maximum number of steps ({num_steps}); raise solver.max_steps")
        }
        DiffsolError::OdeSolverError(E::TooManyNonlinearSolverFailures {
            num_failures, ..
        }) => {
            format!("Newton iteration failed to converge {num_failures} times in one step")
        }
        DiffsolError::OdeSolverError(E::TooManyErrorTestFailures { num_failures, .. }) => {
            format!("the local error test failed {num_failures} times in a row")
        }
        DiffsolError::OdeSolverError(E::StepSizeTooSmall { .. }) => {
            "the step size fell below the resolution of t".into()
        }
        _ => e.to_string(),
    }
}

fn solver_counters(s: &diffsol::ode_solver::OdeSolverStatistics) -> Counters {
    Counters {
        steps: s.number_of_steps,
        rejected_steps: s.number_of_error_test_failures + s.number_of_nonlinear_solver_fails,
        newton_failures: s.number_of_nonlinear_solver_fails,
        factorisations: s.number_of_linear_solver_setups,
        newton_iterations: s.number_of_nonlinear_solver_iterations,
        ..Counters::default()
    }
}

fn panic_message(payload: &Box<dyn std::any::Any + Send>) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "(no message)".into()
    }
}

fn slice(v: &Vec64) -> &[f64] {
    v.inner()
        .col(0)
        .try_as_col_major()
        .expect("an owned faer column is contiguous")
        .as_slice()
}

fn slice_mut(v: &mut Vec64) -> &mut [f64] {
    v.inner_mut()
        .col_mut(0)
        .try_as_col_major_mut()
        .expect("an owned faer column is contiguous")
        .as_slice_mut()
}

fn symbolic(p: &Pattern) -> Result<SymbolicSparseColMat<usize>, String> {
    SymbolicSparseColMat::try_new_from_indices(
        p.nrows,
        p.ncols,
        &p.entries()
            .map(|(r, c)| faer::sparse::Pair::new(r, c))
            .collect::<Vec<_>>(),
    )
    .map(|(s, _)| s)
    .map_err(|e| format!("sparsity pattern: {e:?}"))
}

/// Whether faer's matrix stores exactly the pattern `p` (same order).
fn same_pattern(m: &SparseColMat<usize, f64>, p: &Pattern) -> bool {
    m.nrows() == p.nrows
        && m.ncols() == p.ncols
        && m.symbolic().col_ptr() == &p.col_ptr[..]
        && m.symbolic().row_idx() == &p.row_idx[..]
}

/// Copies values stored in the order of `p` into `m`, whose pattern must contain `p`'s;
/// entries of `m` outside `p` are zeroed. Returns false if an entry of `p` is missing from `m`.
#[allow(clippy::needless_range_loop)] // CSC walks read clearest with indices
fn scatter(p: &Pattern, values: &[f64], m: &mut SparseColMat<usize, f64>) -> bool {
    if m.ncols() != p.ncols || m.nrows() != p.nrows {
        return false;
    }
    let col_ptr: Vec<usize> = m.symbolic().col_ptr().to_vec();
    let rows: Vec<usize> = m.symbolic().row_idx().to_vec();
    let dst = m.val_mut();
    let mut ok = true;
    for c in 0..p.ncols {
        let mut k = col_ptr[c];
        for s in p.col_ptr[c]..p.col_ptr[c + 1] {
            while k < col_ptr[c + 1] && rows[k] < p.row_idx[s] {
                dst[k] = 0.0;
                k += 1;
            }
            if k < col_ptr[c + 1] && rows[k] == p.row_idx[s] {
                dst[k] = values[s];
                k += 1;
            } else {
                ok = false;
            }
        }
        while k < col_ptr[c + 1] {
            dst[k] = 0.0;
            k += 1;
        }
    }
    ok
}

/// The DAE in diffsol's terms.
struct Equations<'d> {
    dae: &'d TetherDae,
    ctx: FaerContext,
    jacobian_sparsity: SymbolicSparseColMat<usize>,
    mass_pattern: Pattern,
    mass_sparsity: SymbolicSparseColMat<usize>,
    mass_values: Vec<f64>,
    y0: Vec<f64>,
    /// Jacobian values for `jac_mul_inplace` (allocated once).
    scratch: RefCell<Vec<f64>>,
    residuals: Cell<usize>,
    jacobians: Cell<usize>,
    jac_muls: Cell<usize>,
    pattern_mismatch: Cell<bool>,
}

impl<'d> Equations<'d> {
    fn new(dae: &'d TetherDae) -> Result<Self, String> {
        let n = dae.n();
        let writes: Vec<(usize, usize)> = dae.mass().iter().map(|&(i, j, _)| (i, j)).collect();
        let mass_pattern = Pattern::build(n, n, &writes);
        let mut mass_values = vec![0.0; mass_pattern.nnz()];
        for (k, &(_, _, v)) in dae.mass().iter().enumerate() {
            mass_values[mass_pattern.slots[k]] += v;
        }
        Ok(Equations {
            dae,
            ctx: FaerContext::default(),
            jacobian_sparsity: symbolic(dae.pattern())?,
            mass_sparsity: symbolic(&mass_pattern)?,
            mass_pattern,
            mass_values,
            y0: dae
                .initial_state()
                .map_err(|e| format!("initial state: {e}"))?,
            scratch: RefCell::new(vec![0.0; dae.pattern().nnz()]),
            residuals: Cell::new(0),
            jacobians: Cell::new(0),
            jac_muls: Cell::new(0),
            pattern_mismatch: Cell::new(false),
        })
    }

    fn add_counts(&self, c: &mut Counters) {
        c.residual_evaluations += self.residuals.get();
        // A Jacobian-vector product evaluates the whole Jacobian, so it counts as one.
        c.jacobian_evaluations += self.jacobians.get() + self.jac_muls.get();
    }
}

impl Op for Equations<'_> {
    type T = f64;
    type V = Vec64;
    type M = Mat;
    type C = FaerContext;
    fn context(&self) -> &FaerContext {
        &self.ctx
    }
    fn nstates(&self) -> usize {
        self.dae.n()
    }
    fn nout(&self) -> usize {
        self.dae.n()
    }
    fn nparams(&self) -> usize {
        0
    }
    fn statistics(&self) -> OpStatistics {
        Rhs { eq: self }.statistics()
    }
}

/// F(y).
struct Rhs<'a, 'd> {
    eq: &'a Equations<'d>,
}
/// M_y.
struct Mass<'a, 'd> {
    eq: &'a Equations<'d>,
}
/// y₀.
struct Init<'a, 'd> {
    eq: &'a Equations<'d>,
}

macro_rules! square_op {
    ($t:ident) => {
        impl Op for $t<'_, '_> {
            type T = f64;
            type V = Vec64;
            type M = Mat;
            type C = FaerContext;
            fn context(&self) -> &FaerContext {
                &self.eq.ctx
            }
            fn nstates(&self) -> usize {
                self.eq.dae.n()
            }
            fn nout(&self) -> usize {
                self.eq.dae.n()
            }
            fn nparams(&self) -> usize {
                0
            }
            fn statistics(&self) -> OpStatistics {
                OpStatistics {
                    number_of_calls: self.eq.residuals.get(),
                    number_of_jac_muls: self.eq.jac_muls.get(),
                    number_of_matrix_evals: self.eq.jacobians.get(),
                    number_of_jac_adj_muls: 0,
                }
            }
        }
    };
}
square_op!(Rhs);
square_op!(Mass);
square_op!(Init);

impl NonLinearOp for Rhs<'_, '_> {
    fn call_inplace(&self, x: &Vec64, t: f64, y: &mut Vec64) {
        self.eq.residuals.set(self.eq.residuals.get() + 1);
        self.eq.dae.residual(t, slice(x), slice_mut(y));
    }
}

impl NonLinearOpJacobian for Rhs<'_, '_> {
    #[allow(clippy::needless_range_loop)] // CSC walk
    fn jac_mul_inplace(&self, x: &Vec64, t: f64, v: &Vec64, y: &mut Vec64) {
        self.eq.jac_muls.set(self.eq.jac_muls.get() + 1);
        let p = self.eq.dae.pattern();
        let mut values = self.eq.scratch.borrow_mut();
        self.eq.dae.jacobian_values(t, slice(x), &mut values);
        let (v, y) = (slice(v), slice_mut(y));
        y.iter_mut().for_each(|yi| *yi = 0.0);
        for c in 0..p.ncols {
            for k in p.col_ptr[c]..p.col_ptr[c + 1] {
                y[p.row_idx[k]] += values[k] * v[c];
            }
        }
    }

    fn jacobian_inplace(&self, x: &Vec64, t: f64, y: &mut Mat) {
        self.eq.jacobians.set(self.eq.jacobians.get() + 1);
        let p = self.eq.dae.pattern();
        let x = slice(x);
        for m in y.inner_mut().iter_mut() {
            if same_pattern(m, p) {
                // diffsol built this matrix from our sparsity: assemble straight into it.
                self.eq.dae.jacobian_values(t, x, m.val_mut());
            } else {
                let mut values = self.eq.scratch.borrow_mut();
                self.eq.dae.jacobian_values(t, x, &mut values);
                if !scatter(p, &values, m) {
                    self.eq.pattern_mismatch.set(true);
                }
            }
        }
    }

    fn jacobian_sparsity(&self) -> Option<SymbolicSparseColMat<usize>> {
        Some(self.eq.jacobian_sparsity.clone())
    }
}

impl LinearOp for Mass<'_, '_> {
    fn gemv_inplace(&self, x: &Vec64, _t: f64, beta: f64, y: &mut Vec64) {
        let (x, y) = (slice(x), slice_mut(y));
        if beta == 0.0 {
            y.iter_mut().for_each(|yi| *yi = 0.0);
        } else if beta != 1.0 {
            y.iter_mut().for_each(|yi| *yi *= beta);
        }
        for &(i, j, m) in self.eq.dae.mass() {
            y[i] += m * x[j];
        }
    }

    fn matrix_inplace(&self, _t: f64, y: &mut Mat) {
        let p = &self.eq.mass_pattern;
        for m in y.inner_mut().iter_mut() {
            if same_pattern(m, p) {
                m.val_mut().copy_from_slice(&self.eq.mass_values);
            } else if !scatter(p, &self.eq.mass_values, m) {
                self.eq.pattern_mismatch.set(true);
            }
        }
    }

    fn sparsity(&self) -> Option<SymbolicSparseColMat<usize>> {
        Some(self.eq.mass_sparsity.clone())
    }
}

impl ConstantOp for Init<'_, '_> {
    fn call_inplace(&self, _t: f64, y: &mut Vec64) {
        slice_mut(y).copy_from_slice(&self.eq.y0);
    }
}

impl<'a, 'd> OdeEquationsRef<'a> for Equations<'d> {
    type Mass = Mass<'a, 'd>;
    type Rhs = Rhs<'a, 'd>;
    type Root = UnitCallable<Mat>;
    type Init = Init<'a, 'd>;
    type Out = UnitCallable<Mat>;
    type Reset = UnitCallable<Mat>;
}

impl<'d> OdeEquations for Equations<'d> {
    fn rhs(&self) -> Rhs<'_, 'd> {
        Rhs { eq: self }
    }
    fn mass(&self) -> Option<Mass<'_, 'd>> {
        Some(Mass { eq: self })
    }
    fn init(&self) -> Init<'_, 'd> {
        Init { eq: self }
    }
    fn set_params(&mut self, _p: &Vec64) {}
    fn get_params(&self, _p: &mut Vec64) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffsol::LinearSolver;
    use std::ops::ControlFlow;

    fn lumped_and_ancf() -> Vec<TetherDae> {
        let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .join("models/paper-single-tether.toml");
        ["ancf", "lumped-mass"]
            .iter()
            .map(|model| {
                let ov = crate::scenario::Overrides {
                    model: Some(model.to_string()),
                    ancf_elements: Some(2),
                    lumped_points: Some(3),
                    ..Default::default()
                };
                let config = crate::scenario::load_with(&path, &ov).unwrap();
                TetherDae::from_config(&config).unwrap()
            })
            .collect()
    }

    /// F(y) = M_y·y: a right-hand side whose Jacobian is the (singular, with joints) mass.
    struct MassAsRhs<'a, 'd>(Mass<'a, 'd>);

    impl Op for MassAsRhs<'_, '_> {
        type T = f64;
        type V = Vec64;
        type M = Mat;
        type C = FaerContext;
        fn context(&self) -> &FaerContext {
            self.0.context()
        }
        fn nstates(&self) -> usize {
            self.0.nstates()
        }
        fn nout(&self) -> usize {
            self.0.nout()
        }
        fn nparams(&self) -> usize {
            0
        }
    }
    impl NonLinearOp for MassAsRhs<'_, '_> {
        fn call_inplace(&self, x: &Vec64, t: f64, y: &mut Vec64) {
            self.0.gemv_inplace(x, t, 0.0, y);
        }
    }
    impl NonLinearOpJacobian for MassAsRhs<'_, '_> {
        fn jac_mul_inplace(&self, _x: &Vec64, t: f64, v: &Vec64, y: &mut Vec64) {
            self.0.gemv_inplace(v, t, 0.0, y);
        }
        fn jacobian_inplace(&self, _x: &Vec64, t: f64, y: &mut Mat) {
            self.0.matrix_inplace(t, y);
        }
        fn jacobian_sparsity(&self) -> Option<SymbolicSparseColMat<usize>> {
            self.0.sparsity()
        }
    }

    #[test]
    fn faer_sparse_lu_panics_on_a_structurally_singular_matrix_and_the_guard_reports_it() {
        // The constrained DAE's mass has empty rows for a and λ: structurally singular. faer's
        // sparse LU returns SymbolicSingular, which FaerSparseLU turns into a panic.
        let dae = &lumped_and_ancf()[0];
        assert!(dae.layout.constrained);
        let eq = Equations::new(dae).unwrap();
        let op = MassAsRhs(Mass { eq: &eq });
        let y = Vec64::from_slice(&eq.y0, FaerContext::default());
        let mut progress = Progress::default();
        let result = guarded(&mut progress, |_| {
            let mut lu = Lu::default();
            lu.set_problem(&op);
            lu.set_linearisation(&op, &y, 0.0);
            Ok(())
        });
        let message = result.expect_err("the factorisation of a singular matrix must not succeed");
        assert!(
            message.contains("panicked") && message.contains("factorise"),
            "{message}"
        );
    }

    #[test]
    fn a_panic_in_the_callers_observer_is_passed_on() {
        let dae = &lumped_and_ancf()[1];
        let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .join("models/paper-single-tether.toml");
        let config = crate::scenario::load_with(&path, &Default::default()).unwrap();
        let mut options = SolveOptions::from_config(&config);
        options.t_end = 0.01;
        options.output_interval = 0.005;
        let times = options.output_times();
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            integrate(
                dae,
                IntegratorKind::Bdf,
                &options,
                &times,
                &mut |t, _| {
                    if t > 0.0 {
                        panic!("observer says stop");
                    }
                },
                &mut |_| ControlFlow::Continue(()),
            )
        }));
        let payload = outcome.expect_err("the observer's panic must reach the caller");
        assert_eq!(panic_message(&payload), "observer says stop");
    }

    #[test]
    fn the_initial_derivative_solves_the_mass_system_without_joints() {
        // diffsol would start the lumped-mass model from ẏ₀ = F(y₀); the adapter gives M⁻¹F.
        let dae = &lumped_and_ancf()[1];
        assert!(!dae.layout.constrained);
        let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .join("models/paper-single-tether.toml");
        let config = crate::scenario::load_with(&path, &Default::default()).unwrap();
        let options = SolveOptions::from_config(&config);
        let m = diffsol_matrices(dae, &options, 0).unwrap();
        let mut f = vec![0.0; dae.n()];
        dae.residual(0.0, &m.y, &mut f);
        let mut mdy = vec![0.0; dae.n()];
        for &(i, j, v) in dae.mass() {
            mdy[i] += v * m.dy[j];
        }
        let scale = f.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        assert!(scale > 0.0, "the tether starts stretched: F(y₀) ≠ 0");
        for i in 0..dae.n() {
            assert!(
                (mdy[i] - f[i]).abs() <= 1e-12 * scale,
                "row {i}: M·ẏ₀ = {} but F = {}",
                mdy[i],
                f[i]
            );
        }
        // and it differs from F itself (the masses are not 1 kg), so the check has teeth.
        assert!((0..dae.n()).any(|i| (m.dy[i] - f[i]).abs() > 1e-6 * scale));
    }
}
