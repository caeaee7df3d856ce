//! Validation of the serde mirror into a [`Config`]: every value checked, every default filled.

use std::path::Path;

use nalgebra::{Matrix3, Quaternion, SymmetricEigen, UnitQuaternion, Vector3};

use super::names::{allowed_sentence, UnknownName};
use super::table::{
    BodyTable, ConfigurationTable, ControlTable, InitialTable, ModelTable, OrbitTable, OutputTable,
    ReelTable, Scenario, SolverTable, TetherTable, ThrustTable,
};
use super::{Overrides, ScenarioError};
use crate::config::{
    AtmosphereConfig, BodyConfig, Config, ConfigValues, Configuration, ControlConfig, ControlLaw,
    DetumbleActuator, DetumbleConfig, DragConfig, ErrorNorm, GravityModel, InitialConfig,
    IntegratorKind, LoadFrame, Lumping, ModelConfig, ModelKind, OrbitConfig, OutputConfig,
    PayoutConfig, ReelConfig, Settle, SolverConfig, StrainMeasure, SubTetherGeometry, TetherConfig,
    TetherMaterial, ThrustConfig,
};
use crate::modal::{kelvin_voigt_for_ratio, CharacteristicEquation, ElasticRod};

/// Largest accepted count of lumped points or ANCF elements (per tether). Far beyond what can
/// be integrated; it keeps a typo from exhausting memory.
pub const MAX_COUNT: i64 = 100_000;
/// Largest number of output samples, ⌊t_end / interval⌋ + 1 (+ 1 when t_end is not a multiple
/// of the interval): 10 million. Every sample is a CSV row of about 400 bytes, so this is a
/// 4 GB file; it keeps a typo in `output.interval` or `--t-end` from exhausting memory and disk
/// before the first step.
pub const MAX_OUTPUT_SAMPLES: f64 = 1e7;

/// The closed range a physical quantity must lie in, with the reason shown in the message.
///
/// The ranges are far beyond any tethered system a researcher would model and far inside the
/// range of `f64`, so that every quantity derived from them is finite (bounds in SI):
/// cross-section A = π d²/4 ≤ 78.5 m², axial stiffness EA ≤ 7.9e14 N, tether mass
/// ρ A L₀ ≤ 7.9e15 kg, element length L₀/n ≥ [`MIN_ELEMENT_LENGTH`], box inertia
/// m (b² + c²)/12 ≤ 1.7e32 kg m², kinetic energy below ½ m (3c)² (the body speed |v|, the rim
/// speed |ω|·r and the assembly's |Ω|·R are each below the speed of light c): ≤ 4.1e32 J per
/// body and 3.2e33 J for the tether, elastic wave speed
/// √(E/ρ) ≤ 1e8 m/s, initial elastic energy ½ EA L₀ ε² ≤ 4e21 J (`System::new` accepts an
/// initial strain ε of at most 10 %). Values beyond them used to pass and fail later as "joint
/// constraints are singular" or NaN energies at t = 0. Inside the ranges, combinations of
/// extremes (a stiff, micrometre-thin tether on milligram bodies) can make the equations too
/// stiff to integrate; the solver then stops with its own reason (e.g. `max_steps`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Smallest accepted value.
    pub min: f64,
    /// Largest accepted value.
    pub max: f64,
    /// Unit, SI.
    pub unit: &'static str,
    /// What the range spans, in words (shown in the message).
    pub why: &'static str,
}

impl Bounds {
    const fn new(min: f64, max: f64, unit: &'static str, why: &'static str) -> Bounds {
        Bounds {
            min,
            max,
            unit,
            why,
        }
    }
}

/// Lengths, m (tether and sub-tether lengths, box edges), and the largest coordinate of a
/// position, attachment or anchor.
pub const LENGTH: Bounds = Bounds::new(
    1e-6,
    1e9,
    "m",
    "a micrometre to 2.6 times the Earth-Moon distance",
);
/// Tether diameter, m, and the equivalent diameter √(4A/π) of a given area (a thicker
/// "tether" is a beam, far outside the cable models).
pub const DIAMETER: Bounds =
    Bounds::new(1e-6, 10.0, "m", "a micrometre fibre to a 10 m thick cable");
/// Body masses, kg.
pub const MASS: Bounds = Bounds::new(1e-6, 1e15, "kg", "a milligram to a 10 km asteroid");
/// Young's modulus, Pa.
pub const YOUNGS_MODULUS: Bounds = Bounds::new(
    1.0,
    1e13,
    "Pa",
    "softer than any foam to 10 times graphene's 1 TPa",
);
/// Tether density, kg/m³.
pub const DENSITY: Bounds = Bounds::new(
    1e-3,
    1e5,
    "kg/m³",
    "a thousandth of air's to 4 times osmium's 22600",
);
/// Tether damping c of Eq. 1, N·s/m.
pub const DAMPING: Bounds = Bounds::new(0.0, 1e12, "N·s/m", "up to 1e13 times the paper's 0.1");
/// Damping ratio of the lowest stretching mode (`tether.damping_ratio`).
pub const DAMPING_RATIO: Bounds = Bounds::new(
    0.0,
    1.0,
    "of critical",
    "1 is critical damping of the lowest stretching mode",
);
/// Baumgarte natural frequency, 1/s.
pub const BAUMGARTE: Bounds = Bounds::new(
    0.0,
    1e6,
    "1/s",
    "useful values are 1-100; its square enters the joint accelerations",
);
/// Radius of gyration √(I/m) of every principal moment of a body, m (the box inertia of edges
/// within [`LENGTH`] has at least 4.1e-7 m).
pub const RADIUS_OF_GYRATION: Bounds =
    Bounds::new(1e-7, 1e9, "m", "the body sizes allowed for box edges");
/// Initial engineering strain of the sub-tethers (`configuration.sub_tether_stretch`): at most
/// the 10 % `System::new` accepts for any tether.
pub const SUB_TETHER_STRETCH: Bounds = Bounds::new(
    0.0,
    0.1,
    "strain",
    "a slack start is not a stretch; beyond 10 % a linear-elastic tether does not apply",
);
/// Speed of light, m/s: no point of the initial state (body velocity, a body's rim |ω|·r, the
/// assembly's rotation |Ω|·extent) may move this fast.
pub const SPEED_OF_LIGHT: f64 = 299_792_458.0;
/// Shortest accepted element (lumped-mass segment L₀/(N + 1), ANCF element L₀/n), m: a
/// continuum tether model does not apply below a micrometre.
pub const MIN_ELEMENT_LENGTH: f64 = 1e-6;
/// Relative tolerance of the geometric checks (symmetry, coplanarity, equidistance, faces).
const GEOMETRY_TOL: f64 = 1e-9;
/// Allowed deviation of |q| from 1 for the orientation quaternions.
pub const QUATERNION_TOL: f64 = 1e-6;

/// Default radius the orbit's `altitude` is measured from (WGS-84 equatorial radius), m.
pub const DEFAULT_EARTH_RADIUS: f64 = 6_378_137.0;
/// Default gravitational parameter (Earth, EGM96/WGS-84), m³/s².
pub const DEFAULT_MU: f64 = 3.986004418e14;
/// Orbit radius, m: from a kilometre (a small asteroid's vicinity) to 1e12 m (beyond Jupiter).
pub const ORBIT_RADIUS: Bounds =
    Bounds::new(1e3, 1e12, "m", "a kilometre to beyond Jupiter's orbit");
/// Gravitational parameter μ, m³/s².
pub const MU: Bounds = Bounds::new(
    1.0,
    1e21,
    "m³/s²",
    "a 15 kt asteroid to 750 times the Sun's 1.3e20",
);
/// Thrust force components, N.
pub const THRUST_FORCE: Bounds = Bounds::new(
    0.0,
    1e9,
    "N",
    "up to a Saturn V's first stage (3.5e7 N) times 30",
);
/// Thrust torque components, N·m.
pub const THRUST_TORQUE: Bounds = Bounds::new(0.0, 1e9, "N·m", "up to 1e9 N·m");
/// Schedule times (start, duration, ramp), s.
pub const SCHEDULE_TIME: Bounds = Bounds::new(0.0, 1e10, "s", "up to 300 years");
/// Default atmosphere density at [`DEFAULT_DENSITY_ALTITUDE`], kg/m³ (Vallado's exponential
/// model, 500 km).
pub const DEFAULT_DENSITY: f64 = 6.967e-13;
/// Default reference altitude of the atmosphere density, m.
pub const DEFAULT_DENSITY_ALTITUDE: f64 = 500e3;
/// Default scale height, m (Vallado, 500–600 km).
pub const DEFAULT_SCALE_HEIGHT: f64 = 63_822.0;
/// Default drag coefficient.
pub const DEFAULT_DRAG_COEFFICIENT: f64 = 2.2;
/// Atmosphere density, kg/m³.
pub const AIR_DENSITY: Bounds = Bounds::new(0.0, 1e3, "kg/m³", "vacuum to 800 times sea level");
/// Scale height, m.
pub const SCALE_HEIGHT: Bounds = Bounds::new(1.0, 1e9, "m", "a metre to 1e9 m");
/// Drag area, m².
pub const DRAG_AREA: Bounds = Bounds::new(0.0, 1e12, "m²", "up to a 1000 km square sail");
/// Drag coefficient.
pub const DRAG_COEFFICIENT: Bounds = Bounds::new(0.0, 100.0, "", "a flat plate's is about 2.2");

