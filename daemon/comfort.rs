//! Comfort classes for vertical deck acceleration, and the hysteresis that
//! keeps a signal hovering at a limit from flapping between classes.
//!
//! Classes follow HIVOSS / Setra: CL1 (maximum comfort) below the first
//! limit, ..., the last class above the last limit. The limits are the site's
//! (configuration); the defaults are 0.5 / 1.0 / 2.5 m/s^2 vertical.

use serde::Serialize;
use std::fmt;

/// A comfort class, 1 = best. Displayed as `CL1`, `CL2`, ...
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(into = "String")]
pub struct ComfortClass(pub u8);

impl fmt::Display for ComfortClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "CL{}", self.0)
    }
}

impl From<ComfortClass> for String {
    fn from(c: ComfortClass) -> String {
        c.to_string()
    }
}

/// Which figure of a crossing decides its class.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CrossingMetric {
    Mtvv,
    Peak,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ComfortLimits {
    /// Upper bounds of CL1..CL(n), strictly increasing (m/s^2).
    pub class_limits: Vec<f64>,
    pub en1990_limit: f64,
    /// A class is left downwards only below `limit * (1 - hysteresis)`...
    pub hysteresis: f64,
    /// ...held for this long (s).
    pub hold_s: f64,
    pub crossing_metric: CrossingMetric,
}

impl Default for ComfortLimits {
    fn default() -> Self {
        ComfortLimits {
            class_limits: vec![0.5, 1.0, 2.5],
            en1990_limit: 0.7,
            hysteresis: 0.1,
            hold_s: 2.0,
            crossing_metric: CrossingMetric::Mtvv,
        }
    }
}

impl ComfortLimits {
    pub fn from_config(c: &crate::config::ComfortConfig) -> ComfortLimits {
        ComfortLimits {
            class_limits: c.class_limits_mps2.clone(),
            en1990_limit: c.en1990_limit_mps2,
            hysteresis: c.hysteresis,
            hold_s: c.hold_s,
            crossing_metric: if c.crossing_metric == "peak" {
                CrossingMetric::Peak
            } else {
                CrossingMetric::Mtvv
            },
        }
    }

    /// The class of a value without memory. A value exactly at a limit
    /// belongs to the class above ("< 0.5" is CL1).
    pub fn classify(&self, value: f64) -> ComfortClass {
        let above = self.class_limits.iter().filter(|&&l| value >= l).count();
        ComfortClass(1 + above as u8)
    }

    /// Lower bound of a class (0 for CL1).
    fn lower_bound(&self, class: ComfortClass) -> f64 {
        match class.0 {
            0 | 1 => 0.0,
            k => self.class_limits[k as usize - 2],
        }
    }

    pub fn assess_crossing(&self, peak: f64, mtvv: f64) -> CrossingComfort {
        let decisive = match self.crossing_metric {
            CrossingMetric::Mtvv => mtvv,
            CrossingMetric::Peak => peak,
        };
        CrossingComfort {
            peak_mps2: peak,
            mtvv_mps2: mtvv,
            class: self.classify(decisive),
            en1990_exceeded: decisive > self.en1990_limit,
        }
    }
}

/// The verdict on one crossing (or any finished stretch of signal).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CrossingComfort {
    pub peak_mps2: f64,
    pub mtvv_mps2: f64,
    pub class: ComfortClass,
    pub en1990_exceeded: bool,
}

/// A change of comfort class, as the tracker reports it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassChange {
    pub from: ComfortClass,
    pub to: ComfortClass,
    /// Time of the sample that completed the change (s, caller's clock).
    pub t_s: f64,
    pub value_mps2: f64,
}

/// Live class of one channel from its running RMS. Up at once (a limit is
/// crossed), down only after the value has stayed below the lower limit of
/// the current class by the hysteresis margin for `hold_s`.
#[derive(Debug, Clone)]
pub struct ComfortTracker {
    limits: ComfortLimits,
    current: ComfortClass,
    below_since: Option<f64>,
}

impl ComfortTracker {
    pub fn new(limits: ComfortLimits) -> ComfortTracker {
        ComfortTracker {
            limits,
            current: ComfortClass(1),
            below_since: None,
        }
    }

    pub fn class(&self) -> ComfortClass {
        self.current
    }

    /// Feeds one value at time `t_s`; returns the change, if any.
    pub fn update(&mut self, t_s: f64, value: f64) -> Option<ClassChange> {
        if !value.is_finite() {
            return None;
        }
        let plain = self.limits.classify(value);
        if plain > self.current {
            self.below_since = None;
            return Some(self.change(plain, t_s, value));
        }
        let leave_below = self.limits.lower_bound(self.current) * (1.0 - self.limits.hysteresis);
        if value >= leave_below {
            self.below_since = None;
            return None;
        }
        let since = *self.below_since.get_or_insert(t_s);
        if t_s - since >= self.limits.hold_s {
            self.below_since = None;
            return Some(self.change(plain, t_s, value));
        }
        None
    }

    /// Forgets the state (after a gap nothing is carried across).
    /// New limits (a configuration reload): the current class stays until
    /// the next value is judged against them.
    pub fn set_limits(&mut self, limits: ComfortLimits) {
        self.limits = limits;
    }

    pub fn reset(&mut self) {
        self.current = ComfortClass(1);
        self.below_since = None;
    }

    fn change(&mut self, to: ComfortClass, t_s: f64, value: f64) -> ClassChange {
        let from = self.current;
        self.current = to;
        ClassChange {
            from,
            to,
            t_s,
            value_mps2: value,
        }
    }
}

