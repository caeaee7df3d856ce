//! Scenario files: TOML → serde mirror ([`Scenario`]) → validated [`Config`].
//!
//! Configuration is read in two stages. [`Scenario`] mirrors the file exactly (every table
//! denies unknown keys, so a misspelt key is an error with its line and column);
//! [`Scenario::validate`] checks every value, fills every default and returns the immutable
//! [`Config`] that the rest of the crate reads. A wrong value is reported as one line naming
//! the file, the field (dotted TOML path), the value and the allowed range:
//!
//! ```text
//! models/x.toml: field `target.mass` = -1: must be > 0 (kg)
//! models/x.toml:12:1: unknown field `mas`, expected one of `mass`, `cube_edge`, ...
//! models/x.toml: field `model.lumped_points (--lumped-points)` = 0: must be in 1..=100000 (the limit per tether: ...)
//! ```
//!
//! Command-line [`Overrides`] are written into the mirror before validation, so they are
//! checked exactly like file values; messages then name the field and the flag that set it.
//! NaN and ±inf are rejected everywhere (TOML can spell them `nan`, `inf`). Integers are
//! accepted where a real number is expected (`mass = 10`). Arrays must have exactly their
//! length (`expected 3 entries, got 4`). Every quantity lies within physical bounds stated in
//! its message (see [`Bounds`]) that keep every derived quantity finite, and the number of
//! output samples is at most [`MAX_OUTPUT_SAMPLES`].
//!
//! # The file format
//!
//! All quantities SI. `[chaser]`, `[target]` and `[tether]` are required; `[configuration]`,
//! `[model]`, `[solver]` and `[output]` are optional, and so is every key below marked with a
//! default.
//!
//! ```toml
//! name = "paper-single-tether"       # optional; default: the file stem. Names the output
//!                                    #   folder out/<name>: non-empty, at most 255 bytes, not
//!                                    #   "." or "..", no '/', '\', ':' or control characters
//! description = "..."                # optional free text, not used by the code
//!
//! [chaser]                           # the service satellite; [target] has the same keys
//! mass = 10.0                        # kg, in [1e-6, 1e15]
//! cube_edge = 0.6                    # m, in [1e-6, 1e9]: a cube of edge a, inertia m a²/6 on
//!                                    #   the diagonal
//! # size = [0.6, 0.6, 0.6]           # m, each in [1e-6, 1e9]: box edges a, b, c along the body axes instead of
//!                                    #   cube_edge (exactly one of the two), inertia
//!                                    #   m/12 · diag(b² + c², a² + c², a² + b²)
//! # inertia = [[0.6, 0, 0], [0, 0.6, 0], [0, 0, 0.6]]
//!                                    # kg m², about the centre of mass, body frame; optional,
//!                                    #   replaces the box inertia. Must be symmetric (within 1e-9
//!                                    #   of its largest entry), positive definite, and its
//!                                    #   principal moments must satisfy I3 <= I1 + I2 (physical),
//!                                    #   each with a radius of gyration √(I/m) in [1e-7, 1e9] m.
//!                                    #   cube_edge / size are still required (drawing).
//! position = [0.0, 0.0, 0.0]         # m, centre of mass, inertial frame; required; every
//!                                    #   coordinate (also of attachments, anchors) within ±1e9
//! orientation = [1.0, 0.0, 0.0, 0.0] # unit quaternion [w, x, y, z], body → inertial; default
//!                                    #   identity; |q| within 1e-6 of 1, then normalised
//! velocity = [0.0, 0.0, 0.0]         # m/s, inertial frame; default 0; |v| below light speed
//! angular_velocity = [0.0, 0.0, 0.0] # rad/s, BODY frame; default 0; the rim speed |ω|·r at
//!                                    #   the box's half-diagonal r below light speed
//! attachment = [0.3, 0.0, 0.0]       # m, body frame; required: where the main tether attaches.
//!                                    #   Target in the sub-tether configuration: a point on the
//!                                    #   face the sub-tethers run to (it selects the default
//!                                    #   anchors, see below)
//!
//! [tether]                           # the main tether; the sub-tethers share its material
//! length = 2.25                      # m, in [1e-6, 1e9]: natural length L0 of the main tether
//! youngs_modulus = 4.456e7           # Pa, in [1, 1e13]
//! diameter = 0.005                   # m, in [1e-6, 10]; exactly one of diameter and area
//! # area = 1.9635e-5                 # m², > 0 (A = π d²/4; √(4A/π) as the diameter)
//! density = 429.3                    # kg/m³, in [1e-3, 1e5]
//! damping = 0.1                      # N·s/m, in [0, 1e12]: the c of the paper's Eq. 1 for the whole
//!                                    #   main tether. Stored as the Kelvin–Voigt coefficient
//!                                    #   η·A = c·L0 (N·s), so a segment of natural length l has
//!                                    #   damping η·A/l (c·N for N equal segments, like EA/l)
//! # damping_ratio = 0.01             # in [0, 1]; exactly one of damping and damping_ratio: ζ₁,
//!                                    #   the ratio of critical damping of the tethered system's
//!                                    #   lowest stretching mode (Eq. 26, ω₁): η·A = 2ζ₁·EA/ω₁.
//!                                    #   Mode k then has ζ_k = ζ₁·ω_k/ω₁ (`tether modes`)
//! # bending_stiffness = 1.367e-3     # N·m², in [0, EA·(1e9 m)²]; default E·π d⁴/64
//! # bending_damping = "kelvin-voigt" # "kelvin-voigt" (default) | "none": the ANCF cable's
//!                                    #   bending force f_b + τ·df_b/dt with the axial
//!                                    #   retardation time τ = η·A/EA, or undamped bending
//!
//! [configuration]
//! kind = "single"                    # "single" | "sub-tether"; default "single"
//! # sub_tether_length = 0.4123       # m, > 0: natural length of each sub-tether; required for
//!                                    #   "sub-tether", not allowed for "single"
//! # sub_tether_stretch = 0.01        # in [0, 0.1], "sub-tether" only; default 0: initial
//!                                    #   engineering strain s of every sub-tether (the junction
//!                                    #   is placed at (1 + s)·l from every anchor; the main
//!                                    #   tether spans what the bodies' positions leave)
//! # anchors = [[-0.2, 0.2, 0.2], [-0.2, -0.2, 0.2], [-0.2, -0.2, -0.2], [-0.2, 0.2, -0.2]]
//!                                    # m, target body frame: the four sub-tether anchors
//!                                    #   ("sub-tether" only). Default: the four corners of the
//!                                    #   target box face containing target.attachment (one
//!                                    #   coordinate of the attachment = ± the half extent within
//!                                    #   1e-9 relative), ordered (+,+), (−,+), (−,−), (+,−) over
//!                                    #   the face's two axes in x, y, z order. Given anchors must
//!                                    #   be distinct, coplanar and equidistant from their
//!                                    #   centroid (within 1e-9 of their scale), and their plane
//!                                    #   must not pass through the target's centre of mass.
//!
//! [model]
//! kind = "ancf"                      # "dumbbell" | "lumped-mass" | "ancf"; default "ancf"
//! lumped_points = 10                 # interior lumped points N of the main tether, >= 1;
//!                                    #   default 10
//! lumping = "uniform"                # "paper" | "uniform"; default "uniform" (see config::Lumping)
//! # sub_lumped_points = 2            # each sub-tether, >= 1; default max(1, round(N·l/L0))
//! ancf_elements = 7                  # ANCF elements n of the main tether, >= 1; default 7
//! # sub_ancf_elements = 1            # each sub-tether, >= 1; default max(1, round(n·l/L0))
//!                                    # (counts are at most 100000, and every element or
//!                                    #  segment at least 1e-6 m long; for a single tether the
//!                                    #  sub-tether counts are unused and default to 1)
//!
//! [solver]
//! integrator = "bdf"                 # "rk4" | "bdf" | "esdirk34" | "tr-bdf2" | "esdirk436" | "esdirk547" | "dopri5" | "auto"; default "bdf"
//! # auto_implicit = "esdirk547"      # "auto" only: its implicit method, one of the five implicit
//!                                    #   ones; default "esdirk547" (crate::integrate::auto)
//! t_end = 5.0                        # s, > 0; default 5
//! # step = 1e-5                      # s, RK4 fixed step, 0 < step <= t_end; default: none
//!                                    #   (the integrator proposes one from the stiffest element)
//! rtol = 1e-6                        # relative tolerance, in (0, 1); default 1e-6
//! atol_position = 1e-8               # m, > 0; default rtol × 1e-2 m (1e-8 at rtol 1e-6):
//!                                    #   the absolute tolerances follow rtol unless given
//! atol_velocity = 1e-6               # m/s, > 0; default rtol × 1 m/s (1e-6 at rtol 1e-6)
//! max_steps = 1000000                # >= 1; default 1 000 000 (every integrator)
//! # norm = "motion"                  # "state" | "motion": what the implicit methods' error
//!                                    #   test weighs; default "state" (see config::ErrorNorm)
//! # max_order = 2                    # BDF only: largest order, 1..=5; default 5. Orders 3-5
//!                                    #   are not A-stable: cap at 2 for lightly damped stiff
//!                                    #   tethers (Kevlar)
//! baumgarte = 10.0                   # 1/s, in [0, 1e6]: Baumgarte natural frequency; default 10
//!
//! [initial]
//! # assembly_angular_velocity = [0.0, 0.0, 0.25]
//!                                    # rad/s, inertial frame; default 0: a rigid rotation Ω of
//!                                    #   the whole assembly about the system centre of mass r_c
//!                                    #   (bodies and tether mass, the tethers straight as
//!                                    #   placed), added to what the bodies give: every point
//!                                    #   gets Ω × (r − r_c), each body Ω in its angular velocity;
//!                                    #   |Ω| times a bound on the assembly's extent below light speed
//! settle = "none"                    # "none" | "relative-equilibrium"; default "none". The
//!                                    #   latter solves, by Newton on the static residual in the
//!                                    #   frame rotating at assembly_angular_velocity, for the
//!                                    #   tether's shape and the target's position (the chaser's
//!                                    #   position and every orientation kept), then gives the
//!                                    #   bodies their own spin; summary.json `statistics.settle`
//!                                    #   has the residual and the strain range it found
//!
//! [output]
//! interval = 0.01                    # s, 0 < interval <= t_end; default min(0.01, t_end);
//!                                    #   at most 1e7 samples (t_end / interval)
//!
//! [[chaser.thrust]]                  # optional, any number (also [[target.thrust]]): a force
//!                                    #   through the body's centre of mass and a torque
//! force = [-10.0, 0.0, 0.0]          # N, each component within ±1e9; default 0
//! torque = [0.0, 0.0, 0.0]           # N·m, each component within ±1e9; default 0
//! frame = "orbit"                    # "body" | "orbit" | "inertial"; default "body": the frame
//!                                    #   of force and torque. "orbit" is the Hill frame of
//!                                    #   [orbit] (only with an [orbit] table), "inertial" the
//!                                    #   scenario's inertial frame (only without one)
//! start = 0.0                        # s, in [0, 1e10], before solver.t_end; default 0: the
//!                                    #   ramp up begins
//! duration = 100.0                   # s, in [2·ramp, 1e10]; default: never ends. From the start
//!                                    #   of the ramp up to the end of the ramp down
//! ramp = 1.0                         # s, in (0, 1e10]; default 1 (0 is not allowed): each ramp
//!                                    #   is the quintic smoothstep 10τ³ − 15τ⁴ + 6τ⁵, so the
//!                                    #   thrust is C² in time and no integrator steps across a jump
//!
//! [reel]                             # optional; default none (a fixed natural length): a reel
//!                                    #   at the chaser's attachment paying the main tether out
//!                                    #   and in, into the element next to the chaser (see
//!                                    #   system::reel: every mass stays as built, the material
//!                                    #   paid out beyond that element is counted with the
//!                                    #   chaser). Without [[reel.payout]] the reel is locked
//! capacity = 150.0                   # m, >= tether.length: the tether's whole natural length,
//!                                    #   deployed and on the drum; default unlimited. Reaching
//!                                    #   it ends the run ("fully paid out"), and so does the
//!                                    #   reel-end element reeled in to a tenth of its length
//!
//! [[reel.payout]]                    # any number, summed: a pay-out rate switched like a thrust
//! rate = 0.5                         # m/s, required, within ±100: > 0 pays out, < 0 reels in
//! start = 0.0                        # s, before solver.t_end; default 0
//! duration = 10.0                    # s, >= 2·ramp; default: never ends
//! ramp = 1.0                         # s, > 0; default 1: the quintic smoothstep, so L(t) is C³
//!                                    #   and every integrator steps to each ramp's ends.
//!                                    #   trajectory.csv has deployed_length, reel_rate and
//!                                    #   reel_power; summary.json statistics.reel_work the
//!                                    #   work the reel did (energy − reel work is conserved
//!                                    #   by an undamped run without loads)
//!
//! [control]                          # optional; default none (open loop): a controller that
//!                                    #   measures the state every period (from the run's
//!                                    #   start; every integrator steps to each update) and
//!                                    #   holds its command until the next (see control.rs)
//! period = 0.02                      # s, required, in (0, t_end]
//! law = "tension"                    # required: "tension" | "distance". "tension": set-point
//!                                    #   tracking through the reel (needs [reel] without
//!                                    #   [[reel.payout]]): the pay-out rate k_p·(T − T*)
//!                                    #   + k_p/T_i·∫(T − T*) dt on the axial force T at the
//!                                    #   reel, held within ±max_rate and the reel's bounds.
//!                                    #   "distance": the chaser's thrust −u·d̂ along the line
//!                                    #   to the target, u = m_c·((d* − d)/τ² − 2ḋ/τ) within
//!                                    #   ±max_force (critically damped where the tether is slack)
//! set_point = 5.0                    # required: T*, N, in [0, 1e9] ("tension"); d*, m, the
//!                                    #   centre-of-mass distance to hold ("distance")
//! gain = 0.1                         # m/s per N, in (0, 1e6]; default L/(EA·time_constant)
//!                                    #   (the design for bodies held apart; a spinning
//!                                    #   assembly is far softer and needs its own)
//! time_constant = 0.2                # s, >= 2·period; default 10 periods (the default gain's)
//! # integral_time = 2.0              # s, >= 2·period; default none: a proportional law
//! max_rate = 0.5                     # m/s, in (0, 100]; default 1 ("tension" only)
//! # max_force = 10.0                 # N, in (0, 1e9], required by "distance" (and only there)
//!
//! [orbit]                            # optional; default none (an inertial frame, no field)
//! altitude = 500e3                   # m, >= 0, above earth_radius; exactly one of altitude and
//! # radius = 6878137.0               #   radius (m from the centre, in [1e3, 1e12])
//! earth_radius = 6378137.0           # m, in [1e3, 1e12]; default 6378137 (WGS-84 equatorial)
//! mu = 3.986004418e14                # m³/s², in [1, 1e21]; default 3.986004418e14 (Earth)
//! gravity = "exact"                  # "exact" | "linear"; default "exact": the exact
//!                                    #   differential gravity, or the Clohessy–Wiltshire field
//! density = 6.967e-13                # kg/m³, in [0, 1e3]; default 6.967e-13: the exponential
//! density_altitude = 500e3           #   atmosphere ρ = density·exp(−(h − density_altitude)/
//! scale_height = 63822.0             #   scale_height) (m, defaults 500 km and 63822 m,
//!                                    #   Vallado), h = |R₀x̂ + r| − earth_radius, at rest in the
//!                                    #   inertial frame; used by bodies with a drag_area
//!
//! # in [chaser] / [target], with [orbit] only:
//! # drag_area = 1.0                  # m², in [0, 1e12]; default: no drag. F = −½ρ C_D A |w| w,
//! # drag_coefficient = 2.2           #   w the velocity relative to the air; C_D in [0, 100],
//!                                    #   default 2.2
//! ```
//!
//! ## In orbit
//!
//! With an `[orbit]` table the whole system lives in the rotating Hill frame of a circular
//! reference orbit of radius R₀ and mean motion n = √(μ/R₀³): x radial outward, y along-track,
//! z along the orbit normal, the origin on the reference orbit. Every position (`position`,
//! the tether's points) is relative, in metres from the origin; every `velocity` and
//! `angular_velocity` (and `initial.assembly_angular_velocity`) is relative to the rotating
//! frame. Every mass point (body centres, lumped points, the ANCF cable through Gauss
//! quadrature) feels the differential gravity, the centrifugal and the Coriolis acceleration,
//! and every body the gravity-gradient torque and the terms of the frame's rotation
//! ([`crate::model::orbit`], [`crate::system::System::forces`]). The energy written out is then
//! the Jacobi integral (relative kinetic energy + elastic energy + the field's potentials),
//! conserved by an undamped run without thrust; the output's `elastic_energy` is the tether's
//! alone and `orbit_potential_energy` the field's. The momentum columns are the Hill-frame
//! (relative) momentum, not the inertial one ([`crate::system::System::momentum`]).
//!
//! ## Sub-tether geometry
//!
//! With anchors pᵢ (target frame), centroid c and common distance ρ = |pᵢ − c|, the junction P
//! lies on the normal n of the anchors' plane through c, on the side away from the target's
//! centre of mass (n·c > 0, the body origin being the centre of mass), at the height
//! h = √(l² − ρ²) that makes every sub-tether exactly its natural length l:
//! P = c + h·n. This needs l > ρ. With `sub_tether_stretch = s` the height is
//! h = √(((1 + s)·l)² − ρ²): every sub-tether starts at (1 + s)·l, its tension EA·s (the
//! junction moves outward, so the main tether starts shorter by about the change of h). For the paper's target (0.4 m cube, anchors at the corners of
//! the face x = −0.2 m, l = 0.4123 m): ρ = √0.08 m, h = 0.29998… m, P ≈ (−0.49999, 0, 0) m.

