//! The validated, immutable configuration of one run.
//!
//! A [`Config`] is produced only by [`crate::scenario::Scenario::validate`] (or
//! [`crate::scenario::load`]), so every value in it has been checked: masses, lengths,
//! moduli positive; counts non-zero; the sub-tether geometry closes. All quantities are SI
//! (kg, m, s, N, Pa, rad). Downstream layers (system assembly, modal analysis, integrators)
//! read only this type, never the TOML mirror.
//!
//! A `Config` is read-only: it dereferences to its [`ConfigValues`] and has no mutable access.
//! A variant (another element count, a damping ratio, a start) is built through the scenario
//! layer, [`crate::scenario::variant`], which edits the scenario the configuration was
//! validated from and validates the result exactly like a file.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// One validated scenario (read through [`ConfigValues`]; see the module docs).
#[derive(Debug, Clone)]
pub struct Config {
    values: ConfigValues,
    /// The scenario text it was validated from (the file with every override written in;
    /// `None` only if the mirror could not be written back as TOML) and the file it came from.
    source: Option<String>,
    origin: PathBuf,
}

impl Config {
    /// Wraps values that validation produced from `source` (the scenario as TOML) and `origin`.
    pub(crate) fn validated(values: ConfigValues, source: Option<String>, origin: &Path) -> Config {
        Config {
            values,
            source,
            origin: origin.to_path_buf(),
        }
    }

    /// The scenario text this configuration was validated from, and its file.
    pub(crate) fn source(&self) -> (Option<&str>, &Path) {
        (self.source.as_deref(), &self.origin)
    }
}

impl std::ops::Deref for Config {
    type Target = ConfigValues;
    fn deref(&self) -> &ConfigValues {
        &self.values
    }
}

/// Two configurations are equal when their values are (however their text was written).
impl PartialEq for Config {
    fn eq(&self, other: &Config) -> bool {
        self.values == other.values
    }
}

/// The values of one validated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigValues {
    /// Name of the scenario (the file stem unless the file sets `name`).
    pub name: String,
    /// The chaser (service) satellite, index 0 in the system.
    pub chaser: BodyConfig,
    /// The captured target, index 1 in the system.
    pub target: BodyConfig,
    /// The main tether: material and natural length.
    pub tether: TetherConfig,
    /// Single tether, or main tether branching into four sub-tethers.
    pub configuration: Configuration,
    /// Which tether model a simulation uses, and the discretisation of every model.
    pub model: ModelConfig,
    /// Integrator and its settings.
    pub solver: SolverConfig,
    /// Additions to the initial state.
    pub initial: InitialConfig,
    /// Output sampling.
    pub output: OutputConfig,
    /// The circular reference orbit whose rotating Hill frame the system lives in (`[orbit]`);
    /// `None` (the default): no orbit, an inertial frame and no field.
    pub orbit: Option<OrbitConfig>,
    /// A reel at the chaser's attachment that pays the main tether out and in (`[reel]`);
    /// `None` (the default): a tether of fixed natural length.
    pub reel: Option<ReelConfig>,
    /// A controller updating its commands every `period` s (`[control]`); `None`: open loop.
    pub control: Option<ControlConfig>,
}

/// A controller that reads the measured state every `period` s and holds its commands until
/// the next update ([`crate::control`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ControlConfig {
    /// Control period, s.
    pub period: f64,
    /// The control law.
    pub law: ControlLaw,
}

/// A built-in control law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControlLaw {
    /// Tension set-point tracking through the reel: a PI law on the pay-out rate
    /// ([`crate::control::TensionSetPoint`]).
    Tension {
        /// The tension to hold at the reel, N.
        set_point: f64,
        /// The proportional gain k_p, m/s per N; `None`: L/(EA·τ), the design for bodies held
        /// apart ([`crate::control::TensionSetPoint`]).
        gain: Option<f64>,
        /// The closed loop's time constant τ, s (the default gain's).
        time_constant: f64,
        /// The integral time T_i, s (k_i = k_p/T_i); `None`: a proportional law.
        integral_time: Option<f64>,
        /// The reel's largest pay-out and reel-in rate, m/s.
        max_rate: f64,
    },
    /// Distance keeping by the chaser's thrust along the line to the target: a critically
    /// damped PD law ([`crate::control::DistanceKeeping`]).
    Distance {
        /// The chaser–target centre-of-mass distance to hold, m.
        set_point: f64,
        /// The closed loop's time constant τ, s.
        time_constant: f64,
        /// The thruster's largest force, N.
        max_force: f64,
    },
    /// Detumbling the target by the main tether's tension: the commanded tension
    /// T* = T₀ − c·s within [T_min, T_max], s the rate at which the target's rotation moves the
    /// tether's pull point towards the chaser ([`crate::control::Detumble`]).
    Detumble(DetumbleConfig),
}

