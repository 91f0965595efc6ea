//! Beyond the thesis: the full model — rigid body, each actuator's friction and force offset —
//! identified by the same RLS, predicts the torques of free motion that the static model
//! cannot — on synthetic data from a "true" machine that differs from its description
//! (heavier links, more friction, transducer offsets).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]
#![allow(
    clippy::needless_range_loop,
    reason = "several per-joint arrays are indexed together"
)]

use control_core::description::MachineFile;
use control_core::dynamics::{
    ActuatorTerms, DescribedDynamics, DynamicRegressor, ExcavatorGravity, JointMotion, LoadModel,
    Regressor, RigidBody, WithActuators,
};
use control_core::estimation::{Prior, Rls, RlsConfig};
use control_core::kinematics::JointLimit;
use control_core::machine::{Arm, LinkInertia, Machine};
use control_core::signal::local_quadratic_derivatives;
use nalgebra::{SMatrix, SVector};

const P: usize = 52;

type FullRegressor = WithActuators<DynamicRegressor<4, 40>, 4, 40>;

struct Setup {
    truth: DescribedDynamics<4>,
    described: DescribedDynamics<4>,
    regressor: FullRegressor,
    machine: Machine,
    chain: control_core::kinematics::DhChain<4>,
    limits: [JointLimit; 4],
}

impl Setup {
    /// The description as a weak prior.
    fn prior(&self) -> Prior<P> {
        let std = self.described.weak_prior_std();
        Prior {
            mean: SVector::from_column_slice(&self.described.parameters()),
            variance: SVector::from_fn(|i, _| std[i] * std[i]),
        }
    }

    fn identified(&self, estimate: &SVector<f64, P>) -> DescribedDynamics<4> {
        DescribedDynamics::from_parameters(&self.machine, self.chain, estimate.as_slice()).unwrap()
    }
}

fn setup() -> Setup {
    let text = include_str!("../../assets/machines/excavator-cat215.toml");
    let machine = toml::from_str::<MachineFile>(text)
        .unwrap()
        .into_machine()
        .unwrap();
    let Arm::Excavator(arm) = machine.arm else {
        panic!("excavator")
    };
    let chain = *arm.chain();
    let described = DescribedDynamics::new(&machine, chain).unwrap();
    // The real machine: 8 % heavier stick and bucket (a wet, worn bucket), twice the
    // friction, and transducers whose offsets read as a force at each rod.
    let links: [LinkInertia; 4] = machine.links.clone().try_into().unwrap();
    let mut heavier = links.clone();
    for link in &mut heavier[2..] {
        link.mass_kg *= 1.08;
        link.inertia_about_com_kg_m2 *= 1.08;
    }
    let mut truth = RigidBody::from_links(chain, &heavier).parameters();
    for (j, drive) in machine.drives.iter().enumerate() {
        let offset = [300.0, -1500.0, 800.0, -400.0][j];
        truth.extend([
            2.0 * drive.viscous_friction,
            2.0 * drive.coulomb_friction,
            offset,
        ]);
    }
    let truth = DescribedDynamics::from_parameters(&machine, chain, &truth).unwrap();
    let terms: [ActuatorTerms; 4] =
        std::array::from_fn(|j| ActuatorTerms::new(machine.actuators[j].clone()));
    Setup {
        truth,
        described,
        regressor: WithActuators::new(DynamicRegressor::new(chain).unwrap(), terms),
        machine,
        chain,
        limits: *arm.limits(),
    }
}

/// Three harmonics per joint inside the middle of each joint's range.
fn trajectory(limits: &[JointLimit; 4], seed: u64) -> impl Fn(f64) -> JointMotion<4> {
    let mut state = seed;
    let mut uniform = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut centre = [0.0; 4];
    let mut harmonics = [[(0.0, 0.0, 0.0); 3]; 4];
    for j in 0..4 {
        let (lo, hi) = if limits[j].continuous {
            (-1.5, 1.5)
        } else {
            (limits[j].min_rad, limits[j].max_rad)
        };
        centre[j] = 0.5 * (lo + hi);
        for h in &mut harmonics[j] {
            *h = (
                0.12 * (hi - lo) * (0.5 + 0.5 * uniform()),
                0.3 + 1.2 * uniform(),
                std::f64::consts::TAU * uniform(),
            );
        }
    }
    move |t| {
        let mut m = JointMotion::at_rest(centre);
        for j in 0..4 {
            for &(a, w, phase) in &harmonics[j] {
                let (s, c) = (w * t + phase).sin_cos();
                m.q_rad[j] += a * s;
                m.qd_rad_per_s[j] += a * w * c;
                m.qdd_rad_per_s2[j] -= a * w * w * s;
            }
        }
        m
    }
}

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0.0), |(s, n), v| (s + v * v, n + 1.0));
    (sum / n).sqrt()
}

