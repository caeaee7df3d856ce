//! Parameter sweeps over any scenario key: a spec file ([`SweepSpec`]) names a base scenario,
//! fixed overrides and parameters over lists, ranges or seeded random draws; [`SweepSpec::cases`]
//! expands it into self-contained [`SweepCase`]s (the scenario text of each case, validated
//! before anything runs), [`run_case`] runs one into a [`SweepRow`] and [`csv`] writes the
//! summary table. `tether sweep` is a thin wrapper over these; a case is serde-serialisable so
//! that it can be shipped to another machine as JSON and run there with [`run_case`].
//!
//! # The spec format
//!
//! ```toml
//! base = "../models/kevlar-tumbling-target.toml"  # required: the base scenario, relative to
//!                                                 #   the spec file's folder
//! name = "fig18-19"            # optional; default the spec file's stem. Output folder
//!                              #   out/sweeps/<name> of `tether sweep` (a plain folder name)
//! combine = "grid"             # "grid" (default): Cartesian product of the list/range
//!                              #   parameters, first parameter slowest; "zip": they must all
//!                              #   have the same length n, case i takes value i of each
//! seed = 1                     # optional, default 0: seed of the random parameters
//! samples = 200                # random draws: required iff a random parameter is present.
//!                              #   grid: every grid point is run `samples` times (cases =
//!                              #   grid size × samples); zip: the number of cases when no
//!                              #   list/range parameter is present, else absent or equal to n
//! report_times = [5.0, 10.0]   # optional: target |ω| at the output sample nearest to each
//!                              #   time, s (>= 0 and <= every case's t_end)
//!
//! [set]                        # optional: overrides applied to every case before the
//! "model.kind" = "ancf"        #   parameters: dotted key paths (quoted, or as nested tables)
//! solver.t_end = 2.0           #   and TOML values, written with `scenario::set_keys`
//!
//! [[parameter]]                # one or more; exactly one of values / range / uniform / normal
//! key = "target.angular_velocity[2]"  # a dotted scenario key; a trailing [k] sets component k
//!                              #   (from 0) of the array the scenario (after [set]) holds there
//! name = "omega0"              # optional CSV column name; default the key
//! values = [0.0, 0.1, 0.2]     # a list of TOML values (any type: numbers, strings, arrays)
//! # range = { start = 0.01, stop = 0.1, count = 5, log = false }
//! #                            # count >= 2 reals from start to stop inclusive, equally spaced
//! #                            #   ((start·(n−1−i) + stop·i)/(n−1), the ends exact)
//! #                            #   (log = true: geometrically; start, stop > 0). Reals: use
//! #                            #   `values` for integer keys
//! # uniform = { low = 7000.0, high = 9000.0 }   # seeded draws in [low, high)
//! # normal = { mean = 8000.0, std = 100.0 }     # seeded normal draws (std >= 0)
//! ```
//!
//! Random draws are reproducible on every machine: each random parameter p has its own stream
//! (xoshiro256** seeded by splitmix64 from `seed` and p's index in the file), case c takes draw
//! c of every stream, and the normal draws use the polar method with a logarithm computed here
//! from IEEE arithmetic alone (no platform `libm`), so the same spec gives bit-identical
//! values everywhere. Numbers are written into the scenario as Rust's shortest round-trip
//! representation (`{:?}`: `0.1`, `1e-7`).
//!
//! Every spec error is one line naming the spec file and the field
//! (`sweeps/x.toml: field `parameter[1].range.count` = 0: must be >= 2`); a case whose scenario
//! is not valid is reported by [`SweepSpec::cases`] with its index, its values and the
//! scenario layer's message naming the key.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::one_line;
use crate::integrate::SolveOptions;
use crate::output::run::{RunStatus, RunWriter};
use crate::output::state::StateHeader;
use crate::scenario;
use crate::solve::{solve_system_into, End, Record, Sink};
use crate::system::System;

/// Most cases one spec may expand to.
pub const MAX_CASES: usize = 1_000_000;

/// A sweep spec that cannot be read, parsed or expanded. Every message is one line and names
/// the spec file.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// The spec or its base scenario cannot be read.
    #[error("cannot read {}: {source}", .path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not valid TOML, an unknown key, a missing key or a value of the wrong type.
    #[error("{}:{line}:{column}: {message}", .path.display())]
    Parse {
        /// The spec file.
        path: PathBuf,
        /// Line, 1-based.
        line: usize,
        /// Column, 1-based.
        column: usize,
        /// What the TOML parser reported (one line).
        message: String,
    },
    /// A spec value outside its allowed range.
    #[error("{}: field `{field}` = {value}: {reason}", .path.display())]
    Invalid {
        /// The spec file.
        path: PathBuf,
        /// Dotted path of the field (`parameter[1].range.count`, indices from 0).
        field: String,
        /// The value as given (`(missing)` when absent).
        value: String,
        /// Why.
        reason: String,
    },
    /// A case whose scenario cannot be written or is not valid.
    #[error("{}: case {index} ({values}): {reason}", .path.display())]
    Case {
        /// The spec file.
        path: PathBuf,
        /// The case's index.
        index: usize,
        /// The case's parameter values, `key = literal, ...`.
        values: String,
        /// The scenario layer's message (naming the key).
        reason: String,
    },
    /// The worker threads cannot be started.
    #[error("cannot start {jobs} worker threads: {reason}")]
    Jobs {
        /// Threads asked for.
        jobs: usize,
        /// Why.
        reason: String,
    },
}

