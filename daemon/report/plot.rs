//! The report's figures as SVG strings, drawn with plotters' SVG backend.
//!
//! No font files: plotters built without `ttf` estimates text extents from the
//! character count (its "naive" font) and the SVG backend writes `<text>`
//! elements that the browser lays out, so labels are real text, selectable
//! and sharp, and nothing is read from disk.
//!
//! Every function takes the data it draws and returns the SVG document;
//! degenerate input (no curves, NaNs, a flat curve) gives a readable figure
//! or a typed error, never a panic.

use super::ReportError;
use crate::campaign::Sensor;
use crate::comfort::ComfortLimits;
use crate::dsp::WelchPsd;
use crate::identify::{ParameterInfluence, ParametricReport};
use crate::oma::{Mode, StabilizationDiagram, Track};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::ops::Range;

pub const WIDTH: u32 = 960;
pub const HEIGHT: u32 = 480;
const FONT: &str = "sans-serif";

/// One labelled curve sampled every `dt_s` from t = 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    pub label: String,
    pub values: Vec<f64>,
}

impl Curve {
    pub fn new(label: impl Into<String>, values: Vec<f64>) -> Curve {
        Curve {
            label: label.into(),
            values,
        }
    }
}

/// Line colours, in order; the measured data are always black.
const PALETTE: [RGBColor; 6] = [
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
];
const BAND: RGBColor = RGBColor(150, 150, 150);
/// Comfort-class zones, lightest first (CL1 green ... CL4 red).
const ZONES: [RGBColor; 4] = [
    RGBColor(226, 244, 226),
    RGBColor(250, 246, 214),
    RGBColor(252, 230, 205),
    RGBColor(250, 214, 214),
];

fn pe<E: std::fmt::Display>(e: E) -> ReportError {
    ReportError::Plot(e.to_string())
}

/// Draws into a fresh SVG of `w` x `h` and returns the document.
fn svg(
    w: u32,
    h: u32,
    draw: impl FnOnce(&DrawingArea<SVGBackend, Shift>) -> Result<(), ReportError>,
) -> Result<String, ReportError> {
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(pe)?;
        draw(&root)?;
        root.present().map_err(pe)?;
    }
    Ok(buf)
}

/// A range holding every finite value, padded, never empty.
fn span(values: impl Iterator<Item = f64>, from_zero: bool) -> Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    if from_zero {
        lo = lo.min(0.0);
    }
    if hi - lo < 1e-12 * hi.abs().max(1.0) {
        let d = hi.abs().max(1.0) * 0.1;
        return (lo - d)..(hi + d);
    }
    let pad = (hi - lo) * 0.05;
    if from_zero && lo == 0.0 {
        0.0..hi + pad
    } else {
        (lo - pad)..(hi + pad)
    }
}

/// Tick label with as many decimals as the axis step needs.
fn tick_fmt(range: &Range<f64>) -> impl Fn(&f64) -> String {
    let step = (range.end - range.start).abs() / 8.0;
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10()).ceil().clamp(0.0, 6.0) as usize
    };
    move |v: &f64| format!("{:.*}", decimals, v)
}

fn text_style(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().color(&BLACK)
}

/// Horizontal limit lines and the comfort-class zones below them.
#[derive(Debug, Clone, Default)]
struct Limits {
    zones: Vec<(f64, f64, RGBColor, String)>,
    lines: Vec<(f64, String, RGBColor)>,
}

fn comfort_limits(l: &ComfortLimits, y_max: f64) -> Limits {
    let mut out = Limits::default();
    let mut lo = 0.0;
    for (k, &hi) in l
        .class_limits
        .iter()
        .chain(std::iter::once(&f64::INFINITY))
        .enumerate()
    {
        if lo >= y_max {
            break;
        }
        out.zones.push((
            lo,
            hi.min(y_max),
            ZONES[k.min(ZONES.len() - 1)],
            format!("CL{}", k + 1),
        ));
        if hi < y_max {
            out.lines.push((
                hi,
                format!("CL{}/CL{} {hi} m/s²", k + 1, k + 2),
                RGBColor(90, 90, 90),
            ));
        }
        lo = hi;
    }
    if l.en1990_limit < y_max {
        out.lines.push((
            l.en1990_limit,
            format!("EN 1990 {} m/s²", l.en1990_limit),
            RGBColor(200, 0, 0),
        ));
    }
    out
}

