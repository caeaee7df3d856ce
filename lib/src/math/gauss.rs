//! Gauss–Legendre quadrature on the unit interval [0, 1].
//!
//! An n-point rule integrates polynomials of degree ≤ 2n − 1 exactly:
//! ∫₀¹ f(ξ) dξ ≈ Σᵢ wᵢ f(ξᵢ). The element kernels map it to an element of natural length l₀ by
//! x = l₀ ξ, dx = l₀ dξ.
//!
//! The nodes and weights are tabulated as the f64 values nearest to the exact ones, which were
//! computed to 60 decimal digits (Newton iteration on the Legendre polynomial Pₙ on [−1, 1],
//! wᵢ = 2 / ((1 − tᵢ²) Pₙ′(tᵢ)²), then mapped by ξ = (t + 1)/2, w ← w/2). In that precision the
//! weights sum to 1 and the rules integrate ξᵏ, k ≤ 2n − 1, to within 1e−45; after rounding to
//! f64 the sums are 1 to within one unit in the last place.

/// A Gauss–Legendre rule on [0, 1]: `points[i]` ∈ (0, 1) in increasing order, `weights[i]` > 0,
/// Σ weights = 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaussRule {
    /// Abscissae ξᵢ ∈ (0, 1), increasing.
    pub points: &'static [f64],
    /// Weights wᵢ > 0, summing to 1 (the length of the interval).
    pub weights: &'static [f64],
}

impl GaussRule {
    /// Number of points n.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Always false: every tabulated rule has at least one point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Highest polynomial degree integrated exactly, 2n − 1.
    pub fn exact_degree(&self) -> usize {
        2 * self.points.len() - 1
    }

    /// Σᵢ wᵢ f(ξᵢ) ≈ ∫₀¹ f(ξ) dξ.
    pub fn integrate<F: FnMut(f64) -> f64>(&self, mut f: F) -> f64 {
        self.points
            .iter()
            .zip(self.weights)
            .map(|(&xi, &w)| w * f(xi))
            .sum()
    }
}

/// The largest tabulated rule.
pub const MAX_POINTS: usize = 8;

/// The n-point Gauss–Legendre rule on [0, 1], n = 1..=8.
///
/// # Panics
/// If n is 0 or greater than [`MAX_POINTS`] (a programmer error: the quadrature orders are
/// fixed in the element code, never read from user input).
#[track_caller]
pub fn gauss_legendre(n: usize) -> GaussRule {
    let (points, weights): (&'static [f64], &'static [f64]) = match n {
        1 => (&P1, &W1),
        2 => (&P2, &W2),
        3 => (&P3, &W3),
        4 => (&P4, &W4),
        5 => (&P5, &W5),
        6 => (&P6, &W6),
        7 => (&P7, &W7),
        8 => (&P8, &W8),
        _ => panic!("gauss_legendre: n = {n} is outside the tabulated range 1..={MAX_POINTS}"),
    };
    GaussRule { points, weights }
}

/// 1-point rule (midpoint).
pub const P1: [f64; 1] = [0.5];
/// Weights of the 1-point rule.
pub const W1: [f64; 1] = [1.0];
/// 2-point rule: (1 ∓ 1/√3)/2.
pub const P2: [f64; 2] = [0.2113248654051871, 0.7886751345948129];
/// Weights of the 2-point rule.
pub const W2: [f64; 2] = [0.5, 0.5];
/// 3-point rule: (1 ∓ √(3/5))/2 and 1/2.
pub const P3: [f64; 3] = [0.11270166537925831, 0.5, 0.8872983346207417];
/// Weights of the 3-point rule: 5/18, 8/18, 5/18.
pub const W3: [f64; 3] = [0.2777777777777778, 0.4444444444444444, 0.2777777777777778];
/// 4-point rule.
pub const P4: [f64; 4] = [
    0.06943184420297371,
    0.33000947820757187,
    0.6699905217924281,
    0.9305681557970263,
];
/// Weights of the 4-point rule.
pub const W4: [f64; 4] = [
    0.17392742256872692,
    0.32607257743127305,
    0.32607257743127305,
    0.17392742256872692,
];
/// 5-point rule.
pub const P5: [f64; 5] = [
    0.046910077030668004,
    0.23076534494715845,
    0.5,
    0.7692346550528415,
    0.953089922969332,
];
/// Weights of the 5-point rule (the middle one is 64/225).
pub const W5: [f64; 5] = [
    0.11846344252809454,
    0.23931433524968324,
    0.28444444444444444,
    0.23931433524968324,
    0.11846344252809454,
];
/// 6-point rule.
pub const P6: [f64; 6] = [
    0.03376524289842399,
    0.16939530676686773,
    0.38069040695840156,
    0.6193095930415985,
    0.8306046932331322,
    0.966234757101576,
];
/// Weights of the 6-point rule.
pub const W6: [f64; 6] = [
    0.08566224618958518,
    0.1803807865240693,
    0.23395696728634552,
    0.23395696728634552,
    0.1803807865240693,
    0.08566224618958518,
];
/// 7-point rule.
pub const P7: [f64; 7] = [
    0.025446043828620736,
    0.12923440720030277,
    0.2970774243113014,
    0.5,
    0.7029225756886985,
    0.8707655927996972,
    0.9745539561713793,
];
/// Weights of the 7-point rule (the middle one is 256/1225).
pub const W7: [f64; 7] = [
    0.06474248308443485,
    0.13985269574463832,
    0.19091502525255946,
    0.2089795918367347,
    0.19091502525255946,
    0.13985269574463832,
    0.06474248308443485,
];
/// 8-point rule.
pub const P8: [f64; 8] = [
    0.019855071751231884,
    0.10166676129318664,
    0.2372337950418355,
    0.4082826787521751,
    0.591717321247825,
    0.7627662049581645,
    0.8983332387068134,
    0.9801449282487681,
];
/// Weights of the 8-point rule.
pub const W8: [f64; 8] = [
    0.05061426814518813,
    0.11119051722668724,
    0.15685332293894363,
    0.181341891689181,
    0.181341891689181,
    0.15685332293894363,
    0.11119051722668724,
    0.05061426814518813,
];
