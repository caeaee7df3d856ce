//! `compare-integrators` on a small case: the JSON parses and holds one row per run with the
//! documented fields, and the scaling study reports the rows asked for and their fitted
//! exponent.

use std::process::Command;

mod common;

use tether_dae::compare::{Criteria, Row};

fn compare(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_compare-integrators"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("compare-integrators runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A row of `case` by `method` with the given wall time, position and ω error `err`, peak
/// error `peak` and status, marked within the default criteria or not.
fn row(case: &str, method: &str, wall: f64, err: f64, peak: f64, status: &str) -> Row {
    let mut r = Row {
        case: case.into(),
        method: method.into(),
        rtol: Some(1e-6),
        step: None,
        wall_time: wall,
        timed_runs: 1,
        steps: 1,
        residual_evaluations: 1,
        jacobian_evaluations: 1,
        factorisations: 1,
        position_error: err,
        omega_error: err,
        peak_tension_error: peak,
        peak_tension: 1.0,
        max_constraint_residual: 0.0,
        energy_drift: 0.0,
        speedup_vs_rk4: 1.0,
        within_criteria: false,
        status: status.into(),
    };
    r.within_criteria = Criteria::default().holds(&r);
    r
}

#[test]
fn json_output_parses_and_reports_every_run() {
    let (code, stdout, stderr) = compare(&[
        "models/paper-single-tether.toml",
        "--t-end",
        "0.05",
        "--elements",
        "3",
        "--tolerances",
        "1e-5,1e-7",
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let rows: Vec<serde_json::Value> = serde_json::from_str(&stdout).expect("JSON array");
    // 2 RK4 runs + 5 implicit methods × 2 tolerances.
    assert_eq!(rows.len(), 12, "{stdout}");
    for r in &rows {
        for key in [
            "method",
            "wall_time",
            "steps",
            "residual_evaluations",
            "jacobian_evaluations",
            "factorisations",
            "position_error",
            "omega_error",
            "peak_tension_error",
            "max_constraint_residual",
            "energy_drift",
            "within_criteria",
            "status",
        ] {
            assert!(r.get(key).is_some(), "missing {key} in {r}");
        }
        assert_eq!(r["status"], "ok");
        // Runs of milliseconds are timed again and the median taken (compare::retime): until
        // the runs add up to 1 s or 25 are made. Checked loosely (the median times the count
        // is not the sum): a row timed by fewer than 25 runs has runs adding up to about 1 s.
        let runs = r["timed_runs"].as_u64().expect("timed_runs");
        let wall = r["wall_time"].as_f64().unwrap();
        assert!(
            runs == 25 || wall * runs as f64 > 0.5,
            "{runs} runs of {wall} s: {r}"
        );
        // The default criteria: 1e-4 in position and ω, 1 % in the true peak.
        let e = |k: &str| r[k].as_f64().unwrap();
        let within = e("position_error") <= 1e-4
            && e("omega_error") <= 1e-4
            && e("peak_tension_error") <= 1e-2;
        assert_eq!(r["within_criteria"].as_bool(), Some(within), "{r}");
    }
    // Before the first slack (0.129 s) every run converges: at rtol 1e-7 the implicit methods'
    // position and ω errors are below 1e-4 of the motion (measured ~1e-6..1e-5).
    for r in rows.iter().filter(|r| r["rtol"].as_f64() == Some(1e-7)) {
        assert!(
            r["position_error"].as_f64().unwrap() < 1e-4
                && r["omega_error"].as_f64().unwrap() < 1e-4,
            "{r}"
        );
    }
}

#[test]
fn scaling_study_reports_its_rows_and_their_fitted_exponent() {
    let (code, stdout, stderr) = compare(&[
        "models/kevlar-tumbling-target.toml",
        "--t-end",
        "0.02",
        "--scaling",
        "4,8",
        "--tolerances",
        "1e-5",
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    // The case is named without an element count of its own (each row carries its count).
    let case = v["case"].as_str().unwrap();
    assert!(!case.contains("elements"), "{case}");
    // The rows are the element counts asked for, and each run's DAE has the unknowns of its
    // layout: two bodies (position and quaternion, 7 coordinates each, in q: nq = 14; velocity and angular velocity, 6 each, in v: nv = 12), n + 1 ANCF nodes of six
    // coordinates in q and v, accelerations for v, and two sphere joints (nc = 6):
    // n_unknowns = nq + 2 nv + nc = 14 + 6(n + 1) + 2·(12 + 6(n + 1)) + 6 → 134 and 206.
    for (row, n) in rows.iter().zip([4usize, 8]) {
        assert_eq!(row["elements"].as_u64(), Some(n as u64), "{row}");
        assert_eq!(row["status"], "ok", "{row}");
        let nodes = 6 * (n + 1);
        let expected = 14 + nodes + 2 * (12 + nodes) + 6;
        assert_eq!(row["unknowns"].as_u64(), Some(expected as u64), "{row}");
    }
    // The reported exponent is the least-squares slope of log(wall per simulated second) over
    // log(elements) of these rows; with two rows that is ln(w₈/w₄)/ln 2 exactly (to round-off,
    // 1e-12). No band is asserted on its value: each run takes ~2 ms of wall time, which varies
    // by 3× between runs on a shared 2-core machine (measured exponents −1.5 to 0.17), so the
    // value says nothing about the cost law at this size; the exponent recovered from rows of
    // a known law is tested below (`fitted_exponent_recovers_a_known_power_law`).
    let w = |k: usize| rows[k]["wall_per_simulated_second"].as_f64().unwrap();
    let slope = (w(1) / w(0)).ln() / 2f64.ln();
    let p = v["fitted_exponent"].as_f64().unwrap();
    assert!(
        (p - slope).abs() <= 1e-12 * slope.abs().max(1.0),
        "{p} vs {slope}: {v}"
    );
}

#[test]
fn the_table_names_the_fastest_run_within_the_criteria_or_none() {
    let args = [
        "models/paper-single-tether.toml",
        "--t-end",
        "0.05",
        "--elements",
        "3",
        "--rtol",
        "1e-6",
        "--methods",
        "bdf",
    ];
    let (code, stdout, stderr) = compare(&args);
    assert_eq!(code, 0, "{stderr}");
    // Before the first slack every run here is well inside the defaults (position and ω errors
    // below 1e-4, measured 1e-9..1e-5): the line names one of them.
    assert!(stdout.contains("fastest within them"), "{stdout}");
    // No run has an error of 1e-30 (RK4 against its own halving differs by ~1e-10 at least).
    let (code, stdout, stderr) =
        compare(&[&args[..], &["--criteria", "1e-30,1e-30,1e-30"]].concat());
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("no run within them"), "{stdout}");
    assert!(!stdout.contains(" yes "), "{stdout}");
}

#[test]
fn fastest_within_picks_the_least_wall_time_among_the_rows_within() {
    use tether_dae::compare::fastest_within;
    let row =
        |case: &str, wall: f64, err: f64, status: &str| row(case, "bdf", wall, err, err, status);
    let rows = vec![
        row("a", 3.0, 1e-6, "ok"),
        row("a", 1.0, 1e-3, "ok"), // faster, outside (position 1e-3 > 1e-4)
        row("a", 2.0, 1e-6, "ok"), // the fastest within
        row("a", 0.5, 1e-9, "failed"), // a failed run never counts
        row("a", 0.1, f64::NAN, "ok"), // nor a NaN error
        row("b", 1.0, 1e-2, "ok"), // outside in position and ω
    ];
    let best = fastest_within(&rows);
    assert_eq!(best.len(), 2);
    assert_eq!(best[0].0, "a");
    assert_eq!(best[0].1.map(|r| r.wall_time), Some(2.0));
    assert_eq!(best[1].0, "b");
    assert!(best[1].1.is_none());
}

#[test]
fn the_table_names_the_fastest_run_in_the_motion_alone_where_the_peak_decides() {
    use tether_dae::compare::{table, Criteria};
    // Case a: the faster run follows the bodies (1e-6) but misses the peak by 5 %: the table
    // names the slower run within all three criteria and, on its own line, the faster one in
    // position and ω alone. Case b: the fastest is the same run both ways: no second line.
    let rows = vec![
        row("a", "rk4", 5.0, 1e-6, 1e-3, "ok"),
        row("a", "esdirk547", 2.0, 1e-6, 5e-2, "ok"),
        row("b", "rk4", 5.0, 1e-6, 1e-3, "ok"),
        row("b", "bdf", 1.0, 1e-6, 1e-3, "ok"),
    ];
    let text = table(&rows, &Criteria::default());
    assert!(text.contains("a: fastest within them rk4"), "{text}");
    assert!(
        text.contains("a: in position and ω alone (the true peak not judged), fastest esdirk547"),
        "{text}"
    );
    assert!(text.contains("b: fastest within them bdf"), "{text}");
    assert!(!text.contains("b: in position"), "{text}");
}

#[test]
fn fitted_exponent_recovers_a_known_power_law() {
    // Rows of wall = 3·n^0.81 s/s (docs/performance.md's measured ESDIRK547 law) at 10..1000
    // elements give 0.81 to round-off (1e-12); a failed row, whatever its time, is left out.
    use tether_dae::compare::{fitted_exponent, ScalingRow};
    let row = |n: usize, wall: f64, status: &str| ScalingRow {
        elements: n,
        unknowns: 0,
        steps: 0,
        wall_per_simulated_second: wall,
        status: status.to_string(),
    };
    let mut rows: Vec<ScalingRow> = [10, 25, 50, 100, 1000]
        .iter()
        .map(|&n| row(n, 3.0 * (n as f64).powf(0.81), "ok"))
        .collect();
    rows.push(row(400, 1e6, "failed: step too small"));
    let p = fitted_exponent(&rows);
    assert!((p - 0.81).abs() < 1e-12, "{p}");
}

#[test]
fn unknown_method_is_a_one_line_error() {
    let (code, _, stderr) = compare(&["--methods", "euler"]);
    assert_eq!(code, 1);
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("--methods") && stderr.contains("euler"),
        "{stderr}"
    );
}

#[test]
fn out_of_range_settings_are_one_line_errors_before_any_run() {
    for args in [
        ["--rtol=-1"],
        ["--rtol=1"],
        ["--rk4-runs=60"],
        ["--scaling=0"],
        ["--scaling=1000000"],
        ["--criteria=1e-4,1e-4"],
        ["--criteria=1e-4,0,1e-2"],
        ["--criteria=1e-4,inf,1e-2"],
    ] {
        let mut all = vec!["models/paper-single-tether.toml"];
        all.extend(args);
        let (code, stdout, stderr) = compare(&all);
        assert_eq!(code, 1, "{args:?}: {stderr}");
        assert!(stdout.is_empty(), "{args:?}: nothing runs");
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        let flag = args[0].split('=').next().unwrap();
        assert!(stderr.starts_with(&format!("error: {flag}: ")), "{stderr}");
    }
}

#[test]
fn a_tolerance_no_double_holds_is_named_as_written() {
    // Before: "--rtol: 0 (as parsed: ...) must be in (0, 1)", the literal lost.
    let (code, stdout, stderr) = compare(&["--rtol", "1e-5,1e-999"]);
    assert_eq!(code, 2, "a usage error, clap's status: {stderr}");
    assert!(stdout.is_empty(), "nothing runs");
    assert!(
        stderr.contains("'1e-999' for '--rtol") && stderr.contains("would be read as 0"),
        "{stderr}"
    );
}

#[test]
fn output_sample_limit_holds_at_the_comparisons_own_interval() {
    // The scenario layer bounds t_end / output.interval (1 s here: 1e6 samples, accepted); the
    // comparison samples at min(t_end / 200, 0.01 s), 1e8 samples, which it rejects up front.
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/paper-single-tether.toml"),
    )
    .unwrap();
    assert!(text.contains("\ninterval = 0.01"), "update this test");
    let dir = std::env::temp_dir().join(format!("tether-dae-compare-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("coarse.toml");
    std::fs::write(
        &file,
        text.replacen("\ninterval = 0.01", "\ninterval = 1.0", 1),
    )
    .unwrap();
    let (code, stdout, stderr) = compare(&[file.to_str().unwrap(), "--t-end", "1e6"]);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(code, 1, "{stderr}");
    assert!(stdout.is_empty(), "nothing runs: {stdout}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("gives 100000001 output samples: at most 1e7 (shorten --t-end)"),
        "{stderr}"
    );
}

#[test]
fn the_rk4_step_search_ignores_the_energy_that_thrust_adds() {
    // A 10 N chaser burn (inertial −x, 0.01 s ramp) does work on the paper's single tether, so
    // its energy rises whatever the step; the search's energy test (growth beyond 1e-3 |E0|)
    // is off there, by the rule of RK4's own energy stop (System::loads_do_work). Before the
    // fix the probe shrank the step to 1.1e-5 s for the thrust case, and compare-integrators
    // --t-end 0.2 then shrank it by 0.8x without end (seen: below 2e-7 s after 2 min).
    // Measured with the fix: the probe (0.01 s, compare-integrators' own for --t-end 0.2)
    // gives 4.93e-4 s with thrust, one 1.25x growth above the passive 3.94e-4 s (the energy
    // test, on there, stops it); the run over 0.2 s confirms on the true peak against h/2
    // (within 1 %) and keeps 3.94e-4 s, the passive case's pick.
    use tether_dae::compare::largest_stable_rk4_step;
    let config = common::scenario("paper-single-tether.toml", "ancf", 10, 7);
    let thrust = common::vary(&config, |s| {
        s.chaser.thrust = vec![tether_dae::scenario::ThrustTable {
            force: Some([-10.0, 0.0, 0.0]),
            frame: Some("inertial".into()),
            ramp: Some(0.01),
            ..Default::default()
        }];
    });
    let passive = largest_stable_rk4_step(&config, 0.01);
    let with_thrust = largest_stable_rk4_step(&thrust, 0.01);
    assert!((passive / 3.94e-4 - 1.0).abs() < 1e-2, "{passive:e} s");
    assert!(
        with_thrust >= passive && with_thrust <= 1.25 * passive * (1.0 + 1e-12),
        "{with_thrust:e} s against {passive:e} s"
    );

    let dir = common::temp_path("compare", "thrust");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("thrust.toml");
    let text = std::fs::read_to_string(common::model_path("paper-single-tether.toml")).unwrap();
    let text = text.replacen(
        "[target]",
        "[[chaser.thrust]]\nforce = [-10.0, 0.0, 0.0]\nframe = \"inertial\"\nramp = 0.01\n\n[target]",
        1,
    );
    std::fs::write(&file, text).unwrap();
    let (code, stdout, stderr) = compare(&[
        file.to_str().unwrap(),
        "--t-end",
        "0.2",
        "--methods",
        "bdf",
        "--json",
    ]);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(code, 0, "{stderr}");
    let rows: Vec<serde_json::Value> = serde_json::from_str(&stdout).expect("JSON array");
    let first = &rows[0];
    assert_eq!(first["method"], "rk4", "{first}");
    let h = first["step"].as_f64().unwrap();
    assert!(
        (h / passive - 1.0).abs() < 1e-12,
        "{h:e} s against {passive:e} s"
    );
}

#[test]
fn work_precision_plots_with_every_error_zero_are_drawn_with_a_note() {
    // Issue 20 item 3: every peak error exactly 0 left the 'peak tension' panel without
    // series and `--out` failed with "plot 'peak tension' has no series" (exit 1).
    use tether_dae::compare::write;
    let row = |method: &str, err: f64, status: &str| row("zero", method, 0.5, err, 0.0, status);
    let dir = std::env::temp_dir().join(format!("tether-compare-zero-{}", std::process::id()));
    let rows = vec![row("bdf", 1e-6, "ok"), row("rk4", 0.0, "ok")];
    let files = write(&dir, &rows).expect("a figure with an empty panel is still written");
    assert_eq!(files.len(), 2, "{files:?}");
    assert!(files[1].ends_with("work_precision_1.png"), "{files:?}");
    // No finished run at all: every panel says so.
    let files = write(&dir, &[row("bdf", 1e-6, "failed")]).expect("drawn with notes");
    assert_eq!(files.len(), 2, "{files:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