/// Everything a time-curve chart shows.
struct TimeChart<'a> {
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    dt_s: f64,
    /// Min-max band of these curves and its label.
    band: Option<(&'a [Vec<f64>], String)>,
    /// (label, values, colour, width)
    lines: Vec<(String, &'a [f64], RGBColor, u32)>,
    comfort: Option<&'a ComfortLimits>,
}

fn min_max(curves: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>) {
    let n = curves.iter().map(|c| c.len()).max().unwrap_or(0);
    let mut lo = vec![f64::INFINITY; n];
    let mut hi = vec![f64::NEG_INFINITY; n];
    for c in curves {
        for (j, v) in c.iter().enumerate().filter(|(_, v)| v.is_finite()) {
            lo[j] = lo[j].min(*v);
            hi[j] = hi[j].max(*v);
        }
    }
    (lo, hi)
}

/// The curves cut to the length at least half of them reach: past it the
/// mean and band would follow the one or two longest (slowest) crossings.
pub fn trim_to_majority(curves: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut lens: Vec<usize> = curves.iter().map(|c| c.len()).collect();
    lens.sort_unstable_by(|a, b| b.cmp(a));
    let keep = lens
        .get(lens.len().saturating_sub(1) / 2)
        .copied()
        .unwrap_or(0);
    curves
        .iter()
        .map(|c| c[..c.len().min(keep)].to_vec())
        .collect()
}

/// Point-wise mean over the curves that reach each point, NaNs skipped.
pub fn mean_of(curves: &[Vec<f64>]) -> Vec<f64> {
    let n = curves.iter().map(|c| c.len()).max().unwrap_or(0);
    let mut sum = vec![0.0; n];
    let mut count = vec![0usize; n];
    for c in curves {
        for (j, v) in c.iter().enumerate().filter(|(_, v)| v.is_finite()) {
            sum[j] += v;
            count[j] += 1;
        }
    }
    sum.iter()
        .zip(&count)
        .map(|(s, &k)| if k > 0 { s / k as f64 } else { f64::NAN })
        .collect()
}

/// Consecutive finite points as separate polylines (a NaN breaks the line).
fn runs(values: &[f64], dt: f64) -> Vec<Vec<(f64, f64)>> {
    let mut out = vec![Vec::new()];
    for (k, v) in values.iter().enumerate() {
        if v.is_finite() {
            if let Some(r) = out.last_mut() {
                r.push((k as f64 * dt, *v));
            }
        } else if out.last().is_some_and(|r| !r.is_empty()) {
            out.push(Vec::new());
        }
    }
    out.retain(|r| !r.is_empty());
    out
}

fn time_chart(c: &TimeChart) -> Result<String, ReportError> {
    if !(c.dt_s.is_finite() && c.dt_s > 0.0) {
        return Err(ReportError::BadInput(format!(
            "curve step must be positive, got {}",
            c.dt_s
        )));
    }
    let band = c.band.as_ref().map(|(curves, label)| {
        let (lo, hi) = min_max(curves);
        (lo, hi, label.clone())
    });
    let n = c
        .lines
        .iter()
        .map(|l| l.1.len())
        .chain(band.iter().map(|b| b.0.len()))
        .max()
        .unwrap_or(0);
    let x_range = 0.0..((n.max(2) - 1) as f64 * c.dt_s);
    let all = c
        .lines
        .iter()
        .flat_map(|l| l.1.iter().copied())
        .chain(band.iter().flat_map(|b| b.1.iter().copied()));
    let mut y_range = span(all, true);
    if let Some(l) = c.comfort {
        // The lowest class limit and EN 1990 (unless far above it) are always
        // in view: they are what a reader compares the curve with.
        let first = l
            .class_limits
            .first()
            .copied()
            .unwrap_or(l.en1990_limit)
            .min(l.en1990_limit);
        let first = first.max(l.en1990_limit.min(first * 3.0));
        if first.is_finite() && y_range.end < first * 1.15 {
            y_range.end = first * 1.15;
        }
    }
    let limits = c
        .comfort
        .map(|l| comfort_limits(l, y_range.end))
        .unwrap_or_default();
    svg(WIDTH, HEIGHT, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(c.title, text_style(20))
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d(x_range.clone(), y_range.clone())
            .map_err(pe)?;
        let xf = tick_fmt(&x_range);
        let yf = tick_fmt(&y_range);
        chart
            .configure_mesh()
            .x_desc(c.x_label)
            .y_desc(c.y_label)
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .axis_desc_style(text_style(15))
            .label_style(text_style(13))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(pe)?;
        for (lo, hi, col, name) in &limits.zones {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x_range.start, *lo), (x_range.end, *hi)],
                    col.mix(0.8).filled(),
                )))
                .map_err(pe)?;
            // Zone names and limit labels on the right, the legend on the
            // left: a crossing's curve is low at the start, so that corner is free.
            chart
                .draw_series(std::iter::once(Text::new(
                    name.clone(),
                    (x_range.end - 0.005 * (x_range.end - x_range.start), *hi),
                    text_style(12).pos(plotters::style::text_anchor::Pos::new(
                        plotters::style::text_anchor::HPos::Right,
                        plotters::style::text_anchor::VPos::Top,
                    )),
                )))
                .map_err(pe)?;
        }
        for (y, label, col) in &limits.lines {
            chart
                .draw_series(DashedLineSeries::new(
                    [(x_range.start, *y), (x_range.end, *y)],
                    8,
                    5,
                    col.stroke_width(2),
                ))
                .map_err(pe)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    label.clone(),
                    (x_range.end - 0.005 * (x_range.end - x_range.start), *y),
                    text_style(12)
                        .color(col)
                        .pos(plotters::style::text_anchor::Pos::new(
                            plotters::style::text_anchor::HPos::Right,
                            plotters::style::text_anchor::VPos::Bottom,
                        )),
                )))
                .map_err(pe)?;
        }
        if let Some((lo, hi, label)) = &band {
            let mut poly: Vec<(f64, f64)> = Vec::new();
            for (k, (a, b)) in lo.iter().zip(hi).enumerate() {
                if a.is_finite() && b.is_finite() {
                    poly.push((k as f64 * c.dt_s, *b));
                }
            }
            for (k, a) in lo.iter().enumerate().rev() {
                if a.is_finite() {
                    poly.push((k as f64 * c.dt_s, *a));
                }
            }
            chart
                .draw_series(std::iter::once(Polygon::new(poly, BAND.mix(0.45).filled())))
                .map_err(pe)?
                .label(label.as_str())
                .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], BAND.filled()));
        }
        for (label, values, col, width) in &c.lines {
            let style = col.stroke_width(*width);
            let mut first = true;
            for run in runs(values, c.dt_s) {
                let s = chart.draw_series(LineSeries::new(run, style)).map_err(pe)?;
                if first {
                    s.label(label.as_str())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
                    first = false;
                }
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .label_font(text_style(13))
            .draw()
            .map_err(pe)?;
        Ok(())
    })
}

