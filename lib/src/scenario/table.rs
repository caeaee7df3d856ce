//! The serde mirror of a scenario file: one struct per TOML table, every field as written.
//!
//! Nothing here is checked beyond TOML syntax and types; [`Scenario::validate`] turns the
//! mirror into a [`crate::Config`]. Every struct denies unknown keys, so a misspelt key is an
//! error with its line and column instead of a silently ignored value. Counts are `i64` here
//! (not `usize`) so that a negative count reaches validation and is reported with its field
//! name and allowed range instead of as a type error.

use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize};

/// A whole scenario file, as written. See the [module documentation](super) for the format.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Scenario name; default: the file stem.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Free text, not used by the code.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// `[chaser]`: the service satellite (required).
    pub chaser: BodyTable,
    /// `[target]`: the captured target (required).
    pub target: BodyTable,
    /// `[tether]`: main tether material and length (required).
    pub tether: TetherTable,
    /// `[configuration]`: single tether or sub-tethers (optional; default single).
    #[serde(default)]
    pub configuration: ConfigurationTable,
    /// `[model]`: tether model and discretisation (optional).
    #[serde(default)]
    pub model: ModelTable,
    /// `[solver]`: integrator settings (optional).
    #[serde(default)]
    pub solver: SolverTable,
    /// `[initial]`: additions to the initial state (optional).
    #[serde(default)]
    pub initial: InitialTable,
    /// `[output]`: output sampling (optional).
    #[serde(default)]
    pub output: OutputTable,
    /// `[orbit]`: circular reference orbit (optional; default none: an inertial frame).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orbit: Option<OrbitTable>,
    /// `[reel]`; default none (a tether of fixed natural length).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reel: Option<ReelTable>,
    /// `[control]`; default none (open loop).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control: Option<ControlTable>,
}

/// `[orbit]`: a circular reference orbit whose Hill frame the system lives in.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrbitTable {
    /// Altitude above `earth_radius`, m (exactly one of `altitude` and `radius`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub altitude: Option<f64>,
    /// Orbit radius from the central body's centre, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<f64>,
    /// Radius the altitude is measured from, m; default 6378137.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub earth_radius: Option<f64>,
    /// Gravitational parameter μ, m³/s²; default 3.986004418e14.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mu: Option<f64>,
    /// `"exact"` or `"linear"`; default `"exact"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gravity: Option<String>,
    /// Atmosphere density ρ₀ at `density_altitude`, kg/m³; default 6.967e-13.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub density: Option<f64>,
    /// Reference altitude h₀ of `density`, m; default 500e3.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub density_altitude: Option<f64>,
    /// Scale height H, m; default 63822.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale_height: Option<f64>,
}

/// `[control]`: a controller at a control period.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlTable {
    /// Control period, s; required.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub period: Option<f64>,
    /// The law: `"tension"`; required.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub law: Option<String>,
    /// Tension set-point, N (law "tension"); required there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub set_point: Option<f64>,
    /// Proportional gain, m/s per N; default L/(EA·time_constant).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain: Option<f64>,
    /// Integral time, s; default none (a proportional law).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integral_time: Option<f64>,
    /// The closed loop's time constant, s; default 10 periods.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_constant: Option<f64>,
    /// The chaser thruster's largest force, N (law "distance"); required there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_force: Option<f64>,
    /// The reel's largest rate, m/s; default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_rate: Option<f64>,
    /// What regulates the tension (law "detumble"): `"reel"` (default) or `"thrust"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuator: Option<String>,
    /// The detumbling damping c, N per m/s (law "detumble"); required there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping: Option<f64>,
    /// The lowest commanded tension, N (law "detumble"); default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_tension: Option<f64>,
    /// The highest commanded tension, N (law "detumble"); default 10·set_point.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_tension: Option<f64>,
    /// The thrust's distance-keeping time constant, s (law "detumble", actuator "reel");
    /// default 10 s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distance_time_constant: Option<f64>,
}

/// `[reel]`: a reel at the chaser's attachment.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReelTable {
    /// The tether's whole natural length, deployed and on the drum, m; default: unlimited.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capacity: Option<f64>,
    /// `[[reel.payout]]`: pay-out rate schedules; default none (a locked reel).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub payout: Vec<PayoutTable>,
}

