//! How far long numerical work has got (identify's and update's optimiser
//! runs, identify's profiles, diagnose's stages, the sensitivity samples).
//!
//! The numerics call a [`Progress`] handed to them in their configuration; the
//! command line decides whether that becomes a line on stderr. A `Progress`
//! does no I/O itself and is off by default, so the daemon, the tests and
//! benchmarks pay one branch per step.

use std::fmt;
use std::sync::Arc;

/// One step of a task: `done` of `total` units finished.
#[derive(Debug, Clone, PartialEq)]
pub struct Step<'a> {
    /// What is being done, outermost first (`diagnose: hsi fold 2/5: run`).
    pub task: &'a str,
    pub done: usize,
    pub total: usize,
    /// What the finished units gave so far (`best J2 1.84 %`), if anything.
    pub detail: Option<String>,
}

type Sink = dyn Fn(&Step<'_>) + Send + Sync;

/// Where steps go; `Progress::default()` drops them.
#[derive(Clone, Default)]
pub struct Progress {
    sink: Option<Arc<Sink>>,
    prefix: String,
}

impl Progress {
    /// Steps go to `sink`, which may be called from several threads at once.
    pub fn new(sink: impl Fn(&Step<'_>) + Send + Sync + 'static) -> Progress {
        Progress {
            sink: Some(Arc::new(sink)),
            prefix: String::new(),
        }
    }

    /// Whether anything listens: callers skip building details when not.
    pub fn is_on(&self) -> bool {
        self.sink.is_some()
    }

    /// The same sink, with `label` prepended to every task reported through
    /// the result (`progress.scoped("identify")` then `step("run", ..)` gives
    /// `identify: run`).
    pub fn scoped(&self, label: &str) -> Progress {
        let prefix = if self.prefix.is_empty() {
            label.to_string()
        } else {
            format!("{}: {label}", self.prefix)
        };
        Progress {
            sink: self.sink.clone(),
            prefix,
        }
    }

    /// Reports that `done` of `total` units of `task` are finished; `detail`
    /// is only evaluated when a sink listens.
    pub fn step(
        &self,
        task: &str,
        done: usize,
        total: usize,
        detail: impl FnOnce() -> Option<String>,
    ) {
        let Some(sink) = &self.sink else {
            return;
        };
        let task = match (self.prefix.is_empty(), task.is_empty()) {
            (true, _) => task.to_string(),
            (false, true) => self.prefix.clone(),
            (false, false) => format!("{}: {task}", self.prefix),
        };
        sink(&Step {
            task: &task,
            done,
            total,
            detail: detail(),
        });
    }
}

impl fmt::Debug for Progress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let state = if self.is_on() { "on" } else { "off" };
        write!(f, "Progress({state}, {:?})", self.prefix)
    }
}

/// Where progress goes is not part of what a configuration computes: two
/// configurations that differ only in it are equal.
impl PartialEq for Progress {
    fn eq(&self, _: &Progress) -> bool {
        true
    }
}

impl fmt::Display for Step<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} {}/{}", self.task, self.done, self.total)?;
        if let Some(d) = &self.detail {
            write!(f, " ({d})")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    fn recorder() -> (Progress, Arc<Mutex<Vec<String>>>) {
        let lines = Arc::new(Mutex::new(Vec::new()));
        let l = lines.clone();
        let p = Progress::new(move |s| l.lock().unwrap().push(s.to_string()));
        (p, lines)
    }

    #[test]
    fn scopes_nest_and_details_are_lazy() {
        let (p, lines) = recorder();
        let inner = p.scoped("diagnose").scoped("hsi fold 2/5");
        inner.step("run", 1, 2, || Some("best J2 1.84 %".into()));
        inner.step("", 2, 2, || None);
        p.step("profiles", 3, 7, || None);
        assert_eq!(
            *lines.lock().unwrap(),
            [
                "diagnose: hsi fold 2/5: run 1/2 (best J2 1.84 %)",
                "diagnose: hsi fold 2/5 2/2",
                "profiles 3/7",
            ]
        );
        let off = Progress::default();
        assert!(!off.is_on());
        off.scoped("x")
            .step("y", 1, 1, || panic!("a detail built with no listener"));
    }
}
