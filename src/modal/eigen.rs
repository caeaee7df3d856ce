//! The generalised symmetric eigenproblem K φ = ω² M φ (paper Eq. 30).
//!
//! With M symmetric positive definite, the Cholesky factor M = L Lᵀ turns it into the standard
//! symmetric problem C ψ = ω² ψ with C = L⁻¹ K L⁻ᵀ and φ = L⁻ᵀ ψ, solved by nalgebra's
//! [`nalgebra::SymmetricEigen`]. The eigenvalues ω² (rad²/s²) are real; the natural
//! frequencies are f = √(ω²)/2π (Hz).
//!
//! An unconstrained axial model (free tether, or tether with free tip bodies) has exactly one
//! rigid-body mode (uniform translation, ω = 0). [`axial_frequencies`] checks that exactly one
//! eigenvalue lies below 10⁻⁸·ω²_max in magnitude (roundoff level for these well-conditioned
//! problems) and drops it.

use nalgebra::{DMatrix, SymmetricEigen};
use std::f64::consts::PI;

use crate::Error;

/// Relative size, against the largest eigenvalue, below which an eigenvalue is a rigid mode.
pub const RIGID_MODE_TOLERANCE: f64 = 1e-8;

/// All eigenvalues ω² (rad²/s²) of K φ = ω² M φ, ascending.
///
/// # Errors
/// [`Error::Modal`] if the matrices are not square of equal size, contain non-finite entries,
/// are not symmetric (to 10⁻¹⁰ of their largest entry), or M is not positive definite.
pub fn eigenvalues(stiffness: &DMatrix<f64>, mass: &DMatrix<f64>) -> Result<Vec<f64>, Error> {
    let n = stiffness.nrows();
    if n == 0 || stiffness.ncols() != n || mass.nrows() != n || mass.ncols() != n {
        return Err(Error::Modal {
            reason: format!(
                "stiffness {}×{} and mass {}×{} must be square, non-empty and of equal size",
                stiffness.nrows(),
                stiffness.ncols(),
                mass.nrows(),
                mass.ncols()
            ),
        });
    }
    check_symmetric("stiffness", stiffness)?;
    check_symmetric("mass", mass)?;
    let cholesky = nalgebra::Cholesky::new(mass.clone()).ok_or_else(|| Error::Modal {
        reason: format!("the {n}×{n} mass matrix is not positive definite"),
    })?;
    let l = cholesky.l();
    // X = L⁻¹ K, then C = L⁻¹ Xᵀ = L⁻¹ K L⁻ᵀ (K symmetric).
    let x = l.solve_lower_triangular(stiffness).ok_or_else(singular)?;
    let c = l.solve_lower_triangular(&x.transpose()).ok_or_else(singular)?;
    let c = (&c + c.transpose()) * 0.5;
    let mut values: Vec<f64> = SymmetricEigen::new(c).eigenvalues.iter().copied().collect();
    if values.iter().any(|v| !v.is_finite()) {
        return Err(Error::Modal {
            reason: "the eigenvalue solver returned non-finite values".into(),
        });
    }
    values.sort_by(f64::total_cmp);
    Ok(values)
}

/// The natural frequencies (Hz, ascending) of an axial model with exactly one rigid-body mode,
/// which is removed; at most `count` values (fewer if the model has fewer elastic modes).
///
/// # Errors
/// As [`eigenvalues`]; also if the number of eigenvalues with |ω²| ≤ 10⁻⁸·ω²_max is not exactly
/// one, or an eigenvalue is below −10⁻⁸·ω²_max (K not positive semi-definite).
pub fn axial_frequencies(
    stiffness: &DMatrix<f64>,
    mass: &DMatrix<f64>,
    count: usize,
) -> Result<Vec<f64>, Error> {
    let values = eigenvalues(stiffness, mass)?;
    let largest = values.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let tolerance = RIGID_MODE_TOLERANCE * largest;
    if let Some(&lowest) = values.first() {
        if lowest < -tolerance {
            return Err(Error::Modal {
                reason: format!(
                    "negative eigenvalue ω² = {lowest:e} rad²/s² (largest {largest:e}): stiffness is not positive semi-definite"
                ),
            });
        }
    }
    let rigid = values.iter().filter(|v| v.abs() <= tolerance).count();
    if rigid != 1 {
        return Err(Error::Modal {
            reason: format!(
                "expected exactly one rigid-body mode (|ω²| ≤ {tolerance:e} rad²/s²), found {rigid}"
            ),
        });
    }
    Ok(values[1..]
        .iter()
        .take(count)
        .map(|w2| w2.sqrt() / (2.0 * PI))
        .collect())
}

fn singular() -> Error {
    Error::Modal {
        reason: "the Cholesky factor of the mass matrix is singular".into(),
    }
}

fn check_symmetric(name: &str, a: &DMatrix<f64>) -> Result<(), Error> {
    let scale = a.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    if !scale.is_finite() || a.iter().any(|v| !v.is_finite()) {
        return Err(Error::Modal {
            reason: format!("the {name} matrix has non-finite entries"),
        });
    }
    let asymmetry = (a - a.transpose()).amax();
    if asymmetry > 1e-10 * scale {
        return Err(Error::Modal {
            reason: format!(
                "the {name} matrix is not symmetric (max |A − Aᵀ| = {asymmetry:e}, max |A| = {scale:e})"
            ),
        });
    }
    Ok(())
}