mod names;
mod table;
mod validate;

use std::path::{Path, PathBuf};

use crate::config::Config;
use crate::text::{one_line, unrepresentable_literals};

pub use names::{lumping_name, UnknownName, LUMPING_NAMES};
pub use table::{
    BodyTable, ConfigurationTable, ControlTable, InitialTable, ModelTable, OrbitTable, OutputTable,
    PayoutTable, ReelTable, Scenario, SolverTable, TetherTable, ThrustTable,
};
pub use validate::{count as short_count, short};
pub use validate::{
    folder_name_problem, output_samples, Bounds, BAUMGARTE, DAMPING, DEFAULT_ANCF_ELEMENTS,
    DEFAULT_ATOL_POSITION, DEFAULT_ATOL_VELOCITY, DEFAULT_BAUMGARTE, DEFAULT_INTERVAL,
    DEFAULT_LUMPED_POINTS, DEFAULT_MAX_STEPS, DEFAULT_RTOL, DEFAULT_T_END, DENSITY, DIAMETER,
    LENGTH, MASS, MAX_COUNT, MAX_OUTPUT_SAMPLES, MIN_ELEMENT_LENGTH, QUATERNION_TOL,
    RADIUS_OF_GYRATION, SPEED_OF_LIGHT, SUB_TETHER_STRETCH, YOUNGS_MODULUS,
};

