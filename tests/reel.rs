//! The reel at the chaser (`[reel]`, `lib/src/system/reel.rs`): a locked reel is the
//! fixed-length run bit for bit, pay-out keeps mass and momentum, the energy changes by the
//! reel's work, the bounds stop the run where the closed form says, and every integrator
//! agrees with RK4 on a reeling run.

mod common;

use common::{scenario, spin_assembly, undamped, vary};
use tether_dae::config::IntegratorKind;
use tether_dae::integrate::{rk4, SolveOptions};
use tether_dae::scenario::{PayoutTable, ReelTable, Scenario};
use tether_dae::solve::{solve_system, Solution, SolveError};
use tether_dae::system::System;
use tether_dae::{dae::TetherDae, Config};

const MODELS: [&str; 3] = ["dumbbell", "lumped-mass", "ancf"];

/// A `[reel]` paying out at `rate` (m/s) from `start` for `duration` s with ramps of `ramp` s.
fn payout(rate: f64, start: f64, duration: Option<f64>, ramp: f64) -> PayoutTable {
    PayoutTable {
        rate: Some(rate),
        start: Some(start),
        duration,
        ramp: Some(ramp),
    }
}

fn with_reel(config: &Config, capacity: Option<f64>, payouts: Vec<PayoutTable>) -> Config {
    vary(config, |s: &mut Scenario| {
        s.reel = Some(ReelTable {
            capacity,
            payout: payouts,
        });
    })
}

fn run(config: &Config, integrator: IntegratorKind, rtol: f64) -> Result<Solution, SolveError> {
    let system = System::new(config).unwrap();
    let mut options = SolveOptions::from_config(config);
    options.integrator = integrator;
    options.rtol = rtol;
    options.atol_position = rtol * 1e-2;
    options.atol_velocity = rtol;
    solve_system(system, &options)
}

/// The paper's single tether, spun at `rate` rad/s as a rigid assembly (taut by centrifugal
/// tension), with `t_end` and output interval.
fn spun(model: &str, rate: f64, t_end: f64, interval: f64) -> Config {
    let base = spin_assembly(&scenario("paper-single-tether.toml", model, 4, 3), rate);
    vary(&base, |s| {
        s.solver.t_end = Some(t_end);
        s.output.interval = Some(interval);
    })
}

#[test]
fn a_locked_reel_reproduces_the_fixed_length_run_bit_for_bit() {
    // A [reel] with no pay-out: every element is the built one, bit for bit (the reel-end
    // element's length is l_seg + 0.0), no breakpoint is added and the energy checks stay on.
    for model in MODELS {
        let fixed = spun(model, 1.0, 1.0, 0.05);
        let locked = with_reel(&fixed, Some(10.0), Vec::new());
        for integrator in [
            IntegratorKind::Rk4,
            IntegratorKind::Bdf,
            IntegratorKind::Dopri5,
        ] {
            let a = run(&fixed, integrator, 1e-6).unwrap();
            let b = run(&locked, integrator, 1e-6).unwrap();
            assert_eq!(
                a.trajectory.records, b.trajectory.records,
                "{model} {integrator:?}"
            );
            assert_eq!(
                a.statistics.counters.steps, b.statistics.counters.steps,
                "{model} {integrator:?}"
            );
            assert_eq!(b.statistics.reel_work, 0.0);
        }
    }
}

