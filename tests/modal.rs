//! Modal analysis against the paper's Tables 4–5, the numbers of validation/NOTES.md ("Modal reference
//! values"), and
//! closed forms for other parameter sets (paper Section 3).

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, DVector};
use tether_dae::config::{Config, Lumping};
use tether_dae::modal::analytical::{characteristic_function, tethered_roots};
use tether_dae::modal::convergence::{
    Case, DiscreteModel, ANCF_ELEMENTS, CONVERGENCE_MODES, CSV_FILE, LUMPED_POINTS,
};
use tether_dae::modal::discrete::{self, AncfAssembly, AxialModel, MAX_DOF};
use tether_dae::modal::eigen::{eigenvalues, elastic_frequencies};
use tether_dae::modal::{self, CharacteristicEquation, ElasticRod, ModalResults, TipMasses};
use tether_dae::scenario::{self, Overrides};
use tether_dae::Error;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// models/paper-single-tether.toml (Table 1, ρ = 429.3 kg/m³, lumping "paper") with the given
/// discretisation.
fn paper(lumped_points: usize, ancf_elements: usize) -> Config {
    let overrides = Overrides {
        lumped_points: Some(lumped_points),
        ancf_elements: Some(ancf_elements),
        ..Overrides::default()
    };
    scenario::load_with(&root().join("models/paper-single-tether.toml"), &overrides)
        .expect("the paper scenario loads")
}

/// A parameter set other than the paper's: tip masses (kg), length (m), diameter (m), Young's
/// modulus (Pa), density (kg/m³).
#[derive(Debug, Clone, Copy)]
struct Params {
    chaser: f64,
    target: f64,
    length: f64,
    diameter: f64,
    youngs_modulus: f64,
    density: f64,
}

/// Parameter sets varying every input: heavy dissimilar tips (Kevlar case of Table 6), tips much
/// heavier than the tether, tips LIGHTER than the tether, equal tips on a stiff short steel rod.
const OTHER: [Params; 4] = [
    Params {
        chaser: 500.0,
        target: 8000.0,
        length: 100.0,
        diameter: 0.05,
        youngs_modulus: 131e9,
        density: 1440.0,
    },
    Params {
        chaser: 1.0,
        target: 50.0,
        length: 10.0,
        diameter: 0.002,
        youngs_modulus: 1e9,
        density: 1000.0,
    },
    Params {
        chaser: 0.05,
        target: 0.02,
        length: 5.0,
        diameter: 0.01,
        youngs_modulus: 2e8,
        density: 1200.0,
    },
    Params {
        chaser: 2.0,
        target: 2.0,
        length: 1.0,
        diameter: 0.003,
        youngs_modulus: 5e10,
        density: 7800.0,
    },
];

/// The paper configuration with its physical parameters replaced by `p`.
fn config_with(p: Params, lumping: Lumping) -> Config {
    scenario::variant(&paper(10, 7), |s| {
        (s.chaser.mass, s.target.mass) = (p.chaser, p.target);
        let t = &mut s.tether;
        (t.length, t.diameter, t.area) = (p.length, Some(p.diameter), None);
        (t.youngs_modulus, t.density) = (p.youngs_modulus, p.density);
        t.bending_stiffness = Some(p.youngs_modulus * PI * p.diameter.powi(4) / 64.0);
        s.model.lumping = Some(scenario::lumping_name(lumping).into());
    })
    .expect("the parameter set is a valid scenario")
}

