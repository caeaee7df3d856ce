//! Analytical axial natural frequencies of an elastic rod (paper Section 3.1, Eqs. 22–27).
//!
//! The main tether is an elastic rod of length L, Young's modulus E, density ρ and cross-section
//! A, with the wave equation E u_xx = ρ u_tt (Eq. 22) and the separated solution
//! u = φ(t)·[c sin λx + d cos λx], λ = ω√(ρ/E) (Eq. 23).
//!
//! # Free–free rod (Eq. 24)
//!
//! ```text
//! ω_n = (nπ/L)·√(E/ρ),   f_n = (n/2L)·√(E/ρ),   n = 1, 2, …
//! ```
//!
//! # Rod with tip masses m_S (x = 0) and m_T (x = L) (Eqs. 25–27)
//!
//! The boundary conditions (Eq. 25) EA u_x(0) + m_S ω² u(0) = 0 and EA u_x(L) − m_T ω² u(L) = 0
//! give a 2×2 homogeneous system in (c, d) whose determinant, divided by ω², is
//!
//! ```text
//! g(ω) = sin(λL)·(m_S m_T ω² − EρA²) − EAλ(m_S + m_T)·cos(λL)
//! ```
//!
//! — Eq. (26), tan(λL) = EAλ(m_S + m_T)/(m_S m_T ω² − EρA²), multiplied through by cos(λL)
//! (and by the denominator), so that it has no poles. With the dimensionless θ = λL and the mass
//! ratios μ_S = m_S/m_t, μ_T = m_T/m_t (m_t = ρAL the tether mass), ω² = (E/ρ)θ²/L² and
//! ρA = m_t/L turn it into
//!
//! ```text
//! g(θ) ∝ h(θ) = (bθ² − 1)·sin θ − aθ·cos θ,     a = μ_S + μ_T,  b = μ_S μ_T.
//! ```
//!
//! The simplified Eq. (27), tan(θ) = √(Eρ)A(m_S + m_T)/(m_S m_T ω), drops the EρA² term of the
//! denominator (negligible for a thin tether) and reads, multiplied through by cos θ,
//!
//! ```text
//! h₂₇(θ) = bθ·sin θ − a·cos θ.
//! ```
//!
//! # Exactly one root per interval of length π (why the root finder cannot skip or repeat)
//!
//! Write h = R(θ)·sin(θ − φ(θ)) with R = |(bθ² − 1) + i·aθ| > 0 and
//! φ(θ) = atan2(aθ, bθ² − 1). For θ > 0, aθ > 0, so φ ∈ (0, π), and φ is continuous (the
//! argument never crosses the branch cut of atan2). Its derivative is
//! φ′ = (x y′ − y x′)/(x² + y²) with x = bθ² − 1, y = aθ, i.e. φ′ = −a(bθ² + 1)/R² < 0: φ
//! decreases strictly from φ(0⁺) = π to φ(∞) = 0. Hence the *phase* ψ(θ) = θ − φ(θ) is
//! continuous, strictly increasing (ψ′ > 1), with ψ(0) = −π and ψ → ∞, and h(θ) = 0 exactly
//! where ψ(θ) = kπ. The value k = −1 is the rigid-body root θ = 0 (excluded); for every
//! k = 0, 1, 2, … there is exactly one root θ_k, and because φ ∈ (0, π),
//! θ_k = kπ + φ(θ_k) ∈ (kπ, (k + 1)π). The roots are therefore strictly increasing, one in each
//! interval (kπ, (k + 1)π), and none at the interval ends.
//!
//! For Eq. (27) the same construction with R cos φ = bθ, R sin φ = a gives
//! φ₂₇ = atan2(a, bθ) ∈ (0, π/2), strictly decreasing from π/2 to 0, ψ₂₇(0) = −π/2, so the
//! roots are θ_k ∈ (kπ, kπ + π/2), k = 0, 1, 2, … (Eq. 27 has no rigid root: h₂₇(0) = −a ≠ 0).
//!
//! The root finder uses this directly: the k-th root is the unique zero of the strictly
//! increasing ψ(θ) − kπ on the guaranteed bracket [kπ, (k + 1)π] (Eq. 26) or
//! [kπ, kπ + π/2] (Eq. 27), found by bisection down to adjacent floating-point numbers. No
//! sampling step can miss a root, and each root is found once. [`tethered_roots`] checks the
//! count, the ordering and the bracket of every root it returns.

