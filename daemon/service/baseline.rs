//! Keeping the learned `modal_shift` baseline (`oma::baseline`) across
//! restarts: a JSON file beside the daemon's other state, replaced
//! atomically (write, fsync, rename) so a crash leaves the old one or the new.

use crate::config::BaselineSection;
use crate::oma::baseline::Baseline;

/// Analyses between saves while nothing else changes (the training's samples
/// make the file a few MB after a week, so not every minute).
pub const SAVE_EVERY: usize = 30;

/// The baseline the state file holds, if it is one for these settings;
/// otherwise a new one, and the log says why.
pub fn load(cfg: &BaselineSection) -> Baseline {
    let fresh = Baseline::new(cfg.numerics());
    let Some(path) = &cfg.state_file else {
        return fresh;
    };
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return fresh,
        Err(e) => {
            log(format_args!(
                "baseline {}: {e}; training anew",
                path.display()
            ));
            return fresh;
        }
    };
    match serde_json::from_str::<Baseline>(&text) {
        Ok(b) if b.config().lag_candidates_s == fresh.config().lag_candidates_s => {
            let _ = super::log::events().write(
                "baseline",
                super::log::Level::Notice,
                format_args!(
                    "baseline {}: loaded (training started at {} ns data time)",
                    path.display(),
                    b.training_started_ns().unwrap_or(0)
                ),
            );
            let mut b = b;
            b.set_config(cfg.numerics());
            b
        }
        Ok(_) => {
            log(format_args!(
                "baseline {}: made with other lag candidates; training anew",
                path.display()
            ));
            fresh
        }
        Err(e) => {
            log(format_args!(
                "baseline {}: not readable ({e}); training anew",
                path.display()
            ));
            fresh
        }
    }
}

/// Writes the baseline; a failure is logged, never fatal (monitoring goes on
/// with the baseline in memory).
pub fn save(cfg: &BaselineSection, b: &Baseline) {
    let Some(path) = &cfg.state_file else { return };
    let result = (|| -> std::io::Result<()> {
        use std::io::Write;
        let text = serde_json::to_vec(b).map_err(std::io::Error::other)?;
        let tmp = path.with_extension("tmp");
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&text)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        log(format_args!("baseline {}: not saved: {e}", path.display()));
    }
}

/// Says that mode `key` finished training: its model, or why there is none.
pub fn trained(key: u64, model: Option<&crate::oma::baseline::ModeModel>, reason: Option<&str>) {
    let events = super::log::events();
    let _ = match model {
        Some(m) => events.write(
            "baseline",
            super::log::Level::Notice,
            format_args!(
                "mode {key}: baseline trained on {} analyses: {:+.3} %/degC, structure lag {:.1} h, residual scatter {:.3} %, limits +-{:.3} %{}",
                m.training_points,
                m.slope_rel_per_c * 100.0,
                m.lag_s / 3600.0,
                m.residual_sigma * 100.0,
                m.limit_rel * 100.0,
                if m.coefficients[2] != 0.0 { ", with a freezing term" } else { "" }
            ),
        ),
        None => events.write(
            "baseline",
            super::log::Level::Warning,
            format_args!(
                "mode {key}: no baseline ({}): modal_shift stays on the absolute rule",
                reason.unwrap_or("training failed")
            ),
        ),
    };
}

fn log(args: std::fmt::Arguments) {
    let _ = super::log::events().write("baseline", super::log::Level::Warning, args);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trained(cfg: &BaselineSection) -> Baseline {
        let mut b = Baseline::new(cfg.numerics());
        let min = 60_000_000_000u64;
        for m in 0..200u64 {
            let air = 10.0 + 5.0 * (m as f64 / 30.0).sin();
            b.temperature(m * min, air);
            b.assess(
                0,
                m * min,
                7.66 * (1.0 - 0.0025 * (air - 10.0)) + 1e-4 * ((m % 7) as f64 - 3.0),
            );
        }
        b
    }

    #[test]
    fn the_baseline_comes_back_after_a_restart_and_damage_means_training_anew() {
        let dir = std::env::temp_dir().join(format!("spanwatch-baseline-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = BaselineSection {
            training_s: 3600.0,
            state_file: Some(dir.join("baseline.json")),
            ..BaselineSection::default()
        };
        let b = trained(&cfg);
        let model = b.model(0).cloned().expect("trained after an hour");
        save(&cfg, &b);
        let back = load(&cfg);
        let m = back.model(0).expect("the trained model is back");
        assert_eq!(m.lag_index, model.lag_index);
        assert!((m.coefficients[1] - model.coefficients[1]).abs() < 1e-12);
        assert!(!back.training(0));
        // Other lag candidates: the learned model does not apply.
        let other = BaselineSection {
            lag_candidates_h: vec![0.0, 1.0],
            ..cfg.clone()
        };
        assert!(load(&other).training(0));
        // A truncated file: a fresh baseline, no panic.
        let text = std::fs::read(dir.join("baseline.json")).unwrap();
        std::fs::write(dir.join("baseline.json"), &text[..text.len() / 2]).unwrap();
        assert!(load(&cfg).training(0));
        // No file configured: nothing read or written.
        let none = BaselineSection::default();
        save(&none, &b);
        assert!(load(&none).training(0));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
