//! Identification benchmarks on a SYNTHETIC campaign like the paper's (6
//! subjects of table 2 x 3 crossings, 1.9 Hz, 1.3 m/s, MSDA walker with the
//! paper's identified parameters as the truth, noise 0.02 m/s^2 at 80 Hz).
//!
//! Sections (env `IDENTIFY_BENCH`, comma separated, default all):
//! - `step`: 1 s RMS curve error of the 80 Hz identification simulation
//!   against a 1/5120 s step, per RK4 substep count, and its cost;
//! - `eval`: one evaluation (one crossing simulation + curve) and one J2 of
//!   18 trials: time and evaluations per second;
//! - `optim`: GA vs DE at the paper's budget (20 x 100), 20 runs each:
//!   J2 reached, valid runs, parameter errors, evaluations;
//! - `full`: the full protocol (100 runs, GA, 18 trials, mean curve) on all
//!   cores, with a single-threaded baseline of 20 runs of the same protocol
//!   in the same process (per-run time ratio = parallel speed-up);
//! - `parametric`: sec. 5.3, 1000 samples per parameter.

use spanwatch::identify::{
    identify_msda, paper_like_campaign, parametric, rms_curve, CurveWindow, IdentifyConfig, Method,
    MsdaParams, Objective, OptimConfig, ParametricConfig, TrialEvaluator, PARAM_NAMES,
};
use spanwatch::model::{
    predict, Direction, ModalModel, Path, SensorPoint, SimConfig, StepFrequency,
};
use std::hint::black_box;
use std::time::Instant;

fn want(s: &str) -> bool {
    match std::env::var("IDENTIFY_BENCH") {
        Ok(v) => v.split(',').any(|x| x == s || x == "all"),
        Err(_) => true,
    }
}

