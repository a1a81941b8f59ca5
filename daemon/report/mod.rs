//! Pictures and pages people would rather look at than tables on a terminal:
//! SVG figures ([`plot`]) and self-contained HTML report pages ([`html`],
//! [`pages`]), one page per command.
//!
//! Pure: data structs in, SVG/HTML strings out. The one exception is
//! [`write_report`], which puts a finished page on disk for the CLI.
//! Pages carry everything inline (CSS, SVG; no scripts, fonts or links to
//! fetch), so a report opens the same from a USB stick as from a mail.

pub mod history_page;
pub mod html;
pub mod pages;
pub mod plot;
pub mod provenance;
pub mod updating_page;
pub mod xy;

pub use html::{Page, Table};
pub use pages::{
    comparison_page, diagnose_page, identify_page, oma_page, parametric_page, predict_page,
    replay_page, ComparisonPage, IdentifyCurves,
};
pub use plot::Curve;
pub use provenance::Provenance;

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("drawing failed: {0}")]
    Plot(String),
    #[error("{0}")]
    BadInput(String),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Writes `html` with its provenance below the title to `dir/index.html`,
/// creating `dir`; returns the file's path.
pub fn write_report(dir: &Path, html: &str, made: &Provenance) -> Result<PathBuf, ReportError> {
    let html = provenance::stamp(html, made);
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let path = dir.join("index.html");
    std::fs::write(&path, html).map_err(|source| ReportError::Io {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_report_creates_the_directory_and_reports_failure() {
        let base = std::env::temp_dir().join(format!("spanwatch-report-{}", std::process::id()));
        let dir = base.join("a/b");
        let made = Provenance {
            command: "spanwatch test".into(),
            configuration: "c.toml".into(),
            inputs: Vec::new(),
            version: "0".into(),
            made_utc: "2026-01-01 00:00:00Z".into(),
        };
        let p = write_report(&dir, "<html></html>", &made).unwrap();
        assert_eq!(
            std::fs::read_to_string(&p).unwrap(),
            format!("{}<html></html>", made.html())
        );
        // A file where the directory should be is an I/O error, not a panic.
        let blocked = base.join("file");
        std::fs::write(&blocked, "x").unwrap();
        assert!(matches!(
            write_report(&blocked.join("sub"), "x", &made),
            Err(ReportError::Io { .. })
        ));
        std::fs::remove_dir_all(&base).unwrap();
    }
}
