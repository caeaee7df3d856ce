//! Modal analysis of the main tether (paper Section 3; Tables 4–5, Figs. 16–17).
//!
//! Axial vibration only, as in the paper: the dumbbell and lumped-mass models have no bending
//! stiffness, and the ANCF model's axial coordinates decouple from the transverse ones about the
//! straight unstressed reference state ([`discrete`]). Two cases:
//!
//! - **tether alone** (free–free, Table 4, Figs. 16a/17a);
//! - **tethered system** (Table 5, Figs. 16b/17b): the chaser and the target as point masses
//!   m_S (x = 0) and m_T (x = L) at the ends of the main tether.
//!
//! Whatever the [`crate::config::Configuration`], only the **main** tether enters: the paper's
//! modal analysis has no sub-tethers, so in the sub-tether configuration the target mass is
//! lumped at the end of the main tether (the junction P) and the four sub-tethers are ignored.
//!
//! Each case is solved five ways ([`ModalResults`]):
//!
//! | field | model | equations |
//! |---|---|---|
//! | `analytical_exact` | elastic rod | Eq. (24) alone; roots of Eq. (26) with tips |
//! | `analytical_simplified` | elastic rod | Eq. (24) alone; roots of Eq. (27) with tips |
//! | `dumbbell` | one spring, two masses | Eqs. (28)–(30), one elastic mode |
//! | `lumped_mass` | N + 2 nodes, N + 1 springs | Eq. (31), N + 1 elastic modes |
//! | `ancf` | n ANCF cable elements | Eqs. (32)–(37), 2n + 1 elastic modes |
//!
//! The discrete models are generalised symmetric eigenproblems K φ = ω² M φ (Eq. 30) solved by
//! [`eigen::elastic_frequencies`], which removes the single rigid-body mode exactly.
//! Frequencies are in Hz, lowest first. The dense eigensolver limits a discrete model to
//! [`discrete::MAX_DOF`] axial coordinates; larger requests are an [`Error::Modal`].

pub mod analytical;
pub mod convergence;
pub mod discrete;
pub mod eigen;

pub use analytical::{CharacteristicEquation, ElasticRod};
pub use convergence::{
    convergence, draw_convergence, write_convergence_csv, Case, ConvergenceRow, ConvergenceStudy,
    DiscreteModel,
};
pub use discrete::{AncfAssembly, AxialModel, TipMasses};

use crate::config::{Config, Lumping};
use crate::Error;

/// The first natural frequencies of one case (tether alone or tethered system) by every
/// method, Hz, lowest first. A discrete model with fewer elastic modes than requested gives
/// fewer values (the dumbbell always one).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ModalResults {
    /// Eq. (24) for the tether alone; roots of the full Eq. (26) for the system.
    pub analytical_exact: Vec<f64>,
    /// Eq. (24) for the tether alone; roots of the simplified Eq. (27) for the system.
    pub analytical_simplified: Vec<f64>,
    /// Modified dumbbell, Eqs. (28)–(30).
    pub dumbbell: Vec<f64>,
    /// Lumped-mass chain, Eq. (31).
    pub lumped_mass: Vec<f64>,
    /// ANCF cable, Eqs. (32)–(37).
    pub ancf: Vec<f64>,
}

/// Natural frequencies of the tether alone and of the tethered system (Tables 4 and 5).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ModesReport {
    /// Main tether alone, free–free (Table 4).
    pub tether: ModalResults,
    /// Main tether with the chaser and target as tip masses (Table 5).
    pub system: ModalResults,
    /// Number N of interior lumped points used.
    pub lumped_points: usize,
    /// Number of ANCF elements used.
    pub ancf_elements: usize,
    /// The tether's Kelvin–Voigt coefficient η·A, N·s (`damping_ea`).
    pub damping_ea: f64,
    /// The damping ratio ζ_k = ηA·ω_k/(2EA) of each tethered-system mode in `system`, by
    /// every method ([`damping_ratio_of`]).
    pub system_damping_ratios: ModalResults,
}

/// The Kelvin–Voigt coefficient η·A (N·s) that gives a mode of frequency `frequency` (Hz)
/// the damping ratio `zeta`: the damping force η·A·ε̇ is stiffness-proportional (C = (ηA/EA)·K
/// in every model), so mode k of angular frequency ω_k has ζ_k = ηA·ω_k / (2EA), and
/// ηA = 2ζ·EA/ω (`ea` = E·A, N).
pub fn kelvin_voigt_for_ratio(zeta: f64, ea: f64, frequency: f64) -> f64 {
    2.0 * zeta * ea / (2.0 * std::f64::consts::PI * frequency)
}

/// The damping ratio a Kelvin–Voigt coefficient η·A (N·s) gives a mode of frequency
/// `frequency` (Hz): ζ = ηA·ω/(2EA) (the inverse of [`kelvin_voigt_for_ratio`]).
pub fn damping_ratio_of(damping_ea: f64, ea: f64, frequency: f64) -> f64 {
    damping_ea * 2.0 * std::f64::consts::PI * frequency / (2.0 * ea)
}

/// The tip masses of the tethered system: chaser at x = 0, target at x = L.
pub fn tip_masses(config: &Config) -> TipMasses {
    TipMasses {
        chaser: config.chaser.mass,
        target: config.target.mass,
    }
}

