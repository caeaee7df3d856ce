//! Per-element tests of the tether kernels: Gauss rules, the tension-only spring–damper
//! (Eqs. 1, 5), mass lumping, and the ANCF cable element (Eqs. 6–14).
//!
//! Every comparison states its reference and why its tolerance is what it is. Finite
//! differences are central: for a step h the truncation error is ≈ h²|f‴|/6 and the rounding
//! error ≈ ε_mach|f|/h (ε_mach = 2.2e−16). Random states come from a fixed-seed LCG, so every
//! run checks the same states.

use std::f64::consts::PI;

use nalgebra::{DMatrix, Matrix3, Matrix4, Rotation3, Unit, Vector3};
use tether_dae::config::{Lumping, StrainMeasure, TetherMaterial};
use tether_dae::math::gauss::{gauss_legendre, GaussRule, MAX_POINTS};
use tether_dae::model::ancf::{
    tension_ramp, AXIAL_GAUSS_POINTS, BENDING_GAUSS_POINTS, TENSION_ONLY_WIDTH,
};
use tether_dae::model::{
    node_masses, node_masses_into, AncfCable, AncfEval, ElementMatrix, ElementVector, SpringDamper,
};

// ---------------------------------------------------------------------------------------------
// Fixtures
// ---------------------------------------------------------------------------------------------

/// Knuth's MMIX linear congruential generator: deterministic, no dependency.
struct Lcg(u64);