/// The parameters of [`ControlLaw::Detumble`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetumbleConfig {
    /// What regulates the tension.
    pub actuator: DetumbleActuator,
    /// The mean tension T₀, N.
    pub set_point: f64,
    /// The damping c, N per m/s.
    pub damping: f64,
    /// T_min, N (≥ 0, ≤ T₀).
    pub min_tension: f64,
    /// T_max, N (≥ T₀).
    pub max_tension: f64,
    /// The reel's tension loop's time constant τ, s (actuator reel).
    pub time_constant: f64,
    /// The reel's largest rate, m/s (actuator reel; 0 for thrust).
    pub max_rate: f64,
    /// The time constant τ_d of the thrust's distance keeping, s (actuator reel).
    pub distance_time_constant: f64,
    /// The chaser thruster's largest force, N.
    pub max_force: f64,
}

/// What regulates the tension of [`ControlLaw::Detumble`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DetumbleActuator {
    /// The reel's pay-out rate tracks T* (with the span's rate fed forward), while the
    /// chaser's thrust tows with the tension's force and keeps the centres' distance
    /// (tension regulation coordinated with propulsion).
    Reel,
    /// The chaser's thrust alone, the tether's length fixed: the force that tows the target
    /// with T* in the quasi-static tow (propulsion only).
    Thrust,
}

/// A reel at the chaser's attachment point (`[reel]`): the main tether's deployed natural
/// length L(t) starts at `tether.length` and changes at the summed rate of `payout`; see
/// [`crate::system::reel`] for how each tether model carries it.
#[derive(Debug, Clone, PartialEq)]
pub struct ReelConfig {
    /// The tether's whole natural length, deployed and on the drum, m: L(t) reaching it ends
    /// the run (the tether is fully paid out). ∞ when not given.
    pub capacity: f64,
    /// Pay-out rate schedules, summed (none: a locked reel).
    pub payout: Vec<PayoutConfig>,
}

/// One `[[reel.payout]]`: a pay-out rate switched on and off like a thrust (the same C² ramps).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PayoutConfig {
    /// Rate dL/dt on the plateau, m/s: > 0 pays out, < 0 reels in.
    pub rate: f64,
    /// Start of the ramp up, s.
    pub start: f64,
    /// From the start of the ramp up to the end of the ramp down, s (may be ∞).
    pub duration: f64,
    /// Length of each ramp, s.
    pub ramp: f64,
}

/// Which differential gravity field an orbit applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum GravityModel {
    /// The exact point-mass gravity at R₀x̂ + r minus the frame origin's acceleration.
    #[default]
    Exact,
    /// Its linearisation about the origin (Clohessy–Wiltshire).
    Linear,
}

impl GravityModel {
    /// All models.
    pub const ALL: [GravityModel; 2] = [GravityModel::Exact, GravityModel::Linear];
    /// The scenario name.
    pub fn name(self) -> &'static str {
        match self {
            GravityModel::Exact => "exact",
            GravityModel::Linear => "linear",
        }
    }
}

/// A circular reference orbit (`[orbit]`): the system's positions and velocities are relative to
/// its rotating Hill frame (x radial outward, y along-track, z orbit normal); see
/// [`crate::model::orbit`].
#[derive(Debug, Clone, PartialEq)]
pub struct OrbitConfig {
    /// Orbit radius R₀ from the central body's centre, m.
    pub radius: f64,
    /// Gravitational parameter μ, m³/s².
    pub mu: f64,
    /// Exact or linearised differential gravity.
    pub gravity: GravityModel,
    /// The exponential atmosphere the bodies with a [`DragConfig`] fly through.
    pub atmosphere: AtmosphereConfig,
}

