//! `compare-integrators`: work–precision comparison of RK4, BDF, ESDIRK34 and TR-BDF2.
//!
//! ```text
//! compare-integrators [SCENARIO] [--t-end S] [--elements N] [--json] [--out DIR]
//! ```
//! Without SCENARIO it runs the built-in default: the stiff Kevlar scenario
//! (models/kevlar-tumbling-target.toml, Table 6) with the ANCF model, and the paper's
//! single-tether ANCF case (models/paper-single-tether.toml). See `tether_dae::compare`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use tether_dae::compare::{compare_case, table, write, Case, Settings};
use tether_dae::scenario::{load_with, Overrides};

/// Default number of ANCF elements of the Kevlar case: enough for the axial stiffness to bite
/// (RK4's stable step falls as 1/elements).
const DEFAULT_ELEMENTS: usize = 20;

#[derive(Debug, Parser)]
#[command(
    name = "compare-integrators",
    version,
    about = "Work–precision comparison of the integrators (RK4 reference, BDF, ESDIRK34, TR-BDF2)"
)]
struct Cli {
    /// Scenario file (default: the built-in Kevlar and paper single-tether ANCF cases).
    scenario: Option<PathBuf>,
    /// Simulated time, s (default: 2 s for the Kevlar case, 1 s for the paper case, the file's
    /// t_end for a given scenario).
    #[arg(long, value_name = "S")]
    t_end: Option<f64>,
    /// Number of ANCF elements (default: 20 for the Kevlar case, the file's for others).
    #[arg(long, value_name = "N")]
    elements: Option<usize>,
    /// Relative tolerances of the implicit methods.
    #[arg(long, value_delimiter = ',', default_values_t = vec![1e-3, 1e-4, 1e-5, 1e-6])]
    tolerances: Vec<f64>,
    /// Number of RK4 runs (largest stable step, then halvings).
    #[arg(long, default_value_t = 2)]
    rk4_runs: usize,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
    /// Write comparison.csv and work–precision plots here.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: &Cli) -> Result<(), tether_dae::Error> {
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let case = |path: &Path,
                label: &str,
                elements: Option<usize>,
                t_end: Option<f64>|
     -> Result<(Case, f64), tether_dae::Error> {
        let ov = Overrides {
            model: Some("ancf".into()),
            ancf_elements: elements,
            t_end,
            ..Overrides::default()
        };
        let config = load_with(path, &ov)?;
        let t = config.solver.t_end;
        Ok((
            Case {
                label: format!(
                    "{label} ({} ANCF elements, {t} s)",
                    config.model.ancf_elements
                ),
                config,
            },
            t,
        ))
    };
    let cases = match &cli.scenario {
        Some(p) => vec![case(p, &p.display().to_string(), cli.elements, cli.t_end)?],
        None => vec![
            case(
                &models.join("kevlar-tumbling-target.toml"),
                "Kevlar tumbling target",
                Some(cli.elements.unwrap_or(DEFAULT_ELEMENTS)),
                Some(cli.t_end.unwrap_or(2.0)),
            )?,
            case(
                &models.join("paper-single-tether.toml"),
                "paper single tether",
                cli.elements,
                Some(cli.t_end.unwrap_or(1.0)),
            )?,
        ],
    };
    let mut rows = Vec::new();
    for (case, t_end) in &cases {
        let settings = Settings {
            t_end: *t_end,
            tolerances: cli.tolerances.clone(),
            rk4_runs: cli.rk4_runs.max(1),
            output_interval: (t_end / 200.0).min(0.01),
        };
        rows.extend(compare_case(case, &settings, &mut |what| {
            eprintln!("  running {what}")
        })?);
    }
    if cli.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&rows).expect("rows serialise")
        );
    } else {
        println!("{}", table(&rows));
    }
    if let Some(dir) = &cli.out {
        for f in write(dir, &rows)? {
            eprintln!("wrote {}", f.display());
        }
    }
    Ok(())
}
