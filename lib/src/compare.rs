//! Work–precision comparison of the integrators on one scenario (`compare-integrators`).
//!
//! For each method and setting — the implicit methods and DOPRI5 at several relative
//! tolerances, RK4 at its largest stable step and its halvings — one run is made and compared with a
//! reference run: RK4 at one more halving than the finest RK4 run of the table (RK4 resolves
//! every axial mode, and the table's RK4 rows show how far the reference is converged).
//! Errors (position and ω from the output samples, the peak from the solutions):
//! - position: max_t |r_T − r_T,ref| / max_t |r_T,ref(t) − r_T,ref(0)| (relative to the target's
//!   displacement, not to its distance from the origin);
//! - angular velocity: max_t |ω_T − ω_T,ref| / max_t |ω_T,ref|;
//! - peak tension: |max_t T − max_t T_ref| / max_t T_ref (chaser end), each peak located on
//!   its run's dense output ([`crate::solve::Extrema`]), not on the samples.
//!
//! Each row is marked within [`Criteria`] or not, and [`fastest_within`] picks, per case, the
//! fastest run that is: the figure docs/performance.md's tables quote.

use std::path::{Path, PathBuf};

use crate::config::{Config, IntegratorKind};
use crate::error::Error;
use crate::integrate::{rk4, SolveOptions};
use crate::output::plot::{self, LinePlot, Series};
use crate::solve::Solution;
use crate::system::System;
use crate::{solve_system, SolveError};

/// What a work–precision panel says when no run has a positive error to plot (every error
/// exactly 0, as when all runs agree with the reference, or no run finished).
pub const NO_ERROR_TO_PLOT: &str =
    "nothing to plot: no finished run has a nonzero error (all exactly 0 or no run finished)";

/// One run of the comparison.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Row {
    /// Scenario label.
    pub case: String,
    /// Method name.
    pub method: String,
    /// Relative tolerance (implicit methods, DOPRI5) — None for RK4.
    pub rtol: Option<f64>,
    /// Step (RK4) — None for the adaptive methods.
    pub step: Option<f64>,
    /// Wall time, s: the median over [`Row::timed_runs`] runs of the same settings (a finished
    /// run under [`MIN_TIMED_WALL`] is repeated, [`retime`]).
    pub wall_time: f64,
    /// How many runs the wall time is the median of.
    pub timed_runs: usize,
    /// Accepted steps.
    pub steps: usize,
    /// Residual evaluations.
    pub residual_evaluations: usize,
    /// Jacobian evaluations.
    pub jacobian_evaluations: usize,
    /// Factorisations.
    pub factorisations: usize,
    /// Relative target-position error.
    pub position_error: f64,
    /// Relative angular-velocity error.
    pub omega_error: f64,
    /// Relative peak-tension error.
    pub peak_tension_error: f64,
    /// Peak chaser-end tension, N.
    pub peak_tension: f64,
    /// Largest joint residual, m.
    pub max_constraint_residual: f64,
    /// Largest relative energy change.
    pub energy_drift: f64,
    /// Wall time of the RK4 run at the largest stable step divided by this run's.
    pub speedup_vs_rk4: f64,
    /// Whether the run finished and its three errors are within the comparison's [`Criteria`].
    pub within_criteria: bool,
    /// "ok", or the failure.
    pub status: String,
}

/// Largest errors (relative, as in [`Row`]) a run may have to count as accurate.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Criteria {
    /// Target position error.
    pub position: f64,
    /// Target angular-velocity error.
    pub omega: f64,
    /// True-peak tension error.
    pub peak: f64,
}

impl Default for Criteria {
    /// 1e-4 in position and ω, 1 % in the true peak: the criteria of docs/performance.md's
    /// tables.
    fn default() -> Criteria {
        Criteria {
            position: 1e-4,
            omega: 1e-4,
            peak: 1e-2,
        }
    }
}

impl Criteria {
    /// Whether a row finished and meets all three bounds (a NaN error never does).
    pub fn holds(&self, r: &Row) -> bool {
        r.status == "ok"
            && r.position_error <= self.position
            && r.omega_error <= self.omega
            && r.peak_tension_error <= self.peak
    }
}

/// Per case (in the rows' order), the fastest row within the criteria, or `None` if no row of
/// that case is.
pub fn fastest_within(rows: &[Row]) -> Vec<(&str, Option<&Row>)> {
    fastest_where(rows, |r| r.within_criteria)
}