/// A scenario that cannot be read, parsed or validated. Every message is one line and names
/// the file.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file cannot be read (missing, unreadable, not UTF-8).
    #[error("cannot read {}: {source}", .path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not valid TOML, an unknown key, a missing required key, a value of the wrong type or
    /// an array of the wrong length.
    #[error("{}:{line}:{column}: {}{message}", .path.display(), field_prefix(.field.as_deref()))]
    Parse {
        /// The file.
        path: PathBuf,
        /// Line of the error, 1-based.
        line: usize,
        /// Column of the error, 1-based, in characters.
        column: usize,
        /// Dotted TOML path of the value the error is about (`target.position`), when it lies
        /// on a value (a wrong type or length); `None` for syntax errors and unknown or missing
        /// keys, whose message names the key or table.
        field: Option<String>,
        /// What the TOML parser reported (one line).
        message: String,
    },
    /// A value outside its allowed range.
    #[error("{}: field `{field}` = {value}: {allowed}", .path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Dotted TOML path of the field, e.g. `target.mass`; followed by the command-line flag
        /// in parentheses when an override set it, e.g. `model.lumped_points (--lumped-points)`.
        field: String,
        /// The offending value as given (`(missing)` for a required value that is absent).
        value: String,
        /// The allowed range or the reason, with units.
        allowed: String,
    },
}

