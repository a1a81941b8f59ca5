//! The raw samples' own scans for `spanwatch oma`, on a thread beside the
//! decimation: clipped runs (`oma::prep::ClipScan`) and channel health
//! (stuck and dead stretches, `pipeline::health`), handed the blocks the
//! pipeline processed in batches.

use crate::block::AccelBlock;
use crate::config::Config;
use crate::oma::prep::ClipScan;
use crate::pipeline::faults::Fault;
use crate::pipeline::health::{ChannelHealth, HealthKind};

use super::oma::CLIP_MIN_RUN;

/// A stretch a channel spent stuck or dead: from the fault's time less the
/// threshold that had to pass before it was raised (`stuck_s`, `dead_s`) to
/// its recovery, or to the end of the data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthEpisode {
    pub kind: HealthKind,
    pub first_ns: u64,
    pub end_ns: u64,
}

/// Raw blocks handed to the clip-scan thread at a time: one hand-over per
/// 16 blocks rather than per block.
const SCAN_BATCH: usize = 16;

/// Stuck and dead stretches per channel of `channels` from the health
/// faults in time order; clipping is left to [`ClipScan`], which keeps the
/// runs themselves.
pub(super) fn health_episodes(
    faults: &[Fault],
    channels: &[String],
    cfg: &crate::config::HealthConfig,
    end_ns: u64,
) -> Vec<Vec<HealthEpisode>> {
    let mut out = vec![Vec::new(); channels.len()];
    let mut open: Vec<(usize, HealthKind, u64)> = Vec::new();
    for f in faults {
        let (kind, channel, active, t_ns, threshold_s) = match f {
            Fault::ChannelStuck {
                t_ns,
                channel,
                active,
            } => (HealthKind::Stuck, channel, *active, *t_ns, cfg.stuck_s),
            Fault::ChannelDead {
                t_ns,
                channel,
                active,
            } => (HealthKind::Dead, channel, *active, *t_ns, cfg.dead_s),
            _ => continue,
        };
        let Some(c) = channels.iter().position(|x| x == channel) else {
            continue;
        };
        let at = open.iter().position(|&(oc, ok, _)| oc == c && ok == kind);
        match (active, at) {
            (true, None) => open.push((c, kind, t_ns.saturating_sub((threshold_s * 1e9) as u64))),
            (false, Some(k)) => {
                let (_, _, first_ns) = open.remove(k);
                out[c].push(HealthEpisode {
                    kind,
                    first_ns,
                    end_ns: t_ns,
                });
            }
            _ => {}
        }
    }
    for (c, kind, first_ns) in open {
        out[c].push(HealthEpisode {
            kind,
            first_ns,
            end_ns: end_ns.max(first_ns),
        });
    }
    out
}

/// [`ClipScan`] and channel health over the raw blocks, the clip runs broken
/// at every gap, and the raw rate.
#[derive(Default)]
pub(super) struct RawScanState {
    pub(super) scan: Option<ClipScan>,
    health: Option<ChannelHealth>,
    pub(super) health_faults: Vec<Fault>,
    pub(super) raw_rate: f64,
    pub(super) next_ns: Option<u64>,
}

impl RawScanState {
    fn new(cfg: &Config) -> RawScanState {
        RawScanState {
            health: cfg.health.enabled.then(|| ChannelHealth::new(&cfg.health)),
            ..RawScanState::default()
        }
    }

    fn push(&mut self, b: &AccelBlock) {
        if let Some(h) = self.health.as_mut() {
            h.push(b, &mut self.health_faults);
        }
        let l = b.n_channels();
        let dt_ns = (1e9 / b.sample_rate_hz).round() as u64;
        let s = self
            .scan
            .get_or_insert_with(|| ClipScan::new(l, CLIP_MIN_RUN));
        if s.n_channels() != l {
            s.reset(l);
        }
        if self
            .next_ns
            .is_some_and(|t| t.abs_diff(b.first_sample_ns) > dt_ns / 2)
        {
            s.break_runs(dt_ns);
        }
        self.raw_rate = b.sample_rate_hz;
        s.push(b.first_sample_ns, dt_ns, &b.data);
        self.next_ns = Some(
            b.first_sample_ns + (b.n_samples() as f64 * 1e9 / b.sample_rate_hz).round() as u64,
        );
    }
}

