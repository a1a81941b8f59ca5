//! The `sensitivity` and `update` report pages: the Spearman heat map
//! (fig. 8), tables 4-6 and the convergence of the seeded runs.

use super::html::{escape, Page, Table};
use super::ReportError;
use crate::updating::SensitivityResult;
use std::fmt::Write;

/// Diverging colour for rho in [-1, 1]: blue (negative), white, red.
fn colour(rho: f64) -> String {
    let t = rho.clamp(-1.0, 1.0);
    let (r, g, b) = if t >= 0.0 {
        (255.0, 255.0 * (1.0 - t), 255.0 * (1.0 - t))
    } else {
        (255.0 * (1.0 + t), 255.0 * (1.0 + t), 255.0)
    };
    format!("#{:02x}{:02x}{:02x}", r as u8, g as u8, b as u8)
}

/// The Spearman matrix as a heat map: parameters down, responses across;
/// cells with |rho| below `threshold` are left blank, as fig. 8 leaves out
/// [-0.2, 0.2].
pub fn heat_map(rows: &[String], cols: &[String], rho: &[Vec<f64>], threshold: f64) -> String {
    let (cw, ch, left, top) = (62.0, 24.0, 110.0, 40.0);
    let w = left + cw * cols.len() as f64 + 150.0;
    let h = top + ch * rows.len() as f64 + 20.0;
    let mut s = String::new();
    let _ = write!(
        s,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" \
         font-family=\"sans-serif\" font-size=\"12\">"
    );
    for (j, c) in cols.iter().enumerate() {
        let _ = write!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
            left + cw * (j as f64 + 0.5),
            top - 10.0,
            escape(c)
        );
    }
    for (i, r) in rows.iter().enumerate() {
        let y = top + ch * i as f64;
        let _ = write!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{}</text>",
            left - 8.0,
            y + ch * 0.68,
            escape(r)
        );
        for (j, &v) in rho[i].iter().enumerate() {
            let x = left + cw * j as f64;
            let shown = v.is_finite() && v.abs() >= threshold;
            let fill = if shown { colour(v) } else { "#ffffff".into() };
            let _ = write!(
                s,
                "<rect x=\"{x}\" y=\"{y}\" width=\"{cw}\" height=\"{ch}\" fill=\"{fill}\" stroke=\"#ccc\"/>"
            );
            if shown {
                let _ = write!(
                    s,
                    "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{v:.2}</text>",
                    x + cw * 0.5,
                    y + ch * 0.68
                );
            }
        }
    }
    // Colour bar.
    let bx = left + cw * cols.len() as f64 + 40.0;
    for k in 0..20 {
        let v = 1.0 - 2.0 * (k as f64 + 0.5) / 20.0;
        let _ = write!(
            s,
            "<rect x=\"{bx}\" y=\"{}\" width=\"20\" height=\"{}\" fill=\"{}\"/>",
            top + k as f64 * (ch * rows.len() as f64 / 20.0),
            ch * rows.len() as f64 / 20.0 + 0.5,
            colour(v)
        );
    }
    for (v, y) in [
        (1.0, top),
        (0.0, top + ch * rows.len() as f64 / 2.0),
        (-1.0, top + ch * rows.len() as f64),
    ] {
        let _ = write!(
            s,
            "<text x=\"{}\" y=\"{}\">{v:+.0}</text>",
            bx + 26.0,
            y + 4.0
        );
    }
    s.push_str("</svg>");
    s
}

