//! `compare-integrators` on a small case: the JSON parses and holds one row per run with the
//! documented fields, and the scaling study fits an exponent.

use std::process::Command;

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
            "status",
        ] {
            assert!(r.get(key).is_some(), "missing {key} in {r}");
        }
        assert_eq!(r["status"], "ok");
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
fn scaling_study_fits_an_exponent() {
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
    assert_eq!(v["rows"].as_array().unwrap().len(), 2);
    assert!(v["fitted_exponent"].as_f64().unwrap().is_finite(), "{v}");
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
