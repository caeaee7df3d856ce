//! The settled start (`[initial] settle = "relative-equilibrium"`, lib/src/system/settle.rs):
//! the tension along a spinning tether against the rotating elastic string's closed form, a
//! settled run that holds its tension, a start already in equilibrium left as it is, and a
//! rotation no rigid frame balances refused with the row that says so.

mod common;

use tether_dae::config::IntegratorKind;
use tether_dae::integrate::SolveOptions;
use tether_dae::system::System;
use tether_dae::{solve_system, Config};

/// The taut Kevlar file settled, the target spinning with the assembly only (0.25 rad/s about
/// z through the centre of mass), `model` with `elements` ANCF elements or lumped points.
fn settled_kevlar(model: &str, elements: usize) -> Config {
    let base = common::scenario("kevlar-taut-rotating.toml", model, elements, elements);
    common::vary(&base, |s| {
        s.initial.settle = Some("relative-equilibrium".into());
        s.target.angular_velocity = Some([0.0; 3]);
    })
}

/// The rotating elastic string with end masses, in closed form. In the frame rotating at Ω,
/// a tether of mass μ per natural length, axial stiffness EA, along x (distance from the axis
/// through the centre of mass) at material coordinate s ∈ [0, L] obeys dT/ds = −μΩ²x,
/// dx/ds = 1 + T/EA, so x'' = −k²x with k = Ω√(μ/EA): x = A cos ks + B sin ks,
/// T = EA(x′ − 1). The chaser (mass m_c, centre a_c before the tether's start) and the target
/// (m_t, centre a_t beyond its end) close it: T(0) = −m_cΩ²(x(0) − a_c) and
/// T(L) = m_tΩ²(x(L) + a_t) (the centre-of-mass condition follows from the two). Returns
/// (T(0), the largest T along the tether, the target's centre minus the chaser's, m). The
/// largest T is where the tether passes the axis (x = 0, dT/ds = 0), not at an end.
fn rotating_string(config: &Config, omega: f64) -> (f64, f64, f64) {
    let material = &config.tether.material;
    let (ea, mu, l) = (
        material.ea(),
        material.mass_per_length(),
        config.tether.length,
    );
    let (mc, mt) = (config.chaser.mass, config.target.mass);
    let (ac, at) = (config.chaser.attachment.x, -config.target.attachment.x);
    let k = omega * (mu / ea).sqrt();
    let w2 = omega * omega;
    let (c, s) = ((k * l).cos(), (k * l).sin());
    // Rows in (A, B) = rhs:
    // EA k B − EA = −m_c Ω² (A − a_c)   →  m_cΩ² A + EA k B = EA + m_cΩ² a_c
    // EA(−k A s + k B c) − EA = m_tΩ²(A c + B s + a_t)
    let m = nalgebra::Matrix2::new(
        mc * w2,
        ea * k,
        -ea * k * s - mt * w2 * c,
        ea * k * c - mt * w2 * s,
    );
    let rhs = nalgebra::Vector2::new(ea + mc * w2 * ac, ea + mt * w2 * at);
    let ab = m.lu().solve(&rhs).unwrap();
    let (a, b) = (ab.x, ab.y);
    let x = |s: f64| a * (k * s).cos() + b * (k * s).sin();
    let dx = |s: f64| k * (-a * (k * s).sin() + b * (k * s).cos());
    let t0 = ea * (dx(0.0) - 1.0);
    let largest = (0..=100_000)
        .map(|i| ea * (dx(l * i as f64 / 1e5) - 1.0))
        .fold(f64::NEG_INFINITY, f64::max);
    (t0, largest, (x(l) + at) - (x(0.0) - ac))
}

#[test]
fn the_settled_tension_of_a_spinning_tether_is_the_rotating_strings() {
    // 50 ANCF elements: the cubic elements carry the string's x = A cos ks + B sin ks
    // (kL = 3.4e-5 rad, so nearly a parabola in T) to far below the tolerances. Tolerance 1e-7
    // relative on the chaser-end tension (3.0 kN, against the uniform start's EA·1e-5 =
    // 2.57 kN; measured to all 10 printed digits) and 1e-9 on the bodies' distance (the
    // elongation, 1.4 mm, to 1e-4 of itself; measured to 12 digits): the settled residual is
    // 1e-9 of the force scale. The largest element strain (each element's chord over its
    // length: its mean strain) against the string's largest T/EA (3.8 kN, where the tether
    // passes the axis, 7 m from the target): 1e-4, the flat maximum's variation over a 2 m
    // element.
    let config = settled_kevlar("ancf", 50);
    let system = System::new(&config).unwrap();
    let settled = system.settled.clone().expect("settled");
    let (q, v) = system.initial_state();
    let (t0, largest, distance) = rotating_string(&config, 0.25);
    let chaser_end = system.tension(&system.chaser_tension, 0.0, &q, &v);
    let frames = system.frames(&q, &v);
    let got_distance = (frames[1].r - frames[0].r).norm();
    eprintln!(
        "settled in {} iterations, residual {:.2e}: T(0) {chaser_end:.6} N (string {t0:.6}), strain {:?} (string's largest T/EA {:.6e}), distance {got_distance:.9} m (string {distance:.9})",
        settled.iterations,
        settled.relative_residual,
        settled.strain,
        largest / config.tether.material.ea()
    );
    assert!((chaser_end / t0 - 1.0).abs() < 1e-7, "{chaser_end} vs {t0}");
    let ea = config.tether.material.ea();
    assert!(
        (settled.strain[1] * ea / largest - 1.0).abs() < 1e-4,
        "{:?} vs {largest}",
        settled.strain
    );
    assert!(
        (got_distance - distance).abs() < 1e-9 * distance,
        "{got_distance} vs {distance}"
    );
    assert!(settled.iterations <= 6 && settled.relative_residual < 1e-8);
}