/// Per case (in the rows' order), the fastest row for which `keep` holds, or `None`.
pub fn fastest_where(rows: &[Row], keep: impl Fn(&Row) -> bool) -> Vec<(&str, Option<&Row>)> {
    let mut cases: Vec<&str> = rows.iter().map(|r| r.case.as_str()).collect();
    cases.dedup();
    cases
        .into_iter()
        .map(|case| {
            let best = rows
                .iter()
                .filter(|r| r.case == case && keep(r))
                .min_by(|a, b| a.wall_time.total_cmp(&b.wall_time));
            (case, best)
        })
        .collect()
}

/// A case to compare.
#[derive(Debug, Clone)]
pub struct Case {
    /// Label.
    pub label: String,
    /// Scenario.
    pub config: Config,
}

/// Settings of a comparison.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Simulated time, s.
    pub t_end: f64,
    /// Relative tolerances tried for each adaptive method (implicit, DOPRI5).
    pub tolerances: Vec<f64>,
    /// Number of RK4 runs: the largest stable step and `rk4_halvings − 1` halvings.
    pub rk4_runs: usize,
    /// Output interval, s.
    pub output_interval: f64,
    /// Adaptive methods to run (implicit, DOPRI5) (RK4 always runs: it is the reference and the baseline).
    pub methods: Vec<IntegratorKind>,
    /// Errors within which a run counts as accurate.
    pub criteria: Criteria,
}