/// How the parameters combine into cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Combine {
    /// Cartesian product (first parameter slowest), random parameters drawn per case.
    Grid,
    /// Same-length lists side by side.
    Zip,
}

/// Where a parameter's values come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Values {
    /// TOML value literals, as given.
    List(Vec<String>),
    /// `count` reals from `start` to `stop` inclusive, equally (or, `log`, geometrically) spaced.
    Range {
        /// First value.
        start: f64,
        /// Last value.
        stop: f64,
        /// Number of values, >= 2.
        count: usize,
        /// Geometric spacing.
        log: bool,
    },
    /// Seeded uniform draws in [low, high).
    Uniform {
        /// Lower bound.
        low: f64,
        /// Upper bound.
        high: f64,
    },
    /// Seeded normal draws.
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation, >= 0.
        std: f64,
    },
}

impl Values {
    /// Whether the values are random draws.
    pub fn is_random(&self) -> bool {
        matches!(self, Values::Uniform { .. } | Values::Normal { .. })
    }

    /// The literals of a list or range (None for random parameters).
    pub fn literals(&self) -> Option<Vec<String>> {
        match *self {
            Values::List(ref v) => Some(v.clone()),
            Values::Range {
                start,
                stop,
                count,
                log,
            } => Some(
                (0..count)
                    .map(|i| {
                        let x = if i == 0 {
                            start
                        } else if i + 1 == count {
                            stop
                        } else {
                            let (n, i) = ((count - 1) as f64, i as f64);
                            if log {
                                let s = i / n;
                                start * draw::exp(s * (draw::ln(stop) - draw::ln(start)))
                            } else {
                                (start * (n - i) + stop * i) / n
                            }
                        };
                        real_literal(x)
                    })
                    .collect(),
            ),
            _ => None,
        }
    }
}

/// One swept parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Parameter {
    /// The scenario key, as given (`target.mass`, `target.angular_velocity[2]`).
    pub key: String,
    /// Its CSV column name.
    pub column: String,
    /// Its values.
    pub values: Values,
}

/// A parsed, checked sweep spec.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepSpec {
    /// The spec file (messages).
    pub origin: PathBuf,
    /// The sweep's name (output folder).
    pub name: String,
    /// The base scenario file, resolved against the spec's folder.
    pub base: PathBuf,
    /// The base scenario's text, as read.
    pub base_text: String,
    /// How parameters combine.
    pub combine: Combine,
    /// Seed of the random parameters.
    pub seed: u64,
    /// Random draws (see the format).
    pub samples: Option<usize>,
    /// Times at which the target's |ω| is reported, s.
    pub report_times: Vec<f64>,
    /// Fixed overrides (key, TOML literal), applied before the parameters.
    pub set: Vec<(String, String)>,
    /// The parameters, in file order.
    pub parameters: Vec<Parameter>,
}

/// One case: everything needed to run it anywhere, without the files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepCase {
    /// Index in the sweep, from 0.
    pub index: usize,
    /// (key, TOML literal) of every parameter, in the spec's order.
    pub values: Vec<(String, String)>,
    /// The case's full scenario text (base + set + values).
    pub scenario_text: String,
    /// The base scenario's path: names the scenario when the text has no `name`, and appears
    /// in messages.
    pub origin: PathBuf,
}

/// The result of one case. Values that do not exist (no sample taken, a report time not
/// reached) are `None`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepRow {
    /// The case's index.
    pub index: usize,
    /// The case's (key, literal) values.
    pub values: Vec<(String, String)>,
    /// Target |ω| at the output sample nearest to each report time (within half an output
    /// interval), rad/s.
    pub target_omega_at: Vec<Option<f64>>,
    /// Largest chaser-end tension located on the solution (`Statistics::peak_tension`), N.
    pub peak_tension: Option<f64>,
    /// Its time, s.
    pub peak_tension_time: Option<f64>,
    /// Smallest chaser-end tension located on the solution, N.
    pub min_tension: Option<f64>,
    /// Its time, s.
    pub min_tension_time: Option<f64>,
    /// Smallest distance between the bodies' centres, located on the solution (`Statistics::min_distance`), m.
    pub min_centre_distance: Option<f64>,
    /// Energy of the last sample minus that of the first, J.
    pub energy_change: Option<f64>,
    /// Largest |E(t) − E(0)| / |E(0)| over the samples.
    pub energy_drift: Option<f64>,
    /// Integrator steps.
    pub steps: usize,
    /// Time the integrator reached, s.
    pub t_reached: Option<f64>,
    /// `completed` or `failed: <one-line reason>`.
    pub status: String,
    /// Wall time of the case, s (not in [`csv`]: it differs between runs).
    pub wall_time: f64,
}

