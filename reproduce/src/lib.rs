//! Reproduction of Shan & Shi (2022), Section 4, end to end: [`run`] regenerates every figure
//! and `REPORT.md` from the scenario files in `models/` and the paper's tables in
//! `validation/paper-tables.toml`.
//!
//! | stage | paper | what is computed |
//! |---|---|---|
//! | [`investigation`] | Section 4.1 text | which start gives the paper's 0.3 → 0.21 rad/s |
//! | [`simulations`] | Sections 4.1–4.2, Figs. 10–15, Tables 2–3 | six runs (3 models × 2 layouts), 5 s, from the files' start and from the start found |
//! | [`frequencies`] | Section 4.3, Tables 4–5, Figs. 16–17 | modal analysis at the paper's discretisation; convergence |
//! | [`sweep`] | Section 4.4, Figs. 18–19 | Kevlar system over the target's initial angular velocity |
//!
//! Every number in the report is formatted from these results. Simulations that fail keep
//! their partial results and are listed in the report; only I/O, plotting and unreadable
//! inputs stop [`run`].
//!
//! [`Settings::full`] and [`Settings::quick`] state the two modes; the report records which
//! was run and how long each stage took. Measured on the 2-core build machine: the full mode
//! 1–3 minutes (59 s idle, 95–200 s while other jobs ran; the Kevlar sweep is 85 % of it),
//! the quick mode about 15–20 s.

pub mod figures;
pub mod frequencies;
pub mod investigation;
mod report;
pub mod simulations;
pub mod sweep;

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;

use frequencies::TableComparison;
use investigation::{Investigation, InvestigationSettings};
use simulations::{Layout, Run, RunSettings, StepCheck, Variation};
use sweep::{SweepCase, SweepSettings, SweepStep};
use tether_dae::config::{Config, IntegratorKind, ModelKind};
use tether_dae::modal::{self, ConvergenceStudy};
use tether_dae::Error;

/// Everything that differs between the quick and the full mode.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// Quick (reduced) mode.
    pub quick: bool,
    /// The paper's six simulations (Sections 4.1–4.2).
    pub paper: RunSettings,
    /// Zoom window of the force figures, s.
    pub force_zoom: f64,
    /// Early horizon of the half-step check, s.
    pub step_check_horizon: f64,
    /// The investigation of the start.
    pub investigation: InvestigationSettings,
    /// The Kevlar sweep (Section 4.4).
    pub sweep: SweepSettings,
}

fn rates(step: f64, count: usize) -> Vec<f64> {
    (0..count).map(|k| k as f64 * step).collect()
}

impl Settings {
    /// The full reproduction: 5 s paper runs at the files' discretisation (10 lumped points,
    /// 7 ANCF elements), sampled every 2 ms; 10 + 11 + 2 investigation runs and a bisection to 1e-5 m/s; the Kevlar
    /// sweep at 21 rates 0–0.4 rad/s over the file's 10 s with 20 lumped points / 20 ANCF
    /// elements, forces sampled every 1 ms.
    pub fn full(integrator: IntegratorKind) -> Settings {
        Settings {
            quick: false,
            paper: RunSettings {
                t_end: 5.0,
                integrator,
                output_interval: 0.002,
                snapshot_times: vec![0.0, 2.5, 5.0],
                step: None,
            },
            force_zoom: 0.5,
            step_check_horizon: 0.5,
            investigation: InvestigationSettings {
                t_end: 5.0,
                integrator,
                output_interval: 0.01,
                target_omega: 0.21,
                model: ModelKind::Dumbbell,
                stretches: (1..=10).map(|k| 0.01 * k as f64).collect(),
                separations: rates(0.05, 11),
                damping_ratios: vec![0.1],
                bisection_steps: 40,
                velocity_tolerance: 1e-5,
            },
            sweep: SweepSettings {
                rates: rates(0.02, 21),
                t_end: 10.0,
                lumped_points: 20,
                ancf_elements: 20,
                output_interval: 1e-3,
                early_horizon: 2.5,
                integrator,
                models: ModelKind::ALL.to_vec(),
                step: SweepStep::Snap,
            },
        }
    }

