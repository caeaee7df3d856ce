//! [`solve_dae`]: scenario in, sampled trajectory and statistics out.

use std::time::Instant;

use nalgebra::Vector3;

use crate::config::Config;
use crate::dae::TetherDae;
use crate::integrate::{integrate, Counters, SolveOptions, StepFailure};
use crate::system::{AssemblyError, System};

/// The state and derived quantities at one output time (SI units).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Record {
    /// Time, s.
    pub t: f64,
    /// Target centre of mass, inertial frame, m.
    pub target_position: [f64; 3],
    /// Target angular velocity, body frame, rad/s.
    pub target_omega: [f64; 3],
    /// |ω| of the target, rad/s.
    pub target_omega_norm: f64,
    /// Chaser centre of mass, inertial frame, m.
    pub chaser_position: [f64; 3],
    /// Axial force in the tether at the chaser end, N (ANCF: may be negative).
    pub tension_chaser: f64,
    /// Axial force of each sub-tether at its target anchor, N.
    pub sub_tensions: Vec<f64>,
    /// Kinetic energy, J.
    pub kinetic_energy: f64,
    /// Elastic energy, J.
    pub elastic_energy: f64,
    /// Kinetic + elastic, J.
    pub energy: f64,
    /// Largest joint position residual |Φ|∞, m (0 without joints).
    pub constraint_residual: f64,
    /// Linear momentum, N·s.
    pub linear_momentum: [f64; 3],
    /// Angular momentum about the origin, N·m·s.
    pub angular_momentum: [f64; 3],
    /// Largest | |q| − 1 | over the bodies' quaternions.
    pub quaternion_norm_error: f64,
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
    /// Time reached, s.
    pub t_reached: f64,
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

/// Derived quantities of one state.
pub fn record(system: &System, t: f64, q: &[f64], v: &[f64]) -> Record {
    let frames = system.frames(q, v);
    let target = &frames[1];
    let chaser = &frames[0];
    let (ke, pe) = system.energy(q, v);
    let (p, h) = system.momentum(q, v);
    let arr = |x: Vector3<f64>| [x.x, x.y, x.z];
    Record {
        t,
        target_position: arr(target.r),
        target_omega: arr(target.omega),
        target_omega_norm: target.omega.norm(),
        chaser_position: arr(chaser.r),
        tension_chaser: system.tension(&system.chaser_tension, q, v),
        sub_tensions: system
            .sub_tensions
            .iter()
            .map(|p| system.tension(p, q, v))
            .collect(),
        kinetic_energy: ke,
        elastic_energy: pe,
        energy: ke + pe,
        constraint_residual: system.constraint_violation(q, v).0,
        linear_momentum: arr(p),
        angular_momentum: arr(h),
        quaternion_norm_error: frames
            .iter()
            .map(|f| (f.quat.norm() - 1.0).abs())
            .fold(0.0, f64::max),
    }
}

/// Solves the scenario `config` with `options` (see [`SolveOptions::from_config`]).
///
/// ```
/// use std::path::Path;
/// use tether_dae::{scenario, solve_dae, integrate::SolveOptions};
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

/// Solves an assembled system.
pub fn solve_system(system: System, options: &SolveOptions) -> Result<Solution, SolveError> {
    solve_system_with(system, options, &mut |_| {})
}

/// Solves an assembled system, handing each output record to `on_sample` as soon as it is
/// computed (for progress reporting).
pub fn solve_system_with(
    system: System,
    options: &SolveOptions,
    on_sample: &mut dyn FnMut(&Record),
) -> Result<Solution, SolveError> {
    let dae = TetherDae::new(system);
    let times = options.output_times();
    let mut trajectory = Trajectory::default();
    let (nq, nv) = (dae.layout.nq, dae.layout.nv);
    let start = Instant::now();
    let result = {
        let mut observe = |t: f64, y: &[f64]| {
            let (q, v) = (&y[..nq], &y[nq..nq + nv]);
            let r = record(&dae.system, t, q, v);
            on_sample(&r);
            trajectory.records.push(r);
            trajectory.states.push((q.to_vec(), v.to_vec()));
        };
        integrate(&dae, options, &times, &mut observe)
    };
    let wall_time = start.elapsed().as_secs_f64();
    let (counters, failure) = match result {
        Ok(c) => (c, None),
        Err((c, f)) => (c, Some(f)),
    };
    let e0 = trajectory.records.first().map(|r| r.energy).unwrap_or(0.0);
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
        max_constraint_residual: trajectory
            .records
            .iter()
            .map(|r| r.constraint_residual)
            .fold(0.0, f64::max),
        energy_drift: trajectory
            .records
            .iter()
            .map(|r| (r.energy - e0).abs())
            .fold(0.0, f64::max)
            / e0.abs().max(f64::MIN_POSITIVE),
        max_quaternion_norm_error: trajectory
            .records
            .iter()
            .map(|r| r.quaternion_norm_error)
            .fold(0.0, f64::max),
        t_reached: trajectory.records.last().map(|r| r.t).unwrap_or(0.0),
    };
    let solution = Solution {
        trajectory,
        statistics,
    };
    match failure {
        None => Ok(solution),
        Some(failure) => Err(SolveError::Integration {
            failure,
            partial: Box::new(solution),
        }),
    }
}
