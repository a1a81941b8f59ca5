//! Which of the daemon's threads are alive: each beats on every turn of its
//! loop (every loop waits with a timeout, so an idle thread still turns), and
//! a guard marks it ended, or dead when it unwinds from a panic. `/health`
//! and the systemd watchdog look at all of them, not only the pipeline: a
//! source thread that panicked or spins inside one call leaves a pipeline
//! that turns happily on an empty queue.
//!
//! A thread that waits for another on purpose (a replay's source blocked on
//! the full queue of the pipeline, the OMA worker with no job) says so with
//! [`Liveness::waiting`], and is not called stalled.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    Source,
    Pipeline,
    Recorder,
    Oma,
    Predict,
}

impl Part {
    pub const ALL: [Part; 5] = [
        Part::Source,
        Part::Pipeline,
        Part::Recorder,
        Part::Oma,
        Part::Predict,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Part::Source => "source",
            Part::Pipeline => "pipeline",
            Part::Recorder => "recorder",
            Part::Oma => "oma",
            Part::Predict => "predict",
        }
    }

    /// Longest time between two beats of a healthy thread: its loop timeout
    /// plus the longest piece of work it does in one turn (an SSI of a long
    /// window on a slow machine; a recorder write to a slow disk).
    pub fn stall_after(self) -> Duration {
        match self {
            Part::Source | Part::Pipeline => Duration::from_secs(10),
            Part::Recorder => Duration::from_secs(30),
            Part::Predict => Duration::from_secs(60),
            Part::Oma => Duration::from_secs(600),
        }
    }
}

const RUNNING: u8 = 0;
const ENDED: u8 = 1;
const PANICKED: u8 = 2;
const NOT_STARTED: u8 = 3;

struct Slot {
    beat_ms: AtomicU64,
    waiting: AtomicBool,
    state: AtomicU8,
}

pub struct Liveness {
    started: Instant,
    slots: [Slot; 5],
}

/// What is wrong with one thread.
#[derive(Debug, Clone, PartialEq)]
pub enum Trouble {
    Stalled { part: Part, for_s: f64 },
    Panicked { part: Part },
}

impl std::fmt::Display for Trouble {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Trouble::Stalled { part, for_s } => {
                write!(f, "{} thread stalled for {for_s:.1} s", part.name())
            }
            Trouble::Panicked { part } => write!(f, "{} thread panicked", part.name()),
        }
    }
}

impl Liveness {
    pub fn new(started: Instant) -> Liveness {
        let slot = || Slot {
            beat_ms: AtomicU64::new(0),
            waiting: AtomicBool::new(false),
            state: AtomicU8::new(NOT_STARTED),
        };
        Liveness {
            started,
            slots: [slot(), slot(), slot(), slot(), slot()],
        }
    }

    fn slot(&self, p: Part) -> &Slot {
        &self.slots[p as usize]
    }

    fn now_ms(&self) -> u64 {
        self.started.elapsed().as_millis() as u64
    }

    pub fn beat(&self, p: Part) {
        self.slot(p).beat_ms.store(self.now_ms(), Ordering::Relaxed);
    }

    /// The thread waits for another on purpose (or stops doing so).
    pub fn waiting(&self, p: Part, on: bool) {
        self.beat(p);
        self.slot(p).waiting.store(on, Ordering::Relaxed);
    }

    /// Marks `p` running until the returned guard is dropped.
    pub fn enter(&self, p: Part) -> Guard<'_> {
        self.beat(p);
        self.slot(p).state.store(RUNNING, Ordering::Relaxed);
        Guard { l: self, p }
    }

    /// Sets `p`'s last beat to `ms` after the start (tests of stalls).
    #[doc(hidden)]
    pub fn backdate(&self, p: Part, ms: u64) {
        self.slot(p).beat_ms.store(ms, Ordering::Relaxed);
    }

    /// Seconds since `p` last beat.
    pub fn age_s(&self, p: Part) -> f64 {
        self.now_ms()
            .saturating_sub(self.slot(p).beat_ms.load(Ordering::Relaxed)) as f64
            * 1e-3
    }

    /// Every thread that panicked or stalled, at `now`.
    pub fn troubles(&self) -> Vec<Trouble> {
        let mut out = Vec::new();
        for p in Part::ALL {
            let s = self.slot(p);
            match s.state.load(Ordering::Relaxed) {
                PANICKED => out.push(Trouble::Panicked { part: p }),
                RUNNING if !s.waiting.load(Ordering::Relaxed) => {
                    let age = self.age_s(p);
                    if age > p.stall_after().as_secs_f64() {
                        out.push(Trouble::Stalled {
                            part: p,
                            for_s: age,
                        });
                    }
                }
                _ => {}
            }
        }
        out
    }

    pub fn panicked(&self) -> Vec<Part> {
        Part::ALL
            .into_iter()
            .filter(|&p| self.slot(p).state.load(Ordering::Relaxed) == PANICKED)
            .collect()
    }
}

pub struct Guard<'a> {
    l: &'a Liveness,
    p: Part,
}

impl Drop for Guard<'_> {
    fn drop(&mut self) {
        let state = if std::thread::panicking() {
            crate::log_err!("{} thread panicked", self.p.name());
            PANICKED
        } else {
            ENDED
        };
        self.l.slot(self.p).state.store(state, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stalls_panics_and_waits_are_told_apart() {
        let l = Liveness::new(Instant::now() - Duration::from_secs(1000));
        assert!(
            l.troubles().is_empty(),
            "threads not started are not trouble"
        );
        let g = l.enter(Part::Pipeline);
        assert!(l.troubles().is_empty());
        // Pretend the last beat was long ago.
        l.slot(Part::Pipeline).beat_ms.store(0, Ordering::Relaxed);
        assert!(matches!(
            l.troubles()[..],
            [Trouble::Stalled {
                part: Part::Pipeline,
                ..
            }]
        ));
        l.waiting(Part::Pipeline, true);
        l.slot(Part::Pipeline).beat_ms.store(0, Ordering::Relaxed);
        assert!(l.troubles().is_empty(), "waiting on purpose");
        drop(g);
        assert!(l.troubles().is_empty(), "ended");
        std::thread::scope(|s| {
            let r = s
                .spawn(|| {
                    let _g = l.enter(Part::Source);
                    panic!("boom");
                })
                .join();
            assert!(r.is_err());
        });
        assert_eq!(l.panicked(), vec![Part::Source]);
        assert_eq!(
            l.troubles()[0].to_string(),
            "source thread panicked".to_string()
        );
    }
}