    /// The quick mode: the same 5 s paper runs (they are cheap), a coarser investigation
    /// (5 + 6 + 2 runs, bisection to 1e-3 m/s), and the Kevlar sweep at 6 rates 0–0.4 rad/s
    /// over 5 s with 10 lumped points / 10 ANCF elements, forces sampled every 2 ms.
    pub fn quick(integrator: IntegratorKind) -> Settings {
        let mut s = Settings::full(integrator);
        s.quick = true;
        s.investigation.stretches = vec![0.01, 0.03, 0.05, 0.07, 0.09];
        s.investigation.separations = rates(0.1, 6);
        s.investigation.bisection_steps = 12;
        s.investigation.velocity_tolerance = 1e-3;
        s.sweep.rates = rates(0.08, 6);
        s.sweep.t_end = 5.0;
        s.sweep.lumped_points = 10;
        s.sweep.ancf_elements = 10;
        s.sweep.output_interval = 2e-3;
        s
    }
}

/// Where [`run_with`] reads and writes.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Directory containing `models/` and `validation/paper-tables.toml`.
    pub root: PathBuf,
    /// Output directory: `REPORT.md` and `figures/`.
    pub out_dir: PathBuf,
    /// Show progress bars on standard error.
    pub progress: bool,
    /// What to compute.
    pub settings: Settings,
}

/// What [`run`] produced.
#[derive(Debug, Clone)]
pub struct ReportSummary {
    /// The report written.
    pub report: PathBuf,
    /// Every file written (report, figures, CSV).
    pub files: Vec<PathBuf>,
    /// One line per simulation that stopped early.
    pub failures: Vec<String>,
    /// Wall time of the whole reproduction, s.
    pub wall_time: f64,
    /// Quick mode.
    pub quick: bool,
    /// All results, for callers that check them.
    pub results: Box<Results>,
}

/// Everything computed.
#[derive(Debug, Clone)]
pub struct Results {
    /// The settings used.
    pub settings: Settings,
    /// The six runs from the files' start, ordered single (dumbbell, lumped, ANCF), then
    /// sub-tether.
    pub paper_runs: Vec<Run>,
    /// The six runs from the separating start found by the investigation (empty if none).
    pub matching_runs: Vec<Run>,
    /// The ANCF runs from the files' start with the paper's cable
    /// ([`Variation::PaperCable`]), single tether then sub-tether.
    pub paper_cable_runs: Vec<Run>,
    /// The investigation of the start.
    pub investigation: Investigation,
    /// The ANCF single-tether runs repeated with half the step.
    pub step_checks: Vec<StepCheck>,
    /// Tables 4 and 5.
    pub tables: [TableComparison; 2],
    /// Figs. 16–17.
    pub convergence: ConvergenceStudy,
    /// Figs. 18–19.
    pub sweep: Vec<SweepCase>,
    /// The sweep's step check ([`sweep::step_check`]).
    pub sweep_step_check: Vec<SweepCase>,
    /// The sweep's RK4 step, s (`None`: each case's proposed step).
    pub sweep_step: Option<f64>,
    /// Wall time of each stage, s.
    pub stage_times: Vec<(&'static str, f64)>,
    /// Number of threads used.
    pub threads: usize,
    /// The single-tether scenario as loaded (ANCF model).
    pub single: Config,
    /// The sub-tether scenario as loaded (ANCF model).
    pub sub: Config,
    /// The Kevlar scenario as loaded (ANCF model, sweep discretisation).
    pub kevlar: Config,
}

impl Results {
    /// Distance of the sub-tether anchors from their centroid (the face centre), m.
    pub fn sub_anchor_radius(&self) -> f64 {
        match &self.sub.configuration {
            tether_dae::config::Configuration::SubTether(g) => {
                let c = g.anchors.iter().sum::<nalgebra::Vector3<f64>>() / 4.0;
                (g.anchors[0] - c).norm()
            }
            tether_dae::config::Configuration::Single => f64::NAN,
        }
    }

