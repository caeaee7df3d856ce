//! `tether_dae::sweep`: spec parsing and its one-line errors, case expansion (grid, zip,
//! seeded draws, vector components), a few hundred short cases (row count, determinism across
//! runs and thread counts, a failing case kept beside the others), and the paper's Fig. 18–19
//! sweep against the reproduction's `sweep_case`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use tether_dae::config::{IntegratorKind, ModelKind};
use tether_dae::sweep::{self, SweepError, SweepSpec};
use tether_reproduce::simulations::{self, simulate_config, Layout, Run, RunSettings, Variation};
use tether_reproduce::sweep::{sweep_case, SweepSettings, SweepStep};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A spec "file" in sweeps/ (not written: `parse` resolves the base against its folder).
fn origin() -> PathBuf {
    root().join("sweeps").join("test.toml")
}

fn parse(text: &str) -> Result<SweepSpec, SweepError> {
    SweepSpec::parse(text, &origin())
}

fn error(text: &str) -> String {
    let e = parse(text)
        .and_then(|s| s.cases().map(|_| s))
        .expect_err("an invalid spec");
    let message = e.to_string();
    assert!(!message.contains('\n'), "not one line: {message}");
    assert!(
        message.contains("test.toml"),
        "names no spec file: {message}"
    );
    message
}

const PAPER: &str = "base = \"../models/paper-single-tether.toml\"\n";

#[test]
fn spec_errors_are_one_line_naming_the_file_and_the_field() {
    let cases = [
        (
            "[[parameter]]\nkey = \"target.mass\"\nrange = { start = 1.0, stop = 2.0, count = 0 }\n",
            "field `parameter[0].range.count` = 0: must be in 2..=1000000",
        ),
        (
            "[[parameter]]\nkey = \"target.mass\"\nvalues = [1.0]\n[[parameter]]\nkey = \"target.mass\"\nvalues = [2.0]\n",
            "field `parameter[1].key` = \"target.mass\": parameter[0] already sweeps this key",
        ),
        (
            "[[parameter]]\nkey = \"target.mass\"\nuniform = { low = 2.0, high = 1.0 }\nsamples = 3\n",
            "test.toml:",
        ),
        (
            "samples = 3\n[[parameter]]\nkey = \"target.mass\"\nuniform = { low = 2.0, high = 1.0 }\n",
            "field `parameter[0].uniform.high` = 1: must be > low = 2",
        ),
        (
            "[[parameter]]\nkey = \"target.mass\"\nnormal = { mean = 2.0, std = 1.0 }\n",
            "field `samples` = (missing): required with a random (uniform, normal) parameter",
        ),
        (
            "combine = \"zip\"\n[[parameter]]\nkey = \"target.mass\"\nvalues = [1.0, 2.0]\n[[parameter]]\nkey = \"tether.damping\"\nvalues = [1.0]\n",
            "field `parameter[1]` = 1 values: combine = \"zip\" needs the same count as parameter[0] (2)",
        ),
        (
            "combine = \"diagonal\"\n[[parameter]]\nkey = \"target.mass\"\nvalues = [1.0]\n",
            "field `combine` = \"diagonal\": must be \"grid\" or \"zip\"",
        ),
        ("", "field `parameter` = (missing): a sweep needs at least one [[parameter]]"),
        (
            "[[parameter]]\nkey = \"target.mass\"\nvalues = [1.0]\nrange = { start = 1.0, stop = 2.0, count = 2 }\n",
            "field `parameter[0]` = 2 sources: give exactly one of values, range, uniform, normal",
        ),
        (
            "[[parameter]]\nkey = \"target.mass\"\nvalue = [1.0]\n",
            "unknown field `value`",
        ),
        (
            "report_times = [-1.0]\n[[parameter]]\nkey = \"target.mass\"\nvalues = [1.0]\n",
            "field `report_times[0]` = -1: must be finite and >= 0 (s)",
        ),
        // Case errors: the case, its values and the scenario's field.
        (
            "[[parameter]]\nkey = \"target.mass\"\nvalues = [10.0, -1.0]\n",
            "case 1 (target.mass = -1.0): ",
        ),
        (
            "[[parameter]]\nkey = \"target.mass\"\nvalues = [10.0, -1.0]\n",
            "field `target.mass` = -1",
        ),
        (
            "[[parameter]]\nkey = \"target.velocity[5]\"\nvalues = [1.0]\n",
            "case 0 (target.velocity[5] = 1.0): ",
        ),
        (
            "[[parameter]]\nkey = \"target.velocity[5]\"\nvalues = [1.0]\n",
            "`target.velocity` has 3 entries (indices from 0)",
        ),
        (
            "[[parameter]]\nkey = \"target.mas\"\nvalues = [1.0]\n",
            "unknown field `mas`",
        ),
        (
            "report_times = [9.0]\n[[parameter]]\nkey = \"solver.t_end\"\nvalues = [10.0, 5.0]\n",
            "case 1 (solver.t_end = 5.0): report time 9 s is after the case's solver.t_end = 5 s",
        ),
    ];
    for (body, expected) in cases {
        let text = format!("{PAPER}{body}");
        let message = error(&text);
        assert!(
            message.contains(expected),
            "{body:?}:\n  got {message}\n  want {expected}"
        );
    }
    let missing = error(
        "base = \"../models/none.toml\"\n[[parameter]]\nkey = \"target.mass\"\nvalues = [1.0]\n",
    );
    assert!(
        missing.contains("field `base` = \"../models/none.toml\": cannot read"),
        "{missing}"
    );
}

