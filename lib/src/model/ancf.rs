//! The ANCF cable element (paper Section 2.4, Eqs. 6–14).
//!
//! # Kinematics (Eqs. 6–8)
//!
//! An element of natural length l₀ has the 12 absolute nodal coordinates
//! e = [r₁, r₁ₓ, r₂, r₂ₓ] (Eq. 7): the positions of its two nodes and the slopes ∂r/∂x there,
//! x ∈ [0, l₀] the arc-length coordinate of the unstretched element. The centre line is
//! r(x) = S(ξ) e = Σₖ Sₖ(ξ) eₖ (Eq. 6), ξ = x/l₀, with the Hermite cubics (Eq. 8)
//!
//! ```text
//! S₁ = 1 − 3ξ² + 2ξ³,   S₂ = l₀(ξ − 2ξ² + ξ³),   S₃ = 3ξ² − 2ξ³,   S₄ = l₀(−ξ² + ξ³).
//! ```
//!
//! Below r′ = ∂r/∂x = Σ Sₖ′ eₖ and r″ = ∂²r/∂x² = Σ Sₖ″ eₖ, written a and b.
//!
//! # Mass (Eqs. 9–10)
//!
//! M = ρA ∫₀^{l₀} SᵀS dx, constant; in closed form (ρA l₀/420) [[156, 22l₀, 54, −13l₀],
//! [22l₀, 4l₀², 13l₀, −3l₀²], [54, 13l₀, 156, −22l₀], [−13l₀, −3l₀², −22l₀, 4l₀²]] ⊗ I₃.
//!
//! # Elastic energy (Eqs. 11–13)
//!
//! U = U_la + U_lb, U_la = ½ ∫ EA ε² dx and U_lb = ½ ∫ EI κ² dx with κ = |a × b|/|a|³
//! (Eq. 13; Eq. 11 prints dκ, the integral is over x). The axial strain ε is one of
//! ([`StrainMeasure`], `[tether] strain`):
//!
//! - **engineering** (default), ε = |a| − 1, ε̇ = âᵀȧ with â = a/|a|: a linear-elastic tether
//!   (Kevlar, Dyneema) whose force along the tangent is EA ε, the strain of the spring–damper
//!   models, so that the lumped-mass chain converges onto this cable under refinement;
//! - **green**, ε = ½(aᵀa − 1), ε̇ = aᵀȧ (paper Eq. 12). The force along the tangent is then
//!   N|a| = EA ε_e(1 + ε_e/2)(1 + ε_e) ≈ (1 + 3ε_e/2)·EA ε_e in the engineering strain ε_e:
//!   stiffer by 0.6–1.8 % at the paper's strains of 0.4–1.2 %.
//!
//! With `tension_only` (`[tether] tension_only`, default true) the axial force at a point is
//! N⁺ = ramp(EA ε + ηA ε̇) ≥ 0 ([`tension_ramp`]): the Kelvin–Voigt force where it pulls, zero
//! where it would push, switched smoothly over a band of width δ = EA·[`TENSION_ONLY_WIDTH`]
//! around N = 0 (force error ≤ δ/8 there, exact outside). The energy density is the integral
//! of the ramped elastic force over ε, so that the elastic force stays the exact gradient of
//! the energy. Bending is unchanged: a slack cable still resists bending. The tangents below
//! carry the ramp's slope dN⁺/dN on the terms from ∂N/∂e (continuous across the switch).
//!
//! Written without the cross product, κ² = g(a, b) = p/q³ with p = |a|²|b|² − (a·b)² and
//! q = |a|². Its derivatives, used for the force and the tangent:
//!
//! ```text
//! p_a = 2|b|² a − 2(a·b) b,             p_b = 2|a|² b − 2(a·b) a,
//! g_a = q⁻³ (p_a − 6 p a/q),            g_b = q⁻³ p_b,
//! g_aa = q⁻³ [2|b|² I − 2bbᵀ − (6/q)(p_a aᵀ + a p_aᵀ) + (48 p/q²) aaᵀ − (6p/q) I],
//! g_ab = q⁻³ [4abᵀ − 2baᵀ − 2(a·b) I − (6/q) a p_bᵀ],     (g_ab)ᵢⱼ = ∂²g/∂aᵢ∂bⱼ,
//! g_bb = q⁻³ [2|a|² I − 2aaᵀ].
//! ```
//!
//! Where |r′| < 10⁻⁶ (an element squeezed to a point, κ and â undefined) the bending
//! integrand, and the engineering-strain axial integrand, are taken as zero.
//!
//! # Internal force and tangents (Eq. 14)
//!
//! The equations of motion are M ë + f(e, ė) = Q_ext with the internal generalised force
//!
//! ```text
//! f = (∂U/∂e)ᵀ + ∫ ηA ε̇ (∂ε/∂e)ᵀ dx,
//! fₖ = ∫ N Sₖ′ ε_a dx + ½ EI ∫ (Sₖ′ g_a + Sₖ″ g_b) dx,   N = EA ε + ηA ε̇,
//! ```
//!
//! N being the axial force (tension positive) and ε_a = ∂ε/∂a (a for the Green strain, â for
//! the engineering strain). Eq. (14) is the elastic part (the paper's Q_e, with the sign
//! convention of the equation of motion here).
//!
//! # Bending damping
//!
//! A Kelvin–Voigt material, σ = E(ε + τ ε̇), damps bending with the same retardation time
//! τ = η/E as stretching: M = EI(κ + τ κ̇). Here it enters in its linearised form: the bending
//! force f_b = ½EI ∫ (Sₖ′ g_a + Sₖ″ g_b) dx becomes f_b + τ ḟ_b, ḟ_b = K_b ė (K_b the bending
//! part of K), with τ = ηI/EI ([`AncfCable::damping_ei`]; `[tether] bending_damping`, by
//! default ηI = EI·ηA/EA). At a point, τ ḟ_b is τ times the Hessian of ½EI κ² applied to
//! (ȧ, ḃ). About a straight state C = τK, stiffness-proportional (Rayleigh) damping, so every
//! small-amplitude mode has ζ = τω/2 (test
//! `one_retardation_time_damps_in_proportion_to_stiffness_at_rest`). Without it the tether's
//! transverse (bending-dominated) modes have no damping at all and keep what snaps and the
//! bodies' motion feed into them. Like Rayleigh damping it is not frame-indifferent: a bent
//! element in rigid rotation Ω about the normal of its plane gains energy at 2τΩ²U_b (U_b its
//! bending energy; test `bending_damping_under_rigid_rotation_gains_two_tau_omega_squared_of_the_bending_energy`),
//! about 1e−5 U_b per second for Kevlar (τ ≈ 6e−4 s) at 0.1 rad/s.
//!
//! # Tangents
//!
//! The 3 × 3 blocks of the tangents K = ∂f/∂e and C = ∂f/∂ė are
//!
//! ```text
//! K_km = ∫ Sₖ′Sₘ′ H_a dx
//!      + ½ EI ∫ (Sₖ′Sₘ′ g_aa + Sₖ′Sₘ″ g_ab + Sₖ″Sₘ′ g_abᵀ + Sₖ″Sₘ″ g_bb) dx,
//! C_km = ∫ Sₖ′Sₘ′ ηA ε_a ε_aᵀ dx,
//! green:        H_a = EA aaᵀ + N I + ηA aȧᵀ,
//! engineering:  H_a = EA ââᵀ + (N/|a|) P + (ηA/|a|) â (Pȧ)ᵀ,   P = I − ââᵀ,
//! ```
//!
//! (tension-only: N → N⁺ and the EA and ηA terms times dN⁺/dN). The Green line is Eq. (33) with the damping
//! terms added; the damping term makes K unsymmetric when ė ≠ 0. C and the elastic K (ė = 0)
//! are symmetric. The bending damping adds τ·(the bending blocks) to C and, to K, τ times the
//! derivative of the bending blocks along ė (by the symmetry of the energy's third
//! derivatives, ∂(K_b ė)/∂e is K_b's directional derivative along ė), taken by central
//! differences of the blocks at ±[`BENDING_RATE_STEP`]·|a| along (ȧ, ḃ): exact in b, in
//! which the blocks are quadratic, and within about 1e−10 relative in a.
//!
//! # Quadrature
//!
//! Integrals over the element are Gauss–Legendre sums, ∫₀^{l₀} F dx ≈ l₀ Σᵢ wᵢ F(ξᵢ).
//!
//! - **Axial: 5 points, exact for the Green strain.** a is quadratic in ξ, so ε_G, ε̇ and N are
//!   quartic and the axial energy density ε², the force integrand N Sₖ′ a and the tangent
//!   integrands are polynomials of degree 8: the 5-point rule (exact to degree 9) integrates
//!   them exactly. The engineering strain |a| − 1 is not polynomial (nor is a tension-only
//!   integrand across a switch); the same 5 points are used, the energy and force staying
//!   each other's exact gradient under the rule. The test
//!   `axial_quadrature_is_exact_with_five_points` shows 5 and 8 points agree to round-off
//!   (worst relative difference 1.5e−15 over energy, force, K and C on strongly deformed
//!   states) while 4 points miss by 1e−2.
//! - **Bending: [`BENDING_GAUSS_POINTS`] = 5 points, the axial points.** The integrand
//!   κ² = p/q³ is rational, so no rule is exact; with the stretch varying along the element
//!   the factor |r′|⁻⁶ converges slowly. Relative errors of the bending energy / force /
//!   tangent against a converged reference (8 points on each of 64 sub-intervals), element
//!   l₀ = 2.25/7 m stretched 1 % (test `bending_quadrature_convergence`):
//!
//!   | points | planar arch, κl₀ ≈ 0.5 | 3-D twisted, κl₀ = 0.4–1.1 | random state, κl₀ ≤ 0.65 |
//!   |--------|------------------------|----------------------------|--------------------------|
//!   | 2      | 9e−4 / 9e−2 / 1e−1     | 1e−2 / 3e−1 / 3e−1         | 5e−2 / 1e−1 / 2e−1       |
//!   | 3      | 8e−6 / 7e−4 / 5e−3     | 1e−2 / 3e−2 / 1e−1         | 4e−3 / 1e−2 / 3e−2       |
//!   | 4      | 4e−7 / 3e−5 / 3e−5     | 3e−4 / 5e−3 / 1e−2         | 3e−4 / 9e−4 / 3e−3       |
//!   | 5      | 3e−9 / 8e−7 / 3e−6     | 9e−5 / 4e−4 / 2e−3         | 2e−5 / 6e−5 / 3e−4       |
//!   | 8      | 2e−16 / 2e−12 / 2e−11  | 4e−8 / 5e−7 / 2e−6         | 6e−9 / 2e−8 / 1e−7       |
//!
//!   3 points are not enough (1–10 % in force and tangent). 4 points leave up to 0.5 % in
//!   the force and 1 % in the tangent of 3-D curved states; 5 points cut that by 10× (≤ 4e−4
//!   force, 2e−3 tangent), far below the Hermite cubic's own curvature error at such
//!   curvatures (≈ 0.08 (κl₀)², i.e. 2 % at κl₀ = 0.5, test
//!   `circular_arc_has_curvature_one_over_radius`). The deciding fact is cost: on the 5
//!   axial points a, r′ and the shape derivatives are already computed, so axial and bending
//!   run in **one fused pass** that scatters into K once per point. Measured (release, one
//!   core, random states, paper material): force only 120 ns per element fused 5/5 vs 131 ns
//!   for 5 axial + 4 bending points in two passes (113 ns for 5 + 3, 145 ns for 6/6); force
//!   and tangents 805 ns vs 829 ns (762 ns for 5 + 3, 898 ns for 6/6). 5 shared points are
//!   thus cheaper than 5 + 4 and more accurate. For the paper's tether the bending terms are
//!   in any case small beside the axial ones (EI/(EA l₀²) ≈ 1.5e−5 at d = 5 mm) except where
//!   the tether is slack. [`AncfCable::evaluate_with_rules`] accepts other rules (two passes
//!   when they differ) for such studies.
//!
//! The shape-function derivatives at a Gauss point are computed from ξ (about 20 flops, no
//! tables, no allocation); everything is fixed-size. Since S₃ = 1 − S₁, the force rows and
//! the tangent rows and columns of node 2's position are the negatives of node 1's: they are
//! copied once after the quadrature instead of being summed (9 of the 16 3 × 3 blocks are
//! accumulated).

