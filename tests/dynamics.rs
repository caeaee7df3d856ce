//! Dynamics with the explicit RK4 reference: conservation laws of undamped runs, their
//! convergence order, and unstable steps ending in clear errors with the samples kept.

mod common;

use common::{six_combinations, spin_assembly, undamped};
use tether_dae::config::IntegratorKind;
use tether_dae::dae::TetherDae;
use tether_dae::integrate::{rk4, SolveOptions};
use tether_dae::system::System;
use tether_dae::{solve_system, SolveError};

struct Drift {
    energy: f64,
    angular: f64,
    linear: f64,
}

fn drifts(config: &tether_dae::Config, h: f64, t_end: f64) -> Drift {
    let mut options = SolveOptions::from_config(config);
    options.integrator = IntegratorKind::Rk4;
    options.step = Some(h);
    options.t_end = t_end;
    options.output_interval = t_end / 10.0;
    let s = solve_system(System::new(config).unwrap(), &options).expect("stable step");
    let r = &s.trajectory.records;
    let e0 = r[0].energy;
    let h0 = nalgebra::Vector3::from(r[0].angular_momentum);
    let p0 = nalgebra::Vector3::from(r[0].linear_momentum);
    let mut d = Drift {
        energy: 0.0,
        angular: 0.0,
        linear: 0.0,
    };
    // Momentum scale for the linear-momentum check: the largest body momentum magnitude.
    let pscale = r
        .iter()
        .map(|x| x.kinetic_energy)
        .fold(0.0, f64::max)
        .sqrt();
    for x in r {
        d.energy = d.energy.max((x.energy - e0).abs() / e0.abs());
        d.angular = d
            .angular
            .max((nalgebra::Vector3::from(x.angular_momentum) - h0).norm() / h0.norm());
        d.linear = d
            .linear
            .max((nalgebra::Vector3::from(x.linear_momentum) - p0).norm() / pscale);
    }
    d
}

#[test]
fn undamped_runs_conserve_momentum_and_energy_at_rk4_order() {
    for (name, config) in six_combinations(4, 3) {
        // 1 rad/s about the common centre of mass: centrifugal tension ≈ 7 N against 3.9 N from
        // the 1 cm initial stretch, so no segment ever goes slack and the motion is smooth.
        let config = spin_assembly(&undamped(&config), 1.0);
        let dae = TetherDae::new(System::new(&config).unwrap());
        // An eighth of the proposed (near-stability-limit) step: the convergence ratio is only
        // asymptotic once hω is small for the fastest axial modes. Measured ratios on halving,
        // sub-tether ANCF: 5.9 at the proposed step, 8.5 at 1/4, 29.5 at 1/8, 31.9 at 1/16.
        let h = rk4::proposed_step(&dae) / 8.0;
        let coarse = drifts(&config, h, 0.5);
        let fine = drifts(&config, h / 2.0, 0.5);
        eprintln!(
            "{name}: h = {h:.3e} s: energy drift {:.3e} -> {:.3e} (ratio {:.1}), angular {:.3e} -> {:.3e} (ratio {:.1}), linear {:.1e}",
            coarse.energy,
            fine.energy,
            coarse.energy / fine.energy,
            coarse.angular,
            fine.angular,
            coarse.angular / fine.angular,
            coarse.linear.max(fine.linear)
        );
        // Linear momentum: every internal force acts in equal and opposite pairs, so it is
        // conserved by RK4 exactly up to round-off (1e-12 of the momentum scale).
        assert!(
            coarse.linear < 1e-12 && fine.linear < 1e-12,
            "{name}: linear momentum drift {}",
            coarse.linear
        );
        // Energy and angular momentum: RK4's error is O(h⁴), halving h divides it by 16; we
        // require at least 8 (order ≥ 3) unless the drift is already at round-off (< 1e-12).
        for (what, c, f) in [
            ("energy", coarse.energy, fine.energy),
            ("angular momentum", coarse.angular, fine.angular),
        ] {
            assert!(
                c < 1e-4,
                "{name}: {what} drift {c} too large at the proposed step"
            );
            assert!(
                c < 1e-12 || c / f > 8.0,
                "{name}: {what} drift {c} -> {f} does not fall at RK4's order"
            );
        }
    }
}

