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
//! Both ratios are also printed from runs of the two sides in alternation (`a b`, `b a`, …,
//! [`interleaved`]): this VM's speed moves by up to 1.7× in phases of a fraction of a
//! second to seconds, and criterion times one side for seconds before the other.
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
    let fresh = fresh_paths();
    let recorded = |files: &[std::path::PathBuf]| RunOptions {
        out: Some(files[0].clone()),
        trace: Some(files[1].clone()),
        ..RunOptions::default()
    };
    interleaved(
        11,
        || {
            timed_ms(&fresh, &["mcap", "npy"], |files| {
                black_box(scenario::run(&line_up, &recorded(files)).unwrap());
            })
        },
        || {
            timed_ms(&fresh, &[], |_| {
                black_box(scenario::run(&line_up, &RunOptions::default()).unwrap());
            })
        },
    )
    .print(
        "line-up recorded and traced against the bare run",
        "the recorded run's time over the bare run's",
        |recorded, bare| recorded / bare,
    );
    group.bench_function("scenario_recorded_and_traced", |b| {
        b.iter_batched(
            || Removed(vec![fresh("mcap"), fresh("npy")]),
            |files| {
                black_box(scenario::run(&line_up, &recorded(&files.0)).unwrap());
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
fn fresh_paths() -> impl Fn(&str) -> std::path::PathBuf {
    let dir = std::env::temp_dir();
    let made = std::cell::Cell::new(0u64);
    move |extension| {
        made.set(made.get() + 1);
        dir.join(format!(
            "hydrotwin-bench-{}-{}.{extension}",
            std::process::id(),
            made.get()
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

/// Records `messages` through [`Recorder`] into `path`.
fn record_through_recorder(messages: &[topics::Joints], path: &std::path::Path) {
    let info = hydrotwin::record::RecordingInfo::default();
    let recorder = Recorder::create(path, 4096, &info).unwrap();
    for (k, m) in (0..).zip(messages) {
        recorder.publish(k * 10_000_000, m).unwrap();
    }
    black_box(recorder.finish().unwrap());
}

/// Writes the encoded `payloads` into `path` with the raw `mcap` writer: the recorder's
/// chunking and compression, one channel.
fn record_raw(payloads: &[Vec<u8>], path: &std::path::Path) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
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
}

fn recorder_throughput(c: &mut Criterion) {
    let fresh = fresh_paths();
    // Both are given their messages built beforehand: the recorder encodes them (JSON) on the
    // producer's thread, the raw writer is given the encoded bytes.
    let messages: Vec<topics::Joints> = (0..MESSAGES).map(message).collect();
    let payloads: Vec<Vec<u8>> = messages
        .iter()
        .map(|m| serde_json::to_vec(m).unwrap())
        .collect();
    let pairs = interleaved(
        15,
        || {
            timed_ms(&fresh, &["mcap"], |files| {
                record_through_recorder(&messages, &files[0]);
            })
        },
        || timed_ms(&fresh, &["mcap"], |files| record_raw(&payloads, &files[0])),
    );
    pairs.print(
        "recorder against the raw writer, 20 000 messages",
        "the recorder's throughput over the raw writer's (raw ms / recorder ms)",
        |recorder, raw| raw / recorder,
    );
    let mut group = c.benchmark_group("record_20k_joint_messages");
    group.sample_size(10);
    group.throughput(Throughput::Elements(MESSAGES));
    group.bench_function("recorder", |b| {
        b.iter_batched(
            || Removed(vec![fresh("mcap")]),
            |file| {
                record_through_recorder(&messages, &file.0[0]);
                file
            },
            BatchSize::PerIteration,
        );
    });
    group.bench_function("raw_mcap_writer_baseline", |b| {
        b.iter_batched(
            || Removed(vec![fresh("mcap")]),
            |file| {
                record_raw(&payloads, &file.0[0]);
                file
            },
            BatchSize::PerIteration,
        );
    });
    group.finish();
}

/// `work` on fresh paths with `extensions` (removed after, outside the timing), its wall
/// time in ms.
fn timed_ms(
    fresh: &impl Fn(&str) -> std::path::PathBuf,
    extensions: &[&str],
    work: impl FnOnce(&[std::path::PathBuf]),
) -> f64 {
    let files = Removed(extensions.iter().map(|e| fresh(e)).collect());
    let start = std::time::Instant::now();
    work(&files.0);
    start.elapsed().as_secs_f64() * 1e3
}

/// Two ways of doing one piece of work, timed in alternation — `a b`, `b a`, `a b`, … — so
/// that this VM's slow and fast phases, which last seconds, fall on both alike. Criterion
/// times one function for seconds and then the other, and a phase that changes between them
/// moves their ratio by up to 2× (0.55× and 1.07× for the recorder in one hour).
struct Interleaved {
    a_ms: Vec<f64>,
    b_ms: Vec<f64>,
}

fn interleaved(
    pairs: usize,
    mut a: impl FnMut() -> f64,
    mut b: impl FnMut() -> f64,
) -> Interleaved {
    // One of each first, untimed: the first run of each builds what it caches.
    a();
    b();
    let (mut a_ms, mut b_ms) = (Vec::new(), Vec::new());
    for k in 0..pairs {
        if k % 2 == 0 {
            a_ms.push(a());
            b_ms.push(b());
        } else {
            b_ms.push(b());
            a_ms.push(a());
        }
    }
    Interleaved { a_ms, b_ms }
}

fn median(values: &[f64]) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    sorted[sorted.len() / 2]
}

impl Interleaved {
    /// Prints both medians and the median, lowest and highest of `ratio(a, b)` over the pairs.
    fn print(&self, what: &str, ratio_is: &str, ratio: impl Fn(f64, f64) -> f64) {
        let ratios: Vec<f64> = self
            .a_ms
            .iter()
            .zip(&self.b_ms)
            .map(|(&a, &b)| ratio(a, b))
            .collect();
        let (lowest, highest) = ratios
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &r| {
                (lo.min(r), hi.max(r))
            });
        println!(
            "{what}, {} interleaved pairs: median {:.2} ms against {:.2} ms; {ratio_is}: \
             median {:.3} ({lowest:.3}–{highest:.3})",
            ratios.len(),
            median(&self.a_ms),
            median(&self.b_ms),
            median(&ratios),
        );
    }
}

criterion_group!(benches, real_time_factor, recorder_throughput);
criterion_main!(benches);