/// `[[reel.payout]]`: a scheduled pay-out rate.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PayoutTable {
    /// Rate on the plateau, m/s (> 0 pays out, < 0 reels in); required.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate: Option<f64>,
    /// Start of the ramp up, s; default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<f64>,
    /// From the start of the ramp up to the end of the ramp down, s; default: never ends.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration: Option<f64>,
    /// Length of each ramp, s; default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ramp: Option<f64>,
}

/// `[[chaser.thrust]]` / `[[target.thrust]]`: a scheduled force and torque on the body.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrustTable {
    /// Force, N; default 0.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "exact_option"
    )]
    pub force: Option<[f64; 3]>,
    /// Torque, N·m; default 0.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "exact_option"
    )]
    pub torque: Option<[f64; 3]>,
    /// `"body"` or `"orbit"`; default `"body"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<String>,
    /// Start of the ramp up, s; default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<f64>,
    /// From the start of the ramp up to the end of the ramp down, s; default: never ends.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration: Option<f64>,
    /// Length of each ramp, s; default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ramp: Option<f64>,
}

/// `[initial]`: additions to the bodies' initial state.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialTable {
    /// Rigid rotation of the whole assembly about the system centre of mass, inertial frame,
    /// rad/s; default 0.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "exact_option"
    )]
    pub assembly_angular_velocity: Option<[f64; 3]>,
    /// How the start is settled: `"none"` (default) or `"relative-equilibrium"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settle: Option<String>,
}

/// `[chaser]` / `[target]`: a rigid body and its initial state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodyTable {
    /// Mass, kg.
    pub mass: f64,
    /// Edge of a cube, m (exactly one of `cube_edge` and `size`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cube_edge: Option<f64>,
    /// Box edges along the body axes, m.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "exact_option"
    )]
    pub size: Option<[f64; 3]>,
    /// Inertia tensor about the centre of mass, body frame, kg·m²; overrides the box inertia.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "exact_option"
    )]
    pub inertia: Option<[[f64; 3]; 3]>,
    /// Initial centre-of-mass position, inertial frame, m (required).
    #[serde(deserialize_with = "exact")]
    pub position: [f64; 3],
    /// Initial orientation, unit quaternion `[w, x, y, z]`, body → inertial.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "exact_option"
    )]
    pub orientation: Option<[f64; 4]>,
    /// Initial velocity, inertial frame, m/s.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "exact_option"
    )]
    pub velocity: Option<[f64; 3]>,
    /// Initial angular velocity, body frame, rad/s.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "exact_option"
    )]
    pub angular_velocity: Option<[f64; 3]>,
    /// Main tether attachment point, body frame, m (required).
    #[serde(deserialize_with = "exact")]
    pub attachment: [f64; 3],
    /// `[[chaser.thrust]]`: scheduled thrusts on the body; default none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub thrust: Vec<ThrustTable>,
    /// Drag reference area, m² (requires `[orbit]`); default: no drag.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drag_area: Option<f64>,
    /// Drag coefficient C_D; default 2.2 (with `drag_area` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drag_coefficient: Option<f64>,
}

/// `[tether]`: the main tether (its material is shared by the sub-tethers).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TetherTable {
    /// Natural length L₀ of the main tether, m.
    pub length: f64,
    /// Young's modulus E, Pa.
    pub youngs_modulus: f64,
    /// Diameter d, m (exactly one of `diameter` and `area`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diameter: Option<f64>,
    /// Cross-section area A, m².
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub area: Option<f64>,
    /// Density ρ, kg/m³.
    pub density: f64,
    /// Damping c of the whole main tether (paper Eq. 1), N·s/m (exactly one of `damping` and
    /// `damping_ratio`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping: Option<f64>,
    /// Damping as the ratio ζ₁ of critical damping in the tethered system's lowest stretching
    /// mode; the Kelvin–Voigt coefficient follows from the mode's frequency.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping_ratio: Option<f64>,
    /// Bending stiffness E·I, N·m²; default E·π d⁴/64.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bending_stiffness: Option<f64>,
    /// The ANCF cable's bending damping: `"kelvin-voigt"` (default: the material's axial
    /// retardation time η·A/E·A applied to bending too) or `"none"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bending_damping: Option<String>,
    /// ANCF cable strain measure: `"engineering"` (default) or `"green"` (paper Eq. 12).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strain: Option<String>,
    /// Whether the ANCF cable's axial force is tension-only; default true.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tension_only: Option<bool>,
}

