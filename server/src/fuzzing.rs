//! Entry points for fuzzing the inputs that come from outside — a WebSocket client's
//! messages, hardware frames, machine descriptions, scenario files — shared by the cargo-fuzz
//! targets in `fuzz/` and by the test that replays their corpora (`server/tests/fuzz_corpus.rs`).
//! Each takes arbitrary bytes and must never panic; each checks what must hold of what it
//! accepts.

use crate::hardware::protocol::{Receiver, decode, encode};

/// A WebSocket client's bytes through every parser they reach (4- and 5-joint sessions).
pub fn ws_client_message(bytes: &[u8]) {
    for dof in [4, 5] {
        let _ = crate::serve::ws::parse_client_bytes(bytes, dof);
    }
}

/// Bytes as hardware frames: one decoded frame encodes back to the same frame; a stream of
/// datagrams (each prefixed by its length byte) goes through the receiving state machine,
/// which counts each datagram once.
pub fn hardware_frames(bytes: &[u8]) {
    if let Ok(frame) = decode(bytes) {
        let again = encode(&frame).map(|b| decode(&b));
        assert!(
            matches!(&again, Ok(Ok(f)) if *f == frame),
            "a decoded frame does not survive encode → decode: {frame:?} → {again:?}"
        );
    }
    let mut receiver = Receiver::default();
    let (mut rest, mut now_ns, mut datagrams) = (bytes, 0u64, 0u64);
    while let Some((&length, tail)) = rest.split_first() {
        let (datagram, next) = tail.split_at(usize::from(length).min(tail.len()));
        let _ = receiver.accept(datagram, now_ns);
        let _ = receiver.health(now_ns);
        datagrams += 1;
        now_ns += 1_000_000;
        rest = next;
    }
    let stats = receiver.stats();
    assert_eq!(
        stats.accepted + stats.stale + stats.invalid,
        datagrams,
        "every datagram is accepted, stale or invalid: {stats:?}"
    );
}

/// Bytes as a machine description (TOML).
pub fn machine_description(bytes: &[u8]) {
    if let Ok(text) = std::str::from_utf8(bytes) {
        let _ = crate::machines::parse("fuzz.toml", text);
    }
}

/// Bytes as a scenario file (TOML).
pub fn scenario_file(bytes: &[u8]) {
    if let Ok(text) = std::str::from_utf8(bytes) {
        let _ = crate::scenario::parse("fuzz.toml", text);
    }
}