impl SweepRow {
    /// Whether the case completed.
    pub fn completed(&self) -> bool {
        self.status == "completed"
    }
}

// ---- the spec file's serde mirror ----

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    base: String,
    name: Option<String>,
    combine: Option<String>,
    seed: Option<i64>,
    samples: Option<i64>,
    report_times: Option<Vec<f64>>,
    #[serde(default)]
    set: toml::Table,
    #[serde(default)]
    parameter: Vec<ParameterFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ParameterFile {
    key: String,
    name: Option<String>,
    values: Option<Vec<toml::Value>>,
    range: Option<RangeFile>,
    uniform: Option<UniformFile>,
    normal: Option<NormalFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RangeFile {
    start: f64,
    stop: f64,
    count: i64,
    #[serde(default)]
    log: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct UniformFile {
    low: f64,
    high: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct NormalFile {
    mean: f64,
    std: f64,
}

/// A real as a TOML float literal (shortest round-trip form, always with a '.' or exponent).
pub fn real_literal(x: f64) -> String {
    let s = format!("{x:?}");
    if s.contains(['.', 'e', 'E', 'n', 'N', 'i']) {
        s
    } else {
        format!("{s}.0")
    }
}

/// A TOML value as an inline literal.
fn value_literal(v: &toml::Value) -> String {
    match v {
        toml::Value::Float(x) => real_literal(*x),
        toml::Value::Array(a) => {
            let parts: Vec<String> = a.iter().map(value_literal).collect();
            format!("[{}]", parts.join(", "))
        }
        other => other.to_string(),
    }
}

/// Flattens a `[set]` table into (dotted key, literal); nested tables give dotted keys.
fn flatten(table: &toml::Table, prefix: &str, out: &mut Vec<(String, String)>) {
    for (k, v) in table {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(t) => flatten(t, &key, out),
            other => out.push((key, value_literal(other))),
        }
    }
}

impl SweepSpec {
    /// Reads and checks a spec file (its base scenario is read too).
    pub fn load(path: &Path) -> Result<SweepSpec, SweepError> {
        let text = std::fs::read_to_string(path).map_err(|source| SweepError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        SweepSpec::parse(&text, path)
    }

    /// Parses and checks spec text; `origin` is the spec's path: the base is resolved against
    /// its folder, its stem is the default name, and it names every message.
    pub fn parse(text: &str, origin: &Path) -> Result<SweepSpec, SweepError> {
        let file: SpecFile = toml::from_str(text).map_err(|e| {
            let (line, column) =
                crate::scenario::line_column(text, e.span().map_or(0, |s| s.start));
            SweepError::Parse {
                path: origin.to_path_buf(),
                line,
                column,
                message: one_line(e.message()),
            }
        })?;
        let invalid = |field: &str, value: String, reason: &str| SweepError::Invalid {
            path: origin.to_path_buf(),
            field: field.to_string(),
            value,
            reason: reason.to_string(),
        };
        let name = match file.name {
            Some(n) => n,
            None => origin
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
        };
        if let Some(problem) = scenario::folder_name_problem(&name) {
            return Err(invalid(
                "name",
                format!("{name:?}"),
                &format!("{problem} (it names the output folder)"),
            ));
        }
        let combine = match file.combine.as_deref() {
            None | Some("grid") => Combine::Grid,
            Some("zip") => Combine::Zip,
            Some(other) => {
                return Err(invalid(
                    "combine",
                    format!("{other:?}"),
                    "must be \"grid\" or \"zip\"",
                ))
            }
        };
        let seed = match file.seed {
            None => 0,
            Some(s) if s >= 0 => s as u64,
            Some(s) => return Err(invalid("seed", s.to_string(), "must be >= 0")),
        };
        let samples = match file.samples {
            None => None,
            Some(s) if (1..=MAX_CASES as i64).contains(&s) => Some(s as usize),
            Some(s) => {
                return Err(invalid(
                    "samples",
                    s.to_string(),
                    &format!("must be in 1..={MAX_CASES}"),
                ))
            }
        };
        let report_times = file.report_times.unwrap_or_default();
        for (i, &t) in report_times.iter().enumerate() {
            if !(t.is_finite() && t >= 0.0) {
                return Err(invalid(
                    &format!("report_times[{i}]"),
                    t.to_string(),
                    "must be finite and >= 0 (s)",
                ));
            }
        }
        let base = origin
            .parent()
            .unwrap_or_else(|| Path::new(""))
            .join(&file.base);
        let base_text = std::fs::read_to_string(&base).map_err(|e| {
            invalid(
                "base",
                format!("{:?}", file.base),
                &format!("cannot read {}: {e}", base.display()),
            )
        })?;
        let mut set = Vec::new();
        flatten(&file.set, "", &mut set);
        if file.parameter.is_empty() {
            return Err(invalid(
                "parameter",
                "(missing)".into(),
                "a sweep needs at least one [[parameter]]",
            ));
        }
        let mut parameters: Vec<Parameter> = Vec::new();
        for (i, p) in file.parameter.into_iter().enumerate() {
            let field = |f: &str| format!("parameter[{i}].{f}");
            scenario::split_index(&p.key)
                .filter(|(path, _)| {
                    !path.is_empty() && path.split('.').all(|s| !s.trim().is_empty())
                })
                .ok_or_else(|| {
                    invalid(
                        &field("key"),
                        format!("{:?}", p.key),
                        "must be a dotted key path, optionally ending in [index]",
                    )
                })?;
            if let Some(j) = parameters.iter().position(|q| q.key == p.key) {
                return Err(invalid(
                    &field("key"),
                    format!("{:?}", p.key),
                    &format!("parameter[{j}] already sweeps this key"),
                ));
            }
            let given = [
                p.values.is_some(),
                p.range.is_some(),
                p.uniform.is_some(),
                p.normal.is_some(),
            ]
            .iter()
            .filter(|&&g| g)
            .count();
            if given != 1 {
                return Err(invalid(
                    &format!("parameter[{i}]"),
                    format!("{given} sources"),
                    "give exactly one of values, range, uniform, normal",
                ));
            }
            let finite = |f: &str, x: f64| {
                if x.is_finite() {
                    Ok(())
                } else {
                    Err(invalid(&field(f), x.to_string(), "must be finite"))
                }
            };
            let values = if let Some(v) = p.values {
                if v.is_empty() {
                    return Err(invalid(&field("values"), "[]".into(), "must not be empty"));
                }
                Values::List(v.iter().map(value_literal).collect())
            } else if let Some(r) = p.range {
                finite("range.start", r.start)?;
                finite("range.stop", r.stop)?;
                if !(2..=MAX_CASES as i64).contains(&r.count) {
                    return Err(invalid(
                        &field("range.count"),
                        r.count.to_string(),
                        &format!("must be in 2..={MAX_CASES}"),
                    ));
                }
                if r.log && !(r.start > 0.0 && r.stop > 0.0) {
                    return Err(invalid(
                        &field("range"),
                        format!(
                            "start = {}, stop = {}",
                            scenario::short(r.start),
                            scenario::short(r.stop)
                        ),
                        "log = true needs start > 0 and stop > 0",
                    ));
                }
                Values::Range {
                    start: r.start,
                    stop: r.stop,
                    count: r.count as usize,
                    log: r.log,
                }
            } else if let Some(u) = p.uniform {
                finite("uniform.low", u.low)?;
                finite("uniform.high", u.high)?;
                if u.high <= u.low {
                    return Err(invalid(
                        &field("uniform.high"),
                        u.high.to_string(),
                        &format!("must be > low = {}", u.low),
                    ));
                }
                Values::Uniform {
                    low: u.low,
                    high: u.high,
                }
            } else if let Some(n) = p.normal {
                finite("normal.mean", n.mean)?;
                finite("normal.std", n.std)?;
                if n.std < 0.0 {
                    return Err(invalid(
                        &field("normal.std"),
                        n.std.to_string(),
                        "must be >= 0",
                    ));
                }
                Values::Normal {
                    mean: n.mean,
                    std: n.std,
                }
            } else {
                unreachable!("exactly one source was checked above")
            };
            parameters.push(Parameter {
                column: p.name.unwrap_or_else(|| p.key.clone()),
                key: p.key,
                values,
            });
        }
        let spec = SweepSpec {
            origin: origin.to_path_buf(),
            name,
            base,
            base_text,
            combine,
            seed,
            samples,
            report_times,
            set,
            parameters,
        };
        spec.count()?;
        // One CSV column per name: a parameter's column may repeat neither another's nor the
        // case index or a result column.
        let results = spec.result_columns();
        for (i, p) in spec.parameters.iter().enumerate() {
            let clash = if let Some(j) = spec.parameters[..i]
                .iter()
                .position(|q| q.column == p.column)
            {
                Some(format!("parameter[{j}] already has this CSV column name"))
            } else if p.column == "case" || results.contains(&p.column) {
                Some("is the name of one of sweep.csv's own columns".to_string())
            } else {
                None
            };
            if let Some(reason) = clash {
                return Err(spec.invalid(
                    &format!("parameter[{i}].name"),
                    format!("{:?}", p.column),
                    format!("{reason}: give each parameter its own `name`"),
                ));
            }
        }
        Ok(spec)
    }

    fn invalid(&self, field: &str, value: String, reason: String) -> SweepError {
        SweepError::Invalid {
            path: self.origin.clone(),
            field: field.to_string(),
            value,
            reason,
        }
    }

    /// (number of cases, grid lengths of the list/range parameters, draws per grid point).
    fn count(&self) -> Result<usize, SweepError> {
        let random = self.parameters.iter().any(|p| p.values.is_random());
        let lengths: Vec<(usize, usize)> = self
            .parameters
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.values.literals().map(|l| (i, l.len())))
            .collect();
        let zipped_lists = self.combine == Combine::Zip && !lengths.is_empty();
        match (random, self.samples) {
            (true, None) if !zipped_lists => {
                return Err(self.invalid(
                    "samples",
                    "(missing)".into(),
                    "required with a random (uniform, normal) parameter".into(),
                ))
            }
            (false, Some(s)) => {
                return Err(self.invalid(
                    "samples",
                    s.to_string(),
                    "only with a random (uniform, normal) parameter".into(),
                ))
            }
            _ => {}
        }
        let n = match self.combine {
            Combine::Grid => {
                let mut n: usize = self.samples.unwrap_or(1);
                for &(_, l) in &lengths {
                    n = n.saturating_mul(l);
                }
                n
            }
            Combine::Zip => {
                if let Some(&(i0, l0)) = lengths.first() {
                    if let Some(&(i, l)) = lengths.iter().find(|&&(_, l)| l != l0) {
                        return Err(self.invalid(
                            &format!("parameter[{i}]"),
                            format!("{l} values"),
                            format!(
                                "combine = \"zip\" needs the same count as parameter[{i0}] ({l0})"
                            ),
                        ));
                    }
                    if let Some(s) = self.samples.filter(|&s| s != l0) {
                        return Err(self.invalid(
                            "samples",
                            s.to_string(),
                            format!("combine = \"zip\" with lists of {l0} values needs samples absent or {l0}"),
                        ));
                    }
                    l0
                } else {
                    self.samples.unwrap_or(1)
                }
            }
        };
        if n > MAX_CASES {
            return Err(self.invalid(
                "parameter",
                format!("{n} cases"),
                format!("at most {MAX_CASES} cases"),
            ));
        }
        Ok(n)
    }

    /// The value literals of every case, in case order (before they are written into the
    /// scenario).
    pub fn case_values(&self) -> Result<Vec<Vec<(String, String)>>, SweepError> {
        let n = self.count()?;
        let lists: Vec<Option<Vec<String>>> = self
            .parameters
            .iter()
            .map(|p| p.values.literals())
            .collect();
        let mut streams: Vec<Option<draw::Xoshiro>> = self
            .parameters
            .iter()
            .enumerate()
            .map(|(i, p)| {
                p.values
                    .is_random()
                    .then(|| draw::Xoshiro::new(self.seed, i as u64))
            })
            .collect();
        let draws = self.samples.unwrap_or(1);
        let mut cases = Vec::with_capacity(n);
        for c in 0..n {
            let mut values = Vec::with_capacity(self.parameters.len());
            // Grid: the list/range parameters' indices, last fastest, over c / draws.
            let mut grid = c / draws.max(1);
            let mut grid_index = vec![0; self.parameters.len()];
            if self.combine == Combine::Grid {
                for (i, l) in lists.iter().enumerate().rev() {
                    if let Some(l) = l {
                        grid_index[i] = grid % l.len();
                        grid /= l.len();
                    }
                }
            }
            for (i, p) in self.parameters.iter().enumerate() {
                let literal = match (&lists[i], &mut streams[i]) {
                    (Some(l), _) => match self.combine {
                        Combine::Grid => l[grid_index[i]].clone(),
                        Combine::Zip => l[c].clone(),
                    },
                    (None, Some(stream)) => real_literal(match p.values {
                        Values::Uniform { low, high } => low + (high - low) * stream.uniform(),
                        Values::Normal { mean, std } => mean + std * stream.normal(),
                        _ => unreachable!("random parameters have a stream"),
                    }),
                    (None, None) => unreachable!("every parameter is a list or random"),
                };
                values.push((p.key.clone(), literal));
            }
            cases.push(values);
        }
        Ok(cases)
    }

    /// Every case with its scenario text, each validated as a scenario (and its t_end checked
    /// against the report times) before any is run: the first case that is not valid is the
    /// error, naming the case, its values and the key.
    pub fn cases(&self) -> Result<Vec<SweepCase>, SweepError> {
        let based = scenario::set_keys(&self.base_text, &self.base, &self.set).map_err(|e| {
            self.invalid(
                "set",
                format!("{} keys", self.set.len()),
                one_line(&e.to_string()),
            )
        })?;
        let mut cases = Vec::new();
        for (index, values) in self.case_values()?.into_iter().enumerate() {
            let case_error = |reason: String| SweepError::Case {
                path: self.origin.clone(),
                index,
                values: values
                    .iter()
                    .map(|(k, v)| format!("{k} = {v}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                reason,
            };
            let mut text = based.clone();
            for (key, literal) in &values {
                text = scenario::set_keys(&text, &self.base, &[(key.clone(), literal.clone())])
                    .map_err(|e| case_error(one_line(&e.to_string())))?;
            }
            let config = scenario::parse(&text, &self.base)
                .map_err(|e| case_error(one_line(&e.to_string())))?;
            if let Some(&t) = self
                .report_times
                .iter()
                .find(|&&t| t > config.solver.t_end * (1.0 + 1e-12))
            {
                return Err(case_error(format!(
                    "report time {} s is after the case's solver.t_end = {} s",
                    scenario::short(t),
                    scenario::short(config.solver.t_end)
                )));
            }
            cases.push(SweepCase {
                index,
                values,
                scenario_text: text,
                origin: self.base.clone(),
            });
        }
        Ok(cases)
    }

    /// The CSV column names of the results after the parameters'.
    pub fn result_columns(&self) -> Vec<String> {
        let mut columns: Vec<String> = self
            .report_times
            .iter()
            .map(|t| format!("target_w_at_{}", real_literal(*t)))
            .collect();
        columns.extend(
            [
                "peak_tension",
                "peak_tension_time",
                "min_tension",
                "min_tension_time",
                "min_centre_distance",
                "energy_change",
                "energy_drift",
                "steps",
                "t_reached",
                "status",
            ]
            .map(String::from),
        );
        columns
    }
}

/// What a case's run watches: |ω| near the report times; and, with `--keep-runs`, the run's
/// files (the rest of a row comes from the run's `Outcome`).
struct CaseSink<'a> {
    report_times: &'a [f64],
    /// (|t − t_report|, |ω|) of the nearest sample so far.
    nearest: Vec<Option<(f64, f64)>>,
    writer: Option<RunWriter>,
}

impl Sink for CaseSink<'_> {
    fn sample(&mut self, r: &Record, q: &[f64], v: &[f64]) -> std::ops::ControlFlow<()> {
        for (nearest, &t) in self.nearest.iter_mut().zip(self.report_times) {
            let d = (r.t - t).abs();
            if nearest.is_none_or(|(best, _)| d < best) {
                *nearest = Some((d, r.target_omega_norm));
            }
        }
        match &mut self.writer {
            Some(w) => w.sample(r, q, v),
            None => std::ops::ControlFlow::Continue(()),
        }
    }

    fn step(&mut self, t: f64) -> std::ops::ControlFlow<()> {
        match &mut self.writer {
            Some(w) => w.step(t),
            None => std::ops::ControlFlow::Continue(()),
        }
    }
}

/// Runs one case; never panics: a scenario, assembly, integration or output error (and, as a
/// last resort, a panic) becomes the row's `failed: <reason>` status with whatever was
/// computed up to then.
pub fn run_case(case: &SweepCase, report_times: &[f64]) -> SweepRow {
    run_case_keeping(case, report_times, None)
}

/// [`run_case`], also writing the case's run folder into `run_dir` as `tether simulate` does
/// (`trajectory.csv`, `summary.json`, `final_state.json`, plots) when given.
pub fn run_case_keeping(
    case: &SweepCase,
    report_times: &[f64],
    run_dir: Option<&Path>,
) -> SweepRow {
    let start = Instant::now();
    let mut row = SweepRow {
        index: case.index,
        values: case.values.clone(),
        target_omega_at: vec![None; report_times.len()],
        peak_tension: None,
        peak_tension_time: None,
        min_tension: None,
        min_tension_time: None,
        min_centre_distance: None,
        energy_change: None,
        energy_drift: None,
        steps: 0,
        t_reached: None,
        status: String::new(),
        wall_time: 0.0,
    };
    let outcome = catch_unwind(AssertUnwindSafe(|| {
        fill_row(case, report_times, run_dir, &mut row)
    }));
    row.status = match outcome {
        Ok(Ok(())) => "completed".into(),
        Ok(Err(reason)) => format!("failed: {}", one_line(&reason)),
        Err(panic) => {
            let message = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown".into());
            format!("failed: panic: {}", one_line(&message))
        }
    };
    row.wall_time = start.elapsed().as_secs_f64();
    row
}

fn fill_row(
    case: &SweepCase,
    report_times: &[f64],
    run_dir: Option<&Path>,
    row: &mut SweepRow,
) -> Result<(), String> {
    let config = scenario::parse(&case.scenario_text, &case.origin).map_err(|e| e.to_string())?;
    let system = System::new(&config).map_err(|e| e.to_string())?;
    let options = SolveOptions::from_config(&config);
    let writer = match run_dir {
        Some(dir) => Some(
            RunWriter::create(
                dir,
                StateHeader::of(&config, &system),
                system.sub_tensions.len(),
                options.t_end,
            )
            .map_err(|e| e.to_string())?,
        ),
        None => None,
    };
    let mut sink = CaseSink {
        report_times,
        nearest: vec![None; report_times.len()],
        writer,
    };
    let outcome = solve_system_into(system, &options, &mut sink);
    let st = &outcome.statistics;
    let half = 0.5 * options.output_interval * (1.0 + 1e-9);
    row.target_omega_at = sink
        .nearest
        .iter()
        .map(|n| n.filter(|&(d, _)| d <= half).map(|(_, w)| w))
        .collect();
    row.peak_tension = Some(st.peak_tension.value);
    row.peak_tension_time = Some(st.peak_tension.time);
    row.min_tension = Some(st.min_tension.value);
    row.min_tension_time = Some(st.min_tension.time);
    row.min_centre_distance = Some(st.min_distance.value);
    row.energy_change = outcome
        .first
        .as_ref()
        .zip(outcome.last.as_ref())
        .map(|(a, b)| b.energy - a.energy);
    row.energy_drift = Some(st.energy_drift);
    row.steps = st.counters.steps;
    row.t_reached = Some(st.t_reached);
    if let Some(writer) = sink.writer.take() {
        writer
            .finish(&outcome, &RunStatus::of(&outcome.end, None))
            .map_err(|e| e.to_string())?;
    }
    match outcome.end {
        End::Completed => Ok(()),
        End::Failed(f) => Err(f.to_string()),
        End::Stopped => Err("stopped before t_end (an output could not be written)".into()),
    }
}

/// One CSV field: quoted when it holds a comma, a quote or a line break.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// A value literal as a CSV cell: a TOML string as its content (`"ancf"` → `ancf`), anything
/// else as written.
fn csv_value(literal: &str) -> String {
    match literal.trim().parse::<toml_edit::Value>() {
        Ok(toml_edit::Value::String(s)) => s.value().clone(),
        _ => literal.to_string(),
    }
}

fn number(x: Option<f64>) -> String {
    x.map_or_else(String::new, |x| format!("{x:e}"))
}

/// The summary table: header, then one row per case in the order of `rows` (give them in
/// case order): `case`, every parameter's literal (a string's content; column = the
/// parameter's name), |ω| at the
/// report times, peak and minimum tension with their times, minimum centre distance, energy
/// change and drift, steps, time reached, status. Numbers as `{:e}` (shortest round-trip), an
/// absent value as an empty field; wall times are not in it, so that two runs of a sweep give
/// byte-identical files.
pub fn csv(spec: &SweepSpec, rows: &[SweepRow]) -> String {
    let mut header = vec!["case".to_string()];
    header.extend(spec.parameters.iter().map(|p| csv_field(&p.column)));
    header.extend(spec.result_columns());
    let mut out = header.join(",") + "\n";
    for r in rows {
        let mut fields = vec![r.index.to_string()];
        fields.extend(r.values.iter().map(|(_, v)| csv_field(&csv_value(v))));
        fields.extend(r.target_omega_at.iter().map(|w| number(*w)));
        fields.extend([
            number(r.peak_tension),
            number(r.peak_tension_time),
            number(r.min_tension),
            number(r.min_tension_time),
            number(r.min_centre_distance),
            number(r.energy_change),
            number(r.energy_drift),
            r.steps.to_string(),
            number(r.t_reached),
            csv_field(&r.status),
        ]);
        out += &fields.join(",");
        out.push('\n');
    }
    out
}

/// Runs `cases` in parallel on `jobs` threads (None: all cores), in case order, with a progress
/// bar on stderr when `progress` (indicatif draws nothing when stderr is not a terminal);
/// `run_dirs` gives each case's run folder for [`run_case_keeping`].
pub fn run_cases(
    cases: &[SweepCase],
    report_times: &[f64],
    jobs: Option<usize>,
    progress: bool,
    run_dirs: Option<&Path>,
) -> Result<Vec<SweepRow>, SweepError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.unwrap_or(0))
        .build()
        .map_err(|e| SweepError::Jobs {
            jobs: jobs.unwrap_or(0),
            reason: e.to_string(),
        })?;
    let bar = ProgressBar::with_draw_target(
        Some(cases.len() as u64),
        if progress {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        },
    )
    .with_style(
        ProgressStyle::with_template(
            "sweep [{bar:40}] {pos}/{len} cases {elapsed_precise} (eta {eta})",
        )
        .expect("static template"),
    );
    let rows = pool.install(|| {
        cases
            .par_iter()
            .map(|case| {
                let dir = run_dirs.map(|d| d.join(format!("case_{:06}", case.index)));
                let row = run_case_keeping(case, report_times, dir.as_deref());
                bar.inc(1);
                row
            })
            .collect()
    });
    bar.finish_and_clear();
    Ok(rows)
}

