//! Kinematics benchmarks: FK, closed-form IK for each machine and approach, Jacobians, and,
//! in the same run, the `k` crate's numeric Jacobian IK on the same DH chains over the same
//! 10 000 random reachable targets (time per solve and success rate for both).
//!
//! `cargo bench -p control-core --bench kinematics`

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test and bench code: a panic is the failure report"
)]

use control_core::description::MachineFile;
use control_core::kinematics::{
    ConditionNumber, DhChain, Excavator, ExcavatorTarget, FellerBuncher, HeadTargetApproach1,
    HeadTargetApproach2, JointLimit, wrapped_difference,
};
use control_core::machine::Arm;
use criterion::{Criterion, criterion_group, criterion_main};
use k::nalgebra as kna;
use k::prelude::*;
use nalgebra::Vector3;
use std::hint::black_box;
use std::time::Instant;

const TARGETS: usize = 10_000;
/// Timed passes over the targets; the table gives their median.
const TIMED_PASSES: usize = 3;

/// SplitMix64: a tiny deterministic generator, so both solvers see the same targets.
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn within<const N: usize>(&mut self, limits: &[JointLimit; N]) -> [f64; N] {
        let mut q = [0.0; N];
        for (v, l) in q.iter_mut().zip(limits) {
            let (lo, hi) = if l.continuous {
                (-std::f64::consts::PI, std::f64::consts::PI)
            } else {
                (l.min_rad, l.max_rad)
            };
            *v = lo + (hi - lo) * self.next_f64();
        }
        q
    }
}

fn machines() -> (Excavator, FellerBuncher, [f64; 4], [f64; 5]) {
    let load = |text: &str| {
        toml::from_str::<MachineFile>(text)
            .unwrap()
            .into_machine()
            .unwrap()
    };
    let exc = load(include_str!("../../assets/machines/excavator-cat215.toml"));
    let fb = load(include_str!(
        "../../assets/machines/feller-buncher-cat325.toml"
    ));
    let exc_home: [f64; 4] = exc.home_rad().try_into().unwrap();
    let fb_home: [f64; 5] = fb.home_rad().try_into().unwrap();
    let (Arm::Excavator(exc), Arm::FellerBuncher(fb)) = (exc.arm, fb.arm) else {
        panic!("machine kinds")
    };
    (exc, fb, exc_home, fb_home)
}

/// Reachable excavator targets (poses within the limits, tool in front of the swing axis)
/// with the pose that produced each.
fn excavator_targets(arm: &Excavator) -> Vec<(ExcavatorTarget, [f64; 4])> {
    let mut rng = Rng(0x215);
    let mut out = Vec::with_capacity(TARGETS);
    while out.len() < TARGETS {
        let q = rng.within(arm.limits());
        let pose = arm.fk(&q).unwrap();
        let p = pose.tip_in_base.translation.vector;
        if p.x * q[0].cos() + p.y * q[0].sin() < 0.0 {
            continue;
        }
        let c = pose.cylindrical;
        out.push((
            ExcavatorTarget {
                r_m: c.r_m,
                theta_rad: c.theta_rad,
                z_m: c.z_m,
                bucket_angle_rad: pose.bucket_angle_rad,
            },
            q,
        ));
    }
    out
}

fn feller_buncher_targets(
    arm: &FellerBuncher,
) -> Vec<(HeadTargetApproach1, HeadTargetApproach2, [f64; 5])> {
    let mut rng = Rng(0x325);
    (0..TARGETS)
        .map(|_| {
            let q = rng.within(arm.limits());
            let pose = arm.fk(&q).unwrap();
            let p = pose.head_in_base.translation.vector;
            (
                HeadTargetApproach1 {
                    position_m: p,
                    pitch_rad: pose.pitch_rad,
                    roll_rad: pose.roll_rad,
                },
                HeadTargetApproach2 {
                    position_m: p,
                    x_axis: pose.head_in_base.rotation * Vector3::x(),
                },
                q,
            )
        })
        .collect()
}

