//! Raw CAN FD frames (flags, id, up to 64 data bytes) -> the frame decoder.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| spanwatch::fuzzing::can_frame(data));
