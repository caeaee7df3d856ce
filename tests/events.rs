//! Located slack/taut events (`tether_dae::events`): from the paper's start (the tether
//! stretched 1 cm, released) the chaser-end segment first goes slack at t ≈ 0.13 s.

use std::path::Path;
use std::process::Command;

use tether_dae::config::IntegratorKind;
use tether_dae::events::{EventKind, Tether, TetherEvents};
use tether_dae::integrate::SolveOptions;
use tether_dae::scenario::{load_with, Overrides};
use tether_dae::solve_dae;

fn scenario_path() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models/paper-single-tether.toml")
}

/// The events of the paper start run for 0.3 s with `model`, `method` and `rtol` (implicit) or
/// `step` (RK4).
fn events(model: &str, method: IntegratorKind, rtol: f64, step: Option<f64>) -> TetherEvents {
    let ov = Overrides {
        model: Some(model.into()),
        ..Overrides::default()
    };
    let config = load_with(&scenario_path(), &ov).unwrap();
    let mut o = SolveOptions::from_config(&config);
    o.integrator = method;
    o.t_end = 0.3;
    o.output_interval = 0.1;
    o.rtol = rtol;
    o.atol_position = rtol * 1e-2;
    o.atol_velocity = rtol;
    o.step = step;
    solve_dae(&config, &o).unwrap().statistics.tether_events
}

/// The first slack event of the main tether's chaser-end segment (segment 0; ANCF: element 0,
/// ξ = 0).
fn first_chaser_slack(e: &TetherEvents) -> f64 {
    e.events
        .iter()
        .find(|e| {
            e.kind == EventKind::Slack
                && e.segment.tether == Tether::Main
                && e.segment.index == 0
                && e.segment.xi != Some(1.0)
        })
        .expect("a chaser-end slack event")
        .time
}

/// Reference: the implicit run at rtol 1e-10; "converged" means the run at 1e-8 within 1e-7 s
/// of it, and RK4 within `AGREE` of it. Measured (BDF, 0.3 s, the tether's mass on the bodies
/// for the spring models): dumbbell 0.129322298843 s, lumped-mass 0.129248362854 s, ANCF
/// 0.129239787117 s; |t(1e-8) − t(1e-10)| = 2.8e-9, 4.6e-8, 5.7e-8 s; |t(RK4) − t(1e-10)| =
/// 1.3e-11, 1.1e-8, 1.2e-9 s.
const AGREE: f64 = 5e-8;

#[test]
fn the_first_chaser_end_slack_converges_and_agrees_across_integrators() {
    for model in ["dumbbell", "lumped-mass", "ancf"] {
        let t: Vec<f64> = [1e-6, 1e-8, 1e-10]
            .iter()
            .map(|&rtol| first_chaser_slack(&events(model, IntegratorKind::Bdf, rtol, None)))
            .collect();
        let rk4 = first_chaser_slack(&events(model, IntegratorKind::Rk4, 1e-6, None));
        // The paper start: released from 1 cm stretch, the first slack at about 0.129 s.
        assert!((0.129..0.1295).contains(&t[2]), "{model}: {t:?}");
        // Successive differences shrink, the last below 1e-7 s.
        assert!(
            (t[1] - t[2]).abs() < 1e-7 && (t[1] - t[2]).abs() < (t[0] - t[1]).abs(),
            "{model}: {t:?}"
        );
        eprintln!(
            "{model}: first slack {:.12} s at rtol 1e-10; |Δ| 1e-8→1e-10 {:.1e} s; RK4 {:.1e} s",
            t[2],
            (t[1] - t[2]).abs(),
            (rk4 - t[2]).abs()
        );
        assert!(
            (rk4 - t[2]).abs() < AGREE,
            "{model}: rk4 {rk4} vs bdf {}",
            t[2]
        );
    }
}

#[test]
fn rk4_locates_the_first_slack_to_1e_9_s_when_its_step_is_halved() {
    // Measured: dumbbell h = 1 ms: 0.129322298856 s, h/2: 0.129322299171 s (3.2e-10 s apart).
    let h = 1e-3;
    let a = first_chaser_slack(&events("dumbbell", IntegratorKind::Rk4, 1e-6, Some(h)));
    let b = first_chaser_slack(&events(
        "dumbbell",
        IntegratorKind::Rk4,
        1e-6,
        Some(h / 2.0),
    ));
    eprintln!(
        "RK4 h = 1 ms: {a:.12} s, h/2: {b:.12} s ({:.1e} s apart)",
        (a - b).abs()
    );
    assert!((a - b).abs() < 1e-9, "{a} vs {b}");
}

