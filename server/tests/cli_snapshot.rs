//! `hydrotwin snapshot`: a PNG of the asked size at given joints or at a moment of a
//! recording (with its overlays); bad arguments exit 2 with the reason. Without a graphics
//! adapter the command exits 1 (`render`); that fails the test when `CI` is set.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use serde_json::Value;
use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_hydrotwin");

fn run(args: &[&str]) -> (i32, Value) {
    let out = Command::new(BIN).args(args).output().unwrap();
    let value = serde_json::from_slice(&out.stdout).unwrap_or(Value::Null);
    (out.status.code().unwrap_or(-1), value)
}

fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[1..4], b"PNG");
    (
        u32::from_be_bytes(b[16..20].try_into().unwrap()),
        u32::from_be_bytes(b[20..24].try_into().unwrap()),
    )
}

#[test]
fn snapshots_from_joints_and_from_a_recording() {
    let dir = std::env::temp_dir().join(format!("hydrotwin-snapshot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("pose.png");
    let out_s = out.to_str().unwrap();
    let (code, v) = run(&[
        "snapshot",
        "--machine",
        "excavator-cat215",
        "--joints",
        "0,0.3,-1.2,-1.0",
        "--camera",
        "side",
        "--size",
        "320x180",
        "--out",
        out_s,
    ]);
    if code == 1 && v["error"]["kind"] == "render" && std::env::var_os("CI").is_none() {
        eprintln!("skipped: {}", v["error"]["message"]);
        return;
    }
    assert_eq!(code, 0, "{v}");
    assert_eq!(png_size(&out), (320, 180));
    assert!(v["adapter"].as_str().is_some());

    // From a recording: the line-up scenario's state 2.5 s in.
    let mcap = dir.join("line-up.mcap");
    let (code, v) = run(&[
        "sim",
        "run",
        "--scenario",
        "line-up",
        "--out",
        mcap.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{v}");
    let recorded = dir.join("recorded.png");
    let (code, v) = run(&[
        "snapshot",
        "--machine",
        "excavator-cat215",
        "--mcap",
        mcap.to_str().unwrap(),
        "--t",
        "2.5",
        "--size",
        "400x300",
        "--out",
        recorded.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{v}");
    assert_eq!(png_size(&recorded), (400, 300));

    for (args, expected) in [
        (
            vec!["--joints", "0,0.3,-1.2,-1.0", "--camera", "fisheye"],
            "--camera",
        ),
        (
            vec!["--joints", "0,0.3,-1.2,-1.0", "--size", "wide"],
            "--size",
        ),
        (vec!["--joints", "0,0.3,-1.2,-1.0", "--size", "8x8"], "size"),
        (vec!["--joints", "0,0.3"], "4 finite angles"),
        (vec![], "--joints"),
    ] {
        let mut all = vec!["snapshot", "--machine", "excavator-cat215", "--out", out_s];
        all.extend(args.iter());
        let (code, v) = run(&all);
        assert_eq!(code, 2, "{args:?}: {v}");
        assert!(
            v["error"]["message"].as_str().unwrap().contains(expected),
            "{args:?}: {v}"
        );
    }
    let (code, _) = run(&[
        "snapshot",
        "--machine",
        "excavator-cat215",
        "--mcap",
        "/nonexistent.mcap",
        "--t",
        "1",
        "--out",
        out_s,
    ]);
    assert_eq!(code, 1);
    let _ = std::fs::remove_dir_all(&dir);
}
