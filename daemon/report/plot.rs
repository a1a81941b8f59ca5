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
use plotters::style::text_anchor::{HPos, Pos, VPos};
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
pub(super) const PALETTE: [RGBColor; 6] = [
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

pub(super) fn pe<E: std::fmt::Display>(e: E) -> ReportError {
    ReportError::Plot(e.to_string())
}

/// Draws into a fresh SVG of `w` x `h` and returns the document.
pub(super) fn svg(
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
pub(super) fn span(values: impl Iterator<Item = f64>, from_zero: bool) -> Range<f64> {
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
pub(super) fn tick_fmt(range: &Range<f64>) -> impl Fn(&f64) -> String {
    let step = (range.end - range.start).abs() / 8.0;
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10()).ceil().clamp(0.0, 6.0) as usize
    };
    // A tick at -1e-17 is zero, not "-0.0".
    move |v: &f64| {
        let v = if v.abs() < step * 1e-6 { 0.0 } else { *v };
        format!("{:.*}", decimals, v)
    }
}

pub(super) fn text_style(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().color(&BLACK)
}

/// A dashed reference line from `a` to `b`, and its label at `at` (the
/// limits on the comfort figures, the modes on the spectra).
#[allow(clippy::too_many_arguments)]
fn marked_line<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    a: (f64, f64),
    b: (f64, f64),
    (dash, gap): (u32, u32),
    style: ShapeStyle,
    label: String,
    at: (f64, f64),
    font: TextStyle,
) -> Result<(), ReportError>
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    chart
        .draw_series(DashedLineSeries::new([a, b], dash, gap, style))
        .map_err(pe)?;
    chart
        .draw_series(std::iter::once(Text::new(label, at, font)))
        .map_err(pe)?;
    Ok(())
}

/// The legend box, the same on every chart.
pub(super) fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    pos: SeriesLabelPosition,
    font_size: u32,
) -> Result<(), ReportError> {
    chart
        .configure_series_labels()
        .position(pos)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(text_style(font_size))
        .draw()
        .map_err(pe)
}

/// Width and height (px) of the legend box of `labels`, as plotters lays
/// it out (a row per entry, the sample before the text); text width is
/// estimated from the character count, like plotters' own naive font.
pub(super) fn legend_size(labels: &[&str], font_size: u32) -> (f64, f64) {
    let chars = labels.iter().map(|l| l.chars().count()).max().unwrap_or(0);
    let f = font_size as f64;
    (
        chars as f64 * 0.6 * f + 60.0,
        labels.len() as f64 * (f + 6.0) + 24.0,
    )
}

/// Raises the top of `y` until the data under the legend box stay below
/// it. `covered_max` is the largest value within the box's horizontal
/// extent; `box_h` and `plot_h` are the box's and the plotting area's
/// heights (px).
pub(super) fn room_for_legend(y: &mut Range<f64>, covered_max: f64, box_h: f64, plot_h: f64) {
    let free = 1.0 - (box_h + 8.0) / plot_h;
    if !(covered_max.is_finite() && free > 0.2) {
        return;
    }
    let top = y.start + (covered_max - y.start) / free;
    if top > y.end {
        y.end = top;
    }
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
    /// The y axis reaches at least this (figures meant to be compared).
    y_max: Option<f64>,
}

/// Plotting area of a [`WIDTH`] x [`HEIGHT`] chart with a caption (px).
const PLOT_W: f64 = WIDTH as f64 - 24.0 - 72.0;
const PLOT_H: f64 = HEIGHT as f64 - 24.0 - 30.0 - 48.0;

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
    if let Some(top) = c.y_max {
        y_range.end = y_range.end.max(top);
    }
    // The legend sits top left: keep the curves under it clear.
    let mut labels: Vec<&str> = c.lines.iter().map(|l| l.0.as_str()).collect();
    if let Some(b) = &band {
        labels.push(b.2.as_str());
    }
    let (box_w, box_h) = legend_size(&labels, 13);
    let covered_t = (box_w + 20.0) / PLOT_W * (x_range.end - x_range.start);
    let covered = (0..n)
        .take_while(|k| *k as f64 * c.dt_s <= covered_t)
        .flat_map(|k| {
            c.lines
                .iter()
                .filter_map(move |l| l.1.get(k).copied())
                .chain(band.iter().filter_map(move |b| b.1.get(k).copied()))
        })
        .filter(|v| v.is_finite())
        .fold(f64::NEG_INFINITY, f64::max);
    room_for_legend(&mut y_range, covered, box_h, PLOT_H);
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
                    text_style(12).pos(Pos::new(HPos::Right, VPos::Top)),
                )))
                .map_err(pe)?;
        }
        for (y, label, col) in &limits.lines {
            marked_line(
                &mut chart,
                (x_range.start, *y),
                (x_range.end, *y),
                (8, 5),
                col.stroke_width(2),
                label.clone(),
                (x_range.end - 0.005 * (x_range.end - x_range.start), *y),
                text_style(12)
                    .color(col)
                    .pos(Pos::new(HPos::Right, VPos::Bottom)),
            )?;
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
        legend(&mut chart, SeriesLabelPosition::UpperLeft, 13)?;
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
        y_max: None,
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
        y_max: None,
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
        y_max: None,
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
    parametric_band_to(p, base_curve, step_s, limits, None)
}