pub fn sensitivity_page(r: &SensitivityResult) -> Result<String, ReportError> {
    let mut p = Page::new("FE model: global sensitivity (sec. 4.3.1, fig. 8)");
    p.paragraph(format!(
        "{} Latin-hypercube samples (seed {}) of table 3's 19 parameters, each from its law truncated to the \
         table's limits (normal; two-parameter Weibull with the shape from the table's coefficient of variation; \
         log-normal), and, beyond the paper, of the deck connection's clamp slip factor (k_slip/k_slip,0, \
         log-uniform over x0.01..x1, the box update searches), independent. Each sample is one modal and static analysis of the deck model; its modes are \
         matched to the measured ones by MAC. {}",
        r.config.samples, r.config.seed, r.rule
    ));
    if r.failed > 0 || r.unmatched.iter().any(|&u| u > 0) {
        p.warning(format!(
            "{} sample(s) failed; unmatched measured modes per mode: {:?} (those samples are left out of that response's correlations).",
            r.failed, r.unmatched
        ));
    }
    let rows: Vec<String> = r.parameters.iter().map(|q| q.symbol.clone()).collect();
    let rho: Vec<Vec<f64>> = r.parameters.iter().map(|q| q.rho.clone()).collect();
    p.figure(
        heat_map(&rows, &r.responses, &rho, r.config.threshold),
        format!(
            "Spearman rank correlation between the parameters and the responses; |rho| < {} left blank.",
            r.config.threshold
        ),
    );
    let mut header: Vec<&str> = vec!["parameter", "law", "limits"];
    header.extend(r.responses.iter().map(|s| s.as_str()));
    header.push("influential");
    let mut t = Table::new("Spearman's rho", &header);
    for q in &r.parameters {
        let s = crate::fe::ParamId::from_key(&q.name).map_or(1.0, |id| id.unit_scale().1);
        let law = match q.distribution.law {
            crate::updating::dist::Law::Normal { .. } => "normal".to_string(),
            crate::updating::dist::Law::Weibull { shape, .. } => format!("Weibull k={shape:.2}"),
            crate::updating::dist::Law::LogNormal { .. } => "log-normal".to_string(),
            crate::updating::dist::Law::LogUniform { .. } => "log-uniform".to_string(),
        };
        let mut row = vec![
            format!("{} ({})", q.symbol, q.unit),
            law,
            format!("{:.4}-{:.4}", q.distribution.lo / s, q.distribution.hi / s),
        ];
        row.extend(q.rho.iter().map(|v| format!("{v:.2}")));
        row.push(if q.influential { "yes" } else { "" }.into());
        t.row(row);
    }
    p.table(t);
    let mut t = Table::new("Responses over the samples", &["response", "mean", "std"]);
    for (k, n) in r.responses.iter().enumerate() {
        t.row(vec![
            n.clone(),
            format!("{:.4}", r.response_mean[k]),
            format!("{:.4}", r.response_std[k]),
        ]);
    }
    p.table(t);
    p.paragraph(format!("Influential: {}.", r.influential.join(", ")));
    p.paragraph(format!(
        "Influential on the frequencies and the sag alone (the MACs vary by a few 1e-4 over the samples, see the \
         table above, so their correlations rank parameters on changes no measurement resolves): {}.",
        r.influential_frequencies_sag.join(", ")
    ));
    Ok(p.render())
}

