//! `spanwatch synth`: the project's truth simulator.
//!
//! A [`Scenario`] (TOML) describes an ambient or a walking campaign and the
//! hidden effects the embedded single-mode model lacks. [`synthesize`] streams
//! the campaign to a format v1 MCAP file (crossing by crossing, or block by
//! block for ambient data, never the whole campaign in memory) and writes the
//! ground truth as JSON beside it (`FILE.truth.json`), never inside it.
//! [`ensure_generated`] regenerates a bundled recording from its recipe in
//! `replay-data/` when it is missing or stale.
//!
//! Randomness: one ChaCha8 generator per purpose and index, all from the one
//! seed (see [`stream`]), so switching a hidden effect on changes only what it
//! is meant to change: the same subjects, crossings, forces and noise.
//! The same scenario and seed give a byte-identical file.

pub mod ambient;
pub mod damage;
mod emit;
pub mod environment;
pub mod forced;
pub mod scenario;
mod walking;

pub use environment::{Environment, EnvironmentTruth, StiffnessChange};
pub use scenario::{
    load_scenario_file, Ambient, Campaign, ChannelOffset, DirectionPlan, Hit, Hsi, Impulse,
    ModeChange, ModeSet, RandomTraffic, Recipe, Scenario, SensorGain, Series, Subject, Traffic,
    Variation, Vehicle, Walking, Wander, DEFAULT_START_NS,
};

