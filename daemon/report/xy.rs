//! One generic x-y chart (lines and/or markers, horizontal reference lines,
//! vertical event marks) for the history page's figures.

use super::plot::{legend, pe, span, svg, text_style, tick_fmt, HEIGHT, PALETTE, WIDTH};
use super::ReportError;
use plotters::prelude::*;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Draw {
    Line,
    Markers,
    /// A line through the markers.
    Both,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub label: String,
    /// Non-finite points split a line and are not drawn.
    pub points: Vec<(f64, f64)>,
    pub draw: Draw,
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct Chart {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub series: Vec<Series>,
    /// Dashed horizontal lines (value, label): control limits.
    pub hlines: Vec<(f64, String)>,
    /// Vertical marks (x, label): alerts.
    pub vlines: Vec<(f64, String)>,
}

pub fn chart(c: &Chart) -> Result<String, ReportError> {
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let xr = span(
        c.series
            .iter()
            .flat_map(|s| s.points.iter().filter(finite).map(|p| p.0))
            .chain(c.vlines.iter().map(|v| v.0)),
        false,
    );
    let yr = span(
        c.series
            .iter()
            .flat_map(|s| s.points.iter().filter(finite).map(|p| p.1))
            .chain(c.hlines.iter().map(|h| h.0)),
        false,
    );
    // Room above the data for the legend.
    let yr = yr.start..yr.end + (yr.end - yr.start) * 0.04 * (c.series.len() as f64 + 1.0);
    svg(WIDTH, HEIGHT, |root| {
        let mut ch = ChartBuilder::on(root)
            .caption(&c.title, text_style(18))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(72)
            .build_cartesian_2d(xr.clone(), yr.clone())
            .map_err(pe)?;
        let (xf, yf) = (tick_fmt(&xr), tick_fmt(&yr));
        ch.configure_mesh()
            .x_desc(c.x_desc.as_str())
            .y_desc(c.y_desc.as_str())
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .axis_desc_style(text_style(15))
            .label_style(text_style(13))
            .light_line_style(RGBColor(240, 240, 240))
            .draw()
            .map_err(pe)?;
        for (v, label) in &c.hlines {
            let style = RGBColor(120, 120, 120).stroke_width(1);
            ch.draw_series(DashedLineSeries::new(
                [(xr.start, *v), (xr.end, *v)],
                6,
                4,
                style,
            ))
            .map_err(pe)?;
            ch.draw_series(std::iter::once(Text::new(
                label.clone(),
                (xr.start + (xr.end - xr.start) * 0.01, *v),
                text_style(12),
            )))
            .map_err(pe)?;
        }
        for (x, label) in &c.vlines {
            let style = RGBColor(214, 39, 40).stroke_width(1);
            ch.draw_series(DashedLineSeries::new(
                [(*x, yr.start), (*x, yr.end)],
                3,
                3,
                style,
            ))
            .map_err(pe)?;
            ch.draw_series(std::iter::once(Text::new(
                label.clone(),
                (*x, yr.end - (yr.end - yr.start) * 0.02),
                text_style(12).color(&RGBColor(214, 39, 40)),
            )))
            .map_err(pe)?;
        }
        for (k, s) in c.series.iter().enumerate() {
            let col = PALETTE[k % PALETTE.len()];
            let mut labelled = false;
            if matches!(s.draw, Draw::Line | Draw::Both) {
                // Runs of finite points, so a gap is a gap.
                let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
                for p in &s.points {
                    if finite(&p) {
                        runs.last_mut().unwrap().push(*p);
                    } else if !runs.last().unwrap().is_empty() {
                        runs.push(Vec::new());
                    }
                }
                for run in runs.into_iter().filter(|r| !r.is_empty()) {
                    let a = ch
                        .draw_series(LineSeries::new(run, col.stroke_width(2)))
                        .map_err(pe)?;
                    if !labelled {
                        labelled = true;
                        a.label(s.label.as_str()).legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                        });
                    }
                }
            }
            if matches!(s.draw, Draw::Markers | Draw::Both) {
                let a = ch
                    .draw_series(
                        s.points
                            .iter()
                            .filter(finite)
                            .map(|p| Circle::new(*p, 2, col.filled())),
                    )
                    .map_err(pe)?;
                if !labelled {
                    a.label(s.label.as_str())
                        .legend(move |(x, y)| Circle::new((x + 10, y), 3, col.filled()));
                }
            }
        }
        if !c.series.is_empty() {
            legend(&mut ch, SeriesLabelPosition::UpperRight, 12)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chart_draws_its_series_limits_and_marks_and_survives_nans() {
        let c = Chart {
            title: "t".into(),
            x_desc: "x".into(),
            y_desc: "y".into(),
            series: vec![
                Series {
                    label: "line with a gap".into(),
                    points: vec![(0.0, 1.0), (1.0, f64::NAN), (2.0, 3.0), (3.0, 2.0)],
                    draw: Draw::Both,
                },
                Series {
                    label: "empty".into(),
                    points: vec![],
                    draw: Draw::Markers,
                },
            ],
            hlines: vec![(2.5, "limit +2.5".into())],
            vlines: vec![(1.5, "alert".into())],
        };
        let svg = chart(&c).unwrap();
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let texts: Vec<&str> = doc.descendants().filter_map(|n| n.text()).collect();
        for want in ["line with a gap", "limit +2.5", "alert"] {
            assert!(texts.iter().any(|t| t.contains(want)), "{want} missing");
        }
        // Two line runs for the gap.
        let polylines = doc
            .descendants()
            .filter(|n| n.has_tag_name("polyline"))
            .count();
        assert!(polylines >= 2, "{polylines}");
        assert!(chart(&Chart::default()).is_ok());
    }
}