/// The same DH chain as a `k` serial chain: joint i turns about its own z after the fixed
/// `Tz(d) Tx(a) Rx(α)` of link i−1; a fixed end node carries link N's.
fn k_chain<const N: usize>(chain: &DhChain<N>, limits: &[JointLimit; N]) -> k::SerialChain<f64> {
    let fixed = |i: usize| {
        let l = chain.links()[i];
        kna::Isometry3::from_parts(
            kna::Translation3::new(l.a_m, 0.0, l.d_m),
            kna::UnitQuaternion::from_axis_angle(&kna::Vector3::x_axis(), l.alpha_rad),
        )
    };
    let mut nodes: Vec<k::Node<f64>> = Vec::new();
    for (i, limit) in limits.iter().enumerate() {
        let origin = if i == 0 {
            kna::Isometry3::identity()
        } else {
            fixed(i - 1)
        };
        let range = (!limit.continuous).then(|| k::joint::Range::new(limit.min_rad, limit.max_rad));
        let node: k::Node<f64> = k::NodeBuilder::new()
            .name(&format!("joint{}", i + 1))
            .origin(origin)
            .joint_type(k::JointType::Rotational {
                axis: kna::Vector3::z_axis(),
            })
            .limits(range)
            .into_node();
        if let Some(parent) = nodes.last() {
            node.set_parent(parent);
        }
        nodes.push(node);
    }
    let end: k::Node<f64> = k::NodeBuilder::new()
        .name("tool")
        .origin(fixed(N - 1))
        .joint_type(k::JointType::Fixed)
        .into_node();
    end.set_parent(nodes.last().unwrap());
    k::SerialChain::from_end(&end)
}

fn k_pose(pose: &nalgebra::IsometryMatrix3<f64>) -> kna::Isometry3<f64> {
    let t = pose.translation.vector;
    let m = pose.rotation.matrix();
    let r = kna::Matrix3::from_fn(|i, j| m[(i, j)]);
    kna::Isometry3::from_parts(
        kna::Translation3::new(t.x, t.y, t.z),
        kna::UnitQuaternion::from_rotation_matrix(&kna::Rotation3::from_matrix_unchecked(r)),
    )
}

fn k_solver() -> k::JacobianIkSolver<f64> {
    k::JacobianIkSolver::new(1e-6, 1e-6, 1.0, 100)
}

/// `k` constrains world axes, so each target gets the rotation constraints that its pose
/// determines: for the 4-DOF excavator, the one world axis nearest the bucket axis Z1 =
/// (sin θ1, −cos θ1, 0); for the 5-DOF feller-buncher, Z0 and that same axis (dropping
/// X0 and Y0 together leaves the Jacobian singular: k then never converges).
fn excavator_constraints(theta1: f64) -> k::Constraints {
    let x = theta1.sin().abs() > theta1.cos().abs();
    k::Constraints {
        rotation_x: x,
        rotation_y: !x,
        rotation_z: false,
        ..Default::default()
    }
}

fn feller_buncher_constraints(theta1: f64) -> k::Constraints {
    let x = theta1.sin().abs() > theta1.cos().abs();
    k::Constraints {
        rotation_x: x,
        rotation_y: !x,
        rotation_z: true,
        ..Default::default()
    }
}

fn excavator_reached(arm: &Excavator, q: &[f64], target: &ExcavatorTarget, tolerance: f64) -> bool {
    let Ok(q) = <[f64; 4]>::try_from(q) else {
        return false;
    };
    let Ok(pose) = arm.fk(&q) else { return false };
    let c = pose.cylindrical;
    (c.r_m - target.r_m).abs() < tolerance
        && (c.z_m - target.z_m).abs() < tolerance
        && wrapped_difference(c.theta_rad, target.theta_rad).abs() < tolerance
        && wrapped_difference(pose.bucket_angle_rad, target.bucket_angle_rad).abs() < tolerance
}

fn head_reached(
    arm: &FellerBuncher,
    q: &[f64],
    target: &HeadTargetApproach1,
    tolerance: f64,
) -> bool {
    let Ok(q) = <[f64; 5]>::try_from(q) else {
        return false;
    };
    let Ok(pose) = arm.fk(&q) else { return false };
    (pose.head_in_base.translation.vector - target.position_m).norm() < tolerance
        && wrapped_difference(pose.pitch_rad, target.pitch_rad).abs() < tolerance
        && wrapped_difference(pose.roll_rad, target.roll_rad).abs() < tolerance
}

