//! The PNG plots of omm (plotters, bitmap backend), one module for all:
//!
//! * [`line_plot`]: linear axes, e.g. the tracking errors against time of
//!   `omm sim` and `omm run` (the paper's Figs. 5–8).
//! * [`percentile_plot`]: latency against percentile in HdrHistogram's
//!   convention — x = 1 / (1 − p) on a log axis, ticks labelled 0 %, 90 %, 99 %,
//!   99.9 %, …; y logarithmic in µs with 1-2-5 ticks — one curve per
//!   histogram, omm and its baselines overlaid (`omm bench`).
//! * [`scaling_plot`]: step cost against RBF node count (log-log, ticks at
//!   the measured node counts; `omm bench`).
//!
//! All three draw [`Curve`]s the same way and put the legend in the same place.

use plotters::prelude::*;
use std::path::Path;

/// A colour (plotters' RGB).
pub type Rgb = RGBColor;

/// One curve.
#[derive(Debug, Clone)]
pub struct Curve {
    /// Legend text.
    pub label: String,
    /// `(x, y)` points.
    pub points: Vec<(f64, f64)>,
    /// Colour.
    pub color: RGBColor,
    /// Dashed (e.g. the baseline, or under load).
    pub dashed: bool,
    /// Draw a marker and its value at each point (the value below the
    /// point when `labels_below`, else above).
    pub markers: bool,
    /// See `markers`.
    pub labels_below: bool,
}

impl Curve {
    /// A plain solid line without markers.
    pub fn line(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Self {
            label: label.into(),
            points,
            color,
            dashed: false,
            markers: false,
            labels_below: false,
        }
    }
}

/// omm blue, baseline red, omm under load light blue, baseline under load orange, grey.
pub const OMM: RGBColor = RGBColor(31, 119, 180);
/// Baseline colour.
pub const BASELINE: RGBColor = RGBColor(214, 39, 40);
/// omm under load.
pub const OMM_LOAD: RGBColor = RGBColor(23, 190, 207);
/// Baseline under load.
pub const BASELINE_LOAD: RGBColor = RGBColor(255, 127, 14);
/// A reference line.
pub const REFERENCE: RGBColor = RGBColor(110, 110, 110);

/// Palette of curves without a role (blue, red, green, orange, purple).
pub const COLORS: [RGBColor; 5] = [
    OMM,
    BASELINE,
    RGBColor(44, 160, 44),
    BASELINE_LOAD,
    RGBColor(148, 103, 189),
];

/// Size of every plot [px].
const SIZE: (u32, u32) = (1200, 720);

/// `100 (1 − 10^−k)` %, e.g. 3 → "99.9%".
pub fn percent_label(k: f64) -> String {
    match k.round() as i32 {
        i32::MIN..=0 => "0%".into(),
        1 => "90%".into(),
        2 => "99%".into(),
        k => format!("99.{}%", "9".repeat(k as usize - 2)),
    }
}

