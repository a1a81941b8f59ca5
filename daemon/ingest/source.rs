//! What every daemon source delivers, and replay pacing. Sources are plain
//! blocking loops (run on their own thread by the service): they hand items
//! to a sink and stop when the sink refuses (the daemon is stopping).

use crate::block::AccelBlock;
use crate::campaign::Trial;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, PartialEq)]
pub enum SourceItem {
    Block(AccelBlock),
    Trial(Trial),
    /// Something wrong in the input that is not a stream fault of the
    /// pipeline (a bad message, a malformed CAN frame, a damaged file).
    Fault {
        t_ns: u64,
        kind: &'static str,
        description: String,
    },
}

/// Receives items; returns false when the daemon no longer wants any.
pub trait Sink {
    fn put(&mut self, item: SourceItem) -> bool;
    /// The source is waiting (pacing, a quiet bus) and alive; called at
    /// least every 100 ms while it waits.
    fn idle(&mut self) {}
}

impl<F: FnMut(SourceItem) -> bool> Sink for F {
    fn put(&mut self, item: SourceItem) -> bool {
        self(item)
    }
}

/// Paces a replay: data time `t_ns` is released at
/// `wall0 + (t_ns - data0) / speed`. Speed 0 releases everything at once.
pub struct Pacer {
    speed: f64,
    start: Option<(Instant, u64)>,
}

impl Pacer {
    pub fn new(speed: f64) -> Pacer {
        Pacer { speed, start: None }
    }

    /// How long to wait before releasing data time `t_ns`, seen at `now`.
    pub fn delay(&mut self, t_ns: u64, now: Instant) -> Duration {
        if self.speed <= 0.0 {
            return Duration::ZERO;
        }
        let (w0, d0) = *self.start.get_or_insert((now, t_ns));
        // Data time years ahead must not panic (Duration or Instant
        // overflow): it is due "never", and `wait` still sees `stop`.
        let after = t_ns.saturating_sub(d0) as f64 * 1e-9 / self.speed;
        Duration::try_from_secs_f64(after)
            .ok()
            .and_then(|d| w0.checked_add(d))
            .map_or(Duration::MAX, |due| due.saturating_duration_since(now))
    }

    /// Sleeps until `t_ns` is due, in slices so that `stop` is seen within
    /// 100 ms. Returns false if stopped.
    pub fn wait(&mut self, t_ns: u64, stop: &AtomicBool) -> bool {
        self.wait_with(t_ns, stop, &mut || {})
    }

    /// [`Pacer::wait`], calling `idle` between the slices.
    pub fn wait_with(&mut self, t_ns: u64, stop: &AtomicBool, idle: &mut dyn FnMut()) -> bool {
        loop {
            if stop.load(Ordering::Relaxed) {
                return false;
            }
            let d = self.delay(t_ns, Instant::now());
            if d.is_zero() {
                return true;
            }
            std::thread::sleep(d.min(Duration::from_millis(100)));
            idle();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pacing_follows_data_time_over_speed() {
        let t0 = Instant::now();
        let mut p = Pacer::new(2.0);
        assert_eq!(p.delay(10_000_000_000, t0), Duration::ZERO);
        // 1 s of data later at 2x: due 0.5 s after the start.
        assert_eq!(p.delay(11_000_000_000, t0), Duration::from_millis(500));
        assert_eq!(
            p.delay(11_000_000_000, t0 + Duration::from_millis(200)),
            Duration::from_millis(300)
        );
        assert_eq!(
            p.delay(11_000_000_000, t0 + Duration::from_secs(1)),
            Duration::ZERO
        );
        // Data earlier than the first item is due at once.
        assert_eq!(p.delay(9_000_000_000, t0), Duration::ZERO);
        let mut fast = Pacer::new(0.0);
        assert_eq!(fast.delay(1, t0), Duration::ZERO);
        assert_eq!(fast.delay(u64::MAX, t0), Duration::ZERO);
        let stop = AtomicBool::new(true);
        assert!(!Pacer::new(1.0).wait(5, &stop));
        // Data time beyond what a Duration or an Instant holds: never due,
        // no panic (it was a Duration overflow).
        let mut slow = Pacer::new(1e-10);
        slow.delay(0, t0);
        assert_eq!(slow.delay(u64::MAX, t0), Duration::MAX);
        assert!(!slow.wait(u64::MAX, &stop));
    }
}