fn parametric_band_to(
    p: &ParameterInfluence,
    base_curve: &[f64],
    step_s: f64,
    limits: Option<&ComfortLimits>,
    y_max: Option<f64>,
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
        y_max,
    })
}

/// All parameters' bands of a report, one figure each, in report order, on
/// one y scale: band widths are what a reader compares between them.
pub fn parametric_bands(
    r: &ParametricReport,
    limits: Option<&ComfortLimits>,
) -> Result<Vec<(String, String)>, ReportError> {
    let top = r
        .parameters
        .iter()
        .flat_map(|p| p.band_max.iter().chain(&p.band_mean))
        .chain(&r.base_curve)
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let y_max = (top > 0.0).then_some(top * 1.05);
    r.parameters
        .iter()
        .map(|p| {
            Ok((
                p.name.clone(),
                parametric_band_to(p, &r.base_curve, r.step_s, limits, y_max)?,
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
    let data_top = max_order * 1.02 + 1.0;
    let mut y_range = 0.0..data_top;
    // Poles fill the whole height: the legend and the mode labels get a
    // strip of their own above the highest order.
    let psd_label = match psd {
        Some(p) if p.n_segments > 0 => format!("PSD ({} segments)", p.n_segments),
        _ => "PSD".to_string(),
    };
    let (_, box_h) = legend_size(
        &[
            psd_label.as_str(),
            "pole, not stable",
            "stable in frequency only",
            "stable pole (frequency, damping, shape)",
        ],
        13,
    );
    room_for_legend(
        &mut y_range,
        data_top,
        box_h + 18.0,
        540.0 - 24.0 - 30.0 - 48.0,
    );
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
    // The PSD's decades stretched like the orders, to stay under the legend.
    let (l0, l1) = ((plo * 0.5).ln(), (phi * 2.0).max(plo * 10.0).ln());
    let p_range = l0.exp()..(l0 + (l1 - l0) * y_range.end / data_top).exp();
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
            // No order ticks in the legend's strip: there are no poles there.
            .y_label_formatter(&|v| {
                if *v <= max_order + 1e-9 {
                    format!("{v:.0}")
                } else {
                    String::new()
                }
            })
            .axis_desc_style(text_style(15))
            .label_style(text_style(13))
            .light_line_style(RGBColor(240, 240, 240))
            .draw()
            .map_err(pe)?;
        chart
            .configure_secondary_axes()
            .y_desc("PSD ((m/s²)²/Hz)")
            .y_label_formatter(&|v| {
                if v.ln() <= l1 + 1e-9 {
                    format!("{v:.0e}")
                } else {
                    String::new()
                }
            })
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
                .label(psd_label.as_str())
                .legend(|(x, y)| {
                    PathElement::new(
                        vec![(x, y), (x + 20, y)],
                        RGBColor(31, 119, 180).stroke_width(2),
                    )
                });
        }
        for (k, m) in modes.iter().enumerate() {
            let col = PALETTE[0].mix(0.7);
            marked_line(
                &mut chart,
                (m.frequency_hz, 0.0),
                (m.frequency_hz, data_top),
                (6, 4),
                col.stroke_width(1),
                format!("{}: {:.2} Hz", k + 1, m.frequency_hz),
                (m.frequency_hz, data_top),
                text_style(12)
                    .color(&PALETTE[0])
                    .pos(Pos::new(HPos::Center, VPos::Bottom)),
            )?;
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
        legend(&mut *chart, SeriesLabelPosition::UpperLeft, 13)?;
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
/// With `span_m`, the x axis is the span 0..L with the two supports drawn
/// (triangles at x = 0 and x = L on the zero line): a shape is read against
/// where the deck cannot move, not against the sensors' extent.
pub fn mode_shape(
    mode: &Mode,
    sensors: &[Sensor],
    title: &str,
    span_m: Option<f64>,
) -> Result<String, ReportError> {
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
    let span_m = span_m.filter(|l| l.is_finite() && *l > 0.0);
    let x_range = match span_m {
        Some(l) => 0.0..l,
        None => span(pts.iter().map(|p| p.0.x_m), true),
    };
    // Room on the right for the legends, away from the data.
    let width = (x_range.end - x_range.start).max(1.0);
    let x_range = x_range.start..x_range.start + width * 1.5;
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
        if let Some(l) = span_m {
            let grey = RGBColor(90, 90, 90);
            side.draw_series([0.0, l].map(|x| {
                EmptyElement::at((x, 0.0))
                    + Polygon::new(vec![(0, 0), (-9, 14), (9, 14)], grey.filled())
            }))
            .map_err(pe)?
            .label(format!("supports, x = 0 and {l:.2} m"))
            .legend(move |(x, y)| {
                Polygon::new(
                    vec![(x + 10, y - 6), (x + 3, y + 6), (x + 17, y + 6)],
                    grey.filled(),
                )
            });
        }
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
        legend(&mut side, SeriesLabelPosition::UpperRight, 13)?;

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
                    text_style(11).pos(Pos::new(HPos::Center, VPos::Top)),
                )
        }))
        .map_err(pe)?
        .label("disc area = |value|; red up, blue down")
        .legend(move |(x, y)| Circle::new((x + 10, y), 5, up.filled()));
        legend(&mut plan, SeriesLabelPosition::UpperRight, 12)?;
        Ok(())
    })
}