/// Errors of `run` against `reference` (see the module documentation): position and ω from
/// the samples, the peak tension from the located peaks of both solutions.
fn errors(run: &Solution, reference: &Solution) -> (f64, f64, f64) {
    let (run_records, ref_records) = (&run.trajectory.records, &reference.trajectory.records);
    let r0 = ref_records[0].target_position;
    let disp = ref_records
        .iter()
        .map(|r| {
            (0..3)
                .map(|k| (r.target_position[k] - r0[k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let wmax = ref_records
        .iter()
        .map(|r| r.target_omega_norm)
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let (mut ep, mut ew) = (0.0f64, 0.0f64);
    for (a, b) in run_records.iter().zip(ref_records) {
        let dp = (0..3)
            .map(|k| (a.target_position[k] - b.target_position[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        let dw = (0..3)
            .map(|k| (a.target_omega[k] - b.target_omega[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        ep = ep.max(dp / disp);
        ew = ew.max(dw / wmax);
    }
    if run_records.len() < ref_records.len() {
        return (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    }
    let pref = reference.statistics.peak_tension.value;
    (
        ep,
        ew,
        (run.statistics.peak_tension.value - pref).abs() / pref.abs().max(f64::MIN_POSITIVE),
    )
}

/// Sets `rtol` and scales the scenario's absolute tolerances by the same factor, so that a
/// tolerance sweep tightens every tolerance together.
fn with_rtol(o: &mut SolveOptions, config: &Config, rtol: f64) {
    let scale = rtol / config.solver.rtol;
    o.rtol = rtol;
    o.atol_position = config.solver.atol_position * scale;
    o.atol_velocity = config.solver.atol_velocity * scale;
}

fn options(config: &Config, settings: &Settings, method: IntegratorKind) -> SolveOptions {
    let mut o = SolveOptions::from_config(config);
    o.integrator = method;
    o.t_end = settings.t_end;
    o.output_interval = settings.output_interval;
    o
}

fn run(config: &Config, o: &SolveOptions) -> (Solution, String) {
    match System::new(config)
        .map_err(SolveError::from)
        .and_then(|s| solve_system(s, o))
    {
        Ok(s) => (s, "ok".to_string()),
        Err(SolveError::Integration { failure, partial }) => (*partial, failure.to_string()),
        Err(e @ SolveError::Assembly(_)) => {
            panic!("comparison cases are assembled before running: {e}")
        }
    }
}

/// A finished run shorter than this (s of wall time) is timed again until its runs add up to
/// it: the clock's and the machine's jitter on a run of tens of milliseconds is tens of per
/// cent, so a ratio against a run of seconds is formed with the median of the repetitions.
pub const MIN_TIMED_WALL: f64 = 1.0;

/// Most runs [`retime`] makes of one setting.
pub const MAX_TIMED_RUNS: usize = 25;

/// Times a finished run of `o` under [`MIN_TIMED_WALL`] again, until the runs add up to it or
/// [`MAX_TIMED_RUNS`] are made, and sets its wall time to their median; returns the number of
/// runs. The runs are deterministic (the same steps and results), so only the time is taken
/// from the repetitions; a failed run is not repeated.
pub fn retime(config: &Config, o: &SolveOptions, sol: &mut Solution, status: &str) -> usize {
    let mut walls = vec![sol.statistics.wall_time];
    if status == "ok" {
        while walls.iter().sum::<f64>() < MIN_TIMED_WALL && walls.len() < MAX_TIMED_RUNS {
            walls.push(run(config, o).0.statistics.wall_time);
        }
    }
    walls.sort_by(f64::total_cmp);
    let n = walls.len();
    sol.statistics.wall_time = if n % 2 == 1 {
        walls[n / 2]
    } else {
        0.5 * (walls[n / 2 - 1] + walls[n / 2])
    };
    n
}

/// Fewest steps a stability probe runs: a weak instability (growth factor per step slightly
/// above one) needs hundreds of steps to show.
pub const PROBE_STEPS: f64 = 1000.0;

/// Largest relative growth of the total energy over a probe run for its step to count as
/// stable. The systems are passive, so any growth is the integrator's: an RK4 step above its
/// stability limit can pump energy into a taut tether for a while without reaching RK4's own
/// failure test (10×) before the tether goes slack and the growth stops, leaving a finished
/// but wrong run (seen on the paper start with the tension-only cable: a 2× too large step
/// passed the old test and missed the peak tension by 360 %).
pub const PROBE_ENERGY_GROWTH: f64 = 1e-3;

/// Whether a run's sampled energy ever grew by more than [`PROBE_ENERGY_GROWTH`] of its
/// initial value (for a passive system: the integrator's instability). Never where loads do
/// work ([`System::loads_do_work`], the rule of RK4's own energy stop): thrust raises the
/// energy whatever the step, and the test would shrink the step without end (the paper's
/// single tether with a 10 N chaser thrust did, by 0.8× from 1.1e-5 s down past 2e-7 s).
fn gains_energy(loads_do_work: bool, solution: &Solution) -> bool {
    if loads_do_work {
        return false;
    }
    let records = &solution.trajectory.records;
    let e0 = records.first().map_or(0.0, |r| r.energy);
    records
        .iter()
        .any(|r| r.energy - e0 > PROBE_ENERGY_GROWTH * e0.abs())
}

/// The largest RK4 step (from the proposed one, growing by 1.25× while stable, shrinking by
/// 0.8× while not) that stays stable over max(`probe`, [`PROBE_STEPS`] steps) seconds: the run
/// finishes and its energy, sampled 100 times, never grows by more than
/// [`PROBE_ENERGY_GROWTH`] of its initial value (that test off where loads do work, see
/// `gains_energy`).
pub fn largest_stable_rk4_step(config: &Config, probe: f64) -> f64 {
    let dae = crate::dae::TetherDae::new(System::new(config).expect("case assembles"));
    let mut h = rk4::proposed_step(&dae);
    let loads_do_work = dae.system.loads_do_work();
    let stable = |h: f64| {
        let mut o = SolveOptions::from_config(config);
        o.integrator = IntegratorKind::Rk4;
        o.step = Some(h);
        o.t_end = probe.max(PROBE_STEPS * h);
        o.output_interval = o.t_end / 100.0;
        solve_system(System::new(config).unwrap(), &o)
            .is_ok_and(|s| !gains_energy(loads_do_work, &s))
    };
    if stable(h) {
        while h < 1e-3 && stable(h * 1.25) {
            h *= 1.25;
        }
    } else {
        while h > 1e-9 && !stable(h) {
            h *= 0.8;
        }
    }
    h
}

/// Runs the comparison of one case; `progress` is told each run's label before it starts.
pub fn compare_case(
    case: &Case,
    settings: &Settings,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<Row>, Error> {
    let loads_do_work = System::new(&case.config)
        .map_err(SolveError::from)?
        .loads_do_work();
    progress(&format!("{}: largest stable RK4 step", case.label));
    let mut h = largest_stable_rk4_step(&case.config, (settings.t_end / 20.0).min(0.2));
    // The probe is shorter than the run: confirm over the whole horizon (finished, no energy
    // gained, and its true peak tension within 1 % of the run at h/2: a step above the
    // stability limit of the taut tether's axial modes can pump them for a whole run without
    // either failing or gaining a visible share of the bodies' energy — seen on the taut Kevlar
    // case, a 73 kN peak against 4.2 kN), shrinking if needed; keep that run as the first RK4
    // row.
    let (mut first_rk4, mut half) = loop {
        progress(&format!("{}: rk4 h = {h:.3e} s", case.label));
        let mut o = options(&case.config, settings, IntegratorKind::Rk4);
        o.step = Some(h);
        let (sol, status) = run(&case.config, &o);
        if h < 1e-9 {
            break ((sol, status), None);
        }
        if status == "ok" && !gains_energy(loads_do_work, &sol) {
            o.step = Some(h / 2.0);
            let (half, half_status) = run(&case.config, &o);
            let (p, p_half) = (
                sol.statistics.peak_tension.value,
                half.statistics.peak_tension.value,
            );
            if half_status == "ok" && (p - p_half).abs() <= 1e-2 * p_half.abs() {
                // The h/2 run is the next RK4 row (or the reference): kept, not run again.
                break ((sol, status), Some((half, half_status)));
            }
        }
        h *= 0.8;
    };
    let h_ref = h / f64::from(1u32 << settings.rk4_runs);
    let (reference, status) = match half.take_if(|_| settings.rk4_runs == 1) {
        Some(kept) => kept,
        None => {
            progress(&format!("{}: reference RK4 h = {h_ref:.3e} s", case.label));
            let mut ro = options(&case.config, settings, IntegratorKind::Rk4);
            ro.step = Some(h_ref);
            run(&case.config, &ro)
        }
    };
    if status != "ok" {
        return Err(Error::Solve(SolveError::Integration {
            failure: crate::integrate::StepFailure {
                time: reference.statistics.t_reached,
                reason: format!("reference run failed: {status}"),
            },
            partial: Box::new(reference),
        }));
    }
    let mut rows = Vec::new();
    let rk4_options = |step: f64| SolveOptions {
        step: Some(step),
        ..options(&case.config, settings, IntegratorKind::Rk4)
    };
    let mut push = |method: IntegratorKind,
                    rtol: Option<f64>,
                    step: Option<f64>,
                    sol: &mut Solution,
                    status: String,
                    o: &SolveOptions| {
        let timed_runs = retime(&case.config, o, sol, &status);
        let (ep, ew, et) = errors(sol, &reference);
        let st = &sol.statistics;
        rows.push(Row {
            case: case.label.clone(),
            method: method.name().to_string(),
            rtol,
            step,
            wall_time: st.wall_time,
            timed_runs,
            steps: st.counters.steps,
            residual_evaluations: st.counters.residual_evaluations,
            jacobian_evaluations: st.counters.jacobian_evaluations,
            factorisations: st.counters.factorisations,
            position_error: ep,
            omega_error: ew,
            peak_tension_error: et,
            peak_tension: st.peak_tension.value,
            max_constraint_residual: st.max_constraint_residual,
            energy_drift: st.energy_drift,
            speedup_vs_rk4: f64::NAN,
            within_criteria: false,
            status,
        });
    };
    push(
        IntegratorKind::Rk4,
        None,
        Some(h),
        &mut first_rk4.0,
        first_rk4.1,
        &rk4_options(h),
    );
    for k in 1..settings.rk4_runs {
        let step = h / f64::from(1u32 << k);
        let (mut sol, status) = match half.take().filter(|_| k == 1) {
            Some(kept) => kept,
            None => {
                progress(&format!("{}: rk4 h = {step:.3e} s", case.label));
                run(&case.config, &rk4_options(step))
            }
        };
        push(
            IntegratorKind::Rk4,
            None,
            Some(step),
            &mut sol,
            status,
            &rk4_options(step),
        );
    }
    for &method in settings
        .methods
        .iter()
        .filter(|m| **m != IntegratorKind::Rk4)
    {
        for &rtol in &settings.tolerances {
            progress(&format!("{}: {} rtol {rtol:e}", case.label, method.name()));
            let mut o = options(&case.config, settings, method);
            with_rtol(&mut o, &case.config, rtol);
            let (mut sol, status) = run(&case.config, &o);
            push(method, Some(rtol), None, &mut sol, status, &o);
        }
    }
    let rk4_time = rows.first().map(|r| r.wall_time).unwrap_or(f64::NAN);
    for r in &mut rows {
        r.speedup_vs_rk4 = rk4_time / r.wall_time;
        r.within_criteria = settings.criteria.holds(r);
    }
    Ok(rows)
}

/// A readable table of the rows ("within" marks the rows within the criteria), with, per case,
/// the fastest run within `criteria`.
pub fn table(rows: &[Row], criteria: &Criteria) -> String {
    let mut s = String::new();
    let mut case = "";
    for r in rows {
        if r.case != case {
            case = &r.case;
            s += &format!("\n{case}\n");
            s += &format!(
                "{:<9} {:>9} {:>10} {:>9} {:>4} {:>8} {:>8} {:>7} {:>7} {:>9} {:>9} {:>9} {:>10} {:>9} {:>9} {:>6}  {}\n",
                "method", "rtol", "step (s)", "wall (s)", "runs", "steps", "f evals", "J evals", "LU", "pos err", "ω err", "peak err", "peak T (N)", "max |Φ|", "vs RK4", "within", "status"
            );
        }
        let opt = |x: Option<f64>, w: usize| {
            x.map(|v| format!("{v:>w$.1e}"))
                .unwrap_or_else(|| format!("{:>w$}", "-"))
        };
        s += &format!(
            "{:<9} {} {} {:>9.3} {:>4} {:>8} {:>8} {:>7} {:>7} {:>9.2e} {:>9.2e} {:>9.2e} {:>10.4} {:>9.1e} {:>8.1}x {:>6}  {}\n",
            r.method,
            opt(r.rtol, 9),
            opt(r.step, 10),
            r.wall_time,
            r.timed_runs,
            r.steps,
            r.residual_evaluations,
            r.jacobian_evaluations,
            r.factorisations,
            r.position_error,
            r.omega_error,
            r.peak_tension_error,
            r.peak_tension,
            r.max_constraint_residual,
            r.speedup_vs_rk4,
            if r.within_criteria { "yes" } else { "no" },
            r.status
        );
    }
    s += &format!(
        "\nwithin the criteria: relative errors in position <= {:e}, in ω <= {:e}, in the true peak <= {:e}\n",
        criteria.position, criteria.omega, criteria.peak
    );
    let describe = |r: &Row| {
        let setting = match (r.rtol, r.step) {
            (Some(t), _) => format!(" at rtol {t:e}"),
            (None, Some(h)) => format!(" at h = {h:.3e} s"),
            (None, None) => String::new(),
        };
        format!(
            "{}{setting}, {:.3} s, {:.1}x RK4",
            r.method, r.wall_time, r.speedup_vs_rk4
        )
    };
    // The bodies' motion alone (the true peak not judged): where a snap's peak is not
    // reproducible between runs, the comparison the motion still allows.
    let motion = Criteria {
        peak: f64::INFINITY,
        ..*criteria
    };
    let by_motion = fastest_where(rows, |r| motion.holds(r));
    for ((case, best), (_, moving)) in fastest_within(rows).into_iter().zip(by_motion) {
        s += &match best {
            Some(r) => format!("{case}: fastest within them {}\n", describe(r)),
            None => format!("{case}: no run within them\n"),
        };
        if let Some(m) = moving.filter(|m| best.is_none_or(|b| !std::ptr::eq(*m, b))) {
            s += &format!(
                "{case}: in position and ω alone (the true peak not judged), fastest {}\n",
                describe(m)
            );
        }
    }
    s
}

/// Writes `comparison.csv` and one work–precision plot per case (error against wall time, one
/// line per method) into `dir`.
pub fn write(dir: &Path, rows: &[Row]) -> Result<Vec<PathBuf>, Error> {
    let path = write_csv(dir, "comparison.csv", rows)?;
    let mut files = vec![path];
    let mut cases: Vec<&str> = rows.iter().map(|r| r.case.as_str()).collect();
    cases.dedup();
    for (i, case) in cases.iter().enumerate() {
        let mut panels_series: Vec<Vec<Series>> = Vec::new();
        for pick in [
            |r: &Row| r.position_error,
            |r: &Row| r.omega_error,
            |r: &Row| r.peak_tension_error,
        ] {
            let mut series = Vec::new();
            for m in IntegratorKind::ALL.map(IntegratorKind::name) {
                let pts: Vec<(f64, f64)> = rows
                    .iter()
                    .filter(|r| {
                        r.case == *case && r.method == m && r.status == "ok" && pick(r) > 0.0
                    })
                    .map(|r| (r.wall_time, pick(r)))
                    .collect();
                if !pts.is_empty() {
                    series.push(Series::new(m, pts));
                }
            }
            panels_series.push(series);
        }
        let titles = ["target position", "target angular velocity", "peak tension"];
        let panels: Vec<LinePlot> = panels_series
            .iter()
            .zip(titles)
            .map(|(s, t)| {
                let mut p = LinePlot::new(t, "wall time (s)", "relative error (-)", s);
                p.log_x = true;
                p.log_y = true;
                p.markers = true;
                p.when_empty = Some(NO_ERROR_TO_PLOT);
                p
            })
            .collect();
        let file = dir.join(format!("work_precision_{}.png", i + 1));
        plot::draw_panels(&file, &panels, 3)?;
        files.push(file);
    }
    Ok(files)
}

/// Writes `rows` as the CSV file `dir/name` (the folder created if missing): its path.
fn write_csv<T: serde::Serialize>(dir: &Path, name: &str, rows: &[T]) -> Result<PathBuf, Error> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Output {
        path: dir.to_path_buf(),
        source,
    })?;
    let path = dir.join(name);
    let err = |e: csv::Error| Error::Output {
        path: path.clone(),
        source: e.into(),
    };
    let mut w = csv::Writer::from_path(&path).map_err(err)?;
    for r in rows {
        w.serialize(r).map_err(err)?;
    }
    w.flush().map_err(|source| Error::Output {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

/// Writes the rows of a [`scaling`] study as `dir/scaling.csv`: its path.
pub fn write_scaling(dir: &Path, rows: &[ScalingRow]) -> Result<PathBuf, Error> {
    write_csv(dir, "scaling.csv", rows)
}

/// Cost of one method against the number of ANCF elements.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ScalingRow {
    /// Number of ANCF elements of the main tether.
    pub elements: usize,
    /// Unknowns of the DAE.
    pub unknowns: usize,
    /// Accepted steps.
    pub steps: usize,
    /// Wall time per simulated second, s/s.
    pub wall_per_simulated_second: f64,
    /// "ok", or the failure.
    pub status: String,
}

/// Runs `config` with `method` at `rtol` (RK4: its proposed step, rtol unused) for each
/// element count, over `t_end`.
pub fn scaling(
    config: &Config,
    method: IntegratorKind,
    rtol: f64,
    t_end: f64,
    elements: &[usize],
    progress: &mut dyn FnMut(&str),
) -> Vec<ScalingRow> {
    elements
        .iter()
        .map(|&n| {
            progress(&format!("{} with {n} ANCF elements", method.name()));
            let c = match crate::scenario::variant(config, |s| {
                s.model.ancf_elements = Some(n as i64);
            }) {
                Ok(c) => c,
                Err(e) => {
                    return ScalingRow {
                        elements: n,
                        unknowns: 0,
                        steps: 0,
                        wall_per_simulated_second: f64::NAN,
                        status: crate::text::one_line(&e.to_string()),
                    }
                }
            };
            let settings = Settings {
                t_end,
                tolerances: vec![],
                rk4_runs: 0,
                output_interval: t_end / 20.0,
                methods: vec![],
                criteria: Criteria::default(),
            };
            let mut o = options(&c, &settings, method);
            with_rtol(&mut o, &c, rtol);
            let (sol, status) = run(&c, &o);
            ScalingRow {
                elements: n,
                unknowns: sol.statistics.unknowns,
                steps: sol.statistics.counters.steps,
                wall_per_simulated_second: sol.statistics.wall_time / t_end,
                status,
            }
        })
        .collect()
}

/// Least-squares slope of log(wall per simulated second) against log(elements): the exponent
/// p of cost ∝ elementsᵖ.
pub fn fitted_exponent(rows: &[ScalingRow]) -> f64 {
    let pts: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| r.status == "ok" && r.wall_per_simulated_second > 0.0)
        .map(|r| ((r.elements as f64).ln(), r.wall_per_simulated_second.ln()))
        .collect();
    let n = pts.len() as f64;
    let (sx, sy) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let (mx, my) = (sx / n, sy / n);
    let num: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let den: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    num / den
}