/// Values that replace the file's (command-line options). Each is validated exactly like the
/// file value it replaces; error messages name the flag: `model.kind (--model)`,
/// `solver.integrator (--integrator)`, `solver.t_end (--t-end)`, `solver.step (--step)`,
/// `model.lumped_points (--lumped-points)`, `model.ancf_elements (--ancf-elements)`,
/// `solver.rtol (--rtol)`, `solver.atol_position (--atol-position)`,
/// `solver.atol_velocity (--atol-velocity)`, `solver.max_order (--max-order)`,
/// `solver.norm (--norm)`.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// Tether model name (`model.kind`).
    pub model: Option<String>,
    /// Integrator name (`solver.integrator`).
    pub integrator: Option<String>,
    /// End time, s (`solver.t_end`).
    pub t_end: Option<f64>,
    /// RK4 fixed step, s (`solver.step`).
    pub step: Option<f64>,
    /// Interior lumped points of the main tether (`model.lumped_points`).
    pub lumped_points: Option<usize>,
    /// ANCF elements of the main tether (`model.ancf_elements`).
    pub ancf_elements: Option<usize>,
    /// Relative tolerance (`solver.rtol`).
    pub rtol: Option<f64>,
    /// Absolute position tolerance, m (`solver.atol_position`).
    pub atol_position: Option<f64>,
    /// Absolute velocity tolerance, m/s (`solver.atol_velocity`).
    pub atol_velocity: Option<f64>,
    /// BDF maximum order (`solver.max_order`).
    pub max_order: Option<usize>,
    /// Error norm name (`solver.norm`).
    pub norm: Option<String>,
}