/// A track as drawn: (legend label, frequency change points, damping points).
type TrackSeries = (String, Vec<(f64, f64)>, Vec<(f64, f64)>);

/// Tracked modes over time, one colour per track, time in hours from the
/// first analysis. Above, each mode's frequency as its change (%) from the
/// track's first analysis: modes 7 and 15 Hz apart share one axis, and a
/// drift of a few tenths of a percent (temperature, or damage) stays
/// visible; the legend gives the frequency now. Below, the damping ratio.
pub fn tracks(tracks: &[Track]) -> Result<String, ReportError> {
    let t0 = tracks
        .iter()
        .flat_map(|t| t.history.iter().map(|p| p.time_ns))
        .min()
        .unwrap_or(0);
    let t1 = tracks
        .iter()
        .flat_map(|t| t.history.iter().map(|p| p.time_ns))
        .max()
        .unwrap_or(0);
    // Minutes for a recording of an hour or two (a daemon file), hours beyond.
    let (unit_ns, unit) = if (t1.saturating_sub(t0)) as f64 > 2.0 * 3.6e12 {
        (3.6e12, "h")
    } else {
        (6e10, "min")
    };
    let hours = |ns: u64| (ns.saturating_sub(t0)) as f64 / unit_ns;
    let series: Vec<TrackSeries> = tracks
        .iter()
        .map(|t| {
            let f0 = t
                .history
                .iter()
                .map(|p| p.frequency_hz)
                .find(|f| f.is_finite() && *f > 0.0);
            let df = t
                .history
                .iter()
                .filter_map(|p| {
                    f0.map(|f0| (hours(p.time_ns), 100.0 * (p.frequency_hz / f0 - 1.0)))
                })
                .filter(|p| p.1.is_finite())
                .collect();
            let z = t
                .history
                .iter()
                .map(|p| (hours(p.time_ns), p.damping_ratio * 100.0))
                .filter(|p| p.1.is_finite())
                .collect();
            let label = match (f0, t.latest()) {
                (Some(f0), Some(p)) => {
                    format!(
                        "track {}: {:.2} Hz at first, now {:.3} Hz",
                        t.id, f0, p.frequency_hz
                    )
                }
                _ => format!("track {}", t.id),
            };
            (label, df, z)
        })
        .collect();
    let mut x_range = span(
        series
            .iter()
            .flat_map(|s| s.1.iter().chain(&s.2).map(|p| p.0)),
        true,
    );
    // Time starts at the first analysis; a single analysis still gets an
    // axis one unit long rather than one around zero.
    x_range = 0.0..x_range.end.max(1.0);
    let labels: Vec<&str> = series.iter().map(|s| s.0.as_str()).collect();
    let (box_w, box_h) = legend_size(&labels, 12);
    let from = x_range.end - (box_w + 20.0) / PLOT_W * (x_range.end - x_range.start);
    // Keep the lines under the legend (top right) clear of it.
    let ranged = |pick: fn(&TrackSeries) -> &Vec<(f64, f64)>, from_zero: bool, plot_h: f64| {
        let mut r = span(
            series.iter().flat_map(|s| pick(s).iter().map(|p| p.1)),
            from_zero,
        );
        let covered = series
            .iter()
            .flat_map(|s| pick(s).iter())
            .filter(|p| p.0 >= from)
            .fold(f64::NEG_INFINITY, |m, p| m.max(p.1));
        room_for_legend(&mut r, covered, box_h, plot_h);
        r
    };
    let f_range = ranged(|s| &s.1, false, 300.0 - 30.0 - 20.0 - 44.0);
    let z_range = ranged(|s| &s.2, true, 340.0 - 20.0 - 44.0);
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
            (&top, &f_range, "frequency change (%)", false),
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
                .x_desc(format!("time since the first analysis ({unit})"))
                .y_desc(desc)
                .x_label_formatter(&xf)
                .y_label_formatter(&yf)
                .axis_desc_style(text_style(15))
                .label_style(text_style(13))
                .light_line_style(RGBColor(240, 240, 240))
                .draw()
                .map_err(pe)?;
            for (k, (label, df, z)) in series.iter().enumerate() {
                let col = PALETTE[k % PALETTE.len()];
                let pts = if damping { z } else { df };
                chart
                    .draw_series(LineSeries::new(pts.iter().copied(), col.stroke_width(2)))
                    .map_err(pe)?
                    .label(label.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                    });
                chart
                    .draw_series(pts.iter().map(|p| Circle::new(*p, 3, col.filled())))
                    .map_err(pe)?;
            }
            legend(&mut chart, SeriesLabelPosition::UpperRight, 12)?;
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
    let mut y_range = -a..a;
    let (box_w, box_h) = legend_size(&["walker on the span", "acceleration"], 13);
    let plot_w = PLOT_W;
    let from = x_range.end - (box_w + 20.0) / plot_w * (x_range.end - x_range.start);
    let covered = values
        .iter()
        .enumerate()
        .filter(|(k, v)| *k as f64 * dt >= from && v.is_finite())
        .fold(f64::NEG_INFINITY, |m, (_, v)| m.max(*v));
    room_for_legend(&mut y_range, covered, box_h, 360.0 - 24.0 - 30.0 - 48.0);
    y_range.start = -y_range.end;
    // Far more samples than pixels: draw each run's envelope.
    let runs: Vec<Vec<(f64, f64)>> = {
        let r = runs(values, dt);
        let total: usize = r.iter().map(|x| x.len()).sum();
        r.iter()
            .map(|x| min_max_thin(x, (1600 * x.len()).div_ceil(total.max(1))))
            .collect()
    };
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
                    ZONES[0].mix(0.6).filled(),
                )))
                .map_err(pe)?
                .label("walker on the span")
                .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], ZONES[0].filled()));
        }
        let mut first = true;
        for run in runs {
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
        legend(&mut chart, SeriesLabelPosition::UpperRight, 13)?;
        Ok(())
    })
}