/// Reference altitude of the atmosphere density, m.
pub const SCHEDULE_ALTITUDE: Bounds = Bounds::new(0.0, 1e12, "m", "up to the largest orbit radius");

/// Largest proportional gain of the tension law, m/s per N.
pub const CONTROL_GAIN: f64 = 1e6;

/// Tension set-points, N.
pub const TENSION_SET_POINT: Bounds = Bounds::new(0.0, 1e9, "N", "up to 1e9 N");

/// Largest pay-out rate, m/s.
pub const PAYOUT_RATE: f64 = 100.0;

/// Default ramp of a thrust schedule, s.
pub const DEFAULT_RAMP: f64 = 1.0;

/// Default end time, s.
pub const DEFAULT_T_END: f64 = 5.0;
/// Default interior lumped points of the main tether.
pub const DEFAULT_LUMPED_POINTS: usize = 10;
/// Default ANCF elements of the main tether.
pub const DEFAULT_ANCF_ELEMENTS: usize = 7;
/// Default relative tolerance.
pub const DEFAULT_RTOL: f64 = 1e-6;
/// Default absolute position tolerance per unit of rtol, m: atol_position = rtol × this
/// (1e-8 m at rtol 1e-6), so that the absolute tolerances follow rtol.
pub const DEFAULT_ATOL_POSITION: f64 = 1e-2;
/// Default absolute velocity tolerance per unit of rtol, m/s: atol_velocity = rtol × this
/// (1e-6 m/s at rtol 1e-6).
pub const DEFAULT_ATOL_VELOCITY: f64 = 1.0;
/// Default maximum number of steps.
pub const DEFAULT_MAX_STEPS: usize = 1_000_000;
/// Default Baumgarte natural frequency, 1/s.
pub const DEFAULT_BAUMGARTE: f64 = 10.0;
/// Default output interval, s (capped at `t_end`).
pub const DEFAULT_INTERVAL: f64 = 0.01;

/// Field paths set by command-line overrides, with the flag that set them.
pub(crate) type OverriddenFields = Vec<(&'static str, &'static str)>;

/// Writes the overrides into the mirror, so they are validated exactly like file values, and
/// returns which fields they set (for the error messages).
pub(crate) fn apply_overrides(scenario: &mut Scenario, overrides: &Overrides) -> OverriddenFields {
    let mut set = Vec::new();
    if let Some(model) = &overrides.model {
        scenario.model.kind = Some(model.clone());
        set.push(("model.kind", "--model"));
    }
    if let Some(integrator) = &overrides.integrator {
        scenario.solver.integrator = Some(integrator.clone());
        set.push(("solver.integrator", "--integrator"));
    }
    if let Some(t_end) = overrides.t_end {
        scenario.solver.t_end = Some(t_end);
        set.push(("solver.t_end", "--t-end"));
    }
    if let Some(step) = overrides.step {
        scenario.solver.step = Some(step);
        set.push(("solver.step", "--step"));
    }
    if let Some(rtol) = overrides.rtol {
        scenario.solver.rtol = Some(rtol);
        set.push(("solver.rtol", "--rtol"));
    }
    if let Some(atol) = overrides.atol_position {
        scenario.solver.atol_position = Some(atol);
        set.push(("solver.atol_position", "--atol-position"));
    }
    if let Some(atol) = overrides.atol_velocity {
        scenario.solver.atol_velocity = Some(atol);
        set.push(("solver.atol_velocity", "--atol-velocity"));
    }
    if let Some(norm) = &overrides.norm {
        scenario.solver.norm = Some(norm.clone());
        set.push(("solver.norm", "--norm"));
    }
    if let Some(order) = overrides.max_order {
        scenario.solver.max_order = Some(i64::try_from(order).unwrap_or(i64::MAX));
        set.push(("solver.max_order", "--max-order"));
    }
    if let Some(n) = overrides.lumped_points {
        scenario.model.lumped_points = Some(i64::try_from(n).unwrap_or(i64::MAX));
        set.push(("model.lumped_points", "--lumped-points"));
    }
    if let Some(n) = overrides.ancf_elements {
        scenario.model.ancf_elements = Some(i64::try_from(n).unwrap_or(i64::MAX));
        set.push(("model.ancf_elements", "--ancf-elements"));
    }
    set
}

/// Validates the whole mirror.
pub(crate) fn validate(
    scenario: Scenario,
    origin: &Path,
    overridden: &[(&'static str, &'static str)],
) -> Result<Config, ScenarioError> {
    let check = Checker { origin, overridden };
    let name = check.name(scenario.name.as_deref())?;
    let chaser = check.body("chaser", &scenario.chaser)?;
    let target = check.body("target", &scenario.target)?;
    let orbit = match &scenario.orbit {
        None => None,
        Some(table) => Some(check.orbit(table)?),
    };
    if let Some(orbit) = &orbit {
        check.orbit_geometry(orbit, [("chaser", &chaser), ("target", &target)])?;
    }
    if orbit.is_none() {
        for (name, body) in [("chaser", &chaser), ("target", &target)] {
            if let Some(drag) = &body.drag {
                return Err(check.invalid(
                    &format!("{name}.drag_area"),
                    drag.area,
                    "drag needs an [orbit] table (the atmosphere and the orbital velocity)",
                ));
            }
        }
    }
    let tether = check.tether(&scenario.tether, chaser.mass, target.mass)?;
    let solver = check.solver(&scenario.solver)?;
    for (name, body) in [("chaser", &chaser), ("target", &target)] {
        for (i, thrust) in body.thrust.iter().enumerate() {
            let key = |k: &str| format!("{name}.thrust[{i}].{k}");
            let frame = thrust.frame.name();
            match (thrust.frame, orbit.is_some()) {
                (LoadFrame::Orbit, false) => {
                    return Err(check.invalid(
                        &key("frame"),
                        format!("{frame:?}"),
                        "the Hill frame needs an [orbit] table; without one give \"inertial\" or \"body\"",
                    ))
                }
                (LoadFrame::Inertial, true) => {
                    return Err(check.invalid(
                        &key("frame"),
                        format!("{frame:?}"),
                        "with an [orbit] the system frame is the rotating Hill frame; give \"orbit\" or \"body\"",
                    ))
                }
                _ => {}
            }
            if thrust.start >= solver.t_end {
                return Err(check.invalid(
                    &key("start"),
                    thrust.start,
                    format!(
                        "must be before solver.t_end = {} s (a thrust that starts later never acts)",
                        short(solver.t_end)
                    ),
                ));
            }
        }
    }
    let configuration = check.configuration(&scenario.configuration, &target)?;
    let sub_length = match &configuration {
        Configuration::Single => None,
        Configuration::SubTether(geometry) => Some(geometry.length),
    };
    let model = check.model(&scenario.model, tether.length, sub_length)?;
    if model.kind != ModelKind::Ancf {
        // An error, not a warning: a run whose file asks for a cable law it does not get
        // reads as if it had it.
        let only_ancf = |key: &str, value: String| {
            check.invalid(
                key,
                value,
                format!(
                    "applies to the ANCF model only; the {} model ({}) is always engineering strain and tension-only: remove the key or use model.kind = \"ancf\"",
                    model.kind.name(),
                    check.field("model.kind")
                ),
            )
        };
        if tether.material.strain != StrainMeasure::Engineering {
            let name = scenario.tether.strain.clone().unwrap_or_default();
            return Err(only_ancf("tether.strain", format!("{name:?}")));
        }
        if !tether.material.tension_only {
            return Err(only_ancf("tether.tension_only", "false".into()));
        }
    }
    let output = check.output(&scenario.output, solver.t_end)?;
    let initial = check.initial(&scenario.initial, extent(&chaser, &target, &configuration))?;
    let reel = match &scenario.reel {
        None => None,
        Some(table) => Some(check.reel(table, tether.length, solver.t_end)?),
    };
    let control = match &scenario.control {
        None => None,
        Some(table) => Some(check.control(table, reel.as_ref(), solver.t_end)?),
    };
    let values = ConfigValues {
        name,
        chaser,
        target,
        tether,
        configuration,
        model,
        solver,
        initial,
        output,
        orbit,
        reel,
        control,
    };
    // Kept for building variants (scenario::variant); only valid values reach this point.
    let source = toml::to_string(&scenario).ok();
    Ok(Config::validated(values, source, origin))
}

/// A bound on the distance of every material point of the initial state from the system's
/// centre of mass, m: each point (body corners, attachments, anchors, the junction, the tether
/// between them) lies within `R = max over bodies of |position| + max(half-diagonal,
/// |attachment|, |anchor|, |junction|)` of the origin, and so does the centre of mass; two
/// points of the ball are at most 2R apart.
fn extent(chaser: &BodyConfig, target: &BodyConfig, configuration: &Configuration) -> f64 {
    let reach = |body: &BodyConfig| body.half_extents.norm().max(body.attachment.norm());
    let sub_reach = match configuration {
        Configuration::Single => 0.0,
        Configuration::SubTether(g) => g
            .anchors
            .iter()
            .map(|a| a.norm())
            .fold(g.junction.norm(), f64::max),
    };
    let chaser_r = chaser.position.norm() + reach(chaser);
    let target_r = target.position.norm() + reach(target).max(sub_reach);
    2.0 * chaser_r.max(target_r)
}

