//! [`solve_dae`]: scenario in, sampled trajectory and statistics out.

use std::cell::{Cell, RefCell};
use std::ops::ControlFlow;
use std::time::Instant;

use nalgebra::Vector3;

use crate::config::Config;
use crate::control::{built_in, measure, Controller};
use crate::dae::TetherDae;
use crate::events::{EventLocator, SlackEpisodes, TetherEvents};
use crate::extrema::Settling;
pub use crate::extrema::{
    body_distance, target_omega_norm, Extrema, Extremum, EXTREMA_SAMPLES_PER_STEP,
    GOLDEN_SECTION_ITERATIONS,
};
use crate::integrate::auto::Switch;
use crate::integrate::{integrate, Counters, SolveOptions, StepFailure};
use crate::scenario::short;
use crate::system::load::{CommandLog, HeldForce};
use crate::system::{AssemblyError, System, ANCF_COLLAPSE_SLOPE};
use std::sync::Arc;

/// The state and derived quantities at one output time (SI units).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Record {
    /// Time, s.
    pub t: f64,
    /// Target centre of mass, m: inertial frame, or with `[orbit]` the Hill frame of the
    /// reference orbit (x radial, y along-track, z orbit normal; [`Statistics::frame`]).
    pub target_position: [f64; 3],
    /// Target angular velocity, body frame, rad/s.
    pub target_omega: [f64; 3],
    /// |ω| of the target, rad/s.
    pub target_omega_norm: f64,
    /// Chaser centre of mass, m, in the frame of `target_position`.
    pub chaser_position: [f64; 3],
    /// Magnitude of the force the tether exerts on the chaser at its attachment, N: the
    /// spring tension (dumbbell, lumped mass), the joint force |λ| (ANCF).
    pub tension_chaser: f64,
    /// The tether's own axial force at its chaser end, N: the spring tension, or the ANCF
    /// element's N at ξ = 0 (negative where a cable that carries compression is compressed).
    pub axial_force_chaser: f64,
    /// Magnitude of the force each sub-tether exerts on the target at its anchor, N.
    pub sub_tensions: Vec<f64>,
    /// Kinetic energy, J.
    pub kinetic_energy: f64,
    /// Elastic energy of the tether alone, J ([`System::elastic_energy`]).
    pub elastic_energy: f64,
    /// Potential energy of the orbit field, J ([`System::orbit_potential`]; 0 without an
    /// orbit).
    pub orbit_potential_energy: f64,
    /// Kinetic + elastic + orbital potential, J (with an orbit the Jacobi integral).
    pub energy: f64,
    /// Largest joint position residual |Φ|∞, m (0 without joints).
    pub constraint_residual: f64,
    /// Linear momentum, N·s: inertial without an orbit, with `[orbit]` the Hill-frame
    /// (relative) momentum ([`System::momentum`]).
    pub linear_momentum: [f64; 3],
    /// Angular momentum about the origin, N·m·s, in the same frame as `linear_momentum`.
    pub angular_momentum: [f64; 3],
    /// Largest | |q| − 1 | over the bodies' quaternions.
    pub quaternion_norm_error: f64,
    /// The main tether's deployed natural length L(t), m (`tether.length` without a reel).
    pub deployed_length: f64,
    /// The reel's pay-out rate L̇, m/s (> 0 paying out; 0 without a reel).
    pub reel_rate: f64,
    /// The power the reel delivers to the tether, W ([`System::reel_power`]).
    pub reel_power: f64,
    /// The tension the controller aims at, held since its last update, N
    /// ([`crate::control::Command::commanded_tension`]); `None` without one (NaN in
    /// `trajectory.csv`).
    pub commanded_tension: Option<f64>,
    /// |J·ω|, the magnitude of the target's angular momentum about its centre of mass, N·m·s.
    pub target_angular_momentum: f64,
    /// The magnitude of the force a controller holds on the chaser, N (0 without one).
    pub control_force: f64,
    /// The magnitude of the torque a controller holds on the chaser, N·m (0 without one).
    pub control_torque: f64,
}

