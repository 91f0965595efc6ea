//! The simulated machines behave like hydraulic machines, on every built-in scenario and on
//! variations of them: the tool follows the operator's target from behind and comes to rest
//! without running back; the pumps never deliver more flow or power than they have; joints
//! stay within their stops and push into them to the pump's pressure without ending the run;
//! the energy books close and the environment gives back no more than it holds; grabbing a
//! tree is a pressure-limited clamp, not a snap; the machine can react only what it weighs.
//! Each check would fail on the simulator before the hydraulic twin (servos that led their
//! set-points, no pump, stops past the dead centres, a grab spring that made 70 kJ).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use control_core::sim::GRAB_FORCE_N;
use hydrotwin::machines;
use hydrotwin::record::{Topic, read};
use hydrotwin::scenario::{self, BUILTIN, RunOptions, RunResult};
use std::collections::HashMap;
use std::path::PathBuf;

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("hydrotwin-twin-{}-{name}", std::process::id()))
}

/// A run's trace, column by name.
struct Trace(HashMap<String, Vec<f64>>);

impl Trace {
    fn column(&self, name: &str) -> &[f64] {
        self.0
            .get(name)
            .unwrap_or_else(|| panic!("no column {name}"))
    }

    fn max(&self, name: &str) -> f64 {
        self.column(name)
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
    }

    fn last(&self, name: &str) -> f64 {
        *self.column(name).last().unwrap()
    }
}

/// Runs a scenario (built-in name or file text) with a seed, returning its result and trace.
fn run_with_trace(text: &str, seed: u64, label: &str) -> (RunResult, Trace) {
    let s = scenario::parse(label, text).unwrap();
    let path = temp(&format!("{label}-{seed}.csv"));
    let r = scenario::run(
        &s,
        &RunOptions {
            seed: Some(seed),
            trace: Some(path.clone()),
            ..RunOptions::default()
        },
    )
    .unwrap();
    let csv = std::fs::read_to_string(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    let mut lines = csv.lines();
    let names: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    for line in lines {
        for (column, value) in columns.iter_mut().zip(line.split(',')) {
            column.push(value.parse().unwrap());
        }
    }
    (r, Trace(names.into_iter().zip(columns).collect()))
}

fn builtin(name: &str) -> &'static str {
    BUILTIN.iter().find(|(n, _)| *n == name).unwrap().1
}

/// A line scenario's text on the feller-buncher: the machine renamed and the excavator's
/// bucket-angle metrics dropped (the head has none).
fn on_the_feller(text: &str) -> String {
    text.replace("excavator-cat215", "feller-buncher-cat325")
        .split("[[metrics]]")
        .filter(|m| !m.contains("bucket_angle"))
        .collect::<Vec<_>>()
        .join("[[metrics]]")
}

fn metric(r: &RunResult, name: &str) -> f64 {
    r.metrics
        .iter()
        .find(|m| m.name == name)
        .unwrap_or_else(|| panic!("{}: no metric {name}", r.scenario))
        .value
}

const LINES: [&str; 4] = ["line-up", "line-down", "line-out", "line-in"];

/// The issue's figures for a line: the tool never leads the target by more than 20 mm and,
/// once released, runs back along the line by at most 10 mm.
fn follows_from_behind_and_comes_to_rest(r: &RunResult, label: &str) {
    let lead = metric(r, "lead_m");
    let back = metric(r, "run_back_after_release_m");
    assert!(
        lead <= 0.02 && back <= 0.01,
        "{label}: the tool led the target by {lead} m and ran back {back} m"
    );
}

