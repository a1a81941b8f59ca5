//! The `spanwatch` command line: parses arguments, runs a command from the
//! library, and turns its error into a message and an exit code.

use clap::{Parser, Subcommand};
use spanwatch::cli::{self, predict::ModelKind, predict::PredictArgs};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "spanwatch",
    version,
    about = "Footbridge vibration monitor: comfort, OMA, human-structure interaction"
)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Validate a configuration file (exit 78 with file, key, line and reason).
    CheckConfig { file: PathBuf },
    /// Run the pipeline over a recording as fast as possible and report.
    Replay {
        file: PathBuf,
        #[arg(long, default_value = cli::DEFAULT_CONFIG)]
        config: PathBuf,
        /// One JSON document on stdout instead of tables.
        #[arg(long)]
        json: bool,
        /// No progress bar even on a terminal.
        #[arg(long)]
        quiet: bool,
    },
    /// Run the monitoring daemon (source, pipeline, recorder, hooks, HTTP).
    Run {
        #[arg(long, default_value = cli::DEFAULT_CONFIG)]
        config: PathBuf,
    },
    /// Simulate one walker crossing; peak, MTVV and comfort class per sensor.
    Predict {
        #[arg(long, value_enum, default_value = "msda")]
        model: ModelKind,
        /// Walker's total mass (kg).
        #[arg(long, default_value_t = 70.8)]
        mass: f64,
        #[arg(long, default_value_t = 1.9)]
        step_hz: f64,
        /// Walking speed (m/s).
        #[arg(long, default_value_t = 1.3)]
        speed: f64,
        /// Transverse position of the walking line (m, 0 = centre).
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        lane: f64,
        /// Walk from x = L towards x = 0.
        #[arg(long)]
        backward: bool,
        /// Simulate all of bridge.modes instead of the prediction model.
        #[arg(long)]
        all_modes: bool,
        #[arg(long, default_value = cli::DEFAULT_CONFIG)]
        config: PathBuf,
        #[arg(long)]
        json: bool,
        /// Write the time history as CSV to this file.
        #[arg(long)]
        history: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    // Die quietly on a closed pipe (`spanwatch replay ... | head`) like other
    // command-line tools, instead of panicking in println!.
    // SAFETY: called before any thread starts; resets one signal disposition.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let args = Args::parse();
    let result = match args.command {
        Command::CheckConfig { file } => cli::check_config(&file),
        Command::Run { config } => cli::run::run(&config),
        Command::Replay {
            file,
            config,
            json,
            quiet,
        } => cli::replay(&file, &config, json, quiet),
        Command::Predict {
            model,
            mass,
            step_hz,
            speed,
            lane,
            backward,
            all_modes,
            config,
            json,
            history,
        } => cli::predict(&PredictArgs {
            model,
            mass_kg: mass,
            step_hz,
            speed_mps: speed,
            lane_y_m: lane,
            backward,
            all_modes,
            config,
            json,
            history,
        }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("spanwatch: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
