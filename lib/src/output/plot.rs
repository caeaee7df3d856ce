//! Line plots drawn with plotters into PNG files.
//!
//! One [`LinePlot`] is a titled chart with labelled axes (linear or logarithmic), one line per
//! [`Series`] in distinct colours (the ten-colour "tab10" palette, cycled), and a legend.
//! [`draw`] writes one chart, [`draw_panels`] a grid of charts (e.g. panels (a) and (b) of the
//! paper's Figs. 16–17) into one image.
//!
//! Text uses the DejaVu Sans font compiled into the crate (`assets/DejaVuSans.ttf`, registered
//! once with plotters' `ab_glyph` backend as the "sans-serif" family), so drawing depends on no
//! system font.
//!
//! Data handling: non-finite points (and, on a logarithmic axis, non-positive coordinates) are
//! skipped and break the line there; a plot without series, a series without points, or a
//! plot with no drawable point at all is an [`Error::Plot`], never a panic — unless the plot
//! carries a [`LinePlot::when_empty`] note, which is then written on its panel instead.
//!
//! ```no_run
//! use tether_dae::output::plot::{draw, LinePlot, Series};
//! let s = [Series::new("x²", (0..50).map(|i| (i as f64, (i * i) as f64)).collect())];
//! draw(std::path::Path::new("square.png"), &LinePlot::new("Square", "x (m)", "y (m²)", &s))?;
//! # Ok::<(), tether_dae::Error>(())
//! ```

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::Error;

/// Width of one chart, pixels.
pub const WIDTH: u32 = 1000;
/// Height of one chart, pixels.
pub const HEIGHT: u32 = 650;

/// The font family name under which the bundled font is registered.
/// Font family under which the bundled font is registered.
pub(crate) const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// The "tab10" palette (matplotlib's default cycle): ten colours distinct on white.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// One line of a plot: a legend label and its (x, y) points in drawing order.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// Points (x, y).
    pub points: Vec<(f64, f64)>,
}

impl Series {
    /// A series with the given label and points.
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
        }
    }
}

/// Where the legend goes inside the plotting area.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Legend {
    /// Upper right corner (default).
    #[default]
    UpperRight,
    /// Upper left corner.
    UpperLeft,
    /// Lower right corner.
    LowerRight,
    /// Lower left corner.
    LowerLeft,
    /// No legend.
    Hidden,
}

/// One chart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinePlot<'a> {
    /// Title above the chart.
    pub title: &'a str,
    /// Horizontal axis label, with units.
    pub x_label: &'a str,
    /// Vertical axis label, with units.
    pub y_label: &'a str,
    /// The lines.
    pub series: &'a [Series],
    /// Logarithmic horizontal axis (decades).
    pub log_x: bool,
    /// Logarithmic vertical axis (decades).
    pub log_y: bool,
    /// Mark every point with a small filled circle as well as joining them.
    pub markers: bool,
    /// Legend placement.
    pub legend: Legend,
    /// What the panel says, in place of a chart, when it has nothing to draw (no series, or no
    /// drawable point); `None` makes that an error.
    pub when_empty: Option<&'a str>,
}

impl<'a> LinePlot<'a> {
    /// A chart with linear axes, lines without markers and the legend at the upper right.
    pub fn new(title: &'a str, x_label: &'a str, y_label: &'a str, series: &'a [Series]) -> Self {
        Self {
            title,
            x_label,
            y_label,
            series,
            log_x: false,
            log_y: false,
            markers: false,
            legend: Legend::UpperRight,
            when_empty: None,
        }
    }
}

/// Draws one chart of [`WIDTH`] × [`HEIGHT`] pixels into the PNG file `path`.
///
/// # Errors
/// [`Error::Plot`] for a plot without drawable data or a failure of the backend (e.g. the
/// directory does not exist).
pub fn draw(path: &Path, plot: &LinePlot) -> Result<(), Error> {
    draw_panels(path, std::slice::from_ref(plot), 1)
}

