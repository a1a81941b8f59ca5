//! Per-crossing figures: for each walking trial, the peak and MTVV of every
//! channel over the trial's window, and the comfort channel's running-RMS
//! curve (what identification fits).
//!
//! The window of a trial is [enter, exit + rms window]: the 1 s running RMS
//! lags the signal by up to its window, so the response of the last steps is
//! still rising when the walker steps off.

use crate::campaign::Trial;
use serde::Serialize;

/// The figures of one publish interval, per channel, from the signal chain.
#[derive(Debug, Clone, Copy)]
pub struct IntervalStats<'a> {
    /// Start and end of the interval, ns since the epoch (end exclusive).
    pub start_ns: u64,
    pub end_ns: u64,
    /// Running RMS at the end of the interval, per channel.
    pub rms: &'a [f64],
    /// Largest running RMS inside the interval, per channel.
    pub rms_max: &'a [f64],
    /// Largest |a| of the band-passed signal inside the interval, per channel.
    pub abs_max: &'a [f64],
}

/// A finished crossing.
#[derive(Debug, Clone, Serialize)]
pub struct CrossingFigures {
    pub trial: Trial,
    /// Per channel, in the recording's column order.
    pub peak_mps2: Vec<f64>,
    pub mtvv_mps2: Vec<f64>,
    /// The comfort channel's running RMS, one value per interval from enter
    /// to the end of the window, and the time of the first one (s after enter).
    pub rms_curve: Vec<f64>,
    pub rms_curve_dt_s: f64,
    /// Fraction of the window covered by usable data (1 = complete).
    pub coverage: f64,
    /// A gap or fault fell inside the window.
    pub interrupted: bool,
}

struct Active {
    trial: Trial,
    end_ns: u64,
    peak: Vec<f64>,
    mtvv: Vec<f64>,
    curve: Vec<f64>,
    covered_ns: u64,
    interrupted: bool,
}

pub struct CrossingTracker {
    n_channels: usize,
    comfort_channel: Option<usize>,
    tail_ns: u64,
    interval_s: f64,
    active: Vec<Active>,
}

impl CrossingTracker {
    pub fn new(
        n_channels: usize,
        comfort_channel: Option<usize>,
        rms_window_s: f64,
        interval_s: f64,
    ) -> Self {
        CrossingTracker {
            n_channels,
            comfort_channel,
            tail_ns: (rms_window_s * 1e9) as u64,
            interval_s,
            active: Vec::new(),
        }
    }

    pub fn start(&mut self, trial: Trial) {
        let end_ns = trial
            .exit_ns
            .max(trial.enter_ns)
            .saturating_add(self.tail_ns);
        self.active.push(Active {
            trial,
            end_ns,
            peak: vec![0.0; self.n_channels],
            mtvv: vec![0.0; self.n_channels],
            curve: Vec::new(),
            covered_ns: 0,
            interrupted: false,
        });
    }

    /// Data stopped being contiguous at `t_ns` (gap, fault, restart).
    pub fn interrupt(&mut self, t_ns: u64) {
        for a in &mut self.active {
            if t_ns >= a.trial.enter_ns && t_ns <= a.end_ns {
                a.interrupted = true;
            }
        }
    }

    /// Feeds one interval; returns the crossings whose window has ended.
    pub fn interval(&mut self, s: IntervalStats<'_>, done: &mut Vec<CrossingFigures>) {
        for a in &mut self.active {
            if s.end_ns <= a.trial.enter_ns || s.start_ns >= a.end_ns {
                continue;
            }
            // Coverage counts the part of the interval inside the window...
            a.covered_ns += s.end_ns.min(a.end_ns) - s.start_ns.max(a.trial.enter_ns);
            // ...the figures only intervals that end inside it.
            if s.end_ns > a.end_ns.saturating_add(1) {
                continue;
            }
            for c in 0..self.n_channels.min(s.rms_max.len()) {
                a.peak[c] = a.peak[c].max(s.abs_max[c]);
                a.mtvv[c] = a.mtvv[c].max(s.rms_max[c]);
            }
            if let Some(c) = self.comfort_channel {
                a.curve.push(s.rms[c]);
            }
        }
        let mut k = 0;
        while k < self.active.len() {
            if s.end_ns >= self.active[k].end_ns {
                let a = self.active.swap_remove(k);
                done.push(self.finish_one(a));
            } else {
                k += 1;
            }
        }
    }

