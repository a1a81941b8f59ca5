//! `spanwatch run --config F`: the daemon (see `service::run`).
//!
//! Exit codes: 0 after SIGTERM/SIGINT (or a replay's end with
//! `source.at_end = "exit"`); 78 for a bad configuration, including an
//! unreadable or invalid `source.can_layout` file; 66 when the replay input is
//! missing or unreadable; 65 when a replay with `at_end = "exit"` held no
//! usable data at all; 69 (EX_UNAVAILABLE) when something outside the
//! configuration is missing: no CAN support in the kernel (AF_CAN), no such
//! CAN interface, the HTTP address taken, or a live source that stopped, so
//! that systemd's Restart=on-failure retries; 73 when the recording
//! directory or address file cannot be created; 70 for internal errors.

use super::CliError;
use crate::service::run::RunError;
use std::path::Path;

pub fn run(config: &Path) -> Result<(), CliError> {
    crate::service::run::run(config).map_err(|e| match e {
        RunError::Config(c) => CliError::Config(c),
        RunError::ConfigFile { file, reason } => {
            CliError::Config(crate::config::ConfigError::Read { file, reason })
        }
        RunError::NoInput { path, reason } => CliError::NoInput { path, reason },
        RunError::Data { path, reason } => CliError::Data { path, reason },
        RunError::Unavailable(m) => CliError::Unavailable(m),
        RunError::CantCreate(m) => CliError::CantCreate(m),
        RunError::Internal(m) => CliError::Other(m),
    })
}
