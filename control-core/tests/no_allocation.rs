//! FK, IK (every machine and approach, success and error paths), the selector and the
//! Jacobians allocate nothing: counted by `allocation-counter`'s global allocator.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test and bench code: a panic is the failure report"
)]

use control_core::description::MachineFile;
use control_core::kinematics::{
    ConditionNumber, ExcavatorTarget, HeadTargetApproach1, HeadTargetApproach2,
};
use control_core::machine::{Arm, Machine};
use nalgebra::Vector3;
fn machine(text: &str) -> Machine {
    toml::from_str::<MachineFile>(text)
        .unwrap()
        .into_machine()
        .unwrap()
}

fn allocations_in(f: impl FnOnce()) -> u64 {
    allocation_counter::measure(f).count_total
}

#[test]
fn kinematics_allocate_nothing() {
    let Arm::Excavator(exc) =
        machine(include_str!("../../assets/machines/excavator-cat215.toml")).arm
    else {
        panic!("excavator")
    };
    let Arm::FellerBuncher(fb) = machine(include_str!(
        "../../assets/machines/feller-buncher-cat325.toml"
    ))
    .arm
    else {
        panic!("feller-buncher")
    };
    let exc_seed = [0.0, 0.44, -1.75, -0.7];
    let fb_seed = [0.0, 0.52, -1.66, 1.13, 0.0];
    let mut checksum = 0.0;
    let count = allocations_in(|| {
        for i in 0..200 {
            let t = f64::from(i) * 0.01;
            let tool = exc.bucket_tip_offset();
            let pose = exc.fk(&[t, 0.4, -1.7 + t, -0.6]).unwrap();
            let target = ExcavatorTarget {
                r_m: pose.cylindrical.r_m,
                theta_rad: pose.cylindrical.theta_rad,
                z_m: pose.cylindrical.z_m,
                bucket_angle_rad: pose.bucket_angle_rad,
            };
            checksum += exc
                .ik(&target, tool, &exc_seed, false)
                .map_or(0.0, |s| s.as_slice()[0][1]);
            let far = ExcavatorTarget {
                r_m: 50.0,
                ..target
            };
            checksum += exc.ik(&far, tool, &exc_seed, false).map_or(1.0, |_| 0.0);
            checksum += exc.task_jacobian(&exc_seed, tool).condition_number();

            let q = [t, 0.5, -1.6, 1.0, 0.1];
            let pose = fb.fk(&q).unwrap();
            let p = pose.head_in_base.translation.vector;
            let a1 = HeadTargetApproach1 {
                position_m: p,
                pitch_rad: pose.pitch_rad,
                roll_rad: pose.roll_rad,
            };
            checksum += fb
                .ik_approach1(&a1, &fb_seed, false)
                .map_or(0.0, |s| s.as_slice()[0][0]);
            let a2 = HeadTargetApproach2 {
                position_m: p,
                x_axis: pose.head_in_base.rotation * Vector3::x(),
            };
            checksum += fb
                .ik_approach2(&a2, &fb_seed, true)
                .map_or(0.0, |s| s.len() as f64);
            let bad = HeadTargetApproach2 {
                position_m: p,
                x_axis: Vector3::zeros(),
            };
            checksum += fb.ik_approach2(&bad, &fb_seed, true).map_or(1.0, |_| 0.0);
            checksum += fb.task_jacobian_approach1(&q).condition_number();
            checksum += fb.task_jacobian_approach2(&q).condition_number();
            checksum += fb.chain().jacobian(&q, &Vector3::zeros())[(0, 0)];
        }
    });
    assert!(checksum.is_finite());
    assert_eq!(count, 0, "kinematics allocated {count} times");
}

#[test]
fn the_counter_sees_allocations() {
    let count = allocations_in(|| {
        std::hint::black_box(vec![1u8; 16]);
    });
    assert_eq!(count, 1);
}

#[test]
fn force_estimates_allocate_nothing() {
    use control_core::dynamics::{ExcavatorGravity, JointMotion, Parameterised, RigidBody};
    use control_core::estimation::ForceEstimator;
    let machine = machine(include_str!("../../assets/machines/excavator-cat215.toml"));
    let Arm::Excavator(arm) = machine.arm else {
        panic!("excavator")
    };
    let links: [control_core::machine::LinkInertia; 4] = machine.links.clone().try_into().unwrap();
    let p = ExcavatorGravity::parameters(arm.chain(), &links);
    let statics = ForceEstimator::new(
        &machine,
        arm,
        Box::new(Parameterised {
            model: ExcavatorGravity,
            parameters: p,
        }),
    )
    .unwrap();
    let dynamic = ForceEstimator::new(
        &machine,
        arm,
        Box::new(RigidBody::from_links(*arm.chain(), &links)),
    )
    .unwrap();
    let pressures = [[6e6, 2e6], [14e6, 3e6], [9e6, 4e6], [8e6, 2e6]];
    let mut checksum = 0.0;
    let count = allocations_in(|| {
        for i in 0..200 {
            let t = f64::from(i) * 0.005;
            let motion = JointMotion {
                q_rad: [t, 0.4, -1.7 + t, -0.6],
                qd_rad_per_s: [0.1; 4],
                qdd_rad_per_s2: [0.2; 4],
            };
            checksum += statics
                .estimate(&motion, &pressures)
                .map_or(0.0, |e| e.force[2]);
            checksum += dynamic
                .estimate(&motion, &pressures)
                .map_or(0.0, |e| e.force[0]);
        }
    });
    assert!(checksum.is_finite());
    assert_eq!(count, 0, "force estimates allocated {count} times");
}
