//! OMA benchmark: the paper's case (sec. 3.2) on SYNTHETIC data, 10 minutes,
//! 18 channels at 80 Hz, i = 20 block rows, orders 2..160 step 2.
//!
//! Prints the time of every stage, the CPU time, the peak memory (VmHWM), the
//! modes found with their errors against the generator's truth, the same for
//! a campaign with other modes, a 2-minute record and a record with a gap,
//! and a baseline measured in the same run: the straightforward thin QR
//! (faer) of the explicit 48000 x 720 block Hankel matrix.
//!
//! `SPANWATCH_OMA_EXPORT=DIR` also writes DIR/data.f64 (row-major f64 LE),
//! DIR/meta.json and DIR/spanwatch.json for benches/peers/run_peers.py.
//! `SPANWATCH_OMA_NO_BASELINE=1` skips the baseline (it needs ~300 MB).

#[path = "../daemon/oma/synthetic.rs"]
mod synthetic;

use spanwatch::oma::{
    mac_real, run_oma, select_modes, ssi_data_with_timings, Mode, OmaConfig, Record, SsiConfig,
};
use std::time::Instant;
use synthetic::SynthMode;

const FS: f64 = 80.0;

fn vm_hwm_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse().ok()))
        })
        .unwrap_or(0)
}

/// On-CPU time of this thread, seconds (the whole bench is one thread).
fn cpu_s() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .next()
                .and_then(|v| v.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |ns| ns * 1e-9)
}

fn layout() -> (Vec<String>, Vec<(f64, f64)>) {
    let l = spanwatch::campaign::reference_layout(9.7);
    (
        l.iter().map(|s| s.id.clone()).collect(),
        l.iter().map(|s| (s.x_m, s.y_m)).collect(),
    )
}

fn print_modes(label: &str, modes: &[Mode], truth: &[SynthMode]) -> bool {
    println!("  {label}: {} modes", modes.len());
    let mut ok = modes.len() == truth.len();
    for t in truth {
        let found: Vec<&Mode> = modes
            .iter()
            .filter(|m| (m.frequency_hz - t.frequency_hz).abs() < 0.05 * t.frequency_hz)
            .collect();
        if found.len() != 1 {
            ok = false;
        }
        for m in found {
            let df = 100.0 * (m.frequency_hz - t.frequency_hz) / t.frequency_hz;
            let dz = 100.0 * (m.damping_ratio - t.damping_ratio);
            let mac = mac_real(&t.shape, &m.shape.values());
            ok &= df.abs() <= 0.5 && dz.abs() <= 0.3 && mac >= 0.95;
            println!(
                "    true {:6.2} Hz {:4.2} % | found {:8.4} Hz (std {:.4}) {:5.3} % (std {:.3}) | err {:+.3} % {:+.3} pp MAC {:.4} poles {}",
                t.frequency_hz,
                100.0 * t.damping_ratio,
                m.frequency_hz,
                m.frequency_std_hz,
                100.0 * m.damping_ratio,
                100.0 * m.damping_std,
                df,
                dz,
                mac,
                m.n_poles
            );
        }
    }
    for m in modes {
        if !truth
            .iter()
            .any(|t| (m.frequency_hz - t.frequency_hz).abs() < 0.05 * t.frequency_hz)
        {
            println!(
                "    SPURIOUS {:.4} Hz {:.3} %",
                m.frequency_hz,
                100.0 * m.damping_ratio
            );
        }
    }
    println!(
        "    -> {}",
        if ok {
            "PASS (each mode once, 0.5 % / 0.3 pp / MAC 0.95)"
        } else {
            "FAIL"
        }
    );
    ok
}

struct Run {
    stages: [f64; 7],
    cpu: f64,
    modes: Vec<Mode>,
}

fn pipeline(data: &[f64], ids: &[String], cfg: &OmaConfig) -> Run {
    let c0 = cpu_s();
    let t0 = Instant::now();
    let rec = Record::from_interleaved(FS, ids.to_vec(), data).expect("record");
    let t_rec = t0.elapsed().as_secs_f64();
    let (mut diag, t) = ssi_data_with_timings(&rec, &cfg.ssi).expect("ssi");
    let t1 = Instant::now();
    diag.mark_stability(&cfg.stability);
    let t_stab = t1.elapsed().as_secs_f64();
    let t2 = Instant::now();
    let modes = select_modes(&diag, &cfg.stability, &cfg.selection);
    let t_sel = t2.elapsed().as_secs_f64();
    let cpu = cpu_s() - c0;
    Run {
        stages: [
            t_rec,
            t.correlations_s,
            t.factorization_s,
            t.svd_s,
            t.poles_s,
            t_stab,
            t_sel,
        ],
        cpu,
        modes,
    }
}