/// Output samples: the derived records and the full states (q, v) they came from.
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    /// One record per output time.
    pub records: Vec<Record>,
    /// (q, v) per output time.
    pub states: Vec<(Vec<f64>, Vec<f64>)>,
}

/// Statistics of a run.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Statistics {
    /// Integrator name.
    pub integrator: String,
    /// Tether model name.
    pub model: String,
    /// RK4 step used, s (None for the adaptive methods).
    pub step: Option<f64>,
    /// Number of unknowns of the DAE.
    pub unknowns: usize,
    /// Stored entries of the Jacobian pattern.
    pub jacobian_nonzeros: usize,
    /// Work counters.
    #[serde(flatten)]
    pub counters: Counters,
    /// Wall time of the integration, s.
    pub wall_time: f64,
    /// Largest joint residual over the samples, m.
    pub max_constraint_residual: f64,
    /// Largest |E(t) − E(0)| / |E(0)| over the samples.
    pub energy_drift: f64,
    /// Largest quaternion norm error over the samples.
    pub max_quaternion_norm_error: f64,
    /// Time the integrator reached, s: t_end, or where it failed (which can lie after the
    /// last output sample).
    pub t_reached: f64,
    /// Largest chaser-end tension on the solution (located on each step's dense output, not
    /// read from the output samples), N, and when, s.
    pub peak_tension: Extremum,
    /// Smallest chaser-end tension on the solution, N, and when, s.
    pub min_tension: Extremum,
    /// The located slack and taut events of every tether segment and the snap loads after
    /// each re-tensioning of the chaser end ([`crate::events`]).
    pub tether_events: TetherEvents,
    /// The frame of every position written out: `"inertial"`, or `"hill"` with `[orbit]`
    /// (x radial outward, y along-track, z orbit normal, origin at the reference orbit's point).
    pub frame: String,
    /// Smallest chaser–target centre-of-mass distance on the solution (located on each step's
    /// dense output exactly as [`Statistics::min_tension`] is), m, and when, s.
    pub min_distance: Extremum,
    /// Smallest target |ω| on the solution (located on each step's dense output exactly as
    /// [`Statistics::min_tension`] is), rad/s, and when, s.
    pub target_omega_min: Extremum,
    /// Largest target |ω| on the solution, located the same way, rad/s, and when, s.
    pub target_omega_max: Extremum,
    /// The slack episodes of the chaser-end segment, from `tether_events` and the segment's
    /// state at the start ([`SlackEpisodes`]).
    pub chaser_end_slack: SlackEpisodes,
    /// What settling the start found (`[initial] settle`): Newton iterations, the static
    /// residual and the strain range before and after; `None` for a start as placed.
    pub settle: Option<crate::system::settle::Settled>,
    /// The work the reel did on the tether up to `t_reached`, J: ∫ [`System::reel_power`] dt by
    /// 3-point Gauss–Legendre quadrature on each step's dense output (0 without a moving
    /// reel). An undamped run without loads keeps E(t) − E(0) = this work.
    pub reel_work: f64,
    /// The automatic integrator's switches between its methods, in order (empty for the
    /// others).
    pub switches: Vec<Switch>,
    /// The time from which the target's |ω| stays at or below 10 % of its value at the start
    /// until `t_reached`, s: located on the solution ([`crate::extrema::Settling`]); `None`
    /// when |ω| is above it at the end.
    pub target_omega_tenth_time: Option<f64>,
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct Solution {
    /// The samples.
    pub trajectory: Trajectory,
    /// What it cost.
    pub statistics: Statistics,
}

