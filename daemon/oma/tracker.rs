//! Tracking of each mode over successive analyses: a new mode continues the
//! track whose latest frequency and shape it matches best (relative frequency
//! difference + (1 - MAC), both within limits); unmatched modes open tracks.

use super::{mac_real, Mode, Shape};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// Largest relative frequency change between two analyses (default 5 %:
    /// temperature and mass changes of a footbridge stay well within it).
    pub frequency_rel: f64,
    /// Smallest MAC with the track's latest shape.
    pub mac_min: f64,
    /// Points kept per track (oldest dropped first).
    pub max_history: usize,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            frequency_rel: 0.05,
            mac_min: 0.8,
            max_history: 10_000,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackPoint {
    pub time_ns: u64,
    pub frequency_hz: f64,
    pub damping_ratio: f64,
    pub frequency_std_hz: f64,
    pub damping_std: f64,
    pub mac_to_previous: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Track {
    pub id: u64,
    /// Latest shape, the reference for the next match.
    pub shape: Shape,
    pub history: VecDeque<TrackPoint>,
}

impl Track {
    pub fn latest(&self) -> Option<&TrackPoint> {
        self.history.back()
    }
}

#[derive(Debug, Clone, Default)]
pub struct ModeTracker {
    cfg: TrackerConfig,
    tracks: Vec<Track>,
    next_id: u64,
}

/// MAC over the channels two shapes have in common.
fn shape_mac(a: &Shape, b: &Shape) -> f64 {
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for (c, v) in &a.0 {
        if let Some(w) = b.get(c) {
            x.push(*v);
            y.push(w);
        }
    }
    mac_real(&x, &y)
}

impl ModeTracker {
    pub fn new(cfg: TrackerConfig) -> ModeTracker {
        ModeTracker {
            cfg,
            tracks: Vec::new(),
            next_id: 0,
        }
    }

    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Assigns each of `modes` to a track (setting `track_id` and
    /// `mac_to_previous`) and appends a point to that track's time series.
    pub fn update(&mut self, time_ns: u64, modes: &mut [Mode]) {
        let mut pairs = Vec::new();
        for (m, mode) in modes.iter().enumerate() {
            for (t, tr) in self.tracks.iter().enumerate() {
                let Some(last) = tr.latest() else { continue };
                let df = (mode.frequency_hz - last.frequency_hz).abs() / last.frequency_hz;
                let mac = shape_mac(&mode.shape, &tr.shape);
                if df <= self.cfg.frequency_rel && mac >= self.cfg.mac_min {
                    pairs.push((df + (1.0 - mac), m, t, mac));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut mode_track = vec![None; modes.len()];
        let mut track_used = vec![false; self.tracks.len()];
        for (_, m, t, mac) in pairs {
            if mode_track[m].is_none() && !track_used[t] {
                mode_track[m] = Some((t, mac));
                track_used[t] = true;
            }
        }
        for (m, mode) in modes.iter_mut().enumerate() {
            let (t, mac) = match mode_track[m] {
                Some((t, mac)) => (t, Some(mac)),
                None => {
                    self.tracks.push(Track {
                        id: self.next_id,
                        shape: mode.shape.clone(),
                        history: VecDeque::new(),
                    });
                    self.next_id += 1;
                    (self.tracks.len() - 1, None)
                }
            };
            let tr = &mut self.tracks[t];
            mode.track_id = Some(tr.id);
            mode.mac_to_previous = mac;
            tr.shape = mode.shape.clone();
            tr.history.push_back(TrackPoint {
                time_ns,
                frequency_hz: mode.frequency_hz,
                damping_ratio: mode.damping_ratio,
                frequency_std_hz: mode.frequency_std_hz,
                damping_std: mode.damping_std,
                mac_to_previous: mac,
            });
            while tr.history.len() > self.cfg.max_history.max(1) {
                tr.history.pop_front();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mode(f: f64, shape: &[f64]) -> Mode {
        Mode {
            frequency_hz: f,
            damping_ratio: 0.01,
            mac_to_previous: None,
            shape: Shape(
                shape
                    .iter()
                    .enumerate()
                    .map(|(c, v)| (format!("c{c}"), *v))
                    .collect(),
            ),
            frequency_std_hz: 0.0,
            damping_std: 0.0,
            n_poles: 10,
            mpc: 1.0,
            track_id: None,
            reliability: None,
        }
    }

    #[test]
    fn modes_keep_their_tracks_through_drift_and_order_changes() {
        let mut tr = ModeTracker::new(TrackerConfig {
            max_history: 3,
            ..Default::default()
        });
        let bend = [1.0, 1.0, 1.0];
        let tors = [1.0, 0.0, -1.0];
        let mut a = vec![mode(7.66, &bend), mode(10.96, &tors)];
        tr.update(0, &mut a);
        assert_eq!((a[0].track_id, a[1].track_id), (Some(0), Some(1)));
        assert_eq!(a[0].mac_to_previous, None);
        // Listed in another order, drifted by 1 %, a new mode appears.
        let mut b = vec![
            mode(11.07, &tors),
            mode(7.58, &bend),
            mode(15.0, &[1.0, -1.0, 1.0]),
        ];
        tr.update(60, &mut b);
        assert_eq!(b[0].track_id, Some(1));
        assert_eq!(b[1].track_id, Some(0));
        assert_eq!(b[2].track_id, Some(2));
        assert!((b[1].mac_to_previous.unwrap() - 1.0).abs() < 1e-12);
        // Same frequency, orthogonal shape: not the same mode.
        let mut c = vec![mode(7.6, &tors)];
        tr.update(120, &mut c);
        assert_eq!(c[0].track_id, Some(3));
        for _ in 0..5 {
            tr.update(180, &mut [mode(7.66, &bend)]);
        }
        assert_eq!(tr.tracks()[0].history.len(), 3);
        assert_eq!(tr.tracks()[0].latest().unwrap().time_ns, 180);
    }
}
