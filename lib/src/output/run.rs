//! What a simulation writes: `trajectory.csv`, `summary.json`, the paper's three plots
//! (target centre-of-mass position, Figs. 10/13; target angular velocity, Figs. 11/14; tether
//! force, Figs. 12/15), the chaser–target distance and, with `[orbit]`, the bodies' paths in
//! the orbit plane of the Hill frame.
//!
//! [`RunWriter`] writes them as the run goes (it is the run's [`Sink`]): the output folder and
//! `trajectory.csv` with its header are created before anything is solved, so an output that
//! cannot be written fails at once; rows follow as samples come ([`TrajectoryCsv`]), in whole
//! rows; `summary.json`, `final_state.json` (the state the run ended in, from which
//! `--initial-state` restarts it: [`super::state`]) and the plots are written by
//! [`RunWriter::finish`], whether the run completed, failed or was interrupted. Memory does not grow with the number of samples: the
//! plots keep at most two points per line and time bucket ([`PlotRecorder`]).

use std::fmt::Write as _;
use std::fs::{self, File};
use std::io::{Seek as _, SeekFrom, Write as _};
use std::ops::ControlFlow;
use std::path::{Component, Path, PathBuf};
use std::time::{Duration, Instant};

use super::plot::{self, LinePlot, Series};
use super::state::{FinalState, StateHeader};
use crate::error::Error;
use crate::events::SlackEpisodes;
use crate::solve::{End, Outcome, Record, Sink, Statistics};

/// The columns of `trajectory.csv`, in order, with units (the sub-tether columns
/// `tension_sub_1..4` follow `constraint_residual` in the sub-tether configuration).
pub const CSV_COLUMNS: [&str; 14] = [
    "t",
    "target_x",
    "target_y",
    "target_z",
    "target_wx",
    "target_wy",
    "target_wz",
    "target_w",
    "chaser_x",
    "chaser_y",
    "chaser_z",
    "tension_chaser",
    "energy",
    "constraint_residual",
];

/// Extra columns after the sub-tether tensions.
pub const CSV_EXTRA_COLUMNS: [&str; 18] = [
    "kinetic_energy",
    "elastic_energy",
    "momentum_x",
    "momentum_y",
    "momentum_z",
    "angular_momentum_x",
    "angular_momentum_y",
    "angular_momentum_z",
    "quaternion_norm_error",
    "axial_force_chaser",
    "orbit_potential_energy",
    "deployed_length",
    "reel_rate",
    "reel_power",
    "commanded_tension",
    "target_angular_momentum",
    "control_force",
    "control_torque",
];

/// Rows are handed to the file at least this often (wall time) ...
pub const FLUSH_INTERVAL: Duration = Duration::from_secs(1);
/// ... or once this many bytes of rows are waiting.
pub const FLUSH_BYTES: usize = 1 << 16;

/// Contents of `summary.json`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary<'a> {
    /// Scenario name.
    pub scenario: &'a str,
    /// "completed", "failed" or "interrupted".
    pub status: &'a str,
    /// The failure or interruption, when there was one.
    pub error: Option<String>,
    /// Work and accuracy statistics.
    pub statistics: &'a Statistics,
    /// Target |ω| at the first and last sample, rad/s.
    pub target_omega_start: f64,
    /// Target |ω| at the last sample, rad/s.
    pub target_omega_end: f64,
    /// Largest chaser-end tension on the solution (located between samples), N.
    pub peak_tension_chaser: f64,
    /// Smallest chaser-end tension on the solution, N.
    pub min_tension_chaser: f64,
    /// Time of `peak_tension_chaser`, s.
    pub peak_tension_chaser_time: f64,
    /// Frame of the positions in `trajectory.csv`: `inertial` or `hill` ([`Statistics::frame`]).
    pub frame: &'a str,
    /// Smallest chaser–target centre-of-mass distance on the solution, m
    /// ([`Statistics::min_distance`]).
    pub min_distance: f64,
    /// Its time, s.
    pub min_distance_time: f64,
    /// Smallest target |ω| on the solution, rad/s ([`Statistics::target_omega_min`]).
    pub target_omega_min: f64,
    /// Largest target |ω| on the solution, rad/s ([`Statistics::target_omega_max`]).
    pub target_omega_max: f64,
    /// Slack episodes of the chaser-end segment: count, total time, the first intervals.
    pub chaser_end_slack: &'a SlackEpisodes,
}

