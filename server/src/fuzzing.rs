//! Entry points for fuzzing the inputs that come from outside — a WebSocket client's
//! messages, hardware frames, machine descriptions, scenario files — shared by the cargo-fuzz
//! targets in `fuzz/` and by the test that replays their corpora (`server/tests/fuzz_corpus.rs`).
//! Each takes arbitrary bytes and must never panic; each checks what must hold of what it
//! accepts.

use hydrotwin_hardware::protocol::{
    Carries, LinkEnd, LinkKey, MAC_BYTES, decode, decode_authenticated, encode, encode_into,
};

/// A WebSocket client's bytes through every parser they reach (4- and 5-joint sessions).
pub fn ws_client_message(bytes: &[u8]) {
    for dof in [4, 5] {
        let _ = hydrotwin_serve::ws::parse_client_bytes(bytes, dof);
    }
}

/// Bytes as hardware frames: authenticated bytes (the fuzzer cannot forge a MAC, so the
/// parser behind it is fuzzed directly) decode to a frame that encodes and decodes back to
/// itself; the bytes as datagrams (each prefixed by its length byte) and the same datagrams
/// each sealed with the link's key go through one end of a link, which counts each once.
pub fn hardware_frames(bytes: &[u8]) {
    let key = LinkKey::new([7; 32]);
    if let Ok(frame) = decode_authenticated(bytes) {
        let again = encode(&frame, &key).map(|b| decode(&b, &key));
        assert!(
            matches!(&again, Ok(Ok(f)) if *f == frame),
            "a decoded frame does not survive encode → decode: {frame:?} → {again:?}"
        );
    }
    let mut end = LinkEnd::new(key.clone(), Carries::Sensor(4), 1);
    let (mut rest, mut now_ns, mut datagrams) = (bytes, 0u64, 0u64);
    let mut sealed = Vec::new();
    while let Some((&length, tail)) = rest.split_first() {
        let (datagram, next) = tail.split_at(usize::from(length).min(tail.len()));
        let _ = end.accept(datagram, now_ns);
        datagrams += 1;
        if datagram.len() > MAC_BYTES {
            // The datagram as an authenticated frame of the peer, when it parses as one.
            let body = &datagram[..datagram.len() - MAC_BYTES];
            if let Ok(frame) = decode_authenticated(body)
                && encode_into(&frame, &key, &mut sealed).is_ok()
            {
                let _ = end.accept(&sealed, now_ns);
                datagrams += 1;
            }
        }
        let _ = end.health(now_ns);
        now_ns += 1_000_000;
        rest = next;
    }
    let stats = end.stats();
    assert_eq!(
        stats.accepted + stats.stale + stats.invalid + stats.hellos,
        datagrams,
        "every datagram is accepted, stale, invalid or a hello: {stats:?}"
    );
}

/// Bytes as a machine description (TOML).
pub fn machine_description(bytes: &[u8]) {
    if let Ok(text) = std::str::from_utf8(bytes) {
        let _ = hydrotwin_sim::machines::parse("fuzz.toml", text);
    }
}

/// Bytes as a scenario file (TOML).
pub fn scenario_file(bytes: &[u8]) {
    if let Ok(text) = std::str::from_utf8(bytes) {
        let _ = hydrotwin_sim::scenario::parse("fuzz.toml", text);
    }
}
