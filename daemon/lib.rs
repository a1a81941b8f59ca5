//! spanwatch: vibration-serviceability monitoring of lightweight footbridges.
//!
//! Pure numerics (`dsp`, `oma`, `model`, `identify`, `comfort`) know nothing of
//! files, sockets or tokio; the shell (`record`, `ingest`, `service`) is thin.
//! See ARCHITECTURE.md for the map.

pub mod block;
pub mod campaign;
pub mod cli;
pub mod comfort;
pub mod config;
pub mod dsp;
pub mod fe;
/// Entry points shared by the fuzz targets (`fuzz/`) and `tests/fuzz_regressions.rs`.
#[doc(hidden)]
pub mod fuzzing;
pub mod history;
pub mod identify;
pub mod ingest;
pub mod model;
pub mod oma;
pub mod pipeline;
pub mod progress;
pub mod record;
pub mod report;
pub mod service;
pub mod synth;
pub mod updating;
pub mod utc;
