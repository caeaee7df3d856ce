//! The hostile-input corpus (issue 20): every case in tests/hostile/ is a command line that
//! must fail with one line on stderr — never a panic, an abort, a hang or a run that
//! "completes" from nonsense. A case is
//! - `NAME.toml` with `NAME.expected`: `tether simulate tests/hostile/NAME.toml`, or
//! - `NAME.args` (one command line of `tether`, or of `compare-integrators` when it starts
//!   with that name, after `#` comment lines, paths relative to the repository)
//!   with `NAME.expected`, e.g. a restart from the hostile state `NAME.json` or a sweep of the
//!   spec `NAME.spec.toml`;
//!
//! `simulate` and `sweep` run with `--out` in a scratch folder. The expected text is the first line of stderr,
//! exactly, and the exit status is 1. A `.toml` without `.expected` is a base file the cases
//! use (tests/hostile/restart-base.toml).

use std::path::{Path, PathBuf};
use std::process::Command;

fn corpus() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/hostile")
}

/// The corpus's cases: (name, arguments).
fn cases() -> Vec<(String, Vec<String>)> {
    let dir = corpus();
    let mut cases = Vec::new();
    for entry in std::fs::read_dir(&dir).expect("tests/hostile exists") {
        let path = entry.unwrap().path();
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let args: Vec<String> = match path.extension().and_then(|e| e.to_str()) {
            Some("args") => std::fs::read_to_string(&path)
                .unwrap()
                .lines()
                .filter(|l| !l.trim_start().starts_with('#'))
                .flat_map(|l| l.split_whitespace().map(String::from).collect::<Vec<_>>())
                .collect(),
            Some("toml") if dir.join(format!("{name}.expected")).exists() => {
                vec!["simulate".into(), format!("tests/hostile/{name}.toml")]
            }
            _ => continue,
        };
        cases.push((name, args));
    }
    cases.sort();
    cases
}

#[test]
fn every_hostile_case_fails_with_its_one_line_error() {
    let cases = cases();
    assert!(cases.len() >= 10, "the corpus has {} cases", cases.len());
    let scratch = std::env::temp_dir().join(format!("tether-hostile-{}", std::process::id()));
    let mut wrong = Vec::new();
    for (name, mut args) in cases {
        let expected_path = corpus().join(format!("{name}.expected"));
        let expected = std::fs::read_to_string(&expected_path)
            .unwrap_or_else(|_| panic!("{} is missing", expected_path.display()));
        let expected = expected.trim_end();
        if matches!(args.first().map(String::as_str), Some("simulate" | "sweep")) {
            args.extend(["--out".into(), scratch.join(&name).display().to_string()]);
        }
        let program = if args.first().map(String::as_str) == Some("compare-integrators") {
            args.remove(0);
            env!("CARGO_BIN_EXE_compare-integrators")
        } else {
            env!("CARGO_BIN_EXE_tether")
        };
        let out = Command::new(program)
            .args(&args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("tether runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        let first = stderr.lines().next().unwrap_or("");
        if out.status.code() != Some(1) || first != expected || stderr.contains("panicked") {
            wrong.push(format!(
                "{name}: exit {:?}, first line of stderr\n  got      {first}\n  expected {expected}",
                out.status.code()
            ));
        }
    }
    let _ = std::fs::remove_dir_all(&scratch);
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}
