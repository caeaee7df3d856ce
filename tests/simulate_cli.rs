//! `tether simulate` end to end: outputs written (streamed as the run goes), failures and
//! interruptions reported in one line with the partial trajectory kept, scenarios that cannot
//! be assembled and outputs that cannot be written rejected before solving, and outputs that
//! fail during the run reported with the file and the reason.

mod common;
use common::tether;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use tether_dae::integrate::SolveOptions;
use tether_dae::output::run::{write_csv, FLUSH_BYTES};
use tether_dae::scenario::{load_with, Overrides};
use tether_dae::solve_dae;

fn temp_dir(name: &str) -> PathBuf {
    common::temp_path("test", name)
}

/// `tether simulate` of the sub-tether configuration, lumped-mass model, RK4, to `t_end`.
fn sub_tether_lumped_rk4(t_end: &str, out: &Path) -> (i32, String, String) {
    sub_tether_rk4("lumped-mass", t_end, out, &[])
}

/// `tether simulate` of the sub-tether configuration, `model`, RK4, to `t_end`, with `extra`
/// arguments.
fn sub_tether_rk4(model: &str, t_end: &str, out: &Path, extra: &[&str]) -> (i32, String, String) {
    let out = out.to_str().unwrap();
    let mut args = vec![
        "simulate",
        "models/paper-sub-tether.toml",
        "--model",
        model,
        "--integrator",
        "rk4",
        "--t-end",
        t_end,
        "--out",
        out,
    ];
    args.extend_from_slice(extra);
    tether(&args)
}

#[test]
fn simulate_writes_csv_summary_and_plots() {
    let dir = temp_dir("ok");
    let (code, stdout, stderr) = sub_tether_lumped_rk4("0.5", &dir);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let csv = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    for col in [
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
        "tension_sub_1",
        "tension_sub_4",
    ] {
        assert!(header.contains(&col), "missing column {col}: {header:?}");
    }
    // 0, 0.01, …, 0.5: 51 samples (output.interval = 0.01 in the file) plus the header.
    assert_eq!(csv.lines().count(), 52);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "completed");
    assert!(summary["statistics"]["steps"].as_u64().unwrap() > 0);
    for png in [
        "target_position.png",
        "target_angular_velocity.png",
        "tether_force.png",
        "step_size.png",
    ] {
        let bytes = std::fs::read(dir.join(png)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{png}");
    }
}

