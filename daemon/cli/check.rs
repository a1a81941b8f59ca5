//! `spanwatch check-config [FILE]`: the configuration is valid (what
//! `Config::load` refuses is exit 78 with file, key, line and reason), and
//! what `run` will need from this machine is there, each check said on its
//! own line:
//!
//! * the source: a replay's file exists (or its recipe, which `run`
//!   generates from); a CAN layout file reads and parses; for SocketCAN, the
//!   kernel's CAN support and the interface;
//! * every hook's command is an executable file (a bare name: on `PATH`);
//! * the recording directory, the history database's directory, the
//!   baseline's state file and the address file can be written (the
//!   directory, or the nearest existing parent that `run` creates it in);
//! * the HTTP address can be bound.
//!
//! A failure is what makes `run` stop (exit 78 here, naming each one). What
//! depends on the moment rather than the configuration is a warning and
//! still exit 0: no CAN support or no such interface on this machine (the
//! file may be prepared for the site's), the HTTP port in use (by the
//! daemon being reconfigured, typically).

use super::CliError;
use crate::config::{Config, ConfigError};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Ok,
    Warning,
    Problem,
}

/// One check of what `run` needs.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    pub verdict: Verdict,
    pub what: String,
}

fn ok(what: String) -> Check {
    Check {
        verdict: Verdict::Ok,
        what,
    }
}
fn warn(what: String) -> Check {
    Check {
        verdict: Verdict::Warning,
        what,
    }
}
fn problem(what: String) -> Check {
    Check {
        verdict: Verdict::Problem,
        what,
    }
}

pub fn check_config(file: &Path) -> Result<(), CliError> {
    let cfg = Config::load(file)?;
    println!(
        "{}: valid ({}, {} modes, {} prediction mode(s), {} alert hook(s))",
        file.display(),
        cfg.bridge.name,
        cfg.bridge.modes.len(),
        cfg.prediction_modes().len(),
        cfg.alerts.hooks.len()
    );
    let mut checks = readiness(&cfg);
    if let Some(deck) = &cfg.bridge.deck {
        checks.push(structure(&cfg, file, deck));
    }
    for c in &checks {
        let tag = match c.verdict {
            Verdict::Ok => "ok     ",
            Verdict::Warning => "warning",
            Verdict::Problem => "PROBLEM",
        };
        println!("  {tag} {}", c.what);
    }
    let problems: Vec<&Check> = checks
        .iter()
        .filter(|c| c.verdict == Verdict::Problem)
        .collect();
    if problems.is_empty() {
        println!("{}: ok for `spanwatch run`", file.display());
        Ok(())
    } else {
        Err(CliError::Config(ConfigError::Read {
            file: file.to_path_buf(),
            reason: format!(
                "{} problem(s) for `spanwatch run`: {}",
                problems.len(),
                problems
                    .iter()
                    .map(|c| c.what.as_str())
                    .collect::<Vec<_>>()
                    .join("; ")
            ),
        }))
    }
}

/// The configured deck file (`sensitivity`, `update`): it reads,
/// meshes and solves; its first frequencies are shown.
fn structure(cfg: &Config, file: &Path, deck: &Path) -> Check {
    let model = match cfg.fe_model(file) {
        Ok(m) => m,
        Err(e) => return problem(format!("bridge.deck: {e}")),
    };
    let mut ws = model.workspace();
    match model.analyse(&model.nominal, 3, &mut ws) {
        Ok(a) => ok(format!(
            "bridge.deck: {}: {} equations, modes at {} Hz, static-test sag {:.1} mm (table 3's nominal properties)",
            deck.display(),
            model.n_equations(),
            a.modes
                .iter()
                .map(|m| format!("{:.2}", m.frequency_hz))
                .collect::<Vec<_>>()
                .join(" / "),
            a.sag_m * 1e3
        )),
        Err(e) => problem(format!("bridge.deck: {}: {e}", deck.display())),
    }
}

