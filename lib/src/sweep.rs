//! Parameter sweeps over any scenario key: a spec file ([`SweepSpec`]) names a base scenario,
//! fixed overrides and parameters over lists, ranges or seeded random draws.
//! [`run_into`] is `tether sweep`: it generates each case's values as a worker thread becomes
//! free ([`SweepSpec::values`], a lazy iterator), writes them into the scenario text, validates
//! and runs the case, and streams the rows to `sweep.csv` and `timing.csv` in case order, so
//! that memory does not grow with the number of cases (docs/sweep-memory.md) and a stopped
//! sweep keeps every row it finished. [`SweepSpec::cases`] instead expands the spec into
//! self-contained [`SweepCase`]s (each with its scenario text, all validated), [`run_case`]
//! runs one into a [`SweepRow`] and [`csv`] writes the summary table: a case is
//! serde-serialisable so that it can be shipped to another machine as JSON and run there.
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
//! is not valid is reported with its index, its values and the scenario layer's message
//! naming the key: by [`SweepSpec::cases`] as its error, by [`run_into`] as an error when it is
//! the first case (nothing is written then) and otherwise as the case's row, status
//! `invalid: <reason>`, the other cases running.
//!
//! # Order, determinism and signals
//!
//! A row is written once every case before it has finished (the finished rows after the first
//! unfinished case wait in memory, at most [`ROW_WINDOW`] of them: a case that far ahead waits
//! to start), and each file is flushed after each row. Rows are therefore in case order and
//! `sweep.csv` is byte-identical between reruns and between thread counts. A signal watched by
//! [`crate::signal::Interrupt`] (SIGINT, SIGTERM in `tether sweep`) starts no new case; the
//! running ones stop at their next step (status `interrupted by SIGINT`, the values computed
//! so far in the row, and with `--keep-runs` the whole run folder, `summary.json` saying
//! `interrupted`), and every case not started gets its row with status
//! `not run: interrupted by SIGINT` and no wall time in `timing.csv`.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::ops::ControlFlow;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::{Deserialize, Serialize};

use crate::integrate::SolveOptions;
use crate::output::run::{RunStatus, RunWriter};
use crate::output::state::StateHeader;
use crate::scenario;
use crate::signal::Interrupt;
use crate::solve::{solve_system_into, End, Record, Sink};
use crate::system::System;
use crate::text::one_line;
use crate::Config;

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

    /// The number of values of a list or range (None for random parameters).
    pub fn count(&self) -> Option<usize> {
        match self {
            Values::List(v) => Some(v.len()),
            Values::Range { count, .. } => Some(*count),
            _ => None,
        }
    }

    /// Value `i` of a list or range (None for random parameters or `i` out of range), computed
    /// when asked: a range of a million values is never held.
    pub fn literal(&self, i: usize) -> Option<String> {
        match *self {
            Values::List(ref v) => v.get(i).cloned(),
            Values::Range {
                start,
                stop,
                count,
                log,
            } if i < count => {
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
                Some(real_literal(x))
            }
            _ => None,
        }
    }

    /// The literals of a list or range (None for random parameters).
    pub fn literals(&self) -> Option<Vec<String>> {
        let n = self.count()?;
        (0..n).map(|i| self.literal(i)).collect()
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

/// The value literals of each case in turn ([`SweepSpec::values`]).
#[derive(Debug, Clone)]
pub struct CaseValues<'a> {
    spec: &'a SweepSpec,
    /// The next case's index.
    next: usize,
    total: usize,
    /// The random parameters' streams (None for a list or range).
    streams: Vec<Option<draw::Xoshiro>>,
}

