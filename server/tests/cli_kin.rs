//! `hydrotwin kin`: the binary's JSON, exit codes and round trips, run as a process.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test and bench code: a panic is the failure report"
)]

mod common;

use serde_json::{Value, json};
use std::process::Command;

use common::Run;

fn hydrotwin(args: &[&str]) -> Run {
    common::run(env!("CARGO_BIN_EXE_hydrotwin"), args)
}

fn numbers(value: &Value) -> Vec<f64> {
    value
        .as_array()
        .expect("array")
        .iter()
        .map(|v| v.as_f64().expect("number"))
        .collect()
}

fn joint_arg(q: &[f64]) -> String {
    q.iter()
        .map(|v| format!("{v:?}"))
        .collect::<Vec<_>>()
        .join(",")
}

fn error_kind(run: &Run) -> &str {
    run.stdout["error"]["kind"].as_str().unwrap_or("<none>")
}

#[test]
fn fk_prints_the_tool_frame_and_cylindrical_coordinates() {
    let run = hydrotwin(&[
        "kin",
        "fk",
        "--machine",
        "excavator-cat215",
        "--joints",
        "0.3,0.4,-1.7,-0.6",
    ]);
    assert_eq!(run.code, 0, "{}", run.stderr);
    let p = numbers(&run.stdout["tool"]["position"]);
    let rotation = run.stdout["tool"]["rotation"].as_array().unwrap();
    assert_eq!((p.len(), rotation.len()), (3, 3));
    let c = &run.stdout["cylindrical"];
    let (r, theta, z) = (
        c["r"].as_f64().unwrap(),
        c["theta"].as_f64().unwrap(),
        c["z"].as_f64().unwrap(),
    );
    assert!(
        (r - p[0].hypot(p[1])).abs() < 1e-12
            && (theta - p[1].atan2(p[0])).abs() < 1e-12
            && z == p[2]
    );
    // The rotation is orthonormal.
    let rows: Vec<Vec<f64>> = rotation.iter().map(numbers).collect();
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| rows[i][k] * rows[j][k]).sum();
            assert!((dot - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
        }
    }
}

#[test]
fn excavator_ik_round_trips_through_fk_with_negative_numbers_and_tool_offsets() {
    let q = [-0.7, 0.35, -1.9, -0.45];
    let fk = hydrotwin(&[
        "kin",
        "fk",
        "--machine",
        "excavator-cat215",
        "--joints",
        &joint_arg(&q),
    ]);
    assert_eq!(fk.code, 0, "{}", fk.stderr);
    let c = &fk.stdout["cylindrical"];
    let target =
        json!({"r": c["r"], "theta": c["theta"], "z": c["z"], "bucket_angle": q[1] + q[2] + q[3]});
    let ik = hydrotwin(&[
        "kin",
        "ik",
        "--machine",
        "excavator-cat215",
        "--target",
        &target.to_string(),
        "--seed",
        &joint_arg(&q),
    ]);
    assert_eq!(ik.code, 0, "{:?} {}", ik.stdout, ik.stderr);
    let first = numbers(&ik.stdout["solutions"][0]["joints"]);
    assert!(
        first.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-9),
        "{first:?} vs {q:?}"
    );

    let back = hydrotwin(&[
        "kin",
        "fk",
        "--machine",
        "excavator-cat215",
        "--joints",
        &joint_arg(&first),
    ]);
    for key in ["r", "theta", "z"] {
        let (a, b) = (
            back.stdout["cylindrical"][key].as_f64().unwrap(),
            c[key].as_f64().unwrap(),
        );
        assert!((a - b).abs() < 1e-9, "{key}: {a} vs {b}");
    }

    // The bucket tip offset (a4, 0) is the default.
    let mut with_offset = target.clone();
    with_offset["tool_offset"] = json!([1.4, 0.0]);
    let explicit = hydrotwin(&[
        "kin",
        "ik",
        "--machine",
        "excavator-cat215",
        "--target",
        &with_offset.to_string(),
        "--seed",
        &joint_arg(&q),
    ]);
    let explicit = numbers(&explicit.stdout["solutions"][0]["joints"]);
    assert!(
        explicit
            .iter()
            .zip(&first)
            .all(|(a, b)| (a - b).abs() < 1e-12),
        "{explicit:?} vs {first:?}"
    );
}

