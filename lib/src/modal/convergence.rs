//! Convergence of the discrete models' axial frequencies (paper Figs. 16–17).
//!
//! For each number of lumped points N in [`LUMPED_POINTS`] and of ANCF elements n in
//! [`ANCF_ELEMENTS`], the first [`CONVERGENCE_MODES`] axial frequencies f_k of the main tether
//! alone and of the tethered system are compared with the analytical f_k^a — Eq. (24) alone,
//! the full Eq. (26) with the tip masses — by the relative error
//!
//! ```text
//! e_k = |f_k − f_k^a| / f_k^a.
//! ```
//!
//! A model with fewer elastic modes than [`CONVERGENCE_MODES`] (N + 1 for the lumped chain,
//! 2n + 1 for ANCF) contributes the modes it has. [`write_convergence_csv`] writes the rows as
//! CSV (long format); [`draw_convergence`] draws one model's errors (the paper's Fig. 16 for the
//! lumped mass, Fig. 17 for ANCF) with panels (a) main tether and (b) tethered system, relative
//! error against the count on log–log axes. The paper's figure files are named and written by
//! its reproduction (`tether_reproduce::frequencies::write_convergence`).

use std::path::Path;

use crate::config::{Config, Lumping};
use crate::modal::analytical::{CharacteristicEquation, ElasticRod};
use crate::modal::discrete::{self, TipMasses};
use crate::modal::eigen::elastic_frequencies;
use crate::modal::tip_masses;
use crate::output::plot::{draw_panels, Legend, LinePlot, Series};
use crate::Error;

/// Numbers of interior lumped points N studied (Fig. 16).
pub const LUMPED_POINTS: [usize; 14] = [1, 2, 3, 5, 7, 10, 15, 20, 30, 50, 70, 100, 150, 200];
/// Numbers of ANCF elements studied (Fig. 17).
pub const ANCF_ELEMENTS: [usize; 14] = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 12, 15, 20, 30];
/// Number of modes followed.
pub const CONVERGENCE_MODES: usize = 5;

/// Name of the study's CSV file.
pub const CSV_FILE: &str = "convergence.csv";

/// The discretised model of a row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub enum DiscreteModel {
    /// Lumped-mass chain; `count` is the number N of interior points.
    #[serde(rename = "lumped-mass")]
    LumpedMass,
    /// ANCF cable; `count` is the number of elements.
    #[serde(rename = "ancf")]
    Ancf,
}

/// The case of a row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub enum Case {
    /// Main tether alone, free–free (panels a).
    #[serde(rename = "tether")]
    Tether,
    /// Main tether with the bodies as tip masses (panels b).
    #[serde(rename = "system")]
    System,
}

/// One frequency of the study (one CSV line).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ConvergenceRow {
    /// Discretised model.
    pub model: DiscreteModel,
    /// Tether alone or tethered system.
    pub case: Case,
    /// Number of lumped points N or of ANCF elements.
    pub count: usize,
    /// Mode number k, 1-based.
    pub mode: usize,
    /// Frequency of the discrete model, Hz.
    pub frequency_hz: f64,
    /// Analytical frequency (Eq. 24 alone, Eq. 26 with tips), Hz.
    pub analytical_hz: f64,
    /// |f − f_a|/f_a, dimensionless.
    pub relative_error: f64,
}

/// The whole study.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ConvergenceStudy {
    /// Scenario name.
    pub scenario: String,
    /// Lumping convention of the lumped-mass rows (`"paper"` or `"uniform"`).
    pub lumping: &'static str,
    /// All rows: lumped mass then ANCF; tether then system; by count, then mode.
    pub rows: Vec<ConvergenceRow>,
}

impl ConvergenceStudy {
    /// The rows of one model and case, in order of count and mode.
    pub fn rows_of(
        &self,
        model: DiscreteModel,
        case: Case,
    ) -> impl Iterator<Item = &ConvergenceRow> {
        self.rows
            .iter()
            .filter(move |r| r.model == model && r.case == case)
    }

    /// The relative errors of one model, case and mode against the count: (count, error).
    pub fn error_curve(&self, model: DiscreteModel, case: Case, mode: usize) -> Vec<(f64, f64)> {
        self.rows_of(model, case)
            .filter(|r| r.mode == mode)
            .map(|r| (r.count as f64, r.relative_error))
            .collect()
    }
}

