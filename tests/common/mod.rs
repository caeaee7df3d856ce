//! Shared test problems: the scenario files in models/ with overrides, and a deterministic
//! random-number generator (no external crate).
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use tether_dae::config::BodyConfig;
use tether_dae::scenario::{load_with, variant, Overrides, Scenario};
use tether_dae::Config;

/// Path of a file in models/.
pub fn model_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models")
        .join(name)
}

/// A scenario from models/ with the given model and discretisation.
pub fn scenario(file: &str, model: &str, lumped_points: usize, ancf_elements: usize) -> Config {
    let ov = Overrides {
        model: Some(model.to_string()),
        lumped_points: Some(lumped_points),
        ancf_elements: Some(ancf_elements),
        ..Overrides::default()
    };
    load_with(&model_path(file), &ov).expect("shipped scenario loads")
}

/// The six model × configuration combinations of the paper, small discretisations.
pub fn six_combinations(lumped_points: usize, ancf_elements: usize) -> Vec<(String, Config)> {
    let mut out = Vec::new();
    for file in ["paper-single-tether.toml", "paper-sub-tether.toml"] {
        for model in ["dumbbell", "lumped-mass", "ancf"] {
            out.push((
                format!("{file}/{model}"),
                scenario(file, model, lumped_points, ancf_elements),
            ));
        }
    }
    out
}

/// Deterministic uniform numbers in [-1, 1) (64-bit LCG, Knuth's constants).
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// A variant of `config` through the scenario layer ([`variant`]: edited and validated again).
pub fn vary(config: &Config, edit: impl FnOnce(&mut Scenario)) -> Config {
    variant(config, edit).expect("the test's variant is a valid scenario")
}

/// A scenario vector from a nalgebra one.
pub fn arr(v: Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// Puts the whole assembly into rigid rotation at `rate` (rad/s) about the z axis through the
/// bodies' common centre of mass (each body also spins at `rate`), which keeps the tether taut
/// by centrifugal tension: a start whose motion stays smooth, for convergence-order tests.
pub fn spin_assembly(config: &Config, rate: f64) -> Config {
    let (mc, mt) = (config.chaser.mass, config.target.mass);
    let cm = (config.chaser.position * mc + config.target.position * mt) / (mc + mt);
    let w = Vector3::new(0.0, 0.0, rate);
    // Velocity, and the body-frame rate (the shipped scenarios start at the identity
    // orientation).
    let spin = |b: &BodyConfig| {
        (
            arr(w.cross(&(b.position - cm))),
            arr(b.orientation.inverse() * w),
        )
    };
    let ((vc, wc), (vt, wt)) = (spin(&config.chaser), spin(&config.target));
    vary(config, |s| {
        (s.chaser.velocity, s.chaser.angular_velocity) = (Some(vc), Some(wc));
        (s.target.velocity, s.target.angular_velocity) = (Some(vt), Some(wt));
    })
}

/// Removes all damping (Kelvin–Voigt η·A = 0).
pub fn undamped(config: &Config) -> Config {
    vary(config, |s| {
        s.tether.damping = Some(0.0);
        s.tether.damping_ratio = None;
    })
}

/// Runs the `tether` program built with the tests from the crate root: (exit status, stdout,
/// stderr).
pub fn tether(args: &[&str]) -> (i32, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_tether"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the tether binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A fresh (removed, not created) temporary path `tether-dae-<tag>-<pid>-<name>`.
pub fn temp_path(tag: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tether-dae-{tag}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The work pin's band: `got` within ±25 % of the `pinned` count (a change that doubles the work,
/// or halves it unexpectedly, falls outside).
pub fn within_work_band(got: usize, pinned: usize) -> bool {
    (got as f64) <= 1.25 * pinned as f64 && (got as f64) >= 0.75 * pinned as f64
}
