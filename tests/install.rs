//! The README's install, into a temporary root instead of `/`, as far as a
//! machine without systemd as PID 1 allows: the binary, the printed default
//! configuration as `/etc/spanwatch/spanwatch.toml`, `check-config`, then
//! the unit's `ExecStart` run the way the unit runs it (working directory and
//! `STATE_DIRECTORY` = `/var/lib/spanwatch`, `JOURNAL_STREAM` set), and
//! commands run from another directory with no configuration named.

mod common;
use common::daemon::fresh_dir;
use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A11 rings at 2 m/s^2 from 3 to 7 s; the others carry a small sine.
fn signal_fn(c: usize, t: f64) -> f64 {
    let burst = if (3.0..7.0).contains(&t) {
        sine(2.0, 6.0, t)
    } else {
        0.0
    };
    (if c == 10 { burst } else { 0.0 }) + sine(0.01, 3.0 + 0.1 * c as f64, t)
}

fn unit_value(unit: &str, key: &str) -> String {
    unit.lines()
        .find_map(|l| l.strip_prefix(&format!("{key}=")))
        .unwrap_or_else(|| panic!("the unit has no {key}="))
        .to_string()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn installed_into_a_root_the_unit_runs_it_without_editing_paths() {
    let root = fresh_dir("install-root");
    let rebase = |p: &str| -> PathBuf { root.join(p.trim_start_matches('/')) };
    let unit = std::fs::read_to_string("systemd/spanwatch.service").unwrap();

    // install -m 0755 target/release/spanwatch /usr/local/bin/spanwatch
    let exec: Vec<String> = unit_value(&unit, "ExecStart")
        .split_whitespace()
        .map(String::from)
        .collect();
    assert_eq!(exec[..3], ["/usr/local/bin/spanwatch", "run", "--config"]);
    let bin = rebase(&exec[0]);
    std::fs::create_dir_all(bin.parent().unwrap()).unwrap();
    std::fs::copy(env!("CARGO_BIN_EXE_spanwatch"), &bin).unwrap();

    // spanwatch config --print-default > /etc/spanwatch/spanwatch.toml
    let etc_file = rebase(&exec[3]);
    assert_eq!(exec[3], "/etc/spanwatch/spanwatch.toml");
    std::fs::create_dir_all(etc_file.parent().unwrap()).unwrap();
    let printed = Command::new(&bin)
        .args(["config", "--print-default"])
        .output()
        .unwrap();
    assert!(printed.status.success());
    let text = String::from_utf8(printed.stdout).unwrap();

    // This machine has no CAN: the site's check before the nodes are wired
    // is a replay. The other edits rebase the absolute paths into the root.
    let state = rebase(&unit_value(&unit, "WorkingDirectory"));
    std::fs::create_dir_all(&state).unwrap();
    let rec = root.join("srv/first-test.mcap");
    std::fs::create_dir_all(rec.parent().unwrap()).unwrap();
    write(
        &rec,
        &Recipe {
            seconds: 10.0,
            signal: &signal_fn,
            trials: vec![],
            drop_blocks: vec![],
            nan_runs: vec![],
        },
    );
    let edit = |text: &str, from: &str, to: &str| {
        assert!(text.contains(from), "the printed default has no {from:?}");
        text.replacen(from, to, 1)
    };
    let mut site = edit(&text, "kind = \"socketcan\"", "kind = \"mcap\"");
    site = edit(
        &site,
        "# path = \"recording.mcap\"",
        &format!("path = \"{}\"", rec.display()),
    );
    site = edit(&site, "speed = 1.0 ", "speed = 0.0 ");
    site = edit(&site, "at_end = \"idle\"", "at_end = \"exit\"");
    site = edit(
        &site,
        "listen = \"127.0.0.1:9808\"",
        "listen = \"127.0.0.1:0\"",
    );
    site = edit(
        &site,
        "dir = \"/var/lib/spanwatch/recordings\"",
        &format!(
            "dir = \"{}\"",
            rebase("/var/lib/spanwatch/recordings").display()
        ),
    );
    std::fs::write(&etc_file, site).unwrap();

    // spanwatch check-config, from the state directory, finding the file
    // through the environment (the root's /etc is not /etc).
    let check = Command::new(&bin)
        .current_dir(&state)
        .env("SPANWATCH_CONFIG", &etc_file)
        .arg("check-config")
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&check.stdout);
    assert!(check.status.success(), "{out}{}", stderr(&check));
    assert!(out.contains("ok for `spanwatch run`"), "{out}");
    assert!(out.contains("first-test.mcap"), "{out}");
    assert!(
        stderr(&check).contains("from $SPANWATCH_CONFIG"),
        "{}",
        stderr(&check)
    );

    // The unit's ExecStart as the unit runs it, with a notification socket.
    let sock_path = root.join("notify.sock");
    let sock = std::os::unix::net::UnixDatagram::bind(&sock_path).unwrap();
    sock.set_nonblocking(true).unwrap();
    let run = Command::new(&bin)
        .env("NOTIFY_SOCKET", &sock_path)
        .args(&exec[1..3])
        .arg(&etc_file)
        .current_dir(&state)
        .env("STATE_DIRECTORY", &state)
        .env("JOURNAL_STREAM", "8:12345")
        .env_remove("SPANWATCH_CONFIG")
        .output()
        .unwrap();
    let log = stderr(&run);
    assert!(run.status.success(), "{log}");
    let start = log
        .lines()
        .find(|l| l.contains("starting: configuration"))
        .unwrap_or_else(|| panic!("no startup line: {log}"));
    assert!(
        start.starts_with("<5>") || start.starts_with("<6>"),
        "{start}"
    );
    assert!(start.contains(&etc_file.display().to_string()), "{start}");
    // One line per alert and per crossing (the burst on A11 is one, found
    // from the response), at their priorities.
    assert!(
        log.lines().any(|l| l.starts_with("<5>alert comfort/")),
        "{log}"
    );
    assert!(log.lines().any(|l| l.starts_with("<6>crossing ")), "{log}");
    let mut notes = Vec::new();
    let mut buf = [0u8; 4096];
    while let Ok(n) = sock.recv(&mut buf) {
        notes.push(String::from_utf8_lossy(&buf[..n]).into_owned());
    }
    assert!(notes.iter().any(|n| n.starts_with("READY=1")), "{notes:?}");
    assert!(
        notes
            .iter()
            .any(|n| n.starts_with("STATUS=comfort") && n.contains("lag")),
        "{notes:?}"
    );
    // History under StateDirectory=, recordings where the file says.
    assert!(state.join("history.sqlite").is_file(), "{log}");
    let recorded: Vec<_> = std::fs::read_dir(rebase("/var/lib/spanwatch/recordings"))
        .unwrap()
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "mcap"))
        .collect();
    assert!(!recorded.is_empty(), "{log}");

    // The codes that do not fix themselves stop the unit's restarts; those
    // that can (no CAN interface yet: 69, a dead thread: 70) do not.
    let prevent: Vec<String> = unit_value(&unit, "RestartPreventExitStatus")
        .split_whitespace()
        .map(String::from)
        .collect();
    for code in ["64", "65", "66", "78"] {
        assert!(
            prevent.iter().any(|c| c == code),
            "{code} restarts: {prevent:?}"
        );
    }
    for code in ["69", "70"] {
        assert!(!prevent.iter().any(|c| c == code), "{code} never restarts");
    }
    std::fs::remove_dir_all(&root).ok();
}