/// Draws `panels` on a grid of `columns` columns (rows as needed), each panel
/// [`WIDTH`] × [`HEIGHT`] pixels, into the PNG file `path`.
///
/// # Errors
/// [`Error::Plot`] if there are no panels, `columns` is 0, a panel has no drawable data, or
/// the backend fails.
pub fn draw_panels(path: &Path, panels: &[LinePlot], columns: usize) -> Result<(), Error> {
    let fail = |reason: String| Error::Plot {
        path: PathBuf::from(path),
        reason,
    };
    if panels.is_empty() {
        return Err(fail("no panels to draw".into()));
    }
    if columns == 0 {
        return Err(fail("the number of columns must be at least 1".into()));
    }
    let columns = columns.min(panels.len());
    let rows = panels.len().div_ceil(columns);
    let prepared: Vec<Option<Prepared>> = panels
        .iter()
        .map(|p| match (prepare(p), p.when_empty) {
            (Ok(data), _) => Ok(Some(data)),
            (Err(_), Some(_)) => Ok(None),
            (Err(e), None) => Err(e),
        })
        .collect::<Result<_, String>>()
        .map_err(fail)?;
    register_font().map_err(fail)?;

    let size = (WIDTH * columns as u32, HEIGHT * rows as u32);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
    let areas = root.split_evenly((rows, columns));
    for ((area, plot), data) in areas.iter().zip(panels).zip(&prepared) {
        match data {
            Some(data) => draw_one(area, plot, data),
            None => draw_note(area, plot),
        }
        .map_err(fail)?;
    }
    root.present().map_err(|e| fail(e.to_string()))?;
    Ok(())
}

/// Registers the bundled font once; every later call returns the first result.
pub(crate) fn register_font() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            for style in [FontStyle::Normal, FontStyle::Bold] {
                plotters::style::register_font(FONT, style, FONT_BYTES)
                    .map_err(|_| "the bundled font assets/DejaVuSans.ttf is invalid".to_string())?;
            }
            Ok(())
        })
        .clone()
}

/// A plot's drawable data: per series, its runs of consecutive valid points; and the ranges.
struct Prepared {
    runs: Vec<Vec<Vec<(f64, f64)>>>,
    x: (f64, f64),
    y: (f64, f64),
}

fn prepare(plot: &LinePlot) -> Result<Prepared, String> {
    if plot.series.is_empty() {
        return Err(format!("plot '{}' has no series", plot.title));
    }
    let valid = |v: f64, log: bool| v.is_finite() && (!log || v > 0.0);
    let mut runs = Vec::with_capacity(plot.series.len());
    let (mut x, mut y) = (
        (f64::INFINITY, f64::NEG_INFINITY),
        (f64::INFINITY, f64::NEG_INFINITY),
    );
    for s in plot.series {
        if s.points.is_empty() {
            return Err(format!(
                "series '{}' of plot '{}' has no points",
                s.label, plot.title
            ));
        }
        let mut series_runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
        for &(px, py) in &s.points {
            if valid(px, plot.log_x) && valid(py, plot.log_y) {
                x = (x.0.min(px), x.1.max(px));
                y = (y.0.min(py), y.1.max(py));
                if let Some(run) = series_runs.last_mut() {
                    run.push((px, py));
                }
            } else if series_runs.last().is_some_and(|r| !r.is_empty()) {
                series_runs.push(Vec::new());
            }
        }
        series_runs.retain(|r| !r.is_empty());
        runs.push(series_runs);
    }
    if !(x.0 <= x.1 && y.0 <= y.1) {
        return Err(format!(
            "plot '{}' has no drawable point (all non-finite{})",
            plot.title,
            if plot.log_x || plot.log_y {
                " or non-positive on a logarithmic axis"
            } else {
                ""
            }
        ));
    }
    Ok(Prepared {
        runs,
        x: axis_range(x, plot.log_x),
        y: axis_range(y, plot.log_y),
    })
}

/// A linear range padded by 5 % (a degenerate one widened). A logarithmic range spanning at
/// least a decade is padded by a factor 1.15 at each end; a narrower one is widened to whole
/// decades, so that the axis always shows at least two labelled powers of ten.
fn axis_range((lo, hi): (f64, f64), log: bool) -> (f64, f64) {
    if log {
        if hi >= 10.0 * lo {
            return (lo / 1.15, hi * 1.15);
        }
        let a = lo.log10().floor();
        let mut b = hi.log10().ceil();
        if b <= a + 1.0 {
            b = a + 1.0;
        }
        (10f64.powf(a), 10f64.powf(b))
    } else {
        let span = hi - lo;
        if span > 0.0 {
            (lo - 0.05 * span, hi + 0.05 * span)
        } else {
            let pad = if lo != 0.0 { 0.1 * lo.abs() } else { 1.0 };
            (lo - pad, hi + pad)
        }
    }
}

