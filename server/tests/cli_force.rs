//! `hydrotwin force` and `hydrotwin identify`, run as a process on synthetic recordings.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

mod common;

use control_core::dynamics::{ExcavatorGravity, FellerBuncherGravity, gravity_torques};
use control_core::machine::{Arm, LinkInertia, Machine};
use serde_json::Value;
use std::path::PathBuf;

fn hydrotwin(args: &[&str]) -> (i32, Value) {
    let run = common::run(env!("CARGO_BIN_EXE_hydrotwin"), args);
    (run.code, run.stdout)
}

fn numbers(value: &Value) -> Vec<f64> {
    value
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect()
}

/// One field of each reported parameter.
fn field(out: &Value, key: &str) -> Vec<f64> {
    out["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p[key].as_f64().unwrap())
        .collect()
}

fn list(values: &[f64]) -> String {
    values
        .iter()
        .map(|v| format!("{v:?}"))
        .collect::<Vec<_>>()
        .join(",")
}

struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("hydrotwin-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
    fn file(&self, name: &str, text: &str) -> String {
        let path = self.0.join(name);
        std::fs::write(&path, text).unwrap();
        path.to_str().unwrap().to_owned()
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The pressures (low side 2 MPa) that make each actuator deliver `torques` at q.
fn pressures(machine: &Machine, q: &[f64], torques: &[f64]) -> Vec<f64> {
    (0..q.len())
        .flat_map(|j| {
            machine.actuators[j]
                .pressures_for_torque(q[j], torques[j], 2e6)
                .unwrap()
        })
        .collect()
}

fn gravity(machine: &Machine, q: &[f64]) -> Vec<f64> {
    match machine.arm {
        Arm::Excavator(arm) => {
            let links: [LinkInertia; 4] = machine.links.clone().try_into().unwrap();
            gravity_torques(arm.chain(), &links, &q.try_into().unwrap()).to_vec()
        }
        Arm::FellerBuncher(arm) => {
            let links: [LinkInertia; 5] = machine.links.clone().try_into().unwrap();
            gravity_torques(arm.chain(), &links, &q.try_into().unwrap()).to_vec()
        }
    }
}

#[test]
fn force_is_zero_when_the_pressures_just_hold_the_arm() {
    for id in ["excavator-cat215", "feller-buncher-cat325"] {
        let machine = hydrotwin::machines::load(id).unwrap();
        let q: Vec<f64> = machine.home_rad();
        let holding = pressures(&machine, &q, &gravity(&machine, &q));
        let (code, out) = hydrotwin(&[
            "force",
            "--machine",
            id,
            "--joints",
            &list(&q),
            "--pressures",
            &list(&holding),
        ]);
        assert_eq!(code, 0, "{out}");
        assert!(
            numbers(&out["force"]).iter().all(|f| f.abs() < 1e-6),
            "{id}: {}",
            out["force"]
        );
        assert_eq!(numbers(&out["torques"]).len(), q.len());
        assert!(
            numbers(&out["gravity"])
                .iter()
                .zip(gravity(&machine, &q))
                .all(|(a, b)| (a - b).abs() < 1e-6 * b.abs().max(1.0))
        );
        assert_eq!(numbers(&out["cylinder_forces"]).len(), q.len());
        assert!(out["condition"].as_f64().unwrap() > 1.0);
    }
}

#[test]
fn force_errors_have_their_exit_codes() {
    let q = "0,0.44,-1.75,-0.7";
    let (code, out) = hydrotwin(&[
        "force",
        "--machine",
        "excavator-cat215",
        "--joints",
        q,
        "--pressures",
        "1,2,3",
    ]);
    assert_eq!((code, out["error"]["kind"].as_str()), (2, Some("usage")));
    let (code, out) = hydrotwin(&[
        "force",
        "--machine",
        "excavator-cat215",
        "--joints",
        q,
        "--pressures",
        "1,2,3,4,5,NaN,7,8",
    ]);
    assert_eq!(
        (code, out["error"]["kind"].as_str()),
        (3, Some("invalid_input"))
    );
    let (code, out) = hydrotwin(&[
        "force",
        "--machine",
        "excavator-cat215",
        "--joints",
        "0,0.44,0,-0.7",
        "--pressures",
        "1,2,3,4,5,6,7,8",
    ]);
    assert_eq!(
        (code, out["error"]["kind"].as_str()),
        (3, Some("linkage")),
        "{out}"
    );
    assert!(out["error"]["message"].as_str().unwrap().contains("stick"));
}

/// A static recording: random poses within the limits, held still, no contact.
fn static_recording(machine: &Machine, samples: usize, seed: u64) -> String {
    let mut state = seed;
    let mut uniform = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let n = machine.dof();
    let mut csv = String::from("t");
    for j in 1..=n {
        csv += &format!(",q{j}");
    }
    for j in 1..=n {
        csv += &format!(",p_head{j},p_rod{j}");
    }
    csv += ",note\n";
    for k in 0..samples {
        let q: Vec<f64> = machine
            .joints
            .iter()
            .map(|j| {
                if j.limit.continuous {
                    6.0 * uniform() - 3.0
                } else {
                    j.limit.min_rad + (j.limit.max_rad - j.limit.min_rad) * uniform()
                }
            })
            .collect();
        let p = pressures(machine, &q, &gravity(machine, &q));
        csv += &format!("{},{},{},ignored\n", k as f64 * 0.5, list(&q), list(&p));
    }
    csv
}

#[test]
fn identify_recovers_the_static_parameters_and_writes_a_trace() {
    let dir = TempDir::new("identify");
    for id in ["excavator-cat215", "feller-buncher-cat325"] {
        let machine = hydrotwin::machines::load(id).unwrap();
        let input = dir.file(&format!("{id}.csv"), &static_recording(&machine, 300, 42));
        let trace = dir.0.join(format!("{id}-trace.csv"));
        // Poses held still: the thesis's static regressor alone.
        let (code, out) = hydrotwin(&[
            "identify",
            "--machine",
            id,
            "--input",
            &input,
            "--fit",
            "gravity",
            "--trace",
            trace.to_str().unwrap(),
        ]);
        assert_eq!(code, 0, "{out}");
        let estimate = field(&out, "estimate");
        let truth: Vec<f64> = match machine.arm {
            Arm::Excavator(arm) => {
                let links: [LinkInertia; 4] = machine.links.clone().try_into().unwrap();
                ExcavatorGravity::parameters(arm.chain(), &links)
                    .as_slice()
                    .to_vec()
            }
            Arm::FellerBuncher(arm) => {
                let links: [LinkInertia; 5] = machine.links.clone().try_into().unwrap();
                FellerBuncherGravity::parameters(arm.chain(), &links)
                    .unwrap()
                    .as_slice()
                    .to_vec()
            }
        };
        let scale = truth.iter().map(|v| v * v).sum::<f64>().sqrt();
        for (e, t) in estimate.iter().zip(&truth) {
            assert!(
                (e - t).abs() <= 1e-6 * t.abs().max(1e-3 * scale),
                "{id}: {estimate:?} vs {truth:?}"
            );
        }
        assert_eq!(out["samples"]["accepted"], 300);
        assert_eq!(field(&out, "std").len(), truth.len());
        for (d, t) in field(&out, "described").iter().zip(&truth) {
            assert!((d - t).abs() <= 1e-9 * t.abs().max(1.0), "{d} vs {t}");
        }
        let trace = std::fs::read_to_string(&trace).unwrap();
        let mut lines = trace.lines();
        assert!(lines.next().unwrap().starts_with("sample,t,status,P1,"));
        assert_eq!(lines.count(), 300 - 50 + 1, "one row from the batch fit on");
    }
}

#[test]
fn identify_reports_bad_input_by_line() {
    let dir = TempDir::new("identify-bad");
    let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
    let good = static_recording(&machine, 60, 7);
    let mut lines: Vec<String> = good.lines().map(str::to_owned).collect();
    let run = |name: &str, text: &str| {
        let input = dir.file(name, text);
        hydrotwin(&[
            "identify",
            "--machine",
            "excavator-cat215",
            "--input",
            &input,
        ])
    };
    let header = lines[0].replace("p_rod3", "p_rod_3");
    let (code, out) = run(
        "missing.csv",
        &format!("{header}\n{}", lines[1..].join("\n")),
    );
    assert_eq!((code, out["error"]["kind"].as_str()), (1, Some("input")));
    let message = out["error"]["message"].as_str().unwrap();
    assert!(
        message.contains("line 1") && message.contains("p_rod3"),
        "{message}"
    );

    let original = lines[5].clone();
    let fields: Vec<&str> = original.split(',').collect();
    lines[5] = format!("{},NaN,{}", fields[0], fields[2..].join(","));
    let (code, out) = run("nan.csv", &lines.join("\n"));
    assert_eq!(code, 1);
    assert!(
        out["error"]["message"].as_str().unwrap().contains("line 6"),
        "{out}"
    );

    lines[5] = original.clone();
    let fields: Vec<&str> = lines[9].split(',').collect();
    lines[9] = format!("0.1,{}", fields[1..].join(","));
    let (code, out) = run("unsorted.csv", &lines.join("\n"));
    assert_eq!(code, 1);
    let message = out["error"]["message"].as_str().unwrap();
    assert!(
        message.contains("line 10") && message.contains("does not increase"),
        "{message}"
    );

    let (code, out) = run(
        "short.csv",
        &good.lines().take(20).collect::<Vec<_>>().join("\n"),
    );
    assert_eq!(
        (code, out["error"]["kind"].as_str()),
        (1, Some("identification")),
        "{out}"
    );
    let (code, out) = hydrotwin(&[
        "identify",
        "--machine",
        "excavator-cat215",
        "--input",
        "/nonexistent/data.csv",
    ]);
    assert_eq!((code, out["error"]["kind"].as_str()), (1, Some("input")));
    // The thesis's static fit has no inertia to give a dynamic set; a set that cannot be
    // written is an error naming its path.
    let input = dir.file("held.csv", &good);
    let (code, out) = hydrotwin(&[
        "identify",
        "--machine",
        "excavator-cat215",
        "--input",
        &input,
        "--fit",
        "gravity",
        "--model",
        "dynamic",
    ]);
    assert_eq!(
        (code, out["error"]["kind"].as_str()),
        (2, Some("usage")),
        "{out}"
    );
    let (code, out) = hydrotwin(&[
        "identify",
        "--machine",
        "excavator-cat215",
        "--input",
        &input,
        "--fit",
        "gravity",
        "--out",
        "/nonexistent/dir/set.json",
    ]);
    assert_eq!(code, 1, "{out}");
    assert!(
        out["error"]["message"]
            .as_str()
            .unwrap()
            .contains("/nonexistent/dir/set.json"),
        "{out}"
    );
}

#[test]
fn identify_the_dynamic_model_from_a_moving_recording() {
    use control_core::dynamics::{JointMotion, RigidBody};
    let dir = TempDir::new("identify-dynamic");
    let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
    let Arm::Excavator(arm) = machine.arm else {
        panic!("excavator")
    };
    let links: [LinkInertia; 4] = machine.links.clone().try_into().unwrap();
    let body = RigidBody::from_links(*arm.chain(), &links);
    let home: [f64; 4] = machine.home_rad().try_into().unwrap();
    let (amplitude, rate) = ([0.6, 0.25, 0.35, 0.4], [0.5, 0.8, 1.1, 1.4]);
    let mut csv =
        String::from("t,q1,q2,q3,q4,p_head1,p_rod1,p_head2,p_rod2,p_head3,p_rod3,p_head4,p_rod4\n");
    let mut torque_sq = [0.0; 4];
    let samples = 4000;
    for k in 0..samples {
        let t = k as f64 * 0.005;
        let mut m = JointMotion::at_rest(home);
        for j in 0..4 {
            let (s, c) = (rate[j] * t).sin_cos();
            m.q_rad[j] += amplitude[j] * s;
            m.qd_rad_per_s[j] = amplitude[j] * rate[j] * c;
            m.qdd_rad_per_s2[j] = -amplitude[j] * rate[j] * rate[j] * s;
        }
        let tau = body.torques(&m);
        for j in 0..4 {
            torque_sq[j] += tau[j] * tau[j] / samples as f64;
        }
        csv += &format!(
            "{t},{},{}\n",
            list(&m.q_rad),
            list(&pressures(&machine, &m.q_rad, &tau))
        );
    }
    let input = dir.file("moving.csv", &csv);
    let identify = |extra: &[&str]| {
        let mut args = vec![
            "identify",
            "--machine",
            "excavator-cat215",
            "--input",
            &input,
        ];
        args.extend_from_slice(extra);
        let (code, out) = hydrotwin(&args);
        assert_eq!(code, 0, "{out}");
        out
    };
    // Exact samples at 200 Hz: a narrow smoothing loses nothing to noise.
    let out = identify(&["--model", "dynamic", "--smoothing-s", "0.025"]);
    assert_eq!(out["model"], "dynamic");
    assert_eq!(out["parameters"].as_array().unwrap().len(), 52);
    assert_eq!(out["parameters"][0]["name"], "link1.m");
    assert_eq!(out["parameters"][51]["name"], "actuator4.offset");
    let rms = numbers(&out["residuals"]["rms"]);
    for j in 0..4 {
        assert!(
            rms[j] < 0.01 * torque_sq[j].sqrt(),
            "joint {}: residual {} N·m of {} N·m",
            j + 1,
            rms[j],
            torque_sq[j].sqrt()
        );
    }
    // The static parameters from the full fit are the description's (the recording is
    // exact); the thesis's static fit of the same motion reads inertia as gravity.
    let truth = ExcavatorGravity::parameters(arm.chain(), &links);
    let full = identify(&["--smoothing-s", "0.025"]);
    assert_eq!(full["model"], "static");
    assert_eq!(full["fit"], "full");
    // Within 0.1 % (20 N·m near 0), or within 3σ where this short recording (the boom
    // swings ±14°) hardly tells the boom's weight from a force offset at its rod.
    let std = field(&full, "std");
    for ((e, t), s) in field(&full, "estimate").iter().zip(truth.iter()).zip(&std) {
        assert!(
            (e - t).abs() <= (1e-3 * t.abs() + 20.0).max(3.0 * s),
            "{e} vs {t} (σ {s}): {full}"
        );
    }
    assert!(std[4] < 0.002 * truth[4], "{std:?}");
    let gravity = identify(&["--every", "20", "--fit", "gravity"]);
    assert_eq!(gravity["samples"]["used"], 200);
    let worst = field(&gravity, "estimate")
        .iter()
        .zip(truth.iter())
        .map(|(e, t)| (e - t).abs() / t.abs().max(1e3))
        .fold(0.0, f64::max);
    assert!(worst > 0.05, "the gravity fit of motion is off: {worst}");
    // What each model leaves unexplained: the static model misses the inertia.
    let left = |v: &Value| numbers(&v["torque_error_rms_nm"]);
    assert!(left(&full)[3] > 10.0 * left(&out)[3]);
    // A smoothing width that is no width is a usage error naming its flag; a derivative
    // smoothing too narrow for the sampling (±8 ms holds 3 of these 5 ms samples) says so.
    for (flag, width, exit, kind) in [
        ("--smoothing-s", "0", 2, "usage"),
        ("--derivative-smoothing-s", "NaN", 2, "usage"),
        ("--derivative-smoothing-s", "0.002", 1, "identification"),
    ] {
        let args = [
            "identify",
            "--machine",
            "excavator-cat215",
            "--input",
            &input,
            flag,
            width,
        ];
        let (code, out) = hydrotwin(&args);
        assert_eq!(
            (code, out["error"]["kind"].as_str()),
            (exit, Some(kind)),
            "{out}"
        );
        let message = out["error"]["message"].as_str().unwrap();
        assert!(message.contains(flag), "{message}");
    }
}