/// A latency in µs as "20 µs", "1.5 ms", "0.5 µs".
pub fn duration_label(us: f64) -> String {
    let trim = |v: f64| {
        let s = format!("{v:.2}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    };
    if us >= 1000.0 {
        format!("{} ms", trim(us / 1000.0))
    } else {
        format!("{} µs", trim(us))
    }
}

/// 1-2-5 ticks covering `[lo, hi]` (log axis).
fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let mut ticks = Vec::new();
    let (e0, e1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    for e in e0..=e1 {
        for m in [1.0, 2.0, 5.0] {
            let v = m * 10f64.powi(e);
            if v >= lo * 0.999 && v <= hi * 1.001 {
                ticks.push(v);
            }
        }
    }
    if ticks.len() < 3 {
        for e in e0..=e1 {
            for m in [3.0, 4.0, 6.0, 7.0, 8.0, 9.0] {
                let v = m * 10f64.powi(e);
                if v >= lo && v <= hi {
                    ticks.push(v);
                }
            }
        }
        ticks.sort_by(f64::total_cmp);
    }
    ticks
}

fn y_range(curves: &[Curve]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for c in curves {
        for &(_, y) in &c.points {
            if y.is_finite() && y > 0.0 {
                lo = lo.min(y);
                hi = hi.max(y);
            }
        }
    }
    if !lo.is_finite() {
        return (1.0, 10.0);
    }
    // Keep the extremes off the frame.
    let (lo, hi) = (lo / 1.12, hi * 1.12);
    // Round outwards to the 1-2-5 grid so the extremes sit on ticks.
    let down = |v: f64| {
        let e = 10f64.powf(v.log10().floor());
        [5.0, 2.0, 1.0]
            .iter()
            .map(|m| m * e)
            .find(|t| *t <= v)
            .unwrap_or(e)
    };
    let up = |v: f64| {
        let e = 10f64.powf(v.log10().floor());
        [1.0, 2.0, 5.0, 10.0]
            .iter()
            .map(|m| m * e)
            .find(|t| *t >= v)
            .unwrap_or(10.0 * e)
    };
    let (lo, hi) = (down(lo), up(hi));
    if hi <= lo {
        (lo, lo * 10.0)
    } else {
        (lo, hi)
    }
}

/// Draws the curves (and their legend entries) into a chart; `$log_y`:
/// points with y ≤ 0 are left out (they have no place on a log axis).
macro_rules! draw_curves {
    ($chart:expr, $curves:expr, $err:expr, $log_y:expr) => {{
        for c in $curves {
            let pts: Vec<(f64, f64)> = c
                .points
                .iter()
                .copied()
                .filter(|(x, y): &(f64, f64)| {
                    x.is_finite() && y.is_finite() && (!$log_y || *y > 0.0)
                })
                .collect();
            if pts.is_empty() {
                continue;
            }
            let color = c.color;
            let width = if c.dashed { 2 } else { 3 };
            let style = color.stroke_width(width);
            let dashed = c.dashed;
            let anno = if dashed {
                $chart
                    .draw_series(DashedLineSeries::new(pts.clone(), 10, 6, style))
                    .map_err(|e| $err(&e))?
            } else {
                $chart
                    .draw_series(LineSeries::new(pts.clone(), style))
                    .map_err(|e| $err(&e))?
            };
            anno.label(c.label.clone()).legend(move |(x, y)| {
                if dashed {
                    plotters::element::DashedPathElement::new(
                        vec![(x, y), (x + 24, y)],
                        6,
                        4,
                        color.stroke_width(width),
                    )
                    .into_dyn()
                } else {
                    PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(width))
                        .into_dyn()
                }
            });
            if c.markers {
                $chart
                    .draw_series(pts.iter().map(|p| Circle::new(*p, 5, color.filled())))
                    .map_err(|e| $err(&e))?;
                // The value beside each marker.
                let below = c.labels_below;
                $chart
                    .draw_series(pts.iter().map(|p| {
                        EmptyElement::at(*p)
                            + Text::new(
                                duration_label(p.1),
                                (10, if below { 6 } else { -22 }),
                                ("sans-serif", 16).into_font().color(&color),
                            )
                    }))
                    .map_err(|e| $err(&e))?;
            }
        }
    }};
}

/// The legend of every plot: upper left, on a white, framed box.
fn draw_legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB: DrawingBackend + 'a,
    CT: CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", 18))
        .margin(12)
        .draw()
}

/// `(x0, x1, y0, y1)` of the finite points, y padded by 5 %.
fn linear_bounds(curves: &[Curve]) -> (f64, f64, f64, f64) {
    let mut b = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for c in curves {
        for &(x, y) in &c.points {
            if !x.is_finite() || !y.is_finite() {
                continue;
            }
            b.0 = b.0.min(x);
            b.1 = b.1.max(x);
            b.2 = b.2.min(y);
            b.3 = b.3.max(y);
        }
    }
    if !b.0.is_finite() {
        return (0.0, 1.0, 0.0, 1.0);
    }
    if b.1 <= b.0 {
        b.1 = b.0 + 1.0;
    }
    if b.3 <= b.2 {
        let pad = if b.2.abs() > 0.0 {
            b.2.abs() * 0.1
        } else {
            1.0
        };
        b.2 -= pad;
        b.3 += pad;
    }
    let pad = 0.05 * (b.3 - b.2);
    b.2 -= pad;
    b.3 += pad;
    b
}

/// Draws `curves` on linear axes with a title and axis labels.
pub fn line_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    curves: &[Curve],
) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (x0, x1, y0, y1) = linear_bounds(curves);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 26))
        .margin(20)
        .margin_right(60)
        .x_label_area_size(60)
        .y_label_area_size(95)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 18))
        .axis_desc_style(("sans-serif", 19))
        .draw()
        .map_err(|e| err(&e))?;
    draw_curves!(chart, curves, err, false);
    draw_legend(&mut chart).map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// A span of time marked on an error plot (a Hold, the safe state, a fault).