/// Maps an I/O error on `path` to [`Error::Output`].
pub(crate) fn io(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Output {
        path: path.to_path_buf(),
        source,
    }
}

/// The names of a trajectory's columns, in order: [`CSV_COLUMNS`], one `tension_sub_k` per
/// sub-tether (k from 1), [`CSV_EXTRA_COLUMNS`]; the values of a record in this order are
/// [`row_values`].
pub fn columns(sub_tethers: usize) -> Vec<String> {
    let mut names: Vec<String> = CSV_COLUMNS.iter().map(|s| s.to_string()).collect();
    names.extend((1..=sub_tethers).map(|i| format!("tension_sub_{i}")));
    names.extend(CSV_EXTRA_COLUMNS.iter().map(|s| s.to_string()));
    names
}

/// Replaces `row` by the values of `r` in the order of [`columns`].
pub fn row_values(r: &Record, row: &mut Vec<f64>) {
    row.clear();
    row.push(r.t);
    row.extend_from_slice(&r.target_position);
    row.extend_from_slice(&r.target_omega);
    row.push(r.target_omega_norm);
    row.extend_from_slice(&r.chaser_position);
    row.extend([r.tension_chaser, r.energy, r.constraint_residual]);
    row.extend_from_slice(&r.sub_tensions);
    row.extend([r.kinetic_energy, r.elastic_energy]);
    row.extend_from_slice(&r.linear_momentum);
    row.extend_from_slice(&r.angular_momentum);
    row.extend([
        r.quaternion_norm_error,
        r.axial_force_chaser,
        r.orbit_potential_energy,
        r.deployed_length,
        r.reel_rate,
        r.reel_power,
        r.commanded_tension.unwrap_or(f64::NAN),
        r.target_angular_momentum,
        r.control_force,
        r.control_torque,
    ]);
}

/// `trajectory.csv` written one sample at a time: the header at creation, then the rows,
/// handed to the file in whole rows every [`FLUSH_INTERVAL`] or [`FLUSH_BYTES`] and at
/// [`TrajectoryCsv::finish`], so that the file holds complete rows only, whenever it is read
/// and however the process ends. Values are written as `{:.12e}`, separated by commas, one row
/// per line (`\n`); no field needs quoting (numbers and the column names).
#[derive(Debug)]
pub struct TrajectoryCsv {
    path: PathBuf,
    file: File,
    /// Complete rows not yet handed to the file.
    rows: String,
    /// One row's values, reused.
    row: Vec<f64>,
    last_flush: Instant,
    /// Bytes of complete rows (and the header) in the file.
    written: u64,
}

impl TrajectoryCsv {
    /// Creates (or truncates) `path` and writes the header, with `sub_tethers` sub-tether
    /// tension columns.
    pub fn create(path: &Path, sub_tethers: usize) -> Result<TrajectoryCsv, Error> {
        let file = File::create(path).map_err(io(path))?;
        let mut csv = TrajectoryCsv {
            path: path.to_path_buf(),
            file,
            rows: columns(sub_tethers).join(",") + "\n",
            row: Vec::new(),
            last_flush: Instant::now(),
            written: 0,
        };
        csv.flush()?;
        Ok(csv)
    }

    /// Appends the row of `r`.
    pub fn write(&mut self, r: &Record) -> Result<(), Error> {
        let row = &mut self.row;
        row_values(r, row);
        for (i, x) in row.iter().enumerate() {
            let sep = if i == 0 { "" } else { "," };
            // Formatting into a String cannot fail.
            let _ = write!(self.rows, "{sep}{x:.12e}");
        }
        self.rows.push('\n');
        if self.rows.len() >= FLUSH_BYTES {
            self.flush()?;
        }
        self.flush_if_due()
    }

