//! Closed-loop control at a control period (`[control]`, `lib/src/control.rs`): the tension
//! set-point law holds its tension through the reel in every model, reruns are bit-identical,
//! and a controller that fails stops the run in one line with everything before it kept.

mod common;

use common::{scenario, vary};
use tether_dae::config::{Config, IntegratorKind};
use tether_dae::control::{Command, Controller, Measurement};
use tether_dae::integrate::SolveOptions;
use tether_dae::scenario::{ControlTable, ReelTable};
use tether_dae::solve::{solve_system, solve_system_controlled, Solution, SolveError, Trajectory};
use tether_dae::system::System;

/// The paper's single tether rotating rigidly at 1 rad/s about z from a settled start (its
/// centrifugal tension at the reel 7.19 N), a reel at the chaser, and the tension law holding
/// `set_point` N with gain 0.1 m/s per N, updated every 20 ms, the rate within ±0.5 m/s.
fn controlled(model: &str, set_point: f64, t_end: f64) -> Config {
    vary(&scenario("paper-single-tether.toml", model, 4, 3), |s| {
        s.target.angular_velocity = Some([0.0, 0.0, 0.0]);
        s.initial.assembly_angular_velocity = Some([0.0, 0.0, 1.0]);
        s.initial.settle = Some("relative-equilibrium".into());
        s.solver.t_end = Some(t_end);
        s.output.interval = Some(0.05);
        s.reel = Some(ReelTable::default());
        s.control = Some(ControlTable {
            period: Some(0.02),
            law: Some("tension".into()),
            set_point: Some(set_point),
            gain: Some(0.1),
            max_rate: Some(0.5),
            ..ControlTable::default()
        });
    })
}

fn run(config: &Config, integrator: IntegratorKind) -> Result<Solution, SolveError> {
    let mut options = SolveOptions::from_config(config);
    options.integrator = integrator;
    options.rtol = 1e-7;
    options.atol_position = 1e-9;
    options.atol_velocity = 1e-7;
    solve_system(System::new(config).unwrap(), &options)
}

#[test]
fn a_tension_set_point_is_reached_and_held_within_one_percent_in_each_model() {
    // From 7.19 N to T* = 5 N: the reel pays out ~0.37 m, the assembly slows as it spreads
    // (its centrifugal tension falls as the distance grows) and the proportional law settles
    // where the tension is T*, without offset (the reel integrates the rate). What is left is
    // the bodies' libration about their attachments, which the settled start does not have
    // and the pay-out excites: from 10 s to 14 s the tension stays within 1 % of T* in every
    // model (measured at most 0.53 % dumbbell, 0.52 % lumped mass, 0.52 % ANCF). Without the
    // controller it stays at 7.19 N (at the first sample 7.08–7.17 N: the first command,
    // 0.22 m/s, already holds and the damper sees the reel's stretch rate).
    for model in ["dumbbell", "lumped-mass", "ancf"] {
        let s = run(&controlled(model, 5.0, 14.0), IntegratorKind::Bdf).unwrap();
        let r = &s.trajectory.records;
        assert!(
            (7.0..7.2).contains(&r[0].axial_force_chaser),
            "{}",
            r[0].axial_force_chaser
        );
        let worst = r
            .iter()
            .filter(|x| x.t >= 10.0)
            .map(|x| (x.axial_force_chaser / 5.0 - 1.0).abs())
            .fold(0.0, f64::max);
        let last = r.last().unwrap();
        eprintln!(
            "{model}: |T/T* − 1| ≤ {worst:.2e} over 10–14 s, L = {:.4} m, {} steps",
            last.deployed_length, s.statistics.counters.steps
        );
        assert!(worst < 0.01, "{model}: {worst}");
        assert!(last.deployed_length > 2.5);
    }
}