/// The `update` page: tables 4-6 and the convergence of every run.
pub fn update_page(r: &crate::updating::UpdateResult, source: &str) -> Result<String, ReportError> {
    use super::xy::{chart, Chart, Draw, Series};
    let mut p = Page::new("FE model updating (sec. 4.3.2, tables 4-6)");
    p.paragraph(format!(
        "J1 of eqs. 2-4 (weights f {} / MAC {} / sag {}) minimised over table 3's limits by {} seeded {:?} runs \
         (population {}, {} generations); the run with the lowest J1 is the solution. Targets: {}. \
         The sag is the model's under self weight plus the test's 0.70 kN/m², as the paper's figures read.",
        r.config.weights.frequency,
        r.config.weights.mac,
        r.config.weights.sag,
        r.config.runs,
        r.config.optim.method,
        r.config.optim.population,
        r.config.optim.generations,
        source
    ));
    if r.parameters.iter().any(|q| q.beyond_paper) {
        p.note(
            "clamp_slip is spanwatch's addition beyond the paper: the deck-to-stringer clamps' slip stiffness \
             times a factor searched in x0.01..x1 (log scale). Table 3 has no parameter that can soften the deck \
             diaphragm that keeps modes 2 and 3 35-38 % too stiff (see the fe module documentation).",
        );
    }
    let mut t = Table::new(
        "Table 4: modal analysis before and after updating",
        &[
            "mode",
            "OMA (Hz)",
            "initial FE (Hz)",
            "updated FE (Hz)",
            "error before (%)",
            "error after (%)",
            "MAC before",
            "MAC after",
        ],
    );
    for (k, m) in r.modes.iter().enumerate() {
        t.row(vec![
            (k + 1).to_string(),
            format!("{:.2}", m.measured_hz),
            format!("{:.2}", m.before_hz),
            format!("{:.2}", m.after_hz),
            format!("{:.1}", m.error_before_pct),
            format!("{:.1}", m.error_after_pct),
            format!("{:.3}", m.mac_before),
            format!("{:.3}", m.mac_after),
        ]);
    }
    p.table(t);
    let s = &r.sag_mm;
    let mut t = Table::new(
        "Table 5: static analysis before and after updating",
        &[
            "",
            "test (mm)",
            "initial FE (mm)",
            "updated FE (mm)",
            "error before (%)",
            "error after (%)",
        ],
    );
    t.row(vec![
        "midspan".into(),
        format!("{:.2}", s.measured),
        format!("{:.2}", s.before),
        format!("{:.2}", s.after),
        format!("{:.1}", s.error_before_pct),
        format!("{:.1}", s.error_after_pct),
    ]);
    p.table(t);
    let mut t = Table::new(
        "Table 6: parameters before and after updating",
        &[
            "parameter",
            "limits",
            "initial",
            "updated",
            "change (%)",
            "spread of the runs (% of box)",
            "posterior / prior std",
            "identified",
        ],
    );
    for q in &r.parameters {
        t.row(vec![
            format!(
                "{} ({}){}",
                q.symbol,
                q.unit,
                if q.beyond_paper { " *" } else { "" }
            ),
            format!("{:.4}-{:.4}", q.lower, q.upper),
            format!("{:.4}", q.initial),
            format!("{:.4}", q.updated),
            format!("{:.1}", q.change_pct),
            format!("{:.1}", q.run_spread_pct_of_box),
            format!("{:.2}", q.posterior_over_prior),
            format!(
                "{}{}",
                if q.identified { "yes" } else { "no" },
                if q.at_limit { " (at a limit)" } else { "" }
            ),
        ]);
    }
    p.table(t);
    p.paragraph(format!("{}.", r.identifiability_rule));
    let c = Chart {
        title: "Convergence of the runs".into(),
        x_desc: "generation".into(),
        y_desc: "best J1 (log10)".into(),
        series: r
            .runs
            .iter()
            .map(|run| Series {
                label: format!("run {} (J1 {:.4})", run.run + 1, run.j1),
                points: run
                    .history
                    .iter()
                    .enumerate()
                    .map(|(g, v)| (g as f64, v.max(1e-12).log10()))
                    .collect(),
                draw: Draw::Line,
            })
            .collect(),
        ..Chart::default()
    };
    p.figure(chart(&c)?, "Best J1 of each run after each generation.");
    Ok(p.render())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heat_map_leaves_small_correlations_blank_and_is_well_formed() {
        let rows = vec!["a".to_string(), "b<".to_string()];
        let cols = vec!["f1".to_string(), "sag".to_string()];
        let svg = heat_map(&rows, &cols, &[vec![0.5, 0.1], vec![-0.9, f64::NAN]], 0.2);
        roxmltree::Document::parse(&svg).expect("valid XML");
        assert!(svg.contains(">0.50<") && svg.contains(">-0.90<"));
        assert!(!svg.contains(">0.10<"), "below the threshold: blank");
        assert!(svg.contains("b&lt;"));
        assert_eq!(colour(1.0), "#ff0000");
        assert_eq!(colour(-1.0), "#0000ff");
        assert_eq!(colour(0.0), "#ffffff");
    }
}