#[test]
fn the_tool_follows_the_target_from_behind_and_comes_to_rest_without_running_back() {
    for name in LINES {
        let text = builtin(name);
        // Other seeds, a gentler and a harder push, and the feller-buncher on the same lines
        // (its handle wants four times the push to leave the deadband).
        let push = |newtons: &str| {
            text.replace("3.0, 0.0, 0.0, 0.0]", &format!("{newtons}, 0.0, 0.0, 0.0]"))
                .replace("[3.0, 0.0,", &format!("[{newtons}, 0.0,"))
                .replace("[-3.0, 0.0,", &format!("[-{newtons}, 0.0,"))
        };
        let (gentler, harder) = (push("2.0"), push("4.5"));
        let feller = |newtons: &str| {
            let pushed = push(newtons);
            assert_ne!(pushed, text, "{name}: pushed at {newtons} N");
            on_the_feller(&pushed)
        };
        // 25 N holds the feller-buncher's handle on its stop: full rate (with the stick's
        // gain at 0.1/° its line-in ran back 10.1 mm, the stick arriving before the tilt).
        for (label, variant, seed) in [
            ("builtin", text.to_owned(), 2),
            ("gentler", gentler, 1),
            ("harder", harder, 3),
            ("feller", feller("12.0"), 1),
            ("feller at full rate", feller("25.0"), 4),
        ] {
            assert!(
                label == "builtin" || variant != text,
                "{name} ({label}) differs"
            );
            let (r, _) = run_with_trace(&variant, seed, &format!("{name}-{label}"));
            follows_from_behind_and_comes_to_rest(&r, &format!("{name} ({label}, seed {seed})"));
            assert!(metric(&r, "travel_m").abs() > 0.3, "{name} ({label}) moved");
        }
    }
}

/// A heavy load on the lines: the excavator drawing in 0.8–2 t, the feller-buncher moving
/// 1 t in its head. The stick's rate and pressure feedback damp its load mode, and the
/// servos weigh the payload and slow their references with it, so the tool still follows
/// from behind and comes to rest without running back. Before, the stick rang at 1.2 Hz after
/// release (1.5 t ran back 38.6 mm, 2 t 51 mm, 0.8 t at the harder push 18.8 mm; 2 t at full
/// rate still 33 mm with the feedback alone), and the feller-buncher's tilt gave way as its
/// stick braked the head (1 t ran back 18.5 mm on line-in, 14.1 mm on line-up; with the
/// references slowed by `√(M_empty/M)` instead of `M_empty/M`, 2 t at 18 N still 15.2 mm).
#[test]
fn a_heavy_load_follows_from_behind_and_comes_to_rest() {
    let loaded = |name: &str, payload_kg: f64, push_n: &str| {
        let text = builtin(name);
        assert!(text.contains("[operator]") && !text.contains("[environment]"));
        let with_payload = text.replace(
            "[operator]",
            &format!("[environment]\npayload_kg = {payload_kg:.1}\n\n[operator]"),
        );
        let pushed = with_payload
            .replace("[-3.0, 0.0,", &format!("[-{push_n}, 0.0,"))
            .replace(
                "0.0, 3.0, 0.0, 0.0, 0.0]",
                &format!("0.0, {push_n}, 0.0, 0.0, 0.0]"),
            );
        assert!(
            push_n == "3.0" || pushed != with_payload,
            "{name}: pushed at {push_n} N"
        );
        pushed
    };
    for (label, text, payload_kg, seed) in [
        ("line-in 1.5 t", loaded("line-in", 1500.0, "3.0"), 1500.0, 1),
        ("line-in 2 t", loaded("line-in", 2000.0, "3.0"), 2000.0, 2),
        (
            "line-in 0.8 t, harder",
            loaded("line-in", 800.0, "4.5"),
            800.0,
            3,
        ),
        (
            "line-in 2 t, full rate",
            loaded("line-in", 2000.0, "4.5"),
            2000.0,
            3,
        ),
        (
            "feller line-in 1 t",
            on_the_feller(&loaded("line-in", 1000.0, "12.0")),
            1000.0,
            1,
        ),
        (
            "feller line-up 1 t",
            on_the_feller(&loaded("line-up", 1000.0, "12.0")),
            1000.0,
            2,
        ),
        (
            "feller line-in 2 t, harder",
            on_the_feller(&loaded("line-in", 2000.0, "18.0")),
            2000.0,
            3,
        ),
    ] {
        let (r, trace) = run_with_trace(&text, seed, &label.replace([' ', ','], "-"));
        assert_eq!(trace.max("payload"), payload_kg, "{label}: loaded");
        follows_from_behind_and_comes_to_rest(&r, label);
        assert!(metric(&r, "travel_m").abs() > 0.5, "{label}: moved");
    }
}