#[test]
fn a_controlled_rerun_is_bit_identical() {
    // The updates fall on k·period, the controller is made anew for each run: two runs of the
    // same file give the same samples and the same work, bit for bit.
    for integrator in [
        IntegratorKind::Rk4,
        IntegratorKind::Bdf,
        IntegratorKind::Esdirk547,
    ] {
        let config = controlled("ancf", 5.0, 1.0);
        let (a, b) = (
            run(&config, integrator).unwrap(),
            run(&config, integrator).unwrap(),
        );
        assert_eq!(a.trajectory.records, b.trajectory.records, "{integrator:?}");
        assert_eq!(
            a.statistics.counters, b.statistics.counters,
            "{integrator:?}"
        );
        assert!(a.trajectory.records.iter().any(|r| r.reel_rate > 0.1));
    }
}

/// A library controller that pays out at 0.1 m/s and, at its `fail_at`-th update, returns NaN
/// or an error.
struct Faulty {
    updates: usize,
    fail_at: usize,
    nan: bool,
}

impl Controller for Faulty {
    fn name(&self) -> String {
        "the faulty test controller".into()
    }
    fn period(&self) -> f64 {
        0.1
    }
    fn update(&mut self, _: &Measurement) -> Result<Command, String> {
        self.updates += 1;
        match (self.updates == self.fail_at, self.nan) {
            (true, true) => Ok(Command {
                reel_rate: Some(f64::NAN),
                ..Command::default()
            }),
            (true, false) => Err("the sensor is gone".into()),
            _ => Ok(Command {
                reel_rate: Some(0.1),
                ..Command::default()
            }),
        }
    }
}

#[test]
fn a_controller_that_fails_stops_the_run_in_one_line_and_keeps_what_came_before() {
    // Updates at 0, 0.1, 0.2, …: the fourth is at 0.3 s. The run fails there, says which
    // controller and why, and has every sample up to it.
    let config = vary(
        &scenario("paper-single-tether.toml", "dumbbell", 4, 3),
        |s| {
            s.solver.t_end = Some(1.0);
            s.reel = Some(ReelTable::default());
        },
    );
    for (nan, words) in [
        (true, "commanded a reel rate of NaN m/s at t = 0.300000 s"),
        (false, "failed at t = 0.300000 s: the sensor is gone"),
    ] {
        for integrator in [IntegratorKind::Rk4, IntegratorKind::Bdf] {
            let mut c = Faulty {
                updates: 0,
                fail_at: 4,
                nan,
            };
            let mut options = SolveOptions::from_config(&config);
            options.integrator = integrator;
            let mut trajectory = Trajectory::default();
            let outcome = solve_system_controlled(
                System::new(&config).unwrap(),
                &options,
                &mut trajectory,
                Some(&mut c),
            );
            let reason = match outcome.end {
                tether_dae::solve::End::Failed(f) => f.to_string(),
                other => panic!("{integrator:?}: {other:?}"),
            };
            eprintln!("{integrator:?}: {reason}");
            assert!(reason.contains("the faulty test controller") && reason.contains(words));
            assert!(!reason.contains('\n'));
            let last = trajectory.records.last().unwrap();
            assert!((last.t - 0.3).abs() < 1e-9, "{}", last.t);
            // The rate held before the failure reached the reel.
            assert!((last.deployed_length - (2.25 + 0.1 * 0.3)).abs() < 1e-12);
        }
    }
}

