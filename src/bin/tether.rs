//! `tether`: command-line front end of the tether-dae library.
//!
//! ```text
//! tether modes SCENARIO [--json] [--lumped-points N] [--ancf-elements N]
//! tether convergence SCENARIO --out DIR
//! tether simulate SCENARIO [--model M] [--integrator I] [--t-end S] [--step S] [--out DIR]
//!                [--initial-state FILE] [--vtk]
//! tether reproduce [--out DIR] [--quick]
//! tether sweep SPEC [--out DIR] [--jobs N] [--keep-runs]
//! ```
//!
//! Every failure prints one line `error: <message>` on stderr and exits with status 1; usage
//! errors (unknown flags, missing arguments) are reported by clap with status 2. Overrides
//! are validated by the scenario layer exactly like file values.

use std::io::Write;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use tether::SolverFlags;
use tether_dae::integrate::SolveOptions;
use tether_dae::output::run::{default_dir, RunStatus, RunWriter};
use tether_dae::output::state::{FinalState, StateHeader};
use tether_dae::output::vtk::VtkWriter;
use tether_dae::scenario::{self, Overrides};
use tether_dae::signal::Interrupt;
use tether_dae::solve::{End, Record, Sink, Trajectory};
use tether_dae::system::System;
use tether_dae::text::one_line;
use tether_dae::{modal, solve_system_into, Error, Solution, SolveError};

/// Number of natural frequencies `tether modes` reports (the paper's Tables 4–5 list five).
const MODES: usize = 5;

/// Dynamics and modal analysis of tethered post-capture systems (Shan & Shi, Aerospace 2022).
#[derive(Debug, Parser)]
#[command(name = "tether", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
enum Command {
    /// First five axial natural frequencies of the main tether alone and of the tethered
    /// system, by every model (paper Tables 4-5).
    Modes(ModesArgs),
    /// Convergence of the lumped-mass and ANCF frequencies with the discretisation
    /// (paper Figs. 16-17): CSV and PNG figures.
    Convergence(ConvergenceArgs),
    /// Simulate the scenario: DIR/trajectory.csv (written as the run goes), DIR/summary.json
    /// and plots (target position, target angular velocity, tether force, chaser-target
    /// distance, the accepted steps' sizes and, with [orbit], the orbit-plane paths); the
    /// summary line gives the peak
    /// tension and its time, the minimum distance and the chaser end's slack episodes. A
    /// failed run still writes everything up to the failure, then exits with status 1; SIGINT
    /// or SIGTERM stops the run at the next step, writes the same, and exits with 130 or 143.
    #[command(allow_negative_numbers = true)]
    Simulate(Box<SimulateArgs>),
    /// Reproduce the paper's Sections 4.1-4.4 from models/: the six simulations, snapshots,
    /// Tables 4-5, Figs. 10-19 and the Kevlar sweep, into DIR/REPORT.md and DIR/figures/.
    Reproduce(ReproduceArgs),
    /// Run a parameter sweep (a spec file: base scenario, fixed overrides, parameters over
    /// lists, ranges or seeded random draws) in parallel: DIR/sweep.csv (one row per case,
    /// in case order, written as the cases finish), DIR/sweep.json (the expanded cases),
    /// DIR/timing.csv (wall time per case). Exit status 1 when a case failed or was not valid
    /// (the others are kept); SIGINT or SIGTERM starts no new case, stops the running ones at
    /// their next step, writes every row (the rest marked "not run") and exits with 130 or
    /// 143.
    Sweep(SweepArgs),
}

#[derive(Debug, Args)]
struct SweepArgs {
    /// Sweep spec file (TOML), e.g. sweeps/fig18-19.toml.
    spec: PathBuf,
    /// Output directory (default: out/sweeps/<name>).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(1..))]
    jobs: Option<u16>,
    /// Also write each case's run folder (as `tether simulate` does) into DIR/runs/case_NNNNNN.
    #[arg(long)]
    keep_runs: bool,
}

#[derive(Debug, Args)]
struct ReproduceArgs {
    /// Output directory (default: validation/, where the committed report lives).
    #[arg(long, value_name = "DIR", default_value = "validation")]
    out: PathBuf,
    /// Reduced version (shorter sweep, coarser discretisation) that finishes in a few minutes.
    #[arg(long)]
    quick: bool,
    /// Integrator of every simulation: rk4 (default, the reference), bdf, esdirk34 or tr-bdf2.
    #[arg(long, value_name = "I", default_value = "rk4")]
    integrator: String,
}