use nalgebra::{Matrix3, Matrix4, SMatrix, SVector, Vector3};

use crate::config::{StrainMeasure, TetherMaterial};
use crate::math::gauss::{gauss_legendre, GaussRule};

/// The 12 nodal coordinates e = [r₁, r₁ₓ, r₂, r₂ₓ] of one element (m, –, m, –), or a force /
/// velocity vector over them.
pub type ElementVector = SVector<f64, 12>;
/// A 12 × 12 element matrix (mass, stiffness, damping).
pub type ElementMatrix = SMatrix<f64, 12, 12>;

/// Gauss points for the axial integrals: exact for the degree-8 polynomial integrands.
pub const AXIAL_GAUSS_POINTS: usize = 5;
/// Gauss points for the bending integrals (rational integrand): chosen on the measured
/// convergence given in the module documentation.
pub const BENDING_GAUSS_POINTS: usize = 5;

/// Width δ of the tension-only cable's smoothed switch, as a strain: δ = EA × 1e−9
/// ([`tension_ramp`]). Outside ±δ/2 of N = 0 the law is exact; inside, the force is at most
/// δ/8 above max(N, 0): 1.1e−7 N for the paper's tether (EA = 875 N), 0.032 N for the Kevlar
/// tether (EA = 2.6e8 N, whose smallest impact peaks in the Fig. 18 sweep are 6 N).
pub const TENSION_ONLY_WIDTH: f64 = 1e-9;