/// Data time spent in each comfort class, per UTC day and channel: the
/// per-day time-in-class statistics. Each running-RMS step counts in the
/// class it ended in, on the day it ended.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ClassDays {
    /// (day since 1970-01-01 UTC, channel) -> seconds in CL1..CL4 (a
    /// fifth class and above counts as CL4).
    pub seconds: std::collections::BTreeMap<(i64, String), [f64; 4]>,
}

const DAY_NS: u64 = 86_400_000_000_000;

impl ClassDays {
    pub fn add(&mut self, end_ns: u64, step_s: f64, channel: &str, class: ComfortClass) {
        let day = (end_ns / DAY_NS) as i64;
        let k = usize::from(class.0.clamp(1, 4) - 1);
        match self.seconds.get_mut(&(day, channel.to_string())) {
            Some(v) => v[k] += step_s,
            None => {
                let mut v = [0.0; 4];
                v[k] = step_s;
                self.seconds.insert((day, channel.to_string()), v);
            }
        }
    }

    /// Adds another's totals (a later stream, a restart's history).
    pub fn merge(&mut self, other: &ClassDays) {
        for (k, v) in &other.seconds {
            let e = self.seconds.entry(k.clone()).or_insert([0.0; 4]);
            for (a, b) in e.iter_mut().zip(v) {
                *a += b;
            }
        }
    }

    pub fn is_empty(&self) -> bool {
        self.seconds.is_empty()
    }

    /// One row per day and channel, days in order.
    pub fn rows(&self) -> Vec<ClassDayRow> {
        self.seconds
            .iter()
            .map(|((day, ch), v)| ClassDayRow {
                day: day_name(*day),
                channel: ch.clone(),
                seconds: *v,
            })
            .collect()
    }
}

/// `YYYY-MM-DD` of a day since 1970-01-01 (UTC).
pub fn day_name(day: i64) -> String {
    let (y, m, d) = crate::utc::civil_from_days(day);
    format!("{y:04}-{m:02}-{d:02}")
}

/// A day's time in each class for one channel.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassDayRow {
    /// UTC date, `YYYY-MM-DD`.
    pub day: String,
    pub channel: String,
    /// Seconds in CL1, CL2, CL3, CL4.
    pub seconds: [f64; 4],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_follow_hivoss_limits() {
        let l = ComfortLimits::default();
        assert_eq!(l.classify(0.0), ComfortClass(1));
        assert_eq!(l.classify(0.499), ComfortClass(1));
        assert_eq!(l.classify(0.5), ComfortClass(2));
        assert_eq!(l.classify(1.3), ComfortClass(3));
        assert_eq!(l.classify(2.6), ComfortClass(4));
        assert_eq!(ComfortClass(3).to_string(), "CL3");
    }

    #[test]
    fn crossing_verdict_uses_the_configured_metric() {
        let mut l = ComfortLimits::default();
        let c = l.assess_crossing(1.30, 0.62);
        assert_eq!(c.class, ComfortClass(2));
        assert!(!c.en1990_exceeded);
        l.crossing_metric = CrossingMetric::Peak;
        let c = l.assess_crossing(1.30, 0.62);
        assert_eq!(c.class, ComfortClass(3));
        assert!(c.en1990_exceeded);
    }

    #[test]
    fn hovering_at_a_limit_does_not_flap() {
        let mut t = ComfortTracker::new(ComfortLimits::default());
        let mut changes = Vec::new();
        // 0.5 +- 0.02 m/s^2 wobble at 10 Hz for 60 s: one change up, none back.
        for k in 0..600 {
            let t_s = k as f64 * 0.1;
            let v = 0.5 + 0.02 * (k as f64 * 0.7).sin();
            changes.extend(t.update(t_s, v));
        }
        assert_eq!(changes.len(), 1, "{changes:?}");
        assert_eq!(changes[0].to, ComfortClass(2));
        assert_eq!(t.class(), ComfortClass(2));
    }

    #[test]
    fn leaves_a_class_only_after_hold_time_below_margin() {
        let mut t = ComfortTracker::new(ComfortLimits::default());
        assert!(t.update(0.0, 0.8).is_some());
        // 0.46 is below 0.5 but above 0.45 (10 % margin): stays CL2 forever.
        for k in 1..100 {
            assert!(t.update(k as f64 * 0.1, 0.46).is_none());
        }
        // 0.3 for 1.9 s: not yet; at 2.0 s: down to CL1.
        let start = 10.0;
        for k in 0..20 {
            assert!(t.update(start + k as f64 * 0.1, 0.3).is_none(), "k={k}");
        }
        let c = t.update(start + 2.0, 0.3).expect("down after hold");
        assert_eq!((c.from, c.to), (ComfortClass(2), ComfortClass(1)));
        // An excursion back above the margin restarts the hold.
        assert!(t.update(20.0, 0.9).is_some());
        assert!(t.update(20.5, 0.2).is_none());
        assert!(t.update(21.0, 0.47).is_none());
        assert!(t.update(22.6, 0.2).is_none());
        assert!(t.update(24.6, 0.2).is_some());
    }

    #[test]
    fn jumps_several_classes_at_once_and_ignores_nan() {
        let mut t = ComfortTracker::new(ComfortLimits::default());
        assert!(t.update(0.0, f64::NAN).is_none());
        let c = t.update(0.1, 3.0).unwrap();
        assert_eq!((c.from, c.to), (ComfortClass(1), ComfortClass(4)));
        t.reset();
        assert_eq!(t.class(), ComfortClass(1));
    }
}