#[test]
fn noise_free_identification_predicts_held_out_torques_to_1e_6() {
    let s = setup();
    let regressor = &s.regressor;
    let mut rls = Rls::<4, P>::new(RlsConfig::default(), Some(s.prior())).unwrap();
    let motion = trajectory(&s.limits, 1);
    for k in 0..4000 {
        let m = motion(f64::from(k) * 0.02);
        rls.update(&regressor.regressor(&m), &s.truth.torques(&m))
            .unwrap();
    }
    let identified = s.identified(rls.estimate());
    let held_out = trajectory(&s.limits, 99);
    let (mut error, mut scale) = (0.0f64, 0.0f64);
    for k in 0..500 {
        let m = held_out(f64::from(k) * 0.037);
        let (want, got) = (s.truth.torques(&m), identified.torques(&m));
        for j in 0..4 {
            error = error.max((want[j] - got[j]).abs());
            scale = scale.max(want[j].abs());
        }
    }
    assert!(
        error <= 1e-6 * scale,
        "largest torque error {error} N·m of {scale} N·m"
    );
    assert_eq!(rls.stats().rejected, 0);
}

#[test]
fn from_noisy_sampled_angles_the_dynamic_model_cuts_the_free_motion_error() {
    let s = setup();
    let regressor = &s.regressor;
    let dt = 0.005; // 200 Hz, as the thesis's loop
    let motion = trajectory(&s.limits, 3);
    let samples = 12_000;
    let t: Vec<f64> = (0..samples).map(|k| k as f64 * dt).collect();
    let mut noise_state = 5u64;
    let mut noise = move || {
        noise_state = noise_state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (noise_state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    // Resolver quantisation ~1e-5 rad and ±0.5 % torque noise.
    let exact: Vec<JointMotion<4>> = t.iter().map(|t| motion(*t)).collect();
    let q: Vec<[f64; 4]> = exact
        .iter()
        .map(|m| m.q_rad.map(|q| (q / 1e-5).round() * 1e-5))
        .collect();
    let tau: Vec<[f64; 4]> = exact
        .iter()
        .map(|m| {
            s.truth
                .torques(m)
                .map(|v| v * (1.0 + 0.01 * noise()))
                .into()
        })
        .collect();
    let columns: Vec<Vec<f64>> = (0..4).map(|j| q.iter().map(|q| q[j]).collect()).collect();

    let mut dynamic = Rls::<4, P>::new(RlsConfig::default(), Some(s.prior())).unwrap();
    let mut statics = Rls::<4, 6>::new(RlsConfig::default(), None).unwrap();
    for k in 0..samples {
        let mut m = JointMotion::at_rest(q[k]);
        let mut complete = true;
        for j in 0..4 {
            match local_quadratic_derivatives(&t, &columns[j], k, 8) {
                Some((v, a)) => {
                    m.qd_rad_per_s[j] = v;
                    m.qdd_rad_per_s2[j] = a;
                }
                None => complete = false,
            }
        }
        if !complete {
            continue;
        }
        dynamic
            .update(&regressor.regressor(&m), &SVector::from(tau[k]))
            .unwrap();
        // The static model is fitted, as the thesis did, to subsampled data (every 0.1 s).
        if k % 20 == 0 {
            let y: SMatrix<f64, 4, 6> = ExcavatorGravity.regressor(&m);
            statics.update(&y, &SVector::from(tau[k])).unwrap();
        }
    }
    let identified = s.identified(dynamic.estimate());
    let held_out = trajectory(&s.limits, 77);
    let (mut dynamic_error, mut static_error) = (Vec::new(), Vec::new());
    for k in 0..2000 {
        let m = held_out(f64::from(k) * 0.011);
        let want = s.truth.torques(&m);
        let got = identified.torques(&m);
        let y: SMatrix<f64, 4, 6> = ExcavatorGravity.regressor(&m);
        let static_prediction = y * statics.estimate();
        for j in 1..4 {
            dynamic_error.push(want[j] - got[j]);
            static_error.push(want[j] - static_prediction[j]);
        }
    }
    let (dynamic_rms, static_rms) = (
        rms(dynamic_error.into_iter()),
        rms(static_error.into_iter()),
    );
    eprintln!(
        "free-motion torque error RMS: dynamic {dynamic_rms:.0} N·m, static {static_rms:.0} N·m"
    );
    assert!(
        dynamic_rms < 0.2 * static_rms,
        "free-motion torque error: dynamic {dynamic_rms:.0} N·m, static {static_rms:.0} N·m"
    );
}