/// The tension-only law: the axial force N ↦ (N⁺, dN⁺/dN), a C¹ ramp of width δ around
/// N = 0: N⁺ = N for N ≥ δ/2, (N + δ/2)²/(2δ) for |N| < δ/2, 0 for N ≤ −δ/2. Never negative,
/// exact outside the band, continuous slope, so Newton's iteration and the finite-difference
/// Jacobian see the same smooth law on both sides of the switch.
#[inline(always)]
pub fn tension_ramp(n: f64, width: f64) -> (f64, f64) {
    let half = 0.5 * width;
    if n >= half {
        (n, 1.0)
    } else if n > -half {
        let t = n + half;
        (t * t / (2.0 * width), t / width)
    } else {
        (0.0, 0.0)
    }
}

/// Below this value of |r′|² the bending integrand is taken as zero (curvature undefined).
const MIN_SLOPE_SQUARED: f64 = 1e-12;

/// One ANCF cable element (paper Eqs. 6–14). Units SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AncfCable {
    /// Natural length l₀, m (> 0).
    pub length: f64,
    /// Axial stiffness EA, N.
    pub ea: f64,
    /// Bending stiffness EI, N·m². Zero skips the bending integrals (axial-only cable).
    pub ei: f64,
    /// Mass per unit length ρA, kg/m.
    pub mass_per_length: f64,
    /// Kelvin–Voigt axial damping ηA, N·s (axial force per unit strain rate).
    pub damping_ea: f64,
    /// Kelvin–Voigt bending damping ηI, N·m²·s: the bending force is f_b + τ ḟ_b with the
    /// retardation time τ = ηI/EI (module documentation). Zero: undamped bending.
    pub damping_ei: f64,
    /// The axial strain measure.
    pub strain: StrainMeasure,
    /// Whether the axial force is tension-only (N ≥ 0 at every point).
    pub tension_only: bool,
}

/// The axial terms at one point (module documentation): the axial force N, the force
/// coefficient N ε_a of Sₖ′ and, with tangents, H_a and ηA ε_a ε_aᵀ (times dN⁺/dN).
#[derive(Debug, Clone, Copy, Default)]
struct AxialPoint {
    n: f64,
    force: Vector3<f64>,
    h_a: Matrix3<f64>,
    c_a: Matrix3<f64>,
}