    /// Hands the waiting rows to the file if the last hand-over is [`FLUSH_INTERVAL`] ago
    /// (called with every row and, by [`RunWriter`], after every step, so that no row waits
    /// much longer however slowly samples come).
    pub fn flush_if_due(&mut self) -> Result<(), Error> {
        if !self.rows.is_empty() && self.last_flush.elapsed() >= FLUSH_INTERVAL {
            self.flush()?;
        }
        Ok(())
    }

    /// Hands the remaining rows to the file; returns its path.
    pub fn finish(mut self) -> Result<PathBuf, Error> {
        self.flush()?;
        Ok(self.path)
    }

    /// Hands the complete rows written so far to the file in one write. A write that fails
    /// (a full disk, a file size limit) may have put part of them in the file: the file is
    /// cut back to its complete rows, which a later flush continues.
    fn flush(&mut self) -> Result<(), Error> {
        if let Err(e) = self.file.write_all(self.rows.as_bytes()) {
            // Best effort: the write's error is the one to report.
            let _ = self.file.set_len(self.written);
            let _ = self.file.seek(SeekFrom::Start(self.written));
            return Err(io(&self.path)(e));
        }
        self.written += self.rows.len() as u64;
        self.rows.clear();
        self.last_flush = Instant::now();
        Ok(())
    }
}

/// Writes a whole trajectory as CSV (as [`TrajectoryCsv`] does sample by sample).
pub fn write_csv(path: &Path, records: &[Record]) -> Result<(), Error> {
    let subs = records.first().map(|r| r.sub_tensions.len()).unwrap_or(0);
    let mut csv = TrajectoryCsv::create(path, subs)?;
    for r in records {
        csv.write(r)?;
    }
    csv.finish().map(drop)
}

/// A plotted quantity of a [`Record`].
#[derive(Debug, Clone, Copy, PartialEq)]
enum Quantity {
    TargetPosition(usize),
    TargetOmega(usize),
    TargetOmegaNorm,
    TensionChaser,
    SubTension(usize),
    Distance,
    DeployedLength,
    ReelRate,
    CommandedTension,
    TargetAngularMomentum,
}

impl Quantity {
    fn of(self, r: &Record) -> f64 {
        match self {
            Quantity::TargetPosition(i) => r.target_position[i],
            Quantity::TargetOmega(i) => r.target_omega[i],
            Quantity::TargetOmegaNorm => r.target_omega_norm,
            Quantity::TensionChaser => r.tension_chaser,
            Quantity::SubTension(i) => r.sub_tensions.get(i).copied().unwrap_or(f64::NAN),
            Quantity::Distance => {
                let (a, b) = (r.chaser_position, r.target_position);
                ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt()
            }
            Quantity::DeployedLength => r.deployed_length,
            Quantity::ReelRate => r.reel_rate,
            Quantity::CommandedTension => r.commanded_tension.unwrap_or(f64::NAN),
            Quantity::TargetAngularMomentum => r.target_angular_momentum,
        }
    }

    fn label(self) -> String {
        let axis = |i: usize| ["x", "y", "z"][i];
        match self {
            Quantity::TargetPosition(i) => axis(i).to_string(),
            Quantity::TargetOmega(i) => format!("ω_{} (body)", axis(i)),
            Quantity::TargetOmegaNorm => "|ω|".into(),
            Quantity::TensionChaser => "chaser end".into(),
            Quantity::SubTension(i) => format!("sub-tether {}", i + 1),
            Quantity::Distance => "chaser–target centre distance".into(),
            Quantity::DeployedLength => "deployed natural length L".into(),
            Quantity::ReelRate => "pay-out rate dL/dt".into(),
            Quantity::CommandedTension => "commanded tension T*".into(),
            Quantity::TargetAngularMomentum => "|H| = |Jω| about its centre of mass".into(),
        }
    }
}

/// Time buckets of a plotted line over the run: [`plot::WIDTH`] × 4, so that two points per
/// bucket are finer than a pixel.
pub const PLOT_BUCKETS: usize = 4 * plot::WIDTH as usize;

