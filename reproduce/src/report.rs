//! `REPORT.md`: every claim of the paper's Section 4 beside our number, every number
//! formatted from [`Results`].

use std::fmt::Write;

use super::frequencies::TableComparison;
use super::names;
use super::simulations::{max_difference, model_label, Layout, Run, Variation};
use super::sweep::{power_law_exponent, SweepCase, SweepStep, SNAP_STEPS_PER_TRANSIT};
use super::Results;
use tether_dae::config::ModelKind;
use tether_dae::modal::{Case, DiscreteModel};
use tether_dae::solve::Record;

/// Fewest significant digits a number keeps in the report.
const MIN_SIGNIFICANT: usize = 2;

/// A number with `d` decimals, "–" when not finite; a nonzero number that `d` decimals would
/// show with fewer than [`MIN_SIGNIFICANT`] significant digits (3e-4 with 3 decimals: "0.000")
/// goes to [`sig`] with that many instead.
fn f(x: f64, d: usize) -> String {
    if !x.is_finite() {
        "–".into()
    } else if x != 0.0 && x.abs() < 10f64.powi(MIN_SIGNIFICANT as i32 - 1 - d as i32) {
        sig(x, MIN_SIGNIFICANT)
    } else {
        format!("{x:.d$}")
    }
}

/// A number to `n` (≥ 1) significant digits, "–" when not finite: fixed notation from 1e-3
/// up to 1e6 (0.00031, 2.5, 41000), scientific outside (3.1e-5); 0 as "0".
fn sig(x: f64, n: usize) -> String {
    if !x.is_finite() {
        return "–".into();
    }
    if x == 0.0 {
        return "0".into();
    }
    let n = n.max(1);
    // The exponent after rounding to n digits (9.99e-4 to 2 digits is 1.0e-3).
    let rounded: f64 = format!("{x:.prec$e}", prec = n - 1).parse().unwrap_or(x);
    let exponent = rounded.abs().log10().floor() as i32;
    if (-3..6).contains(&exponent) {
        let decimals = (n as i32 - 1 - exponent).max(0) as usize;
        format!("{rounded:.decimals$}")
    } else {
        format!("{x:.prec$e}", prec = n - 1)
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

/// "About 0.21 rad/s" read as within this of the paper's value, rad/s.
const CLOSE_OMEGA: f64 = 0.01;

/// Two models "agree" in the Kevlar sweep when their values differ by less than this,
/// relative to the larger (10 %: the paper's Figs. 18–19 are log-free line plots read by eye).
const SWEEP_AGREE: f64 = 0.1;

/// A reduction of |ω| "falls back" when it ends more than this fraction below its maximum
/// over the run (the target spun up again after its slowest moment).
const FALL_BACK: f64 = 0.1;

/// What the strain law of the ANCF cable measures as, from the chaser-end forces at t = 0 of
/// the ANCF and dumbbell runs on the same 1 cm stretch: the Green strain ½(r′ᵀr′ − 1) makes
/// the ANCF force larger by ε/2 (to first order), an engineering strain |r′| − 1 by nothing.
/// `excess` is F_ANCF/F_dumbbell − 1, `half_strain` ε/2.
fn strain_law(excess: f64, half_strain: f64) -> &'static str {
    if !(excess.is_finite() && half_strain > 0.0) {
        "not measured"
    } else if (excess - half_strain).abs() <= 0.1 * half_strain {
        "as the Green strain ½(r′ᵀr′ − 1) of Eq. (12) gives"
    } else if excess.abs() <= 0.1 * half_strain {
        "as an engineering strain |r′| − 1 gives (the springs' measure)"
    } else {
        "as neither the Green strain (ε/2 more) nor an engineering strain (no difference) gives"
    }
}

fn fig(text: &mut String, file: &str, alt: &str) {
    let _ = writeln!(text, "\n![{alt}](figures/{file})\n");
}

/// One line per run or sweep case that stopped early.
pub fn failures(r: &Results) -> Vec<String> {
    let mut out = Vec::new();
    for run in r
        .paper_runs
        .iter()
        .chain(&r.matching_runs)
        .chain(&r.paper_cable_runs)
    {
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
        (true, true) => "the ANCF run is converged in the step over the whole run at plotting resolution (1e-3 rad/s in |ω|)",
        (true, false) => "the first part is converged at plotting resolution (1e-3 rad/s in |ω|), the rest is not: the trajectory there is one sample of a motion that halving the step changes, not a prediction",
        _ => "not even the first part is converged at plotting resolution (1e-3 rad/s in |ω|)",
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

/// Largest |Δ|ω|(t_end)| between the damping-ratio probes and the same model's run from the
/// files' start, rad/s, with its layout.
fn damping_effect(r: &Results) -> Option<(f64, Layout)> {
    r.investigation
        .damping
        .iter()
        .filter_map(|p| {
            let base = find(&r.paper_runs, p.layout, p.model)?.omega_end();
            let d = (p.omega_end - base).abs();
            d.is_finite().then_some((d, p.layout))
        })
        .max_by(|a, b| a.0.total_cmp(&b.0))
}

/// F_ANCF(0)/F_dumbbell(0) − 1 of the single-tether runs from the files' start (the same 1 cm
/// stretch): the measured difference between the two strain laws.
fn initial_force_excess(r: &Results) -> f64 {
    let at0 = |m| {
        find(&r.paper_runs, Layout::Single, m)
            .and_then(|x| x.records.first())
            .map_or(f64::NAN, |x| x.tension_chaser)
    };
    at0(ModelKind::Ancf) / at0(ModelKind::Dumbbell) - 1.0
}

/// The initial engineering strain of the single-tether file's tether (its 1 cm stretch).
fn initial_strain(r: &Results) -> f64 {
    let (a, b) = super::simulations::main_tether_ends(&r.single);
    (b - a).norm() / r.single.tether.length - 1.0
}

/// Smallest chaser-end force of the ANCF runs (both starts, both layouts), N.
fn ancf_min_force(r: &Results) -> f64 {
    r.paper_runs
        .iter()
        .chain(&r.matching_runs)
        .filter(|x| x.model == ModelKind::Ancf)
        .map(Run::min_force)
        .fold(f64::INFINITY, f64::min)
}

fn assumptions(text: &mut String, r: &Results) {
    let c = &r.single;
    let m = &c.tether.material;
    let k = &r.kevlar;
    let euler = std::f64::consts::PI.powi(2) * m.bending_stiffness / c.tether.length.powi(2);
    let _ = writeln!(text, "## What the paper leaves open, and what we assumed\n");
    let _ = writeln!(text, "Every item below is a choice the paper does not state; the scenario files in `models/` carry them with comments.\n");
    let worst_table = r
        .tables
        .iter()
        .map(|t| t.worst_deviation().0)
        .fold(0.0, f64::max);
    let _ = writeln!(
        text,
        "1. **Tether density** (Table 1 omits it): ρ = {} kg/m³, with which Tables 4–5 come out within {} units of their last printed digit (claims 5–6; validation/NOTES.md, \"Tether density of the paper's tether\": the printed f₁ = 71.59 Hz alone brackets ρ to [429.29, 429.41] kg/m³). Kevlar (Table 6): ρ = {} kg/m³ (Kevlar 49), not given either.",
        m.density,
        f(worst_table, 2),
        k.tether.material.density
    );
    let damping = match damping_effect(r) {
        Some((d, layout)) => format!(
            " The alternative reading as a damping ratio is probed below: it changes |ω|(5 s) by up to {} rad/s ({}).",
            f(d, 4),
            layout.name()
        ),
        None => String::new(),
    };
    let _ = writeln!(
        text,
        "2. **Damping.** Table 1 lists c = 0.1 as dimensionless and Eq. (5)'s 2ζ√mᵢ ṙ is not a force. We read c as the N·s/m of Eq. (1) for the whole main tether and implement it as Kelvin–Voigt strain-rate damping ηA = c·L₀ = {} N·s shared by all three models (a segment of length l has ηA/l, i.e. c·N for N segments, like the stiffness).{damping}",
        f(m.damping_ea, 4)
    );
    let half = 0.5 * initial_strain(r);
    let excess = initial_force_excess(r);
    let _ = writeln!(
        text,
        "3. **Strain measure.** Eq. (1) divides the elongation by the current length, Eq. (5) by l₀; the dumbbell and lumped-mass models here both use the engineering strain (l − l₀)/l₀, so the dumbbell is the one-segment chain and its stiffness is EA/L₀ of the modal analysis. Measured at the initial stretch ε = {}: the ANCF cable's chaser-end force is {} % larger than the dumbbell's, {} (ε/2 = {} %).",
        e(2.0 * half, 3),
        f(100.0 * excess, 3),
        strain_law(excess, half),
        f(100.0 * half, 3)
    );
    let amin = ancf_min_force(r);
    let compression = if amin < 0.0 {
        format!(
            "the ANCF runs below are compressed down to {} N at the chaser end, {}× that load, so the straight cable cannot hold the compression statically",
            f(amin, 3),
            f(-amin / euler, 0)
        )
    } else {
        format!(
            "the ANCF runs below carry no compression at the chaser end (smallest force {} N)",
            f(amin, 3)
        )
    };
    let _ = writeln!(
        text,
        "4. **Bending stiffness** of the ANCF cable: EI = E·πd⁴/64 = {} N·m² (the paper gives d but not EI). Its Euler load over the whole tether is π²EI/L₀² = {} N; {compression}.",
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
        "8. **Initial conditions** (not given beyond the spin): \"axis of largest inertia\" does not pick an axis for a cube (equal principal moments), so the target spins at {} rad/s about its body z axis, normal to the tether (along +x). Both bodies start at rest, the tether straight and stretched by 1 cm, attached at the centres of facing faces. {}",
        f(c.target.angular_velocity.norm(), 2),
        if ModelKind::ALL.iter().any(|&m| {
            find(&r.paper_runs, Layout::Single, m)
                .is_some_and(|x| (x.omega_end() - r.investigation.settings.target_omega).abs() <= CLOSE_OMEGA)
        }) {
            format!("This start reproduces the paper's |ω|(5 s) within ±{CLOSE_OMEGA} rad/s (claim 1).")
        } else {
            format!("From this start no model ends within ±{CLOSE_OMEGA} rad/s of the paper's |ω|(5 s) (claim 1); which start does is investigated below.")
        }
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
        rows.len() == tether_dae::modal::convergence::CONVERGENCE_MODES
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

/// Renders the report: its sections in order.
pub fn render(r: &Results, wall_time: f64) -> String {
    let mut t = String::new();
    header(&mut t, r, wall_time);
    claims_section(&mut t, r);
    assumptions(&mut t, r);
    single_tether_section(&mut t, r);
    sub_tether_section(&mut t, r);
    snapshots_section(&mut t, r);
    investigation_section(&mut t, r);
    paper_cable_section(&mut t, r);
    frequencies_section(&mut t, r);
    sweep_section(&mut t, r);
    sweep_step_section(&mut t, r);
    sweep_agreement_section(&mut t, r);
    statistics_section(&mut t, r, wall_time);
    failures_section(&mut t, r);
    t
}

/// The single-tether run of model `m` from the files' start.
fn files_single(r: &Results, m: ModelKind) -> Option<&Run> {
    find(&r.paper_runs, Layout::Single, m)
}

/// The single-tether run of model `m` from the separating start.
fn separating_single(r: &Results, m: ModelKind) -> Option<&Run> {
    find(&r.matching_runs, Layout::Single, m)
}

/// Whether the single-tether run of model `m` among `runs` ends within [`CLOSE_OMEGA`] of the
/// paper's |ω|(5 s).
fn close(r: &Results, runs: &[Run], m: ModelKind) -> bool {
    let target_w = r.investigation.settings.target_omega;
    find(runs, Layout::Single, m).is_some_and(|x| (x.omega_end() - target_w).abs() <= CLOSE_OMEGA)
}

/// Largest pairwise differences of the single-tether runs from the files' start over the whole
/// run; the first row is dumbbell vs lumped mass.
fn files_single_differences(r: &Results) -> Vec<(String, f64, f64, f64)> {
    difference_rows(&r.paper_runs, Layout::Single, r.settings.paper.t_end)
}

/// The relative |ω| reductions in 5 s (D / L / A) of both layouts from both starts, and what
/// they say about the sub-tether configuration (claim 4, Section 4.2).
struct Reductions {
    single: Vec<f64>,
    sub: Vec<f64>,
    separating_single: Vec<f64>,
    separating_sub: Vec<f64>,
    /// The finite sub/single ratios of the tension-only models, both starts.
    spring_ratios: Vec<f64>,
    /// The smallest and largest of `spring_ratios`.
    spring_range: (f64, f64),
    /// The ANCF ratio at each start, or why it does not compare.
    ancf_clause: String,
}

fn reductions(r: &Results) -> Reductions {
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
    // The ANCF ratios divide by the ANCF single-tether reduction: they compare only at a start
    // where that reduction is at least a quarter of the dumbbell's (else the ratio divides by
    // almost nothing, or by a spin-up).
    let starts = [
        ("files' start", red_single[2], red_sub[2], red_single[0]),
        (
            "separating start",
            red_msingle[2],
            red_msub[2],
            red_msingle[0],
        ),
    ];
    let ancf_parts: Vec<String> = starts
        .iter()
        .filter(|(_, single, _, _)| single.is_finite())
        .map(|&(name, single, sub, dumbbell)| {
            if single > 0.25 * dumbbell {
                format!("{name}: ANCF ratio {}", f(sub / single, 2))
            } else {
                format!(
                    "{name}: the ANCF ratio does not compare (single-tether reduction {} %, {} a quarter of the dumbbell's {} %)",
                    pct(single),
                    if single <= 0.0 { "negative, below" } else { "below" },
                    pct(dumbbell)
                )
            }
        })
        .collect();
    let ancf_clause = ancf_parts.join("; ");
    Reductions {
        single: red_single,
        sub: red_sub,
        separating_single: red_msingle,
        separating_sub: red_msub,
        spring_ratios,
        spring_range: (rlo, rhi),
        ancf_clause,
    }
}

/// The Kevlar sweep's trend and model agreement (claims 7–8, Section 4.4): each pair is the
/// largest relative difference against the ANCF cable and the rate ω₀ (rad/s) where it is.
struct SweepComparison {
    /// Log–log slope of the peak force over ω₀ > 0, per swept model.
    exponents: Vec<Option<f64>>,
    /// Every slope above 1.2.
    nonlinear: bool,
    /// Every slope within 0.1 of 2.
    quadratic: bool,
    /// Peak force, lumped mass vs ANCF.
    peak_lumped: (f64, f64),
    /// Peak force, dumbbell vs ANCF.
    peak_dumbbell: (f64, f64),
    /// Reduction of |ω| at t_end, lumped mass vs ANCF.
    reduction_lumped: (f64, f64),
    /// Reduction of |ω| at t_end, dumbbell vs ANCF.
    reduction_dumbbell: (f64, f64),
    /// Reduction of |ω| at the early horizon, lumped mass vs ANCF.
    early_lumped: (f64, f64),
    /// Reduction of |ω| at the early horizon, dumbbell vs ANCF.
    early_dumbbell: (f64, f64),
}

fn sweep_comparison(r: &Results) -> SweepComparison {
    let exponents: Vec<Option<f64>> = r
        .settings
        .sweep
        .models
        .iter()
        .map(|&m| power_law_exponent(&r.sweep, m, |c| c.peak_force).map(|(p, _, _)| p))
        .collect();
    let against_ancf =
        |m, value: fn(&SweepCase) -> f64| sweep_agreement(&r.sweep, m, ModelKind::Ancf, value);
    SweepComparison {
        nonlinear: exponents.iter().all(|p| p.is_some_and(|p| p > 1.2)),
        quadratic: exponents
            .iter()
            .all(|p| p.is_some_and(|p| (p - 2.0).abs() < 0.1)),
        exponents,
        peak_lumped: against_ancf(ModelKind::LumpedMass, |c| c.peak_force),
        peak_dumbbell: against_ancf(ModelKind::Dumbbell, |c| c.peak_force),
        reduction_lumped: against_ancf(ModelKind::LumpedMass, |c| c.reduction),
        reduction_dumbbell: against_ancf(ModelKind::Dumbbell, |c| c.reduction),
        early_lumped: against_ancf(ModelKind::LumpedMass, |c| c.reduction_early),
        early_dumbbell: against_ancf(ModelKind::Dumbbell, |c| c.reduction_early),
    }
}

/// Title, the paper, how the report was generated, the mode.
fn header(t: &mut String, r: &Results, wall_time: f64) {
    let s = &r.settings;
    let mode = if s.quick { "quick" } else { "full" };
    let _ = writeln!(t, "# Reproduction of Shan & Shi (2022), Section 4\n");
    let _ = writeln!(
        t,
        "Shan, M.; Shi, L. *Comparison of Tethered Post-Capture System Models for Space Debris Removal.* Aerospace **2022**, 9, 33. Generated by `tether reproduce{}` (library: `tether_reproduce::run`) from `models/*.toml` and `validation/paper-tables.toml`; every number below is formatted from that run. **Mode: {mode}**, {} thread(s), integrator {}, total wall time {} s.\n",
        if s.quick { " --quick" } else { "" },
        r.threads,
        s.paper.integrator.name(),
        f(wall_time, 1)
    );
    if s.quick {
        let _ = writeln!(t, "> Quick mode: coarser investigation grid and bisection, and the Kevlar sweep at {} rates over {} s with {} lumped points / {} ANCF elements. The paper runs (Sections 4.1–4.2) and the modal analysis are the same as in the full mode. Run `tether reproduce` for the full version.\n", s.sweep.rates.len(), s.sweep.t_end, s.sweep.lumped_points, s.sweep.ancf_elements);
    }
}

/// Every claim of the paper's Section 4 beside our number and a verdict computed from both.
fn claims_section(t: &mut String, r: &Results) {
    let s = &r.settings;
    let t_end = s.paper.t_end;
    let inv = &r.investigation;
    let target_w = inv.settings.target_omega;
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
    let Reductions {
        single: red_single,
        sub: red_sub,
        separating_single: red_msingle,
        separating_sub: red_msub,
        spring_ratios,
        spring_range: (rlo, rhi),
        ancf_clause,
    } = reductions(r);
    let SweepComparison {
        exponents,
        nonlinear,
        quadratic,
        peak_lumped: (la, la_rate),
        peak_dumbbell: (da, da_rate),
        reduction_lumped: (lr, lr_rate),
        reduction_dumbbell: (dr, dr_rate),
        early_lumped: (le, le_rate),
        early_dumbbell: (de, _),
    } = sweep_comparison(r);
    let ratio = |a: &[f64], b: &[f64]| -> String {
        a.iter()
            .zip(b)
            .map(|(x, y)| f(y / x, 2))
            .collect::<Vec<_>>()
            .join(" / ")
    };

    let dt = s.paper.output_interval;
    let spring_models = [ModelKind::Dumbbell, ModelKind::LumpedMass];
    let files_close: Vec<&str> = ModelKind::ALL
        .iter()
        .filter(|&&m| close(r, &r.paper_runs, m))
        .map(|&m| model_label(m))
        .collect();
    let calibrated = model_label(inv.settings.model);
    // From the separating start the calibration model agrees by construction (v* is bisected
    // on it); the other models are the independent check.
    let checks: Vec<String> = ModelKind::ALL
        .iter()
        .filter(|&&m| m != inv.settings.model)
        .filter_map(|&m| {
            separating_single(r, m).map(|x| {
                format!(
                    "{} {} rad/s ({})",
                    model_label(m),
                    f(x.omega_end(), 3),
                    if close(r, &r.matching_runs, m) {
                        "yes"
                    } else {
                        "no"
                    }
                )
            })
        })
        .collect();
    let verdict1 = if !files_close.is_empty() {
        format!("yes from the files' start ({})", files_close.join(", "))
    } else if v_star.is_some() {
        format!(
            "not from the files' start (none within ±{CLOSE_OMEGA} rad/s). The separating start, which the paper does not state, is calibrated on the {calibrated} model (v* is bisected to give {target_w} rad/s with it), so the {calibrated} agrees by construction; the independent check, within ±{CLOSE_OMEGA} rad/s: {} (see *Which start gives the paper's 0.3 → {target_w} rad/s?*)",
            checks.join("; ")
        )
    } else {
        format!("no (none within ±{CLOSE_OMEGA} rad/s, and no separating start was found)")
    };
    let _ = writeln!(t, "## The paper's claims beside ours\n");
    let _ = writeln!(t, "Model order in every \"D / L / A\" cell: modified dumbbell / lumped mass / ANCF. \"Files' start\": the scenario files as shipped (bodies at rest, tether stretched 1 cm). \"Separating start\": the same plus the target separating from the chaser at the velocity v* the investigation found to reproduce the paper's {target_w} rad/s with the {calibrated} model (calibrated on it).\n");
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
    let rows_single = files_single_differences(r);
    let rows_single_early =
        difference_rows(&r.paper_runs, Layout::Single, (before_single - dt).max(0.0));
    let worst = |rows: &[(String, f64, f64, f64)], k: usize| -> f64 {
        rows.iter().map(|x| [x.1, x.2, x.3][k]).fold(0.0, f64::max)
    };
    let dl = rows_single.first().cloned().unwrap_or_default();
    let ancf_rows: Vec<_> = rows_single.iter().skip(1).cloned().collect();
    // "Overlap" at plotting resolution: about 1 % of the plotted ranges (x ~ 0.5 m, |ω| ~ 0.3 rad/s).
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
        "not for ANCF"
    });
    let _ = writeln!(
        t,
        "| 2 | 4.1, Figs. 10–11 | the three models' curves overlap | until the tether first goes slack (t < {} s) all three agree within {} m and {} rad/s; over 5 s dumbbell and lumped mass agree within {} m and {} rad/s, the ANCF cable departs by up to {} m and {} rad/s | {} (overlap read as within 5 mm and 3e-3 rad/s) |",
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
        .filter_map(|&m| files_single(r, m).map(|x| x.min_force()))
        .fold(f64::INFINITY, f64::min);
    let ancf_min = files_single(r, ModelKind::Ancf).map_or(f64::NAN, |x| x.min_force());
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
    let verdict4 = if spring_ratios.is_empty() {
        "–".to_string()
    } else if rlo >= 1.1 && rhi <= 1.3 {
        format!(
            "yes for the tension-only models (ratios {}–{}); {ancf_clause}",
            f(rlo, 2),
            f(rhi, 2)
        )
    } else if rlo > 1.0 {
        format!("the sub-tether configuration detumbles more, as the paper says, but by a factor {}–{} (dumbbell, lumped mass, both starts) against the paper's 1.2 (read as 1.1–1.3); {ancf_clause}", f(rlo, 1), f(rhi, 1))
    } else {
        format!("no: the sub-tether configuration does not always detumble more (ratios {}–{}, dumbbell and lumped mass, both starts); {ancf_clause}", f(rlo, 2), f(rhi, 2))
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
    let exps: Vec<String> = exponents
        .iter()
        .map(|p| p.map_or("–".into(), |p| f(p, 2)))
        .collect();
    let verdict7 = format!(
        "{}; {}",
        match (nonlinear, quadratic) {
            (true, true) => "yes, non-linear: quadratic within 0.1 in the slope",
            (true, false) => "yes, non-linear (every slope above 1.2)",
            _ => "not clearly non-linear (a slope at or below 1.2)",
        },
        if la < SWEEP_AGREE && la <= da {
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
    // Where the lumped mass and ANCF part most over the whole run: is the ANCF cable in
    // compression there, and does its reduction fall back from its maximum (a spin-up)?
    let parting = sweep_value(&r.sweep, ModelKind::Ancf, lr_rate)
        .filter(|c| c.failure.is_none())
        .map_or(String::new(), |c| {
            let falls = c.reduction_max > 0.0
                && c.reduction < (1.0 - FALL_BACK) * c.reduction_max;
            format!(
                "; at ω₀ = {} rad/s the ANCF chaser-end force goes down to {} N ({}) and its reduction {} ({} rad/s at its maximum, t = {} s; {} rad/s at the end)",
                f(lr_rate, 2),
                f(c.min_force, 1),
                if c.min_force < 0.0 { "compression" } else { "never compression" },
                if falls { "falls back" } else { "does not fall back" },
                e(c.reduction_max, 2),
                f(c.reduction_max_time, 2),
                e(c.reduction, 2)
            )
        });
    let verdict8 = format!(
        "over the first {early} s: {}, lumped mass and ANCF {} ({} %), dumbbell and ANCF {} ({} %); over {} s: {}",
        if monotone(&|c| c.reduction_early) { "same trend (grows with ω₀ in every model)" } else { "trends differ" },
        if le < SWEEP_AGREE { "agree" } else { "do not agree" },
        pct(le),
        if de < SWEEP_AGREE { "agree" } else { "do not agree" },
        pct(de),
        s.sweep.t_end,
        if monotone(&|c| c.reduction) && lr < SWEEP_AGREE {
            format!("still the same trend, lumped mass and ANCF within {} %", pct(lr))
        } else {
            format!("the models part (lumped mass vs ANCF up to {} %){parting}", pct(lr))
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
}

/// Section 4.1: the single tether from the files' start (Figs. 10–12).
fn single_tether_section(t: &mut String, r: &Results) {
    let s = &r.settings;
    let t_end = s.paper.t_end;
    let dt = s.paper.output_interval;
    let target_w = r.investigation.settings.target_omega;
    let _ = writeln!(t, "## 4.1 Single tether (Figs. 10–12, Table 2)\n");
    let _ = writeln!(t, "Three models, {t_end} s each, from the files' start.\n");
    run_table(t, &r.paper_runs, Layout::Single);
    let [x, w, fo, _] = names::run_figures("single", "");
    fig(t, &x, "Fig. 10: target x");
    fig(t, &w, "Fig. 11: target |ω|");
    fig(t, &fo, "Fig. 12: tether force");
    let _ = writeln!(t, "Largest differences between the models:\n");
    difference_table(t, &r.paper_runs, Layout::Single, t_end, dt);
    if let (Some(db), Some(an)) = (
        files_single(r, ModelKind::Dumbbell),
        files_single(r, ModelKind::Ancf),
    ) {
        let r0 = (db.records.first(), an.records.first());
        let slack = db.first_slack();
        // Taut again after the first slack: a sample with positive force after it.
        let retaut = slack.and_then(|ts| {
            db.records
                .iter()
                .find(|x| x.t > ts && x.tension_chaser > 0.0)
                .map(|x| x.t)
        });
        let closing = match (slack, db.records.last()) {
            (Some(ts), Some(last)) => {
                let a = super::simulations::record_at(&db.records, ts + 0.5);
                a.map_or(f64::NAN, |a| {
                    (centre_distance(a) - centre_distance(last)) / (last.t - a.t)
                })
            }
            _ => f64::NAN,
        };
        let drop = db.omega_start() - db.omega_end();
        let wanted = db.omega_start() - target_w;
        let heading = if drop < 0.5 * wanted {
            "Why |ω| changes little from the files' start."
        } else {
            "What the tether does from the files' start."
        };
        let slack_text = match (slack, retaut) {
            (Some(ts), None) => format!(
                "the dumbbell tether goes slack at t = {} s and stays slack for the rest of the run ({} % of the samples at exactly 0 N): the bodies then close at {} m/s and the target spins freely. The torque acts only during that first {} s, while the target turns by about {} rad, and |ω| drops by {} rad/s against the paper's {} rad/s: from this start the tether is never loaded again.",
                f(ts, 3),
                pct(db.zero_force_fraction()),
                f(closing, 4),
                f(ts, 2),
                f(ts * db.omega_start(), 3),
                f(drop, 4),
                f(wanted, 2)
            ),
            (Some(ts), Some(tt)) => format!(
                "the dumbbell tether goes slack at t = {} s and is taut again at t = {} s ({} % of the samples at exactly 0 N); |ω| drops by {} rad/s against the paper's {} rad/s.",
                f(ts, 3),
                f(tt, 3),
                pct(db.zero_force_fraction()),
                f(drop, 4),
                f(wanted, 2)
            ),
            (None, _) => format!(
                "the dumbbell tether never goes slack; |ω| drops by {} rad/s against the paper's {} rad/s.",
                f(drop, 4),
                f(wanted, 2)
            ),
        };
        let _ = writeln!(
            t,
            "\n**{heading}** At t = 0 the 1 cm stretch gives a tension of {} N (dumbbell) and {} N (ANCF: {} % more, {}). It pulls the bodies together; {slack_text}\n",
            r0.0.map_or("–".into(), |x| f(x.tension_chaser, 4)),
            r0.1.map_or("–".into(), |x| f(x.tension_chaser, 4)),
            f(100.0 * initial_force_excess(r), 3),
            strain_law(initial_force_excess(r), 0.5 * initial_strain(r)),
        );
        let spring_min = files_single(r, ModelKind::LumpedMass)
            .map_or(f64::NAN, |x| x.min_force())
            .min(db.min_force());
        let euler = std::f64::consts::PI.powi(2) * r.single.tether.material.bending_stiffness
            / r.single.tether.length.powi(2);
        let (amin, tamin) = an.min_force_at();
        let ancf_text = if amin < 0.0 {
            format!(
                "**The ANCF cable's compression.** The dumbbell and lumped-mass tethers are tension-only springs (force clamped at 0 N; smallest {} N); the ANCF cable's chaser-end force goes down to {} N at t = {} s, {}× its Euler load ({} N), so the cable admits compression, which the springs cannot. The ANCF run departs from the dumbbell by up to {} rad/s in |ω| ({} rad/s at 5 s against the dumbbell's {} rad/s). The motion after the cable buckles is very sensitive: with this cable from this start a 1e-6 rad/s change in the initial spin moves |ω| by 3.0e-3 rad/s at 5 s (validation/NOTES.md, \"Sensitivity of the buckled paper cable\").{} The paper's remark that the ANCF tether \"can withstand both\" tension and compression holds in this run.",
                f(spring_min, 3),
                f(amin, 3),
                f(tamin, 3),
                f(-amin / euler, 0),
                e(euler, 2),
                f(max_difference(&an.records, &db.records, t_end, |x| x.target_omega_norm), 4),
                f(an.omega_end(), 4),
                f(db.omega_end(), 4),
                step_sentence(r, true)
            )
        } else {
            format!(
                "**The ANCF cable's force.** The dumbbell and lumped-mass tethers are tension-only springs (smallest force {} N); the ANCF cable's chaser-end force stays at or above 0 N in this run too (smallest {} N), so the paper's remark that the ANCF tether \"can withstand both\" tension and compression is not seen here. The ANCF run departs from the dumbbell by up to {} rad/s in |ω| ({} rad/s at 5 s against {} rad/s).{}",
                f(spring_min, 3),
                f(amin, 3),
                f(max_difference(&an.records, &db.records, t_end, |x| x.target_omega_norm), 4),
                f(an.omega_end(), 4),
                f(db.omega_end(), 4),
                step_sentence(r, true)
            )
        };
        let _ = writeln!(t, "{ancf_text}\n");
    }
}

/// Section 4.2: the sub-tether configuration (Figs. 13–15) and its detumbling against the single
/// tether's.
fn sub_tether_section(t: &mut String, r: &Results) {
    let s = &r.settings;
    let t_end = s.paper.t_end;
    let dt = s.paper.output_interval;
    let target_w = r.investigation.settings.target_omega;
    let calibrated = model_label(r.investigation.settings.model);
    let Reductions {
        spring_range: (rlo, rhi),
        ancf_clause,
        ..
    } = reductions(r);
    let _ = writeln!(
        t,
        "## 4.2 Sub-tether configuration (Figs. 13–15, Table 3)\n"
    );
    run_table(t, &r.paper_runs, Layout::SubTether);
    let [x, w, fo, _] = names::run_figures("sub", "");
    fig(t, &x, "Fig. 13: target x");
    fig(t, &w, "Fig. 14: target |ω|");
    fig(t, &fo, "Fig. 15: tether forces");
    let _ = writeln!(t, "Largest differences between the models:\n");
    difference_table(t, &r.paper_runs, Layout::SubTether, t_end, dt);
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
    let w0 = r.single.target.angular_velocity.norm();
    let paper_reduction = (w0 - target_w) / w0;
    let ancf_42 = format!(
        "ANCF, {ancf_clause}; its smallest chaser-end force is {} N (files' start) and {} N (separating start).",
        files_single(r, ModelKind::Ancf).map_or("–".into(), |x| f(x.min_force(), 3)),
        separating_single(r, ModelKind::Ancf).map_or("–".into(), |x| f(x.min_force(), 3))
    );
    let _ = writeln!(t, "\nFor the tension-only models the sub-tether configuration detumbles {} than the single tether at both starts, by a factor {}–{} of the reduction against the paper's 1.2. The four sub-tethers reach the face corners, {} m from the face centre, so any tension has a lever arm about the target's centre from the start, while the single tether's lever arm grows only as the target turns. The paper's own single-tether number (0.3 → {target_w}, a {} % reduction) would put the sub-tether case at {} % (ratio reading) or {} % (points reading); our separating start, calibrated to the paper's single-tether {} % with the {calibrated} model, gives the sub-tether reductions above. Without the paper's initial conditions the factor cannot be pinned down. {}\n",
        if rlo > 1.0 { "more" } else { "not always more" }, f(rlo, 1), f(rhi, 1), f(r.sub_anchor_radius(), 3),
        f(100.0 * paper_reduction, 0), f(120.0 * paper_reduction, 0), f(100.0 * paper_reduction + 20.0, 0), f(100.0 * paper_reduction, 0),
        ancf_42);
}

/// Tables 2–3: the snapshots and the distances between the models' target centres.
fn snapshots_section(t: &mut String, r: &Results) {
    let s = &r.settings;
    let [.., snap] = names::run_figures("single", "");
    let [.., snap_sub] = names::run_figures("sub", "");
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
    fig(t, &snap, "Table 2: single-tether snapshots");
    fig(t, &snap_sub, "Table 3: sub-tether snapshots");
}

/// Which start gives the paper's |ω|(5 s): the stretch, separation and damping probes, and all
/// three models from the separating start.
fn investigation_section(t: &mut String, r: &Results) {
    let s = &r.settings;
    let t_end = s.paper.t_end;
    let dt = s.paper.output_interval;
    let inv = &r.investigation;
    let target_w = inv.settings.target_omega;
    let v_star = inv.matching_velocity;
    let calibrated = model_label(inv.settings.model);
    let dl = files_single_differences(r)
        .first()
        .cloned()
        .unwrap_or_default();
    let _ = writeln!(
        t,
        "## Which start gives the paper's 0.3 → {target_w} rad/s in 5 s?\n"
    );
    let _ = writeln!(t, "The paper gives no initial velocities, stretch or tether shape. We probed three families of starts with the {} model (which agrees with the lumped-mass chain to {} rad/s on the files' start), rejecting any run in which the two cubes interpenetrate (centre distance below the sum of their inscribed radii, {} m: contact is not modelled, as in the paper).\n",
        model_label(inv.settings.model),
        e(dl.2, 1),
        f(r.paper_runs.first().map_or(f64::NAN, |x| x.contact_distance), 2));
    fig(t, names::INVESTIGATION, "initial-condition investigation");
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
            // "From c on": every larger stretch probed is in contact too.
            let all_after = inv
                .stretch
                .iter()
                .skip_while(|p| !p.contact)
                .all(|p| p.contact);
            let reaches = (b.omega_end - target_w).abs() <= CLOSE_OMEGA;
            let _ = writeln!(t, "\nThe lowest |ω|(5 s) any valid stretch reaches is {} rad/s ({}); {} {}, the cubes pass through each other within 5 s. Even ignoring that, the lowest |ω|(5 s) without a spin-up is {}{}. **A larger stretch alone {} {target_w} rad/s** (within ±{CLOSE_OMEGA} rad/s, valid runs only).\n",
                f(b.omega_end, 4), b.variation.describe(),
                if all_after { "from" } else { "at" }, if all_after { format!("{} on", c.variation.describe()) } else { c.variation.describe() },
                ignoring.map_or("–".into(), |p| format!("{} rad/s ({})", f(p.omega_end, 4), p.variation.describe())),
                spun.map_or(String::new(), |p| format!("; at {} the target ends spinning faster than it started ({} rad/s{})", p.variation.describe(), f(p.omega_end, 2), if p.contact { ", with the bodies interpenetrating" } else { "" })),
                if reaches { "gives" } else { "does not give" });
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
            let md = separating_single(r, ModelKind::Dumbbell);
            let _ = writeln!(t, "\nBisection ({} runs) on the bracketing pair gives **v* = {} m/s**, at which the {calibrated}'s |ω|(5 s) = {} rad/s: v* is calibrated on the {calibrated} model, so its agreement with the paper is by construction; the lumped-mass chain is the independent check (claim 1). At v* the {calibrated} tether pulls with up to {} N (at t = {} s in the run below), the force is exactly 0 N at {} % of the samples, and 90 % of the run's |ω| reduction has happened by t = {} s.\n",
                inv.bisection_runs, f(v, 4), f(p.omega_end, 4), f(p.peak_force, 2),
                md.map_or("–".into(), |x| f(x.peak_force().1, 3)),
                md.map_or("–".into(), |x| pct(x.zero_force_fraction())),
                md.map_or("–".into(), |x| f(t90(x), 2)));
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
        if let Some((d, layout)) = damping_effect(r) {
            let slack = r
                .paper_runs
                .iter()
                .filter(|x| x.model == inv.settings.model)
                .map(Run::zero_force_fraction)
                .fold(f64::INFINITY, f64::min);
            let _ = writeln!(t, "\nThe damping-ratio reading changes |ω|(5 s) by up to {} rad/s ({}), {} the ±{CLOSE_OMEGA} rad/s read as \"about {target_w}\" in claim 1; from the files' start the {calibrated} tether's force is exactly 0 N at {} % of the samples or more (both layouts), where damping acts on nothing.\n",
                f(d, 4), layout.name(), if d < CLOSE_OMEGA { "less than" } else { "not less than" }, pct(slack));
        }
    }
    if !r.matching_runs.is_empty() {
        let _ = writeln!(
            t,
            "### All three models from the separating start (v* = {} m/s)\n",
            v_star.map_or("–".into(), |v| f(v, 4))
        );
        for layout in Layout::ALL {
            let _ = writeln!(t, "**{}**\n", layout.name());
            run_table(t, &r.matching_runs, layout);
            let _ = writeln!(t);
            difference_table(t, &r.matching_runs, layout, t_end, dt);
            let [x, w, fo, sn] = names::run_figures(layout.tag(), "-separating");
            fig(t, &x, "target x, separating start");
            fig(t, &w, "target |ω|, separating start");
            fig(t, &fo, "tether force, separating start");
            fig(t, &sn, "snapshots, separating start");
        }
        if let (Some(a), Some(d)) = (
            separating_single(r, ModelKind::Ancf),
            separating_single(r, ModelKind::Dumbbell),
        ) {
            let (wmin, twmin) = a.omega_min();
            let (fmin, tfmin) = a.min_force_at();
            let until = (d.first_slack().unwrap_or(t_end) - dt).max(0.0);
            let early = max_difference(&a.records, &d.records, until, |x| x.target_omega_norm);
            // Compression after the slowest moment, then a spin-up: measured, not assumed.
            let spun_up = a.omega_end() > wmin + CLOSE_OMEGA;
            let cause = if fmin < 0.0 && tfmin > twmin && spun_up {
                format!("After that minimum its chaser-end force goes down to {} N (compression) at t = {} s and |ω| rises again, to {} rad/s at 5 s; the tension-only dumbbell cannot push, and its |ω| {} (minimum {} rad/s, {} rad/s at 5 s). We attribute the difference to the compression the ANCF element admits: it comes after the slowest moment and before the spin-up.",
                    f(fmin, 3), f(tfmin, 3), f(a.omega_end(), 4),
                    if d.omega_end() - d.omega_min().0 <= CLOSE_OMEGA { format!("stays within {CLOSE_OMEGA} rad/s of its minimum") } else { "rises too".to_string() },
                    f(d.omega_min().0, 4), f(d.omega_end(), 4))
            } else {
                format!("Its smallest chaser-end force is {} N (at t = {} s) and |ω| is {} rad/s at 5 s.", f(fmin, 3), f(tfmin, 3), f(a.omega_end(), 4))
            };
            let _ = writeln!(t, "**The ANCF cable from the separating start.** Until the dumbbell's first slack (t = {} s) it agrees with the springs within {} rad/s in |ω| (table above), and its |ω| falls to {} rad/s at t = {} s (the dumbbell ends at {} rad/s). {cause}{}\n",
                f(until, 3), e(early, 1), f(wmin, 4), f(twmin, 3), f(d.omega_end(), 4), step_sentence(r, false));
        }
        let independent = close(r, &r.matching_runs, ModelKind::LumpedMass);
        let _ = writeln!(t, "We do not claim this is the paper's start: it is the simplest one-parameter start we found that gives its number with the {calibrated} model, by construction, and {} with the lumped-mass chain ({} rad/s, the independent check). A separation velocity is natural after a harpoon or gripper capture (the target keeps drifting).\n",
            if independent { "also" } else { "not" },
            separating_single(r, ModelKind::LumpedMass).map_or("–".into(), |x| f(x.omega_end(), 4)));
    }
}

/// Section 4.3: Tables 4–5 beside ours and the convergence of the discrete models (Figs. 16–17).
fn frequencies_section(t: &mut String, r: &Results) {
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
        table_markdown(t, tc);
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
    // "Fewer elements": at both tolerances and both cases the ANCF count is smaller than the
    // lumped count (a count beyond the study counts as larger than any studied).
    let beyond = |x: Option<usize>| x.unwrap_or(usize::MAX);
    let ancf_fewer = [1e-2, 1e-3].iter().all(|&tol| {
        [Case::Tether, Case::System].iter().all(|&case| {
            beyond(count_for(r, DiscreteModel::Ancf, case, tol))
                < beyond(count_for(r, DiscreteModel::LumpedMass, case, tol))
        })
    });
    let fewer = if ancf_fewer {
        "At both tolerances the ANCF model needs fewer elements than the lumped-mass chain needs points, as the paper concludes."
    } else {
        "The ANCF model does not need fewer elements at every tolerance (see the counts)."
    };
    let _ = writeln!(t, "Convergence (relative error of the first five frequencies against Eq. 24 / the full Eq. 26; lumped mass with the paper's lumping, whose error falls only like 1/N; studied counts: lumped {:?}, ANCF {:?}): all five {}. {}\n",
        tether_dae::modal::convergence::LUMPED_POINTS, tether_dae::modal::convergence::ANCF_ELEMENTS, conv.join("; "), fewer);
    fig(t, names::FIG16, "Fig. 16: lumped-mass convergence");
    fig(t, names::FIG17, "Fig. 17: ANCF convergence");
}

/// Section 4.4: the Kevlar sweep over ω₀ (Figs. 18–19), its table and power-law fits.
fn sweep_section(t: &mut String, r: &Results) {
    let s = &r.settings;
    let SweepComparison {
        nonlinear,
        quadratic,
        ..
    } = sweep_comparison(r);
    let sw = &s.sweep;
    let _ = writeln!(
        t,
        "## 4.4 Influence of the initial angular velocity (Kevlar system, Figs. 18–19)\n"
    );
    let _ = writeln!(t, "`models/kevlar-tumbling-target.toml` (Table 6: 500 kg chaser, 8000 kg target, 100 m Kevlar tether, E = 131 GPa, d = 50 mm, ρ = {} kg/m³ assumed), bodies at rest, tether straight at its natural length, target spinning at ω₀ about its body z axis. {} rates ω₀ = {}–{} rad/s × {} models, {} s each, {} lumped points / {} ANCF elements, all cases in parallel. The impact force is the largest chaser-end force sampled every {} s; the reduction is ω₀ − |ω|(t_end). RK4 runs at {}. The paper does not state the horizon, the rates or the density; its Fig. 18 values are not printed, so only the trend can be compared.\n",
        r.kevlar.tether.material.density,
        sw.rates.len(), f(sw.rates.first().copied().unwrap_or(0.0), 2), f(sw.rates.last().copied().unwrap_or(0.0), 2),
        sw.models.len(), sw.t_end, sw.lumped_points, sw.ancf_elements, sw.output_interval,
        match (sw.step, r.sweep_step) {
            (SweepStep::Snap, Some(h)) => format!("h = {} s in every case, the snap-resolving step (l/c)/{SNAP_STEPS_PER_TRANSIT} of the shortest element or segment l at the axial wave speed c = √(EA/(ρA)): a slack cable snapped taut loads the bodies within about one wave transit of an element (step check below)", e(h, 3)),
            (_, Some(h)) => format!("h = {} s in every case", e(h, 3)),
            (_, None) => "the step proposed from each model's stiffest element (its stability limit)".to_string(),
        });
    fig(t, names::FIG18, "Fig. 18: impact force");
    fig(t, names::FIG19, "Fig. 19: reduction of angular velocity");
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
    let growth = match (nonlinear, quadratic) {
        (true, true) => {
            "The growth is non-linear, as the paper says, and quadratic within 0.1 in the slope"
        }
        (true, false) => "The growth is non-linear (every slope above 1.2), as the paper says",
        _ => "The growth is not clearly non-linear (a slope at or below 1.2)",
    };
    let at_tenth: Vec<String> = sw
        .models
        .iter()
        .map(|&m| {
            sweep_value(&r.sweep, m, 0.1)
                .filter(|c| c.failure.is_none())
                .map_or("–".into(), |c| f(c.peak_force, 1))
        })
        .collect();
    let _ = writeln!(t, "\nLog–log fits of the peak force: {}. {growth}. The tether starts unstretched, and what loads it is the centripetal motion of the attachment point {} m from the target's centre, which drags the {} kg chaser; a quasi-static estimate 2·m_S·r·ω₀² (factor 2 for the step load on an undamped spring) gives {} N at ω₀ = 0.1 rad/s, against the computed peaks {} N (D / L / A). Reduction of |ω| over the run, log–log slopes: {}.\n",
        fits.join("; "), f(arm, 2), ms, f(2.0 * ms * arm * 0.01, 1), at_tenth.join(" / "), rfits.join("; "));
}

/// Section 4.4's model agreement over the sweep and the ANCF cable at the highest rate.
fn sweep_agreement_section(t: &mut String, r: &Results) {
    let sw = &r.settings.sweep;
    let SweepComparison {
        peak_lumped: (la, _),
        peak_dumbbell: (da, _),
        reduction_lumped: (lr, _),
        reduction_dumbbell: (dr, _),
        early_lumped: (le, _),
        early_dumbbell: (de, _),
        ..
    } = sweep_comparison(r);
    // Does the dumbbell detumble less than both chains at every rate > 0 and both horizons?
    let less_at = |g: &dyn Fn(&SweepCase) -> f64| {
        r.sweep
            .iter()
            .filter(|c| c.model == ModelKind::Dumbbell && c.rate > 0.0 && c.failure.is_none())
            .all(|d| {
                [ModelKind::LumpedMass, ModelKind::Ancf].iter().all(|&m| {
                    sweep_value(&r.sweep, m, d.rate)
                        .filter(|c| c.failure.is_none())
                        .is_none_or(|c| g(d) < g(c))
                })
            })
    };
    let dumbbell_less = match (less_at(&|c| c.reduction_early), less_at(&|c| c.reduction)) {
        (true, true) => " The dumbbell's single spring detumbles less than both chains at every rate, at both horizons.",
        (true, false) => " The dumbbell's single spring detumbles less than both chains at every rate over the first seconds, but not at every rate at the end.",
        (false, true) => " The dumbbell's single spring detumbles less than both chains at every rate at the end, but not over the first seconds.",
        (false, false) => "",
    };
    let _ = write!(t, "Model agreement (ω₀ > 0): peak force lumped mass vs ANCF within {} %, dumbbell vs ANCF within {} %. Reduction of |ω| over the first {} s: lumped mass vs ANCF within {} %, dumbbell vs ANCF within {} %; over the whole {} s: {} % and {} %.{}", pct(la), pct(da), sw.early(), pct(le), pct(de), sw.t_end, pct(lr), pct(dr), dumbbell_less);
    let top = sw.rates.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if let (Some(a), Some(l)) = (
        sweep_value(&r.sweep, ModelKind::Ancf, top).filter(|c| c.failure.is_none()),
        sweep_value(&r.sweep, ModelKind::LumpedMass, top).filter(|c| c.failure.is_none()),
    ) {
        let follow = if le < SWEEP_AGREE && lr >= SWEEP_AGREE {
            format!(" The lumped-mass chain and the ANCF cable agree over the first {} s (within {} %) and part later (up to {} % at {} s).", sw.early(), pct(le), pct(lr), sw.t_end)
        } else if le < SWEEP_AGREE {
            format!(" The lumped-mass chain and the ANCF cable agree at both horizons (within {} % and {} %).", pct(le), pct(lr))
        } else {
            format!(" The lumped-mass chain and the ANCF cable differ by {} % already over the first {} s.", pct(le), sw.early())
        };
        let falls = a.reduction_max > 0.0 && a.reduction < (1.0 - FALL_BACK) * a.reduction_max;
        let compressed = a.min_force < 0.0;
        let ancf_4_1 = files_single(r, ModelKind::Ancf).is_some_and(|x| x.min_force() < 0.0);
        let cause = if falls && compressed && a.min_force_time > a.reduction_max_time {
            format!(" A compressed cable can push on the target's turned face and hand spin back, which a tension-only tether cannot; the compression comes after the largest reduction, so we attribute the late difference to it{}.", if ancf_4_1 { ", as in Section 4.1" } else { "" })
        } else {
            String::new()
        };
        let _ = writeln!(t, "{follow} At ω₀ = {} rad/s the ANCF reduction is largest, {} rad/s, at t = {} s and {} {} rad/s by t = {} s (lumped mass: {} rad/s at the end); the ANCF chaser-end force reaches {} N ({}) at t = {} s.{cause} The paper's \"good agreement\" of Fig. 19 {}.\n",
            f(top, 2), e(a.reduction_max, 3), f(a.reduction_max_time, 2), if falls { "falls back to" } else { "is" }, e(a.reduction, 3), sw.t_end, e(l.reduction, 3), f(a.min_force, 1), if compressed { "compression" } else { "no compression" }, f(a.min_force_time, 2),
            match (le < SWEEP_AGREE, lr < SWEEP_AGREE) {
                (true, true) => format!("holds in our runs at both horizons (lumped mass vs ANCF within {} %)", pct(le.max(lr))),
                (true, false) => format!("holds in our runs over the first {} s (lumped mass vs ANCF within {} %), not over {} s ({} %)", sw.early(), pct(le), sw.t_end, pct(lr)),
                _ => format!("does not hold in our runs even over the first {} s ({} %)", sw.early(), pct(le)),
            });
    } else {
        let _ = writeln!(t);
    }
}

/// Wall time per stage and the sweep's CPU time.
fn statistics_section(t: &mut String, r: &Results, wall_time: f64) {
    let _ = writeln!(t, "## Run statistics\n");
    let _ = writeln!(t, "| stage | wall time (s) |");
    let _ = writeln!(t, "|---|---|");
    for (name, secs) in &r.stage_times {
        let _ = writeln!(t, "| {name} | {} |", f(*secs, 2));
    }
    let _ = writeln!(t, "| **total** | **{}** |", f(wall_time, 2));
    let sweep_cpu: f64 = r.sweep.iter().map(|c| c.wall_time).sum();
    let _ = writeln!(t, "\nThe sweep's cases took {} s of CPU time in total ({} cases on {} threads). The full mode (`tether reproduce`) and the quick mode (`tether reproduce --quick`) differ only in the investigation grid and the Kevlar sweep (see `tether_reproduce::Settings`).\n", f(sweep_cpu, 1), r.sweep.len(), r.threads);
}

/// Every simulation that did not reach its end time.
fn failures_section(t: &mut String, r: &Results) {
    let fails = failures(r);
    let _ = writeln!(t, "## Failures\n");
    if fails.is_empty() {
        let _ = writeln!(t, "None: every simulation reached its end time.");
    } else {
        for line in fails {
            let _ = writeln!(t, "- {line}");
        }
    }
}

/// The files' start with the paper's compression-carrying cable of Eq. (12) beside the
/// tension-only default ([`Variation::PaperCable`]): every number from the runs.
fn paper_cable_section(t: &mut String, r: &Results) {
    if r.paper_cable_runs.is_empty() {
        return;
    }
    let _ = writeln!(
        t,
        "### The paper's ANCF cable: Green strain, carrying compression\n"
    );
    let _ = writeln!(t, "The ANCF runs above use the cable's defaults, the engineering strain and a tension-only axial force (`[tether] strain = \"engineering\"`, `tension_only = true`). Eq. (12) of the paper is the Green strain ½(r′ᵀr′ − 1) without a cut-off, a cable that carries compression (the paper: the ANCF tether \"can withstand both\"). The files' start again with that cable (`strain = \"green\"`, `tension_only = false`), RK4 at the same settings:\n");
    let _ = writeln!(t, "| configuration | ANCF cable | t reached (s) | \\|ω\\|(end) (rad/s) | smallest chaser-end axial force (N) | at t (s) | largest force on the chaser (N) | max \\|Δ\\|ω\\|\\| against the tension-only cable (rad/s) |");
    let _ = writeln!(t, "|---|---|---|---|---|---|---|---|");
    let t_end = r.settings.paper.t_end;
    // (layout, tension-only default, the paper's cable) for each layout with both runs.
    let pairs: Vec<(Layout, &Run, &Run)> = Layout::ALL
        .into_iter()
        .filter_map(|layout| {
            Some((
                layout,
                find(&r.paper_runs, layout, ModelKind::Ancf)?,
                find(&r.paper_cable_runs, layout, ModelKind::Ancf)?,
            ))
        })
        .collect();
    for &(layout, default, paper) in &pairs {
        let dw = max_difference(&paper.records, &default.records, t_end, |x| {
            x.target_omega_norm
        });
        for (run, name, diff) in [
            (
                default,
                "tension-only, engineering strain (default)",
                "–".to_string(),
            ),
            (
                paper,
                "Green strain, carries compression (Eq. 12)",
                e(dw, 2),
            ),
        ] {
            let (fmin, tmin) = run.min_force_at();
            let _ = writeln!(
                t,
                "| {} | {name} | {} | {} | {} | {} | {} | {diff} |",
                layout.name(),
                f(run.t_reached(), 2),
                f(run.omega_end(), 4),
                f(fmin, 3),
                f(tmin, 3),
                f(run.peak_force().0, 3),
            );
        }
    }
    let _ = writeln!(t);
    for &(layout, default, paper) in &pairs {
        let (fmin, tmin) = paper.min_force_at();
        let dumbbell = find(&r.paper_runs, layout, ModelKind::Dumbbell);
        let carried = if fmin < 0.0 {
            format!(
                "goes into compression, down to {} N at t = {} s",
                f(fmin, 3),
                f(tmin, 3)
            )
        } else {
            format!(
                "never goes into compression (smallest force {} N)",
                f(fmin, 3)
            )
        };
        let ends = match &paper.failure {
            Some(why) => format!("stops at t = {} s ({why})", f(paper.t_reached(), 3)),
            None => format!("ends at \\|ω\\| = {} rad/s", f(paper.omega_end(), 4)),
        };
        let name = layout.name();
        let mut chars = name.chars();
        let name: String = chars
            .next()
            .map_or(String::new(), |c| c.to_uppercase().chain(chars).collect());
        let _ = writeln!(t, "**{name}.** The paper's cable {carried} and {ends}, against {} rad/s for the tension-only cable{}; the tension-only cable's smallest force is {} N.\n",
            f(default.omega_end(), 4),
            dumbbell.map_or(String::new(), |d| format!(" and {} rad/s for the dumbbell", f(d.omega_end(), 4))),
            f(default.min_force(), 3));
    }
}

/// The sweep's step check ([`crate::sweep::step_check`]) as a table and a sentence.
fn sweep_step_section(t: &mut String, r: &Results) {
    let check = &r.sweep_step_check;
    let Some(rate) = check.first().map(|c| c.rate) else {
        return;
    };
    let _ = writeln!(t, "**Step check of the sweep** at ω₀ = {} rad/s: the case at RK4's proposed step (the stability limit of each model's stiffest element), at twice and at half the sweep's step, beside the sweep's own.\n", f(rate, 2));
    let _ = writeln!(t, "| model | RK4 step (s) | steps | peak force (N) | at t (s) | ω₀ − \\|ω\\|(t_end) (rad/s) | peak against the sweep's step |");
    let _ = writeln!(t, "|---|---|---|---|---|---|---|");
    for model in [ModelKind::Ancf, ModelKind::LumpedMass] {
        let Some(own) = sweep_value(&r.sweep, model, rate) else {
            continue;
        };
        let mut rows: Vec<&SweepCase> = check.iter().filter(|c| c.model == model).collect();
        rows.push(own);
        rows.sort_by(|a, b| b.step.total_cmp(&a.step));
        for c in &rows {
            let status = c
                .failure
                .as_ref()
                .map_or(String::new(), |_| " (failed)".into());
            let _ = writeln!(
                t,
                "| {} | {} | {} | {}{status} | {} | {} | {} % |",
                model_label(model),
                e(c.step, 3),
                c.steps,
                f(c.peak_force, 3),
                f(c.peak_time, 3),
                e(c.reduction, 4),
                f(100.0 * (c.peak_force / own.peak_force - 1.0), 2)
            );
        }
        let half = rows
            .last()
            .filter(|c| c.step < own.step && c.failure.is_none());
        let proposed = rows
            .first()
            .filter(|c| c.step > own.step && c.failure.is_none());
        let _ = writeln!(t);
        let _ = writeln!(t, "{}: halving the sweep's step moves the peak by {} % and the reduction by {} %; at the proposed step the peak is {} % off and the reduction {} % off.\n",
            model_label(model),
            half.map_or("–".into(), |c| f(100.0 * (c.peak_force / own.peak_force - 1.0), 2)),
            half.map_or("–".into(), |c| f(100.0 * (c.reduction / own.reduction - 1.0), 2)),
            proposed.map_or("–".into(), |c| f(100.0 * (c.peak_force / own.peak_force - 1.0), 1)),
            proposed.map_or("–".into(), |c| f(100.0 * (c.reduction / own.reduction - 1.0), 1)));
    }
}

#[cfg(test)]
mod tests {
    use super::{f, sig};

    #[test]
    fn small_numbers_keep_their_significant_digits() {
        // The report's claim 2 printed "departs by up to 0.000 m" for 3e-4 m.
        assert_eq!(f(3.04e-4, 3), "3.0e-4");
        assert_eq!(f(-2.5e-5, 3), "-2.5e-5");
        assert_eq!(f(0.0, 3), "0.000");
        assert_eq!(f(0.2897, 4), "0.2897");
        assert_eq!(f(0.0123, 3), "0.012");
        assert_eq!(f(f64::NAN, 3), "–");
        assert_eq!(sig(3.04e-4, 3), "3.04e-4");
        assert_eq!(sig(9.996e-4, 2), "0.0010");
        assert_eq!(sig(41234.0, 2), "41000");
        assert_eq!(sig(2.5e7, 2), "2.5e7");
        assert_eq!(sig(1.0, 3), "1.00");
    }
}