#[derive(Debug, Clone, PartialEq)]
pub struct Span {
    /// Start and end [s].
    pub t: (f64, f64),
    /// Legend text (the first span of each label is named).
    pub label: String,
}

/// The tracking-error plot: two panels.
///
/// * Top: the error against time, linear, with the start-up transient; a
///   dashed vertical line at `settle_s`.
/// * Bottom: `|error|` from `settle_s` on, on a log axis, so the
///   steady-state error (1e-2 rad and below) is visible beside a transient
///   of tens of rad.
///
/// Both mark `events` as shaded spans (Hold / safe state), so a spike can be
/// told from a stall.
pub fn error_plot(
    path: &Path,
    title: &str,
    y_label: &str,
    curves: &[Curve],
    settle_s: f64,
    events: &[Span],
) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let root = BitMapBackend::new(path, (SIZE.0, SIZE.1 * 3 / 2)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = root
        .titled(title, ("sans-serif", 26))
        .map_err(|e| err(&e))?;
    let (top, bottom) = root.split_vertically(SIZE.1 * 3 / 4);
    let (x0, x1, y0, y1) = linear_bounds(curves);
    let event_color = RGBColor(255, 170, 170);
    // Top: everything, linear.
    {
        let mut chart = ChartBuilder::on(&top)
            .caption("error q_d − q (the whole run)", ("sans-serif", 20))
            .margin(20)
            .margin_right(60)
            .x_label_area_size(50)
            .y_label_area_size(95)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .y_desc(y_label)
            .label_style(("sans-serif", 18))
            .axis_desc_style(("sans-serif", 19))
            .draw()
            .map_err(|e| err(&e))?;
        let mut named = Vec::new();
        for e in events {
            let first = !named.contains(&e.label);
            let s = chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(e.t.0.max(x0), y0), (e.t.1.max(e.t.0 + 1e-3).min(x1), y1)],
                    event_color.mix(0.5).filled(),
                )))
                .map_err(|x| err(&x))?;
            if first {
                named.push(e.label.clone());
                s.label(e.label.clone()).legend(move |(x, y)| {
                    Rectangle::new([(x, y - 6), (x + 20, y + 6)], event_color.filled())
                });
            }
        }
        if settle_s > x0 && settle_s < x1 {
            chart
                .draw_series(DashedLineSeries::new(
                    [(settle_s, y0), (settle_s, y1)],
                    8,
                    6,
                    BLACK.stroke_width(2),
                ))
                .map_err(|x| err(&x))?
                .label(format!("settle_s = {settle_s} s: statistics from here"))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        }
        draw_curves!(chart, curves, err, false);
        draw_legend(&mut chart).map_err(|e| err(&e))?;
    }
    // Bottom: |error| after settle_s, log.
    {
        let after: Vec<Curve> = curves
            .iter()
            .map(|c| {
                let mut c2 = c.clone();
                c2.points = c
                    .points
                    .iter()
                    .filter(|(t, _)| *t >= settle_s)
                    .map(|&(t, e)| (t, e.abs().max(1e-12)))
                    .collect();
                c2.label = format!("|{}|", c.label);
                c2
            })
            .collect();
        let (lo, hi) = y_range(&after);
        let xs = settle_s.max(x0).min(x1);
        let mut chart = ChartBuilder::on(&bottom)
            .caption(
                format!("|error| after settle_s = {settle_s} s (log): the steady state"),
                ("sans-serif", 20),
            )
            .margin(20)
            .margin_right(60)
            .x_label_area_size(50)
            .y_label_area_size(95)
            .build_cartesian_2d(xs..x1.max(xs + 1e-3), (lo..hi).log_scale())
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .y_desc(format!("|{y_label}|"))
            .label_style(("sans-serif", 18))
            .axis_desc_style(("sans-serif", 19))
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .draw()
            .map_err(|e| err(&e))?;
        for e in events.iter().filter(|e| e.t.1 >= xs) {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(e.t.0.max(xs), lo), (e.t.1.max(e.t.0 + 1e-3).min(x1), hi)],
                    event_color.mix(0.5).filled(),
                )))
                .map_err(|x| err(&x))?;
        }
        for c in &after {
            chart
                .draw_series(LineSeries::new(
                    c.points.iter().copied(),
                    c.color.stroke_width(2),
                ))
                .map_err(|x| err(&x))?;
        }
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Latency [µs, log] against percentile (HdrHistogram's 1/(1−p) axis).
/// Curve points are `(1/(1−p), µs)` (see `hist::percentile_curve`).
pub fn percentile_plot(path: &Path, title: &str, curves: &[Curve]) -> Result<(), String> {
    // x = 1/(1−p) on a log axis, up to the next power of ten past the max.
    let x_max = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.0))
        .fold(10.0f64, f64::max)
        .log10()
        .ceil()
        .max(2.0);
    let x_ticks: Vec<f64> = (0..=x_max as i32).map(|k| 10f64.powi(k)).collect();
    log_log_plot(
        path,
        title,
        LogAxis {
            range: 1.0..10f64.powf(x_max),
            ticks: x_ticks,
            desc: "percentile (log scale of 1/(1−p): each tick is 10× rarer)",
            label: &|x| percent_label(x.log10()),
        },
        "latency (log scale)",
        curves,
    )
}