/// The plot bucket (of [`PLOT_BUCKETS`] over `span`, s) that time t falls in.
fn bucket(span: f64, t: f64) -> usize {
    if span > 0.0 {
        ((t / span * PLOT_BUCKETS as f64).floor() as usize).min(PLOT_BUCKETS - 1)
    } else {
        0
    }
}

/// One line's points, at most two per time bucket — the bucket's smallest and largest value,
/// in time order: exact while no bucket holds more than two samples (a 5 s run sampled every
/// 10 ms has one per bucket), and bounded however many samples come.
#[derive(Debug, Clone)]
struct Decimated {
    /// Time span the buckets divide, s.
    span: f64,
    points: Vec<(f64, f64)>,
    /// Bucket of the last point, and how many of its points are kept (1 or 2).
    bucket: Option<(usize, usize)>,
}

impl Decimated {
    fn new(span: f64) -> Decimated {
        Decimated {
            span,
            points: Vec::new(),
            bucket: None,
        }
    }

    fn push(&mut self, t: f64, y: f64) {
        let b = bucket(self.span, t);
        match self.bucket {
            Some((current, 2)) if current == b => {
                // Keep the smallest and the largest of the three (NaN counts as largest).
                let n = self.points.len();
                let mut three = [self.points[n - 2], self.points[n - 1], (t, y)];
                three.sort_by(|a, b| a.1.total_cmp(&b.1));
                let (mut lo, mut hi) = (three[0], three[2]);
                if lo.0 > hi.0 {
                    std::mem::swap(&mut lo, &mut hi);
                }
                self.points[n - 2] = lo;
                self.points[n - 1] = hi;
            }
            Some((current, 1)) if current == b => {
                self.points.push((t, y));
                self.bucket = Some((b, 2));
            }
            _ => {
                self.points.push((t, y));
                self.bucket = Some((b, 1));
            }
        }
    }
}

/// A path (x, y) of one body in the orbit plane, kept at one point per time bucket (the
/// bucket's first sample) and the last sample.
#[derive(Debug, Clone)]
struct PlanePath {
    span: f64,
    points: Vec<(f64, f64)>,
    bucket: Option<usize>,
    last: Option<(f64, f64)>,
}

impl PlanePath {
    fn new(span: f64) -> PlanePath {
        PlanePath {
            span,
            points: Vec::new(),
            bucket: None,
            last: None,
        }
    }

    fn push(&mut self, t: f64, p: (f64, f64)) {
        let b = bucket(self.span, t);
        if self.bucket != Some(b) {
            self.points.push(p);
            self.bucket = Some(b);
            self.last = None;
        } else {
            self.last = Some(p);
        }
    }

    /// The kept points and the last sample.
    fn points(&self) -> Vec<(f64, f64)> {
        let mut p = self.points.clone();
        p.extend(self.last);
        p
    }
}

/// The figures of a run, filled one sample at a time with bounded memory: the paper's three,
/// the chaser–target distance, and the bodies' paths in the orbit plane (drawn for a run in
/// the Hill frame only).
#[derive(Debug, Clone)]
pub struct PlotRecorder {
    /// Per figure, its lines.
    lines: [Vec<(Quantity, Decimated)>; 7],
    /// Chaser's and target's (along-track y, radial x), m.
    paths: [PlanePath; 2],
}

impl PlotRecorder {
    /// Figures over [0, `span`] s with `sub_tethers` sub-tether force lines.
    pub fn new(span: f64, sub_tethers: usize) -> PlotRecorder {
        let line = |q: Quantity| (q, Decimated::new(span));
        let mut force = vec![line(Quantity::TensionChaser)];
        force.extend((0..sub_tethers).map(|i| line(Quantity::SubTension(i))));
        force.push(line(Quantity::CommandedTension));
        PlotRecorder {
            lines: [
                (0..3).map(|i| line(Quantity::TargetPosition(i))).collect(),
                (0..3)
                    .map(|i| line(Quantity::TargetOmega(i)))
                    .chain([line(Quantity::TargetOmegaNorm)])
                    .collect(),
                force,
                vec![line(Quantity::Distance)],
                vec![line(Quantity::DeployedLength)],
                vec![line(Quantity::ReelRate)],
                vec![line(Quantity::TargetAngularMomentum)],
            ],
            paths: [PlanePath::new(span), PlanePath::new(span)],
        }
    }