/// Why [`solve_dae`] did not finish.
#[derive(Debug, thiserror::Error)]
pub enum SolveError {
    /// The scenario cannot be assembled into a system.
    #[error(transparent)]
    Assembly(#[from] AssemblyError),
    /// The integrator stopped early; everything up to then is in `partial`.
    #[error("{failure}")]
    Integration {
        /// When and why.
        failure: StepFailure,
        /// The samples and statistics up to the failure.
        partial: Box<Solution>,
    },
}

/// Derived quantities of one state; the joint forces are solved for at (q, v).
pub fn record(system: &System, t: f64, q: &[f64], v: &[f64]) -> Record {
    record_with(system, t, q, v, None)
}

/// Derived quantities of one state with its joint forces λ when they are known (the
/// integrator's), else solved for at (q, v).
pub fn record_with(
    system: &System,
    t: f64,
    q: &[f64],
    v: &[f64],
    lambda: Option<&[f64]>,
) -> Record {
    let frames = system.frames(q, v);
    let target = &frames[1];
    let chaser = &frames[0];
    let ke = system.kinetic_energy(v);
    let elastic = system.elastic_energy(t, q, v);
    let orbital = system.orbit_potential(q, v);
    let (p, h) = system.momentum(q, v);
    let arr = |x: Vector3<f64>| [x.x, x.y, x.z];
    // The magnitude a controller holds in one of the chaser's command logs at t (0 without one).
    let held_norm = |log: fn(&HeldForce) -> &CommandLog<Vector3<f64>>| {
        system
            .held_force
            .as_deref()
            .and_then(|h| log(h).at(t))
            .map_or(0.0, |(_, x)| x.norm())
    };
    let mut probes = vec![system.chaser_tension, system.chaser_axial_force];
    probes.extend_from_slice(&system.sub_tensions);
    let mut tensions = vec![0.0; probes.len()];
    system.tensions(&probes, t, q, v, lambda, &mut tensions);
    Record {
        t,
        target_position: arr(target.r),
        target_omega: arr(target.omega),
        target_omega_norm: target.omega.norm(),
        chaser_position: arr(chaser.r),
        tension_chaser: tensions[0],
        axial_force_chaser: tensions[1],
        sub_tensions: tensions[2..].to_vec(),
        kinetic_energy: ke,
        elastic_energy: elastic,
        orbit_potential_energy: orbital,
        energy: ke + elastic + orbital,
        constraint_residual: system.constraint_violation(q, v).0,
        linear_momentum: arr(p),
        angular_momentum: arr(h),
        quaternion_norm_error: frames
            .iter()
            .map(|f| (f.quat.norm() - 1.0).abs())
            .fold(0.0, f64::max),
        deployed_length: system
            .reel
            .as_ref()
            .map_or(system.main_tether_length, |r| r.deployed_length(t)),
        reel_rate: system.reel.as_ref().map_or(0.0, |r| r.rate(t)),
        reel_power: system.reel_power(t, q, v),
        commanded_tension: system.commanded_tension.at(t).map(|(_, x)| x),
        target_angular_momentum: (system.bodies[1].inertia * target.omega).norm(),
        control_force: held_norm(|h| &h.forces),
        control_torque: held_norm(|h| &h.torques),
    }
}

/// Solves the scenario `config` with `options` (see [`SolveOptions::from_config`]).
///
/// ```
/// use std::path::Path;
/// use tether_dae::{scenario, solve_dae, integrate::SolveOptions};
/// # // Paths are relative to the repository root (rustdoc runs this in lib/).
/// # std::env::set_current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))?;
///
/// let config = scenario::load(Path::new("models/paper-single-tether.toml"))?;
/// let mut options = SolveOptions::from_config(&config);
/// options.t_end = 0.2;
/// let solution = solve_dae(&config, &options)?;
/// let last = solution.trajectory.records.last().unwrap();
/// println!("|ω| = {:.4} rad/s after {} steps", last.target_omega_norm, solution.statistics.counters.steps);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn solve_dae(config: &Config, options: &SolveOptions) -> Result<Solution, SolveError> {
    let system = System::new(config)?;
    solve_system(system, options)
}

