//! A configuration fitted to a recording it was not written for: another
//! bridge's channel ids, another channel count. Pure: the caller reads the
//! recording's sensors and prints the note.
//!
//! When the recording's channels are not all in the configured layout, the
//! recording's own layout is used (`sensors.layout = "recording"`), and the
//! configured SSI block rows and highest order, sized for the configured
//! channel count, are left to be derived (`oma::SsiConfig::resolve`). The
//! comfort channel is the one asked for, else the configured one when the
//! recording has it, else chosen: the vertical channel nearest the middle of
//! the instrumented length (where the first bending mode is largest), the
//! first vertical channel when positions are unknown, the first channel.

use super::Config;
use crate::campaign::Sensor;

/// What fitting changed, for the one-line note.
#[derive(Debug, Clone, PartialEq)]
pub struct Fitted {
    pub config: Config,
    /// `None` when the configuration fitted the recording as it was.
    pub note: Option<String>,
}

/// The channel asked for is not in the recording.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("channel {asked:?} is not in the recording (its channels: {})", .channels.join(", "))]
pub struct UnknownChannel {
    pub asked: String,
    pub channels: Vec<String>,
}

impl Config {
    /// This configuration for a recording with `sensors` (in channel order;
    /// positions NaN when the recording does not give them), with the comfort
    /// channel `channel` when asked. An empty `sensors` (nothing readable:
    /// the processing reports why) leaves the configuration as it is.
    pub fn fit_to(
        &self,
        sensors: &[Sensor],
        channel: Option<&str>,
    ) -> Result<Fitted, UnknownChannel> {
        let mut config = self.clone();
        if sensors.is_empty() {
            return Ok(Fitted { config, note: None });
        }
        let ids: Vec<String> = sensors.iter().map(|s| s.id.clone()).collect();
        if let Some(c) = channel {
            if !ids.iter().any(|i| i == c) {
                return Err(UnknownChannel {
                    asked: c.to_string(),
                    channels: ids,
                });
            }
        }
        let mut said: Vec<String> = Vec::new();
        if let Some(layout) = self.sensor_layout() {
            let foreign: Vec<&str> = ids
                .iter()
                .filter(|i| !layout.iter().any(|s| &s.id == *i))
                .map(String::as_str)
                .collect();
            if !foreign.is_empty() {
                config.sensors.layout = "recording".into();
                said.push(format!(
                    "{} channel(s) {} not in the configured layout ({}, {} sensors): the recording's layout used",
                    ids.len(),
                    abbreviate(&ids),
                    self.sensors.layout,
                    layout.len()
                ));
                let ssi = &mut config.oma.ssi;
                if ssi.block_rows.is_some() || ssi.max_order.is_some() {
                    ssi.block_rows = None;
                    ssi.max_order = None;
                    said.push("SSI block rows and highest order derived".into());
                }
            }
        }
        if config.oma.ssi.block_rows.is_some() {
            let (i, n) = (config.oma.ssi.block_rows, config.oma.ssi.max_order);
            let (ssi, derived) = config.oma.ssi.sized_for(ids.len());
            if derived {
                config.oma.ssi = ssi;
                said.push(format!(
                    "SSI block rows and highest order derived (i = {}, orders to {} need more than {} channel(s))",
                    i.unwrap_or(0),
                    n.unwrap_or(0),
                    ids.len()
                ));
            }
        }
        match channel {
            Some(c) => {
                if c != self.sensors.comfort_channel {
                    said.push(format!("comfort channel {c} (asked for)"));
                }
                config.sensors.comfort_channel = c.to_string();
            }
            None if ids.contains(&self.sensors.comfort_channel) => {}
            None => {
                let (chosen, why) = choose_comfort_channel(sensors);
                said.push(format!("comfort channel {chosen} ({why}; --channel ID)"));
                config.sensors.comfort_channel = chosen;
            }
        }
        let note = (!said.is_empty()).then(|| said.join("; "));
        Ok(Fitted { config, note })
    }
}

/// The comfort channel of a recording whose configured one is missing, and
/// why it was chosen. `sensors` is not empty.
fn choose_comfort_channel(sensors: &[Sensor]) -> (String, &'static str) {
    let vertical: Vec<&Sensor> = sensors.iter().filter(|s| s.axis == "z").collect();
    let placed: Vec<&Sensor> = vertical
        .iter()
        .copied()
        .filter(|s| s.x_m.is_finite())
        .collect();
    if let (Some(lo), Some(hi)) = (
        placed.iter().map(|s| s.x_m).reduce(f64::min),
        placed.iter().map(|s| s.x_m).reduce(f64::max),
    ) {
        let mid = 0.5 * (lo + hi);
        // Nearest the middle, then nearest the centre line; the first on ties.
        let key = |s: &Sensor| {
            (
                (s.x_m - mid).abs(),
                if s.y_m.is_finite() {
                    s.y_m.abs()
                } else {
                    f64::MAX
                },
            )
        };
        let best = placed
            .iter()
            .copied()
            .reduce(|a, b| if key(b) < key(a) { b } else { a })
            .expect("placed is not empty");
        return (best.id.clone(), "vertical, nearest mid-length");
    }
    match vertical.first() {
        Some(s) => (s.id.clone(), "first vertical"),
        None => (sensors[0].id.clone(), "first channel"),
    }
}

