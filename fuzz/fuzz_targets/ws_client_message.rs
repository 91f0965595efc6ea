//! Fuzzes `hydrotwin::fuzzing::ws_client_message` (see its doc for what must hold).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    hydrotwin::fuzzing::ws_client_message(data);
});
