//! The commands behind the `spanwatch` binary. Each returns a [`CliError`]
//! that the binary reports with its context and maps to an exit code.

use crate::config::{Config, ConfigError, EXIT_CONFIG};
use std::path::{Path, PathBuf};

pub mod check;
pub mod diagnose;
pub mod history;
pub mod identify;
pub mod oma;
pub mod predict;
mod raw_scan;
pub mod replay;
pub mod run;
pub mod synth;
pub use check::check_config;
pub mod update;
pub use diagnose::diagnose;
pub use predict::predict;
pub use replay::replay;

/// The reference configuration of a source checkout (what the tests load;
/// the binary discovers its configuration with `config::discover`).
pub const DEFAULT_CONFIG: &str = "config/frp-footbridge.toml";

/// `replay` read its input to the end and wrote its whole output, which
/// lists data faults. Below the sysexits.h range (64..78, errors), and not
/// 1 (any failure, e.g. a wrapper script's) or 2 (clap's usage error), so
/// that a script can tell "faults found" from "replay failed".
pub const EXIT_DATA_FAULTS: u8 = 3;
/// sysexits.h codes used by the binary.
pub const EXIT_USAGE: u8 = 64;
pub const EXIT_DATAERR: u8 = 65;
pub const EXIT_NOINPUT: u8 = 66;
pub const EXIT_SOFTWARE: u8 = 70;
pub const EXIT_UNAVAILABLE: u8 = 69;
pub const EXIT_CANTCREAT: u8 = 73;

#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error("{0}")]
    Config(#[from] ConfigError),
    #[error("{path}: {reason}")]
    NoInput { path: PathBuf, reason: String },
    /// The input was damaged or held no usable data; what could be used was
    /// used and reported.
    #[error("{path}: {reason}")]
    Data { path: PathBuf, reason: String },
    /// The input was read to the end and the output is complete, but it
    /// holds data faults (gaps, NaN runs, channel faults, bad blocks).
    #[error("{path}: {count} data fault(s) found (listed in the output)")]
    DataFaults { path: PathBuf, count: usize },
    /// Arguments that cannot be acted on (out of a model's range, ...).
    #[error("{0}")]
    Usage(String),
    #[error("{0}")]
    Other(String),
    /// Something the daemon needs is not available (EX_UNAVAILABLE).
    #[error("{0}")]
    Unavailable(String),
    /// An output file or directory cannot be created (EX_CANTCREAT).
    #[error("{0}")]
    CantCreate(String),
}

impl CliError {
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::Config(_) => EXIT_CONFIG as u8,
            CliError::NoInput { .. } => EXIT_NOINPUT,
            CliError::Data { .. } => EXIT_DATAERR,
            CliError::DataFaults { .. } => EXIT_DATA_FAULTS,
            CliError::Usage(_) => EXIT_USAGE,
            CliError::Other(_) => EXIT_SOFTWARE,
            CliError::Unavailable(_) => EXIT_UNAVAILABLE,
            CliError::CantCreate(_) => EXIT_CANTCREAT,
        }
    }
}

/// `v` within `lo..=hi`, else a usage error (exit 64) naming the argument and the range.
pub(crate) fn usage_range<T: std::fmt::Display + PartialOrd>(
    name: &str,
    v: T,
    lo: T,
    hi: T,
) -> Result<(), CliError> {
    if v < lo || v > hi {
        return Err(CliError::Usage(format!(
            "{name} {v} is out of range: allowed {lo}..={hi}"
        )));
    }
    Ok(())
}

/// Progress of long work (identify, diagnose, update, sensitivity) as log
/// lines on stderr, at most one a second besides each task's last step, when
/// stderr is a terminal and `--quiet` was not given; otherwise off, so pipes,
/// scripts and the journal get only results.
pub fn progress_lines(quiet: bool) -> crate::progress::Progress {
    use std::io::IsTerminal;
    if quiet || !std::io::stderr().is_terminal() {
        return crate::progress::Progress::default();
    }
    progress_to_log(std::time::Duration::from_secs(1))
}

/// Every step at least `every` after the previously written one, and every
/// task's last step, as an info line.
fn progress_to_log(every: std::time::Duration) -> crate::progress::Progress {
    let last = std::sync::Mutex::new(None::<std::time::Instant>);
    crate::progress::Progress::new(move |step| {
        let Ok(mut last) = last.lock() else {
            return;
        };
        let now = std::time::Instant::now();
        let due = last.is_none_or(|t| now.duration_since(t) >= every);
        if due || step.done == step.total {
            *last = Some(now);
            crate::log_info!("{step}");
        }
    })
}

/// Writes a command's `--report` page to `dir/index.html` with its
/// provenance, and says where on stderr unless `quiet`. A page that cannot
/// be rendered is an internal error (70); a directory or file that cannot
/// be made is exit 73, naming the directory.
pub fn write_page(
    dir: &Path,
    html: Result<String, crate::report::ReportError>,
    made: &crate::report::Provenance,
    quiet: bool,
) -> Result<PathBuf, CliError> {
    let html = html.map_err(|e| CliError::Other(format!("report {}: {e}", dir.display())))?;
    let out = crate::report::write_report(dir, &html, made)
        .map_err(|e| CliError::CantCreate(format!("report {}: {e}", dir.display())))?;
    if !quiet {
        eprintln!("report: {}", out.display());
    }
    Ok(out)
}