#[test]
fn quaternion_norm_stays_at_one() {
    // The spinning target over 5 s of the paper run: the stabilised kinematics keep |q| − 1 at
    // round-off level (RK4 alone would let it drift by O(h⁴) per step).
    let (_, config) = six_combinations(4, 3).into_iter().next().unwrap();
    let mut options = SolveOptions::from_config(&config);
    options.integrator = IntegratorKind::Rk4;
    options.t_end = 5.0;
    let s = solve_system(System::new(&config).unwrap(), &options).unwrap();
    eprintln!(
        "largest quaternion norm error over 5 s: {:.2e}",
        s.statistics.max_quaternion_norm_error
    );
    assert!(s.statistics.max_quaternion_norm_error < 1e-12);
}

#[test]
fn unstable_step_ends_in_clear_error_with_samples_kept() {
    let (_, config) = six_combinations(4, 3).into_iter().nth(2).unwrap(); // single tether, ANCF
    let dae = TetherDae::new(System::new(&config).unwrap());
    let h = 20.0 * rk4::proposed_step(&dae);
    let mut options = SolveOptions::from_config(&config);
    options.integrator = IntegratorKind::Rk4;
    options.step = Some(h);
    options.t_end = 1.0;
    options.output_interval = 0.001;
    match solve_system(System::new(&config).unwrap(), &options) {
        Err(SolveError::Integration { failure, partial }) => {
            eprintln!("{failure}");
            assert!(failure.reason.contains("unstable"), "{failure}");
            assert!(failure.time > 0.0 && failure.time < 1.0);
            // Samples up to the failure are kept, and all of them are finite.
            assert!(!partial.trajectory.records.is_empty());
            assert!(partial.trajectory.records.last().unwrap().t <= failure.time);
            assert!(partial
                .trajectory
                .records
                .iter()
                .all(|r| r.energy.is_finite()));
        }
        other => panic!(
            "expected an integration failure, got {:?}",
            other.map(|s| s.statistics)
        ),
    }
}

/// The masses the dynamics integrates, in the modal analysis's order: chaser, the point masses
/// in allocation order, target.
fn dynamics_masses(system: &System) -> Vec<f64> {
    let mut m = vec![system.bodies[0].mass];
    m.extend(system.point_masses.iter().map(|p| p.mass));
    m.push(system.bodies[1].mass);
    m
}

