//! Simulation speed and recording throughput.
//!
//! * Real-time factor of the excavator with the controller at 1 kHz (target ≥ 200×): the
//!   `line-up` scenario (5 simulated seconds of arm dynamics, hydraulics, sensors, joystick
//!   and controller) beside the same run recording its MCAP and writing its `.npy` trace
//!   (target ≤ 1.3× the bare run) and beside the same seconds of the simulated machine alone
//!   holding its set-points, so the controller's share shows.
//! * Recorder throughput: 20 000 `/machine/joints` messages through [`Recorder`] (JSON
//!   encoding into batches, bounded queue, writer thread, zstd chunks) beside the raw `mcap`
//!   writer with the same chunking and compression fed pre-encoded payloads.
//!
//! `cargo bench -p hydrotwin --bench sim`

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "bench code: a panic is the failure report"
)]

use control_core::machine::Arm;
use control_core::sim::{Environment, MachineSim, Sensors};
use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use hydrotwin::record::{Recorder, Topic, topics};
use hydrotwin::scenario::{self, RunOptions};
use std::collections::BTreeMap;
use std::hint::black_box;

fn real_time_factor(c: &mut Criterion) {
    let line_up = scenario::load("line-up").unwrap();
    let simulated_s = line_up.file.duration_s;
    // One run outside criterion for the factor itself.
    let r = scenario::run(&line_up, &RunOptions::default()).unwrap();
    println!(
        "line-up: {simulated_s} s simulated in {:.4} s: real-time factor {:.0}×",
        r.wall_time_s,
        simulated_s / r.wall_time_s
    );
    let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
    let Arm::Excavator(arm) = machine.arm else {
        panic!("excavator")
    };
    let q0: [f64; 4] = machine.home_rad().try_into().unwrap();
    let mut group = c.benchmark_group("excavator_5_s_at_1_kHz");
    group.sample_size(20);
    group.bench_function("scenario_with_controller", |b| {
        b.iter(|| black_box(scenario::run(&line_up, &RunOptions::default()).unwrap()));
    });
    // Issue 25 item 3: the same run recording its MCAP and writing its trace (as NumPy's
    // `.npy`), against the bare run above.
    let mut fresh = fresh_paths();
    group.bench_function("scenario_recorded_and_traced", |b| {
        b.iter_batched(
            || Removed(vec![fresh("mcap"), fresh("npy")]),
            |files| {
                let recorded = RunOptions {
                    out: Some(files.0[0].clone()),
                    trace: Some(files.0[1].clone()),
                    ..RunOptions::default()
                };
                black_box(scenario::run(&line_up, &recorded).unwrap());
                files
            },
            BatchSize::PerIteration,
        );
    });
    group.bench_function("machine_alone_baseline", |b| {
        b.iter(|| {
            let mut sim = MachineSim::new(
                &machine,
                *arm.chain(),
                q0,
                Environment::empty(0.1),
                Sensors::new(1),
            )
            .unwrap();
            for _ in 0..5000 {
                black_box(sim.measure());
                sim.step(&q0, 1e-3).unwrap();
            }
            black_box(*sim.joints_rad())
        });
    });
    group.finish();
}

/// New file paths in the temporary directory, one a call (`fresh("mcap")`). Each iteration
/// writes new files: ext4 writes a file back at once when it is closed after being truncated
/// and rewritten (`auto_da_alloc`), so rewriting one path every iteration would time the disk.
fn fresh_paths() -> impl FnMut(&str) -> std::path::PathBuf {
    let dir = std::env::temp_dir();
    let mut made = 0u64;
    move |extension| {
        made += 1;
        dir.join(format!(
            "hydrotwin-bench-{}-{made}.{extension}",
            std::process::id()
        ))
    }
}

/// Files an iteration wrote, removed when criterion drops the iteration's output (outside
/// the timing: removing a recording is not part of making it).
struct Removed(Vec<std::path::PathBuf>);

impl Drop for Removed {
    fn drop(&mut self) {
        for path in &self.0 {
            let _ = std::fs::remove_file(path);
        }
    }
}

const MESSAGES: u64 = 20_000;

/// The `k`-th `/machine/joints` message, as a scenario run records it.
fn message(k: u64) -> topics::Joints {
    let x = k as f64 * 1e-3;
    topics::Joints {
        measured_rad: topics::readings(&[x.sin(), 0.4 + 0.1 * x.cos(), -1.7, -0.7]),
        true_rad: Some(topics::readings(&[x.sin(), 0.4, -1.7, -0.7])),
        rate_rad_per_s: Some(topics::readings(&[x.cos(), 0.0, 0.0, 0.0])),
    }
}

fn recorder_throughput(c: &mut Criterion) {
    let mut fresh = fresh_paths();
    // Both are given their messages built beforehand: the recorder encodes them (JSON) on the
    // producer's thread, the raw writer is given the encoded bytes.
    let messages: Vec<topics::Joints> = (0..MESSAGES).map(message).collect();
    let payloads: Vec<Vec<u8>> = messages
        .iter()
        .map(|m| serde_json::to_vec(m).unwrap())
        .collect();
    let mut group = c.benchmark_group("record_20k_joint_messages");
    group.sample_size(10);
    group.throughput(Throughput::Elements(MESSAGES));
    group.bench_function("recorder", |b| {
        b.iter_batched(
            || Removed(vec![fresh("mcap")]),
            |file| {
                let info = hydrotwin::record::RecordingInfo::default();
                let recorder = Recorder::create(&file.0[0], 4096, &info).unwrap();
                for (k, m) in (0..).zip(&messages) {
                    recorder.publish(k * 10_000_000, m).unwrap();
                }
                black_box(recorder.finish().unwrap());
                file
            },
            BatchSize::PerIteration,
        );
    });
    group.bench_function("raw_mcap_writer_baseline", |b| {
        b.iter_batched(
            || Removed(vec![fresh("mcap")]),
            |written| {
                let file = std::io::BufWriter::new(std::fs::File::create(&written.0[0]).unwrap());
                let mut writer = mcap::WriteOptions::new()
                    .compression(Some(mcap::Compression::Zstd))
                    .compression_threads(hydrotwin::record::COMPRESSION_THREADS)
                    .compression_level(hydrotwin::record::COMPRESSION_LEVEL)
                    .chunk_size(Some(hydrotwin::record::CHUNK_BYTES))
                    .profile("")
                    .create(file)
                    .unwrap();
                let schema = serde_json::to_vec(&Topic::Joints.schema()).unwrap();
                let schema_id = writer
                    .add_schema(Topic::Joints.name(), "jsonschema", &schema)
                    .unwrap();
                let channel = writer
                    .add_channel(schema_id, Topic::Joints.name(), "json", &BTreeMap::new())
                    .unwrap();
                for (k, payload) in payloads.iter().enumerate() {
                    let header = mcap::records::MessageHeader {
                        channel_id: channel,
                        sequence: k as u32,
                        log_time: k as u64 * 10_000_000,
                        publish_time: k as u64 * 10_000_000,
                    };
                    writer.write_to_known_channel(&header, payload).unwrap();
                }
                writer.finish().unwrap();
                drop(writer);
                written
            },
            BatchSize::PerIteration,
        );
    });
    group.finish();
}

criterion_group!(benches, real_time_factor, recorder_throughput);
criterion_main!(benches);