/// Everything `run` needs from this machine, in the order `run` needs it.
pub fn readiness(cfg: &Config) -> Vec<Check> {
    let mut out = Vec::new();
    source(cfg, &mut out);
    for h in &cfg.alerts.hooks {
        if let Some(program) = h.command.first() {
            out.push(match executable(program) {
                Ok(p) => ok(format!("hook {:?}: command {}", h.name, p.display())),
                Err(why) => problem(format!("hook {:?}: command {program:?} {why}", h.name)),
            });
        }
        if let Some(url) = &h.webhook {
            out.push(ok(format!("hook {:?}: webhook {url}", h.name)));
        }
    }
    if cfg.recording.enabled {
        out.push(writable("recording.dir", &cfg.recording.dir, true));
    } else {
        out.push(ok("recording: off".into()));
    }
    if cfg.history.enabled {
        out.push(writable_parent("history.db", &cfg.history.db));
    }
    if let Some(f) = &cfg.baseline.state_file {
        out.push(writable_parent("baseline.state_file", f));
    }
    if let Some(f) = &cfg.http.address_file {
        out.push(writable_parent("http.address_file", f));
    }
    out.push(listen(&cfg.http.listen));
    out
}

fn source(cfg: &Config, out: &mut Vec<Check>) {
    let Some(src) = &cfg.source else {
        out.push(problem(
            "source: no [source] section (run needs one: socketcan, mcap or candump)".into(),
        ));
        return;
    };
    if src.kind != "mcap" {
        out.push(match crate::service::run::can_layout(src) {
            Ok(l) => ok(format!(
                "source.can_layout: {} ({} node(s))",
                src.can_layout
                    .as_ref()
                    .map_or("the reference bridge's".into(), |p| p.display().to_string()),
                l.nodes.len()
            )),
            Err(e) => problem(format!("source.can_layout: {e}")),
        });
    }
    match src.kind.as_str() {
        "mcap" | "candump" => {
            let Some(path) = &src.path else {
                out.push(problem(format!("source.path: {} needs a path", src.kind)));
                return;
            };
            let recipe = path.with_extension("recipe.toml");
            out.push(match std::fs::metadata(path) {
                Ok(m) if m.is_file() => ok(format!(
                    "source: {} {} ({:.1} MB)",
                    src.kind,
                    path.display(),
                    m.len() as f64 / 1e6
                )),
                Ok(_) => problem(format!("source.path: {} is not a file", path.display())),
                Err(_) if src.kind == "mcap" && recipe.is_file() => ok(format!(
                    "source: mcap {} (generated on first run from {})",
                    path.display(),
                    recipe.display()
                )),
                Err(e) => problem(format!(
                    "source.path: {}: {e} (run would exit 66)",
                    path.display()
                )),
            });
        }
        "socketcan" => {
            let iface = src.interface.clone().unwrap_or_default();
            out.push(match crate::ingest::can::socket::CanSource::open(&iface) {
                Ok(_) => ok(format!("source: socketcan {iface} opens")),
                Err(e) => warn(format!(
                    "source: socketcan {iface}: {e} (on this machine run would exit 69 and systemd retry)"
                )),
            });
        }
        other => out.push(problem(format!("source.kind: {other:?} unknown"))),
    }
}