/// Expands `spec` and runs every case in parallel ([`run_cases`]): the rows in case order.
pub fn run_local(
    spec: &SweepSpec,
    jobs: Option<usize>,
    progress: bool,
) -> Result<Vec<SweepRow>, SweepError> {
    let cases = spec.cases()?;
    run_cases(&cases, &spec.report_times, jobs, progress, None)
}

/// The audit record `sweep.json`: the spec (with the base scenario's text) and every case's
/// expanded values.
#[derive(Debug, Clone, Serialize)]
pub struct Audit<'a> {
    /// The spec.
    pub spec: &'a SweepSpec,
    /// (index, values) of every case.
    pub cases: Vec<AuditCase<'a>>,
}

/// One case in [`Audit`].
#[derive(Debug, Clone, Serialize)]
pub struct AuditCase<'a> {
    /// Index.
    pub index: usize,
    /// (key, literal) values.
    pub values: &'a [(String, String)],
}

/// `sweep.json`'s text (deterministic).
pub fn audit_json(spec: &SweepSpec, cases: &[SweepCase]) -> String {
    let audit = Audit {
        spec,
        cases: cases
            .iter()
            .map(|c| AuditCase {
                index: c.index,
                values: &c.values,
            })
            .collect(),
    };
    // Strings and finite numbers only: serialising cannot fail.
    serde_json::to_string_pretty(&audit).unwrap_or_default() + "\n"
}

