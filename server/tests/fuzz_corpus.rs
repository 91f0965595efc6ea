//! The fuzz targets' corpora (`fuzz/corpus/TARGET/`: the seeds, and whatever the fuzzers
//! found and was kept) replayed through the same entry points (`hydrotwin::fuzzing`) as
//! ordinary tests: none may panic, and the seeds reach the parsers' accepting paths.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::path::PathBuf;

/// Every file of a target's corpus, sorted by name.
fn corpus(target: &str) -> Vec<(String, Vec<u8>)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz/corpus")
        .join(target);
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(files.len() >= 4, "{}: a seed corpus", dir.display());
    files
        .into_iter()
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect()
}

#[test]
fn the_websocket_corpus_replays() {
    let mut accepted = 0;
    for (name, bytes) in corpus("ws_client_message") {
        hydrotwin::fuzzing::ws_client_message(&bytes);
        if hydrotwin::serve::ws::parse_client_bytes(&bytes, 4) {
            accepted += 1;
        } else {
            assert!(
                name.starts_with("truncated"),
                "seed {name} is refused by every parser"
            );
        }
    }
    assert!(accepted >= 10, "{accepted} seeds accepted");
}

#[test]
fn the_hardware_corpus_replays() {
    let mut decoded = 0;
    for (_, bytes) in corpus("hardware_frames") {
        hydrotwin::fuzzing::hardware_frames(&bytes);
        decoded += usize::from(hydrotwin::hardware::protocol::decode_authenticated(&bytes).is_ok());
    }
    assert!(decoded >= 4, "every frame kind decodes: {decoded}");
}

#[test]
fn the_machine_corpus_replays() {
    let mut loaded = 0;
    for (name, bytes) in corpus("machine_description") {
        hydrotwin::fuzzing::machine_description(&bytes);
        let text = String::from_utf8_lossy(&bytes);
        loaded += usize::from(hydrotwin::machines::parse(&name, &text).is_ok());
    }
    assert!(loaded >= 2, "the built-in machines load: {loaded}");
}

#[test]
fn the_scenario_corpus_replays() {
    let mut loaded = 0;
    for (name, bytes) in corpus("scenario_file") {
        hydrotwin::fuzzing::scenario_file(&bytes);
        let text = String::from_utf8_lossy(&bytes);
        loaded += usize::from(hydrotwin::scenario::parse(&name, &text).is_ok());
    }
    assert!(loaded >= 17, "the built-in scenarios load: {loaded}");
}