#[test]
fn grid_zip_draws_and_components_expand_as_documented() {
    // Grid: first parameter slowest; a trailing [k] sets one component of the base's array.
    let spec = parse(&format!(
        "{PAPER}[set]\n\"model.kind\" = \"dumbbell\"\n[[parameter]]\nkey = \"target.angular_velocity[2]\"\nrange = {{ start = 0.0, stop = 0.3, count = 4 }}\n[[parameter]]\nkey = \"tether.damping\"\nname = \"c\"\nvalues = [0.1, 0.2]\n"
    ))
    .unwrap();
    let cases = spec.cases().unwrap();
    assert_eq!(cases.len(), 8);
    let values: Vec<(&str, &str)> = cases
        .iter()
        .map(|c| (c.values[0].1.as_str(), c.values[1].1.as_str()))
        .collect();
    // The documented linspace (start·(n−1−i) + stop·i)/(n−1): 0.3/3 is 0.09999999999999999.
    let range: Vec<String> = (0..4)
        .map(|i| sweep::real_literal(0.3 * i as f64 / 3.0))
        .collect();
    let expected: Vec<(&str, &str)> = range
        .iter()
        .flat_map(|r| [(r.as_str(), "0.1"), (r.as_str(), "0.2")])
        .collect();
    assert_eq!(values, expected);
    assert_eq!((range[0].as_str(), range[3].as_str()), ("0.0", "0.3"));
    let config = tether_dae::scenario::parse(&cases[5].scenario_text, &cases[5].origin).unwrap();
    assert_eq!(config.target.angular_velocity.z, 0.6 / 3.0);
    assert_eq!(config.model.kind, ModelKind::Dumbbell);
    // The base's other components are kept (the paper file spins the target about z only).
    assert_eq!(
        (
            config.target.angular_velocity.x,
            config.target.angular_velocity.y
        ),
        (0.0, 0.0)
    );
    assert!(sweep::csv(&spec, &[]).starts_with("case,target.angular_velocity[2],c,peak_tension,"));

    // Zip with random draws: reproducible, within their bounds, and a case is self-contained
    // (a JSON round trip gives the same case).
    let text = format!(
        "{PAPER}combine = \"zip\"\nseed = 7\n[[parameter]]\nkey = \"target.mass\"\nuniform = {{ low = 9.0, high = 11.0 }}\n[[parameter]]\nkey = \"chaser.mass\"\nnormal = {{ mean = 10.0, std = 0.5 }}\n[[parameter]]\nkey = \"tether.damping\"\nrange = {{ start = 0.01, stop = 1.0, count = 3, log = true }}\n"
    );
    let a = parse(&text).unwrap().cases().unwrap();
    let b = parse(&text).unwrap().cases().unwrap();
    assert_eq!(a, b);
    assert_eq!(a.len(), 3);
    // Geometric: the ends exact, the middle 0.1 to round-off (exp and ln are computed here).
    let damping: Vec<f64> = a.iter().map(|c| c.values[2].1.parse().unwrap()).collect();
    assert_eq!((damping[0], damping[2]), (0.01, 1.0));
    assert!((damping[1] - 0.1).abs() <= 1e-15, "{}", damping[1]);
    for c in &a {
        let m: f64 = c.values[0].1.parse().unwrap();
        assert!((9.0..11.0).contains(&m), "{m}");
        let json = serde_json::to_string(c).unwrap();
        assert_eq!(&serde_json::from_str::<sweep::SweepCase>(&json).unwrap(), c);
    }
    let other_seed = parse(&text.replace("seed = 7", "seed = 8"))
        .unwrap()
        .cases()
        .unwrap();
    assert_ne!(a[0].values[0], other_seed[0].values[0]);
    // 20000 normal draws: mean and standard deviation within 4 standard errors.
    let many = parse(&format!(
        "{PAPER}samples = 20000\n[[parameter]]\nkey = \"tether.damping\"\nnormal = {{ mean = 1.0, std = 0.1 }}\n"
    ))
    .unwrap()
    .case_values()
    .unwrap();
    let x: Vec<f64> = many.iter().map(|v| v[0].1.parse().unwrap()).collect();
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let std = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    assert!((mean - 1.0).abs() < 4.0 * 0.1 / n.sqrt(), "mean {mean}");
    assert!(
        (std - 0.1).abs() < 4.0 * 0.1 / (2.0 * n).sqrt(),
        "std {std}"
    );
}