/// Reproducible random draws from IEEE arithmetic only.
mod draw {
    /// splitmix64 step.
    fn splitmix(state: &mut u64) -> u64 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// xoshiro256** (Blackman & Vigna), seeded by splitmix64.
    #[derive(Debug, Clone)]
    pub struct Xoshiro([u64; 4]);

    impl Xoshiro {
        /// The stream of parameter `stream` under `seed`.
        pub fn new(seed: u64, stream: u64) -> Xoshiro {
            let mut s = seed ^ stream.wrapping_mul(0xD1B5_4A32_D192_ED03);
            Xoshiro([
                splitmix(&mut s),
                splitmix(&mut s),
                splitmix(&mut s),
                splitmix(&mut s),
            ])
        }

        fn next(&mut self) -> u64 {
            let s = &mut self.0;
            let result = s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
            let t = s[1] << 17;
            s[2] ^= s[0];
            s[3] ^= s[1];
            s[1] ^= s[2];
            s[0] ^= s[3];
            s[2] ^= t;
            s[3] = s[3].rotate_left(45);
            result
        }

        /// Uniform in [0, 1) with 53 random bits.
        pub fn uniform(&mut self) -> f64 {
            (self.next() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
        }

        /// Standard normal by Marsaglia's polar method.
        pub fn normal(&mut self) -> f64 {
            loop {
                let u = 2.0 * self.uniform() - 1.0;
                let v = 2.0 * self.uniform() - 1.0;
                let s = u * u + v * v;
                if s > 0.0 && s < 1.0 {
                    return u * (-2.0 * ln(s) / s).sqrt();
                }
            }
        }
    }