#[derive(Debug, Args)]
struct SimulateArgs {
    /// Scenario file (TOML).
    scenario: PathBuf,
    /// Tether model: dumbbell, lumped-mass or ancf (overrides model.kind).
    #[arg(long, value_name = "M")]
    model: Option<String>,
    /// Integrator: rk4, bdf, esdirk34, tr-bdf2, esdirk436, esdirk547, dopri5 or auto (overrides
    /// solver.integrator).
    #[arg(long, value_name = "I")]
    integrator: Option<String>,
    /// End time, s (overrides solver.t_end).
    #[arg(long, value_name = "S", value_parser = tether::number)]
    t_end: Option<f64>,
    /// RK4 step, s (overrides solver.step).
    #[arg(long, value_name = "S", value_parser = tether::number)]
    step: Option<f64>,
    #[command(flatten)]
    tolerances: ToleranceArgs,
    /// Output directory (default: `out/<scenario name>`).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Start from the state in FILE (a run's `final_state.json`), at its time; t_end stays
    /// the end time.
    #[arg(long, value_name = "FILE")]
    initial_state: Option<PathBuf>,
    #[command(flatten)]
    discretisation: Discretisation,
    /// Also write DIR/vtk/run.pvd and one VTK PolyData pair per output sample (tether
    /// polylines with axial force and strain, body boxes) for ParaView, as the run goes. At
    /// most 100,000 frames: a run with more output samples is refused before it starts
    /// (raise output.interval).
    #[arg(long)]
    vtk: bool,
}

/// Tolerance overrides (implicit methods; --max-order: BDF).
#[derive(Debug, Args)]
struct ToleranceArgs {
    /// Relative tolerance (overrides solver.rtol; the absolute tolerances follow it unless
    /// given).
    #[arg(long, value_name = "R", value_parser = tether::number)]
    rtol: Option<f64>,
    #[command(flatten)]
    solver: SolverFlags,
}

/// Discretisation overrides shared by the modal subcommands.
#[derive(Debug, Args)]
struct Discretisation {
    /// Number of interior lumped points N of the main tether (overrides model.lumped_points).
    #[arg(long, value_name = "N")]
    lumped_points: Option<usize>,
    /// Number of ANCF elements of the main tether (overrides model.ancf_elements).
    #[arg(long, value_name = "N")]
    ancf_elements: Option<usize>,
}

impl Discretisation {
    fn overrides(&self) -> Overrides {
        Overrides {
            lumped_points: self.lumped_points,
            ancf_elements: self.ancf_elements,
            ..Overrides::default()
        }
    }
}

#[derive(Debug, Args)]
struct ModesArgs {
    /// Scenario file (TOML), e.g. models/paper-single-tether.toml.
    scenario: PathBuf,
    /// Print one JSON object {"tether", "system", "lumped_points", "ancf_elements"} instead
    /// of a table.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    discretisation: Discretisation,
}

#[derive(Debug, Args)]
struct ConvergenceArgs {
    /// Scenario file (TOML).
    scenario: PathBuf,
    /// Directory for convergence.csv and the Fig. 16 / Fig. 17 PNGs (created if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        // A closed pipe (`tether modes ... | head`) is the reader's choice, not a failure.
        Err(Error::Output { source, .. }) if source.kind() == std::io::ErrorKind::BrokenPipe => {
            ExitCode::SUCCESS
        }
        // Interrupted by a signal: exit 128 + its number, as a shell reports it.
        Err(e) if e.signal_number().is_some() => {
            eprintln!("error: {}", one_line(&e.to_string()));
            let number = e.signal_number().unwrap_or(0);
            ExitCode::from(128u8.saturating_add(number as u8))
        }
        Err(e) => {
            eprintln!("error: {}", one_line(&e.to_string()));
            ExitCode::from(1)
        }
    }
}

/// Writes `text` to standard output; a failure is an [`Error::Output`] on `<stdout>`.
fn emit(text: &str) -> Result<(), Error> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .map_err(|source| Error::Output {
            path: PathBuf::from("<stdout>"),
            source,
        })
}