/// The result of [`AncfCable::evaluate`]: internal force and, on request, its tangents.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AncfEval {
    /// Internal generalised force f (N for position rows, N·m for slope rows).
    pub force: ElementVector,
    /// K = ∂f/∂e.
    pub stiffness: ElementMatrix,
    /// C = ∂f/∂ė.
    pub damping: ElementMatrix,
}

/// The coordinate blocks whose shape functions are independent: r₁, r₁ₓ, r₂ₓ. Block 2 (r₂)
/// has S₃′ = −S₁′, S₃″ = −S₁″, so its force and tangent rows/columns are mirrored.
const INDEPENDENT: [usize; 3] = [0, 1, 3];

/// Fills block row and column 2 of an element matrix from block row and column 0:
/// M₂ₘ = −M₀ₘ, Mₖ₂ = −Mₖ₀ (k, m ≠ 2), M₂₂ = M₀₀.
#[inline(always)]
fn mirror_node_two(m: &mut ElementMatrix) {
    for j in INDEPENDENT {
        let row = m.fixed_view::<3, 3>(0, 3 * j).into_owned();
        m.fixed_view_mut::<3, 3>(6, 3 * j).copy_from(&(-row));
        let col = m.fixed_view::<3, 3>(3 * j, 0).into_owned();
        m.fixed_view_mut::<3, 3>(3 * j, 6).copy_from(&(-col));
    }
    let corner = m.fixed_view::<3, 3>(0, 0).into_owned();
    m.fixed_view_mut::<3, 3>(6, 6).copy_from(&corner);
}

/// The 3-vector block k (0..4) of an element vector.
#[inline(always)]
fn block(e: &ElementVector, k: usize) -> Vector3<f64> {
    e.fixed_rows::<3>(3 * k).into_owned()
}

/// Σₖ sₖ eₖ.
#[inline(always)]
fn combine(e: &ElementVector, s: &[f64; 4]) -> Vector3<f64> {
    block(e, 0) * s[0] + block(e, 1) * s[1] + block(e, 2) * s[2] + block(e, 3) * s[3]
}

/// The relative step of the central differences that give the bending damping's stiffness
/// term: (a, b) moves by this fraction of |a| along (ȧ, ḃ).
pub const BENDING_RATE_STEP: f64 = 1e-6;

/// One point's bending terms: the gradient (g_a, g_b) and, with `hessian`, the blocks H_aa,
/// H_ab, H_bb of `weight`·κ²(a, b) (module documentation; zero blocks without `hessian`).
struct BendingPoint {
    g_a: Vector3<f64>,
    g_b: Vector3<f64>,
    h_aa: Matrix3<f64>,
    h_ab: Matrix3<f64>,
    h_bb: Matrix3<f64>,
}

/// The scalars and vectors of κ² = p/q³ at one point that its gradient, Hessian and
/// Hessian-vector product share (module documentation), with c = weight·q⁻³.
struct BendingTerms {
    q: f64,
    bb: f64,
    ab: f64,
    p: f64,
    inv_q: f64,
    c: f64,
    p_a: Vector3<f64>,
    p_b: Vector3<f64>,
}

impl BendingTerms {
    #[inline(always)]
    fn new(a: &Vector3<f64>, b: &Vector3<f64>, weight: f64) -> Self {
        let q = a.norm_squared();
        let bb = b.norm_squared();
        let ab = a.dot(b);
        let inv_q = 1.0 / q;
        BendingTerms {
            q,
            bb,
            ab,
            p: q * bb - ab * ab,
            inv_q,
            c: weight * inv_q * inv_q * inv_q,
            p_a: a * (2.0 * bb) - b * (2.0 * ab),
            p_b: b * (2.0 * q) - a * (2.0 * ab),
        }
    }
}

/// The [`BendingPoint`] at (a, b) from its terms `t` there.
#[inline(always)]
fn bending_point(
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    t: &BendingTerms,
    hessian: bool,
) -> BendingPoint {
    let (q, bb, ab, p, inv_q, c) = (t.q, t.bb, t.ab, t.p, t.inv_q, t.c);
    let (p_a, p_b) = (t.p_a, t.p_b);
    let mut out = BendingPoint {
        g_a: (p_a - a * (6.0 * p * inv_q)) * c,
        g_b: p_b * c,
        h_aa: Matrix3::zeros(),
        h_ab: Matrix3::zeros(),
        h_bb: Matrix3::zeros(),
    };
    if hessian {
        let aat = a * a.transpose();
        let mut g_aa = (b * b.transpose()) * (-2.0)
            - (p_a * a.transpose() + a * p_a.transpose()) * (6.0 * inv_q)
            + aat * (48.0 * p * inv_q * inv_q);
        let mut g_ab =
            a * b.transpose() * 4.0 - b * a.transpose() * 2.0 - a * p_b.transpose() * (6.0 * inv_q);
        let mut g_bb = aat * (-2.0);
        let diag_aa = 2.0 * bb - 6.0 * p * inv_q;
        for d in 0..3 {
            g_aa[(d, d)] += diag_aa;
            g_ab[(d, d)] -= 2.0 * ab;
            g_bb[(d, d)] += 2.0 * q;
        }
        out.h_aa = g_aa * c;
        out.h_ab = g_ab * c;
        out.h_bb = g_bb * c;
    }
    out
}

