//! Every built-in scenario runs and meets its physical bounds; the thesis's comparisons hold
//! between scenarios (reflection beats the screen alone, stiffness feedback stays stable where
//! direct force feedback oscillates, the identified dynamic model explains free motion that
//! the static one cannot); runs are bit-identical for a seed in one process and across
//! processes; MCAP recordings read back and feed `hydrotwin identify`; bad scenarios are
//! clear errors.

#![allow(
    clippy::too_many_lines,
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report; each test reads as one story, end to end"
)]

mod common;

use control_core::dynamics::FreeMotion;
use hydrotwin::identify::LoadModelChoice;
use hydrotwin::record::{Topic, read};
use hydrotwin::scenario::{self, BUILTIN, RunOptions, RunResult};
use serde_json::Value;

fn run(name: &str) -> RunResult {
    let s = scenario::load(name).unwrap();
    scenario::run(&s, &RunOptions::default()).unwrap()
}

fn metric(r: &RunResult, name: &str) -> f64 {
    r.metrics
        .iter()
        .find(|m| m.name == name)
        .unwrap_or_else(|| panic!("{}: no metric {name}", r.scenario))
        .value
}

fn cli(args: &[&str]) -> (i32, String) {
    let run = common::run(env!("CARGO_BIN_EXE_hydrotwin"), args);
    (run.code, run.text)
}

fn temp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("hydrotwin-scenario-{}-{name}", std::process::id()))
}

#[test]
fn every_builtin_scenario_meets_its_bounds_and_the_thesis_comparisons_hold() {
    let mut results = std::collections::BTreeMap::new();
    for (name, _) in BUILTIN {
        let r = run(name);
        for m in &r.metrics {
            assert!(
                m.passed,
                "{name}: {} = {} outside [{:?}, {:?}]",
                m.name, m.value, m.min, m.max
            );
        }
        assert!(!r.metrics.is_empty(), "{name} measures something");
        results.insert(name, r);
    }
    let rms = |n: &str| metric(&results[n], "force_error_rms_n");
    // Figs 6.53 / 6.54: without reflection the force is far harder to track.
    assert!(
        rms("rock-tracking-visual") > 2.0 * rms("rock-tracking-reflection"),
        "visual {} vs reflection {}",
        rms("rock-tracking-visual"),
        rms("rock-tracking-reflection")
    );
    // The same operator and task: direct force feedback at a high K_f oscillates, stiffness
    // feedback does not.
    let spread = |n: &str| metric(&results[n], "force_spread_n");
    assert!(spread("rate-force-instability") > 4.0 * spread("rate-force-stiffness"));
    let force_reversals = |n: &str| metric(&results[n], "force_reversals");
    assert!(
        force_reversals("rate-force-instability") >= 2.0
            && force_reversals("rate-force-stiffness") == 0.0
    );
    // Position control oscillates on the slow machine; rate control does not.
    let reversals = |n: &str| metric(&results[n], "height_reversals");
    assert!(reversals("slow-machine-position") >= 3.0 * reversals("slow-machine-rate"));
    // The identified full model leaves far less of the free-motion torque unexplained.
    for name in ["identification", "identification-feller-buncher"] {
        let id = &results[name];
        assert!(
            metric(id, "dynamic_free_torque_rms_nm")
                < 0.6 * metric(id, "static_free_torque_rms_nm"),
            "{name}"
        );
    }
    // In static contact the estimate agrees with the true contact within a few per cent.
    let ground = &results["ground-force-stiffness"];
    assert!(
        metric(ground, "estimate_error_in_contact_rms_n")
            < 0.05 * metric(ground, "second_hold_mean_n").abs()
    );
    // Tree cutting: the machine never came near tipping; rock tracking without reflection
    // pushed hard enough to rock it on its tracks.
    assert!(metric(&results["tree-cutting"], "tip_over_margin_m") > 0.0);
    assert!(
        metric(&results["rock-tracking-visual"], "track_lift_m")
            > 3.0 * metric(&results["rock-tracking-reflection"], "track_lift_m").max(1e-3)
    );
    // The same lift and trainee: without reflection a track leaves the ground; with
    // stiffness feedback the handle is pushed back and the machine stays on its tracks.
    assert!(metric(&results["lift-visual"], "tip_overs") >= 1.0);
    assert_eq!(metric(&results["lift-stiffness"], "tip_overs"), 0.0);
    assert!(
        metric(&results["lift-visual"], "track_lift_m")
            > 10.0 * metric(&results["lift-stiffness"], "track_lift_m").max(1e-3)
    );
}

