//! Hidden-effect tests of `spanwatch diagnose`: short SYNTHETIC campaigns
//! generated in memory by the truth simulator (`synth::generate_into`), run
//! through the pipeline as a recording would be, each with one effect hidden
//! at a magnitude drawn from a seeded generator; diagnose must name it and
//! show a held-out gain, and must name nothing when nothing is hidden.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use spanwatch::block::AccelBlock;
use spanwatch::campaign::Trial;
use spanwatch::cli::diagnose::DiagnoseOutput;
use spanwatch::cli::predict::ModelKind;
use spanwatch::config::Config;
use spanwatch::dsp::Decimator;
use spanwatch::fe::{FeModel, FeParams};
use spanwatch::identify::diagnose::{
    diagnose, DiagnoseConfig, DiagnoseInput, DiagnoseReport, ModelSpec, TrialCurves, WalkerSpec,
};
use spanwatch::identify::{j2_pct, mean_curve};
use spanwatch::model::ModalModel;
use spanwatch::pipeline::{Event, Pipeline, PipelineOptions};
use spanwatch::synth::{self, ModeChange, ModeSet, Scenario, SensorGain, Sink, SynthError};
use spanwatch::updating::localise::{LocaliseConfig, Localiser, PhysicalParam};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

struct PipeSink {
    p: Pipeline,
    ev: Vec<Event>,
}

impl Sink for PipeSink {
    fn block(&mut self, b: &AccelBlock) -> Result<(), SynthError> {
        self.p.push(b, &mut self.ev);
        Ok(())
    }
    fn trial(&mut self, t: &Trial) -> Result<(), SynthError> {
        self.p.trial(t.clone());
        Ok(())
    }
}

fn config() -> Config {
    Config::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    )))
    .unwrap()
}

/// 3 subjects x (2 crossings at 1.9 Hz + 1 at 1.8 Hz), centre lane.
fn small_scenario() -> Scenario {
    Scenario::from_toml(
        r#"
name = "diagnose-test"
[campaign]
kind = "walking"
quiet_s = 6.0
speed_sd_mps = 0.03
subjects = [ { id = "S1", mass_kg = 71.8 }, { id = "S2", mass_kg = 68.8 }, { id = "S3", mass_kg = 78.2 } ]
series = [
  { subjects = ["S1","S2","S3"], step_hz = 1.9, speed_mps = 1.3, crossings = 2 },
  { subjects = ["S1","S2","S3"], step_hz = 1.8, speed_mps = 1.2, crossings = 1 },
]
"#,
    )
    .unwrap()
}

/// The campaign through the pipeline, as diagnose's input.
fn measure(sc: &Scenario, seed: u64, cfg: &Config) -> DiagnoseInput {
    let mut sink = PipeSink {
        p: Pipeline::new(cfg, PipelineOptions::default()),
        ev: Vec::new(),
    };
    synth::generate_into(sc, seed, &mut sink).unwrap();
    sink.p.finish(&mut sink.ev);
    let caps: Vec<_> = sink
        .ev
        .iter()
        .filter_map(|e| match e {
            Event::Crossing(c) => c.capture.as_ref(),
            _ => None,
        })
        .collect();
    let layout = sc.layout();
    let ids: Vec<String> = layout.iter().map(|s| s.id.clone()).collect();
    let f1 = cfg.prediction_model().modes[0].frequency_hz;
    let gd = Decimator::new(sc.sample_rate_hz, cfg.decimation_for(sc.sample_rate_hz), 1)
        .unwrap()
        .group_delay_s(f1);
    let (input, skipped) =
        DiagnoseInput::from_captures(&caps, &ids, &layout, &cfg.sensors.comfort_channel, gd)
            .unwrap();
    assert!(skipped.is_empty(), "{skipped:?}");
    input
}

fn base(cfg: &Config, mf: bool) -> ModelSpec {
    ModelSpec {
        structure: cfg.prediction_model(),
        walker: if mf {
            WalkerSpec::IsoMovingForce { glf_scale: 1.0 }
        } else {
            WalkerSpec::from_config(&cfg.walker)
        },
        sensor_gains: BTreeMap::new(),
    }
}