fn main() {
    let (ids, pos) = layout();
    let truth = synthetic::paper_modes(&pos, 9.7);
    let n = 10 * 60 * 80;
    let data = synthetic::ambient(&truth, FS, n, 0.08, 1);
    let cfg = OmaConfig {
        ssi: SsiConfig::paper(),
        ..Default::default()
    };
    println!(
        "oma bench: SYNTHETIC 10 min, {} channels, {n} samples at {FS} Hz, i = {}, orders {}..{} step {}",
        ids.len(),
        cfg.ssi.block_rows.expect("paper settings"),
        cfg.ssi.min_order,
        cfg.ssi.max_order.expect("paper settings"),
        cfg.ssi.order_step
    );

    let mut runs: Vec<Run> = (0..5).map(|_| pipeline(&data, &ids, &cfg)).collect();
    let hwm_spanwatch = vm_hwm_kib();
    runs.sort_by(|a, b| {
        a.stages
            .iter()
            .sum::<f64>()
            .total_cmp(&b.stages.iter().sum::<f64>())
    });
    let med = &runs[runs.len() / 2];
    let names = [
        "record (interleaved -> columns)",
        "Gram blocks (lagged correlations)",
        "Cholesky + R21 = G21 L11^-T",
        "SVD of R21 (360 x 360)",
        "A, C, eigen: all orders",
        "stability marks",
        "clustering + selection",
    ];
    println!("stage times, median of 5 runs (min):");
    for (k, name) in names.iter().enumerate() {
        println!(
            "  {name:36} {:8.2} ms ({:.2})",
            1e3 * med.stages[k],
            1e3 * runs[0].stages[k]
        );
    }
    let total = med.stages.iter().sum::<f64>();
    println!(
        "  {:36} {:8.2} ms wall, {:.2} ms CPU",
        "TOTAL SSI + selection",
        1e3 * total,
        1e3 * med.cpu
    );
    println!(
        "peak memory (VmHWM) after the spanwatch runs: {:.1} MiB",
        hwm_spanwatch as f64 / 1024.0
    );
    let pass_main = print_modes("paper modes, 10 min", &med.modes, &truth);

    let other = synthetic::other_modes(&pos, 9.7);
    let d2 = synthetic::ambient(&other, FS, n, 0.08, 2);
    let r2 = pipeline(&d2, &ids, &cfg);
    print_modes(
        "other modes (3.2/5.9/12.4 Hz), 10 min, same defaults",
        &r2.modes,
        &other,
    );

    let d3 = synthetic::ambient(&truth, FS, 2 * 60 * 80, 0.08, 3);
    let r3 = pipeline(&d3, &ids, &cfg);
    print_modes("paper modes, 2 min", &r3.modes, &truth);

    // A gap: two 5-minute segments of independent ambient response.
    let mut rec = Record::new(FS, ids.clone()).expect("record");
    rec.push_segment_interleaved(&synthetic::ambient(&truth, FS, n / 2, 0.08, 4))
        .expect("seg");
    rec.push_segment_interleaved(&synthetic::ambient(&truth, FS, n / 2, 0.08, 5))
        .expect("seg");
    let t = Instant::now();
    let r4 = run_oma(&rec, &cfg).expect("oma");
    println!(
        "  two segments analysed in {:.1} ms",
        1e3 * t.elapsed().as_secs_f64()
    );
    print_modes("paper modes, 2 x 5 min with a gap", &r4.modes, &truth);

    // Spread over independent records: 8 seeds of the paper case, defaults.
    let mut err: Vec<[Vec<f64>; 2]> = vec![[Vec::new(), Vec::new()]; truth.len()];
    let mut exact = 0;
    let seeds = 8;
    for seed in 100..100 + seeds {
        let d = synthetic::ambient(&truth, FS, n, 0.08, seed);
        let r = pipeline(&d, &ids, &cfg);
        if r.modes.len() == truth.len() {
            exact += 1;
        }
        for (k, t) in truth.iter().enumerate() {
            let near: Vec<&Mode> = r
                .modes
                .iter()
                .filter(|m| (m.frequency_hz - t.frequency_hz).abs() < 0.05 * t.frequency_hz)
                .collect();
            if near.len() == 1 {
                err[k][0].push(100.0 * (near[0].frequency_hz - t.frequency_hz) / t.frequency_hz);
                err[k][1].push(100.0 * (near[0].damping_ratio - t.damping_ratio));
            }
        }
    }
    println!(
        "  {seeds} independent 10-min records (seeds 100..{}): exactly 3 modes in {exact}/{seeds}",
        100 + seeds - 1
    );
    for (k, t) in truth.iter().enumerate() {
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
        let max = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        println!(
            "    {:6.2} Hz: found {}/{seeds}, freq err RMS {:.3} % max {:.3} %, damping err RMS {:.3} pp max {:.3} pp",
            t.frequency_hz,
            err[k][0].len(),
            rms(&err[k][0]),
            max(&err[k][0]),
            rms(&err[k][1]),
            max(&err[k][1])
        );
    }

    let mut spanwatch_json = serde_json::json!({
        "tool": "spanwatch",
        "wall_s": total,
        "cpu_s": med.cpu,
        "peak_rss_mib": hwm_spanwatch as f64 / 1024.0,
        "stages_s": names.iter().zip(med.stages).map(|(n, t)| (n.to_string(), t)).collect::<std::collections::BTreeMap<_, _>>(),
        "modes": med.modes,
        "pass": pass_main,
    });

    if std::env::var_os("SPANWATCH_OMA_NO_BASELINE").is_none() {
        let t0 = Instant::now();
        let ratio = baseline_qr(
            &data,
            ids.len(),
            cfg.ssi.block_rows.expect("paper settings"),
            &ids,
            &cfg,
        );
        println!(
            "baseline: explicit Hankel + faer thin QR {:.1} ms -> spanwatch SSI + selection is {:.1}x faster",
            1e3 * ratio,
            ratio / total
        );
        println!(
            "  (baseline stage incl. its checks {:.1} ms)",
            1e3 * t0.elapsed().as_secs_f64()
        );
        println!(
            "peak memory (VmHWM) after the baseline: {:.1} MiB",
            vm_hwm_kib() as f64 / 1024.0
        );
        spanwatch_json["baseline_qr_s"] = serde_json::json!(ratio);
    }

    if let Some(dir) = std::env::var_os("SPANWATCH_OMA_EXPORT") {
        let dir = std::path::PathBuf::from(dir);
        std::fs::create_dir_all(&dir).expect("export dir");
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(dir.join("data.f64"), bytes).expect("write data");
        let meta = serde_json::json!({
            "synthetic": true,
            "sample_rate_hz": FS,
            "n_samples": n,
            "channels": ids,
            "layout": "row-major interleaved float64 little-endian: data[k * n_channels + c]",
            "block_rows": cfg.ssi.block_rows,
            "max_order": cfg.ssi.max_order,
            "freq_max_hz": cfg.ssi.freq_max_hz,
            "truth": truth.iter().map(|t| serde_json::json!({
                "frequency_hz": t.frequency_hz, "damping_ratio": t.damping_ratio, "shape": t.shape
            })).collect::<Vec<_>>(),
        });
        std::fs::write(
            dir.join("meta.json"),
            serde_json::to_string_pretty(&meta).expect("json"),
        )
        .expect("write meta");
        std::fs::write(
            dir.join("spanwatch.json"),
            serde_json::to_string_pretty(&spanwatch_json).expect("json"),
        )
        .expect("write spanwatch.json");
        println!("exported to {}", dir.display());
    }
}