/// Solves an assembled system, keeping every output sample in memory.
pub fn solve_system(system: System, options: &SolveOptions) -> Result<Solution, SolveError> {
    let mut trajectory = Trajectory::default();
    let outcome = solve_system_into(system, options, &mut trajectory);
    let solution = Solution {
        trajectory,
        statistics: outcome.statistics,
    };
    match outcome.end {
        // A `Trajectory` never asks to stop.
        End::Completed | End::Stopped => Ok(solution),
        End::Failed(failure) => Err(SolveError::Integration {
            failure,
            partial: Box::new(solution),
        }),
    }
}

/// Where the output samples of a run go, one at a time, as they are computed: the in-memory
/// [`Trajectory`], or a writer that streams them to files (`output::run::RunWriter`), so that
/// memory does not grow with the number of samples.
pub trait Sink {
    /// One output sample: its derived quantities and the state (q, v) they came from.
    /// `Break` ends the run after the current step (e.g. an output that can no longer be
    /// written).
    fn sample(&mut self, record: &Record, q: &[f64], v: &[f64]) -> ControlFlow<()>;

    /// Called after every accepted step, which ended at `t`, s: `Break` ends the run there,
    /// after the samples the step covers (e.g. on an interruption). By default: go on.
    fn step(&mut self, t: f64) -> ControlFlow<()> {
        let _ = t;
        ControlFlow::Continue(())
    }
}

impl Sink for Trajectory {
    fn sample(&mut self, record: &Record, q: &[f64], v: &[f64]) -> ControlFlow<()> {
        self.records.push(record.clone());
        self.states.push((q.to_vec(), v.to_vec()));
        ControlFlow::Continue(())
    }
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum End {
    /// Every output time was reached.
    Completed,
    /// The [`Sink`] asked to stop before the last output time.
    Stopped,
    /// The integrator stopped early: when and why.
    Failed(StepFailure),
}

/// A run whose samples went to a [`Sink`]: how it ended, what it cost, and its first and last
/// samples (for summaries; `None` when no sample was taken).
#[derive(Debug, Clone)]
pub struct Outcome {
    /// How it ended.
    pub end: End,
    /// Work and accuracy statistics up to the end.
    pub statistics: Statistics,
    /// The sample at t = 0.
    pub first: Option<Record>,
    /// The last sample taken.
    pub last: Option<Record>,
    /// The state the run ended in (what `final_state.json` holds): for a completed run the
    /// output sample at t_end; otherwise the state at the end of the last accepted step (on
    /// the integrator's dense output), or the initial state when no step was taken.
    pub final_state: EndState,
}

/// A state (t, q, v) of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct EndState {
    /// Time, s.
    pub t: f64,
    /// Generalised coordinates.
    pub q: Vec<f64>,
    /// Generalised velocities.
    pub v: Vec<f64>,
    /// The reel's deployed natural length at t, m (`None` without a reel): a controlled
    /// reel's length is part of the state ([`crate::control`]).
    pub deployed_length: Option<f64>,
    /// The reel's pay-out rate at t, m/s (`None` without a reel): a controlled reel's held
    /// rate, which the first update after a restart measures with.
    pub reel_rate: Option<f64>,
}

/// The statistics over the output samples, accumulated one sample at a time.
#[derive(Debug, Clone, Copy, Default)]
struct SampleStatistics {
    /// Energy of the first sample, J.
    e0: Option<f64>,
    max_constraint_residual: f64,
    max_energy_change: f64,
    max_quaternion_norm_error: f64,
}

impl SampleStatistics {
    fn add(&mut self, r: &Record) {
        let e0 = *self.e0.get_or_insert(r.energy);
        self.max_constraint_residual = self.max_constraint_residual.max(r.constraint_residual);
        // A NaN energy is kept (f64::max would drop it): the drift of such a run is NaN,
        // never 0.
        let change = (r.energy - e0).abs();
        self.max_energy_change = if change.is_nan() || self.max_energy_change.is_nan() {
            f64::NAN
        } else {
            self.max_energy_change.max(change)
        };
        self.max_quaternion_norm_error =
            self.max_quaternion_norm_error.max(r.quaternion_norm_error);
    }

