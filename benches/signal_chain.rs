//! Throughput of the comfort + OMA signal chain on the paper's array:
//! 10 min of 18 channels at 5120 Hz (sec. 3.2), fed in 256-sample blocks
//! through `SignalChain` (band-pass 1-10 Hz order 4, 1 s running RMS / peak /
//! MTVV at every sample, anti-alias + decimation by 64).
//!
//! Run: `cargo bench --bench signal_chain` (release profile). Prints
//! channel-samples per second, the ratio to real time, and the ratio to a
//! memory-bandwidth baseline (plain sum and copy of the same data) timed in
//! the same run.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use spanwatch::dsp::{
    butter, BandKind, ChainConfig, ChainOutput, Decimator, FilterBank, RunningRmsBank, SignalChain,
};
use std::f64::consts::PI;
use std::hint::black_box;
use std::time::Instant;

const FS: f64 = 5120.0;
const N_CH: usize = 18;
const SECONDS: f64 = 600.0;
const BLOCK: usize = 256;

/// Three modes (7.66, 10.96, 15.01 Hz, table 1) with channel-dependent
/// shapes, plus white sensor noise; seeded.
fn synth(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 2e-3).expect("valid sigma");
    let modes = [(7.66, 0.05), (10.96, 0.02), (15.01, 0.015)];
    let mut x = Vec::with_capacity(n * N_CH);
    for k in 0..n {
        let t = k as f64 / FS;
        let m: Vec<f64> = modes
            .iter()
            .map(|(f, a)| a * (2.0 * PI * f * t).sin())
            .collect();
        for c in 0..N_CH {
            let shape = [
                (c as f64 * 0.37).sin(),
                (c as f64 * 0.91).cos(),
                (c as f64 * 1.7).sin(),
            ];
            let v: f64 =
                m.iter().zip(shape).map(|(a, s)| a * s).sum::<f64>() + noise.sample(&mut rng);
            x.push(v as f32);
        }
    }
    x
}

fn report(name: &str, secs: f64, channel_samples: f64, baseline_s: f64) {
    println!(
        "{name:<34} {secs:8.3} s  {:8.1} M ch-samples/s  {:7.0}x real time  {:6.1}x baseline(sum)",
        channel_samples / secs / 1e6,
        SECONDS / secs,
        secs / baseline_s
    );
}

fn main() {
    let n = (SECONDS * FS) as usize;
    let t0 = Instant::now();
    let data = synth(n, 2024);
    let cs = (n * N_CH) as f64;
    println!(
        "data: {N_CH} ch x {n} samples ({SECONDS} s at {FS} Hz) = {:.1} M ch-samples, {:.0} MB f32, generated in {:.1} s",
        cs / 1e6,
        data.len() as f64 * 4.0 / 1e6,
        t0.elapsed().as_secs_f64()
    );

    // Baselines: one pass reading every sample, and a copy.
    let t = Instant::now();
    let mut s = 0.0f64;
    for blk in data.chunks(BLOCK * N_CH) {
        s += blk.iter().map(|v| *v as f64).sum::<f64>();
    }
    black_box(s);
    let base_sum = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mut copy = vec![0f32; BLOCK * N_CH];
    let mut acc = 0f32;
    for blk in data.chunks(BLOCK * N_CH) {
        copy[..blk.len()].copy_from_slice(blk);
        acc += black_box(&copy)[0];
    }
    black_box(acc);
    let base_copy = t.elapsed().as_secs_f64();
    report("baseline: sum (f32 -> f64)", base_sum, cs, base_sum);
    report("baseline: block copy", base_copy, cs, base_sum);

    // The full chain.
    let cfg = ChainConfig::new(N_CH);
    let mut chain = SignalChain::new(&cfg).expect("default chain");
    let mut out = ChainOutput::new();
    let (mut n_dec, mut n_ticks) = (0usize, 0usize);
    let t = Instant::now();
    for blk in data.chunks(BLOCK * N_CH) {
        chain.process(blk, &mut out).expect("whole rows");
        n_dec += out.n_decimated();
        n_ticks += out.n_rms_ticks();
    }
    let chain_s = t.elapsed().as_secs_f64();
    report(
        "SignalChain (bp4 + RMS/MTVV + dec64)",
        chain_s,
        cs,
        base_sum,
    );
    println!(
        "  -> {n_dec} decimated rows ({} s at {} Hz), {n_ticks} RMS ticks; MTVV ch0 {:.4} m/s^2 at {:.2} s, peak ch0 {:.4}",
        n_dec as f64 / chain.fs_out(),
        chain.fs_out(),
        chain.mtvv(0).map_or(0.0, |m| m.value()),
        chain.mtvv(0).and_then(|m| m.at_seconds(FS)).unwrap_or(f64::NAN),
        chain.peak(0).map_or(0.0, |p| p.value()),
    );

    // The parts, each alone over the same data, to see where time goes.
    let sos = butter(4, BandKind::BandPass(1.0, 10.0), FS).expect("band-pass");
    let mut bank = FilterBank::new(&sos, N_CH).expect("bank");
    let mut buf = vec![0f64; BLOCK * N_CH];
    let t = Instant::now();
    for blk in data.chunks(BLOCK * N_CH) {
        bank.process_into(blk, &mut buf[..blk.len()])
            .expect("shape");
    }
    black_box(&buf);
    report(
        "  part: band-pass bank (4 biquads)",
        t.elapsed().as_secs_f64(),
        cs,
        base_sum,
    );

    let mut rms = RunningRmsBank::new(N_CH, 1.0, FS).expect("rms");
    let t = Instant::now();
    for blk in data.chunks(BLOCK * N_CH) {
        rms.process(blk).expect("shape");
    }
    black_box(rms.rms(0));
    report(
        "  part: running RMS + peak + MTVV",
        t.elapsed().as_secs_f64(),
        cs,
        base_sum,
    );

    let mut dec = Decimator::new(FS, 64, N_CH).expect("decimator");
    let mut dout = Vec::with_capacity(8 * N_CH);
    let t = Instant::now();
    for blk in data.chunks(BLOCK * N_CH) {
        dout.clear();
        dec.process(blk, &mut dout).expect("shape");
    }
    black_box(&dout);
    report(
        "  part: decimator x64 (3 + 6/8 biquads)",
        t.elapsed().as_secs_f64(),
        cs,
        base_sum,
    );

    println!("target: >= 500x real time for the chain on one core");
}
