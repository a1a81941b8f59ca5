//! Bytes of a connection -> the HTTP request-head parser -> route.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| spanwatch::fuzzing::http_request(data));