    /// End of the stream: whatever is still open is reported as it stands.
    pub fn finish(&mut self, done: &mut Vec<CrossingFigures>) {
        let open: Vec<Active> = self.active.drain(..).collect();
        for a in open {
            done.push(self.finish_one(a));
        }
        done.sort_by_key(|c| c.trial.enter_ns);
    }

    fn finish_one(&self, a: Active) -> CrossingFigures {
        let window = (a.end_ns - a.trial.enter_ns).max(1);
        CrossingFigures {
            coverage: (a.covered_ns as f64 / window as f64).min(1.0),
            interrupted: a.interrupted,
            peak_mps2: a.peak,
            mtvv_mps2: a.mtvv,
            rms_curve: a.curve,
            rms_curve_dt_s: self.interval_s,
            trial: a.trial,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(enter_s: f64, exit_s: f64) -> Trial {
        Trial::example(enter_s, exit_s)
    }

    fn feed(
        t: &mut CrossingTracker,
        from_s: f64,
        to_s: f64,
        f: impl Fn(f64) -> f64,
        done: &mut Vec<CrossingFigures>,
    ) {
        // Integer deciseconds so that window edges are exact.
        let (k0, k1) = ((from_s * 10.0).round() as u64, (to_s * 10.0).round() as u64);
        for k in k0..k1 {
            let v = [f((k + 1) as f64 / 10.0)];
            t.interval(
                IntervalStats {
                    start_ns: k * 100_000_000,
                    end_ns: (k + 1) * 100_000_000,
                    rms: &v,
                    rms_max: &v,
                    abs_max: &[v[0] * 1.5],
                },
                done,
            );
        }
    }

    #[test]
    fn figures_come_from_the_trial_window_only() {
        let mut t = CrossingTracker::new(1, Some(0), 1.0, 0.1);
        let mut done = Vec::new();
        t.start(trial(10.0, 17.0));
        // Outside the window [10, 18] the signal is large; inside it peaks at 0.8.
        let f = |s: f64| {
            if !(10.0..=18.0).contains(&s) {
                5.0
            } else {
                0.8 - 0.05 * (s - 14.0).abs()
            }
        };
        feed(&mut t, 0.0, 30.0, f, &mut done);
        assert_eq!(done.len(), 1);
        let c = &done[0];
        assert!((c.mtvv_mps2[0] - 0.8).abs() < 1e-12, "{}", c.mtvv_mps2[0]);
        assert!((c.peak_mps2[0] - 1.2).abs() < 1e-12);
        assert_eq!(c.rms_curve.len(), 80);
        assert!((c.coverage - 1.0).abs() < 1e-9 && !c.interrupted);
    }

    #[test]
    fn a_gap_inside_the_window_is_flagged_and_coverage_drops() {
        let mut t = CrossingTracker::new(1, Some(0), 1.0, 0.1);
        let mut done = Vec::new();
        t.start(trial(0.0, 9.0));
        feed(&mut t, 0.0, 4.0, |_| 0.3, &mut done);
        t.interrupt(4_000_000_000);
        feed(&mut t, 6.0, 12.0, |_| 0.3, &mut done);
        let c = &done[0];
        assert!(c.interrupted);
        assert!((c.coverage - 0.8).abs() < 1e-9, "{}", c.coverage);
    }

    #[test]
    fn unfinished_trial_is_reported_at_the_end() {
        let mut t = CrossingTracker::new(1, Some(0), 1.0, 0.1);
        let mut done = Vec::new();
        t.start(trial(0.0, 9.0));
        feed(&mut t, 0.0, 5.0, |_| 0.3, &mut done);
        assert!(done.is_empty());
        t.finish(&mut done);
        assert!((done[0].coverage - 0.5).abs() < 1e-9);
    }
}