/// At most about 2 x `bins` points: the smallest and the largest of each
/// run of consecutive points, in time order, so that a signal sampled far
/// finer than the pixels is drawn as its envelope instead of as steps of
/// rounded pixel coordinates.
fn min_max_thin(pts: &[(f64, f64)], bins: usize) -> Vec<(f64, f64)> {
    let bins = bins.max(1);
    if pts.len() <= 2 * bins {
        return pts.to_vec();
    }
    let per = pts.len().div_ceil(bins);
    let mut out = Vec::with_capacity(2 * bins + 2);
    for c in pts.chunks(per) {
        let lo = c.iter().copied().min_by(|a, b| a.1.total_cmp(&b.1));
        let hi = c.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1));
        if let (Some(lo), Some(hi)) = (lo, hi) {
            if lo.0 <= hi.0 {
                out.extend([lo, hi]);
            } else {
                out.extend([hi, lo]);
            }
        }
    }
    out
}

/// Tick label for a logarithmic axis: enough decimals for the value itself.
fn log_tick(v: &f64) -> String {
    if !(v.is_finite() && *v > 0.0) {
        return String::new();
    }
    if *v >= 1.0 {
        format!("{v:.0}")
    } else {
        let d = (-v.log10() - 1e-9).ceil().clamp(0.0, 9.0) as usize;
        format!("{v:.d$}")
    }
}

/// At most `bins` points: the largest value of each run of consecutive
/// points, at its own time (peaks are what a reader looks for).
fn envelope(pts: &[(f64, f64)], bins: usize) -> Vec<(f64, f64)> {
    if pts.len() <= 2 * bins.max(1) {
        return pts.to_vec();
    }
    let per = pts.len().div_ceil(bins.max(1));
    pts.chunks(per)
        .filter_map(|c| c.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1)))
        .collect()
}