fn run_with(name: &str, seed: u64, model: FreeMotion) -> RunResult {
    let s = scenario::load(name).unwrap();
    let options = RunOptions {
        seed: Some(seed),
        load_model: Some(LoadModelChoice::Described(model)),
        ..RunOptions::default()
    };
    scenario::run(&s, &options).unwrap()
}

/// Live dynamic compensation (issue 17, item 1): in free motion along every line, on several
/// seeds, the estimate with the default dynamic model stays within 1.5 kN RMS of the true 0,
/// the handle's stiffness within 10 % of K_nom and the tool never moves backwards while
/// pushed; the static model's phantom force moves
/// the stiffness out of that band. In static contact the dynamic estimate is within 3 %.
#[test]
fn the_dynamic_model_feels_the_contact_not_the_arm() {
    for name in ["line-in", "line-out", "line-up", "line-down"] {
        for seed in 1..=4 {
            let r = run_with(name, seed, FreeMotion::default());
            assert_eq!(r.load_model, FreeMotion::Dynamic);
            for m in r.metrics.iter().filter(|m| {
                m.name.starts_with("free_motion_")
                    || m.name.starts_with("stiffness_")
                    || m.name == "run_back_while_pushed_m"
            }) {
                assert!(m.passed, "{name} seed {seed}: {} = {}", m.name, m.value);
            }
        }
        let r = run_with(name, 1, FreeMotion::Static);
        let stiffness = |m: &str| metric(&r, m);
        let (lowest, highest) = if name == "line-in" || name == "line-out" {
            ("stiffness_x_lowest_n_per_m", "stiffness_x_highest_n_per_m")
        } else {
            ("stiffness_z_lowest_n_per_m", "stiffness_z_highest_n_per_m")
        };
        assert!(
            stiffness(lowest) < 540.0 || stiffness(highest) > 660.0,
            "{name}: the static model's phantom force moves the stiffness: {} – {}",
            stiffness(lowest),
            stiffness(highest)
        );
    }
    let press = temp("press.toml");
    std::fs::write(
        &press,
        r#"name = "press"
title = "The bucket pressed into soft soil by the joint set-points alone"
reproduces = "static contact"
machine = "excavator-cat215"
duration_s = 6.0

[environment]
ground = true
soil_stiffness_n_per_m = 6e5

[operator]
kind = "setpoints"
steps = [{ t_s = 0.5, joint = 1, delta_deg = -4.5 }]

[[metrics]]
name = "held_n"
kind = "mean"
signal = "true_force:z"
from_s = 4.0
max = -20000.0

[[metrics]]
name = "error_n"
kind = "estimate_error_rms"
signal = "z"
from_s = 4.0
max = 1e9
"#,
    )
    .unwrap();
    let s = scenario::load(press.to_str().unwrap()).unwrap();
    for seed in 1..=3 {
        let options = RunOptions {
            seed: Some(seed),
            ..RunOptions::default()
        };
        let r = scenario::run(&s, &options).unwrap();
        assert_eq!(r.load_model, FreeMotion::Dynamic);
        let (held, error) = (metric(&r, "held_n"), metric(&r, "error_n"));
        assert!(held < -20_000.0, "seed {seed}: in contact, {held} N");
        assert!(
            error < 0.03 * held.abs(),
            "seed {seed}: {error} N of {held} N"
        );
    }
    let _ = std::fs::remove_file(press);
}