/// The paper tether 1 cm slack, the chaser moving away at 5 cm/s: it snaps taut at
/// t ≈ 0.2 s, and slackens again as the bodies rebound.
fn separating_start(model: &str) -> tether_dae::Config {
    let text = std::fs::read_to_string(scenario_path()).unwrap();
    let text = text
        .replace("position = [2.76, 0.0, 0.0]", "position = [2.74, 0.0, 0.0]")
        .replacen(
            "velocity = [0.0, 0.0, 0.0]          # m/s, at rest",
            "velocity = [-0.05, 0.0, 0.0]",
            1,
        )
        .replace("kind = \"ancf\"", &format!("kind = \"{model}\""));
    tether_dae::scenario::parse(&text, &scenario_path()).unwrap()
}

#[test]
fn the_snap_load_is_the_true_peak_between_the_taut_and_slack_events() {
    for model in ["dumbbell", "ancf"] {
        let config = separating_start(model);
        let mut o = SolveOptions::from_config(&config);
        o.t_end = 0.5;
        o.output_interval = 1e-5;
        o.rtol = 1e-8;
        o.atol_position = 1e-10;
        o.atol_velocity = 1e-8;
        let s = solve_dae(&config, &o).unwrap();
        let te = &s.statistics.tether_events;
        let snap = te
            .snap_loads
            .first()
            .unwrap_or_else(|| panic!("a snap load: {te:?}"));
        let chaser: Vec<_> = te
            .events
            .iter()
            .filter(|e| e.segment.tether == Tether::Main && e.segment.index == 0)
            .filter(|e| e.segment.xi != Some(1.0))
            .collect();
        // The chaser end: taut, then slack, the snap spanning the two.
        assert_eq!(chaser[0].kind, EventKind::Taut, "{model}: {chaser:?}");
        assert_eq!(chaser[1].kind, EventKind::Slack, "{model}: {chaser:?}");
        assert_eq!(snap.taut_time, chaser[0].time);
        assert_eq!(snap.slack_time, Some(chaser[1].time));
        // The 10 µs samples in between see at most the located peak, and come within
        // 1e-4 of it (the tension's curvature over 5 µs). Measured: dumbbell taut 0.192723 s,
        // slack 0.451345 s, peak 1.745462 N at 0.32218 s (samples 2e-13 below); ANCF taut
        // 0.194936 s, slack 0.451504 s, peak 1.746674 N at 0.32341 s (samples 7e-10 below).
        let sampled = s
            .trajectory
            .records
            .iter()
            .filter(|r| r.t >= snap.taut_time && r.t <= snap.slack_time.unwrap())
            .map(|r| r.tension_chaser)
            .fold(0.0, f64::max);
        let peak = snap.peak.value;
        assert!(
            sampled <= peak * (1.0 + 1e-9) && sampled >= peak * (1.0 - 1e-4),
            "{model}: sampled {sampled} vs located {peak}"
        );
        assert!(snap.peak.time > snap.taut_time && snap.peak.time < chaser[1].time);
    }
}

#[test]
fn simulate_writes_the_events_into_summary_json() {
    let dir = std::env::temp_dir().join(format!("tether-events-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_tether"))
        .args(["simulate", scenario_path().to_str().unwrap()])
        .args(["--model", "dumbbell", "--t-end", "0.3", "--rtol", "1e-10"])
        .args(["--out", dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let te = &summary["statistics"]["tether_events"];
    let e = &te["events"][0];
    assert_eq!(e["kind"], "slack");
    assert_eq!(e["segment"]["tether"], "main");
    assert_eq!(e["segment"]["index"], 0);
    // The library's value for the same run (BDF, rtol 1e-10, as the test above): the file
    // holds what the solver located, to the 1e-9 s of the locator.
    let library = first_chaser_slack(&events("dumbbell", IntegratorKind::Bdf, 1e-10, None));
    let t = e["time"].as_f64().unwrap();
    assert!((t - library).abs() < 1e-9, "{t} vs {library}");
    assert_eq!(te["events_dropped"], 0);
    std::fs::remove_dir_all(&dir).unwrap();
}
