//! Joint-load models: the general static model g(q) = ∂V/∂q against the thesis's regressors
//! (6.8, 6.9) with P from the description and against differences of V; recursive
//! Newton–Euler against the energy balance dE/dt = τ·q̇, a symmetric positive-definite D(q),
//! and its regressor.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use control_core::dynamics::{
    ActuatorTerms, DescribedDynamics, DynamicRegressor, ExcavatorGravity, FellerBuncherGravity,
    GRAVITY_M_PER_S2, JointMotion, LoadModel, Regressor, RigidBody, WithActuators, gravity_torques,
};
use control_core::kinematics::DhChain;
use control_core::machine::{LinkInertia, Machine};
use hydrotwin_tests::{excavator, excavator_machine, feller_buncher, feller_buncher_machine};
use nalgebra::{Matrix3, Point3, SMatrix, Vector3};
use proptest::prelude::*;

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: 300,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

fn links<const N: usize>(machine: &Machine) -> [LinkInertia; N] {
    <[LinkInertia; N]>::try_from(machine.links.clone()).unwrap()
}

/// V = g·Σ mᵢ·zᵢ from the centres of mass placed by FK.
fn potential<const N: usize>(chain: &DhChain<N>, links: &[LinkInertia; N], q: &[f64; N]) -> f64 {
    let frames = chain.frames(q);
    (0..N)
        .map(|i| {
            links[i].mass_kg
                * GRAVITY_M_PER_S2
                * (frames[i] * Point3::from(links[i].com_in_link_m)).z
        })
        .sum()
}

fn assert_relative(a: &[f64], b: &[f64], tolerance: f64, what: &str) {
    let scale = b.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() <= tolerance * scale, "{what}: {a:?} vs {b:?}");
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn excavator_gravity_equals_regressor_6_8_and_dv_dq(q in prop::array::uniform4(-3.0..3.0f64)) {
        let (arm, machine) = (excavator(), excavator_machine());
        let links = links::<4>(&machine);
        let general = gravity_torques(arm.chain(), &links, &q);
        let p = ExcavatorGravity::parameters(arm.chain(), &links);
        let regressor = ExcavatorGravity.regressor(&JointMotion::at_rest(q)) * p;
        assert_relative(regressor.as_slice(), &general, 1e-12, "(6.8)");
        let h = 1e-6;
        let numeric: Vec<f64> = (0..4).map(|j| {
            let (mut a, mut b) = (q, q);
            a[j] += h;
            b[j] -= h;
            (potential(arm.chain(), &links, &a) - potential(arm.chain(), &links, &b)) / (2.0 * h)
        }).collect();
        assert_relative(&general, &numeric, 1e-7, "∂V/∂q");
    }

    #[test]
    fn feller_buncher_gravity_equals_regressor_6_9(q in prop::array::uniform5(-3.0..3.0f64)) {
        let (arm, machine) = (feller_buncher(), feller_buncher_machine());
        let links = links::<5>(&machine);
        let general = gravity_torques(arm.chain(), &links, &q);
        let p = FellerBuncherGravity::parameters(arm.chain(), &links).unwrap();
        let regressor = FellerBuncherGravity.regressor(&JointMotion::at_rest(q)) * p;
        assert_relative(regressor.as_slice(), &general, 1e-12, "(6.9)");
        let rne = RigidBody::from_links(*arm.chain(), &links).torques(&JointMotion::at_rest(q));
        assert_relative(&rne, &general, 1e-12, "RNE at rest");
    }

    #[test]
    fn dynamic_regressor_times_parameters_equals_newton_euler(
        q in prop::array::uniform5(-3.0..3.0f64),
        qd in prop::array::uniform5(-1.0..1.0f64),
        qdd in prop::array::uniform5(-2.0..2.0f64),
    ) {
        let (arm, machine) = (feller_buncher(), feller_buncher_machine());
        let body = RigidBody::from_links(*arm.chain(), &links::<5>(&machine));
        let motion = JointMotion { q_rad: q, qd_rad_per_s: qd, qdd_rad_per_s2: qdd };
        let regressor = DynamicRegressor::<5, 50>::new(*arm.chain()).unwrap();
        let theta = nalgebra::SVector::<f64, 50>::from_column_slice(&body.parameters());
        let predicted = regressor.regressor(&motion) * theta;
        assert_relative(predicted.as_slice(), &body.torques(&motion), 1e-10, "Y·θ vs RNE");
        let back = RigidBody::from_parameters(*arm.chain(), theta.as_slice()).unwrap();
        prop_assert_eq!(back, body);
    }

    /// The full model's regressor — the rigid body's with each actuator's `[F_v, F_c, F_0]`
    /// through its lever — times its parameters is the model itself, friction and offsets
    /// included, at poses inside the linkages' range.
    #[test]
    fn the_full_regressor_times_its_parameters_is_the_full_model(
        u in prop::array::uniform4(0.05..0.95f64),
        qd in prop::array::uniform4(-0.5..0.5f64),
        qdd in prop::array::uniform4(-1.0..1.0f64),
        fv in 0.0..5e4f64, fc in 0.0..5e3f64, f0 in -5e3..5e3f64,
    ) {
        let (arm, machine) = (excavator(), excavator_machine());
        let q: [f64; 4] = std::array::from_fn(|j| {
            let l = &machine.joints[j].limit;
            l.min_rad + (l.max_rad - l.min_rad) * u[j]
        });
        let motion = JointMotion { q_rad: q, qd_rad_per_s: qd, qdd_rad_per_s2: qdd };
        let described = DescribedDynamics::<4>::new(&machine, *arm.chain()).unwrap();
        let mut theta = described.parameters();
        for j in 0..4 {
            theta[40 + 3 * j..40 + 3 * j + 3].copy_from_slice(&[fv, fc, f0]);
        }
        let model = DescribedDynamics::<4>::from_parameters(&machine, *arm.chain(), &theta).unwrap();
        let terms: [ActuatorTerms; 4] =
            std::array::from_fn(|j| ActuatorTerms::new(machine.actuators[j].clone()));
        let regressor = WithActuators::<_, 4, 40>::new(
            DynamicRegressor::<4, 40>::new(*arm.chain()).unwrap(),
            terms,
        );
        let y: SMatrix<f64, 4, 52> = regressor.regressor(&motion);
        let predicted = y * nalgebra::SVector::<f64, 52>::from_column_slice(&theta);
        let torques = model.torques(&motion);
        assert_relative(predicted.as_slice(), torques.as_slice(), 1e-10, "Y·θ vs the model");
        prop_assert!(DescribedDynamics::<4>::from_parameters(&machine, *arm.chain(), &theta[..51]).is_none());
    }
}