/// `[configuration]`: topology of the connection.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigurationTable {
    /// `"single"` or `"sub-tether"`; default `"single"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kind: Option<String>,
    /// Natural length of each sub-tether, m (sub-tether only, required there).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sub_tether_length: Option<f64>,
    /// Initial engineering strain of every sub-tether (sub-tether only), in [0, 0.1]; default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sub_tether_stretch: Option<f64>,
    /// The four sub-tether anchors, target body frame, m (sub-tether only).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "exact_option"
    )]
    pub anchors: Option<[[f64; 3]; 4]>,
}

/// `[model]`: which tether model, and the discretisation of every model.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelTable {
    /// `"dumbbell"`, `"lumped-mass"` or `"ancf"`; default `"ancf"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kind: Option<String>,
    /// Interior lumped points N of the main tether; default 10.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lumped_points: Option<i64>,
    /// `"paper"` or `"uniform"`; default `"uniform"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lumping: Option<String>,
    /// Interior lumped points of each sub-tether; default max(1, round(N·l/L₀)).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sub_lumped_points: Option<i64>,
    /// ANCF elements n of the main tether; default 7.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ancf_elements: Option<i64>,
    /// ANCF elements of each sub-tether; default max(1, round(n·l/L₀)).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sub_ancf_elements: Option<i64>,
}

/// `[solver]`: integrator settings.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverTable {
    /// `"rk4"`, `"bdf"`, `"esdirk34"`, `"tr-bdf2"`, `"esdirk436"`, `"esdirk547"`, `"dopri5"` or `"auto"`;
    /// default `"bdf"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integrator: Option<String>,
    /// End time, s; default 5.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t_end: Option<f64>,
    /// RK4 fixed step, s; default: proposed by the integrator.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<f64>,
    /// Relative tolerance; default 1e-6.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rtol: Option<f64>,
    /// Absolute tolerance on positions, m; default 1e-8.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub atol_position: Option<f64>,
    /// Absolute tolerance on velocities, m/s; default 1e-6.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub atol_velocity: Option<f64>,
    /// Maximum number of steps; default 1 000 000.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_steps: Option<i64>,
    /// `"state"` or `"motion"`: what the implicit methods' error test weighs; default `"state"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub norm: Option<String>,
    /// BDF: largest order, 1–5; default 5.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_order: Option<i64>,
    /// `integrator = "auto"`: its implicit method, one of the implicit integrators; default
    /// `"esdirk547"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub auto_implicit: Option<String>,
    /// Baumgarte natural frequency, 1/s; default 10.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baumgarte: Option<f64>,
}

/// `[output]`: output sampling.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputTable {
    /// Interval between samples, s; default min(0.01, t_end).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interval: Option<f64>,
}

/// An array of exactly its declared length. Serde's arrays reject too few entries but drop
/// extra ones silently (`position = [2.76, 0, 0, 9.9]` would read as `[2.76, 0, 0]`); these
/// arrays are read as lists and must have exactly N entries (and rows), else the error says
/// `expected N entries, got M`.
pub(crate) trait ExactArray: Sized {
    /// The array from a list of any length.
    fn exact<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error>;
}

/// `expected N entries, got M` unless `items` has N entries.
fn entries<T, E: serde::de::Error, const N: usize>(items: Vec<T>, what: &str) -> Result<[T; N], E> {
    let got = items.len();
    <[T; N]>::try_from(items).map_err(|_| E::custom(format!("expected {N} {what}, got {got}")))
}

impl<const N: usize> ExactArray for [f64; N] {
    fn exact<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        entries(Vec::<f64>::deserialize(deserializer)?, "entries")
    }
}

impl<const N: usize> ExactArray for [[f64; 3]; N] {
    fn exact<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let rows = Vec::<Vec<f64>>::deserialize(deserializer)?;
        let rows: [Vec<f64>; N] = entries(rows, "rows of 3 entries")?;
        let mut out = [[0.0; 3]; N];
        for (i, (row, out)) in rows.into_iter().zip(&mut out).enumerate() {
            *out = entries(row, "entries")
                .map_err(|e: D::Error| D::Error::custom(format!("row {}: {e}", i + 1)))?;
        }
        Ok(out)
    }
}

fn exact<'de, D: Deserializer<'de>, T: ExactArray>(deserializer: D) -> Result<T, D::Error> {
    T::exact(deserializer)
}

fn exact_option<'de, D: Deserializer<'de>, T: ExactArray>(
    deserializer: D,
) -> Result<Option<T>, D::Error> {
    T::exact(deserializer).map(Some)
}