/// The comfort channel's running RMS over a whole recording (`values[k]` at
/// `t_s[k]` from the start), on a logarithmic axis: ambient vibration sits
/// orders of magnitude below the comfort limits and a crossing reaches
/// them, and both have to be readable. Class zones and limits as in
/// [`rms_comfort`]; `shaded` intervals (s, the walking trials) in blue.
/// Long records are drawn as the largest value of each run of points (the
/// title says so). No legend: on a log axis the limits crowd the top, and
/// a legend box would hide either them or the quiet periods.
pub fn recording_rms(
    t_s: &[f64],
    values: &[f64],
    limits: &ComfortLimits,
    shaded: &[(f64, f64)],
    title: &str,
) -> Result<String, ReportError> {
    if t_s.len() != values.len() {
        return Err(ReportError::BadInput(format!(
            "{} times for {} values",
            t_s.len(),
            values.len()
        )));
    }
    let raw: Vec<(f64, f64)> = t_s
        .iter()
        .zip(values)
        .filter(|(t, v)| t.is_finite() && v.is_finite() && **v > 0.0)
        .map(|(t, v)| (*t, *v))
        .collect();
    let t_end = raw
        .iter()
        .map(|p| p.0)
        .chain(shaded.iter().map(|s| s.1))
        .filter(|t| t.is_finite())
        .fold(0.0f64, f64::max);
    // Minutes once seconds stop being a readable unit.
    let (scale, unit) = if t_end > 300.0 {
        (1.0 / 60.0, "min")
    } else {
        (1.0, "s")
    };
    let pts: Vec<(f64, f64)> = envelope(&raw, 2000)
        .into_iter()
        .map(|(t, v)| (t * scale, v))
        .collect();
    let x_range = 0.0..(t_end * scale).max(1e-3);
    let mut sorted: Vec<f64> = raw.iter().map(|p| p.1).collect();
    sorted.sort_by(f64::total_cmp);
    // The 1st percentile, not the minimum: the RMS window filling from zero
    // at the start would otherwise stretch the axis over decades of nothing.
    let floor = sorted.get(sorted.len() / 100).copied().unwrap_or(1e-3);
    let top = sorted.last().copied().unwrap_or(1e-3);
    let first_limit = limits
        .class_limits
        .first()
        .copied()
        .unwrap_or(limits.en1990_limit)
        .max(limits.en1990_limit);
    let mut y_hi = top.max(first_limit) * 1.3;
    // A limit just under the top would have its label cut by the frame.
    for l in limits.class_limits.iter().chain([&limits.en1990_limit]) {
        if *l < y_hi && *l * 1.15 > y_hi {
            y_hi = *l * 1.15;
        }
    }
    let y_lo = 10f64.powf((floor / 2.0).clamp(1e-6, y_hi / 20.0).log10().floor());
    // Labels at 1, 2 and 5 x 10^k (at 10^k alone over more than three
    // decades), lines at every integer multiple: a decade-only log axis
    // leaves the ambient level unreadable.
    let labelled: &[i32] = if y_hi / y_lo > 1.5e3 {
        &[1]
    } else {
        &[1, 2, 5]
    };
    let (mut bold, mut light) = (Vec::new(), Vec::new());
    let mut decade = y_lo;
    while decade < y_hi {
        for m in 1..10 {
            let v = decade * m as f64;
            if v >= y_lo && v <= y_hi {
                if labelled.contains(&m) {
                    bold.push(v);
                } else {
                    light.push(v);
                }
            }
        }
        decade *= 10.0;
    }
    let lim = comfort_limits(limits, y_hi);
    let mut notes = Vec::new();
    if !shaded.is_empty() {
        notes.push("blue: walker on the span");
    }
    if pts.len() < raw.len() {
        notes.push("largest value per interval drawn");
    }
    let title = if notes.is_empty() {
        title.to_string()
    } else {
        format!("{title} ({})", notes.join("; "))
    };
    svg(WIDTH, HEIGHT, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(&title, text_style(20))
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d(
                x_range.clone(),
                (y_lo..y_hi)
                    .log_scale()
                    .with_key_points(bold.clone())
                    .with_light_points(light.clone()),
            )
            .map_err(pe)?;
        let xf = tick_fmt(&x_range);
        chart
            .configure_mesh()
            .x_desc(format!("time from the start of the recording ({unit})"))
            .y_desc("1 s running RMS acceleration (m/s², log scale)")
            .x_label_formatter(&xf)
            .y_label_formatter(&log_tick)
            .axis_desc_style(text_style(15))
            .label_style(text_style(13))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(pe)?;
        let right = x_range.end - 0.005 * (x_range.end - x_range.start);
        // Zone colours only: the limit lines carry the class names.
        for (lo, hi, col, _) in &lim.zones {
            let lo = lo.max(y_lo);
            if *hi <= lo {
                continue;
            }
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x_range.start, lo), (x_range.end, *hi)],
                    col.mix(0.8).filled(),
                )))
                .map_err(pe)?;
        }
        chart
            .draw_series(shaded.iter().map(|(a, b)| {
                Rectangle::new(
                    [(a * scale, y_lo), (b * scale, y_hi)],
                    PALETTE[1].mix(0.15).filled(),
                )
            }))
            .map_err(pe)?;
        let left = x_range.start + 0.005 * (x_range.end - x_range.start);
        for (y, label, col) in &lim.lines {
            // EN 1990 on the left, the class limits on the right: on a log
            // axis 0.5, 0.7 and 1 m/s² are about a label's height apart.
            let (at, h) = if label.starts_with("EN 1990") {
                (left, HPos::Left)
            } else {
                (right, HPos::Right)
            };
            marked_line(
                &mut chart,
                (x_range.start, *y),
                (x_range.end, *y),
                (8, 5),
                col.stroke_width(2),
                label.clone(),
                (at, *y),
                text_style(12).color(col).pos(Pos::new(h, VPos::Bottom)),
            )?;
        }
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), BLACK.stroke_width(1)))
            .map_err(pe)?;
        Ok(())
    })
}

/// A power spectral density on a logarithmic axis up to `f_max_hz` (all of
/// it when `None`), with `marks` (frequency, label) as dashed vertical
/// lines: the model's natural frequencies, say. One curve, so no legend:
/// the title says what it is.
pub fn spectrum(
    p: &WelchPsd,
    marks: &[(f64, String)],
    f_max_hz: Option<f64>,
    title: &str,
) -> Result<String, ReportError> {
    let f_top = p
        .freqs
        .iter()
        .copied()
        .filter(|f| f.is_finite())
        .fold(0.0f64, f64::max);
    let f_max = f_max_hz.unwrap_or(f_top).min(f_top.max(1e-3));
    if !(f_max.is_finite() && f_max > 0.0) {
        return Err(ReportError::BadInput(
            "the spectrum has no positive frequency".into(),
        ));
    }
    let pts: Vec<(f64, f64)> = p
        .freqs
        .iter()
        .zip(&p.values)
        .filter(|(f, v)| **f <= f_max && v.is_finite() && **v > 0.0)
        .map(|(f, v)| (*f, *v))
        .collect();
    let (lo, hi) = pts.iter().fold((f64::INFINITY, 0.0f64), |(a, b), q| {
        (a.min(q.1), b.max(q.1))
    });
    let (lo, hi) = if pts.is_empty() {
        (1e-6, 1.0)
    } else {
        (lo, hi)
    };
    let y_range = (lo * 0.5)..(hi * 3.0).max(lo * 10.0);
    let x_range = 0.0..f_max;
    svg(WIDTH, HEIGHT, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, text_style(20))
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(84)
            .build_cartesian_2d(x_range.clone(), y_range.clone().log_scale())
            .map_err(pe)?;
        let xf = tick_fmt(&x_range);
        chart
            .configure_mesh()
            .x_desc("frequency (Hz)")
            .y_desc("PSD ((m/s²)²/Hz, log scale)")
            .x_label_formatter(&xf)
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .axis_desc_style(text_style(15))
            .label_style(text_style(13))
            .light_line_style(RGBColor(240, 240, 240))
            .draw()
            .map_err(pe)?;
        for (f, text) in marks.iter().filter(|m| m.0 > 0.0 && m.0 <= f_max) {
            marked_line(
                &mut chart,
                (*f, y_range.start),
                (*f, y_range.end),
                (6, 4),
                PALETTE[0].mix(0.7).stroke_width(1),
                format!(" {text}"),
                (*f, y_range.end),
                text_style(12)
                    .color(&PALETTE[0])
                    .pos(Pos::new(HPos::Left, VPos::Top)),
            )?;
        }
        chart
            .draw_series(LineSeries::new(
                pts.iter().copied(),
                PALETTE[1].stroke_width(2),
            ))
            .map_err(pe)?;
        Ok(())
    })
}

