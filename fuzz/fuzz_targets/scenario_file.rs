//! Fuzzes `hydrotwin::fuzzing::scenario_file` (see its doc for what must hold).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    hydrotwin::fuzzing::scenario_file(data);
});
