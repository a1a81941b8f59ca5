//! The daemon's log: one line per event on stderr, which systemd connects to
//! the journal. Under journald (`JOURNAL_STREAM` set) each line starts with
//! its sd-daemon(3) priority prefix (`<3>` error ... `<7>` debug), so
//! `journalctl -p warning` works; on a terminal it reads `spanwatch: warning: ...`.
//!
//! Writing never panics and never kills the process: a closed or full stderr
//! (`spanwatch run 2>&1 | head -1`) loses the line, not the daemon. `eprintln!`
//! panics on a failed write, and with SIGPIPE at its default a write to a
//! closed pipe kills the process, which systemd counts as a clean exit.

use std::collections::HashMap;
use std::fmt;
use std::io::Write;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    Err = 3,
    Warning = 4,
    Notice = 5,
    Info = 6,
    Debug = 7,
}

impl Level {
    fn word(self) -> &'static str {
        match self {
            Level::Err => "error: ",
            Level::Warning => "warning: ",
            Level::Notice | Level::Info | Level::Debug => "",
        }
    }
}

/// 0 = not yet decided, 1 = terminal style, 2 = journald prefixes.
static STYLE: AtomicU8 = AtomicU8::new(0);

fn journald() -> bool {
    match STYLE.load(Ordering::Relaxed) {
        1 => false,
        2 => true,
        _ => {
            let j = std::env::var_os("JOURNAL_STREAM").is_some();
            STYLE.store(if j { 2 } else { 1 }, Ordering::Relaxed);
            j
        }
    }
}

/// Formats one line as it is written (without the newline).
pub fn format_line(level: Level, journal: bool, msg: fmt::Arguments) -> String {
    if journal {
        format!("<{}>{}{msg}", level as u8, level.word())
    } else {
        format!("spanwatch: {}{msg}", level.word())
    }
}

/// Writes one line; errors are ignored (see the module doc).
pub fn write(level: Level, msg: fmt::Arguments) {
    let mut line = format_line(level, journald(), msg);
    line.push('\n');
    let _ = std::io::stderr().lock().write_all(line.as_bytes());
}

/// At most `per_minute` lines per key in any minute; the lines held back are
/// counted and said in the next line of that key that gets through. Faults
/// and alerts can come by the thousand (a channel flapping, a storm of
/// gaps): the journal keeps the first ones and the count.
pub struct Limiter {
    per_minute: u32,
    keys: Mutex<HashMap<&'static str, Window>>,
}

struct Window {
    start: Instant,
    sent: u32,
    held: u64,
}

impl Limiter {
    pub fn new(per_minute: u32) -> Limiter {
        Limiter {
            per_minute,
            keys: Mutex::new(HashMap::new()),
        }
    }

    /// Writes the line unless `key` is over its rate; returns whether it did.
    pub fn write(&self, key: &'static str, level: Level, msg: fmt::Arguments) -> bool {
        self.admit(key, Instant::now(), |held| {
            if held > 0 {
                write(
                    level,
                    format_args!("{msg} ({held} earlier {key} line(s) suppressed)"),
                )
            } else {
                write(level, msg)
            }
        })
    }

    /// The rate decision, with the clock passed in for tests.
    pub fn admit(&self, key: &'static str, now: Instant, emit: impl FnOnce(u64)) -> bool {
        let Ok(mut keys) = self.keys.lock() else {
            return false;
        };
        let w = keys.entry(key).or_insert(Window {
            start: now,
            sent: 0,
            held: 0,
        });
        if now.duration_since(w.start) >= Duration::from_secs(60) {
            w.start = now;
            w.sent = 0;
        }
        if w.sent >= self.per_minute {
            w.held += 1;
            return false;
        }
        w.sent += 1;
        let held = std::mem::take(&mut w.held);
        drop(keys);
        emit(held);
        true
    }
}

/// The limiter for the daemon's event lines (faults, alerts, dropped alerts).
pub fn events() -> &'static Limiter {
    static L: OnceLock<Limiter> = OnceLock::new();
    L.get_or_init(|| Limiter::new(30))
}

#[macro_export]
macro_rules! log_err {
    ($($t:tt)*) => { $crate::service::log::write($crate::service::log::Level::Err, format_args!($($t)*)) };
}
#[macro_export]
macro_rules! log_warn {
    ($($t:tt)*) => { $crate::service::log::write($crate::service::log::Level::Warning, format_args!($($t)*)) };
}
#[macro_export]
macro_rules! log_notice {
    ($($t:tt)*) => { $crate::service::log::write($crate::service::log::Level::Notice, format_args!($($t)*)) };
}
#[macro_export]
macro_rules! log_info {
    ($($t:tt)*) => { $crate::service::log::write($crate::service::log::Level::Info, format_args!($($t)*)) };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_carry_the_journald_priority_or_the_terminal_prefix() {
        assert_eq!(
            format_line(Level::Err, true, format_args!("disk full")),
            "<3>error: disk full"
        );
        assert_eq!(
            format_line(Level::Info, true, format_args!("listening")),
            "<6>listening"
        );
        assert_eq!(
            format_line(Level::Warning, false, format_args!("x")),
            "spanwatch: warning: x"
        );
    }

    #[test]
    fn the_limiter_holds_back_lines_over_the_rate_and_counts_them() {
        let l = Limiter::new(2);
        let t0 = Instant::now();
        let mut seen = Vec::new();
        for k in 0..5 {
            l.admit("fault", t0 + Duration::from_secs(k), |held| seen.push(held));
        }
        // Another key has its own budget.
        assert!(l.admit("alert", t0, |_| {}));
        assert_eq!(seen, vec![0, 0]);
        // A minute later the next line says how many were held back.
        assert!(l.admit("fault", t0 + Duration::from_secs(61), |held| seen
            .push(held)));
        assert_eq!(seen, vec![0, 0, 3]);
    }
}
