//! `[oma]`: SSI-data settings, stability criteria, mode selection, the
//! daemon's sliding window and mode tracking. The types belong to the pure
//! `oma` module; their ranges are checked here.

use super::check::{bad, count, positive_up_to, within, Check};
use crate::oma::{
    OmaConfig, SelectionConfig, SsiConfig, StabilityCriteria, TrackerConfig, WindowConfig,
};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct OmaSection {
    #[serde(default)]
    pub ssi: SsiConfig,
    #[serde(default)]
    pub stability: StabilityCriteria,
    #[serde(default)]
    pub selection: SelectionConfig,
    #[serde(default)]
    pub window: WindowConfig,
    #[serde(default)]
    pub tracker: TrackerConfig,
}

/// Largest block-row count accepted when configured: the Gram matrices grow
/// with (block_rows x channels)^2 (derived block rows keep block_rows x
/// channels within `oma::AUTO_MAX_ROWS`).
pub const MAX_BLOCK_ROWS: u64 = 200;
/// Longest OMA window: 3 h at 80 Hz of 18 channels is 124 MB of rows.
pub const MAX_WINDOW_S: f64 = 3.0 * 3600.0;

impl OmaSection {
    pub fn analysis(&self) -> OmaConfig {
        OmaConfig {
            ssi: self.ssi.clone(),
            stability: self.stability.clone(),
            selection: self.selection.clone(),
        }
    }

    pub(super) fn check(&self) -> Check {
        let s = &self.ssi;
        // Left out, block rows and max order are derived from the recording
        // (channels, rate, band, length: `oma::SsiConfig::resolve`).
        if let Some(i) = s.block_rows {
            count("oma.ssi.block_rows", i as u64, 2, MAX_BLOCK_ROWS)?;
        }
        count("oma.ssi.order_step", s.order_step as u64, 1, 100)?;
        count("oma.ssi.min_order", s.min_order as u64, 1, 2000)?;
        if let Some(n) = s.max_order {
            count("oma.ssi.max_order", n as u64, s.min_order as u64, 2000)?;
        }
        within("oma.ssi.freq_min_hz", s.freq_min_hz, 0.0, 10_000.0, " Hz")?;
        within("oma.ssi.freq_max_hz", s.freq_max_hz, 0.0, 10_000.0, " Hz")?;
        if s.freq_max_hz <= s.freq_min_hz {
            return bad(
                "oma.ssi.freq_max_hz",
                format!(
                    "must be above freq_min_hz ({} Hz), got {}",
                    s.freq_min_hz, s.freq_max_hz
                ),
            );
        }
        if let Some(r) = &s.reference_channels {
            let mut seen = std::collections::BTreeSet::new();
            if r.is_empty() || r.iter().any(|c| !seen.insert(*c)) {
                return bad(
                    "oma.ssi.reference_channels",
                    format!("must be distinct channel indices, at least one, got {r:?}"),
                );
            }
        }
        let st = &self.stability;
        positive_up_to("oma.stability.frequency_rel", st.frequency_rel, 0.5, "")?;
        positive_up_to("oma.stability.damping_rel", st.damping_rel, 10.0, "")?;
        within("oma.stability.mac_min", st.mac_min, 0.0, 1.0, "")?;
        within("oma.stability.damping_min", st.damping_min, 0.0, 0.99, "")?;
        within("oma.stability.damping_max", st.damping_max, 0.0, 1.0, "")?;
        if st.damping_max <= st.damping_min {
            return bad(
                "oma.stability.damping_max",
                format!(
                    "must be above damping_min ({}), got {}",
                    st.damping_min, st.damping_max
                ),
            );
        }
        let se = &self.selection;
        if let Some(c) = se.cutoff {
            positive_up_to("oma.selection.cutoff", c, 2.0, "")?;
        }
        positive_up_to(
            "oma.selection.min_orders_fraction",
            se.min_orders_fraction,
            1.0,
            "",
        )?;
        let w = &self.window;
        positive_up_to("oma.window.length_s", w.length_s, MAX_WINDOW_S, " s")?;
        within(
            "oma.window.min_length_s",
            w.min_length_s,
            1.0,
            w.length_s,
            " s (length_s)",
        )?;
        within(
            "oma.window.update_interval_s",
            w.update_interval_s,
            1.0,
            MAX_WINDOW_S,
            " s",
        )?;
        let t = &self.tracker;
        positive_up_to("oma.tracker.frequency_rel", t.frequency_rel, 0.5, "")?;
        within("oma.tracker.mac_min", t.mac_min, 0.0, 1.0, "")?;
        count(
            "oma.tracker.max_history",
            t.max_history as u64,
            1,
            1_000_000,
        )
    }
}
