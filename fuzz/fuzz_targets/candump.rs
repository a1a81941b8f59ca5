//! candump logs -> line parser -> frame decoder -> assembler (reference layout).
//! Inputs whose timestamps span more than `CANDUMP_MAX_SPAN_NS` skip the
//! assembler until the known far-future-timestamp bug is fixed (see there).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| spanwatch::fuzzing::candump(data));