fn tips_of(c: &Config) -> TipMasses {
    modal::tip_masses(c)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

// ---------------------------------------------------------------------------------------------
// Tables 4 and 5 (validation/paper-tables.toml)
// ---------------------------------------------------------------------------------------------

struct PrintedTable {
    decimals: i32,
    lumped_points: usize,
    ancf_elements: usize,
    analytical_equation: String,
    columns: Vec<(String, Vec<f64>)>,
}

fn printed_table(name: &str) -> PrintedTable {
    let text = std::fs::read_to_string(root().join("validation/paper-tables.toml"))
        .expect("validation/paper-tables.toml is readable");
    let doc: toml::Table = toml::from_str(&text).expect("validation/paper-tables.toml parses");
    let t = doc[name].as_table().expect("table present");
    let int = |k: &str| t[k].as_integer().expect("integer") as usize;
    let columns = ["analytical", "dumbbell", "lumped_mass", "ancf"]
        .iter()
        .map(|&k| {
            let v = t[k]
                .as_array()
                .expect("array")
                .iter()
                .map(|x| x.as_float().expect("float"))
                .collect();
            (k.to_string(), v)
        })
        .collect();
    PrintedTable {
        decimals: t["decimals"].as_integer().expect("decimals") as i32,
        lumped_points: int("lumped_points"),
        ancf_elements: int("ancf_elements"),
        analytical_equation: t["analytical_equation"].as_str().expect("str").to_string(),
        columns,
    }
}

/// Compares every printed value with ours within two units of the last printed digit (the
/// printed precision, validation/paper-tables.toml); collects every mismatch into one message
/// that names the table, column and mode.
fn compare(name: &str, table: &PrintedTable, ours: &ModalResults) {
    let tolerance = 2.0 * 10f64.powi(-table.decimals);
    let analytical = match table.analytical_equation.as_str() {
        "24" | "26" => &ours.analytical_exact,
        "27" => &ours.analytical_simplified,
        other => panic!("unknown analytical equation {other}"),
    };
    let mut failures = Vec::new();
    for (column, printed) in &table.columns {
        let computed = match column.as_str() {
            "analytical" => analytical,
            "dumbbell" => &ours.dumbbell,
            "lumped_mass" => &ours.lumped_mass,
            "ancf" => &ours.ancf,
            _ => unreachable!(),
        };
        assert!(
            computed.len() >= printed.len(),
            "{name} {column}: too few modes"
        );
        for (k, (&p, &c)) in printed.iter().zip(computed).enumerate() {
            println!(
                "{name} {column:>11} mode {}: paper {p:>9}  ours {c:.6}",
                k + 1
            );
            if (p - c).abs() > tolerance {
                failures.push(format!(
                    "{name} {column} mode {}: paper {p}, ours {c:.6} (|Δ| = {:.2e} > {tolerance:e})",
                    k + 1,
                    (p - c).abs()
                ));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "values not reproduced:\n{}",
        failures.join("\n")
    );
}

#[test]
fn table4_main_tether_is_reproduced() {
    let table = printed_table("table4");
    let report = modal::modes(&paper(table.lumped_points, table.ancf_elements), 5).unwrap();
    assert_eq!(report.lumped_points, 100);
    compare("Table 4", &table, &report.tether);
}

#[test]
fn table5_tethered_system_is_reproduced() {
    let table = printed_table("table5");
    let report = modal::modes(&paper(table.lumped_points, table.ancf_elements), 5).unwrap();
    assert_eq!(report.lumped_points, 10);
    compare("Table 5", &table, &report.system);
}

// ---------------------------------------------------------------------------------------------
// validation/NOTES.md, "Modal reference values" (this code's measurement, pinned; Eq. 26 a
// closed form; tolerance: one unit of the last digit given there)
// ---------------------------------------------------------------------------------------------

fn assert_close(what: &str, ours: &[f64], expected: &[f64], tolerance: f64) {
    assert!(ours.len() >= expected.len(), "{what}: {ours:?}");
    for (k, (&o, &e)) in ours.iter().zip(expected).enumerate() {
        assert!(
            (o - e).abs() <= tolerance,
            "{what} mode {}: ours {o}, expected {e} ± {tolerance}",
            k + 1
        );
    }
}

#[test]
fn facts_numbers_are_reproduced() {
    let c100 = paper(100, 7);
    let c10 = paper(10, 7);
    let r100 = modal::modes(&c100, 5).unwrap();
    let r10 = modal::modes(&c10, 5).unwrap();
    // Eq. 26 first root 1.9482 Hz; Eq. 27 1.947 (validation/NOTES.md, "Modal reference values").
    assert_close("Eq. 26", &r10.system.analytical_exact, &[1.9482], 1e-4);
    assert_close("Eq. 27", &r10.system.analytical_simplified, &[1.947], 1e-3);
    // f₁ = (1/2L)√(E/ρ) = 71.59 Hz alone.
    assert_close("Eq. 24", &r10.tether.analytical_exact, &[71.59], 1e-2);
    // Lumped mass, paper convention (validation/NOTES.md, "Lumped-mass convention"): N = 100 alone, N = 10 with tips.
    assert_close(
        "lumped N=100 alone",
        &r100.tether.lumped_mass,
        &[71.240, 142.463, 213.652, 284.791, 355.861],
        1e-3,
    );
    assert_close(
        "lumped N=10 tips",
        &r10.system.lumped_mass,
        &[1.9481, 74.5740, 147.5549, 217.5493, 283.1197],
        1e-4,
    );
    // ANCF, 7 elements (validation/NOTES.md, "Modal reference values").
    assert_close(
        "ANCF 7 alone",
        &r10.tether.ancf,
        &[71.5945, 143.1897, 214.7942, 286.4428, 358.2195],
        1e-4,
    );
    assert_close(
        "ANCF 7 tips",
        &r10.system.ancf,
        &[1.94816, 71.64753, 143.21648, 214.81391, 286.46367],
        1e-5,
    );
    // Modified dumbbell: 45.58 Hz alone, 1.949 Hz with the bodies.
    assert_close("dumbbell alone", &r10.tether.dumbbell, &[45.58], 1e-2);
    assert_close("dumbbell tips", &r10.system.dumbbell, &[1.949], 1e-3);
    assert_eq!(r10.tether.dumbbell.len(), 1);
    assert_eq!(r10.system.dumbbell.len(), 1);
}

#[test]
fn sub_tether_configuration_uses_the_main_tether_only() {
    // The paper's modal analysis has no sub-tethers: the sub-tether scenario (same Table 1
    // parameters) must give exactly the single-tether numbers for the same discretisation.
    let overrides = Overrides {
        lumped_points: Some(10),
        ancf_elements: Some(7),
        ..Overrides::default()
    };
    let sub = scenario::load_with(&root().join("models/paper-sub-tether.toml"), &overrides)
        .expect("sub-tether scenario loads");
    let single = scenario::variant(&paper(10, 7), |s| {
        s.model.lumping = Some(scenario::lumping_name(sub.model.lumping).into());
    })
    .unwrap();
    assert_eq!(
        sub.tether, single.tether,
        "same main tether as the single scenario"
    );
    let a = modal::modes(&sub, 5).unwrap();
    let b = modal::modes(&single, 5).unwrap();
    assert_eq!(a, b);
}

// ---------------------------------------------------------------------------------------------
// Independent checks for other parameter sets (relative tolerance 1e-4 unless stated)
// ---------------------------------------------------------------------------------------------

#[test]
fn lumped_chain_matches_closed_forms() {
    // Paper convention: free–free chain of n equal masses m and springs k,
    //   ω_j = 2√(k/m) sin(jπ/2n), j = 1..n−1 (standard result, eigenvectors cos((i+½)jπ/n)).
    // Uniform convention: S segments, interior masses m, end masses m/2,
    //   ω_j = 2√(k/m) sin(jπ/2S), j = 1..S (eigenvectors cos(jπi/S); the half end masses make
    //   the end equations identical to the interior ones).
    for p in OTHER {
        for lumping in [Lumping::Paper, Lumping::Uniform] {
            let c = config_with(p, lumping);
            let material = &c.tether.material;
            let m_t = material.mass_per_length() * p.length;
            for n_points in [1, 4, 25] {
                let segments = n_points + 1;
                let k = material.ea() * segments as f64 / p.length;
                let model = discrete::lumped_mass(&c.tether, n_points, lumping, None).unwrap();
                let f = elastic_frequencies(&model, 1000).unwrap();
                assert_eq!(f.len(), n_points + 1, "N + 1 elastic modes");
                let expected: Vec<f64> = match lumping {
                    Lumping::Paper => {
                        let n = (n_points + 2) as f64;
                        let m = m_t / n;
                        (1..=n_points + 1)
                            .map(|j| 2.0 * (k / m).sqrt() * (j as f64 * PI / (2.0 * n)).sin())
                            .collect()
                    }
                    Lumping::Uniform => {
                        let s = segments as f64;
                        let m = m_t / s;
                        (1..=segments)
                            .map(|j| 2.0 * (k / m).sqrt() * (j as f64 * PI / (2.0 * s)).sin())
                            .collect()
                    }
                };
                for (j, (&fj, &w)) in f.iter().zip(&expected).enumerate() {
                    let fe = w / (2.0 * PI);
                    assert!(
                        rel(fj, fe) < 1e-4,
                        "{p:?} {lumping:?} N={n_points} mode {}: {fj} vs {fe}",
                        j + 1
                    );
                }
            }
        }
    }
}

#[test]
fn dumbbell_matches_closed_form() {
    // ω = √(k(1/m₁ + 1/m₂)), k = EA/L (Eqs. 28–30).
    for p in OTHER {
        let c = config_with(p, Lumping::Paper);
        let k = c.tether.material.ea() / p.length;
        let half = 0.5 * c.tether.material.mass_per_length() * p.length;
        for (tips, m1, m2) in [(None, half, half), (Some(tips_of(&c)), p.chaser, p.target)] {
            let model = discrete::dumbbell(&c.tether, tips);
            let f = elastic_frequencies(&model, 5).unwrap();
            assert_eq!(f.len(), 1);
            let expected = (k * (1.0 / m1 + 1.0 / m2)).sqrt() / (2.0 * PI);
            assert!(rel(f[0], expected) < 1e-4, "{p:?}: {} vs {expected}", f[0]);
        }
    }
}

#[test]
fn characteristic_roots_satisfy_their_equations() {
    // For every parameter set: the roots of Eq. 26 / Eq. 27 satisfy the tan form (compared as
    // angles, atan(tan θ) vs atan(rhs) modulo π, to 1e-10 rad — the tan form itself is
    // unbounded near its poles), are strictly increasing, lie one per interval (kπ, (k+1)π)
    // (Eq. 27: (kπ, kπ + π/2)), and a dense sign-change count of the pole-free form over
    // (0, Kπ] (step π/2000) finds exactly K roots, the same ones to 1e-6.
    let count = 12;
    for p in OTHER.iter().copied().chain([Params {
        chaser: 10.0,
        target: 3.5,
        length: 2.25,
        diameter: 0.005,
        youngs_modulus: 4.456e7,
        density: 429.3,
    }]) {
        let c = config_with(p, Lumping::Paper);
        let m_t = c.tether.material.mass_per_length() * p.length;
        let (mu_s, mu_t) = (p.chaser / m_t, p.target / m_t);
        for eq in [
            CharacteristicEquation::Exact,
            CharacteristicEquation::Simplified,
        ] {
            let roots = tethered_roots(eq, mu_s, mu_t, count).unwrap();
            assert_eq!(roots.len(), count);
            let width = match eq {
                CharacteristicEquation::Exact => PI,
                CharacteristicEquation::Simplified => PI / 2.0,
            };
            for (k, &theta) in roots.iter().enumerate() {
                let base = k as f64 * PI;
                assert!(
                    theta > base && theta < base + width,
                    "{p:?} {eq:?} root {k}"
                );
                if k > 0 {
                    assert!(theta > roots[k - 1]);
                }
                // Right-hand sides of Eqs. 26 and 27 in θ: ω²-terms via λ = θ/L.
                let rhs = match eq {
                    CharacteristicEquation::Exact => {
                        (mu_s + mu_t) * theta / (mu_s * mu_t * theta * theta - 1.0)
                    }
                    CharacteristicEquation::Simplified => (mu_s + mu_t) / (mu_s * mu_t * theta),
                };
                let mut d = theta.tan().atan() - rhs.atan();
                d -= PI * (d / PI).round();
                assert!(
                    d.abs() < 1e-10,
                    "{p:?} {eq:?} root {k}: tan-form angle residual {d}"
                );
            }
            // Dense sampling of the pole-free function.
            let steps = 2000 * count;
            let h = count as f64 * PI / steps as f64;
            let mut found = Vec::new();
            let start = match eq {
                CharacteristicEquation::Exact => 1e-9, // skip the rigid root θ = 0
                CharacteristicEquation::Simplified => 0.0,
            };
            let g = |t: f64| characteristic_function(eq, t, mu_s, mu_t);
            let mut prev = (start, g(start));
            for i in 1..=steps {
                let t = i as f64 * h;
                let v = g(t);
                if v == 0.0 || v.signum() != prev.1.signum() {
                    found.push(0.5 * (prev.0 + t));
                }
                prev = (t, v);
            }
            assert_eq!(found.len(), count, "{p:?} {eq:?}: sampled roots {found:?}");
            for (a, b) in found.iter().zip(&roots) {
                assert!((a - b).abs() <= h, "{p:?} {eq:?}: sampled {a} vs {b}");
            }
        }
    }
}

#[test]
fn ancf_converges_to_the_analytical_frequencies() {
    // Hermite-cubic elements: the first five frequencies with 30 elements agree with Eq. 24
    // (alone) and Eq. 26 (with tips) to 1e-4 relative, and the error of every mode decreases
    // from 2 to 4 to 8 to 16 elements (monotone h-convergence) wherever it is above round-off.
    for p in OTHER {
        let c = config_with(p, Lumping::Paper);
        let rod = ElasticRod::new(&c.tether.material, p.length);
        let t = tips_of(&c);
        for (tips, reference) in [
            (None, rod.free_free(5)),
            (
                Some(t),
                rod.tethered(t.chaser, t.target, CharacteristicEquation::Exact, 5)
                    .unwrap(),
            ),
        ] {
            let m = discrete::ancf(&c.tether, 30, tips).unwrap();
            let f = elastic_frequencies(&m, 5).unwrap();
            for (k, (&fk, &fa)) in f.iter().zip(&reference).enumerate() {
                assert!(
                    rel(fk, fa) < 1e-4,
                    "{p:?} tips {tips:?} mode {}: {fk} vs {fa}",
                    k + 1
                );
            }
            let mut last = [f64::INFINITY; 5];
            for n in [2, 4, 8, 16] {
                let m = discrete::ancf(&c.tether, n, tips).unwrap();
                let f = elastic_frequencies(&m, 5).unwrap();
                for (k, (&fk, &fa)) in f.iter().zip(&reference).enumerate() {
                    let e = rel(fk, fa);
                    // Monotonicity is meaningful only above round-off (a tip-dominated first
                    // mode is exact to 1e-13 already with two elements).
                    if e > 1e-10 {
                        assert!(
                            e < last[k],
                            "{p:?} n={n} mode {}: error {e} ≥ {}",
                            k + 1,
                            last[k]
                        );
                    }
                    last[k] = e;
                }
            }
        }
    }
}

#[test]
fn lumped_mass_converges_to_the_analytical_frequencies() {
    // With 400 interior points the first five frequencies agree with Eq. 24 / Eq. 26: uniform
    // lumping to 1e-4 relative (the chain's dispersion error is ~(kπ/2S)²/6 ≈ 6.4e-5 for k = 5, S = 401);
    // the paper's lumping to 2e-3, because its n = N + 2 equal masses over n − 1 springs make
    // ω₁ = 2√(k/m) sin(π/2n) ≈ (π/L)√(E/ρ)·√(1 − 1/n), a first-order error 1/(2n) ≈ 1.24e-3 (plus the dispersion, 1.3e-3 in all).
    for p in OTHER {
        for lumping in [Lumping::Paper, Lumping::Uniform] {
            let c = config_with(p, lumping);
            let rod = ElasticRod::new(&c.tether.material, p.length);
            let t = tips_of(&c);
            for (tips, reference) in [
                (None, rod.free_free(5)),
                (
                    Some(t),
                    rod.tethered(t.chaser, t.target, CharacteristicEquation::Exact, 5)
                        .unwrap(),
                ),
            ] {
                let m = discrete::lumped_mass(&c.tether, 400, lumping, tips).unwrap();
                let f = elastic_frequencies(&m, 5).unwrap();
                for (k, (&fk, &fa)) in f.iter().zip(&reference).enumerate() {
                    let tol = if lumping == Lumping::Paper {
                        2e-3
                    } else {
                        1e-4
                    };
                    assert!(
                        rel(fk, fa) < tol,
                        "{p:?} {lumping:?} tips {tips:?} mode {}: {fk} vs {fa}",
                        k + 1
                    );
                }
            }
        }
    }
}

#[test]
fn ancf_axial_and_transverse_coordinates_decouple() {
    // At the straight unstressed reference the axial–transverse blocks of the assembled 3-D K
    // and M vanish (to round-off, 1e-12 of the largest entry), so bending cannot leak into the
    // axial spectrum; and the element-by-element axial extraction used by `discrete::ancf`
    // gives the same matrices as picking the axial rows/columns of the 3-D assembly (to 1e-12
    // of the largest entry: only the summation order differs).
    for p in OTHER {
        let c = config_with(p, Lumping::Paper);
        let t = tips_of(&c);
        for n in [1, 3, 7, 12] {
            let a = AncfAssembly::new(&c.tether, n).unwrap();
            let (k, m) = a.axial_coupling();
            assert!(
                k < 1e-12 && m < 1e-12,
                "{p:?} n={n}: coupling K {k:e}, M {m:e}"
            );
            for tips in [None, Some(t)] {
                let full = a.axial_model(tips);
                let direct = discrete::ancf(&c.tether, n, tips).unwrap();
                let dk = (&full.stiffness - &direct.stiffness).amax();
                let dm = (&full.mass - &direct.mass).amax();
                assert!(
                    dk <= 1e-12 * full.stiffness.amax(),
                    "{p:?} n={n}: ΔK {dk:e}"
                );
                assert!(dm <= 1e-12 * full.mass.amax(), "{p:?} n={n}: ΔM {dm:e}");
                assert_eq!(full.rigid_mode, direct.rigid_mode);
            }
            // The axial block is a Hermite bar: 2(n + 1) coordinates, 2n + 1 elastic modes.
            let f = elastic_frequencies(&a.axial_model(None), 1000).unwrap();
            assert_eq!(f.len(), 2 * n + 1);
        }
    }
}

#[test]
fn fine_discretisations_keep_the_tip_mode() {
    // With 600 lumped points the paper system's tip mode (ω² ≈ 150 rad²/s²) is 5e-9 of
    // ω²_max ≈ 2.9e10, so a size threshold such as 1e-8·ω²_max cannot tell it from the rigid
    // mode; the exact removal keeps it. References: Eq. 26, 1.9482 Hz (validation/NOTES.md,
    // "Modal reference values"; to 1e-4 relative, the digits given there), and Eq. 24, 71.5945 Hz alone: within the paper lumping's
    // first-order error 1/(2(N + 2)) ≈ 8.3e-4 (bound 9e-4) for the chain, 1e-6 for 300 ANCF
    // elements.
    let c = paper(600, 300);
    let r = modal::modes(&c, 5).unwrap();
    assert!(
        rel(r.system.lumped_mass[0], 1.9482) < 1e-4,
        "{:?}",
        r.system.lumped_mass
    );
    assert!(rel(r.system.ancf[0], 1.9482) < 1e-4, "{:?}", r.system.ancf);
    assert!(
        rel(r.tether.lumped_mass[0], 71.5945) < 9e-4,
        "{:?}",
        r.tether.lumped_mass
    );
    assert!(rel(r.tether.ancf[0], 71.5945) < 1e-6, "{:?}", r.tether.ancf);
}

#[test]
fn oversized_discretisations_are_refused() {
    // More than MAX_DOF axial coordinates is an error before any allocation (the scenario
    // layer allows counts up to 100000; a dense 100002² problem would need 80 GB).
    for (points, elements) in [
        (100_000, 7),
        (10, 100_000),
        (MAX_DOF - 1, 7),
        (10, MAX_DOF / 2),
    ] {
        match modal::modes(&paper(points, elements), 5) {
            Err(Error::Modal { reason }) => assert!(reason.contains("limit"), "{reason}"),
            other => panic!("N={points}, n={elements}: expected an error, got {other:?}"),
        }
    }
    // No chain at all cannot reach the modal analysis: a Config is validated, and a variant
    // without lumped points is refused by the scenario layer, naming the field.
    let none = scenario::variant(&paper(10, 7), |s| s.model.lumped_points = Some(0));
    let e = none.expect_err("0 lumped points is refused").to_string();
    assert!(e.contains("model.lumped_points"), "{e}");
}

#[test]
fn eigen_solver_rejects_bad_problems() {
    // A mass matrix that is not positive definite, a stiffness with two rigid modes (two
    // disconnected springs), and a "rigid mode" that K does not annihilate are reported as
    // Error::Modal, not as wrong numbers.
    let k = DMatrix::from_row_slice(2, 2, &[1.0, -1.0, -1.0, 1.0]);
    let m = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0]);
    assert!(matches!(eigenvalues(&k, &m), Err(Error::Modal { .. })));
    let mut k4 = DMatrix::zeros(4, 4);
    for (i, j) in [(0, 1), (2, 3)] {
        k4[(i, i)] += 1.0;
        k4[(j, j)] += 1.0;
        k4[(i, j)] -= 1.0;
        k4[(j, i)] -= 1.0;
    }
    let disconnected = AxialModel {
        stiffness: k4,
        mass: DMatrix::identity(4, 4),
        rigid_mode: DVector::from_element(4, 1.0),
    };
    match elastic_frequencies(&disconnected, 5) {
        Err(Error::Modal { reason }) => assert!(reason.contains("second zero mode"), "{reason}"),
        other => panic!("expected a zero-mode error, got {other:?}"),
    }
    let wrong_rigid = AxialModel {
        stiffness: k.clone(),
        mass: DMatrix::identity(2, 2),
        rigid_mode: DVector::from_vec(vec![1.0, 0.0]),
    };
    assert!(matches!(
        elastic_frequencies(&wrong_rigid, 5),
        Err(Error::Modal { .. })
    ));
    // The unit spring between unit masses: ω² = 2 (closed form √(k(1/m₁ + 1/m₂))); the full
    // spectrum is {0, 2}.
    let spring = AxialModel {
        stiffness: k.clone(),
        mass: DMatrix::identity(2, 2),
        rigid_mode: DVector::from_element(2, 1.0),
    };
    let f = elastic_frequencies(&spring, 5).unwrap();
    assert_eq!(f.len(), 1);
    assert!(rel(f[0], 2f64.sqrt() / (2.0 * PI)) < 1e-12);
    let all = eigenvalues(&k, &DMatrix::identity(2, 2)).unwrap();
    assert!(
        all[0].abs() < 1e-15 && (all[1] - 2.0).abs() < 1e-14,
        "{all:?}"
    );
}

// ---------------------------------------------------------------------------------------------
// Convergence study (Figs. 16–17)
// ---------------------------------------------------------------------------------------------

#[test]
fn convergence_study_rows_and_files() {
    let c = paper(10, 7);
    let study = modal::convergence(&c).unwrap();
    // Every count of both models and cases, min(5, available modes) rows each.
    let expected_rows: usize = 2 * LUMPED_POINTS
        .iter()
        .map(|&n| (n + 1).min(CONVERGENCE_MODES))
        .sum::<usize>()
        + 2 * ANCF_ELEMENTS
            .iter()
            .map(|&n| (2 * n + 1).min(CONVERGENCE_MODES))
            .sum::<usize>();
    assert_eq!(study.rows.len(), expected_rows);
    // The study's N = 100 tether row and N = 10 system row are Table 4 / Table 5's lumped
    // column (validation/NOTES.md, "Modal reference values", ±1 unit of the last digit given there).
    let pick = |model, case, count, mode| {
        study
            .rows_of(model, case)
            .find(|r| r.count == count && r.mode == mode)
            .unwrap()
            .frequency_hz
    };
    assert!((pick(DiscreteModel::LumpedMass, Case::Tether, 100, 5) - 355.861).abs() < 1e-3);
    assert!((pick(DiscreteModel::LumpedMass, Case::System, 10, 2) - 74.5740).abs() < 1e-4);
    assert!((pick(DiscreteModel::Ancf, Case::System, 7, 5) - 286.46367).abs() < 1e-5);
    // Converged ends of the curves (Figs. 16–17 show errors falling with the count): with the
    // paper's lumping, the 200-point chain is within 1/(2(N + 2)) + (5π/2(N + 2))²/6 ≈ 2.73e-3
    // (bound 2.8e-3) of the analytical values (first-order error of the equal end masses, see
    // lumped_mass_converges_to_the_analytical_frequencies, plus dispersion), and 30 ANCF
    // elements within 1e-6.
    for case in [Case::Tether, Case::System] {
        for r in study
            .rows_of(DiscreteModel::LumpedMass, case)
            .filter(|r| r.count == 200)
        {
            assert!(r.relative_error < 2.8e-3, "{r:?}");
        }
        for r in study
            .rows_of(DiscreteModel::Ancf, case)
            .filter(|r| r.count == 30)
        {
            assert!(r.relative_error < 1e-6, "{r:?}");
        }
    }
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("modal-convergence");
    let _ = std::fs::remove_dir_all(&dir);
    let written = tether_reproduce::frequencies::write_convergence(&study, &dir).unwrap();
    assert_eq!(written.len(), 3);
    let csv = std::fs::read_to_string(dir.join(CSV_FILE)).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("model,case,count,mode,frequency_hz,analytical_hz,relative_error")
    );
    assert_eq!(lines.count(), expected_rows);
    for f in [
        tether_reproduce::names::FIG16,
        tether_reproduce::names::FIG17,
    ] {
        let bytes = std::fs::read(dir.join(f)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{f} is a PNG");
        assert!(
            bytes.len() > 20_000,
            "{f} has content ({} bytes)",
            bytes.len()
        );
    }
}
