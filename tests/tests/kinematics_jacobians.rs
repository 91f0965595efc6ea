//! Jacobians: the geometric 6×n Jacobian against central differences of FK and against the
//! thesis's symbolic expressions (6.10, 6.11, frame C1); the square task Jacobians against
//! differences of the task coordinates; condition numbers at good and singular poses.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test and bench code: a panic is the failure report"
)]

use control_core::kinematics::{ConditionNumber, DhChain, wrapped_difference};
use hydrotwin_tests::{excavator, feller_buncher};
use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3};
use proptest::prelude::*;

const H: f64 = 1e-6;

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: 500,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// `blockdiag(R1ᵀ, R1ᵀ)`: base-frame twists expressed in frame C1.
fn in_c1(r1: &Matrix3<f64>) -> Matrix6<f64> {
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r1.transpose());
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&r1.transpose());
    m
}

/// Thesis (6.10): the excavator Jacobian in C1, tool point at the origin of C4.
fn thesis_excavator(q: &[f64; 4], a: [f64; 4], d2: f64) -> SMatrix<f64, 6, 4> {
    let [a1, a2, a3, a4] = a;
    let (c2, s2) = (q[1].cos(), q[1].sin());
    let (c23, s23) = ((q[1] + q[2]).cos(), (q[1] + q[2]).sin());
    let (c234, s234) = ((q[1] + q[2] + q[3]).cos(), (q[1] + q[2] + q[3]).sin());
    let mut j = SMatrix::<f64, 6, 4>::zeros();
    j[(0, 0)] = d2;
    j[(2, 0)] = -a4 * c234 - a3 * c23 - a2 * c2 - a1;
    j[(4, 0)] = 1.0;
    j[(0, 1)] = -a4 * s234 - a3 * s23 - a2 * s2;
    j[(1, 1)] = a4 * c234 + a3 * c23 + a2 * c2;
    j[(5, 1)] = 1.0;
    j[(0, 2)] = -a4 * s234 - a3 * s23;
    j[(1, 2)] = a4 * c234 + a3 * c23;
    j[(5, 2)] = 1.0;
    j[(0, 3)] = -a4 * s234;
    j[(1, 3)] = a4 * c234;
    j[(5, 3)] = 1.0;
    j
}

/// Thesis (6.11): the feller-buncher Jacobian in C1, tool point at the origin of C5.
fn thesis_feller_buncher(q: &[f64; 5], a: [f64; 5], d5: f64) -> SMatrix<f64, 6, 5> {
    let [a1, a2, a3, a4, a5] = a;
    let t234 = q[1] + q[2] + q[3];
    let (c2, s2) = (q[1].cos(), q[1].sin());
    let (c23, s23) = ((q[1] + q[2]).cos(), (q[1] + q[2]).sin());
    let (c234, s234) = (t234.cos(), t234.sin());
    let (c5, s5) = (q[4].cos(), q[4].sin());
    let (cm, sm) = ((t234 - q[4]).cos(), (t234 - q[4]).sin());
    let (cp, sp) = ((t234 + q[4]).cos(), (t234 + q[4]).sin());
    let mut j = SMatrix::<f64, 6, 5>::zeros();
    j[(0, 0)] = -a5 * s5;
    j[(2, 0)] = -a1 - 0.5 * a5 * cm - 0.5 * a5 * cp - a2 * c2 + d5 * s234 - a4 * c234 - a3 * c23;
    j[(4, 0)] = 1.0;
    j[(0, 1)] = -a2 * s2 - a3 * s23 - a4 * s234 - d5 * c234 - 0.5 * a5 * sm - 0.5 * a5 * sp;
    j[(1, 1)] = 0.5 * a5 * cm + 0.5 * a5 * cp + a2 * c2 - d5 * s234 + a4 * c234 + a3 * c23;
    j[(5, 1)] = 1.0;
    j[(0, 2)] = -a3 * s23 - a4 * s234 - d5 * c234 - 0.5 * a5 * sm - 0.5 * a5 * sp;
    j[(1, 2)] = 0.5 * a5 * cm + 0.5 * a5 * cp - d5 * s234 + a4 * c234 + a3 * c23;
    j[(5, 2)] = 1.0;
    j[(0, 3)] = -a4 * s234 - d5 * c234 - 0.5 * a5 * sm - 0.5 * a5 * sp;
    j[(1, 3)] = 0.5 * a5 * cm + 0.5 * a5 * cp - d5 * s234 + a4 * c234;
    j[(5, 3)] = 1.0;
    j[(0, 4)] = 0.5 * a5 * sm - 0.5 * a5 * sp;
    j[(1, 4)] = -0.5 * a5 * cm + 0.5 * a5 * cp;
    j[(2, 4)] = -a5 * c5;
    j[(3, 4)] = -s234;
    j[(4, 4)] = c234;
    j
}

