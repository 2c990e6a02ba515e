#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| { caustic::fuzzing::environment_map(data); });