#[test]
fn the_head_must_sit_in_the_arm_plane_for_6_9() {
    let (arm, machine) = (feller_buncher(), feller_buncher_machine());
    let mut links = links::<5>(&machine);
    links[4].com_in_link_m.y = 0.05;
    assert!(FellerBuncherGravity::parameters(arm.chain(), &links).is_err());
}

#[test]
fn dynamic_regressor_refuses_a_wrong_parameter_count() {
    assert!(DynamicRegressor::<4, 48>::new(*excavator().chain()).is_none());
    assert!(RigidBody::from_parameters(*excavator().chain(), &[0.0; 39]).is_none());
}

/// Kinetic energy from link velocities found by differencing FK in time: independent of
/// the Newton–Euler recursion.
fn energy<const N: usize>(
    chain: &DhChain<N>,
    links: &[LinkInertia; N],
    q: impl Fn(f64) -> [f64; N],
    t: f64,
) -> f64 {
    let h = 1e-6;
    let (before, now, after) = (
        chain.frames(&q(t - h)),
        chain.frames(&q(t)),
        chain.frames(&q(t + h)),
    );
    let mut kinetic = 0.0;
    for i in 0..N {
        let c = Point3::from(links[i].com_in_link_m);
        let v = ((after[i] * c) - (before[i] * c)) / (2.0 * h);
        let r = now[i].rotation.into_inner();
        let w = (after[i].rotation.into_inner() - before[i].rotation.into_inner()) / (2.0 * h)
            * r.transpose();
        let omega = Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
        let inertia: Matrix3<f64> = r * links[i].inertia_about_com_kg_m2 * r.transpose();
        kinetic += 0.5 * links[i].mass_kg * v.norm_squared() + 0.5 * omega.dot(&(inertia * omega));
    }
    kinetic + potential(chain, links, &q(t))
}

#[test]
fn newton_euler_balances_energy_along_a_trajectory() {
    let (arm, machine) = (excavator(), excavator_machine());
    let links = links::<4>(&machine);
    let body = RigidBody::from_links(*arm.chain(), &links);
    let (amplitude, rate, phase) = (
        [0.8, 0.3, 0.4, 0.6],
        [0.7, 1.1, 0.9, 1.6],
        [0.0, 0.5, 1.0, 1.5],
    );
    let base = [0.2, 0.4, -1.6, -0.6];
    let q =
        |t: f64| std::array::from_fn(|i| base[i] + amplitude[i] * (rate[i] * t + phase[i]).sin());
    let motion = |t: f64| JointMotion {
        q_rad: q(t),
        qd_rad_per_s: std::array::from_fn(|i| {
            amplitude[i] * rate[i] * (rate[i] * t + phase[i]).cos()
        }),
        qdd_rad_per_s2: std::array::from_fn(|i| {
            -amplitude[i] * rate[i] * rate[i] * (rate[i] * t + phase[i]).sin()
        }),
    };
    for t in [0.0, 0.7, 1.9, 3.3] {
        let dt = 1e-4;
        let de_dt = (energy(arm.chain(), &links, q, t + dt)
            - energy(arm.chain(), &links, q, t - dt))
            / (2.0 * dt);
        let m = motion(t);
        let power: f64 = body
            .torques(&m)
            .iter()
            .zip(&m.qd_rad_per_s)
            .map(|(tau, qd)| tau * qd)
            .sum();
        assert!(
            (de_dt - power).abs() < 1e-4 * power.abs().max(1e3),
            "t = {t}: dE/dt {de_dt} W, τ·q̇ {power} W"
        );
    }
}

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    let (arm, machine) = (feller_buncher(), feller_buncher_machine());
    let body = RigidBody::from_links(*arm.chain(), &links::<5>(&machine));
    for q in [[0.0, 0.5, -1.6, 1.1, 0.0], [1.0, -0.3, -0.8, 0.2, 0.4]] {
        let g = body.torques(&JointMotion::at_rest(q));
        let mut d = SMatrix::<f64, 5, 5>::zeros();
        for k in 0..5 {
            let mut qdd = [0.0; 5];
            qdd[k] = 1.0;
            let tau = body.torques(&JointMotion {
                q_rad: q,
                qd_rad_per_s: [0.0; 5],
                qdd_rad_per_s2: qdd,
            });
            for j in 0..5 {
                d[(j, k)] = tau[j] - g[j];
            }
        }
        assert!(
            (d - d.transpose()).norm() < 1e-9 * d.norm(),
            "D not symmetric: {d}"
        );
        assert!(d.cholesky().is_some(), "D not positive definite: {d}");
    }
}