/// The number of output samples 0, Δ, 2Δ, …, t_end (t_end always included, as
/// `SolveOptions::output_times` makes them), in floating point so that no count overflows:
/// ⌊t_end/Δ⌋ + 1, plus 1 when t_end is not a multiple of Δ (within 1e-9 Δ).
pub fn output_samples(t_end: f64, interval: f64) -> f64 {
    let whole = (t_end / interval).floor();
    let partial = t_end - whole * interval > 1e-9 * interval;
    whole + if partial { 2.0 } else { 1.0 }
}

/// `must be in [min, max] (unit): why` for a value outside `bounds`.
fn out_of_range(bounds: Bounds) -> String {
    format!(
        "must be in [{}, {}] ({}): {}",
        short(bounds.min),
        short(bounds.max),
        bounds.unit,
        bounds.why
    )
}

/// A count computed in floating point: exact up to 2⁵³, else to four digits (`5.000e300`).
pub fn count(n: f64) -> String {
    if !n.is_finite() {
        "more than 1e308".to_string()
    } else if n < 9e15 {
        format!("{n}")
    } else {
        format!("{n:.3e}")
    }
}

/// `x` as `0.1`, `100` or `1e15`: plain between 1e-4 and 1e6, else in exponent form; both
/// are the shortest form that reads back as `x`, so nothing is rounded. NaN and ±inf as Rust
/// writes them.
pub fn short(x: f64) -> String {
    if x == 0.0 || !x.is_finite() || (1e-4..1e6).contains(&x.abs()) {
        x.to_string()
    } else {
        format!("{x:e}")
    }
}

/// Why `name` cannot be a folder name inside `out/` (`None` if it can): empty, `.` / `..` or
/// only dots (they escape the folder or are refused on Windows), a path separator or drive
/// colon (`/`, `\`, `:`), a control character, or longer than the 255 bytes file systems allow.
pub fn folder_name_problem(name: &str) -> Option<&'static str> {
    if name.trim().is_empty() {
        Some("is empty")
    } else if name.chars().all(|c| c == '.') {
        Some("is only dots (\".\" and \"..\" leave the output folder)")
    } else if name.chars().any(|c| matches!(c, '/' | '\\' | ':')) {
        Some("contains a path separator or drive colon")
    } else if name.chars().any(char::is_control) {
        Some("contains a control character")
    } else if name.len() > 255 {
        Some("is longer than 255 bytes")
    } else {
        None
    }
}

/// A value as shown in a message: numbers in [`short`] form, text as it is.
trait Shown {
    fn shown(&self) -> String;
}

impl Shown for f64 {
    fn shown(&self) -> String {
        short(*self)
    }
}

impl Shown for i64 {
    fn shown(&self) -> String {
        self.to_string()
    }
}

impl Shown for usize {
    fn shown(&self) -> String {
        self.to_string()
    }
}

impl Shown for &str {
    fn shown(&self) -> String {
        self.to_string()
    }
}

impl Shown for String {
    fn shown(&self) -> String {
        self.clone()
    }
}

/// `[a, b, c]` with each component in [`short`] form.
fn list(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(|v| short(*v)).collect();
    format!("[{}]", items.join(", "))
}

/// `[[..], [..], ..]`.
fn nested<const N: usize>(rows: &[[f64; N]]) -> String {
    let items: Vec<String> = rows.iter().map(|r| list(r)).collect();
    format!("[{}]", items.join(", "))
}

/// `must be COND (UNIT)`, or `must be finite and COND (UNIT)` for NaN / ±inf.
fn requirement(x: f64, condition: &str, unit: &str) -> String {
    let finite = if x.is_finite() { "" } else { "finite and " };
    if unit.is_empty() {
        format!("must be {finite}{condition}")
    } else {
        format!("must be {finite}{condition} ({unit})")
    }
}

struct Checker<'a> {
    origin: &'a Path,
    overridden: &'a [(&'static str, &'static str)],
}

