//! The `tether` binary: `modes` and `convergence` reproduce the paper's Tables 4–5 through the
//! command line, and bad input gives one line on stderr and a non-zero status, never a panic.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn tether(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tether"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("the tether binary runs")
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("cli");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A printed table of validation/paper-tables.toml: decimals and the columns by name.
fn printed(name: &str) -> (i32, toml::Table) {
    let text = std::fs::read_to_string(root().join("validation/paper-tables.toml")).unwrap();
    let doc: toml::Table = toml::from_str(&text).unwrap();
    let t = doc[name].as_table().unwrap().clone();
    (t["decimals"].as_integer().unwrap() as i32, t)
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

/// Runs `modes --json` with the table's discretisation and checks every printed value of
/// `table` against the JSON case `case`, within two units of the last printed digit
/// (validation/paper-tables.toml gives the printed precision).
fn reproduces(table: &str, case: &str) {
    let (decimals, t) = printed(table);
    let lumped = t["lumped_points"].as_integer().unwrap().to_string();
    let ancf = t["ancf_elements"].as_integer().unwrap().to_string();
    let out = tether(&[
        "modes",
        "models/paper-single-tether.toml",
        "--json",
        "--lumped-points",
        &lumped,
        "--ancf-elements",
        &ancf,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is JSON");
    let obj = json.as_object().unwrap();
    let mut keys: Vec<&str> = obj.keys().map(String::as_str).collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        [
            "ancf_elements",
            "damping_ea",
            "lumped_points",
            "system",
            "system_damping_ratios",
            "tether"
        ]
    );
    assert_eq!(json["lumped_points"].as_u64().unwrap().to_string(), lumped);
    assert_eq!(json["ancf_elements"].as_u64().unwrap().to_string(), ancf);
    for c in ["tether", "system"] {
        let mut k: Vec<&str> = json[c]
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        k.sort_unstable();
        assert_eq!(
            k,
            [
                "analytical_exact",
                "analytical_simplified",
                "ancf",
                "dumbbell",
                "lumped_mass"
            ]
        );
        let exact = floats(&json[c]["analytical_exact"]);
        assert!(exact.windows(2).all(|w| w[0] < w[1]), "lowest first");
    }
    let analytical_key = match t["analytical_equation"].as_str().unwrap() {
        "27" => "analytical_simplified",
        _ => "analytical_exact",
    };
    let tolerance = 2.0 * 10f64.powi(-decimals);
    for (column, key) in [
        ("analytical", analytical_key),
        ("dumbbell", "dumbbell"),
        ("lumped_mass", "lumped_mass"),
        ("ancf", "ancf"),
    ] {
        let ours = floats(&json[case][key]);
        let paper: Vec<f64> = t[column]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_float().unwrap())
            .collect();
        for (k, (p, o)) in paper.iter().zip(&ours).enumerate() {
            assert!(
                (p - o).abs() <= tolerance,
                "{table} {column} mode {}: paper {p}, ours {o}",
                k + 1
            );
        }
        assert!(ours.len() >= paper.len());
    }
}

#[test]
fn modes_json_reproduces_table4() {
    reproduces("table4", "tether");
}

#[test]
fn modes_json_reproduces_table5() {
    reproduces("table5", "system");
}

#[test]
fn modes_table_is_readable() {
    // Default discretisation of the scenario file (10 points, 7 elements). Expected values:
    // validation/NOTES.md, "Modal reference values" (Eq. 26 1.9482, ANCF alone 71.5945, lumped
    // N = 10 with tips 1.9481 / 74.5740, ANCF 7 with tips 1.94816; ±1 unit of the last digit
    // given there) and Table 5 (Eq. 27 1.947,
    // dumbbell 1.949; ±2 units of the printed digit).
    let out = tether(&["modes", "models/paper-single-tether.toml"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for needle in [
        "Main tether alone",
        "Tethered system",
        "analytical",
        "simplified",
        "dumbbell",
        "lumped mass",
        "ANCF",
    ] {
        assert!(text.contains(needle), "missing {needle:?} in\n{text}");
    }
    // Mode rows: "k  exact  simplified  dumbbell  lumped  ANCF", "-" for a missing mode.
    let rows: Vec<Vec<Option<f64>>> = text
        .lines()
        .filter(|l| l.trim_start().starts_with(|c: char| c.is_ascii_digit()))
        .map(|l| {
            l.split_whitespace()
                .skip(1)
                .map(|c| c.parse().ok())
                .collect()
        })
        .collect();
    assert_eq!(
        rows.len(),
        15,
        "five modes per case and the system modes' damping ratios:\n{text}"
    );
    // ζ₁ = ηA·ω₁/(2EA) with ηA = c·L = 0.225 N·s, EA = 874.93 N, ω₁ = 2π·1.948162 rad/s (Eq. 26).
    let ea = 4.456e7 * std::f64::consts::PI * 0.005f64.powi(2) / 4.0;
    let zeta = 0.225 * 2.0 * std::f64::consts::PI * 1.948162 / (2.0 * ea);
    assert!(
        rows[10][0].is_some_and(|z| (z / zeta - 1.0).abs() < 1e-6),
        "{zeta}\n{text}"
    );
    assert!(rows.iter().all(|r| r.len() == 5), "{text}");
    let near = |v: Option<f64>, e: f64, tol: f64| v.is_some_and(|v| (v - e).abs() <= tol);
    assert!(near(rows[0][4], 71.5945, 1e-4), "{text}");
    assert_eq!(rows[1][2], None, "the dumbbell has one mode:\n{text}");
    let system = &rows[5];
    assert!(near(system[0], 1.9482, 1e-4), "{text}");
    assert!(near(system[1], 1.947, 2e-3), "{text}");
    assert!(near(system[2], 1.949, 2e-3), "{text}");
    assert!(near(system[3], 1.9481, 1e-4), "{text}");
    assert!(near(system[4], 1.94816, 1e-5), "{text}");
    assert!(near(rows[6][3], 74.5740, 1e-4), "{text}");
}

#[test]
fn convergence_writes_csv_and_figures() {
    let dir = scratch("convergence");
    let _ = std::fs::remove_dir_all(&dir);
    let out = tether(&[
        "convergence",
        "models/paper-single-tether.toml",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "convergence.csv",
        "fig16-lumped-mass-convergence.png",
        "fig17-ancf-convergence.png",
    ] {
        assert!(dir.join(f).is_file(), "{f} written");
    }
    // The CSV holds Table 5's 10-point lumped frequency 74.5740 Hz (validation/NOTES.md, "Modal reference values", ±1e-4).
    let csv = std::fs::read_to_string(dir.join("convergence.csv")).unwrap();
    let row = csv
        .lines()
        .find(|l| l.starts_with("lumped-mass,system,10,2,"))
        .expect("row present");
    let f: f64 = row.split(',').nth(4).unwrap().parse().unwrap();
    assert!((f - 74.5740).abs() < 1e-4, "{row}");
}

/// A failure: non-zero status, exactly one line on stderr starting with "error:" and
/// containing every `needle`, and no panic.
fn fails_cleanly(args: &[&str], status: i32, needles: &[&str]) {
    let out = tether(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(status), "{args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    if status == 1 {
        let lines: Vec<&str> = stderr.lines().collect();
        assert_eq!(lines.len(), 1, "{args:?}: one line expected, got {stderr}");
        assert!(lines[0].starts_with("error: "), "{stderr}");
    }
    for n in needles {
        assert!(stderr.contains(n), "{args:?}: {n:?} not in {stderr}");
    }
}

#[test]
fn bad_inputs_fail_with_one_line() {
    fails_cleanly(
        &["modes", "models/does-not-exist.toml"],
        1,
        &["models/does-not-exist.toml"],
    );

    let malformed = scratch("malformed.toml");
    std::fs::write(&malformed, "[chaser\nmass = 10\n").unwrap();
    fails_cleanly(
        &["modes", malformed.to_str().unwrap()],
        1,
        &["malformed.toml"],
    );

    let text = std::fs::read_to_string(root().join("models/paper-single-tether.toml")).unwrap();
    let unphysical = scratch("negative-mass.toml");
    std::fs::write(&unphysical, text.replace("mass = 3.5", "mass = -3.5")).unwrap();
    fails_cleanly(
        &["modes", unphysical.to_str().unwrap()],
        1,
        &["negative-mass.toml", "target.mass"],
    );
    let zero_modulus = scratch("zero-modulus.toml");
    std::fs::write(
        &zero_modulus,
        text.replace("youngs_modulus = 4.456e7", "youngs_modulus = 0.0"),
    )
    .unwrap();
    fails_cleanly(
        &[
            "convergence",
            zero_modulus.to_str().unwrap(),
            "--out",
            "unused",
        ],
        1,
        &["zero-modulus.toml", "tether.youngs_modulus"],
    );

    fails_cleanly(
        &[
            "modes",
            "models/paper-single-tether.toml",
            "--lumped-points",
            "0",
        ],
        1,
        &["paper-single-tether.toml", "lumped_points"],
    );
    fails_cleanly(
        &[
            "modes",
            "models/paper-single-tether.toml",
            "--ancf-elements",
            "0",
        ],
        1,
        &["ancf_elements"],
    );
    // Counts the scenario layer accepts but the dense eigensolver cannot hold.
    fails_cleanly(
        &[
            "modes",
            "models/paper-single-tether.toml",
            "--lumped-points",
            "100000",
        ],
        1,
        &["modal analysis", "limit"],
    );
    // Usage errors are clap's: status 2.
    fails_cleanly(&["modes"], 2, &["SCENARIO"]);
    fails_cleanly(
        &[
            "modes",
            "models/paper-single-tether.toml",
            "--lumped-points",
            "-3",
        ],
        2,
        &[],
    );
    fails_cleanly(
        &["convergence", "models/paper-single-tether.toml"],
        2,
        &["--out"],
    );
    // A literal no double holds is named as written, not as the 0 or ∞ it parses to (before:
    // "field `solver.rtol (--rtol)` = 0: must be in (0, 1)").
    fails_cleanly(
        &[
            "simulate",
            "models/paper-single-tether.toml",
            "--rtol",
            "1e-400",
        ],
        2,
        &["'1e-400' for '--rtol", "would be read as 0"],
    );
    fails_cleanly(
        &[
            "simulate",
            "models/paper-single-tether.toml",
            "--t-end",
            "1e999",
        ],
        2,
        &["'1e999' for '--t-end", "above the largest number"],
    );
}

#[test]
fn unwritable_output_directory_fails_with_one_line() {
    // --out below a regular file cannot be created.
    let file = scratch("not-a-directory");
    std::fs::write(&file, "x").unwrap();
    let out_dir = file.join("sub");
    fails_cleanly(
        &[
            "convergence",
            "models/paper-single-tether.toml",
            "--out",
            out_dir.to_str().unwrap(),
        ],
        1,
        &["not-a-directory"],
    );
}
