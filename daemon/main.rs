//! The `spanwatch` command line: parses arguments, runs a command from the
//! library, and turns its error into a message and an exit code.

use clap::{Parser, Subcommand};
use spanwatch::cli;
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
}

fn main() -> ExitCode {
    let args = Args::parse();
    let result = match args.command {
        Command::CheckConfig { file } => cli::check_config(&file),
        Command::Replay {
            file,
            config,
            json,
            quiet,
        } => cli::replay(&file, &config, json, quiet),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("spanwatch: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