impl Lcg {
    fn next_f64(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
    fn vector(&mut self, half_width: f64) -> Vector3<f64> {
        Vector3::new(
            self.uniform(-half_width, half_width),
            self.uniform(-half_width, half_width),
            self.uniform(-half_width, half_width),
        )
    }
    fn unit(&mut self) -> Vector3<f64> {
        loop {
            let v = self.vector(1.0);
            let n = v.norm();
            if n > 0.1 && n < 1.0 {
                return v / n;
            }
        }
    }
    fn element_vector(&mut self, position: f64, slope: f64) -> ElementVector {
        let mut v = ElementVector::zeros();
        for k in 0..4 {
            let h = if k % 2 == 0 { position } else { slope };
            v.fixed_rows_mut::<3>(3 * k).copy_from(&self.vector(h));
        }
        v
    }
}

/// Table 1 of the paper with ρ = 429.3 kg/m³ (validation/NOTES.md, "Tether density of the paper's tether") and c = 0.1 N·s/m for the whole
/// L = 2.25 m tether, i.e. ηA = c·L.
fn paper_material() -> TetherMaterial {
    let d: f64 = 0.005;
    let e = 4.456e7;
    TetherMaterial {
        youngs_modulus: e,
        area: PI * d * d / 4.0,
        diameter: d,
        density: 429.3,
        damping_ea: 0.1 * 2.25,
        damping_ratio: None,
        bending_stiffness: e * PI * d.powi(4) / 64.0,
        damping_ei: e * PI * d.powi(4) / 64.0 * (0.1 * 2.25) / (e * PI * d * d / 4.0),
        strain: StrainMeasure::Green,
        tension_only: false,
    }
}

/// Paper length of one of 7 elements.
const L7: f64 = 2.25 / 7.0;

/// The four axial laws: (strain measure, tension-only).
const LAWS: [(StrainMeasure, bool); 4] = [
    (StrainMeasure::Green, false),
    (StrainMeasure::Green, true),
    (StrainMeasure::Engineering, false),
    (StrainMeasure::Engineering, true),
];

fn law_name(strain: StrainMeasure, tension_only: bool) -> String {
    let kind = if tension_only {
        "tension-only"
    } else {
        "compression"
    };
    format!("{}/{kind}", strain.name())
}

/// Cables used by the force and tangent checks: the paper's tether (bending ~1e−6 of axial),
/// a pure-bending cable with bending damping (retardation time 0.3 s, so the bending terms are
/// checked on their own), and one whose bending, axial and damping terms are of similar size
/// (both retardation times 0.2 s); the first and last under each of the
/// four axial laws. The random states below are stretched, with some quadrature points
/// compressed, so the tension-only cables are checked on both sides of the switch.
fn test_cables() -> Vec<(String, AncfCable)> {
    let paper = AncfCable::from_material(&paper_material(), L7);
    let bending = AncfCable {
        ea: 0.0,
        damping_ea: 0.0,
        damping_ei: 0.3 * paper.ei,
        ..paper
    };
    let balanced = AncfCable {
        ei: 0.05 * paper.ea * L7 * L7,
        damping_ea: 0.2 * paper.ea,
        damping_ei: 0.2 * 0.05 * paper.ea * L7 * L7,
        ..paper
    };
    let mut out = vec![("bending".to_string(), bending)];
    for (base, cable) in [("paper", paper), ("balanced", balanced)] {
        for (strain, tension_only) in LAWS {
            out.push((
                format!("{base} {}", law_name(strain, tension_only)),
                AncfCable {
                    strain,
                    tension_only,
                    ..cable
                },
            ));
        }
    }
    out
}

/// The balanced cable (bending, axial and damping terms of similar size), Green strain,
/// carrying compression.
fn balanced_cable() -> AncfCable {
    test_cables()
        .into_iter()
        .find(|(n, _)| n == "balanced green/compression")
        .expect("fixture")
        .1
}

/// A stretched and bent state: a straight element stretched 0.5–5 % in a random direction,
/// node positions moved by up to 5 % of l₀ and slopes by up to 0.3 (curvatures ~1/l₀).
fn random_state(rng: &mut Lcg, l0: f64) -> ElementVector {
    let p0 = rng.vector(1.0);
    let stretch = rng.uniform(0.005, 0.05);
    let p1 = p0 + rng.unit() * (l0 * (1.0 + stretch));
    AncfCable::straight(&p0, &p1, l0) + rng.element_vector(0.05 * l0, 0.3)
}

/// A random rate: up to 0.5 m/s at the nodes and 0.5 1/s on the slopes.
fn random_rate(rng: &mut Lcg) -> ElementVector {
    rng.element_vector(0.5, 0.5)
}

fn max_abs_vec(v: &ElementVector) -> f64 {
    v.amax()
}

fn fd_gradient(f: impl Fn(&ElementVector) -> f64, e: &ElementVector, h: f64) -> ElementVector {
    let mut g = ElementVector::zeros();
    for i in 0..12 {
        let mut ep = *e;
        let mut em = *e;
        ep[i] += h;
        em[i] -= h;
        g[i] = (f(&ep) - f(&em)) / (2.0 * h);
    }
    g
}

fn fd_jacobian(
    f: impl Fn(&ElementVector) -> ElementVector,
    e: &ElementVector,
    h: f64,
) -> ElementMatrix {
    let mut j = ElementMatrix::zeros();
    for i in 0..12 {
        let mut ep = *e;
        let mut em = *e;
        ep[i] += h;
        em[i] -= h;
        j.set_column(i, &((f(&ep) - f(&em)) / (2.0 * h)));
    }
    j
}

fn eval(cable: &AncfCable, e: &ElementVector, edot: &ElementVector) -> AncfEval {
    let mut out = AncfEval::default();
    cable.evaluate(e, edot, true, &mut out);
    out
}

/// ‖a − b‖_max / ‖b‖_max.
fn rel_err_vec(a: &ElementVector, b: &ElementVector) -> f64 {
    (a - b).amax() / b.amax()
}
fn rel_err_mat(a: &ElementMatrix, b: &ElementMatrix) -> f64 {
    (a - b).amax() / b.amax()
}

// ---------------------------------------------------------------------------------------------
// Gauss–Legendre rules
// ---------------------------------------------------------------------------------------------

#[test]
fn gauss_weights_sum_to_one_and_points_are_ordered() {
    for n in 1..=MAX_POINTS {
        let rule = gauss_legendre(n);
        assert_eq!(rule.len(), n);
        assert_eq!(rule.weights.len(), n);
        let sum: f64 = rule.weights.iter().sum();
        // n ≤ 8 additions of values rounded to nearest: a few units of 1.1e−16.
        assert!(
            (sum - 1.0).abs() <= 4.0e-16,
            "n = {n}: Σw − 1 = {:e}",
            sum - 1.0
        );
        for i in 0..n {
            assert!(rule.points[i] > 0.0 && rule.points[i] < 1.0 && rule.weights[i] > 0.0);
            // Symmetric about 1/2.
            assert!((rule.points[i] + rule.points[n - 1 - i] - 1.0).abs() <= 2.3e-16);
            assert!((rule.weights[i] - rule.weights[n - 1 - i]).abs() <= 1.2e-16);
            if i > 0 {
                assert!(rule.points[i] > rule.points[i - 1]);
            }
        }
    }
}

#[test]
fn gauss_rules_are_exact_to_degree_2n_minus_1_and_no_further() {
    for n in 1..=MAX_POINTS {
        let rule = gauss_legendre(n);
        assert_eq!(rule.exact_degree(), 2 * n - 1);
        for k in 0..=2 * n - 1 {
            let q = rule.integrate(|x| x.powi(k as i32));
            // Exact in real arithmetic; in f64 each term carries ≲ (k + 2) rounding errors of
            // 1.1e−16 relative, summed over n ≤ 8 terms of total 1/(k+1) ≤ 1.
            let err = (q - 1.0 / (k as f64 + 1.0)).abs();
            assert!(err < 2.0e-15, "n = {n}, k = {k}: error {err:e}");
        }
        // Degree 2n is not exact: the error constant (n!)⁴/((2n+1)((2n)!)²) is ≥ 3.5e−10 for
        // n ≤ 8, far above round-off. This makes the exactness check above meaningful.
        let k = 2 * n;
        let err = (rule.integrate(|x| x.powi(k as i32)) - 1.0 / (k as f64 + 1.0)).abs();
        assert!(
            err > 1.0e-10,
            "n = {n}: degree {k} unexpectedly exact ({err:e})"
        );
    }
}

#[test]
#[should_panic]
fn gauss_rule_zero_points_panics() {
    let _ = gauss_legendre(0);
}

#[test]
#[should_panic]
fn gauss_rule_beyond_table_panics() {
    let _ = gauss_legendre(MAX_POINTS + 1);
}

// ---------------------------------------------------------------------------------------------
// Spring–damper (Eqs. 1, 5)
// ---------------------------------------------------------------------------------------------

fn paper_segment() -> SpringDamper {
    // One of 101 segments (the paper's N = 100 lumped points).
    SpringDamper::from_material(&paper_material(), 2.25 / 101.0)
}

#[test]
fn spring_from_material() {
    let m = paper_material();
    let l0 = 0.4123;
    let s = SpringDamper::from_material(&m, l0);
    assert_eq!(s.rest_length, l0);
    // Same formula evaluated twice: equal to within one rounding.
    assert!((s.stiffness - m.youngs_modulus * m.area / l0).abs() <= 1e-15 * s.stiffness);
    assert!((s.damping - m.damping_ea / l0).abs() <= 1e-15 * s.damping);
}

#[test]
fn spring_taut_tension_and_force_match_the_formula() {
    let s = paper_segment();
    let mut rng = Lcg(7);
    for _ in 0..20 {
        let n = rng.unit();
        let l = s.rest_length * rng.uniform(1.001, 1.1);
        let d = n * l;
        // Rates small enough that the tension stays positive.
        let w = rng.vector(1.0e-3);
        let st = s.evaluate(&d, &w);
        let tension = s.stiffness * (l - s.rest_length) + s.damping * n.dot(&w);
        assert!(tension > 0.0);
        // Direct formula: a few roundings of 1.1e−16.
        assert!((st.length - l).abs() <= 1e-15 * l);
        assert!((st.tension - tension).abs() <= 1e-12 * tension);
        assert!((st.force - n * tension).amax() <= 1e-12 * tension);
        assert!(st.is_taut());
    }
}

#[test]
fn spring_slack_gives_zero_force_and_jacobians() {
    let s = paper_segment();
    let mut rng = Lcg(11);
    for _ in 0..20 {
        let n = rng.unit();
        let d = n * (s.rest_length * rng.uniform(0.0, 1.0));
        let w = rng.vector(10.0);
        let st = s.evaluate(&d, &w);
        assert_eq!(st.tension, 0.0);
        assert_eq!(st.force, Vector3::zeros());
        assert_eq!(st.dforce_dd, Matrix3::zeros());
        assert_eq!(st.dforce_dw, Matrix3::zeros());
    }
    // Exactly at the natural length, and at zero length (no NaN).
    let at_rest = s.evaluate(&(Vector3::x() * s.rest_length), &Vector3::x());
    assert_eq!(at_rest.tension, 0.0);
    let zero = s.evaluate(&Vector3::zeros(), &Vector3::new(1.0, 2.0, 3.0));
    assert_eq!(zero.length, 0.0);
    assert_eq!(zero.force, Vector3::zeros());
    assert!(zero.dforce_dd.iter().all(|x| *x == 0.0));
}

#[test]
fn spring_damping_clamp_gives_zero_force_and_jacobians() {
    let s = paper_segment();
    let n = Unit::new_normalize(Vector3::new(1.0, -2.0, 0.5)).into_inner();
    let l = s.rest_length * 1.01;
    // Closing speed above k(l − l₀)/c: the Kelvin–Voigt force would push.
    let v_clamp = s.stiffness * (l - s.rest_length) / s.damping;
    let st = s.evaluate(&(n * l), &(n * (-1.5 * v_clamp)));
    assert_eq!(st.tension, 0.0);
    assert_eq!(st.force, Vector3::zeros());
    assert_eq!(st.dforce_dd, Matrix3::zeros());
    assert_eq!(st.dforce_dw, Matrix3::zeros());
    // Just below the clamp speed it is taut.
    let st = s.evaluate(&(n * l), &(n * (-0.5 * v_clamp)));
    assert!(st.tension > 0.0);
}

#[test]
fn spring_jacobians_match_finite_differences() {
    let mut rng = Lcg(13);
    // A damping large enough that the ∂l̇/∂d term is a visible part of ∂F/∂d.
    let springs = [
        paper_segment(),
        SpringDamper {
            rest_length: 0.3,
            stiffness: 100.0,
            damping: 50.0,
        },
    ];
    let mut worst: f64 = 0.0;
    for s in springs {
        for _ in 0..10 {
            let n = rng.unit();
            let l = s.rest_length * rng.uniform(1.01, 1.2);
            let d = n * l;
            let w = rng.vector(0.05 * s.stiffness * (l - s.rest_length) / s.damping);
            let st = s.evaluate(&d, &w);
            assert!(st.tension > 0.0);
            let h = 1e-7 * l;
            let mut jd = Matrix3::zeros();
            let mut jw = Matrix3::zeros();
            for i in 0..3 {
                let mut dp = d;
                let mut dm = d;
                dp[i] += h;
                dm[i] -= h;
                jd.set_column(
                    i,
                    &((s.evaluate(&dp, &w).force - s.evaluate(&dm, &w).force) / (2.0 * h)),
                );
                let mut wp = w;
                let mut wm = w;
                wp[i] += 1e-6;
                wm[i] -= 1e-6;
                jw.set_column(
                    i,
                    &((s.evaluate(&d, &wp).force - s.evaluate(&d, &wm).force) / 2e-6),
                );
            }
            let ed = (st.dforce_dd - jd).amax() / st.dforce_dd.amax();
            let ew = (st.dforce_dw - jw).amax() / st.dforce_dw.amax();
            worst = worst.max(ed).max(ew);
        }
    }
    println!("spring Jacobian vs central FD: worst relative error {worst:.2e}");
    // h = 1e−7 l: truncation (h/l)² ≈ 1e−14; rounding ε|F|/(h|∂F|) ≈ 2e−16/1e−7 · l/l ≈ 2e−9.
    assert!(worst < 1e-7, "worst {worst:e}");
}

// ---------------------------------------------------------------------------------------------
// Lumping
// ---------------------------------------------------------------------------------------------

#[test]
fn node_masses_sum_to_total_in_both_conventions() {
    let total = 0.0189; // kg, about the paper's tether
    for segments in [1usize, 2, 7, 11, 101] {
        for lumping in [Lumping::Paper, Lumping::Uniform] {
            let m = node_masses(total, segments, lumping);
            assert_eq!(m.len(), segments + 1);
            let sum: f64 = m.iter().sum();
            // ≤ 102 additions: ≲ 102 · 1.1e−16 relative.
            assert!(
                (sum - total).abs() <= 2e-14 * total,
                "{lumping:?} {segments}: {sum}"
            );
            let mut into = vec![0.0; segments + 1];
            node_masses_into(total, lumping, &mut into);
            assert_eq!(into, m);
        }
        let u = node_masses(total, segments, Lumping::Uniform);
        assert_eq!(u[0], total / (2.0 * segments as f64));
        assert_eq!(u[segments], total / (2.0 * segments as f64));
        for mi in &u[1..segments] {
            assert_eq!(*mi, total / segments as f64);
        }
    }
    // The paper's N = 100 lumped points: N + 1 segments, N + 2 equal masses m_t/(N + 2).
    let p = node_masses(total, 101, Lumping::Paper);
    assert_eq!(p.len(), 102);
    assert!(p.iter().all(|&mi| mi == total / 102.0));
}

/// ω² of the generalised symmetric eigenproblem K φ = ω² M φ (M positive definite), in Hz,
/// ascending.
fn frequencies_hz(k: &DMatrix<f64>, m: &DMatrix<f64>) -> Vec<f64> {
    let l = m.clone().cholesky().expect("M positive definite").l();
    let li = l.clone().try_inverse().unwrap();
    let a = &li * k * li.transpose();
    let a = (&a + a.transpose()) * 0.5;
    let mut w: Vec<f64> = a.symmetric_eigenvalues().iter().copied().collect();
    w.sort_by(|x, y| x.partial_cmp(y).unwrap());
    w.iter().map(|&x| x.max(0.0).sqrt() / (2.0 * PI)).collect()
}

#[test]
fn paper_lumped_chain_reproduces_table_4_and_5() {
    // validation/NOTES.md, "Modal reference values": N = 100 interior points, N + 2 equal masses, N + 1 springs (N + 1)EA/L →
    // 71.240, 142.463, 213.652, 284.791, 355.861 Hz; N = 10 with tip masses 10 and 3.5 kg
    // added to the end nodes → 1.9481, 74.5740, 147.5549, 217.5493, 283.1197 Hz.
    let mat = paper_material();
    let l_total = 2.25;
    let m_t = mat.mass_per_length() * l_total;
    let cases: [(usize, f64, f64, [f64; 5], f64); 2] = [
        (
            100,
            0.0,
            0.0,
            [71.240, 142.463, 213.652, 284.791, 355.861],
            5e-4,
        ),
        (
            10,
            10.0,
            3.5,
            [1.9481, 74.5740, 147.5549, 217.5493, 283.1197],
            5e-5,
        ),
    ];
    for (points, m_s, m_tip, expected, tol) in cases {
        let segments = points + 1;
        let mut masses = node_masses(m_t, segments, Lumping::Paper);
        masses[0] += m_s;
        masses[segments] += m_tip;
        let k = SpringDamper::from_material(&mat, l_total / segments as f64).stiffness;
        let n = segments + 1;
        let mut km = DMatrix::zeros(n, n);
        for s in 0..segments {
            km[(s, s)] += k;
            km[(s + 1, s + 1)] += k;
            km[(s, s + 1)] -= k;
            km[(s + 1, s)] -= k;
        }
        let f = frequencies_hz(
            &km,
            &DMatrix::from_diagonal(&nalgebra::DVector::from_vec(masses)),
        );
        assert!(f[0] < 1e-3, "rigid mode {}", f[0]);
        for (i, fe) in expected.iter().enumerate() {
            // Tolerance: half a unit in the last printed digit.
            assert!(
                (f[i + 1] - fe).abs() <= tol,
                "N = {points}: f{} = {} vs {fe}",
                i + 1,
                f[i + 1]
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// ANCF cable: shape functions and mass
// ---------------------------------------------------------------------------------------------

#[test]
fn shape_function_derivatives_match_finite_differences() {
    let c = AncfCable::from_material(&paper_material(), L7);
    for &xi in &[0.0, 0.13, 0.5, 0.77, 1.0] {
        let h = 1e-6;
        let s_p = c.shape_functions(xi + h);
        let s_m = c.shape_functions(xi - h);
        let d_p = c.shape_derivatives(xi + h);
        let d_m = c.shape_derivatives(xi - h);
        let d = c.shape_derivatives(xi);
        let dd = c.shape_second_derivatives(xi);
        for k in 0..4 {
            // Cubic in ξ: the central difference of S is exact up to h² S‴/6 ≈ 2e−12/l₀ and
            // rounding 1e−16/(h l₀); the derivative of S′ (quadratic) is exact up to rounding.
            let fd1 = (s_p[k] - s_m[k]) / (2.0 * h * L7);
            let fd2 = (d_p[k] - d_m[k]) / (2.0 * h * L7);
            assert!((fd1 - d[k]).abs() < 1e-8, "S'{k} at {xi}");
            assert!((fd2 - dd[k]).abs() < 1e-7, "S''{k} at {xi}");
        }
    }
    // Interpolation conditions: r(0) = r₁, r(1) = r₂, r′(0) = r₁ₓ, r′(1) = r₂ₓ.
    let mut rng = Lcg(3);
    let e = random_state(&mut rng, L7);
    let b = |k: usize| e.fixed_rows::<3>(3 * k).into_owned();
    assert!((c.position(&e, 0.0) - b(0)).amax() < 1e-15);
    assert!((c.position(&e, 1.0) - b(2)).amax() < 1e-15);
    assert!((c.slope(&e, 0.0) - b(1)).amax() < 1e-15);
    assert!((c.slope(&e, 1.0) - b(3)).amax() < 1e-14);
}

#[test]
fn mass_matrix_matches_closed_form_and_quadrature() {
    let c = AncfCable::from_material(&paper_material(), L7);
    let m = c.mass_matrix();
    let l = L7;
    let rho_a = c.mass_per_length;
    // Independently typed closed form (ρA l/420)[...] ⊗ I₃.
    let closed = [
        [156.0, 22.0 * l, 54.0, -13.0 * l],
        [22.0 * l, 4.0 * l * l, 13.0 * l, -3.0 * l * l],
        [54.0, 13.0 * l, 156.0, -22.0 * l],
        [-13.0 * l, -3.0 * l * l, -22.0 * l, 4.0 * l * l],
    ];
    // ρA ∫ SₖSₘ dx: degree 6, exactly integrated by the 4-point rule (degree ≤ 7).
    let rule = gauss_legendre(4);
    let mut quad = Matrix4::<f64>::zeros();
    for (&xi, &w) in rule.points.iter().zip(rule.weights) {
        let s = c.shape_functions(xi);
        for i in 0..4 {
            for j in 0..4 {
                quad[(i, j)] += rho_a * l * w * s[i] * s[j];
            }
        }
    }
    let scale = m.amax();
    for i in 0..4 {
        for j in 0..4 {
            for di in 0..3 {
                for dj in 0..3 {
                    let v = m[(3 * i + di, 3 * j + dj)];
                    if di == dj {
                        // A handful of roundings of 1.1e−16 relative to the largest entry.
                        assert!((v - rho_a * l / 420.0 * closed[i][j]).abs() <= 1e-15 * scale);
                        assert!((v - quad[(i, j)]).abs() <= 1e-14 * scale, "quad ({i},{j})");
                    } else {
                        assert_eq!(v, 0.0);
                    }
                }
            }
        }
    }
    assert_eq!(m, m.transpose());
    assert!(m.cholesky().is_some(), "M positive definite");
    // Rigid translation: 1ᵀ M_xx 1 over the position DOFs of one direction = ρA l₀, i.e. the
    // kinetic energy of a translation with speed v is ½ ρA l₀ v².
    for d in 0..3 {
        let total = m[(d, d)] + m[(d, 6 + d)] + m[(6 + d, d)] + m[(6 + d, 6 + d)];
        assert!((total - rho_a * l).abs() <= 1e-15 * rho_a * l);
    }
    let v = Vector3::new(0.3, -1.2, 2.0);
    let edot = AncfCable::straight(&v, &v, l); // [v, 0, v, 0]
    let ke = 0.5 * (edot.transpose() * m * edot)[(0, 0)];
    assert!((ke - 0.5 * rho_a * l * v.norm_squared()).abs() <= 1e-14 * ke);
}

// ---------------------------------------------------------------------------------------------
// ANCF cable: force and tangents
// ---------------------------------------------------------------------------------------------

#[test]
fn internal_force_is_the_gradient_of_the_strain_energy() {
    let mut rng = Lcg(20220033);
    let zero = ElementVector::zeros();
    for (name, cable) in test_cables() {
        let mut worst: f64 = 0.0;
        for _ in 0..8 {
            let e = random_state(&mut rng, cable.length);
            let f = cable.internal_force(&e, &zero);
            let g = fd_gradient(|x| cable.strain_energy(x), &e, 1e-6);
            worst = worst.max(rel_err_vec(&g, &f));
        }
        println!("force vs FD of energy ({name}): worst relative error {worst:.2e}");
        // h = 1e−6 on coordinates of size ~1: truncation ≈ h²·(relative third derivative
        // ~ 1/l₀² ≈ 10) ≈ 1e−11; rounding ε U/(h|f|) with U/|f| ~ l₀·strain ≈ 1e−2 → 1e−12.
        // 1e−7 leaves two decades of margin over the measured values.
        assert!(worst < 1e-7, "{name}: {worst:e}");
    }
}

#[test]
fn tangents_match_finite_differences_of_the_force() {
    let mut rng = Lcg(42);
    for (name, cable) in test_cables() {
        let (mut wk0, mut wk1, mut wc): (f64, f64, f64) = (0.0, 0.0, 0.0);
        for _ in 0..8 {
            let e = random_state(&mut rng, cable.length);
            let edot = random_rate(&mut rng);
            let zero = ElementVector::zeros();
            for (rate, worst) in [(zero, &mut wk0), (edot, &mut wk1)] {
                let out = eval(&cable, &e, &rate);
                let k_fd = fd_jacobian(|x| cable.internal_force(x, &rate), &e, 1e-6);
                *worst = worst.max(rel_err_mat(&out.stiffness, &k_fd));
            }
            let out = eval(&cable, &e, &edot);
            let c_fd = fd_jacobian(|v| cable.internal_force(&e, v), &edot, 1e-3);
            if out.damping.amax() > 0.0 {
                wc = wc.max(rel_err_mat(&out.damping, &c_fd));
            } else {
                assert!(c_fd.amax() <= 1e-12 * out.stiffness.amax());
            }
            // Carrying compression, f is linear in ė: f(e, ė) − f(e, 0) = C ė up to rounding
            // (the tension-only law is not: ė moves points across the switch).
            if !cable.tension_only {
                let df = out.force - cable.internal_force(&e, &zero);
                let cv = out.damping * edot;
                assert!(
                    (df - cv).amax() <= 1e-12 * out.force.amax().max(1e-300),
                    "{name}"
                );
            }
        }
        println!("{name}: K vs FD (ė = 0) {wk0:.2e}, K vs FD (ė ≠ 0) {wk1:.2e}, C vs FD {wc:.2e}");
        // Same error model as the force check, one derivative higher (|K|/|∂K| ~ l₀):
        // measured ≲ 1e−9; 1e−6 is the bound. C is linear in ė, so its FD is exact to
        // rounding (ε|f|/(h|C|) ~ 1e−13 with h = 1e−3).
        assert!(wk0 < 1e-6 && wk1 < 1e-6, "{name}: K {wk0:e} {wk1:e}");
        assert!(wc < 1e-9, "{name}: C {wc:e}");
    }
}

#[test]
fn elastic_tangent_and_damping_are_symmetric() {
    let mut rng = Lcg(5);
    for (name, cable) in test_cables() {
        for _ in 0..5 {
            let e = random_state(&mut rng, cable.length);
            let out = eval(&cable, &e, &ElementVector::zeros());
            let asym = (out.stiffness - out.stiffness.transpose()).amax() / out.stiffness.amax();
            // The two halves are computed by different products of the same terms: round-off.
            assert!(asym < 1e-13, "{name}: K asymmetry {asym:e}");
            assert_eq!(out.damping, out.damping.transpose());
            // With ė ≠ 0 the axial damping part ηA aȧᵀ makes K unsymmetric (when ηA ≠ 0 and
            // some point is taut). The bending damping's part τ·(K_b's derivative along ė) is
            // the third derivative of the bending energy along ė: symmetric.
            let out = eval(&cable, &e, &random_rate(&mut rng));
            let asym = (out.stiffness - out.stiffness.transpose()).amax();
            if cable.damping_ea > 0.0 && out.damping.amax() > 0.0 {
                assert!(asym > 1e-6 * out.stiffness.amax(), "{name}");
            } else {
                assert!(asym < 1e-12 * out.stiffness.amax(), "{name}: {asym:e}");
            }
        }
    }
}

#[test]
fn rigid_motion_of_a_stress_free_element_gives_zero_force_and_energy() {
    let mut rng = Lcg(99);
    for (name, cable) in test_cables() {
        for _ in 0..10 {
            let p0 = rng.vector(10.0);
            let p1 = p0 + rng.unit() * cable.length;
            let e = AncfCable::straight(&p0, &p1, cable.length);
            // A rigid velocity: translation plus rotation about p0 (ė = [v, ω×t, v + ω×d, ω×t]).
            let v = rng.vector(1.0);
            let omega = rng.vector(1.0);
            let t = (p1 - p0) / cable.length;
            let wt = omega.cross(&t);
            let mut edot = AncfCable::straight(&v, &(v + omega.cross(&(p1 - p0))), cable.length);
            edot.fixed_rows_mut::<3>(3).copy_from(&wt);
            edot.fixed_rows_mut::<3>(9).copy_from(&wt);
            let out = eval(&cable, &e, &edot);
            // ε = ½(|t|² − 1) is a rounding of |t|² ≈ 1: ~2e−16, times EA and the shape-function
            // scale (1/l₀ ≈ 3): |f| ≲ 1e−12 EA. ε̇ = t·(ω×t) is 0 up to rounding. A
            // tension-only cable at N = 0 sits mid-switch and carries the ramp's δ/8 (δ = EA·
            // TENSION_ONLY_WIDTH) as ∓(δ/8)·t on the node position rows, energy δ²/(48 EA) per
            // metre.
            let scale = cable.ea.max(cable.ei / (cable.length * cable.length));
            let delta = cable.ea * TENSION_ONLY_WIDTH;
            let (f_mid, u_mid) = if cable.tension_only {
                (
                    delta / 8.0 * t.amax(),
                    delta * delta / (48.0 * cable.ea) * cable.length,
                )
            } else {
                (0.0, 0.0)
            };
            assert!(
                (out.force.amax() - f_mid).abs() <= 1e-12 * scale,
                "{name}: |f| = {:e}",
                out.force.amax()
            );
            // Mid-switch the energy density (EA ε + δ/2)³/(6δ EA) moves by 3·EA·Δε/(δ/2) of
            // itself for a rounding Δε ≈ 1e−15 of ε: 6e−6 of u_mid; bound 1e−4.
            assert!(
                (cable.strain_energy(&e) - u_mid).abs() <= 1e-25 * scale + 1e-4 * u_mid,
                "{name}"
            );
        }
    }
}

#[test]
fn energy_and_force_are_invariant_under_rigid_motion_of_a_deformed_element() {
    let mut rng = Lcg(123);
    for (name, cable) in test_cables() {
        for _ in 0..5 {
            let e = random_state(&mut rng, cable.length);
            let rot = Rotation3::from_scaled_axis(rng.vector(3.0));
            let shift = rng.vector(5.0);
            let mut moved = ElementVector::zeros();
            for k in 0..4 {
                let mut b = rot * e.fixed_rows::<3>(3 * k).into_owned();
                if k % 2 == 0 {
                    b += shift;
                }
                moved.fixed_rows_mut::<3>(3 * k).copy_from(&b);
            }
            let zero = ElementVector::zeros();
            let u0 = cable.strain_energy(&e);
            let u1 = cable.strain_energy(&moved);
            // Invariants computed from rotated inputs: round-off relative to U.
            assert!((u0 - u1).abs() <= 1e-12 * u0, "{name}: {u0} vs {u1}");
            let f0 = cable.internal_force(&e, &zero);
            let f1 = cable.internal_force(&moved, &zero);
            let mut f0_rot = ElementVector::zeros();
            for k in 0..4 {
                f0_rot
                    .fixed_rows_mut::<3>(3 * k)
                    .copy_from(&(rot * f0.fixed_rows::<3>(3 * k).into_owned()));
            }
            assert!(rel_err_vec(&f1, &f0_rot) < 1e-11, "{name}");
            // Equilibrium of the internal force: Σ position rows = 0 (translation invariance).
            let sum = f0.fixed_rows::<3>(0) + f0.fixed_rows::<3>(6);
            assert!(
                sum.amax() <= 1e-12 * max_abs_vec(&f0),
                "{name}: net force {sum:?}"
            );
        }
    }
}

#[test]
fn uniform_stretch_gives_ea_times_the_strain_of_each_law() {
    let mut rng = Lcg(8);
    for (strain, tension_only) in LAWS {
        let name = law_name(strain, tension_only);
        let cable = AncfCable {
            strain,
            tension_only,
            ..AncfCable::from_material(&paper_material(), L7)
        };
        for _ in 0..6 {
            let stretch = rng.uniform(-0.02, 0.2);
            let dir = rng.unit();
            let p0 = rng.vector(1.0);
            let p1 = p0 + dir * (cable.length * (1.0 + stretch));
            let e = AncfCable::straight(&p0, &p1, cable.length);
            let eps = match strain {
                StrainMeasure::Green => 0.5 * ((1.0 + stretch) * (1.0 + stretch) - 1.0),
                StrainMeasure::Engineering => stretch,
            };
            // |ε| ≥ 1e−6 here (checked), far outside the switch's band of 1e−9: exact law.
            assert!(eps.abs() > 1e-6);
            let slack = tension_only && eps < 0.0;
            let n = if slack { 0.0 } else { cable.ea * eps };
            for &xi in &[0.0, 0.2, 0.5, 0.9, 1.0] {
                // r′ = (p1 − p0)/l₀ is formed by a few roundings: ε to ~1e−15 absolute.
                let got = cable.axial_strain(&e, xi);
                assert!((got - eps).abs() <= 1e-14, "{name}: ε {got} vs {eps}");
                let nx = cable.axial_force(&e, &ElementVector::zeros(), xi);
                assert!((nx - n).abs() <= 1e-14 * cable.ea, "{name}: N {nx} vs {n}");
                assert!(cable.curvature(&e, xi) <= 1e-12);
            }
            // Nodal force of a uniform bar: ∫ N S′ ε_a dx gives [−N ε_a, 0, N ε_a, 0] with
            // ε_a = r′ (Green) or r′/|r′| (engineering): the engineering cable pulls its ends
            // with EA ε, the Green cable with EA ε_G (1 + stretch).
            let f = cable.internal_force(&e, &ElementVector::zeros());
            let a = (p1 - p0) / cable.length;
            let eps_a = match strain {
                StrainMeasure::Green => a,
                StrainMeasure::Engineering => a.normalize(),
            };
            let mut exp = AncfCable::straight(&(-eps_a * n), &(eps_a * n), 1.0);
            exp.fixed_rows_mut::<3>(3).fill(0.0);
            exp.fixed_rows_mut::<3>(9).fill(0.0);
            assert!(
                (f - exp).amax() <= 1e-12 * cable.ea,
                "{name}: {f:?} vs {exp:?}"
            );
            // Energy ½ EA ε² l₀ (ε is constant along the element, so every rule is exact), 0
            // when slack; the tension-only law adds δ²/(24 EA) per metre above its band.
            let u = cable.strain_energy(&e);
            let delta = cable.ea * TENSION_ONLY_WIDTH;
            let expected = match (slack, tension_only) {
                (true, _) => 0.0,
                (false, false) => 0.5 * cable.ea * eps * eps * cable.length,
                (false, true) => {
                    (0.5 * cable.ea * eps * eps + delta * delta / (24.0 * cable.ea)) * cable.length
                }
            };
            // Rounding: the strain's 1e−14 (above) moves U by EA·l₀·|ε|·1e−14; 1e−25 EA·l₀
            // absolute covers a slack straight element's bending energy from rounded slopes.
            let rounding = cable.ea * cable.length * (eps.abs() * 1e-14 + 1e-25);
            assert!(
                (u - expected).abs() <= 1e-13 * u + rounding,
                "{name}: U {u} vs {expected}"
            );
        }
    }
}

#[test]
fn tension_ramp_is_continuous_with_its_slope_and_never_negative() {
    // N⁺ = N above δ/2, (N + δ/2)²/(2δ) inside, 0 below: values and slopes meet at ±δ/2, the
    // slope is the derivative of the value (central difference, exact for the quadratic up
    // to rounding), and N⁺ ≥ max(N, 0) with N⁺ − max(N, 0) ≤ δ/8.
    let delta = 2.0;
    for &(n, value, slope) in &[
        (-5.0, 0.0, 0.0),
        (-1.0, 0.0, 0.0),
        (0.0, 0.25, 0.5),
        (1.0, 1.0, 1.0),
        (5.0, 5.0, 1.0),
    ] {
        assert_eq!(tension_ramp(n, delta), (value, slope), "N = {n}");
    }
    let h = 1e-6;
    for k in 0..=400 {
        let n = -2.0 + 0.01 * k as f64;
        let (v, d) = tension_ramp(n, delta);
        let fd = (tension_ramp(n + h, delta).0 - tension_ramp(n - h, delta).0) / (2.0 * h);
        assert!((fd - d).abs() < 1e-6, "N = {n}: slope {d} vs FD {fd}");
        assert!(
            v >= n.max(0.0) && v - n.max(0.0) <= delta / 8.0 + 1e-15,
            "N = {n}: {v}"
        );
    }
}

#[test]
fn tension_only_tangents_match_finite_differences_at_the_switch() {
    // An element whose uniform axial strain puts every quadrature point at N/δ ∈ {−2, −0.4,
    // 0, 0.3, 2}: below, inside and above the switch's band of width δ = EA·1e−9 (axial law
    // alone, EI = 0: bending does not switch and is checked above). The finite-difference
    // step must stay inside one branch: h = 1e−12 m changes the strain by ~3e−12, 3e−3 of
    // the band. The strain is rounded to ~1e−16 absolute, so the difference quotient of the
    // force carries ~1e−16/3e−12 = 3e−5 of relative noise (measured ≤ 2.6e−5); tolerance
    // 1e−3 of max|K|.
    for strain in [StrainMeasure::Green, StrainMeasure::Engineering] {
        let cable = AncfCable {
            strain,
            tension_only: true,
            damping_ea: 0.0,
            ei: 0.0,
            ..AncfCable::from_material(&paper_material(), L7)
        };
        for position in [-2.0, -0.4, 0.0, 0.3, 2.0] {
            let eps = position * TENSION_ONLY_WIDTH;
            let stretch = match strain {
                StrainMeasure::Engineering => eps,
                StrainMeasure::Green => (1.0 + 2.0 * eps).sqrt() - 1.0,
            };
            let p0 = Vector3::new(0.1, -0.2, 0.3);
            let p1 = p0 + Vector3::x() * (cable.length * (1.0 + stretch));
            // Rotating the slopes by ±1e−7 about z makes the element slightly curved (the
            // strain moves by ~1e−14, 1e−5 of the band).
            let mut e = AncfCable::straight(&p0, &p1, cable.length);
            let tilt = Rotation3::from_axis_angle(&Vector3::z_axis(), 1e-7);
            let s0 = tilt * e.fixed_rows::<3>(3).into_owned();
            let s1 = tilt.inverse() * e.fixed_rows::<3>(9).into_owned();
            e.fixed_rows_mut::<3>(3).copy_from(&s0);
            e.fixed_rows_mut::<3>(9).copy_from(&s1);
            let zero = ElementVector::zeros();
            let out = eval(&cable, &e, &zero);
            // Central differences over the steps actually taken ((x + h) − x is h only to
            // the ulp of x, 5e−17 on 0.3: 5e−4 of h).
            let mut k_fd = ElementMatrix::zeros();
            for i in 0..12 {
                let (mut ep, mut em) = (e, e);
                ep[i] += 1e-12;
                em[i] -= 1e-12;
                let df = cable.internal_force(&ep, &zero) - cable.internal_force(&em, &zero);
                k_fd.set_column(i, &(df / (ep[i] - em[i])));
            }
            // Below the band (slack) the axial law contributes nothing: K = 0 and so is its FD.
            let err = if position < -0.5 {
                assert_eq!(out.stiffness, ElementMatrix::zeros());
                k_fd.amax()
            } else {
                (out.stiffness - k_fd).amax() / out.stiffness.amax()
            };
            let n_mid = cable.axial_force(&e, &zero, 0.5);
            eprintln!(
                "{} at N/δ = {position}: N⁺(ξ = ½) = {n_mid:.3e} N, K vs FD {err:.1e}",
                strain.name()
            );
            assert!(err < 1e-3, "{} at {position}: {err:e}", strain.name());
        }
    }
}

#[test]
fn a_slack_tension_only_cable_resists_only_bending() {
    // Compressed by 1–3 % and bent: every point is far below the switch, so the force and the
    // tangents are those of the same cable with EA = ηA = 0 (bending and its damping alone),
    // to rounding;
    // the compression-carrying cable's force differs by its axial part.
    let mut rng = Lcg(77);
    for strain in [StrainMeasure::Green, StrainMeasure::Engineering] {
        let cable = AncfCable {
            strain,
            tension_only: true,
            ..AncfCable::from_material(&paper_material(), L7)
        };
        let bending_only = AncfCable {
            ea: 0.0,
            damping_ea: 0.0,
            ..cable
        };
        for _ in 0..5 {
            let p0 = rng.vector(1.0);
            let p1 = p0 + rng.unit() * (cable.length * (1.0 - rng.uniform(0.01, 0.03)));
            let e = AncfCable::straight(&p0, &p1, cable.length) + rng.element_vector(1e-4, 1e-3);
            let edot = rng.element_vector(1e-3, 1e-3);
            let (a, b) = (eval(&cable, &e, &edot), eval(&bending_only, &e, &edot));
            let scale = b.force.amax();
            assert!(
                (a.force - b.force).amax() <= 1e-12 * scale,
                "{}",
                strain.name()
            );
            assert!((a.stiffness - b.stiffness).amax() <= 1e-12 * b.stiffness.amax());
            assert!(b.damping.amax() > 0.0);
            assert!((a.damping - b.damping).amax() <= 1e-12 * b.damping.amax());
            for &xi in &[0.0, 0.5, 1.0] {
                assert_eq!(cable.axial_force(&e, &edot, xi), 0.0);
            }
            let carrying = AncfCable {
                tension_only: false,
                ..cable
            };
            let c = eval(&carrying, &e, &edot);
            assert!(
                (c.force - b.force).amax() > 1e3 * scale,
                "{}",
                strain.name()
            );
        }
    }
}

/// A circular arc of radius R, opening angle θ (natural length Rθ, unit slopes tangent to the
/// arc at both nodes), in the plane spanned by `u`, `v`.
fn arc(radius: f64, theta: f64, u: &Vector3<f64>, v: &Vector3<f64>) -> (AncfCable, ElementVector) {
    let cable = AncfCable {
        length: radius * theta,
        ..AncfCable::from_material(&paper_material(), 1.0)
    };
    let p = |phi: f64| (u * phi.cos() + v * phi.sin()) * radius;
    let t = |phi: f64| -u * phi.sin() + v * phi.cos();
    let mut e = ElementVector::zeros();
    e.fixed_rows_mut::<3>(0).copy_from(&p(0.0));
    e.fixed_rows_mut::<3>(3).copy_from(&t(0.0));
    e.fixed_rows_mut::<3>(6).copy_from(&p(theta));
    e.fixed_rows_mut::<3>(9).copy_from(&t(theta));
    (cable, e)
}

#[test]
fn circular_arc_has_curvature_one_over_radius() {
    let mut rng = Lcg(31);
    let u = rng.unit();
    let v = u.cross(&rng.unit()).normalize();
    let radius = 1.7;
    let mut previous = f64::INFINITY;
    for theta in [0.4, 0.2, 0.1] {
        let (cable, e) = arc(radius, theta, &u, &v);
        let mut worst: f64 = 0.0;
        for &xi in &[0.0, 0.25, 0.5, 0.75, 1.0] {
            worst = worst.max((cable.curvature(&e, xi) * radius - 1.0).abs());
        }
        println!("arc θ = {theta}: max |κR − 1| = {worst:.3e}");
        // The Hermite cubic matches position and tangent at both ends; its curvature error is
        // O(θ²): measured 1.3e−2, 3.3e−3, 8.3e−4 for θ = 0.4, 0.2, 0.1. Bound: 0.1 θ².
        assert!(worst < 0.1 * theta * theta, "θ = {theta}: {worst:e}");
        assert!(worst < previous / 3.5, "second-order convergence");
        previous = worst;
        // Bending energy ≈ ½ EI l₀ / R² to the same order.
        let ub = cable.bending_energy(&e);
        let exact = 0.5 * cable.ei * cable.length / (radius * radius);
        assert!((ub / exact - 1.0).abs() < 0.2 * theta * theta);
    }
}

/// A Kelvin–Voigt material with one retardation time τ = ηA/EA = ηI/EI in stretching and
/// bending: at a straight, unstretched state C = τ K (stiffness-proportional damping), so every
/// small-amplitude mode about that state has the damping ratio ζ = τω/2.
#[test]
fn one_retardation_time_damps_in_proportion_to_stiffness_at_rest() {
    let mut rng = Lcg(123);
    let base = AncfCable::from_material(&paper_material(), L7);
    let tau = 0.01;
    for strain in StrainMeasure::ALL {
        let cable = AncfCable {
            damping_ea: tau * base.ea,
            damping_ei: tau * base.ei,
            strain,
            tension_only: false,
            ..base
        };
        for _ in 0..4 {
            let p0 = rng.vector(1.0);
            let p1 = p0 + rng.unit() * cable.length;
            let e = AncfCable::straight(&p0, &p1, cable.length);
            let out = eval(&cable, &e, &ElementVector::zeros());
            let err = (out.damping - out.stiffness * tau).amax() / (out.stiffness.amax() * tau);
            // Rounding: the two matrices are summed in different orders, and |r′| = 1 only to
            // rounding (N ≈ 1e−16 EA in K, not in C).
            assert!(err < 1e-12, "{}: {err:e}", strain.name());
        }
    }
}

/// The bending damping τ K_b ė is the linearised Kelvin–Voigt law, and like Rayleigh damping
/// it is not frame-indifferent: a bent element in rigid rotation Ω about the normal of its
/// plane has ė·f_d = τ Ω² eᵀ f_b = −2τΩ²U_b (κ² is homogeneous of degree −2 in e), so it gains
/// energy at the rate 2τΩ²U_b (module documentation of `model::ancf`).
#[test]
fn bending_damping_under_rigid_rotation_gains_two_tau_omega_squared_of_the_bending_energy() {
    let (arc_cable, e) = arc(1.7, 0.4, &Vector3::x(), &Vector3::y());
    let tau = 0.05;
    let cable = AncfCable {
        damping_ea: 0.0,
        damping_ei: tau * arc_cable.ei,
        tension_only: false,
        ..arc_cable
    };
    let omega = Vector3::z() * 0.3;
    let mut edot = ElementVector::zeros();
    for k in 0..4 {
        let block = e.fixed_rows::<3>(3 * k).into_owned();
        edot.fixed_rows_mut::<3>(3 * k)
            .copy_from(&omega.cross(&block));
    }
    let damping_force =
        cable.internal_force(&e, &edot) - cable.internal_force(&e, &ElementVector::zeros());
    let power = edot.dot(&damping_force);
    let expected = -2.0 * tau * omega.norm_squared() * cable.bending_energy(&e);
    println!("rigid rotation: e·f_d = {power:e}, −2τΩ²U_b = {expected:e}");
    // Exact identities under the same quadrature; rounding only.
    assert!(
        (power / expected - 1.0).abs() < 1e-9,
        "{power:e} vs {expected:e}"
    );
}

#[test]
fn straight_unstretched_tangent_reduces_to_bar_and_beam_stiffness() {
    let cable = AncfCable::from_material(&paper_material(), L7);
    let l = cable.length;
    let mut rng = Lcg(77);
    // 1-D Hermite bar EA ∫ S′ᵀS′ dx and Euler–Bernoulli beam EI ∫ S″ᵀS″ dx, closed forms.
    let bar = [
        [36.0, 3.0 * l, -36.0, 3.0 * l],
        [3.0 * l, 4.0 * l * l, -3.0 * l, -l * l],
        [-36.0, -3.0 * l, 36.0, -3.0 * l],
        [3.0 * l, -l * l, -3.0 * l, 4.0 * l * l],
    ];
    let beam = [
        [12.0, 6.0 * l, -12.0, 6.0 * l],
        [6.0 * l, 4.0 * l * l, -6.0 * l, 2.0 * l * l],
        [-12.0, -6.0 * l, 12.0, -6.0 * l],
        [6.0 * l, 2.0 * l * l, -6.0 * l, 4.0 * l * l],
    ];
    for _ in 0..5 {
        let d = rng.unit();
        let t1 = d.cross(&rng.unit()).normalize();
        let t2 = d.cross(&t1);
        let p0 = rng.vector(2.0);
        let e = AncfCable::straight(&p0, &(p0 + d * l), l);
        let out = eval(&cable, &e, &ElementVector::zeros());
        let k = out.stiffness;
        let kmax = k.amax();
        for i in 0..4 {
            for j in 0..4 {
                let b = k.fixed_view::<3, 3>(3 * i, 3 * j).into_owned();
                // Round-off of |r′|² = 1 and of the direction vectors: 1e−12 of the largest
                // entry (the bar terms; the beam terms are 1e−5 smaller, so they are compared
                // with their own scale).
                let axial = (d.transpose() * b * d)[(0, 0)];
                assert!((axial - cable.ea / (30.0 * l) * bar[i][j]).abs() <= 1e-12 * kmax);
                for t in [t1, t2] {
                    let trans = (t.transpose() * b * t)[(0, 0)];
                    let eb = cable.ei / (l * l * l) * beam[i][j];
                    assert!(
                        (trans - eb).abs() <= 1e-10 * cable.ei / (l * l * l),
                        "beam ({i},{j})"
                    );
                    // Axial and transverse decoupled.
                    assert!((d.transpose() * b * t)[(0, 0)].abs() <= 1e-12 * kmax);
                    assert!((t.transpose() * b * d)[(0, 0)].abs() <= 1e-12 * kmax);
                }
                assert!((t1.transpose() * b * t2)[(0, 0)].abs() <= 1e-12 * kmax);
            }
        }
    }
}

#[test]
fn ancf_axial_modes_reproduce_facts() {
    // validation/NOTES.md, "Modal reference values": 7 Hermite bar elements, consistent mass, ρ = 429.3: alone 71.5945, 143.1897,
    // 214.7942 Hz; with tip masses 10 and 3.5 kg: 1.94816, 71.64753, 143.21648 Hz. The axial
    // stiffness is taken from the kernel's tangent at the straight unstretched state and the
    // mass from its mass matrix, along the tether direction.
    let mat = paper_material();
    let cable = AncfCable::from_material(&mat, L7);
    let d = Vector3::new(0.6, 0.0, -0.8);
    let e = AncfCable::straight(&Vector3::zeros(), &(d * L7), L7);
    let out = eval(&cable, &e, &ElementVector::zeros());
    let m4 = cable.mass_matrix_scalar();
    let n = 2 * 8;
    let cases: [(f64, f64, [f64; 3], f64); 2] = [
        (0.0, 0.0, [71.5945, 143.1897, 214.7942], 5e-5),
        (10.0, 3.5, [1.94816, 71.64753, 143.21648], 5e-6),
    ];
    for (m_s, m_t, expected, tol) in cases {
        let mut km = DMatrix::zeros(n, n);
        let mut mm = DMatrix::zeros(n, n);
        for el in 0..7 {
            for i in 0..4 {
                for j in 0..4 {
                    let b = out.stiffness.fixed_view::<3, 3>(3 * i, 3 * j).into_owned();
                    km[(2 * el + i, 2 * el + j)] += (d.transpose() * b * d)[(0, 0)];
                    mm[(2 * el + i, 2 * el + j)] += m4[(i, j)];
                }
            }
        }
        mm[(0, 0)] += m_s;
        mm[(n - 2, n - 2)] += m_t;
        let f = frequencies_hz(&km, &mm);
        assert!(f[0] < 1e-3);
        for (i, fe) in expected.iter().enumerate() {
            // Half a unit in the last printed digit.
            assert!(
                (f[i + 1] - fe).abs() <= tol,
                "f{} = {} vs {fe}",
                i + 1,
                f[i + 1]
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// ANCF cable: quadrature-order evidence
// ---------------------------------------------------------------------------------------------

#[test]
fn axial_quadrature_is_exact_with_five_points() {
    let mut rng = Lcg(2022);
    let axial = AncfCable {
        ei: 0.0,
        ..AncfCable::from_material(&paper_material(), L7)
    };
    let r8 = gauss_legendre(8);
    let b = gauss_legendre(BENDING_GAUSS_POINTS);
    assert_eq!(AXIAL_GAUSS_POINTS, 5);
    let mut worst5: f64 = 0.0;
    let mut best4: f64 = f64::INFINITY;
    for _ in 0..5 {
        // Strongly deformed: slopes perturbed by up to 1 (strains of order 1).
        let e = random_state(&mut rng, L7) + rng.element_vector(0.1 * L7, 1.0);
        let edot = random_rate(&mut rng);
        let mut o8 = AncfEval::default();
        axial.evaluate_with_rules(&e, &edot, true, &r8, &b, &mut o8);
        let u8 = axial.axial_energy_with_rule(&e, &r8);
        let mut errs = [0.0; 2];
        for (slot, n) in [(0, 5), (1, 4)] {
            let r = gauss_legendre(n);
            let mut o = AncfEval::default();
            axial.evaluate_with_rules(&e, &edot, true, &r, &b, &mut o);
            let u = axial.axial_energy_with_rule(&e, &r);
            errs[slot] = ((u - u8).abs() / u8)
                .max(rel_err_vec(&o.force, &o8.force))
                .max(rel_err_mat(&o.stiffness, &o8.stiffness))
                .max(rel_err_mat(&o.damping, &o8.damping));
        }
        worst5 = worst5.max(errs[0]);
        best4 = best4.min(errs[1]);
    }
    println!("axial: 5 vs 8 points worst {worst5:.2e}; 4 vs 8 points best {best4:.2e}");
    // Both rules are exact for the degree-8 integrands: only round-off differs (a sum of 5–8
    // terms, ~1e−15).
    assert!(worst5 < 1e-13, "{worst5:e}");
    // 4 points (exact to degree 7) are not: their error is far above round-off.
    assert!(best4 > 1e-8, "{best4:e}");
}

/// The n-point rule applied on each of `parts` equal sub-intervals: a reference quadrature for
/// the rational bending integrand (the slices are leaked: a few kB, once per test).
fn composite_rule(n: usize, parts: usize) -> GaussRule {
    let base = gauss_legendre(n);
    let mut p = Vec::new();
    let mut w = Vec::new();
    for j in 0..parts {
        for (x, wi) in base.points.iter().zip(base.weights) {
            p.push((j as f64 + x) / parts as f64);
            w.push(wi / parts as f64);
        }
    }
    GaussRule {
        points: Box::leak(p.into_boxed_slice()),
        weights: Box::leak(w.into_boxed_slice()),
    }
}

/// An element of natural length l₀ stretched 1 % along x whose end slopes (|r′| = 1.01) are
/// turned by `angle` about `axis0` at node 1 and about `axis1` at node 2.
fn bent_element(l0: f64, angle: f64, axis0: Vector3<f64>, axis1: Vector3<f64>) -> ElementVector {
    let mut e = AncfCable::straight(&Vector3::zeros(), &(Vector3::x() * (1.01 * l0)), l0);
    let s0 = Rotation3::from_scaled_axis(axis0 * angle) * (Vector3::x() * 1.01);
    let s1 = Rotation3::from_scaled_axis(axis1 * angle) * (Vector3::x() * 1.01);
    e.fixed_rows_mut::<3>(3).copy_from(&s0);
    e.fixed_rows_mut::<3>(9).copy_from(&s1);
    e
}

#[test]
fn bending_quadrature_convergence() {
    // Bending terms alone (EA = ηA = 0) of a paper element, l₀ = 2.25/7 m, in three curved,
    // stretched states: a planar arch (end slopes ±0.25 rad, κ l₀ ≈ 0.5), a 3-D twisted
    // element (0.25 rad about z at node 1, about y at node 2, κ l₀ = 0.4–1.1) and a random
    // state (κ l₀ ≤ 0.65, |r′| = 0.99–1.21). Reference: the 8-point rule on 64 sub-intervals.
    let cable = AncfCable {
        ea: 0.0,
        damping_ea: 0.0,
        ..AncfCable::from_material(&paper_material(), L7)
    };
    let states = [
        ("arch", bent_element(L7, 0.25, Vector3::z(), -Vector3::z())),
        (
            "twisted",
            bent_element(L7, 0.25, Vector3::z(), Vector3::y()),
        ),
        ("random", random_state(&mut Lcg(1), L7)),
    ];
    let reference = composite_rule(8, 64);
    let a5 = gauss_legendre(AXIAL_GAUSS_POINTS);
    let zero = ElementVector::zeros();
    for (name, e) in states {
        let mut o_ref = AncfEval::default();
        cable.evaluate_with_rules(&e, &zero, true, &a5, &reference, &mut o_ref);
        let u_ref = cable.bending_energy_with_rule(&e, &reference);
        // The composite reference is converged: 8 × 32 sub-intervals agree to round-off.
        let u_half = cable.bending_energy_with_rule(&e, &composite_rule(8, 32));
        assert!((u_half - u_ref).abs() <= 1e-13 * u_ref);
        let mut errors = Vec::new();
        for n in 2..=8 {
            let r = gauss_legendre(n);
            let mut o = AncfEval::default();
            cable.evaluate_with_rules(&e, &zero, true, &a5, &r, &mut o);
            let eu = (cable.bending_energy_with_rule(&e, &r) - u_ref).abs() / u_ref;
            let ef = rel_err_vec(&o.force, &o_ref.force);
            let ek = rel_err_mat(&o.stiffness, &o_ref.stiffness);
            println!(
                "bending {name}, {n} points: energy {eu:.1e}, force {ef:.1e}, tangent {ek:.1e}"
            );
            errors.push([eu, ef, ek]);
        }
        // Convergence: two more points gain more than a decade in every quantity.
        for i in 0..errors.len() - 2 {
            for (later, earlier) in errors[i + 2].iter().zip(&errors[i]) {
                assert!(*later < 0.1 * earlier, "{name}: n = {}", i + 2);
            }
        }
        // The chosen count (measured: arch 3e−9 / 8e−7 / 3e−6, twisted 9e−5 / 4e−4 / 2e−3,
        // random 2e−5 / 6e−5 / 3e−4), bounded with a factor ~3 of margin.
        let chosen = errors[BENDING_GAUSS_POINTS - 2];
        assert!(
            chosen[0] < 3e-4 && chosen[1] < 1.5e-3 && chosen[2] < 6e-3,
            "{name}: {chosen:?}"
        );
    }
}

#[test]
fn fused_pass_equals_separate_axial_and_bending_passes() {
    // evaluate() runs the axial and bending integrals in one pass over the 5 shared points;
    // the same sums computed separately (EI = 0, then EA = ηA = 0) must agree to round-off.
    let cable = balanced_cable();
    let axial_only = AncfCable { ei: 0.0, ..cable };
    let bending_only = AncfCable {
        ea: 0.0,
        damping_ea: 0.0,
        ..cable
    };
    let mut rng = Lcg(17);
    for _ in 0..5 {
        let e = random_state(&mut rng, cable.length);
        let edot = random_rate(&mut rng);
        let fused = eval(&cable, &e, &edot);
        let a = eval(&axial_only, &e, &edot);
        let b = eval(&bending_only, &e, &edot);
        // One addition per entry in a different order: ≲ 1e−15 of the largest entry.
        assert!(rel_err_vec(&(a.force + b.force), &fused.force) < 1e-14);
        assert!(rel_err_mat(&(a.stiffness + b.stiffness), &fused.stiffness) < 1e-14);
        assert!(rel_err_mat(&(a.damping + b.damping), &fused.damping) < 1e-14);
        // And the rules used by evaluate(): 5 shared points.
        let mut o = AncfEval::default();
        let r5 = gauss_legendre(5);
        cable.evaluate_with_rules(&e, &edot, true, &r5, &r5, &mut o);
        assert_eq!(o, fused);
    }
}

#[test]
fn evaluate_without_tangent_leaves_matrices_untouched_and_force_identical() {
    let cable = balanced_cable();
    let mut rng = Lcg(4);
    let e = random_state(&mut rng, cable.length);
    let edot = random_rate(&mut rng);
    let full = eval(&cable, &e, &edot);
    let mut out = AncfEval::default();
    out.stiffness.fill(7.0);
    cable.evaluate(&e, &edot, false, &mut out);
    assert_eq!(out.force, full.force);
    assert!(out.stiffness.iter().all(|&x| x == 7.0));
    assert!(out.damping.iter().all(|&x| x == 0.0));
}