    /// The run of one layout and model from `runs`.
    pub fn find(runs: &[Run], layout: Layout, model: ModelKind) -> Option<&Run> {
        runs.iter().find(|r| r.layout == layout && r.model == model)
    }
}

/// The repository root: the current directory if it has `models/`, else the repository this
/// crate was built in (the parent of `reproduce/`, where the shipped scenario files are).
pub fn default_root() -> PathBuf {
    let cwd = PathBuf::from(".");
    if cwd.join("models").join(simulations::PAPER_SINGLE).is_file() {
        cwd
    } else {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
    }
}

/// Regenerates the report and figures into `out_dir` (the command line's default is
/// `validation/`), in the quick or full mode, with RK4 at its proposed step, showing
/// progress bars on standard error if `progress`.
///
/// # Errors
/// See [`run_with`].
pub fn run(out_dir: &Path, quick: bool, progress: bool) -> Result<ReportSummary, Error> {
    let settings = if quick {
        Settings::quick(IntegratorKind::Rk4)
    } else {
        Settings::full(IntegratorKind::Rk4)
    };
    run_with(&Options {
        root: default_root(),
        out_dir: out_dir.to_path_buf(),
        progress,
        settings,
    })
}

fn bar(multi: &MultiProgress, progress: bool, prefix: &str, len: u64) -> ProgressBar {
    if !progress {
        return ProgressBar::hidden();
    }
    let bar = multi.add(ProgressBar::new(len));
    bar.set_style(
        ProgressStyle::with_template("{prefix:>22} [{bar:40}] {pos}/{len} {elapsed_precise} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix(prefix.to_string());
    bar
}

/// Runs the reproduction described by `options`.
///
/// # Errors
/// [`Error::Scenario`] if a scenario file in `models/` cannot be read or validated,
/// [`Error::Output`] / [`Error::Plot`] if an output cannot be written, [`Error::Modal`] if the
/// paper's tables cannot be read or an eigenproblem fails. Failed simulations are not errors:
/// they are in [`ReportSummary::failures`] and in the report.
pub fn run_with(options: &Options) -> Result<ReportSummary, Error> {
    let start = Instant::now();
    let settings = &options.settings;
    let root = &options.root;
    let figures_dir = options.out_dir.join("figures");
    std::fs::create_dir_all(&figures_dir).map_err(|source| Error::Output {
        path: figures_dir.clone(),
        source,
    })?;
    // Unreadable inputs stop the reproduction before any work.
    let single = simulations::load(root, simulations::PAPER_SINGLE, ModelKind::Ancf, None, None)?;
    let sub = simulations::load(root, simulations::PAPER_SUB, ModelKind::Ancf, None, None)?;
    let kevlar = simulations::load(
        root,
        simulations::KEVLAR,
        ModelKind::Ancf,
        Some(settings.sweep.lumped_points),
        Some(settings.sweep.ancf_elements),
    )?;
    let tables_path = root.join("validation").join("paper-tables.toml");
    let paper_tables = frequencies::read_paper_tables(&tables_path)?;

    let multi = MultiProgress::with_draw_target(if options.progress {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    });
    let mut stage_times = Vec::new();
    let mut files = Vec::new();

    // 1. Investigation of the start (cheap, and the paper runs need its v*).
    let t0 = Instant::now();
    let b = bar(&multi, options.progress, "initial conditions", 1);
    b.set_message("dumbbell grid and bisection");
    let investigation = investigation::investigate(root, &settings.investigation);
    b.inc(1);
    b.finish();
    stage_times.push(("investigation of the start", t0.elapsed().as_secs_f64()));

    // 2. The six paper runs, and the six from the separating start.
    let t0 = Instant::now();
    let mut jobs: Vec<(Layout, ModelKind, Variation)> = Vec::new();
    let mut variations = vec![Variation::Scenario];
    if let Some(v) = investigation.matching_velocity {
        variations.push(Variation::Separation(v));
    }
    for &variation in &variations {
        for layout in Layout::ALL {
            for model in ModelKind::ALL {
                jobs.push((layout, model, variation));
            }
        }
    }
    // The paper's compression-carrying ANCF cable (Eq. 12) from the files' start.
    for layout in Layout::ALL {
        jobs.push((layout, ModelKind::Ancf, Variation::PaperCable));
    }
    let b = bar(
        &multi,
        options.progress,
        "paper simulations",
        jobs.len() as u64,
    );
    let runs: Vec<Run> = jobs
        .par_iter()
        .map(|&(layout, model, variation)| {
            let run = simulations::simulate(root, layout, model, variation, &settings.paper);
            b.inc(1);
            run
        })
        .collect();
    b.finish();
    let (paper_runs, others): (Vec<Run>, Vec<Run>) = runs
        .into_iter()
        .partition(|r| r.variation == Variation::Scenario);
    let (paper_cable_runs, matching_runs): (Vec<Run>, Vec<Run>) = others
        .into_iter()
        .partition(|r| r.variation == Variation::PaperCable);
    stage_times.push((
        "paper simulations (Sections 4.1-4.2)",
        t0.elapsed().as_secs_f64(),
    ));

    // 2b. Step check: the ANCF single-tether runs again with half the RK4 step.
    let t0 = Instant::now();
    let bases: Vec<&Run> = paper_runs
        .iter()
        .chain(&matching_runs)
        .filter(|r| r.layout == Layout::Single && r.model == ModelKind::Ancf)
        .collect();
    let b = bar(
        &multi,
        options.progress,
        "half-step check",
        bases.len() as u64,
    );
    let step_checks: Vec<StepCheck> = bases
        .par_iter()
        .filter_map(|run| {
            let check =
                simulations::step_check(root, run, &settings.paper, settings.step_check_horizon);
            b.inc(1);
            check
        })
        .collect();
    b.finish();
    stage_times.push((
        "half-step check (ANCF, single tether)",
        t0.elapsed().as_secs_f64(),
    ));

    // 3. Natural frequencies.
    let t0 = Instant::now();
    let tables = frequencies::compare_tables(&single, &paper_tables)?;
    let convergence = modal::convergence(&single)?;
    files.extend(frequencies::write_convergence(&convergence, &figures_dir)?);
    stage_times.push(("modal analysis (Section 4.3)", t0.elapsed().as_secs_f64()));

    // 4. Kevlar sweep.
    let t0 = Instant::now();
    let b = bar(&multi, options.progress, "Kevlar sweep", 0);
    let sweep = sweep::sweep(root, &settings.sweep, &b);
    b.finish();
    stage_times.push(("Kevlar sweep (Section 4.4)", t0.elapsed().as_secs_f64()));
    let t0 = Instant::now();
    let sweep_step_check = sweep::step_check(root, &settings.sweep);
    stage_times.push(("step check of the sweep", t0.elapsed().as_secs_f64()));

    // 5. Figures, CSV, report.
    let t0 = Instant::now();
    files.extend(draw_figures(
        &figures_dir,
        settings,
        &paper_runs,
        &matching_runs,
        &investigation,
        &sweep,
    )?);
    let sweep_csv = figures_dir.join("fig18-19-kevlar-sweep.csv");
    write_sweep_csv(&sweep_csv, &sweep)?;
    files.push(sweep_csv);
    stage_times.push(("figures", t0.elapsed().as_secs_f64()));

    let results = Results {
        settings: settings.clone(),
        paper_runs,
        matching_runs,
        paper_cable_runs,
        investigation,
        step_checks,
        tables,
        convergence,
        sweep,
        sweep_step_check,
        sweep_step: settings.sweep.rk4_step(root),
        stage_times,
        threads: rayon::current_num_threads(),
        single,
        sub,
        kevlar,
    };
    let failures = report::failures(&results);
    let wall_time = start.elapsed().as_secs_f64();
    let text = report::render(&results, wall_time);
    let report_path = options.out_dir.join("REPORT.md");
    std::fs::write(&report_path, text).map_err(|source| Error::Output {
        path: report_path.clone(),
        source,
    })?;
    files.insert(0, report_path.clone());
    multi.clear().ok();
    Ok(ReportSummary {
        report: report_path,
        files,
        failures,
        wall_time,
        quick: settings.quick,
        results: Box::new(results),
    })
}

/// File names of the figures, relative to `figures/`.
pub mod names {
    /// Fig. 10/13 (target x), 11/14 (|ω|), 12/15 (force), Tables 2/3 (snapshots) of one
    /// layout; `tag` is "single" or "sub", `start` "" or "-separating".
    pub fn run_figures(tag: &str, start: &str) -> [String; 4] {
        let (x, w, f, t) = if tag == "single" {
            ("fig10", "fig11", "fig12", "table2")
        } else {
            ("fig13", "fig14", "fig15", "table3")
        };
        [
            format!("{x}-{tag}-target-x{start}.png"),
            format!("{w}-{tag}-target-omega{start}.png"),
            format!("{f}-{tag}-tether-force{start}.png"),
            format!("{t}-{tag}-snapshots{start}.png"),
        ]
    }
    /// The investigation of the start.
    pub const INVESTIGATION: &str = "initial-conditions.png";
    /// Fig. 16: convergence of the lumped-mass chain's frequencies.
    pub const FIG16: &str = "fig16-lumped-mass-convergence.png";
    /// Fig. 17: convergence of the ANCF cable's frequencies.
    pub const FIG17: &str = "fig17-ancf-convergence.png";
    /// Fig. 18.
    pub const FIG18: &str = "fig18-impact-force.png";
    /// Fig. 19.
    pub const FIG19: &str = "fig19-omega-reduction.png";
}

fn draw_figures(
    dir: &Path,
    settings: &Settings,
    paper_runs: &[Run],
    matching_runs: &[Run],
    investigation: &Investigation,
    sweep: &[SweepCase],
) -> Result<Vec<PathBuf>, Error> {
    let mut written = Vec::new();
    let t_end = settings.paper.t_end;
    for (runs, start) in [(paper_runs, ""), (matching_runs, "-separating")] {
        for layout in Layout::ALL {
            let of_layout: Vec<&Run> = ModelKind::ALL
                .iter()
                .filter_map(|&m| Results::find(runs, layout, m))
                .collect();
            // A layout whose runs all failed before their first sample has nothing to draw
            // (the failures are in the report).
            if of_layout.iter().all(|r| r.records.is_empty()) {
                continue;
            }
            let [x, w, f, t] = names::run_figures(layout.tag(), start);
            let (fx, fw, ff, tt) = match layout {
                Layout::Single => ("Fig. 10", "Fig. 11", "Fig. 12", "Table 2"),
                Layout::SubTether => ("Fig. 13", "Fig. 14", "Fig. 15", "Table 3"),
            };
            figures::target_position(&dir.join(&x), &of_layout, layout, fx, t_end)?;
            figures::target_omega(&dir.join(&w), &of_layout, layout, fw, t_end)?;
            figures::tether_force(
                &dir.join(&f),
                &of_layout,
                layout,
                ff,
                t_end,
                settings.force_zoom,
            )?;
            written.extend([dir.join(x), dir.join(w), dir.join(f)]);
            if of_layout.iter().any(|r| !r.snapshots.is_empty()) {
                figures::snapshots(
                    &dir.join(&t),
                    &of_layout,
                    layout,
                    tt,
                    &settings.paper.snapshot_times,
                )?;
                written.push(dir.join(t));
            }
        }
    }
    let path = dir.join(names::INVESTIGATION);
    figures::investigation(&path, investigation)?;
    written.push(path);
    let models = &settings.sweep.models;
    let path = dir.join(names::FIG18);
    figures::impact_force(&path, sweep, models, settings.sweep.t_end)?;
    written.push(path);
    let path = dir.join(names::FIG19);
    figures::omega_reduction(
        &path,
        sweep,
        models,
        settings.sweep.t_end,
        settings.sweep.early(),
    )?;
    written.push(path);
    Ok(written)
}

fn write_sweep_csv(path: &Path, cases: &[SweepCase]) -> Result<(), Error> {
    let fail = |e: csv::Error| Error::Output {
        path: path.to_path_buf(),
        source: e.into(),
    };
    let mut w = csv::Writer::from_path(path).map_err(fail)?;
    for c in cases {
        w.serialize(c).map_err(fail)?;
    }
    w.flush().map_err(|source| Error::Output {
        path: path.to_path_buf(),
        source,
    })
}