/// The Hessian of `weight`·κ²(a, b) (`t` its terms at (a, b)) times (ȧ, ḃ), without forming it: the rate of the
/// point's bending force coefficients (g_a, g_b) along the motion (module documentation).
#[inline(always)]
fn bending_rate(
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    ad: &Vector3<f64>,
    bd: &Vector3<f64>,
    t: &BendingTerms,
) -> (Vector3<f64>, Vector3<f64>) {
    let (q, bb, ab, p, inv_q, c) = (t.q, t.bb, t.ab, t.p, t.inv_q, t.c);
    let (p_a, p_b) = (t.p_a, t.p_b);
    let (a_ad, b_ad, pa_ad) = (a.dot(ad), b.dot(ad), p_a.dot(ad));
    let (a_bd, b_bd, pb_bd) = (a.dot(bd), b.dot(bd), p_b.dot(bd));
    // g_aa ȧ + g_ab ḃ and g_abᵀ ȧ + g_bb ḃ.
    let along_a = b * (-2.0 * b_ad) - (p_a * a_ad + a * pa_ad) * (6.0 * inv_q)
        + a * (48.0 * p * inv_q * inv_q * a_ad)
        + ad * (2.0 * bb - 6.0 * p * inv_q)
        + a * (4.0 * b_bd)
        - b * (2.0 * a_bd)
        - a * (6.0 * inv_q * pb_bd)
        - bd * (2.0 * ab);
    let along_b =
        b * (4.0 * a_ad) - a * (2.0 * b_ad) - p_b * (6.0 * inv_q * a_ad) - ad * (2.0 * ab)
            + a * (-2.0 * a_bd)
            + bd * (2.0 * q);
    (along_a * c, along_b * c)
}

impl AncfCable {
    /// An element of natural length `length` (m) of the given material: EA, EI = bending
    /// stiffness, ρA, ηA.
    ///
    /// # Panics
    /// If `length` is not positive and finite (programmer error: validated in the
    /// configuration).
    #[track_caller]
    pub fn from_material(material: &TetherMaterial, length: f64) -> Self {
        assert!(
            length > 0.0 && length.is_finite(),
            "AncfCable::from_material: element length {length} m must be positive"
        );
        Self {
            length,
            ea: material.ea(),
            ei: material.bending_stiffness,
            mass_per_length: material.mass_per_length(),
            damping_ea: material.damping_ea,
            damping_ei: material.damping_ei,
            strain: material.strain,
            tension_only: material.tension_only,
        }
    }

    /// The shape functions S₁..S₄ of Eq. (8) at ξ = x/l₀ (S₂, S₄ carry the factor l₀, m).
    #[inline]
    pub fn shape_functions(&self, xi: f64) -> [f64; 4] {
        let l = self.length;
        let xi2 = xi * xi;
        let xi3 = xi2 * xi;
        [
            1.0 - 3.0 * xi2 + 2.0 * xi3,
            l * (xi - 2.0 * xi2 + xi3),
            3.0 * xi2 - 2.0 * xi3,
            l * (xi3 - xi2),
        ]
    }

    /// ∂Sₖ/∂x at ξ (1/m for k = 1, 3; dimensionless for k = 2, 4).
    #[inline]
    pub fn shape_derivatives(&self, xi: f64) -> [f64; 4] {
        let inv_l = 1.0 / self.length;
        let t = 6.0 * (xi * xi - xi) * inv_l;
        [t, 1.0 - 4.0 * xi + 3.0 * xi * xi, -t, (3.0 * xi - 2.0) * xi]
    }

    /// ∂²Sₖ/∂x² at ξ (1/m² for k = 1, 3; 1/m for k = 2, 4).
    #[inline]
    pub fn shape_second_derivatives(&self, xi: f64) -> [f64; 4] {
        let inv_l = 1.0 / self.length;
        let t = (12.0 * xi - 6.0) * inv_l * inv_l;
        [t, (6.0 * xi - 4.0) * inv_l, -t, (6.0 * xi - 2.0) * inv_l]
    }

    /// r(ξ) = S(ξ) e (Eq. 6), m.
    #[inline]
    pub fn position(&self, e: &ElementVector, xi: f64) -> Vector3<f64> {
        combine(e, &self.shape_functions(xi))
    }

    /// r′(ξ) = ∂r/∂x (dimensionless; |r′| = 1 + engineering strain).
    #[inline]
    pub fn slope(&self, e: &ElementVector, xi: f64) -> Vector3<f64> {
        combine(e, &self.shape_derivatives(xi))
    }

    /// r″(ξ) = ∂²r/∂x², 1/m.
    #[inline]
    pub fn second_derivative(&self, e: &ElementVector, xi: f64) -> Vector3<f64> {
        combine(e, &self.shape_second_derivatives(xi))
    }

    /// The straight element from `p0` to `p1` with natural length `length`:
    /// r(x) = p0 + (p1 − p0) x/l₀, both slopes (p1 − p0)/l₀. Stress-free iff |p1 − p0| = l₀.
    pub fn straight(p0: &Vector3<f64>, p1: &Vector3<f64>, length: f64) -> ElementVector {
        let slope = (p1 - p0) / length;
        let mut e = ElementVector::zeros();
        e.fixed_rows_mut::<3>(0).copy_from(p0);
        e.fixed_rows_mut::<3>(3).copy_from(&slope);
        e.fixed_rows_mut::<3>(6).copy_from(p1);
        e.fixed_rows_mut::<3>(9).copy_from(&slope);
        e
    }