#[test]
fn the_seed_selects_the_nearest_solution_first() {
    let target = json!({"r": 6.0, "theta": 0.2, "z": 0.5, "bucket_angle": -1.2}).to_string();
    let all = hydrotwin(&[
        "kin",
        "ik",
        "--machine",
        "excavator-cat215",
        "--target",
        &target,
        "--ignore-limits",
    ]);
    assert_eq!(all.code, 0);
    let solutions = all.stdout["solutions"].as_array().unwrap();
    assert_eq!(solutions.len(), 2, "both elbows without limits");
    let elbow_down = numbers(&solutions[1]["joints"]);
    let reseeded = hydrotwin(&[
        "kin",
        "ik",
        "--machine",
        "excavator-cat215",
        "--target",
        &target,
        "--ignore-limits",
        "--seed",
        &joint_arg(&elbow_down),
    ]);
    assert_eq!(
        numbers(&reseeded.stdout["solutions"][0]["joints"]),
        elbow_down
    );
    let limited = hydrotwin(&[
        "kin",
        "ik",
        "--machine",
        "excavator-cat215",
        "--target",
        &target,
    ]);
    assert_eq!(
        limited.stdout["solutions"].as_array().unwrap().len(),
        1,
        "limits keep the elbow-up one"
    );
}

#[test]
fn feller_buncher_ik_by_both_approaches_round_trips() {
    let q = [0.4, 0.5, -1.6, 1.0, 0.2];
    let fk = hydrotwin(&[
        "kin",
        "fk",
        "--machine",
        "feller-buncher-cat325",
        "--joints",
        &joint_arg(&q),
    ]);
    assert_eq!(fk.code, 0, "{}", fk.stderr);
    let position = fk.stdout["tool"]["position"].clone();
    let rotation = &fk.stdout["tool"]["rotation"];
    let x_axis = json!([rotation[0][0], rotation[1][0], rotation[2][0]]);
    let a1 =
        json!({"position": position, "pitch": -(q[1] + q[2] + q[3]), "roll": q[4]}).to_string();
    let a2 = json!({"position": position, "x_axis": x_axis}).to_string();
    for (approach, target) in [("1", &a1), ("2", &a2)] {
        let ik = hydrotwin(&[
            "kin",
            "ik",
            "--machine",
            "feller-buncher-cat325",
            "--approach",
            approach,
            "--target",
            target,
            "--seed",
            &joint_arg(&q),
        ]);
        assert_eq!(ik.code, 0, "approach {approach}: {:?}", ik.stdout);
        for solution in ik.stdout["solutions"].as_array().unwrap() {
            let s = numbers(&solution["joints"]);
            let back = hydrotwin(&[
                "kin",
                "fk",
                "--machine",
                "feller-buncher-cat325",
                "--joints",
                &joint_arg(&s),
            ]);
            let (p, want) = (
                numbers(&back.stdout["tool"]["position"]),
                numbers(&position),
            );
            assert!(
                p.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-9),
                "approach {approach}: {p:?} vs {want:?}"
            );
        }
        let first = numbers(&ik.stdout["solutions"][0]["joints"]);
        assert!(
            first.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-9),
            "approach {approach}: {first:?}"
        );
    }
}

#[test]
fn kinematic_errors_exit_3_with_their_kind() {
    let cases: [(&[&str], &str); 5] = [
        (
            &[
                "kin",
                "ik",
                "--machine",
                "excavator-cat215",
                "--target",
                r#"{"r":40,"theta":0,"z":0,"bucket_angle":0}"#,
            ],
            "unreachable",
        ),
        (
            &[
                "kin",
                "ik",
                "--machine",
                "excavator-cat215",
                "--target",
                r#"{"r":-2,"theta":0,"z":0,"bucket_angle":0}"#,
            ],
            "ambiguous",
        ),
        (
            &[
                "kin",
                "ik",
                "--machine",
                "excavator-cat215",
                "--target",
                r#"{"r":7.9,"theta":0,"z":0.9,"bucket_angle":0.7}"#,
            ],
            "joint_limits",
        ),
        (
            &[
                "kin",
                "fk",
                "--machine",
                "excavator-cat215",
                "--joints",
                "0,NaN,0,0",
            ],
            "invalid_input",
        ),
        (
            &[
                "kin",
                "ik",
                "--machine",
                "feller-buncher-cat325",
                "--approach",
                "2",
                "--target",
                r#"{"position":[7,0,0],"x_axis":[0,0,0]}"#,
            ],
            "invalid_input",
        ),
    ];
    for (args, kind) in cases {
        let run = hydrotwin(args);
        assert_eq!(
            (run.code, error_kind(&run)),
            (3, kind),
            "{args:?}: {:?}",
            run.stdout
        );
        assert!(!run.stdout["error"]["message"].as_str().unwrap().is_empty());
    }
    let limits = hydrotwin(cases[2].0);
    let message = limits.stdout["error"]["message"].as_str().unwrap();
    assert!(
        message.contains("joint \"") && message.contains("limits"),
        "names the joint: {message}"
    );
}