impl Iterator for CaseValues<'_> {
    type Item = Vec<(String, String)>;

    fn next(&mut self) -> Option<Self::Item> {
        let c = self.next;
        if c >= self.total {
            return None;
        }
        self.next += 1;
        let spec = self.spec;
        let draws = spec.samples.unwrap_or(1).max(1);
        // Grid: the list/range parameters' indices, last fastest, over c / draws.
        let mut grid = c / draws;
        let mut grid_index = vec![0; spec.parameters.len()];
        if spec.combine == Combine::Grid {
            for (i, p) in spec.parameters.iter().enumerate().rev() {
                if let Some(l) = p.values.count() {
                    grid_index[i] = grid % l;
                    grid /= l;
                }
            }
        }
        let values = spec
            .parameters
            .iter()
            .zip(&mut self.streams)
            .zip(grid_index)
            .map(|((p, stream), g)| {
                let literal = match stream {
                    Some(stream) => real_literal(match p.values {
                        Values::Uniform { low, high } => low + (high - low) * stream.uniform(),
                        Values::Normal { mean, std } => mean + std * stream.normal(),
                        _ => unreachable!("random parameters have a stream"),
                    }),
                    None => {
                        let i = match spec.combine {
                            Combine::Grid => g,
                            Combine::Zip => c,
                        };
                        p.values.literal(i).expect("the case count fits every list")
                    }
                };
                (p.key.clone(), literal)
            })
            .collect();
        Some(values)
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = self.total - self.next;
        (n, Some(n))
    }
}

impl ExactSizeIterator for CaseValues<'_> {}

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
            .filter_map(|(i, p)| p.values.count().map(|l| (i, l)))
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

    /// The number of cases.
    pub fn case_count(&self) -> usize {
        // Checked when the spec was parsed.
        self.count().unwrap_or(0)
    }

    /// The value literals of every case, in case order (before they are written into the
    /// scenario); [`SweepSpec::values`] gives them one at a time.
    pub fn case_values(&self) -> Result<Vec<Vec<(String, String)>>, SweepError> {
        Ok(self.values()?.collect())
    }

    /// The value literals of each case in turn, in case order, generated as they are asked
    /// for (the random draws in sequence): a sweep of a million cases holds one at a time.
    pub fn values(&self) -> Result<CaseValues<'_>, SweepError> {
        let total = self.count()?;
        Ok(CaseValues {
            spec: self,
            next: 0,
            total,
            streams: self
                .parameters
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    p.values
                        .is_random()
                        .then(|| draw::Xoshiro::new(self.seed, i as u64))
                })
                .collect(),
        })
    }

    /// The base scenario's text with the `[set]` overrides written in: every case starts from
    /// it.
    pub fn based_text(&self) -> Result<String, SweepError> {
        scenario::set_keys(&self.base_text, &self.base, &self.set).map_err(|e| {
            self.invalid(
                "set",
                format!("{} keys", self.set.len()),
                one_line(&e.to_string()),
            )
        })
    }

    /// The error of case `index` with `values`: `reason` is the scenario layer's message.
    fn case_error(&self, index: usize, values: &[(String, String)], reason: String) -> SweepError {
        SweepError::Case {
            path: self.origin.clone(),
            index,
            values: values
                .iter()
                .map(|(k, v)| format!("{k} = {v}"))
                .collect::<Vec<_>>()
                .join(", "),
            reason,
        }
    }

    /// Case `index` with `values` written into `based` ([`SweepSpec::based_text`]), validated
    /// as a scenario (and its t_end checked against the report times): its scenario text and
    /// configuration, or the error naming the case, its values and the key.
    pub fn case(
        &self,
        based: &str,
        index: usize,
        values: Vec<(String, String)>,
    ) -> Result<(SweepCase, Config), SweepError> {
        let mut text = based.to_string();
        for (key, literal) in &values {
            text = scenario::set_keys(&text, &self.base, &[(key.clone(), literal.clone())])
                .map_err(|e| self.case_error(index, &values, one_line(&e.to_string())))?;
        }
        let config = scenario::parse(&text, &self.base)
            .map_err(|e| self.case_error(index, &values, one_line(&e.to_string())))?;
        if let Some(&t) = self
            .report_times
            .iter()
            .find(|&&t| t > config.solver.t_end * (1.0 + 1e-12))
        {
            return Err(self.case_error(
                index,
                &values,
                format!(
                    "report time {} s is after the case's solver.t_end = {} s",
                    scenario::short(t),
                    scenario::short(config.solver.t_end)
                ),
            ));
        }
        let case = SweepCase {
            index,
            values,
            scenario_text: text,
            origin: self.base.clone(),
        };
        Ok((case, config))
    }

    /// Every case with its scenario text, each validated ([`SweepSpec::case`]): the first case
    /// that is not valid is the error. This holds every case's text (a small sweep, or cases
    /// shipped elsewhere); [`run_into`] generates and validates each case as it runs instead.
    pub fn cases(&self) -> Result<Vec<SweepCase>, SweepError> {
        let based = self.based_text()?;
        self.values()?
            .enumerate()
            .map(|(index, values)| self.case(&based, index, values).map(|(case, _)| case))
            .collect()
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

/// What a case's run watches: |ω| near the report times, a signal (the run stops at its next
/// step); and, with `--keep-runs`, the run's files (the rest of a row comes from the run's
/// `Outcome`).
struct CaseSink<'a> {
    report_times: &'a [f64],
    /// (|t − t_report|, |ω|) of the nearest sample so far.
    nearest: Vec<Option<(f64, f64)>>,
    writer: Option<RunWriter>,
    interrupt: &'a Interrupt,
}