/// 300 cases of the paper's dumbbell over 0.05 s, zipped, one with max_steps = 3.
fn short_sweep() -> String {
    let n = 300;
    let rates: Vec<String> = (0..n)
        .map(|i| sweep::real_literal(0.3 * i as f64 / n as f64))
        .collect();
    let steps: Vec<String> = (0..n)
        .map(|i| {
            if i == 123 {
                "3".into()
            } else {
                "100000".to_string()
            }
        })
        .collect();
    format!(
        "{PAPER}combine = \"zip\"\nreport_times = [0.0, 0.05]\n[set]\n\"model.kind\" = \"dumbbell\"\n\"solver.t_end\" = 0.05\n[[parameter]]\nkey = \"target.angular_velocity[2]\"\nvalues = [{}]\n[[parameter]]\nkey = \"solver.max_steps\"\nvalues = [{}]\n",
        rates.join(", "),
        steps.join(", ")
    )
}

#[test]
fn a_few_hundred_short_cases_are_deterministic_and_keep_a_failing_case() {
    let spec = parse(&short_sweep()).unwrap();
    let start = Instant::now();
    let rows = sweep::run_local(&spec, None, false).unwrap();
    let wall = start.elapsed().as_secs_f64();
    let again = sweep::run_local(&spec, Some(1), false).unwrap();
    eprintln!("300 cases in {wall:.2} s (all cores), then on one thread");
    assert_eq!(rows.len(), 300);
    assert!(rows.iter().enumerate().all(|(i, r)| r.index == i));
    let (a, b) = (sweep::csv(&spec, &rows), sweep::csv(&spec, &again));
    assert_eq!(a, b, "two runs (all cores, one thread) differ");
    assert_eq!(a.lines().count(), 301);
    let failed: Vec<_> = rows.iter().filter(|r| !r.completed()).collect();
    assert_eq!(failed.len(), 1, "{:?}", failed);
    assert_eq!(failed[0].index, 123);
    assert!(
        failed[0].status.starts_with("failed: ") && failed[0].status.contains("max_steps"),
        "{}",
        failed[0].status
    );
    assert!(!failed[0].status.contains('\n'));
    for r in rows.iter().filter(|r| r.completed()) {
        let w0: f64 = r.values[0].1.parse().unwrap();
        // |ω| at t = 0 is the swept rate; the tension peak lies in the run.
        assert!((r.target_omega_at[0].unwrap() - w0).abs() <= 1e-12, "{r:?}");
        assert!(r.target_omega_at[1].is_some());
        let (peak, t) = (r.peak_tension.unwrap(), r.peak_tension_time.unwrap());
        assert!(peak >= r.min_tension.unwrap() && (0.0..=0.05).contains(&t));
        assert_eq!(r.t_reached, Some(0.05));
        assert!(r.steps > 3);
    }
    // The failed case keeps what it computed; its |ω| at 0.05 s was not reached.
    assert!(failed[0].target_omega_at[0].is_some() && failed[0].target_omega_at[1].is_none());
    assert!(wall < 30.0, "{wall} s");
}

#[test]
fn the_fig18_19_spec_expands_to_the_reproductions_cases() {
    let spec = SweepSpec::load(&root().join("sweeps/fig18-19.toml")).unwrap();
    let cases = spec.cases().unwrap();
    let full = tether_reproduce::Settings::full(IntegratorKind::Rk4).sweep;
    assert_eq!(cases.len(), 3 * full.rates.len());
    assert_eq!(spec.report_times, [full.early_horizon, full.t_end]);
    for (c, case) in cases.iter().enumerate() {
        let config = tether_dae::scenario::parse(&case.scenario_text, &case.origin).unwrap();
        let (model, rate) = (
            ModelKind::ALL[c / full.rates.len()],
            full.rates[c % full.rates.len()],
        );
        assert_eq!(config.model.kind, model);
        assert!(
            (config.target.angular_velocity.z - rate).abs() <= 1e-17,
            "{c}"
        );
        assert_eq!(config.solver.integrator, IntegratorKind::Rk4);
        assert_eq!(
            (config.solver.t_end, config.output.interval),
            (full.t_end, full.output_interval)
        );
        assert_eq!(
            (config.model.lumped_points, config.model.ancf_elements),
            (full.lumped_points, full.ancf_elements)
        );
        let h = full.rk4_step(root()).expect("the full sweep sets its step");
        let spec_step = config.solver.step.expect("the spec sets the step");
        assert!((spec_step - h).abs() <= 1e-12 * h, "{spec_step} vs {h}");
    }
}