    /// Adds one sample.
    pub fn add(&mut self, r: &Record) {
        for (q, d) in self.lines.iter_mut().flatten() {
            d.push(r.t, q.of(r));
        }
        for (path, p) in self
            .paths
            .iter_mut()
            .zip([r.chaser_position, r.target_position])
        {
            path.push(r.t, (p[1], p[0]));
        }
    }

    /// Whether two samples or more were added (the first two are always kept).
    fn samples_at_least_two(&self) -> bool {
        self.lines[0]
            .first()
            .is_some_and(|(_, d)| d.points.len() >= 2)
    }

    /// Draws `target_position.png`, `target_angular_velocity.png`, `tether_force.png` (with
    /// the commanded tension where a controller had one), `chaser_target_distance.png`,
    /// `target_angular_momentum.png` (|Jω| about the target's centre of mass), for a run whose reel moved (a pay-out rate other than 0
    /// at some sample) `deployed_length.png` and `reel_rate.png`, and, when `hill` (positions
    /// in the Hill frame of `[orbit]`), `orbit_plane_trajectory.png` (along-track y against
    /// radial x of both bodies) in `dir`.
    pub fn draw(&self, dir: &Path, title: &str, hill: bool) -> Result<Vec<PathBuf>, Error> {
        let figures = [
            (
                "target_position.png",
                format!("{title}: target centre of mass"),
                "position (m)",
            ),
            (
                "target_angular_velocity.png",
                format!("{title}: target angular velocity"),
                "angular velocity (rad/s)",
            ),
            (
                "tether_force.png",
                format!("{title}: tether force"),
                "axial force (N)",
            ),
            (
                "chaser_target_distance.png",
                format!("{title}: chaser–target distance"),
                "distance (m)",
            ),
            (
                "deployed_length.png",
                format!("{title}: deployed tether"),
                "natural length (m)",
            ),
            (
                "reel_rate.png",
                format!("{title}: reel"),
                "pay-out rate (m/s)",
            ),
            (
                "target_angular_momentum.png",
                format!("{title}: target angular momentum"),
                "angular momentum (N·m·s)",
            ),
        ];
        let reeled = self.lines[5]
            .iter()
            .any(|(_, d)| d.points.iter().any(|p| p.1 != 0.0));
        let mut out = Vec::new();
        for (k, ((file, t, y), lines)) in figures.into_iter().zip(&self.lines).enumerate() {
            if (k == 4 || k == 5) && !reeled {
                continue;
            }
            // A line with no value (the commanded tension without a controller that has one)
            // is left out.
            let series: Vec<Series> = lines
                .iter()
                .filter(|(_, d)| d.points.iter().any(|p| !p.1.is_nan()))
                .map(|(q, d)| Series::new(q.label(), d.points.clone()))
                .collect();
            let path = dir.join(file);
            plot::draw(&path, &LinePlot::new(&t, "time (s)", y, &series))?;
            out.push(path);
        }
        if hill {
            let series: Vec<Series> = ["chaser", "target"]
                .iter()
                .zip(&self.paths)
                .map(|(name, p)| Series::new(*name, p.points()))
                .collect();
            let path = dir.join("orbit_plane_trajectory.png");
            let t = format!("{title}: orbit plane (Hill frame)");
            plot::draw(
                &path,
                &LinePlot::new(&t, "along-track y (m)", "radial x (m)", &series),
            )?;
            out.push(path);
        }
        Ok(out)
    }
}

/// The figures of a run, named `target_position.png`, … in `dir` ([`PlotRecorder::draw`];
/// `hill`: the positions are in the Hill frame).
pub fn write_plots(
    dir: &Path,
    title: &str,
    records: &[Record],
    hill: bool,
) -> Result<Vec<PathBuf>, Error> {
    let span = records.last().map_or(0.0, |r| r.t);
    let subs = records.first().map_or(0, |r| r.sub_tensions.len());
    let mut plots = PlotRecorder::new(span, subs);
    for r in records {
        plots.add(r);
    }
    plots.draw(dir, title, hill)
}