#[test]
fn every_scenario_stays_within_the_pump_the_stops_the_energy_books_and_its_weight() {
    for (name, text) in BUILTIN {
        let (_, trace) = run_with_trace(text, 1, name);
        let machine = machines::load(&r_machine(text)).unwrap();
        stays_within_the_machine(name, &machine, &trace);
    }
}

/// A run's trace against what `machine` can do: the pumps' flow, power and pressure, its
/// joints' rates and stops, the energy books, and the weight it can push down with.
fn stays_within_the_machine(name: &str, machine: &control_core::machine::Machine, trace: &Trace) {
    let pump = machine.hydraulics.pump;
    // Flow sharing: the valves never take more than the pumps deliver, nor more power
    // than the engine gives (at the pressure the pump stood at).
    let flow = trace.max("pump:flow");
    assert!(
        flow <= pump.max_flow_m3_per_s * 1.0001,
        "{name}: {} L/min from pumps of {} L/min",
        flow * 6e4,
        pump.max_flow_m3_per_s * 6e4
    );
    let power = trace.max("pump:power");
    assert!(
        power <= pump.max_power_w * 1.05,
        "{name}: {power} W from {} W",
        pump.max_power_w
    );
    assert!(trace.max("pump:pressure") <= pump.max_pressure_pa * 1.0001);
    for (j, joint) in machine.joints.iter().enumerate() {
        // Rates as the hydraulics give them, and never past a stop by more than its give.
        let rate = trace
            .column(&format!("rate:{j}"))
            .iter()
            .fold(0.0f64, |m, r| m.max(r.abs()));
        assert!(
            rate <= 1.5 * joint.max_rate_rad_per_s,
            "{name}: joint {j} at {}°/s, its limit {}°/s",
            rate.to_degrees(),
            joint.max_rate_rad_per_s.to_degrees()
        );
        if !joint.limit.continuous {
            let q = trace.column(&format!("joint:{j}"));
            let give = 0.5f64.to_radians();
            assert!(
                q.iter()
                    .all(|q| *q >= joint.limit.min_rad - give && *q <= joint.limit.max_rad + give),
                "{name}: joint {j} passed a stop"
            );
        }
    }
    // The books close, and the environment gives back no more than it holds.
    let scale = trace.last("energy:scale");
    let residual = trace.last("energy:residual");
    assert!(
        residual.abs() <= 0.02 * scale,
        "{name}: {residual} J unexplained of {scale} J"
    );
    let given = trace.last("energy:environment_in");
    let held = trace.last("energy:environment_held");
    assert!(
        given <= held + 1e-3 * scale.max(1.0),
        "{name}: the environment gave {given} J and holds {held} J"
    );
    // The machine can push down on the world only as hard as it weighs.
    let weight_n = 9.806_65
        * (machine.links.iter().map(|l| l.mass_kg).sum::<f64>() + machine.undercarriage.mass_kg);
    let pushed = trace
        .column("contact:z")
        .iter()
        .fold(0.0f64, |m, f| m.max(*f));
    assert!(
        pushed < weight_n,
        "{name}: {pushed} N of reaction from a machine of {weight_n} N"
    );
}