/// Central difference of a vector function of the joints, one column per joint.
fn differences<const N: usize, const M: usize>(
    q: &[f64; N],
    f: impl Fn(&[f64; N]) -> SMatrix<f64, M, 1>,
) -> SMatrix<f64, M, N> {
    let mut out = SMatrix::<f64, M, N>::zeros();
    for i in 0..N {
        let (mut plus, mut minus) = (*q, *q);
        plus[i] += H;
        minus[i] -= H;
        out.set_column(i, &((f(&plus) - f(&minus)) / (2.0 * H)));
    }
    out
}

/// Angular velocity from `(R(q+h) − R(q−h))/(2h) · Rᵀ`, read off its skew part.
fn angular_differences<const N: usize>(
    q: &[f64; N],
    rotation: impl Fn(&[f64; N]) -> Matrix3<f64>,
) -> SMatrix<f64, 3, N> {
    let r = rotation(q);
    let mut out = SMatrix::<f64, 3, N>::zeros();
    for i in 0..N {
        let (mut plus, mut minus) = (*q, *q);
        plus[i] += H;
        minus[i] -= H;
        let w = (rotation(&plus) - rotation(&minus)) / (2.0 * H) * r.transpose();
        out.set_column(i, &Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]));
    }
    out
}

/// The geometric Jacobian of the last frame's origin, checked against central differences
/// of FK, then expressed in frame C1 as the thesis writes (6.10) and (6.11).
fn checked_jacobian_in_c1<const N: usize>(chain: &DhChain<N>, q: &[f64; N]) -> SMatrix<f64, 6, N> {
    let geometric = chain.jacobian(q, &Vector3::zeros());
    let linear = differences(q, |q| chain.end_in_base(q).translation.vector);
    let angular = angular_differences(q, |q| chain.end_in_base(q).rotation.into_inner());
    assert!(
        (geometric.fixed_rows::<3>(0) - linear).norm() < 1e-6,
        "linear rows at {q:?}"
    );
    assert!(
        (geometric.fixed_rows::<3>(3) - angular).norm() < 1e-6,
        "angular rows at {q:?}"
    );
    in_c1(&chain.frames(q)[0].rotation.into_inner()) * geometric
}