/// Passes over all targets: the median of [`TIMED_PASSES`] (after one untimed pass that
/// warms the caches, the branch predictor and the answers' pages) of the mean time per solve
/// (solving and keeping the answer), and the share of targets whose answer `check` accepts
/// (checked after the clock stops).
fn sweep<T, R>(
    targets: &[T],
    mut solve: impl FnMut(&T) -> R,
    check: impl Fn(&T, &R) -> bool,
) -> (f64, f64) {
    let mut answers = Vec::with_capacity(targets.len());
    let mut per_solve_us = [0.0; TIMED_PASSES + 1];
    for pass in &mut per_solve_us {
        answers.clear();
        let start = Instant::now();
        answers.extend(targets.iter().map(&mut solve));
        *pass = start.elapsed().as_secs_f64() * 1e6 / targets.len() as f64;
    }
    let timed = &mut per_solve_us[1..];
    timed.sort_by(f64::total_cmp);
    let per_solve_us = timed[TIMED_PASSES / 2];
    let reached = targets
        .iter()
        .zip(&answers)
        .filter(|(t, a)| check(t, a))
        .count();
    (per_solve_us, 100.0 * reached as f64 / targets.len() as f64)
}

/// The side-by-side table the closing note quotes.
fn report() {
    let (exc, fb, exc_home, fb_home) = machines();
    let exc_targets = excavator_targets(&exc);
    let fb_targets = feller_buncher_targets(&fb);
    let tool = exc.bucket_tip_offset();
    let mut rows = Vec::new();

    rows.push((
        "excavator",
        "closed form (2.3–2.6)",
        sweep(
            &exc_targets,
            |(t, q)| exc.ik(t, tool, q, false),
            |(t, _), answer| {
                answer.is_ok_and(|s| {
                    s.as_slice()
                        .iter()
                        .all(|s| excavator_reached(&exc, s, t, 1e-9))
                })
            },
        ),
    ));
    let chain = k_chain(exc.chain(), exc.limits());
    let solver = k_solver();
    rows.push((
        "excavator",
        "k JacobianIkSolver",
        sweep(
            &exc_targets,
            |(_, q)| {
                chain.set_joint_positions_clamped(&exc_home);
                let goal = k_pose(&exc.fk(q).unwrap().tip_in_base);
                let solved = solver
                    .solve_with_constraints(&chain, &goal, &excavator_constraints(q[0]))
                    .is_ok();
                solved.then(|| chain.joint_positions())
            },
            |(t, _), answer| {
                answer
                    .as_ref()
                    .is_some_and(|q| excavator_reached(&exc, q, t, 1e-6))
            },
        ),
    ));
    rows.push((
        "feller-buncher",
        "closed form, approach 1",
        sweep(
            &fb_targets,
            |(t, _, q)| fb.ik_approach1(t, q, false),
            |(t, _, _), answer| {
                answer.is_ok_and(|s| s.as_slice().iter().all(|s| head_reached(&fb, s, t, 1e-9)))
            },
        ),
    ));
    rows.push((
        "feller-buncher",
        "closed form, approach 2",
        sweep(
            &fb_targets,
            |(_, t, q)| fb.ik_approach2(t, q, false),
            |(t, _, _), answer| {
                answer.is_ok_and(|s| s.first().is_some_and(|s| head_reached(&fb, s, t, 1e-9)))
            },
        ),
    ));
    let chain = k_chain(fb.chain(), fb.limits());
    rows.push((
        "feller-buncher",
        "k JacobianIkSolver",
        sweep(
            &fb_targets,
            |(_, _, q)| {
                chain.set_joint_positions_clamped(&fb_home);
                let goal = k_pose(&fb.fk(q).unwrap().head_in_base);
                let solved = solver
                    .solve_with_constraints(&chain, &goal, &feller_buncher_constraints(q[0]))
                    .is_ok();
                solved.then(|| chain.joint_positions())
            },
            |(t, _, _), answer| {
                answer
                    .as_ref()
                    .is_some_and(|q| head_reached(&fb, q, t, 1e-6))
            },
        ),
    ));

    println!("\n{TARGETS} random reachable targets per machine (poses within the joint limits):");
    println!(
        "{:<16} {:<26} {:>14} {:>10}",
        "machine", "solver", "µs per solve", "reached"
    );
    for (machine, solver, (us, share)) in rows {
        println!("{machine:<16} {solver:<26} {us:>14.3} {share:>9.2}%");
    }
    println!(
        "(median of {TIMED_PASSES} passes after a warm-up pass; closed form: every returned solution within 1e-9 of the target; k: cold start from the home pose,"
    );
    println!(" tolerance 1e-6 m / 1e-6 rad, 100 iterations, full task target checked after)\n");
}

