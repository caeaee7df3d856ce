//! `tether sweep` and `tether simulate --vtk` end to end: exit status, one-line stderr, the
//! files written and what they hold.

mod common;
use common::tether;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

fn temp_dir(name: &str) -> PathBuf {
    let d = common::temp_path("sweep", name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A spec in `dir` over the paper's dumbbell, 0.02 s, with `max_steps` per case.
fn spec(dir: &Path, max_steps: &[usize]) -> PathBuf {
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/paper-single-tether.toml");
    let steps: Vec<String> = max_steps.iter().map(|s| s.to_string()).collect();
    let rates: Vec<String> = (0..max_steps.len())
        .map(|i| format!("{:?}", 0.1 + 0.01 * i as f64))
        .collect();
    let text = format!(
        "base = {:?}\nname = \"cli\"\ncombine = \"zip\"\nreport_times = [0.02]\n[set]\nmodel.kind = \"dumbbell\"\nsolver.t_end = 0.02\n[[parameter]]\nkey = \"target.angular_velocity[2]\"\nname = \"omega0\"\nvalues = [{}]\n[[parameter]]\nkey = \"solver.max_steps\"\nvalues = [{}]\n",
        base.to_str().unwrap(),
        rates.join(", "),
        steps.join(", ")
    );
    let path = dir.join("spec.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn sweep_writes_its_table_audit_and_timing_deterministically() {
    let dir = temp_dir("ok");
    let spec = spec(&dir, &[100_000; 6]);
    let (out1, out2) = (dir.join("a"), dir.join("b"));
    let (code, stdout, stderr) = tether(&[
        "sweep",
        spec.to_str().unwrap(),
        "--out",
        out1.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("cli: 6 cases (6 completed, 0 failed)"),
        "{stdout}"
    );
    let (code, _, stderr) = tether(&[
        "sweep",
        spec.to_str().unwrap(),
        "--out",
        out2.to_str().unwrap(),
        "--jobs",
        "1",
        "--keep-runs",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let a = std::fs::read(out1.join("sweep.csv")).unwrap();
    assert_eq!(
        a,
        std::fs::read(out2.join("sweep.csv")).unwrap(),
        "two runs differ"
    );
    let text = String::from_utf8(a).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 7);
    assert!(
        lines[0].starts_with("case,omega0,solver.max_steps,target_w_at_0.02,peak_tension,"),
        "{}",
        lines[0]
    );
    assert!(
        lines[1].starts_with("0,0.1,100000,") && lines[1].ends_with(",completed"),
        "{}",
        lines[1]
    );
    let audit: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out1.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(audit["cases"].as_array().unwrap().len(), 6);
    assert_eq!(
        audit["cases"][2]["values"][0][1],
        format!("{:?}", 0.1 + 0.01 * 2.0)
    );
    assert_eq!(
        std::fs::read_to_string(out1.join("timing.csv"))
            .unwrap()
            .lines()
            .count(),
        7
    );
    // --keep-runs: each case's run folder, as `tether simulate` writes it.
    let kept = std::fs::read_to_string(out2.join("runs/case_000003/trajectory.csv")).unwrap();
    assert_eq!(kept.lines().count(), 1 + 3, "samples at 0, 0.01, 0.02 s");
    assert!(out2.join("runs/case_000003/summary.json").exists());
}

#[test]
fn a_failing_case_is_kept_and_reported_in_one_line_with_status_1() {
    let dir = temp_dir("fail");
    let spec = spec(&dir, &[100_000, 3, 100_000]);
    let out = dir.join("out");
    let (code, _, stderr) = tether(&[
        "sweep",
        spec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 1);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.starts_with("error: 1 of 3 cases failed"), "{stderr}");
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let status: Vec<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.rsplit(',').next().unwrap())
        .collect();
    assert_eq!(status[0], "completed");
    assert_eq!(status[2], "completed");
    assert!(csv.lines().nth(2).unwrap().contains("failed: "), "{csv}");
}

#[test]
fn spec_errors_are_one_line_with_status_1() {
    let dir = temp_dir("bad");
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        "base = \"../nowhere.toml\"\n[[parameter]]\nkey = \"target.mass\"\nvalues = [1.0]\n",
    )
    .unwrap();
    let (code, _, stderr) = tether(&["sweep", bad.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("bad.toml: field `base` = \"../nowhere.toml\": cannot read"),
        "{stderr}"
    );
    let spec = spec(&dir, &[100_000]);
    let text = std::fs::read_to_string(&spec)
        .unwrap()
        .replace("values = [0.1]", "values = [\"fast\"]");
    std::fs::write(&spec, text).unwrap();
    let (code, _, stderr) = tether(&[
        "sweep",
        spec.to_str().unwrap(),
        "--out",
        dir.join("o").to_str().unwrap(),
    ]);
    assert_eq!(code, 1);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("case 0 (target.angular_velocity[2] = \"fast\""),
        "{stderr}"
    );
    assert!(
        !dir.join("o").exists(),
        "nothing is written before every case is valid"
    );
}

/// The numbers of DataArray `name` in a VTK XML file.
fn data_array(text: &str, name: &str) -> Vec<f64> {
    let at = text
        .find(&format!("Name=\"{name}\""))
        .unwrap_or_else(|| panic!("no {name}"));
    let body = &text[at..];
    let body = &body[body.find('>').unwrap() + 1..body.find("</DataArray>").unwrap()];
    body.split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect()
}

fn attribute(tag: &str, name: &str) -> String {
    let at = tag.find(&format!("{name}=\"")).unwrap() + name.len() + 2;
    tag[at..at + tag[at..].find('"').unwrap()].to_string()
}

#[test]
fn simulate_vtk_files_parse_back_to_the_trajectory() {
    for (model, points) in [("dumbbell", 2), ("lumped-mass", 12), ("ancf", 7 * 4 + 1)] {
        let dir = temp_dir(&format!("vtk-{model}"));
        let (code, stdout, stderr) = tether(&[
            "simulate",
            "models/paper-single-tether.toml",
            "--model",
            model,
            "--integrator",
            "rk4",
            "--t-end",
            "0.05",
            "--out",
            dir.to_str().unwrap(),
            "--vtk",
        ]);
        assert_eq!(code, 0, "{stderr}");
        assert!(stdout.contains("vtk/run.pvd"), "{stdout}");
        let csv = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
        let rows: Vec<Vec<f64>> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
            .collect();
        let pvd = std::fs::read_to_string(dir.join("vtk/run.pvd")).unwrap();
        assert!(pvd.trim_end().ends_with("</VTKFile>"));
        let sets: Vec<&str> = pvd.lines().filter(|l| l.contains("<DataSet")).collect();
        assert_eq!(sets.len(), 2 * rows.len());
        for (k, row) in rows.iter().enumerate() {
            let (tether_set, bodies_set) = (sets[2 * k], sets[2 * k + 1]);
            // The collection's times are the samples' times, to the printed digits.
            let t: f64 = attribute(tether_set, "timestep").parse().unwrap();
            assert_eq!(t, row[0], "{model} sample {k}");
            assert_eq!(
                attribute(bodies_set, "timestep"),
                attribute(tether_set, "timestep")
            );
            let read = |set: &str| {
                std::fs::read_to_string(dir.join("vtk").join(attribute(set, "file"))).unwrap()
            };
            let bodies = data_array(&read(bodies_set), "Points");
            let corners: Vec<Vector3<f64>> =
                bodies.chunks(3).map(Vector3::from_column_slice).collect();
            assert_eq!(corners.len(), 16);
            let centre = |b: usize| corners[8 * b..8 * b + 8].iter().sum::<Vector3<f64>>() / 8.0;
            // Box centres: trajectory.csv's positions (columns 1-3 target, 8-10 chaser).
            for (b, col) in [(1, 1), (0, 8)] {
                let c = centre(b);
                for i in 0..3 {
                    assert!(
                        (c[i] - row[col + i]).abs() <= 1e-11 * row[col + i].abs().max(1.0),
                        "{model} {k}: {c} vs {:?}",
                        &row[col..col + 3]
                    );
                }
            }
            // The tether runs from the chaser's attachment (0.3, 0, 0) to the target's
            // (-0.2, 0, 0) (body frames; axes read off the boxes' edges).
            let tether = read(tether_set);
            let p = data_array(&tether, "Points");
            assert_eq!(p.len(), 3 * points, "{model}");
            assert_eq!(data_array(&tether, "axial_force").len(), points);
            assert_eq!(data_array(&tether, "strain").len(), points);
            let attachment = |b: usize, local: [f64; 3], half: f64| {
                let c0 = corners[8 * b];
                (0..3).fold(centre(b), |acc, axis| {
                    acc + (corners[8 * b + (1 << axis)] - c0) * (local[axis] / (2.0 * half))
                })
            };
            let first = Vector3::new(p[0], p[1], p[2]);
            let last = Vector3::new(p[p.len() - 3], p[p.len() - 2], p[p.len() - 1]);
            assert!(
                (first - attachment(0, [0.3, 0.0, 0.0], 0.3)).norm() < 1e-9,
                "{model} {k}: {first}"
            );
            assert!(
                (last - attachment(1, [-0.2, 0.0, 0.0], 0.2)).norm() < 1e-9,
                "{model} {k}: {last}"
            );
        }
    }
}

#[test]
fn simulate_vtk_draws_each_sub_tether_as_its_own_polyline() {
    for model in ["dumbbell", "lumped-mass", "ancf"] {
        let dir = temp_dir(&format!("vtk-sub-{model}"));
        let (code, _, stderr) = tether(&[
            "simulate",
            "models/paper-sub-tether.toml",
            "--model",
            model,
            "--integrator",
            "rk4",
            "--t-end",
            "0.01",
            "--out",
            dir.to_str().unwrap(),
            "--vtk",
        ]);
        assert_eq!(code, 0, "{stderr}");
        let text = std::fs::read_to_string(dir.join("vtk/sample_000001_tether.vtp")).unwrap();
        assert!(
            text.contains("NumberOfLines=\"5\""),
            "{model}: main tether + 4 sub-tethers"
        );
        let forces = data_array(&text, "axial_force");
        assert!(forces.iter().all(|f| f.is_finite()), "{model}");
    }
}