impl Scenario {
    /// Parses TOML text into the mirror, without validating values. `origin` is used in
    /// messages only.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Scenario, ScenarioError> {
        let scenario = toml::from_str(text).map_err(|e| {
            let span = e.span().unwrap_or(0..0);
            let span_start = span.start;
            let (line, column) = line_column(text, span.start);
            let mut message = one_line(e.message());
            // A missing key is reported at the span of its table: name the table.
            let header = text
                .get(span)
                .and_then(|s| s.lines().next())
                .map(str::trim)
                .filter(|h| h.starts_with('[') && !h.starts_with("[["));
            if let (true, Some(header)) = (message.starts_with("missing field"), header) {
                let header = header.split('#').next().unwrap_or(header).trim();
                message = format!("{message} in {header}");
            }
            ScenarioError::Parse {
                path: origin.to_path_buf(),
                line,
                column,
                field: value_path(text, span_start),
                message,
            }
        })?;
        // TOML reads a literal below the smallest double as 0 without a word (`rtol = 1e-400`
        // would then be reported as "= 0"): name it as written. Overflow is already a parse
        // error. Only literals that lie on a value count (not comments or strings).
        let underflow = unrepresentable_literals(text)
            .find_map(|(offset, literal, why)| Some((value_path(text, offset)?, literal, why)));
        if let Some((field, literal, why)) = underflow {
            return Err(ScenarioError::Invalid {
                path: origin.to_path_buf(),
                field,
                value: literal.to_string(),
                allowed: why.to_string(),
            });
        }
        Ok(scenario)
    }

    /// Checks every value, fills every default, and returns the typed configuration. `origin`
    /// is the file the scenario came from: it names the scenario when `name` is absent and
    /// appears in every message.
    pub fn validate(self, origin: &Path) -> Result<Config, ScenarioError> {
        validate::validate(self, origin, &[])
    }

    /// [`Scenario::validate`] after replacing file values by `overrides`.
    pub fn validate_with(
        mut self,
        origin: &Path,
        overrides: &Overrides,
    ) -> Result<Config, ScenarioError> {
        let overridden = validate::apply_overrides(&mut self, overrides);
        validate::validate(self, origin, &overridden)
    }
}