#[test]
fn distance_keeping_by_thrust_holds_its_distance_in_each_model() {
    // The paper's bodies at rest, the target not spinning, 2.5 m apart (the tether slack: its
    // attachments 2.0 m apart against its 2.25 m), the chaser's thrust holding d* = 2.6 m with
    // τ = 0.5 s (period 10 ms, at most 10 N). Slack, the relative motion is m_c·d̈ = u, so the
    // distance follows d* with the double pole −1/τ: after 5 s (10 τ) the error is below
    // 11·e^{−10}·0.1 m = 5e-5 m; bound 1e-4 m, the zero-order hold's lag (period/τ = 2 %)
    // and the tether's bending stiffness (ANCF) included. The tether stays slack as a whole;
    // the lumped chain's and the ANCF cable's own mass (19 g), at rest at the start, is jerked
    // along by the chaser's first pull (0.14 N at most at the chaser, measured): bound 0.5 N
    // against the 10 N the thruster may give.
    for model in ["dumbbell", "lumped-mass", "ancf"] {
        let config = vary(&scenario("paper-single-tether.toml", model, 4, 3), |s| {
            s.target.angular_velocity = Some([0.0, 0.0, 0.0]);
            s.target.position = [2.5, 0.0, 0.0];
            s.solver.t_end = Some(5.0);
            s.output.interval = Some(0.05);
            s.control = Some(ControlTable {
                period: Some(0.01),
                law: Some("distance".into()),
                set_point: Some(2.6),
                time_constant: Some(0.5),
                max_force: Some(10.0),
                ..ControlTable::default()
            });
        });
        for integrator in [IntegratorKind::Rk4, IntegratorKind::Bdf] {
            let s = run(&config, integrator).unwrap();
            let r = s.trajectory.records.last().unwrap();
            let (c, g) = (r.chaser_position, r.target_position);
            let d = ((g[0] - c[0]).powi(2) + (g[1] - c[1]).powi(2) + (g[2] - c[2]).powi(2)).sqrt();
            let peak = s.statistics.peak_tension.value;
            eprintln!("{model} {integrator:?}: d = {d:.7} m at 5 s, peak tension {peak:.2e} N");
            assert!((d - 2.6).abs() < 1e-4, "{model} {integrator:?}: {d}");
            assert!(
                peak < 0.5,
                "{model} {integrator:?}: the tether pulled with {peak} N"
            );
        }
    }
}

/// A library controller that holds a torque about the chaser's body z axis from its first
/// update on.
struct Twist(f64);

impl Controller for Twist {
    fn name(&self) -> String {
        "the twisting test controller".into()
    }
    fn period(&self) -> f64 {
        0.1
    }
    fn update(&mut self, _: &Measurement) -> Result<Command, String> {
        Ok(Command {
            chaser_torque: Some(nalgebra::Vector3::new(0.0, 0.0, self.0)),
            ..Command::default()
        })
    }
}

#[test]
fn a_held_chaser_torque_changes_the_systems_angular_momentum_at_its_rate() {
    // The paper's tether is planar (every rotation about z), so the chaser's body z axis is
    // the system's and a body-frame torque τ_z on it is the inertial one: the system's
    // angular momentum H_z grows as τ_z·t from the first update at t = 0 (the tether's and
    // the joints' moments are internal), in every model. RK4 keeps this linear invariant to
    // round-off: bound 1e-12 N·m·s against τ_z·t = 0.01 at 1 s. BDF keeps it to its Newton
    // tolerance, whose velocity weights (the file's rtol 1e-6, atol) leave the bodies' spins
    // that far off: bound 1e-6 (1e-4 of τ_z·t). Measured: RK4 1.2e-16 … 5.9e-16, BDF 1.2e-7 …
    // 2.0e-7 over the three models.
    let torque = 0.01;
    for model in ["dumbbell", "lumped-mass", "ancf"] {
        let config = vary(&scenario("paper-single-tether.toml", model, 4, 3), |s| {
            s.solver.t_end = Some(1.0);
            s.output.interval = Some(0.1);
        });
        for integrator in [IntegratorKind::Rk4, IntegratorKind::Bdf] {
            let mut options = SolveOptions::from_config(&config);
            options.integrator = integrator;
            let mut trajectory = Trajectory::default();
            let outcome = solve_system_controlled(
                System::new(&config).unwrap(),
                &options,
                &mut trajectory,
                Some(&mut Twist(torque)),
            );
            assert!(
                matches!(outcome.end, tether_dae::solve::End::Completed),
                "{model} {integrator:?}: {:?}",
                outcome.end
            );
            let h0 = trajectory.records[0].angular_momentum[2];
            let worst = trajectory
                .records
                .iter()
                .map(|r| (r.angular_momentum[2] - h0 - torque * r.t).abs())
                .fold(0.0, f64::max);
            eprintln!("{model} {integrator:?}: H_z off tau*t by {worst:.2e} N m s");
            let bound = if integrator == IntegratorKind::Rk4 {
                1e-12
            } else {
                1e-6
            };
            assert!(worst < bound, "{model} {integrator:?}: {worst}");
        }
    }
}