fn run(name: &str, sc: &Scenario, seed: u64, mf: bool) -> DiagnoseReport {
    let cfg = config();
    let t = Instant::now();
    let input = measure(sc, seed, &cfg);
    let t_synth = t.elapsed();
    let r = diagnose(&input, &base(&cfg, mf), &DiagnoseConfig::default()).unwrap();
    eprintln!(
        "[{name}] causes {:?} before {:.2} % (mtvv {:.3}) after held-out {:.2} % (mtvv {:.3}); synth+pipeline {:.2?}, diagnose {:.2?}",
        r.causes,
        r.misfit_before.rmse_pct,
        r.misfit_before.mtvv_ratio,
        r.misfit_after_held_out.rmse_pct,
        r.misfit_after_held_out.mtvv_ratio,
        t_synth,
        t.elapsed() - t_synth
    );
    for e in &r.evidence {
        eprintln!(
            "[{name}]   {:<26} {:>10.4} {:>10.4}  {}",
            e.id, e.value, e.model_value, e.verdict
        );
    }
    for c in &r.candidates {
        eprintln!(
            "[{name}]   candidate {:<22} {:.2} -> {:.2} adopted {} {:?}",
            c.id, c.held_out_before, c.held_out_after, c.adopted, c.parameters
        );
    }
    r
}

fn draw(seed: u64, lo: f64, hi: f64) -> f64 {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    lo + (hi - lo) * r.random::<f64>()
}

fn assert_gain(r: &DiagnoseReport) {
    assert!(
        r.misfit_after_held_out.rmse_pct < 0.5 * r.misfit_before.rmse_pct,
        "{:?} -> {:?}",
        r.misfit_before,
        r.misfit_after_held_out
    );
}

#[test]
fn no_hidden_effect_names_none() {
    let r = run("none", &small_scenario(), 11, false);
    assert_eq!(r.causes, vec!["none".to_string()]);
    // Nothing adopted: the extended model is the embedded one.
    assert!(
        r.candidates.iter().all(|c| !c.adopted),
        "{:?}",
        r.candidates
    );
    assert_eq!(r.extended_model.model, r.base_model);
    assert!(r.misfit_before.rmse_pct < 10.0, "{:?}", r.misfit_before);
    // No structural change: no physical cause is looked for.
    assert!(r.physical.is_none(), "{:?}", r.physical);
}

#[test]
fn hsi_absent_in_truth_is_named_against_the_msda_model() {
    let mut sc = small_scenario();
    sc.hsi.enabled = false;
    let r = run("hsi-off", &sc, 12, false);
    assert_eq!(r.causes, vec!["hsi".to_string()]);
    assert_gain(&r);
}

#[test]
fn paper_case_small_mf_model_names_hsi() {
    let r = run("paper-small", &small_scenario(), 13, true);
    assert_eq!(r.causes, vec!["hsi".to_string()]);
    assert!(r.misfit_before.rmse_pct > 20.0, "{:?}", r.misfit_before);
    assert!(
        r.misfit_after_held_out.rmse_pct < 6.0,
        "{:?}",
        r.misfit_after_held_out
    );
    check_report_page(r);
}

/// J2 (%) of the mean `pick` curve against the mean measured one, each
/// trial over its J2 window: the report's misfit, from its curves.
fn j2_of_curves(r: &DiagnoseReport, pick: fn(&TrialCurves) -> &Vec<f64>) -> f64 {
    let m: Vec<&[f64]> = r
        .curves
        .trials
        .iter()
        .map(|t| &t.measured[..t.n_j2])
        .collect();
    let p: Vec<&[f64]> = r.curves.trials.iter().map(|t| &pick(t)[..t.n_j2]).collect();
    j2_pct(&mean_curve(&p), &mean_curve(&m)).unwrap()
}

