//! Machine descriptions: the built-in files carry the thesis's tables exactly, convert to
//! SI once, and a bad file is refused with the file, the field and the reason.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test and bench code: a panic is the failure report"
)]

use control_core::controller::{Approach1, TaskSpace};
use control_core::machine::{Actuator, Arm, Linkage, Machine};
use hydrotwin::machines::{self, MachineLoadError};
use hydrotwin_tests::{excavator_machine, feller_buncher_machine};
use std::f64::consts::PI;

const EXCAVATOR: &str = include_str!("../../assets/machines/excavator-cat215.toml");
const FELLER_BUNCHER: &str = include_str!("../../assets/machines/feller-buncher-cat325.toml");
const IN2: f64 = 0.0254 * 0.0254;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * b.abs().max(1.0)
}

/// Head and rod areas of all the actuator's cylinders together, m².
fn cylinder_areas(actuator: &Actuator) -> (f64, f64) {
    match actuator {
        Actuator::Cylinder { cylinder, .. } => {
            let n = f64::from(cylinder.count);
            (n * cylinder.head_area_m2, n * cylinder.rod_area_m2)
        }
        Actuator::SwingMotor { .. } => panic!("expected a cylinder"),
    }
}

#[test]
fn excavator_carries_tables_6_3_6_5_6_7_6_8_in_si() {
    let m = excavator_machine();
    assert_eq!(m.id, "excavator-cat215");
    assert_eq!(m.dof(), 4);
    // Table 6.3: areas in in², the rod area as published (the rod-side annulus); the boom row
    // is its two cylinders' total (twice the bucket row), so each of them has half.
    let published = [(31.80, 19.92), (23.75, 14.13), (15.90, 9.96)];
    for (actuator, (head, rod)) in m.actuators[1..].iter().zip(published) {
        let (h, r) = cylinder_areas(actuator);
        assert!(close(h, head * IN2) && close(r, rod * IN2), "{h} {r}");
    }
    // Table 6.5.
    let Actuator::Cylinder {
        linkage: Linkage::TwoBar(boom),
        ..
    } = &m.actuators[1]
    else {
        panic!("boom two-bar")
    };
    assert!(close(boom.a_m, 1.9998) && close(boom.b_m, 0.624));
    let Actuator::Cylinder {
        linkage: Linkage::FourBar(bucket),
        ..
    } = &m.actuators[3]
    else {
        panic!("bucket four-bar")
    };
    assert!(close(bucket.r_m[0], 0.3249) && close(bucket.r_m[3], 0.5486));
    assert!(
        close(bucket.gamma_rad, 0.0468407)
            && close(bucket.alpha_rad, 0.3469905)
            && close(bucket.l_m, 1.6027)
    );
    // Table 6.7: N/mm → N/m, 100 N·m/rad → N·m/rad, 0.0001 rad → rad; the default kd is the
    // certified one, the table's own in its profile.
    let g = m.joystick.gains;
    assert!(close(g[0].kp_max, 4000.0) && close(g[0].kp_nom, 600.0) && close(g[0].kp_min, 300.0));
    assert!(close(g[0].kd, 120.0) && close(g[0].deadband, 0.0015));
    let printed = m
        .joystick
        .profile("thesis-table-6-7")
        .expect("the table as printed");
    assert!(close(printed[0].kd, 60.0) && close(printed[2].kd, 60.0));
    assert!(close(g[4].kp_max, 10.0) && close(g[4].kd, 3.0) && close(g[4].deadband, 0.005));
    assert!(close(g[3].deadband, 0.2));
    // Table 6.8: kN → N.
    assert_eq!(m.force_saturation, [50e3, 50e3, 50e3, 40e3, 40e3, 40e3]);
    assert!(
        m.joystick.detent.is_none(),
        "the thesis used no detent on the excavator"
    );
    // A non-zero boom offset d2 exercises that path of the IK.
    let Arm::Excavator(arm) = m.arm else {
        panic!("excavator arm")
    };
    assert!(close(arm.chain().links()[1].d_m, 0.15));
}

