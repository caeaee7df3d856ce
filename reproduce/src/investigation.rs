//! Which start reproduces the paper's "0.3 rad/s to around 0.21 rad/s in 5 s" (Section 4.1)?
//!
//! The paper gives no initial conditions beyond the target's spin. From the scenario files'
//! start (bodies at rest, tether stretched 1 cm) the tether pulls for about 0.13 s, goes slack
//! and stays slack, so the target keeps almost all of its spin. Three families of starts are
//! probed here with one cheap model (the modified dumbbell, which agrees with the lumped-mass
//! chain to ~1e-3 rad/s on such runs):
//!
//! - a larger initial **stretch** of the tether (more elastic energy to trade);
//! - a **separation velocity** of the target away from the chaser (the tether snaps taut);
//! - Table 1's c = 0.1 read as a **damping ratio** instead of N·s/m.
//!
//! A start counts only if the bodies never interpenetrate (centre distance above the sum of
//! the cubes' inscribed radii — contact is not modelled, as in the paper). The separation
//! velocity v* that gives exactly the paper's |ω|(5 s) is found by bisection on the bracket the
//! grid provides.

use std::path::Path;

use rayon::prelude::*;

use super::simulations::{simulate, Layout, Run, RunSettings, Variation};
use tether_dae::config::{IntegratorKind, ModelKind};

/// The investigation's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct InvestigationSettings {
    /// Horizon, s (the paper's 5 s).
    pub t_end: f64,
    /// Integrator.
    pub integrator: IntegratorKind,
    /// Output interval, s.
    pub output_interval: f64,
    /// The |ω|(t_end) to reproduce, rad/s (the paper's 0.21).
    pub target_omega: f64,
    /// The model probed.
    pub model: ModelKind,
    /// Initial stretches probed, m.
    pub stretches: Vec<f64>,
    /// Separation velocities probed, m/s.
    pub separations: Vec<f64>,
    /// Damping ratios probed.
    pub damping_ratios: Vec<f64>,
    /// Largest number of bisection steps for v*.
    pub bisection_steps: usize,
    /// Bisection stops when the bracket is narrower than this, m/s.
    pub velocity_tolerance: f64,
}

/// One probed start.
#[derive(Debug, Clone, PartialEq)]
pub struct Probe {
    /// Topology.
    pub layout: Layout,
    /// Model.
    pub model: ModelKind,
    /// The start.
    pub variation: Variation,
    /// |ω| of the target at the end, rad/s.
    pub omega_end: f64,
    /// Smallest centre distance, m.
    pub min_centre_distance: f64,
    /// Whether the bodies interpenetrated.
    pub contact: bool,
    /// Largest chaser-end force, N.
    pub peak_force: f64,
    /// Time reached, s.
    pub t_reached: f64,
    /// Failure, if any.
    pub failure: Option<String>,
}

impl Probe {
    fn of(run: &Run) -> Probe {
        Probe {
            layout: run.layout,
            model: run.model,
            variation: run.variation,
            omega_end: run.omega_end(),
            min_centre_distance: run.min_centre_distance(),
            contact: run.contact(),
            peak_force: run.peak_force().0,
            t_reached: run.t_reached(),
            failure: run.failure.clone(),
        }
    }

    /// Usable: finished, no contact.
    pub fn valid(&self) -> bool {
        self.failure.is_none() && !self.contact
    }
}

/// What the investigation found.
#[derive(Debug, Clone, PartialEq)]
pub struct Investigation {
    /// The settings used.
    pub settings: InvestigationSettings,
    /// Initial-stretch family, single tether.
    pub stretch: Vec<Probe>,
    /// Separation-velocity family, both layouts (single first).
    pub separation: Vec<Probe>,
    /// Damping-ratio reading, both layouts.
    pub damping: Vec<Probe>,
    /// The separation velocity giving |ω|(t_end) = target for the single tether, m/s, if
    /// the grid brackets it.
    pub matching_velocity: Option<f64>,
    /// The probe at `matching_velocity`.
    pub matching_probe: Option<Probe>,
    /// Number of bisection runs made.
    pub bisection_runs: usize,
}