#[test]
fn usage_errors_exit_2() {
    let cases: [&[&str]; 6] = [
        &[
            "kin",
            "fk",
            "--machine",
            "excavator-cat215",
            "--joints",
            "0,0,0",
        ],
        &[
            "kin",
            "ik",
            "--machine",
            "excavator-cat215",
            "--target",
            "{not json",
        ],
        &[
            "kin",
            "ik",
            "--machine",
            "excavator-cat215",
            "--target",
            r#"{"r":5,"theta":0,"z":0}"#,
        ],
        &[
            "kin",
            "ik",
            "--machine",
            "excavator-cat215",
            "--approach",
            "2",
            "--target",
            r#"{"r":5,"theta":0,"z":0,"bucket_angle":0}"#,
        ],
        &[
            "kin",
            "ik",
            "--machine",
            "feller-buncher-cat325",
            "--target",
            r#"{"position":[7,0,0],"x_axis":[1,0,0]}"#,
        ],
        &[
            "kin",
            "ik",
            "--machine",
            "excavator-cat215",
            "--seed",
            "0,0",
            "--target",
            r#"{"r":5,"theta":0,"z":0,"bucket_angle":0}"#,
        ],
    ];
    for args in cases {
        let run = hydrotwin(args);
        assert_eq!(
            (run.code, error_kind(&run)),
            (2, "usage"),
            "{args:?}: {:?}",
            run.stdout
        );
    }
    // Errors clap finds itself: the same JSON envelope on stdout (which is not a terminal
    // here), exit 2.
    for args in [
        &["kin", "fk", "--joints", "0,0,0,0"][..],
        &[
            "kin",
            "ik",
            "--machine",
            "x",
            "--target",
            "{}",
            "--approach",
            "3",
        ],
    ] {
        let run = hydrotwin(args);
        assert_eq!(
            (run.code, error_kind(&run)),
            (2, "usage"),
            "{args:?}: {}",
            run.text
        );
        let message = run.stdout["error"]["message"].as_str().unwrap();
        assert!(message.contains("try '--help'"), "{message}");
    }
    // `--json-errors` is accepted everywhere; help and the version still print as text.
    let run = hydrotwin(&["kin", "fk", "--json-errors", "--bogus"]);
    assert_eq!((run.code, error_kind(&run)), (2, "usage"), "{}", run.text);
    assert!(
        run.stdout["error"]["message"]
            .as_str()
            .unwrap()
            .contains("--bogus")
    );
    let help = hydrotwin(&["kin", "--help"]);
    assert_eq!(help.code, 0);
    assert!(help.text.contains("Usage: hydrotwin kin"), "{}", help.text);
    let version = hydrotwin(&["--version"]);
    assert_eq!(version.code, 0);
    assert!(version.text.starts_with("hydrotwin "), "{}", version.text);
}

#[test]
fn machine_files_by_path_and_their_errors() {
    let dir = std::env::temp_dir().join(format!("hydrotwin-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("exc.toml");
    let text = include_str!("../../assets/machines/excavator-cat215.toml");
    std::fs::write(&good, text).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, text.replace("mass_kg = 950.0", "mass_kg = -1.0")).unwrap();

    let by_path = hydrotwin(&[
        "kin",
        "fk",
        "--machine",
        good.to_str().unwrap(),
        "--joints",
        "0,0.4,-1.7,-0.6",
    ]);
    let by_id = hydrotwin(&[
        "kin",
        "fk",
        "--machine",
        "excavator-cat215",
        "--joints",
        "0,0.4,-1.7,-0.6",
    ]);
    assert_eq!((by_path.code, &by_path.stdout), (0, &by_id.stdout));

    let refused = hydrotwin(&[
        "kin",
        "fk",
        "--machine",
        bad.to_str().unwrap(),
        "--joints",
        "0,0,0,0",
    ]);
    assert_eq!(
        (refused.code, error_kind(&refused)),
        (1, "machine_description")
    );
    let message = refused.stdout["error"]["message"].as_str().unwrap();
    assert!(
        message.contains("bad.toml")
            && message.contains("links[2].mass_kg")
            && message.contains("positive"),
        "{message}"
    );

    let missing = hydrotwin(&[
        "kin",
        "fk",
        "--machine",
        "no-such-machine",
        "--joints",
        "0,0,0,0",
    ]);
    assert_eq!(
        (missing.code, error_kind(&missing)),
        (1, "machine_description")
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn help_exits_0() {
    let output = Command::new(env!("CARGO_BIN_EXE_hydrotwin"))
        .args(["kin", "ik", "--help"])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&output.stdout).contains("--ignore-limits"));
}