use crate::config::TetherMaterial;
use crate::Error;
use std::f64::consts::PI;

/// Which characteristic equation of the tethered rod to solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CharacteristicEquation {
    /// The full Eq. (26): tan(λL) = EAλ(m_S + m_T)/(m_S m_T ω² − EρA²).
    Exact,
    /// The simplified Eq. (27): tan(λL) = √(Eρ)A(m_S + m_T)/(m_S m_T ω).
    Simplified,
}

impl CharacteristicEquation {
    /// The paper's equation number, for messages.
    pub fn equation(self) -> &'static str {
        match self {
            CharacteristicEquation::Exact => "Eq. (26)",
            CharacteristicEquation::Simplified => "Eq. (27)",
        }
    }
}

/// The main tether as a uniform elastic rod for axial vibration (paper Eq. 22).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElasticRod {
    /// Length L, m.
    pub length: f64,
    /// Young's modulus E, Pa.
    pub youngs_modulus: f64,
    /// Density ρ, kg/m³.
    pub density: f64,
    /// Cross-section area A, m².
    pub area: f64,
}

impl ElasticRod {
    /// The rod of the given material and length L (m).
    pub fn new(material: &TetherMaterial, length: f64) -> Self {
        Self {
            length,
            youngs_modulus: material.youngs_modulus,
            density: material.density,
            area: material.area,
        }
    }

    /// Axial wave speed c = √(E/ρ), m/s.
    pub fn wave_speed(&self) -> f64 {
        (self.youngs_modulus / self.density).sqrt()
    }

    /// Mass m_t = ρAL, kg.
    pub fn mass(&self) -> f64 {
        self.density * self.area * self.length
    }

    /// Converts θ = λL to a frequency in Hz: ω = (θ/L)·√(E/ρ), f = ω/2π.
    pub fn frequency_of(&self, theta: f64) -> f64 {
        theta / self.length * self.wave_speed() / (2.0 * PI)
    }

    /// The first `count` free–free frequencies of Eq. (24), Hz: f_n = (n/2L)·√(E/ρ).
    pub fn free_free(&self, count: usize) -> Vec<f64> {
        let f1 = self.wave_speed() / (2.0 * self.length);
        (1..=count).map(|n| n as f64 * f1).collect()
    }

    /// The first `count` non-zero frequencies, Hz, of the rod carrying the tip masses
    /// `chaser` = m_S at x = 0 and `target` = m_T at x = L (kg), from Eq. (26) or Eq. (27).
    ///
    /// # Errors
    /// [`Error::Modal`] if a mass or the rod's properties are not positive and finite.
    pub fn tethered(
        &self,
        chaser: f64,
        target: f64,
        equation: CharacteristicEquation,
        count: usize,
    ) -> Result<Vec<f64>, Error> {
        let props = [
            ("length", self.length),
            ("Young's modulus", self.youngs_modulus),
            ("density", self.density),
            ("area", self.area),
            ("chaser mass", chaser),
            ("target mass", target),
        ];
        for (name, value) in props {
            if !(value > 0.0 && value.is_finite()) {
                return Err(Error::Modal {
                    reason: format!("{name} must be positive and finite, got {value}"),
                });
            }
        }
        let m_t = self.mass();
        let roots = tethered_roots(equation, chaser / m_t, target / m_t, count)?;
        Ok(roots.into_iter().map(|t| self.frequency_of(t)).collect())
    }
}

