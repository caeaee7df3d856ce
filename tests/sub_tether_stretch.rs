//! `[configuration] sub_tether_stretch = s`: the sub-tethers start at (1 + s)·l₀ and pull on
//! the target with EA·s; out-of-range values are refused in one line.

use std::path::{Path, PathBuf};

use tether_dae::config::{Config, Configuration};
use tether_dae::scenario::{load_with, Overrides};
use tether_dae::solve::record;
use tether_dae::system::{System, TensionProbe};

const STRETCH: f64 = 0.01;

/// The paper's sub-tether scenario with `sub_tether_stretch = stretch` and no damping (so that
/// the start's tension is the elastic EA·s alone, whatever the target's spin), in `name`.
fn scenario(stretch: &str, name: &str) -> PathBuf {
    let text = std::fs::read_to_string("models/paper-sub-tether.toml").unwrap();
    assert!(text.contains("kind = \"sub-tether\"\n") && text.contains("damping = 0.1 "));
    let text = text
        .replace(
            "kind = \"sub-tether\"\n",
            &format!("kind = \"sub-tether\"\nsub_tether_stretch = {stretch}\n"),
        )
        .replace("damping = 0.1 ", "damping = 0.0 ");
    let path = std::env::temp_dir().join(format!(
        "tether-dae-stretch-{}-{name}.toml",
        std::process::id()
    ));
    std::fs::write(&path, text).unwrap();
    path
}

fn load(path: &Path, model: &str) -> Config {
    load_with(
        path,
        &Overrides {
            model: Some(model.into()),
            ..Overrides::default()
        },
    )
    .unwrap()
}

/// The junction lies (1 + s)·l₀ from every anchor: 1e-12 relative (round-off of the square
/// root that places it).
#[test]
fn the_junction_is_placed_at_the_stretched_length_from_every_anchor() {
    let path = scenario("0.01", "geometry");
    let config = load(&path, "ancf");
    let Configuration::SubTether(g) = &config.configuration else {
        panic!("sub-tether configuration")
    };
    assert_eq!(g.stretch, STRETCH);
    for a in &g.anchors {
        let l = (g.junction - a).norm();
        let want = (1.0 + STRETCH) * g.length;
        assert!((l - want).abs() <= 1e-12 * want, "{l} vs {want}");
    }
    let _ = std::fs::remove_file(&path);
}

/// Spring models (dumbbell, lumped-mass): every sub-tether's spring at the anchor starts at
/// (1 + s)·l₀ of its own natural length (1e-12 relative) and its tension, the force on the
/// target, is EA·s (1e-9 relative: EA·s is 8.75 N, the length is a difference of coordinates
/// of order 3 m). ANCF cable (engineering strain): every sub-tether's chord from the junction
/// node to the anchor node is (1 + s)·l₀ (1e-12) and the cable's axial force at both ends of
/// every element is EA·s (1e-9 relative). The joint force on the target at t = 0 is not
/// EA·s (measured 9.69 N against 8.75 N): the junction starts out of equilibrium (the main
/// tether's pull does not balance the four sub-tethers'), its node accelerates at ~1e4 m/s²
/// and the consistent mass couples that into the anchor joint; it is printed, not asserted
/// here: the next test shows it tend to EA·s as the sub-tethers are refined.
#[test]
fn sub_tethers_start_at_the_stretched_length_with_tension_ea_times_the_stretch() {
    let path = scenario("0.01", "tension");
    for model in ["dumbbell", "lumped-mass", "ancf"] {
        let config = load(&path, model);
        let Configuration::SubTether(g) = &config.configuration else {
            panic!("sub-tether configuration")
        };
        let ea = config.tether.material.ea();
        let system = System::new(&config).unwrap();
        let (q, v) = system.initial_state();
        let frames = system.frames(&q, &v);
        let r = record(&system, 0.0, &q, &v);
        assert_eq!(r.sub_tensions.len(), 4);
        for (i, (probe, &tension)) in system.sub_tensions.iter().zip(&r.sub_tensions).enumerate() {
            let rel = (tension - ea * STRETCH).abs() / (ea * STRETCH);
            eprintln!(
                "{model} sub-tether {}: force on the target {tension:.9} N, EA·s {:.9} N, relative {rel:.2e}",
                i + 1,
                ea * STRETCH
            );
            if model != "ancf" {
                assert!(
                    rel <= 1e-9,
                    "{model} sub-tether {}: {tension} N vs EA·s",
                    i + 1
                );
            }
            match *probe {
                TensionProbe::Spring(k) => {
                    let s = &system.springs[k];
                    let l = (s.a.position(&frames, &q) - s.b.position(&frames, &q)).norm();
                    let want = (1.0 + STRETCH) * s.element.rest_length;
                    assert!((l - want).abs() <= 1e-12 * want, "{model}: {l} vs {want}");
                }
                TensionProbe::Joint(_) => {
                    let t = &system.ancf[1 + i];
                    let chord = (t.node(t.elements).position(&frames, &q)
                        - t.node(0).position(&frames, &q))
                    .norm();
                    let want = (1.0 + STRETCH) * g.length;
                    assert!(
                        (chord - want).abs() <= 1e-12 * want,
                        "{model}: {chord} vs {want}"
                    );
                    for element in 0..t.elements {
                        for xi in [0.0, 1.0] {
                            let probe = TensionProbe::Ancf {
                                tether: 1 + i,
                                element,
                                xi,
                            };
                            let n = system.tension(&probe, 0.0, &q, &v);
                            let rel = (n - ea * STRETCH).abs() / (ea * STRETCH);
                            assert!(
                                rel <= 1e-9,
                                "ancf sub-tether {} element {element} ξ {xi}: N = {n}",
                                i + 1
                            );
                        }
                    }
                }
                other => panic!("unexpected probe {other:?}"),
            }
        }
    }
    let _ = std::fs::remove_file(&path);
}