    /// ln 2 split (fdlibm): `LN2_HI` has its low 32 bits zero, so k·LN2_HI is exact.
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);

    /// ln x for finite x > 0 from IEEE operations only (sqrt is correctly rounded): x = m·2ᵉ
    /// with m in [√½, √2), ln m = 2 atanh s, s = (m − 1)/(m + 1), |s| < 0.172, by its series
    /// to s⁴¹ (error < 1e-17 relative).
    pub fn ln(x: f64) -> f64 {
        let (mut m, mut e) = (x, 0i32);
        if m < f64::MIN_POSITIVE {
            m *= (1u64 << 54) as f64;
            e -= 54;
        }
        let bits = m.to_bits();
        e += ((bits >> 52) & 0x7ff) as i32 - 1023;
        m = f64::from_bits((bits & !(0x7ff << 52)) | (1023 << 52));
        if m > std::f64::consts::SQRT_2 {
            m *= 0.5;
            e += 1;
        }
        let s = (m - 1.0) / (m + 1.0);
        let s2 = s * s;
        let mut term = s;
        let mut sum = 0.0;
        for k in 0..21 {
            sum += term / (2 * k + 1) as f64;
            term *= s2;
        }
        let e = e as f64;
        e * LN2_HI + (e * LN2_LO + 2.0 * sum)
    }

