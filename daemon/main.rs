//! The `spanwatch` command line: parses arguments, runs a command from the
//! library, and turns its error into a message and an exit code.

use clap::{CommandFactory, Parser, Subcommand};
use spanwatch::cli::{self, predict::ModelKind, predict::PredictArgs, synth::SynthArgs};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "spanwatch",
    version,
    about = "Footbridge vibration monitor: comfort, OMA, human-structure interaction",
    after_help = EXIT_CODES
)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

const EXIT_CODES: &str = "Units: SI throughout (m, s, Hz, kg, m/s^2); damping as a ratio.
Configuration: --config FILE, else $SPANWATCH_CONFIG, else /etc/spanwatch/spanwatch.toml,
else the built-in reference bridge (run and check-config need a file).

Exit codes:
  0   ok
  3   replay: the recording was read to the end, its output lists data faults
  64  arguments out of range (the message gives the range)
  65  damaged input or no usable data (what could be used was used and reported)
  66  input missing or a directory
  69  something outside the configuration is missing (no CAN support or interface, HTTP address taken)
  70  internal error (a dead daemon thread)
  73  an output file or directory cannot be created
  78  bad configuration (file, line, key and reason)";

#[derive(Subcommand)]
enum Command {
    /// Validate a configuration file and check what `run` will need (exit 78
    /// with file, key, line and reason).
    CheckConfig {
        /// The file [default: $SPANWATCH_CONFIG, else /etc/spanwatch/spanwatch.toml]
        file: Option<PathBuf>,
    },
    /// Shell completions on stdout (e.g. `spanwatch completions bash >
    /// /etc/bash_completion.d/spanwatch`).
    Completions {
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// The man page (roff) on stdout (`spanwatch man > /usr/local/share/man/man1/spanwatch.1`).
    Man,
    /// Which configuration the commands use, or (`--print-default`) a
    /// commented configuration with every key, for a live site, or
    /// (`--print-deck`) the reference deck as a deck file.
    Config {
        /// Write the commented site template to stdout.
        #[arg(long)]
        print_default: bool,
        /// Write the seed paper's deck as a deck file (`[bridge]
        /// structure`) to stdout, to describe another deck from.
        #[arg(long, conflicts_with = "print_default")]
        print_deck: bool,
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
    },
    /// Run the pipeline over a recording as fast as possible and report.
    Replay {
        /// The recording (MCAP format v1, any writer; a bundled one missing
        /// beside its recipe is generated first).
        file: PathBuf,
        /// Configuration file [default: $SPANWATCH_CONFIG, else
        /// /etc/spanwatch/spanwatch.toml, else the built-in reference bridge]
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// One JSON document on stdout instead of tables.
        #[arg(long)]
        json: bool,
        /// No progress bar even on a terminal.
        #[arg(long)]
        quiet: bool,
        /// Also write an HTML report (tables and figures) to DIR/index.html.
        #[arg(long, value_name = "DIR")]
        report: Option<PathBuf>,
        /// Comfort channel (a channel id of the recording) instead of
        /// [sensors] comfort_channel; chosen and said when the recording
        /// lacks the configured one.
        #[arg(long, value_name = "ID")]
        channel: Option<String>,
    },
    /// Run the monitoring daemon (source, pipeline, recorder, hooks, HTTP).
    Run {
        /// Configuration file [default: $SPANWATCH_CONFIG, else
        /// /etc/spanwatch/spanwatch.toml; the daemon needs a file]
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
    },
    /// Simulate one walker crossing; peak, MTVV and comfort class per sensor.
    Predict {
        #[arg(long, value_enum, default_value = "msda")]
        model: ModelKind,
        /// Walker's total mass (kg, 20-200).
        #[arg(long, default_value_t = 70.8, allow_negative_numbers = true)]
        mass: f64,
        /// Step frequency (Hz, 1.0-3.5).
        #[arg(long, default_value_t = 1.9, allow_negative_numbers = true)]
        step_hz: f64,
        /// Walking speed (m/s, 0.3-6).
        #[arg(long, default_value_t = 1.3, allow_negative_numbers = true)]
        speed: f64,
        /// Transverse position of the walking line (m, 0 = centre, within the deck's half width).
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        lane: f64,
        /// Walk from x = L towards x = 0.
        #[arg(long)]
        backward: bool,
        /// Simulate all of bridge.modes instead of the prediction model.
        #[arg(long)]
        all_modes: bool,
        /// The structure from a modal model file (`spanwatch update --output`):
        /// its first mode, or all of them with --all-modes.
        #[arg(long, value_name = "FILE")]
        structure: Option<PathBuf>,
        /// Configuration file [default: $SPANWATCH_CONFIG, else
        /// /etc/spanwatch/spanwatch.toml, else the built-in reference bridge]
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// One JSON document on stdout instead of tables.
        #[arg(long)]
        json: bool,
        /// Write the time history as CSV to this file.
        #[arg(long)]
        history: Option<PathBuf>,
        /// Also write an HTML report (tables and figures) to DIR/index.html.
        #[arg(long, value_name = "DIR")]
        report: Option<PathBuf>,
        /// Also the HIVOSS / Setra design check for crowds: a traffic class
        /// (TC1-TC5), `all` of them, or a density in pedestrians per m².
        #[arg(long, value_name = "DENSITY", allow_negative_numbers = true)]
        crowd: Option<String>,
    },
    /// Generate a synthetic campaign (the truth simulator) from a recipe or
    /// scenario file, or a bundled recipe name (walking-1.9hz, ambient-10min).
    Synth {
        /// A recipe (NAME.recipe.toml), a scenario file, or a bundled name
        /// (walking-1.9hz, ambient-10min).
        scenario: PathBuf,
        /// Output recording (default: the recipe's).
        #[arg(short, long)]
        output: Option<PathBuf>,
        /// Seed (default: the recipe's).
        #[arg(long)]
        seed: Option<u64>,
        /// Also write the campaign as a candump log of CAN FD sensor-node frames.
        #[arg(long)]
        candump: Option<PathBuf>,
    },
    /// What the daemon's history database holds: OMA results per mode,
    /// temperatures, crossings, alerts (tables, JSON or a report page).
    History {
        /// The database (default: `[history] db` of the configuration).
        #[arg(long)]
        db: Option<PathBuf>,
        /// Configuration file [default: $SPANWATCH_CONFIG, else
        /// /etc/spanwatch/spanwatch.toml, else the built-in reference bridge]
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// From this time (UTC: YYYY-MM-DD, YYYY-MM-DDTHH:MM[:SS]Z, or Unix seconds).
        #[arg(long)]
        from: Option<String>,
        /// Up to this time (inclusive; same forms as --from).
        #[arg(long)]
        to: Option<String>,
        /// One JSON document on stdout instead of tables (every row).
        /// One JSON document on stdout instead of tables.
        #[arg(long)]
        json: bool,
        /// Write an HTML report to DIR/index.html.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// Operational modal analysis (SSI-data, automated mode selection).
    Oma {
        /// The recording (MCAP format v1, any writer; a bundled one missing
        /// beside its recipe is generated first).
        file: PathBuf,
        /// Configuration file [default: $SPANWATCH_CONFIG, else
        /// /etc/spanwatch/spanwatch.toml, else the built-in reference bridge]
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// One JSON document on stdout instead of tables.
        #[arg(long)]
        json: bool,
        /// No progress bar even on a terminal.
        #[arg(long)]
        quiet: bool,
        /// Write the stabilization diagram over the PSD (fig. 4c) as SVG.
        #[arg(long)]
        svg: Option<PathBuf>,
        /// Write an HTML report to DIR/index.html.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Band of interest LO-HI in Hz (e.g. 8-55), instead of [oma.ssi]
        /// freq_min_hz / freq_max_hz; its low edge also sets the derived block rows.
        #[arg(long)]
        band: Option<String>,
        /// Keep the walking trials (/campaign/trial) in the analysis; by
        /// default they are cut out with 5 s either side, as the daemon does.
        #[arg(long)]
        include_forced: bool,
    },
    /// Identify the MSDA walker (HSI model) from a walking campaign (sec. 4.6).
    Identify {
        /// The recording (MCAP format v1, any writer; a bundled one missing
        /// beside its recipe is generated first).
        file: PathBuf,
        /// Configuration file [default: $SPANWATCH_CONFIG, else
        /// /etc/spanwatch/spanwatch.toml, else the built-in reference bridge]
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// One JSON document on stdout instead of tables.
        #[arg(long)]
        json: bool,
        /// Optimiser runs (default: the paper's 100).
        #[arg(long)]
        runs: Option<usize>,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Use every trial, not only those at the most common step frequency.
        #[arg(long)]
        all_trials: bool,
        /// No progress lines even on a terminal.
        #[arg(long)]
        quiet: bool,
        /// Write an HTML report to DIR/index.html.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// Parametric analysis of the identified walker (sec. 5.3).
    Parametric {
        /// Configuration file [default: $SPANWATCH_CONFIG, else
        /// /etc/spanwatch/spanwatch.toml, else the built-in reference bridge]
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// One JSON document on stdout instead of tables.
        #[arg(long)]
        json: bool,
        #[arg(long, default_value_t = 1000)]
        samples: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Write an HTML report to DIR/index.html.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// Global sensitivity of the FE model to table 3's parameters (sec. 4.3.1,
    /// Latin hypercube, Spearman matrix of fig. 8).
    Sensitivity {
        /// Configuration file [default: $SPANWATCH_CONFIG, else
        /// /etc/spanwatch/spanwatch.toml, else the built-in reference bridge]
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// One JSON document on stdout instead of tables.
        #[arg(long)]
        json: bool,
        /// Latin-hypercube samples (10-100000).
        #[arg(long, default_value_t = 1000)]
        samples: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// |rho| at or above which a parameter is influential (0-1; the paper's 0.2).
        #[arg(long, default_value_t = 0.2, allow_negative_numbers = true)]
        threshold: f64,
        /// Threads for the solves (0 = every core); the output does not depend on it.
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Without the deck connection (clamp_slip at its nominal): table 3's 19
        /// parameters alone, as the paper.
        #[arg(long)]
        no_connection: bool,
        /// No progress lines even on a terminal.
        #[arg(long)]
        quiet: bool,
        /// Write an HTML report (heat map, tables) to DIR/index.html.
        #[arg(long, value_name = "DIR")]
        report: Option<PathBuf>,
    },
    /// Update the FE model to the measured modes and sag (sec. 4.3.2, J1 of
    /// eqs. 2-4): tables 4-6, what the data pin down, the updated modal model.
    Update {
        /// Configuration file [default: $SPANWATCH_CONFIG, else
        /// /etc/spanwatch/spanwatch.toml, else the built-in reference bridge]
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Measured modes: an `oma --json` result or {modes: [{frequency_hz, shape: {ID: v}}], sag_mm}
        /// (default: the configuration's [[bridge.modes]] at its sensors, table 1).
        #[arg(long, value_name = "FILE")]
        targets: Option<PathBuf>,
        /// Measured midspan sag (mm; default the static test's 12.8).
        #[arg(long = "sag", value_name = "MM", allow_negative_numbers = true)]
        sag_mm: Option<f64>,
        /// Parameters to update, comma-separated keys (table 3's and clamp_slip;
        /// default the paper's seven and clamp_slip).
        #[arg(long, value_name = "A,B,C")]
        parameters: Option<String>,
        /// The influential parameters of a `sensitivity --json` file (and clamp_slip).
        #[arg(long, value_name = "FILE")]
        parameters_from: Option<PathBuf>,
        /// Without the deck connection (clamp_slip): the paper's parameters alone.
        #[arg(long)]
        no_connection: bool,
        /// J1 weights wf,wm,wd (default the paper's 0.6,0.1,0.3).
        #[arg(long, value_name = "WF,WM,WD")]
        weights: Option<String>,
        /// Seeded runs (1-100; the paper's GA1-GA4: 4).
        #[arg(long, default_value_t = 4)]
        runs: usize,
        #[arg(long, default_value_t = 20)]
        population: usize,
        #[arg(long, default_value_t = 100)]
        generations: usize,
        #[arg(long, value_enum, default_value = "ga")]
        method: MethodArg,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Threads (0 = every core); the output does not depend on it.
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// One JSON document on stdout instead of tables.
        #[arg(long)]
        json: bool,
        /// No progress lines even on a terminal.
        #[arg(long)]
        quiet: bool,
        /// Write an HTML report to DIR/index.html.
        #[arg(long, value_name = "DIR")]
        report: Option<PathBuf>,
        /// Write the updated modal model (JSON) to FILE.
        #[arg(long, value_name = "FILE")]
        output: Option<PathBuf>,
    },
    /// What the embedded model gets wrong on a walking campaign, the cause,
    /// the extended model and its held-out gain.
    Diagnose {
        /// The recording (MCAP format v1, any writer; a bundled one missing
        /// beside its recipe is generated first).
        file: PathBuf,
        /// Embedded walker to start from (mf = ISO moving force).
        #[arg(long, value_enum, default_value = "msda")]
        model: ModelKind,
        /// Configuration file [default: $SPANWATCH_CONFIG, else
        /// /etc/spanwatch/spanwatch.toml, else the built-in reference bridge]
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// One JSON document on stdout instead of tables.
        #[arg(long)]
        json: bool,
        /// No progress lines even on a terminal.
        #[arg(long)]
        quiet: bool,
        /// Write an HTML report to DIR/index.html.
        #[arg(long)]
        report: Option<PathBuf>,
        /// The structure from a modal model file (`spanwatch update
        /// --output`; its first mode) instead of the configuration's.
        #[arg(long, value_name = "FILE")]
        structure: Option<PathBuf>,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum MethodArg {
    Ga,
    De,
}

/// The configuration file a command reads ([`spanwatch::config::discover`]),
/// said on stderr when it was not named with `--config`.
fn config_file(flag: Option<PathBuf>, built_in_ok: bool) -> Result<PathBuf, cli::CliError> {
    let (path, found) = spanwatch::config::discover::locate(flag.as_deref(), built_in_ok)?;
    if let Some(note) = spanwatch::config::discover::note(&path, found) {
        spanwatch::log_notice!("{note}");
    }
    Ok(path)
}

fn dispatch(command: Command) -> Result<(), cli::CliError> {
    use spanwatch::config::discover;
    match command {
        Command::CheckConfig { file } => cli::check_config(&config_file(file, false)?),
        Command::Run { config } => cli::run::run(&config_file(config, false)?),
        Command::Completions { shell } => {
            clap_complete::generate(
                shell,
                &mut Args::command(),
                "spanwatch",
                &mut std::io::stdout(),
            );
            Ok(())
        }
        Command::Man => clap_mangen::Man::new(Args::command())
            .render(&mut std::io::stdout())
            .map_err(|e| cli::CliError::Other(format!("man page: {e}"))),
        Command::Config {
            print_default,
            print_deck,
            config,
        } => {
            if print_default {
                print!("{}", discover::SITE_TEMPLATE_TEXT);
            } else if print_deck {
                print!("{}", spanwatch::config::deck::reference_deck_toml());
            } else {
                let (path, found) = discover::locate(config.as_deref(), true)?;
                let note = discover::note(&path, found)
                    .unwrap_or_else(|| format!("configuration {} (from --config)", path.display()));
                println!("{note}");
            }
            Ok(())
        }
        Command::Replay {
            file,
            config,
            json,
            quiet,
            report,
            channel,
        } => cli::replay::replay_with_report(
            &file,
            &config_file(config, true)?,
            json,
            quiet,
            report.as_deref(),
            channel.as_deref(),
        ),
        Command::Predict {
            model,
            mass,
            step_hz,
            speed,
            lane,
            backward,
            all_modes,
            structure,
            config,
            json,
            history,
            report,
            crowd,
        } => cli::predict(&PredictArgs {
            model,
            mass_kg: mass,
            step_hz,
            speed_mps: speed,
            lane_y_m: lane,
            backward,
            all_modes,
            structure,
            config: config_file(config, true)?,
            json,
            history,
            report,
            crowd,
        }),
        Command::Synth {
            scenario,
            output,
            seed,
            candump,
        } => cli::synth::synth(&SynthArgs {
            scenario,
            output,
            seed,
            candump,
        }),
        Command::History {
            db,
            config,
            from,
            to,
            json,
            report,
        } => cli::history::history(&cli::history::HistoryArgs {
            db: db.as_deref(),
            config: &config_file(config, true)?,
            from: from.as_deref(),
            to: to.as_deref(),
            json,
            report: report.as_deref(),
        }),
        Command::Oma {
            file,
            config,
            json,
            quiet,
            svg,
            report,
            band,
            include_forced,
        } => cli::oma::oma(&cli::oma::OmaArgs {
            file: &file,
            config: &config_file(config, true)?,
            json,
            quiet,
            svg: svg.as_deref(),
            report: report.as_deref(),
            band: band.as_deref(),
            include_forced,
        }),
        Command::Identify {
            file,
            config,
            json,
            runs,
            seed,
            all_trials,
            quiet,
            report,
        } => cli::identify::identify(
            &file,
            &config_file(config, true)?,
            json,
            runs,
            seed,
            all_trials,
            quiet,
            report.as_deref(),
        ),
        Command::Parametric {
            config,
            json,
            samples,
            seed,
            report,
        } => cli::identify::parametric_cmd(
            &config_file(config, true)?,
            json,
            samples,
            seed,
            report.as_deref(),
        ),
        Command::Sensitivity {
            config,
            json,
            samples,
            seed,
            threshold,
            threads,
            no_connection,
            quiet,
            report,
        } => cli::update::sensitivity(&cli::update::SensitivityArgs {
            config: config_file(config, true)?,
            samples,
            seed,
            threshold,
            threads,
            no_connection,
            json,
            quiet,
            report,
        }),
        Command::Update {
            config,
            targets,
            sag_mm,
            parameters,
            parameters_from,
            no_connection,
            weights,
            runs,
            population,
            generations,
            method,
            seed,
            threads,
            json,
            quiet,
            report,
            output,
        } => cli::update::update(&cli::update::UpdateArgs {
            config: config_file(config, true)?,
            targets,
            sag_mm,
            parameters,
            parameters_from,
            no_connection,
            weights,
            runs,
            population,
            generations,
            method: match method {
                MethodArg::Ga => spanwatch::identify::optim::Method::Ga,
                MethodArg::De => spanwatch::identify::optim::Method::De,
            },
            seed,
            threads,
            json,
            quiet,
            report,
            output,
        }),
        Command::Diagnose {
            file,
            model,
            config,
            json,
            quiet,
            report,
            structure,
        } => cli::diagnose(
            &file,
            &config_file(config, true)?,
            model,
            json,
            quiet,
            report.as_deref(),
            structure.as_deref(),
        ),
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    if !matches!(args.command, Command::Run { .. }) {
        // Die quietly on a closed pipe (`spanwatch replay ... | head`) like
        // other command-line tools, instead of panicking in println!. Not the
        // daemon: a hook that exits without reading its stdin, or a closed
        // log pipe, must give it EPIPE on that write, not kill it (systemd
        // would count the signal death as clean and not restart it).
        // SAFETY: called before any thread starts; resets one signal disposition.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    let result = dispatch(args.command);
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            spanwatch::log_err!("{e}");
            ExitCode::from(e.exit_code())
        }
    }
}
