//! What a simulation writes: `trajectory.csv`, `summary.json` and the paper's three plots
//! (target centre-of-mass position, Figs. 10/13; target angular velocity, Figs. 11/14; tether
//! force, Figs. 12/15).

use std::fs;
use std::path::{Path, PathBuf};

use super::plot::{self, LinePlot, Series};
use crate::error::Error;
use crate::solve::{Record, Solution, Statistics};

/// The columns of `trajectory.csv`, in order, with units (the sub-tether columns
/// `tension_sub_1..4` follow `constraint_residual` in the sub-tether configuration).
pub const CSV_COLUMNS: [&str; 14] = [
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
];

/// Extra columns after the sub-tether tensions.
pub const CSV_EXTRA_COLUMNS: [&str; 10] = [
    "kinetic_energy",
    "elastic_energy",
    "momentum_x",
    "momentum_y",
    "momentum_z",
    "angular_momentum_x",
    "angular_momentum_y",
    "angular_momentum_z",
    "quaternion_norm_error",
    "axial_force_chaser",
];

/// Contents of `summary.json`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary<'a> {
    /// Scenario name.
    pub scenario: &'a str,
    /// "completed" or "failed".
    pub status: &'a str,
    /// The failure, when there was one.
    pub error: Option<String>,
    /// Work and accuracy statistics.
    pub statistics: &'a Statistics,
    /// Target |ω| at the first and last sample, rad/s.
    pub target_omega_start: f64,
    /// Target |ω| at the last sample, rad/s.
    pub target_omega_end: f64,
    /// Largest chaser-end tension on the solution (located between samples), N.
    pub peak_tension_chaser: f64,
    /// Smallest chaser-end tension on the solution, N.
    pub min_tension_chaser: f64,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Output {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes the trajectory as CSV.
pub fn write_csv(path: &Path, records: &[Record]) -> Result<(), Error> {
    let subs = records.first().map(|r| r.sub_tensions.len()).unwrap_or(0);
    let mut w = csv::Writer::from_path(path).map_err(|e| Error::Output {
        path: path.to_path_buf(),
        source: e.into(),
    })?;
    let mut header: Vec<String> = CSV_COLUMNS.iter().map(|s| s.to_string()).collect();
    header.extend((1..=subs).map(|i| format!("tension_sub_{i}")));
    header.extend(CSV_EXTRA_COLUMNS.iter().map(|s| s.to_string()));
    let csv_err = |e: csv::Error| Error::Output {
        path: path.to_path_buf(),
        source: e.into(),
    };
    w.write_record(&header).map_err(csv_err)?;
    for r in records {
        let mut row = vec![r.t];
        row.extend_from_slice(&r.target_position);
        row.extend_from_slice(&r.target_omega);
        row.push(r.target_omega_norm);
        row.extend_from_slice(&r.chaser_position);
        row.extend([r.tension_chaser, r.energy, r.constraint_residual]);
        row.extend_from_slice(&r.sub_tensions);
        row.extend([r.kinetic_energy, r.elastic_energy]);
        row.extend_from_slice(&r.linear_momentum);
        row.extend_from_slice(&r.angular_momentum);
        row.extend([r.quaternion_norm_error, r.axial_force_chaser]);
        w.write_record(row.iter().map(|x| format!("{x:.12e}")))
            .map_err(csv_err)?;
    }
    w.flush().map_err(io(path))
}

/// Time series of one quantity.
fn series(label: &str, records: &[Record], f: impl Fn(&Record) -> f64) -> Series {
    Series::new(label, records.iter().map(|r| (r.t, f(r))).collect())
}

/// The three figures of a run, named `<prefix>target_position.png`, … in `dir`.
pub fn write_plots(dir: &Path, title: &str, records: &[Record]) -> Result<Vec<PathBuf>, Error> {
    let mut out = Vec::new();
    let pos = [
        series("x", records, |r| r.target_position[0]),
        series("y", records, |r| r.target_position[1]),
        series("z", records, |r| r.target_position[2]),
    ];
    let omega = [
        series("ω_x (body)", records, |r| r.target_omega[0]),
        series("ω_y (body)", records, |r| r.target_omega[1]),
        series("ω_z (body)", records, |r| r.target_omega[2]),
        series("|ω|", records, |r| r.target_omega_norm),
    ];
    let mut force = vec![series("chaser end", records, |r| r.tension_chaser)];
    let subs = records.first().map(|r| r.sub_tensions.len()).unwrap_or(0);
    for i in 0..subs {
        force.push(series(&format!("sub-tether {}", i + 1), records, |r| {
            r.sub_tensions[i]
        }));
    }
    let figures: [(&str, String, &str, &[Series]); 3] = [
        (
            "target_position.png",
            format!("{title}: target centre of mass"),
            "position (m)",
            &pos,
        ),
        (
            "target_angular_velocity.png",
            format!("{title}: target angular velocity"),
            "angular velocity (rad/s)",
            &omega,
        ),
        (
            "tether_force.png",
            format!("{title}: tether force"),
            "axial force (N)",
            &force,
        ),
    ];
    for (file, t, y, s) in figures {
        let path = dir.join(file);
        plot::draw(&path, &LinePlot::new(&t, "time (s)", y, s))?;
        out.push(path);
    }
    Ok(out)
}

/// Writes `trajectory.csv`, `summary.json` and the plots of a run into `dir` (created if
/// needed). `failure` is the error of a run that stopped early; its partial solution is
/// written all the same. Returns the files written.
pub fn write_run(
    dir: &Path,
    scenario: &str,
    solution: &Solution,
    failure: Option<&str>,
) -> Result<Vec<PathBuf>, Error> {
    fs::create_dir_all(dir).map_err(io(dir))?;
    let records = &solution.trajectory.records;
    let csv_path = dir.join("trajectory.csv");
    write_csv(&csv_path, records)?;
    let summary = Summary {
        scenario,
        status: if failure.is_some() {
            "failed"
        } else {
            "completed"
        },
        error: failure.map(str::to_string),
        statistics: &solution.statistics,
        target_omega_start: records
            .first()
            .map(|r| r.target_omega_norm)
            .unwrap_or(f64::NAN),
        target_omega_end: records
            .last()
            .map(|r| r.target_omega_norm)
            .unwrap_or(f64::NAN),
        peak_tension_chaser: solution.statistics.peak_tension.value,
        min_tension_chaser: solution.statistics.min_tension.value,
    };
    let json_path = dir.join("summary.json");
    let text = serde_json::to_string_pretty(&summary).expect("summary serialises");
    fs::write(&json_path, text + "\n").map_err(io(&json_path))?;
    let mut files = vec![csv_path, json_path];
    if records.len() >= 2 {
        files.extend(write_plots(dir, scenario, records)?);
    }
    Ok(files)
}
