//! What a report page was made from, at its head: the command line, the
//! configuration, each input file with its size and SHA-256 (what
//! `sha256sum` prints), the spanwatch version and the UTC time it was made.
//! A page found in an archive months later then says which recording and
//! which settings its numbers come from.

use super::html::escape;

/// One input file of a report.
#[derive(Debug, Clone, PartialEq)]
pub struct Input {
    pub path: String,
    pub bytes: u64,
    /// Lower-case hex, as `sha256sum` prints it.
    pub sha256: String,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Provenance {
    pub command: String,
    pub configuration: String,
    pub inputs: Vec<Input>,
    pub version: String,
    /// `YYYY-MM-DD HH:MM:SSZ`.
    pub made_utc: String,
}

impl Provenance {
    /// The block a page carries below its title.
    pub fn html(&self) -> String {
        let mut rows = vec![
            ("made", self.made_utc.clone()),
            ("by", format!("spanwatch {}", self.version)),
            ("command", self.command.clone()),
            ("configuration", self.configuration.clone()),
        ];
        for i in &self.inputs {
            rows.push((
                "input",
                format!("{} ({} bytes, SHA-256 {})", i.path, i.bytes, i.sha256),
            ));
        }
        let mut out = String::from("<table class=\"made\">\n");
        for (k, v) in rows {
            out.push_str(&format!(
                "<tr><th>{}</th><td><code>{}</code></td></tr>\n",
                escape(k),
                escape(&v)
            ));
        }
        out.push_str("</table>\n");
        out
    }
}

/// `page` with the provenance block right below its title (the first
/// `</h1>`), or at the top of the body for a page without one.
pub fn stamp(page: &str, p: &Provenance) -> String {
    let at = page
        .find("</h1>\n")
        .map(|k| k + "</h1>\n".len())
        .or_else(|| page.find("<body>\n").map(|k| k + "<body>\n".len()))
        .unwrap_or(0);
    let mut out = String::with_capacity(page.len() + 1024);
    out.push_str(&page[..at]);
    out.push_str(&p.html());
    out.push_str(&page[at..]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_block_goes_below_the_title_and_is_escaped() {
        let p = Provenance {
            command: "spanwatch oma <x>.mcap --report r".into(),
            configuration: "/etc/spanwatch/spanwatch.toml".into(),
            inputs: vec![Input {
                path: "a&b.mcap".into(),
                bytes: 12,
                sha256: "ab".repeat(32),
            }],
            version: "0.1.0".into(),
            made_utc: "2026-12-18 04:00:00Z".into(),
        };
        let page = "<html><body>\n<h1>OMA</h1>\n<p>x</p></body></html>";
        let s = stamp(page, &p);
        let h1 = s.find("</h1>").unwrap();
        let made = s.find("<table class=\"made\">").unwrap();
        assert!(made > h1 && made < s.find("<p>x</p>").unwrap());
        assert!(s.contains("spanwatch oma &lt;x&gt;.mcap --report r"));
        assert!(s.contains("a&amp;b.mcap (12 bytes, SHA-256 abab"));
        assert!(s.contains("2026-12-18 04:00:00Z") && s.contains("spanwatch 0.1.0"));
        assert!(stamp("<body>\n<p>y</p>", &p).starts_with("<body>\n<table class=\"made\">"));
    }
}