/// What a report is made from ([`crate::report::Provenance`]): this
/// process's command line, the configuration file, and each input with its
/// size and SHA-256 (read once more, only when a report is written). An
/// input that cannot be read is named with its error instead of a hash.
pub fn provenance(inputs: &[&Path], config: Option<&Path>) -> crate::report::Provenance {
    use sha2::{Digest, Sha256};
    use std::io::Read;
    let quote = |a: String| {
        if a.is_empty() || a.contains(|c: char| c.is_whitespace() || "'\"\\$`".contains(c)) {
            format!("'{}'", a.replace('\'', "'\\''"))
        } else {
            a
        }
    };
    let inputs = inputs
        .iter()
        .map(|p| {
            let hash = || -> std::io::Result<(u64, String)> {
                let mut f = std::fs::File::open(p)?;
                let mut h = Sha256::new();
                let mut buf = vec![0u8; 1 << 20];
                let mut n = 0u64;
                loop {
                    let k = f.read(&mut buf)?;
                    if k == 0 {
                        break;
                    }
                    n += k as u64;
                    h.update(&buf[..k]);
                }
                let hex: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
                Ok((n, hex))
            };
            let (bytes, sha256) = hash().unwrap_or_else(|e| (0, format!("(not readable: {e})")));
            crate::report::provenance::Input {
                path: p.display().to_string(),
                bytes,
                sha256,
            }
        })
        .collect();
    let now_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    crate::report::Provenance {
        command: std::env::args().map(quote).collect::<Vec<_>>().join(" "),
        configuration: config.map_or("(none)".into(), |c| c.display().to_string()),
        inputs,
        version: env!("CARGO_PKG_VERSION").into(),
        made_utc: crate::utc::datetime(now_ns),
    }
}

/// `cfg` fitted to the recording `file` (`Config::fit_to`: another bridge's
/// layout, a comfort channel asked for with `--channel` or chosen); the note
/// of what changed goes to stderr as one line. A recording that cannot be
/// read leaves `cfg` as it is: the processing says why.
pub fn fitted_config(cfg: Config, file: &Path, channel: Option<&str>) -> Result<Config, CliError> {
    let sensors = identify::recording_sensors(file, &cfg).unwrap_or_default();
    let fitted = cfg
        .fit_to(&sensors, channel)
        .map_err(|e| CliError::Usage(format!("{}: --channel: {e}", file.display())))?;
    if let Some(note) = fitted.note {
        eprintln!("{}: note: {note}", file.display());
    }
    Ok(fitted.config)
}

/// The recording to read: `file` itself, or, when it is missing and a recipe
/// (`NAME.recipe.toml`) stands beside it, the recording regenerated from it.
pub fn ensure_recording(file: &Path) -> Result<PathBuf, CliError> {
    let name = file
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default();
    let recipe = file.with_file_name(format!(
        "{}.recipe.toml",
        name.strip_suffix(".mcap").unwrap_or(name)
    ));
    if recipe.exists() {
        if !file.exists() {
            eprintln!(
                "{}: not here yet, generating it from {} ...",
                file.display(),
                recipe.display()
            );
        }
        // Also regenerates a recording that no longer matches its recipe.
        return crate::synth::ensure_generated(&recipe).map_err(|e| CliError::NoInput {
            path: file.to_path_buf(),
            reason: format!("regenerating from {}: {e}", recipe.display()),
        });
    }
    if file.is_dir() {
        return Err(CliError::NoInput {
            path: file.to_path_buf(),
            reason: "is a directory, not a recording".into(),
        });
    }
    if file.exists() {
        not_a_recording(file)?;
        return Ok(file.to_path_buf());
    }
    Err(CliError::NoInput {
        path: file.to_path_buf(),
        reason: "no such recording".into(),
    })
}

/// A file that does not start with the MCAP magic is some other file (a
/// README, a CSV), not a damaged recording: say that rather than "damaged at
/// byte 0". A file shorter than the magic is left to the reader (truncated).
fn not_a_recording(file: &Path) -> Result<(), CliError> {
    use std::io::Read;
    let mut head = [0u8; 8];
    let read = std::fs::File::open(file).and_then(|mut f| f.read(&mut head));
    match read {
        Ok(n) if n == head.len() && head != crate::record::reader::MAGIC => Err(CliError::Data {
            path: file.to_path_buf(),
            reason: "not an MCAP recording (its first bytes are not the MCAP magic)".into(),
        }),
        Err(e) => Err(CliError::NoInput {
            path: file.to_path_buf(),
            reason: format!("cannot read: {e}"),
        }),
        _ => Ok(()),
    }
}