/// The diagnosis carries the curves its misfits were computed from, and
/// its HTML page is written, self-contained, with a before-and-after
/// figure that parses and holds both series.
fn check_report_page(r: DiagnoseReport) {
    assert_eq!(r.curves.trials.len(), r.n_trials);
    for t in &r.curves.trials {
        assert!(t.n_j2 <= t.measured.len());
        assert_eq!(t.before.len(), t.measured.len());
        assert_eq!(t.after_held_out.len(), t.measured.len());
    }
    let jb = j2_of_curves(&r, |t| &t.before);
    let ja = j2_of_curves(&r, |t| &t.after_held_out);
    assert!((jb - r.misfit_before.rmse_pct).abs() < 1e-9, "{jb}");
    assert!((ja - r.misfit_after_held_out.rmse_pct).abs() < 1e-9, "{ja}");

    let cfg = config();
    let out = DiagnoseOutput {
        file: "small campaign".into(),
        model: ModelKind::Mf,
        structure: "configuration".into(),
        skipped: vec![],
        report: r,
    };
    let dir = std::env::temp_dir().join(format!("spanwatch-diagnose-{}", std::process::id()));
    let html = spanwatch::report::diagnose_page(&out, &cfg).unwrap();
    let made = spanwatch::cli::provenance(&[], None);
    let path = spanwatch::report::write_report(&dir, &html, &made).unwrap();
    let page = std::fs::read_to_string(&path).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(page.starts_with("<!DOCTYPE html>") && page.trim_end().ends_with("</html>"));
    for fetch in ["http://", "https://", "<script", "<link", "<img", "url("] {
        assert!(
            !page.contains(fetch),
            "{fetch}: the page must need nothing else"
        );
    }
    let svgs: Vec<&str> = page
        .match_indices("<svg")
        .map(|(k, _)| &page[k..k + page[k..].find("</svg>").unwrap() + 6])
        .collect();
    assert!(!svgs.is_empty());
    let before = format!(
        "before: embedded ISO 10137 moving-force model, J2 {:.1} %",
        jb
    );
    let after = format!("after: extended model (hsi), held out, J2 {ja:.1} %");
    let doc = roxmltree::Document::parse(svgs[0]).unwrap();
    let texts: Vec<&str> = doc
        .descendants()
        .filter(|n| n.tag_name().name() == "text")
        .filter_map(|n| n.text().map(str::trim))
        .collect();
    assert!(
        texts.contains(&before.as_str()),
        "{before} not in {texts:?}"
    );
    assert!(texts.contains(&after.as_str()), "{after} not in {texts:?}");
    // Data lines (more than two points): the measured mean, before, after.
    let lines = doc
        .descendants()
        .filter(|n| n.tag_name().name() == "polyline")
        .filter(|n| {
            n.attribute("points")
                .unwrap_or("")
                .split_whitespace()
                .count()
                > 2
        })
        .count();
    assert_eq!(lines, 3);
    // Every other figure parses too.
    for s in &svgs[1..] {
        roxmltree::Document::parse(s).unwrap();
    }
}

#[test]
fn structural_frequency_shift_is_named() {
    let shift = draw(101, 0.03, 0.06);
    eprintln!("[freq] drawn shift {shift:.4}");
    let mut sc = small_scenario();
    sc.frequency_shift = Some(ModeChange {
        value: shift,
        modes: ModeSet::First,
    });
    let r = run("freq", &sc, 14, false);
    assert_eq!(r.causes, vec!["structural_frequency".to_string()]);
    assert_gain(&r);
    let f = r.extended_model.model.structure.modes[0].frequency_hz;
    assert!((f / (7.63 * (1.0 + shift)) - 1.0).abs() < 0.01, "{f}");
    // Mode 1 stiffer with its modal mass and shape unchanged: a uniform
    // stiffness change, or what mode 1 alone cannot tell from it (the
    // centre stringer; a lighter deck within the walkers' load scatter);
    // never a bearing or an outer stringer (their shapes).
    let p = physical_of(&r);
    let ok = [
        "stiffness:stringers",
        "stiffness:stringer_centre",
        "mass:deck",
    ];
    match p.parameter.as_deref() {
        Some(name) => assert_eq!(name, ok[0], "{p:?}"),
        None => {
            assert_eq!(p.verdict, "ambiguous", "{p:?}");
            assert!(p.alternatives.iter().any(|a| a == ok[0]), "{p:?}");
            assert!(
                p.alternatives.iter().all(|a| ok.contains(&a.as_str())),
                "{p:?}"
            );
        }
    }
}