/// Tick label: plain for magnitudes in [10⁻³, 10⁵), otherwise scientific with at most four
/// significant digits (1e-5, 2.5e7).
fn tick_label(v: &f64) -> String {
    let a = v.abs();
    if *v == 0.0 {
        "0".into()
    } else if (1e-3..1e5).contains(&a) {
        let s = format!("{v:.6}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        // `{:.3e}` rounds the mantissa correctly (9.9999999e-4 → 1.000e-3).
        let s = format!("{v:.3e}");
        match s.split_once('e') {
            Some((m, e)) => format!("{}e{e}", m.trim_end_matches('0').trim_end_matches('.')),
            None => s,
        }
    }
}

/// A panel with nothing to draw: its title and its [`LinePlot::when_empty`] note, centred.
fn draw_note<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    plot: &LinePlot,
) -> Result<(), String> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let (w, h) = area.dim_in_pixel();
    let centred = |size| {
        TextStyle::from((FONT, size).into_font()).pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Center,
            plotters::style::text_anchor::VPos::Center,
        ))
    };
    let (x, y) = (w as i32 / 2, h as i32 / 2);
    area.draw(&Text::new(plot.title, (x, 30), centred(26)))
        .map_err(err)?;
    area.draw(&Text::new(
        plot.when_empty.unwrap_or("nothing to show"),
        (x, y),
        centred(21),
    ))
    .map_err(err)?;
    Ok(())
}

fn draw_one<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    plot: &LinePlot,
    data: &Prepared,
) -> Result<(), String> {
    let (x0, x1) = data.x;
    let (y0, y1) = data.y;
    match (plot.log_x, plot.log_y) {
        (false, false) => chart(
            area,
            plot,
            data,
            RangedCoordf64::from(x0..x1),
            RangedCoordf64::from(y0..y1),
        ),
        (true, false) => chart(
            area,
            plot,
            data,
            LogCoord::from((x0..x1).log_scale()),
            RangedCoordf64::from(y0..y1),
        ),
        (false, true) => chart(
            area,
            plot,
            data,
            RangedCoordf64::from(x0..x1),
            LogCoord::from((y0..y1).log_scale()),
        ),
        (true, true) => chart(
            area,
            plot,
            data,
            LogCoord::from((x0..x1).log_scale()),
            LogCoord::from((y0..y1).log_scale()),
        ),
    }
}

