//! Generation time and size of the bundled synthetic campaigns (release).
//! Baseline in the same run: one 15 s MSDA crossing, 3 modes, 18 sensors,
//! at 5120 Hz through `model::predict`.
use spanwatch::model::{
    predict, Direction, ModalModel, Path, SensorPoint, SimConfig, StepFrequency, WalkerModel,
};
use spanwatch::synth::{ensure_generated, regenerate, truth_path, Truth};
use std::time::Instant;

fn main() {
    let sensors: Vec<SensorPoint> = spanwatch::campaign::reference_layout(9.7)
        .iter()
        .map(|s| SensorPoint {
            x_m: s.x_m,
            y_m: s.y_m,
        })
        .collect();
    let t = Instant::now();
    let reps = 20;
    for _ in 0..reps {
        let p = predict(
            &ModalModel::reference(),
            &WalkerModel::identified_msda(),
            &StepFrequency::Constant { hz: 1.9 },
            &Path::Crossing {
                speed_mps: 0.647,
                lane_y_m: 0.0,
                direction: Direction::Forward,
            },
            &sensors,
            &SimConfig {
                tail_s: 0.0,
                ..SimConfig::default()
            },
        )
        .unwrap();
        std::hint::black_box(p);
    }
    let base = t.elapsed().as_secs_f64() / reps as f64;
    println!(
        "baseline: one 15 s crossing, 18 sensors, 5120 Hz: {:.2} ms",
        base * 1e3
    );
    let dir = std::env::temp_dir().join(format!("spanwatch-synth-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for name in ["walking-1.9hz", "ambient-10min"] {
        let src = format!("{}/replay-data/{name}.recipe.toml", "/work/main");
        let rp = dir.join(format!("{name}.recipe.toml"));
        std::fs::copy(&src, &rp).unwrap();
        let t = Instant::now();
        let out = ensure_generated(&rp).unwrap();
        let dt = t.elapsed().as_secs_f64();
        let size = std::fs::metadata(&out).unwrap().len();
        let tsize = std::fs::metadata(truth_path(&out)).unwrap().len();
        let t2 = Instant::now();
        ensure_generated(&rp).unwrap();
        let fresh = t2.elapsed().as_secs_f64();
        println!(
            "{name}: generated in {dt:.2} s ({:.0} x baseline), {:.1} MB, truth {:.1} kB; fresh check {:.1} ms",
            dt / base,
            size as f64 / 1e6,
            tsize as f64 / 1e3,
            fresh * 1e3
        );
    }
    // Determinism of a full-size campaign in the release build.
    let rp = dir.join("walking-1.9hz.recipe.toml");
    let out = dir.join("walking-1.9hz.mcap");
    let h1 = crc32fast::hash(&std::fs::read(&out).unwrap());
    let t: Truth = serde_json::from_slice(&std::fs::read(truth_path(&out)).unwrap()).unwrap();
    regenerate(&rp).unwrap();
    let h2 = crc32fast::hash(&std::fs::read(&out).unwrap());
    println!(
        "walking regenerated: crc32 {h1:08x} then {h2:08x} (identical: {})",
        h1 == h2
    );
    println!(
        "walking truth: {} crossings, {:.1} s, {} blocks",
        t.crossings.len(),
        t.duration_s,
        t.n_blocks
    );
    for c in &t.crossings {
        println!(
            "  {:6} {:>2} {:.2} Hz (mean {:.3}) {:.3} m/s  peak {:.3} m/s^2",
            c.trial.trial,
            c.trial.direction,
            c.trial.step_hz,
            c.step_hz_mean,
            c.trial.speed_mps,
            c.peak_comfort_mps2
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