/// Everything a bar chart shows.
struct BarChart<'a> {
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    categories: &'a [String],
    /// (label, one value per category (NaN: no bar), colour)
    series: Vec<(String, &'a [f64], RGBColor)>,
    /// The series share one slot per category (each category has a value
    /// in one of them) instead of standing side by side.
    overlay: bool,
    /// Horizontal reference lines (value, legend label, colour).
    hlines: Vec<(f64, String, RGBColor)>,
}

fn bar_chart(c: &BarChart) -> Result<String, ReportError> {
    let n = c.categories.len();
    let x_range = -0.5..(n.max(1) as f64 - 0.5);
    let y_top = c
        .series
        .iter()
        .flat_map(|s| s.1.iter().copied())
        .chain(c.hlines.iter().map(|h| h.0))
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let mut y_range = 0.0..if y_top > 0.0 { y_top * 1.08 } else { 1.0 };
    // The legend (series and reference lines) sits top left, over the
    // first categories: keep their bars under it.
    let labels: Vec<&str> = c
        .series
        .iter()
        .map(|s| s.0.as_str())
        .chain(c.hlines.iter().map(|h| h.1.as_str()))
        .collect();
    let (box_w, box_h) = legend_size(&labels, 13);
    let covered_x = x_range.start + (box_w + 20.0) / PLOT_W * (x_range.end - x_range.start);
    let covered = c
        .series
        .iter()
        .flat_map(|s| s.1.iter().enumerate())
        .filter(|(i, v)| (*i as f64 - 0.4) <= covered_x && v.is_finite())
        .fold(f64::NEG_INFINITY, |m, (_, v)| m.max(*v));
    room_for_legend(&mut y_range, covered, box_h, PLOT_H);
    let slots = if c.overlay { 1 } else { c.series.len().max(1) };
    let width = 0.8 / slots as f64;
    let cats = c.categories;
    let xf = move |v: &f64| {
        let k = v.round();
        if (v - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < cats.len() {
            cats[k as usize].clone()
        } else {
            String::new()
        }
    };
    svg(WIDTH, HEIGHT, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(c.title, text_style(20))
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d(x_range.clone(), y_range.clone())
            .map_err(pe)?;
        let yf = tick_fmt(&y_range);
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n.clamp(1, 25))
            .x_desc(c.x_label)
            .y_desc(c.y_label)
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .axis_desc_style(text_style(15))
            .label_style(text_style(13))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(pe)?;
        for (j, (label, values, col)) in c.series.iter().enumerate() {
            let slot = if c.overlay { 0 } else { j };
            let col = *col;
            chart
                .draw_series(
                    values
                        .iter()
                        .enumerate()
                        .filter(|(_, v)| v.is_finite())
                        .map(|(i, v)| {
                            let x0 = i as f64 - 0.4 + slot as f64 * width;
                            Rectangle::new([(x0, 0.0), (x0 + width, *v)], col.filled())
                        }),
                )
                .map_err(pe)?
                .label(label.as_str())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], col.filled()));
        }
        for (y, label, col) in &c.hlines {
            let style = col.stroke_width(2);
            chart
                .draw_series(DashedLineSeries::new(
                    [(x_range.start, *y), (x_range.end, *y)],
                    8,
                    5,
                    style,
                ))
                .map_err(pe)?
                .label(label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft, 13)?;
        Ok(())
    })
}

/// J2 of every identification run (fig. 11): the runs within the validity
/// limit (averaged into the result) in blue, the dropped ones grey, the
/// limit and the J2 of the averaged parameters as dashed lines.
pub fn run_j2(
    run_j2_pct: &[f64],
    valid_j2_pct: f64,
    mean_params_j2_pct: f64,
) -> Result<String, ReportError> {
    let categories: Vec<String> = (1..=run_j2_pct.len()).map(|k| k.to_string()).collect();
    let (valid, dropped): (Vec<f64>, Vec<f64>) = run_j2_pct
        .iter()
        .map(|&j| {
            if j <= valid_j2_pct {
                (j, f64::NAN)
            } else {
                (f64::NAN, j)
            }
        })
        .unzip();
    let n_valid = valid.iter().filter(|v| v.is_finite()).count();
    let title = format!(
        "J2 of every run: {n_valid} of {} within {valid_j2_pct} %",
        run_j2_pct.len()
    );
    let mut hlines = vec![(
        valid_j2_pct,
        format!("validity limit {valid_j2_pct} %"),
        RGBColor(200, 0, 0),
    )];
    if mean_params_j2_pct.is_finite() {
        hlines.push((
            mean_params_j2_pct,
            format!("J2 of the averaged parameters {mean_params_j2_pct:.2} %"),
            BLACK,
        ));
    }
    bar_chart(&BarChart {
        title: &title,
        x_label: "run",
        y_label: "J2 (% of the measured MTVV)",
        categories: &categories,
        series: vec![
            (format!("valid run ({n_valid})"), &valid, PALETTE[1]),
            (
                format!("dropped run ({})", run_j2_pct.len() - n_valid),
                &dropped,
                BAND,
            ),
        ],
        overlay: true,
        hlines,
    })
}

