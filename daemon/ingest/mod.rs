//! Sources of [`crate::block::AccelBlock`]s: recordings (MCAP, through
//! [`crate::record`]), CAN FD sensor nodes (live SocketCAN and candump logs).

pub mod can;
pub mod candump_source;
pub mod mcap_source;
pub mod source;