/// Each line pushed on for 9 s, far past where the workspace ends (both machines; down, the
/// tool is still going 5 m below the tracks): the
/// controller's target brakes into the boundary (the soft stops) and stops there or slides
/// along it; the tool still follows from behind, moves back along the line by at most
/// 3 mm while pushed, comes to rest without running back, and the run ends normally within
/// what the machine can do. Without the soft stops the target halted on a joint limit with
/// the arm 0.3 s behind it: the feller-buncher's head overshot and came back 22 mm while
/// the hand still pushed.
#[test]
fn driven_past_the_workspace_boundary_the_tool_brakes_into_it_from_behind_and_stays_within_the_machine()
 {
    for name in LINES {
        let text = builtin(name);
        for (held, why) in [
            ("t_s = 3.5,", "the push"),
            ("t_s = 3.6,", "the release"),
            ("to_s = 3.5", "the pushed window"),
            ("from_s = 3.6", "the run-back window"),
            ("from_s = 4.5", "the rest window"),
            ("duration_s = 5.0", "the duration"),
        ] {
            assert!(
                text.contains(held),
                "{name}: {why} ({held:?}) is not where it was"
            );
        }
        let far = text
            .replace("t_s = 3.5,", "t_s = 9.5,")
            .replace("t_s = 3.6,", "t_s = 9.6,")
            .replace("to_s = 3.5", "to_s = 9.5")
            .replace("from_s = 3.6", "from_s = 9.6")
            .replace("from_s = 4.5", "from_s = 10.5")
            .replace("duration_s = 5.0", "duration_s = 12.0");
        let feller = on_the_feller(
            &far.replace("3.0, 0.0, 0.0, 0.0]", "12.0, 0.0, 0.0, 0.0]")
                .replace("[3.0, 0.0,", "[12.0, 0.0,")
                .replace("[-3.0, 0.0,", "[-12.0, 0.0,"),
        );
        for (label, text) in [("excavator", far), ("feller", feller)] {
            let label = format!("{name}-far-{label}");
            let (r, trace) = run_with_trace(&text, 1, &label);
            let machine = machines::load(&r_machine(&text)).unwrap();
            stays_within_the_machine(&label, &machine, &trace);
            let lead = metric(&r, "lead_m");
            assert!(lead <= 0.02, "{label}: the tool led the target by {lead} m");
            // At the boundary the head may settle back a little as the set-point arrives at its
            // limit (2.2 mm on the feller-buncher's line-in; 22 mm without soft stops); the
            // built-in lines keep their 1 mm bound.
            let pushed_back = metric(&r, "run_back_while_pushed_m");
            assert!(
                pushed_back <= 0.003,
                "{label}: back {pushed_back} m while pushed"
            );
            let back = metric(&r, "run_back_after_release_m");
            assert!(back <= 0.01, "{label}: ran back {back} m after release");
            let t = trace.column("t");
            assert!(*t.last().unwrap() > 11.9, "{label}: the run ended early");
            // Far enough to have met the boundary: beyond a line's built-in travel, and some
            // joint at its limit — or, where the machine's strength ends first (the
            // feller-buncher lifting its head at reach), the pump at its cut-off.
            let travel = metric(&r, "travel_m").abs();
            assert!(travel > 2.0, "{label}: {travel} m");
            let at_a_limit = machine.joints.iter().enumerate().any(|(j, joint)| {
                let q = trace.last(&format!("joint:{j}"));
                !joint.limit.continuous
                    && (q - joint.limit.min_rad).min(joint.limit.max_rad - q) < 1f64.to_radians()
            });
            let at_cut_off =
                trace.max("pump:pressure") >= 0.99 * machine.hydraulics.pump.max_pressure_pa;
            // (Down, with no soil in the line scenarios, the tool is still going 5 m below
            // the tracks when the push ends: no boundary there.)
            assert!(
                name == "line-down" || at_a_limit || at_cut_off,
                "{label}: neither a joint limit nor the pump's cut-off reached"
            );
        }
    }
}

/// The machine a scenario text names.
fn r_machine(text: &str) -> String {
    let line = text.lines().find(|l| l.starts_with("machine = ")).unwrap();
    line.trim_start_matches("machine = ")
        .trim_matches('"')
        .to_owned()
}