fn benches(c: &mut Criterion) {
    report();
    let (exc, fb, exc_home, fb_home) = machines();
    let exc_targets = excavator_targets(&exc);
    let fb_targets = feller_buncher_targets(&fb);
    let tool = exc.bucket_tip_offset();

    c.bench_function("fk/excavator", |b| b.iter(|| exc.fk(black_box(&exc_home))));
    c.bench_function("fk/feller_buncher", |b| {
        b.iter(|| fb.fk(black_box(&fb_home)))
    });

    let mut group = c.benchmark_group("ik/excavator");
    let mut i = 0;
    group.bench_function("closed_form", |b| {
        b.iter(|| {
            i = (i + 1) % TARGETS;
            let (t, q) = &exc_targets[i];
            exc.ik(black_box(t), tool, q, false)
        })
    });
    group.bench_function("closed_form_candidates_only", |b| {
        b.iter(|| {
            i = (i + 1) % TARGETS;
            exc.ik_candidates(black_box(&exc_targets[i].0), tool)
        })
    });
    let chain = k_chain(exc.chain(), exc.limits());
    let solver = k_solver();
    group.bench_function("k_numeric", |b| {
        b.iter(|| {
            i = (i + 1) % TARGETS;
            let q = &exc_targets[i].1;
            chain.set_joint_positions_clamped(&exc_home);
            let goal = k_pose(&exc.fk(q).unwrap().tip_in_base);
            solver
                .solve_with_constraints(&chain, black_box(&goal), &excavator_constraints(q[0]))
                .is_ok()
        })
    });
    group.finish();

    let mut group = c.benchmark_group("ik/feller_buncher");
    group.bench_function("closed_form_approach1", |b| {
        b.iter(|| {
            i = (i + 1) % TARGETS;
            let (t, _, q) = &fb_targets[i];
            fb.ik_approach1(black_box(t), q, false)
        })
    });
    group.bench_function("closed_form_approach2", |b| {
        b.iter(|| {
            i = (i + 1) % TARGETS;
            let (_, t, q) = &fb_targets[i];
            fb.ik_approach2(black_box(t), q, false)
        })
    });
    let chain = k_chain(fb.chain(), fb.limits());
    group.bench_function("k_numeric", |b| {
        b.iter(|| {
            i = (i + 1) % TARGETS;
            let q = &fb_targets[i].2;
            chain.set_joint_positions_clamped(&fb_home);
            let goal = k_pose(&fb.fk(q).unwrap().head_in_base);
            solver
                .solve_with_constraints(&chain, black_box(&goal), &feller_buncher_constraints(q[0]))
                .is_ok()
        })
    });
    group.finish();

    let mut group = c.benchmark_group("jacobian");
    group.bench_function("geometric_excavator", |b| {
        b.iter(|| {
            exc.chain()
                .jacobian(black_box(&exc_home), &Vector3::zeros())
        })
    });
    group.bench_function("geometric_feller_buncher", |b| {
        b.iter(|| fb.chain().jacobian(black_box(&fb_home), &Vector3::zeros()))
    });
    group.bench_function("task_excavator", |b| {
        b.iter(|| exc.task_jacobian(black_box(&exc_home), tool))
    });
    group.bench_function("task_feller_buncher_approach1", |b| {
        b.iter(|| fb.task_jacobian_approach1(black_box(&fb_home)))
    });
    group.bench_function("task_excavator_condition_number", |b| {
        b.iter(|| {
            exc.task_jacobian(black_box(&exc_home), tool)
                .condition_number()
        })
    });
    group.finish();
}

criterion_group! {
    name = kinematics;
    config = Criterion::default().warm_up_time(std::time::Duration::from_secs(1)).measurement_time(std::time::Duration::from_secs(3));
    targets = benches
}
criterion_main!(kinematics);