impl Checker<'_> {
    /// The field path as shown in messages: `model.lumped_points (--lumped-points)` when a
    /// command-line override set it.
    fn field(&self, path: &str) -> String {
        match self.overridden.iter().find(|(field, _)| *field == path) {
            Some((_, flag)) => format!("{path} ({flag})"),
            None => path.to_string(),
        }
    }

    fn invalid(&self, field: &str, value: impl Shown, allowed: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            path: self.origin.to_path_buf(),
            field: self.field(field),
            value: value.shown(),
            allowed: allowed.into(),
        }
    }

    fn positive(&self, field: &str, x: f64, unit: &str) -> Result<f64, ScenarioError> {
        if x.is_finite() && x > 0.0 {
            Ok(x)
        } else {
            Err(self.invalid(field, x, requirement(x, "> 0", unit)))
        }
    }

    fn non_negative(&self, field: &str, x: f64, unit: &str) -> Result<f64, ScenarioError> {
        if x.is_finite() && x >= 0.0 {
            Ok(x)
        } else {
            Err(self.invalid(field, x, requirement(x, ">= 0", unit)))
        }
    }

    /// A value > 0 (>= 0 when `bounds.min` is 0) within `bounds`.
    fn bounded(&self, field: &str, x: f64, bounds: Bounds) -> Result<f64, ScenarioError> {
        let Bounds { min, max, unit, .. } = bounds;
        if min == 0.0 {
            self.non_negative(field, x, unit)?;
        } else {
            self.positive(field, x, unit)?;
        }
        if (min..=max).contains(&x) {
            Ok(x)
        } else {
            Err(self.invalid(field, x, out_of_range(bounds)))
        }
    }

    /// A length within [`LENGTH`], m.
    fn length(&self, field: &str, x: f64) -> Result<f64, ScenarioError> {
        self.bounded(field, x, LENGTH)
    }

    fn vector(&self, field: &str, v: [f64; 3], unit: &str) -> Result<Vector3<f64>, ScenarioError> {
        if v.iter().all(|x| x.is_finite()) {
            Ok(Vector3::from(v))
        } else {
            Err(self.invalid(
                field,
                list(&v),
                format!("every component must be finite ({unit})"),
            ))
        }
    }

    /// A position, attachment or anchor: finite, every coordinate within ±[`LENGTH`]`.max`.
    fn point(&self, field: &str, v: [f64; 3]) -> Result<Vector3<f64>, ScenarioError> {
        let p = self.vector(field, v, "m")?;
        if p.amax() <= LENGTH.max {
            Ok(p)
        } else {
            Err(self.invalid(
                field,
                list(&v),
                format!(
                    "every coordinate must be within ±{} m ({})",
                    short(LENGTH.max),
                    LENGTH.why
                ),
            ))
        }
    }

    /// A finite vector whose speed `|v|·lever` (m/s; `lever` 1 for a velocity, the body's
    /// radius for an angular velocity) is below [`SPEED_OF_LIGHT`]; `how` says how the speed
    /// follows from |v|.
    fn below_light(
        &self,
        field: &str,
        v: [f64; 3],
        unit: &str,
        lever: f64,
        how: &str,
    ) -> Result<Vector3<f64>, ScenarioError> {
        let w = self.vector(field, v, unit)?;
        // |w| scaled by its largest component, so that 1e308 components do not overflow.
        let largest = w.amax();
        let magnitude = if largest > 0.0 {
            largest * (w / largest).norm()
        } else {
            0.0
        };
        let speed = magnitude * lever;
        if speed < SPEED_OF_LIGHT {
            Ok(w)
        } else {
            Err(self.invalid(
                field,
                list(&v),
                format!(
                    "{how} = {} m/s: must be below the speed of light ({SPEED_OF_LIGHT} m/s)",
                    short(speed)
                ),
            ))
        }
    }

    fn count(
        &self,
        field: &str,
        value: Option<i64>,
        default: usize,
    ) -> Result<usize, ScenarioError> {
        match value {
            None => Ok(default),
            Some(n) if (1..=MAX_COUNT).contains(&n) => Ok(n as usize),
            Some(n) => Err(self.invalid(
                field,
                n,
                format!("must be in 1..={MAX_COUNT} (the limit per tether: far beyond any converged discretisation, it keeps a typo from exhausting memory)"),
            )),
        }
    }

    /// The scenario name: it names the default output folder `out/<name>`, so it must be one
    /// plain folder name (see [`folder_name_problem`]); the file stem when absent.
    fn name(&self, name: Option<&str>) -> Result<String, ScenarioError> {
        let (name, value) = match name {
            Some(name) => (name.to_string(), format!("{name:?}")),
            None => {
                let stem = self
                    .origin
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                if stem.is_empty() {
                    return Ok("scenario".to_string());
                }
                let value = format!("(not given; the file stem) {stem:?}");
                (stem, value)
            }
        };
        match folder_name_problem(&name) {
            None => Ok(name),
            Some(problem) => Err(self.invalid(
                "name",
                value,
                format!("{problem}; it names the output folder out/<name>, so it must be non-empty, at most 255 bytes, not \".\" or \"..\", and without '/', '\\', ':' or control characters"),
            )),
        }
    }

    fn body(&self, body: &str, table: &BodyTable) -> Result<BodyConfig, ScenarioError> {
        let f = |key: &str| format!("{body}.{key}");
        let mass = self.bounded(&f("mass"), table.mass, MASS)?;
        let edges = match (table.cube_edge, table.size) {
            (Some(a), None) => Vector3::repeat(self.length(&f("cube_edge"), a)?),
            (None, Some(size)) => {
                if let Some(&bad) = size.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
                    return Err(self.invalid(
                        &f("size"),
                        list(&size),
                        format!("every edge {}", requirement(bad, "> 0", "m")),
                    ));
                }
                if size.iter().any(|x| !(LENGTH.min..=LENGTH.max).contains(x)) {
                    return Err(self.invalid(
                        &f("size"),
                        list(&size),
                        format!("every edge {}", out_of_range(LENGTH)),
                    ));
                }
                Vector3::from(size)
            }
            (Some(a), Some(_)) => {
                return Err(self.invalid(
                    &f("cube_edge"),
                    a,
                    format!("give exactly one of `{}` and `{}`, not both", f("cube_edge"), f("size")),
                ))
            }
            (None, None) => {
                return Err(self.invalid(
                    &f("cube_edge"),
                    "(missing)",
                    format!(
                        "required: give `{}` (m, > 0) or `{}` = [a, b, c] (m, > 0); the box is drawn and gives the default inertia",
                        f("cube_edge"),
                        f("size")
                    ),
                ))
            }
        };
        let (a2, b2, c2) = (edges.x * edges.x, edges.y * edges.y, edges.z * edges.z);
        let box_inertia = Matrix3::from_diagonal(&Vector3::new(
            mass / 12.0 * (b2 + c2),
            mass / 12.0 * (a2 + c2),
            mass / 12.0 * (a2 + b2),
        ));
        let inertia = match table.inertia {
            None => box_inertia,
            Some(rows) => self.inertia(&f("inertia"), rows, mass)?,
        };
        let position = self.point(&f("position"), table.position)?;
        let orientation = match table.orientation {
            None => UnitQuaternion::identity(),
            Some(q) => self.quaternion(&f("orientation"), q)?,
        };
        let velocity = match table.velocity {
            None => Vector3::zeros(),
            Some(v) => self.below_light(&f("velocity"), v, "m/s", 1.0, "|v|")?,
        };
        let radius = edges.norm() / 2.0;
        let angular_velocity = match table.angular_velocity {
            None => Vector3::zeros(),
            Some(w) => self.below_light(
                &f("angular_velocity"),
                w,
                "rad/s",
                radius,
                &format!(
                    "the rim speed |ω|·r at the half-diagonal r = {} m",
                    short(radius)
                ),
            )?,
        };
        let attachment = self.point(&f("attachment"), table.attachment)?;
        let thrust = table
            .thrust
            .iter()
            .enumerate()
            .map(|(i, t)| self.thrust(&format!("{body}.thrust[{i}]"), t))
            .collect::<Result<Vec<_>, _>>()?;
        let drag = match (table.drag_area, table.drag_coefficient) {
            (None, None) => None,
            (None, Some(c)) => {
                return Err(self.invalid(
                    &f("drag_coefficient"),
                    c,
                    format!("needs `{}` (m²)", f("drag_area")),
                ))
            }
            (Some(a), c) => Some(DragConfig {
                area: self.bounded(&f("drag_area"), a, DRAG_AREA)?,
                coefficient: match c {
                    None => DEFAULT_DRAG_COEFFICIENT,
                    Some(c) => self.bounded(&f("drag_coefficient"), c, DRAG_COEFFICIENT)?,
                },
            }),
        };
        Ok(BodyConfig {
            mass,
            inertia,
            half_extents: edges / 2.0,
            position,
            orientation,
            velocity,
            angular_velocity,
            attachment,
            thrust,
            drag,
        })
    }

    /// A vector whose every component's magnitude lies within `bounds`.
    fn bounded_vector(
        &self,
        field: &str,
        v: [f64; 3],
        bounds: Bounds,
    ) -> Result<Vector3<f64>, ScenarioError> {
        let x = self.vector(field, v, bounds.unit)?;
        if x.amax() <= bounds.max {
            Ok(x)
        } else {
            Err(self.invalid(
                field,
                list(&v),
                format!(
                    "every component must be within ±{} {} ({})",
                    short(bounds.max),
                    bounds.unit,
                    bounds.why
                ),
            ))
        }
    }

    /// One `[[<body>.thrust]]` table, `prefix` its dotted path (`chaser.thrust[0]`).
    fn thrust(&self, prefix: &str, table: &ThrustTable) -> Result<ThrustConfig, ScenarioError> {
        let f = |key: &str| format!("{prefix}.{key}");
        let force = match table.force {
            None => Vector3::zeros(),
            Some(v) => self.bounded_vector(&f("force"), v, THRUST_FORCE)?,
        };
        let torque = match table.torque {
            None => Vector3::zeros(),
            Some(v) => self.bounded_vector(&f("torque"), v, THRUST_TORQUE)?,
        };
        let frame = match table.frame.as_deref() {
            None => LoadFrame::Body,
            Some(name) => name.parse().map_err(|e: UnknownName| {
                self.invalid(
                    &f("frame"),
                    format!("{name:?}"),
                    allowed_sentence(&e.allowed),
                )
            })?,
        };
        let (start, duration, ramp) =
            self.schedule(prefix, table.start, table.duration, table.ramp, "thrust")?;
        Ok(ThrustConfig {
            force,
            torque,
            frame,
            start,
            duration,
            ramp,
        })
    }

    /// The switch of a `[[<body>.thrust]]` or `[[reel.payout]]` (`what`): start, duration and
    /// ramp under `prefix`, with their defaults (0, never ends, [`DEFAULT_RAMP`]).
    fn schedule(
        &self,
        prefix: &str,
        start: Option<f64>,
        duration: Option<f64>,
        ramp: Option<f64>,
        what: &str,
    ) -> Result<(f64, f64, f64), ScenarioError> {
        let f = |key: &str| format!("{prefix}.{key}");
        let start = match start {
            None => 0.0,
            Some(x) => self.bounded(&f("start"), x, SCHEDULE_TIME)?,
        };
        let ramp = match ramp {
            None => DEFAULT_RAMP,
            Some(x) if x.is_finite() && x > 0.0 => self.bounded(&f("ramp"), x, SCHEDULE_TIME)?,
            Some(x) => {
                return Err(self.invalid(
                    &f("ramp"),
                    x,
                    requirement(
                        x,
                        &format!("> 0 (the {what} is switched by a smooth ramp of this length; a jump would be stepped across blindly)"),
                        "s",
                    ),
                ))
            }
        };
        let duration = match duration {
            None => f64::INFINITY,
            Some(x) => {
                let d = self.bounded(&f("duration"), x, SCHEDULE_TIME)?;
                if d < 2.0 * ramp {
                    return Err(self.invalid(
                        &f("duration"),
                        x,
                        format!(
                            "must be >= 2·ramp = {} s (a ramp up and a ramp down of {} s each)",
                            short(2.0 * ramp),
                            short(ramp)
                        ),
                    ));
                }
                d
            }
        };
        Ok((start, duration, ramp))
    }

    /// `[reel]`, with the main tether's natural length `length` (m) and the run's end
    /// `t_end` (s).
    fn reel(
        &self,
        table: &ReelTable,
        length: f64,
        t_end: f64,
    ) -> Result<ReelConfig, ScenarioError> {
        let capacity = match table.capacity {
            None => f64::INFINITY,
            Some(x) => {
                let c = self.length("reel.capacity", x)?;
                if c < length {
                    return Err(self.invalid(
                        "reel.capacity",
                        x,
                        format!(
                            "must be >= tether.length = {} m (the deployed tether is part of it)",
                            short(length)
                        ),
                    ));
                }
                c
            }
        };
        let mut payout = Vec::with_capacity(table.payout.len());
        for (i, p) in table.payout.iter().enumerate() {
            let prefix = format!("reel.payout[{i}]");
            let key = format!("{prefix}.rate");
            let rate = match p.rate {
                None => {
                    return Err(self.invalid(
                        &key,
                        "missing",
                        "is required: the pay-out rate in m/s (> 0 pays out, < 0 reels in)",
                    ))
                }
                Some(r) if r.is_finite() && r.abs() <= PAYOUT_RATE => r,
                Some(r) => {
                    return Err(self.invalid(
                        &key,
                        r,
                        format!("must be finite and within ±{} m/s", short(PAYOUT_RATE)),
                    ))
                }
            };
            let (start, duration, ramp) =
                self.schedule(&prefix, p.start, p.duration, p.ramp, "pay-out")?;
            if start >= t_end {
                return Err(self.invalid(
                    &format!("{prefix}.start"),
                    start,
                    format!(
                        "must be before solver.t_end = {} s (a pay-out that starts later never acts)",
                        short(t_end)
                    ),
                ));
            }
            payout.push(PayoutConfig {
                rate,
                start,
                duration,
                ramp,
            });
        }
        Ok(ReelConfig { capacity, payout })
    }

    /// `[control]`, with the validated `[reel]` and the run's end `t_end` (s).
    fn control(
        &self,
        table: &ControlTable,
        reel: Option<&ReelConfig>,
        t_end: f64,
    ) -> Result<ControlConfig, ScenarioError> {
        let period = match table.period {
            None => {
                return Err(self.invalid(
                    "control.period",
                    "missing",
                    "is required: the control period in s (commands are held between updates)",
                ))
            }
            Some(x) => {
                let p = self.bounded("control.period", x, SCHEDULE_TIME)?;
                if p == 0.0 || p > t_end {
                    return Err(self.invalid(
                        "control.period",
                        x,
                        format!("must be > 0 and <= solver.t_end = {} s", short(t_end)),
                    ));
                }
                p
            }
        };
        let law = table.law.as_deref().unwrap_or("");
        // A time (s) of the loop, at least two periods: `what` is faster than the updates
        // otherwise, and unstable.
        let two_periods = |key: &str, x: f64, what: &str| -> Result<f64, ScenarioError> {
            let field = format!("control.{key}");
            let tau = self.bounded(&field, x, SCHEDULE_TIME)?;
            if tau < 2.0 * period {
                return Err(self.invalid(
                    &field,
                    x,
                    format!(
                        "must be >= 2·control.period = {} s ({what} faster than its updates is unstable)",
                        short(2.0 * period)
                    ),
                ));
            }
            Ok(tau)
        };
        let time_constant = match table.time_constant {
            None => 10.0 * period,
            Some(x) => two_periods("time_constant", x, "a loop")?,
        };
        let required = |key: &str, what: &str| {
            self.invalid(
                &format!("control.{key}"),
                "missing",
                format!("is required by law {law:?}: {what}"),
            )
        };
        let only = |key: &str, value: Option<f64>, laws: &str| match value {
            Some(x) => Err(self.invalid(
                &format!("control.{key}"),
                x,
                format!("applies to law {laws} only, not {law:?}: remove it"),
            )),
            None => Ok(()),
        };
        // The reel a law that commands its rate needs: one without schedules.
        let reel_for = |law: &str| -> Result<(), ScenarioError> {
            let Some(reel) = reel else {
                return Err(self.invalid(
                    "control.law",
                    format!("{law:?}"),
                    if law == "detumble" {
                        "acts through the reel with actuator \"reel\" (the default): add a [reel] table, or set control.actuator = \"thrust\""
                    } else {
                        "acts through the reel: add a [reel] table"
                    },
                ));
            };
            if !reel.payout.is_empty() {
                return Err(self.invalid(
                    "control.law",
                    format!("{law:?}"),
                    "commands the reel's rate: remove the [[reel.payout]] schedules (the controller and a schedule would both drive it)",
                ));
            }
            Ok(())
        };
        let max_rate = || match table.max_rate {
            None => Ok(1.0),
            Some(x) if x > 0.0 && x <= PAYOUT_RATE => Ok(x),
            Some(x) => Err(self.invalid(
                "control.max_rate",
                x,
                format!(
                    "must be > 0 and <= {} m/s (a reel that cannot move holds nothing)",
                    short(PAYOUT_RATE)
                ),
            )),
        };
        let max_force = || match table.max_force {
            None => Err(required(
                "max_force",
                "the chaser thruster's largest force, N",
            )),
            Some(x) if x > 0.0 && x <= THRUST_FORCE.max => Ok(x),
            Some(x) => Err(self.invalid(
                "control.max_force",
                x,
                format!(
                    "must be > 0 and <= {} N (a thruster that cannot push holds nothing)",
                    short(THRUST_FORCE.max)
                ),
            )),
        };
        let detumble_only = |key: &str, value: Option<f64>| only(key, value, "\"detumble\"");
        if law != "detumble" {
            detumble_only("damping", table.damping)?;
            detumble_only("min_tension", table.min_tension)?;
            detumble_only("max_tension", table.max_tension)?;
            detumble_only("distance_time_constant", table.distance_time_constant)?;
            if let Some(a) = &table.actuator {
                return Err(self.invalid(
                    "control.actuator",
                    format!("{a:?}"),
                    format!("applies to law \"detumble\" only, not {law:?}: remove it"),
                ));
            }
        }
        let law = match law {
            "tension" => {
                only("max_force", table.max_force, "\"distance\" and \"detumble\"")?;
                reel_for(law)?;
                let set_point = match table.set_point {
                    None => return Err(required("set_point", "the tension to hold at the reel, N")),
                    Some(x) => self.bounded("control.set_point", x, TENSION_SET_POINT)?,
                };
                let integral_time = match table.integral_time {
                    None => None,
                    Some(x) => Some(two_periods("integral_time", x, "an integral")?),
                };
                let gain = match table.gain {
                    None => None,
                    Some(x) if x > 0.0 && x <= CONTROL_GAIN => Some(x),
                    Some(x) => {
                        return Err(self.invalid(
                            "control.gain",
                            x,
                            format!("must be > 0 and <= {} m/s per N", short(CONTROL_GAIN)),
                        ))
                    }
                };
                ControlLaw::Tension {
                    set_point,
                    gain,
                    time_constant,
                    integral_time,
                    max_rate: max_rate()?,
                }
            }
            "distance" => {
                only("gain", table.gain, "\"tension\"")?;
                only("integral_time", table.integral_time, "\"tension\"")?;
                only("max_rate", table.max_rate, "\"tension\" and \"detumble\"")?;
                let set_point = match table.set_point {
                    None => {
                        return Err(required(
                            "set_point",
                            "the chaser–target centre distance to hold, m",
                        ))
                    }
                    Some(x) => self.length("control.set_point", x)?,
                };
                ControlLaw::Distance {
                    set_point,
                    time_constant,
                    max_force: max_force()?,
                }
            }
            "detumble" => {
                only("gain", table.gain, "\"tension\"")?;
                only("integral_time", table.integral_time, "\"tension\"")?;
                let actuator = match table.actuator.as_deref() {
                    None | Some("reel") => DetumbleActuator::Reel,
                    Some("thrust") => DetumbleActuator::Thrust,
                    Some(a) => {
                        return Err(self.invalid(
                            "control.actuator",
                            format!("{a:?}"),
                            "must be \"reel\" (the reel regulates the tension, the thrust tows) or \"thrust\" (the thrust alone, the tether's length fixed)",
                        ))
                    }
                };
                match actuator {
                    DetumbleActuator::Reel => reel_for(law)?,
                    DetumbleActuator::Thrust => {
                        for (key, value) in [
                            ("max_rate", table.max_rate),
                            ("distance_time_constant", table.distance_time_constant),
                        ] {
                            if let Some(x) = value {
                                return Err(self.invalid(
                                    &format!("control.{key}"),
                                    x,
                                    "applies to actuator \"reel\" only, not \"thrust\" (the tether's length is fixed and the thrust regulates the tension): remove it",
                                ));
                            }
                        }
                        if let Some(reel) = reel.filter(|r| !r.payout.is_empty()) {
                            return Err(self.invalid(
                                "control.actuator",
                                "\"thrust\"",
                                format!("keeps the tether's length fixed: remove the {} [[reel.payout]] schedule(s)", reel.payout.len()),
                            ));
                        }
                    }
                }
                // A positive value up to TENSION_SET_POINT's bound, required.
                let positive = |key: &str, value: Option<f64>, what: &str, unit: &str, why: &str| match value {
                    None => Err(required(key, what)),
                    Some(x) if x > 0.0 && x <= TENSION_SET_POINT.max => Ok(x),
                    Some(x) => Err(self.invalid(
                        &format!("control.{key}"),
                        x,
                        format!("must be > 0 and <= {} {unit}{why}", short(TENSION_SET_POINT.max)),
                    )),
                };
                let set_point = positive(
                    "set_point",
                    table.set_point,
                    "the mean tension T0 the damping term varies about, N",
                    "N",
                    " (a slack tether exerts no torque)",
                )?;
                let damping = positive(
                    "damping",
                    table.damping,
                    "the tension per unit rate of the pull point towards the chaser, N per m/s",
                    "N per m/s",
                    "",
                )?;
                let min_tension = match table.min_tension {
                    None => 0.0,
                    Some(x) if (0.0..=set_point).contains(&x) => x,
                    Some(x) => {
                        return Err(self.invalid(
                            "control.min_tension",
                            x,
                            format!("must be >= 0 and <= control.set_point = {} N", short(set_point)),
                        ))
                    }
                };
                let max_tension = match table.max_tension {
                    None => 10.0 * set_point,
                    Some(x) if x >= set_point && x <= TENSION_SET_POINT.max => x,
                    Some(x) => {
                        return Err(self.invalid(
                            "control.max_tension",
                            x,
                            format!(
                                "must be >= control.set_point = {} N and <= {} N",
                                short(set_point),
                                short(TENSION_SET_POINT.max)
                            ),
                        ))
                    }
                };
                ControlLaw::Detumble(DetumbleConfig {
                    actuator,
                    set_point,
                    damping,
                    min_tension,
                    max_tension,
                    time_constant,
                    max_rate: match actuator {
                        DetumbleActuator::Reel => max_rate()?,
                        DetumbleActuator::Thrust => 0.0,
                    },
                    distance_time_constant: match table.distance_time_constant {
                        None => 10.0,
                        Some(x) => two_periods("distance_time_constant", x, "a loop")?,
                    },
                    max_force: max_force()?,
                })
            }
            _ => {
                return Err(self.invalid(
                    "control.law",
                    format!("{law:?}"),
                    "must be \"tension\" (tension set-point tracking through the reel), \"distance\" (distance keeping by the chaser's thrust) or \"detumble\" (detumbling the target by the tether's tension)",
                ))
            }
        };
        Ok(ControlConfig { period, law })
    }

    /// `[orbit]`.
    fn orbit(&self, table: &OrbitTable) -> Result<OrbitConfig, ScenarioError> {
        let earth_radius = match table.earth_radius {
            None => DEFAULT_EARTH_RADIUS,
            Some(x) => self.bounded("orbit.earth_radius", x, ORBIT_RADIUS)?,
        };
        let radius = match (table.altitude, table.radius) {
            (Some(h), None) => {
                if !h.is_finite() || h < 0.0 {
                    return Err(self.invalid("orbit.altitude", h, requirement(h, ">= 0", "m")));
                }
                let r = earth_radius + h;
                if r > ORBIT_RADIUS.max {
                    return Err(self.invalid(
                        "orbit.altitude",
                        h,
                        format!(
                            "earth_radius + altitude must be at most {} m ({})",
                            short(ORBIT_RADIUS.max),
                            ORBIT_RADIUS.why
                        ),
                    ));
                }
                r
            }
            (None, Some(r)) => {
                let r = self.bounded("orbit.radius", r, ORBIT_RADIUS)?;
                if r < earth_radius {
                    return Err(self.invalid(
                        "orbit.radius",
                        r,
                        format!(
                            "must be at least orbit.earth_radius = {} m (the orbit would run inside the Earth)",
                            short(earth_radius)
                        ),
                    ));
                }
                r
            }
            (Some(h), Some(_)) => {
                return Err(self.invalid(
                    "orbit.altitude",
                    h,
                    "give exactly one of `orbit.altitude` and `orbit.radius`, not both",
                ))
            }
            (None, None) => {
                return Err(self.invalid(
                    "orbit.altitude",
                    "(missing)",
                    "required: give `orbit.altitude` (m above orbit.earth_radius) or `orbit.radius` (m)",
                ))
            }
        };
        let mu = match table.mu {
            None => DEFAULT_MU,
            Some(x) => self.bounded("orbit.mu", x, MU)?,
        };
        let gravity = match table.gravity.as_deref() {
            None => GravityModel::default(),
            Some(name) => name.parse().map_err(|e: UnknownName| {
                self.invalid(
                    "orbit.gravity",
                    format!("{name:?}"),
                    allowed_sentence(&e.allowed),
                )
            })?,
        };
        let atmosphere = AtmosphereConfig {
            earth_radius,
            density: match table.density {
                None => DEFAULT_DENSITY,
                Some(x) => self.bounded("orbit.density", x, AIR_DENSITY)?,
            },
            density_altitude: match table.density_altitude {
                None => DEFAULT_DENSITY_ALTITUDE,
                Some(x) => self.bounded("orbit.density_altitude", x, SCHEDULE_ALTITUDE)?,
            },
            scale_height: match table.scale_height {
                None => DEFAULT_SCALE_HEIGHT,
                Some(x) => self.bounded("orbit.scale_height", x, SCALE_HEIGHT)?,
            },
        };
        Ok(OrbitConfig {
            radius,
            mu,
            gravity,
            atmosphere,
        })
    }

    /// The bodies against the orbit: each body's centre at least `orbit.earth_radius` from
    /// the Earth's centre (the Hill frame's origin is R₀ out along x), and, for a body with
    /// drag, a finite atmospheric density there within [`AIR_DENSITY`].
    fn orbit_geometry(
        &self,
        orbit: &OrbitConfig,
        bodies: [(&str, &BodyConfig); 2],
    ) -> Result<(), ScenarioError> {
        let air = &orbit.atmosphere;
        for (name, body) in bodies {
            let centre = Vector3::new(orbit.radius, 0.0, 0.0) + body.position;
            let distance = centre.norm();
            if distance < air.earth_radius {
                return Err(self.invalid(
                    &format!("{name}.position"),
                    list(body.position.as_slice()),
                    format!(
                        "puts the {name} {} m from the Earth's centre, inside orbit.earth_radius = {} m (the Hill frame's origin is on the orbit, orbit radius {} m out along x)",
                        short(distance),
                        short(air.earth_radius),
                        short(orbit.radius)
                    ),
                ));
            }
            if body.drag.is_some() {
                let h = distance - air.earth_radius;
                let rho = air.density * (-(h - air.density_altitude) / air.scale_height).exp();
                if rho.is_nan() || rho > AIR_DENSITY.max {
                    return Err(self.invalid(
                        "orbit.scale_height",
                        air.scale_height,
                        format!(
                            "gives the {name}'s drag a density ρ0·exp(−(h − h0)/H) = {} kg/m³ at its altitude h = {} m: must be at most {} kg/m³ ({})",
                            short(rho),
                            short(h),
                            short(AIR_DENSITY.max),
                            AIR_DENSITY.why
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Symmetric (within 1e-9 of the largest entry; then symmetrised), positive definite,
    /// principal moments satisfying the triangle inequalities, and every principal moment's
    /// radius of gyration √(I/m) within [`RADIUS_OF_GYRATION`].
    fn inertia(
        &self,
        field: &str,
        rows: [[f64; 3]; 3],
        mass: f64,
    ) -> Result<Matrix3<f64>, ScenarioError> {
        let value = nested(&rows);
        if rows.iter().flatten().any(|x| !x.is_finite()) {
            return Err(self.invalid(field, value, "every entry must be finite (kg m²)"));
        }
        let m = Matrix3::from_fn(|r, c| rows[r][c]);
        let scale = m.amax();
        let asymmetry = (m - m.transpose()).amax();
        if asymmetry > GEOMETRY_TOL * scale {
            return Err(self.invalid(
                field,
                value,
                format!("must be symmetric (kg m²): largest |I_ij - I_ji| = {asymmetry}"),
            ));
        }
        let sym = (m + m.transpose()) / 2.0;
        let mut moments: Vec<f64> = SymmetricEigen::new(sym)
            .eigenvalues
            .iter()
            .copied()
            .collect();
        moments.sort_by(f64::total_cmp);
        if moments[0] <= 0.0 {
            return Err(self.invalid(
                field,
                value,
                format!(
                    "must be positive definite (kg m²): principal moments {}",
                    list(&moments)
                ),
            ));
        }
        let trace: f64 = moments.iter().sum();
        if moments[2] > moments[0] + moments[1] + GEOMETRY_TOL * trace {
            return Err(self.invalid(
                field,
                value,
                format!(
                    "principal moments {} (kg m²) must satisfy the triangle inequality I3 <= I1 + I2 of a physical body",
                    list(&moments)
                ),
            ));
        }
        let gyration = [moments[0], moments[2]].map(|i| (i / mass).sqrt());
        let range = RADIUS_OF_GYRATION.min..=RADIUS_OF_GYRATION.max;
        if !gyration.iter().all(|r| range.contains(r)) {
            return Err(self.invalid(
                field,
                value,
                format!(
                    "principal moments {} (kg m²) give radii of gyration √(I/m) from {} to {} m: {}",
                    list(&moments),
                    short(gyration[0]),
                    short(gyration[1]),
                    out_of_range(RADIUS_OF_GYRATION)
                ),
            ));
        }
        Ok(sym)
    }

    fn quaternion(&self, field: &str, q: [f64; 4]) -> Result<UnitQuaternion<f64>, ScenarioError> {
        let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        if !(norm.is_finite() && (norm - 1.0).abs() <= QUATERNION_TOL) {
            return Err(self.invalid(
                field,
                list(&q),
                format!(
                    "must be a unit quaternion [w, x, y, z] (|q| within 1e-6 of 1), |q| = {norm}"
                ),
            ));
        }
        Ok(UnitQuaternion::from_quaternion(Quaternion::new(
            q[0], q[1], q[2], q[3],
        )))
    }

    /// `[tether]`; the bodies' masses (kg) set the lowest stretching mode a `damping_ratio` is
    /// given for.
    fn tether(
        &self,
        table: &TetherTable,
        chaser_mass: f64,
        target_mass: f64,
    ) -> Result<TetherConfig, ScenarioError> {
        let length = self.length("tether.length", table.length)?;
        let youngs_modulus = self.bounded(
            "tether.youngs_modulus",
            table.youngs_modulus,
            YOUNGS_MODULUS,
        )?;
        let (diameter, area) =
            match (table.diameter, table.area) {
                (Some(d), None) => {
                    let d = self.bounded("tether.diameter", d, DIAMETER)?;
                    (d, std::f64::consts::PI * d * d / 4.0)
                }
                (None, Some(a)) => {
                    let a = self.positive("tether.area", a, "m²")?;
                    let d = (4.0 * a / std::f64::consts::PI).sqrt();
                    if !(DIAMETER.min..=DIAMETER.max).contains(&d) {
                        return Err(self.invalid(
                            "tether.area",
                            a,
                            format!(
                                "the equivalent diameter √(4A/π) = {} m {}",
                                short(d),
                                out_of_range(DIAMETER)
                            ),
                        ));
                    }
                    (d, a)
                }
                (Some(d), Some(_)) => return Err(self.invalid(
                    "tether.diameter",
                    d,
                    "give exactly one of `tether.diameter` (m) and `tether.area` (m²), not both",
                )),
                (None, None) => {
                    return Err(self.invalid(
                        "tether.diameter",
                        "(missing)",
                        "required: give `tether.diameter` (m, > 0) or `tether.area` (m², > 0)",
                    ))
                }
            };
        let density = self.bounded("tether.density", table.density, DENSITY)?;
        let damping_ea = match (table.damping, table.damping_ratio) {
            (Some(c), None) => self.bounded("tether.damping", c, DAMPING)? * length,
            (None, Some(zeta)) => {
                let zeta = self.bounded("tether.damping_ratio", zeta, DAMPING_RATIO)?;
                let rod = ElasticRod {
                    length,
                    youngs_modulus,
                    density,
                    area,
                };
                let f1 = rod
                    .tethered(chaser_mass, target_mass, CharacteristicEquation::Exact, 1)
                    .ok()
                    .and_then(|f| f.first().copied())
                    .filter(|f| f.is_finite() && *f > 0.0)
                    .ok_or_else(|| {
                        self.invalid(
                            "tether.damping_ratio",
                            zeta,
                            "the tethered system's lowest stretching mode (Eq. 26) was not found for these masses and this tether",
                        )
                    })?;
                kelvin_voigt_for_ratio(zeta, youngs_modulus * area, f1)
            }
            (Some(c), Some(_)) => {
                return Err(self.invalid(
                    "tether.damping",
                    c,
                    "give exactly one of `tether.damping` (N·s/m) and `tether.damping_ratio`, not both",
                ))
            }
            (None, None) => {
                return Err(self.invalid(
                    "tether.damping",
                    "(missing)",
                    "required: give `tether.damping` (N·s/m, >= 0) or `tether.damping_ratio` (ζ of the lowest stretching mode, in [0, 1])",
                ))
            }
        };
        let bending_stiffness = match table.bending_stiffness {
            None => youngs_modulus * std::f64::consts::PI * diameter.powi(4) / 64.0,
            Some(ei) => {
                let ei = self.non_negative("tether.bending_stiffness", ei, "N·m²")?;
                // The section's radius of gyration √(EI/EA) is a length like any other.
                let ea = youngs_modulus * area;
                let largest = ea * LENGTH.max * LENGTH.max;
                if ei > largest {
                    return Err(self.invalid(
                        "tether.bending_stiffness",
                        ei,
                        format!("must be <= EA·({} m)² = {} N·m² (a section radius of gyration √(EI/EA) of at most {} m, {})", short(LENGTH.max), short(largest), short(LENGTH.max), LENGTH.why),
                    ));
                }
                ei
            }
        };
        // A Kelvin–Voigt material damps every strain with one retardation time η/E.
        let damping_ei = match table.bending_damping.as_deref() {
            None | Some("kelvin-voigt") => bending_stiffness * damping_ea / (youngs_modulus * area),
            Some("none") => 0.0,
            Some(other) => {
                return Err(self.invalid(
                    "tether.bending_damping",
                    format!("{other:?}"),
                    "must be \"kelvin-voigt\" (the axial retardation time η·A/E·A, default) or \"none\"",
                ))
            }
        };
        let strain = match table.strain.as_deref() {
            None => StrainMeasure::default(),
            Some(name) => name.parse().map_err(|e: UnknownName| {
                self.invalid(
                    "tether.strain",
                    format!("{name:?}"),
                    allowed_sentence(&e.allowed),
                )
            })?,
        };
        Ok(TetherConfig {
            material: TetherMaterial {
                youngs_modulus,
                area,
                diameter,
                density,
                damping_ea,
                damping_ratio: table.damping_ratio,
                bending_stiffness,
                damping_ei,
                strain,
                tension_only: table.tension_only.unwrap_or(true),
            },
            length,
        })
    }

    fn configuration(
        &self,
        table: &ConfigurationTable,
        target: &BodyConfig,
    ) -> Result<Configuration, ScenarioError> {
        const KINDS: [&str; 2] = ["single", "sub-tether"];
        match table.kind.as_deref().unwrap_or("single") {
            "single" => {
                if let Some(l) = table.sub_tether_length {
                    return Err(self.invalid(
                        "configuration.sub_tether_length",
                        l,
                        "not allowed for configuration.kind = \"single\" (only for \"sub-tether\")",
                    ));
                }
                if let Some(s) = table.sub_tether_stretch {
                    return Err(self.invalid(
                        "configuration.sub_tether_stretch",
                        s,
                        "not allowed for configuration.kind = \"single\" (only for \"sub-tether\")",
                    ));
                }
                if let Some(anchors) = table.anchors {
                    return Err(self.invalid(
                        "configuration.anchors",
                        nested(&anchors),
                        "not allowed for configuration.kind = \"single\" (only for \"sub-tether\")",
                    ));
                }
                Ok(Configuration::Single)
            }
            "sub-tether" => {
                let length = match table.sub_tether_length {
                    None => {
                        return Err(self.invalid(
                            "configuration.sub_tether_length",
                            "(missing)",
                            "required for configuration.kind = \"sub-tether\": natural length of each sub-tether (m, > 0)",
                        ))
                    }
                    Some(l) => self.length("configuration.sub_tether_length", l)?,
                };
                let stretch = match table.sub_tether_stretch {
                    None => 0.0,
                    Some(s) => {
                        self.bounded("configuration.sub_tether_stretch", s, SUB_TETHER_STRETCH)?
                    }
                };
                let (anchors, value) = match table.anchors {
                    Some(rows) => {
                        if rows.iter().flatten().any(|x| !x.is_finite()) {
                            return Err(self.invalid(
                                "configuration.anchors",
                                nested(&rows),
                                "every coordinate must be finite (m, target body frame)",
                            ));
                        }
                        if rows.iter().flatten().any(|x| x.abs() > LENGTH.max) {
                            return Err(self.invalid(
                                "configuration.anchors",
                                nested(&rows),
                                format!(
                                    "every coordinate must be within ±{} m ({})",
                                    short(LENGTH.max),
                                    LENGTH.why
                                ),
                            ));
                        }
                        (rows.map(Vector3::from), nested(&rows))
                    }
                    None => {
                        let anchors = self.default_anchors(target)?;
                        let rows = anchors.map(|p| [p.x, p.y, p.z]);
                        (anchors, format!("(default) {}", nested(&rows)))
                    }
                };
                self.sub_tether_geometry(anchors, &value, length, stretch)
                    .map(Configuration::SubTether)
            }
            other => Err(self.invalid(
                "configuration.kind",
                format!("{other:?}"),
                allowed_sentence(&KINDS),
            )),
        }
    }

    /// The four corners of the target box face containing `target.attachment`, in the order
    /// (+,+), (−,+), (−,−), (+,−) of the face's two axes taken in x, y, z order.
    fn default_anchors(&self, target: &BodyConfig) -> Result<[Vector3<f64>; 4], ScenarioError> {
        let a = target.attachment;
        let h = target.half_extents;
        let on_face: Vec<usize> = (0..3)
            .filter(|&i| (a[i].abs() - h[i]).abs() <= GEOMETRY_TOL * h[i])
            .collect();
        let inside = (0..3).all(|i| a[i].abs() <= h[i] * (1.0 + GEOMETRY_TOL));
        if on_face.len() != 1 || !inside {
            return Err(self.invalid(
                "configuration.anchors",
                "(not given)",
                format!(
                    "no default: target.attachment = {} m does not lie on exactly one face of the target box (half extents {} m; one coordinate must be ± its half extent within 1e-9 relative); give configuration.anchors = [[x, y, z], x4] (m, target body frame)",
                    list(a.as_slice()),
                    list(h.as_slice())
                ),
            ));
        }
        let i = on_face[0];
        let (j, k) = match i {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        let corner = |sj: f64, sk: f64| {
            let mut p = Vector3::zeros();
            p[i] = h[i].copysign(a[i]);
            p[j] = sj * h[j];
            p[k] = sk * h[k];
            p
        };
        Ok([
            corner(1.0, 1.0),
            corner(-1.0, 1.0),
            corner(-1.0, -1.0),
            corner(1.0, -1.0),
        ])
    }

    /// Junction P on the outward normal of the anchors' plane through their centroid c, at
    /// height √(((1 + s)·l)² − ρ²) for the stretch s.
    fn sub_tether_geometry(
        &self,
        anchors: [Vector3<f64>; 4],
        value: &str,
        length: f64,
        stretch: f64,
    ) -> Result<SubTetherGeometry, ScenarioError> {
        let field = "configuration.anchors";
        let centroid = anchors.iter().sum::<Vector3<f64>>() / 4.0;
        let scale = anchors
            .iter()
            .map(|p| p.norm().max((p - centroid).norm()))
            .fold(0.0, f64::max);
        let tol = GEOMETRY_TOL * scale;
        for i in 0..4 {
            for j in i + 1..4 {
                if (anchors[i] - anchors[j]).norm() <= tol {
                    return Err(self.invalid(
                        field,
                        value,
                        format!(
                            "the four anchors must be distinct (m): anchors {} and {} coincide",
                            i + 1,
                            j + 1
                        ),
                    ));
                }
            }
        }
        let mut normal = Vector3::zeros();
        for i in 0..4 {
            for j in i + 1..4 {
                let n = (anchors[i] - centroid).cross(&(anchors[j] - centroid));
                if n.norm() > normal.norm() {
                    normal = n;
                }
            }
        }
        if normal.norm() <= tol * scale {
            return Err(self.invalid(
                field,
                value,
                "the anchors must span a plane (m): they are collinear",
            ));
        }
        let normal = normal.normalize();
        let off_plane = anchors
            .iter()
            .map(|p| (p - centroid).dot(&normal).abs())
            .fold(0.0, f64::max);
        if off_plane > tol {
            return Err(self.invalid(
                field,
                value,
                format!("the anchors must be coplanar (within 1e-9 relative): one is {off_plane} m off the plane of the others"),
            ));
        }
        let distances: Vec<f64> = anchors.iter().map(|p| (p - centroid).norm()).collect();
        let spread = distances.iter().fold(0.0, |m: f64, d| m.max(*d))
            - distances.iter().fold(f64::INFINITY, |m: f64, d| m.min(*d));
        if spread > tol {
            return Err(self.invalid(
                field,
                value,
                format!(
                    "the anchors must be equidistant from their centroid {} (within 1e-9 relative): distances {} m",
                    list(centroid.as_slice()),
                    list(&distances)
                ),
            ));
        }
        let rho = distances.iter().sum::<f64>() / 4.0;
        let side = normal.dot(&centroid);
        if side.abs() <= tol {
            return Err(self.invalid(
                field,
                value,
                "the anchors' plane passes through the target's centre of mass: the outward side is undefined",
            ));
        }
        let outward = if side > 0.0 { normal } else { -normal };
        if length <= rho {
            return Err(self.invalid(
                "configuration.sub_tether_length",
                length,
                format!("the sub-tethers cannot meet at a junction: must be > {rho} m (the anchors' distance from their centroid)"),
            ));
        }
        let stretched = (1.0 + stretch) * length;
        let height = (stretched * stretched - rho * rho).sqrt();
        Ok(SubTetherGeometry {
            length,
            stretch,
            anchors,
            junction: centroid + height * outward,
        })
    }

    fn model(
        &self,
        table: &ModelTable,
        main_length: f64,
        sub_length: Option<f64>,
    ) -> Result<ModelConfig, ScenarioError> {
        let kind = match table.kind.as_deref() {
            None => ModelKind::Ancf,
            Some(name) => name.parse().map_err(|e: UnknownName| {
                self.invalid(
                    "model.kind",
                    format!("{name:?}"),
                    allowed_sentence(&e.allowed),
                )
            })?,
        };
        let lumping = match table.lumping.as_deref() {
            None => Lumping::Uniform,
            Some(name) => name.parse().map_err(|e: UnknownName| {
                self.invalid(
                    "model.lumping",
                    format!("{name:?}"),
                    allowed_sentence(&e.allowed),
                )
            })?,
        };
        let lumped_points = self.count(
            "model.lumped_points",
            table.lumped_points,
            DEFAULT_LUMPED_POINTS,
        )?;
        let ancf_elements = self.count(
            "model.ancf_elements",
            table.ancf_elements,
            DEFAULT_ANCF_ELEMENTS,
        )?;
        let scaled = |n: usize| match sub_length {
            None => 1,
            Some(l) => ((n as f64 * l / main_length).round()).clamp(1.0, MAX_COUNT as f64) as usize,
        };
        let sub_lumped_points = self.count(
            "model.sub_lumped_points",
            table.sub_lumped_points,
            scaled(lumped_points),
        )?;
        let sub_ancf_elements = self.count(
            "model.sub_ancf_elements",
            table.sub_ancf_elements,
            scaled(ancf_elements),
        )?;
        self.element_length(
            "model.lumped_points",
            lumped_points,
            main_length,
            1,
            "tether.length",
        )?;
        self.element_length(
            "model.ancf_elements",
            ancf_elements,
            main_length,
            0,
            "tether.length",
        )?;
        if let Some(l) = sub_length {
            let sub = "configuration.sub_tether_length";
            self.element_length("model.sub_lumped_points", sub_lumped_points, l, 1, sub)?;
            self.element_length("model.sub_ancf_elements", sub_ancf_elements, l, 0, sub)?;
        }
        Ok(ModelConfig {
            kind,
            lumped_points,
            lumping,
            sub_lumped_points,
            ancf_elements,
            sub_ancf_elements,
        })
    }

    /// The `count` elements (lumped points: `extra` = 1, N points make N + 1 segments) of a
    /// tether of natural length `length` (set by `length_field`) must each be at least
    /// [`MIN_ELEMENT_LENGTH`] long.
    fn element_length(
        &self,
        field: &str,
        count: usize,
        length: f64,
        extra: usize,
        length_field: &str,
    ) -> Result<(), ScenarioError> {
        let segments = count + extra;
        let element = length / segments as f64;
        if element >= MIN_ELEMENT_LENGTH {
            return Ok(());
        }
        Err(self.invalid(
            field,
            count,
            format!(
                "gives elements of {length_field} / {segments} = {} m: each must be at least {} m (a continuum tether model does not apply below a micrometre)",
                short(element),
                short(MIN_ELEMENT_LENGTH)
            ),
        ))
    }

    fn solver(&self, table: &SolverTable) -> Result<SolverConfig, ScenarioError> {
        let integrator = match table.integrator.as_deref() {
            None => IntegratorKind::Bdf,
            Some(name) => name.parse().map_err(|e: UnknownName| {
                self.invalid(
                    "solver.integrator",
                    format!("{name:?}"),
                    allowed_sentence(&e.allowed),
                )
            })?,
        };
        let t_end = self.positive("solver.t_end", table.t_end.unwrap_or(DEFAULT_T_END), "s")?;
        let step = match table.step {
            None => None,
            Some(h) if h.is_finite() && h > 0.0 && h <= t_end => Some(h),
            Some(h) => {
                return Err(self.invalid(
                    "solver.step",
                    h,
                    requirement(h, &format!("in (0, t_end = {}]", short(t_end)), "s"),
                ))
            }
        };
        let rtol = table.rtol.unwrap_or(DEFAULT_RTOL);
        if !(rtol.is_finite() && rtol > 0.0 && rtol < 1.0) {
            return Err(self.invalid("solver.rtol", rtol, requirement(rtol, "in (0, 1)", "")));
        }
        let atol_position = self.positive(
            "solver.atol_position",
            table.atol_position.unwrap_or(rtol * DEFAULT_ATOL_POSITION),
            "m",
        )?;
        let atol_velocity = self.positive(
            "solver.atol_velocity",
            table.atol_velocity.unwrap_or(rtol * DEFAULT_ATOL_VELOCITY),
            "m/s",
        )?;
        let max_steps = match table.max_steps {
            None => DEFAULT_MAX_STEPS,
            Some(n) => match usize::try_from(n) {
                Ok(n) if n >= 1 => n,
                _ => return Err(self.invalid("solver.max_steps", n, "must be >= 1")),
            },
        };
        let max_order = match table.max_order {
            None => None,
            Some(n @ 1..=5) => Some(n as usize),
            Some(n) => {
                return Err(self.invalid(
                    "solver.max_order",
                    n,
                    "must be in 1..=5 (BDF orders 1 and 2 are A-stable)",
                ))
            }
        };
        let norm = match table.norm.as_deref() {
            None => ErrorNorm::State,
            Some(name) => name.parse().map_err(|e: UnknownName| {
                self.invalid(
                    "solver.norm",
                    format!("{name:?}"),
                    allowed_sentence(&e.allowed),
                )
            })?,
        };
        let auto_implicit = match table.auto_implicit.as_deref() {
            None => IntegratorKind::Esdirk547,
            Some(name) => match name.parse::<IntegratorKind>() {
                Ok(kind) if IntegratorKind::IMPLICIT.contains(&kind) => kind,
                _ => {
                    let names: Vec<&str> =
                        IntegratorKind::IMPLICIT.map(IntegratorKind::name).to_vec();
                    return Err(self.invalid(
                        "solver.auto_implicit",
                        format!("{name:?}"),
                        format!(
                            "must be one of the implicit integrators {}",
                            names
                                .iter()
                                .map(|n| format!("{n:?}"))
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    ));
                }
            },
        };
        let baumgarte = self.bounded(
            "solver.baumgarte",
            table.baumgarte.unwrap_or(DEFAULT_BAUMGARTE),
            BAUMGARTE,
        )?;
        Ok(SolverConfig {
            integrator,
            t_end,
            step,
            rtol,
            atol_position,
            atol_velocity,
            max_steps,
            max_order,
            norm,
            auto_implicit,
            baumgarte,
        })
    }

    /// `extent` bounds the distance of every material point from the system's centre of
    /// mass, m.
    fn initial(&self, table: &InitialTable, extent: f64) -> Result<InitialConfig, ScenarioError> {
        Ok(InitialConfig {
            assembly_angular_velocity: match table.assembly_angular_velocity {
                None => Vector3::zeros(),
                Some(w) => self.below_light(
                    "initial.assembly_angular_velocity",
                    w,
                    "rad/s",
                    extent,
                    &format!(
                        "|Ω|·R at the assembly's extent R = {} m (a bound on any point's distance from the centre of mass)",
                        short(extent)
                    ),
                )?,
            },
            settle: match table.settle.as_deref() {
                None => Settle::None,
                Some(name) => name.parse().map_err(|e: UnknownName| {
                    self.invalid(
                        "initial.settle",
                        format!("{name:?}"),
                        allowed_sentence(&e.allowed),
                    )
                })?,
            },
        })
    }

    fn output(&self, table: &OutputTable, t_end: f64) -> Result<OutputConfig, ScenarioError> {
        let interval = match table.interval {
            None => DEFAULT_INTERVAL.min(t_end),
            Some(dt) if dt.is_finite() && dt > 0.0 && dt <= t_end => dt,
            Some(dt) => {
                return Err(self.invalid(
                    "output.interval",
                    dt,
                    requirement(dt, &format!("in (0, t_end = {}]", short(t_end)), "s"),
                ))
            }
        };
        let samples = output_samples(t_end, interval);
        if samples > MAX_OUTPUT_SAMPLES {
            // Name what was set: the flag, else the interval if given, else the end time.
            let t_end_flag = self.field("solver.t_end") != "solver.t_end";
            let (field, value) = match table.interval {
                Some(dt) if !t_end_flag => ("output.interval", dt),
                _ => ("solver.t_end", t_end),
            };
            return Err(self.invalid(
                field,
                value,
                format!(
                    "t_end = {} s at output.interval = {} s gives {} output samples: at most {} are written (about 400 bytes of CSV each); raise the interval or shorten the run",
                    short(t_end),
                    short(interval),
                    count(samples),
                    short(MAX_OUTPUT_SAMPLES)
                ),
            ));
        }
        Ok(OutputConfig { interval })
    }
}