fn run(command: Command) -> Result<(), Error> {
    match command {
        Command::Modes(args) => {
            let config = scenario::load_with(&args.scenario, &args.discretisation.overrides())?;
            let report = modal::modes(&config, MODES)?;
            if args.json {
                // Serialising plain numbers and vectors cannot fail; map it anyway.
                let text = serde_json::to_string_pretty(&report).map_err(|e| Error::Modal {
                    reason: format!("cannot serialise the report: {e}"),
                })?;
                emit(&format!("{text}\n"))?;
            } else {
                emit(&format!("Scenario {}\n{}", config.name, report.table()))?;
            }
        }
        Command::Simulate(args) => simulate(*args)?,
        Command::Sweep(args) => sweep(args)?,
        Command::Reproduce(args) => {
            let integrator: tether_dae::config::IntegratorKind =
                args.integrator.parse().map_err(|e| Error::Usage {
                    reason: format!("--integrator: {e}"),
                })?;
            let settings = if args.quick {
                tether_reproduce::Settings::quick(integrator)
            } else {
                tether_reproduce::Settings::full(integrator)
            };
            let summary = tether_reproduce::run_with(&tether_reproduce::Options {
                root: tether_reproduce::default_root(),
                out_dir: args.out.clone(),
                progress: true,
                settings,
            })?;
            emit(&format!(
                "wrote {} and {} other files in {:.1} s{}\n",
                summary.report.display(),
                summary.files.len().saturating_sub(1),
                summary.wall_time,
                if summary.failures.is_empty() {
                    String::new()
                } else {
                    format!(
                        "; {} runs stopped early (see the report)",
                        summary.failures.len()
                    )
                }
            ))?;
        }
        Command::Convergence(args) => {
            let config = scenario::load(&args.scenario)?;
            let study = modal::convergence(&config)?;
            for path in tether_reproduce::frequencies::write_convergence(&study, &args.out)? {
                emit(&format!("wrote {}\n", path.display()))?;
            }
        }
    }
    Ok(())
}

fn sweep(args: SweepArgs) -> Result<(), Error> {
    use tether_dae::sweep;
    let spec = sweep::SweepSpec::load(&args.spec)?;
    let dir = args
        .out
        .unwrap_or_else(|| PathBuf::from("out").join("sweeps").join(&spec.name));
    let options = sweep::RunOptions {
        jobs: args.jobs.map(usize::from),
        progress: true,
        keep_runs: args.keep_runs,
        interrupt: Interrupt::watch()?,
    };
    let s = sweep::run_into(&spec, &dir, &options)?;
    let stopped = s.interrupted + s.not_run;
    let mut counts = format!("{} completed, {} failed", s.completed, s.failed);
    if s.invalid > 0 {
        counts += &format!(", {} invalid", s.invalid);
    }
    if stopped > 0 {
        counts += &format!(", {} interrupted, {} not run", s.interrupted, s.not_run);
    }
    emit(&format!(
        "{}: {} cases ({counts}) in {:.2} s wall\n",
        spec.name, s.cases, s.wall_time
    ))?;
    for f in &s.files {
        emit(&format!("wrote {}\n", f.display()))?;
    }
    if args.keep_runs {
        emit(&format!("wrote {}/case_*\n", dir.join("runs").display()))?;
    }
    let table = &s.files[0];
    match s.signal {
        Some((number, name)) if stopped > 0 => {
            return Err(Error::SweepInterrupted {
                signal: name.to_string(),
                number,
                detail: format!(
                    "{} of {} cases finished ({counts}); every row is in {}",
                    s.cases - stopped,
                    s.cases,
                    table.display()
                ),
            })
        }
        _ => {}
    }
    if let Some(first) = &s.first_invalid {
        return Err(Error::Usage {
            reason: format!(
                "{} of {} cases not valid, {} failed (their status is in {}); the first: {first}",
                s.invalid,
                s.cases,
                s.failed,
                table.display()
            ),
        });
    }
    if s.failed > 0 {
        return Err(Error::Usage {
            reason: format!(
                "{} of {} cases failed (their status is in {})",
                s.failed,
                s.cases,
                table.display()
            ),
        });
    }
    Ok(())
}