/// [`RawScanState`] on a scoped thread of its own, fed in batches; inline
/// when no thread can be had. The same result either way.
pub(super) struct RawScan<'scope> {
    batch: Vec<AccelBlock>,
    worker: Option<(
        std::sync::mpsc::SyncSender<Vec<AccelBlock>>,
        std::thread::ScopedJoinHandle<'scope, RawScanState>,
    )>,
    inline: RawScanState,
}

impl<'scope> RawScan<'scope> {
    pub(super) fn on_thread<'env>(
        scope: &'scope std::thread::Scope<'scope, 'env>,
        cfg: &Config,
    ) -> RawScan<'scope> {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<AccelBlock>>(4);
        let state = RawScanState::new(cfg);
        let inline = RawScanState::new(cfg);
        let worker = std::thread::Builder::new()
            .name("clip-scan".into())
            .spawn_scoped(scope, move || {
                let mut state = state;
                for batch in rx {
                    batch.iter().for_each(|b| state.push(b));
                }
                state
            })
            .ok();
        RawScan {
            batch: Vec::with_capacity(SCAN_BATCH),
            worker: worker.map(|w| (tx, w)),
            inline,
        }
    }

    pub(super) fn push(&mut self, b: AccelBlock) {
        let Some((tx, _)) = &self.worker else {
            self.inline.push(&b);
            return;
        };
        self.batch.push(b);
        if self.batch.len() >= SCAN_BATCH {
            let full = std::mem::replace(&mut self.batch, Vec::with_capacity(SCAN_BATCH));
            // A send fails only if the thread panicked; `finish` raises it.
            let _ = tx.send(full);
        }
    }

    /// The scans, once every block has been pushed.
    pub(super) fn finish(mut self) -> RawScanState {
        match self.worker.take() {
            None => self.inline,
            Some((tx, worker)) => {
                if !self.batch.is_empty() {
                    let _ = tx.send(std::mem::take(&mut self.batch));
                }
                drop(tx);
                worker
                    .join()
                    .unwrap_or_else(|p| std::panic::resume_unwind(p))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::HealthConfig;

    const S: u64 = 1_000_000_000;

    #[test]
    fn health_faults_become_stretches_from_their_onset() {
        let cfg = HealthConfig {
            stuck_s: 2.0,
            dead_s: 10.0,
            ..HealthConfig::default()
        };
        let channels: Vec<String> = ["A", "B", "C"].map(String::from).to_vec();
        let stuck = |channel: &str, active, t| Fault::ChannelStuck {
            t_ns: t * S,
            channel: channel.into(),
            active,
        };
        let dead = |channel: &str, active, t| Fault::ChannelDead {
            t_ns: t * S,
            channel: channel.into(),
            active,
        };
        let faults = vec![
            stuck("A", true, 5),
            Fault::ChannelClipped {
                t_ns: 6 * S,
                channel: "B".into(),
                active: true,
            },
            stuck("A", false, 9),
            dead("C", true, 30),
            stuck("Z", true, 31), // not a channel of the record
            stuck("A", true, 40),
        ];
        let e = health_episodes(&faults, &channels, &cfg, 100 * S);
        let ep = |kind, a: u64, b: u64| HealthEpisode {
            kind,
            first_ns: a * S,
            end_ns: b * S,
        };
        // Stuck is raised stuck_s after the last change, dead dead_s after
        // the channel went quiet; a state still on at the end runs to it.
        assert_eq!(
            e[0],
            vec![ep(HealthKind::Stuck, 3, 9), ep(HealthKind::Stuck, 38, 100)]
        );
        assert!(e[1].is_empty(), "clipping is the clip scan's: {:?}", e[1]);
        assert_eq!(e[2], vec![ep(HealthKind::Dead, 20, 100)]);
    }
}