/// How a run ended, as `summary.json` reports it.
#[derive(Debug, Clone, PartialEq)]
pub enum RunStatus {
    /// Reached t_end.
    Completed,
    /// Stopped by an error (solver failure, joint drift, maximum steps, an output that could
    /// not be written): the message.
    Failed(String),
    /// Stopped by a signal: its name (`SIGINT`, `SIGTERM`).
    Interrupted(String),
}

impl RunStatus {
    /// The status of a run that ended as `end`, `signal` being the signal that stopped it, if
    /// one did.
    pub fn of(end: &End, signal: Option<&str>) -> RunStatus {
        match (end, signal) {
            (End::Completed, _) => RunStatus::Completed,
            (End::Failed(f), _) => RunStatus::Failed(f.to_string()),
            (End::Stopped, Some(s)) => RunStatus::Interrupted(s.to_string()),
            (End::Stopped, None) => RunStatus::Failed("stopped by its output".into()),
        }
    }

    /// `completed`, `failed` or `interrupted`.
    pub fn name(&self) -> &'static str {
        match self {
            RunStatus::Completed => "completed",
            RunStatus::Failed(_) => "failed",
            RunStatus::Interrupted(_) => "interrupted",
        }
    }

    fn error(&self) -> Option<String> {
        match self {
            RunStatus::Completed => None,
            RunStatus::Failed(e) => Some(e.clone()),
            RunStatus::Interrupted(s) => Some(format!("interrupted by {s}")),
        }
    }
}

/// The output folder of a scenario named `name` when none is given: `out/<name>`, provided
/// the name is one plain folder name (not `..`, `.`, empty, or a path).
pub fn default_dir(name: &str) -> Result<PathBuf, Error> {
    let dir = Path::new("out").join(name);
    let mut parts = Path::new(name).components();
    match (parts.next(), parts.next()) {
        (Some(Component::Normal(_)), None) => Ok(dir),
        _ => Err(Error::Output {
            path: dir,
            source: std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("the scenario name `{name}` is not a folder name; give --out or rename it"),
            ),
        }),
    }
}

/// The files of a run, written as it goes: it is the run's [`Sink`]. [`RunWriter::create`]
/// makes the folder and `trajectory.csv` before solving, [`Sink::sample`] appends each row,
/// [`Sink::step`] hands waiting rows to the file once they are [`FLUSH_INTERVAL`] old (both
/// ask the run to stop if they cannot write), [`RunWriter::finish`] writes the rest.
#[derive(Debug)]
pub struct RunWriter {
    dir: PathBuf,
    scenario: String,
    header: StateHeader,
    csv: TrajectoryCsv,
    plots: PlotRecorder,
    /// The accepted steps' sizes against their end times (`step_size.png`).
    steps: StepSizes,
    /// The first write that failed.
    error: Option<Error>,
}

/// The accepted steps' sizes h against the time t a step ends at, kept at most two points
/// (the smallest and largest h) per time bucket, like the plotted lines.
#[derive(Debug, Clone)]
struct StepSizes {
    sizes: Decimated,
    /// Where the last step ended (the first sample's time before the first step).
    last: Option<f64>,
}

impl StepSizes {
    fn new(span: f64) -> StepSizes {
        StepSizes {
            sizes: Decimated::new(span),
            last: None,
        }
    }

    /// The run starts at the first sample's time.
    fn sample(&mut self, t: f64) {
        if self.last.is_none() {
            self.last = Some(t);
        }
    }

    fn step(&mut self, t: f64) {
        if let Some(t0) = self.last {
            if t > t0 {
                self.sizes.push(t, t - t0);
            }
        }
        self.last = Some(t);
    }

