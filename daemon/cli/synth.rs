//! `spanwatch synth SCENARIO -o FILE.mcap --seed N`: the truth simulator to a
//! recording (and optionally a candump log), its truth JSON beside it.

use super::CliError;
use crate::block::AccelBlock;
use crate::campaign::{EnvReading, Trial};
use crate::ingest::can::assemble::{FrameEncoder, TimedFrame};
use crate::ingest::can::candump::{format_line, LogLine};
use crate::ingest::can::CanLayout;
use crate::synth::{self, Sink, SynthError};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Scale of the synthetic sensor nodes' samples (m/s^2 per LSB): i24 at 1 um/s^2
/// spans +-8.4 m/s^2, far above any footbridge response.
pub const CANDUMP_SCALE: f64 = 1e-6;

pub struct SynthArgs {
    pub scenario: PathBuf,
    pub output: Option<PathBuf>,
    pub seed: Option<u64>,
    pub candump: Option<PathBuf>,
}

/// A bundled recipe by name (`walking-1.9hz`) or a path to a recipe or scenario.
fn resolve(scenario: &Path) -> PathBuf {
    if scenario.exists() {
        return scenario.to_path_buf();
    }
    let bundled = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("replay-data")
        .join(format!("{}.recipe.toml", scenario.display()));
    if bundled.exists() {
        bundled
    } else {
        scenario.to_path_buf()
    }
}

fn synth_err(path: &Path, e: SynthError) -> CliError {
    match e {
        SynthError::Invalid { .. } | SynthError::Toml(_) => {
            CliError::Usage(format!("{}: {e}", path.display()))
        }
        other => CliError::Other(format!("{}: {other}", path.display())),
    }
}

pub fn synth(a: &SynthArgs) -> Result<(), CliError> {
    let path = resolve(&a.scenario);
    if !path.exists() {
        return Err(CliError::NoInput {
            path: path.clone(),
            reason: "no such scenario or recipe (bundled: walking-1.9hz, ambient-10min)".into(),
        });
    }
    let (scenario, recipe_seed, recipe_out) =
        synth::load_scenario_file(&path).map_err(|e| synth_err(&path, e))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let recipe_output = recipe_out.map(|o| base.join(o));
    let output = a
        .output
        .clone()
        .or_else(|| recipe_output.clone())
        .ok_or_else(|| CliError::Usage("-o FILE.mcap is needed for a bare scenario".into()))?;
    let seed = a
        .seed
        .or(recipe_seed)
        .ok_or_else(|| CliError::Usage("--seed N is needed for a bare scenario".into()))?;
    let same_as_recipe = recipe_seed == Some(seed)
        && recipe_output
            .as_ref()
            .is_some_and(|r| same_file(r, &output));
    let started = std::time::Instant::now();
    let truth = if same_as_recipe {
        // Through the recipe, so that the truth records its hash and replay
        // does not regenerate the file again.
        synth::regenerate(&path).map_err(|e| synth_err(&path, e))?;
        let text = std::fs::read_to_string(synth::truth_path(&output))
            .map_err(|e| CliError::Other(e.to_string()))?;
        serde_json::from_str::<serde_json::Value>(&text)
            .map_err(|e| CliError::Other(e.to_string()))?
    } else {
        serde_json::to_value(
            synth::synthesize(&scenario, seed, &output).map_err(|e| synth_err(&output, e))?,
        )
        .map_err(|e| CliError::Other(e.to_string()))?
    };
    eprintln!(
        "{}: {} blocks, {:.1} s, {} crossing(s), in {:.1} s; truth in {}",
        output.display(),
        truth["n_blocks"],
        truth["duration_s"].as_f64().unwrap_or(0.0),
        truth["crossings"].as_array().map_or(0, |c| c.len()),
        started.elapsed().as_secs_f64(),
        synth::truth_path(&output).display()
    );
    if let Some(log) = &a.candump {
        write_candump(&scenario, seed, log)?;
        if scenario.environment.is_some() {
            eprintln!(
                "{}: the environmental readings are in the recording only, not in the candump log",
                log.display()
            );
        }
        eprintln!(
            "{}: candump log (CAN FD frames of layout v1, 6 nodes x 3 channels)",
            log.display()
        );
    }
    Ok(())
}

fn same_file(a: &Path, b: &Path) -> bool {
    let canon = |p: &Path| {
        p.parent()
            .and_then(|d| d.canonicalize().ok())
            .map(|d| d.join(p.file_name().unwrap_or_default()))
    };
    a == b || (canon(a).is_some() && canon(a) == canon(b))
}

/// Streams the campaign through the sensor nodes' frame encoder into a
/// `candump -l` log. Trials have no CAN frames: the log carries data only.
/// Blocks holding NaN samples are not sent (lost frames).
pub fn write_candump(scenario: &synth::Scenario, seed: u64, path: &Path) -> Result<(), CliError> {
    let io = |e: std::io::Error| CliError::Other(format!("{}: {e}", path.display()));
    let file = std::fs::File::create(path).map_err(io)?;
    let layout = CanLayout::reference(CANDUMP_SCALE);
    let mut sink = CandumpSink {
        enc: FrameEncoder::new(&layout),
        out: std::io::BufWriter::new(file),
        frames: Vec::new(),
    };
    synth::generate_into(scenario, seed, &mut sink).map_err(|e| synth_err(path, e))?;
    sink.enc
        .flush(&mut sink.frames)
        .map_err(|e| CliError::Other(format!("{}: {e}", path.display())))?;
    sink.drain().map_err(|e| synth_err(path, e))?;
    sink.out.flush().map_err(io)
}

struct CandumpSink {
    enc: FrameEncoder,
    out: std::io::BufWriter<std::fs::File>,
    frames: Vec<TimedFrame>,
}

impl CandumpSink {
    fn drain(&mut self) -> Result<(), SynthError> {
        for f in self.frames.drain(..) {
            let line = LogLine {
                time_ns: f.rx_ns,
                iface: "can0".into(),
                frame: f.frame,
            };
            writeln!(self.out, "{}", format_line(&line))?;
        }
        Ok(())
    }
}

impl Sink for CandumpSink {
    fn block(&mut self, b: &AccelBlock) -> Result<(), SynthError> {
        // A node's ADC gives integers, never NaN: where the scenario injects
        // NaN runs the nodes send nothing, so the log shows lost frames.
        if b.data.iter().any(|v| !v.is_finite()) {
            return Ok(());
        }
        self.enc
            .push_block(b, &mut self.frames)
            .map_err(|e| SynthError::Invalid {
                field: "candump",
                reason: e.to_string(),
            })?;
        self.drain()
    }

    fn trial(&mut self, _: &Trial) -> Result<(), SynthError> {
        Ok(())
    }

    fn environment(&mut self, _: &EnvReading) -> Result<(), SynthError> {
        // Not encoded (yet) as ENVIRONMENT frames: the log carries the
        // acceleration nodes only, and `synth` says so.
        Ok(())
    }
}