/// An exponential atmosphere ρ(h) = ρ₀ exp(−(h − h₀)/H), h = |R₀x̂ + r| − R_E, at rest in the
/// inertial frame (its rotation with the Earth is neglected). Defaults: R_E = 6378137 m,
/// ρ₀ = 6.967e-13 kg/m³ at h₀ = 500 km, H = 63822 m (Vallado's exponential model, 500–600 km
/// band).
#[derive(Debug, Clone, PartialEq)]
pub struct AtmosphereConfig {
    /// Radius the altitude is measured from, m.
    pub earth_radius: f64,
    /// Density ρ₀ at `density_altitude`, kg/m³.
    pub density: f64,
    /// Reference altitude h₀, m.
    pub density_altitude: f64,
    /// Scale height H, m.
    pub scale_height: f64,
}

/// Aerodynamic drag on a body (`drag_area`, `drag_coefficient`): F = −½ρ C_D A |w| w, with w
/// the velocity relative to the atmosphere.
#[derive(Debug, Clone, PartialEq)]
pub struct DragConfig {
    /// Reference area A, m².
    pub area: f64,
    /// Drag coefficient C_D.
    pub coefficient: f64,
}

/// The frame a thrust's force and torque are given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LoadFrame {
    /// The body's own frame (turns with the body).
    Body,
    /// The orbit's Hill frame (only with an `[orbit]` table).
    Orbit,
    /// The scenario's inertial frame (only without an `[orbit]` table: there the system frame
    /// is inertial; in orbit it is the rotating Hill frame).
    Inertial,
}

impl LoadFrame {
    /// All frames.
    pub const ALL: [LoadFrame; 3] = [LoadFrame::Body, LoadFrame::Orbit, LoadFrame::Inertial];
    /// The scenario name.
    pub fn name(self) -> &'static str {
        match self {
            LoadFrame::Body => "body",
            LoadFrame::Orbit => "orbit",
            LoadFrame::Inertial => "inertial",
        }
    }
}

/// A thrust on a body (`[[chaser.thrust]]`): a force through its centre of mass and a torque,
/// constant in their frame, switched on and off with smooth ramps
/// ([`crate::system::load::Schedule`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ThrustConfig {
    /// Force, N.
    pub force: Vector3<f64>,
    /// Torque, N·m.
    pub torque: Vector3<f64>,
    /// Frame of the force and the torque.
    pub frame: LoadFrame,
    /// Time the ramp up begins, s (≥ 0).
    pub start: f64,
    /// Time from the start of the ramp up to the end of the ramp down, s (∞: never ends).
    pub duration: f64,
    /// Length of each ramp, s (> 0, 2·ramp ≤ duration).
    pub ramp: f64,
}

/// What is added to the initial state the bodies' entries describe.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct InitialConfig {
    /// Angular velocity Ω of a rigid rotation of the whole assembly about the system centre of
    /// mass r_c (tether mass included), inertial frame, rad/s: every body and tether point gets
    /// Ω × (r − r_c) added to its velocity, and each body Ω (in its body frame) added to its
    /// angular velocity.
    pub assembly_angular_velocity: Vector3<f64>,
    /// How the start is settled before the run ([`crate::system::settle`]).
    pub settle: Settle,
}

/// How the initial state is settled (`[initial] settle`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Settle {
    /// The state as the scenario places it (tethers straight, uniformly stretched).
    #[default]
    None,
    /// The relative equilibrium of the assembly rotating rigidly at
    /// `assembly_angular_velocity` about its centre of mass: tether shape and target position
    /// by Newton on the static residual in the rotating frame, the chaser's position and every
    /// orientation kept; then the bodies' own spin as the scenario gives it.
    RelativeEquilibrium,
}

impl Settle {
    /// All choices.
    pub const ALL: [Settle; 2] = [Settle::None, Settle::RelativeEquilibrium];
    /// The scenario name.
    pub fn name(self) -> &'static str {
        match self {
            Settle::None => "none",
            Settle::RelativeEquilibrium => "relative-equilibrium",
        }
    }
}

