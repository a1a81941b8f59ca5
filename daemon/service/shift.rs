//! `modal_shift`: a tracked mode whose frequency has moved from its
//! reference by more than `live.modal_shift_rel`.
//!
//! The reference is the configured bridge mode (`[[bridge.modes]]`) nearest
//! to the track, when one lies within `live.tracked_mode_rel` of it: the
//! baseline the operator committed to, which survives restarts of the
//! daemon (a baseline taken from the first analysis after a restart would
//! silently absorb a change that happened while the daemon was down). A
//! track with no configured mode near it is compared with its own first value.
//! Hysteresis: once raised, a track's alert re-arms only after the shift has
//! fallen below 80 % of the threshold.

use std::collections::HashMap;

#[derive(Debug, Clone, PartialEq)]
pub struct Shift {
    pub track: u64,
    pub frequency_hz: f64,
    pub reference_hz: f64,
    /// Where the reference came from: `config` or `first`.
    pub reference: &'static str,
    /// (f - reference) / reference.
    pub relative: f64,
}

#[derive(Debug)]
pub struct ShiftWatch {
    configured_hz: Vec<f64>,
    match_rel: f64,
    threshold_rel: f64,
    first: HashMap<u64, f64>,
    raised: HashMap<u64, bool>,
}

impl ShiftWatch {
    pub fn new(configured_hz: Vec<f64>, match_rel: f64, threshold_rel: f64) -> ShiftWatch {
        ShiftWatch {
            configured_hz,
            match_rel,
            threshold_rel,
            first: HashMap::new(),
            raised: HashMap::new(),
        }
    }

    /// New thresholds (a configuration reload); references and raised states stay.
    pub fn set_thresholds(&mut self, match_rel: f64, threshold_rel: f64) {
        self.match_rel = match_rel;
        self.threshold_rel = threshold_rel;
    }

    /// The reference of `track` now at `f` Hz, and where it came from.
    pub fn reference(&mut self, track: u64, f: f64) -> (f64, &'static str) {
        let first = *self.first.entry(track).or_insert(f);
        let nearest = self
            .configured_hz
            .iter()
            .copied()
            .filter(|r| ((f - r) / r).abs() <= self.match_rel)
            .min_by(|a, b| (f - a).abs().total_cmp(&(f - b).abs()));
        match nearest {
            Some(r) => (r, "config"),
            None => (first, "first"),
        }
    }

    /// The track's first frequency seen by this watch.
    pub fn first(&self, track: u64) -> Option<f64> {
        self.first.get(&track).copied()
    }

    /// Feeds a track's newest estimate; `Some` when an alert is due.
    pub fn update(&mut self, track: u64, f: f64) -> Option<Shift> {
        let (reference_hz, reference) = self.reference(track, f);
        let relative = (f - reference_hz) / reference_hz;
        let raised = self.raised.entry(track).or_insert(false);
        if !*raised && relative.abs() > self.threshold_rel {
            *raised = true;
            return Some(Shift {
                track,
                frequency_hz: f,
                reference_hz,
                reference,
                relative,
            });
        }
        if *raised && relative.abs() < 0.8 * self.threshold_rel {
            *raised = false;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shift_from_the_configured_mode_alerts_once_until_it_recovers() {
        // Configured 7.66 Hz; matching within 15 %, alert beyond 5 %.
        let mut w = ShiftWatch::new(vec![7.66, 10.96], 0.15, 0.05);
        assert_eq!(w.update(1, 7.60), None); // -0.8 %
        let s = w.update(1, 7.20).expect("-6.0 % is beyond 5 %");
        assert_eq!(s.reference, "config");
        assert_eq!(s.reference_hz, 7.66);
        assert!((s.relative - (7.20 - 7.66) / 7.66).abs() < 1e-12);
        // Still shifted: no repeat. Back to -4.4 % (above 80 % of 5 %): no re-arm.
        assert_eq!(w.update(1, 7.19), None);
        assert_eq!(w.update(1, 7.32), None);
        assert_eq!(w.update(1, 7.19), None);
        // Recovered below 4 %, then shifted again: a second alert.
        assert_eq!(w.update(1, 7.50), None);
        assert!(w.update(1, 7.20).is_some());
    }

    #[test]
    fn the_baseline_survives_a_restart_when_it_is_configured() {
        // The bridge changed while the daemon was down: the first analysis
        // after the restart already sees 7.2 Hz and must alert.
        let mut w = ShiftWatch::new(vec![7.66], 0.15, 0.05);
        assert!(w.update(7, 7.2).is_some());
    }

    #[test]
    fn a_track_far_from_every_configured_mode_uses_its_first_value() {
        let mut w = ShiftWatch::new(vec![7.66], 0.15, 0.05);
        assert_eq!(w.reference(3, 20.0), (20.0, "first"));
        assert_eq!(w.update(3, 20.5), None); // +2.5 %
        let s = w.update(3, 21.2).expect("+6 % from the first value");
        assert_eq!((s.reference, s.reference_hz), ("first", 20.0));
        assert_eq!(w.first(3), Some(20.0));
    }

    #[test]
    fn the_nearest_configured_mode_is_the_reference() {
        let mut w = ShiftWatch::new(vec![7.66, 8.2], 0.15, 0.05);
        assert_eq!(w.reference(1, 8.1), (8.2, "config"));
        assert_eq!(w.reference(2, 7.7), (7.66, "config"));
    }
}
