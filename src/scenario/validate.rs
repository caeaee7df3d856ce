//! Validation of the serde mirror into a [`Config`]: every value checked, every default filled.

use std::fmt::Display;
use std::path::Path;

use nalgebra::{Matrix3, Quaternion, SymmetricEigen, UnitQuaternion, Vector3};

use super::names::{allowed_sentence, UnknownName};
use super::table::{
    BodyTable, ConfigurationTable, InitialTable, ModelTable, OutputTable, Scenario, SolverTable,
    TetherTable,
};
use super::{Overrides, ScenarioError};
use crate::config::{
    BodyConfig, Config, Configuration, ErrorNorm, InitialConfig, IntegratorKind, Lumping,
    ModelConfig, ModelKind, OutputConfig, SolverConfig, StrainMeasure, SubTetherGeometry,
    TetherConfig, TetherMaterial,
};

/// Largest accepted count of lumped points or ANCF elements (per tether). Far beyond what can
/// be integrated; it keeps a typo from exhausting memory.
pub const MAX_COUNT: i64 = 100_000;
/// Relative tolerance of the geometric checks (symmetry, coplanarity, equidistance, faces).
const GEOMETRY_TOL: f64 = 1e-9;
/// Allowed deviation of |q| from 1 for the orientation quaternions.
const QUATERNION_TOL: f64 = 1e-6;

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
    let tether = check.tether(&scenario.tether)?;
    let configuration = check.configuration(&scenario.configuration, &target)?;
    let sub_length = match &configuration {
        Configuration::Single => None,
        Configuration::SubTether(geometry) => Some(geometry.length),
    };
    let model = check.model(&scenario.model, tether.length, sub_length)?;
    let solver = check.solver(&scenario.solver)?;
    let output = check.output(&scenario.output, solver.t_end)?;
    let initial = check.initial(&scenario.initial)?;
    Ok(Config {
        name,
        chaser,
        target,
        tether,
        configuration,
        model,
        solver,
        initial,
        output,
    })
}