/// The truth bridge of a physical change (SYNTHETIC): the campaign's
/// nominal bridge changed as the FE model of the reference deck says at
/// exactly `value` (every mode's frequency, mode 1's modal mass and its
/// transverse profile across the deck and its end offset along the span;
/// `updating::localise`).
fn physical_truth(sc: &Scenario, param: PhysicalParam, value: f64) -> ModalModel {
    let d = LocaliseConfig::default();
    let cfg = match param {
        PhysicalParam::Stringer(_) | PhysicalParam::Stringers => LocaliseConfig {
            grid_points: 3,
            stiffness_range: [value, 2.0 - value],
            ..d
        },
        PhysicalParam::DeckMass => LocaliseConfig {
            grid_points: 3,
            mass_range_kg_per_m: [0.0, 2.0 * value],
            ..d
        },
        PhysicalParam::SupportVertical => LocaliseConfig {
            grid_points: 3,
            support_range_kn_per_mm: [value, d.support_range_kn_per_mm[1]],
            ..d
        },
    };
    let loc = Localiser::new(&FeModel::reference(), &FeParams::nominal(), &[], 3, &cfg).unwrap();
    let t = loc.tables.iter().position(|t| t.param == param).unwrap();
    let m = loc.modal_model(&sc.nominal_model(), t, value);
    eprintln!("[truth] {param:?} {value:.4}: {:?}", m.modes[0]);
    m
}

fn physical_of(r: &DiagnoseReport) -> &spanwatch::identify::diagnose::PhysicalCause {
    let p = r
        .physical
        .as_ref()
        .expect("stage 2 found the decay frequency off");
    eprintln!(
        "[physical] {} | {} | FE sd {:?}",
        p.verdict, p.summary, p.fe_sd
    );
    for c in &p.candidates {
        eprintln!(
            "[physical]   {:<26} value {:?} ci {:?} J2 {:.2} shape {:.2} consistent {}",
            c.parameter, c.value, c.ci, c.held_out_j2, c.held_out_shape, c.consistent
        );
    }
    p
}

#[test]
fn outer_stringer_stiffness_loss_is_named_as_that_stringer() {
    // A 20-30 % loss: below about 12 % an outer stringer moves mode 1 by
    // less than diagnose's 1.5 % decay-frequency tolerance.
    let factor = 1.0 - draw(109, 0.20, 0.30);
    let k = if draw(110, 0.0, 1.0) < 0.5 { 0 } else { 2 };
    let name = ["stiffness:stringer_left", "", "stiffness:stringer_right"][k];
    eprintln!("[stringer] drawn {name} x {factor:.4}");
    let mut sc = small_scenario();
    sc.bridge = Some(physical_truth(&sc, PhysicalParam::Stringer(k), factor));
    let r = run("stringer", &sc, 19, false);
    assert!(
        r.causes.contains(&"structural_frequency".to_string()),
        "{:?}",
        r.causes
    );
    let p = physical_of(&r);
    assert_eq!(p.verdict, "named", "{p:?}");
    assert_eq!(p.parameter.as_deref(), Some(name));
    let c = p.change_pct.unwrap();
    let [lo, hi] = p.ci_pct.unwrap();
    let truth = 100.0 * (factor - 1.0);
    assert!((c - truth).abs() < 5.0, "{c} vs {truth}");
    assert!(lo <= truth && truth <= hi, "{lo} {truth} {hi}");
    assert!(p.held_out_after < p.held_out_before, "{p:?}");
}

#[test]
fn small_outer_stringer_loss_is_found_from_the_shape() {
    // 8-12 %: mode 1 moves by about 1 %, within the decay-frequency
    // tolerance, but twists by about 2 % at the edges: the shape pattern
    // over the channels starts the physical step and names the stringer.
    let factor = 1.0 - draw(114, 0.08, 0.12);
    let k = if draw(115, 0.0, 1.0) < 0.5 { 0 } else { 2 };
    let name = ["stiffness:stringer_left", "", "stiffness:stringer_right"][k];
    eprintln!("[small-stringer] drawn {name} x {factor:.4}");
    let mut sc = small_scenario();
    sc.bridge = Some(physical_truth(&sc, PhysicalParam::Stringer(k), factor));
    let r = run("small-stringer", &sc, 24, false);
    let p = physical_of(&r);
    assert_eq!(p.verdict, "named", "{p:?}");
    assert_eq!(p.parameter.as_deref(), Some(name));
    let c = p.change_pct.unwrap();
    assert!((c - 100.0 * (factor - 1.0)).abs() < 4.0, "{c} vs {factor}");
}

