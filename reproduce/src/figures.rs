//! The paper's figures redrawn from our runs, three models overlaid (one colour per model, in
//! the paper's order: modified dumbbell, lumped mass, ANCF).

use std::path::Path;

use super::investigation::{Investigation, Probe};
use super::simulations::{model_label, Layout, Run, Variation};
use super::sweep::SweepCase;
use tether_dae::config::ModelKind;
use tether_dae::output::plot::{draw, draw_panels, Legend, LinePlot, Series};
use tether_dae::output::snapshot::{self, Shape, View};
use tether_dae::solve::Record;
use tether_dae::Error;

/// Legend label of a run: the model, and where it stopped if it failed.
fn label(run: &Run) -> String {
    match &run.failure {
        None => model_label(run.model).to_string(),
        Some(_) => format!(
            "{} (stopped at t = {:.3} s)",
            model_label(run.model),
            run.t_reached()
        ),
    }
}

/// One series per run of `f(record)` for t ≤ `until`. A run without samples gives a series
/// with a single NaN point (skipped by the plotter) so that colours stay one per model.
fn series(runs: &[&Run], until: f64, f: impl Fn(&Record) -> f64) -> Vec<Series> {
    runs.iter()
        .map(|run| {
            let mut points: Vec<(f64, f64)> = run
                .records
                .iter()
                .filter(|r| r.t <= until + 1e-12)
                .map(|r| (r.t, f(r)))
                .collect();
            if points.is_empty() {
                points.push((f64::NAN, f64::NAN));
            }
            Series::new(label(run), points)
        })
        .collect()
}

/// The plot corner whose legend-sized box (35 % of the width, 30 % of the height of the data
/// range) holds the fewest samples, so that the legend hides as little as possible.
fn emptiest_corner(series: &[Series]) -> Legend {
    let pts: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect();
    if pts.is_empty() {
        return Legend::UpperRight;
    }
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in &pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let (w, h) = ((x1 - x0).max(1e-300), (y1 - y0).max(1e-300));
    let count = |right: bool, upper: bool| {
        pts.iter()
            .filter(|&&(x, y)| {
                let inx = if right {
                    x >= x1 - 0.35 * w
                } else {
                    x <= x0 + 0.35 * w
                };
                let iny = if upper {
                    y >= y1 - 0.3 * h
                } else {
                    y <= y0 + 0.3 * h
                };
                inx && iny
            })
            .count()
    };
    [
        (Legend::UpperRight, count(true, true)),
        (Legend::UpperLeft, count(false, true)),
        (Legend::LowerRight, count(true, false)),
        (Legend::LowerLeft, count(false, false)),
    ]
    .into_iter()
    .min_by_key(|&(_, n)| n)
    .map_or(Legend::UpperRight, |(l, _)| l)
}

fn suffix(variation: Variation) -> &'static str {
    match variation {
        Variation::Scenario => "",
        _ => " — separating start",
    }
}

/// One quantity of the target against time, the models overlaid.
#[allow(clippy::too_many_arguments)]
fn target_series(
    path: &Path,
    runs: &[&Run],
    layout: Layout,
    figure: &str,
    t_end: f64,
    what: &str,
    y_label: &str,
    value: impl Fn(&Record) -> f64,
) -> Result<(), Error> {
    let s = series(runs, t_end, value);
    let title = format!(
        "{figure}: {what}, {}{}",
        layout.name(),
        suffix(runs[0].variation)
    );
    let plot = LinePlot {
        legend: emptiest_corner(&s),
        ..LinePlot::new(&title, "time t (s)", y_label, &s)
    };
    draw(path, &plot)
}

/// Figs. 10/13: x of the target's centre of mass.
pub fn target_position(
    path: &Path,
    runs: &[&Run],
    layout: Layout,
    figure: &str,
    t_end: f64,
) -> Result<(), Error> {
    target_series(
        path,
        runs,
        layout,
        figure,
        t_end,
        "target centre of mass x",
        "target position x (m)",
        |r| r.target_position[0],
    )
}

/// Figs. 11/14: |ω| of the target.
pub fn target_omega(
    path: &Path,
    runs: &[&Run],
    layout: Layout,
    figure: &str,
    t_end: f64,
) -> Result<(), Error> {
    target_series(
        path,
        runs,
        layout,
        figure,
        t_end,
        "target angular velocity |ω|",
        "angular velocity |ω| (rad/s)",
        |r| r.target_omega_norm,
    )
}

