//! One 15 s crossing of the reference bridge (3 modes) by the identified MSDA
//! walker, at the 5120 Hz output rate and at the 256 Hz identification rate.
//! Baselines measured in the same run: the naive RK4 oracle on the same
//! system and rate, and one pass writing an output buffer of the same size.

use spanwatch::model::naive::predict_naive;
use spanwatch::model::{
    Direction, ModalModel, Path, Prediction, SensorPoint, SimConfig, Simulator, StepFrequency,
    WalkerModel,
};
use std::hint::black_box;
use std::time::Instant;

fn median_s(mut f: impl FnMut(), reps: usize) -> f64 {
    f();
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[reps / 2]
}

fn main() {
    let model = ModalModel::reference();
    let walker = WalkerModel::identified_msda();
    let step = StepFrequency::Constant { hz: 1.9 };
    // 15 s on the span, then off.
    let path = Path::Crossing {
        speed_mps: model.span_m / 15.0,
        lane_y_m: 0.0,
        direction: Direction::Forward,
    };
    let mid = [SensorPoint {
        x_m: model.span_m / 2.0,
        y_m: 0.0,
    }];
    let layout: Vec<SensorPoint> = spanwatch::campaign::reference_layout(model.span_m)
        .iter()
        .map(|s| SensorPoint {
            x_m: s.x_m,
            y_m: s.y_m,
        })
        .collect();
    let mut sim = Simulator::new();
    let mut out = Prediction::default();
    // (label, output rate, output samples per RK4 step, sensors, repeats)
    for (label, rate, dense, sensors, reps) in [
        (
            "5120 Hz, step 1/5120 s, 1 sensor  ",
            5120.0,
            1,
            &mid[..],
            21,
        ),
        (
            "5120 Hz, step 1/1280 s, 1 sensor  ",
            5120.0,
            4,
            &mid[..],
            41,
        ),
        (
            "5120 Hz, step 1/640 s,  1 sensor  ",
            5120.0,
            8,
            &mid[..],
            41,
        ),
        (
            "5120 Hz, step 1/1280 s, 18 sensors",
            5120.0,
            4,
            &layout[..],
            21,
        ),
        (
            "256 Hz,  step 1/256 s,  1 sensor  ",
            256.0,
            1,
            &mid[..],
            201,
        ),
    ] {
        let cfg = SimConfig {
            output_rate_hz: rate,
            substeps: 1,
            samples_per_step: dense,
            tail_s: 0.0,
        };
        let fast = median_s(
            || {
                sim.run(&model, &walker, &step, &path, sensors, &cfg, &mut out)
                    .unwrap();
                black_box(&out);
            },
            reps,
        );
        let n = out.accel[0].len();
        // The oracle always integrates at the output rate.
        let naive = median_s(
            || {
                black_box(predict_naive(&model, &walker, 1.9, &path, sensors, &cfg).unwrap());
            },
            5,
        );
        let mut buf = vec![vec![0.0f64; n]; sensors.len()];
        let write = median_s(
            || {
                for (c, b) in buf.iter_mut().enumerate() {
                    for (k, v) in b.iter_mut().enumerate() {
                        *v = (k + c) as f64;
                    }
                }
                black_box(&buf);
            },
            reps,
        );
        println!(
            "{label}: {n} samples, fast {:.3} ms ({:.1} ns/sample), naive RK4 {:.3} ms (fast/naive {:.3}), \
             write-output pass {:.4} ms (fast/write {:.1})",
            fast * 1e3,
            fast * 1e9 / n as f64,
            naive * 1e3,
            fast / naive,
            write * 1e3,
            fast / write
        );
    }
}
