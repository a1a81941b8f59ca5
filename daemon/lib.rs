//! spanwatch: vibration-serviceability monitoring of lightweight footbridges.
//!
//! Pure numerics (`dsp`, `oma`, `model`, `identify`, `comfort`) know nothing of
//! files, sockets or tokio; the shell (`record`, `ingest`, `service`) is thin.
//! See ARCHITECTURE.md for the map.

// `n % k == 0` stays: modules are also built alone in helpers' scratch crates
// pinned to Rust 1.85, where `is_multiple_of` does not exist yet.
#![allow(clippy::manual_is_multiple_of)]

pub mod block;
pub mod campaign;
pub mod cli;
pub mod comfort;
pub mod config;
pub mod dsp;
pub mod identify;
pub mod ingest;
pub mod model;
pub mod oma;
pub mod pipeline;
pub mod record;
pub mod report;
pub mod service;
pub mod synth;
