//! The one pipeline shared by the daemon and the replay tools: blocks in,
//! events out.

pub mod crossings;
pub mod faults;
