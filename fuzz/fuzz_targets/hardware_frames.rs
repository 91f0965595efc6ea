//! Fuzzes `hydrotwin::fuzzing::hardware_frames` (see its doc for what must hold).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    hydrotwin::fuzzing::hardware_frames(data);
});