/// Running RMS of the comfort channel over all trials (fig. 6c): the mean
/// curve, the min-max band of the trials, the comfort classes and the EN 1990
/// limit. `curves[i][k]` is trial i at t = k dt_s after entry.
pub fn rms_comfort(
    curves: &[Vec<f64>],
    dt_s: f64,
    limits: &ComfortLimits,
    title: &str,
) -> Result<String, ReportError> {
    let trimmed = trim_to_majority(curves);
    let curves = trimmed.as_slice();
    let mean = mean_of(curves);
    time_chart(&TimeChart {
        title,
        x_label: "time after the walker's entry (s)",
        y_label: "running RMS acceleration (m/s²)",
        dt_s,
        band: Some((curves, format!("range of {} trials", curves.len()))),
        lines: vec![("mean of the trials".into(), &mean, BLACK, 2)],
        comfort: Some(limits),
    })
}

/// Measured mean curve and band against model predictions (figs. 9, 12).
pub fn measured_vs_predicted(
    measured: &[Vec<f64>],
    dt_s: f64,
    predicted: &[Curve],
    limits: Option<&ComfortLimits>,
    title: &str,
) -> Result<String, ReportError> {
    let measured = &trim_to_majority(measured);
    let mean = mean_of(measured);
    let mut lines = vec![("measured mean".to_string(), mean.as_slice(), BLACK, 2)];
    for (k, p) in predicted.iter().enumerate() {
        lines.push((p.label.clone(), &p.values, PALETTE[k % PALETTE.len()], 2));
    }
    time_chart(&TimeChart {
        title,
        x_label: "time after the walker's entry (s)",
        y_label: "1 s running RMS acceleration (m/s²)",
        dt_s,
        band: (!measured.is_empty()).then(|| {
            (
                measured.as_slice(),
                format!("measured range ({} trials)", measured.len()),
            )
        }),
        lines,
        comfort: limits,
    })
}

/// Any set of curves on one time axis (diagnose's before and after). The
/// first curve is drawn black and thicker: it is the reference (measured).
pub fn curves_comparison(
    curves: &[Curve],
    dt_s: f64,
    y_label: &str,
    limits: Option<&ComfortLimits>,
    title: &str,
) -> Result<String, ReportError> {
    let lines = curves
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let (col, w) = if k == 0 {
                (BLACK, 3)
            } else {
                (PALETTE[(k - 1) % PALETTE.len()], 2)
            };
            (c.label.clone(), c.values.as_slice(), col, w)
        })
        .collect();
    time_chart(&TimeChart {
        title,
        x_label: "time (s)",
        y_label,
        dt_s,
        band: None,
        lines,
        comfort: limits,
    })
}

/// One parameter's band (figs. 15-16): min-max of the sampled curves, their
/// mean and the base walker's curve.
pub fn parametric_band(
    p: &ParameterInfluence,
    base_curve: &[f64],
    step_s: f64,
    limits: Option<&ComfortLimits>,
) -> Result<String, ReportError> {
    let band = vec![p.band_min.clone(), p.band_max.clone()];
    let title = format!(
        "Varying {} alone ({} samples): MTVV {:.3}..{:.3} m/s²",
        p.name,
        p.samples.len(),
        p.mtvv.iter().copied().fold(f64::INFINITY, f64::min),
        p.mtvv.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    );
    time_chart(&TimeChart {
        title: &title,
        x_label: "time after the walker's entry (s)",
        y_label: "1 s running RMS acceleration (m/s²)",
        dt_s: step_s,
        band: Some((&band, format!("range over the {} samples", p.samples.len()))),
        lines: vec![
            ("mean of the samples".into(), &p.band_mean, BLACK, 2),
            ("identified walker".into(), base_curve, PALETTE[0], 2),
        ],
        comfort: limits,
    })
}

/// All parameters' bands of a report, one figure each, in report order.
pub fn parametric_bands(
    r: &ParametricReport,
    limits: Option<&ComfortLimits>,
) -> Result<Vec<(String, String)>, ReportError> {
    r.parameters
        .iter()
        .map(|p| {
            Ok((
                p.name.clone(),
                parametric_band(p, &r.base_curve, r.step_s, limits)?,
            ))
        })
        .collect()
}

