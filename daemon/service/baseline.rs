//! Keeping the learned `modal_shift` baseline (`oma::baseline`) across
//! restarts: in the history database (`[history]`, the default), or in a
//! JSON file (`[baseline] state_file`) replaced atomically (write, fsync,
//! rename) so a crash leaves the old one or the new.
//!
//! A stored baseline is used only if it was learned with the same lag
//! candidates and the same `[baseline] epoch`; otherwise training starts
//! anew and the log says why.

use crate::config::BaselineSection;
use crate::history::{BaselineRow, Entry, HistoryTx};
use crate::oma::baseline::Baseline;

/// Analyses between saves while nothing else changes (the training's samples
/// make the state a few MB after a week, so not every minute).
pub const SAVE_EVERY: usize = 30;

/// Where the baseline lives.
pub enum Keeper {
    File(std::path::PathBuf),
    History(HistoryTx),
    Nowhere,
}

impl Keeper {
    pub fn new(cfg: &BaselineSection, history: Option<&HistoryTx>) -> Keeper {
        match (&cfg.state_file, history) {
            (Some(p), _) => Keeper::File(p.clone()),
            (None, Some(h)) => Keeper::History(h.clone()),
            (None, None) => Keeper::Nowhere,
        }
    }

    fn name(&self) -> String {
        match self {
            Keeper::File(p) => format!("baseline {}", p.display()),
            Keeper::History(_) => "baseline (history database)".into(),
            Keeper::Nowhere => "baseline".into(),
        }
    }

    /// The stored baseline, if it is one for these settings; otherwise a new
    /// one, and the log says why. `stored`: the history database's row, read
    /// when the database was opened.
    pub fn load(&self, cfg: &BaselineSection, stored: Option<BaselineRow>) -> Baseline {
        let fresh = Baseline::with_epoch(cfg.numerics(), cfg.epoch);
        let name = self.name();
        let text = match self {
            Keeper::Nowhere => return fresh,
            Keeper::History(_) => match stored {
                Some(r) => r.state,
                None => return fresh,
            },
            Keeper::File(path) => match std::fs::read_to_string(path) {
                Ok(t) => t,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => return fresh,
                Err(e) => {
                    log(format_args!("{name}: {e}; training anew"));
                    return fresh;
                }
            },
        };
        match serde_json::from_str::<Baseline>(&text) {
            Ok(b) if b.epoch() != cfg.epoch => {
                log(format_args!(
                    "{name}: of epoch {}, the configuration says {}: reset, training anew",
                    b.epoch(),
                    cfg.epoch
                ));
                fresh
            }
            Ok(b) if b.config().lag_candidates_s == fresh.config().lag_candidates_s => {
                let _ = super::log::events().write(
                    "baseline",
                    super::log::Level::Notice,
                    format_args!(
                        "{name}: loaded (training started at {} ns data time)",
                        b.training_started_ns().unwrap_or(0)
                    ),
                );
                let mut b = b;
                b.set_config(cfg.numerics());
                b
            }
            Ok(_) => {
                log(format_args!(
                    "{name}: made with other lag candidates; training anew"
                ));
                fresh
            }
            Err(e) => {
                log(format_args!("{name}: not readable ({e}); training anew"));
                fresh
            }
        }
    }

    /// Keeps the baseline; a failure is logged, never fatal (monitoring goes
    /// on with the baseline in memory). `t_ns`: data time of the save.
    pub fn save(&self, b: &Baseline, t_ns: u64) {
        match self {
            Keeper::Nowhere => {}
            Keeper::History(h) => {
                let Ok(state) = serde_json::to_string(b) else {
                    return;
                };
                if !h.send(Entry::Baseline(BaselineRow {
                    epoch: b.epoch(),
                    saved_ns: t_ns,
                    training_started_ns: b.training_started_ns(),
                    state,
                })) {
                    log(format_args!(
                        "{}: not saved: the history queue is full",
                        self.name()
                    ));
                }
            }
            Keeper::File(path) => {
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
                    log(format_args!("{}: not saved: {e}", self.name()));
                }
            }
        }
    }
}

/// Says that mode `key` finished training: its model, or why there is none.
pub fn trained(
    key: u64,
    model: Option<&crate::oma::baseline::ModeModel>,
    reason: Option<&str>,
    output_only: bool,
) {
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
                "mode {key}: no temperature baseline ({}): {}",
                reason.unwrap_or("training failed"),
                if output_only {
                    "output-only (PCA) compensation instead"
                } else {
                    "modal_shift stays on the absolute rule"
                }
            ),
        ),
    };
}

/// Says that the output-only fallback finished training.
pub fn output_only_trained(m: &crate::oma::pca::PcaModel) {
    let _ = super::log::events().write(
        "baseline",
        super::log::Level::Notice,
        format_args!(
            "output-only baseline (PCA of modes {:?}) trained on {} analyses: the environment's component carries {:.1} % of the variance, limits +-{} %; used for a mode without a temperature model",
            m.keys,
            m.training_points,
            m.explained * 100.0,
            m.limit_rel
                .iter()
                .map(|l| format!("{:.3}", l * 100.0))
                .collect::<Vec<_>>()
                .join("/")
        ),
    );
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
        let keeper = Keeper::new(&cfg, None);
        let b = trained(&cfg);
        let model = b.model(0).cloned().expect("trained after an hour");
        keeper.save(&b, 1);
        let back = keeper.load(&cfg, None);
        let m = back.model(0).expect("the trained model is back");
        assert_eq!(m.lag_index, model.lag_index);
        assert!((m.coefficients[1] - model.coefficients[1]).abs() < 1e-12);
        assert!(!back.training(0));
        // Other lag candidates: the learned model does not apply.
        let other = BaselineSection {
            lag_candidates_h: vec![0.0, 1.0],
            ..cfg.clone()
        };
        assert!(keeper.load(&other, None).training(0));
        // Another epoch: the operator reset it.
        let reset = BaselineSection {
            epoch: 1,
            ..cfg.clone()
        };
        let fresh = keeper.load(&reset, None);
        assert!(fresh.training(0));
        assert_eq!(fresh.epoch(), 1);
        // A truncated file: a fresh baseline, no panic.
        let text = std::fs::read(dir.join("baseline.json")).unwrap();
        std::fs::write(dir.join("baseline.json"), &text[..text.len() / 2]).unwrap();
        assert!(keeper.load(&cfg, None).training(0));
        // Nowhere to keep it: nothing read or written.
        let none = BaselineSection::default();
        let nowhere = Keeper::new(&none, None);
        nowhere.save(&b, 1);
        assert!(nowhere.load(&none, None).training(0));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn in_the_history_database_the_baseline_is_a_row_that_comes_back() {
        let cfg = BaselineSection {
            training_s: 3600.0,
            ..BaselineSection::default()
        };
        let (tx, rx) = crate::history::writer::channel(16);
        let keeper = Keeper::new(&cfg, Some(&tx));
        let b = trained(&cfg);
        keeper.save(&b, 42);
        let Ok(Entry::Baseline(row)) = rx.try_recv() else {
            panic!("no baseline row sent")
        };
        assert_eq!((row.epoch, row.saved_ns), (0, 42));
        let back = keeper.load(&cfg, Some(row.clone()));
        assert!(!back.training(0));
        let reset = BaselineSection { epoch: 7, ..cfg };
        assert!(keeper.load(&reset, Some(row)).training(0));
    }
}