/// Outside the repository, with nothing named: the system file when there is
/// one, else the built-in reference bridge, said on stderr; `run` and
/// `check-config` need a file and say where one is looked for.
#[test]
fn commands_run_from_any_directory() {
    let system = Path::new("/etc/spanwatch/spanwatch.toml").is_file();
    let bin = env!("CARGO_BIN_EXE_spanwatch");
    let elsewhere = fresh_dir("install-elsewhere");
    let predict = Command::new(bin)
        .current_dir(&elsewhere)
        .env_remove("SPANWATCH_CONFIG")
        .args(["predict", "--json"])
        .output()
        .unwrap();
    assert!(predict.status.success(), "{}", stderr(&predict));
    let note = stderr(&predict);
    if system {
        assert!(note.contains("the system file"), "{note}");
    } else {
        assert!(note.contains("built-in reference bridge"), "{note}");
        let v: serde_json::Value = serde_json::from_slice(&predict.stdout).unwrap();
        assert!(v.is_object());
        for cmd in [vec!["run"], vec!["check-config"]] {
            let o = Command::new(bin)
                .current_dir(&elsewhere)
                .env_remove("SPANWATCH_CONFIG")
                .args(&cmd)
                .output()
                .unwrap();
            assert_eq!(o.status.code(), Some(78), "{cmd:?}");
            let e = stderr(&o);
            assert!(
                e.contains("--config")
                    && e.contains("SPANWATCH_CONFIG")
                    && e.contains("/etc/spanwatch/spanwatch.toml"),
                "{e}"
            );
        }
    }
    // A named file that is not there is an error, not a fallback.
    let o = Command::new(bin)
        .current_dir(&elsewhere)
        .env("SPANWATCH_CONFIG", elsewhere.join("nope.toml"))
        .args(["predict"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(78));
    assert!(
        stderr(&o).contains("nope.toml: cannot read"),
        "{}",
        stderr(&o)
    );
    std::fs::remove_dir_all(&elsewhere).ok();
}

/// Completions and the man page come from the same clap definition as
/// `--help`: every command is in them, the bash script parses, and the man
/// page carries the exit codes.
#[test]
fn completions_and_man_page_are_generated_from_the_cli() {
    let bin = env!("CARGO_BIN_EXE_spanwatch");
    let out = Command::new(bin)
        .args(["completions", "bash"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let script = String::from_utf8(out.stdout).unwrap();
    for word in [
        "check-config",
        "print-default",
        "include-forced",
        "sensitivity",
        "update",
    ] {
        assert!(script.contains(word), "bash completion lacks {word}");
    }
    let dir = fresh_dir("install-completions");
    let f = dir.join("spanwatch.bash");
    std::fs::write(&f, &script).unwrap();
    let syntax = Command::new("bash").arg("-n").arg(&f).output().unwrap();
    assert!(syntax.status.success(), "{}", stderr(&syntax));
    for shell in ["zsh", "fish"] {
        let o = Command::new(bin)
            .args(["completions", shell])
            .output()
            .unwrap();
        assert!(o.status.success() && !o.stdout.is_empty(), "{shell}");
    }
    let man = Command::new(bin).arg("man").output().unwrap();
    assert!(man.status.success());
    let page = String::from_utf8(man.stdout).unwrap();
    assert!(
        page.contains(".TH spanwatch 1"),
        "{}",
        &page[..200.min(page.len())]
    );
    assert!(
        page.contains("78") && page.contains("check\\-config"),
        "man page content"
    );
    std::fs::remove_dir_all(&dir).ok();
}