    /// The 4 × 4 scalar consistent mass ρA ∫ SₖSₘ dx, kg (and kg·m, kg·m² in the slope
    /// rows/columns); the element mass matrix is this ⊗ I₃.
    pub fn mass_matrix_scalar(&self) -> Matrix4<f64> {
        let l = self.length;
        let l2 = l * l;
        Matrix4::new(
            156.0,
            22.0 * l,
            54.0,
            -13.0 * l,
            22.0 * l,
            4.0 * l2,
            13.0 * l,
            -3.0 * l2,
            54.0,
            13.0 * l,
            156.0,
            -22.0 * l,
            -13.0 * l,
            -3.0 * l2,
            -22.0 * l,
            4.0 * l2,
        ) * (self.mass_per_length * l / 420.0)
    }

    /// The exact consistent mass matrix ρA ∫₀^{l₀} SᵀS dx (Eq. 10), closed form (see the
    /// module documentation). Constant, symmetric positive definite.
    pub fn mass_matrix(&self) -> ElementMatrix {
        let m4 = self.mass_matrix_scalar();
        let mut m = ElementMatrix::zeros();
        for k in 0..4 {
            for j in 0..4 {
                for d in 0..3 {
                    m[(3 * k + d, 3 * j + d)] = m4[(k, j)];
                }
            }
        }
        m
    }

    /// Axial strain at ξ: |r′| − 1 (engineering) or ½(r′ᵀr′ − 1) (Green, Eq. 12).
    #[inline]
    pub fn axial_strain(&self, e: &ElementVector, xi: f64) -> f64 {
        self.strain_of(&self.slope(e, xi))
    }

    #[inline(always)]
    fn strain_of(&self, a: &Vector3<f64>) -> f64 {
        match self.strain {
            StrainMeasure::Engineering => a.norm() - 1.0,
            StrainMeasure::Green => 0.5 * (a.norm_squared() - 1.0),
        }
    }

    /// Axial force N at ξ, N: EA ε + ηA ε̇ (ε̇ = ∂ε/∂a · ṙ′), through [`tension_ramp`] for a
    /// tension-only cable. Tension positive; with `tension_only = false` also compression.
    #[inline]
    pub fn axial_force(&self, e: &ElementVector, edot: &ElementVector, xi: f64) -> f64 {
        let s1 = self.shape_derivatives(xi);
        self.axial_point(&combine(e, &s1), &combine(edot, &s1), false)
            .n
    }

    /// Axial force at ξ before the tension-only ramp, N: EA ε + ηA ε̇, negative in compression
    /// whatever `tension_only` says (what the slack/taut events watch, `crate::events`).
    #[inline]
    pub fn axial_force_unramped(&self, e: &ElementVector, edot: &ElementVector, xi: f64) -> f64 {
        let raw = AncfCable {
            tension_only: false,
            ..*self
        };
        raw.axial_force(e, edot, xi)
    }

    /// The axial terms at a point with slope a and slope rate ȧ (module documentation).
    #[inline(always)]
    fn axial_point(&self, a: &Vector3<f64>, adot: &Vector3<f64>, tangent: bool) -> AxialPoint {
        let (ea, eta) = (self.ea, self.damping_ea);
        // ε_a = ∂ε/∂a, the strain rate ε̇ = ε_aᵀȧ, and for the tangent ∂ε_a/∂a and ∂ε̇/∂a.
        let (eps, eps_a, rate, len) = match self.strain {
            StrainMeasure::Green => (0.5 * (a.norm_squared() - 1.0), *a, a.dot(adot), 1.0),
            StrainMeasure::Engineering => {
                let q = a.norm_squared();
                if q < MIN_SLOPE_SQUARED {
                    return AxialPoint::default();
                }
                let len = q.sqrt();
                let unit = a / len;
                (len - 1.0, unit, unit.dot(adot), len)
            }
        };
        let raw = ea * eps + eta * rate;
        let (n, slope) = if self.tension_only {
            tension_ramp(raw, ea * TENSION_ONLY_WIDTH)
        } else {
            (raw, 1.0)
        };
        if n == 0.0 && slope == 0.0 {
            return AxialPoint::default();
        }
        let mut p = AxialPoint {
            n,
            force: eps_a * n,
            ..AxialPoint::default()
        };
        if tangent {
            let outer = eps_a * eps_a.transpose();
            match self.strain {
                StrainMeasure::Green => {
                    p.h_a =
                        (outer * ea + a * adot.transpose() * eta) * slope + Matrix3::identity() * n;
                }
                StrainMeasure::Engineering => {
                    let projector = Matrix3::identity() - outer;
                    let inv_len = 1.0 / len;
                    p.h_a = (outer * ea + eps_a * (projector * adot).transpose() * (eta * inv_len))
                        * slope
                        + projector * (n * inv_len);
                }
            }
            p.c_a = outer * (eta * slope);
        }
        p
    }

