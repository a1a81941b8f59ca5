//! FE model updating benchmarks (issue 14 item 5) on the reference deck and
//! the paper's targets (table 1 frequencies, the configured shapes at the 18
//! sensors, 12.8 mm).
//!
//! Sections (env `UPDATE_BENCH`, comma separated, default all):
//! - `solve`: one analysis of the model used for updating (K and M
//!   assembled, 6 modes by shift-invert Lanczos, the static sag, the modes
//!   matched by MAC): median of 40;
//! - `sensitivity`: the 1000-sample Latin-hypercube run on one thread and on
//!   two (the results compared: identical);
//! - `update`: the full updating, 4 GA runs x 20 x 100 (7680 evaluations),
//!   the paper's seven and the connection, on one thread and on two.

use spanwatch::config::Config;
use spanwatch::fe::{FeModel, FeParams};
use spanwatch::identify::optim::OptimConfig;
use spanwatch::updating::{
    run_sensitivity, run_update, Evaluator, SensitivityConfig, UParam, UpdateConfig, Weights,
};
use std::hint::black_box;
use std::time::Instant;

fn want(s: &str) -> bool {
    match std::env::var("UPDATE_BENCH") {
        Ok(v) => v.split(',').any(|x| x == s || x == "all"),
        Err(_) => true,
    }
}

fn main() {
    let cfg = Config::load(std::path::Path::new("config/frp-footbridge.toml")).expect("config");
    let model = FeModel::reference();
    let targets = spanwatch::cli::update::reference_targets(&cfg, &model).expect("targets");
    let ev = Evaluator::new(model, targets);
    println!(
        "reference deck: {} equations, {} FE modes per analysis, {} sensors",
        ev.model.n_equations(),
        ev.n_modes,
        ev.targets.points.len()
    );

    if want("solve") {
        let mut ws = ev.model.workspace();
        let p = FeParams::nominal();
        let mut t = Vec::new();
        for _ in 0..40 {
            let t0 = Instant::now();
            black_box(ev.evaluate(&p, 1.0, &mut ws).expect("solve"));
            t.push(t0.elapsed().as_secs_f64());
        }
        t.sort_by(f64::total_cmp);
        println!(
            "solve: median {:.2} ms (min {:.2}, max {:.2}) per analysis",
            t[t.len() / 2] * 1e3,
            t[0] * 1e3,
            t[t.len() - 1] * 1e3
        );
    }

    if want("sensitivity") {
        let mut out = Vec::new();
        for threads in [1, 2] {
            let c = SensitivityConfig {
                samples: 1000,
                seed: 1,
                threshold: 0.2,
                threads,
                progress: Default::default(),
            };
            let t0 = Instant::now();
            let r = run_sensitivity(&ev, &c);
            let dt = t0.elapsed().as_secs_f64();
            println!(
                "sensitivity: 1000 samples on {threads} thread(s): {dt:.2} s ({:.2} ms per sample)",
                dt * 1e3 / r.values.len() as f64
            );
            out.push(serde_json::to_string(&r).unwrap());
        }
        println!(
            "sensitivity: same result on 1 and 2 threads: {}",
            out[0] == out[1]
        );
    }

    if want("update") {
        let mut params: Vec<UParam> = spanwatch::fe::ParamId::PAPER_UPDATED
            .iter()
            .map(|&p| UParam::Table(p))
            .collect();
        params.push(UParam::ClampSlip);
        let mut out = Vec::new();
        for threads in [1, 2] {
            let c = UpdateConfig {
                parameters: params.clone(),
                weights: Weights::PAPER,
                optim: OptimConfig::paper_ga(),
                runs: 4,
                seed: 1,
                threads,
                progress: Default::default(),
            };
            let t0 = Instant::now();
            let r = run_update(&ev, &c).expect("update");
            let dt = t0.elapsed().as_secs_f64();
            let evals: usize = r.runs.iter().map(|x| x.evaluations).sum();
            println!(
                "update: 4 x 20 x 100 ({evals} evaluations + {} for the Jacobian) on {threads} thread(s): {dt:.1} s, J1 {:.4} -> {:.4}",
                2 * params.len() + 2,
                r.j1_before,
                r.j1_after
            );
            out.push(serde_json::to_string(&r).unwrap());
        }
        println!(
            "update: same result on 1 and 2 threads: {}",
            out[0] == out[1]
        );
    }
}