fn simulate(args: SimulateArgs) -> Result<(), Error> {
    let overrides = Overrides {
        model: args.model,
        integrator: args.integrator,
        t_end: args.t_end,
        step: args.step,
        rtol: args.tolerances.rtol,
        ..args
            .tolerances
            .solver
            .overrides(args.discretisation.overrides())
    };
    let config = scenario::load_with(&args.scenario, &overrides)?;
    let mut options = SolveOptions::from_config(&config);
    let dir = match args.out {
        Some(dir) => dir,
        None => default_dir(&config.name)?,
    };
    let mut system = System::new(&config).map_err(SolveError::from)?;
    if let Some(path) = &args.initial_state {
        FinalState::read(path)?.apply(path, &config, &mut system, &mut options)?;
    }
    if args.vtk {
        tether_dae::output::vtk::check_frames(
            options.t_start,
            options.t_end,
            options.output_interval,
        )?;
    }
    // The output is created before solving: an unwritable folder fails here.
    let writer = RunWriter::create(
        &dir,
        StateHeader::of(&config, &system),
        system.sub_tensions.len(),
        options.t_end,
    )?;
    let vtk = if args.vtk {
        Some(VtkWriter::create(&dir.join("vtk"), &system)?)
    } else {
        None
    };
    let interrupt = Interrupt::watch()?;
    let bar = ProgressBar::new(1000).with_style(
        ProgressStyle::with_template(
            "{msg} [{bar:40}] {percent:>3}% {elapsed_precise} (eta {eta})",
        )
        .expect("static template"),
    );
    bar.set_message(format!(
        "{} {} {}",
        config.name,
        config.model.kind.name(),
        config.solver.integrator.name()
    ));
    let mut sink = Watched {
        writer,
        bar: &bar,
        t_end: options.t_end,
        interrupt: &interrupt,
        vtk,
    };
    let outcome = solve_system_into(system, &options, &mut sink);
    bar.finish_and_clear();
    let signal = interrupt.signal().map(|(number, _)| number);
    let signal_name = interrupt.name();
    let status = RunStatus::of(&outcome.end, signal_name);
    let Watched { writer, vtk, .. } = sink;
    let mut files = writer.finish(&outcome, &status)?;
    if let Some(vtk) = vtk {
        files.push(vtk.finish()?);
    }
    let st = &outcome.statistics;
    emit(&format!(
        "{} ({} model, {}): t = {:.4} s reached, {} steps, {} residual and {} Jacobian evaluations, {:.3} s wall; target |ω| {:.6} -> {:.6} rad/s; largest joint residual {:.2e} m; {}\n",
        config.name,
        config.model.kind.name(),
        config.solver.integrator.name(),
        st.t_reached,
        st.counters.steps,
        st.counters.residual_evaluations,
        st.counters.jacobian_evaluations,
        st.wall_time,
        outcome.first.as_ref().map(|r| r.target_omega_norm).unwrap_or(f64::NAN),
        outcome.last.as_ref().map(|r| r.target_omega_norm).unwrap_or(f64::NAN),
        st.max_constraint_residual,
        tether_dae::output::run::summary_line(st),
    ))?;
    for f in files {
        emit(&format!("wrote {}\n", f.display()))?;
    }
    let time = st.t_reached;
    match (outcome.end, signal, signal_name) {
        (End::Completed, _, _) => Ok(()),
        // The samples are in trajectory.csv, not in memory.
        (End::Failed(failure), _, _) => Err(Error::Solve(SolveError::Integration {
            failure,
            partial: Box::new(Solution {
                trajectory: Trajectory::default(),
                statistics: outcome.statistics,
            }),
        })),
        (End::Stopped, Some(number), Some(name)) => Err(Error::Interrupted {
            signal: name.to_string(),
            number,
            time,
        }),
        // Only a signal or a write error stops the run, and a write error is returned by
        // `finish`.
        (End::Stopped, _, _) => Err(Error::Usage {
            reason: "the run stopped early".into(),
        }),
    }
}

/// The run's sink: the files, a progress bar, and a stop at the next step once a signal came.
struct Watched<'a> {
    writer: RunWriter,
    bar: &'a ProgressBar,
    t_end: f64,
    interrupt: &'a Interrupt,
    /// The ParaView files (`--vtk`); a write that fails stops the run as the writer's error.
    vtk: Option<VtkWriter>,
}

impl Sink for Watched<'_> {
    fn sample(&mut self, record: &Record, q: &[f64], v: &[f64]) -> ControlFlow<()> {
        self.bar
            .set_position((1000.0 * record.t / self.t_end) as u64);
        if let Some(vtk) = &mut self.vtk {
            if let Err(e) = vtk.sample(record, q, v) {
                // The run stops with this error in its summary.
                self.writer.fail(e);
                self.vtk = None;
            }
        }
        self.writer.sample(record, q, v)
    }

    fn step(&mut self, t: f64) -> ControlFlow<()> {
        if !self.interrupt.is_set() {
            self.writer.step(t)
        } else {
            ControlFlow::Break(())
        }
    }
}