/// A rigid body: a cube or a body with a given inertia tensor.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyConfig {
    /// Mass, kg (> 0).
    pub mass: f64,
    /// Inertia tensor about the centre of mass in the body frame, kg·m² (symmetric positive definite).
    pub inertia: Matrix3<f64>,
    /// Half the edge lengths of the box used to draw the body, m (for a cube: edge/2 on each axis).
    pub half_extents: Vector3<f64>,
    /// Initial centre-of-mass position in the inertial frame, m.
    pub position: Vector3<f64>,
    /// Initial orientation, body frame to inertial frame.
    pub orientation: UnitQuaternion<f64>,
    /// Initial centre-of-mass velocity in the inertial frame, m/s.
    pub velocity: Vector3<f64>,
    /// Initial angular velocity in the **body** frame, rad/s.
    pub angular_velocity: Vector3<f64>,
    /// Attachment point of the main tether in the body frame, m. For the target in the
    /// sub-tether configuration this is the centre of the face the sub-tethers run to, and is
    /// used only to place the junction.
    pub attachment: Vector3<f64>,
    /// Thrusts on the body (`[[chaser.thrust]]`); default none.
    pub thrust: Vec<ThrustConfig>,
    /// Aerodynamic drag (requires an `[orbit]`); default none.
    pub drag: Option<DragConfig>,
}

/// Material of the tether (main tether and sub-tethers share it).
#[derive(Debug, Clone, PartialEq)]
pub struct TetherMaterial {
    /// Young's modulus E, Pa.
    pub youngs_modulus: f64,
    /// Cross-section area A, m² (π d²/4 when given by diameter).
    pub area: f64,
    /// Diameter d, m (√(4A/π) when given by area).
    pub diameter: f64,
    /// Density ρ, kg/m³.
    pub density: f64,
    /// Kelvin–Voigt damping: η·A in N·s, the axial force per unit engineering-strain rate.
    /// Derived from the scenario's `damping` c (N·s/m, the c of the paper's Eq. 1 for the whole
    /// main tether of natural length L₀) as η·A = c·L₀, so that a segment of natural length l
    /// has damping coefficient η·A/l (c·N for N equal segments, like the stiffness).
    pub damping_ea: f64,
    /// The damping ratio ζ₁ the scenario gave instead of `damping` (`[tether] damping_ratio`):
    /// `damping_ea` is then 2ζ₁·EA/ω₁, ω₁ the tethered system's lowest stretching mode by the
    /// full Eq. (26) ([`crate::modal::kelvin_voigt_for_ratio`]); `None` when `damping` was given.
    pub damping_ratio: Option<f64>,
    /// Bending stiffness E·I, N·m² (default E·π d⁴/64).
    pub bending_stiffness: f64,
    /// Kelvin–Voigt bending damping η·I, N·m²·s: the ANCF cable's bending force is
    /// f_b + τ ḟ_b with τ = η·I / E·I. `[tether] bending_damping = "kelvin-voigt"` (the default)
    /// gives the axial retardation time, η·I = E·I · η·A / E·A; `"none"` gives 0.
    pub damping_ei: f64,
    /// The ANCF cable's axial strain measure (`[tether] strain`, default engineering). The
    /// spring–damper models always use the engineering strain.
    pub strain: StrainMeasure,
    /// Whether the ANCF cable's axial force is tension-only (`[tether] tension_only`, default
    /// true). The spring–damper models are always tension-only.
    pub tension_only: bool,
}

/// The axial strain measure of the ANCF cable, in terms of the slope r′ = ∂r/∂x.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum StrainMeasure {
    /// ε = |r′| − 1, N = EA ε: a linear-elastic tether (Kevlar, Dyneema), the strain of the
    /// spring–damper models. The force along the tangent is EA ε.
    #[default]
    Engineering,
    /// ε_G = ½(r′ᵀr′ − 1), N = EA ε_G (paper Eq. 12). The force along the tangent is then
    /// N|r′| = EA ε(1 + ε/2)(1 + ε) ≈ (1 + 3ε/2) EA ε in the engineering strain ε.
    Green,
}

impl StrainMeasure {
    /// All measures.
    pub const ALL: [StrainMeasure; 2] = [StrainMeasure::Engineering, StrainMeasure::Green];
    /// The name used in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            StrainMeasure::Engineering => "engineering",
            StrainMeasure::Green => "green",
        }
    }
}

impl TetherMaterial {
    /// Axial stiffness E·A, N.
    pub fn ea(&self) -> f64 {
        self.youngs_modulus * self.area
    }
    /// Mass per unit length ρ·A, kg/m.
    pub fn mass_per_length(&self) -> f64 {
        self.density * self.area
    }
}

