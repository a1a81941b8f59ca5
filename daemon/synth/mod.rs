//! `spanwatch synth`: the project's truth simulator. Pure: it builds blocks,
//! trials and a truth record; the CLI writes them to MCAP and JSON.

pub mod damage;
