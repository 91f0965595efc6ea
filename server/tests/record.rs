//! MCAP recording: every message read back as written, across all topics; a file cut short
//! stays readable up to its last closed chunk; a full queue drops (real-time) or waits
//! (offline), and says so.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use hydrotwin::record::{FLUSH_EVERY, Recorder, Topic, read};
use serde_json::json;

fn temp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!(
        "hydrotwin-record-{}-{name}.mcap",
        std::process::id()
    ))
}

#[test]
fn messages_read_back_as_written() {
    let path = temp("roundtrip");
    let recorder =
        Recorder::create(&path, 64, &hydrotwin::record::RecordingInfo::default()).unwrap();
    for k in 0..10_000u64 {
        let topic = Topic::ALL[(k % 11) as usize];
        recorder
            .record(
                topic,
                k * 1_000_000,
                &json!({"k": k, "value": [k as f64 * 0.5, -1.0]}),
            )
            .unwrap();
    }
    let summary = recorder.finish().unwrap();
    assert_eq!((summary.messages, summary.dropped), (10_000, 0));
    let recording = read(&path).unwrap();
    assert!(!recording.truncated);
    assert_eq!(recording.messages.len(), 10_000);
    for (k, m) in recording.messages.iter().enumerate() {
        assert_eq!(m.topic, Topic::ALL[k % 11].name());
        assert_eq!(m.log_time_ns, k as u64 * 1_000_000);
        assert_eq!(m.message()["k"], k as u64);
    }
    assert_eq!(
        recording.topic(Topic::Events).count(),
        10_000 / 11 + usize::from(10_000 % 11 > 9)
    );
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_file_cut_short_reads_up_to_its_last_chunk() {
    let path = temp("crash");
    let recorder =
        Recorder::create(&path, 64, &hydrotwin::record::RecordingInfo::default()).unwrap();
    for k in 0..(5 * FLUSH_EVERY) {
        recorder
            .record(
                Topic::Joints,
                k,
                &json!({"measured_rad": [k as f64, 0.0, 0.0, 0.0]}),
            )
            .unwrap();
    }
    recorder.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let cut = temp("crash-cut");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let recording = read(&cut).unwrap();
    assert!(recording.truncated, "the cut is noticed");
    let n = recording.messages.len() as u64;
    assert!(
        (2 * FLUSH_EVERY..5 * FLUSH_EVERY).contains(&n) && n.is_multiple_of(FLUSH_EVERY),
        "{n} messages: whole chunks only"
    );
    for (k, m) in recording.messages.iter().enumerate() {
        assert_eq!(m.message()["measured_rad"][0], k as f64, "a clean prefix");
    }
    std::fs::remove_file(&path).unwrap();
    std::fs::remove_file(&cut).unwrap();
}

#[test]
fn a_full_queue_drops_for_real_time_producers_and_counts() {
    let path = temp("drops");
    let recorder =
        Recorder::create(&path, 1, &hydrotwin::record::RecordingInfo::default()).unwrap();
    let big: Vec<f64> = (0..300).map(f64::from).collect();
    let mut accepted = 0u64;
    for k in 0..5_000u64 {
        accepted += u64::from(recorder.try_record(
            Topic::LoopTiming,
            k,
            &json!({"tick": k, "payload": big}),
        ));
    }
    let summary = recorder.finish().unwrap();
    assert_eq!(summary.messages, accepted);
    assert_eq!(summary.dropped, 5_000 - accepted);
    assert!(summary.dropped > 0, "a one-slot queue cannot keep up");
    assert_eq!(read(&path).unwrap().messages.len() as u64, accepted);
    std::fs::remove_file(&path).unwrap();
}

/// Issue 25 item 2: a real-time producer's messages, fewer than a batch, reach the file in a
/// closed chunk within a second while the recording goes on (the writer takes a batch that
/// has waited), in order; none is lost at the end.
#[test]
fn a_few_messages_reach_the_file_within_a_second_while_recording_goes_on() {
    let path = temp("latency");
    let recorder =
        Recorder::create(&path, 4096, &hydrotwin::record::RecordingInfo::default()).unwrap();
    for k in 0..10u64 {
        assert!(recorder.try_record(Topic::Joints, k, &json!({"k": k})));
    }
    let written = std::time::Instant::now();
    loop {
        let n = read(&path).map_or(0, |r| r.messages.len());
        if n == 10 {
            break;
        }
        assert!(
            written.elapsed() < std::time::Duration::from_secs(1),
            "{n} of 10 messages in the file after a second"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    for k in 10..20u64 {
        assert!(recorder.try_record(Topic::Joints, k, &json!({"k": k})));
    }
    let summary = recorder.finish().unwrap();
    assert_eq!((summary.messages, summary.dropped), (20, 0));
    let recording = read(&path).unwrap();
    let ks: Vec<u64> = recording
        .messages
        .iter()
        .map(|m| m.message()["k"].as_u64().unwrap())
        .collect();
    assert_eq!(ks, (0..20).collect::<Vec<_>>());
    std::fs::remove_file(&path).unwrap();
}