/// Largest relative spread (max − min)/max of the chaser-end tension located on the solution
/// over a 20 s RK4 run at h = 2e-4 s.
fn tension_spread(config: &Config) -> f64 {
    let mut options = SolveOptions::from_config(config);
    options.integrator = IntegratorKind::Rk4;
    options.step = Some(2e-4);
    options.t_end = 20.0;
    options.output_interval = 1.0;
    let s = solve_system(System::new(config).unwrap(), &options).unwrap();
    let (max, min) = (
        s.statistics.peak_tension.value,
        s.statistics.min_tension.value,
    );
    (max - min) / max
}

#[test]
fn a_settled_run_holds_its_tension_for_20_s_in_every_model() {
    // Nothing moves but the rigid rotation, so the tension of the relative equilibrium stays
    // where it starts: within 1e-6 over 20 s (the bound; measured 1.2e-9 dumbbell,
    // 3.7e-9 lumped mass, 9.5e-9 ANCF, RK4's error at h = 2e-4 s). The uniform start it
    // replaces swings by tens of percent (measured below: > 5 %).
    for model in ["dumbbell", "lumped-mass", "ancf"] {
        let settled = settled_kevlar(model, 4);
        let spread = tension_spread(&settled);
        let placed = tension_spread(&common::vary(&settled, |s| s.initial.settle = None));
        eprintln!("{model}: settled spread {spread:.2e}, placed {placed:.2e}");
        assert!(spread < 1e-6, "{model}: {spread}");
        assert!(placed > 0.05, "{model}: {placed}");
    }
}

#[test]
fn settling_a_start_already_in_equilibrium_changes_nothing() {
    // A settled state settled again stays where it is to round-off (1e-12 m and m/s against
    // 100 m), in at most one Newton step: its residual is already at its floor. At rest with
    // the tether at exactly its natural length there is nothing to balance either, but the
    // tension-only law has a kink there (no stiffness on the slack side), where Newton only
    // converges linearly: the state moves by 49 nm (measured; bound 1e-7 m) in 6 steps.
    let at_rest = common::vary(&settled_kevlar("ancf", 6), |s| {
        s.initial.assembly_angular_velocity = Some([0.0; 3]);
        s.target.position = [103.75, 0.0, 0.0];
    });
    let placed = System::new(&common::vary(&at_rest, |s| s.initial.settle = None)).unwrap();
    let settled = System::new(&at_rest).unwrap();
    let difference = |(q1, v1): (Vec<f64>, Vec<f64>), (q2, v2): (Vec<f64>, Vec<f64>)| {
        q1.iter()
            .zip(&q2)
            .chain(v1.iter().zip(&v2))
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    };
    let moved = difference(settled.initial_state(), placed.initial_state());
    eprintln!(
        "at rest: {} iterations, moved {moved:.2e}",
        settled.settled.as_ref().unwrap().iterations
    );
    assert!(moved < 1e-7, "{moved}");
    let config = settled_kevlar("ancf", 6);
    let mut system = System::new(&config).unwrap();
    let first = system.initial_state();
    let again = system
        .settle(config.initial.assembly_angular_velocity)
        .unwrap();
    let moved = difference(first, system.initial_state());
    eprintln!(
        "settled again: {} iterations, moved {moved:.2e}",
        again.iterations
    );
    assert!(moved < 1e-12 && again.iterations <= 1, "{moved}");
}

#[test]
fn a_rotation_no_rigid_frame_balances_is_refused_with_the_row() {
    // The target's attachment 1 m off its face's centre: the balanced tether runs off the
    // bodies' axis, and its pull has a lever arm about a body's centre that the fixed
    // orientations cannot balance (measured: the chaser's torque, 1.2 kN·m).
    let config = common::vary(&settled_kevlar("dumbbell", 4), |s| {
        s.target.attachment = [-2.5, 1.0, 0.0];
    });
    let e = System::new(&config).unwrap_err().to_string();
    assert!(
        e.contains("no relative equilibrium") && e.contains("torque (z component"),
        "{e}"
    );
    assert_eq!(e.lines().count(), 1, "{e}");
    // The bodies' own velocities must be one translation.
    let config = common::vary(&settled_kevlar("dumbbell", 4), |s| {
        s.target.velocity = Some([0.0, 1.0, 0.0]);
    });
    let e = System::new(&config).unwrap_err().to_string();
    assert!(e.contains("one common translation"), "{e}");
}
