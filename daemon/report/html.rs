//! A small builder for one self-contained HTML page: headings, paragraphs,
//! tables and inline SVG figures, with the CSS inline. Text is escaped; SVG
//! is trusted (it comes from [`super::plot`]).

use std::fmt::Write;

const CSS: &str = "
body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,sans-serif;max-width:1000px;margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.7em;border-bottom:2px solid #ccc;padding-bottom:.2em}
h2{font-size:1.3em;margin-top:2em;border-bottom:1px solid #ddd}
p.lead{font-size:1.05em;color:#333}
.note{background:#f4f7fb;border-left:4px solid #5b8bd0;padding:.5em 1em;margin:1em 0}
.warn{background:#fff4e5;border-left:4px solid #e08a00;padding:.5em 1em;margin:1em 0}
table{border-collapse:collapse;margin:1em 0;font-size:.92em}
caption{text-align:left;font-weight:600;padding:.3em 0}
th,td{border:1px solid #ccc;padding:.25em .6em}
th{background:#f0f0f0}
td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
tr:nth-child(even) td{background:#fafafa}
figure{margin:1.5em 0}
figure svg{max-width:100%;height:auto;border:1px solid #eee}
figcaption{font-size:.92em;color:#444;margin-top:.3em}
footer{margin-top:3em;font-size:.85em;color:#777}
table.made{font-size:.8em;color:#444;margin:.5em 0 1.5em}
table.made td{word-break:break-all}
";

/// Escapes text for HTML element content and attribute values.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A table of text cells; cells that parse as numbers are right-aligned.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table {
    pub caption: String,
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Table {
    pub fn new(caption: impl Into<String>, header: &[&str]) -> Table {
        Table {
            caption: caption.into(),
            header: header.iter().map(|s| s.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    pub fn row(&mut self, cells: Vec<String>) -> &mut Table {
        self.rows.push(cells);
        self
    }

    fn render(&self, out: &mut String) {
        out.push_str("<table>");
        if !self.caption.is_empty() {
            let _ = write!(out, "<caption>{}</caption>", escape(&self.caption));
        }
        out.push_str("<thead><tr>");
        for h in &self.header {
            let _ = write!(out, "<th>{}</th>", escape(h));
        }
        out.push_str("</tr></thead><tbody>");
        for r in &self.rows {
            out.push_str("<tr>");
            for c in r {
                let num = c.trim().trim_end_matches('%').trim().parse::<f64>().is_ok();
                let _ = write!(
                    out,
                    "<td{}>{}</td>",
                    if num { " class=\"num\"" } else { "" },
                    escape(c)
                );
            }
            out.push_str("</tr>");
        }
        out.push_str("</tbody></table>\n");
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Block {
    Heading(String),
    Paragraph(String),
    Note(String),
    Warning(String),
    Table(Table),
    Figure { svg: String, caption: String },
}

/// One report page, built in reading order.
#[derive(Debug, Clone, PartialEq)]
pub struct Page {
    title: String,
    blocks: Vec<Block>,
}

impl Page {
    pub fn new(title: impl Into<String>) -> Page {
        Page {
            title: title.into(),
            blocks: Vec::new(),
        }
    }
    pub fn heading(&mut self, s: impl Into<String>) -> &mut Page {
        self.blocks.push(Block::Heading(s.into()));
        self
    }
    pub fn paragraph(&mut self, s: impl Into<String>) -> &mut Page {
        self.blocks.push(Block::Paragraph(s.into()));
        self
    }
    /// A highlighted explanation (how to read the figure below, ...).
    pub fn note(&mut self, s: impl Into<String>) -> &mut Page {
        self.blocks.push(Block::Note(s.into()));
        self
    }
    /// Something the reader must not miss (damaged file, faults, ...).
    pub fn warning(&mut self, s: impl Into<String>) -> &mut Page {
        self.blocks.push(Block::Warning(s.into()));
        self
    }
    pub fn table(&mut self, t: Table) -> &mut Page {
        self.blocks.push(Block::Table(t));
        self
    }
    /// An SVG document from [`super::plot`], inlined, with a caption.
    pub fn figure(&mut self, svg: String, caption: impl Into<String>) -> &mut Page {
        self.blocks.push(Block::Figure {
            svg,
            caption: caption.into(),
        });
        self
    }

    /// The whole page: one string, nothing to fetch.
    pub fn render(&self) -> String {
        let mut out = String::new();
        let _ = write!(
            out,
            "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
             <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
             <title>{t}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<h1>{t}</h1>\n",
            t = escape(&self.title)
        );
        for b in &self.blocks {
            match b {
                Block::Heading(s) => {
                    let _ = writeln!(out, "<h2>{}</h2>", escape(s));
                }
                Block::Paragraph(s) => {
                    let _ = writeln!(out, "<p>{}</p>", escape(s));
                }
                Block::Note(s) => {
                    let _ = writeln!(out, "<div class=\"note\">{}</div>", escape(s));
                }
                Block::Warning(s) => {
                    let _ = writeln!(out, "<div class=\"warn\">{}</div>", escape(s));
                }
                Block::Table(t) => t.render(&mut out),
                Block::Figure { svg, caption } => {
                    let _ = writeln!(
                        out,
                        "<figure>\n{}\n<figcaption>{}</figcaption>\n</figure>",
                        inline_svg(svg),
                        escape(caption)
                    );
                }
            }
        }
        let _ = writeln!(
            out,
            "<footer>Written by spanwatch {}. This page is self-contained: it needs no network.</footer>\n</body>\n</html>",
            env!("CARGO_PKG_VERSION")
        );
        out
    }
}

/// An SVG document as an element inside HTML: without an XML declaration,
/// and with a viewBox so that CSS can scale it to the column width.
fn inline_svg(svg: &str) -> String {
    let s = match svg.find("<svg") {
        Some(k) => &svg[k..],
        None => svg,
    };
    // The namespace is implied for <svg> inside HTML; dropping it keeps the
    // page free of anything that even looks like a link.
    let stripped = s.replacen(" xmlns=\"http://www.w3.org/2000/svg\"", "", 1);
    let s = stripped.as_str();
    if s.contains("viewBox") {
        return s.to_string();
    }
    let attr = |name: &str| -> Option<String> {
        let head = &s[..s.find('>')?];
        let k = head.find(&format!(" {name}=\""))? + name.len() + 3;
        let end = head[k..].find('"')? + k;
        Some(head[k..end].to_string())
    };
    match (attr("width"), attr("height")) {
        (Some(w), Some(h)) => s.replacen("<svg", &format!("<svg viewBox=\"0 0 {w} {h}\""), 1),
        _ => s.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_escaped_and_numbers_are_right_aligned() {
        let mut t = Table::new("T <1>", &["a&b", "n"]);
        t.row(vec!["<script>".into(), "1.25".into()]);
        let mut p = Page::new("x < y");
        p.table(t).paragraph("\"quoted\" & 'single'");
        let h = p.render();
        assert!(h.contains("<title>x &lt; y</title>"));
        assert!(h.contains("<th>a&amp;b</th>"));
        assert!(h.contains("<td>&lt;script&gt;</td>"));
        assert!(h.contains("<td class=\"num\">1.25</td>"));
        assert!(h.contains("&quot;quoted&quot; &amp; &#39;single&#39;"));
        assert!(!h.contains("<script>"));
    }

    #[test]
    fn inline_svg_drops_the_declaration_and_gets_a_viewbox() {
        let s = inline_svg("<?xml version=\"1.0\"?>\n<svg width=\"960\" height=\"480\" xmlns=\"http://www.w3.org/2000/svg\"></svg>");
        assert!(
            s.starts_with("<svg viewBox=\"0 0 960 480\" width=\"960\""),
            "{s}"
        );
        assert!(!s.contains("http"), "{s}");
        let kept = inline_svg("<svg viewBox=\"0 0 1 1\"></svg>");
        assert_eq!(kept, "<svg viewBox=\"0 0 1 1\"></svg>");
    }
}