/// Stabilization diagram (fig. 4c): every pole by order and frequency,
/// stable ones filled, over the PSD (log scale, right axis); the selected
/// modes as vertical lines.
pub fn stabilization(
    d: &StabilizationDiagram,
    psd: Option<&WelchPsd>,
    modes: &[Mode],
) -> Result<String, ReportError> {
    let f_max_poles = d
        .poles
        .iter()
        .flatten()
        .map(|p| p.frequency_hz)
        .filter(|f| f.is_finite())
        .fold(0.0f64, f64::max);
    let f_max = if f_max_poles > 0.0 {
        f_max_poles * 1.05
    } else {
        d.sample_rate_hz / 2.0
    };
    let f_max = if f_max.is_finite() && f_max > 0.0 {
        f_max
    } else {
        1.0
    };
    let x_range = 0.0..f_max;
    let max_order = d.orders.iter().copied().max().unwrap_or(1) as f64;
    let y_range = 0.0..max_order * 1.05 + 1.0;
    // PSD in view and positive (log axis).
    let psd_pts: Vec<(f64, f64)> = psd
        .map(|p| {
            p.freqs
                .iter()
                .zip(&p.values)
                .filter(|(f, v)| **f <= f_max && **v > 0.0 && v.is_finite())
                .map(|(f, v)| (*f, *v))
                .collect()
        })
        .unwrap_or_default();
    let (mut plo, mut phi) = psd_pts.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.1), b.max(p.1))
    });
    if psd_pts.is_empty() {
        (plo, phi) = (1e-6, 1.0);
    }
    let p_range = (plo * 0.5)..(phi * 2.0).max(plo * 10.0);
    let n_orders = d.orders.len();
    svg(WIDTH, 540, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "Stabilization diagram: {} orders, {} stable poles, {} mode(s) selected",
                    n_orders,
                    d.n_stable(),
                    modes.len()
                ),
                text_style(20),
            )
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .right_y_label_area_size(84)
            .build_cartesian_2d(x_range.clone(), y_range.clone())
            .map_err(pe)?
            .set_secondary_coord(x_range.clone(), p_range.clone().log_scale());
        let xf = tick_fmt(&x_range);
        chart
            .configure_mesh()
            .x_desc("frequency (Hz)")
            .y_desc("model order")
            .x_label_formatter(&xf)
            .y_label_formatter(&|v| format!("{v:.0}"))
            .axis_desc_style(text_style(15))
            .label_style(text_style(13))
            .light_line_style(RGBColor(240, 240, 240))
            .draw()
            .map_err(pe)?;
        chart
            .configure_secondary_axes()
            .y_desc("PSD ((m/s²)²/Hz)")
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .axis_desc_style(text_style(15))
            .label_style(text_style(13))
            .draw()
            .map_err(pe)?;
        if !psd_pts.is_empty() {
            chart
                .draw_secondary_series(LineSeries::new(
                    psd_pts.iter().copied(),
                    RGBColor(31, 119, 180).stroke_width(2),
                ))
                .map_err(pe)?
                .label(if psd.is_some_and(|p| p.n_segments > 0) {
                    format!("PSD ({} segments)", psd.map_or(0, |p| p.n_segments))
                } else {
                    "PSD".into()
                })
                .legend(|(x, y)| {
                    PathElement::new(
                        vec![(x, y), (x + 20, y)],
                        RGBColor(31, 119, 180).stroke_width(2),
                    )
                });
        }
        for (k, m) in modes.iter().enumerate() {
            let col = PALETTE[0].mix(0.7);
            chart
                .draw_series(DashedLineSeries::new(
                    [(m.frequency_hz, 0.0), (m.frequency_hz, y_range.end)],
                    6,
                    4,
                    col.stroke_width(1),
                ))
                .map_err(pe)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{}: {:.2} Hz", k + 1, m.frequency_hz),
                    (m.frequency_hz, y_range.end),
                    text_style(12).color(&PALETTE[0]),
                )))
                .map_err(pe)?;
        }
        let all = || d.poles.iter().flatten();
        chart
            .draw_series(
                all()
                    .filter(|p| !p.stable && !p.stable_frequency)
                    .map(|p| Cross::new((p.frequency_hz, p.order as f64), 3, BAND.stroke_width(1))),
            )
            .map_err(pe)?
            .label("pole, not stable")
            .legend(|(x, y)| Cross::new((x + 10, y), 3, BAND.stroke_width(1)));
        chart
            .draw_series(
                all().filter(|p| !p.stable && p.stable_frequency).map(|p| {
                    Circle::new((p.frequency_hz, p.order as f64), 3, BLACK.stroke_width(1))
                }),
            )
            .map_err(pe)?
            .label("stable in frequency only")
            .legend(|(x, y)| Circle::new((x + 10, y), 3, BLACK.stroke_width(1)));
        chart
            .draw_series(
                all()
                    .filter(|p| p.stable)
                    .map(|p| Circle::new((p.frequency_hz, p.order as f64), 3, BLACK.filled())),
            )
            .map_err(pe)?
            .label("stable pole (frequency, damping, shape)")
            .legend(|(x, y)| Circle::new((x + 10, y), 3, BLACK.filled()));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .label_font(text_style(13))
            .draw()
            .map_err(pe)?;
        Ok(())
    })
}

/// Groups coordinates that differ by less than `tol` (sensor rows/columns).
fn levels(values: impl Iterator<Item = f64>, tol: f64) -> Vec<f64> {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let mut out: Vec<f64> = Vec::new();
    for x in v {
        if out.last().is_none_or(|l| x - l > tol) {
            out.push(x);
        }
    }
    out
}