    /// Largest |E(t) − E(0)| / |E(0)|.
    fn energy_drift(&self) -> f64 {
        self.max_energy_change / self.e0.unwrap_or(0.0).abs().max(f64::MIN_POSITIVE)
    }
}

/// Largest error |‖q‖ − 1| of a body's quaternion a run may reach: beyond it the rotation is
/// not resolved (e.g. an assembly spinning at 1e6 rad/s reached 0.034 and "completed"); the
/// norm stabilisation keeps an accurate run below 1e-12 (tests/dynamics.rs).
pub const QUATERNION_NORM_LIMIT: f64 = 1e-2;

/// Which of the run's invariants the sample `r` breaks, if any: a finite energy (NaN means a
/// non-finite value in the state or a body at a singularity of the gravity field) and the
/// quaternion norms within [`QUATERNION_NORM_LIMIT`].
fn broken_invariant(r: &Record) -> Option<String> {
    let t = crate::scenario::short(r.t);
    if !r.energy.is_finite() {
        Some(format!(
            "the energy is {} at t = {t} s: the state holds a non-finite value or a body sits at a singularity of the gravity field",
            r.energy
        ))
    } else if r.quaternion_norm_error.is_nan() || r.quaternion_norm_error > QUATERNION_NORM_LIMIT {
        Some(format!(
            "a body's quaternion norm is off by {:.3e} at t = {t} s, more than {QUATERNION_NORM_LIMIT:e}: the rotation is not resolved (the integration is unstable, or the spin too fast for the step or tolerance)",
            r.quaternion_norm_error
        ))
    } else {
        None
    }
}

/// One controller update at time t (s; τ on the integrator's clock) in state (q, v): measure,
/// command, hold the command on the reel within its bounds for the next period.
fn control_update(
    system: &System,
    controller: &mut dyn Controller,
    t: f64,
    tau: f64,
    q: &[f64],
    v: &[f64],
) -> Result<(), StepFailure> {
    let fail = |reason: String| StepFailure { time: tau, reason };
    let measurement = measure(system, t, q, v);
    let command = controller.update(&measurement).map_err(|e| {
        fail(format!(
            "{} failed at t = {:.6} s: {e}",
            controller.name(),
            t
        ))
    })?;
    if let Some(rate) = command.reel_rate {
        if !rate.is_finite() {
            return Err(fail(format!(
                "{} commanded a reel rate of {rate} m/s at t = {t:.6} s",
                controller.name(),
            )));
        }
        let Some(reel) = &system.reel else {
            return Err(fail(format!(
                "{} commanded a reel rate, but the system has no [reel]",
                controller.name()
            )));
        };
        if !reel.payout.is_empty() {
            return Err(fail(format!(
                "{} commanded a reel rate, but the reel follows its [[reel.payout]] schedules (remove them to command the reel)",
                controller.name()
            )));
        }
        let (low, high) = reel.rate_bounds(t, controller.period());
        reel.command(t, rate.clamp(low, high));
    }
    // The held force and torque on the chaser: (command, what, unit, its log).
    let held = system.held_force.as_deref();
    let vectors = [
        (command.chaser_force, "force", "N", held.map(|h| &h.forces)),
        (
            command.chaser_torque,
            "torque",
            "N·m",
            held.map(|h| &h.torques),
        ),
    ];
    for (value, what, unit, log) in vectors {
        let Some(v) = value else { continue };
        if !v.iter().all(|x| x.is_finite()) {
            return Err(fail(format!(
                "{} commanded a chaser {what} of [{}, {}, {}] {unit} at t = {t:.6} s",
                controller.name(),
                v.x,
                v.y,
                v.z
            )));
        }
        if let Some(log) = log {
            log.push(t, v);
        }
    }
    if let Some(tension) = command.commanded_tension {
        system.commanded_tension.push(t, tension);
    }
    Ok(())
}