#[test]
fn a_push_into_every_stop_reaches_the_pump_pressure_and_is_logged_but_ends_nothing() {
    for (machine_name, dof) in [("excavator-cat215", 4), ("feller-buncher-cat325", 5)] {
        let machine = machines::load(machine_name).unwrap();
        for j in 1..dof {
            let limit = machine.joints[j].limit;
            let home = machine.joints[j].home_rad;
            for (end, target) in [("min", limit.min_rad), ("max", limit.max_rad)] {
                let beyond = (target - home).to_degrees() + if end == "min" { -10.0 } else { 10.0 };
                let text = format!(
                    "name = \"stop-{j}-{end}\"\ntitle = \"push into a stop\"\nreproduces = \"-\"\nmachine = \"{machine_name}\"\nduration_s = 10.0\nsensors = \"ideal\"\n[operator]\nkind = \"setpoints\"\nsteps = [{{ t_s = 0.5, joint = {j}, delta_deg = {beyond} }}]\n"
                );
                let (r, trace) =
                    run_with_trace(&text, 1, &format!("{machine_name}-stop-{j}-{end}"));
                let q = trace.column(&format!("joint:{j}"));
                let past = q
                    .iter()
                    .map(|q| if end == "min" { target - q } else { q - target })
                    .fold(f64::NEG_INFINITY, f64::max);
                assert!(
                    past <= 0.5f64.to_radians(),
                    "{machine_name} joint {j} {end}: {}° past its stop",
                    past.to_degrees()
                );
                let pressure = trace.column(&format!("pressure:{j}:head"))[5000..]
                    .iter()
                    .chain(&trace.column(&format!("pressure:{j}:rod"))[5000..])
                    .fold(0.0f64, |m, p| m.max(*p));
                assert!(
                    pressure >= 0.95 * machine.hydraulics.pump.max_pressure_pa,
                    "{machine_name} joint {j} {end}: {pressure} Pa pushing into the stop"
                );
                assert!(
                    r.events.iter().any(|e| e.kind == "end_stop"),
                    "{machine_name} joint {j} {end}: no end_stop event"
                );
                let balance = trace.last("energy:residual").abs() / trace.last("energy:scale");
                assert!(balance <= 0.02, "{machine_name} joint {j} {end}: {balance}");
            }
        }
    }
}

#[test]
fn grabbing_a_tree_closes_a_pressure_limited_clamp_and_makes_no_energy() {
    let (r, trace) = run_with_trace(builtin("tree-cutting"), 1, "tree-cutting");
    let t = trace.column("t");
    let grab = r.events.iter().find(|e| e.kind == "grabbed").unwrap().t_s;
    let window: Vec<usize> = (0..t.len())
        .filter(|&k| t[k] >= grab && t[k] <= grab + 2.5)
        .collect();
    let force = window
        .iter()
        .map(|&k| {
            let f = ["contact:x", "contact:y"].map(|c| trace.column(c)[k]);
            f[0].hypot(f[1])
        })
        .fold(0.0f64, f64::max);
    // The arms pull with at most their relief force (plus the trunk the head presses on).
    assert!(
        force <= GRAB_FORCE_N + 20e3,
        "{force} N while the arms close (the old spring: 387 kN)"
    );
    let machine = machines::load("feller-buncher-cat325").unwrap();
    for (j, joint) in machine.joints.iter().enumerate() {
        let rate = window
            .iter()
            .map(|&k| trace.column(&format!("rate:{j}"))[k].abs())
            .fold(0.0f64, f64::max);
        assert!(
            rate <= joint.max_rate_rad_per_s * 1.5,
            "joint {j} at {rate} rad/s"
        );
    }
    // The grab arms are the machine's cylinders: their work is booked as theirs, and the
    // books close with it.
    let residual = trace.last("energy:residual").abs() / trace.last("energy:scale");
    assert!(residual <= 0.02, "{residual}");
    assert!(trace.last("energy:environment_in") <= trace.last("energy:environment_held"));
    // Cut free, the tree rode in the head and left it on the bunch.
    assert!(trace.max("payload") > 600.0);
    assert_eq!(trace.last("payload"), 0.0);
}

#[test]
fn a_recording_carries_the_pump_and_the_base() {
    let path = temp("lift.mcap");
    let s = scenario::load("lift-visual").unwrap();
    scenario::run(
        &s,
        &RunOptions {
            out: Some(path.clone()),
            ..RunOptions::default()
        },
    )
    .unwrap();
    let recording = read(&path).unwrap();
    let pump: Vec<_> = recording.topic(Topic::Pump).collect();
    assert!(pump.len() >= 999, "{} /machine/pump messages", pump.len());
    assert!(
        pump.iter()
            .all(|m| m.message()["pressure_pa"].as_f64().unwrap() > 0.0)
    );
    let lifted = recording
        .topic(Topic::Tip)
        .filter_map(|m| m.message()["base"]["track_lift_m"].as_f64())
        .fold(0.0f64, f64::max);
    assert!(
        lifted > 0.02,
        "the tip-over shows in the recording: {lifted} m"
    );
    std::fs::remove_file(&path).unwrap();
}