/// The pole-free characteristic function h(θ) of the module documentation, θ = λL, for the
/// mass ratios μ_S = m_S/m_t and μ_T = m_T/m_t:
/// Eq. (26): (μ_Sμ_Tθ² − 1) sin θ − (μ_S + μ_T)θ cos θ; Eq. (27): μ_Sμ_Tθ sin θ − (μ_S + μ_T) cos θ.
pub fn characteristic_function(
    equation: CharacteristicEquation,
    theta: f64,
    mu_s: f64,
    mu_t: f64,
) -> f64 {
    let (a, b) = (mu_s + mu_t, mu_s * mu_t);
    match equation {
        CharacteristicEquation::Exact => {
            (b * theta * theta - 1.0) * theta.sin() - a * theta * theta.cos()
        }
        CharacteristicEquation::Simplified => b * theta * theta.sin() - a * theta.cos(),
    }
}

/// The phase φ(θ) ∈ (0, π) of the module documentation, with h = R sin(θ − φ).
fn phase(equation: CharacteristicEquation, theta: f64, a: f64, b: f64) -> f64 {
    match equation {
        CharacteristicEquation::Exact => (a * theta).atan2(b * theta * theta - 1.0),
        CharacteristicEquation::Simplified => a.atan2(b * theta),
    }
}

/// The first `count` positive roots θ_k = λ_k L of Eq. (26) or Eq. (27) for the mass ratios
/// μ_S = m_S/m_t and μ_T = m_T/m_t, strictly increasing, θ_k ∈ (kπ, (k + 1)π) (Eq. 26) or
/// (kπ, kπ + π/2) (Eq. 27), k = 0, 1, …, each to full double precision (see the module
/// documentation for why this finds every root exactly once).
///
/// # Errors
/// [`Error::Modal`] if a mass ratio is not positive and finite, or (a broken invariant) a root
/// falls outside its bracket.
pub fn tethered_roots(
    equation: CharacteristicEquation,
    mu_s: f64,
    mu_t: f64,
    count: usize,
) -> Result<Vec<f64>, Error> {
    if !(mu_s > 0.0 && mu_s.is_finite() && mu_t > 0.0 && mu_t.is_finite()) {
        return Err(Error::Modal {
            reason: format!(
                "tip-mass ratios must be positive and finite, got m_S/m_t = {mu_s}, m_T/m_t = {mu_t}"
            ),
        });
    }
    let (a, b) = (mu_s + mu_t, mu_s * mu_t);
    let width = match equation {
        CharacteristicEquation::Exact => PI,
        CharacteristicEquation::Simplified => 0.5 * PI,
    };
    let mut roots = Vec::with_capacity(count.min(1024));
    for k in 0..count {
        let base = k as f64 * PI;
        // ψ(θ) − kπ = (θ − kπ) − φ(θ): negative at θ = kπ, positive at kπ + width.
        let shifted = |theta: f64| (theta - base) - phase(equation, theta, a, b);
        let (mut lo, mut hi) = (base, base + width);
        debug_assert!(shifted(lo) < 0.0 && shifted(hi) > 0.0);
        loop {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            if shifted(mid) < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let root = if shifted(hi).abs() < shifted(lo).abs() {
            hi
        } else {
            lo
        };
        let previous = roots.last().copied().unwrap_or(0.0);
        if !(root > base && root < base + width && root > previous) {
            return Err(Error::Modal {
                reason: format!(
                    "{}: root {k} at λL = {root} is outside its bracket ({base}, {})",
                    equation.equation(),
                    base + width
                ),
            });
        }
        roots.push(root);
    }
    if roots.len() != count {
        return Err(Error::Modal {
            reason: format!(
                "{}: found {} roots, expected {count}",
                equation.equation(),
                roots.len()
            ),
        });
    }
    Ok(roots)
}