    /// Draws `step_size.png` in `dir` (h on a logarithmic axis), if a step was taken.
    fn draw(&self, dir: &Path, title: &str) -> Result<Option<PathBuf>, Error> {
        if self.sizes.points.is_empty() {
            return Ok(None);
        }
        let series = [Series::new("accepted step", self.sizes.points.clone())];
        let title = format!("{title}: step size");
        let path = dir.join("step_size.png");
        let mut plot = LinePlot::new(&title, "time (s)", "step size (s)", &series);
        plot.log_y = true;
        plot.markers = self.sizes.points.len() < 200;
        plot::draw(&path, &plot)?;
        Ok(Some(path))
    }
}

impl RunWriter {
    /// Creates `dir` (and its parents) and `trajectory.csv` in it with its header, for a run
    /// of the system `header` describes (its scenario names the run) up to `t_end` s with
    /// `sub_tethers` sub-tethers: an output that cannot be written fails here, with the path
    /// and the system's reason.
    pub fn create(
        dir: &Path,
        header: StateHeader,
        sub_tethers: usize,
        t_end: f64,
    ) -> Result<RunWriter, Error> {
        fs::create_dir_all(dir).map_err(io(dir))?;
        let csv = TrajectoryCsv::create(&dir.join("trajectory.csv"), sub_tethers)?;
        Ok(RunWriter {
            dir: dir.to_path_buf(),
            scenario: header.scenario.clone(),
            header,
            csv,
            plots: PlotRecorder::new(t_end, sub_tethers),
            steps: StepSizes::new(t_end),
            error: None,
        })
    }

    /// Completes `trajectory.csv` and writes `summary.json` (with `status` and the run's
    /// statistics so far), `final_state.json` (`outcome.final_state`) and, with two samples or
    /// more, the plots (and `step_size.png`, the accepted steps' sizes against time); returns
    /// the files written. A write that failed during the run is the error (after a `failed` summary
    /// has been attempted).
    pub fn finish(self, outcome: &Outcome, status: &RunStatus) -> Result<Vec<PathBuf>, Error> {
        let RunWriter {
            dir,
            scenario,
            header,
            csv,
            plots,
            steps,
            error,
        } = self;
        let json_path = dir.join("summary.json");
        let state_path = dir.join("final_state.json");
        let state = |status: &RunStatus| FinalState {
            header: header.clone(),
            status: status.name().to_string(),
            state: outcome.final_state.clone(),
        };
        let csv = match (error, csv.finish()) {
            (None, Ok(path)) => path,
            (Some(e), _) | (None, Err(e)) => {
                // The first write that failed is the error; the summary says so if it still
                // can be written.
                let failed = RunStatus::Failed(crate::text::one_line(&e.to_string()));
                let _ = write_summary(&json_path, &scenario, outcome, &failed);
                let _ = state(&failed).write(&state_path);
                return Err(e);
            }
        };
        write_summary(&json_path, &scenario, outcome, status)?;
        state(status).write(&state_path)?;
        let mut files = vec![csv, json_path, state_path];
        if plots.samples_at_least_two() {
            files.extend(plots.draw(&dir, &scenario, outcome.statistics.frame == "hill")?);
            files.extend(steps.draw(&dir, &scenario)?);
        }
        Ok(files)
    }

    /// Records that an output beside these files (the run's ParaView files) could not be
    /// written: unless a write failed before, `e` is the run's error, which the next
    /// [`Sink`] call answers with a stop and [`RunWriter::finish`] puts in `summary.json` and
    /// returns.
    pub fn fail(&mut self, e: Error) {
        if self.error.is_none() {
            self.error = Some(e);
        }
    }
}

impl Sink for RunWriter {
    fn sample(&mut self, record: &Record, _q: &[f64], _v: &[f64]) -> ControlFlow<()> {
        if self.error.is_some() {
            return ControlFlow::Break(());
        }
        if let Err(e) = self.csv.write(record) {
            self.error = Some(e);
            return ControlFlow::Break(());
        }
        self.plots.add(record);
        self.steps.sample(record.t);
        ControlFlow::Continue(())
    }

    fn step(&mut self, t: f64) -> ControlFlow<()> {
        if self.error.is_some() {
            return ControlFlow::Break(());
        }
        self.steps.step(t);
        match self.csv.flush_if_due() {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => {
                self.error = Some(e);
                ControlFlow::Break(())
            }
        }
    }
}

