//! Two higher-order ESDIRK tableaus for diffsol's SDIRK solver, by Kennedy & Carpenter.
//!
//! | method | stages | order p | embedded p̂ | γ | `order` passed to diffsol |
//! |---|---|---|---|---|---|
//! | [`esdirk436l2sa`] ESDIRK4(3)6L\[2\]SA | 6 | 4 | 3 | 1/4 | 3 |
//! | [`esdirk547l2sa`] ESDIRK5(4)7L\[2\]SA | 7 | 5 | 4 | 23/125 = 0.184 | 4 |
//!
//! Both are explicit-first-stage, singly diagonally implicit (a₁₁ = 0, c₁ = 0, aᵢᵢ = γ for
//! i ≥ 2), stage order 2 (the "\[2\]"), L-stable ("L") and stiffly accurate ("SA": bⱼ = a_sj,
//! c_s = 1), so the step ends on the last stage, which is what diffsol's SDIRK solver requires
//! (`check_sdirk_rk` in diffsol's `runge_kutta.rs` tests a(s-1, j) == b(j) and c(s-1) == 1
//! exactly, which holds here because b is the same f64 values as A's last row). Stiff accuracy
//! gives R(∞) = 0, and it is what makes an index-1 DAE's algebraic unknowns come out of the
//! last stage solve rather than from a quadrature.
//!
//! # ESDIRK4(3)6L\[2\]SA
//!
//! The implicit (DIRK) half of the additive pair ARK4(3)6L\[2\]SA of C. A. Kennedy and
//! M. H. Carpenter, *Additive Runge–Kutta schemes for convection–diffusion–reaction equations*,
//! Appl. Numer. Math. 44 (2003) 139–181. Its coefficients are exact rationals; they satisfy the
//! order conditions exactly in rational arithmetic (checked while writing this module).
//! Source: ARKODE's `ARKODE_ARK436L2SA_DIRK_6_3_4` table, repository `LLNL/sundials`, file
//! `src/arkode/arkode_butcher_dirk.def` (commit 009b718baf3dfc8bef332df5f8bac189c19a04d7).
//! Note: ARKODE also has a *different* `ARKODE_ESDIRK436L2SA_6_3_4` (from the 2016 review, with
//! √2 in its coefficients); this module uses the 2003 ARK DIRK table.
//!
//! # ESDIRK5(4)7L\[2\]SA
//!
//! From C. A. Kennedy and M. H. Carpenter, *Diagonally implicit Runge–Kutta methods for ordinary
//! differential equations. A review*, NASA/TM–2016–219173 (2016). Of the two 7-stage fifth-order
//! variants there (ESDIRK5(4)7L\[2\]SA and ESDIRK5(4)7L\[2\]SA2, both with γ = 23/125) this is the
//! first. Source: ARKODE's `ARKODE_ESDIRK547L2SA_7_4_5` table in the same
//! `LLNL/sundials` `src/arkode/arkode_butcher_dirk.def`. Its coefficients are rational
//! approximations (13–15 digit numerators and denominators) of the irrational solution of the
//! order conditions; the order conditions hold to f64 round-off. As in ARKODE, a_i1 is
//! derived as c_i − Σ_{j≥2} a_ij and b₁ (b̂₁) as 1 − Σ_{j≥2} b_j (b̂_j). One stage abscissa
//! lies outside the step: c₆ = 26/25, so the right-hand side is evaluated at t_n + 1.04 h.
//!
//! In ARKODE's tables `q` is the method order, `p` the embedding order and `d` the *embedded
//! weights* b̂; diffsol's `d` is instead the difference b − b̂ (see `Tableau::tr_bdf2`).
//!
//! # The `order` given to diffsol
//!
//! diffsol uses `Tableau::order` only for step-size selection: the PI controller
//! (`Rk::factor` in diffsol's `runge_kutta.rs`, `pi_controller_raw(.., self.order() + 1)`,
//! i.e. exponents k/(order + 1)) and the initial step guess (`set_step_size`,
//! `(0.01 / max_d)^(1 / (1 + solver_order))`). It must therefore be the order of the error
//! estimate minus one, i.e. min(p, p̂): the local error estimate h Σ d_i K_i of a p(p̂) pair is
//! O(h^(min(p, p̂) + 1)). That is what diffsol's own tableaus do: `esdirk34()` is order 3 with an
//! order-4 embedding and passes 3, `tsit45()` is order 5 with an order-4 embedding and passes 4.
//! So the two methods here pass their embedded orders, 3 and 4.

