//! PNG figures: learning curves, start scatters and input partitions (plotters, with an
//! embedded DejaVu font so nothing depends on the machine's fonts).

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

/// A figure could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("plot {path}: {reason}")]
pub struct PlotError {
    /// The PNG being written.
    pub path: String,
    /// What went wrong.
    pub reason: String,
}

/// One line of a line chart.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
}

const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

fn ensure_font() {
    static FONT: Once = Once::new();
    FONT.call_once(|| {
        // The bytes are a valid TTF shipped by the `dejavu` crate; a failure here would be
        // a build problem, and text drawing then reports it as a plot error.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

fn err(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> PlotError + '_ {
    move |e| PlotError {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// The chart type every figure draws on: f64 × f64 axes on a PNG.
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A white figure with a title and labelled axes over `x` × `y`.
fn axes<'a, 'b>(
    root: &'a DrawingArea<BitMapBackend<'b>, Shift>,
    path: &Path,
    title: &str,
    (x_label, x): (&str, std::ops::Range<f64>),
    (y_label, y): (&str, std::ops::Range<f64>),
) -> Result<Chart<'a, 'b>, PlotError> {
    ensure_font();
    let e = err(path);
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 20))
        .margin(14)
        .x_label_area_size(44)
        .y_label_area_size(56)
        .build_cartesian_2d(x, y)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|x| e(&x))?;
    Ok(chart)
}

/// A line chart of success rate (%) against trial number.
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    x_max: f64,
    series: &[Series],
) -> Result<(), PlotError> {
    curves(
        path,
        title,
        (x_label, 0.0..x_max),
        (y_label, 0.0..100.0),
        series,
    )
}

/// A scatter plot of (x, y) points in degrees.
pub fn scatter(
    path: &Path,
    title: &str,
    (x_label, x_range): (&str, f64),
    (y_label, y_range): (&str, f64),
    points: &[(f64, f64)],
) -> Result<(), PlotError> {
    let e = err(path);
    let root = BitMapBackend::new(path, (800, 600)).into_drawing_area();
    let mut chart = axes(
        &root,
        path,
        title,
        (x_label, -x_range..x_range),
        (y_label, -y_range..y_range),
    )?;
    chart
        .draw_series(
            points
                .iter()
                .map(|&p| Circle::new(p, 2, COLOURS[0].mix(0.5).filled())),
        )
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))
}

/// The component-wise input partition as the slides draw it: one dot per unit at
/// (goal weight, hitch weight), lines joining topological neighbours, in degrees.
pub fn partition(
    path: &Path,
    title: &str,
    goal_weights: &[f64],
    hitch_weights: &[f64],
    range_deg: (f64, f64),
) -> Result<(), PlotError> {
    let e = err(path);
    let root = BitMapBackend::new(path, (720, 640)).into_drawing_area();
    let mut chart = axes(
        &root,
        path,
        title,
        ("goal angle (deg)", -range_deg.0..range_deg.0),
        ("hitch angle (deg)", -range_deg.1..range_deg.1),
    )?;
    let line = COLOURS[0].stroke_width(1);
    for &h in hitch_weights {
        let row: Vec<(f64, f64)> = goal_weights.iter().map(|&g| (g, h)).collect();
        chart
            .draw_series(LineSeries::new(row, line))
            .map_err(|x| e(&x))?;
    }
    for &g in goal_weights {
        let col: Vec<(f64, f64)> = hitch_weights.iter().map(|&h| (g, h)).collect();
        chart
            .draw_series(LineSeries::new(col, line))
            .map_err(|x| e(&x))?;
    }
    chart
        .draw_series(
            goal_weights
                .iter()
                .flat_map(|&g| hitch_weights.iter().map(move |&h| (g, h)))
                .map(|p| Circle::new(p, 4, COLOURS[1].filled())),
        )
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))
}

/// A line chart over explicit axis ranges.
pub fn curves(
    path: &Path,
    title: &str,
    (x_label, x): (&str, std::ops::Range<f64>),
    (y_label, y): (&str, std::ops::Range<f64>),
    series: &[Series],
) -> Result<(), PlotError> {
    let e = err(path);
    let root = BitMapBackend::new(path, (960, 600)).into_drawing_area();
    let mut chart = axes(&root, path, title, (x_label, x), (y_label, y))?;
    for (i, s) in series.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        chart
            .draw_series(LineSeries::new(
                s.points.iter().copied(),
                colour.stroke_width(2),
            ))
            .map_err(|x| e(&x))?
            .label(s.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 15))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))
}

/// A circle in data coordinates, as a polygon (plotters' circles are sized in pixels).
fn disc(x: f64, y: f64, r: f64) -> Vec<(f64, f64)> {
    (0..48)
        .map(|i| {
            let a = i as f64 / 48.0 * std::f64::consts::TAU;
            (x + r * a.cos(), y + r * a.sin())
        })
        .collect()
}

/// The navigation arena from above: obstacles (red), the target (green) and robot paths,
/// in mm.
pub fn arena_paths(
    path: &Path,
    title: &str,
    (width, height): (f64, f64),
    obstacles: &[(f64, f64, f64)],
    (target, goal_radius): ((f64, f64), f64),
    paths: &[Series],
) -> Result<(), PlotError> {
    let e = err(path);
    let root = BitMapBackend::new(path, (760, 720)).into_drawing_area();
    let mut chart = axes(
        &root,
        path,
        title,
        ("x (mm)", 0.0..width),
        ("y (mm)", 0.0..height),
    )?;
    for &(x, y, r) in obstacles {
        chart
            .draw_series(std::iter::once(Polygon::new(
                disc(x, y, r),
                RGBColor(214, 39, 40).filled(),
            )))
            .map_err(|x| e(&x))?;
    }
    chart
        .draw_series(std::iter::once(Polygon::new(
            disc(target.0, target.1, goal_radius),
            RGBColor(44, 160, 44).mix(0.6).filled(),
        )))
        .map_err(|x| e(&x))?;
    for (i, s) in paths.iter().enumerate() {
        let colour = [RGBColor(110, 110, 110), BLACK, COLOURS[0], COLOURS[3]][i % 4];
        chart
            .draw_series(LineSeries::new(
                s.points.iter().copied(),
                colour.stroke_width(2),
            ))
            .map_err(|x| e(&x))?
            .label(s.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 15))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))
}

/// A y axis range that holds every point of `series`, padded by 5 %.
pub fn y_range(series: &[Series]) -> std::ops::Range<f64> {
    let (lo, hi) = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), y| {
            (lo.min(y), hi.max(y))
        });
    if lo.is_finite() && hi > lo {
        let pad = (hi - lo) * 0.05;
        lo - pad..hi + pad
    } else {
        -1.0..1.0
    }
}