#[test]
fn centre_stringer_stiffness_loss_is_not_named_as_something_else() {
    // The centre I stringer 10-15 % softer: mode 1 drops 3-4.5 % with its
    // shape and modal mass unchanged to within 0.5 % (the deck and the
    // crossbeams spread the load), so walking data, which see mode 1 only,
    // cannot tell it from a uniform change (nor, at this size, from a few
    // kg/m of deck mass): diagnose must say so.
    let factor = 1.0 - draw(111, 0.10, 0.15);
    eprintln!("[centre] drawn factor {factor:.4}");
    let mut sc = small_scenario();
    sc.bridge = Some(physical_truth(&sc, PhysicalParam::Stringer(1), factor));
    let r = run("centre", &sc, 20, false);
    let p = physical_of(&r);
    assert_eq!(p.verdict, "ambiguous", "{p:?}");
    let has = |a: &str| p.alternatives.iter().any(|x| x == a);
    assert!(
        has("stiffness:stringer_centre") && has("stiffness:stringers"),
        "{p:?}"
    );
    for wrong in [
        "stiffness:stringer_left",
        "stiffness:stringer_right",
        "support:vertical",
    ] {
        assert!(!has(wrong), "{p:?}");
    }
}

#[test]
fn added_deck_mass_is_named_as_mass() {
    // 14-20 kg/m on the deck's 82 kg/m: mode 1's modal mass +16 to +24 %.
    // Below about 13 kg/m (+15 %) the response amplitude cannot tell it
    // from a stiffness change (the walkers' load scatter; see
    // identify::diagnose's structural module) and diagnose says ambiguous.
    let dm = draw(112, 14.0, 20.0);
    eprintln!("[mass] drawn {dm:.2} kg/m");
    let mut sc = small_scenario();
    sc.bridge = Some(physical_truth(&sc, PhysicalParam::DeckMass, dm));
    let r = run("mass", &sc, 21, false);
    let p = physical_of(&r);
    assert_eq!(p.verdict, "named", "{p:?}");
    assert_eq!(p.parameter.as_deref(), Some("mass:deck"));
    let v = p.value.unwrap();
    let [lo, hi] = p.ci.unwrap();
    assert!((v - dm).abs() < 0.25 * dm, "{v} vs {dm}");
    // The interval holds the FE model's uncertainty (table 3 draws), not
    // only the scatter of the decay frequency over the folds, which on a
    // synthetic campaign is nearly nil.
    let sd = p
        .fe_sd
        .expect("the named value was solved on drawn FE models");
    assert!(
        sd > 0.0 && (hi - lo) / 2.0 >= 2.0 * sd - 1e-12,
        "{sd} {lo} {hi}"
    );
    assert!(lo <= dm && dm <= hi, "{lo} {dm} {hi}");
    check_physical_on_page(&r);
}

/// The diagnose page shows the named physical cause: its verdict line and
/// its row in the candidate table, marked consistent.
fn check_physical_on_page(r: &DiagnoseReport) {
    let p = r.physical.as_ref().unwrap();
    let out = DiagnoseOutput {
        file: "campaign".into(),
        model: ModelKind::Msda,
        structure: "configuration".into(),
        skipped: vec![],
        report: r.clone(),
    };
    let html = spanwatch::report::diagnose_page(&out, &config()).unwrap();
    let name = p.parameter.as_deref().unwrap();
    assert!(
        html.contains(&format!("Physical cause (named): {name}")),
        "{html}"
    );
    let row = html
        .split("<tr>")
        .find(|r| r.starts_with(&format!("<td>{name}</td>")))
        .unwrap_or_else(|| panic!("no row for {name}"));
    assert!(row.contains("<td>yes</td>"), "{row}");
    for c in &p.candidates {
        assert!(
            html.contains(&format!("<tr><td>{}</td>", c.parameter)),
            "{} has a row",
            c.parameter
        );
    }
}