#[test]
fn lumped_mass_and_dumbbell_dynamics_carry_the_tether_mass_as_the_modal_analysis_splits_it() {
    // System::new's "Tether mass at the attachments": the chain's end masses ride on the
    // bodies, the single-tether dumbbell puts m_t/2 on each; the split is the modal mass matrix
    // of modal::discrete with the bodies as tip masses (lumped mass), or that of the tether
    // alone plus the bodies (dumbbell, whose system model Eq. 30 has the bodies only). Total
    // mass and the momentum of a uniform translation then include ρA·L (+ 4ρA·l) exactly.
    use tether_dae::config::{Configuration, Lumping};
    use tether_dae::modal::discrete;
    use tether_dae::modal::TipMasses;
    let velocity = nalgebra::Vector3::new(0.3, -0.2, 0.1);
    for file in [
        "kevlar-tumbling-target.toml",
        "paper-single-tether.toml",
        "paper-sub-tether.toml",
    ] {
        for model in ["dumbbell", "lumped-mass"] {
            for lumping in [Lumping::Uniform, Lumping::Paper] {
                let c = common::vary(&common::scenario(file, model, 6, 4), |s| {
                    s.model.lumping = Some(tether_dae::scenario::lumping_name(lumping).into());
                    for body in [&mut s.chaser, &mut s.target] {
                        body.angular_velocity = Some([0.0; 3]);
                        body.velocity = Some(common::arr(velocity));
                    }
                    s.initial.assembly_angular_velocity = Some([0.0; 3]);
                });
                let system = System::new(&c).unwrap();
                let mu = c.tether.material.mass_per_length();
                let bodies = c.chaser.mass + c.target.mass;
                let tether = mu
                    * (c.tether.length
                        + match &c.configuration {
                            Configuration::Single => 0.0,
                            Configuration::SubTether(g) => 4.0 * g.length,
                        });
                let masses = dynamics_masses(&system);
                let total: f64 = masses.iter().sum();
                let what = format!("{file}/{model}/{lumping:?}");
                assert!(
                    (total - (bodies + tether)).abs() < 1e-12 * total,
                    "{what}: total {total} against {}",
                    bodies + tether
                );
                let (q, v) = system.initial_state();
                let (p, _) = system.momentum(&q, &v);
                assert!(
                    (p - velocity * (bodies + tether)).norm() < 1e-12 * total,
                    "{what}: momentum {p:?}"
                );
                if !matches!(c.configuration, Configuration::Single) {
                    continue;
                }
                let tips = TipMasses {
                    chaser: c.chaser.mass,
                    target: c.target.mass,
                };
                let modal = match model {
                    "dumbbell" => {
                        let mut m = discrete::dumbbell(&c.tether, None).mass;
                        m[(0, 0)] += tips.chaser;
                        m[(1, 1)] += tips.target;
                        m
                    }
                    _ => {
                        discrete::lumped_mass(&c.tether, c.model.lumped_points, lumping, Some(tips))
                            .unwrap()
                            .mass
                    }
                };
                assert_eq!(modal.nrows(), masses.len(), "{what}");
                for (i, m) in masses.iter().enumerate() {
                    assert!(
                        (m - modal[(i, i)]).abs() < 1e-12 * m,
                        "{what}: mass {i}: dynamics {m} against modal {}",
                        modal[(i, i)]
                    );
                }
            }
        }
    }
}

/// A tension-only Kevlar cable pushed end-on by a fast-tumbling target (the Fig. 18 sweep's
/// ω₀ = 0.36 rad/s, 20 elements) lets its last element shorten until the node's slope |r′|
/// falls to a tenth; around there the curvature term (∝ |r′|⁻³) drives the energy up whatever
/// the step (measured: doubling at 9.5–9.65 s with RK4 at 1×, ½× and ¼× its step). The run
/// must stop at |r′| = 0.1 and say so — at the same time to within a step's worth of motion
/// for two steps (measured 9.420 s) — not blame the step.
#[test]
fn a_collapsing_ancf_element_stops_the_run_and_says_why_whatever_the_step() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let path = root.join("models/kevlar-tumbling-target.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let keys = [
        ("target.angular_velocity", "[0.0, 0.0, 0.36]"),
        ("solver.integrator", "\"rk4\""),
        ("model.ancf_elements", "20"),
    ]
    .map(|(k, v)| (k.to_string(), v.to_string()));
    let text = tether_dae::scenario::set_keys(&text, &path, &keys).unwrap();
    let config = tether_dae::scenario::parse(&text, &path).unwrap();
    let h = rk4::proposed_step(&TetherDae::new(System::new(&config).unwrap()));
    let mut times = Vec::new();
    for step in [h, h / 2.0] {
        let mut options = SolveOptions::from_config(&config);
        options.step = Some(step);
        match solve_system(System::new(&config).unwrap(), &options) {
            Err(SolveError::Integration { failure, .. }) => {
                assert!(
                    failure
                        .reason
                        .starts_with("ANCF node 20 of the main tether has |r'| = ")
                        && failure.reason.contains("not physical, whatever the step"),
                    "{}",
                    failure.reason
                );
                times.push(failure.time);
            }
            other => panic!("expected the collapse, got {:?}", other.map(|_| ())),
        }
    }
    println!("collapse at t = {times:?} s (steps h, h/2)");
    assert!((9.3..9.5).contains(&times[0]), "{times:?}");
    assert!((times[0] - times[1]).abs() < 0.01, "{times:?}");
}