/// Runs the study of Figs. 16–17 for a configuration (its material, length, body masses and
/// lumping convention; its own discretisation counts are not used).
///
/// # Errors
/// [`Error::Modal`] if an eigenproblem or root search fails.
pub fn convergence(config: &Config) -> Result<ConvergenceStudy, Error> {
    let tether = &config.tether;
    let rod = ElasticRod::new(&tether.material, tether.length);
    let tips = tip_masses(config);
    let reference_alone = rod.free_free(CONVERGENCE_MODES);
    let reference_system = rod.tethered(
        tips.chaser,
        tips.target,
        CharacteristicEquation::Exact,
        CONVERGENCE_MODES,
    )?;
    let cases: [(Case, Option<TipMasses>, &[f64]); 2] = [
        (Case::Tether, None, &reference_alone),
        (Case::System, Some(tips), &reference_system),
    ];
    let lumping = config.model.lumping;
    let mut rows = Vec::new();
    for model in [DiscreteModel::LumpedMass, DiscreteModel::Ancf] {
        for &(case, tip, reference) in &cases {
            let counts: &[usize] = match model {
                DiscreteModel::LumpedMass => &LUMPED_POINTS,
                DiscreteModel::Ancf => &ANCF_ELEMENTS,
            };
            for &count in counts {
                let axial = match model {
                    DiscreteModel::LumpedMass => {
                        discrete::lumped_mass(tether, count, lumping, tip)?
                    }
                    DiscreteModel::Ancf => discrete::ancf(tether, count, tip)?,
                };
                let f = elastic_frequencies(&axial, CONVERGENCE_MODES)?;
                for (k, (&fk, &fa)) in f.iter().zip(reference).enumerate() {
                    rows.push(ConvergenceRow {
                        model,
                        case,
                        count,
                        mode: k + 1,
                        frequency_hz: fk,
                        analytical_hz: fa,
                        relative_error: (fk - fa).abs() / fa,
                    });
                }
            }
        }
    }
    Ok(ConvergenceStudy {
        scenario: config.name.clone(),
        lumping: match lumping {
            Lumping::Paper => "paper",
            Lumping::Uniform => "uniform",
        },
        rows,
    })
}

/// Writes the study's rows into `path` as CSV with the columns
/// `model,case,count,mode,frequency_hz,analytical_hz,relative_error`.
///
/// # Errors
/// [`Error::Output`] if the file cannot be written.
pub fn write_convergence_csv(study: &ConvergenceStudy, path: &Path) -> Result<(), Error> {
    write_csv(study, path).map_err(|source| Error::Output {
        path: path.to_path_buf(),
        source,
    })
}

/// Draws the relative errors of one discrete model against its count into the PNG `path`: panel
/// (a) the main tether against Eq. (24), panel (b) the tethered system against Eq. (26), one
/// curve per mode on log–log axes; `figure` opens both titles ("Fig. 16" gives "Fig. 16(a) …").
///
/// # Errors
/// [`Error::Plot`] if the figure cannot be drawn.
pub fn draw_convergence(
    study: &ConvergenceStudy,
    model: DiscreteModel,
    figure: &str,
    path: &Path,
) -> Result<(), Error> {
    let (name, count_label) = match model {
        DiscreteModel::LumpedMass => (
            format!("lumped-mass model ({} lumping)", study.lumping),
            "number of interior lumped points N (–)",
        ),
        DiscreteModel::Ancf => ("ANCF model".to_string(), "number of ANCF elements n (–)"),
    };
    let curves = |case: Case| -> Vec<Series> {
        (1..=CONVERGENCE_MODES)
            .map(|k| Series::new(format!("mode {k}"), study.error_curve(model, case, k)))
            .filter(|s| !s.points.is_empty())
            .collect()
    };
    let alone = curves(Case::Tether);
    let system = curves(Case::System);
    let title_a = format!("{figure}(a) {name}: main tether vs Eq. (24)");
    let title_b = format!("{figure}(b) {name}: tethered system vs Eq. (26)");
    let y_label = "relative error |f − f_analytical| / f_analytical (–)";
    let panels = [
        LinePlot {
            log_x: true,
            log_y: true,
            markers: true,
            legend: Legend::UpperRight,
            ..LinePlot::new(&title_a, count_label, y_label, &alone)
        },
        LinePlot {
            log_x: true,
            log_y: true,
            markers: true,
            legend: Legend::UpperRight,
            ..LinePlot::new(&title_b, count_label, y_label, &system)
        },
    ];
    draw_panels(path, &panels, 2)
}

fn write_csv(study: &ConvergenceStudy, path: &Path) -> Result<(), std::io::Error> {
    let mut writer = csv::Writer::from_path(path)?;
    for row in &study.rows {
        writer.serialize(row)?;
    }
    writer.flush()
}