impl Sink for CaseSink<'_> {
    fn sample(&mut self, r: &Record, q: &[f64], v: &[f64]) -> ControlFlow<()> {
        for (nearest, &t) in self.nearest.iter_mut().zip(self.report_times) {
            let d = (r.t - t).abs();
            if nearest.is_none_or(|(best, _)| d < best) {
                *nearest = Some((d, r.target_omega_norm));
            }
        }
        match &mut self.writer {
            Some(w) => w.sample(r, q, v),
            None => ControlFlow::Continue(()),
        }
    }

    fn step(&mut self, t: f64) -> ControlFlow<()> {
        if self.interrupt.is_set() {
            return ControlFlow::Break(());
        }
        match &mut self.writer {
            Some(w) => w.step(t),
            None => ControlFlow::Continue(()),
        }
    }
}

/// The status of a case stopped by `signal` while it ran (what it computed is in its row).
fn interrupted_status(signal: &str) -> String {
    format!("interrupted by {signal}")
}

/// The status of a case a signal kept from starting.
fn not_run_status(signal: &str) -> String {
    format!("not run: interrupted by {signal}")
}

impl SweepRow {
    /// A row with no results yet.
    fn empty(index: usize, values: Vec<(String, String)>, report_times: usize) -> SweepRow {
        SweepRow {
            index,
            values,
            target_omega_at: vec![None; report_times],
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
        }
    }

    /// Whether the case's scenario was not valid (status `invalid: <reason>`).
    pub fn invalid(&self) -> bool {
        self.status.starts_with("invalid: ")
    }

    /// Whether a signal stopped the case while it ran (status `interrupted by <signal>`).
    pub fn interrupted(&self) -> bool {
        self.status.starts_with("interrupted by ")
    }

    /// Whether a signal kept the case from starting (status `not run: ...`).
    pub fn not_run(&self) -> bool {
        self.status.starts_with("not run: ")
    }
}

/// Runs one case; never panics: a scenario, assembly, integration or output error (and, as a
/// last resort, a panic) becomes the row's `failed: <reason>` status with whatever was
/// computed up to then.
pub fn run_case(case: &SweepCase, report_times: &[f64]) -> SweepRow {
    run_case_keeping(case, report_times, None, &Interrupt::default())
}

