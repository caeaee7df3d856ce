//! `tether`: command-line front end of the tether-dae library.
//!
//! ```text
//! tether modes SCENARIO [--json] [--lumped-points N] [--ancf-elements N]
//! tether convergence SCENARIO --out DIR
//! ```
//!
//! Every failure prints one line `error: <message>` on stderr and exits with status 1; usage
//! errors (unknown flags, missing arguments) are reported by clap with status 2. Overrides
//! are validated by the scenario layer exactly like file values.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use tether_dae::scenario::{self, Overrides};
use tether_dae::{modal, Error};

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
        Command::Convergence(args) => {
            let config = scenario::load(&args.scenario)?;
            let study = modal::convergence(&config)?;
            for path in modal::write_convergence(&study, &args.out)? {
                emit(&format!("wrote {}\n", path.display()))?;
            }
        }
    }
    Ok(())
}

/// Joins a possibly multi-line message into one line.
fn one_line(message: &str) -> String {
    message
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}