fn chart<DB, X, Y>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    plot: &LinePlot,
    data: &Prepared,
    x: X,
    y: Y,
) -> Result<(), String>
where
    DB: DrawingBackend,
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let mut chart = ChartBuilder::on(area)
        .caption(plot.title, (FONT, 26))
        .margin(16)
        .x_label_area_size(60)
        .y_label_area_size(95)
        .build_cartesian_2d(x, y)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(plot.x_label)
        .y_desc(plot.y_label)
        .axis_desc_style((FONT, 21))
        .label_style((FONT, 17))
        .x_label_formatter(&tick_label)
        .y_label_formatter(&tick_label)
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(210, 210, 210))
        // plotters' light lines on a log axis crowd into grey bands; the labelled key points
        // (1, 2, …, 9 × each decade when room allows) are grid enough there.
        .x_max_light_lines(if plot.log_x { 0 } else { 4 })
        .y_max_light_lines(if plot.log_y { 0 } else { 4 })
        .draw()
        .map_err(err)?;
    for (index, (series, runs)) in plot.series.iter().zip(&data.runs).enumerate() {
        let colour = PALETTE[index % PALETTE.len()];
        let line = colour.stroke_width(2);
        for (r, run) in runs.iter().enumerate() {
            let drawn = chart
                .draw_series(LineSeries::new(run.iter().copied(), line))
                .map_err(err)?;
            if r == 0 {
                drawn.label(series.label.as_str()).legend(move |(lx, ly)| {
                    PathElement::new(vec![(lx, ly), (lx + 24, ly)], colour.stroke_width(3))
                });
            }
            if plot.markers {
                chart
                    .draw_series(run.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                    .map_err(err)?;
            }
        }
    }
    let position = match plot.legend {
        Legend::UpperRight => SeriesLabelPosition::UpperRight,
        Legend::UpperLeft => SeriesLabelPosition::UpperLeft,
        Legend::LowerRight => SeriesLabelPosition::LowerRight,
        Legend::LowerLeft => SeriesLabelPosition::LowerLeft,
        Legend::Hidden => return Ok(()),
    };
    chart
        .configure_series_labels()
        .position(position)
        .label_font((FONT, 17))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .margin(10)
        .draw()
        .map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    // Reference: the documented rules of `axis_range` (decades, factor 1.15, 5 % padding).
    #[test]
    fn log_range_is_widened_to_whole_decades() {
        assert_eq!(axis_range((2e-5, 3e-5), true), (1e-5, 1e-4));
        assert_eq!(axis_range((5.0, 5.0), true), (1.0, 10.0));
        assert_eq!(axis_range((1.0, 200.0), true), (1.0 / 1.15, 200.0 * 1.15));
        assert_eq!(axis_range((0.0, 10.0), false), (-0.5, 10.5));
    }

    // Reference: the documented label formats.
    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(&1e-5), "1e-5");
        assert_eq!(tick_label(&9.999999999e-5), "1e-4");
        assert_eq!(tick_label(&2.5e7), "2.5e7");
        assert_eq!(tick_label(&0.01), "0.01");
        assert_eq!(tick_label(&250.0), "250");
        assert_eq!(tick_label(&0.0), "0");
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("tether-dae-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    // Reference: the documented data handling (skip non-finite / non-positive-on-log points,
    // errors for empty input); the PNG signature is the 8 bytes of the PNG specification.
    #[test]
    fn draws_pngs_and_rejects_empty_input() {
        let gappy = [
            Series::new(
                "with gaps",
                vec![
                    (1.0, 1.0),
                    (2.0, f64::NAN),
                    (3.0, 0.0),
                    (4.0, 2.0),
                    (f64::INFINITY, 1.0),
                ],
            ),
            Series::new(
                "line",
                (1..20).map(|i| (i as f64, 0.1 * i as f64)).collect(),
            ),
        ];
        let path = scratch("gaps.png");
        let mut plot = LinePlot::new("gaps", "x (m)", "y (m)", &gappy);
        draw(&path, &plot).unwrap();
        plot.log_x = true;
        plot.log_y = true;
        plot.markers = true;
        draw_panels(&path, &[plot, plot, plot], 2).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");

        let fails = |panels: &[LinePlot], columns: usize, needle: &str| match draw_panels(
            &scratch("bad.png"),
            panels,
            columns,
        ) {
            Err(Error::Plot { reason, .. }) => assert!(reason.contains(needle), "{reason}"),
            other => panic!("expected a plot error containing {needle:?}, got {other:?}"),
        };
        let empty = [Series::new("nothing", vec![])];
        fails(&[LinePlot::new("t", "x", "y", &empty)], 1, "nothing");
        fails(&[LinePlot::new("none", "x", "y", &[])], 1, "no series");
        let nan = [Series::new("nan", vec![(f64::NAN, 1.0)])];
        fails(
            &[LinePlot::new("all nan", "x", "y", &nan)],
            1,
            "no drawable point",
        );
        fails(&[], 1, "no panels");
        fails(&[LinePlot::new("t", "x", "y", &gappy)], 0, "columns");
        let negative = [Series::new("neg", vec![(1.0, -1.0), (2.0, -2.0)])];
        let log = LinePlot {
            log_y: true,
            ..LinePlot::new("neg", "x", "y", &negative)
        };
        fails(&[log], 1, "logarithmic");
        let noted = LinePlot {
            when_empty: Some("no run to show"),
            ..LinePlot::new("none", "x", "y", &[])
        };
        let noted_nan = LinePlot {
            when_empty: Some("no drawable point"),
            ..LinePlot::new("all nan", "x", "y", &nan)
        };
        draw_panels(&path, &[noted, noted_nan, plot], 3).unwrap();
        let _ = std::fs::remove_dir_all(path.parent().unwrap());
    }
}
