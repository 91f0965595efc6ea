//! Fuzzes `hydrotwin::fuzzing::machine_description` (see its doc for what must hold).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    hydrotwin::fuzzing::machine_description(data);
});