/// Figs. 12/15: tether force at the chaser over the run and over the first `zoom` s; for the
/// sub-tether configuration also sub-tether 1's force at its anchor.
pub fn tether_force(
    path: &Path,
    runs: &[&Run],
    layout: Layout,
    figure: &str,
    t_end: f64,
    zoom: f64,
) -> Result<(), Error> {
    let main_full = series(runs, t_end, |r| r.tension_chaser);
    let main_zoom = series(runs, zoom, |r| r.tension_chaser);
    let sub = |r: &Record| r.sub_tensions.first().copied().unwrap_or(f64::NAN);
    let sub_full = series(runs, t_end, sub);
    let sub_zoom = series(runs, zoom, sub);
    let tail = suffix(runs[0].variation);
    let titles = [
        format!(
            "{figure}(a): main tether force at the chaser, {}{tail}",
            layout.name()
        ),
        format!("{figure}(b): the same, first {zoom} s"),
        format!("{figure}(c): sub-tether 1 force at its anchor"),
        format!("{figure}(d): the same, first {zoom} s"),
    ];
    let y = "axial force (N), tension > 0";
    fn panel<'a>(title: &'a str, y: &'a str, s: &'a [Series]) -> LinePlot<'a> {
        LinePlot {
            legend: emptiest_corner(s),
            ..LinePlot::new(title, "time t (s)", y, s)
        }
    }
    let mut panels = vec![
        panel(&titles[0], y, &main_full),
        panel(&titles[1], y, &main_zoom),
    ];
    if layout == Layout::SubTether {
        panels.push(panel(&titles[2], y, &sub_full));
        panels.push(panel(&titles[3], y, &sub_zoom));
    }
    draw_panels(path, &panels, 2)
}

/// Tables 2–3: rows = models, columns = snapshot times.
pub fn snapshots(
    path: &Path,
    runs: &[&Run],
    layout: Layout,
    table: &str,
    times: &[f64],
) -> Result<(), Error> {
    let rows: Vec<String> = runs
        .iter()
        .map(|r| model_label(r.model).to_string())
        .collect();
    let columns: Vec<String> = times.iter().map(|t| format!("t = {t} s")).collect();
    let mut cells: Vec<Option<Shape>> = Vec::new();
    for run in runs {
        for &t in times {
            cells.push(
                run.snapshots
                    .iter()
                    .find(|(ts, _)| (ts - t).abs() < 1e-9)
                    .map(|(_, s)| s.clone()),
            );
        }
    }
    let title = format!(
        "{table}: shape of the {} system{}",
        layout.name(),
        suffix(runs[0].variation)
    );
    let row_refs: Vec<&str> = rows.iter().map(String::as_str).collect();
    let col_refs: Vec<&str> = columns.iter().map(String::as_str).collect();
    snapshot::draw_grid(path, &title, &row_refs, &col_refs, &cells, View::default())
}

/// The investigation of the start: |ω|(t_end) against the initial stretch and against the
/// separation velocity, with the paper's value as a horizontal line.
pub fn investigation(path: &Path, inv: &Investigation) -> Result<(), Error> {
    let target = inv.settings.target_omega;
    let valid_or_nan = |p: &Probe| if p.valid() { p.omega_end } else { f64::NAN };
    let stretch_pts: Vec<(f64, f64)> = inv
        .stretch
        .iter()
        .filter_map(|p| match p.variation {
            Variation::Stretch(d) => Some((100.0 * d, valid_or_nan(p))),
            _ => None,
        })
        .collect();
    let contact_pts: Vec<(f64, f64)> = inv
        .stretch
        .iter()
        .filter(|p| p.contact)
        .filter_map(|p| match p.variation {
            Variation::Stretch(d) => Some((100.0 * d, p.omega_end.min(0.35))),
            _ => None,
        })
        .collect();
    // The paper's value as a horizontal line.
    let span = |pts: &[(f64, f64)]| {
        let lo = pts.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
        let hi = pts.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
        vec![(lo, target), (hi, target)]
    };
    // The legend goes where neither the samples nor the horizontal line are: the corner test
    // sees the line through 41 samples along it.
    let corner = |series: &[Series]| {
        let mut probe = series.to_vec();
        for s in probe.iter_mut().filter(|s| s.points.len() == 2) {
            let (a, b) = (s.points[0], s.points[1]);
            s.points = (0..=40)
                .map(|k| {
                    (
                        a.0 + (b.0 - a.0) * k as f64 / 40.0,
                        a.1 + (b.1 - a.1) * k as f64 / 40.0,
                    )
                })
                .collect();
        }
        emptiest_corner(&probe)
    };
    let mut a = vec![
        Series::new(
            format!("{} (no contact)", model_label(inv.settings.model)),
            stretch_pts.clone(),
        ),
        Series::new(format!("paper: {target} rad/s"), span(&stretch_pts)),
    ];
    if !contact_pts.is_empty() {
        a.push(Series::new(
            "bodies interpenetrate (value capped at 0.35)",
            contact_pts,
        ));
    }
    let sep = |layout: Layout| -> Vec<(f64, f64)> {
        inv.separation
            .iter()
            .filter(|p| p.layout == layout)
            .filter_map(|p| match p.variation {
                Variation::Separation(v) => Some((v, valid_or_nan(p))),
                _ => None,
            })
            .collect()
    };
    let single = sep(Layout::Single);
    let mut b = vec![
        Series::new(
            format!("{}, single tether", model_label(inv.settings.model)),
            single.clone(),
        ),
        Series::new(format!("paper: {target} rad/s"), span(&single)),
        Series::new(
            format!("{}, sub-tether", model_label(inv.settings.model)),
            sep(Layout::SubTether),
        ),
    ];
    if let Some(v) = inv.matching_velocity {
        b.push(Series::new(format!("v* = {v:.4} m/s"), vec![(v, target)]));
    }
    let t = inv.settings.t_end;
    let ya = format!("target |ω| at t = {t} s (rad/s)");
    let ta = "(a) single tether: initial stretch, bodies at rest";
    let tb = "(b) target separating from the chaser (1 cm stretch)";
    let mut panels = Vec::new();
    if !stretch_pts.is_empty() {
        panels.push(LinePlot {
            markers: true,
            legend: corner(&a),
            ..LinePlot::new(ta, "initial stretch of the tether (cm)", &ya, &a)
        });
    }
    if !single.is_empty() && b.iter().all(|s| !s.points.is_empty()) {
        panels.push(LinePlot {
            markers: true,
            legend: corner(&b),
            ..LinePlot::new(tb, "separation velocity v (m/s)", &ya, &b)
        });
    }
    if panels.is_empty() {
        return Ok(());
    }
    draw_panels(path, &panels, 2)
}