/// Total linear momentum change over a run with one chaser burn of −10 N along the inertial x
/// axis (no other external force acts on the paper's single tether, so the change is the
/// burn's impulse, whatever the tether does), relative to the closed form: the schedule's two
/// quintic ramps each deliver half a ramp's worth, so the impulse is F·(duration − ramp).
/// The implicit methods run at `rtol` (atol rtol × 1e-2 m and rtol × 1 m/s); RK4 at its
/// proposed step, or at most `rk4_step`.
fn burn_impulse_error(
    config: &tether_dae::Config,
    integrator: IntegratorKind,
    (start, ramp, duration): (f64, f64, f64),
    t_end: f64,
    rtol: f64,
    rk4_step: f64,
) -> f64 {
    let config = common::vary(config, |s| {
        s.chaser.thrust = vec![tether_dae::scenario::ThrustTable {
            force: Some([-10.0, 0.0, 0.0]),
            frame: Some("inertial".into()),
            start: Some(start),
            ramp: Some(ramp),
            duration: Some(duration),
            ..Default::default()
        }];
    });
    let dae = TetherDae::new(System::new(&config).unwrap());
    let mut options = SolveOptions::from_config(&config);
    options.integrator = integrator;
    options.t_end = t_end;
    options.rtol = rtol;
    options.atol_position = rtol * 1e-2;
    options.atol_velocity = rtol;
    options.step = Some(rk4::proposed_step(&dae).min(rk4_step));
    options.output_interval = t_end;
    let s = solve_system(dae.system, &options).unwrap_or_else(|e| panic!("{integrator:?}: {e}"));
    let r = &s.trajectory.records;
    let impulse = r[r.len() - 1].linear_momentum[0] - r[0].linear_momentum[0];
    impulse / (-10.0 * (duration - ramp)) - 1.0
}

#[test]
fn a_short_burn_delivers_its_impulse_with_every_integrator_and_model() {
    // Every integrator steps to the ramps' ends, so no step passes over a burn. Before that, BDF
    // at the file's rtol 1e-6 stepped over the 0.2 s burn at 2 s (the dumbbell's tether slack,
    // the steps long): final momentum −2.8e-16 N·s, a relative error of 1.
    let rk4_step = f64::INFINITY;
    let dumbbell = common::scenario("paper-single-tether.toml", "dumbbell", 4, 3);
    let burn = (2.0, 0.05, 0.2);
    let pulse = (0.0213, 5e-4, 2e-3);
    let mut worst = Vec::new();
    for integrator in IntegratorKind::ALL {
        let e = burn_impulse_error(&dumbbell, integrator, burn, 5.0, 1e-6, rk4_step);
        worst.push((
            format!("dumbbell 0.2 s burn {integrator:?} rtol 1e-6"),
            e,
            5e-4,
        ));
    }
    // A 2 ms pulse with 0.5 ms ramps, every model. At the file's rtol 1e-6 the error is the
    // methods' quadrature of the ramps within the velocity tolerance (atol 1e-6 m/s against the
    // chaser's 1.5e-3 m/s kick; measured at most 3.8e-3); RK4's 1 ms dumbbell step takes each
    // ramp in one or two steps (1.04e-3). At rtol 1e-12, and RK4 at ramp / 20, RK4 delivers it
    // to 1e-9 and the implicit methods to 5e-8 (measured at most 2.4e-8: TR-BDF2 and ESDIRK34
    // are second and third order, and the velocity atol, not the momentum, sets their steps).
    for model in ["dumbbell", "lumped-mass", "ancf"] {
        let config = common::scenario("paper-single-tether.toml", model, 4, 3);
        for integrator in IntegratorKind::ALL {
            let e = burn_impulse_error(&config, integrator, pulse, 0.03, 1e-6, rk4_step);
            worst.push((format!("{model} pulse {integrator:?} rtol 1e-6"), e, 5e-3));
            let e = burn_impulse_error(&config, integrator, pulse, 0.03, 1e-12, 5e-4 / 20.0);
            let bound = if integrator == IntegratorKind::Rk4 {
                1e-9
            } else {
                5e-8
            };
            worst.push((format!("{model} pulse {integrator:?} rtol 1e-12"), e, bound));
        }
    }
    for (case, e, bound) in &worst {
        eprintln!("{case}: impulse error {e:.2e} (bound {bound:.0e})");
    }
    for (case, e, bound) in worst {
        assert!(
            e.abs() < bound,
            "{case}: impulse error {e:.3e} > {bound:.0e}"
        );
    }
}