/// The ANCF cable's joint force on the target at t = 0 tends to EA·s as each sub-tether gets
/// more elements: the out-of-balance junction's acceleration reaches the anchor joint through
/// the consistent mass of the elements between them, which shrinks with the element. Measured
/// (4 sub-tethers alike, EA·s = 8.7493 N, no damping): 1 element 9.693 N (1.1e-1 relative), 2:
/// 8.977 N (2.6e-2), 4: 8.763 N (1.6e-3), 8: 1.2e-5, 16: 9.7e-6; asserted: the error falls at
/// every doubling and is below 1e-4 of EA·s from 8 elements on.
#[test]
fn the_ancf_joint_force_on_the_target_tends_to_ea_times_the_stretch_with_more_elements() {
    let path = scenario("0.01", "refined");
    let base = std::fs::read_to_string(&path).unwrap();
    let mut errors = Vec::new();
    for n in [1, 2, 4, 8, 16] {
        let text = base.replace("[model]\n", &format!("[model]\nsub_ancf_elements = {n}\n"));
        assert_ne!(text, base, "the scenario has a [model] table");
        let config = tether_dae::scenario::parse(&text, &path).unwrap();
        assert_eq!(config.model.sub_ancf_elements, n);
        let ea_s = config.tether.material.ea() * STRETCH;
        let system = System::new(&config).unwrap();
        let (q, v) = system.initial_state();
        let r = record(&system, 0.0, &q, &v);
        let worst = r
            .sub_tensions
            .iter()
            .map(|t| (t - ea_s).abs() / ea_s)
            .fold(0.0, f64::max);
        eprintln!(
            "{n} elements per sub-tether: force on the target {:.6} N, EA·s {ea_s:.6} N, relative error {worst:.2e}",
            r.sub_tensions[0]
        );
        errors.push(worst);
    }
    for (k, w) in errors.windows(2).enumerate() {
        assert!(w[1] < w[0] || w[1] < 1e-5, "doubling {k}: {errors:?}");
    }
    assert!(errors[3] < 1e-4 && errors[4] < 1e-4, "{errors:?}");
    let _ = std::fs::remove_file(&path);
}

/// A stretch outside [0, 0.1] or in the single configuration is one line naming the file and
/// `configuration.sub_tether_stretch`.
#[test]
fn a_stretch_out_of_range_is_refused_in_one_line() {
    for (value, reason) in [("-0.01", ">= 0"), ("0.2", "[0, 0.1]"), ("nan", "")] {
        let path = scenario(value, "bad");
        let e = load_with(&path, &Overrides::default())
            .expect_err(value)
            .to_string();
        assert!(e.contains(&path.display().to_string()), "{e}");
        assert!(e.contains("configuration.sub_tether_stretch"), "{e}");
        assert!(e.contains(reason), "{value}: {e}");
        assert_eq!(e.lines().count(), 1, "{e}");
        let _ = std::fs::remove_file(&path);
    }
    let text = std::fs::read_to_string("models/paper-single-tether.toml")
        .unwrap()
        .replace(
            "kind = \"single\"\n",
            "kind = \"single\"\nsub_tether_stretch = 0.01\n",
        );
    let path = std::env::temp_dir().join(format!(
        "tether-dae-stretch-{}-single.toml",
        std::process::id()
    ));
    std::fs::write(&path, text).unwrap();
    let e = load_with(&path, &Overrides::default())
        .expect_err("single")
        .to_string();
    assert!(
        e.contains("configuration.sub_tether_stretch") && e.contains("only for \"sub-tether\""),
        "{e}"
    );
    let _ = std::fs::remove_file(&path);
}