#[test]
fn softened_support_is_named_as_support() {
    // Bearings of 3-8 kN/mm: mode 1 drops 3-7 %, its modal mass rises 3-9 %
    // and the deck ends move (the truth's mode 1 has the FE model's end
    // offset along the span, ShapeKind::Profile): the shape at the sensors
    // near the supports is what tells it from a stiffness or mass change.
    let k = draw(113, 3.0, 8.0);
    eprintln!("[support] drawn {k:.2} kN/mm");
    let mut sc = small_scenario();
    sc.bridge = Some(physical_truth(&sc, PhysicalParam::SupportVertical, k));
    let r = run("support", &sc, 22, false);
    let p = physical_of(&r);
    assert_eq!(p.verdict, "named", "{p:?}");
    assert_eq!(p.parameter.as_deref(), Some("support:vertical"));
    let v = p.value.unwrap();
    let [lo, hi] = p.ci.unwrap();
    assert!((v / k - 1.0).abs() < 0.25, "{v} vs {k}");
    assert!(lo <= k && k <= hi, "{lo} {k} {hi}");
}

#[test]
fn structural_damping_is_named() {
    let zeta = draw(102, 0.025, 0.04);
    eprintln!("[damping] drawn damping {zeta:.4}");
    let mut sc = small_scenario();
    sc.damping = Some(ModeChange {
        value: zeta,
        modes: ModeSet::First,
    });
    let r = run("damping", &sc, 15, false);
    assert_eq!(r.causes, vec!["structural_damping".to_string()]);
    assert_gain(&r);
    let z = r.extended_model.model.structure.modes[0].damping_ratio;
    assert!((z / zeta - 1.0).abs() < 0.15, "{z} vs {zeta}");
}

#[test]
fn load_factor_scale_is_named() {
    let s = draw(103, 1.2, 1.4);
    eprintln!("[load] drawn scale {s:.4}");
    let mut sc = small_scenario();
    sc.load_factor_scale = s;
    let r = run("load", &sc, 16, false);
    assert_eq!(r.causes, vec!["load_factor".to_string()]);
    assert_gain(&r);
}

fn random_channel(seed: u64) -> String {
    // Every channel is mode-1-dominated on the centre lane; skip the comfort
    // channel so that the comfort J2 is untouched and the test checks the
    // shape evidence alone.
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    loop {
        let k = r.random_range(1..=18);
        if k != 11 {
            return format!("A{k:02}");
        }
    }
}

#[test]
fn sensor_gain_is_named() {
    let g = draw(104, 1.3, 1.6);
    let ch = random_channel(105);
    eprintln!("[gain] drawn gain {g:.4} on {ch}");
    let mut sc = small_scenario();
    sc.sensor_gain = vec![SensorGain {
        channel: ch.clone(),
        gain: g,
    }];
    let r = run("gain", &sc, 17, false);
    assert_eq!(r.causes, vec![format!("sensor_gain:{ch}")]);
    let c = &r.candidates[0];
    assert!(c.held_out_after < 0.5 * c.held_out_before, "{c:?}");
    let fitted = r.extended_model.model.sensor_gains[&ch];
    assert!((fitted / g - 1.0).abs() < 0.05, "{fitted} vs {g}");
}

#[test]
fn frequency_shift_and_sensor_gain_are_both_named() {
    let shift = draw(106, 0.03, 0.06);
    let g = draw(107, 1.3, 1.6);
    let ch = random_channel(108);
    eprintln!("[combo] drawn shift {shift:.4}, gain {g:.4} on {ch}");
    let mut sc = small_scenario();
    sc.frequency_shift = Some(ModeChange {
        value: shift,
        modes: ModeSet::First,
    });
    sc.sensor_gain = vec![SensorGain {
        channel: ch.clone(),
        gain: g,
    }];
    let r = run("combo", &sc, 18, false);
    let mut causes = r.causes.clone();
    causes.sort();
    assert_eq!(
        causes,
        vec![
            format!("sensor_gain:{ch}"),
            "structural_frequency".to_string()
        ]
    );
    assert_gain(&r);
}