/// Side-by-side bars per category, one colour per curve (its values one
/// per category), with an optional dashed reference line.
pub fn grouped_bars(
    categories: &[String],
    series: &[Curve],
    x_label: &str,
    y_label: &str,
    reference: Option<(f64, &str)>,
    title: &str,
) -> Result<String, ReportError> {
    if let Some(s) = series.iter().find(|s| s.values.len() != categories.len()) {
        return Err(ReportError::BadInput(format!(
            "{}: {} values for {} categories",
            s.label,
            s.values.len(),
            categories.len()
        )));
    }
    bar_chart(&BarChart {
        title,
        x_label,
        y_label,
        categories,
        series: series
            .iter()
            .enumerate()
            .map(|(k, s)| {
                (
                    s.label.clone(),
                    s.values.as_slice(),
                    PALETTE[k % PALETTE.len()],
                )
            })
            .collect(),
        overlay: false,
        hlines: reference
            .map(|(v, l)| vec![(v, l.to_string(), RGBColor(90, 90, 90))])
            .unwrap_or_default(),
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
            .map(|n| n.text().unwrap_or("").trim().to_string())
            .collect()
    }

    /// Filled rectangles of one colour (`#RRGGBB`, as plotters writes it).
    pub(crate) fn filled_rects(svg: &str, fill: &str) -> usize {
        let doc = roxmltree::Document::parse(svg).unwrap();
        doc.descendants()
            .filter(|n| n.tag_name().name() == "rect" && n.attribute("fill") == Some(fill))
            .count()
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
            reliability: None,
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
        let s = mode_shape(&m, &layout, "Mode 1", None).unwrap();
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
        let s2 = mode_shape(&m, &l2, "Mode 1", None).unwrap();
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
        assert!(has_text(&s, "frequency change (%)"));
        assert!(has_text(&s, "damping ratio (%)"));
        assert!(has_text(&s, "track 2: 15.00 Hz at first, now 15.040 Hz"));
        // 40 minutes of analyses: a minute axis; a day of them: hours.
        assert!(has_text(&s, "time since the first analysis (min)"));
        let mut day = mk(1, 7.66);
        for p in day.history.iter_mut() {
            p.time_ns *= 100;
        }
        assert!(has_text(
            &tracks(&[day]).unwrap(),
            "time since the first analysis (h)"
        ));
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
    fn recording_rms_is_logarithmic_with_limits_and_trials() {
        let t: Vec<f64> = (0..6000).map(|k| k as f64 * 0.1).collect();
        // Ambient 0.005 m/s² with one crossing reaching 0.8.
        let v: Vec<f64> = t
            .iter()
            .map(|&t| {
                if (100.0..110.0).contains(&t) {
                    0.8
                } else {
                    0.005
                }
            })
            .collect();
        let s = recording_rms(&t, &v, &ComfortLimits::default(), &[(100.0, 110.0)], "R").unwrap();
        assert_eq!(data_lines(&s), 1);
        // 600 s: minutes; 6000 points: drawn as at most ~2000.
        assert!(has_text(&s, "time from the start of the recording (min)"));
        assert!(has_text(
            &s,
            "R (blue: walker on the span; largest value per interval drawn)"
        ));
        assert!(has_text(&s, "CL1/CL2 0.5 m/s²"));
        assert!(has_text(&s, "EN 1990 0.7 m/s²"));
        assert!(has_text(&s, "CL2/CL3 1 m/s²"), "{:?}", texts(&s));
        // Decades on the axis: 0.01 and 0.1 are both labelled.
        assert!(
            has_text(&s, "0.01") && has_text(&s, "0.1"),
            "{:?}",
            texts(&s)
        );
        let doc = roxmltree::Document::parse(&s).unwrap();
        let line = doc
            .descendants()
            .find(|n| {
                n.tag_name().name() == "polyline"
                    && n.attribute("points")
                        .unwrap_or("")
                        .split_whitespace()
                        .count()
                        > 2
            })
            .unwrap();
        let n = line.attribute("points").unwrap().split_whitespace().count();
        assert!((1000..=2100).contains(&n), "{n} points");
        // The crossing's peak survives the thinning.
        let e = envelope(
            &t.iter().copied().zip(v.iter().copied()).collect::<Vec<_>>(),
            50,
        );
        assert!(e.len() <= 50);
        assert!(e.iter().any(|p| p.1 == 0.8));
        assert!(matches!(
            recording_rms(&t, &v[1..], &ComfortLimits::default(), &[], "R"),
            Err(ReportError::BadInput(_))
        ));
        // Nothing positive: still a figure.
        assert!(recording_rms(&[0.0], &[0.0], &ComfortLimits::default(), &[], "R").is_ok());
    }

    #[test]
    fn log_ticks_show_the_value() {
        assert_eq!(log_tick(&0.001), "0.001");
        assert_eq!(log_tick(&0.05), "0.05");
        assert_eq!(log_tick(&0.3), "0.3");
        assert_eq!(log_tick(&2.0), "2");
        assert_eq!(log_tick(&0.0), "");
    }

    #[test]
    fn spectrum_has_the_psd_and_the_marks() {
        let marks = vec![
            (7.66, "mode 1 7.66 Hz".to_string()),
            (30.0, "beyond".to_string()),
        ];
        let s = spectrum(&psd(), &marks, Some(15.0), "mean PSD").unwrap();
        assert_eq!(data_lines(&s), 1);
        assert!(has_text(&s, "mode 1 7.66 Hz"));
        assert!(!has_text(&s, "beyond"), "outside the axis");
        assert!(has_text(&s, "PSD ((m/s²)²/Hz, log scale)"));
        assert!(has_text(&s, "mean PSD"));
        let empty = WelchPsd {
            freqs: vec![],
            values: vec![],
            n_segments: 0,
        };
        assert!(spectrum(&empty, &[], None, "").is_err());
    }

    #[test]
    fn bars_have_one_rectangle_per_value() {
        let runs = [3.0, 4.5, 12.0, 2.0, f64::NAN];
        let s = run_j2(&runs, 5.0, 3.4).unwrap();
        // Valid runs blue, dropped grey, each with its legend sample; the
        // NaN run has no bar.
        assert_eq!(filled_rects(&s, "#1F77B4"), 3 + 1);
        assert_eq!(filled_rects(&s, "#969696"), 2);
        assert!(has_text(&s, "J2 of every run: 3 of 5 within 5 %"));
        assert!(has_text(&s, "validity limit 5 %"));
        assert!(has_text(&s, "J2 of the averaged parameters 3.40 %"));
        let cats: Vec<String> = ["T1", "T2"].iter().map(|s| s.to_string()).collect();
        let g = grouped_bars(
            &cats,
            &[
                Curve::new("before", vec![60.0, 70.0]),
                Curve::new("after", vec![3.0, 4.0]),
            ],
            "crossing",
            "J2 (%)",
            Some((5.0, "fits below 5 %")),
            "G",
        )
        .unwrap();
        assert_eq!(filled_rects(&g, "#D62728"), 2 + 1);
        assert_eq!(filled_rects(&g, "#1F77B4"), 2 + 1);
        assert!(has_text(&g, "T1") && has_text(&g, "T2") && has_text(&g, "fits below 5 %"));
        assert!(grouped_bars(&cats, &[Curve::new("x", vec![1.0])], "", "", None, "").is_err());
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
            mode_shape(&mode(7.66, &layout), &layout, "Mode 1", Some(9.7)).unwrap(),
        );
        let cs: Vec<Curve> = (0..4)
            .map(|k| Curve::new(format!("curve {k}"), curve(60, 1.0 + k as f64)))
            .collect();
        w(
            "cmp.svg",
            curves_comparison(&cs, 0.1, "RMS (m/s²)", None, "before/after").unwrap(),
        );
        // Tracks over a day: a slow drift of mode 1, a steady mode 3.
        let mk = |id: u64, f: f64, drift: f64| Track {
            id,
            shape: Shape::default(),
            history: (0..24)
                .map(|k| TrackPoint {
                    time_ns: k * 3_600_000_000_000,
                    frequency_hz: f + drift * (k as f64 / 4.0).sin(),
                    damping_ratio: 0.014 + 0.001 * (k as f64 / 3.0).cos(),
                    frequency_std_hz: 0.01,
                    damping_std: 0.001,
                    mac_to_previous: None,
                })
                .collect(),
        };
        w(
            "tracks.svg",
            tracks(&[mk(1, 7.66, 0.05), mk(3, 15.01, 0.02)]).unwrap(),
        );
        w(
            "history.svg",
            time_history(
                &(0..1000)
                    .map(|k| (k as f64 * 0.3).sin() * curve(1000, 1.2)[k])
                    .collect::<Vec<_>>(),
                100.0,
                Some((0.0, 7.5)),
                "vertical acceleration (m/s²)",
                "Simulated acceleration",
            )
            .unwrap(),
        );
        w(
            "bars.svg",
            run_j2(
                &(0..100)
                    .map(|k| {
                        2.0 + (k as f64 * 0.37).sin().abs() * if k % 4 == 0 { 12.0 } else { 3.0 }
                    })
                    .collect::<Vec<_>>(),
                5.0,
                3.4,
            )
            .unwrap(),
        );
        let t: Vec<f64> = (0..6000).map(|k| k as f64 * 0.1).collect();
        let v: Vec<f64> = t
            .iter()
            .map(|&t| {
                0.004
                    + if (100.0..110.0).contains(&t) {
                        0.8
                    } else {
                        0.0
                    }
            })
            .collect();
        w(
            "recording.svg",
            recording_rms(
                &t,
                &v,
                &ComfortLimits::default(),
                &[(100.0, 110.0)],
                "Recording",
            )
            .unwrap(),
        );
        w(
            "psd.svg",
            spectrum(&psd(), &[(7.66, "mode 1 7.66 Hz".into())], None, "Spectrum").unwrap(),
        );
    }
}