#[test]
fn feller_buncher_carries_tables_6_4_6_6_6_9_6_10_6_11_in_si() {
    let m = feller_buncher_machine();
    assert_eq!(m.dof(), 5);
    // Table 6.4: diameters in mm, per cylinder; the rod side is the annulus.
    let published = [(120.0, 85.0), (150.0, 105.0), (150.0, 105.0), (152.4, 63.5)];
    for (actuator, (bore, rod)) in m.actuators[1..].iter().zip(published) {
        let Actuator::Cylinder { cylinder, .. } = actuator else {
            panic!("expected a cylinder")
        };
        let (h, r) = (cylinder.head_area_m2, cylinder.rod_area_m2);
        let (bore, rod) = (bore * 1e-3, rod * 1e-3);
        assert!(close(h, PI / 4.0 * bore * bore) && close(r, PI / 4.0 * (bore * bore - rod * rod)));
    }
    let Actuator::Cylinder {
        linkage: Linkage::FourBar(tilt),
        ..
    } = &m.actuators[3]
    else {
        panic!("tilt four-bar")
    };
    assert!(close(tilt.r_m[1], 0.5637) && close(tilt.gamma_rad, 0.0728) && close(tilt.l_m, 2.3163));
    let Actuator::Cylinder {
        linkage: Linkage::TwoBar(head),
        ..
    } = &m.actuators[4]
    else {
        panic!("head two-bar")
    };
    assert!(close(head.a_m, 0.634) && close(head.b_m, 0.588));
    let g = m.joystick.gains;
    assert!(close(g[2].kp_max, 9000.0) && close(g[5].kp_min, 24.0) && close(g[3].deadband, 0.035));
    assert_eq!(m.force_saturation, [30e3, 30e3, 30e3, 40e3, 40e3, 40e3]);
    let detent = m.joystick.detent.expect("table 6.11");
    assert!(close(detent[0].force_drop, 2.0) && close(detent[0].kp1, 300.0));
    assert!(
        close(detent[3].force_drop, 0.8)
            && close(detent[3].kp1, 3.0)
            && close(detent[5].force_drop, 0.0)
    );
    assert_eq!(
        m.axis_map.len(),
        5,
        "every task coordinate has a joystick axis"
    );
}

#[test]
fn every_section_names_its_source_and_assumed_values_are_marked() {
    for m in [excavator_machine(), feller_buncher_machine()] {
        assert!(m.provenance.iter().all(|p| !p.source.is_empty()));
        let joints: Vec<_> = m
            .provenance
            .iter()
            .filter(|p| p.section.starts_with("joints["))
            .collect();
        assert_eq!(joints.len(), m.dof());
        assert!(
            joints.iter().all(|p| p.assumed.iter().any(|a| a == "a_mm")),
            "DH lengths are assumed"
        );
        let gains = m
            .provenance
            .iter()
            .find(|p| p.section == "joystick_gains")
            .unwrap();
        assert!(
            gains.source.contains("table 6.")
                && gains.assumed == ["x.kd_n_s_per_mm", "y.kd_n_s_per_mm", "z.kd_n_s_per_mm"],
            "tables 6.7/6.9 but for the certified translation damping"
        );
        let printed = m
            .provenance
            .iter()
            .find(|p| {
                p.section
                    .starts_with("joystick_gain_profiles.thesis-table-6-")
            })
            .unwrap();
        assert!(
            printed.assumed.is_empty() && printed.source.contains("as printed"),
            "the printed table is the thesis's"
        );
    }
}

/// Replaces `from` (which must occur) in `text` and loads the result.
fn load_changed(text: &str, from: &str, to: &str) -> MachineLoadError {
    assert!(text.contains(from), "fixture text {from:?} not found");
    match machines::parse("bad.toml", &text.replacen(from, to, 1)) {
        Ok(_) => panic!("{from:?} → {to:?} was accepted"),
        Err(error) => error,
    }
}

fn assert_names(error: &MachineLoadError, field: &str, reason: &str) {
    let message = error.to_string();
    assert!(message.starts_with("bad.toml: "), "{message}");
    assert!(
        message.contains(&format!("field `{field}`")),
        "{message} should name `{field}`"
    );
    assert!(message.contains(reason), "{message} should say {reason:?}");
}