/// The main tether.
#[derive(Debug, Clone, PartialEq)]
pub struct TetherConfig {
    /// Material shared by the main tether and the sub-tethers.
    pub material: TetherMaterial,
    /// Natural (unstretched) length of the main tether L₀, m.
    pub length: f64,
}

/// Topology of the connection between the bodies.
#[derive(Debug, Clone, PartialEq)]
pub enum Configuration {
    /// One tether from the chaser's attachment point to the target's.
    Single,
    /// Main tether from the chaser's attachment point to a junction P, four sub-tethers from P
    /// to anchors on the target.
    SubTether(SubTetherGeometry),
}

/// Sub-tether geometry (paper Section 2.2.2; validation/NOTES.md, "Sub-tether geometry": P is
/// 0.3 m in front of the target face, sub-tethers to the face's four corners).
#[derive(Debug, Clone, PartialEq)]
pub struct SubTetherGeometry {
    /// Natural length of each sub-tether, m.
    pub length: f64,
    /// The four anchors on the target, target body frame, m.
    pub anchors: [Vector3<f64>; 4],
    /// Initial engineering strain s of every sub-tether (`configuration.sub_tether_stretch`,
    /// in [0, 0.1], default 0).
    pub stretch: f64,
    /// Junction point P in the target body frame at the initial state, m: the point on the
    /// outward normal through the anchors' centroid at distance (1 + s)·`length` from every
    /// anchor.
    pub junction: Vector3<f64>,
}

/// Tether model names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ModelKind {
    /// Modified dumbbell: one tension-only spring–damper (Eq. 1); point mass P at the junction.
    Dumbbell,
    /// Lumped-mass chain (Eq. 5).
    LumpedMass,
    /// ANCF cable elements (Eqs. 6–14) joined to the bodies by sphere joints (Eq. 16).
    Ancf,
}

impl ModelKind {
    /// All models, in the paper's order.
    pub const ALL: [ModelKind; 3] = [ModelKind::Dumbbell, ModelKind::LumpedMass, ModelKind::Ancf];
    /// The scenario / command-line name.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Dumbbell => "dumbbell",
            ModelKind::LumpedMass => "lumped-mass",
            ModelKind::Ancf => "ancf",
        }
    }
}

/// How the mass of a lumped-mass chain is distributed over its nodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lumping {
    /// The convention that reproduces the paper's Tables 4–5 (validation/NOTES.md, "Lumped-mass
    /// convention"): N interior points plus
    /// two end points, N + 2 equal masses m_t/(N + 2), N + 1 springs of stiffness (N + 1)·EA/L.
    Paper,
    /// The conventional lumping: N + 1 equal segments, each segment's mass split half to each of
    /// its two nodes (end nodes m_t/(2(N + 1)), interior nodes m_t/(N + 1)).
    Uniform,
}

/// Model choice and the discretisation of every model (modal analysis uses all of them).
#[derive(Debug, Clone, PartialEq)]
pub struct ModelConfig {
    /// The model a simulation uses.
    pub kind: ModelKind,
    /// Number N of interior lumped points of the main tether (N + 1 segments), ≥ 1.
    pub lumped_points: usize,
    /// Mass lumping convention.
    pub lumping: Lumping,
    /// Number of interior lumped points of each sub-tether, ≥ 1.
    pub sub_lumped_points: usize,
    /// Number of ANCF elements of the main tether, ≥ 1.
    pub ancf_elements: usize,
    /// Number of ANCF elements of each sub-tether, ≥ 1.
    pub sub_ancf_elements: usize,
}

/// Integrator names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum IntegratorKind {
    /// Classical explicit fourth-order Runge–Kutta, fixed step (the reference).
    Rk4,
    /// diffsol's variable-order BDF.
    Bdf,
    /// diffsol's ESDIRK34 (SDIRK family).
    Esdirk34,
    /// diffsol's TR-BDF2 (SDIRK family).
    TrBdf2,
    /// Kennedy & Carpenter's ESDIRK4(3)6L\[2\]SA (order 4, L-stable, stiffly accurate), as a
    /// diffsol tableau ([`crate::integrate::tableaus`]).
    Esdirk436,
    /// Kennedy & Carpenter's ESDIRK5(4)7L\[2\]SA (order 5, L-stable, stiffly accurate).
    Esdirk547,
    /// Dormand & Prince's explicit 5(4) pair with error control, dense output and Hairer's
    /// stiffness detection ([`crate::integrate::dopri5`]), on RK4's equations.
    Dopri5,
    /// DOPRI5 and ESDIRK547 in turn, switched during the run by what each costs per simulated
    /// second ([`crate::integrate::auto`]).
    Auto,
}