impl Investigation {
    /// The smallest |ω|(t_end) any valid stretch reached, with its probe.
    pub fn best_stretch(&self) -> Option<&Probe> {
        self.stretch
            .iter()
            .filter(|p| p.valid())
            .min_by(|a, b| a.omega_end.total_cmp(&b.omega_end))
    }

    /// The smallest stretch at which the bodies interpenetrate, if any.
    pub fn first_contact_stretch(&self) -> Option<&Probe> {
        self.stretch.iter().find(|p| p.contact)
    }
}

fn probe(root: &Path, layout: Layout, variation: Variation, s: &InvestigationSettings) -> Probe {
    let settings = RunSettings {
        t_end: s.t_end,
        integrator: s.integrator,
        output_interval: s.output_interval,
        snapshot_times: Vec::new(),
        step: None,
    };
    Probe::of(&simulate(root, layout, s.model, variation, &settings))
}

/// Runs the investigation (grids in parallel, then the bisection).
pub fn investigate(root: &Path, settings: &InvestigationSettings) -> Investigation {
    let s = settings;
    let mut jobs: Vec<(Layout, Variation)> = Vec::new();
    for &d in &s.stretches {
        jobs.push((Layout::Single, Variation::Stretch(d)));
    }
    for layout in Layout::ALL {
        for &v in &s.separations {
            jobs.push((layout, Variation::Separation(v)));
        }
        for &z in &s.damping_ratios {
            jobs.push((layout, Variation::DampingRatio(z)));
        }
    }
    let probes: Vec<Probe> = jobs
        .par_iter()
        .map(|&(layout, variation)| probe(root, layout, variation, s))
        .collect();
    let stretch: Vec<Probe> = probes
        .iter()
        .filter(|p| matches!(p.variation, Variation::Stretch(_)))
        .cloned()
        .collect();
    let separation: Vec<Probe> = probes
        .iter()
        .filter(|p| matches!(p.variation, Variation::Separation(_)))
        .cloned()
        .collect();
    let damping: Vec<Probe> = probes
        .iter()
        .filter(|p| matches!(p.variation, Variation::DampingRatio(_)))
        .cloned()
        .collect();

    // Bracket v* on the single-tether grid: the first consecutive valid pair whose |ω|(t_end)
    // straddles the target.
    let velocity = |p: &Probe| match p.variation {
        Variation::Separation(v) => v,
        _ => f64::NAN,
    };
    let single: Vec<&Probe> = separation
        .iter()
        .filter(|p| p.layout == Layout::Single && p.valid())
        .collect();
    let bracket = single.windows(2).find_map(|w| {
        let (a, b) = (w[0], w[1]);
        let (fa, fb) = (a.omega_end - s.target_omega, b.omega_end - s.target_omega);
        (fa.is_finite() && fb.is_finite() && fa * fb <= 0.0).then_some((
            velocity(a),
            fa,
            velocity(b),
            fb,
        ))
    });
    let mut bisection_runs = 0;
    let (mut matching_velocity, mut matching_probe) = (None, None);
    if let Some((mut lo, mut flo, mut hi, mut fhi)) = bracket {
        let mut best: Option<(f64, Probe)> = None;
        for _ in 0..s.bisection_steps {
            if hi - lo < s.velocity_tolerance {
                break;
            }
            // Regula falsi step kept inside the middle half of the bracket (robust, fast).
            let t = (flo / (flo - fhi)).clamp(0.25, 0.75);
            let mid = lo + t * (hi - lo);
            let p = probe(root, Layout::Single, Variation::Separation(mid), s);
            bisection_runs += 1;
            let f = p.omega_end - s.target_omega;
            if !p.valid() || !f.is_finite() {
                break;
            }
            let closer = best.as_ref().is_none_or(|(bf, _)| f.abs() < bf.abs());
            if closer {
                best = Some((f, p.clone()));
            }
            if f * flo > 0.0 {
                lo = mid;
                flo = f;
            } else {
                hi = mid;
                fhi = f;
            }
        }
        if let Some((_, p)) = best {
            matching_velocity = Some(velocity(&p));
            matching_probe = Some(p);
        }
    }
    Investigation {
        settings: s.clone(),
        stretch,
        separation,
        damping,
        matching_velocity,
        matching_probe,
        bisection_runs,
    }
}