/// Every built-in machine's default gains pass (4.14) on every axis, alone and with the
/// default hand, with K_max headroom to spare; its `thesis-table-*` profile keeps the thesis's
/// stiffnesses and damping exactly, and breaks (4.14) on the translation axes, which is why it
/// is not the default.
#[test]
fn default_gains_are_certified_and_the_printed_table_is_a_profile() {
    use control_core::analysis::HandModel;
    use control_core::controller::certify_gains;
    for (m, table) in [
        (excavator_machine(), "thesis-table-6-7"),
        (feller_buncher_machine(), "thesis-table-6-9"),
    ] {
        let hand = HandModel::default();
        let printed = m.joystick.profile(table).expect("the printed table");
        assert_eq!(m.joystick.profile_names(), ["default", table]);
        for (a, (g, p)) in m.joystick.gains.iter().zip(&printed).enumerate() {
            let c = certify_gains(&m.joystick, &hand, a, g);
            // By hand: B² − 4·M·K_max and (B + B_h)² − 4·(M + M_h)·(K_max + K_h).
            let (mass, (hm, hb, hk)) = (
                control_core::controller::flotor_inertia(&m.joystick, a),
                control_core::controller::hand_on_axis(&hand, a),
            );
            let alone = g.kd * g.kd - 4.0 * mass * g.kp_max;
            let with_hand = (g.kd + hb).powi(2) - 4.0 * (mass + hm) * (g.kp_max + hk);
            assert!(close(c.margin, alone) && close(c.margin_with_hand, with_hand));
            assert!(alone > 0.0 && with_hand > 0.0, "{} axis {a}", m.id);
            let headroom = 1.0 - g.kp_max / c.largest_certified_k_max;
            assert!(headroom > 0.05, "{} axis {a}: headroom {headroom}", m.id);
            // The profile differs from the default only in the translation damping.
            assert_eq!(
                (p.kp_max, p.kp_nom, p.kp_min, p.deadband),
                (g.kp_max, g.kp_nom, g.kp_min, g.deadband)
            );
            if a < 3 {
                assert!(close(p.kd, 60.0), "table kd 0.06 N·s/mm");
                assert!(!certify_gains(&m.joystick, &hand, a, p).certified);
            } else {
                assert_eq!(p.kd, g.kd);
            }
        }
    }
}