/// Natural frequencies of one case for one discretisation.
///
/// `tips = None` is the tether alone, `Some` the tethered system. `count` is the number of
/// frequencies per method.
///
/// # Errors
/// [`Error::Modal`] if a count is zero or too large ([`discrete::MAX_DOF`]), or an
/// eigenproblem or root search fails.
pub fn case_frequencies(
    config: &Config,
    tips: Option<TipMasses>,
    lumped_points: usize,
    lumping: Lumping,
    ancf_elements: usize,
    count: usize,
) -> Result<ModalResults, Error> {
    if lumped_points == 0 || ancf_elements == 0 {
        return Err(Error::Modal {
            reason: format!(
                "lumped points ({lumped_points}) and ANCF elements ({ancf_elements}) must be at least 1"
            ),
        });
    }
    let tether = &config.tether;
    let rod = ElasticRod::new(&tether.material, tether.length);
    let (exact, simplified) = match tips {
        None => (rod.free_free(count), rod.free_free(count)),
        Some(t) => (
            rod.tethered(t.chaser, t.target, CharacteristicEquation::Exact, count)?,
            rod.tethered(
                t.chaser,
                t.target,
                CharacteristicEquation::Simplified,
                count,
            )?,
        ),
    };
    let solve = |m: AxialModel| eigen::elastic_frequencies(&m, count);
    Ok(ModalResults {
        analytical_exact: exact,
        analytical_simplified: simplified,
        dumbbell: solve(discrete::dumbbell(tether, tips))?,
        lumped_mass: solve(discrete::lumped_mass(tether, lumped_points, lumping, tips)?)?,
        ancf: solve(discrete::ancf(tether, ancf_elements, tips)?)?,
    })
}

/// Tables 4 and 5 for a configuration: the first `count` axial natural frequencies of the
/// main tether alone and of the tethered system by every method, with the configuration's
/// `model.lumped_points`, `model.lumping` and `model.ancf_elements`.
///
/// # Errors
/// [`Error::Modal`] if a discretisation exceeds [`discrete::MAX_DOF`] or an eigenproblem or
/// root search fails.
pub fn modes(config: &Config, count: usize) -> Result<ModesReport, Error> {
    let m = &config.model;
    let system = case_frequencies(
        config,
        Some(tip_masses(config)),
        m.lumped_points,
        m.lumping,
        m.ancf_elements,
        count,
    )?;
    Ok(ModesReport {
        tether: case_frequencies(
            config,
            None,
            m.lumped_points,
            m.lumping,
            m.ancf_elements,
            count,
        )?,
        system: system.clone(),
        lumped_points: m.lumped_points,
        ancf_elements: m.ancf_elements,
        damping_ea: config.tether.material.damping_ea,
        system_damping_ratios: system.map(|f| {
            let material = &config.tether.material;
            damping_ratio_of(material.damping_ea, material.ea(), f)
        }),
    })
}

impl ModalResults {
    /// Every value through `f`, keeping the methods apart.
    pub fn map(&self, f: impl Fn(f64) -> f64) -> ModalResults {
        let all = |v: &[f64]| v.iter().map(|&x| f(x)).collect();
        ModalResults {
            analytical_exact: all(&self.analytical_exact),
            analytical_simplified: all(&self.analytical_simplified),
            dumbbell: all(&self.dumbbell),
            lumped_mass: all(&self.lumped_mass),
            ancf: all(&self.ancf),
        }
    }
}

impl ModesReport {
    /// A plain-text table of the report: one block per case (tether alone, tethered system),
    /// one row per mode, columns analytical exact, simplified, dumbbell, lumped mass, ANCF, in
    /// Hz with seven significant digits; "-" where a model has no such mode.
    pub fn table(&self) -> String {
        let mut out = format!(
            "Axial natural frequencies of the main tether, Hz \
             (lumped mass: N = {} interior points; ANCF: {} elements)\n",
            self.lumped_points, self.ancf_elements
        );
        let damping_title = format!(
            "Damping ratio of each tethered-system mode (Kelvin-Voigt eta*A = {} N s: zeta_k = eta*A*omega_k/(2EA))",
            significant(self.damping_ea, 4)
        );
        let blocks = [
            (
                "Main tether alone (free-free), cf. Table 4",
                ["Eq. 24", "Eq. 24"],
                &self.tether,
            ),
            (
                "Tethered system (chaser and target as tip masses), cf. Table 5",
                ["Eq. 26", "Eq. 27"],
                &self.system,
            ),
            (
                damping_title.as_str(),
                ["Eq. 26", "Eq. 27"],
                &self.system_damping_ratios,
            ),
        ];
        for (title, analytical, r) in blocks {
            out.push_str(&format!("\n{title}\n"));
            out.push_str(&format!(
                "{:>4} {:>13} {:>13} {:>13} {:>13} {:>13}\n",
                "mode", "analytical", "simplified", "dumbbell", "lumped mass", "ANCF"
            ));
            out.push_str(&format!(
                "{:>4} {:>13} {:>13} {:>13} {:>13} {:>13}\n",
                "", analytical[0], analytical[1], "Eqs. 28-30", "Eq. 31", "Eqs. 32-37"
            ));
            let columns = [
                &r.analytical_exact,
                &r.analytical_simplified,
                &r.dumbbell,
                &r.lumped_mass,
                &r.ancf,
            ];
            let rows = columns.iter().map(|c| c.len()).max().unwrap_or(0);
            for k in 0..rows {
                out.push_str(&format!("{:>4}", k + 1));
                for c in columns {
                    let cell = c
                        .get(k)
                        .map_or_else(|| "-".to_string(), |&f| significant(f, 7));
                    out.push_str(&format!(" {cell:>13}"));
                }
                out.push('\n');
            }
        }
        out
    }
}

/// `value` with `digits` significant digits in fixed notation (at most 12 decimals).
fn significant(value: f64, digits: i32) -> String {
    if value == 0.0 || !value.is_finite() {
        return format!("{value}");
    }
    let magnitude = value.abs().log10().floor() as i32;
    let decimals = (digits - 1 - magnitude).clamp(0, 12) as usize;
    format!("{value:.decimals$}")
}
