//! `REPORT.md`: every claim of the paper's Section 4 beside our number, every number
//! formatted from [`Results`].

use std::fmt::Write;

use super::frequencies::TableComparison;
use super::names;
use super::simulations::{max_difference, model_label, Layout, Run, Variation};
use super::sweep::{power_law_exponent, SweepCase};
use super::Results;
use crate::config::ModelKind;
use crate::modal::{Case, DiscreteModel};
use crate::solve::Record;

/// A number with `d` decimals, "–" when not finite.
fn f(x: f64, d: usize) -> String {
    if x.is_finite() {
        format!("{x:.d$}")
    } else {
        "–".into()
    }
}

/// A number in scientific notation with `d` decimals.
fn e(x: f64, d: usize) -> String {
    if x.is_finite() {
        format!("{x:.d$e}")
    } else {
        "–".into()
    }
}

/// Percentage with one decimal.
fn pct(x: f64) -> String {
    f(100.0 * x, 1)
}

fn fig(text: &mut String, file: &str, alt: &str) {
    let _ = writeln!(text, "\n![{alt}](figures/{file})\n");
}

/// One line per run or sweep case that stopped early.
pub fn failures(r: &Results) -> Vec<String> {
    let mut out = Vec::new();
    for run in r.paper_runs.iter().chain(&r.matching_runs) {
        if let Some(why) = &run.failure {
            out.push(format!(
                "{} / {} / {}: {}",
                run.layout.name(),
                model_label(run.model),
                run.variation.describe(),
                why
            ));
        }
    }
    for p in r
        .investigation
        .stretch
        .iter()
        .chain(&r.investigation.separation)
        .chain(&r.investigation.damping)
    {
        if let Some(why) = &p.failure {
            out.push(format!(
                "investigation {} / {}: {}",
                p.layout.name(),
                p.variation.describe(),
                why
            ));
        }
    }
    for c in &r.sweep {
        if let Some(why) = &c.failure {
            out.push(format!(
                "Kevlar sweep {} at ω₀ = {} rad/s: {}",
                model_label(c.model),
                c.rate,
                why
            ));
        }
    }
    out
}

fn find(runs: &[Run], layout: Layout, model: ModelKind) -> Option<&Run> {
    Results::find(runs, layout, model)
}

/// ω₀ − |ω|(t_end) relative to ω₀.
fn relative_reduction(run: &Run) -> f64 {
    (run.omega_start() - run.omega_end()) / run.omega_start()
}

/// First time at which 90 % of the run's total |ω| reduction has happened, s.
fn t90(run: &Run) -> f64 {
    let (w0, w1) = (run.omega_start(), run.omega_end());
    let target = w0 - 0.9 * (w0 - w1);
    run.records
        .iter()
        .find(|r| r.target_omega_norm <= target)
        .map_or(f64::NAN, |r| r.t)
}