use crate::block::AccelBlock;
use crate::campaign::{CampaignInfo, EnvReading, Trial};
use crate::model::{Body, ModalModel, ModelError, WalkerModel};
use crate::record::{RecordError, Writer, WriterOptions};
use damage::FaultPlan;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Bumped whenever the generator's output for a given recipe changes, so
/// that `ensure_generated` regenerates recordings made by an older one.
pub const GENERATOR_VERSION: &str = "spanwatch-synth/1";

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("scenario: {field}: {reason}")]
    Invalid { field: &'static str, reason: String },
    #[error("scenario TOML: {0}")]
    Toml(String),
    #[error("model: {0}")]
    Model(#[from] ModelError),
    #[error("dsp: {0}")]
    Dsp(#[from] crate::dsp::DspError),
    #[error("recording: {0}")]
    Record(#[from] RecordError),
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
}

/// Where generated data goes. The MCAP writer is one; a CAN (candump) writer
/// can be another.
pub trait Sink {
    fn block(&mut self, b: &AccelBlock) -> Result<(), SynthError>;
    fn trial(&mut self, t: &Trial) -> Result<(), SynthError>;
    /// One `/environment` reading, handed over before the first block that
    /// starts after it. The default drops it: a sink without an
    /// environmental channel (a pipeline fed only blocks, a CAN log) has
    /// nowhere to put it, and sinks written before readings existed keep
    /// compiling.
    fn environment(&mut self, r: &EnvReading) -> Result<(), SynthError> {
        let _ = r;
        Ok(())
    }
}

impl<W: Write + Seek> Sink for Writer<W> {
    fn block(&mut self, b: &AccelBlock) -> Result<(), SynthError> {
        Ok(self.write_block(b)?)
    }
    fn trial(&mut self, t: &Trial) -> Result<(), SynthError> {
        Ok(self.write_trial(t)?)
    }
    fn environment(&mut self, r: &EnvReading) -> Result<(), SynthError> {
        Ok(self.write_environment(r)?)
    }
}

/// Purposes of the random streams.
pub mod stream {
    pub const SUBJECTS: u64 = 1;
    pub const CROSSINGS: u64 = 2;
    pub const NOISE: u64 = 3;
    pub const AMBIENT_MODE: u64 = 4;
    pub const TRAFFIC: u64 = 5;
    pub const VEHICLE: u64 = 6;
    /// The air temperature's weather drift (and its stationary start).
    pub const WEATHER: u64 = 7;
    /// The environmental sensors' reading noise, one index per sensor.
    pub const ENV_SENSORS: u64 = 8;
}

/// The generator for `purpose` and `index` derived from `seed`.
pub fn rng(seed: u64, purpose: u64, index: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream((purpose << 40) | index);
    r
}

/// A subject's drawn parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubjectTruth {
    pub id: String,
    pub mass_kg: f64,
    /// m_h, f_h, zeta_h of the MSDA body (m_h = drawn ratio x mass).
    pub body: Body,
    /// GLFs before `load_factor_scale`.
    pub glf: [f64; 4],
}

/// One crossing as simulated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CrossingTruth {
    /// The `/campaign/trial` message written for it.
    pub trial: Trial,
    /// The walker exactly as simulated (scaled load factors, entry phase).
    pub walker: WalkerModel,
    /// Mean of the wandering step frequency while on the span (Hz).
    pub step_hz_mean: f64,
    /// Step phase at entry (rad), already folded into `walker`'s phases.
    pub entry_phase_rad: f64,
    /// Time on the span (s): span / speed.
    pub exit_s: f64,
    /// Peak noise-free acceleration of this crossing alone at the comfort
    /// channel (m/s^2).
    pub peak_comfort_mps2: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HiddenEffect {
    pub name: String,
    pub value: f64,
    pub detail: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultTruth {
    pub plan: FaultPlan,
    /// seq of every block dropped by a gap.
    pub dropped_seqs: Vec<u64>,
}

/// Ground truth of one synthetic recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    pub generator: String,
    /// Hash of the recipe it was made from (set by `ensure_generated`).
    pub recipe_hash: Option<String>,
    pub seed: u64,
    pub scenario: Scenario,
    pub nominal_model: ModalModel,
    /// The bridge the data was simulated with.
    pub true_model: ModalModel,
    pub hidden_effects: Vec<HiddenEffect>,
    pub comfort_channel: Option<String>,
    pub subjects: Vec<SubjectTruth>,
    pub crossings: Vec<CrossingTruth>,
    pub ambient: Vec<ambient::AmbientModeTruth>,
    /// Hammer hits and moving loads of impulse and traffic campaigns.
    #[serde(default)]
    pub loads: Vec<forced::LoadTruth>,
    /// Every true mode with its shape at the recorded channels (layout
    /// order): what an identification from this recording should find.
    #[serde(default)]
    pub modes_at_channels: Vec<ModeAtChannels>,
    pub faults: FaultTruth,
    /// Temperatures, each mode's frequency over time and the stiffness
    /// changes of a scenario with `[environment]` (then `true_model` and
    /// `modes_at_channels` hold the frequencies at its reference temperature,
    /// before any change).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub environment: Option<EnvironmentTruth>,
    pub start_ns: u64,
    /// Blocks generated, dropped ones included (last seq + 1).
    pub n_blocks: u64,
    pub duration_s: f64,
}

/// One true mode as the recorded channels see it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeAtChannels {
    pub frequency_hz: f64,
    pub damping_ratio: f64,
    pub channels: Vec<String>,
    /// Shape value at each channel (unit at the mode's antinode; 0 for a
    /// channel without geometry or not vertical).
    pub shape: Vec<f64>,
}

fn modes_at_channels(
    model: &ModalModel,
    layout: &[crate::campaign::Sensor],
) -> Vec<ModeAtChannels> {
    (0..model.modes.len())
        .map(|j| ModeAtChannels {
            frequency_hz: model.modes[j].frequency_hz,
            damping_ratio: model.modes[j].damping_ratio,
            channels: layout.iter().map(|s| s.id.clone()).collect(),
            shape: layout
                .iter()
                .map(|s| {
                    if s.has_geometry() && s.axis == "z" {
                        model.phi(j, s.x_m, s.y_m)
                    } else {
                        0.0
                    }
                })
                .collect(),
        })
        .collect()
}

fn hidden_effects(sc: &Scenario) -> Vec<HiddenEffect> {
    let set = |m: ModeSet| match m {
        ModeSet::First => "mode 1".to_string(),
        ModeSet::All => "all modes".to_string(),
    };
    let mut v = Vec::new();
    if matches!(sc.campaign, Campaign::Walking(_)) {
        v.push(HiddenEffect {
            name: "hsi".into(),
            value: if sc.hsi.enabled { 1.0 } else { 0.0 },
            detail: if sc.hsi.enabled {
                "MSDA walkers (human-structure interaction)".into()
            } else {
                "moving forces with VDLFs (no body on the deck)".into()
            },
        });
    }
    if let Some(f) = &sc.frequency_shift {
        v.push(HiddenEffect {
            name: "frequency_shift".into(),
            value: f.value,
            detail: format!("relative, {}", set(f.modes)),
        });
    }
    if let Some(d) = &sc.damping {
        v.push(HiddenEffect {
            name: "damping".into(),
            value: d.value,
            detail: format!("damping ratio, {}", set(d.modes)),
        });
    }
    if sc.load_factor_scale != 1.0 {
        v.push(HiddenEffect {
            name: "load_factor_scale".into(),
            value: sc.load_factor_scale,
            detail: "all GLFs (and VDLFs)".into(),
        });
    }
    for g in &sc.sensor_gain {
        v.push(HiddenEffect {
            name: "sensor_gain".into(),
            value: g.gain,
            detail: g.channel.clone(),
        });
    }
    for o in &sc.dc_offset {
        v.push(HiddenEffect {
            name: "dc_offset".into(),
            value: o.value_mps2,
            detail: o.channel.clone(),
        });
    }
    if sc.lane_y_m != 0.0 && matches!(sc.campaign, Campaign::Walking(_)) {
        v.push(HiddenEffect {
            name: "lane_y_m".into(),
            value: sc.lane_y_m,
            detail: "walking line off the centre".into(),
        });
    }
    if let Some(e) = &sc.environment {
        v.push(HiddenEffect {
            name: "temperature".into(),
            value: e.alpha_per_c[0],
            detail: format!(
                "frequencies follow the structure temperature (mode 1: {:+.3} %/degC from {} degC, {:+.3} %/degC more below 0; lag {} h): see environment",
                100.0 * e.alpha_per_c[0],
                e.reference_c,
                100.0 * e.freeze_alpha_per_c.first().copied().unwrap_or(0.0),
                e.structure_tau_h
            ),
        });
        for c in &e.stiffness_changes {
            v.push(HiddenEffect {
                name: "stiffness_change".into(),
                value: c.factor,
                detail: format!("mode {} stiffness from t = {} s", c.mode, c.t_s),
            });
        }
    }
    if !sc.faults.is_empty() {
        let f = &sc.faults;
        v.push(HiddenEffect {
            name: "faults".into(),
            value: (f.gaps.len() + f.nan_runs.len() + f.stuck.len() + f.clipped.len()) as f64,
            detail: "see faults.plan".into(),
        });
    }
    v
}

/// The `spanwatch.campaign` record: says synthetic, names scenario and seed,
/// and nothing of the truth.
pub fn campaign_info(sc: &Scenario, seed: u64) -> CampaignInfo {
    let kind = match sc.campaign {
        Campaign::Ambient(_) => "ambient",
        Campaign::Walking(_) => "walking",
        Campaign::Impulse(_) => "impulse (hammer)",
        Campaign::Traffic(_) => "traffic (moving loads)",
    };
    let mut description = format!(
        "synthetic {kind} campaign '{}' generated by spanwatch synth, seed {seed}",
        sc.name
    );
    if !sc.description.is_empty() {
        description.push_str(": ");
        description.push_str(&sc.description);
    }
    CampaignInfo {
        format: crate::record::FORMAT_VERSION.into(),
        bridge: match &sc.bridge_name {
            Some(n) => format!("{n} (simulated)"),
            None => "FRP footbridge (simulated)".into(),
        },
        description,
        synthetic: true,
        extra: Default::default(),
    }
}

/// Generates the campaign into `sink` and returns its truth.
pub fn generate_into(sc: &Scenario, seed: u64, sink: &mut dyn Sink) -> Result<Truth, SynthError> {
    sc.validate()?;
    let layout = sc.layout();
    let nominal = sc.nominal_model();
    let model = sc.true_model();
    let channels: Arc<[String]> = layout.iter().map(|s| s.id.clone()).collect();
    let gains: Vec<f64> = layout
        .iter()
        .map(|s| {
            sc.sensor_gain
                .iter()
                .filter(|g| g.channel == s.id)
                .map(|g| g.gain)
                .product()
        })
        .collect();
    let offsets: Vec<f64> = layout
        .iter()
        .map(|s| {
            sc.dc_offset
                .iter()
                .filter(|o| o.channel == s.id)
                .map(|o| o.value_mps2)
                .sum()
        })
        .collect();
    let mut em = emit::Emitter::new(
        channels,
        sc.sample_rate_hz,
        sc.block_samples,
        sc.start_ns,
        sc.sensor_noise_rms_mps2,
        rng(seed, stream::NOISE, 0),
        gains,
        offsets,
        &sc.faults,
    );
    let comfort = walking::comfort_sensor(&layout, model.span_m).map(|i| layout[i].id.clone());
    let mut truth = Truth {
        generator: GENERATOR_VERSION.into(),
        recipe_hash: None,
        seed,
        scenario: sc.clone(),
        nominal_model: nominal.clone(),
        true_model: model.clone(),
        hidden_effects: hidden_effects(sc),
        comfort_channel: comfort,
        subjects: Vec::new(),
        crossings: Vec::new(),
        ambient: Vec::new(),
        loads: Vec::new(),
        modes_at_channels: modes_at_channels(&model, &layout),
        faults: FaultTruth {
            plan: sc.faults.clone(),
            dropped_seqs: Vec::new(),
        },
        environment: None,
        start_ns: sc.start_ns,
        n_blocks: 0,
        duration_s: 0.0,
    };
    match &sc.campaign {
        Campaign::Walking(w) => {
            let subjects = walking::draw_subjects(sc, w, seed);
            let (crossings, n) =
                walking::generate(sc, w, seed, &model, &layout, &mut em, sink, &subjects)?;
            truth.subjects = subjects;
            truth.crossings = crossings;
            truth.n_blocks = n;
        }
        Campaign::Ambient(a) => {
            let mut gen = ambient::AmbientGen::new(a, &nominal, &model, sc.sample_rate_hz, |j| {
                rng(seed, stream::AMBIENT_MODE, j as u64)
            })?;
            let bs = sc.block_samples;
            let n_blocks = ((a.duration_s * sc.sample_rate_hz).round() as u64).div_ceil(bs as u64);
            let phis: Vec<Vec<f64>> = layout
                .iter()
                .map(|s| {
                    (0..gen.n_modes())
                        .map(|j| {
                            if s.has_geometry() && s.axis == "z" {
                                model.phi(j, s.x_m, s.y_m)
                            } else {
                                0.0
                            }
                        })
                        .collect()
                })
                .collect();
            let nch = layout.len();
            let mut modal = Vec::new();
            let mut rows = vec![0.0; bs * nch];
            let mut plan = match &sc.environment {
                Some(e) => Some(environment::Plan::new(
                    e,
                    model.modes.iter().map(|m| m.frequency_hz).collect(),
                    sc.sample_rate_hz,
                    n_blocks * bs as u64,
                    sc.start_ns,
                    |purpose, i| rng(seed, purpose, i),
                )?),
                None => None,
            };
            for b in 0..n_blocks {
                let n0 = b * bs as u64;
                match plan.as_mut() {
                    None => gen.fill(bs, &mut modal),
                    Some(p) => {
                        p.write_readings(em.sample_ns(n0), sink)?;
                        p.fill(&mut gen, n0, bs, &mut modal);
                    }
                }
                for k in 0..bs {
                    for (c, phi) in phis.iter().enumerate() {
                        rows[k * nch + c] = phi
                            .iter()
                            .enumerate()
                            .map(|(j, p)| p * modal[j * bs + k])
                            .sum();
                    }
                }
                em.emit(&rows, sink)?;
            }
            if let Some(mut p) = plan {
                p.write_readings(u64::MAX, sink)?;
                truth.environment = Some(p.finish());
            }
            truth.ambient = gen.truth;
            truth.n_blocks = n_blocks;
        }
        Campaign::Impulse(a) => {
            let (loads, n) = forced::impulse(
                a,
                sc.sample_rate_hz,
                seed,
                &nominal,
                &model,
                &layout,
                &mut em,
                sink,
            )?;
            truth.loads = loads;
            truth.n_blocks = n;
        }
        Campaign::Traffic(t) => {
            let (loads, n) = forced::traffic(
                t,
                sc.sample_rate_hz,
                seed,
                &nominal,
                &model,
                &layout,
                &mut em,
                sink,
            )?;
            truth.loads = loads;
            truth.n_blocks = n;
        }
    }
    truth.duration_s = (truth.n_blocks * sc.block_samples as u64) as f64 / sc.sample_rate_hz;
    truth.faults.dropped_seqs = em.dropped;
    Ok(truth)
}

/// Generates the campaign into an MCAP stream `w`.
pub fn generate<W: Write + Seek>(sc: &Scenario, seed: u64, w: W) -> Result<(Truth, W), SynthError> {
    sc.validate()?;
    let mut writer = Writer::new(
        w,
        &campaign_info(sc, seed),
        &sc.layout(),
        &WriterOptions::default(),
    )?;
    if let Some(e) = &sc.environment {
        writer.write_metadata(
            crate::record::ENV_METADATA,
            &environment::sensor_metadata(e),
        )?;
    }
    let truth = generate_into(sc, seed, &mut writer)?;
    Ok((truth, writer.finish()?))
}

/// `FILE.truth.json` beside `FILE.mcap` (any other name gets `.truth.json`
/// appended).
pub fn truth_path(mcap: &Path) -> PathBuf {
    let name = mcap
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = name.strip_suffix(".mcap").unwrap_or(&name);
    mcap.with_file_name(format!("{stem}.truth.json"))
}

/// Writes the recording to `out` and its truth beside it; returns the truth.
pub fn synthesize(sc: &Scenario, seed: u64, out: &Path) -> Result<Truth, SynthError> {
    synthesize_hashed(sc, seed, out, None)
}

fn synthesize_hashed(
    sc: &Scenario,
    seed: u64,
    out: &Path,
    recipe_hash: Option<String>,
) -> Result<Truth, SynthError> {
    // Write under temporary names and rename, so that an interrupted run never
    // leaves a recording that looks complete.
    // `NAME.partial.mcap`: still covered by the `replay-data/*.mcap` ignore rule.
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = out.with_file_name(format!(
        "{}.partial.mcap",
        name.strip_suffix(".mcap").unwrap_or(&name)
    ));
    let f = std::fs::File::create(&tmp)?;
    let (mut truth, w) = generate(sc, seed, std::io::BufWriter::with_capacity(1 << 20, f))?;
    w.into_inner().map_err(|e| e.into_error())?.sync_all()?;
    truth.recipe_hash = recipe_hash;
    let tp = truth_path(out);
    let ttmp = tp.with_extension("json.partial");
    std::fs::write(&ttmp, serde_json::to_vec_pretty(&truth)?)?;
    std::fs::rename(&tmp, out)?;
    std::fs::rename(&ttmp, &tp)?;
    Ok(truth)
}

/// FNV-1a 64 of the recipe's canonical JSON and the generator version: it
/// changes when the recipe's content (not its comments) or the generator does.
pub fn recipe_hash(r: &Recipe) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let text = serde_json::to_string(r).unwrap_or_default();
    for b in GENERATOR_VERSION.bytes().chain([0]).chain(text.bytes()) {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Makes sure the recording named by the recipe exists and matches it:
/// regenerates it (deterministically, from the recipe's seed) when the file
/// or its truth is missing or the truth records a different recipe hash.
/// Returns the recording's path (the recipe's folder joined with `output`).
pub fn ensure_generated(recipe_path: &Path) -> Result<PathBuf, SynthError> {
    from_recipe(recipe_path, false)
}

/// Regenerates the recording named by the recipe unconditionally (what
/// `spanwatch synth RECIPE` does when -o and --seed are omitted or match it).
pub fn regenerate(recipe_path: &Path) -> Result<PathBuf, SynthError> {
    from_recipe(recipe_path, true)
}

fn from_recipe(recipe_path: &Path, force: bool) -> Result<PathBuf, SynthError> {
    let recipe = Recipe::load(recipe_path)?;
    let dir = recipe_path.parent().unwrap_or(Path::new("."));
    let out = dir.join(&recipe.output);
    let hash = recipe_hash(&recipe);
    let fresh = out.is_file()
        && std::fs::read(truth_path(&out))
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
            .is_some_and(|v| v["recipe_hash"].as_str() == Some(hash.as_str()));
    if force || !fresh {
        synthesize_hashed(&recipe.scenario, recipe.seed, &out, Some(hash))?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::{welch, WelchConfig};
    use crate::record::{Item, Reader};

    #[derive(Default)]
    struct Mem {
        blocks: Vec<AccelBlock>,
        trials: Vec<Trial>,
        env: Vec<EnvReading>,
    }

    impl Sink for Mem {
        fn block(&mut self, b: &AccelBlock) -> Result<(), SynthError> {
            self.blocks.push(b.clone());
            Ok(())
        }
        fn trial(&mut self, t: &Trial) -> Result<(), SynthError> {
            self.trials.push(t.clone());
            Ok(())
        }
        fn environment(&mut self, r: &EnvReading) -> Result<(), SynthError> {
            self.env.push(r.clone());
            Ok(())
        }
    }

    impl Mem {
        fn channel(&self, id: &str) -> Vec<f64> {
            let c = self.blocks[0]
                .channels
                .iter()
                .position(|x| x == id)
                .unwrap();
            self.blocks
                .iter()
                .flat_map(|b| b.channel(c).map(f64::from).collect::<Vec<_>>())
                .collect()
        }
    }

    /// One subject, `n` crossings; `top` are top-level TOML lines, `tables`
    /// further tables.
    fn walk(fs: f64, n: u32, top: &str, tables: &str) -> Scenario {
        Scenario::from_toml(&format!(
            r#"
name = "test-walk"
sample_rate_hz = {fs}
{top}
[campaign]
kind = "walking"
subjects = [{{ id = "S1", mass_kg = 70.8 }}]
series = [{{ subjects = ["S1"], step_hz = 1.9, speed_mps = 1.3, crossings = {n} }}]
lead_in_s = 1.0
quiet_s = 3.0
{tables}
"#
        ))
        .unwrap()
    }

    /// The identified walker exactly (no variation, no wander, entry phase 0).
    fn exact_walk(fs: f64, top: &str) -> Scenario {
        walk(
            fs,
            1,
            &format!("sensor_noise_rms_mps2 = 0.0\n{top}"),
            "random_entry_phase = false\nstep_wander = { sigma_hz = 0.0, tau_s = 5.0 }\n\
             variation = { mass_ratio_sd = 0.0, frequency_sd_hz = 0.0, damping_sd = 0.0, glf_rel_sd = 0.0 }",
        )
    }

    fn ambient(fs: f64, dur: f64, top: &str, tables: &str) -> Scenario {
        Scenario::from_toml(&format!(
            r#"
name = "test-ambient"
sample_rate_hz = {fs}
{top}
[campaign]
kind = "ambient"
duration_s = {dur}
{tables}
"#
        ))
        .unwrap()
    }

    fn run(sc: &Scenario, seed: u64) -> (Truth, Mem) {
        let mut m = Mem::default();
        let t = generate_into(sc, seed, &mut m).unwrap();
        (t, m)
    }

    fn rms(x: &[f64]) -> f64 {
        (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()
    }

    fn tmpdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("spanwatch-synth-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn bundled_recipes_parse_and_unknown_fields_are_rejected() {
        for name in ["walking-1.9hz", "ambient-10min"] {
            let p = format!("/work/main/replay-data/{name}.recipe.toml");
            let r = Recipe::load(Path::new(&p)).unwrap();
            assert_eq!(r.output, format!("{name}.mcap"));
            let (sc, seed, out) = load_scenario_file(Path::new(&p)).unwrap();
            assert_eq!((sc, seed, out), (r.scenario, Some(r.seed), Some(r.output)));
        }
        let w = Recipe::load(Path::new(
            "/work/main/replay-data/walking-1.9hz.recipe.toml",
        ))
        .unwrap();
        let Campaign::Walking(c) = &w.scenario.campaign else {
            panic!("walking recipe is not walking")
        };
        let n: u32 = c
            .series
            .iter()
            .map(|s| s.crossings * s.subjects.len() as u32)
            .sum();
        assert_eq!(n, 6 * 3 + 2 * 3);
        assert!(Scenario::from_toml(
            "name='x'\nsample_rte_hz=1\n[campaign]\nkind='ambient'\nduration_s=1"
        )
        .is_err());
        assert!(
            Scenario::from_toml("name='x'\n[campaign]\nkind='ambient'\nduration_s=-1").is_err()
        );
        let bad_gain = "name='x'\n[campaign]\nkind='ambient'\nduration_s=1\n[[sensor_gain]]\nchannel='Z9'\ngain=2.0";
        assert!(matches!(
            Scenario::from_toml(bad_gain),
            Err(SynthError::Invalid { .. })
        ));
        let bad_fault = "name='x'\n[campaign]\nkind='ambient'\nduration_s=1\n[faults]\nnan_runs=[{ channel='Z9', t_s=0.0, duration_s=1.0 }]";
        assert!(matches!(
            Scenario::from_toml(bad_fault),
            Err(SynthError::Invalid { .. })
        ));
    }

    #[test]
    fn same_seed_same_bytes_other_seed_other_bytes() {
        let sc = walk(2560.0, 2, "", "");
        let a = generate(&sc, 7, std::io::Cursor::new(Vec::new()))
            .unwrap()
            .1
            .into_inner();
        let b = generate(&sc, 7, std::io::Cursor::new(Vec::new()))
            .unwrap()
            .1
            .into_inner();
        let c = generate(&sc, 8, std::io::Cursor::new(Vec::new()))
            .unwrap()
            .1
            .into_inner();
        assert_eq!(crc32fast::hash(&a), crc32fast::hash(&b));
        assert!(a == b, "same seed, different bytes");
        assert!(a != c, "different seed, same bytes");
        let amb = ambient(512.0, 4.0, "", "");
        let a = generate(&amb, 1, std::io::Cursor::new(Vec::new()))
            .unwrap()
            .1
            .into_inner();
        let b = generate(&amb, 1, std::io::Cursor::new(Vec::new()))
            .unwrap()
            .1
            .into_inner();
        assert!(a == b);
    }

    #[test]
    fn recording_reads_back_and_truth_lives_beside_it() {
        let dir = tmpdir("readback");
        let out = dir.join("w.mcap");
        let sc = walk(2560.0, 2, "", "");
        let truth = synthesize(&sc, 3, &out).unwrap();
        let tp = dir.join("w.truth.json");
        assert_eq!(truth_path(&out), tp);
        let back: Truth = serde_json::from_slice(&std::fs::read(&tp).unwrap()).unwrap();
        assert_eq!(back.crossings.len(), 2);
        // serde_json may lose the last ulp of an f64.
        for (a, b) in back.subjects.iter().zip(&truth.subjects) {
            assert_eq!(a.id, b.id);
            assert!((a.body.frequency_hz - b.body.frequency_hz).abs() < 1e-12);
            assert!(a.glf.iter().zip(&b.glf).all(|(x, y)| (x - y).abs() < 1e-15));
        }
        let bytes = std::fs::read(&out).unwrap();
        let has = |s: &str| bytes.windows(s.len()).any(|w| w == s.as_bytes());
        for key in [
            "recipe_hash",
            "glf",
            "true_model",
            "damping_ratio",
            "hidden_effects",
            "peak_comfort",
        ] {
            assert!(!has(key), "truth key {key} inside the recording");
        }
        let r = Reader::open(&out).unwrap();
        let info = r.campaign().unwrap();
        assert!(info.synthetic);
        assert!(info.description.contains("test-walk") && info.description.contains("seed 3"));
        assert!(info.extra.is_empty());
        let (sensors, badk) = r.sensors().unwrap();
        assert!(badk.is_empty());
        assert_eq!(sensors.len(), 18);
        let (mut blocks, mut trials) = (Vec::new(), Vec::new());
        for it in r {
            match it {
                Item::Accel(b) => blocks.push(b),
                Item::Trial(t) => trials.push(t),
                Item::Damage { reason, .. } => panic!("{reason}"),
                _ => {}
            }
        }
        assert_eq!(blocks.len() as u64, truth.n_blocks);
        for (i, b) in blocks.iter().enumerate() {
            assert_eq!(b.seq, i as u64);
            assert_eq!(b.n_samples(), 256);
            assert_eq!(b.first_sample_ns, DEFAULT_START_NS + i as u64 * 100_000_000);
        }
        let want: Vec<Trial> = truth.crossings.iter().map(|c| c.trial.clone()).collect();
        assert_eq!(trials, want);
        assert_eq!(trials[0].trial, "S1-T1");
        assert_eq!(trials[1].direction, "-x");
        assert_eq!(trials[0].enter_ns, DEFAULT_START_NS + 1_000_000_000);
        let on = trials[0].exit_ns - trials[0].enter_ns;
        assert!((on as f64 * 1e-9 - 9.7 / trials[0].speed_mps).abs() < 1e-6);
        // The next walker steps on after the quiet time.
        assert!(trials[1].enter_ns >= trials[0].exit_ns + 3_000_000_000);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn identified_walker_peak_matches_the_model() {
        use crate::model::{
            predict, Direction, Path as WPath, SensorPoint, SimConfig, StepFrequency,
        };
        let sc = exact_walk(5120.0, "");
        let (t, m) = run(&sc, 1);
        let peak = t.crossings[0].peak_comfort_mps2;
        let p = predict(
            &ModalModel::prediction(),
            &WalkerModel::identified_msda(),
            &StepFrequency::Constant { hz: 1.9 },
            &WPath::Crossing {
                speed_mps: 1.3,
                lane_y_m: 0.0,
                direction: Direction::Forward,
            },
            &[SensorPoint {
                x_m: 9.7 / 2.0,
                y_m: 0.0,
            }],
            &SimConfig::default(),
        )
        .unwrap();
        let want = p.accel[0].iter().fold(0.0f64, |a, &b| a.max(b.abs()));
        eprintln!("identified walker: synth peak {peak:.4}, model {want:.4}");
        assert!((peak / want - 1.0).abs() < 1e-6, "{peak} vs {want}");
        assert!((peak - 1.35).abs() < 0.03, "{peak}");
        let rec = m.channel("A11").iter().fold(0.0f64, |a, &b| a.max(b.abs()));
        assert!((rec / peak - 1.0).abs() < 1e-5, "{rec} vs {peak}");
    }

    #[test]
    fn subject_variation_spreads_peaks_around_the_model() {
        let sc = Scenario::from_toml(
            r#"
name = "six"
sample_rate_hz = 1280.0
sensor_noise_rms_mps2 = 0.0
layout = [{ id = "A11", x_m = 4.85, y_m = 0.0, axis = "z" }]
[campaign]
kind = "walking"
subjects = [{ id = "S1", mass_kg = 71.8 }, { id = "S2", mass_kg = 68.8 }, { id = "S3", mass_kg = 78.2 },
            { id = "S4", mass_kg = 68.0 }, { id = "S5", mass_kg = 71.9 }, { id = "S6", mass_kg = 65.8 }]
series = [{ subjects = ["S1", "S2", "S3", "S4", "S5", "S6"], step_hz = 1.9, speed_mps = 1.3 }]
quiet_s = 1.0
"#,
        )
        .unwrap();
        let (t, _) = run(&sc, 11);
        let peaks: Vec<f64> = t.crossings.iter().map(|c| c.peak_comfort_mps2).collect();
        let mean = peaks.iter().sum::<f64>() / 6.0;
        let sd = (peaks.iter().map(|p| (p - mean).powi(2)).sum::<f64>() / 5.0).sqrt();
        eprintln!("six subjects: peaks {peaks:.3?}, mean {mean:.3}, sd {sd:.3}");
        assert!(
            peaks.iter().all(|&p| (p / 1.35 - 1.0).abs() < 0.35),
            "{peaks:?}"
        );
        assert!((mean / 1.35 - 1.0).abs() < 0.15, "{peaks:?}");
        assert!(sd / mean > 0.01, "no subject variation: {peaks:?}");
        // Drawn parameters stay in the paper's search box.
        for s in &t.subjects {
            let r = s.body.mass_kg / s.mass_kg;
            assert!((0.9..=1.0).contains(&r));
            assert!((1.5..=3.0).contains(&s.body.frequency_hz));
            assert!((0.1..=0.6).contains(&s.body.damping_ratio));
        }
    }

    #[test]
    fn load_factor_scale_scales_the_response_exactly() {
        let (a, _) = run(&exact_walk(1280.0, ""), 1);
        let (b, _) = run(&exact_walk(1280.0, "load_factor_scale = 1.2"), 1);
        let r = b.crossings[0].peak_comfort_mps2 / a.crossings[0].peak_comfort_mps2;
        assert!((r - 1.2).abs() < 1e-9, "{r}");
        assert!(b
            .hidden_effects
            .iter()
            .any(|e| e.name == "load_factor_scale" && e.value == 1.2));
    }

    #[test]
    fn hsi_off_walker_is_a_vdlf_moving_force_and_responds_more() {
        let (on, _) = run(&exact_walk(1280.0, ""), 1);
        let off_sc = exact_walk(1280.0, "hsi = { enabled = false }");
        let (off, _) = run(&off_sc, 1);
        assert!(matches!(
            off.crossings[0].walker,
            WalkerModel::MovingForce { .. }
        ));
        let (p_on, p_off) = (
            on.crossings[0].peak_comfort_mps2,
            off.crossings[0].peak_comfort_mps2,
        );
        // Without the body's damping on the deck the resonant response grows.
        eprintln!("HSI on {p_on:.4}, HSI off (VDLF moving force) {p_off:.4}");
        assert!(p_off > 1.05 * p_on, "{p_off} vs {p_on}");
        if let WalkerModel::MovingForce { dlf, weight_n } = &off.crossings[0].walker {
            assert!((weight_n - 70.8 * 9.81).abs() < 1e-9);
            let want = [0.231, 0.218, 0.112, 0.034];
            for (g, w) in dlf.factors.iter().zip(want) {
                assert!((g - w).abs() < 0.0015, "{:?}", dlf.factors);
            }
        }
    }

    #[test]
    fn damping_switch_sets_the_free_decay_rate() {
        for (top, zeta) in [("", 0.0155), ("damping = { value = 0.010 }", 0.010)] {
            let fs = 1280.0;
            let sc = exact_walk(fs, top);
            let (t, m) = run(&sc, 1);
            let a = m.channel("A11");
            let exit = (1.0 + t.crossings[0].exit_s) * fs;
            let (i0, i1) = ((exit + 0.3 * fs) as usize, (exit + 2.8 * fs) as usize);
            // Local maxima of the decaying response, then a log-linear fit.
            let pts: Vec<(f64, f64)> = (i0..i1)
                .filter(|&i| a[i] > a[i - 1] && a[i] >= a[i + 1] && a[i] > 0.0)
                .map(|i| (i as f64 / fs, a[i].ln()))
                .collect();
            let n = pts.len() as f64;
            let (mx, my) = (
                pts.iter().map(|p| p.0).sum::<f64>() / n,
                pts.iter().map(|p| p.1).sum::<f64>() / n,
            );
            let slope = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>()
                / pts.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>();
            let w = t.true_model.modes[0].omega();
            let got = -slope / w;
            eprintln!("decay fit: zeta {got:.5} (set {zeta})");
            assert!((got / zeta - 1.0).abs() < 0.02, "zeta {got} vs {zeta}");
        }
    }

    #[test]
    fn frequency_shift_moves_the_midspan_peak() {
        let fs = 256.0;
        let cfg = WelchConfig::new(2048);
        let peak = |top: &str| {
            let (t, m) = run(&ambient(fs, 120.0, top, ""), 5);
            (welch(&m.channel("A11"), fs, &cfg).unwrap(), t)
        };
        let (base, tb) = peak("");
        let (shift, ts) = peak("frequency_shift = { value = 0.05 }");
        let df = base.df();
        assert!(
            (base.peak_freq() - 7.66).abs() <= df,
            "{}",
            base.peak_freq()
        );
        let moved = shift.peak_freq() - base.peak_freq();
        eprintln!(
            "frequency shift: moved {moved:.4} Hz, requested {:.4}, bin {df}",
            0.05 * 7.66
        );
        assert!((moved - 0.05 * 7.66).abs() <= df, "moved {moved}");
        assert!((ts.true_model.modes[0].frequency_hz - 1.05 * 7.66).abs() < 1e-12);
        assert_eq!(
            ts.true_model.modes[1], tb.true_model.modes[1],
            "mode 2 untouched"
        );
    }

    #[test]
    fn ambient_level_is_the_requested_one_and_damping_lowers_it() {
        let sc = ambient(128.0, 300.0, "sensor_noise_rms_mps2 = 0.0", "");
        let (t, m) = run(&sc, 9);
        let got = rms(&m.channel("A11"));
        let want = t.ambient[0].true_rms_mps2;
        assert!((want - 0.008).abs() < 1e-12);
        eprintln!(
            "ambient A11 rms {got:.5} vs {want:.5}, A10 {:.5}",
            rms(&m.channel("A10"))
        );
        assert!((got / want - 1.0).abs() < 0.12, "{got} vs {want}");
        // Outer sensors see the torsional modes, the centre line does not.
        let outer = rms(&m.channel("A10"));
        assert!(outer > 1.2 * got, "{outer} vs {got}");
        let sc2 = ambient(128.0, 1.0, "damping = { value = 0.028 }", "");
        let (t2, _) = run(&sc2, 9);
        // Resonant response under white force: RMS ~ zeta^-1/2 (twice zeta).
        let r = t2.ambient[0].true_rms_mps2 / t2.ambient[0].nominal_rms_mps2;
        eprintln!("ambient rms ratio at twice the damping {r:.4}");
        assert!((r - 0.5f64.sqrt()).abs() < 0.05, "{r}");
    }

    #[test]
    fn sensor_gain_scales_exactly_one_channel() {
        let (_, a) = run(&walk(1280.0, 1, "", ""), 4);
        let (_, b) = run(
            &walk(
                1280.0,
                1,
                "",
                "[[sensor_gain]]\nchannel = 'A05'\ngain = 0.8",
            ),
            4,
        );
        assert_eq!(a.blocks.len(), b.blocks.len());
        for id in ["A01", "A04", "A06", "A11", "A18"] {
            assert_eq!(a.channel(id), b.channel(id), "{id} changed");
        }
        let (x, y) = (a.channel("A05"), b.channel("A05"));
        for (p, q) in x.iter().zip(&y) {
            assert!((q - 0.8 * p).abs() <= 1e-6 * p.abs() + 1e-12, "{q} vs {p}");
        }
        assert!(x != y);
    }

    #[test]
    fn off_centre_lane_excites_torsion_at_the_outer_sensors() {
        let tors = |top: &str| {
            let (_, m) = run(&exact_walk(1280.0, top), 1);
            let (l, r, c) = (m.channel("A10"), m.channel("A12"), m.channel("A11"));
            let d: Vec<f64> = l.iter().zip(&r).map(|(a, b)| 0.5 * (b - a)).collect();
            (rms(&d), rms(&c))
        };
        let (t0, c0) = tors("");
        let (t1, c1) = tors("lane_y_m = 0.5");
        eprintln!("torsion rms lane 0: {t0}, lane 0.5: {t1:.5}; A11 rms {c0:.4} / {c1:.4}");
        assert_eq!(t0, 0.0, "centre-lane walker must not excite torsion");
        assert!(t1 > 0.01 * c1, "torsional part {t1} vs centre {c1}");
        // The bending response on the centre line hardly depends on the lane.
        assert!((c1 / c0 - 1.0).abs() < 0.05, "{c1} vs {c0}");
    }

    #[test]
    fn faults_appear_where_planned() {
        let dir = tmpdir("faults");
        let out = dir.join("f.mcap");
        let fs = 512.0;
        let sc = ambient(
            fs,
            8.0,
            "block_samples = 64",
            "[faults]\ngaps = [{ t_s = 2.0, duration_s = 0.5 }]\n\
             nan_runs = [{ channel = 'A07', t_s = 3.0, duration_s = 0.5 }]\n\
             stuck = [{ channel = 'A03', t_s = 4.0, duration_s = 1.0 }]\n\
             clipped = [{ channel = 'A11', t_s = 5.0, duration_s = 2.0, level_mps2 = 0.002 }]",
        );
        let truth = synthesize(&sc, 2, &out).unwrap();
        // 64 samples = 0.125 s: blocks 16..19 start in [2.0, 2.5).
        assert_eq!(truth.faults.dropped_seqs, vec![16, 17, 18, 19]);
        let mut blocks = Vec::new();
        for it in Reader::open(&out).unwrap() {
            if let Item::Accel(b) = it {
                blocks.push(b);
            }
        }
        let seqs: Vec<u64> = blocks.iter().map(|b| b.seq).collect();
        assert_eq!(
            seqs.iter().position(|&s| s == 20),
            Some(16),
            "seq jump 15 -> 20"
        );
        assert_eq!(blocks.len() as u64, truth.n_blocks - 4);
        let col = |id: &str| blocks[0].channels.iter().position(|c| c == id).unwrap();
        let (c7, c3, c11) = (col("A07"), col("A03"), col("A11"));
        let mut stuck_val = None;
        for b in &blocks {
            for k in 0..b.n_samples() {
                let t = (b.sample_time_ns(k) - DEFAULT_START_NS) as f64 * 1e-9;
                let v7 = b.data[k * b.n_channels() + c7];
                assert_eq!(v7.is_nan(), (3.0..3.5).contains(&t), "A07 at {t}");
                for (c, v) in b.data[k * b.n_channels()..(k + 1) * b.n_channels()]
                    .iter()
                    .enumerate()
                {
                    assert!(c == c7 || v.is_finite());
                }
                let v3 = b.data[k * b.n_channels() + c3];
                if (4.0..5.0).contains(&t) {
                    assert_eq!(*stuck_val.get_or_insert(v3), v3, "A03 not stuck at {t}");
                }
                let v11 = b.data[k * b.n_channels() + c11];
                if (5.0..7.0).contains(&t) {
                    assert!(v11.abs() <= 0.002);
                }
            }
        }
        // The clip level is below the signal, so it bites.
        let clipped = blocks.iter().filter(|b| {
            let t = (b.first_sample_ns - DEFAULT_START_NS) as f64 * 1e-9;
            (5.0..7.0).contains(&t) && b.channel(c11).any(|v| v.abs() == 0.002)
        });
        assert!(clipped.count() > 4);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn ensure_generated_makes_missing_files_and_keeps_fresh_ones() {
        let dir = tmpdir("ensure");
        let rp = dir.join("tiny.recipe.toml");
        let recipe =
            "output = 'tiny.mcap'\nseed = 5\n[scenario]\nname = 'tiny'\nsample_rate_hz = 256.0\n\
                      [scenario.campaign]\nkind = 'ambient'\nduration_s = 2.0\n";
        std::fs::write(&rp, recipe).unwrap();
        let out = ensure_generated(&rp).unwrap();
        assert_eq!(out, dir.join("tiny.mcap"));
        let first = std::fs::read(&out).unwrap();
        let t: Truth =
            serde_json::from_slice(&std::fs::read(dir.join("tiny.truth.json")).unwrap()).unwrap();
        assert_eq!(
            t.recipe_hash.as_deref(),
            Some(recipe_hash(&Recipe::from_toml(recipe).unwrap()).as_str())
        );
        // Fresh: not rewritten (a marker appended to the file survives).
        std::fs::write(&out, [first.as_slice(), b"marker"].concat()).unwrap();
        ensure_generated(&rp).unwrap();
        assert!(std::fs::read(&out).unwrap().ends_with(b"marker"));
        // A changed recipe regenerates, deterministically.
        std::fs::write(&rp, recipe.replace("seed = 5", "seed = 6")).unwrap();
        ensure_generated(&rp).unwrap();
        let second = std::fs::read(&out).unwrap();
        assert!(second != first);
        std::fs::write(&rp, recipe).unwrap();
        ensure_generated(&rp).unwrap();
        assert!(std::fs::read(&out).unwrap() == first);
        regenerate(&rp).unwrap();
        assert!(std::fs::read(&out).unwrap() == first);
        // A missing recording is regenerated.
        std::fs::remove_file(&out).unwrap();
        ensure_generated(&rp).unwrap();
        assert!(std::fs::read(&out).unwrap() == first);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A single midspan channel (mode 1 only: the torsional modes vanish on
    /// the centre line) at 128 Hz with a lightly damped mode 1, so that a
    /// PSD peak locates it to ~0.1 % in a few minutes; `env` is the body of
    /// `[environment]`.
    fn env_scenario(dur: f64, env: &str) -> Scenario {
        Scenario::from_toml(&format!(
            r#"
name = "test-environment"
sample_rate_hz = 128.0
block_samples = 128
layout = [{{ id = "A11", x_m = 4.85, y_m = 0.0, axis = "z" }}]
damping = {{ value = 0.003 }}
[campaign]
kind = "ambient"
duration_s = {dur}
mode_rms_mps2 = [0.008, 0.0]
force_lowpass_hz = 20.0
[environment]
{env}
"#
        ))
        .unwrap()
    }

    /// Mode 1's frequency from the signal over [t0, t1): the PSD peak
    /// (64 s segments) refined by a parabola through the log of its bins.
    fn peak_hz(x: &[f64], fs: f64, t0: f64, t1: f64) -> f64 {
        let seg = &x[(t0 * fs) as usize..(t1 * fs) as usize];
        let p = welch(seg, fs, &WelchConfig::new((64.0 * fs) as usize)).unwrap();
        let i = (1..p.values.len() - 1)
            .max_by(|&a, &b| p.values[a].total_cmp(&p.values[b]))
            .unwrap();
        let (a, b, c) = (p.values[i - 1].ln(), p.values[i].ln(), p.values[i + 1].ln());
        p.freqs[i] + 0.5 * (a - c) / (a - 2.0 * b + c) * p.df()
    }

    /// Mean of mode `j`'s true frequency over truth points in [t0, t1).
    fn truth_hz(t: &Truth, j: usize, t0: f64, t1: f64) -> f64 {
        let s: Vec<f64> = t
            .environment
            .as_ref()
            .unwrap()
            .series
            .iter()
            .filter(|p| p.t_s >= t0 && p.t_s < t1)
            .map(|p| p.frequencies_hz[j])
            .collect();
        s.iter().sum::<f64>() / s.len() as f64
    }

    #[test]
    fn environment_is_deterministic_and_changes_only_what_it_means_to() {
        let full = "air_mean_c = 4.0\nair_amplitude_c = 6.0\ndrift_sd_c = 1.0\n\
                    humidity_mean_pct = 70.0\ndeck_sensor = 'deck'\ninterval_s = 10.0\n\
                    stiffness_changes = [{ t_s = 20.0, mode = 1, factor = 0.97 }]";
        let sc = env_scenario(40.0, full);
        let bytes = |seed| {
            generate(&sc, seed, std::io::Cursor::new(Vec::new()))
                .unwrap()
                .1
                .into_inner()
        };
        let (a, b, c) = (bytes(5), bytes(5), bytes(6));
        assert!(a == b, "same seed, different bytes");
        assert!(a != c, "different seed, same bytes");
        // A temperature-independent bridge: the environment adds readings
        // and leaves every sample as it was (same forces, same noise).
        let base = ambient(128.0, 40.0, "", "");
        let flat = Scenario {
            environment: env_scenario(
                40.0,
                "air_mean_c = 4.0\nair_amplitude_c = 6.0\ndrift_sd_c = 1.0\nalpha_per_c = [0.0]",
            )
            .environment,
            ..base.clone()
        };
        let (_, m0) = run(&base, 5);
        let (t1, m1) = run(&flat, 5);
        assert_eq!(m0.blocks, m1.blocks);
        assert!(m0.env.is_empty());
        assert_eq!(m1.env.len(), 1);
        let e = t1.environment.unwrap();
        assert!(e
            .series
            .iter()
            .all(|p| p.frequencies_hz == [7.66, 10.96, 15.01]));
        // The weather moved the air all the same.
        assert!(e.drift_initial_c != 0.0);
    }

    #[test]
    fn frequency_follows_the_structure_temperature() {
        // A one-hour "day" (shorter only for the test), a structure that
        // follows within a minute: mode 1 swings +-3.7 % over 30 minutes.
        let sc = env_scenario(
            3600.0,
            "air_mean_c = 10.0\nair_amplitude_c = 15.0\nair_max_hour = 0.0\nperiod_h = 1.0\n\
             structure_tau_h = 0.0167\nreference_c = 10.0\nnoise_c = 0.0",
        );
        let (t, m) = run(&sc, 3);
        let e = t.environment.as_ref().unwrap();
        // The truth's frequencies are the law applied to its temperatures.
        let env = sc.environment.as_ref().unwrap();
        for p in &e.series {
            let want = 7.66 * (1.0 - 0.0025 * (p.structure_c - 10.0));
            assert!((p.frequencies_hz[0] - want).abs() < 1e-12);
            assert!((env.frequency_factor(0, p.structure_c) * 7.66 - want).abs() < 1e-12);
        }
        let warmest = e
            .series
            .iter()
            .max_by(|a, b| a.structure_c.total_cmp(&b.structure_c))
            .unwrap();
        let coldest = e
            .series
            .iter()
            .min_by(|a, b| a.structure_c.total_cmp(&b.structure_c))
            .unwrap();
        assert!(warmest.structure_c - coldest.structure_c > 25.0);
        let x = m.channel("A11");
        let mut got = Vec::new();
        for p in [warmest, coldest] {
            // 5 minutes around the extreme: the temperature moves < 0.6 degC.
            let (t0, t1) = ((p.t_s - 150.0).max(0.0), (p.t_s + 150.0).min(3599.0));
            let (est, tru) = (peak_hz(&x, 128.0, t0, t1), truth_hz(&t, 0, t0, t1));
            eprintln!(
                "T_s {:.1} degC: mode 1 estimated {est:.4} Hz, truth {tru:.4} Hz ({:+.3} %)",
                p.structure_c,
                100.0 * (est / tru - 1.0)
            );
            assert!((est / tru - 1.0).abs() < 0.003, "{est} vs {tru}");
            got.push((est, tru));
        }
        // The swing itself (7 % here) is found to within a tenth.
        let (de, dt) = (got[1].0 - got[0].0, got[1].1 - got[0].1);
        assert!(dt > 0.5);
        assert!((de / dt - 1.0).abs() < 0.1, "swing {de} vs {dt}");
    }

    #[test]
    fn stiffness_change_shows_in_truth_and_in_the_signal() {
        // Constant temperature at the reference: only the change moves mode 1.
        let sc = env_scenario(
            1200.0,
            "air_mean_c = 10.0\nreference_c = 10.0\n\
             stiffness_changes = [{ t_s = 600.3, mode = 1, factor = 0.97 }]",
        );
        let (t, m) = run(&sc, 8);
        let e = t.environment.as_ref().unwrap();
        assert_eq!(e.changes.len(), 1);
        let c = &e.changes[0];
        // At its own sample, not on the one-second grid.
        assert!((c.t_s - 600.3).abs() < 0.5 / 128.0, "{}", c.t_s);
        assert_eq!((c.mode, c.factor), (1, 0.97));
        assert!((c.frequency_before_hz - 7.66).abs() < 1e-12);
        assert!((c.frequency_after_hz - 7.66 * 0.97f64.sqrt()).abs() < 1e-12);
        for p in &e.series {
            let want = if p.t_s > 600.3 {
                7.66 * 0.97f64.sqrt()
            } else {
                7.66
            };
            assert!((p.frequencies_hz[0] - want).abs() < 1e-12, "{p:?}");
            assert_eq!(p.frequencies_hz[1], 10.96, "mode 2 untouched");
        }
        assert!(t
            .hidden_effects
            .iter()
            .any(|h| h.name == "stiffness_change" && h.value == 0.97));
        let x = m.channel("A11");
        let (before, after) = (
            peak_hz(&x, 128.0, 10.0, 590.0),
            peak_hz(&x, 128.0, 610.0, 1190.0),
        );
        let r = after / before;
        eprintln!(
            "stiffness x 0.97: mode 1 {before:.4} -> {after:.4} Hz, ratio {r:.5} (truth {:.5})",
            0.97f64.sqrt()
        );
        assert!((before / 7.66 - 1.0).abs() < 0.002, "{before}");
        assert!((r / 0.97f64.sqrt() - 1.0).abs() < 0.002, "{r}");
    }

    #[test]
    fn readings_come_at_their_interval_from_their_sensors() {
        let sc = env_scenario(
            95.0,
            "air_mean_c = -3.0\nair_amplitude_c = 4.0\nstart_hour = 23.5\n\
             interval_s = 10.0\ntruth_interval_s = 10.0\nhumidity_mean_pct = 90.0\n\
             deck_sensor = 'deck'",
        );
        let dir = tmpdir("env-readings");
        let out = dir.join("e.mcap");
        let truth = synthesize(&sc, 4, &out).unwrap();
        let e = truth.environment.as_ref().unwrap();
        assert_eq!(
            e.readings,
            [("air".to_string(), 10), ("deck".to_string(), 10)].into()
        );
        let r = Reader::open(&out).unwrap();
        let meta = r
            .metadata()
            .iter()
            .find(|(n, _)| n == crate::record::ENV_METADATA)
            .map(|(_, m)| m.clone())
            .unwrap();
        assert_eq!(meta.keys().collect::<Vec<_>>(), ["air", "deck"]);
        let (mut env, mut last_block_ns) = (Vec::new(), 0);
        for it in r {
            match it {
                Item::Accel(b) => {
                    // No reading after it is logged before it.
                    assert!(env
                        .iter()
                        .all(|x: &EnvReading| x.time_ns <= b.first_sample_ns));
                    last_block_ns = b.first_sample_ns;
                }
                Item::Environment(x) => {
                    assert!(x.time_ns >= last_block_ns, "reading logged late");
                    env.push(x)
                }
                Item::Damage { reason, .. } => panic!("{reason}"),
                _ => {}
            }
        }
        assert_eq!(env.len(), 20);
        for (i, pair) in env.chunks(2).enumerate() {
            let t = DEFAULT_START_NS + i as u64 * 10_000_000_000;
            assert_eq!((pair[0].sensor.as_str(), pair[0].time_ns), ("air", t));
            assert_eq!((pair[1].sensor.as_str(), pair[1].time_ns), ("deck", t));
            assert!(pair[0].humidity_pct.is_some() && pair[1].humidity_pct.is_none());
            // Each reads its own temperature (the truth has a point at every
            // reading), within 5 noise SDs and the 0.01 degC of rounding.
            let p = &e.series[i];
            assert_eq!(p.t_s, i as f64 * 10.0);
            assert!(
                (pair[0].temperature_c - p.air_c).abs() < 0.51,
                "{pair:?} {p:?}"
            );
            assert!(
                (pair[1].temperature_c - p.structure_c).abs() < 1.01,
                "{pair:?} {p:?}"
            );
        }
        // 23:30, the air cooling since 15:00: the lagging deck is still warmer.
        assert!(e.series[0].structure_c > e.series[0].air_c);
        // Truth beside the recording, never in it.
        let bytes = std::fs::read(&out).unwrap();
        let has = |s: &str| bytes.windows(s.len()).any(|w| w == s.as_bytes());
        for key in [
            "structure_c",
            "frequencies_hz",
            "stiffness",
            "reference_c",
            "alpha",
        ] {
            assert!(!has(key), "truth key {key} inside the recording");
        }
        assert!(Reader::open(&out).unwrap().campaign().unwrap().synthetic);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn invalid_environment_settings_name_their_key() {
        let cases = [
            (
                "air_mean_c = 5.0\nstructure_tau_h = -1.0",
                "environment.structure_tau_h",
            ),
            (
                "air_mean_c = 5.0\ninterval_s = 0.0",
                "environment.interval_s",
            ),
            (
                "air_mean_c = 5.0\nstart_hour = 25.0",
                "environment.start_hour",
            ),
            (
                "air_mean_c = 5.0\ndrift_sd_c = -1.0",
                "environment.drift_sd_c",
            ),
            (
                "air_mean_c = 5.0\nalpha_per_c = []",
                "environment.alpha_per_c",
            ),
            (
                "air_mean_c = 5.0\nalpha_per_c = [0.1]",
                "environment.alpha_per_c",
            ),
            (
                "air_mean_c = 5.0\nalpha_per_c = [0.0, 0.0, 0.0, 0.0]",
                "environment.alpha_per_c",
            ),
            (
                "air_mean_c = 5.0\nfreeze_alpha_per_c = [-0.2]",
                "environment.freeze_alpha_per_c",
            ),
            (
                "air_mean_c = 5.0\nhumidity_mean_pct = 120.0",
                "environment.humidity_mean_pct",
            ),
            (
                "air_mean_c = 5.0\nair_sensor = ''",
                "environment.air_sensor",
            ),
            (
                "air_mean_c = 5.0\ndeck_sensor = 'air'",
                "environment.deck_sensor",
            ),
            (
                "air_mean_c = 5.0\nstiffness_changes = [{ t_s = 99.0, mode = 1, factor = 0.9 }]",
                "environment.stiffness_changes.t_s",
            ),
            (
                "air_mean_c = 5.0\nstiffness_changes = [{ t_s = 1.0, mode = 0, factor = 0.9 }]",
                "environment.stiffness_changes.mode",
            ),
            (
                "air_mean_c = 5.0\nstiffness_changes = [{ t_s = 1.0, mode = 4, factor = 0.9 }]",
                "environment.stiffness_changes.mode",
            ),
            (
                "air_mean_c = 5.0\nstiffness_changes = [{ t_s = 1.0, mode = 1, factor = 0.0 }]",
                "environment.stiffness_changes.factor",
            ),
            ("air_mean_c = 60.0", "environment.air_mean_c"),
            // 25 degC below the reference at -2.5 %/degC: 162 % of nominal.
            (
                "air_mean_c = -15.0\nalpha_per_c = [-0.025]",
                "environment.alpha_per_c",
            ),
            ("air_mean_c = 5.0\nstructure_tau = 3.0", "structure_tau"),
            ("air_amplitude_c = 5.0", "air_mean_c"),
        ];
        let head = "name = 'x'\nsample_rate_hz = 128.0\n[campaign]\nkind = 'ambient'\n\
                    duration_s = 60.0\n[environment]\n";
        for (body, key) in cases {
            let e = Scenario::from_toml(&format!("{head}{body}")).unwrap_err();
            eprintln!("{body:?}: {e}");
            assert!(e.to_string().contains(key), "{body:?}: {e}");
        }
        let walking = "name = 'x'\n[campaign]\nkind = 'walking'\n\
                       subjects = [{ id = 'S1', mass_kg = 70.0 }]\n\
                       series = [{ subjects = ['S1'], step_hz = 1.9, speed_mps = 1.3 }]\n\
                       [environment]\nair_mean_c = 5.0";
        let e = Scenario::from_toml(walking).unwrap_err();
        assert!(
            e.to_string().contains("environment: only an ambient"),
            "{e}"
        );
    }

    #[test]
    fn environment_recipes_parse_and_say_synthetic() {
        for name in [
            "temperature-3h",
            "temperature-2days",
            "temperature-change-2days",
        ] {
            let p = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("benches/environment")
                .join(format!("{name}.toml"));
            let text = std::fs::read_to_string(&p).unwrap();
            assert!(text.contains("SYNTHETIC"), "{name}: say SYNTHETIC");
            let r = Recipe::from_toml(&text).unwrap();
            assert_eq!(r.output, format!("{name}.mcap"));
            let e = r.scenario.environment.as_ref().unwrap();
            assert_eq!(
                (r.scenario.sample_rate_hz, r.scenario.layout().len()),
                (256.0, 6)
            );
            assert_eq!(e.stiffness_changes.is_empty(), name == "temperature-2days");
            // The description is in the recording: nothing of the change.
            assert!(!r.scenario.description.contains("stiff"));
        }
    }
}
