//! Hand-made recordings for the integration tests (synthetic: sines and
//! silence with known amplitudes, so every expected figure has a closed form).
#![allow(dead_code)]

pub mod daemon;
pub mod foreign;
pub mod mcap_chunks;

use spanwatch::block::AccelBlock;
use spanwatch::campaign::{reference_layout, CampaignInfo, Trial};
use spanwatch::record::writer::{Writer, WriterOptions};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Arc;

pub const FS: f64 = 5120.0;
pub const T0_NS: u64 = 1_767_225_600_000_000_000; // 2026-01-01T00:00:00Z

/// A signal per channel as a function of time (s from the start).
pub type Signal = dyn Fn(usize, f64) -> f64;

pub struct Recipe<'a> {
    pub seconds: f64,
    pub signal: &'a Signal,
    pub trials: Vec<Trial>,
    /// Blocks whose index is listed are not written (seq jumps).
    pub drop_blocks: Vec<u64>,
    /// (channel, from_s, to_s): NaN samples.
    pub nan_runs: Vec<(usize, f64, f64)>,
}

pub fn trial(name: &str, enter_s: f64, exit_s: f64) -> Trial {
    Trial {
        trial: name.into(),
        subject: name.split('-').next().unwrap_or(name).into(),
        mass_kg: 70.8,
        step_hz: 1.9,
        speed_mps: 1.3,
        direction: "+x".into(),
        lane_y_m: 0.0,
        enter_ns: T0_NS + (enter_s * 1e9) as u64,
        exit_ns: T0_NS + (exit_s * 1e9) as u64,
    }
}

/// Sensor faults and odd blocks on top of a recipe (times in s from the start).
#[derive(Default)]
pub struct Damage {
    /// (channel, from_s, to_s): the channel repeats its value at from_s.
    pub stuck: Vec<(usize, f64, f64)>,
    /// (channel, from_s, to_s, level): the signal is clamped to +-level.
    pub clipped: Vec<(usize, f64, f64, f64)>,
    /// (channel, from_s, to_s): the channel reads a 0.01 m/s^2 offset with
    /// 1e-7 of dither, as an unpowered sensor does.
    pub dead: Vec<(usize, f64, f64)>,
    /// (block index, rate): that block declares another sample rate.
    pub odd_rate: Vec<(u64, f64)>,
}

impl Damage {
    fn apply(&self, c: usize, t: f64, k: usize, v: f64, frozen: &mut [Option<f64>]) -> f64 {
        let mut v = v;
        for &(ch, a, b, level) in &self.clipped {
            if ch == c && t >= a && t < b {
                v = v.clamp(-level, level);
            }
        }
        for &(ch, a, b) in &self.dead {
            if ch == c && t >= a && t < b {
                v = 0.01 + 1e-7 * ((k * 7919 % 13) as f64 / 6.0 - 1.0);
            }
        }
        for (i, &(ch, a, b)) in self.stuck.iter().enumerate() {
            if ch == c && t >= a && t < b {
                v = *frozen[i].get_or_insert(v);
            }
        }
        v
    }
}

pub fn write(path: &Path, r: &Recipe) {
    write_with(path, r, &Damage::default());
}

pub fn write_with(path: &Path, r: &Recipe, damage: &Damage) {
    let sensors = reference_layout(9.7);
    let channels: Arc<[String]> = sensors
        .iter()
        .map(|s| s.id.clone())
        .collect::<Vec<_>>()
        .into();
    let info = CampaignInfo {
        format: "1".into(),
        bridge: "test".into(),
        description: "synthetic: hand-made integration-test recording".into(),
        synthetic: true,
        extra: Default::default(),
    };
    let mut w = Writer::create(path, &info, &sensors, &WriterOptions::default()).unwrap();
    let n = channels.len();
    let rows = 256usize;
    let blocks = (r.seconds * FS / rows as f64).round() as u64;
    let mut trials = r.trials.clone();
    trials.sort_by_key(|t| t.enter_ns);
    let mut next_trial = 0;
    let mut frozen = vec![None; damage.stuck.len()];
    for k in 0..blocks {
        let first_ns = T0_NS + (k as f64 * rows as f64 * 1e9 / FS).round() as u64;
        while next_trial < trials.len() && trials[next_trial].enter_ns <= first_ns {
            w.write_trial(&trials[next_trial]).unwrap();
            next_trial += 1;
        }
        if r.drop_blocks.contains(&k) {
            continue;
        }
        let mut data = Vec::with_capacity(rows * n);
        for i in 0..rows {
            let sample = k as usize * rows + i;
            let t = sample as f64 / FS;
            for c in 0..n {
                let nan = r
                    .nan_runs
                    .iter()
                    .any(|&(ch, a, b)| ch == c && t >= a && t < b);
                data.push(if nan {
                    f32::NAN
                } else {
                    damage.apply(c, t, sample, (r.signal)(c, t), &mut frozen) as f32
                });
            }
        }
        w.write_block(&AccelBlock {
            first_sample_ns: first_ns,
            seq: k,
            sample_rate_hz: damage
                .odd_rate
                .iter()
                .find(|(b, _)| *b == k)
                .map_or(FS, |(_, r)| *r),
            channels: channels.clone(),
            data,
        })
        .unwrap();
    }
    w.finish().unwrap();
}

pub fn sine(amp: f64, f: f64, t: f64) -> f64 {
    amp * (2.0 * PI * f * t).sin()
}

pub fn spanwatch(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_spanwatch"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run spanwatch")
}

pub fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "stdout is not JSON ({e}): {}\nstderr: {}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

pub fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("spanwatch-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}
