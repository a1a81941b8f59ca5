//! candump logs -> line parser -> frame decoder -> assembler (reference layout).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| spanwatch::fuzzing::candump(data));
