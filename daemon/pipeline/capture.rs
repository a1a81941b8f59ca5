//! Keeps each walking trial's decimated signals (all channels) from a little
//! before the walker steps on to a few seconds after it steps off: the
//! build-up and the free decay that identification and diagnosis look at.
//!
//! Trial messages arrive at the walker's entry time, so a short history of
//! decimated rows is kept to reach back before it.

use crate::campaign::Trial;
use std::collections::VecDeque;

/// One trial's decimated signals.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialCapture {
    pub trial: Trial,
    pub sample_rate_hz: f64,
    /// The factor the raw stream was decimated by (its rate is
    /// `sample_rate_hz x decimation`): the decimator's delay follows from it.
    pub decimation: usize,
    /// Time of the first row relative to the walker's entry (s; negative =
    /// before it).
    pub t0_s: f64,
    pub n_channels: usize,
    /// Interleaved rows of `n_channels`.
    pub rows: Vec<f64>,
    /// A gap fell inside the capture: rows stop at the gap.
    pub interrupted: bool,
}

impl TrialCapture {
    pub fn n_rows(&self) -> usize {
        self.rows.len().checked_div(self.n_channels).unwrap_or(0)
    }

    /// One channel as a vector.
    pub fn channel(&self, c: usize) -> Vec<f64> {
        self.rows
            .iter()
            .skip(c)
            .step_by(self.n_channels.max(1))
            .copied()
            .collect()
    }
}

struct Active {
    cap: TrialCapture,
    start_ns: u64,
    end_ns: u64,
    started: bool,
}

pub struct CaptureBuffer {
    n: usize,
    fs: f64,
    decimation: usize,
    before_ns: u64,
    after_ns: u64,
    enabled: bool,
    history_t: VecDeque<u64>,
    history: VecDeque<f64>,
    active: Vec<Active>,
    done: Vec<TrialCapture>,
}

impl CaptureBuffer {
    pub fn new(
        n_channels: usize,
        fs: f64,
        before_s: f64,
        after_s: f64,
        enabled: bool,
    ) -> CaptureBuffer {
        CaptureBuffer {
            n: n_channels,
            fs,
            decimation: 1,
            before_ns: (before_s.max(0.0) * 1e9) as u64,
            after_ns: (after_s.max(0.0) * 1e9) as u64,
            enabled,
            history_t: VecDeque::new(),
            history: VecDeque::new(),
            active: Vec::new(),
            done: Vec::new(),
        }
    }

    /// The captures come from a stream decimated by `m`.
    pub fn decimated_by(mut self, m: usize) -> CaptureBuffer {
        self.decimation = m.max(1);
        self
    }

    pub fn start(&mut self, trial: &Trial) {
        if !self.enabled {
            return;
        }
        let start_ns = trial.enter_ns.saturating_sub(self.before_ns);
        let end_ns = trial
            .exit_ns
            .max(trial.enter_ns)
            .saturating_add(self.after_ns);
        let mut a = Active {
            cap: TrialCapture {
                trial: trial.clone(),
                sample_rate_hz: self.fs,
                decimation: self.decimation,
                t0_s: 0.0,
                n_channels: self.n,
                rows: Vec::new(),
                interrupted: false,
            },
            start_ns,
            end_ns,
            started: false,
        };
        for (k, &t) in self.history_t.iter().enumerate() {
            if t >= start_ns {
                a.append(t, self.history.range(k * self.n..(k + 1) * self.n));
            }
        }
        self.active.push(a);
    }

    /// Appends decimated rows; `fresh` = not contiguous with earlier rows.
    pub fn push(&mut self, first_t_ns: u64, dt_ns: f64, rows: &[f64], fresh: bool) {
        if !self.enabled {
            return;
        }
        if fresh {
            self.interrupt();
        }
        for (k, row) in rows.chunks_exact(self.n).enumerate() {
            let t = first_t_ns.saturating_add((k as f64 * dt_ns).round() as u64);
            for a in &mut self.active {
                if t >= a.start_ns && t <= a.end_ns && !a.cap.interrupted {
                    a.append(t, row.iter());
                }
            }
            self.history_t.push_back(t);
            self.history.extend(row);
            while self
                .history_t
                .front()
                .is_some_and(|&h| h.saturating_add(self.before_ns) < t)
            {
                self.history_t.pop_front();
                self.history.drain(..self.n);
            }
            let mut i = 0;
            while i < self.active.len() {
                if t >= self.active[i].end_ns {
                    self.done.push(self.active.swap_remove(i).cap);
                } else {
                    i += 1;
                }
            }
        }
    }