/// [`run_case`], also writing the case's run folder into `run_dir` as `tether simulate` does
/// (`trajectory.csv`, `summary.json`, `final_state.json`, plots) when given; a signal on
/// `interrupt` stops it at its next step (status `interrupted by SIGINT`).
pub fn run_case_keeping(
    case: &SweepCase,
    report_times: &[f64],
    run_dir: Option<&Path>,
    interrupt: &Interrupt,
) -> SweepRow {
    run_row(
        case.index,
        case.values.clone(),
        report_times,
        run_dir,
        interrupt,
        || scenario::parse(&case.scenario_text, &case.origin).map_err(|e| e.to_string()),
    )
}

/// How a case that ran to its end or was stopped ended (an error is `Err`).
enum CaseEnd {
    Completed,
    Interrupted(&'static str),
}

/// Runs the case whose configuration `config` gives (an `Err` is the case's failure), into
/// its row; a signal on `interrupt` stops it at its next step.
fn run_row(
    index: usize,
    values: Vec<(String, String)>,
    report_times: &[f64],
    run_dir: Option<&Path>,
    interrupt: &Interrupt,
    config: impl FnOnce() -> Result<Config, String>,
) -> SweepRow {
    let start = Instant::now();
    let mut row = SweepRow::empty(index, values, report_times.len());
    let outcome = catch_unwind(AssertUnwindSafe(|| {
        let config = config()?;
        fill_row(&config, report_times, run_dir, interrupt, &mut row)
    }));
    row.status = match outcome {
        Ok(Ok(CaseEnd::Completed)) => "completed".into(),
        Ok(Ok(CaseEnd::Interrupted(signal))) => interrupted_status(signal),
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
    config: &Config,
    report_times: &[f64],
    run_dir: Option<&Path>,
    interrupt: &Interrupt,
    row: &mut SweepRow,
) -> Result<CaseEnd, String> {
    let system = System::new(config).map_err(|e| e.to_string())?;
    let options = SolveOptions::from_config(config);
    let writer = match run_dir {
        Some(dir) => Some(
            RunWriter::create(
                dir,
                StateHeader::of(config, &system),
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
        interrupt,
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
    // A run stopped while a signal is set was stopped by it (an output error alone stops a
    // run too, without one).
    let signal = match outcome.end {
        End::Stopped => interrupt.name(),
        _ => None,
    };
    if let Some(writer) = sink.writer.take() {
        writer
            .finish(&outcome, &RunStatus::of(&outcome.end, signal))
            .map_err(|e| e.to_string())?;
    }
    match (outcome.end, signal) {
        (End::Completed, _) => Ok(CaseEnd::Completed),
        (End::Failed(f), _) => Err(f.to_string()),
        (End::Stopped, Some(signal)) => Ok(CaseEnd::Interrupted(signal)),
        (End::Stopped, None) => Err("stopped before t_end (an output could not be written)".into()),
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

/// The summary table's header line ([`csv`]), with its line break.
pub fn csv_header(spec: &SweepSpec) -> String {
    let mut header = vec!["case".to_string()];
    header.extend(spec.parameters.iter().map(|p| csv_field(&p.column)));
    header.extend(spec.result_columns());
    header.join(",") + "\n"
}

/// One row of the summary table ([`csv`]), with its line break.
pub fn csv_row(r: &SweepRow) -> String {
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
    fields.join(",") + "\n"
}

/// The summary table: header, then one row per case in the order of `rows` (give them in
/// case order): `case`, every parameter's literal (a string's content; column = the
/// parameter's name), |ω| at the
/// report times, peak and minimum tension with their times, minimum centre distance, energy
/// change and drift, steps, time reached, status. Numbers as `{:e}` (shortest round-trip), an
/// absent value as an empty field; wall times are not in it, so that two runs of a sweep give
/// byte-identical files.
pub fn csv(spec: &SweepSpec, rows: &[SweepRow]) -> String {
    rows.iter()
        .fold(csv_header(spec), |out, r| out + &csv_row(r))
}

/// One line of `timing.csv` (`case,wall_time_s`; a case that did not run has no time).
fn timing_row(r: &SweepRow) -> String {
    if r.not_run() {
        format!("{},\n", r.index)
    } else {
        format!("{},{:.6}\n", r.index, r.wall_time)
    }
}

/// Most rows finished but not yet handed on in case order: a case this far past the first
/// unfinished one waits to start, so that the rows held stay bounded (a row is a few hundred
/// bytes).
pub const ROW_WINDOW: usize = 16_384;

/// What [`drive`] shares between its workers.
struct Queue<I, E> {
    cases: I,
    /// Position of the next case to start.
    next: usize,
    /// Rows handed to `emit` (cases 0..written).
    written: usize,
    /// Finished rows after the first unfinished case, by position.
    pending: BTreeMap<usize, SweepRow>,
    emit: E,
    /// `emit` asked to stop.
    stopped: bool,
}

/// Runs the cases `cases` yields (`total` of them) on `jobs` threads (None: all cores), with a
/// progress bar on stderr when `progress`: `run(position, case)` gives each case's row, and
/// `emit` receives every row in case order as soon as the cases before it have finished
/// (`Break` stops the sweep: no case starts after it, and the running ones are finished).
/// Cases are taken from `cases` as threads become free, and at most [`ROW_WINDOW`] past the
/// first unfinished one. After a signal on `interrupt` no case starts; the running ones stop
/// at their next step (`run` watches `interrupt`), and every case not started is emitted as
/// `not_run(position, case, signal)`.
#[allow(clippy::too_many_arguments)]
fn drive<C, I, E>(
    cases: I,
    total: usize,
    jobs: Option<usize>,
    progress: bool,
    interrupt: &Interrupt,
    run: impl Fn(usize, C) -> SweepRow + Sync,
    not_run: impl Fn(usize, C, &str) -> SweepRow,
    emit: E,
) -> Result<(), SweepError>
where
    C: Send,
    I: Iterator<Item = C> + Send,
    E: FnMut(SweepRow) -> ControlFlow<()> + Send,
{
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.unwrap_or(0))
        .build()
        .map_err(|e| SweepError::Jobs {
            jobs: jobs.unwrap_or(0),
            reason: e.to_string(),
        })?;
    let bar = ProgressBar::with_draw_target(
        Some(total as u64),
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
    let queue = Mutex::new(Queue {
        cases,
        next: 0,
        written: 0,
        pending: BTreeMap::new(),
        emit,
        stopped: false,
    });
    let moved = Condvar::new();
    let lock = || queue.lock().unwrap_or_else(|e| e.into_inner());
    let worker = || loop {
        let (position, case) = {
            let mut q = lock();
            loop {
                if q.stopped || interrupt.is_set() {
                    return;
                }
                if q.next < q.written + ROW_WINDOW {
                    break;
                }
                // A signal sets no condition variable: look again now and then.
                q = moved
                    .wait_timeout(q, Duration::from_millis(50))
                    .unwrap_or_else(|e| e.into_inner())
                    .0;
            }
            match q.cases.next() {
                Some(case) => {
                    q.next += 1;
                    (q.next - 1, case)
                }
                None => return,
            }
        };
        let row = run(position, case);
        bar.inc(1);
        let mut q = lock();
        q.pending.insert(position, row);
        let Queue {
            pending,
            written,
            emit,
            stopped,
            ..
        } = &mut *q;
        while let Some(row) = pending.remove(written) {
            *written += 1;
            if !*stopped && emit(row).is_break() {
                *stopped = true;
            }
        }
        moved.notify_all();
    };
    pool.scope(|s| {
        for _ in 0..pool.current_num_threads() {
            s.spawn(|_| worker());
        }
    });
    bar.finish_and_clear();
    let mut q = queue.into_inner().unwrap_or_else(|e| e.into_inner());
    if let (false, Some(signal)) = (q.stopped, interrupt.name()) {
        // Every case started has its row: the rest did not run.
        for case in q.cases.by_ref() {
            let row = not_run(q.next, case, signal);
            q.next += 1;
            if (q.emit)(row).is_break() {
                break;
            }
        }
    }
    Ok(())
}

/// Runs `cases` in parallel on `jobs` threads (None: all cores), with a progress bar on stderr
/// when `progress` (indicatif draws nothing when stderr is not a terminal); `run_dirs` gives
/// each case's run folder for [`run_case_keeping`]. A signal on `interrupt` starts no new
/// case and stops the running ones at their next step (status `interrupted by SIGINT`; the
/// rest `not run: interrupted by SIGINT`). The rows in case order.
pub fn run_cases(
    cases: &[SweepCase],
    report_times: &[f64],
    jobs: Option<usize>,
    progress: bool,
    run_dirs: Option<&Path>,
    interrupt: &Interrupt,
) -> Result<Vec<SweepRow>, SweepError> {
    let mut rows = Vec::with_capacity(cases.len());
    drive(
        cases.iter(),
        cases.len(),
        jobs,
        progress,
        interrupt,
        |_, case| {
            let dir = run_dirs.map(|d| d.join(format!("case_{:06}", case.index)));
            run_case_keeping(case, report_times, dir.as_deref(), interrupt)
        },
        |_, case, signal| {
            let mut row = SweepRow::empty(case.index, case.values.clone(), report_times.len());
            row.status = not_run_status(signal);
            row
        },
        |row| {
            rows.push(row);
            ControlFlow::Continue(())
        },
    )?;
    Ok(rows)
}

/// Runs every case of `spec` in parallel ([`run_into`]'s engine, each case generated and
/// validated as it runs: an invalid one is its row, status `invalid: <reason>`): the rows in
/// case order.
pub fn run_local(
    spec: &SweepSpec,
    jobs: Option<usize>,
    progress: bool,
) -> Result<Vec<SweepRow>, SweepError> {
    let based = spec.based_text()?;
    let mut rows = Vec::with_capacity(spec.case_count());
    drive(
        spec.values()?,
        spec.case_count(),
        jobs,
        progress,
        &Interrupt::default(),
        |index, values| spec_case_row(spec, &based, index, values, None, &Interrupt::default()),
        |index, values, _| SweepRow::empty(index, values, spec.report_times.len()),
        |row| {
            rows.push(row);
            ControlFlow::Continue(())
        },
    )?;
    Ok(rows)
}

/// Case `index` of `spec` with `values`, written into `based`, validated and run: an invalid
/// case is its row with status `invalid: <reason>` (the scenario layer's message).
fn spec_case_row(
    spec: &SweepSpec,
    based: &str,
    index: usize,
    values: Vec<(String, String)>,
    run_dir: Option<&Path>,
    interrupt: &Interrupt,
) -> SweepRow {
    let start = Instant::now();
    match spec.case(based, index, values.clone()) {
        Ok((case, config)) => {
            // The text is not needed any more: only the configuration runs.
            drop(case);
            run_row(
                index,
                values,
                &spec.report_times,
                run_dir,
                interrupt,
                || Ok(config),
            )
        }
        Err(e) => {
            let mut row = SweepRow::empty(index, values, spec.report_times.len());
            let reason = match e {
                SweepError::Case { reason, .. } => reason,
                other => other.to_string(),
            };
            row.status = format!("invalid: {}", one_line(&reason));
            row.wall_time = start.elapsed().as_secs_f64();
            row
        }
    }
}

/// How [`run_into`] runs a sweep.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Worker threads (None: all cores).
    pub jobs: Option<usize>,
    /// A progress bar on stderr (drawn only on a terminal).
    pub progress: bool,
    /// Also write each case's run folder into `DIR/runs/case_NNNNNN` ([`run_case_keeping`]).
    pub keep_runs: bool,
    /// A signal here stops the sweep ([`Interrupt::watch`]; the default is never set).
    pub interrupt: Interrupt,
}

/// What [`run_into`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Cases in the sweep (rows in `sweep.csv`).
    pub cases: usize,
    /// Cases that completed.
    pub completed: usize,
    /// Cases that failed (status `failed: ...`).
    pub failed: usize,
    /// Cases whose scenario was not valid (status `invalid: ...`).
    pub invalid: usize,
    /// Cases a signal stopped while they ran.
    pub interrupted: usize,
    /// Cases a signal kept from starting.
    pub not_run: usize,
    /// The first invalid case's error (naming the case, its values and the key).
    pub first_invalid: Option<String>,
    /// The signal that stopped the sweep: number and name.
    pub signal: Option<(i32, &'static str)>,
    /// Wall time of the runs, s.
    pub wall_time: f64,
    /// `sweep.csv`, `sweep.json`, `timing.csv`.
    pub files: Vec<PathBuf>,
}

/// A file of `run_into`'s, written through a buffer: every failure is an
/// [`crate::Error::Output`] naming it.
struct Out {
    path: PathBuf,
    file: BufWriter<File>,
}

impl Out {
    fn create(path: PathBuf) -> Result<Out, crate::Error> {
        match File::create(&path) {
            Ok(f) => Ok(Out {
                path,
                file: BufWriter::new(f),
            }),
            Err(source) => Err(crate::Error::Output { path, source }),
        }
    }

    fn error(&self, source: std::io::Error) -> crate::Error {
        crate::Error::Output {
            path: self.path.clone(),
            source,
        }
    }

    fn write(&mut self, text: &str) -> Result<(), crate::Error> {
        self.file
            .write_all(text.as_bytes())
            .map_err(|e| self.error(e))
    }

    fn flush(&mut self) -> Result<(), crate::Error> {
        self.file.flush().map_err(|e| self.error(e))
    }
}

/// Runs the sweep `spec` into the folder `dir` (created if missing), as `tether sweep` does:
///
/// - the first case is validated before anything is written (a spec whose every case is
///   wrong fails with its error and no files); every case is then generated, validated and
///   run as a thread becomes free, so memory does not grow with the number of cases;
/// - `DIR/sweep.json` (the spec and every case's values) is written first;
/// - `DIR/sweep.csv` and `DIR/timing.csv` get each row as soon as every case before it has
///   finished (rows in case order, flushed as they are written: a killed sweep loses only
///   the rows of its running cases and of those finished after them), so that reruns and
///   any `--jobs` give byte-identical `sweep.csv` files;
/// - a case that is not valid is its row, status `invalid: <reason>`; the others run;
/// - after a signal on `options.interrupt` no case starts, the running ones stop at their
///   next step (status `interrupted by SIGINT`, what they computed in the row and, with
///   `keep_runs`, their whole run folder) and every case not started is a row with status
///   `not run: interrupted by SIGINT`; the summary names the signal.
pub fn run_into(
    spec: &SweepSpec,
    dir: &Path,
    options: &RunOptions,
) -> Result<Summary, crate::Error> {
    let based = spec.based_text()?;
    if let Some(values) = spec.values()?.next() {
        spec.case(&based, 0, values)?;
    }
    std::fs::create_dir_all(dir).map_err(|source| crate::Error::Output {
        path: dir.to_path_buf(),
        source,
    })?;
    // The audit record first: an unwritable folder fails before any case runs.
    let mut audit = Out::create(dir.join("sweep.json"))?;
    write_audit(spec, &mut audit.file).map_err(|e| audit.error(e))?;
    audit.flush()?;
    let mut table = Out::create(dir.join("sweep.csv"))?;
    table.write(&csv_header(spec))?;
    table.flush()?;
    let mut timing = Out::create(dir.join("timing.csv"))?;
    timing.write("case,wall_time_s\n")?;
    timing.flush()?;
    let runs = dir.join("runs");
    let run_dirs = options.keep_runs.then_some(runs.as_path());
    let report_times = spec.report_times.len();
    let mut summary = Summary {
        cases: spec.case_count(),
        completed: 0,
        failed: 0,
        invalid: 0,
        interrupted: 0,
        not_run: 0,
        first_invalid: None,
        signal: None,
        wall_time: 0.0,
        files: vec![table.path.clone(), audit.path.clone(), timing.path.clone()],
    };
    let mut error = None;
    let start = Instant::now();
    drive(
        spec.values()?,
        summary.cases,
        options.jobs,
        options.progress,
        &options.interrupt,
        |index, values| {
            let dir = run_dirs.map(|d| d.join(format!("case_{index:06}")));
            spec_case_row(
                spec,
                &based,
                index,
                values,
                dir.as_deref(),
                &options.interrupt,
            )
        },
        |index, values, signal| {
            let mut row = SweepRow::empty(index, values, report_times);
            row.status = not_run_status(signal);
            row
        },
        |row| {
            if row.completed() {
                summary.completed += 1;
            } else if row.invalid() {
                summary.invalid += 1;
                if summary.first_invalid.is_none() {
                    let reason = row.status["invalid: ".len()..].to_string();
                    summary.first_invalid =
                        Some(spec.case_error(row.index, &row.values, reason).to_string());
                }
            } else if row.interrupted() {
                summary.interrupted += 1;
            } else if row.not_run() {
                summary.not_run += 1;
            } else {
                summary.failed += 1;
            }
            let written = table
                .write(&csv_row(&row))
                .and_then(|()| table.flush())
                .and_then(|()| timing.write(&timing_row(&row)))
                .and_then(|()| timing.flush());
            match written {
                Ok(()) => ControlFlow::Continue(()),
                Err(e) => {
                    error = Some(e);
                    ControlFlow::Break(())
                }
            }
        },
    )?;
    summary.wall_time = start.elapsed().as_secs_f64();
    summary.signal = options.interrupt.signal();
    match error {
        Some(e) => Err(e),
        None => Ok(summary),
    }
}

/// The audit record `sweep.json`: the spec (with the base scenario's text) and every case's
/// expanded values, `{"spec": ..., "cases": [{"index": 0, "values": [[key, literal], ...]},
/// ...]}`, the cases generated as they are written.
pub struct Audit<'a>(pub &'a SweepSpec);

/// One case in [`Audit`].
#[derive(Debug, Clone, Serialize)]
struct AuditCase {
    index: usize,
    values: Vec<(String, String)>,
}

/// [`Audit`]'s `cases`.
struct AuditCases<'a>(&'a SweepSpec);

impl Serialize for Audit<'_> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut s = serializer.serialize_struct("Audit", 2)?;
        s.serialize_field("spec", self.0)?;
        s.serialize_field("cases", &AuditCases(self.0))?;
        s.end()
    }
}

impl Serialize for AuditCases<'_> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let values = self.0.values().map_err(serde::ser::Error::custom)?;
        serializer.collect_seq(
            values
                .enumerate()
                .map(|(index, values)| AuditCase { index, values }),
        )
    }
}

/// Writes `sweep.json`'s text (deterministic) to `out`, one case at a time.
pub fn write_audit(spec: &SweepSpec, out: &mut impl Write) -> std::io::Result<()> {
    serde_json::to_writer_pretty(&mut *out, &Audit(spec)).map_err(std::io::Error::other)?;
    out.write_all(b"\n")
}

/// `sweep.json`'s text ([`write_audit`]) as a string.
pub fn audit_json(spec: &SweepSpec) -> String {
    let mut out = Vec::new();
    // Strings and finite numbers into memory only: writing cannot fail.
    write_audit(spec, &mut out).unwrap_or_default();
    String::from_utf8(out).unwrap_or_default()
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