/// `A, B, C` or `A, B, ..., Z` for long lists.
fn abbreviate(ids: &[String]) -> String {
    if ids.len() <= 4 {
        ids.join(", ")
    } else {
        format!("{}, {}, ..., {}", ids[0], ids[1], ids[ids.len() - 1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sensor(id: &str, x: f64, y: f64, axis: &str) -> Sensor {
        Sensor {
            id: id.into(),
            x_m: x,
            y_m: y,
            axis: axis.into(),
        }
    }

    fn reference() -> Config {
        Config::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/config/frp-footbridge.toml"
        )))
        .unwrap()
    }

    #[test]
    fn the_reference_recording_is_left_as_configured() {
        let cfg = reference();
        let layout = cfg.sensor_layout().unwrap();
        let f = cfg.fit_to(&layout, None).unwrap();
        assert_eq!(f.note, None);
        assert_eq!(f.config, cfg);
        // A subset of the configured sensors is still the configured layout.
        // The reference's i = 20, orders to 160 need 9 channels: 6 derive them.
        let f = cfg.fit_to(&layout[..6], None).unwrap();
        assert_eq!(f.config.oma.ssi.block_rows, None);
        assert!(f.note.unwrap().contains("need more than 6 channel(s)"));
        assert_eq!(
            cfg.fit_to(&layout[..9], Some("A05"))
                .unwrap()
                .config
                .oma
                .ssi
                .block_rows,
            Some(20)
        );
        // Sections 2-4 (A04..A12) without A11: A08, mid-section, centre line.
        let some: Vec<Sensor> = layout[3..12]
            .iter()
            .filter(|s| s.id != "A11")
            .cloned()
            .collect();
        let f = cfg.fit_to(&some, None).unwrap();
        assert_eq!(f.config.sensors.layout, "reference");
        assert!(f.note.unwrap().contains("comfort channel A08"));
    }

    #[test]
    fn another_bridge_gets_its_own_layout_derived_ssi_and_a_chosen_channel() {
        let mut cfg = reference();
        cfg.oma.ssi.block_rows = Some(20);
        cfg.oma.ssi.max_order = Some(160);
        let rec = [
            sensor("C1", 7.2, 1.2, "z"),
            sensor("C2", 14.9, -1.2, "z"),
            sensor("L1", 12.0, 0.0, "y"),
            sensor("C3", 19.2, 0.4, "z"),
        ];
        let f = cfg.fit_to(&rec, None).unwrap();
        assert_eq!(f.config.sensors.layout, "recording");
        assert_eq!(f.config.oma.ssi.block_rows, None);
        assert_eq!(f.config.oma.ssi.max_order, None);
        // Middle of 7.2..19.2 is 13.2: C2 (1.7 m off) beats C1 and C3; the
        // lateral L1 is not a candidate.
        assert_eq!(f.config.sensors.comfort_channel, "C2");
        let note = f.note.unwrap();
        assert!(note.contains("the recording's layout used"), "{note}");
        assert!(note.contains("--channel"), "{note}");
        // Asked for, and refused when absent.
        let f = cfg.fit_to(&rec, Some("C3")).unwrap();
        assert_eq!(f.config.sensors.comfort_channel, "C3");
        let e = cfg.fit_to(&rec, Some("A11")).unwrap_err();
        assert_eq!(e.channels, vec!["C1", "C2", "L1", "C3"]);
        assert!(e.to_string().contains("\"A11\""), "{e}");
    }

    #[test]
    fn without_positions_the_first_vertical_channel_is_chosen() {
        let cfg = reference();
        let rec = [
            sensor("X", f64::NAN, f64::NAN, "x"),
            sensor("T1", f64::NAN, f64::NAN, "z"),
        ];
        let f = cfg.fit_to(&rec, None).unwrap();
        assert_eq!(f.config.sensors.comfort_channel, "T1");
        let rec = [sensor("X", f64::NAN, f64::NAN, "x")];
        assert_eq!(
            cfg.fit_to(&rec, None)
                .unwrap()
                .config
                .sensors
                .comfort_channel,
            "X"
        );
        // Nothing readable: unchanged, whatever was asked.
        assert_eq!(cfg.fit_to(&[], Some("T1")).unwrap().config, cfg);
    }
}
