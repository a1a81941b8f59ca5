//! Configuration text -> `Config::parse` (Ok or ConfigError, never a panic).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| spanwatch::fuzzing::config(data));