/// Reads, parses and validates a scenario file.
pub fn load(path: &Path) -> Result<Config, ScenarioError> {
    load_with(path, &Overrides::default())
}

/// Reads, parses and validates a scenario file, with command-line overrides.
pub fn load_with(path: &Path, overrides: &Overrides) -> Result<Config, ScenarioError> {
    let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_with(&text, path, overrides)
}

/// Parses and validates scenario text; `origin` names the scenario (file stem) when the text
/// sets no `name`, and appears in messages.
pub fn parse(text: &str, origin: &Path) -> Result<Config, ScenarioError> {
    parse_with(text, origin, &Overrides::default())
}

/// [`parse`] with command-line overrides.
pub fn parse_with(
    text: &str,
    origin: &Path,
    overrides: &Overrides,
) -> Result<Config, ScenarioError> {
    Scenario::from_toml(text, origin)?.validate_with(origin, overrides)
}

/// A variant of a validated configuration: the scenario it was validated from (its file with
/// every override written in), changed by `edit` and validated again exactly like a file. A
/// [`Config`] is immutable, so this is how tests, sweeps and the paper's reproduction vary one;
/// a value `edit` puts out of range is reported like the file's, naming the field.
///
/// ```
/// # std::env::set_current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).unwrap();
/// use std::path::Path;
/// use tether_dae::scenario;
///
/// let config = scenario::load(Path::new("models/paper-single-tether.toml"))?;
/// let finer = scenario::variant(&config, |s| s.model.ancf_elements = Some(20))?;
/// assert_eq!((config.model.ancf_elements, finer.model.ancf_elements), (7, 20));
/// assert!(scenario::variant(&config, |s| s.tether.length = -1.0).is_err());
/// # Ok::<(), scenario::ScenarioError>(())
/// ```
pub fn variant(config: &Config, edit: impl FnOnce(&mut Scenario)) -> Result<Config, ScenarioError> {
    let (text, origin) = config.source();
    let text = text.ok_or_else(|| ScenarioError::Invalid {
        path: origin.to_path_buf(),
        field: "(whole scenario)".into(),
        value: String::new(),
        allowed: "a scenario that can be written back as TOML to build a variant".into(),
    })?;
    let mut scenario = Scenario::from_toml(text, origin)?;
    edit(&mut scenario);
    scenario.validate(origin)
}