fn main() {
    let model = ModalModel::prediction();
    let truth = MsdaParams::paper();
    let trials = paper_like_campaign(&model, &truth, 3, 0.02, 7).expect("campaign");
    println!("synthetic campaign: {} trials", trials.len());

    if want("step") {
        let walker = truth.walker(70.8, 70.8);
        let path = Path::Crossing {
            speed_mps: 1.3,
            lane_y_m: 0.0,
            direction: Direction::Forward,
        };
        let sensor = [SensorPoint {
            x_m: model.span_m / 2.0,
            y_m: 0.0,
        }];
        let step = StepFrequency::Constant { hz: 1.9 };
        let exit = model.span_m / 1.3;
        let w = CurveWindow::default();
        let curve_at = |sub: u32| {
            let cfg = SimConfig {
                output_rate_hz: 80.0,
                substeps: sub,
                samples_per_step: 1,
                tail_s: 1.1,
            };
            let p = predict(&model, &walker, &step, &path, &sensor, &cfg).unwrap();
            rms_curve(&p.accel[0], 80.0, 0.0, exit, &w).unwrap()
        };
        let reference = curve_at(64);
        let mtvv = reference.iter().copied().fold(0.0, f64::max);
        println!(
            "\n[step] 80 Hz output, RK4 substeps; error vs 1/5120 s step (MTVV {mtvv:.4} m/s^2)"
        );
        for sub in [1u32, 2, 3, 4, 6, 8] {
            let c = curve_at(sub);
            let max_err = c
                .iter()
                .zip(&reference)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            let reps = 200;
            let t0 = Instant::now();
            for _ in 0..reps {
                black_box(curve_at(sub));
            }
            let us = t0.elapsed().as_secs_f64() / reps as f64 * 1e6;
            println!(
                "  substeps {sub:2} (h = 1/{:4} s): max |curve error| {:.3} % of MTVV, {us:6.1} us per crossing (with allocation)",
                80 * sub,
                100.0 * max_err / mtvv
            );
        }
    }

    if want("eval") {
        let w = CurveWindow::default();
        let mut ev = TrialEvaluator::new(
            &trials[..1],
            &model,
            Objective::MeanCurve,
            &w,
            IdentifyConfig::default().substeps,
        )
        .unwrap();
        let x = truth.to_vec();
        let reps = 5000;
        black_box(ev.j2(&x));
        let t0 = Instant::now();
        for _ in 0..reps {
            black_box(ev.j2(&x));
        }
        let one = t0.elapsed().as_secs_f64() / reps as f64;
        let mut ev18 =
            TrialEvaluator::new(&trials, &model, Objective::MeanCurve, &w, ev_sub()).unwrap();
        let reps18 = 500;
        let t0 = Instant::now();
        for _ in 0..reps18 {
            black_box(ev18.j2(&x));
        }
        let all = t0.elapsed().as_secs_f64() / reps18 as f64;
        println!(
            "\n[eval] one crossing simulation + curve: {:.1} us ({:.0} crossings/s on one core); J2 of 18 trials: {:.1} us ({:.0} J2/s), ratio 18-trial / single = {:.1}",
            one * 1e6,
            1.0 / one,
            all * 1e6,
            1.0 / all,
            all / one
        );
        println!("  J2 at the truth: {:.3} %", ev18.j2(&x));
    }

    if want("optim") {
        println!("\n[optim] paper budget (population 20, 100 generations), 20 runs each, 18 trials, mean curve");
        for cfg in [OptimConfig::paper_ga(), OptimConfig::paper_de()] {
            let icfg = IdentifyConfig {
                optim: cfg.clone(),
                runs: 20,
                seed: 11,
                profile: spanwatch::identify::msda::ProfileConfig {
                    reopt_generations: 0,
                    ..IdentifyConfig::default().profile
                },
                ..IdentifyConfig::default()
            };
            let t0 = Instant::now();
            let r = identify_msda(&trials, &model, &icfg).unwrap();
            let dt = t0.elapsed().as_secs_f64();
            let mut j: Vec<f64> = r.run_j2_pct.clone();
            j.sort_by(f64::total_cmp);
            println!(
                "  {:?}: {:.1} s, {} evaluations, valid {}/{}, J2 best {:.3} median {:.3} worst {:.3}, J2(mean params) {:.3}",
                cfg.method,
                dt,
                r.evaluations,
                r.valid_runs,
                r.runs,
                j[0],
                j[j.len() / 2],
                j[j.len() - 1],
                r.mean_params_j2_pct
            );
            print_params(&r, &truth);
        }
    }

    if want("full") {
        let cfg = IdentifyConfig {
            seed: 2024,
            ..IdentifyConfig::default()
        };
        let base_cfg = IdentifyConfig {
            runs: 20,
            threads: 1,
            profile: spanwatch::identify::msda::ProfileConfig {
                reopt_generations: 0,
                ..cfg.profile.clone()
            },
            ..cfg.clone()
        };
        let t0 = Instant::now();
        let base = identify_msda(&trials, &model, &base_cfg).unwrap();
        let t_base = t0.elapsed().as_secs_f64();
        let no_profile = IdentifyConfig {
            profile: base_cfg.profile.clone(),
            ..cfg.clone()
        };
        let t0 = Instant::now();
        let r = identify_msda(&trials, &model, &no_profile).unwrap();
        let t_full = t0.elapsed().as_secs_f64();
        let t0 = Instant::now();
        let rp = identify_msda(&trials, &model, &cfg).unwrap();
        let t_prof = t0.elapsed().as_secs_f64();
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        println!(
            "\n[full] {:?}, 100 runs, 18 trials, mean curve (1 crossing per J2), {threads} threads: {t_full:.2} s ({} evaluations, {:.0} J2/s)",
            r.method,
            r.evaluations,
            r.evaluations as f64 / t_full
        );
        println!(
            "  baseline, 1 thread, 20 runs: {t_base:.2} s = {:.3} s/run; parallel {:.3} s/run; speed-up {:.2}",
            t_base / 20.0,
            t_full / 100.0,
            (t_base / 20.0) / (t_full / 100.0)
        );
        println!(
            "  with the identifiability profile (14 DE re-optimisations, 16 x 30): {t_prof:.2} s"
        );
        println!(
            "  valid runs {}/{}, best J2 {:.3} %, J2 of the mean parameters {:.3} %",
            rp.valid_runs, rp.runs, rp.best_j2_pct, rp.mean_params_j2_pct
        );
        print_params(&rp, &truth);
        assert_eq!(
            r.run_j2_pct[..20],
            base.run_j2_pct[..],
            "thread count changed results"
        );
        println!("  (runs 1-20 identical with 1 and {threads} threads)");
    }

    if want("parametric") {
        let t0 = Instant::now();
        let base = MsdaParams::paper();
        let r = parametric(&model, &base, &ParametricConfig::default()).unwrap();
        let dt = t0.elapsed().as_secs_f64();
        println!(
            "\n[parametric] 7 x 1000 crossings: {dt:.2} s; base MTVV {:.4} m/s^2",
            r.base_mtvv
        );
        for p in &r.parameters {
            let peak_lo = p.band_min.iter().copied().fold(0.0, f64::max);
            let peak_hi = p.band_max.iter().copied().fold(0.0, f64::max);
            println!(
                "  {:7} MTVV std {:.4} (CV {:5.2} %), spearman {:+.3}, band of the curve maximum {:.3}..{:.3}",
                p.name,
                p.mtvv_std,
                100.0 * p.mtvv_cv,
                p.spearman,
                peak_lo,
                peak_hi
            );
        }
        println!("  ranking: {:?}", r.ranking);
        let body_only = parametric(
            &model,
            &base,
            &ParametricConfig {
                mass_sampling: spanwatch::identify::parametric::MassSampling::BodyOnly,
                ..ParametricConfig::default()
            },
        )
        .unwrap();
        println!(
            "  body-only mass reading: m_h MTVV CV {:.2} %, ranking {:?}",
            100.0 * body_only.parameters[0].mtvv_cv,
            body_only.ranking
        );
    }
    let _ = Method::Ga;
}

fn ev_sub() -> u32 {
    IdentifyConfig::default().substeps
}

fn print_params(r: &spanwatch::identify::IdentifyReport, truth: &MsdaParams) {
    let t = truth.to_vec();
    for (s, tv) in r.summary.iter().zip(&t) {
        println!(
            "    {:7} truth {:8.4} mean {:8.4} (err {:+6.1} % of box) std {:.4} [{:.4}, {:.4}] rel.spread {:.3} dJ2 {:.3} {:?}",
            s.name,
            tv,
            s.mean,
            100.0 * (s.mean - tv) / s.box_width,
            s.std,
            s.min,
            s.max,
            s.rel_spread,
            s.delta_j2,
            s.verdict
        );
    }
    let _ = PARAM_NAMES;
}