#[test]
fn paying_out_keeps_mass_and_momentum() {
    // Both bodies drift at (0.2, 0.1, 0) m/s besides the target's spin, and the reel pays out at
    // 0.1 m/s for 1.5 s (ramps 0.3 s) into a slackening, re-tensioning tether: no external force
    // or torque, and every mass stays where it was built (reel.rs), so the momentum is a
    // linear invariant that every integrator keeps to round-off: 1e-9 relative (the issue's
    // bound; measured at most 4.5e-15). The angular momentum about the origin is quadratic in
    // the state, kept by the methods to their accuracy: 100·rtol (measured at most 1.1e-8 at
    // rtol 1e-7, BDF on the lumped chain). The deployed length ends at its closed form
    // 2.25 + 0.1·(1.5 − 0.3) m to 1e-12.
    for model in MODELS {
        let base = vary(&scenario("paper-single-tether.toml", model, 4, 3), |s| {
            s.chaser.velocity = Some([0.2, 0.1, 0.0]);
            s.target.velocity = Some([0.2, 0.1, 0.0]);
            s.solver.t_end = Some(2.0);
            s.output.interval = Some(0.05);
        });
        let config = with_reel(&base, None, vec![payout(0.1, 0.2, Some(1.5), 0.3)]);
        let fixed_mass = System::new(&base).unwrap().total_mass();
        assert_eq!(System::new(&config).unwrap().total_mass(), fixed_mass);
        for integrator in [
            IntegratorKind::Rk4,
            IntegratorKind::Bdf,
            IntegratorKind::Esdirk547,
        ] {
            let s = run(&config, integrator, 1e-7).unwrap();
            let r = &s.trajectory.records;
            let (p0, h0) = (r[0].linear_momentum, r[0].angular_momentum);
            let norm = |x: [f64; 3]| (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
            let (mut dp, mut dh) = (0.0f64, 0.0f64);
            for x in r {
                let d = |a: [f64; 3], b: [f64; 3]| norm([a[0] - b[0], a[1] - b[1], a[2] - b[2]]);
                dp = dp.max(d(x.linear_momentum, p0) / norm(p0));
                dh = dh.max(d(x.angular_momentum, h0) / norm(h0));
            }
            let last = r.last().unwrap();
            eprintln!(
                "{model} {integrator:?}: momentum {dp:.1e}, angular momentum {dh:.1e}, L = {:.12} m",
                last.deployed_length
            );
            assert!(
                dp < 1e-9 && dh < 1e-5,
                "{model} {integrator:?}: {dp:e} {dh:e}"
            );
            assert!((last.deployed_length - 2.37).abs() < 1e-12);
            assert!(r.iter().any(|x| x.reel_rate > 0.099));
        }
    }
}

#[test]
fn the_energy_changes_by_the_work_the_reel_does() {
    // Undamped, the assembly spun at 1 rad/s (centrifugal tension about 6 N), the reel paying
    // out at 0.05 m/s from 0.1 s for 1 s (ramps 0.2 s), then reeling in at 0.03 m/s: with no
    // damping and no loads E(t) − E(0) = W_reel (reel.rs). RK4 at its proposed step (an error
    // O(h⁴) far below the bound) and the reel's work integrated by 3-point Gauss on each step:
    // the balance holds to 1e-6 of |W| (the ANCF power's central difference is good to
    // ~1e-10; measured below). The reel takes energy out while a taut tether pays out.
    for model in MODELS {
        let base = undamped(&spun(model, 1.0, 2.0, 0.05));
        let config = with_reel(
            &base,
            None,
            vec![
                payout(0.05, 0.1, Some(1.0), 0.2),
                payout(-0.03, 1.2, None, 0.2),
            ],
        );
        let s = run(&config, IntegratorKind::Rk4, 1e-6).unwrap();
        let r = &s.trajectory.records;
        let de = r.last().unwrap().energy - r[0].energy;
        let w = s.statistics.reel_work;
        eprintln!(
            "{model}: ΔE = {de:.9e} J, reel work {w:.9e} J, relative {:.1e}",
            (de - w).abs() / w.abs()
        );
        assert!(w < -1e-3, "{model}: {w}");
        assert!((de - w).abs() < 1e-6 * w.abs(), "{model}: ΔE {de} vs W {w}");
    }
}

#[test]
fn the_reels_bounds_stop_the_run_where_the_closed_form_says() {
    // Paying out at 1 m/s (ramp 0.1 s from 0) into a capacity of 2.5 m: L = 2.25 + t − 0.05
    // reaches 2.5 m at t = 0.3 s. Reeling in at 1 m/s: the reel-end element (2.25 m dumbbell,
    // 0.45 m lumped segment, 0.75 m ANCF element) reaches a tenth of its length at
    // t = 0.05 + 0.9·l_seg. Each run fails there with a one-line reason and keeps its samples.
    for model in MODELS {
        let base = vary(&spun(model, 1.0, 3.0, 0.01), |_| {});
        let l_seg = match model {
            "dumbbell" => 2.25,
            "lumped-mass" => 2.25 / 5.0,
            _ => 2.25 / 3.0,
        };
        for (rate, capacity, expected, words) in [
            (1.0, Some(2.5), 0.3, "fully paid out"),
            (-1.0, None, 0.05 + 0.9 * l_seg, "reeled in"),
        ] {
            let config = with_reel(&base, capacity, vec![payout(rate, 0.0, None, 0.1)]);
            for integrator in [IntegratorKind::Rk4, IntegratorKind::Bdf] {
                match run(&config, integrator, 1e-6) {
                    Err(SolveError::Integration { failure, partial }) => {
                        eprintln!("{model} {integrator:?}: {failure}");
                        assert!(failure.reason.contains(words), "{}", failure.reason);
                        assert!(!failure.reason.contains('\n'));
                        assert!(
                            (failure.time - expected).abs() < 1e-9,
                            "{model} {integrator:?}: stopped at {} s, expected {expected} s",
                            failure.time
                        );
                        let last = partial.trajectory.records.last().unwrap();
                        assert!(last.t <= failure.time + 1e-12 && last.t > expected - 0.011);
                    }
                    other => panic!("{model} {integrator:?}: {:?}", other.map(|_| ())),
                }
            }
        }
    }
}

#[test]
fn every_integrator_agrees_with_rk4_on_a_reeling_run() {
    // The spun assembly paying out 0.1 m/s for 0.6 s then reeling in, 1 s, damped as shipped:
    // every integrator at rtol 1e-8 against RK4 at a quarter of its proposed step, on the
    // target's final position (bound 1e-5 m, the tolerances' scale 1e-10 m times the growth
    // of errors over the run; measured below) and the reel's work (1e-5 relative).
    for model in MODELS {
        let config = with_reel(
            &spun(model, 1.0, 1.0, 0.1),
            None,
            vec![
                payout(0.1, 0.05, Some(0.6), 0.1),
                payout(-0.05, 0.7, None, 0.1),
            ],
        );
        let dae = TetherDae::new(System::new(&config).unwrap());
        let mut options = SolveOptions::from_config(&config);
        options.integrator = IntegratorKind::Rk4;
        options.step = Some(rk4::proposed_step(&dae) / 4.0);
        let reference = solve_system(dae.system, &options).unwrap();
        let at_end = |s: &Solution| s.trajectory.records.last().unwrap().target_position;
        let x_ref = at_end(&reference);
        for integrator in IntegratorKind::ALL {
            if integrator == IntegratorKind::Rk4 {
                continue;
            }
            let s = run(&config, integrator, 1e-8).unwrap();
            let x = at_end(&s);
            let dx = (0..3).map(|i| (x[i] - x_ref[i]).abs()).fold(0.0, f64::max);
            let dw = (s.statistics.reel_work / reference.statistics.reel_work - 1.0).abs();
            eprintln!(
                "{model} {integrator:?}: {} steps, |Δx| {dx:.1e} m, reel work {dw:.1e}",
                s.statistics.counters.steps
            );
            assert!(
                dx < 1e-5 && dw < 1e-5,
                "{model} {integrator:?}: {dx:e} m, {dw:e}"
            );
        }
    }
}

#[test]
fn a_steady_pay_out_stretches_the_natural_length_and_damps_nothing() {
    // The dumbbell with a strong damper (c = 100 N·s/m for the whole tether), the reel on its
    // plateau at 0.2 m/s from 1 s, and at t = 3 s a state whose span grows exactly with the
    // natural length: |d| = (1 + ε)·L(3), ḋ = (1 + ε)·L̇. The material is not being stretched,
    // so the tension is EA·ε/… of the elastic part alone (k·(d − L), to 1e-12 relative); a
    // damper on the span's rate would add c·L·ḋ/L = 20 N (what the code did before).
    let base = vary(
        &scenario("paper-single-tether.toml", "dumbbell", 4, 3),
        |s| {
            s.tether.damping = Some(100.0);
        },
    );
    let config = with_reel(&base, None, vec![payout(0.2, 0.0, None, 1.0)]);
    let system = System::new(&config).unwrap();
    let reel = system.reel.as_ref().unwrap();
    let t = 3.0;
    let (l, rate) = (reel.deployed_length(t), reel.rate(t));
    assert!((rate - 0.2).abs() < 1e-15 && (l - (2.25 + 0.2 * 2.5)).abs() < 1e-12);
    let eps = 4e-3;
    let (mut q, mut v) = system.initial_state();
    let (c, g) = (system.bodies[0].qoff, system.bodies[1].qoff);
    // Attachments at +0.3 m (chaser) and −0.2 m (target) along x.
    q[g] = q[c] + 0.3 + (1.0 + eps) * l + 0.2;
    let (vc, vg) = (system.bodies[0].voff, system.bodies[1].voff);
    v.iter_mut().for_each(|x| *x = 0.0);
    v[vg] = v[vc] + (1.0 + eps) * rate;
    let tension = system.tension(&system.chaser_tension, t, &q, &v);
    let elastic = config.tether.material.ea() / l * eps * l;
    eprintln!("tension {tension:.12} N, elastic part {elastic:.12} N");
    assert!(
        (tension / elastic - 1.0).abs() < 1e-12,
        "{tension} vs {elastic}"
    );
}

#[test]
fn the_reeling_kevlar_run_keeps_its_pinned_work() {
    // models/kevlar-taut-reeling.toml as shipped (ESDIRK547, rtol 1e-5, 20 s, 50 ANCF
    // elements, 4 m paid out at 0.5 m/s): 556 accepted steps, 26 rejected, 1,213 Jacobians
    // (docs/reel-and-control.md), pinned within ±25 %, at most 10 % of attempts rejected; the
    // reel's work −11,707.3 J within 0.1 % of rtol 1e-7's −11,700.61 J (measured 5.7e-4).
    let config =
        tether_dae::scenario::load(&common::model_path("kevlar-taut-reeling.toml")).unwrap();
    let s = run(&config, config.solver.integrator, config.solver.rtol).unwrap();
    let c = &s.statistics.counters;
    eprintln!(
        "{} steps, {} rejected, {} Jacobians, reel work {:.2} J",
        c.steps, c.rejected_steps, c.jacobian_evaluations, s.statistics.reel_work
    );
    assert!(common::within_work_band(c.steps, 556), "{} steps", c.steps);
    assert!(
        c.rejected_steps * 10 <= c.steps + c.rejected_steps,
        "{} rejected",
        c.rejected_steps
    );
    assert!(common::within_work_band(c.jacobian_evaluations, 1_213));
    assert!((s.statistics.reel_work / -11_700.61 - 1.0).abs() < 1e-3);
}