use diffsol::{Tableau, TableauMat, TableauVec};

/// The raw coefficients of an `S`-stage ESDIRK pair, in the natural orientation: `a[i][j]` is
/// the coefficient of stage `j` in stage `i`.
#[derive(Clone, Copy, Debug)]
struct Esdirk<const S: usize> {
    a: [[f64; S]; S],
    /// Weights of the advancing method (order `order`).
    b: [f64; S],
    /// Weights of the embedded method (order `embedded_order`).
    b_hat: [f64; S],
    c: [f64; S],
    order: usize,
    embedded_order: usize,
}

impl<const S: usize> Esdirk<S> {
    /// The diffsol tableau: `d = b − b̂`, `order = min(p, p̂)` (see the module docs), no dense
    /// output coefficients (diffsol then interpolates with Hermite polynomials).
    fn tableau(&self) -> Tableau<f64> {
        let mut a = TableauMat::zeros(S, S);
        let mut d = TableauVec::zeros(S);
        for i in 0..S {
            for j in 0..S {
                a[(i, j)] = self.a[i][j];
            }
            d[i] = self.b[i] - self.b_hat[i];
        }
        Tableau::new(
            a,
            TableauVec::from_slice(&self.b),
            TableauVec::from_slice(&self.c),
            d,
            self.order.min(self.embedded_order),
            None,
        )
    }
}

/// ESDIRK4(3)6L\[2\]SA: `ARKODE_ARK436L2SA_DIRK_6_3_4` (`LLNL/sundials`,
/// `src/arkode/arkode_butcher_dirk.def`), exact rationals.
fn esdirk436l2sa_coefficients() -> Esdirk<6> {
    const G: f64 = 1.0 / 4.0;
    Esdirk {
        a: [
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [1.0 / 4.0, G, 0.0, 0.0, 0.0, 0.0],
            [8611.0 / 62500.0, -1743.0 / 31250.0, G, 0.0, 0.0, 0.0],
            [
                5012029.0 / 34652500.0,
                -654441.0 / 2922500.0,
                174375.0 / 388108.0,
                G,
                0.0,
                0.0,
            ],
            [
                15267082809.0 / 155376265600.0,
                -71443401.0 / 120774400.0,
                730878875.0 / 902184768.0,
                2285395.0 / 8070912.0,
                G,
                0.0,
            ],
            [
                82889.0 / 524892.0,
                0.0,
                15625.0 / 83664.0,
                69875.0 / 102672.0,
                -2260.0 / 8211.0,
                G,
            ],
        ],
        b: [
            82889.0 / 524892.0,
            0.0,
            15625.0 / 83664.0,
            69875.0 / 102672.0,
            -2260.0 / 8211.0,
            1.0 / 4.0,
        ],
        b_hat: [
            4586570599.0 / 29645900160.0,
            0.0,
            178811875.0 / 945068544.0,
            814220225.0 / 1159782912.0,
            -3700637.0 / 11593932.0,
            61727.0 / 225920.0,
        ],
        c: [0.0, 1.0 / 2.0, 83.0 / 250.0, 31.0 / 50.0, 17.0 / 20.0, 1.0],
        order: 4,
        embedded_order: 3,
    }
}