#[allow(
    clippy::too_many_lines,
    reason = "a table of bad values, one case each, with the field and reason each must name"
)]
#[test]
fn bad_values_are_named_by_file_field_and_reason() {
    let cases = [
        (
            "min_deg = -50.0",
            "min_deg = 80.0",
            "joints[1].max_deg",
            "must exceed min_deg",
        ),
        (
            "home_deg = -100.0",
            "home_deg = 10.0",
            "joints[2].home_deg",
            "outside the limits",
        ),
        (
            "max_rate_deg_per_s = 20.0",
            "max_rate_deg_per_s = -1.0",
            "joints[1].max_rate_deg_per_s",
            "positive",
        ),
        (
            "alpha_deg = 90.0",
            "alpha_deg = 0.0",
            "joints",
            "alpha = 90°",
        ),
        (
            "mass_kg = 1900.0",
            "mass_kg = 0.0",
            "links[1].mass_kg",
            "positive",
        ),
        (
            "[120.0, 4100.0, 4150.0",
            "[120.0, 4100.0, 9150.0",
            "links[1].inertia_kg_m2",
            "triangle inequality",
        ),
        (
            "rod_area_in2 = 19.92",
            "rod_area_in2 = 40.0",
            "actuators[1].cylinder.rod_area_in2",
            "smaller than the head area",
        ),
        (
            "head_area_in2 = 31.80,",
            "head_area_in2 = 31.80, head_diameter_mm = 100.0,",
            "actuators[1].cylinder",
            "either",
        ),
        (
            "beta_direction = 1 }",
            "beta_direction = 2 }",
            "actuators[1].two_bar.beta_direction",
            "1 or -1",
        ),
        (
            "kp_min_n_per_mm = 0.3, kd",
            "kp_min_n_per_mm = 0.9, kd",
            "joystick_gains.x.kp_nom_n_per_mm",
            "kp_min ≤ kp_nom",
        ),
        (
            "[joystick_gain_profiles.thesis-table-6-7]",
            "[joystick_gain_profiles.default]",
            "joystick_gain_profiles.default",
            "the name of [joystick_gains]",
        ),
        (
            "[joystick_gain_profiles.thesis-table-6-7]",
            "[joystick_gain_profiles.Table]",
            "joystick_gain_profiles.Table",
            "lower-case",
        ),
        (
            "x_kn = 50.0",
            "x_kn = 0.0",
            "force_saturation.x_kn",
            "positive",
        ),
        (
            "task = \"r\"",
            "task = \"pitch\"",
            "axis_map.map[0].task",
            "not a task coordinate",
        ),
        (
            "joystick_axis = \"ry\"",
            "joystick_axis = \"rx\"",
            "axis_map.map[3].joystick_axis",
            "deadband",
        ),
        (
            "full_scale_rate_m_per_s = 0.6 },\n  { joystick_axis = \"y\"",
            "full_scale_rate_deg_per_s = 0.6 },\n  { joystick_axis = \"y\"",
            "axis_map.map[0].full_scale_rate_m_per_s",
            "is a length",
        ),
        (
            "\"max_rate_deg_per_s\", \"home_deg\"]\na_mm = 300.0",
            "\"max_rate\"]\na_mm = 300.0",
            "joints[0].assumed[3]",
            "not a field",
        ),
        (
            "id = \"excavator-cat215\"",
            "id = \"Excavator 215\"",
            "id",
            "lower-case",
        ),
        // The bucket cylinder retracting past the joint's limit, towards the four-bar's dead
        // centre at -103.4° (the stop the file had before the hydraulic twin).
        (
            "min_length_mm = 876.20",
            "min_length_mm = 860.00",
            "actuators[3].cylinder.min_length_mm",
            "the cylinder is the joint's stop",
        ),
        // A range that ends within 2° of that dead centre.
        (
            "min_deg = -100.0",
            "min_deg = -102.0",
            "actuators[3].cylinder",
            "dl/dθ changes sign",
        ),
        (
            "max_rate_deg_per_s = 40.0",
            "max_rate_deg_per_s = 60.0",
            "joints[3].max_rate_deg_per_s",
            "more than the hydraulics give",
        ),
        // The bucket angle's full scale before the hydraulic twin: at home it needs the
        // bucket at 47.8°/s against its 40°/s.
        (
            "task = \"bucket_angle\", full_scale_rate_deg_per_s = 28.0",
            "task = \"bucket_angle\", full_scale_rate_deg_per_s = 35.0",
            "axis_map.map[3].full_scale_rate_deg_per_s",
            "needs bucket at 47.8°/s at the home pose",
        ),
        (
            "circuit = \"load_sensing_flow_sharing\"",
            "circuit = \"open_centre\"",
            "hydraulics.circuit",
            "is not modelled",
        ),
        (
            "relief_pressure_mpa = 36.0",
            "relief_pressure_mpa = 30.0",
            "hydraulics.relief_pressure_mpa",
            "port reliefs",
        ),
        (
            "cushion_mm = 20.0",
            "cushion_mm = 400.0",
            "actuators[3].cylinder.cushion_mm",
            "quarter of the",
        ),
    ];
    for (from, to, field, reason) in cases {
        assert_names(&load_changed(EXCAVATOR, from, to), field, reason);
    }
    let detent = load_changed(
        FELLER_BUNCHER,
        "force_drop_n = 2.00, kp_n_per_mm = 4.0",
        "force_drop_n = 9.00, kp_n_per_mm = 4.0",
    );
    assert_names(&detent, "detent.x.force_drop_n", "deadband edge");
    let pitch = load_changed(
        FELLER_BUNCHER,
        "task = \"pitch\", full_scale_rate_deg_per_s = 13.0",
        "task = \"pitch\", full_scale_rate_deg_per_s = 18.0",
    );
    assert_names(
        &pitch,
        "axis_map.map[3].full_scale_rate_deg_per_s",
        "needs tilt at 27.5°/s",
    );
}

