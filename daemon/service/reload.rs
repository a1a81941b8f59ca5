//! Configuration reload (SIGHUP, `systemctl reload`): the file is read and
//! validated again; what can change while running takes effect at once,
//! without losing state or data; what cannot (it shapes state that would
//! have to be rebuilt: the stream's filters, the OMA window, the source) keeps
//! its running value and is named in a log line until the next restart. A
//! file that does not load changes nothing.
//!
//! | changes live | needs a restart |
//! | --- | --- |
//! | `[[alerts.hooks]]`, `[comfort]`, `[live]`, `[health]`, `[environment]`, `[baseline]` chart and training settings and `epoch` (a reset), `[http]`, `[walker]`, `[oma.ssi]`, `[oma.stability]`, `[oma.selection]`, `[recording]` rotation, flush, `rms_hz` and retention | `[bridge]`, `[sensors]`, `[processing]`, `[source]`, `[oma.window]`, `[oma.tracker]`, `recording.enabled`, `recording.dir`, `baseline.enabled`, `baseline.state_file`, `baseline.temperature_sensor`, `[history]` |

use crate::config::Config;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, RwLock};

/// The running configuration, swapped whole on a reload; readers take the
/// current `Arc` (cheap) and, where they cache what they derived from it,
/// compare [`ConfigCell::generation`].
pub struct ConfigCell {
    cur: RwLock<Arc<Config>>,
    generation: AtomicU64,
}

impl ConfigCell {
    pub fn new(cfg: Arc<Config>) -> ConfigCell {
        ConfigCell {
            cur: RwLock::new(cfg),
            generation: AtomicU64::new(0),
        }
    }

    pub fn get(&self) -> Arc<Config> {
        self.cur.read().unwrap_or_else(|e| e.into_inner()).clone()
    }

    pub fn generation(&self) -> u64 {
        self.generation.load(Ordering::Acquire)
    }

    pub fn set(&self, cfg: Arc<Config>) {
        *self.cur.write().unwrap_or_else(|e| e.into_inner()) = cfg;
        self.generation.fetch_add(1, Ordering::AcqRel);
    }
}

/// What a reload did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Merge {
    /// Sections whose new values took effect.
    pub applied: Vec<&'static str>,
    /// Sections that changed in the file but keep their running values.
    pub need_restart: Vec<&'static str>,
}

/// The configuration to run after a reload from `old` to the file's `new`,
/// and what changed.
pub fn merge(old: &Config, mut new: Config) -> (Config, Merge) {
    let mut m = Merge::default();
    macro_rules! fixed {
        ($name:literal, $($f:tt)+) => {
            if old.$($f)+ != new.$($f)+ {
                m.need_restart.push($name);
                new.$($f)+ = old.$($f)+.clone();
            }
        };
    }
    macro_rules! live {
        ($name:literal, $($f:tt)+) => {
            if old.$($f)+ != new.$($f)+ {
                m.applied.push($name);
            }
        };
    }
    fixed!("bridge", bridge);
    fixed!("sensors", sensors);
    fixed!("processing", processing);
    fixed!("source", source);
    fixed!("oma.window", oma.window);
    fixed!("oma.tracker", oma.tracker);
    fixed!("recording.enabled", recording.enabled);
    fixed!("recording.dir", recording.dir);
    fixed!("baseline.enabled", baseline.enabled);
    fixed!("baseline.state_file", baseline.state_file);
    fixed!("baseline.temperature_sensor", baseline.temperature_sensor);
    fixed!("history", history);
    fixed!("mqtt", mqtt);
    live!("alerts", alerts);
    live!("comfort", comfort);
    live!("live", live);
    live!("health", health);
    live!("environment", environment);
    live!("baseline", baseline);
    live!("http", http);
    live!("walker", walker);
    live!("oma.ssi", oma.ssi);
    live!("oma.stability", oma.stability);
    live!("oma.selection", oma.selection);
    live!("recording", recording);
    (new, m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn cfg() -> Config {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/frp-footbridge.toml");
        Config::load(&p).unwrap()
    }

    #[test]
    fn live_sections_apply_and_fixed_ones_keep_their_running_values() {
        let old = cfg();
        let mut new = old.clone();
        new.comfort.class_limits_mps2 = vec![0.4, 0.9, 2.0];
        new.live.exceed_margin = 0.5;
        new.recording.keep_gb = 5.0;
        new.processing.bandpass_high_hz = 12.0;
        new.recording.dir = "/elsewhere".into();
        let (run, m) = merge(&old, new);
        assert_eq!(m.applied, vec!["comfort", "live", "recording"]);
        assert_eq!(m.need_restart, vec!["processing", "recording.dir"]);
        assert_eq!(run.comfort.class_limits_mps2, vec![0.4, 0.9, 2.0]);
        assert_eq!(run.recording.keep_gb, 5.0);
        assert_eq!(run.processing, old.processing);
        assert_eq!(run.recording.dir, old.recording.dir);
        // Nothing changed: nothing to say.
        assert_eq!(merge(&old, old.clone()).1, Merge::default());
    }

    #[test]
    fn the_cell_counts_generations() {
        let c = ConfigCell::new(Arc::new(cfg()));
        assert_eq!(c.generation(), 0);
        let mut n = (*c.get()).clone();
        n.live.exceed_margin = 0.9;
        c.set(Arc::new(n));
        assert_eq!(c.generation(), 1);
        assert_eq!(c.get().live.exceed_margin, 0.9);
    }
}