/// Identification you can trust (issue 17, item 2), on seeds the built-in runs do not use and
/// for both machines: every static parameter within 2 % of itself (200 N·m where that is
/// more), every base parameter of the rigid body that is not 0 within 5 %, the excavator's
/// friction within 5 % (Coulomb) and 10 % (viscous) of the machine file's, and a covariance
/// that is calibrated — the errors over their reported σ have an RMS near 1 and none beyond
/// 3.5σ. (A calibrated σ leaves about one error in 370 beyond 3σ. Over seeds 1–30, twenty
/// minutes with the swing sweeping: every static and friction bound holds on all 30 seeds of
/// each machine, the static errors over σ have an RMS of 1.16 (excavator, 180 errors; 2
/// beyond 3σ, at most 3.6σ) and 1.07 (feller-buncher, 210; at most 3.0σ). The base
/// parameters' 5 % holds on 30 and 29 of the 30 seeds (the feller-buncher's seed 5: its
/// head's link5.Izz 5.6 %), their errors over σ have an RMS of 1.10 and 1.08, 3 of 420 and 3
/// of 510 beyond 3σ, at most 3.6σ. Over ten minutes the 5 % held on 28 and 21 seeds, the
/// static errors' RMS 1.07 and 1.01.)
#[test]
fn identification_recovers_the_parameters_on_several_seeds() {
    let mut z_of = std::collections::BTreeMap::<&str, Vec<f64>>::new();
    for (name, seeds, statics) in [
        ("identification", [11, 12, 13].as_slice(), 6),
        ("identification-feller-buncher", [11, 12].as_slice(), 7),
    ] {
        for &seed in seeds {
            let r = run_with(name, seed, FreeMotion::Dynamic);
            let bounds_failed: Vec<_> = r
                .metrics
                .iter()
                .filter(|m| !m.passed && !m.name.ends_with("_error_over_std"))
                .collect();
            assert!(
                bounds_failed.is_empty(),
                "{name} seed {seed}: {bounds_failed:?}"
            );
            if name == "identification" {
                let friction = r
                    .metrics
                    .iter()
                    .filter(|m| m.name.starts_with("dynamic_actuator"));
                assert_eq!(friction.count(), 8, "each actuator's friction is measured");
            }
            let base: Vec<_> = r
                .metrics
                .iter()
                .filter(|m| m.name.starts_with("base_") && m.name.ends_with("_error_over_std"))
                .collect();
            assert!(base.len() >= 14, "{name}: {} base parameters", base.len());
            for m in base {
                assert!(
                    m.value <= 3.5,
                    "{name} seed {seed}: {} = {}",
                    m.name,
                    m.value
                );
                z_of.entry(name).or_default().push(m.value);
            }
            for p in 1..=statics {
                let z = metric(&r, &format!("static_P{p}_error_over_std"));
                assert!(z.abs() <= 3.5, "{name} seed {seed}: P{p} at {z}σ");
                z_of.entry(name).or_default().push(z);
                assert!(
                    r.metrics
                        .iter()
                        .any(|m| m.name.starts_with(&format!("static_P{p}_"))
                            && !m.name.ends_with("_over_std")),
                    "{name}: P{p}'s error is measured"
                );
            }
        }
    }
    for (name, z) in z_of {
        let rms = (z.iter().map(|z| z * z).sum::<f64>() / z.len() as f64).sqrt();
        assert!(
            (0.4..=1.6).contains(&rms),
            "{name}: the errors over σ, RMS {rms}"
        );
    }
}

#[test]
fn a_seed_gives_the_same_bits_in_one_process_and_another_seed_differs() {
    let a = run("ground-force-stiffness");
    let b = run("ground-force-stiffness");
    assert_eq!(a.final_state_bits, b.final_state_bits);
    let values =
        |r: &RunResult| -> Vec<u64> { r.metrics.iter().map(|m| m.value.to_bits()).collect() };
    assert_eq!(values(&a), values(&b));
    assert_eq!(a.events, b.events);
    let s = scenario::load("ground-force-stiffness").unwrap();
    let other = scenario::run(
        &s,
        &RunOptions {
            seed: Some(2),
            ..RunOptions::default()
        },
    )
    .unwrap();
    assert_ne!(
        other.final_state_bits, a.final_state_bits,
        "the seed drives the sensor noise"
    );
    assert!(
        other.passed(),
        "the bounds hold for another seed: {:?}",
        other.metrics
    );
}

#[test]
fn a_seed_gives_the_same_bits_across_processes() {
    let (code_a, a) = cli(&["sim", "run", "--scenario", "step-boom", "--json"]);
    let (code_b, b) = cli(&["sim", "run", "--scenario", "step-boom", "--json"]);
    assert_eq!((code_a, code_b), (0, 0), "{a}");
    let a: Value = serde_json::from_str(&a).unwrap();
    let b: Value = serde_json::from_str(&b).unwrap();
    assert_eq!(a["final_state_bits"], b["final_state_bits"]);
    assert_eq!(a["final_state_bits"].as_array().unwrap().len(), 5 * 4);
    assert_eq!(a["metrics"], b["metrics"]);
    assert_eq!(a["events"], b["events"]);
    for key in [
        "scenario",
        "sim_time_s",
        "wall_time_s",
        "real_time_factor",
        "metrics",
        "events",
    ] {
        assert!(a.get(key).is_some(), "the output has {key}");
    }
    assert_eq!(a["sim_time_s"], 6.0);
}