    /// The axial strain-energy density per unit length, J/m: ½EA ε², or for a tension-only
    /// cable the integral of the ramped force ([`tension_ramp`]) over ε (damping aside):
    /// ½EA ε² + δ²/(24 EA) above the band, (EA ε + δ/2)³/(6δ EA) in it, 0 below.
    #[inline(always)]
    fn axial_energy_density(&self, eps: f64) -> f64 {
        let ea = self.ea;
        let n = ea * eps;
        if !self.tension_only {
            return 0.5 * n * eps;
        }
        let width = ea * TENSION_ONLY_WIDTH;
        if n >= 0.5 * width {
            0.5 * n * eps + width * width / (24.0 * ea)
        } else if n > -0.5 * width {
            let t = n + 0.5 * width;
            t * t * t / (6.0 * width * ea)
        } else {
            0.0
        }
    }

    /// Curvature κ = |r′ × r″|/|r′|³ at ξ (Eq. 13), 1/m; 0 where |r′| < 10⁻⁶.
    #[inline]
    pub fn curvature(&self, e: &ElementVector, xi: f64) -> f64 {
        let a = self.slope(e, xi);
        let b = self.second_derivative(e, xi);
        let q = a.norm_squared();
        if q < MIN_SLOPE_SQUARED {
            return 0.0;
        }
        a.cross(&b).norm() / (q * q.sqrt())
    }

    /// Axial strain energy U_la = ½ ∫ EA ε² dx (Eq. 11) with the 5-point rule (exact), J.
    pub fn axial_energy(&self, e: &ElementVector) -> f64 {
        self.axial_energy_with_rule(e, &gauss_legendre(AXIAL_GAUSS_POINTS))
    }

    /// Bending strain energy U_lb = ½ ∫ EI κ² dx (Eq. 11) with [`BENDING_GAUSS_POINTS`], J.
    pub fn bending_energy(&self, e: &ElementVector) -> f64 {
        self.bending_energy_with_rule(e, &gauss_legendre(BENDING_GAUSS_POINTS))
    }

    /// U = U_la + U_lb (Eq. 11), J, by the same quadrature as [`Self::evaluate`], so that the
    /// force is exactly the gradient of this energy.
    pub fn strain_energy(&self, e: &ElementVector) -> f64 {
        self.axial_energy(e) + self.bending_energy(e)
    }

    /// U_la with a given rule (quadrature studies).
    pub fn axial_energy_with_rule(&self, e: &ElementVector, rule: &GaussRule) -> f64 {
        let sum = rule.integrate(|xi| self.axial_energy_density(self.axial_strain(e, xi)));
        self.length * sum
    }

    /// U_lb with a given rule (quadrature studies).
    pub fn bending_energy_with_rule(&self, e: &ElementVector, rule: &GaussRule) -> f64 {
        if self.ei == 0.0 {
            return 0.0;
        }
        let sum = rule.integrate(|xi| {
            let k = self.curvature(e, xi);
            k * k
        });
        0.5 * self.ei * self.length * sum
    }

    /// Internal force f (and with `tangent`, K = ∂f/∂e and C = ∂f/∂ė), see the module
    /// documentation for the equations (Eq. 14 plus axial Kelvin–Voigt damping).
    ///
    /// `out.force` is always overwritten; `out.stiffness` and `out.damping` are overwritten
    /// only when `tangent` is true and left untouched otherwise.
    #[inline]
    pub fn evaluate(
        &self,
        e: &ElementVector,
        edot: &ElementVector,
        tangent: bool,
        out: &mut AncfEval,
    ) {
        self.evaluate_with_rules(
            e,
            edot,
            tangent,
            &gauss_legendre(AXIAL_GAUSS_POINTS),
            &gauss_legendre(BENDING_GAUSS_POINTS),
            out,
        );
    }

    /// As [`Self::evaluate`] with given axial and bending rules (quadrature studies). When both
    /// are the same rule the integrals run in one fused pass, otherwise in two.
    pub fn evaluate_with_rules(
        &self,
        e: &ElementVector,
        edot: &ElementVector,
        tangent: bool,
        axial: &GaussRule,
        bending: &GaussRule,
        out: &mut AncfEval,
    ) {
        out.force.fill(0.0);
        if tangent {
            out.stiffness.fill(0.0);
            out.damping.fill(0.0);
        }
        let with_bending = self.ei != 0.0;
        if !with_bending || axial.points == bending.points {
            self.accumulate(e, edot, tangent, axial, true, with_bending, out);
        } else {
            self.accumulate(e, edot, tangent, axial, true, false, out);
            self.accumulate(e, edot, tangent, bending, false, true, out);
        }
        // S₃′ = −S₁′ and S₃″ = −S₁″ (translation invariance): the rows and columns of node 2's
        // position are the negatives of node 1's. `accumulate` skips them; fill them here
        // (bitwise what the direct sums would give, since negation is exact).
        let f0 = out.force.fixed_rows::<3>(0).into_owned();
        out.force.fixed_rows_mut::<3>(6).copy_from(&(-f0));
        if tangent {
            mirror_node_two(&mut out.stiffness);
            mirror_node_two(&mut out.damping);
        }
    }

    /// Convenience: the internal force f(e, ė) alone.
    pub fn internal_force(&self, e: &ElementVector, edot: &ElementVector) -> ElementVector {
        let mut out = AncfEval::default();
        self.evaluate(e, edot, false, &mut out);
        out.force
    }

