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

pub fn write(path: &Path, r: &Recipe) {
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
            let t = (k as usize * rows + i) as f64 / FS;
            for c in 0..n {
                let nan = r
                    .nan_runs
                    .iter()
                    .any(|&(ch, a, b)| ch == c && t >= a && t < b);
                data.push(if nan {
                    f32::NAN
                } else {
                    (r.signal)(c, t) as f32
                });
            }
        }
        w.write_block(&AccelBlock {
            first_sample_ns: first_ns,
            seq: k,
            sample_rate_hz: FS,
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
