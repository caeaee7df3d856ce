//! The generalised symmetric eigenproblem K φ = ω² M φ (paper Eq. 30).
//!
//! With M symmetric positive definite, the Cholesky factor M = L Lᵀ turns it into the standard
//! symmetric problem C ψ = ω² ψ with C = L⁻¹ K L⁻ᵀ and φ = L⁻ᵀ ψ, solved by nalgebra's
//! [`nalgebra::SymmetricEigen`]. The eigenvalues ω² (rad²/s²) are real; the natural
//! frequencies are f = √(ω²)/2π (Hz).
//!
//! # Removing the rigid-body mode
//!
//! An axial model free at both ends has exactly one rigid-body mode r (uniform translation,
//! K r = 0, ω = 0). Telling it apart from the lowest elastic eigenvalue by size alone fails for
//! fine discretisations with heavy tips: for the paper's system with 1000 lumped points the
//! tip mode has ω² ≈ 150 rad²/s² against ω²_max ≈ 8·10¹⁰, a ratio of 2·10⁻⁹. So
//! [`elastic_frequencies`] removes r exactly instead:
//!
//! 1. it checks K r = 0 to round-off (‖K r‖∞ ≤ 10⁻¹⁰ · maxᵢ Σⱼ |Kᵢⱼ rⱼ|);
//! 2. the M-orthogonal complement of r, {v : rᵀM v = 0}, is invariant under M⁻¹K and holds
//!    every elastic mode; with the Householder reflector H that maps w = M r onto a multiple
//!    of e₁, the columns 2..n of H are an orthonormal basis Q of it (Qᵀ w = 0);
//! 3. it solves the reduced problem (QᵀKQ) ψ = ω² (QᵀMQ) ψ of size n − 1, whose eigenvalues are
//!    exactly the n − 1 elastic ones, and checks that the lowest is positive beyond round-off
//!    (above [`ZERO_EIGENVALUE_TOLERANCE`] · ω²_max): otherwise K has a second zero mode (a
//!    disconnected model) or the problem is too ill-conditioned to resolve it.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use std::f64::consts::PI;

use crate::modal::discrete::AxialModel;
use crate::Error;

/// Relative size, against the largest eigenvalue, at or below which an eigenvalue of the
/// deflated problem is indistinguishable from zero (dense round-off is ~n·ε·ω²_max ≈ 3·10⁻¹³
/// at the size limit).
pub const ZERO_EIGENVALUE_TOLERANCE: f64 = 1e-11;

/// Relative residual ‖K r‖∞ / maxᵢ Σⱼ |Kᵢⱼ rⱼ| above which r is not a rigid mode of K.
pub const RIGID_MODE_RESIDUAL: f64 = 1e-10;

/// All eigenvalues ω² (rad²/s²) of K φ = ω² M φ, ascending.
///
/// # Errors
/// [`Error::Modal`] if the matrices are not square of equal size, contain non-finite entries,
/// are not symmetric (to 10⁻¹⁰ of their largest entry), or M is not positive definite.
pub fn eigenvalues(stiffness: &DMatrix<f64>, mass: &DMatrix<f64>) -> Result<Vec<f64>, Error> {
    check_shapes(stiffness, mass)?;
    let n = stiffness.nrows();
    let cholesky = nalgebra::Cholesky::new(mass.clone()).ok_or_else(|| Error::Modal {
        reason: format!("the {n}×{n} mass matrix is not positive definite"),
    })?;
    let l = cholesky.l();
    // X = L⁻¹ K, then C = L⁻¹ Xᵀ = L⁻¹ K L⁻ᵀ (K symmetric).
    let x = l.solve_lower_triangular(stiffness).ok_or_else(singular)?;
    let c = l
        .solve_lower_triangular(&x.transpose())
        .ok_or_else(singular)?;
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

/// The elastic natural frequencies (Hz, ascending) of an axial model with its rigid-body mode
/// removed exactly (module documentation); at most `count` values, fewer if the model has
/// fewer elastic modes.
///
/// # Errors
/// As [`eigenvalues`]; also if `model.rigid_mode` has the wrong length, is zero or is not a
/// null vector of K, or the deflated problem has an eigenvalue within
/// [`ZERO_EIGENVALUE_TOLERANCE`]·ω²_max of zero or below it.
pub fn elastic_frequencies(model: &AxialModel, count: usize) -> Result<Vec<f64>, Error> {
    let (k, m, r) = (&model.stiffness, &model.mass, &model.rigid_mode);
    check_shapes(k, m)?;
    let n = k.nrows();
    if r.len() != n || r.iter().any(|v| !v.is_finite()) || r.amax() == 0.0 {
        return Err(Error::Modal {
            reason: format!(
                "the rigid mode must be a finite non-zero vector of length {n}, got length {}",
                r.len()
            ),
        });
    }
    let residual = (k * r).amax();
    let scale = (0..n)
        .map(|i| (0..n).map(|j| (k[(i, j)] * r[j]).abs()).sum::<f64>())
        .fold(0.0_f64, f64::max);
    if residual > RIGID_MODE_RESIDUAL * scale {
        return Err(Error::Modal {
            reason: format!(
                "the rigid mode is not a null vector of the stiffness (|K r| = {residual:e}, scale {scale:e})"
            ),
        });
    }
    if n == 1 {
        return Ok(Vec::new());
    }
    let w = m * r;
    let (k_red, m_red) = (deflate(k, &w), deflate(m, &w));
    let values = eigenvalues(&k_red, &m_red)?;
    let largest = values.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
    let lowest = values[0];
    if lowest <= ZERO_EIGENVALUE_TOLERANCE * largest {
        return Err(Error::Modal {
            reason: format!(
                "after removing the rigid mode the lowest eigenvalue is ω² = {lowest:e} rad²/s² \
                 against ω²_max = {largest:e}: a second zero mode, a stiffness that is not \
                 positive semi-definite, or a problem too ill-conditioned for the discretisation"
            ),
        });
    }
    Ok(values
        .iter()
        .take(count)
        .map(|w2| w2.sqrt() / (2.0 * PI))
        .collect())
}

/// (H A H)[1.., 1..] for symmetric A, with H = I − β v vᵀ the Householder reflector mapping w
/// onto a multiple of e₁: A restricted to the orthogonal complement of w.
fn deflate(a: &DMatrix<f64>, w: &DVector<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let mut v = w.clone();
    let norm = w.norm();
    v[0] += if w[0] >= 0.0 { norm } else { -norm };
    let beta = 2.0 / v.norm_squared();
    // P = H A = A − β v (Aᵀ v)ᵀ = A − β v (A v)ᵀ; then P H = P − β (P v) vᵀ.
    let av = a * &v;
    let p = a - (&v * av.transpose()) * beta;
    let pv = &p * &v;
    let hah = &p - (pv * v.transpose()) * beta;
    let sub = hah.view((1, 1), (n - 1, n - 1)).into_owned();
    (&sub + sub.transpose()) * 0.5
}

fn singular() -> Error {
    Error::Modal {
        reason: "the Cholesky factor of the mass matrix is singular".into(),
    }
}

fn check_shapes(stiffness: &DMatrix<f64>, mass: &DMatrix<f64>) -> Result<(), Error> {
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
    check_symmetric("mass", mass)
}

fn check_symmetric(name: &str, a: &DMatrix<f64>) -> Result<(), Error> {
    if a.iter().any(|v| !v.is_finite()) {
        return Err(Error::Modal {
            reason: format!("the {name} matrix has non-finite entries"),
        });
    }
    let scale = a.amax();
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