/// The paper's own case on the bundled campaign (24 crossings, 7 subjects):
/// `diagnose --model mf` names `hsi`. Slow in the dev profile: run with
/// `cargo test --release --test diagnose -- --ignored`.
#[test]
#[ignore]
fn bundled_campaign_mf_names_hsi() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let t = Instant::now();
    let file =
        synth::ensure_generated(&root.join("replay-data/walking-1.9hz.recipe.toml")).unwrap();
    let t_gen = t.elapsed();
    let out = spanwatch::cli::diagnose::run(
        &file,
        &root.join("config/frp-footbridge.toml"),
        spanwatch::cli::predict::ModelKind::Mf,
        true,
    )
    .unwrap();
    let r = &out.report;
    eprintln!("{}", spanwatch::cli::diagnose::render(&out));
    eprintln!(
        "generate/check {t_gen:.2?}, diagnose {:.2?}",
        t.elapsed() - t_gen
    );
    assert_eq!(r.causes, vec!["hsi".to_string()]);
    assert!(r.misfit_before.rmse_pct > 20.0, "{:?}", r.misfit_before);
    assert!(
        r.misfit_after_held_out.rmse_pct < 6.0,
        "{:?}",
        r.misfit_after_held_out
    );
}

/// `diagnose --structure FILE` starts from that modal model (SYNTHETIC
/// campaign with mode 1 hidden 4 % stiffer, written as a recording): from
/// the configuration's model it finds `structural_frequency`; from a model
/// file whose mode 1 is the updated one it finds no frequency change.
#[test]
fn diagnose_runs_on_a_structure_file() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config_file = root.join("config/frp-footbridge.toml");
    let dir = std::env::temp_dir().join(format!("spanwatch-diag-structure-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut sc = small_scenario();
    sc.frequency_shift = Some(ModeChange {
        value: 0.04,
        modes: ModeSet::First,
    });
    let rec = dir.join("campaign.mcap");
    synth::synthesize(&sc, 23, &rec).unwrap();
    let mut updated = config().prediction_model();
    updated.modes[0].frequency_hz *= 1.04;
    let file = dir.join("updated.json");
    std::fs::write(&file, serde_json::to_string(&updated).unwrap()).unwrap();
    let from_config =
        spanwatch::cli::diagnose::run_on(&rec, &config_file, ModelKind::Msda, true, None).unwrap();
    let from_file =
        spanwatch::cli::diagnose::run_on(&rec, &config_file, ModelKind::Msda, true, Some(&file))
            .unwrap();
    let causes = |o: &DiagnoseOutput| o.report.causes.clone();
    assert!(
        causes(&from_config).contains(&"structural_frequency".to_string()),
        "{:?}",
        causes(&from_config)
    );
    assert_eq!(from_config.structure, "configuration");
    assert_eq!(from_file.structure, file.display().to_string());
    assert_eq!(from_file.report.base_model.structure, updated);
    assert!(
        !causes(&from_file).contains(&"structural_frequency".to_string()),
        "{:?}",
        causes(&from_file)
    );
    assert!(from_file.report.physical.is_none());
    let text = spanwatch::cli::diagnose::render(&from_config);
    assert!(text.contains("Physical cause: "), "{text}");
    // The JSON carries the physical step (null when there is none).
    let j = serde_json::to_value(&from_config).unwrap();
    assert!(j["physical"]["verdict"].is_string(), "{}", j["physical"]);
    assert!(j["physical"]["candidates"].as_array().unwrap().len() == 6);
    let j = serde_json::to_value(&from_file).unwrap();
    assert!(j["physical"].is_null());
    // Its report names the structure file among its inputs, with its SHA-256.
    let page = file.with_extension("report");
    spanwatch::cli::diagnose::diagnose(
        &rec,
        &config_file,
        ModelKind::Msda,
        true,
        true,
        Some(&page),
        Some(&file),
    )
    .unwrap();
    let html = std::fs::read_to_string(page.join("index.html")).unwrap();
    let sum = std::process::Command::new("sha256sum")
        .arg(&file)
        .output()
        .unwrap();
    let sum = String::from_utf8(sum.stdout).unwrap();
    let sum = sum.split_whitespace().next().unwrap();
    assert!(
        html.contains(sum),
        "the page does not name {} by {sum}",
        file.display()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