#[test]
fn a_reduced_fig18_19_sweep_gives_the_reproductions_numbers() {
    // The reproduction's sweep_case and a spec with the same settings run the same solver on
    // the same configuration: |ω| at the report times and the located peak tension agree to
    // the last bit (asserted within 1e-12 relative); the reproduction's impact force is the
    // largest *sampled* force, within 1 % of the located peak here.
    let settings = SweepSettings {
        rates: vec![0.1, 0.3],
        t_end: 0.3,
        lumped_points: 4,
        ancf_elements: 4,
        output_interval: 2e-3,
        early_horizon: 0.1,
        integrator: IntegratorKind::Rk4,
        models: ModelKind::ALL.to_vec(),
        step: SweepStep::Proposed,
    };
    let rates: Vec<String> = settings
        .rates
        .iter()
        .map(|r| sweep::real_literal(*r))
        .collect();
    let text = format!(
        "base = \"../models/kevlar-tumbling-target.toml\"\nreport_times = [{}, {}]\n[set]\n\"solver.integrator\" = \"rk4\"\n\"solver.t_end\" = {}\n\"output.interval\" = {}\n\"model.lumped_points\" = {}\n\"model.ancf_elements\" = {}\n[[parameter]]\nkey = \"model.kind\"\nvalues = [\"dumbbell\", \"lumped-mass\", \"ancf\"]\n[[parameter]]\nkey = \"target.angular_velocity[2]\"\nvalues = [{}]\n",
        sweep::real_literal(settings.early_horizon),
        sweep::real_literal(settings.t_end),
        sweep::real_literal(settings.t_end),
        sweep::real_literal(settings.output_interval),
        settings.lumped_points,
        settings.ancf_elements,
        rates.join(", ")
    );
    let spec = parse(&text).unwrap();
    let rows = sweep::run_local(&spec, None, false).unwrap();
    assert_eq!(rows.len(), 6);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1e-300);
    for (row, (model, rate)) in rows.iter().zip(
        settings
            .models
            .iter()
            .flat_map(|&m| settings.rates.iter().map(move |&r| (m, r))),
    ) {
        assert!(row.completed(), "{row:?}");
        let reference = sweep_case(root(), &settings, model, rate);
        assert!(reference.failure.is_none());
        let (early, end) = (
            row.target_omega_at[0].unwrap(),
            row.target_omega_at[1].unwrap(),
        );
        assert!(
            close(end, reference.omega_end),
            "{model:?} {rate}: {end} vs {}",
            reference.omega_end
        );
        assert!(
            close(rate - early, reference.reduction_early),
            "{model:?} {rate}"
        );
        assert_eq!(row.steps, reference.steps);
        // The located peak of the same run, as the reproduction's simulation computes it.
        let config =
            simulations::load(root(), simulations::KEVLAR, model, Some(4), Some(4)).unwrap();
        let w = config.target.angular_velocity;
        let config = tether_dae::scenario::variant(&config, |s| {
            s.target.angular_velocity = Some([w.x, w.y, rate]);
        })
        .unwrap();
        let mut run = Run::empty(Layout::Single, model, Variation::Scenario);
        simulate_config(
            &config,
            &RunSettings {
                t_end: settings.t_end,
                integrator: settings.integrator,
                output_interval: settings.output_interval,
                snapshot_times: Vec::new(),
                step: None,
            },
            &mut run,
        );
        let located = run.statistics.as_ref().unwrap().peak_tension;
        let peak = row.peak_tension.unwrap();
        assert!(
            close(peak, located.value),
            "{model:?} {rate}: {peak} vs {}",
            located.value
        );
        assert!(close(row.peak_tension_time.unwrap(), located.time));
        // (For the ANCF cable the sampled joint force can exceed the located one by 2e-4
        // relative: the samples read λ at interpolated states, the located peak RK4's step-end
        // λ refined by a parabola.)
        assert!(
            (reference.peak_force - peak).abs() <= 0.01 * peak,
            "{model:?} {rate}: sampled {} located {peak}",
            reference.peak_force
        );
        eprintln!(
            "{model:?} {rate}: |w|(t_end) {end:.9} peak located {peak:.6} N sampled {:.6} N",
            reference.peak_force
        );
    }
}
