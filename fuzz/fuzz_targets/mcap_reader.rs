//! MCAP recordings (framing, chunks, metadata, summary, CDR in messages) and,
//! for inputs without the MCAP magic, `/accel` CDR payloads directly.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| spanwatch::fuzzing::mcap_reader(data));