/// A program as `run` would start it: a path, or a bare name on `PATH`.
fn executable(program: &str) -> Result<PathBuf, String> {
    use std::os::unix::fs::PermissionsExt;
    let is_exec = |p: &Path| {
        std::fs::metadata(p).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
    };
    if program.contains('/') {
        let p = PathBuf::from(program);
        return match std::fs::metadata(&p) {
            Err(e) => Err(format!("cannot be run: {e}")),
            Ok(_) if !is_exec(&p) => Err("is not an executable file".into()),
            Ok(_) => Ok(p),
        };
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .map(|d| d.join(program))
        .find(|p| is_exec(p))
        .ok_or_else(|| "is not on PATH".into())
}

fn access_w(p: &Path) -> bool {
    use std::os::unix::ffi::OsStrExt;
    let Ok(c) = std::ffi::CString::new(p.as_os_str().as_bytes()) else {
        return false;
    };
    // SAFETY: a valid NUL-terminated path; access(2) only reads it.
    unsafe { libc::access(c.as_ptr(), libc::W_OK | libc::X_OK) == 0 }
}

/// `dir` can be written, or created in its nearest existing parent.
fn writable(key: &str, dir: &Path, is_dir: bool) -> Check {
    writable_as(key, dir, is_dir, &dir.display().to_string())
}

/// [`writable`], saying `shown` where the message names `dir` itself.
fn writable_as(key: &str, dir: &Path, is_dir: bool, shown: &str) -> Check {
    let mut p = dir.to_path_buf();
    loop {
        if p.exists() {
            let at = if p == dir {
                shown.to_string()
            } else {
                p.display().to_string()
            };
            if is_dir && !p.is_dir() {
                return problem(format!("{key}: {at} is not a directory"));
            }
            return if !access_w(&p) {
                problem(format!("{key}: {at} is not writable"))
            } else if p == dir {
                ok(format!("{key}: {shown} writable"))
            } else {
                ok(format!(
                    "{key}: {shown} (created by run in {}, writable)",
                    p.display()
                ))
            };
        }
        match p.parent() {
            Some(q) if !q.as_os_str().is_empty() => p = q.to_path_buf(),
            _ => p = PathBuf::from("."),
        }
    }
}

/// The directory of `file` can be written (the file itself is replaced or created).
fn writable_parent(key: &str, file: &Path) -> Check {
    let dir = match file.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let shown = format!("{} in {}", file.display(), dir.display());
    writable_as(key, &dir, true, &shown)
}

fn listen(addr: &str) -> Check {
    match std::net::TcpListener::bind(addr) {
        Ok(_) => ok(format!("http.listen: {addr} free")),
        Err(e) if e.kind() == std::io::ErrorKind::AddrInUse => warn(format!(
            "http.listen: {addr} is in use (by the running daemon? run would exit 69 while it is)"
        )),
        Err(e) => problem(format!("http.listen: {addr}: {e}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg_with(extra: &str, dir: &Path) -> Config {
        let text = super::super::super::config::discover::REFERENCE_TEXT
            .replace(
                "path = \"../replay-data/walking-1.9hz.mcap\"",
                "path = \"absent.mcap\"",
            )
            .replace(
                "dir = \"/var/lib/spanwatch/recordings\"",
                "dir = \"rec/new\"",
            )
            + extra;
        let f = dir.join("c.toml");
        std::fs::write(&f, text).unwrap();
        Config::load(&f).unwrap()
    }

    fn verdict_of<'a>(checks: &'a [Check], key: &str) -> &'a Check {
        checks
            .iter()
            .find(|c| c.what.starts_with(key))
            .unwrap_or_else(|| panic!("no check {key}: {checks:?}"))
    }

    #[test]
    fn what_run_needs_is_checked() {
        let dir = std::env::temp_dir().join(format!("spanwatch-check-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let hooks = "\n[[alerts.hooks]]\nname = \"a\"\ncommand = [\"sh\", \"-c\", \"cat\"]\n\
                     \n[[alerts.hooks]]\nname = \"b\"\ncommand = [\"/nonexistent/notify\"]\n\
                     \n[[alerts.hooks]]\nname = \"c\"\ncommand = [\"no-such-program-spanwatch\"]\n";
        let mut cfg = cfg_with(hooks, &dir);
        cfg.recording.enabled = true;
        let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        cfg.http.listen = busy.local_addr().unwrap().to_string();
        let checks = readiness(&cfg);

        let src = verdict_of(&checks, "source.path");
        assert_eq!(src.verdict, Verdict::Problem, "{src:?}");
        assert!(src.what.contains("absent.mcap") && src.what.contains("66"));
        let hooks: Vec<&Check> = checks
            .iter()
            .filter(|c| c.what.starts_with("hook"))
            .collect();
        assert_eq!(hooks[0].verdict, Verdict::Ok, "{:?}", hooks[0]);
        assert!(hooks[1].what.contains("cannot be run"), "{:?}", hooks[1]);
        assert!(hooks[2].what.contains("not on PATH"), "{:?}", hooks[2]);
        assert!(hooks[1..].iter().all(|c| c.verdict == Verdict::Problem));
        // rec/new does not exist: run creates it in the configuration's directory.
        let rec = verdict_of(&checks, "recording.dir");
        assert_eq!(rec.verdict, Verdict::Ok, "{rec:?}");
        assert!(rec.what.contains("created by run"), "{rec:?}");
        let http = verdict_of(&checks, "http.listen");
        assert_eq!(http.verdict, Verdict::Warning, "{http:?}");
        drop(busy);

        // A file where the recording directory should be.
        std::fs::write(dir.join("rec"), "").unwrap();
        let checks = readiness(&cfg);
        assert_eq!(
            verdict_of(&checks, "recording.dir").verdict,
            Verdict::Problem
        );

        // The replay input present: no problem left but the two bad hooks.
        std::fs::write(dir.join("absent.mcap"), "x").unwrap();
        std::fs::remove_file(dir.join("rec")).unwrap();
        let checks = readiness(&cfg);
        assert_eq!(verdict_of(&checks, "source").verdict, Verdict::Ok);
        assert_eq!(
            checks
                .iter()
                .filter(|c| c.verdict == Verdict::Problem)
                .count(),
            2,
            "{checks:?}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