/// The 3-point Gauss–Legendre rule on [−1, 1] (abscissa, weight) that integrates the reel's
/// power over each step (exact for polynomials of degree 5).
const REEL_WORK_RULE: [(f64, f64); 3] = [
    (-0.774_596_669_241_483_4, 5.0 / 9.0),
    (0.0, 8.0 / 9.0),
    (0.774_596_669_241_483_4, 5.0 / 9.0),
];

/// Why a run stops at a collapsed ANCF node ([`System::collapsed_node`]).
fn collapse_reason(tether: usize, node: usize, slope: f64) -> String {
    let which = match tether {
        0 => "the main tether".to_string(),
        k => format!("sub-tether {k}"),
    };
    format!(
        "ANCF node {node} of {which} has |r'| = {slope:.4} < {ANCF_COLLAPSE_SLOPE}: the cable there is squeezed to less than {:.0} % of its natural length (a tension-only cable pushed end-on, whose buckled shape its elements and bending stiffness cannot follow); its curvature term (∝ |r'|⁻³) is near-singular and the motion from here is not physical, whatever the step or tolerance",
        100.0 * ANCF_COLLAPSE_SLOPE
    )
}

/// Solves an assembled system, handing each output sample to `sink` as soon as it is computed
/// and asking it after every step whether to go on. Nothing of the samples is kept here but
/// the running statistics and the first and last record.
pub fn solve_system_into(system: System, options: &SolveOptions, sink: &mut dyn Sink) -> Outcome {
    let mut controller = system.control.as_ref().map(|c| built_in(c, &system));
    solve_system_controlled(system, options, sink, controller.as_deref_mut())
}

