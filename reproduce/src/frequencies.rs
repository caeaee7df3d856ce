//! Section 4.3: Tables 4–5 (natural frequencies, Hz) computed by [`tether_dae::modal`] beside the
//! values the paper prints (`validation/paper-tables.toml`), and the convergence study of
//! Figs. 16–17.

use std::path::{Path, PathBuf};

use tether_dae::config::Config;
use tether_dae::modal::{self, ConvergenceStudy, DiscreteModel, ModalResults};
use tether_dae::Error;

use super::names;

/// Writes the convergence study into `dir` (created if missing): `convergence.csv`
/// ([`modal::write_convergence_csv`]) and the paper's Fig. 16 (lumped mass, [`names::FIG16`])
/// and Fig. 17 (ANCF, [`names::FIG17`]). Returns the paths written.
///
/// # Errors
/// [`Error::Output`] if the directory or CSV cannot be written, [`Error::Plot`] if a figure
/// cannot be drawn.
pub fn write_convergence(study: &ConvergenceStudy, dir: &Path) -> Result<Vec<PathBuf>, Error> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Output {
        path: dir.to_path_buf(),
        source,
    })?;
    let csv_path = dir.join(modal::convergence::CSV_FILE);
    modal::write_convergence_csv(study, &csv_path)?;
    let mut written = vec![csv_path];
    for (model, file, figure) in [
        (DiscreteModel::LumpedMass, names::FIG16, "Fig. 16"),
        (DiscreteModel::Ancf, names::FIG17, "Fig. 17"),
    ] {
        let path = dir.join(file);
        modal::draw_convergence(study, model, figure, &path)?;
        written.push(path);
    }
    Ok(written)
}

/// One of the paper's tables as transcribed in `validation/paper-tables.toml`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct PaperTable {
    /// The paper's caption.
    pub caption: String,
    /// Where it is printed.
    pub source: String,
    /// Decimals printed.
    pub decimals: u32,
    /// Lumped points N stated for the lumped-mass column.
    pub lumped_points: usize,
    /// ANCF elements stated for the ANCF column.
    pub ancf_elements: usize,
    /// Which analytical equation the first column is.
    pub analytical_equation: String,
    /// Analytical column, Hz.
    pub analytical: Vec<f64>,
    /// Modified dumbbell column, Hz (one mode).
    pub dumbbell: Vec<f64>,
    /// Lumped-mass column, Hz.
    pub lumped_mass: Vec<f64>,
    /// ANCF column, Hz.
    pub ancf: Vec<f64>,
}

/// Tables 4 and 5 as printed.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct PaperTables {
    /// Main tether alone.
    pub table4: PaperTable,
    /// Tethered system.
    pub table5: PaperTable,
}

/// Reads `validation/paper-tables.toml`.
///
/// # Errors
/// [`Error::Output`] if it cannot be read, [`Error::Modal`] if it does not parse.
pub fn read_paper_tables(path: &Path) -> Result<PaperTables, Error> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Output {
        path: path.to_path_buf(),
        source,
    })?;
    toml::from_str(&text).map_err(|e| Error::Modal {
        reason: format!("{}: {}", path.display(), e.message()),
    })
}

/// One table: the paper's values and ours at the paper's discretisation.
#[derive(Debug, Clone, PartialEq)]
pub struct TableComparison {
    /// The paper's table.
    pub paper: PaperTable,
    /// Ours (same lumped points and ANCF elements as the paper states).
    pub ours: ModalResults,
    /// Whether this is the tethered system (Table 5) or the tether alone (Table 4).
    pub with_tips: bool,
}

impl TableComparison {
    /// Our analytical column in the paper's convention (Eq. 24 alone; Table 5: the
    /// equation the table names, Eq. 27 unless it says 26).
    pub fn our_analytical(&self) -> &[f64] {
        if self.with_tips && self.paper.analytical_equation.trim() != "26" {
            &self.ours.analytical_simplified
        } else {
            &self.ours.analytical_exact
        }
    }

    /// Every (column name, paper value, our value) pair.
    pub fn pairs(&self) -> Vec<(&'static str, usize, f64, f64)> {
        let mut out = Vec::new();
        let columns: [(&'static str, &[f64], &[f64]); 4] = [
            ("analytical", &self.paper.analytical, self.our_analytical()),
            ("dumbbell", &self.paper.dumbbell, &self.ours.dumbbell),
            (
                "lumped mass",
                &self.paper.lumped_mass,
                &self.ours.lumped_mass,
            ),
            ("ANCF", &self.paper.ancf, &self.ours.ancf),
        ];
        for (name, paper, ours) in columns {
            for (k, (&p, &o)) in paper.iter().zip(ours).enumerate() {
                out.push((name, k + 1, p, o));
            }
        }
        out
    }

    /// Largest |ours − paper| in units of the paper's last printed digit, with its column
    /// and mode.
    pub fn worst_deviation(&self) -> (f64, &'static str, usize) {
        let unit = 10f64.powi(-(self.paper.decimals as i32));
        self.pairs()
            .into_iter()
            .map(|(name, k, p, o)| ((o - p).abs() / unit, name, k))
            .fold((0.0, "", 0), |a, b| if b.0 > a.0 { b } else { a })
    }
}

/// Tables 4 and 5 for `config` (the single-tether scenario with the paper's lumping), at the
/// discretisations the paper states.
///
/// # Errors
/// [`Error::Modal`] from the eigenproblems or root searches.
pub fn compare_tables(
    config: &Config,
    tables: &PaperTables,
) -> Result<[TableComparison; 2], Error> {
    let lumping = config.model.lumping;
    let t4 = &tables.table4;
    let t5 = &tables.table5;
    let alone = modal::case_frequencies(
        config,
        None,
        t4.lumped_points,
        lumping,
        t4.ancf_elements,
        t4.analytical.len(),
    )?;
    let system = modal::case_frequencies(
        config,
        Some(modal::tip_masses(config)),
        t5.lumped_points,
        lumping,
        t5.ancf_elements,
        t5.analytical.len(),
    )?;
    Ok([
        TableComparison {
            paper: t4.clone(),
            ours: alone,
            with_tips: false,
        },
        TableComparison {
            paper: t5.clone(),
            ours: system,
            with_tips: true,
        },
    ])
}