/// A mode shape on the sensor grid: above, the deck seen from the side with
/// one deformed line per longitudinal sensor line (the shape value at each
/// sensor, the undeformed deck dashed); below, the plan view with a disc per
/// sensor, area = |value|, red up, blue down. Sensors without coordinates
/// or without a shape value are left out (and counted in the title).
pub fn mode_shape(mode: &Mode, sensors: &[Sensor], title: &str) -> Result<String, ReportError> {
    let pts: Vec<(&Sensor, f64)> = sensors
        .iter()
        .filter(|s| s.has_geometry())
        .filter_map(|s| {
            mode.shape
                .get(&s.id)
                .filter(|v| v.is_finite())
                .map(|v| (s, v))
        })
        .collect();
    let missing = sensors.len() - pts.len();
    let x_range = span(pts.iter().map(|p| p.0.x_m), true);
    // Room on the right for the legends, away from the data.
    let width = (x_range.end - x_range.start).max(1.0);
    let x_range = x_range.start..x_range.start + width * 1.35;
    let vmax = pts.iter().fold(0.0f64, |m, p| m.max(p.1.abs())).max(1e-12);
    let rows = levels(pts.iter().map(|p| p.0.y_m), 0.05);
    let full_title = format!(
        "{title}: {:.2} Hz, damping {:.2} %{}",
        mode.frequency_hz,
        mode.damping_ratio * 100.0,
        if missing > 0 {
            format!(" ({missing} sensors without position or value)")
        } else {
            String::new()
        }
    );
    svg(WIDTH, 620, |root| {
        let (top, bottom) = root
            .titled(&full_title, text_style(20))
            .map_err(pe)?
            .split_vertically(330);
        let y_side = -vmax * 1.25..vmax * 1.25;
        let mut side = ChartBuilder::on(&top)
            .margin(10)
            .x_label_area_size(44)
            .y_label_area_size(72)
            .build_cartesian_2d(x_range.clone(), y_side.clone())
            .map_err(pe)?;
        let xf = tick_fmt(&x_range);
        let yf = tick_fmt(&y_side);
        side.configure_mesh()
            .x_desc("position along the span x (m)")
            .y_desc("shape value (largest = 1)")
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .axis_desc_style(text_style(15))
            .label_style(text_style(13))
            .light_line_style(RGBColor(240, 240, 240))
            .draw()
            .map_err(pe)?;
        side.draw_series(DashedLineSeries::new(
            [(x_range.start, 0.0), (x_range.end, 0.0)],
            6,
            4,
            BLACK.stroke_width(1),
        ))
        .map_err(pe)?;
        for (k, y) in rows.iter().enumerate() {
            let mut line: Vec<(f64, f64)> = pts
                .iter()
                .filter(|p| (p.0.y_m - y).abs() <= 0.05)
                .map(|p| (p.0.x_m, p.1))
                .collect();
            line.sort_by(|a, b| a.0.total_cmp(&b.0));
            let col = PALETTE[k % PALETTE.len()];
            side.draw_series(LineSeries::new(line.iter().copied(), col.stroke_width(2)))
                .map_err(pe)?
                .label(format!("sensor line y = {y:+.2} m"))
                .legend(move |(x, yy)| {
                    PathElement::new(vec![(x, yy), (x + 20, yy)], col.stroke_width(2))
                });
            side.draw_series(line.iter().map(|p| Circle::new(*p, 4, col.filled())))
                .map_err(pe)?;
        }
        side.configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .label_font(text_style(13))
            .draw()
            .map_err(pe)?;

        let yr = span(pts.iter().map(|p| p.0.y_m), false);
        let y_plan = (yr.start - 0.5)..(yr.end + 0.4);
        let mut plan = ChartBuilder::on(&bottom)
            .margin(10)
            .x_label_area_size(44)
            .y_label_area_size(72)
            .build_cartesian_2d(x_range.clone(), y_plan.clone())
            .map_err(pe)?;
        let yf2 = tick_fmt(&y_plan);
        plan.configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m), plan view")
            .x_label_formatter(&xf)
            .y_label_formatter(&yf2)
            .axis_desc_style(text_style(15))
            .label_style(text_style(13))
            .light_line_style(RGBColor(240, 240, 240))
            .draw()
            .map_err(pe)?;
        let up = RGBColor(214, 39, 40);
        let down = RGBColor(31, 119, 180);
        // Disc with its label just below it (pixel offsets from the sensor).
        plan.draw_series(pts.iter().map(|(s, v)| {
            let r = (18.0 * (v.abs() / vmax).sqrt()).max(2.0) as i32;
            let col = if *v >= 0.0 { up } else { down };
            EmptyElement::at((s.x_m, s.y_m))
                + Circle::new((0, 0), r, col.mix(0.75).filled())
                + Text::new(
                    format!("{} {:+.2}", s.id, v),
                    (0, r + 2),
                    text_style(11).pos(plotters::style::text_anchor::Pos::new(
                        plotters::style::text_anchor::HPos::Center,
                        plotters::style::text_anchor::VPos::Top,
                    )),
                )
        }))
        .map_err(pe)?
        .label("disc area = |value|; red up, blue down")
        .legend(move |(x, y)| Circle::new((x + 10, y), 5, up.filled()));
        plan.configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .label_font(text_style(12))
            .draw()
            .map_err(pe)?;
        Ok(())
    })
}

/// Tracked modes over time: frequency above, damping below, one colour per
/// track; time in hours from the first analysis.
pub fn tracks(tracks: &[Track]) -> Result<String, ReportError> {
    let t0 = tracks
        .iter()
        .flat_map(|t| t.history.iter().map(|p| p.time_ns))
        .min()
        .unwrap_or(0);
    let hours = |ns: u64| (ns.saturating_sub(t0)) as f64 / 3.6e12;
    let x_range = span(
        tracks
            .iter()
            .flat_map(|t| t.history.iter().map(|p| hours(p.time_ns))),
        true,
    );
    let f_range = span(
        tracks
            .iter()
            .flat_map(|t| t.history.iter().map(|p| p.frequency_hz)),
        false,
    );
    let z_range = span(
        tracks
            .iter()
            .flat_map(|t| t.history.iter().map(|p| p.damping_ratio * 100.0)),
        true,
    );
    svg(WIDTH, 640, |root| {
        let (top, bottom) = root
            .titled(
                &format!("Tracked modes over time ({} tracks)", tracks.len()),
                text_style(20),
            )
            .map_err(pe)?
            .split_vertically(300);
        let xf = tick_fmt(&x_range);
        for (area, range, desc, damping) in [
            (&top, &f_range, "frequency (Hz)", false),
            (&bottom, &z_range, "damping ratio (%)", true),
        ] {
            let mut chart = ChartBuilder::on(area)
                .margin(10)
                .x_label_area_size(44)
                .y_label_area_size(72)
                .build_cartesian_2d(x_range.clone(), range.clone())
                .map_err(pe)?;
            let yf = tick_fmt(range);
            chart
                .configure_mesh()
                .x_desc("time since the first analysis (h)")
                .y_desc(desc)
                .x_label_formatter(&xf)
                .y_label_formatter(&yf)
                .axis_desc_style(text_style(15))
                .label_style(text_style(13))
                .light_line_style(RGBColor(240, 240, 240))
                .draw()
                .map_err(pe)?;
            for (k, t) in tracks.iter().enumerate() {
                let col = PALETTE[k % PALETTE.len()];
                let pts: Vec<(f64, f64)> = t
                    .history
                    .iter()
                    .map(|p| {
                        let v = if damping {
                            p.damping_ratio * 100.0
                        } else {
                            p.frequency_hz
                        };
                        (hours(p.time_ns), v)
                    })
                    .filter(|p| p.1.is_finite())
                    .collect();
                let label = t
                    .latest()
                    .map(|p| format!("mode {} (now {:.2} Hz)", t.id, p.frequency_hz))
                    .unwrap_or_else(|| format!("mode {}", t.id));
                chart
                    .draw_series(LineSeries::new(pts.iter().copied(), col.stroke_width(2)))
                    .map_err(pe)?
                    .label(label)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                    });
                chart
                    .draw_series(pts.iter().map(|p| Circle::new(*p, 3, col.filled())))
                    .map_err(pe)?;
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.9))
                .border_style(BLACK)
                .label_font(text_style(12))
                .draw()
                .map_err(pe)?;
        }
        Ok(())
    })
}