/// The largest `|q̇_j|/q̇_max,j` that moving task coordinate `k` alone at `scale` times its
/// full-scale rate needs at home, from the closed-form IK one millisecond ahead (not the
/// Jacobian the loader inverts).
fn joint_rate_share<const N: usize>(
    task: &dyn TaskSpace<N>,
    machine: &Machine,
    k: usize,
    scale: f64,
) -> f64 {
    const DT: f64 = 1e-3;
    let home: [f64; N] = machine.home_rad().try_into().unwrap();
    let rate = machine
        .axis_map
        .iter()
        .find(|m| m.task == machine.task_coordinates()[k])
        .unwrap()
        .full_scale_rate;
    let mut target = task.task_of(&home).unwrap();
    target[k] += rate.abs() * scale * DT;
    let q = task.joints_for(&target, &home).unwrap();
    (0..N)
        .map(|j| (q[j] - home[j]).abs() / DT / machine.joints[j].max_rate_rad_per_s)
        .fold(0.0, f64::max)
}

#[test]
fn every_full_scale_task_rate_is_one_the_joints_give_at_home() {
    let excavator = excavator_machine();
    let Arm::Excavator(arm) = excavator.arm else {
        panic!("an excavator");
    };
    let feller_buncher = feller_buncher_machine();
    let Arm::FellerBuncher(head) = feller_buncher.arm else {
        panic!("a feller-buncher");
    };
    let approach1 = Approach1(head);
    let mut shares = Vec::new();
    for k in 0..4 {
        shares.push(("excavator", k, joint_rate_share(&arm, &excavator, k, 1.0)));
    }
    for k in 0..5 {
        shares.push((
            "feller-buncher",
            k,
            joint_rate_share(&approach1, &feller_buncher, k, 1.0),
        ));
    }
    for (machine, k, share) in &shares {
        assert!(
            *share <= 1.0 + 1e-3,
            "{machine}: coordinate {k} at full scale needs {share:.3} of a joint's rate limit"
        );
    }
    // The bound is met, not passed by far: the bucket angle and the head's pitch at the
    // full scales the files had before (35 and 18 °/s) would need more than the joints give.
    assert!(joint_rate_share(&arm, &excavator, 3, 35.0 / 28.0) > 1.1);
    assert!(joint_rate_share(&approach1, &feller_buncher, 3, 18.0 / 13.0) > 1.1);
}

#[test]
fn structural_errors_name_the_field_and_the_line() {
    let missing = load_changed(EXCAVATOR, "d_mm = 150.0\n", "");
    assert_names(&missing, "joints[1]", "missing field `d_mm`");
    assert!(missing.to_string().contains("line "), "{missing}");

    let wrong_type = load_changed(EXCAVATOR, "mass_kg = 950.0", "mass_kg = \"heavy\"");
    assert_names(&wrong_type, "links[2].mass_kg", "");
    assert!(wrong_type.to_string().contains("line "), "{wrong_type}");

    let unknown = load_changed(
        EXCAVATOR,
        "mass_kg = 950.0",
        "mass_kg = 950.0\nmass_lb = 2094.0",
    );
    assert_names(&unknown, "links[2].mass_lb", "unknown field");

    let syntax = load_changed(EXCAVATOR, "kind = \"excavator\"", "kind = \"excavator");
    assert_names(&syntax, "(document)", "");
    assert!(syntax.to_string().contains("line 13"), "{syntax}");

    let kind = load_changed(EXCAVATOR, "kind = \"excavator\"", "kind = \"crane\"");
    assert_names(&kind, "kind", "crane");
}

#[test]
fn unknown_machine_lists_the_built_ins() {
    let error = machines::load("no-such-machine").unwrap_err().to_string();
    assert!(
        error.contains("excavator-cat215") && error.contains("feller-buncher-cat325"),
        "{error}"
    );
}

#[test]
fn a_file_path_loads_like_a_built_in() {
    let path = std::env::temp_dir().join(format!("hydrotwin-machine-{}.toml", std::process::id()));
    std::fs::write(&path, FELLER_BUNCHER).unwrap();
    let from_file = machines::load(path.to_str().unwrap());
    std::fs::remove_file(&path).unwrap();
    assert_eq!(from_file.unwrap(), feller_buncher_machine());
}
