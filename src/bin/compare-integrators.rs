//! `compare-integrators`: work–precision comparison of RK4 and the implicit methods.
//!
//! ```text
//! compare-integrators [SCENARIO] [--t-end S] [--elements N] [--rtol a,b,..]
//!     [--atol-position M] [--atol-velocity M/S] [--max-order K] [--norm NORM] [--json]
//!     [--out DIR]
//! ```
//! Without SCENARIO it runs the built-in default, three cases side by side with the ANCF model
//! at 20 elements: the damped, settled taut Kevlar tether (models/kevlar-taut-damped.toml,
//! 5 s), the tumbling Kevlar target whose tether goes slack and snaps taut
//! (models/kevlar-tumbling-target.toml, 2 s) and the damped tow in orbit
//! (models/deorbit-tow.toml, 5 s), by the fair RK4 (one run and its h/2 reference) and by
//! auto, ESDIRK547 and BDF at rtol 1e-5, 1e-6 and 1e-7 (DOPRI5 alone on request: on the damped
//! cases its stability limit makes each run minutes long).
//! See `tether_dae::compare`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use tether::SolverFlags;
use tether_dae::compare::{
    compare_case, fitted_exponent, scaling, table, write, write_scaling, Case, Criteria, Settings,
};
use tether_dae::config::{IntegratorKind, ModelKind};
use tether_dae::scenario::{
    load_with, output_samples, short, short_count, Overrides, MAX_OUTPUT_SAMPLES,
};

/// Number of ANCF elements of the built-in cases: enough for the axial stiffness to bite
/// (RK4's stable step falls as 1/elements).
const DEFAULT_ELEMENTS: usize = 20;

/// The built-in cases: file, label and simulated time (s).
const BUILT_IN: [(&str, &str, f64); 3] = [
    (
        "kevlar-taut-damped.toml",
        "Kevlar taut, damped, settled",
        5.0,
    ),
    (
        "kevlar-tumbling-target.toml",
        "Kevlar tumbling target (snaps)",
        2.0,
    ),
    ("deorbit-tow.toml", "tow in orbit, damped", 5.0),
];

/// The built-in default's tolerances, methods and RK4 runs (a given scenario's: the flags'
/// documented defaults).
const BUILT_IN_RTOL: [f64; 3] = [1e-5, 1e-6, 1e-7];
const BUILT_IN_METHODS: [&str; 3] = ["auto", "esdirk547", "bdf"];
const BUILT_IN_RK4_RUNS: usize = 1;
const RTOL: [f64; 5] = [1e-4, 1e-5, 1e-6, 1e-7, 1e-8];
const METHODS: [&str; 5] = ["bdf", "esdirk34", "tr-bdf2", "esdirk436", "esdirk547"];
const RK4_RUNS: usize = 2;