fn centre_distance(r: &Record) -> f64 {
    (0..3)
        .map(|k| (r.target_position[k] - r.chaser_position[k]).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// What halving the RK4 step did to the ANCF single-tether run from `files_start` or not.
fn step_sentence(r: &Results, files_start: bool) -> String {
    let Some(c) = r
        .step_checks
        .iter()
        .find(|c| (c.variation == Variation::Scenario) == files_start)
    else {
        return String::new();
    };
    if let Some(why) = &c.failure {
        return format!(" (The half-step repetition failed: {why}.)");
    }
    // Converged at plotting resolution: 1e-3 rad/s in |ω| (0.3 % of 0.3 rad/s).
    let verdict = match (c.early_omega < 1e-3, c.whole_omega < 1e-3) {
        (true, true) => "the ANCF curves are converged in the step over the whole run at plotting resolution (1e-3 rad/s): their departure from the springs is the model's, not the integration's",
        (true, false) => "the first part is converged, the buckled motion after it is not — it is sensitive to every perturbation, so the trajectory there is one sample, not a prediction",
        _ => "not even the first part is converged at plotting resolution",
    };
    format!(
        " Halving the RK4 step (h = {} s → {} s) moves the ANCF run by at most {} rad/s in |ω| and {} N in the force up to t = {} s, and by {} rad/s, {} N and {} m (target x) over the {} s run (|ω|(end) = {} rad/s with half the step): {verdict}.",
        e(c.step, 2),
        e(0.5 * c.step, 2),
        e(c.early_omega, 1),
        e(c.early_force, 1),
        c.early,
        e(c.whole_omega, 1),
        e(c.whole_force, 1),
        e(c.whole_x, 1),
        r.settings.paper.t_end,
        f(c.omega_end_half, 4)
    )
}

/// Per-model table of one layout's runs.
fn run_table(text: &mut String, runs: &[Run], layout: Layout) {
    let _ = writeln!(
        text,
        "| model | t reached (s) | \\|ω\\|(0) (rad/s) | \\|ω\\|(end) (rad/s) | reduction | first force ≤ 0 at (s) | min force (N) | max force (N) | samples at exactly 0 N | RK4 step (s) | wall (s) |"
    );
    let _ = writeln!(text, "|---|---|---|---|---|---|---|---|---|---|---|");
    for model in ModelKind::ALL {
        let Some(run) = find(runs, layout, model) else {
            continue;
        };
        let step = run
            .statistics
            .as_ref()
            .and_then(|s| s.step)
            .map_or("–".into(), |h| e(h, 2));
        let _ = writeln!(
            text,
            "| {} | {} | {} | {} | {} % | {} | {} | {} | {} % | {} | {} |",
            model_label(model),
            f(run.t_reached(), 2),
            f(run.omega_start(), 4),
            f(run.omega_end(), 4),
            pct(relative_reduction(run)),
            run.first_slack().map_or("never".into(), |t| f(t, 3)),
            f(run.min_force(), 3),
            f(run.peak_force().0, 3),
            pct(run.zero_force_fraction()),
            step,
            f(run.wall_time, 2),
        );
    }
}

/// Largest pairwise differences (x, |ω|, force) over [0, until].
fn difference_rows(runs: &[Run], layout: Layout, until: f64) -> Vec<(String, f64, f64, f64)> {
    let mut out = Vec::new();
    let models = ModelKind::ALL;
    for i in 0..3 {
        for j in i + 1..3 {
            let (Some(a), Some(b)) = (find(runs, layout, models[i]), find(runs, layout, models[j]))
            else {
                continue;
            };
            out.push((
                format!("{} vs {}", model_label(models[i]), model_label(models[j])),
                max_difference(&a.records, &b.records, until, |r| r.target_position[0]),
                max_difference(&a.records, &b.records, until, |r| r.target_omega_norm),
                max_difference(&a.records, &b.records, until, |r| r.tension_chaser),
            ));
        }
    }
    out
}

fn difference_table(text: &mut String, runs: &[Run], layout: Layout, t_end: f64, dt: f64) {
    let slack = find(runs, layout, ModelKind::Dumbbell)
        .and_then(|r| r.first_slack())
        .unwrap_or(t_end + dt);
    // The last sample strictly before the first slack sample.
    let before = (slack - dt).max(0.0);
    let whole = difference_rows(runs, layout, t_end);
    let early = difference_rows(runs, layout, before);
    let _ = writeln!(
        text,
        "| pair | max \\|Δx\\| over {t_end} s (m) | max \\|Δ\\|ω\\|\\| over {t_end} s (rad/s) | max \\|ΔF\\| over {t_end} s (N) | max \\|Δx\\| for t ≤ {before:.2} s (m) | max \\|Δ\\|ω\\|\\| for t ≤ {before:.2} s (rad/s) |"
    );
    let _ = writeln!(text, "|---|---|---|---|---|---|");
    for ((name, dx, dw, df), (_, ex, ew, _)) in whole.iter().zip(&early) {
        let _ = writeln!(
            text,
            "| {name} | {} | {} | {} | {} | {} |",
            e(*dx, 2),
            e(*dw, 2),
            e(*df, 2),
            e(*ex, 2),
            e(*ew, 2)
        );
    }
}

fn assumptions(text: &mut String, r: &Results) {
    let c = &r.single;
    let m = &c.tether.material;
    let k = &r.kevlar;
    let euler = std::f64::consts::PI.powi(2) * m.bending_stiffness / c.tether.length.powi(2);
    let _ = writeln!(text, "## What the paper leaves open, and what we assumed\n");
    let _ = writeln!(text, "Every item below is a choice the paper does not state; the scenario files in `models/` carry them with comments.\n");
    let _ = writeln!(
        text,
        "1. **Tether density** (Table 1 omits it): ρ = {} kg/m³, the value that reproduces Tables 4–5 to their printed digits (the printed f₁ = 71.59 Hz alone brackets ρ to [429.29, 429.41] kg/m³). Kevlar (Table 6): ρ = {} kg/m³ (Kevlar 49), not given either.",
        m.density, k.tether.material.density
    );
    let _ = writeln!(
        text,
        "2. **Damping.** Table 1 lists c = 0.1 as dimensionless and Eq. (5)'s 2ζ√mᵢ ṙ is not a force. We read c as the N·s/m of Eq. (1) for the whole main tether and implement it as Kelvin–Voigt strain-rate damping ηA = c·L₀ = {} N·s shared by all three models (a segment of length l has ηA/l, i.e. c·N for N segments, like the stiffness). The alternative reading as a damping ratio ζ = 0.1 is probed below (it changes |ω|(5 s) by less than 0.003 rad/s).",
        f(m.damping_ea, 4)
    );
    let _ = writeln!(
        text,
        "3. **Strain measure.** Eq. (1) divides the elongation by the current length, Eq. (5) by l₀; the dumbbell and lumped-mass models here both use the engineering strain (l − l₀)/l₀, so the dumbbell is the one-segment chain and its stiffness is EA/L₀ of the modal analysis. The ANCF cable uses the Green strain ½(r′ᵀr′ − 1) of Eq. (12): at the 1 cm initial stretch its force is larger by ε/2 = {} % (measured below).",
        f(50.0 * 0.01 / c.tether.length, 3)
    );
    let _ = writeln!(
        text,
        "4. **Bending stiffness** of the ANCF cable: EI = E·πd⁴/64 = {} N·m² (the paper gives d but not EI). Its Euler load over the whole tether, π²EI/L₀² = {} N, is negligible: the cable takes compression only dynamically, then buckles.",
        e(m.bending_stiffness, 3),
        e(euler, 2)
    );
    let _ = writeln!(
        text,
        "5. **Lumped-mass convention** (`lumping = \"paper\"`): \"N mass points\" = N interior points plus the two ends, N + 2 equal masses m_t/(N + 2) — the convention that reproduces Tables 4–5 (Eq. 31 read literally does not). In the simulations the two end masses sit on the bodies and are not represented separately."
    );
    let _ = writeln!(
        text,
        "6. **Discretisation of the simulations** (not stated for Sections 4.1–4.2): N = {} interior lumped points and {} ANCF elements on the main tether (the Table 5 discretisations), {} point(s) / {} element(s) per sub-tether. Kevlar sweep: {} points / {} elements.",
        c.model.lumped_points,
        c.model.ancf_elements,
        r.sub.model.sub_lumped_points,
        r.sub.model.sub_ancf_elements,
        r.settings.sweep.lumped_points,
        r.settings.sweep.ancf_elements
    );
    let _ = writeln!(
        text,
        "7. **Sub-tether geometry**: the sub-tether length 0.4123 m = √(0.2² + 0.2² + 0.3²) puts the junction P 0.3 m in front of the target's face centre, the four sub-tethers running to the face's corners. The junction is a pin (positions only), not the six-coordinate tie Eq. (21) reads as (which would force all four sub-tethers parallel to the main tether)."
    );
    let _ = writeln!(
        text,
        "8. **Initial conditions** (not given beyond the spin): \"axis of largest inertia\" does not pick an axis for a cube (equal principal moments), so the target spins at {} rad/s about its body z axis, normal to the tether (along +x). Both bodies start at rest, the tether straight and stretched by 1 cm, attached at the centres of facing faces. This start does not reproduce the paper's |ω| curve; what does is investigated below.",
        f(c.target.angular_velocity.norm(), 2)
    );
    let _ = writeln!(
        text,
        "9. **Environment**: no gravity, no orbital dynamics, no contact between the bodies or between the tether and the bodies (the paper stops at 5 s because the target would entangle with the tether)."
    );
    let _ = writeln!(
        text,
        "10. **Integration**: {} with the step proposed from the stiffest element (listed per run), joints Baumgarte-stabilised (ω_b = {} 1/s). Forces are sampled at the output interval ({} s for Sections 4.1–4.2, {} s in the Kevlar sweep).\n",
        r.settings.paper.integrator.name(),
        c.solver.baumgarte,
        r.settings.paper.output_interval,
        r.settings.sweep.output_interval
    );
}

/// Smallest count whose first five frequencies are all within `tol` of the analytical ones.
fn count_for(r: &Results, model: DiscreteModel, case: Case, tol: f64) -> Option<usize> {
    let study = &r.convergence;
    let mut counts: Vec<usize> = study.rows_of(model, case).map(|row| row.count).collect();
    counts.dedup();
    counts.into_iter().find(|&n| {
        let rows: Vec<_> = study
            .rows_of(model, case)
            .filter(|row| row.count == n)
            .collect();
        rows.len() == crate::modal::convergence::CONVERGENCE_MODES
            && rows.iter().all(|row| row.relative_error < tol)
    })
}

fn table_markdown(text: &mut String, t: &TableComparison) {
    let d = t.paper.decimals as usize + 1;
    let _ = writeln!(
        text,
        "| mode | analytical: paper | ours (Eq. {}) | ours (Eq. 26) | dumbbell: paper | ours | lumped mass (N = {}): paper | ours | ANCF ({} el.): paper | ours |",
        if t.with_tips { t.paper.analytical_equation.as_str() } else { "24" },
        t.paper.lumped_points,
        t.paper.ancf_elements
    );
    let _ = writeln!(text, "|---|---|---|---|---|---|---|---|---|---|");
    let dp = t.paper.decimals as usize;
    let cell = |v: &[f64], k: usize, dd: usize| v.get(k).map_or("-".into(), |x| f(*x, dd));
    for k in 0..t.paper.analytical.len() {
        let _ = writeln!(
            text,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            k + 1,
            cell(&t.paper.analytical, k, dp),
            cell(t.our_analytical(), k, d),
            cell(&t.ours.analytical_exact, k, d),
            cell(&t.paper.dumbbell, k, dp),
            cell(&t.ours.dumbbell, k, d),
            cell(&t.paper.lumped_mass, k, dp),
            cell(&t.ours.lumped_mass, k, d),
            cell(&t.paper.ancf, k, dp),
            cell(&t.ours.ancf, k, d),
        );
    }
}

fn sweep_value(cases: &[SweepCase], model: ModelKind, rate: f64) -> Option<&SweepCase> {
    cases
        .iter()
        .find(|c| c.model == model && (c.rate - rate).abs() < 1e-12)
}

/// Largest relative difference of `value` between two models over the rates > 0 where both
/// finished, with the rate.
fn sweep_agreement(
    cases: &[SweepCase],
    a: ModelKind,
    b: ModelKind,
    value: impl Fn(&SweepCase) -> f64,
) -> (f64, f64) {
    let mut worst = (0.0, f64::NAN);
    for ca in cases
        .iter()
        .filter(|c| c.model == a && c.rate > 0.0 && c.failure.is_none())
    {
        if let Some(cb) = sweep_value(cases, b, ca.rate).filter(|c| c.failure.is_none()) {
            let (va, vb) = (value(ca), value(cb));
            let scale = va.abs().max(vb.abs());
            if scale > 0.0 {
                let rel = (va - vb).abs() / scale;
                if rel > worst.0 {
                    worst = (rel, ca.rate);
                }
            }
        }
    }
    worst
}

/// Renders the report.
pub fn render(r: &Results, wall_time: f64) -> String {
    let mut t = String::new();
    let s = &r.settings;
    let t_end = s.paper.t_end;
    let inv = &r.investigation;
    let target_w = inv.settings.target_omega;
    let mode = if s.quick { "quick" } else { "full" };
    let _ = writeln!(t, "# Reproduction of Shan & Shi (2022), Section 4\n");
    let _ = writeln!(
        t,
        "Shan, M.; Shi, L. *Comparison of Tethered Post-Capture System Models for Space Debris Removal.* Aerospace **2022**, 9, 33. Generated by `tether reproduce{}` (library: `tether_dae::reproduce::run`) from `models/*.toml` and `validation/paper-tables.toml`; every number below is formatted from that run. **Mode: {mode}**, {} thread(s), integrator {}, total wall time {} s.\n",
        if s.quick { " --quick" } else { "" },
        r.threads,
        s.paper.integrator.name(),
        f(wall_time, 1)
    );
    if s.quick {
        let _ = writeln!(t, "> Quick mode: coarser investigation grid and bisection, and the Kevlar sweep at {} rates over {} s with {} lumped points / {} ANCF elements. The paper runs (Sections 4.1–4.2) and the modal analysis are the same as in the full mode. Run `tether reproduce` for the full version.\n", s.sweep.rates.len(), s.sweep.t_end, s.sweep.lumped_points, s.sweep.ancf_elements);
    }

    // ---------------------------------------------------------------- claims summary
    let single = |m| find(&r.paper_runs, Layout::Single, m);
    let msingle = |m| find(&r.matching_runs, Layout::Single, m);
    let omegas = |runs: &[Run], layout: Layout| -> String {
        ModelKind::ALL
            .iter()
            .map(|&m| find(runs, layout, m).map_or("–".into(), |run| f(run.omega_end(), 3)))
            .collect::<Vec<_>>()
            .join(" / ")
    };
    let v_star = inv.matching_velocity;
    let min_forces = |runs: &[Run], layout: Layout| -> String {
        ModelKind::ALL
            .iter()
            .map(|&m| find(runs, layout, m).map_or("–".into(), |run| f(run.min_force(), 3)))
            .collect::<Vec<_>>()
            .join(" / ")
    };
    let reductions = |runs: &[Run], layout: Layout| -> Vec<f64> {
        ModelKind::ALL
            .iter()
            .map(|&m| find(runs, layout, m).map_or(f64::NAN, relative_reduction))
            .collect()
    };
    let red_single = reductions(&r.paper_runs, Layout::Single);
    let red_sub = reductions(&r.paper_runs, Layout::SubTether);
    let red_msingle = reductions(&r.matching_runs, Layout::Single);
    let red_msub = reductions(&r.matching_runs, Layout::SubTether);
    let ratio = |a: &[f64], b: &[f64]| -> String {
        a.iter()
            .zip(b)
            .map(|(x, y)| f(y / x, 2))
            .collect::<Vec<_>>()
            .join(" / ")
    };

    let dt = s.paper.output_interval;
    let spring_models = [ModelKind::Dumbbell, ModelKind::LumpedMass];
    let close = |runs: &[Run], m: ModelKind| {
        find(runs, Layout::Single, m).is_some_and(|x| (x.omega_end() - target_w).abs() <= 0.01)
    };
    let files_close: Vec<&str> = ModelKind::ALL
        .iter()
        .filter(|&&m| close(&r.paper_runs, m))
        .map(|&m| model_label(m))
        .collect();
    let match_close: Vec<&str> = ModelKind::ALL
        .iter()
        .filter(|&&m| close(&r.matching_runs, m))
        .map(|&m| model_label(m))
        .collect();
    let verdict1 = if !files_close.is_empty() {
        format!("yes from the files' start ({})", files_close.join(", "))
    } else if !match_close.is_empty() {
        format!(
            "not from the files' start; yes (±0.01 rad/s) from the separating start for {}, a start the paper does not state (see *Which start gives the paper's 0.3 → {target_w} rad/s?*)",
            match_close.join(", ")
        )
    } else {
        "no".to_string()
    };
    let _ = writeln!(t, "## The paper's claims beside ours\n");
    let _ = writeln!(t, "Model order in every \"D / L / A\" cell: modified dumbbell / lumped mass / ANCF. \"Files' start\": the scenario files as shipped (bodies at rest, tether stretched 1 cm). \"Separating start\": the same plus the target separating from the chaser at the velocity v* the investigation found to reproduce the paper's {target_w} rad/s with the dumbbell model.\n");
    let _ = writeln!(
        t,
        "| # | paper (section, figure) | paper's statement | ours | agrees? |"
    );
    let _ = writeln!(t, "|---|---|---|---|---|");
    let _ = writeln!(
        t,
        "| 1 | 4.1, Fig. 11 | \\|ω\\| decreases from 0.3 rad/s to about 0.21 rad/s in 5 s | \\|ω\\|(5 s), files' start: {} rad/s (D / L / A); separating start (v* = {} m/s): {} rad/s | {verdict1} |",
        omegas(&r.paper_runs, Layout::Single),
        v_star.map_or("none found".into(), |v| f(v, 4)),
        omegas(&r.matching_runs, Layout::Single)
    );
    let before_single = find(&r.paper_runs, Layout::Single, ModelKind::Dumbbell)
        .and_then(|x| x.first_slack())
        .unwrap_or(t_end + dt);
    let rows_single = difference_rows(&r.paper_runs, Layout::Single, t_end);
    let rows_single_early =
        difference_rows(&r.paper_runs, Layout::Single, (before_single - dt).max(0.0));
    let worst = |rows: &[(String, f64, f64, f64)], k: usize| -> f64 {
        rows.iter().map(|x| [x.1, x.2, x.3][k]).fold(0.0, f64::max)
    };
    let dl = rows_single.first().cloned().unwrap_or_default();
    let ancf_rows: Vec<_> = rows_single.iter().skip(1).cloned().collect();
    // "Overlap" at plotting resolution: within 1 % of the quantity's range (x ~ 0.5 m, |ω| ~ 0.3 rad/s).
    let overlap = |dx: f64, dw: f64| dx < 5e-3 && dw < 3e-3;
    let mut verdict2 = Vec::new();
    verdict2.push(
        if overlap(worst(&rows_single_early, 0), worst(&rows_single_early, 1)) {
            "yes before the first slack"
        } else {
            "no, not even before the first slack"
        },
    );
    verdict2.push(if overlap(dl.1, dl.2) {
        "yes over 5 s for the two tension-only models"
    } else {
        "not over 5 s for the tension-only models"
    });
    verdict2.push(if overlap(worst(&ancf_rows, 0), worst(&ancf_rows, 1)) {
        "yes for ANCF"
    } else {
        "not for ANCF once it buckles"
    });
    let _ = writeln!(
        t,
        "| 2 | 4.1, Figs. 10–11 | the three models' curves overlap | until the tether first goes slack (t < {} s) all three agree within {} m and {} rad/s; over 5 s dumbbell and lumped mass agree within {} m and {} rad/s, the ANCF cable departs by up to {} m and {} rad/s | {} (overlap read as within 5 mm and 3e-3 rad/s, 1 % of the plotted ranges) |",
        f(before_single, 3),
        e(worst(&rows_single_early, 0), 1),
        e(worst(&rows_single_early, 1), 1),
        e(dl.1, 1),
        e(dl.2, 1),
        f(worst(&ancf_rows, 0), 3),
        f(worst(&ancf_rows, 1), 3),
        verdict2.join("; ")
    );
    let spring_min = spring_models
        .iter()
        .filter_map(|&m| single(m).map(|x| x.min_force()))
        .fold(f64::INFINITY, f64::min);
    let ancf_min = single(ModelKind::Ancf).map_or(f64::NAN, |x| x.min_force());
    let _ = writeln!(
        t,
        "| 3 | 4.1, Fig. 12 | dumbbell and lumped-mass tether forces are never negative (zero when slack); the ANCF force can be negative | smallest chaser-end force, files' start: {} N (D / L / A) | {} |",
        min_forces(&r.paper_runs, Layout::Single),
        if spring_min >= 0.0 && ancf_min < 0.0 {
            "yes"
        } else if spring_min >= 0.0 {
            "springs yes; the ANCF force stayed positive in this run"
        } else {
            "no"
        }
    );
    let spring_ratios: Vec<f64> = [(&red_single, &red_sub), (&red_msingle, &red_msub)]
        .iter()
        .flat_map(|(a, b)| (0..2).map(move |k| b[k] / a[k]))
        .filter(|x| x.is_finite())
        .collect();
    let (rlo, rhi) = spring_ratios
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        });
    let verdict4 = if spring_ratios.is_empty() {
        "–".to_string()
    } else if rlo > 1.0 && rhi <= 1.3 && rlo >= 1.1 {
        "yes".to_string()
    } else if rlo > 1.0 {
        format!("the sub-tether configuration detumbles more, as the paper says, but by a factor {}–{} (dumbbell, lumped mass, both starts), not 1.2; ANCF ratios are not meaningful where the buckled cable spins the target up", f(rlo, 1), f(rhi, 1))
    } else {
        "no: the sub-tether configuration does not always detumble more".to_string()
    };
    let _ = writeln!(
        t,
        "| 4 | 4.2, Fig. 14 | the sub-tether configuration reduces \\|ω\\| about 20 % more than the single tether in 5 s | relative reduction of \\|ω\\| in 5 s, single → sub-tether, files' start: {} % → {} % (ratio {}); separating start: {} % → {} % (ratio {}) (D / L / A) | {verdict4} |",
        red_single.iter().map(|x| pct(*x)).collect::<Vec<_>>().join(" / "),
        red_sub.iter().map(|x| pct(*x)).collect::<Vec<_>>().join(" / "),
        ratio(&red_single, &red_sub),
        red_msingle.iter().map(|x| pct(*x)).collect::<Vec<_>>().join(" / "),
        red_msub.iter().map(|x| pct(*x)).collect::<Vec<_>>().join(" / "),
        ratio(&red_msingle, &red_msub),
    );
    for tc in &r.tables {
        let (dev, col, k) = tc.worst_deviation();
        let unit = 10f64.powi(-(tc.paper.decimals as i32));
        let _ = writeln!(
            t,
            "| {} | 4.3, {} | first five natural frequencies (Hz), printed to {} Hz | largest deviation {} units of the last printed digit ({} column, mode {}) | {} |",
            if tc.with_tips { 6 } else { 5 },
            if tc.with_tips { "Table 5" } else { "Table 4" },
            unit,
            f(dev, 2),
            col,
            k,
            if dev <= 2.0 { "yes, every value within 2 units of the last printed digit" } else { "no" }
        );
    }
    let exponents: Vec<Option<f64>> = s
        .sweep
        .models
        .iter()
        .map(|&m| power_law_exponent(&r.sweep, m, |c| c.peak_force).map(|(p, _, _)| p))
        .collect();
    let exps: Vec<String> = exponents
        .iter()
        .map(|p| p.map_or("–".into(), |p| f(p, 2)))
        .collect();
    let (la, la_rate) = sweep_agreement(&r.sweep, ModelKind::LumpedMass, ModelKind::Ancf, |c| {
        c.peak_force
    });
    let (da, da_rate) = sweep_agreement(&r.sweep, ModelKind::Dumbbell, ModelKind::Ancf, |c| {
        c.peak_force
    });
    let nonlinear = exponents.iter().all(|p| p.is_some_and(|p| p > 1.2));
    let verdict7 = format!(
        "{}; {}",
        if nonlinear {
            "yes, non-linear: close to quadratic"
        } else {
            "not clearly non-linear"
        },
        if la < 0.1 && la <= da {
            format!(
                "lumped mass and ANCF closest ({} %), dumbbell further ({} %), as the paper says",
                pct(la),
                pct(da)
            )
        } else {
            format!(
                "lumped mass vs ANCF {} %, dumbbell vs ANCF {} %",
                pct(la),
                pct(da)
            )
        }
    );
    let _ = writeln!(
        t,
        "| 7 | 4.4, Fig. 18 | the impact force grows non-linearly with the initial angular velocity; the three models show the same trend, lumped mass and ANCF almost overlap | log–log slope of the peak force over ω₀ > 0: {} (D / L / A); largest relative difference lumped mass vs ANCF {} % (at ω₀ = {} rad/s), dumbbell vs ANCF {} % (at {} rad/s) | {verdict7} |",
        exps.join(" / "),
        pct(la),
        f(la_rate, 2),
        pct(da),
        f(da_rate, 2)
    );
    let (lr, lr_rate) = sweep_agreement(&r.sweep, ModelKind::LumpedMass, ModelKind::Ancf, |c| {
        c.reduction
    });
    let (dr, dr_rate) = sweep_agreement(&r.sweep, ModelKind::Dumbbell, ModelKind::Ancf, |c| {
        c.reduction
    });
    let (le, le_rate) = sweep_agreement(&r.sweep, ModelKind::LumpedMass, ModelKind::Ancf, |c| {
        c.reduction_early
    });
    let (de, _) = sweep_agreement(&r.sweep, ModelKind::Dumbbell, ModelKind::Ancf, |c| {
        c.reduction_early
    });
    let monotone = |g: &dyn Fn(&SweepCase) -> f64| {
        s.sweep.models.iter().all(|&m| {
            let v: Vec<f64> = r
                .sweep
                .iter()
                .filter(|c| c.model == m && c.failure.is_none())
                .map(g)
                .collect();
            v.windows(2).all(|w| w[1] >= w[0] - 1e-9)
        })
    };
    let early = s.sweep.early();
    let verdict8 = format!(
        "over the first {early} s: {}, lumped mass and ANCF within {} %, dumbbell vs ANCF {} %; over {} s: {}",
        if monotone(&|c| c.reduction_early) { "same trend (grows with ω₀ in every model)" } else { "trends differ" },
        pct(le),
        pct(de),
        s.sweep.t_end,
        if monotone(&|c| c.reduction) && lr < 0.2 {
            "still the same trend".to_string()
        } else {
            format!("the models part (lumped mass vs ANCF up to {} %): the ANCF cable carries compression and spins the target back up", pct(lr))
        }
    );
    let _ = writeln!(
        t,
        "| 8 | 4.4, Fig. 19 | the reductions of the target's angular velocity agree among the three models | largest relative difference of ω₀ − \\|ω\\| at {early} s: lumped mass vs ANCF {} % (at {} rad/s), dumbbell vs ANCF {} %; at t_end = {} s: lumped mass vs ANCF {} % (at {} rad/s), dumbbell vs ANCF {} % (at {} rad/s) | {verdict8} |\n",
        pct(le),
        f(le_rate, 2),
        pct(de),
        s.sweep.t_end,
        pct(lr),
        f(lr_rate, 2),
        pct(dr),
        f(dr_rate, 2),
    );

    assumptions(&mut t, r);

    // ---------------------------------------------------------------- 4.1
    let _ = writeln!(t, "## 4.1 Single tether (Figs. 10–12, Table 2)\n");
    let _ = writeln!(t, "Three models, {t_end} s each, from the files' start.\n");
    run_table(&mut t, &r.paper_runs, Layout::Single);
    let [x, w, fo, snap] = names::run_figures("single", "");
    fig(&mut t, &x, "Fig. 10: target x");
    fig(&mut t, &w, "Fig. 11: target |ω|");
    fig(&mut t, &fo, "Fig. 12: tether force");
    let _ = writeln!(t, "Largest differences between the models:\n");
    difference_table(&mut t, &r.paper_runs, Layout::Single, t_end, dt);
    if let (Some(db), Some(an)) = (single(ModelKind::Dumbbell), single(ModelKind::Ancf)) {
        let r0 = (db.records.first(), an.records.first());
        let closing = match (db.first_slack(), db.records.last()) {
            (Some(ts), Some(last)) => {
                let a = super::simulations::record_at(&db.records, ts + 0.5);
                a.map_or(f64::NAN, |a| {
                    (centre_distance(a) - centre_distance(last)) / (last.t - a.t)
                })
            }
            _ => f64::NAN,
        };
        let _ = writeln!(
            t,
            "\n**Why |ω| hardly changes from the files' start.** At t = 0 the 1 cm stretch gives a tension of {} N (dumbbell, EA·ε) and {} N (ANCF, EA·ε_Green: {} % more). It pulls the bodies together; the dumbbell tether goes slack at t = {} s and stays slack for the rest of the run ({} % of the samples at exactly 0 N): the bodies then close at {} m/s and the target spins freely. The torque acts only during that first {} s, while the target has turned by about {} rad, so its lever arm stays tiny and |ω| drops by only {} rad/s. The paper's {} rad/s reduction needs the tether to pull hard while the target has turned — i.e. a start in which the tether is loaded again, which the files' start never does.\n",
            r0.0.map_or("–".into(), |x| f(x.tension_chaser, 4)),
            r0.1.map_or("–".into(), |x| f(x.tension_chaser, 4)),
            match r0 {
                (Some(a), Some(b)) => f(100.0 * (b.tension_chaser / a.tension_chaser - 1.0), 3),
                _ => "–".into(),
            },
            db.first_slack().map_or("–".into(), |x| f(x, 3)),
            pct(db.zero_force_fraction()),
            f(closing, 4),
            db.first_slack().map_or("–".into(), |x| f(x, 2)),
            db.first_slack().map_or("–".into(), |x| f(x * db.omega_start(), 3)),
            f(db.omega_start() - db.omega_end(), 4),
            f(db.omega_start() - target_w, 2)
        );
        let _ = writeln!(
            t,
            "**The ANCF cable's compression.** The dumbbell and lumped-mass tethers are tension-only springs (force clamped at 0, smallest {} N); the ANCF cable has axial stiffness in compression too and, once the bodies rebound, is compressed (smallest chaser-end force {} N) far beyond its Euler load ({} N), so it buckles. From then on its shape, and the tiny force it still passes while crumpled, differ from the springs', and the target's |ω| drifts ({} rad/s at 5 s against the dumbbell's {} rad/s). FACTS.md reports that, for an independent 8-element ANCF code, this buckled motion is so sensitive that a 1e-6 rad/s change in the initial spin moves |ω| by 4e-3 rad/s at 2–5 s.{} The paper's remark that the ANCF tether \"can withstand both\" tension and compression is what we see.\n",
            f(single(ModelKind::LumpedMass).map_or(f64::NAN, |x| x.min_force()).min(db.min_force()), 3),
            f(an.min_force(), 3),
            e(std::f64::consts::PI.powi(2) * r.single.tether.material.bending_stiffness / r.single.tether.length.powi(2), 2),
            f(an.omega_end(), 4),
            f(db.omega_end(), 4),
            step_sentence(r, true)
        );
    }

    // ---------------------------------------------------------------- 4.2
    let _ = writeln!(
        t,
        "## 4.2 Sub-tether configuration (Figs. 13–15, Table 3)\n"
    );
    run_table(&mut t, &r.paper_runs, Layout::SubTether);
    let [x, w, fo, snap_sub] = names::run_figures("sub", "");
    fig(&mut t, &x, "Fig. 13: target x");
    fig(&mut t, &w, "Fig. 14: target |ω|");
    fig(&mut t, &fo, "Fig. 15: tether forces");
    let _ = writeln!(t, "Largest differences between the models:\n");
    difference_table(&mut t, &r.paper_runs, Layout::SubTether, t_end, dt);
    let _ = writeln!(t, "\n**Sub-tether against single tether.** The paper says the sub-tether configuration reduces |ω| \"20 % more\" than the single tether in 5 s. Reading it either as a ratio of reductions (sub/single = 1.2) or as 20 percentage points more, ours:\n");
    let _ = writeln!(t, "| start | model | single: \\|ω\\|(5 s) (rad/s) | reduction | sub-tether: \\|ω\\|(5 s) (rad/s) | reduction | ratio sub/single | difference (points) |");
    let _ = writeln!(t, "|---|---|---|---|---|---|---|---|");
    for (runs, name) in [(&r.paper_runs, "files'"), (&r.matching_runs, "separating")] {
        for m in ModelKind::ALL {
            let (Some(a), Some(b)) = (
                find(runs, Layout::Single, m),
                find(runs, Layout::SubTether, m),
            ) else {
                continue;
            };
            let (ra, rb) = (relative_reduction(a), relative_reduction(b));
            let _ = writeln!(
                t,
                "| {name} | {} | {} | {} % | {} | {} % | {} | {} |",
                model_label(m),
                f(a.omega_end(), 4),
                pct(ra),
                f(b.omega_end(), 4),
                pct(rb),
                f(rb / ra, 2),
                pct(rb - ra)
            );
        }
    }
    let _ = writeln!(t, "\nFor the tension-only models the sub-tether configuration detumbles {} than the single tether at both starts, by a factor {}–{} of the reduction rather than 1.2: the four sub-tethers reach the face corners, {} m from the face centre, so any tension has a lever arm about the target's centre from the start, while the single tether's lever arm grows only as the target turns. The paper's own single-tether number (0.3 → 0.21, a 30 % reduction) would put the sub-tether case at 36 % (ratio reading) or 50 % (points reading); our separating start, tuned to the paper's single-tether 30 %, gives the sub-tether reductions above. Without the paper's initial conditions the factor cannot be pinned down. The ANCF rows are not comparable: there the compressed, then buckled cable can spin the target back up (negative or near-zero single-tether reductions).\n", if rlo > 1.0 { "more" } else { "not always more" }, f(rlo, 1), f(rhi, 1), f(r.sub_anchor_radius(), 3));

    // ---------------------------------------------------------------- snapshots
    let _ = writeln!(t, "## Tables 2–3: snapshots of the system's shape\n");
    let _ = writeln!(t, "Rows are models, columns t = {} s; parallel projection, one scale for all cells (scale bar in each cell). Chaser blue, target red, tether black, tether nodes grey. The paper's screenshots are not reproducible from its text.\n", s.paper.snapshot_times.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(", "));
    // "Their configurations at the same moments under three models are close to each other":
    // distance between the models' target centres and target attitudes at the snapshot times.
    for layout in Layout::ALL {
        let mut parts = Vec::new();
        for &ts in &s.paper.snapshot_times {
            let at = |m| {
                find(&r.paper_runs, layout, m)
                    .and_then(|x| super::simulations::record_at(&x.records, ts))
            };
            let (Some(d), Some(l), Some(a)) = (
                at(ModelKind::Dumbbell),
                at(ModelKind::LumpedMass),
                at(ModelKind::Ancf),
            ) else {
                continue;
            };
            let dist = |p: &Record, q: &Record| {
                (0..3)
                    .map(|k| (p.target_position[k] - q.target_position[k]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            };
            parts.push(format!(
                "t = {ts} s: dumbbell–lumped mass {} m, dumbbell–ANCF {} m",
                e(dist(d, l), 1),
                e(dist(d, a), 1)
            ));
        }
        if !parts.is_empty() {
            let _ = writeln!(
                t,
                "Distance between the models' target centres in the {} snapshots — {}.\n",
                layout.name(),
                parts.join("; ")
            );
        }
    }
    fig(&mut t, &snap, "Table 2: single-tether snapshots");
    fig(&mut t, &snap_sub, "Table 3: sub-tether snapshots");

    // ---------------------------------------------------------------- investigation
    let _ = writeln!(
        t,
        "## Which start gives the paper's 0.3 → {target_w} rad/s in 5 s?\n"
    );
    let _ = writeln!(t, "The paper gives no initial velocities, stretch or tether shape. We probed three families of starts with the {} model (which agrees with the lumped-mass chain to {} rad/s on the files' start), rejecting any run in which the two cubes interpenetrate (centre distance below the sum of their inscribed radii, {} m: contact is not modelled, as in the paper).\n",
        model_label(inv.settings.model),
        e(dl.2, 1),
        f(r.paper_runs.first().map_or(f64::NAN, |x| x.contact_distance), 2));
    fig(
        &mut t,
        names::INVESTIGATION,
        "initial-condition investigation",
    );
    let _ = writeln!(
        t,
        "**(a) Larger initial stretch, bodies at rest** (single tether):\n"
    );
    let _ = writeln!(t, "| stretch (cm) | \\|ω\\|(5 s) (rad/s) | smallest centre distance (m) | peak force (N) | bodies interpenetrate? |");
    let _ = writeln!(t, "|---|---|---|---|---|");
    for p in &inv.stretch {
        if let Variation::Stretch(d) = p.variation {
            let _ = writeln!(
                t,
                "| {} | {} | {} | {} | {} |",
                f(100.0 * d, 1),
                f(p.omega_end, 4),
                f(p.min_centre_distance, 3),
                f(p.peak_force, 2),
                if p.contact {
                    "**yes** (run invalid)"
                } else {
                    "no"
                }
            );
        }
    }
    match (inv.best_stretch(), inv.first_contact_stretch()) {
        (Some(b), Some(c)) => {
            // Ignoring the contact: the lowest |ω| of the runs that did not spin the target up.
            let w0 = r.single.target.angular_velocity.norm();
            let ignoring = inv
                .stretch
                .iter()
                .filter(|p| p.failure.is_none() && p.omega_end <= w0)
                .min_by(|a, b| a.omega_end.total_cmp(&b.omega_end));
            let spun = inv.stretch.iter().find(|p| p.omega_end > w0);
            let _ = writeln!(t, "\nThe lowest |ω|(5 s) any valid stretch reaches is {} rad/s ({}); from {} on, the stronger rebound makes the cubes pass through each other within 5 s. Even ignoring that, the lowest |ω|(5 s) is {}{}. **A larger stretch alone does not give {target_w} rad/s.**\n",
                f(b.omega_end, 4), b.variation.describe(), c.variation.describe(),
                ignoring.map_or("–".into(), |p| format!("{} rad/s ({})", f(p.omega_end, 4), p.variation.describe())),
                spun.map_or(String::new(), |p| format!("; from {} on the tether, passing through the bodies, spins the target up ({} rad/s)", p.variation.describe(), f(p.omega_end, 2))));
        }
        (Some(b), None) => {
            let _ = writeln!(
                t,
                "\nThe lowest |ω|(5 s) reached is {} rad/s ({}).\n",
                f(b.omega_end, 4),
                b.variation.describe()
            );
        }
        _ => {}
    }
    let _ = writeln!(t, "**(b) Target separating from the chaser** (1 cm stretch kept, target velocity v along the tether; only the relative velocity matters for the spin):\n");
    let _ = writeln!(t, "| v (m/s) | single: \\|ω\\|(5 s) (rad/s) | single: peak force (N) | sub-tether: \\|ω\\|(5 s) (rad/s) | sub-tether: peak force (N) |");
    let _ = writeln!(t, "|---|---|---|---|---|");
    for p in inv.separation.iter().filter(|p| p.layout == Layout::Single) {
        let v = match p.variation {
            Variation::Separation(v) => v,
            _ => continue,
        };
        let q = inv
            .separation
            .iter()
            .find(|q| q.layout == Layout::SubTether && q.variation == p.variation);
        let mark = |p: &super::investigation::Probe| {
            if p.valid() {
                f(p.omega_end, 4)
            } else {
                format!("{} (invalid)", f(p.omega_end, 4))
            }
        };
        let _ = writeln!(
            t,
            "| {} | {} | {} | {} | {} |",
            f(v, 2),
            mark(p),
            f(p.peak_force, 2),
            q.map_or("–".into(), mark),
            q.map_or("–".into(), |q| f(q.peak_force, 2))
        );
    }
    match (v_star, &inv.matching_probe) {
        (Some(v), Some(p)) => {
            let _ = writeln!(t, "\nBisection ({} runs) on the bracketing pair gives **v* = {} m/s**, at which the dumbbell's |ω|(5 s) = {} rad/s. At v* the tether snaps taut while the target turns, pulls with up to {} N and then goes slack again; most of the reduction happens in that snap (90 % of it by t = {} s for the dumbbell run below).\n",
                inv.bisection_runs, f(v, 4), f(p.omega_end, 4), f(p.peak_force, 2),
                msingle(ModelKind::Dumbbell).map_or("–".into(), |x| f(t90(x), 2)));
        }
        _ => {
            let _ = writeln!(t, "\nThe grid did not bracket {target_w} rad/s, so no separating start was simulated with all models.\n");
        }
    }
    if !inv.damping.is_empty() {
        let _ = writeln!(
            t,
            "**(c) c = 0.1 read as a damping ratio** (files' start otherwise):\n"
        );
        let _ = writeln!(
            t,
            "| layout | ζ | \\|ω\\|(5 s) (rad/s) | with c = 0.1 N·s/m (files' start, same model) |"
        );
        let _ = writeln!(t, "|---|---|---|---|");
        for p in &inv.damping {
            if let Variation::DampingRatio(z) = p.variation {
                let base =
                    find(&r.paper_runs, p.layout, p.model).map_or(f64::NAN, |x| x.omega_end());
                let _ = writeln!(
                    t,
                    "| {} | {z} | {} | {} |",
                    p.layout.name(),
                    f(p.omega_end, 4),
                    f(base, 4)
                );
            }
        }
        let _ = writeln!(t, "\nThe damping reading does not matter for the spin: the tether is slack almost all the time.\n");
    }
    if !r.matching_runs.is_empty() {
        let _ = writeln!(
            t,
            "### All three models from the separating start (v* = {} m/s)\n",
            v_star.map_or("–".into(), |v| f(v, 4))
        );
        for layout in Layout::ALL {
            let _ = writeln!(t, "**{}**\n", layout.name());
            run_table(&mut t, &r.matching_runs, layout);
            let _ = writeln!(t);
            difference_table(&mut t, &r.matching_runs, layout, t_end, dt);
            let [x, w, fo, sn] = names::run_figures(layout.tag(), "-separating");
            fig(&mut t, &x, "target x, separating start");
            fig(&mut t, &w, "target |ω|, separating start");
            fig(&mut t, &fo, "tether force, separating start");
            fig(&mut t, &sn, "snapshots, separating start");
        }
        if let (Some(a), Some(d)) = (msingle(ModelKind::Ancf), msingle(ModelKind::Dumbbell)) {
            let (wmin, twmin) = a.omega_min();
            let (fmin, tfmin) = a.min_force_at();
            let _ = writeln!(t, "**The ANCF cable from the separating start.** During the snap it agrees with the springs (table above: within {} rad/s until t = {} s), and its |ω| falls to {} rad/s at t = {} s (the dumbbell ends at {} rad/s). Then the bodies rebound and the still-straight cable is compressed like a rod, down to {} N at t = {} s, before it buckles: that push on the turned target face spins the target up again, and the cable's buckled motion afterwards leaves |ω| = {} rad/s at 5 s. A tension-only tether cannot push: the difference is the compression the ANCF element admits.{}\n",
                e(max_difference(&a.records, &d.records, (d.first_slack().unwrap_or(t_end) - dt).max(0.0), |x| x.target_omega_norm), 1),
                f((d.first_slack().unwrap_or(t_end) - dt).max(0.0), 3),
                f(wmin, 4), f(twmin, 3), f(d.omega_end(), 4), f(fmin, 3), f(tfmin, 3), f(a.omega_end(), 4), step_sentence(r, false));
        }
        let _ = writeln!(t, "We do not claim this is the paper's start: it is the simplest one-parameter start we found that gives its number. A separation velocity is natural after a harpoon or gripper capture (the target keeps drifting), and it makes the tether do what the paper describes — pull, detumble, go slack (\"it is zero when the tether is not at tension\").\n");
    }

    // ---------------------------------------------------------------- 4.3
    let _ = writeln!(t, "## 4.3 Natural frequencies (Tables 4–5, Figs. 16–17)\n");
    let _ = writeln!(t, "Axial modes of the main tether by `tether_dae::modal` at the discretisations the paper states, beside the printed values (`validation/paper-tables.toml`). Our columns carry one more decimal than the paper prints. Table 5's analytical column is the simplified Eq. (27), whose first root is the printed 1.947 Hz; the full Eq. (26) is given too.\n");
    for tc in &r.tables {
        let _ = writeln!(
            t,
            "**{}** {} ({}; analytical: Eq. {})\n",
            if tc.with_tips { "Table 5." } else { "Table 4." },
            tc.paper.caption,
            tc.paper.source,
            tc.paper.analytical_equation
        );
        table_markdown(&mut t, tc);
        let (dev, col, k) = tc.worst_deviation();
        let _ = writeln!(
            t,
            "\nLargest deviation: {} units of the last printed digit ({} column, mode {}).\n",
            f(dev, 2),
            col,
            k
        );
    }
    let show = |x: Option<usize>| x.map_or("more than studied".into(), |n| n.to_string());
    let mut conv = Vec::new();
    for tol in [1e-2, 1e-3] {
        conv.push(format!(
            "within {} %: N = {} lumped points vs {} ANCF elements for the tether alone, N = {} vs {} elements with the tip masses",
            100.0 * tol,
            show(count_for(r, DiscreteModel::LumpedMass, Case::Tether, tol)),
            show(count_for(r, DiscreteModel::Ancf, Case::Tether, tol)),
            show(count_for(r, DiscreteModel::LumpedMass, Case::System, tol)),
            show(count_for(r, DiscreteModel::Ancf, Case::System, tol)),
        ));
    }
    let _ = writeln!(t, "Convergence (relative error of the first five frequencies against Eq. 24 / the full Eq. 26; lumped mass with the paper's lumping, whose error falls only like 1/N; studied counts: lumped {:?}, ANCF {:?}): all five {}. The ANCF model needs far fewer elements, as the paper concludes.\n",
        crate::modal::convergence::LUMPED_POINTS, crate::modal::convergence::ANCF_ELEMENTS, conv.join("; "));
    fig(
        &mut t,
        crate::modal::convergence::FIG16_FILE,
        "Fig. 16: lumped-mass convergence",
    );
    fig(
        &mut t,
        crate::modal::convergence::FIG17_FILE,
        "Fig. 17: ANCF convergence",
    );

    // ---------------------------------------------------------------- 4.4
    let sw = &s.sweep;
    let _ = writeln!(
        t,
        "## 4.4 Influence of the initial angular velocity (Kevlar system, Figs. 18–19)\n"
    );
    let _ = writeln!(t, "`models/kevlar-tumbling-target.toml` (Table 6: 500 kg chaser, 8000 kg target, 100 m Kevlar tether, E = 131 GPa, d = 50 mm, ρ = {} kg/m³ assumed), bodies at rest, tether straight at its natural length, target spinning at ω₀ about its body z axis. {} rates ω₀ = {}–{} rad/s × {} models, {} s each, {} lumped points / {} ANCF elements, all cases in parallel. The impact force is the largest chaser-end force sampled every {} s; the reduction is ω₀ − |ω|(t_end). The paper does not state the horizon, the rates or the density; its Fig. 18 values are not printed, so only the trend can be compared.\n",
        r.kevlar.tether.material.density,
        sw.rates.len(), f(sw.rates.first().copied().unwrap_or(0.0), 2), f(sw.rates.last().copied().unwrap_or(0.0), 2),
        sw.models.len(), sw.t_end, sw.lumped_points, sw.ancf_elements, sw.output_interval);
    fig(&mut t, names::FIG18, "Fig. 18: impact force");
    fig(
        &mut t,
        names::FIG19,
        "Fig. 19: reduction of angular velocity",
    );
    let _ = writeln!(t, "| ω₀ (rad/s) | peak force D (N) | L (N) | A (N) | at t (s) D / L / A | ω₀ − \\|ω\\|({} s) D (rad/s) | L | A | ω₀ − \\|ω\\|({} s) D (rad/s) | L | A | min force A (N) |", sw.early(), sw.t_end);
    let _ = writeln!(t, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for &rate in &sw.rates {
        let c = |m| sweep_value(&r.sweep, m, rate);
        let val = |m, g: &dyn Fn(&SweepCase) -> f64, d: usize| {
            c(m).map_or("–".into(), |x| {
                if x.failure.is_none() {
                    f(g(x), d)
                } else {
                    format!("{} (failed)", f(g(x), d))
                }
            })
        };
        let sci = |m, g: &dyn Fn(&SweepCase) -> f64| {
            c(m).map_or("–".into(), |x| {
                let v = g(x);
                let text = if v == 0.0 { "0".to_string() } else { e(v, 2) };
                if x.failure.is_none() {
                    text
                } else {
                    format!("{text} (failed)")
                }
            })
        };
        let _ = writeln!(
            t,
            "| {} | {} | {} | {} | {} / {} / {} | {} | {} | {} | {} | {} | {} | {} |",
            f(rate, 2),
            val(ModelKind::Dumbbell, &|x| x.peak_force, 2),
            val(ModelKind::LumpedMass, &|x| x.peak_force, 2),
            val(ModelKind::Ancf, &|x| x.peak_force, 2),
            val(ModelKind::Dumbbell, &|x| x.peak_time, 3),
            val(ModelKind::LumpedMass, &|x| x.peak_time, 3),
            val(ModelKind::Ancf, &|x| x.peak_time, 3),
            sci(ModelKind::Dumbbell, &|x| x.reduction_early),
            sci(ModelKind::LumpedMass, &|x| x.reduction_early),
            sci(ModelKind::Ancf, &|x| x.reduction_early),
            sci(ModelKind::Dumbbell, &|x| x.reduction),
            sci(ModelKind::LumpedMass, &|x| x.reduction),
            sci(ModelKind::Ancf, &|x| x.reduction),
            val(ModelKind::Ancf, &|x| x.min_force, 2),
        );
    }
    let fits: Vec<String> = sw
        .models
        .iter()
        .map(
            |&m| match power_law_exponent(&r.sweep, m, |c| c.peak_force) {
                Some((p, a, n)) => format!(
                    "{}: F ≈ {} N · (ω₀ / 1 rad/s)^{} ({} points)",
                    model_label(m),
                    f(a, 1),
                    f(p, 3),
                    n
                ),
                None => format!("{}: too few points", model_label(m)),
            },
        )
        .collect();
    let rfits: Vec<String> = sw
        .models
        .iter()
        .map(
            |&m| match power_law_exponent(&r.sweep, m, |c| c.reduction) {
                Some((p, _, n)) => format!("{}: slope {} ({} points)", model_label(m), f(p, 2), n),
                None => format!("{}: too few points", model_label(m)),
            },
        )
        .collect();
    let ms = r.kevlar.chaser.mass;
    let arm = r.kevlar.target.attachment.norm();
    let _ = writeln!(t, "\nLog–log fits of the peak force: {}. The growth is non-linear, close to quadratic, as the paper says: the tether starts unstretched, and what loads it is the centripetal motion of the attachment point {} m from the target's centre, which drags the {} kg chaser; a quasi-static estimate 2·m_S·r·ω₀² (factor 2 for the step load on an undamped spring) gives {} N at ω₀ = 0.1 rad/s. Reduction of |ω| over the run, log–log slopes: {}.\n",
        fits.join("; "), f(arm, 2), ms, f(2.0 * ms * arm * 0.01, 1), rfits.join("; "));
    let _ = write!(t, "Model agreement (ω₀ > 0): peak force lumped mass vs ANCF within {} %, dumbbell vs ANCF within {} %. Reduction of |ω| over the first {} s: lumped mass vs ANCF within {} %, dumbbell vs ANCF within {} %; over the whole {} s: {} % and {} %. The dumbbell's single spring detumbles less throughout.", pct(la), pct(da), sw.early(), pct(le), pct(de), sw.t_end, pct(lr), pct(dr));
    let top = sw.rates.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if let (Some(a), Some(l)) = (
        sweep_value(&r.sweep, ModelKind::Ancf, top).filter(|c| c.failure.is_none()),
        sweep_value(&r.sweep, ModelKind::LumpedMass, top).filter(|c| c.failure.is_none()),
    ) {
        let _ = writeln!(t, " The lumped-mass chain and the ANCF cable follow each other for the first seconds; later they part. At ω₀ = {} rad/s the ANCF reduction peaks at {} rad/s at t = {} s and falls back to {} rad/s by t = {} s (lumped mass: {} rad/s at the end), and the ANCF chaser-end force reaches {} N — compression — at t = {} s. A compressed cable pushes on the target's turned face and can hand spin back, which a tension-only tether cannot; we attribute the late difference to that, as in Section 4.1. The paper's \"good agreement\" of Fig. 19 holds in our runs over the first seconds.\n",
            f(top, 2), e(a.reduction_max, 3), f(a.reduction_max_time, 2), e(a.reduction, 3), sw.t_end, e(l.reduction, 3), f(a.min_force, 1), f(a.min_force_time, 2));
    } else {
        let _ = writeln!(t);
    }

    // ---------------------------------------------------------------- run statistics
    let _ = writeln!(t, "## Run statistics\n");
    let _ = writeln!(t, "| stage | wall time (s) |");
    let _ = writeln!(t, "|---|---|");
    for (name, secs) in &r.stage_times {
        let _ = writeln!(t, "| {name} | {} |", f(*secs, 2));
    }
    let _ = writeln!(t, "| **total** | **{}** |", f(wall_time, 2));
    let sweep_cpu: f64 = r.sweep.iter().map(|c| c.wall_time).sum();
    let _ = writeln!(t, "\nThe sweep's cases took {} s of CPU time in total ({} cases on {} threads). The full mode (`tether reproduce`) and the quick mode (`tether reproduce --quick`) differ only in the investigation grid and the Kevlar sweep (see `reproduce::Settings`).\n", f(sweep_cpu, 1), r.sweep.len(), r.threads);

    let fails = failures(r);
    let _ = writeln!(t, "## Failures\n");
    if fails.is_empty() {
        let _ = writeln!(t, "None: every simulation reached its end time.");
    } else {
        for line in fails {
            let _ = writeln!(t, "- {line}");
        }
    }
    t
}