impl IntegratorKind {
    /// All integrators.
    pub const ALL: [IntegratorKind; 8] = [
        IntegratorKind::Rk4,
        IntegratorKind::Bdf,
        IntegratorKind::Esdirk34,
        IntegratorKind::TrBdf2,
        IntegratorKind::Esdirk436,
        IntegratorKind::Esdirk547,
        IntegratorKind::Dopri5,
        IntegratorKind::Auto,
    ];
    /// The implicit integrators.
    pub const IMPLICIT: [IntegratorKind; 5] = [
        IntegratorKind::Bdf,
        IntegratorKind::Esdirk34,
        IntegratorKind::TrBdf2,
        IntegratorKind::Esdirk436,
        IntegratorKind::Esdirk547,
    ];
    /// The scenario / command-line name.
    pub fn name(self) -> &'static str {
        match self {
            IntegratorKind::Rk4 => "rk4",
            IntegratorKind::Bdf => "bdf",
            IntegratorKind::Esdirk34 => "esdirk34",
            IntegratorKind::TrBdf2 => "tr-bdf2",
            IntegratorKind::Esdirk436 => "esdirk436",
            IntegratorKind::Esdirk547 => "esdirk547",
            IntegratorKind::Dopri5 => "dopri5",
            IntegratorKind::Auto => "auto",
        }
    }
}

/// What the implicit methods' error test weighs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorNorm {
    /// diffsol's weights atol_i + rtol·|y_i| with the per-kind absolute tolerances of
    /// [`crate::integrate::tolerances::absolute_tolerances`]. The tether's axial node velocities and
    /// slope rates dominate it (their weights are set by atol_velocity), so the steps resolve
    /// the tether's axial waves, which carry the tension peaks.
    State,
    /// Per-kind scales derived from the scenario, weight rtol × scale, no |y| term
    /// ([`crate::integrate::tolerances::motion_scales`]): lengths by the main tether's length L, the
    /// tether's node velocities and slope rates by the fundamental axial rate ω₁ (ω₁·L and
    /// ω₁), the bodies' velocities by their initial speeds. Steps follow the bodies' motion
    /// and the fundamental mode; the tether's axial waves above it are not resolved (an
    /// L-stable method damps them), which lowers tension peaks carried by those waves.
    Motion,
}

impl ErrorNorm {
    /// All norms.
    pub const ALL: [ErrorNorm; 2] = [ErrorNorm::State, ErrorNorm::Motion];
    /// The scenario / command-line name.
    pub fn name(self) -> &'static str {
        match self {
            ErrorNorm::State => "state",
            ErrorNorm::Motion => "motion",
        }
    }
}

/// Integrator settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SolverConfig {
    /// Integrator used by `simulate`.
    pub integrator: IntegratorKind,
    /// End time, s (> 0).
    pub t_end: f64,
    /// RK4: fixed step, s. `None`: proposed from the stiffest element.
    pub step: Option<f64>,
    /// Implicit methods and DOPRI5: relative tolerance.
    pub rtol: f64,
    /// Implicit methods and DOPRI5: absolute tolerance on positions, m (slopes use it per metre of length).
    pub atol_position: f64,
    /// Implicit methods and DOPRI5: absolute tolerance on velocities, m/s (and rad/s).
    pub atol_velocity: f64,
    /// Largest number of steps (every integrator).
    pub max_steps: usize,
    /// BDF: largest order (1–5). `None`: diffsol's 5. Orders 3–5 are not A-stable.
    pub max_order: Option<usize>,
    /// Implicit methods and DOPRI5: what the error test weighs.
    pub norm: ErrorNorm,
    /// `integrator = "auto"`: its implicit method ([`crate::integrate::auto`]).
    pub auto_implicit: IntegratorKind,
    /// Baumgarte stabilisation natural frequency ω_b, 1/s: Φ̈ + 2ω_b Φ̇ + ω_b² Φ = 0.
    pub baumgarte: f64,
}

/// Output sampling.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputConfig {
    /// Interval between output samples, s (> 0).
    pub interval: f64,
}