/// A signal against time (a predicted acceleration), with the interval the
/// walker is on the span shaded.
pub fn time_history(
    values: &[f64],
    sample_rate_hz: f64,
    on_span_s: Option<(f64, f64)>,
    y_label: &str,
    title: &str,
) -> Result<String, ReportError> {
    if !(sample_rate_hz.is_finite() && sample_rate_hz > 0.0) {
        return Err(ReportError::BadInput(format!(
            "sample rate must be positive, got {sample_rate_hz}"
        )));
    }
    let dt = 1.0 / sample_rate_hz;
    let x_range = 0.0..(values.len().max(2) - 1) as f64 * dt;
    let a = values
        .iter()
        .filter(|v| v.is_finite())
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(1e-9)
        * 1.1;
    let y_range = -a..a;
    svg(WIDTH, 360, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, text_style(20))
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d(x_range.clone(), y_range.clone())
            .map_err(pe)?;
        let xf = tick_fmt(&x_range);
        let yf = tick_fmt(&y_range);
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(y_label)
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .axis_desc_style(text_style(15))
            .label_style(text_style(13))
            .light_line_style(RGBColor(240, 240, 240))
            .draw()
            .map_err(pe)?;
        if let Some((a0, a1)) = on_span_s {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(a0, y_range.start), (a1, y_range.end)],
                    ZONES[0].filled(),
                )))
                .map_err(pe)?
                .label("walker on the span")
                .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], ZONES[0].filled()));
        }
        let mut first = true;
        for run in runs(values, dt) {
            let s = chart
                .draw_series(LineSeries::new(run, PALETTE[1].stroke_width(1)))
                .map_err(pe)?;
            if first {
                s.label("acceleration").legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], PALETTE[1].stroke_width(2))
                });
                first = false;
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .label_font(text_style(13))
            .draw()
            .map_err(pe)?;
        Ok(())
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::oma::{Pole, Shape, TrackPoint};

    /// Parses the SVG and counts elements by tag name.
    pub(crate) fn count(svg: &str, tag: &str) -> usize {
        let doc = roxmltree::Document::parse(svg).unwrap_or_else(|e| panic!("{e}\n{svg}"));
        doc.descendants()
            .filter(|n| n.tag_name().name() == tag)
            .count()
    }

    /// Polylines with more than two points: data curves (axis ticks, legend
    /// samples and dashes are two-point lines).
    pub(crate) fn data_lines(svg: &str) -> usize {
        let doc = roxmltree::Document::parse(svg).unwrap();
        doc.descendants()
            .filter(|n| n.tag_name().name() == "polyline")
            .filter(|n| {
                n.attribute("points")
                    .unwrap_or("")
                    .split_whitespace()
                    .count()
                    > 2
            })
            .count()
    }

    pub(crate) fn texts(svg: &str) -> Vec<String> {
        let doc = roxmltree::Document::parse(svg).unwrap();
        doc.descendants()
            .filter(|n| n.tag_name().name() == "text")
            .map(|n| n.text().unwrap_or("").to_string())
            .collect()
    }

    fn has_text(svg: &str, s: &str) -> bool {
        texts(svg).iter().any(|t| t.contains(s))
    }

    pub(crate) fn curve(n: usize, a: f64) -> Vec<f64> {
        (0..n)
            .map(|k| a * (std::f64::consts::PI * k as f64 / n as f64).sin())
            .collect()
    }

    #[test]
    fn rms_comfort_has_band_mean_limits_and_units() {
        let curves = vec![curve(80, 0.6), curve(80, 0.8), curve(70, 0.7)];
        let s = rms_comfort(&curves, 0.1, &ComfortLimits::default(), "Trials").unwrap();
        // One band polygon, one data line (the mean).
        assert_eq!(count(&s, "polygon"), 1);
        assert_eq!(data_lines(&s), 1);
        let labels = texts(&s);
        assert!(
            has_text(&s, "running RMS acceleration (m/s²)"),
            "{labels:?}"
        );
        assert!(has_text(&s, "time after the walker's entry (s)"));
        assert!(has_text(&s, "EN 1990 0.7 m/s²"), "{labels:?}");
        assert!(has_text(&s, "CL1/CL2 0.5 m/s²"));
        assert!(!has_text(&s, "CL3/CL4"), "2.5 is far above the data");
        assert!(has_text(&s, "range of 3 trials"));
        assert!(has_text(&s, "mean of the trials"));
        assert!(has_text(&s, "Trials"));
    }

    #[test]
    fn curves_are_cut_where_fewer_than_half_reach() {
        let c = vec![vec![1.0; 10], vec![2.0; 8], vec![3.0; 6], vec![4.0; 3]];
        let t = trim_to_majority(&c);
        // Lengths 10, 8, 6, 3: at least two reach 8.
        assert_eq!(
            t.iter().map(|c| c.len()).collect::<Vec<_>>(),
            vec![8, 8, 6, 3]
        );
        assert_eq!(mean_of(&t)[7], 1.5);
        assert!(trim_to_majority(&[]).is_empty());
    }

    #[test]
    fn a_nan_splits_a_line_and_bad_step_is_an_error() {
        let mut c = curve(50, 1.0);
        c[20] = f64::NAN;
        let one =
            curves_comparison(&[Curve::new("a", curve(50, 1.0))], 0.1, "y", None, "t").unwrap();
        let two = curves_comparison(&[Curve::new("a", c)], 0.1, "y", None, "t").unwrap();
        assert_eq!(data_lines(&one), 1);
        assert_eq!(data_lines(&two), 2);
        assert!(matches!(
            curves_comparison(&[], 0.0, "y", None, "t"),
            Err(ReportError::BadInput(_))
        ));
        // Empty input still draws axes.
        let e = curves_comparison(&[], 0.1, "y (m/s²)", None, "empty").unwrap();
        assert!(has_text(&e, "y (m/s²)"));
    }

    #[test]
    fn comparison_and_prediction_hold_every_curve() {
        let cs: Vec<Curve> = (0..4)
            .map(|k| Curve::new(format!("curve {k}"), curve(60, 1.0 + k as f64)))
            .collect();
        let s = curves_comparison(&cs, 0.1, "RMS (m/s²)", None, "before/after").unwrap();
        assert_eq!(data_lines(&s), cs.len());
        for c in &cs {
            assert!(has_text(&s, &c.label));
        }
        let m = vec![curve(60, 0.9), curve(60, 1.1)];
        let p = measured_vs_predicted(
            &m,
            0.1,
            &cs[..2],
            Some(&ComfortLimits::default()),
            "MF vs HSI",
        )
        .unwrap();
        assert_eq!(count(&p, "polygon"), 1);
        assert_eq!(data_lines(&p), 3, "measured mean and two predictions");
        for l in [
            "measured mean",
            "measured range (2 trials)",
            "curve 0",
            "curve 1",
        ] {
            assert!(has_text(&p, l), "{l}");
        }
    }

    fn pole(order: usize, f: f64, stable: bool) -> Pole {
        Pole {
            order,
            frequency_hz: f,
            damping_ratio: 0.01,
            shape: vec![],
            stable_frequency: stable,
            stable_damping: stable,
            stable_shape: stable,
            stable,
        }
    }

    pub(crate) fn diagram() -> StabilizationDiagram {
        let orders: Vec<usize> = (2..=20).step_by(2).collect();
        let poles = orders
            .iter()
            .map(|&o| {
                vec![
                    pole(o, 7.66, o > 4),
                    pole(o, 3.0 + o as f64 * 0.3, false),
                    pole(o, 15.0, o > 10),
                ]
            })
            .collect();
        StabilizationDiagram {
            sample_rate_hz: 80.0,
            channels: vec!["A01".into()],
            orders,
            poles,
            singular_values: vec![1.0],
        }
    }

    pub(crate) fn mode(f: f64, sensors: &[Sensor]) -> Mode {
        let span = 9.7;
        Mode {
            frequency_hz: f,
            damping_ratio: 0.014,
            mac_to_previous: None,
            shape: Shape(
                sensors
                    .iter()
                    .map(|s| {
                        // Bending with a little torsion, largest = 1 as selection gives it.
                        let v = (std::f64::consts::PI * s.x_m / span).sin() * (1.0 + s.y_m * 0.3)
                            / 1.225;
                        (s.id.clone(), v)
                    })
                    .collect(),
            ),
            frequency_std_hz: 0.01,
            damping_std: 0.001,
            n_poles: 8,
            mpc: 0.99,
            track_id: None,
        }
    }

    pub(crate) fn psd() -> WelchPsd {
        let freqs: Vec<f64> = (0..=200).map(|k| k as f64 * 0.1).collect();
        let values = freqs
            .iter()
            .map(|f| 1e-6 + 1e-3 / (1.0 + ((f - 7.66) / 0.1).powi(2)))
            .collect();
        WelchPsd {
            freqs,
            values,
            n_segments: 12,
        }
    }

    #[test]
    fn stabilization_draws_every_pole_with_its_marker() {
        let d = diagram();
        let layout = crate::campaign::reference_layout(9.7);
        let modes = vec![mode(7.66, &layout), mode(15.0, &layout)];
        let s = stabilization(&d, Some(&psd()), &modes).unwrap();
        let stable = d.poles.iter().flatten().filter(|p| p.stable).count();
        let freq_only = d
            .poles
            .iter()
            .flatten()
            .filter(|p| !p.stable && p.stable_frequency)
            .count();
        let crosses = d.poles.iter().flatten().count() - stable - freq_only;
        assert_eq!(freq_only, 0);
        // Circles: the stable poles and the two circle legend markers.
        assert_eq!(count(&s, "circle"), stable + 2);
        assert_eq!(data_lines(&s), 1, "the PSD");
        // A cross is two line segments; each is one <line> or <polyline>.
        let lines = count(&s, "line") + count(&s, "polyline");
        assert!(lines >= 2 * crosses, "{lines} < 2 x {crosses}");
        for l in [
            "frequency (Hz)",
            "model order",
            "PSD ((m/s²)²/Hz)",
            "1: 7.66 Hz",
            "2: 15.00 Hz",
        ] {
            assert!(has_text(&s, l), "{l}: {:?}", texts(&s));
        }
        // Without a PSD the diagram is still drawn.
        let s2 = stabilization(&d, None, &[]).unwrap();
        assert_eq!(count(&s2, "circle"), stable + 2);
        assert_eq!(data_lines(&s2), 0);
    }

    #[test]
    fn mode_shape_has_a_disc_and_a_label_per_sensor() {
        let layout = crate::campaign::reference_layout(9.7);
        let m = mode(7.66, &layout);
        let s = mode_shape(&m, &layout, "Mode 1").unwrap();
        // 18 plan discs + 18 side markers + 1 legend disc; a line per sensor row.
        assert_eq!(count(&s, "circle"), 18 + 18 + 1);
        assert_eq!(data_lines(&s), 3);
        for sensor in &layout {
            assert!(has_text(&s, &sensor.id), "{}", sensor.id);
        }
        assert!(has_text(&s, "sensor line y = +0.75 m"));
        assert!(has_text(&s, "position along the span x (m)"));
        assert!(has_text(&s, "7.66 Hz"));
        // A sensor without position is left out and said so.
        let mut l2 = layout.clone();
        l2[0].x_m = f64::NAN;
        let s2 = mode_shape(&m, &l2, "Mode 1").unwrap();
        assert_eq!(count(&s2, "circle"), 17 + 17 + 1);
        assert!(has_text(&s2, "1 sensors without position"));
    }

    #[test]
    fn tracks_draw_one_line_per_track_and_panel() {
        let mk = |id: u64, f: f64| Track {
            id,
            shape: Shape::default(),
            history: (0..5)
                .map(|k| TrackPoint {
                    time_ns: 1_000_000_000_000 + k * 600_000_000_000,
                    frequency_hz: f + 0.01 * k as f64,
                    damping_ratio: 0.012,
                    frequency_std_hz: 0.01,
                    damping_std: 0.001,
                    mac_to_previous: None,
                })
                .collect(),
        };
        let t = vec![mk(1, 7.66), mk(2, 15.0)];
        let s = tracks(&t).unwrap();
        // Per panel and track: 5 markers.
        assert_eq!(count(&s, "circle"), 2 * 2 * 5);
        assert_eq!(data_lines(&s), 2 * 2);
        assert!(has_text(&s, "frequency (Hz)"));
        assert!(has_text(&s, "damping ratio (%)"));
        assert!(has_text(&s, "mode 2 (now 15.04 Hz)"));
        assert!(has_text(&s, "time since the first analysis (h)"));
        assert!(tracks(&[]).is_ok());
    }

    #[test]
    fn parametric_band_and_time_history() {
        let p = ParameterInfluence {
            name: "f_h".into(),
            samples: vec![1.6, 2.0, 2.8],
            mtvv: vec![0.5, 0.6, 0.7],
            band_min: curve(40, 0.5),
            band_max: curve(40, 0.7),
            band_mean: curve(40, 0.6),
            mtvv_mean: 0.6,
            mtvv_range: 0.2,
            mtvv_std: 0.1,
            mtvv_cv: 0.16,
            spearman: 1.0,
        };
        let s = parametric_band(&p, &curve(40, 0.62), 0.1, None).unwrap();
        assert_eq!(count(&s, "polygon"), 1);
        assert_eq!(data_lines(&s), 2, "mean and identified walker");
        assert!(has_text(
            &s,
            "Varying f_h alone (3 samples): MTVV 0.500..0.700 m/s²"
        ));
        assert!(has_text(&s, "identified walker"));
        let h = time_history(
            &curve(500, 0.3),
            100.0,
            Some((0.0, 3.0)),
            "acceleration (m/s²)",
            "A11",
        )
        .unwrap();
        assert!(has_text(&h, "walker on the span"));
        assert!(has_text(&h, "acceleration (m/s²)"));
        assert!(time_history(&[], f64::NAN, None, "", "").is_err());
    }

    #[test]
    #[ignore = "writes SVGs to /tmp/spanwatch-plots for looking at"]
    fn write_pictures() {
        let dir = std::path::Path::new("/tmp/spanwatch-plots");
        std::fs::create_dir_all(dir).unwrap();
        let layout = crate::campaign::reference_layout(9.7);
        let curves: Vec<Vec<f64>> = (0..6).map(|k| curve(90, 0.5 + 0.06 * k as f64)).collect();
        let w = |name: &str, s: String| std::fs::write(dir.join(name), s).unwrap();
        w(
            "rms.svg",
            rms_comfort(&curves, 0.1, &ComfortLimits::default(), "Running RMS").unwrap(),
        );
        w(
            "stab.svg",
            stabilization(&diagram(), Some(&psd()), &[mode(7.66, &layout)]).unwrap(),
        );
        w(
            "shape.svg",
            mode_shape(&mode(7.66, &layout), &layout, "Mode 1").unwrap(),
        );
        let cs: Vec<Curve> = (0..4)
            .map(|k| Curve::new(format!("curve {k}"), curve(60, 1.0 + k as f64)))
            .collect();
        w(
            "cmp.svg",
            curves_comparison(&cs, 0.1, "RMS (m/s²)", None, "before/after").unwrap(),
        );
    }
}
