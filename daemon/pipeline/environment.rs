//! Environmental readings (`/environment`): the latest of each sensor, held
//! until the next, and the sensor that stops reporting, judged on data time
//! as a dead accelerometer is (a `environment_stale` fault when it has been
//! silent for `stale_s`, its recovery when it reports again).

use crate::campaign::EnvReading;
use std::collections::BTreeMap;

/// Most sensors tracked: the readings of more are counted, not kept (a
/// hostile recording cannot grow the map without bound).
pub const MAX_SENSORS: usize = 256;

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SensorState {
    /// The latest reading (it holds until the next).
    pub latest: EnvReading,
    pub readings: u64,
    pub min_temperature_c: f64,
    pub max_temperature_c: f64,
    /// Silent for longer than `stale_s` (as of the data time last seen).
    pub stale: bool,
}

/// A sensor's change of state: (sensor, stale now, data time).
pub type Change = (String, bool, u64);

#[derive(Debug, Clone)]
pub struct Environment {
    stale_ns: u64,
    sensors: BTreeMap<String, SensorState>,
    /// Readings of sensors beyond `MAX_SENSORS`.
    pub dropped: u64,
}

impl Environment {
    pub fn new(stale_s: f64) -> Environment {
        Environment {
            stale_ns: (stale_s * 1e9) as u64,
            sensors: BTreeMap::new(),
            dropped: 0,
        }
    }

    pub fn set_stale_s(&mut self, stale_s: f64) {
        self.stale_ns = (stale_s * 1e9) as u64;
    }

    /// Takes a (checked) reading; a stale sensor that reports again recovers.
    pub fn reading(&mut self, r: EnvReading, out: &mut Vec<Change>) {
        if let Some(s) = self.sensors.get_mut(&r.sensor) {
            if s.stale {
                s.stale = false;
                out.push((r.sensor.clone(), false, r.time_ns));
            }
            s.readings += 1;
            s.min_temperature_c = s.min_temperature_c.min(r.temperature_c);
            s.max_temperature_c = s.max_temperature_c.max(r.temperature_c);
            // Readings out of order keep the newest as the one that holds.
            if r.time_ns >= s.latest.time_ns {
                s.latest = r;
            }
            return;
        }
        if self.sensors.len() >= MAX_SENSORS {
            self.dropped += 1;
            return;
        }
        self.sensors.insert(
            r.sensor.clone(),
            SensorState {
                min_temperature_c: r.temperature_c,
                max_temperature_c: r.temperature_c,
                readings: 1,
                stale: false,
                latest: r,
            },
        );
    }

    /// Data time has reached `now_ns` (a block's end): sensors silent for
    /// longer than `stale_s` turn stale, once each.
    pub fn advance(&mut self, now_ns: u64, out: &mut Vec<Change>) {
        for (id, s) in &mut self.sensors {
            if !s.stale && now_ns.saturating_sub(s.latest.time_ns) > self.stale_ns {
                s.stale = true;
                out.push((id.clone(), true, now_ns));
            }
        }
    }

    pub fn sensors(&self) -> &BTreeMap<String, SensorState> {
        &self.sensors
    }

    /// The temperature that holds at the latest data time: the mean of the
    /// sensors that are not stale, `None` without any.
    pub fn temperature_c(&self) -> Option<f64> {
        let live: Vec<f64> = self
            .sensors
            .values()
            .filter(|s| !s.stale)
            .map(|s| s.latest.temperature_c)
            .collect();
        (!live.is_empty()).then(|| live.iter().sum::<f64>() / live.len() as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn r(sensor: &str, t_s: u64, temp: f64) -> EnvReading {
        EnvReading {
            time_ns: t_s * 1_000_000_000,
            sensor: sensor.into(),
            temperature_c: temp,
            humidity_pct: None,
            wind_mps: None,
        }
    }

    #[test]
    fn a_reading_holds_until_the_next_and_silence_turns_stale_once() {
        let mut e = Environment::new(60.0);
        let mut ch = Vec::new();
        e.reading(r("T01", 0, 5.0), &mut ch);
        e.reading(r("T02", 0, 7.0), &mut ch);
        e.advance(30_000_000_000, &mut ch);
        assert!(ch.is_empty());
        assert_eq!(e.temperature_c(), Some(6.0));
        e.reading(r("T01", 50, 9.0), &mut ch);
        e.advance(100_000_000_000, &mut ch);
        e.advance(101_000_000_000, &mut ch);
        // T02 silent since 0 s: stale at 100 s, once; T01 (50 s) is not.
        assert_eq!(ch, vec![("T02".to_string(), true, 100_000_000_000)]);
        assert_eq!(e.temperature_c(), Some(9.0));
        ch.clear();
        e.reading(r("T02", 120, 3.0), &mut ch);
        assert_eq!(ch, vec![("T02".to_string(), false, 120_000_000_000)]);
        let t2 = &e.sensors()["T02"];
        assert_eq!(
            (t2.readings, t2.min_temperature_c, t2.max_temperature_c),
            (2, 3.0, 7.0)
        );
        // An older reading arriving late does not replace the newer one.
        e.reading(r("T02", 110, -1.0), &mut ch);
        assert_eq!(e.sensors()["T02"].latest.temperature_c, 3.0);
        assert_eq!(e.sensors()["T02"].min_temperature_c, -1.0);
    }

    #[test]
    fn sensors_beyond_the_bound_are_counted_not_kept() {
        let mut e = Environment::new(60.0);
        let mut ch = Vec::new();
        for k in 0..MAX_SENSORS + 10 {
            e.reading(r(&format!("T{k}"), 0, 1.0), &mut ch);
        }
        assert_eq!(e.sensors().len(), MAX_SENSORS);
        assert_eq!(e.dropped, 10);
    }
}