/// Writes values into scenario text by dotted key path before it is parsed: the generic form of
/// [`Overrides`], for sweeps and scripting. Each entry is a key path (`target.mass`,
/// `initial.assembly_angular_velocity`; an integer segment indexes an array of tables) and a
/// TOML value literal (`2.5`, `"ancf"`, `[0.0, 0.0, 0.1]`); a key ending in `[k]`
/// (`target.velocity[2]`) replaces component k of the array the text holds there. Missing
/// tables are created; the
/// result is then parsed and validated like a file, so a value is checked exactly like the
/// file's, and a wrong one is reported with its field. A path through a value that is not a
/// table, an index past the end of an array, or a literal that is not a TOML value is an
/// [`ScenarioError::Invalid`] naming the key.
pub fn set_keys(
    text: &str,
    origin: &Path,
    keys: &[(String, String)],
) -> Result<String, ScenarioError> {
    let mut document: toml_edit::DocumentMut =
        text.parse().map_err(|e: toml_edit::TomlError| {
            let (line, column) = line_column(text, e.span().map_or(0, |s| s.start));
            ScenarioError::Parse {
                path: origin.to_path_buf(),
                line,
                column,
                field: None,
                message: one_line(e.message()),
            }
        })?;
    for (key, literal) in keys {
        let invalid = |allowed: String| ScenarioError::Invalid {
            path: origin.to_path_buf(),
            field: key.clone(),
            value: literal.clone(),
            allowed,
        };
        let value: toml_edit::Value = literal
            .trim()
            .parse()
            .map_err(|_| invalid("not a TOML value (strings need quotes)".into()))?;
        let (path, component) =
            split_index(key).ok_or_else(|| invalid("not a dotted key path".into()))?;
        let segments: Vec<&str> = path.split('.').map(str::trim).collect();
        if segments.iter().any(|s| s.is_empty()) {
            return Err(invalid("not a dotted key path".into()));
        }
        let value = match component {
            None => value,
            Some(k) => {
                let missing = || {
                    format!("the scenario has no array `{path}` to take component {k} of (set the whole array)")
                };
                let mut array = array_at(document.as_table(), &segments)
                    .ok_or_else(|| invalid(missing()))?
                    .clone();
                if k >= array.len() {
                    let n = array.len();
                    return Err(invalid(format!(
                        "`{path}` has {n} entries (indices from 0)"
                    )));
                }
                array.replace(k, value);
                toml_edit::Value::Array(array)
            }
        };
        set_in(document.as_table_mut(), &segments, value).map_err(invalid)?;
    }
    Ok(document.to_string())
}

/// A key path and the component index of a key ending in `[k]` (`target.velocity[2]`), or
/// `None` if the brackets do not hold an index.
pub(crate) fn split_index(key: &str) -> Option<(&str, Option<usize>)> {
    let key = key.trim();
    match key.strip_suffix(']') {
        None => Some((key, None)),
        Some(head) => {
            let (path, index) = head.rsplit_once('[')?;
            Some((path.trim(), Some(index.trim().parse().ok()?)))
        }
    }
}