    /// Adds the axial and/or bending integrals over `rule` to `out` (see the module
    /// documentation for the integrands). At each point the 3-vectors multiplying Sₖ′ and Sₖ″
    /// in fₖ and the 3 × 3 blocks H_aa, H_ab, H_bb multiplying Sₖ′Sₘ′, Sₖ′Sₘ″, Sₖ″Sₘ″ in K_km
    /// are formed once, then scattered to the 4 × 4 blocks.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn accumulate(
        &self,
        e: &ElementVector,
        edot: &ElementVector,
        tangent: bool,
        rule: &GaussRule,
        axial: bool,
        bending: bool,
        out: &mut AncfEval,
    ) {
        let half_ei = 0.5 * self.ei;
        for (&xi, &w) in rule.points.iter().zip(rule.weights) {
            let wt = w * self.length;
            let s1 = self.shape_derivatives(xi);
            let a = combine(e, &s1);
            let q = a.norm_squared();
            // Coefficients of Sₖ′ and Sₖ″ in the force, and of the shape products in K and C.
            let mut fa = Vector3::zeros();
            let mut fb = Vector3::zeros();
            let mut h_aa = Matrix3::zeros();
            let mut h_ab = Matrix3::zeros();
            let mut h_bb = Matrix3::zeros();
            let mut c_aa = Matrix3::zeros();
            let mut s2 = [0.0; 4];
            if axial {
                let p = self.axial_point(&a, &combine(edot, &s1), tangent);
                fa += p.force * wt;
                if tangent {
                    h_aa += p.h_a * wt;
                    c_aa = p.c_a * wt;
                }
            }
            let bending_here = bending && q >= MIN_SLOPE_SQUARED;
            if !axial && !bending_here {
                continue;
            }
            // Bending damping blocks τ·H (C) of this point.
            let mut d_aa = Matrix3::zeros();
            let mut d_ab = Matrix3::zeros();
            let mut d_bb = Matrix3::zeros();
            let damped_here = bending_here && self.damping_ei > 0.0;
            if bending_here {
                s2 = self.shape_second_derivatives(xi);
                let b = combine(e, &s2);
                // ½EI·w·l₀, the factor of κ² in this point's energy.
                let weight = half_ei * wt;
                let terms = BendingTerms::new(&a, &b, weight);
                let point = bending_point(&a, &b, &terms, tangent);
                fa += point.g_a;
                fb = point.g_b;
                h_aa += point.h_aa;
                h_ab = point.h_ab;
                h_bb = point.h_bb;
                if damped_here {
                    // f_b + τ ḟ_b: ḟ_b = K_b ė, point by point H·(ȧ, ḃ).
                    let tau = self.damping_ei / self.ei;
                    let (ad, bd) = (combine(edot, &s1), combine(edot, &s2));
                    let (ha, hb) = bending_rate(&a, &b, &ad, &bd, &terms);
                    fa += ha * tau;
                    fb += hb * tau;
                    if tangent {
                        d_aa = point.h_aa * tau;
                        d_ab = point.h_ab * tau;
                        d_bb = point.h_bb * tau;
                        // ∂(τ K_b ė)/∂e = τ · (the derivative of K_b along ė), by the symmetry of
                        // the third derivatives of the energy; central differences of H along
                        // (ȧ, ḃ), exact for H's quadratic dependence on b.
                        let speed = ad.norm().max(bd.norm() * self.length);
                        if speed > 0.0 {
                            let step = BENDING_RATE_STEP * q.sqrt() / speed;
                            let shifted = |h: f64| {
                                let (a, b) = (a + ad * h, b + bd * h);
                                bending_point(&a, &b, &BendingTerms::new(&a, &b, weight), true)
                            };
                            let (plus, minus) = (shifted(step), shifted(-step));
                            let scale = tau / (2.0 * step);
                            h_aa += (plus.h_aa - minus.h_aa) * scale;
                            h_ab += (plus.h_ab - minus.h_ab) * scale;
                            h_bb += (plus.h_bb - minus.h_bb) * scale;
                        }
                    }
                }
            }
            for k in INDEPENDENT {
                let mut fk = out.force.fixed_rows_mut::<3>(3 * k);
                fk += fa * s1[k] + fb * s2[k];
            }
            if !tangent {
                continue;
            }
            // K_km = (Sₖ′ H_aa + Sₖ″ H_abᵀ) Sₘ′ + (Sₖ′ H_ab + Sₖ″ H_bb) Sₘ″.
            let h_ba = h_ab.transpose();
            for k in INDEPENDENT {
                let row_a = h_aa * s1[k] + h_ba * s2[k];
                let row_b = h_ab * s1[k] + h_bb * s2[k];
                for m in INDEPENDENT {
                    let mut kb = out.stiffness.fixed_view_mut::<3, 3>(3 * k, 3 * m);
                    if bending_here {
                        kb += row_a * s1[m] + row_b * s2[m];
                    } else {
                        kb += row_a * s1[m];
                    }
                    if axial {
                        let mut cb = out.damping.fixed_view_mut::<3, 3>(3 * k, 3 * m);
                        // (s₁ₖ s₁ₘ) as one factor keeps C exactly symmetric.
                        cb += c_aa * (s1[k] * s1[m]);
                    }
                    if damped_here {
                        let mut cb = out.damping.fixed_view_mut::<3, 3>(3 * k, 3 * m);
                        // Summed as (aa + bb) + (ab + ba) with shape products as single
                        // factors, so that C stays exactly symmetric.
                        let cross = d_ab * (s1[k] * s2[m]) + d_ab.transpose() * (s2[k] * s1[m]);
                        cb += (d_aa * (s1[k] * s1[m]) + d_bb * (s2[k] * s2[m])) + cross;
                    }
                }
            }
        }
    }
}