/// The peak tension, minimum distance and slack episodes of a run in one line, as the
/// `tether simulate` summary ends.
pub fn summary_line(st: &Statistics) -> String {
    let slack = &st.chaser_end_slack;
    format!(
        "peak tension {:.4e} N at {:.4} s; min distance {:.4} m at {:.2} s; chaser end slack {} times, {:.3} s in all",
        st.peak_tension.value,
        st.peak_tension.time,
        st.min_distance.value,
        st.min_distance.time,
        slack.count,
        slack.total_time,
    )
}

/// Writes `summary.json`.
fn write_summary(
    path: &Path,
    scenario: &str,
    outcome: &Outcome,
    status: &RunStatus,
) -> Result<(), Error> {
    fs::write(path, summary_json(scenario, outcome, status) + "\n").map_err(io(path))
}

/// The text of `summary.json` for a run of `scenario` that ended as `outcome` with `status`.
pub fn summary_json(scenario: &str, outcome: &Outcome, status: &RunStatus) -> String {
    let omega = |r: &Option<Record>| r.as_ref().map_or(f64::NAN, |r| r.target_omega_norm);
    let summary = Summary {
        scenario,
        status: status.name(),
        error: status.error(),
        statistics: &outcome.statistics,
        target_omega_start: omega(&outcome.first),
        target_omega_end: omega(&outcome.last),
        peak_tension_chaser: outcome.statistics.peak_tension.value,
        min_tension_chaser: outcome.statistics.min_tension.value,
        peak_tension_chaser_time: outcome.statistics.peak_tension.time,
        frame: &outcome.statistics.frame,
        min_distance: outcome.statistics.min_distance.value,
        min_distance_time: outcome.statistics.min_distance.time,
        target_omega_min: outcome.statistics.target_omega_min.value,
        target_omega_max: outcome.statistics.target_omega_max.value,
        chaser_end_slack: &outcome.statistics.chaser_end_slack,
    };
    // Plain numbers, strings and options of them: serialising cannot fail.
    serde_json::to_string_pretty(&summary).expect("a summary serialises")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimated_lines_are_exact_up_to_two_samples_per_bucket_and_bounded_beyond() {
        let mut exact = Decimated::new(1.0);
        // Two samples in every bucket, at a quarter and three quarters of it.
        let few: Vec<(f64, f64)> = (0..2 * PLOT_BUCKETS)
            .map(|k| {
                let t = (k as f64 / 2.0).floor() + [0.25, 0.75][k % 2];
                let t = t / PLOT_BUCKETS as f64;
                (t, (40.0 * t).sin())
            })
            .collect();
        for &(t, y) in &few {
            exact.push(t, y);
        }
        assert!(
            exact.points == few,
            "a line with two samples per bucket changed"
        );

        // A million samples with one narrow spike: at most two points per bucket, in time
        // order, and the extremes kept.
        let mut many = Decimated::new(1.0);
        let n = 1_000_000;
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let spike = if k == 123_457 { 5.0 } else { 0.0 };
            many.push(t, (40.0 * t).sin() + spike);
        }
        assert!(many.points.len() <= 2 * PLOT_BUCKETS);
        assert!(many.points.windows(2).all(|w| w[0].0 < w[1].0));
        let max = many.points.iter().map(|p| p.1).fold(f64::MIN, f64::max);
        let min = many.points.iter().map(|p| p.1).fold(f64::MAX, f64::min);
        assert_eq!(max, (40.0 * 0.123457f64).sin() + 5.0);
        assert!((min + 1.0).abs() < 1e-9, "{min}");
    }

    #[test]
    fn the_default_folder_takes_only_a_plain_scenario_name() {
        assert_eq!(
            default_dir("paper-single-tether").unwrap(),
            Path::new("out/paper-single-tether")
        );
        for bad in ["..", ".", "", "a/b", "/abs"] {
            let e = default_dir(bad).expect_err(bad).to_string();
            assert!(e.contains("is not a folder name"), "{bad}: {e}");
        }
    }
}