/// A 3.5 t (or lighter) load in the bucket, swung over the side with the stick in, and the
/// hand pushing the handle out for 10 s; `ground` says whether there is soil under the tool
/// (without it, the tool reaches out over a trench).
fn reaching_out(payload_kg: f64, ground: bool) -> String {
    format!(
        r#"name = "reach-out"
title = "a load in the bucket carried out over the side"
reproduces = "-"
machine = "excavator-cat215"
duration_s = 12.0
mode = "rate"
reflection = "none"
start_joints_deg = [90.0, 30.0, -90.0, -60.0]
[environment]
ground = {ground}
payload_kg = {payload_kg}
[operator]
kind = "script"
keyframes = [{{ t_s = 0.0, force = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0] }}, {{ t_s = 0.5, force = [3.0, 0.0, 0.0, 0.0, 0.0, 0.0] }}, {{ t_s = 10.5, force = [3.0, 0.0, 0.0, 0.0, 0.0, 0.0] }}]
"#
    )
}

#[test]
fn a_load_carried_out_past_the_tipping_line_over_a_trench_falls_over_and_the_run_goes_on() {
    for seed in [1, 2] {
        let (r, trace) = run_with_trace(&reaching_out(3500.0, false), seed, "fall");
        let at = |kind: &str| {
            r.events
                .iter()
                .find(|e| e.kind == kind)
                .unwrap_or_else(|| panic!("seed {seed}: no {kind} in {:?}", r.events))
                .t_s
        };
        let (tipped, fell) = (at("tip_over"), at("fell_over"));
        assert!(
            tipped < fell,
            "seed {seed}: tipped {tipped} s, fell {fell} s"
        );
        let t = trace.column("t");
        let roll = trace.column("base:roll");
        let fallen: Vec<usize> = (0..t.len()).filter(|&k| t[k] > fell + 0.01).collect();
        assert!(
            fallen.len() > 1000,
            "seed {seed}: the run ended at the fall"
        );
        let first = fallen[0];
        assert!(
            roll[first].abs() >= 30f64.to_radians() - 1e-3,
            "seed {seed}: fell at a roll of {}°",
            roll[first].to_degrees()
        );
        // Fallen, it stands still: the pose, the joints, no flow from the pump.
        for column in ["base:roll", "base:pitch", "joint:1", "joint:2", "joint:3"] {
            let c = trace.column(column);
            assert!(
                fallen.iter().all(|&k| c[k] == c[first]),
                "seed {seed}: {column} moved after the fall"
            );
        }
        assert!(fallen.iter().all(|&k| trace.column("pump:flow")[k] == 0.0));
        // The motion the fall ends is booked as lost in the ground: the books still close.
        let balance = trace.last("energy:residual").abs() / trace.last("energy:scale");
        assert!(balance <= 0.02, "seed {seed}: {balance}");
    }
    // Lighter, the machine holds the load at full reach: no track lifts.
    let (r, trace) = run_with_trace(&reaching_out(2500.0, false), 1, "holds");
    assert!(
        r.events
            .iter()
            .all(|e| e.kind != "tip_over" && e.kind != "fell_over"),
        "{:?}",
        r.events
    );
    assert!(trace.max("track_lift") < 0.02);
    // Over soil, the bucket comes down on the ground and the machine leans on it.
    let (r, trace) = run_with_trace(&reaching_out(3500.0, true), 1, "leans");
    assert!(r.events.iter().any(|e| e.kind == "tip_over"));
    assert!(r.events.iter().all(|e| e.kind != "fell_over"));
    let roll = trace
        .column("base:roll")
        .iter()
        .fold(0.0f64, |m, r| m.max(r.abs()));
    assert!(roll < 20f64.to_radians(), "{}°", roll.to_degrees());
    assert!(
        trace.column("true_force:z").iter().any(|f| *f < -50e3),
        "the bucket never bore on the ground"
    );
}