/// The array value at `path` below `table` (an integer segment indexes an array of tables).
fn array_at<'a>(
    table: &'a dyn toml_edit::TableLike,
    path: &[&str],
) -> Option<&'a toml_edit::Array> {
    let (first, rest) = path.split_first()?;
    let item = table.get(first)?;
    match rest.split_first() {
        None => item.as_array(),
        Some((index, after)) => match index.parse::<usize>() {
            Ok(i) => array_at(item.as_array_of_tables()?.get(i)?, after),
            Err(_) => array_at(item.as_table_like()?, rest),
        },
    }
}

/// Sets `path` (below `table`) to `value`, creating missing tables; an integer segment indexes
/// an array of tables.
fn set_in(
    table: &mut dyn toml_edit::TableLike,
    path: &[&str],
    value: toml_edit::Value,
) -> Result<(), String> {
    let (first, rest) = path.split_first().expect("a key path has a segment");
    if rest.is_empty() {
        if table.get(first).is_some_and(|item| !item.is_value()) {
            return Err(format!("`{first}` is a table, not a value"));
        }
        table.insert(first, toml_edit::Item::Value(value));
        return Ok(());
    }
    if table.get(first).is_none() {
        table.insert(first, toml_edit::table());
    }
    let item = table.get_mut(first).expect("present or just inserted");
    if let Ok(index) = rest[0].parse::<usize>() {
        let array = item
            .as_array_of_tables_mut()
            .ok_or_else(|| format!("`{first}` is not an array of tables"))?;
        let len = array.len();
        let entry = array
            .get_mut(index)
            .ok_or_else(|| format!("`{first}` has {len} tables (indices from 0)"))?;
        if rest.len() == 1 {
            return Err("a key path must end at a value".into());
        }
        return set_in(entry, &rest[1..], value);
    }
    let inner = item
        .as_table_like_mut()
        .ok_or_else(|| format!("`{first}` is a value, not a table"))?;
    set_in(inner, rest, value)
}

/// "field `x`: " for a [`ScenarioError::Parse`] about a value, else nothing.
fn field_prefix(field: Option<&str>) -> String {
    field.map_or_else(String::new, |f| format!("field `{f}`: "))
}

/// Dotted key path of the innermost value of `text` whose span contains `offset` (a value's
/// span starts at its first character, so the offset of a type or length error lies in it).
/// `None` when the text is not valid TOML or the offset lies on no value (a key, a header).
fn value_path(text: &str, offset: usize) -> Option<String> {
    fn find(table: &dyn toml_edit::TableLike, offset: usize, prefix: &str) -> Option<String> {
        table.iter().find_map(|(key, item)| {
            let path = if prefix.is_empty() {
                key.to_string()
            } else {
                format!("{prefix}.{key}")
            };
            // `[[a.b]]` tables: each by its index, looked inside (their spans are the headers').
            if let Some(tables) = item.as_array_of_tables() {
                return tables
                    .iter()
                    .enumerate()
                    .find_map(|(i, t)| find(t, offset, &format!("{path}[{i}]")));
            }
            if let Some(inner) = item.as_table_like() {
                // Header tables carry only the header's span: look inside them always.
                let inside = item.is_table() || item.span().is_some_and(|s| s.contains(&offset));
                if inside {
                    return find(inner, offset, &path);
                }
                return None;
            }
            let value = item.as_value()?;
            value
                .span()
                .filter(|s| s.contains(&offset))
                .map(|_| element(value, offset, path))
        })
    }
    /// The path of the array element (at any depth) of `value` at `offset`, else `path`.
    fn element(value: &toml_edit::Value, offset: usize, path: String) -> String {
        let inner = value.as_array().and_then(|a| {
            a.iter()
                .enumerate()
                .find_map(|(i, v)| v.span().filter(|s| s.contains(&offset)).map(|_| (i, v)))
        });
        match inner {
            Some((i, v)) => element(v, offset, format!("{path}[{i}]")),
            None => path,
        }
    }
    let document = toml_edit::ImDocument::parse(text).ok()?;
    find(document.as_table(), offset, "")
}

/// 1-based line and column (in characters) of a byte offset.
pub(crate) fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}
