//! `hydrotwin analyze twoport|stiffness`, run as a process.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

mod common;

use serde_json::Value;

fn hydrotwin(args: &[&str]) -> (i32, Value) {
    let run = common::run(env!("CARGO_BIN_EXE_hydrotwin"), args);
    (run.code, run.stdout)
}

#[test]
fn twoport_reports_every_field_and_echoes_the_defaults() {
    let (code, out) = hydrotwin(&[
        "analyze",
        "twoport",
        "--structure",
        "intervenient",
        "--params",
        r#"{"Ms":0.6,"Bs":60,"Ks":600}"#,
        "--freqs",
        "0.1:10:5",
    ]);
    assert_eq!(code, 0, "{out}");
    assert_eq!(out["freq_hz"].as_array().unwrap().len(), 5);
    assert!((out["freq_hz"][4].as_f64().unwrap() - 10.0).abs() < 1e-12);
    assert_eq!(out["zt"][0].as_array().unwrap().len(), 2, "[re, im]");
    assert_eq!(out["scattering_norm"].as_array().unwrap().len(), 5);
    assert!(out["passive"].is_boolean());
    assert!(out["lg1_encirclements"].is_i64() && out["lg2_encirclements"].is_i64());
    // Intervenient with Z_m = Z_s is lossless: passive, and each loop's verdict decides.
    assert_eq!(out["passive"], true, "{out}");
    for lg in ["lg1", "lg2"] {
        let v = &out[lg];
        assert_eq!(
            v["closed_loop_rhp_poles"].as_i64().unwrap(),
            v["encirclements"].as_i64().unwrap() + v["open_loop_rhp_poles"].as_i64().unwrap(),
            "Z = N + P"
        );
        assert_eq!(v["agrees"], true, "{v}");
        assert!(v["stable"].is_boolean() && v["closed_loop_poles"].is_array());
    }
    // Rate-position's master loop is open-loop unstable (P = 2) and Nyquist says −2: the
    // closed loop has no right-half-plane pole.
    let (_, rate) = hydrotwin(&["analyze", "twoport", "--structure", "rate-position"]);
    assert_eq!(rate["lg1"]["open_loop_rhp_poles"], 2, "{rate}");
    assert_eq!(rate["lg1"]["encirclements"], -2);
    assert_eq!(rate["lg1"]["closed_loop_rhp_poles"], 0);
    assert_eq!(rate["lg1"]["stable"], true);
    assert_eq!(out["params"]["Ms"], 0.6);
    assert_eq!(out["params"]["Mm"], 0.6, "defaults are echoed");
    for name in [
        "Mm", "Bm", "Km", "Ms", "Bs", "Ks", "Mh", "Bh", "Kh", "Me", "Be", "Ke", "Kv", "Kf", "Kp",
        "T",
    ] {
        assert!(out["params"][name].is_number(), "{name} echoed");
    }
    let (code, lossless) =
        hydrotwin(&["analyze", "twoport", "--structure", "transparent-position"]);
    assert_eq!(code, 0);
    assert_eq!(lossless["passive"], true);
    let (_, delayed) = hydrotwin(&[
        "analyze",
        "twoport",
        "--structure",
        "delay-line",
        "--params",
        r#"{"T":0.2}"#,
        "--freqs",
        "0.1:5:200",
    ]);
    assert_eq!(delayed["passive"], false);
    assert!(delayed["lg1_encirclements"].is_null() && delayed["lg1"].is_null());
}

#[test]
fn twoport_usage_errors() {
    for args in [
        &["analyze", "twoport", "--structure", "telepathy"][..],
        &[
            "analyze",
            "twoport",
            "--structure",
            "rate-force",
            "--params",
            r#"{"Mx":1}"#,
        ],
        &[
            "analyze",
            "twoport",
            "--structure",
            "rate-force",
            "--freqs",
            "10:1:5",
        ],
        &[
            "analyze",
            "twoport",
            "--structure",
            "rate-force",
            "--freqs",
            "0:1:5",
        ],
        &[
            "analyze",
            "twoport",
            "--structure",
            "rate-force",
            "--params",
            "{not json",
        ],
    ] {
        let (code, out) = hydrotwin(args);
        assert_eq!(
            (code, out["error"]["kind"].as_str()),
            (2, Some("usage")),
            "{args:?}: {out}"
        );
    }
}

#[test]
fn stiffness_certifies_each_axis_alone_and_with_the_hand() {
    let (code, out) = hydrotwin(&["analyze", "stiffness", "--machine", "excavator-cat215"]);
    assert_eq!(code, 0, "{out}");
    let axes = out["axes"].as_array().unwrap();
    let names: Vec<&str> = axes.iter().map(|a| a["axis"].as_str().unwrap()).collect();
    assert_eq!(names, ["x", "y", "z", "rx", "ry", "rz"]);
    // The default gains meet (4.14) with headroom: 120² > 4·0.6·4000.
    assert_eq!(out["profile"], "default");
    for a in axes {
        assert_eq!(a["certified"], true, "{a}");
        assert!(a["headroom"].as_f64().unwrap() > 0.05, "{a}");
    }
    assert!((axes[0]["margin"].as_f64().unwrap() - (14400.0 - 4.0 * 0.6 * 4000.0)).abs() < 1e-6);
    // Table 6.7 as printed breaks it on the translation axes: 60² < 4·0.6·4000.
    let (code, table) = hydrotwin(&[
        "analyze",
        "stiffness",
        "--machine",
        "excavator-cat215",
        "--profile",
        "thesis-table-6-7",
    ]);
    assert_eq!(code, 0, "{table}");
    let axes = table["axes"].as_array().unwrap();
    assert_eq!(axes[0]["certified"], false);
    assert!(axes[0]["headroom"].as_f64().unwrap() < 0.0);
    assert!((axes[0]["margin"].as_f64().unwrap() - (3600.0 - 4.0 * 0.6 * 4000.0)).abs() < 1e-6);
    assert_eq!(axes[4]["certified"], true, "the rotation axes meet it");
    let (code, unknown) = hydrotwin(&[
        "analyze",
        "stiffness",
        "--machine",
        "excavator-cat215",
        "--profile",
        "soft",
    ]);
    assert_eq!(
        (code, unknown["error"]["kind"].as_str()),
        (2, Some("usage"))
    );
    let (_, light) = hydrotwin(&[
        "analyze",
        "stiffness",
        "--machine",
        "excavator-cat215",
        "--hand",
        r#"{"mass_kg":0,"damping_n_s_per_m":40,"stiffness_n_per_m":0}"#,
    ]);
    assert!(
        light["axes"][0]["margin_with_hand"].as_f64().unwrap()
            > light["axes"][0]["margin"].as_f64().unwrap()
    );
    let (code, bad) = hydrotwin(&[
        "analyze",
        "stiffness",
        "--machine",
        "excavator-cat215",
        "--hand",
        r#"{"mass":1}"#,
    ]);
    assert_eq!((code, bad["error"]["kind"].as_str()), (2, Some("usage")));
}