#[derive(Debug, Parser)]
#[command(
    name = "compare-integrators",
    version,
    allow_negative_numbers = true,
    about = "Work–precision comparison of the integrators (RK4 reference and baseline; BDF, ESDIRK34, TR-BDF2, ESDIRK436, ESDIRK547, DOPRI5, auto)"
)]
struct Cli {
    /// Scenario file (default: the built-in cases: the damped taut Kevlar tether, the tumbling
    /// Kevlar target and the tow in orbit).
    scenario: Option<PathBuf>,
    /// Simulated time, s (default: 5, 2 and 5 s for the built-in cases; the file's t_end for a
    /// given scenario).
    #[arg(long, value_name = "S", value_parser = tether::number)]
    t_end: Option<f64>,
    /// Number of ANCF elements (default: 20 for the built-in cases, the file's for others).
    #[arg(long, value_name = "N")]
    elements: Option<usize>,
    /// Relative tolerances of the error-controlled methods (default: 1e-5,1e-6,1e-7 for the
    /// built-in cases, 1e-4,1e-5,1e-6,1e-7,1e-8 for a given scenario). At each, the absolute
    /// tolerances are the scenario's (or --atol-position / --atol-velocity) scaled by rtol / the
    /// scenario's rtol.
    #[arg(long, alias = "tolerances", value_delimiter = ',', value_parser = tether::number)]
    rtol: Vec<f64>,
    #[command(flatten)]
    solver: SolverFlags,
    /// Number of RK4 runs (largest stable step, then halvings; default 1 for the built-in cases,
    /// 2 for a given scenario).
    #[arg(long)]
    rk4_runs: Option<usize>,
    /// Largest relative errors in target position, target ω and true peak tension for a run to
    /// count as within the criteria (the table marks those runs and names the fastest).
    #[arg(long, value_delimiter = ',', num_args = 1, value_name = "POS,OMEGA,PEAK", value_parser = tether::number, default_values_t = vec![1e-4, 1e-4, 1e-2])]
    criteria: Vec<f64>,
    /// Methods to compare at each --rtol: the implicit ones, dopri5 (the error-controlled
    /// explicit method) and auto (RK4 always runs: reference and baseline). Default:
    /// auto,esdirk547,bdf for the built-in cases, bdf,esdirk34,tr-bdf2,esdirk436,esdirk547
    /// for a given scenario.
    #[arg(long, value_delimiter = ',')]
    methods: Vec<String>,
    /// Instead of the comparison: cost per simulated second of --scaling-method at the first
    /// tolerance against these ANCF element counts, with the fitted exponent.
    #[arg(long, value_delimiter = ',', value_name = "N,N,..")]
    scaling: Option<Vec<usize>>,
    /// Method of the --scaling study.
    #[arg(long, default_value = "tr-bdf2")]
    scaling_method: String,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
    /// Write comparison.csv and work–precision plots here (with --scaling: scaling.csv).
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

/// A command-line usage error, reported like the other errors.
fn usage(message: &str) -> tether_dae::Error {
    tether_dae::Error::Usage {
        reason: message.to_string(),
    }
}

/// The first value that occurs twice in `values`.
fn repeated<T: PartialEq>(values: &[T]) -> Option<&T> {
    values
        .iter()
        .enumerate()
        .find(|(i, v)| values[..*i].contains(v))
        .map(|(_, v)| v)
}

/// Largest `--rk4-runs`: the reference runs at h / 2^runs, so each one doubles its cost.
const MAX_RK4_RUNS: usize = 8;

fn run(cli: &Cli) -> Result<(), tether_dae::Error> {
    let built_in = cli.scenario.is_none();
    let rtol: Vec<f64> = match (cli.rtol.is_empty(), built_in) {
        (false, _) => cli.rtol.clone(),
        (true, true) => BUILT_IN_RTOL.to_vec(),
        (true, false) => RTOL.to_vec(),
    };
    let method_names: Vec<String> = match (cli.methods.is_empty(), built_in) {
        (false, _) => cli.methods.clone(),
        (true, true) => BUILT_IN_METHODS.map(String::from).to_vec(),
        (true, false) => METHODS.map(String::from).to_vec(),
    };
    let rk4_runs = cli.rk4_runs.unwrap_or(if built_in {
        BUILT_IN_RK4_RUNS
    } else {
        RK4_RUNS
    });
    if let Some(bad) = rtol
        .iter()
        .find(|r| !(r.is_finite() && **r > 0.0 && **r < 1.0))
    {
        return Err(usage(&format!("--rtol: {} must be in (0, 1)", short(*bad))));
    }
    if let Some(twice) = repeated(&rtol) {
        return Err(usage(&format!(
            "--rtol: {} is given twice (each tolerance runs once)",
            short(*twice)
        )));
    }
    let criteria = match cli.criteria[..] {
        [position, omega, peak] if cli.criteria.iter().all(|c| c.is_finite() && *c > 0.0) => {
            Criteria {
                position,
                omega,
                peak,
            }
        }
        _ => {
            return Err(usage(&format!(
                "--criteria: {:?} must be three positive finite numbers POS,OMEGA,PEAK",
                cli.criteria
            )))
        }
    };
    if !(1..=MAX_RK4_RUNS).contains(&rk4_runs) {
        return Err(usage(&format!(
            "--rk4-runs: {rk4_runs} must be in 1..={MAX_RK4_RUNS} (the reference step is h / 2^runs)"
        )));
    }
    let max_count = tether_dae::scenario::MAX_COUNT as usize;
    if let Some(bad) = cli
        .scaling
        .iter()
        .flatten()
        .find(|n| !(1..=max_count).contains(*n))
    {
        return Err(usage(&format!(
            "--scaling: {bad} ANCF elements must be in 1..={max_count}"
        )));
    }
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    // The built-in cases run the ANCF model; a given scenario runs its own.
    let case = |path: &Path,
                label: &str,
                model: Option<&str>,
                elements: Option<usize>,
                t_end: Option<f64>|
     -> Result<(Case, f64), tether_dae::Error> {
        let ov = cli.solver.overrides(Overrides {
            model: model.map(String::from),
            ancf_elements: elements,
            t_end,
            ..Overrides::default()
        });
        let config = load_with(path, &ov)?;
        let kind = config.model.kind;
        if kind != ModelKind::Ancf {
            let flag = match (elements, &cli.scaling) {
                (Some(_), _) => Some("--elements"),
                (None, Some(_)) => Some("--scaling"),
                (None, None) => None,
            };
            if let Some(flag) = flag {
                return Err(usage(&format!(
                    "{flag}: counts ANCF elements, and {} has model.kind = {:?}",
                    path.display(),
                    kind.name()
                )));
            }
        }
        let t = config.solver.t_end;
        let label = match kind {
            ModelKind::Ancf => format!(
                "{label} ({} ANCF elements, {} s)",
                config.model.ancf_elements,
                short(t)
            ),
            other => format!("{label} ({} model, {} s)", other.name(), short(t)),
        };
        Ok((Case { label, config }, t))
    };
    let cases = match &cli.scenario {
        Some(p) => vec![case(
            p,
            &p.display().to_string(),
            None,
            cli.elements,
            cli.t_end,
        )?],
        None => BUILT_IN
            .iter()
            .map(|(file, label, t_end)| {
                case(
                    &models.join(file),
                    label,
                    Some("ancf"),
                    Some(cli.elements.unwrap_or(DEFAULT_ELEMENTS)),
                    Some(cli.t_end.unwrap_or(*t_end)),
                )
            })
            .collect::<Result<Vec<_>, _>>()?,
    };
    let methods = method_names
        .iter()
        .map(|m| m.parse::<IntegratorKind>().map_err(|e| e.to_string()))
        .collect::<Result<Vec<_>, _>>();
    let methods = methods.map_err(|e: String| usage(&format!("--methods: {e}")))?;
    if let Some(twice) = repeated(&methods) {
        return Err(usage(&format!(
            "--methods: {} is given twice (each method runs once)",
            twice.name()
        )));
    }
    if let Some(counts) = &cli.scaling {
        let method: IntegratorKind = cli
            .scaling_method
            .parse()
            .map_err(|e| usage(&format!("--scaling-method: {e}")))?;
        let (case, t_end) = &cases[0];
        let rows = scaling(&case.config, method, rtol[0], *t_end, counts, &mut |what| {
            eprintln!("  running {what}")
        });
        let p = fitted_exponent(&rows);
        // The case's label names its own element count; the study's rows carry theirs.
        let name = case.label.split(" (").next().unwrap_or(&case.label);
        if cli.json {
            let v = serde_json::json!({ "case": name, "method": method.name(), "rtol": rtol[0], "rows": rows, "fitted_exponent": p });
            println!(
                "{}",
                serde_json::to_string_pretty(&v).expect("rows serialise")
            );
        } else {
            println!(
                "{} — {} at rtol {:e}, {} s simulated",
                name,
                method.name(),
                rtol[0],
                t_end
            );
            println!(
                "{:>9} {:>9} {:>9} {:>14}  status",
                "elements", "unknowns", "steps", "wall / sim s"
            );
            for r in &rows {
                println!(
                    "{:>9} {:>9} {:>9} {:>14.4}  {}",
                    r.elements, r.unknowns, r.steps, r.wall_per_simulated_second, r.status
                );
            }
            println!("fitted exponent: cost per simulated second ∝ elements^{p:.2}");
        }
        if let Some(dir) = &cli.out {
            eprintln!("wrote {}", write_scaling(dir, &rows)?.display());
        }
        return Ok(());
    }
    let mut rows = Vec::new();
    for (case, t_end) in &cases {
        let output_interval = (t_end / 200.0).min(0.01);
        // The scenario layer bounded the samples at the file's interval, not at this one.
        let samples = output_samples(*t_end, output_interval);
        if samples > MAX_OUTPUT_SAMPLES {
            return Err(usage(&format!(
                "{}: t_end = {} s at the comparison's output interval {} s gives {} output samples: at most {MAX_OUTPUT_SAMPLES:e} (shorten --t-end)",
                case.label,
                short(*t_end),
                short(output_interval),
                short_count(samples)
            )));
        }
        let settings = Settings {
            t_end: *t_end,
            tolerances: rtol.clone(),
            rk4_runs,
            output_interval,
            methods: methods.clone(),
            criteria,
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
        println!("{}", table(&rows, &criteria));
    }
    if let Some(dir) = &cli.out {
        for f in write(dir, &rows)? {
            eprintln!("wrote {}", f.display());
        }
    }
    Ok(())
}