    /// eˣ for |x| < 700 from IEEE operations only: x = k ln 2 + r, |r| <= ln2/2, Taylor series
    /// of eʳ to r²⁰, times 2ᵏ built from its bits (Cody–Waite: ln 2 in two parts).
    pub fn exp(x: f64) -> f64 {
        let k = (x / (LN2_HI + LN2_LO)).round();
        let r = (x - k * LN2_HI) - k * LN2_LO;
        let mut term = 1.0;
        let mut sum = 1.0;
        for n in 1..=20 {
            term *= r / n as f64;
            sum += term;
        }
        sum * f64::from_bits(((k as i64 + 1023) as u64) << 52)
    }

    #[cfg(test)]
    mod tests {
        #[test]
        fn ln_and_exp_match_the_platform_to_round_off() {
            for &x in &[1e-300, 1e-7, 0.3, 1.0, 1.5, 2.0, 7000.0, 1e300] {
                let (a, b) = (super::ln(x), x.ln());
                assert!(
                    (a - b).abs() <= 4e-16 * b.abs().max(1.0),
                    "ln {x}: {a} vs {b}"
                );
            }
            for &x in &[-600.0, -1.0, -1e-9, 0.0, 0.5, 3.0, 600.0] {
                let (a, b) = (super::exp(x), x.exp());
                assert!((a - b).abs() <= 2e-15 * b, "exp {x}: {a} vs {b}");
            }
        }

        #[test]
        fn draws_are_pinned() {
            // Pinned values: a change of the generator changes every random sweep.
            let mut s = super::Xoshiro::new(1, 0);
            let u = s.uniform();
            let n = s.normal();
            // Bits measured on x86_64 Linux; IEEE arithmetic alone makes them the same
            // everywhere.
            assert_eq!(u.to_bits(), 0x3fe6_7e55_eda1_f8e2, "{u}");
            assert_eq!(n.to_bits(), 0x3fe7_484a_e0a4_5002, "{n}");
            let mut t = super::Xoshiro::new(1, 0);
            assert_eq!(t.uniform().to_bits(), u.to_bits());
            assert_eq!(t.normal().to_bits(), n.to_bits());
        }
    }
}