fn joints<const N: usize>() -> impl Strategy<Value = [f64; N]> {
    prop::array::uniform(-3.0..3.0f64)
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn excavator_jacobian_matches_differences_and_thesis(q in joints::<4>()) {
        let arm = excavator();
        let chain = arm.chain();
        let ours = checked_jacobian_in_c1(chain, &q);
        let l = *chain.links();
        let thesis = thesis_excavator(&q, [l[0].a_m, l[1].a_m, l[2].a_m, l[3].a_m], l[1].d_m);
        prop_assert!((ours - thesis).norm() < 1e-12, "ours {ours} thesis {thesis}");
    }

    #[test]
    fn feller_buncher_jacobian_matches_differences_and_thesis(q in joints::<5>()) {
        let arm = feller_buncher();
        let chain = arm.chain();
        let ours = checked_jacobian_in_c1(chain, &q);
        let l = *chain.links();
        let thesis = thesis_feller_buncher(&q, [l[0].a_m, l[1].a_m, l[2].a_m, l[3].a_m, l[4].a_m], l[4].d_m);
        prop_assert!((ours - thesis).norm() < 1e-12, "ours {ours} thesis {thesis}");
    }

    #[test]
    fn excavator_task_jacobian_matches_differences(q in joints::<4>(), dx in -0.5..2.0f64, dy in -0.5..0.5f64) {
        let arm = excavator();
        let p = arm.tool_in_base(&q, [dx, dy]);
        prop_assume!(p.x.hypot(p.y) > 0.05);
        let task = arm.task_jacobian(&q, [dx, dy]);
        let theta0 = p.y.atan2(p.x);
        let numeric = differences(&q, |q| {
            let p = arm.tool_in_base(q, [dx, dy]);
            nalgebra::Vector4::new(p.x.hypot(p.y), wrapped_difference(p.y.atan2(p.x), theta0), p.z, q[1] + q[2] + q[3])
        });
        prop_assert!((task - numeric).norm() < 1e-5, "analytic {task} numeric {numeric}");
    }

    #[test]
    fn feller_buncher_task_jacobians_match_differences(q in joints::<5>()) {
        let arm = feller_buncher();
        let head = |q: &[f64; 5]| arm.chain().end_in_base(q);
        let p = head(&q).translation.vector;
        prop_assume!(p.x.hypot(p.y) > 0.05);
        let theta0 = p.y.atan2(p.x);
        let approach1 = arm.task_jacobian_approach1(&q);
        let numeric1 = differences(&q, |q| {
            let p = head(q).translation.vector;
            nalgebra::Vector5::new(p.x.hypot(p.y), wrapped_difference(p.y.atan2(p.x), theta0), p.z, -(q[1] + q[2] + q[3]), q[4])
        });
        prop_assert!((approach1 - numeric1).norm() < 1e-5, "approach 1 analytic {approach1} numeric {numeric1}");

        // Approach 2: position rows, then ω about t1, t2 ⟂ X5, with ω⊥ = X5 × Ẋ5.
        let approach2 = arm.task_jacobian_approach2(&q);
        let x5 = head(&q).rotation * Vector3::x();
        let x5_rate = differences(&q, |q| head(q).rotation * Vector3::x());
        let linear = differences(&q, |q| head(q).translation.vector);
        prop_assert!((approach2.fixed_rows::<3>(0) - linear).norm() < 1e-5);
        for i in 0..5 {
            let omega_perp = x5.cross(&x5_rate.column(i).into_owned());
            let tilt = Vector3::new(0.0, approach2[(3, i)], approach2[(4, i)]);
            prop_assert!((omega_perp.norm() - tilt.norm()).abs() < 1e-5, "joint {i}");
        }
    }
}

#[test]
fn condition_numbers_are_moderate_at_home_and_blow_up_when_singular() {
    let exc = excavator();
    let home = [
        0.0,
        25f64.to_radians(),
        -100f64.to_radians(),
        -40f64.to_radians(),
    ];
    let good = exc
        .task_jacobian(&home, exc.bucket_tip_offset())
        .condition_number();
    assert!(good.is_finite() && good < 100.0, "home condition {good}");
    // Stick aligned with the boom: r and z move together, the Jacobian loses rank.
    let straight = [0.0, 0.3, 0.0, -0.5];
    let singular = exc
        .task_jacobian(&straight, exc.bucket_tip_offset())
        .condition_number();
    assert!(singular > 1e8, "straight arm condition {singular}");

    let fb = feller_buncher();
    let home = [
        0.0,
        30f64.to_radians(),
        -95f64.to_radians(),
        65f64.to_radians(),
        0.0,
    ];
    let good1 = fb.task_jacobian_approach1(&home).condition_number();
    let good2 = fb.task_jacobian_approach2(&home).condition_number();
    assert!(
        good1 < 100.0 && good2 < 100.0,
        "home conditions {good1}, {good2}"
    );
    let straight = [0.0, 0.3, 0.0, -0.3, 0.0];
    assert!(fb.task_jacobian_approach1(&straight).condition_number() > 1e8);
}