/// The recording pairs each measured angle and pressure with the base's tilt at the same
/// instant, and the simulator integrates the rigid body as the model describes it: on ideal
/// sensors (no noise, no offsets), on the identification scenario's sines three times as fast
/// and without its swing sweep, the fitted full model explains every joint's torque (the boom's is 130 kN·m RMS) to
/// within 16 N·m RMS. Seeds 4–7 leave 10.5–12.2 N·m on the boom; 21 N·m on seed 4 while the
/// simulator held the bias forces over a control period and the mass matrix over 2 mrad, and
/// 44 N·m while `/machine/tip` held the tilt a tick after the joints as well (the base's
/// rocking on its tracks then read out of phase).
#[test]
fn an_ideal_recording_explains_the_boom_with_the_base_read_with_the_joints() {
    let text = BUILTIN
        .iter()
        .find(|(name, _)| *name == "identification")
        .unwrap()
        .1
        .replace(
            "duration_s = 1200.0",
            "duration_s = 90.0\nsensors = \"ideal\"",
        )
        .replace("period_s = 80.0", "period_s = 27.0")
        .replace("[42.0, 0.0, 0.0, 0.0]", "[0.0, 0.0, 0.0, 0.0]");
    assert!(
        text.contains("sensors = \"ideal\"")
            && text.contains("period_s = 27.0")
            && text.contains("sweep_deg_per_s = [0.0,")
    );
    let (scenario_path, recording) = (temp("ideal-fast.toml"), temp("ideal-fast.mcap"));
    std::fs::write(&scenario_path, text).unwrap();
    for seed in ["4", "5"] {
        let (code, out) = cli(&[
            "sim",
            "run",
            "--scenario",
            scenario_path.to_str().unwrap(),
            "--seed",
            seed,
            "--out",
            recording.to_str().unwrap(),
            "--json",
        ]);
        // 4: a bound missed. The bounds on the errors over σ are for noisy sensors; on ideal
        // ones σ is tiny and the recording is what this test is about.
        assert!(code == 0 || code == 4, "{code}: {out}");
        let (code, out) = cli(&[
            "identify",
            "--machine",
            "excavator-cat215",
            "--input",
            recording.to_str().unwrap(),
            "--model",
            "dynamic",
        ]);
        assert_eq!(code, 0, "{out}");
        let report: Value = serde_json::from_str(&out).unwrap();
        let rms: Vec<f64> = report["torque_error_rms_nm"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(rms.len(), 4);
        assert!(rms.iter().all(|r| *r < 16.0), "seed {seed}: {rms:?}");
    }
    let _ = std::fs::remove_file(&scenario_path);
    let _ = std::fs::remove_file(&recording);
}

#[test]
fn a_recorded_run_reads_back_and_identifies() {
    let path = temp("identification.mcap");
    let (code, out) = cli(&[
        "sim",
        "run",
        "--scenario",
        "identification",
        "--out",
        path.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{out}");
    let printed: Value = serde_json::from_str(&out).unwrap();
    let recording = read(&path).unwrap();
    assert!(!recording.truncated);
    // 1200 s at 100 Hz on each state topic.
    for topic in [
        Topic::Joints,
        Topic::Pressures,
        Topic::Tip,
        Topic::ContactEstimate,
        Topic::ContactTrue,
        Topic::JoystickState,
        Topic::JoystickStiffness,
        Topic::ControlCommand,
        Topic::LoopTiming,
    ] {
        assert_eq!(recording.topic(topic).count(), 120_000, "{}", topic.name());
    }
    assert_eq!(recording.topic(Topic::ControlMode).count(), 1);
    assert_eq!(
        printed["recorded"]["messages"].as_u64().unwrap(),
        recording.messages.len() as u64
    );
    assert_eq!(printed["recorded"]["dropped"], 0);
    let joints: Vec<_> = recording.topic(Topic::Joints).collect();
    assert!(
        joints
            .windows(2)
            .all(|w| w[1].log_time_ns > w[0].log_time_ns)
    );
    let last = joints.last().unwrap();
    assert_eq!(last.log_time_ns, 1_199_990_000_000 + 2_000_000);
    assert_eq!(last.message()["true_rad"].as_array().unwrap().len(), 4);

    let identify = |model: &str| -> Value {
        let (code, out) = cli(&[
            "identify",
            "--machine",
            "excavator-cat215",
            "--input",
            path.to_str().unwrap(),
            "--model",
            model,
        ]);
        assert_eq!(code, 0, "{out}");
        serde_json::from_str(&out).unwrap()
    };
    let norm = |v: &Value| -> f64 {
        v["torque_error_rms_nm"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap().powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let (fixed, dynamic) = (identify("static"), identify("dynamic"));
    assert_eq!(fixed["samples"]["lines"], 120_000);
    assert!(
        norm(&dynamic) < 0.6 * norm(&fixed),
        "{} vs {}",
        norm(&dynamic),
        norm(&fixed)
    );
    // Each static parameter within 2 % of itself (200 N·m near 0) and within 3σ of what it
    // reports; each friction the machine file gives within 5 %.
    for p in fixed["parameters"].as_array().unwrap() {
        let (e, d, s) = (
            p["estimate"].as_f64().unwrap(),
            p["described"].as_f64().unwrap(),
            p["std"].as_f64().unwrap(),
        );
        assert!((e - d).abs() <= (0.02 * d.abs()).max(200.0), "{p}");
        assert!((e - d).abs() <= 3.0 * s, "{p}");
    }
    // Every base parameter of the rigid body within 3.5σ of the machine file's, and each that
    // is not 0 within 5 % of itself (over seeds 1–30 every one is; 5 of the 660 errors lie
    // beyond 3σ, at most 3.6σ).
    let base = dynamic["base_parameters"].as_array().unwrap();
    assert!(base.len() > 10, "{}", base.len());
    for p in base {
        let (e, d, s) = (
            p["estimate"].as_f64().unwrap(),
            p["described"].as_f64().unwrap(),
            p["std"].as_f64().unwrap(),
        );
        assert!((e - d).abs() <= 3.5 * s, "{p}");
        assert!(d == 0.0 || (e - d).abs() <= 0.05 * d.abs(), "{p}");
    }
    for p in dynamic["parameters"].as_array().unwrap() {
        let name = p["name"].as_str().unwrap();
        if name.ends_with(".coulomb") {
            let (e, d) = (
                p["estimate"].as_f64().unwrap(),
                p["described"].as_f64().unwrap(),
            );
            assert!((e - d).abs() <= 0.05 * d, "{p}");
        }
    }
    // Identified once, compensated from then on: the identified full set, written by
    // `identify --out` and loaded by a line scenario on the same machine (the same seed, so
    // the same transducers), feels free motion as little as the machine file's parameters.
    let set = temp("identified-dynamic.json");
    let (code, out) = cli(&[
        "identify",
        "--machine",
        "excavator-cat215",
        "--input",
        path.to_str().unwrap(),
        "--model",
        "dynamic",
        "--out",
        set.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}");
    let written: Value = serde_json::from_str(&std::fs::read_to_string(&set).unwrap()).unwrap();
    assert_eq!(written["format"], "hydrotwin-identified-set/1");
    assert_eq!(written["values"].as_array().unwrap().len(), 52);
    let line = |load_model: Option<&str>| -> Value {
        let mut args = vec!["sim", "run", "--scenario", "line-in", "--json"];
        if let Some(m) = load_model {
            args.extend(["--load-model", m]);
        }
        let (code, out) = cli(&args);
        assert_eq!(code, 0, "{out}");
        serde_json::from_str(&out).unwrap()
    };
    let (identified, described) = (line(set.to_str()), line(None));
    assert_eq!(identified["load_model"], "dynamic");
    assert_eq!(identified["load_model_file"], set.to_str().unwrap());
    for axis in ["r", "z"] {
        let error = |v: &Value| {
            v["metrics"][format!("free_motion_error_{axis}_rms_n")]["value"]
                .as_f64()
                .unwrap()
        };
        assert!(
            error(&identified) <= 1.2 * error(&described) + 50.0,
            "{axis}: identified {} N vs described {} N",
            error(&identified),
            error(&described)
        );
    }
    // A set is refused on another machine, and a file that is not one is refused.
    let (code, out) = cli(&[
        "sim",
        "run",
        "--scenario",
        "tree-cutting",
        "--load-model",
        set.to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert!(out.contains("identified on excavator-cat215"), "{out}");
    let bad = temp("not-a-set.json");
    std::fs::write(&bad, r#"{"format": "something else"}"#).unwrap();
    let (code, out) = cli(&[
        "sim",
        "run",
        "--scenario",
        "line-in",
        "--load-model",
        bad.to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert!(out.contains("not-a-set.json"), "{out}");
    for f in [&path, &set, &bad] {
        std::fs::remove_file(f).unwrap();
    }
}

#[test]
fn tree_cutting_records_its_events_and_contact() {
    let path = temp("tree.mcap");
    let s = scenario::load("tree-cutting").unwrap();
    let r = scenario::run(
        &s,
        &RunOptions {
            out: Some(path.clone()),
            ..RunOptions::default()
        },
    )
    .unwrap();
    let recording = read(&path).unwrap();
    let kinds: Vec<String> = recording
        .topic(Topic::Events)
        .map(|m| m.message()["name"].as_str().unwrap().to_owned())
        .collect();
    let order: Vec<&str> = kinds
        .iter()
        .map(String::as_str)
        .filter(|k| matches!(*k, "grabbed" | "cut" | "bunched"))
        .collect();
    assert_eq!(order, ["grabbed", "cut", "bunched"]);
    assert_eq!(kinds.len(), r.events.len());
    // While the tree is carried it rides in the head as the machine's own load: no contact
    // at the tool, and the estimate (a static model without it) reads its weight.
    let carried = recording
        .topic(Topic::ContactTrue)
        .find(|m| m.log_time_ns == 8_001_000_000)
        .unwrap();
    let weight = 0.5 * 900.0 * std::f64::consts::PI * 0.175f64.powi(2) * 15.0 * 9.806_65;
    let fz = carried.message()["force_n"][2].as_f64().unwrap();
    assert_eq!(fz, 0.0);
    let estimates: Vec<f64> = recording
        .topic(Topic::ContactEstimate)
        .filter(|m| (7_000_000_000..11_000_000_000).contains(&m.log_time_ns))
        .filter_map(|m| m.message()["force"][2].as_f64())
        .collect();
    let mean = estimates.iter().sum::<f64>() / estimates.len() as f64;
    assert!((mean - weight).abs() < 0.5 * weight, "{mean} vs {weight}");
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn sim_list_names_every_scenario() {
    let (code, out) = cli(&["sim", "list", "--json"]);
    assert_eq!(code, 0);
    let list: Value = serde_json::from_str(&out).unwrap();
    let names: Vec<&str> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, BUILTIN.map(|(n, _)| n));
    assert!(
        list.as_array()
            .unwrap()
            .iter()
            .all(|s| !s["reproduces"].as_str().unwrap().is_empty())
    );
}

#[test]
fn bad_scenarios_are_clear_errors() {
    let (code, out) = cli(&["sim", "run", "--scenario", "no-such-scenario", "--json"]);
    assert_eq!(code, 1);
    let v: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["error"]["kind"], "scenario");
    assert!(v["error"]["message"].as_str().unwrap().contains("line-up"));

    let base = BUILTIN[0].1;
    let identification = BUILTIN
        .iter()
        .find(|(n, _)| *n == "identification")
        .map_or("", |(_, t)| *t);
    assert!(identification.contains("sweep_half_period_s = 6.0"));
    let cases = [
        (
            base.replace("duration_s = 5.0", "duration_s = -1.0"),
            "duration_s",
        ),
        (
            base.replace("kind = \"travel\"", "kind = \"speed\""),
            "metrics[0]",
        ),
        (
            base.replace(
                "mode = \"rate\"",
                "mode = \"position\"\nhold_at_contact = true",
            ),
            "hold_at_contact",
        ),
        (
            BUILTIN
                .iter()
                .find(|(n, _)| *n == "rock-tracking-reflection")
                .map_or(String::new(), |(_, t)| {
                    t.replace("gain = 1e-4", "gain = 1e-4\ngrip_stiffness_n_per_mm = -1.0")
                }),
            "operator.grip_stiffness_n_per_mm",
        ),
        (
            identification.replace("[42.0, 0.0, 0.0, 0.0]", "[40.0, -1.0, 0.0, 0.0]"),
            "operator.sweep_deg_per_s",
        ),
        (
            identification.replace("sweep_half_period_s = 6.0", ""),
            "operator.sweep_half_period_s",
        ),
        (
            base.replace("mode = \"rate\"", "mode = \"velocity\""),
            "mode",
        ),
        (format!("{base}\nunknown_key = 1\n"), "unknown_key"),
        (
            base.replace("duration_s = 5.0", "duration_s = \"long\""),
            "line 5",
        ),
        (
            base.replace(
                "[operator]\nkind = \"script\"",
                "[operator]\nkind = \"puppet\"",
            ),
            "operator.kind",
        ),
    ];
    for (i, (text, expected)) in cases.iter().enumerate() {
        let path = temp(&format!("bad-{i}.toml"));
        std::fs::write(&path, text).unwrap();
        let (code, out) = cli(&["sim", "run", "--scenario", path.to_str().unwrap(), "--json"]);
        assert_eq!(code, 1, "case {i}: {out}");
        let v: Value = serde_json::from_str(&out).unwrap();
        assert_eq!(v["error"]["kind"], "scenario_file", "case {i}: {out}");
        let message = v["error"]["message"].as_str().unwrap();
        assert!(
            message.contains(expected),
            "case {i}: {message:?} names {expected:?}"
        );
        std::fs::remove_file(&path).unwrap();
    }

    // A metric out of its bounds: exit 4, the result still printed.
    let path = temp("strict.toml");
    std::fs::write(&path, base.replace("max = 0.04", "max = 0.0001")).unwrap();
    let (code, out) = cli(&["sim", "run", "--scenario", path.to_str().unwrap(), "--json"]);
    assert_eq!(code, 4, "{out}");
    let v: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["passed"], false);
    assert_eq!(v["metrics"]["deviation_from_line_m"]["passed"], false);
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn injected_faults_are_events_and_the_controller_rides_them_out() {
    let text = format!(
        "{}\n{}",
        BUILTIN
            .iter()
            .find(|(n, _)| *n == "ground-force-stiffness")
            .unwrap()
            .1
            .replace("name = \"ground-force-stiffness\"", "name = \"faulted\""),
        r#"
[[faults]]
channel = "pressure:1:head"
kind = "nan"
start_s = 10.0
end_s = 10.5

[[faults]]
channel = "joint:2"
kind = "stuck"
start_s = 12.0
end_s = 12.2
"#
    );
    let s = scenario::parse("faulted.toml", &text).unwrap();
    let r = scenario::run(&s, &RunOptions::default()).unwrap();
    let at = |kind: &str| -> Vec<f64> {
        r.events
            .iter()
            .filter(|e| e.kind == kind)
            .map(|e| e.t_s)
            .collect()
    };
    assert_eq!(at("fault_start").len(), 2);
    assert_eq!(at("fault_end").len(), 2);
    // A NaN pressure leaves no estimate while it lasts; the last one is held.
    let lost = at("estimate_lost");
    let restored = at("estimate_restored");
    assert!(lost.iter().any(|t| (*t - 10.0).abs() < 0.002), "{lost:?}");
    assert!(
        restored.iter().any(|t| (*t - 10.5).abs() < 0.002),
        "{restored:?}"
    );
    // The hold survives both faults.
    assert!(
        metric(&r, "force_spread_in_hold_n") < 5000.0,
        "{}",
        metric(&r, "force_spread_in_hold_n")
    );
    assert!(metric(&r, "second_hold_mean_n") < -20_000.0);
    // A bad fault entry is an error naming it.
    let bad = text.replace("kind = \"stuck\"", "kind = \"melted\"");
    let error = scenario::parse("faulted.toml", &bad)
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("faults[1]") && error.contains("melted"),
        "{error}"
    );
}

/// Rate control's hold at contact (the anti-windup of `ControllerConfig::hold_at_contact`) on
/// the built-in rock-tracking task (the rock 1 mm under the head at the start, the dynamic
/// model), for the built-in trainee (who pushes) and for one who steers by the handle's
/// position through a compliant grip: on seeds 1–3 the head stays on the rock the whole
/// tracking window, within 3 kN RMS of the desired force (issue 17, item 6), the estimate
/// within 10 % of the true force in contact. The same runs without the hold let the target run
/// ahead into the rock and the head bounces off it. Before the hold kept a coordinate in
/// contact until the tool had backed off by the allowed lead, a pull-back threw the head off
/// the rock as soon as the estimate dipped under the contact share: 4.6–5.4 kN RMS for the
/// pushing trainee, 3.2 kN on seed 2 with the grip.
#[test]
fn the_hold_at_contact_keeps_a_tracked_force_on_the_rock() {
    let pushing = BUILTIN
        .iter()
        .find(|(n, _)| *n == "rock-tracking-reflection")
        .map(|(_, text)| *text)
        .unwrap();
    assert!(pushing.contains("hold_at_contact = true") && pushing.contains("max = 3000.0"));
    let gripping = pushing.replace(
        "gain = 1e-4",
        "gain = 0.0\ngrip_stiffness_n_per_mm = 4.0\nreach_mm = 3.3\nreach_gain_mm = 5e-5",
    );
    assert!(gripping.contains("grip_stiffness"));
    for (trainee, held) in [("pushing", pushing), ("gripping", gripping.as_str())] {
        check_the_hold_on_the_rock(trainee, held);
    }
}

fn check_the_hold_on_the_rock(trainee: &str, held: &str) {
    for (hold, text) in [
        (true, held.to_string()),
        (
            false,
            held.replace("hold_at_contact = true", "hold_at_contact = false"),
        ),
    ] {
        let path = temp(&format!("rock-hold-{trainee}-{hold}.toml"));
        std::fs::write(&path, &text).unwrap();
        let s = scenario::load(path.to_str().unwrap()).unwrap();
        for seed in 1..=3 {
            let options = RunOptions {
                seed: Some(seed),
                ..RunOptions::default()
            };
            let r = scenario::run(&s, &options).unwrap();
            let (error, on_rock, estimate) = (
                metric(&r, "force_error_rms_n"),
                metric(&r, "on_rock"),
                metric(&r, "estimate_error_in_contact"),
            );
            if hold {
                for m in &r.metrics {
                    assert!(m.passed, "{trainee}, seed {seed}: {} = {}", m.name, m.value);
                }
            } else {
                assert!(
                    on_rock < 0.8 && error > 3.0 * 3000.0,
                    "{trainee}, seed {seed}: without the hold on the rock {on_rock}, error {error} N"
                );
            }
            assert!(estimate.is_finite());
        }
        let _ = std::fs::remove_file(&path);
    }
}

/// Issue 25 item 3: `--trace FILE.npy` writes the trace as NumPy's `.npy`, one named float64
/// field per signal; NumPy itself (the independent reader) reads back the CSV's columns and
/// values, bit for bit, and the recording written beside it is whole.
#[test]
fn a_trace_as_npy_reads_back_in_numpy_as_the_csv_reads() {
    let numpy = common::python_with("numpy");
    let (csv, npy, mcap) = (temp("trace.csv"), temp("trace.npy"), temp("trace.mcap"));
    let line_up = |more: &[&str]| {
        let mut args = vec!["sim", "run", "--scenario", "line-up", "--seed", "2"];
        args.extend_from_slice(more);
        let (code, out) = cli(&args);
        assert_eq!(code, 0, "{out}");
        out
    };
    line_up(&["--trace", csv.to_str().unwrap()]);
    let out = line_up(&[
        "--trace",
        npy.to_str().unwrap(),
        "--out",
        mcap.to_str().unwrap(),
        "--json",
    ]);
    let printed: Value = serde_json::from_str(&out).unwrap();
    let recording = read(&mcap).unwrap();
    assert!(!recording.truncated);
    assert_eq!(printed["recorded"]["dropped"], 0);
    assert_eq!(
        printed["recorded"]["messages"].as_u64().unwrap(),
        recording.messages.len() as u64
    );
    // 5 s at 100 Hz on each state topic, the run's mode once.
    assert_eq!(recording.topic(Topic::Joints).count(), 500);
    assert_eq!(recording.topic(Topic::ControlMode).count(), 1);
    if !numpy {
        eprintln!("skipped the NumPy read: python3 with numpy is not here");
        return;
    }
    let checked = std::process::Command::new("python3")
        .args([
            "-c",
            r#"
import csv, json, math, sys
import numpy
array = numpy.load(sys.argv[1])
with open(sys.argv[2], newline="") as f:
    rows = list(csv.reader(f))
names, rows = rows[0], rows[1:]
same = lambda a, b: a == b or (math.isnan(a) and math.isnan(b))
mismatches = sum(
    not same(float(row[j]), float(array[name][i]))
    for j, name in enumerate(names)
    for i, row in enumerate(rows)
)
print(json.dumps({
    "names": list(array.dtype.names) == names,
    "float64": all(array.dtype[n] == numpy.dtype("<f8") for n in names),
    "shape": list(array.shape),
    "rows": len(rows),
    "mismatches": mismatches,
}))
"#,
        ])
        .arg(&npy)
        .arg(&csv)
        .output()
        .unwrap();
    let report: Value = serde_json::from_slice(&checked.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&checked.stderr)));
    assert_eq!(report["names"], true, "{report}");
    assert_eq!(report["float64"], true, "{report}");
    assert_eq!(report["rows"], 5000, "{report}");
    assert_eq!(report["shape"], serde_json::json!([5000]), "{report}");
    assert_eq!(report["mismatches"], 0, "{report}");
    for path in [csv, npy, mcap] {
        std::fs::remove_file(path).unwrap();
    }
}