/// `[a, b, c]` with `Display` of each component.
fn list<T: Display>(values: &[T]) -> String {
    let items: Vec<String> = values.iter().map(|v| v.to_string()).collect();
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

    fn invalid(
        &self,
        field: &str,
        value: impl Display,
        allowed: impl Into<String>,
    ) -> ScenarioError {
        ScenarioError::Invalid {
            path: self.origin.to_path_buf(),
            field: self.field(field),
            value: value.to_string(),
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

    fn count(
        &self,
        field: &str,
        value: Option<i64>,
        default: usize,
    ) -> Result<usize, ScenarioError> {
        match value {
            None => Ok(default),
            Some(n) if (1..=MAX_COUNT).contains(&n) => Ok(n as usize),
            Some(n) => Err(self.invalid(field, n, format!("must be >= 1 (and <= {MAX_COUNT})"))),
        }
    }

    fn name(&self, name: Option<&str>) -> Result<String, ScenarioError> {
        match name {
            None => {
                let stem = self
                    .origin
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                Ok(if stem.is_empty() {
                    "scenario".to_string()
                } else {
                    stem
                })
            }
            Some(name) => {
                let bad = name.trim().is_empty()
                    || name
                        .chars()
                        .any(|c| c == '/' || c == '\\' || c.is_control());
                if bad {
                    Err(self.invalid(
                        "name",
                        format!("{name:?}"),
                        "must be non-empty, without '/', '\\' or control characters (it names output files)",
                    ))
                } else {
                    Ok(name.to_string())
                }
            }
        }
    }

    fn body(&self, body: &str, table: &BodyTable) -> Result<BodyConfig, ScenarioError> {
        let f = |key: &str| format!("{body}.{key}");
        let mass = self.positive(&f("mass"), table.mass, "kg")?;
        let edges = match (table.cube_edge, table.size) {
            (Some(a), None) => Vector3::repeat(self.positive(&f("cube_edge"), a, "m")?),
            (None, Some(size)) => {
                if let Some(&bad) = size.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
                    return Err(self.invalid(
                        &f("size"),
                        list(&size),
                        format!("every edge {}", requirement(bad, "> 0", "m")),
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
            Some(rows) => self.inertia(&f("inertia"), rows)?,
        };
        let position = self.vector(&f("position"), table.position, "m")?;
        let orientation = match table.orientation {
            None => UnitQuaternion::identity(),
            Some(q) => self.quaternion(&f("orientation"), q)?,
        };
        let velocity = match table.velocity {
            None => Vector3::zeros(),
            Some(v) => self.vector(&f("velocity"), v, "m/s")?,
        };
        let angular_velocity = match table.angular_velocity {
            None => Vector3::zeros(),
            Some(w) => self.vector(&f("angular_velocity"), w, "rad/s")?,
        };
        let attachment = self.vector(&f("attachment"), table.attachment, "m")?;
        Ok(BodyConfig {
            mass,
            inertia,
            half_extents: edges / 2.0,
            position,
            orientation,
            velocity,
            angular_velocity,
            attachment,
        })
    }

    /// Symmetric (within 1e-9 of the largest entry; then symmetrised), positive definite, and
    /// principal moments satisfying the triangle inequalities.
    fn inertia(&self, field: &str, rows: [[f64; 3]; 3]) -> Result<Matrix3<f64>, ScenarioError> {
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

    fn tether(&self, table: &TetherTable) -> Result<TetherConfig, ScenarioError> {
        let length = self.positive("tether.length", table.length, "m")?;
        let youngs_modulus = self.positive("tether.youngs_modulus", table.youngs_modulus, "Pa")?;
        let (diameter, area) =
            match (table.diameter, table.area) {
                (Some(d), None) => {
                    let d = self.positive("tether.diameter", d, "m")?;
                    (d, std::f64::consts::PI * d * d / 4.0)
                }
                (None, Some(a)) => {
                    let a = self.positive("tether.area", a, "m²")?;
                    ((4.0 * a / std::f64::consts::PI).sqrt(), a)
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
        let density = self.positive("tether.density", table.density, "kg/m³")?;
        let damping = self.non_negative("tether.damping", table.damping, "N·s/m")?;
        let bending_stiffness = match table.bending_stiffness {
            None => youngs_modulus * std::f64::consts::PI * diameter.powi(4) / 64.0,
            Some(ei) => self.non_negative("tether.bending_stiffness", ei, "N·m²")?,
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
                damping_ea: damping * length,
                bending_stiffness,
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
                    Some(l) => self.positive("configuration.sub_tether_length", l, "m")?,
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
                        (rows.map(Vector3::from), nested(&rows))
                    }
                    None => {
                        let anchors = self.default_anchors(target)?;
                        let rows = anchors.map(|p| [p.x, p.y, p.z]);
                        (anchors, format!("(default) {}", nested(&rows)))
                    }
                };
                self.sub_tether_geometry(anchors, &value, length)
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
    /// height √(l² − ρ²).
    fn sub_tether_geometry(
        &self,
        anchors: [Vector3<f64>; 4],
        value: &str,
        length: f64,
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
        let height = (length * length - rho * rho).sqrt();
        Ok(SubTetherGeometry {
            length,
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
        Ok(ModelConfig {
            kind,
            lumped_points,
            lumping,
            sub_lumped_points,
            ancf_elements,
            sub_ancf_elements,
        })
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
                    requirement(h, &format!("in (0, t_end = {t_end}]"), "s"),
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
        let baumgarte = self.non_negative(
            "solver.baumgarte",
            table.baumgarte.unwrap_or(DEFAULT_BAUMGARTE),
            "1/s",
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
            baumgarte,
        })
    }

    fn initial(&self, table: &InitialTable) -> Result<InitialConfig, ScenarioError> {
        Ok(InitialConfig {
            assembly_angular_velocity: match table.assembly_angular_velocity {
                None => Vector3::zeros(),
                Some(w) => self.vector("initial.assembly_angular_velocity", w, "rad/s")?,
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
                    requirement(dt, &format!("in (0, t_end = {t_end}]"), "s"),
                ))
            }
        };
        Ok(OutputConfig { interval })
    }
}