/// Step cost [µs, log] against RBF node count (log), ticks at `nodes`.
/// Curve points are `(nodes, µs)`.
pub fn scaling_plot(
    path: &Path,
    title: &str,
    nodes: &[usize],
    curves: &[Curve],
) -> Result<(), String> {
    let lo = nodes.iter().copied().min().unwrap_or(1).max(1) as f64;
    let hi = nodes.iter().copied().max().unwrap_or(10).max(2) as f64;
    log_log_plot(
        path,
        title,
        LogAxis {
            range: lo / 1.3..hi * 1.6,
            ticks: nodes.iter().map(|&n| n as f64).collect(),
            desc: "RBF nodes (log scale)",
            label: &|x| format!("{}", x.round() as u64),
        },
        "time of one controller step (log scale)",
        curves,
    )
}

/// The x axis of a log-log plot.
struct LogAxis<'a> {
    range: std::ops::Range<f64>,
    ticks: Vec<f64>,
    desc: &'a str,
    label: &'a dyn Fn(&f64) -> String,
}

/// Curves in µs on a log y axis (1-2-5 ticks) against a log x axis.
fn log_log_plot(
    path: &Path,
    title: &str,
    x: LogAxis<'_>,
    y_desc: &str,
    curves: &[Curve],
) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (y0, y1) = y_range(curves);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 26))
        .margin(20)
        .margin_right(60)
        .x_label_area_size(60)
        .y_label_area_size(95)
        .build_cartesian_2d(
            x.range.log_scale().with_key_points(x.ticks),
            (y0..y1).log_scale().with_key_points(log_ticks(y0, y1)),
        )
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(x.desc)
        .y_desc(y_desc)
        .x_label_formatter(x.label)
        .y_label_formatter(&|y| duration_label(*y))
        .label_style(("sans-serif", 18))
        .axis_desc_style(("sans-serif", 19))
        .light_line_style(WHITE)
        .bold_line_style(BLACK.mix(0.15))
        .draw()
        .map_err(|e| err(&e))?;
    draw_curves!(chart, curves, err, true);
    draw_legend(&mut chart).map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels() {
        assert_eq!(percent_label(0.0), "0%");
        assert_eq!(percent_label(1.0), "90%");
        assert_eq!(percent_label(2.0), "99%");
        assert_eq!(percent_label(3.0), "99.9%");
        assert_eq!(percent_label(5.0), "99.999%");
        assert_eq!(duration_label(20.0), "20 µs");
        assert_eq!(duration_label(0.5), "0.5 µs");
        assert_eq!(duration_label(1500.0), "1.5 ms");
        assert_eq!(
            log_ticks(20.0, 1000.0),
            vec![20.0, 50.0, 100.0, 200.0, 500.0, 1000.0]
        );
    }

    #[test]
    fn linear_bounds_pad_y_and_skip_non_finite_points() {
        let c = Curve::line("e", vec![(0.0, -1.0), (2.0, 1.0), (f64::NAN, 9.0)], OMM);
        let (x0, x1, y0, y1) = linear_bounds(&[c]);
        assert_eq!((x0, x1), (0.0, 2.0));
        assert!(
            (y0 + 1.1).abs() < 1e-12 && (y1 - 1.1).abs() < 1e-12,
            "{y0} {y1}"
        );
    }
}