/// As [`solve_system_into`] with `controller` updated every period from the run's start
/// ([`crate::control`]) instead of the scenario's own: its commands drive the reel and a force
/// on the chaser. A controller's error, a command that is not finite, or a reel rate commanded
/// without a `[reel]` or beside its pay-out schedules fails the run at that update with the
/// controller's name and the reason.
pub fn solve_system_controlled(
    system: System,
    options: &SolveOptions,
    sink: &mut dyn Sink,
    mut controller: Option<&mut (dyn Controller + 'static)>,
) -> Outcome {
    let mut system = system;
    if let (Some(reel), true) = (system.reel.as_mut(), controller.is_some()) {
        reel.controlled = true;
    }
    if controller.is_some() && system.held_force.is_none() {
        let held = Arc::new(HeldForce::default());
        system.loads.push(held.clone());
        system.held_force = Some(held);
    }
    let mut dae = TetherDae::new(system);
    dae.control_period = controller.as_ref().map(|c| c.period());
    // The integrator runs on τ = t − t_start from τ = 0; the DAE evaluates its loads at
    // t_start + τ.
    let t_start = options.t_start;
    dae.time_origin = t_start;
    let local = SolveOptions {
        t_start: 0.0,
        t_end: options.t_end - t_start,
        ..options.clone()
    };
    let options = &local;
    let times = options.output_grid_after(t_start);
    let (nq, nv) = (dae.layout.nq, dae.layout.nv);
    let start = Instant::now();
    let (q0, v0) = dae.system.initial_state();
    let mut extrema = Extrema::new(&dae.system, dae.system.chaser_tension, t_start, &q0, &v0);
    let mut distance = Extrema::body_distance(&dae.system, &q0);
    let mut omega = Extrema::target_omega(&dae.system, &q0, &v0);
    let mut omega_tenth = Settling::target_omega(&dae.system, 0.1, &q0, &v0);
    let mut events = EventLocator::new(&dae.system, t_start, &q0, &v0);
    let chaser_end = events.chaser_end();
    let mut sample_statistics = SampleStatistics::default();
    let (mut first, mut last) = (None, None);
    let mut samples = 0;
    let mut t_step = 0.0;
    // (q, v) of the last sample and at the end of the last step.
    let mut sample_state = [q0.clone(), v0.clone()].concat();
    let mut step_state = sample_state.clone();
    let mut stepped = false;
    // Both callbacks hand over to the sink; they never run at the same time. A sample's
    // request to stop (it cannot write) is honoured at the end of the next step.
    let sink = RefCell::new(sink);
    let stop = Cell::new(false);
    let mut collapse = None;
    let moving_reel = dae.system.reel.as_ref().is_some_and(|r| !r.is_locked());
    let reel_limit = dae.reel_limit(options.t_end);
    let tau_end = options.t_end;
    let mut reel_work = 0.0;
    let mut reel_state = vec![0.0; nq + nv];
    // The controller's first update, at the start; the next at τ = period.
    let mut updates = 0usize;
    let mut control_failure = None;
    if let Some(c) = controller.as_deref_mut() {
        if let Some(reel) = &dae.system.reel {
            reel.forget_commands_from(t_start);
        }
        if let Some(held) = &dae.system.held_force {
            held.forces.keep_until(t_start);
            held.torques.keep_until(t_start);
        }
        dae.system.commanded_tension.keep_until(t_start);
        control_failure = control_update(&dae.system, c, t_start, 0.0, &q0, &v0).err();
        updates = 1;
    }
    // The first sample that breaks the run's own invariants (an energy that is not finite, a
    // quaternion norm off by more than QUATERNION_NORM_LIMIT): the run fails there.
    let broken: RefCell<Option<StepFailure>> = RefCell::new(None);
    let mut switches = Vec::new();
    let result = {
        let layout = dae.layout;
        let mut observe = |t: f64, y: &[f64]| {
            let t = t_start + t;
            let (q, v) = (&y[..nq], &y[nq..nq + nv]);
            sample_state.copy_from_slice(&y[..nq + nv]);
            let lambda = layout.constrained.then(|| &y[layout.lambda()..]);
            let r = record_with(&dae.system, t, q, v, lambda);
            sample_statistics.add(&r);
            if broken.borrow().is_none() {
                if let Some(reason) = broken_invariant(&r) {
                    *broken.borrow_mut() = Some(StepFailure {
                        time: t - t_start,
                        reason,
                    });
                    stop.set(true);
                }
            }
            if sink.borrow_mut().sample(&r, q, v).is_break() {
                stop.set(true);
            }
            samples += 1;
            if first.is_none() {
                first = Some(r.clone());
            }
            last = Some(r);
        };
        let system = &dae.system;
        integrate(
            &dae,
            options,
            times,
            &mut observe,
            &mut |dense| {
                extrema.step(system, dense);
                distance.step(system, dense);
                omega.step(system, dense);
                omega_tenth.step(system, dense);
                events.step(system, dense);
                t_step = dense.interval().1;
                dense.state_at(t_step, &mut step_state);
                stepped = true;
                if moving_reel {
                    // The last RK4 step may pass t_end: its work counts up to t_end only.
                    let (t0, t1) = dense.interval();
                    let t1 = t1.min(tau_end);
                    for (x, w) in REEL_WORK_RULE {
                        let t = 0.5 * (t0 + t1) + 0.5 * (t1 - t0) * x;
                        dense.state_at(t, &mut reel_state);
                        let (q, v) = reel_state.split_at(nq);
                        reel_work +=
                            0.5 * (t1 - t0) * w * system.reel_power(t_start + t, q, &v[..nv]);
                    }
                }
                if let Some(c) = controller.as_deref_mut() {
                    let period = c.period();
                    let next = updates as f64 * period;
                    // None at the run's end: the next run (a restart from the end state) makes it.
                    if t_step >= next - 1e-9 * period && next < tau_end - 1e-9 * period {
                        let (q, v) = step_state.split_at(nq);
                        if let Err(f) = control_update(system, c, t_start + next, next, q, &v[..nv])
                        {
                            control_failure = Some(f);
                            return ControlFlow::Break(());
                        }
                        updates += 1;
                    }
                }
                if control_failure.is_some() {
                    return ControlFlow::Break(());
                }
                if let Some((limit, why)) = reel_limit {
                    if t_start + t_step >= limit * (1.0 - 1e-12) {
                        collapse = Some(StepFailure {
                            time: t_step,
                            reason: format!(
                                "{why} at t = {} s (deployed length {} m); the run stops there",
                                short(limit),
                                short(
                                    system
                                        .reel
                                        .as_ref()
                                        .map_or(0.0, |r| r.deployed_length(limit))
                                )
                            ),
                        });
                        return ControlFlow::Break(());
                    }
                }
                if let Some((tether, node, slope)) = system.collapsed_node(&step_state[..nq]) {
                    collapse = Some(StepFailure {
                        time: t_step,
                        reason: collapse_reason(tether, node, slope),
                    });
                    return ControlFlow::Break(());
                }
                let flow = sink.borrow_mut().step(t_start + t_step);
                if stop.get() {
                    ControlFlow::Break(())
                } else {
                    flow
                }
            },
            &mut switches,
        )
    };
    let wall_time = start.elapsed().as_secs_f64();
    let (mut counters, failure) = match result {
        Ok(c) => (c, None),
        Err((c, f)) => (c, Some(f)),
    };
    counters.stiffness_detected_at = counters.stiffness_detected_at.map(|t| t_start + t);
    // A collapsed node stops the run from the step observer: it is the reason, not the
    // integrator's report of the stop.
    let end = match broken
        .into_inner()
        .or(control_failure)
        .or(collapse)
        .or(failure)
    {
        Some(f) => End::Failed(StepFailure {
            time: t_start + f.time,
            ..f
        }),
        None if samples == times.len() => End::Completed,
        None => End::Stopped,
    };
    let final_state = match (&end, stepped) {
        (End::Completed, _) | (_, false) => (last.as_ref().map_or(t_start, |r| r.t), sample_state),
        _ => (t_start + t_step, step_state),
    };
    let final_state = EndState {
        t: final_state.0,
        q: final_state.1[..nq].to_vec(),
        v: final_state.1[nq..].to_vec(),
        deployed_length: dae
            .system
            .reel
            .as_ref()
            .map(|r| r.deployed_length(final_state.0)),
        reel_rate: dae.system.reel.as_ref().map(|r| r.rate(final_state.0)),
    };
    // The integrator's time, not the last sample's: a failure between samples says where.
    let t_reached = match &end {
        End::Completed => t_start + options.t_end,
        End::Stopped => t_start + t_step,
        End::Failed(f) => f.time,
    };
    let tether_events = events.finish().shifted(t_start);
    let chaser_end_slack = SlackEpisodes::of(&tether_events.events, chaser_end, t_start, t_reached);
    let statistics = Statistics {
        integrator: options.integrator.name().to_string(),
        model: dae.system.model.name().to_string(),
        step: match options.integrator {
            crate::config::IntegratorKind::Rk4 => Some(
                options
                    .step
                    .unwrap_or_else(|| crate::integrate::rk4::proposed_step(&dae)),
            ),
            _ => None,
        },
        unknowns: dae.n(),
        jacobian_nonzeros: dae.pattern().nnz(),
        counters,
        wall_time,
        max_constraint_residual: sample_statistics.max_constraint_residual,
        energy_drift: sample_statistics.energy_drift(),
        max_quaternion_norm_error: sample_statistics.max_quaternion_norm_error,
        t_reached,
        peak_tension: extrema.max().later(t_start),
        min_tension: extrema.min().later(t_start),
        tether_events,
        frame: if dae.system.orbit.is_some() {
            "hill"
        } else {
            "inertial"
        }
        .to_string(),
        min_distance: distance.min().later(t_start),
        target_omega_min: omega.min().later(t_start),
        target_omega_max: omega.max().later(t_start),
        chaser_end_slack,
        settle: dae.system.settled.clone(),
        reel_work,
        switches: switches
            .into_iter()
            .map(|s| Switch {
                time: t_start + s.time,
                ..s
            })
            .collect(),
        target_omega_tenth_time: omega_tenth.since().map(|t| t_start + t),
    };
    Outcome {
        end,
        statistics,
        first,
        last,
        final_state,
    }
}
