//! What a recording says about itself besides the samples: walking trials
//! (`/campaign/trial`), the sensor layout (`spanwatch.sensors`) and the campaign
//! description (`spanwatch.campaign`). Format v1, see `replay-format.md`.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One environmental reading, as `/environment` carries it
/// (docs/replay-format.md): it holds until the next of the same sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvReading {
    pub time_ns: u64,
    pub sensor: String,
    pub temperature_c: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub humidity_pct: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wind_mps: Option<f64>,
}

impl EnvReading {
    /// What a reading must be to be used: a named sensor, a temperature a
    /// bridge can have, humidity a percentage, wind a speed. A reading that
    /// fails is a bad message (reported, not used), never a stop.
    pub fn check(&self) -> Result<(), String> {
        if self.sensor.is_empty() || self.sensor.len() > 64 {
            return Err("sensor id empty or longer than 64 bytes".into());
        }
        if !(-80.0..=100.0).contains(&self.temperature_c) {
            return Err(format!(
                "temperature_c {} outside -80..100 degC",
                self.temperature_c
            ));
        }
        if let Some(h) = self.humidity_pct {
            if !(0.0..=100.0).contains(&h) {
                return Err(format!("humidity_pct {h} outside 0..100"));
            }
        }
        if let Some(w) = self.wind_mps {
            if !(0.0..=150.0).contains(&w) {
                return Err(format!("wind_mps {w} outside 0..150"));
            }
        }
        Ok(())
    }
}

/// One crossing of the span by a walker, as `/campaign/trial` carries it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    pub trial: String,
    pub subject: String,
    pub mass_kg: f64,
    pub step_hz: f64,
    pub speed_mps: f64,
    /// `+x` (from x = 0) or `-x` (from x = L).
    pub direction: String,
    pub lane_y_m: f64,
    pub enter_ns: u64,
    pub exit_ns: u64,
}

impl Trial {
    pub fn forward(&self) -> bool {
        self.direction != "-x"
    }

    /// A 70 kg walker at 1.9 Hz on the centre lane, on the span from
    /// `enter_s` to `exit_s` (s after the epoch): for tests.
    #[cfg(test)]
    pub fn example(enter_s: f64, exit_s: f64) -> Trial {
        Trial {
            trial: "S1-T1".into(),
            subject: "S1".into(),
            mass_kg: 70.0,
            step_hz: 1.9,
            speed_mps: 1.3,
            direction: "+x".into(),
            lane_y_m: 0.0,
            enter_ns: (enter_s * 1e9) as u64,
            exit_ns: (exit_s * 1e9) as u64,
        }
    }
}

/// Position and axis of one sensor. Unknown coordinates are NaN.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sensor {
    pub id: String,
    pub x_m: f64,
    pub y_m: f64,
    /// `z` = vertical up.
    pub axis: String,
}

impl Sensor {
    /// Parses the `x_m,y_m,axis` value of a `spanwatch.sensors` entry.
    pub fn parse(id: &str, value: &str) -> Option<Sensor> {
        let mut it = value.split(',');
        let x = it.next()?.trim().parse::<f64>().ok()?;
        let y = it.next()?.trim().parse::<f64>().ok()?;
        let axis = it.next()?.trim().to_string();
        if it.next().is_some() || axis.is_empty() {
            return None;
        }
        Some(Sensor {
            id: id.to_string(),
            x_m: x,
            y_m: y,
            axis,
        })
    }

    /// The `x_m,y_m,axis` value written to `spanwatch.sensors`.
    pub fn encode(&self) -> String {
        fn num(v: f64) -> String {
            if v.is_finite() {
                format!("{v}")
            } else {
                "nan".to_string()
            }
        }
        format!("{},{},{}", num(self.x_m), num(self.y_m), self.axis)
    }

    pub fn has_geometry(&self) -> bool {
        self.x_m.is_finite() && self.y_m.is_finite()
    }
}

/// The `spanwatch.campaign` metadata record.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CampaignInfo {
    pub format: String,
    pub bridge: String,
    pub description: String,
    pub synthetic: bool,
    /// Any further keys, kept so that a rewrite loses nothing.
    pub extra: BTreeMap<String, String>,
}

/// The reference bridge's layout: 6 sections at x/L = 1/8..6/8, three vertical
/// sensors each at y = -0.75, 0, +0.75 m, numbered section by section.
pub fn reference_layout(span_m: f64) -> Vec<Sensor> {
    let mut out = Vec::with_capacity(18);
    for s in 0..6 {
        for (j, y) in [-0.75, 0.0, 0.75].into_iter().enumerate() {
            out.push(Sensor {
                id: format!("A{:02}", s * 3 + j + 1),
                x_m: span_m * (s as f64 + 1.0) / 8.0,
                y_m: y,
                axis: "z".to_string(),
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensor_value_round_trips_and_accepts_nan() {
        let s = Sensor::parse("A11", "4.85,0,z").unwrap();
        assert_eq!(s.x_m, 4.85);
        assert_eq!(Sensor::parse("A11", &s.encode()).unwrap(), s);
        let n = Sensor::parse("B1", "nan,nan,z").unwrap();
        assert!(!n.has_geometry());
        assert_eq!(n.encode(), "nan,nan,z");
        assert!(Sensor::parse("B1", "1,2").is_none());
        assert!(Sensor::parse("B1", "1,x,z").is_none());
    }

    #[test]
    fn reference_layout_puts_a11_at_midspan_centre() {
        let l = reference_layout(9.7);
        assert_eq!(l.len(), 18);
        let a11 = &l[10];
        assert_eq!(a11.id, "A11");
        assert!((a11.x_m - 4.85).abs() < 1e-12 && a11.y_m == 0.0);
        assert_eq!(l[0].y_m, -0.75);
    }
}