/// ESDIRK5(4)7L\[2\]SA: `ARKODE_ESDIRK547L2SA_7_4_5` (`LLNL/sundials`,
/// `src/arkode/arkode_butcher_dirk.def`). The first column of A and the first weights are
/// derived from c and Σb = 1 exactly as ARKODE does (same order of operations).
fn esdirk547l2sa_coefficients() -> Esdirk<7> {
    const G: f64 = 23.0 / 125.0;
    let c = [
        0.0,
        46.0 / 125.0,
        1518047795759.0 / 14084074382095.0,
        13.0 / 25.0,
        5906118540659.0 / 9042400211275.0,
        26.0 / 25.0,
        1.0,
    ];
    let mut b = [
        0.0,
        -1319096626979.0 / 17356965168099.0,
        4356877330928.0 / 10268933656267.0,
        922991294344.0 / 3350617878647.0,
        4729382008034.0 / 14755765856909.0,
        -308199069217.0 / 5897303561678.0,
        G,
    ];
    let mut b_hat = [
        0.0,
        -12068858301481.0 / 111697653055985.0,
        30204157393951.0 / 62440428688139.0,
        26156819792768.0 / 110856972047457.0,
        33531609809941.0 / 89326307438822.0,
        -18686091006953.0 / 578397443530870.0,
        10582397456777.0 / 69011126173064.0,
    ];
    b[0] = b[1..].iter().fold(1.0, |acc, x| acc - x);
    b_hat[0] = b_hat[1..].iter().fold(1.0, |acc, x| acc - x);
    // a_i1 is left 0 here and filled in from c below.
    let mut a = [
        [0.0; 7],
        [0.0, G, 0.0, 0.0, 0.0, 0.0, 0.0],
        [
            0.0,
            -121529886477.0 / 3189120653983.0,
            G,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
        [
            0.0,
            186345625210.0 / 8596203768457.0,
            3681435451073.0 / 12579882114497.0,
            G,
            0.0,
            0.0,
            0.0,
        ],
        [
            0.0,
            -9898129553915.0 / 11630542248213.0,
            19565727496993.0 / 11159348038501.0,
            2073446517052.0 / 4961027473423.0,
            G,
            0.0,
            0.0,
        ],
        [
            0.0,
            -39752543191591.0 / 7894275939720.0,
            52228808998390.0 / 5821762529307.0,
            2756378382725.0 / 8748785577174.0,
            17322065038796.0 / 10556643942083.0,
            G,
            0.0,
        ],
        b,
    ];
    for (row, &c_i) in a.iter_mut().zip(c.iter()).take(6).skip(1) {
        row[0] = row[1..].iter().fold(c_i, |acc, x| acc - x);
    }
    Esdirk {
        a,
        b,
        b_hat,
        c,
        order: 5,
        embedded_order: 4,
    }
}

/// Kennedy & Carpenter's ESDIRK4(3)6L\[2\]SA (the DIRK half of ARK4(3)6L\[2\]SA, 2003): 6 stages,
/// order 4, embedded order 3, γ = 1/4, L-stable, stiffly accurate, explicit first stage.
/// Passed to diffsol with `order = 3` (the embedded order; see the module docs).
pub fn esdirk436l2sa() -> Tableau<f64> {
    esdirk436l2sa_coefficients().tableau()
}

/// Kennedy & Carpenter's ESDIRK5(4)7L\[2\]SA (NASA/TM–2016–219173): 7 stages, order 5, embedded
/// order 4, γ = 23/125, L-stable, stiffly accurate, explicit first stage.
/// Passed to diffsol with `order = 4` (the embedded order; see the module docs).
pub fn esdirk547l2sa() -> Tableau<f64> {
    esdirk547l2sa_coefficients().tableau()
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffsol::{
        NalgebraContext, NalgebraLU, NalgebraMat, NalgebraVec, OdeBuilder, OdeEquationsImplicit,
        OdeSolverMethod, OdeSolverProblem, OdeSolverStopReason, Vector,
    };
    use nalgebra::Complex;

    /// Tolerance for identities of coefficients that are (rational approximations of) exact
    /// solutions, evaluated in f64.
    const EXACT: f64 = 1e-14;

    fn both() -> (Esdirk<6>, Esdirk<7>) {
        (esdirk436l2sa_coefficients(), esdirk547l2sa_coefficients())
    }

    fn mat_vec<const S: usize>(a: &[[f64; S]; S], v: &[f64; S]) -> [f64; S] {
        std::array::from_fn(|i| (0..S).map(|j| a[i][j] * v[j]).sum())
    }

    fn mul<const S: usize>(u: &[f64; S], v: &[f64; S]) -> [f64; S] {
        std::array::from_fn(|i| u[i] * v[i])
    }

    fn dot<const S: usize>(u: &[f64; S], v: &[f64; S]) -> f64 {
        u.iter().zip(v).map(|(x, y)| x * y).sum()
    }

    /// One order condition Σ_i w_i Φ_i(t) = 1/γ(t) for the rooted tree t.
    struct Condition {
        order: usize,
        tree: &'static str,
        value: f64,
        exact: f64,
    }

    impl Condition {
        fn residual(&self) -> f64 {
            (self.value - self.exact).abs()
        }
    }

    /// The order conditions of the weights `w` with the stages of `m`: all 17 rooted trees up
    /// to order 5, and two of order 6 (the bushy and the tall tree), each written out as an
    /// explicit sum. `c` is the tableau's own c (its agreement with the row sums of A is a
    /// separate test).
    fn order_conditions<const S: usize>(m: &Esdirk<S>, w: &[f64; S]) -> Vec<Condition> {
        let a = &m.a;
        let c = m.c;
        let one = [1.0; S];
        let c2 = mul(&c, &c);
        let c3 = mul(&c2, &c);
        let c4 = mul(&c3, &c);
        let c5 = mul(&c4, &c);
        let ac = mat_vec(a, &c); // Σ_j a_ij c_j
        let ac2 = mat_vec(a, &c2); // Σ_j a_ij c_j²
        let ac3 = mat_vec(a, &c3); // Σ_j a_ij c_j³
        let aac = mat_vec(a, &ac); // Σ_jk a_ij a_jk c_k
        let aac2 = mat_vec(a, &ac2); // Σ_jk a_ij a_jk c_k²
        let aaac = mat_vec(a, &aac); // Σ_jkl a_ij a_jk a_kl c_l
        let aaaac = mat_vec(a, &aaac);
        let a_cac = mat_vec(a, &mul(&c, &ac)); // Σ_j a_ij c_j Σ_k a_jk c_k
        let cond = |order, tree, value, exact| Condition {
            order,
            tree,
            value,
            exact,
        };
        vec![
            cond(1, "Σ b_i = 1", dot(w, &one), 1.0),
            cond(2, "Σ b_i c_i = 1/2", dot(w, &c), 1.0 / 2.0),
            cond(3, "Σ b_i c_i² = 1/3", dot(w, &c2), 1.0 / 3.0),
            cond(3, "Σ b_i a_ij c_j = 1/6", dot(w, &ac), 1.0 / 6.0),
            cond(4, "Σ b_i c_i³ = 1/4", dot(w, &c3), 1.0 / 4.0),
            cond(
                4,
                "Σ b_i c_i a_ij c_j = 1/8",
                dot(w, &mul(&c, &ac)),
                1.0 / 8.0,
            ),
            cond(4, "Σ b_i a_ij c_j² = 1/12", dot(w, &ac2), 1.0 / 12.0),
            cond(4, "Σ b_i a_ij a_jk c_k = 1/24", dot(w, &aac), 1.0 / 24.0),
            cond(5, "Σ b_i c_i⁴ = 1/5", dot(w, &c4), 1.0 / 5.0),
            cond(
                5,
                "Σ b_i c_i² a_ij c_j = 1/10",
                dot(w, &mul(&c2, &ac)),
                1.0 / 10.0,
            ),
            cond(
                5,
                "Σ b_i (a_ij c_j)(a_ik c_k) = 1/20",
                dot(w, &mul(&ac, &ac)),
                1.0 / 20.0,
            ),
            cond(
                5,
                "Σ b_i c_i a_ij c_j² = 1/15",
                dot(w, &mul(&c, &ac2)),
                1.0 / 15.0,
            ),
            cond(
                5,
                "Σ b_i c_i a_ij a_jk c_k = 1/30",
                dot(w, &mul(&c, &aac)),
                1.0 / 30.0,
            ),
            cond(5, "Σ b_i a_ij c_j³ = 1/20", dot(w, &ac3), 1.0 / 20.0),
            cond(
                5,
                "Σ b_i a_ij c_j a_jk c_k = 1/40",
                dot(w, &a_cac),
                1.0 / 40.0,
            ),
            cond(5, "Σ b_i a_ij a_jk c_k² = 1/60", dot(w, &aac2), 1.0 / 60.0),
            cond(
                5,
                "Σ b_i a_ij a_jk a_kl c_l = 1/120",
                dot(w, &aaac),
                1.0 / 120.0,
            ),
            cond(6, "Σ b_i c_i⁵ = 1/6", dot(w, &c5), 1.0 / 6.0),
            cond(
                6,
                "Σ b_i a_ij a_jk a_kl a_lm c_m = 1/720",
                dot(w, &aaaac),
                1.0 / 720.0,
            ),
        ]
    }

    /// Asserts that `w` has order exactly `p`: every condition up to order p holds to
    /// [`EXACT`], and at least one of order p + 1 is violated by more than 1e-5.
    fn assert_order<const S: usize>(m: &Esdirk<S>, w: &[f64; S], p: usize, name: &str) {
        let conditions = order_conditions(m, w);
        for k in conditions.iter().filter(|k| k.order <= p) {
            assert!(
                k.residual() <= EXACT,
                "{name}: order {} condition {} violated: {} (residual {:e})",
                k.order,
                k.tree,
                k.value,
                k.residual()
            );
        }
        let next = conditions
            .iter()
            .filter(|k| k.order == p + 1)
            .map(Condition::residual)
            .fold(0.0, f64::max);
        assert!(
            next > 1e-5,
            "{name}: all listed order-{} conditions hold (max residual {next:e}), so the order \
             is not exactly {p}",
            p + 1
        );
    }

    fn check_structure<const S: usize>(m: &Esdirk<S>, gamma: f64, name: &str) {
        assert_eq!(m.a[0], [0.0; S], "{name}: explicit first stage");
        assert_eq!(m.c[0], 0.0, "{name}: c_1 = 0");
        assert_eq!(m.c[S - 1], 1.0, "{name}: c_s = 1");
        for i in 0..S {
            let row_sum: f64 = m.a[i].iter().sum();
            assert!(
                (row_sum - m.c[i]).abs() <= EXACT,
                "{name}: row {i} sums to {row_sum}, c = {}",
                m.c[i]
            );
            for j in i + 1..S {
                assert_eq!(m.a[i][j], 0.0, "{name}: a[{i}][{j}] above the diagonal");
            }
            if i > 0 {
                assert_eq!(m.a[i][i], gamma, "{name}: a[{i}][{i}] != γ");
            }
            // Exact equality: diffsol's check_sdirk_rk compares a(s-1, j) == b(j).
            assert_eq!(m.a[S - 1][i], m.b[i], "{name}: stiff accuracy, b_{i}");
        }
    }

    #[test]
    fn structure() {
        let (m4, m5) = both();
        check_structure(&m4, 0.25, "ESDIRK436L2SA");
        check_structure(&m5, 0.184, "ESDIRK547L2SA");
        // ESDIRK547L2SA: ARKODE derives a_i1 and b_1, b̂_1 from c and Σ = 1; the 2016 designs
        // have a_i1 = a_i2 (and so b_1 = b_2), which makes this a check of the transcribed
        // a_ij (j ≥ 2), b_j and c_i rather than a tautology.
        for i in 1..7 {
            assert!(
                (m5.a[i][0] - m5.a[i][1]).abs() <= EXACT,
                "ESDIRK547L2SA: a[{i}][0] = {} != a[{i}][1] = {}",
                m5.a[i][0],
                m5.a[i][1]
            );
        }
        assert!((m5.b_hat[0] - m5.b_hat[1]).abs() <= EXACT);
        // The ARK4(3)6L[2]SA DIRK has a zero second weight in both b and b̂.
        assert_eq!((m4.b[1], m4.b_hat[1]), (0.0, 0.0));
    }

    #[test]
    fn order_conditions_esdirk436l2sa() {
        let m = esdirk436l2sa_coefficients();
        assert_eq!((m.order, m.embedded_order), (4, 3));
        assert_order(&m, &m.b, 4, "ESDIRK436L2SA b");
        assert_order(&m, &m.b_hat, 3, "ESDIRK436L2SA b̂");
    }

    #[test]
    fn order_conditions_esdirk547l2sa() {
        let m = esdirk547l2sa_coefficients();
        assert_eq!((m.order, m.embedded_order), (5, 4));
        assert_order(&m, &m.b, 5, "ESDIRK547L2SA b");
        assert_order(&m, &m.b_hat, 4, "ESDIRK547L2SA b̂");
    }

    /// Stage order 2 (the "[2]" in the names): Σ_j a_ij c_j = c_i²/2 for every stage.
    #[test]
    fn stage_order_two() {
        fn check<const S: usize>(m: &Esdirk<S>) {
            let ac = mat_vec(&m.a, &m.c);
            for (i, (ac_i, c_i)) in ac.iter().zip(m.c).enumerate() {
                assert!((ac_i - c_i * c_i / 2.0).abs() <= EXACT, "stage {i}");
            }
        }
        let (m4, m5) = both();
        check(&m4);
        check(&m5);
    }

    /// R(z) = 1 + z bᵀ (I − zA)⁻¹ 1, with (I − zA) k = 1 solved by forward substitution
    /// (I − zA is lower triangular for a DIRK).
    fn stability_function<const S: usize>(m: &Esdirk<S>, z: Complex<f64>) -> Complex<f64> {
        let mut k = [Complex::new(0.0, 0.0); S];
        for i in 0..S {
            let rhs: Complex<f64> =
                1.0 + (0..i).map(|j| z * m.a[i][j] * k[j]).sum::<Complex<f64>>();
            k[i] = rhs / (1.0 - z * m.a[i][i]);
        }
        let bk: Complex<f64> = (0..S).map(|i| m.b[i] * k[i]).sum();
        1.0 + z * bk
    }

    /// 1e-3 … 1e6, 20 points a decade.
    fn log_grid() -> impl Iterator<Item = f64> + Clone {
        (-60..=120).map(|k| 10f64.powf(k as f64 / 20.0))
    }

    fn check_l_stable<const S: usize>(m: &Esdirk<S>, name: &str) {
        // A-stability on the imaginary axis …
        let mut max_axis = 0.0f64;
        for y in log_grid() {
            for z in [Complex::new(0.0, y), Complex::new(0.0, -y)] {
                let r = stability_function(m, z).norm();
                max_axis = max_axis.max(r);
                assert!(r <= 1.0 + 1e-12, "{name}: |R({z})| = {r}");
            }
        }
        // … and on a grid of the left half-plane (Re z from −1e-3 to −1e6, Im z 0 and ±1e-3 … 1e6).
        for x in log_grid() {
            for y in std::iter::once(0.0).chain(log_grid()) {
                for z in [Complex::new(-x, y), Complex::new(-x, -y)] {
                    let r = stability_function(m, z).norm();
                    assert!(r <= 1.0 + 1e-12, "{name}: |R({z})| = {r}");
                }
            }
        }
        // L-stability: R(z) → 0 as z → −∞ (stiffly accurate, explicit first stage: R ~ C/z).
        let r_inf = stability_function(m, Complex::new(-1e8, 0.0)).norm();
        assert!(r_inf < 1e-6, "{name}: |R(-1e8)| = {r_inf}");
        let r_inf_i = stability_function(m, Complex::new(0.0, 1e8)).norm();
        assert!(r_inf_i < 1e-6, "{name}: |R(1e8 i)| = {r_inf_i}");
        println!("{name}: max |R(iy)| on the grid = {max_axis}, |R(-1e8)| = {r_inf:e}");
    }

    #[test]
    fn l_stability() {
        let (m4, m5) = both();
        check_l_stable(&m4, "ESDIRK436L2SA");
        check_l_stable(&m5, "ESDIRK547L2SA");
    }

    /// For small z, R(z) − e^z = O(z^(p+1)): the stability function has the method's order.
    #[test]
    fn stability_function_matches_exponential() {
        fn check<const S: usize>(m: &Esdirk<S>, p: f64) {
            let e = |z: f64| (stability_function(m, Complex::new(z, 0.0)).re - z.exp()).abs();
            // halving z divides the error by ≈ 2^(p+1)
            let slope = (e(-0.1) / e(-0.05)).log2();
            assert!(
                (slope - (p + 1.0)).abs() < 0.25,
                "slope {slope}, expected {}",
                p + 1.0
            );
        }
        let (m4, m5) = both();
        check(&m4, 4.0);
        check(&m5, 5.0);
    }

    fn check_diffsol_tableau<const S: usize>(m: &Esdirk<S>, t: &Tableau<f64>) {
        assert_eq!(t.s(), S);
        assert_eq!(t.order(), m.embedded_order);
        for i in 0..S {
            for j in 0..S {
                assert_eq!(t.a(i, j), m.a[i][j], "a({i}, {j})");
            }
            assert_eq!(t.b()[i], m.b[i], "b({i})");
            assert_eq!(t.c()[i], m.c[i], "c({i})");
            assert_eq!(t.d()[i], m.b[i] - m.b_hat[i], "d({i})");
        }
        // the lower triangle is in place: stage i's coefficient run is a[i][0..i]
        for i in 0..S {
            assert_eq!(t.stage_coeffs(i), &m.a[i][..i]);
        }
        assert!(t.beta_t().is_none());
    }

    #[test]
    fn diffsol_tableaus() {
        let (m4, m5) = both();
        let t4 = esdirk436l2sa();
        let t5 = esdirk547l2sa();
        check_diffsol_tableau(&m4, &t4);
        check_diffsol_tableau(&m5, &t5);
        assert_eq!((t4.s(), t5.s()), (6, 7));
        assert_eq!((t4.order(), t5.order()), (3, 4));
        // consistent with diffsol's own ESDIRK: its b is order 3, its b − d order 4, order() = 3
        assert_eq!(Tableau::<f64>::esdirk34().order(), 3);
    }

    type M = NalgebraMat<f64>;
    type LS = NalgebraLU<f64>;

    /// Steps taken and the final state of an SDIRK run to `t_end`.
    fn run<Eqn>(problem: &OdeSolverProblem<Eqn>, tableau: Tableau<f64>, t_end: f64) -> Run
    where
        Eqn: OdeEquationsImplicit<T = f64, V = NalgebraVec<f64>, M = M, C = NalgebraContext>,
    {
        let state = problem.rk_state_and_consistent::<LS>(&tableau).unwrap();
        let mut solver = problem.sdirk_solver::<LS, _>(state, tableau).unwrap();
        solver.set_stop_time(t_end).unwrap();
        while !matches!(solver.step().unwrap(), OdeSolverStopReason::TstopReached) {}
        assert!((solver.state().t - t_end).abs() <= 1e-12 * t_end);
        let stats = solver.get_statistics();
        Run {
            steps: stats.number_of_steps,
            rejected: stats.number_of_error_test_failures,
            newton: stats.number_of_nonlinear_solver_iterations,
            y: solver.state().y.clone_as_vec(),
        }
    }

    struct Run {
        steps: usize,
        rejected: usize,
        newton: usize,
        y: Vec<f64>,
    }

    const LAMBDA: f64 = 1000.0;
    const T_END: f64 = 2.0;

    /// Stiff linear ODE: y₁' = −y₁, y₂' = −λ(y₂ − y₁), y(0) = (1, 0), with
    /// y₁ = e^(−t), y₂ = λ/(λ−1) (e^(−t) − e^(−λt)).
    fn ode_error(tableau: Tableau<f64>, tol: f64) -> (Run, f64) {
        let problem = OdeBuilder::<M>::new()
            .rtol(tol)
            .atol([tol; 2])
            .rhs_implicit(
                |x: &[f64], _p: &[f64], _t: f64, y: &mut [f64]| {
                    y[0] = -x[0];
                    y[1] = -LAMBDA * (x[1] - x[0]);
                },
                |_x: &[f64], _p: &[f64], _t: f64, v: &[f64], y: &mut [f64]| {
                    y[0] = -v[0];
                    y[1] = -LAMBDA * (v[1] - v[0]);
                },
            )
            .init(
                |_p: &[f64], _t: f64, y: &mut [f64]| {
                    y[0] = 1.0;
                    y[1] = 0.0;
                },
                2,
            )
            .build()
            .unwrap();
        let run = run(&problem, tableau, T_END);
        let exact = [
            (-T_END).exp(),
            LAMBDA / (LAMBDA - 1.0) * ((-T_END).exp() - (-LAMBDA * T_END).exp()),
        ];
        let err = max_error(&run.y, &exact);
        (run, err)
    }

    /// Index-1 DAE with a singular diagonal mass diag(1, 1, 0):
    /// y₁' = −y₁, y₂' = −λ(y₂ − y₃), 0 = y₃ − y₁², y(0) = (1, 0, 1), with y₁ = e^(−t),
    /// y₃ = e^(−2t), y₂ = λ/(λ−2) (e^(−2t) − e^(−λt)).
    fn dae_error(tableau: Tableau<f64>, tol: f64) -> (Run, f64) {
        let problem = OdeBuilder::<M>::new()
            .rtol(tol)
            .atol([tol; 3])
            .rhs_implicit(
                |x: &[f64], _p: &[f64], _t: f64, y: &mut [f64]| {
                    y[0] = -x[0];
                    y[1] = -LAMBDA * (x[1] - x[2]);
                    y[2] = x[2] - x[0] * x[0];
                },
                |x: &[f64], _p: &[f64], _t: f64, v: &[f64], y: &mut [f64]| {
                    y[0] = -v[0];
                    y[1] = -LAMBDA * (v[1] - v[2]);
                    y[2] = v[2] - 2.0 * x[0] * v[0];
                },
            )
            .mass(|x: &[f64], _p: &[f64], _t: f64, beta: f64, y: &mut [f64]| {
                // y = M x + β y
                y[0] = x[0] + beta * y[0];
                y[1] = x[1] + beta * y[1];
                y[2] *= beta;
            })
            .init(
                |_p: &[f64], _t: f64, y: &mut [f64]| {
                    y[0] = 1.0;
                    y[1] = 0.0;
                    y[2] = 1.0;
                },
                3,
            )
            .build()
            .unwrap();
        let run = run(&problem, tableau, T_END);
        let exact = [
            (-T_END).exp(),
            LAMBDA / (LAMBDA - 2.0) * ((-2.0 * T_END).exp() - (-LAMBDA * T_END).exp()),
            (-2.0 * T_END).exp(),
        ];
        let err = max_error(&run.y, &exact);
        (run, err)
    }

    fn max_error(y: &[f64], exact: &[f64]) -> f64 {
        y.iter()
            .zip(exact)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    }

    type Problem = fn(Tableau<f64>, f64) -> (Run, f64);
    type Method = (&'static str, fn() -> Tableau<f64>);

    /// Runs the three methods at rtol = atol = 1e-4, 1e-6, 1e-8, prints accepted steps,
    /// rejected steps, Newton iterations and the global error at `T_END` (see them with
    /// `cargo test -- --nocapture`), and asserts that the new methods' errors are at most 10·tol
    /// and fall by at least 100× from the loosest to the tightest tolerance. diffsol's
    /// `esdirk34` is run for comparison only.
    fn convergence(problem: Problem, name: &str) {
        use std::fmt::Write;
        let tols = [1e-4, 1e-6, 1e-8];
        let methods: [Method; 3] = [
            ("esdirk34", Tableau::<f64>::esdirk34),
            ("esdirk436l2sa", esdirk436l2sa),
            ("esdirk547l2sa", esdirk547l2sa),
        ];
        let mut table = format!("{name}: t_end = {T_END}, λ = {LAMBDA}, rtol = atol = tol\n");
        writeln!(
            table,
            "{:>14} {:>6} {:>6} {:>4} {:>7} {:>9}",
            "method", "tol", "steps", "rej", "newton", "error"
        )
        .unwrap();
        let mut failures = Vec::new();
        for (method, tableau) in methods {
            let mut errors = Vec::new();
            for tol in tols {
                let (run, err) = problem(tableau(), tol);
                writeln!(
                    table,
                    "{method:>14} {tol:>6.0e} {:>6} {:>4} {:>7} {err:>9.2e}",
                    run.steps, run.rejected, run.newton
                )
                .unwrap();
                errors.push(err);
                if method != "esdirk34" && err > 10.0 * tol {
                    failures.push(format!("{method} tol {tol:e}: error {err:e} > 10·tol"));
                }
            }
            if method != "esdirk34" && errors[2] * 100.0 > errors[0] {
                failures.push(format!(
                    "{method}: error fell only from {:e} to {:e}",
                    errors[0], errors[2]
                ));
            }
        }
        println!("{table}");
        assert!(failures.is_empty(), "{name}: {failures:#?}");
    }

    #[test]
    fn convergence_stiff_ode() {
        convergence(ode_error, "stiff ODE");
    }

    #[test]
    fn convergence_dae_singular_mass() {
        convergence(dae_error, "DAE, mass diag(1, 1, 0)");
    }
}