#[test]
fn unstable_step_fails_in_one_line_and_keeps_the_partial_run() {
    let dir = temp_dir("unstable");
    let (code, stdout, stderr) = tether(&[
        "simulate",
        "models/paper-single-tether.toml",
        "--model",
        "ancf",
        "--integrator",
        "rk4",
        "--step",
        "0.01",
        "--t-end",
        "2",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "{stdout}{stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    assert!(
        lines[0].starts_with("error: integration stopped at t = ") && lines[0].contains("unstable"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "failed");
    let reached = summary["statistics"]["t_reached"].as_f64().unwrap();
    assert!(reached > 0.0 && reached < 2.0);
    // t_reached is the integrator's time in the error line, not the last sample's.
    let said: f64 = lines[0]["error: integration stopped at t = ".len()..]
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        (reached - said).abs() <= 5e-7,
        "{reached} vs the error's {said}"
    );
    let rows = std::fs::read_to_string(dir.join("trajectory.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert!(rows >= 2, "partial trajectory written: {rows} rows");
}

#[test]
fn overstretched_start_is_rejected_before_solving() {
    // The target 1 m further away than the 2.25 m tether allows (44.9 % strain).
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("models/paper-single-tether.toml"),
    )
    .unwrap();
    let text = text.replace("position = [2.76, 0.0, 0.0]", "position = [3.76, 0.0, 0.0]");
    assert!(
        text.contains("[3.76, 0.0, 0.0]"),
        "the model file's target position line changed; update this test"
    );
    let dir = temp_dir("stretch");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("overstretched.toml");
    std::fs::write(&file, text).unwrap();
    let (code, stdout, stderr) = tether(&[
        "simulate",
        file.to_str().unwrap(),
        "--out",
        dir.join("out").to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "{stdout}{stderr}");
    assert!(
        stderr.contains("the main tether of natural length 2.25 m")
            && stderr.contains("strain of 44.9 %"),
        "{stderr}"
    );
    assert!(
        !dir.join("out").exists(),
        "nothing is solved or written for a rejected scenario"
    );
}

#[test]
fn tolerance_flags_reach_the_solver_and_bad_values_are_one_line_errors() {
    // --rtol with atol following it, --max-order and --norm set what the run uses: the
    // summary reports the located peak and the work, and a tighter rtol takes more steps.
    let steps = |rtol: &str| {
        let dir = temp_dir(&format!("rtol{rtol}"));
        let (code, _, stderr) = tether(&[
            "simulate",
            "models/kevlar-tumbling-target.toml",
            "--integrator",
            "bdf",
            "--ancf-elements",
            "10",
            "--t-end",
            "0.2",
            "--rtol",
            rtol,
            "--max-order",
            "2",
            "--norm",
            "state",
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert_eq!(code, 0, "{stderr}");
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap())
                .unwrap();
        let s = &summary["statistics"];
        assert!(
            s["peak_tension"]["value"].as_f64().unwrap()
                >= s["min_tension"]["value"].as_f64().unwrap()
        );
        s["steps"].as_u64().unwrap()
    };
    assert!(steps("1e-8") > 2 * steps("1e-5"));
    for (flag, value, field) in [
        ("--max-order", "7", "solver.max_order (--max-order)"),
        ("--norm", "energy", "solver.norm (--norm)"),
        ("--rtol", "2", "solver.rtol (--rtol)"),
        (
            "--atol-velocity=-1",
            "",
            "solver.atol_velocity (--atol-velocity)",
        ),
    ] {
        let mut args = vec!["simulate", "models/paper-single-tether.toml", flag];
        if !value.is_empty() {
            args.push(value);
        }
        let (code, _, stderr) = tether(&args);
        assert_eq!(code, 1, "{flag} {value}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        assert!(stderr.contains(&format!("field `{field}`")), "{stderr}");
    }
}

#[test]
fn an_implicit_run_whose_joints_drift_apart_fails_instead_of_completing() {
    // Without Baumgarte stabilisation and at rtol 0.1 the ANCF joints drift open; the implicit
    // path used to report `completed` whatever the residual. It now watches the joint residual
    // after every step, as RK4 does, and stops with one line (here at t ≈ 2.94 s with BDF,
    // measured), keeping what it computed.
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("models/paper-single-tether.toml"),
    )
    .unwrap();
    let start = text.find("\nbaumgarte = ").unwrap() + 1;
    let end = start + text[start..].find('\n').unwrap();
    let text = format!("{}baumgarte = 0.0{}", &text[..start], &text[end..]);
    let dir = temp_dir("drift");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("unstabilised.toml");
    std::fs::write(&file, text).unwrap();
    let out = dir.join("out");
    let (code, _, stderr) = tether(&[
        "simulate",
        file.to_str().unwrap(),
        "--integrator",
        "bdf",
        "--rtol",
        "0.1",
        "--t-end",
        "5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("error: integration stopped at t = ")
            && stderr.contains("the joint residual grew to"),
        "{stderr}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "failed");
    let reached = summary["statistics"]["t_reached"].as_f64().unwrap();
    assert!(reached > 0.5 && reached < 5.0, "{reached}");
    let rows = std::fs::read_to_string(out.join("trajectory.csv"))
        .unwrap()
        .lines()
        .count();
    assert!(
        rows > 50,
        "the samples before the failure are written: {rows}"
    );
}

// Streaming output: `trajectory.csv` is written as the run goes (the same bytes as writing the
// in-memory trajectory at the end), the output folder is checked before anything is solved,
// and a run stopped by an error or by SIGINT / SIGTERM leaves a valid partial CSV and a
// `summary.json` saying how it ended.

/// An empty scratch folder.
fn fresh_dir(name: &str) -> PathBuf {
    let d = temp_dir(name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A shipped scenario with one line replaced, written into `dir`.
fn edited_scenario(dir: &Path, file: &str, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("models")
            .join(file),
    )
    .unwrap();
    assert!(text.contains(from), "{file} no longer contains `{from}`");
    let path = dir.join(file);
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
    path
}

/// The rows of a trajectory.csv, checked: a header, every row complete (as many numeric
/// fields as the header), times strictly increasing. Returns (header, rows as text).
fn valid_rows(path: &Path) -> (String, Vec<String>) {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(
        text.ends_with('\n'),
        "{}: the last row is cut",
        path.display()
    );
    let mut lines = text.lines();
    let header = lines.next().expect("a header").to_string();
    assert!(header.starts_with("t,target_x,"), "{header}");
    let columns = header.split(',').count();
    let mut last = f64::NEG_INFINITY;
    let rows: Vec<String> = lines.map(str::to_string).collect();
    for (i, row) in rows.iter().enumerate() {
        let values: Vec<f64> = row
            .split(',')
            .map(|x| {
                x.parse()
                    .unwrap_or_else(|_| panic!("row {i}: `{x}` in {row}"))
            })
            .collect();
        assert_eq!(values.len(), columns, "row {i} incomplete: {row}");
        assert!(values[0] > last, "row {i}: t = {} after {last}", values[0]);
        last = values[0];
    }
    (header, rows)
}

/// Asserts exit status 1 and that `stderr` is one line `error: …`; returns it.
fn one_error_line(code: i32, stderr: &str) -> String {
    assert_eq!(code, 1, "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.starts_with("error: "), "{stderr}");
    stderr.trim_end().to_string()
}

/// The time of the last row.
fn last_time(rows: &[String]) -> f64 {
    let row = rows.last().expect("a row");
    row.split(',').next().unwrap().parse().unwrap()
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// The ANCF single-tether run that the signal test interrupts: RK4 (fixed steps, so a shorter
/// run takes the same steps), 60 s simulated, many seconds of wall time.
fn long_run_args(t_end: &str, out: &Path) -> Vec<String> {
    single_tether_rk4_args("ancf", t_end, out)
}

/// `tether simulate` of the paper's single tether by `model`, RK4, to `t_end`, into `out`.
fn single_tether_rk4_args(model: &str, t_end: &str, out: &Path) -> Vec<String> {
    [
        "simulate",
        "models/paper-single-tether.toml",
        "--model",
        model,
        "--integrator",
        "rk4",
        "--t-end",
        t_end,
        "--out",
        out.to_str().unwrap(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// Starts the long run, waits until its CSV holds 50 rows, sends `signal`, and returns the
/// exit status and stderr.
fn interrupt(signal: libc::c_int, out: &Path) -> (i32, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_tether"))
        .args(long_run_args("60", out))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the tether binary starts");
    let csv = out.join("trajectory.csv");
    // Not a timing assertion: a guard against waiting forever if no row ever comes.
    let guard = Instant::now() + Duration::from_secs(300);
    loop {
        let rows = std::fs::read_to_string(&csv).map_or(0, |t| t.lines().count());
        if rows > 50 {
            break;
        }
        if Instant::now() > guard || child.try_wait().unwrap().is_some() {
            let _ = child.kill();
            panic!("the run wrote {rows} lines and did not get further");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // SAFETY: kill(2) on the pid of a child this test started and has not yet waited for.
    let sent = unsafe { libc::kill(child.id() as libc::pid_t, signal) };
    assert_eq!(sent, 0, "kill failed");
    let out = child.wait_with_output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn sigterm_and_sigint_stop_the_run_with_a_valid_partial_csv_that_matches_a_full_run() {
    let root = fresh_dir("signals");
    let mut partial = Vec::new();
    for (signal, name, code) in [
        (libc::SIGTERM, "SIGTERM", 143),
        (libc::SIGINT, "SIGINT", 130),
    ] {
        let out = root.join(name);
        let (status, stderr) = interrupt(signal, &out);
        assert_eq!(status, code, "{name}: {stderr}");
        let lines: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error:")).collect();
        assert_eq!(lines.len(), 1, "{stderr}");
        assert!(
            lines[0].starts_with(&format!("error: interrupted by {name} at t = ")),
            "{stderr}"
        );
        let s = summary(&out);
        assert_eq!(s["status"], "interrupted", "{s}");
        assert_eq!(s["error"], format!("interrupted by {name}"));
        let reached = s["statistics"]["t_reached"].as_f64().unwrap();
        let (header, rows) = valid_rows(&out.join("trajectory.csv"));
        let last_t = last_time(&rows);
        // Stopped at the end of a step, after that step's samples.
        assert!(
            reached >= last_t && reached < last_t + 0.01 && reached < 60.0,
            "t_reached {reached}, last sample {last_t}"
        );
        assert!(s["statistics"]["steps"].as_u64().unwrap() > 0);
        partial.push((header, rows, last_t));
    }
    // The same run to just past the later stop: its rows over the common span are the same
    // bytes (its last row, at its own t_end, is left out).
    let t_end = partial.iter().map(|p| p.2).fold(0.0, f64::max) + 0.05;
    let full_out = root.join("full");
    let args = long_run_args(&format!("{t_end}"), &full_out);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, _, stderr) = tether(&args);
    assert_eq!(code, 0, "{stderr}");
    let (full_header, full_rows) = valid_rows(&full_out.join("trajectory.csv"));
    for (header, rows, _) in &partial {
        assert_eq!(header, &full_header);
        assert!(rows.len() < full_rows.len());
        for (i, (a, b)) in rows.iter().zip(&full_rows).enumerate() {
            assert_eq!(a, b, "row {i} differs from the full run's");
        }
    }
}

#[test]
fn an_unwritable_out_fails_at_once_in_one_line_and_solves_nothing() {
    let root = fresh_dir("unwritable");
    let file = root.join("a-file");
    std::fs::File::create(&file)
        .unwrap()
        .write_all(b"not a folder")
        .unwrap();
    for out in [file.join("sub"), file.clone()] {
        let (code, stdout, stderr) = tether(&[
            "simulate",
            "models/paper-single-tether.toml",
            "--out",
            out.to_str().unwrap(),
        ]);
        let line = one_error_line(code, &stderr);
        assert!(
            line.starts_with(&format!("error: cannot write {}: ", out.display())),
            "{line}"
        );
        assert!(stdout.is_empty(), "nothing is solved or reported: {stdout}");
    }
    // A scenario name that is not a folder name: the default out/<name> is refused.
    let dotdot = edited_scenario(
        &root,
        "paper-single-tether.toml",
        "name = \"paper-single-tether\"",
        "name = \"..\"",
    );
    let run = Command::new(env!("CARGO_BIN_EXE_tether"))
        .args(["simulate", dotdot.to_str().unwrap()])
        .current_dir(&root)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    let line = one_error_line(run.status.code().unwrap_or(-1), &stderr);
    // Refused by the scenario's validation (the output layer refuses it too, for library
    // callers that name the folder themselves).
    assert!(
        line.contains("field `name`") && line.contains("only dots"),
        "{line}"
    );
    assert!(!root.join("out").exists());
    let written: Vec<_> = walk(&root)
        .into_iter()
        .filter(|p| p.file_name().is_some_and(|n| n == "trajectory.csv"))
        .collect();
    assert!(written.is_empty(), "{written:?}");
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            out.extend(walk(&path));
        }
        out.push(path);
    }
    out
}

#[test]
fn a_run_stopped_by_max_steps_leaves_a_valid_partial_csv_and_a_failed_summary() {
    let root = fresh_dir("max-steps");
    let file = edited_scenario(
        &root,
        "paper-single-tether.toml",
        "max_steps = 1000000",
        "max_steps = 300",
    );
    for integrator in ["rk4", "bdf"] {
        let out = root.join(integrator);
        let (code, _, stderr) = tether(&[
            "simulate",
            file.to_str().unwrap(),
            "--model",
            "ancf",
            "--integrator",
            integrator,
            "--out",
            out.to_str().unwrap(),
        ]);
        let line = one_error_line(code, &stderr);
        assert!(
            line.contains("reached the maximum number of steps (300)"),
            "{line}"
        );
        let s = summary(&out);
        assert_eq!(s["status"], "failed");
        assert!(s["error"]
            .as_str()
            .unwrap()
            .contains("reached the maximum number of steps (300)"));
        assert_eq!(s["statistics"]["steps"], 300);
        let reached = s["statistics"]["t_reached"].as_f64().unwrap();
        let (_, rows) = valid_rows(&out.join("trajectory.csv"));
        assert!(!rows.is_empty(), "{integrator}: the t = 0 row at least");
        let last_t = last_time(&rows);
        assert!(
            reached >= last_t && reached < 5.0,
            "{integrator}: t_reached {reached}, last sample {last_t}"
        );
    }
}

#[test]
fn the_streamed_csv_is_byte_identical_to_the_in_memory_trajectory_written_at_the_end() {
    // Sub-tether configuration (four more columns), 2 s at 10 ms: 201 rows, ~90 kB, so the
    // file is written in more than one piece.
    let root = fresh_dir("bytes");
    let out = root.join("run");
    let (code, _, stderr) = sub_tether_lumped_rk4("2", &out);
    assert_eq!(code, 0, "{stderr}");
    let streamed = std::fs::read(out.join("trajectory.csv")).unwrap();
    assert!(streamed.len() > FLUSH_BYTES);
    let config = load_with(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("models/paper-sub-tether.toml"),
        &Overrides {
            model: Some("lumped-mass".into()),
            integrator: Some("rk4".into()),
            t_end: Some(2.0),
            ..Overrides::default()
        },
    )
    .unwrap();
    let solution = solve_dae(&config, &SolveOptions::from_config(&config)).unwrap();
    assert_eq!(solution.trajectory.records.len(), 201);
    let library = root.join("library.csv");
    write_csv(&library, &solution.trajectory.records).unwrap();
    assert!(
        std::fs::read(&library).unwrap() == streamed,
        "the streamed trajectory.csv differs from the in-memory trajectory's"
    );
    // The format itself (as before streaming, checked byte for byte against the previous
    // writer when streaming came in): `{:.12e}`, commas, `\n`.
    let text = String::from_utf8(streamed).unwrap();
    let r = &solution.trajectory.records[1];
    let row = text.lines().nth(2).unwrap();
    assert!(row.starts_with(&format!("{:.12e},{:.12e},", r.t, r.target_position[0])));
    // The last columns: quaternion_norm_error, axial_force_chaser, orbit_potential_energy,
    // deployed_length, reel_rate, reel_power, commanded_tension (NaN: no controller),
    // target_angular_momentum, control_force, control_torque.
    assert_eq!(r.commanded_tension, None);
    assert!(row.ends_with(&format!(
        ",{:.12e},{:.12e},{:.12e},{:.12e},{:.12e},{:.12e},NaN,{:.12e},{:.12e},{:.12e}",
        r.quaternion_norm_error,
        r.axial_force_chaser,
        r.orbit_potential_energy,
        r.deployed_length,
        r.reel_rate,
        r.reel_power,
        r.target_angular_momentum,
        r.control_force,
        r.control_torque
    )));
}

// ---------------------------------------------------------------------------------------------
// Hostile input: rejected before solving with one line, nothing written.

/// A shipped model's text.
fn model_text(model: &str) -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("models")
            .join(model),
    )
    .unwrap()
}

/// A shipped model's text with `from` (which must occur in it) replaced once by `to`.
fn model_with(model: &str, from: &str, to: &str) -> String {
    let text = model_text(model);
    assert!(
        text.contains(from),
        "{model} no longer contains {from:?}; update this test"
    );
    text.replacen(from, to, 1)
}

/// Runs `tether simulate case.toml ARGS` in a fresh directory holding only `case.toml` (the
/// given text) and no `--out`, so that the default folder `out/<name>` would be made there.
/// Returns the status, stderr and the directory's entries afterwards.
fn simulate_alone(label: &str, text: &str, args: &[&str]) -> (i32, String, Vec<String>) {
    let dir = temp_dir(&format!("hostile-{label}"));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("case.toml"), text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_tether"))
        .arg("simulate")
        .arg("case.toml")
        .args(args)
        .current_dir(&dir)
        .output()
        .expect("the tether binary runs");
    let mut entries: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    entries.sort();
    let _ = std::fs::remove_dir_all(&dir);
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        entries,
    )
}

#[test]
fn hostile_scenarios_fail_in_one_line_naming_the_field_and_write_nothing() {
    let single = "paper-single-tether.toml";
    let sub = "paper-sub-tether.toml";
    let cases: Vec<(&str, String, Vec<&str>, &str, &str)> = vec![
        // (label, scenario text, flags, field, reason)
        (
            "long-position",
            model_with(single, "position = [2.76, 0.0, 0.0]", "position = [2.76, 0, 0, 9.9]"),
            vec![],
            "target.position",
            "expected 3 entries, got 4",
        ),
        (
            "five-quaternion",
            model_with(single, "orientation = [1.0, 0.0, 0.0, 0.0]", "orientation = [1.0, 0.0, 0.0, 0.0, 0.0]"),
            vec![],
            "chaser.orientation",
            "expected 4 entries, got 5",
        ),
        (
            "inertia-3x4",
            model_with(single, "cube_edge = 0.6", "cube_edge = 0.6\ninertia = [[0.6, 0, 0], [0, 0.6, 0], [0, 0, 0.6, 0]]"),
            vec![],
            "chaser.inertia",
            "row 3: expected 3 entries, got 4",
        ),
        (
            "five-anchors",
            model_with(sub, "sub_tether_length = 0.4123", "sub_tether_length = 0.4123\nanchors = [[-0.2, 0.2, 0.2], [-0.2, -0.2, 0.2], [-0.2, -0.2, -0.2], [-0.2, 0.2, -0.2], [-0.2, 0.0, 0.0]]"),
            vec![],
            "configuration.anchors",
            "expected 4 rows of 3 entries, got 5",
        ),
        (
            "name-dotdot",
            model_with(single, "name = \"paper-single-tether\"", "name = \"..\""),
            vec![],
            "name",
            "is only dots",
        ),
        (
            "name-separator",
            model_with(single, "name = \"paper-single-tether\"", "name = \"../escape\""),
            vec![],
            "name",
            "contains a path separator",
        ),
        (
            "mass-1e308",
            model_with(single, "mass = 3.5", "mass = 1e308"),
            vec![],
            "target.mass",
            "must be in [1e-6, 1e15] (kg)",
        ),
        (
            "length-1e308",
            model_with(single, "length = 2.25", "length = 1e308"),
            vec![],
            "tether.length",
            "must be in [1e-6, 1e9] (m)",
        ),
        (
            "velocity-1e308",
            model_with(single, "velocity = [0.0, 0.0, 0.0]", "velocity = [1e308, 0.0, 0.0]"),
            vec![],
            "chaser.velocity",
            "must be below the speed of light",
        ),
        (
            "diameter-1e200",
            model_with(single, "diameter = 0.005", "diameter = 1e200"),
            vec![],
            "tether.diameter",
            "must be in [1e-6, 10] (m)",
        ),
        (
            "interval-1e-300",
            model_with(single, "interval = 0.01", "interval = 1e-300"),
            vec![],
            "output.interval",
            "output samples: at most 1e7",
        ),
        (
            "interval-5e-324",
            model_with(single, "interval = 0.01", "interval = 5e-324"),
            vec![],
            "output.interval",
            "output samples: at most 1e7",
        ),
        (
            "interval-1e-308",
            model_with(single, "interval = 0.01", "interval = 1e-308"),
            vec![],
            "output.interval",
            "output samples: at most 1e7",
        ),
        (
            "interval-1e-9",
            model_with(single, "interval = 0.01", "interval = 1e-9"),
            vec![],
            "output.interval",
            "gives 5000000001 output samples: at most 1e7",
        ),
        (
            "t-end-1e9",
            model_text(single),
            vec!["--t-end", "1e9"],
            "solver.t_end (--t-end)",
            "gives 100000000001 output samples: at most 1e7",
        ),
        (
            "elements",
            model_text(single),
            vec!["--ancf-elements", "100001"],
            "model.ancf_elements (--ancf-elements)",
            "must be in 1..=100000 (the limit per tether",
        ),
    ];
    for (label, text, args, field, reason) in cases {
        let (code, stderr, entries) = simulate_alone(label, &text, &args);
        assert_eq!(code, 1, "{label}: {stderr}");
        let lines: Vec<&str> = stderr.lines().collect();
        assert_eq!(lines.len(), 1, "{label}: one line expected, got {stderr}");
        assert!(
            lines[0].starts_with("error: case.toml")
                && lines[0].contains(&format!("field `{field}`"))
                && lines[0].contains(reason),
            "{label}: {stderr}"
        );
        assert_eq!(entries, ["case.toml"], "{label}: nothing may be written");
    }
}

#[test]
fn malformed_flags_are_usage_errors_and_write_nothing() {
    let text = model_text("paper-single-tether.toml");
    // (label, flags, what clap's first line says)
    for (label, args, flag) in [
        ("t-end-text", vec!["--t-end", "1e9x"], "--t-end"),
        (
            "negative-count",
            vec!["--lumped-points", "-1"],
            "invalid value '-1'",
        ),
        ("unknown-flag", vec!["--interval", "1e-300"], "--interval"),
    ] {
        let (code, stderr, entries) = simulate_alone(label, &text, &args);
        assert_eq!(code, 2, "{label}: {stderr}");
        assert!(
            stderr.starts_with("error: ") && stderr.lines().next().unwrap().contains(flag),
            "{label}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{label}: {stderr}");
        assert_eq!(entries, ["case.toml"], "{label}: nothing may be written");
    }
}

/// `--initial-state`: a run restarted from another's `final_state.json` samples from the
/// file's time on (first row t = 0.2 s, the file's `t`, to 1e-12) and ends at t_end; a file
/// of another model is one line naming the file and `model`, exit 1.
#[test]
fn simulate_restarts_from_a_final_state_and_refuses_one_that_does_not_fit() {
    let first = temp_dir("restart-first");
    let (code, stdout, stderr) = sub_tether_lumped_rk4("0.2", &first);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let state_path = first.join("final_state.json");
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&state_path).unwrap()).unwrap();
    assert_eq!(state["t"].as_f64(), Some(0.2));
    assert_eq!(state["model"], "lumped-mass");
    let second = temp_dir("restart-second");
    let state_arg = state_path.to_str().unwrap();
    let restart = ["--initial-state", state_arg];
    let (code, stdout, stderr) = sub_tether_rk4("lumped-mass", "0.3", &second, &restart);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let csv = std::fs::read_to_string(second.join("trajectory.csv")).unwrap();
    let t: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert!((t[0] - 0.2).abs() < 1e-12, "{}", t[0]);
    assert!((t[t.len() - 1] - 0.3).abs() < 1e-12, "{}", t[t.len() - 1]);
    assert_eq!(t.len(), 11, "0.2, 0.21, …, 0.3");
    let (code, _, stderr) = sub_tether_rk4("ancf", "0.3", &second, &restart);
    assert_eq!(code, 1, "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains(state_arg) && stderr.contains(": model: "),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&first);
    let _ = std::fs::remove_dir_all(&second);
}

// Outputs that fail in the middle of a run: the run stops, `summary.json` (status `failed`)
// and the one line on stderr give the file and the system's reason, and what was written
// before the failure stays valid.

/// `tether simulate` of the paper's single tether (dumbbell, RK4) to `t_end` with `extra`
/// arguments, in a child whose files may grow to `file_limit` bytes at most (RLIMIT_FSIZE,
/// with SIGXFSZ ignored, so that a write past it fails with EFBIG as on a full disk).
fn simulate_limited(out: &Path, t_end: &str, file_limit: u64, extra: &[&str]) -> (i32, String) {
    use std::os::unix::process::CommandExt as _;
    let mut command = Command::new(env!("CARGO_BIN_EXE_tether"));
    command
        .args(single_tether_rk4_args("dumbbell", t_end, out))
        .args(extra)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    // SAFETY: between fork and exec the closure calls only setrlimit(2) and signal(2), which
    // are async-signal-safe, and allocates nothing.
    unsafe {
        command.pre_exec(move || {
            let limit = libc::rlimit {
                rlim_cur: file_limit as libc::rlim_t,
                rlim_max: file_limit as libc::rlim_t,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &limit) != 0
                || libc::signal(libc::SIGXFSZ, libc::SIG_IGN) == libc::SIG_ERR
            {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let run = command.output().expect("the tether binary starts");
    (
        run.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&run.stderr).into_owned(),
    )
}

/// Asserts that the run in `out` failed writing `file` for the system's `reason`: one line
/// `error: cannot write FILE: REASON` on stderr, and the same line (without `error: `) as
/// the error of `summary.json`, status `failed`. Returns the summary.
fn failed_writing(
    out: &Path,
    code: i32,
    stderr: &str,
    file: &Path,
    reason: &str,
) -> serde_json::Value {
    let expected = format!("cannot write {}: {reason}", file.display());
    assert_eq!(one_error_line(code, stderr), format!("error: {expected}"));
    let s = summary(out);
    assert_eq!(s["status"], "failed");
    assert_eq!(s["error"], expected.as_str());
    s
}

#[test]
fn a_trajectory_that_cannot_grow_mid_run_fails_naming_the_file_and_keeps_whole_rows() {
    let out = fresh_dir("file-limit");
    // 40 s at 10 ms: 4,001 rows of about 590 bytes, far beyond the 200 kB the file may hold.
    let (code, stderr) = simulate_limited(&out, "40", 200_000, &[]);
    let csv = out.join("trajectory.csv");
    let s = failed_writing(&out, code, &stderr, &csv, "File too large (os error 27)");
    // The rows handed over before the failure are whole: the cut one is taken back.
    let (_, rows) = valid_rows(&csv);
    assert!(rows.len() > 100, "{} rows", rows.len());
    let reached = s["statistics"]["t_reached"].as_f64().unwrap();
    assert!(last_time(&rows) <= reached && reached < 40.0, "{reached}");
}

#[test]
fn a_vtk_file_that_cannot_be_written_mid_run_fails_with_its_path_and_reason_in_the_summary() {
    let out = fresh_dir("vtk-mid-run");
    // The sixth sample's tether file cannot be created: a folder has its name.
    let blocked = out.join("vtk").join("sample_000005_tether.vtp");
    std::fs::create_dir_all(&blocked).unwrap();
    let (code, stderr) = simulate_limited(&out, "1", u64::MAX, &["--vtk"]);
    failed_writing(
        &out,
        code,
        &stderr,
        &blocked,
        "Is a directory (os error 21)",
    );
    // Samples 0 to 4 were written, in trajectory.csv and as VTK files, and the run went no
    // further.
    let (_, rows) = valid_rows(&out.join("trajectory.csv"));
    assert_eq!(rows.len(), 5);
    assert!(out.join("vtk").join("sample_000004_bodies.vtp").is_file());
}