fn sweep_series(
    cases: &[SweepCase],
    models: &[ModelKind],
    f: impl Fn(&SweepCase) -> f64,
) -> Vec<Series> {
    models
        .iter()
        .map(|&m| {
            let mut pts: Vec<(f64, f64)> = cases
                .iter()
                .filter(|c| c.model == m)
                .map(|c| (c.rate, if c.failure.is_none() { f(c) } else { f64::NAN }))
                .collect();
            if pts.is_empty() {
                pts.push((f64::NAN, f64::NAN));
            }
            Series::new(model_label(m), pts)
        })
        .collect()
}

/// Fig. 18: impact (largest chaser-end) force against ω₀, linear and log–log.
pub fn impact_force(
    path: &Path,
    cases: &[SweepCase],
    models: &[ModelKind],
    t_end: f64,
) -> Result<(), Error> {
    let s = sweep_series(cases, models, |c| c.peak_force);
    let ta = format!("Fig. 18(a): impact force on the chaser over {t_end} s");
    let tb = "Fig. 18(b): the same, log–log".to_string();
    let x = "initial angular velocity of the target ω₀ (rad/s)";
    let y = "largest chaser-end tether force (N)";
    let panels = [
        LinePlot {
            markers: true,
            legend: Legend::UpperLeft,
            ..LinePlot::new(&ta, x, y, &s)
        },
        LinePlot {
            markers: true,
            log_x: true,
            log_y: true,
            legend: Legend::UpperLeft,
            ..LinePlot::new(&tb, x, y, &s)
        },
    ];
    draw_panels(path, &panels, 2)
}

/// Fig. 19: reduction of the target's angular velocity against ω₀, over the run and over the
/// early horizon.
pub fn omega_reduction(
    path: &Path,
    cases: &[SweepCase],
    models: &[ModelKind],
    t_end: f64,
    early: f64,
) -> Result<(), Error> {
    let whole = sweep_series(cases, models, |c| c.reduction);
    let first = sweep_series(cases, models, |c| c.reduction_early);
    let ta = format!("Fig. 19(a): reduction of the target's |ω| over {t_end} s");
    let tb = format!("Fig. 19(b): the same over the first {early} s");
    let x = "initial angular velocity of the target ω₀ (rad/s)";
    let yb = format!("ω₀ − |ω|({early} s) (rad/s)");
    let mut panels = vec![LinePlot {
        markers: true,
        legend: Legend::UpperLeft,
        ..LinePlot::new(&ta, x, "ω₀ − |ω|(t_end) (rad/s)", &whole)
    }];
    if early < t_end {
        panels.push(LinePlot {
            markers: true,
            legend: Legend::UpperLeft,
            ..LinePlot::new(&tb, x, &yb, &first)
        });
    }
    draw_panels(path, &panels, 2)
}