#[test]
fn a_damping_ratio_gives_the_stretch_mode_the_decay_the_modal_analysis_states() {
    // The taut Kevlar file with ζ₁ = 2 % (`tether.damping_ratio`) and the dumbbell model, the
    // target not spinning beyond the assembly's rotation, so that the tension rings in the one
    // stretch mode about a constant centrifugal level. Reference: the damping ratio
    // ζ = ηA·ω/(2EA) (modal::damping_ratio_of) of the dynamic dumbbell's own mode, two masses
    // m_S + m_t/2 and m_T + m_t/2 on k = EA/L (ω/2π = 10.47 Hz: the dynamics carry the tether
    // mass at the ends, where the paper's Eq. 30 of `tether modes` has the bodies alone, 11.77
    // Hz), so ζ = 1.924 % for ζ₁ = 2 % at Eq. 26's 10.88 Hz. The decay of the half peak-to-peak
    // swing over 20 cycles gives
    // the measured ζ = δ/√(4π² + δ²), δ the logarithmic decrement per cycle. Tolerance 2 %:
    // the samples are 1 ms apart in an 85 ms period (amplitude error ~1e-3) and the rotation
    // shifts the mode by Ω²/ω² ~ 1e-5.
    let base = common::scenario("kevlar-taut-rotating.toml", "dumbbell", 4, 3);
    let config = common::vary(&base, |s| {
        s.tether.damping = None;
        s.tether.damping_ratio = Some(0.02);
        s.target.angular_velocity = Some([0.0, 0.0, 0.0]);
        s.solver.t_end = Some(3.0);
        s.output.interval = Some(1e-3);
    });
    let material = &config.tether.material;
    let half = 0.5 * material.mass_per_length() * config.tether.length;
    let (m1, m2) = (config.chaser.mass + half, config.target.mass + half);
    let omega = (material.ea() / config.tether.length * (m1 + m2) / (m1 * m2)).sqrt();
    let expected = tether_dae::modal::damping_ratio_of(
        material.damping_ea,
        material.ea(),
        omega / (2.0 * std::f64::consts::PI),
    );
    let mut options = SolveOptions::from_config(&config);
    options.integrator = IntegratorKind::Rk4;
    let s = solve_system(System::new(&config).unwrap(), &options).unwrap();
    let t: Vec<f64> = s
        .trajectory
        .records
        .iter()
        .map(|r| r.tension_chaser)
        .collect();
    let (mut maxima, mut minima) = (Vec::new(), Vec::new());
    for w in t.windows(3) {
        if w[1] > w[0] && w[1] >= w[2] {
            maxima.push(w[1]);
        } else if w[1] < w[0] && w[1] <= w[2] {
            minima.push(w[1]);
        }
    }
    let swing = |k: usize| (maxima[k] - minima[k]) / 2.0;
    let cycles = 20;
    assert!(
        maxima.len() > cycles + 1 && minima.len() > cycles + 1,
        "{} maxima, {} minima",
        maxima.len(),
        minima.len()
    );
    let delta = (swing(1) / swing(1 + cycles)).ln() / cycles as f64;
    let zeta = delta / (4.0 * std::f64::consts::PI.powi(2) + delta * delta).sqrt();
    eprintln!("measured zeta {zeta:.5}, modal {expected:.5}");
    assert!((zeta / expected - 1.0).abs() < 0.02, "{zeta} vs {expected}");
}