/// The straightforward route: build H^T (j x 2il) explicitly, thin QR, take
/// R21 and its SVD; checks that its singular values are the fast path's.
/// Returns the time of Hankel construction + QR, seconds.
fn baseline_qr(data: &[f64], l: usize, i: usize, ids: &[String], cfg: &OmaConfig) -> f64 {
    let n = data.len() / l;
    let j = n - 2 * i + 1;
    let mut mean = vec![0.0; l];
    for row in data.chunks_exact(l) {
        for (m, v) in mean.iter_mut().zip(row) {
            *m += v / n as f64;
        }
    }
    let t0 = Instant::now();
    let s = 1.0 / (j as f64).sqrt();
    let ht = faer::Mat::<f64>::from_fn(j, 2 * i * l, |k, col| {
        let (a, c) = (col / l, col % l);
        (data[(k + a) * l + c] - mean[c]) * s
    });
    let t_build = t0.elapsed().as_secs_f64();
    let qr = ht.qr();
    let r = qr.thin_R();
    let elapsed = t0.elapsed().as_secs_f64();
    println!(
        "  baseline: Hankel build {:.1} ms + thin QR {:.1} ms",
        1e3 * t_build,
        1e3 * (elapsed - t_build)
    );
    let r21 = r.transpose().submatrix(i * l, 0, i * l, i * l).to_owned();
    let sv = r21.singular_values().expect("svd");
    let rec = Record::from_interleaved(FS, ids.to_vec(), data).expect("record");
    let (diag, _) = ssi_data_with_timings(&rec, &cfg.ssi).expect("ssi");
    let worst = sv
        .iter()
        .zip(&diag.singular_values)
        .take(cfg.ssi.max_order.expect("paper settings"))
        .map(|(a, b)| ((a - b) / sv[0]).abs())
        .fold(0.0, f64::max);
    println!(
        "  QR oracle vs Gram/Cholesky: max |sv difference| / sv_1 over the first {} = {worst:.2e}",
        cfg.ssi.max_order.expect("paper settings")
    );
    elapsed
}