    /// A gap: history is dropped and running captures stop where they are.
    pub fn interrupt(&mut self) {
        self.history.clear();
        self.history_t.clear();
        for a in &mut self.active {
            if a.started {
                a.cap.interrupted = true;
            }
        }
    }

    /// Captures completed since the last call.
    pub fn take_done(&mut self) -> Vec<TrialCapture> {
        std::mem::take(&mut self.done)
    }

    /// Returns a completed capture that its consumer is not ready for.
    pub fn put_back(&mut self, c: TrialCapture) {
        self.done.push(c);
    }

    /// Everything, finished or not (end of stream).
    pub fn finish(&mut self) -> Vec<TrialCapture> {
        let mut out = std::mem::take(&mut self.done);
        out.extend(self.active.drain(..).map(|a| a.cap));
        out
    }
}

impl Active {
    fn append<'a>(&mut self, t_ns: u64, row: impl Iterator<Item = &'a f64>) {
        if !self.started {
            self.started = true;
            self.cap.t0_s = (t_ns as f64 - self.cap.trial.enter_ns as f64) * 1e-9;
        }
        self.cap.rows.extend(row);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(enter_s: f64, exit_s: f64) -> Trial {
        Trial::example(enter_s, exit_s)
    }

    /// Two channels at 10 Hz whose values are their own times (s) and -times.
    fn feed(b: &mut CaptureBuffer, from_k: u64, to_k: u64, fresh: bool) {
        let rows: Vec<f64> = (from_k..to_k)
            .flat_map(|k| [k as f64 / 10.0, -(k as f64) / 10.0])
            .collect();
        b.push(from_k * 100_000_000, 1e8, &rows, fresh);
    }

    #[test]
    fn capture_reaches_back_before_entry_and_past_exit() {
        let mut b = CaptureBuffer::new(2, 10.0, 1.0, 2.0, true);
        feed(&mut b, 0, 50, true);
        b.start(&trial(5.0, 8.0));
        feed(&mut b, 50, 200, false);
        let done = b.take_done();
        assert_eq!(done.len(), 1);
        let c = &done[0];
        assert!((c.t0_s + 1.0).abs() < 1e-9, "{}", c.t0_s);
        let ch0 = c.channel(0);
        assert_eq!(ch0.first().copied(), Some(4.0));
        assert_eq!(ch0.last().copied(), Some(10.0));
        assert_eq!(c.channel(1)[0], -4.0);
        assert!(!c.interrupted);
    }

    #[test]
    fn a_gap_stops_the_capture_and_clears_history() {
        let mut b = CaptureBuffer::new(2, 10.0, 1.0, 2.0, true);
        feed(&mut b, 0, 50, true);
        b.start(&trial(5.0, 8.0));
        feed(&mut b, 50, 60, false);
        feed(&mut b, 70, 80, true);
        // After the gap, a new trial's history starts at the gap.
        b.start(&trial(7.5, 9.0));
        feed(&mut b, 80, 200, false);
        let done = b.take_done();
        let c = done
            .iter()
            .find(|c| c.trial.enter_ns == 5_000_000_000)
            .unwrap();
        assert!(c.interrupted);
        assert_eq!(c.channel(0).last().copied(), Some(5.9));
        let c2 = done
            .iter()
            .find(|c| c.trial.enter_ns == 7_500_000_000)
            .unwrap();
        assert_eq!(c2.channel(0)[0], 7.0);
        assert!(b.finish().is_empty());
        // History reaches back `before` (1 s) from the newest row (19.9 s).
        b.start(&trial(19.5, 31.0));
        assert_eq!(b.finish()[0].channel(0)[0], 18.9);
    }

    #[test]
    fn disabled_buffer_keeps_nothing() {
        let mut b = CaptureBuffer::new(2, 10.0, 1.0, 2.0, false);
        b.start(&trial(0.0, 1.0));
        feed(&mut b, 0, 100, true);
        assert!(b.finish().is_empty());
    }
}
