//! Force-sensing and identification benchmarks: the endpoint-force estimate per tick
//! (budget 1 µs) with the static and the dynamic model, the RLS update (budget 2 µs) for
//! the static models and, for scale, the 48-parameter dynamic one; linkages and models.
//!
//! `cargo bench -p control-core --bench estimation`

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "bench code: a panic is the failure report"
)]

use control_core::description::MachineFile;
use control_core::dynamics::{
    DynamicRegressor, ExcavatorGravity, FellerBuncherGravity, JointMotion, Parameterised,
    Regressor, RigidBody,
};
use control_core::estimation::{ForceEstimator, Rls, RlsConfig};
use control_core::machine::{Actuator, Arm, LinkInertia, Machine};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{SMatrix, SVector};
use std::hint::black_box;

fn machine(text: &str) -> Machine {
    toml::from_str::<MachineFile>(text)
        .unwrap()
        .into_machine()
        .unwrap()
}

/// 256 poses and motions spread over the excavator's range, for cycling.
fn motions(machine: &Machine) -> Vec<JointMotion<4>> {
    (0..256)
        .map(|k| {
            let s = f64::from(k) / 256.0;
            let q = std::array::from_fn(|j| {
                let l = machine.joints[j].limit;
                let (lo, hi) = if l.continuous {
                    (-3.0, 3.0)
                } else {
                    (l.min_rad, l.max_rad)
                };
                lo + (hi - lo) * (0.1 + 0.8 * ((s * (j as f64 + 1.7) * 7.3).sin() * 0.5 + 0.5))
            });
            JointMotion {
                q_rad: q,
                qd_rad_per_s: [0.2, -0.1, 0.3, 0.5],
                qdd_rad_per_s2: [0.5, 0.4, -0.6, 1.0],
            }
        })
        .collect()
}

#[allow(
    clippy::too_many_lines,
    reason = "one benchmark after another, in the order docs/performance.md reports them"
)]
fn benches(c: &mut Criterion) {
    let exc = machine(include_str!("../../assets/machines/excavator-cat215.toml"));
    let fb = machine(include_str!(
        "../../assets/machines/feller-buncher-cat325.toml"
    ));
    let (Arm::Excavator(exc_arm), Arm::FellerBuncher(fb_arm)) = (exc.arm, fb.arm) else {
        panic!("kinds")
    };
    let exc_links: [LinkInertia; 4] = exc.links.clone().try_into().unwrap();
    let fb_links: [LinkInertia; 5] = fb.links.clone().try_into().unwrap();
    let exc_p = ExcavatorGravity::parameters(exc_arm.chain(), &exc_links);
    let fb_p = FellerBuncherGravity::parameters(fb_arm.chain(), &fb_links).unwrap();
    let body = RigidBody::from_links(*exc_arm.chain(), &exc_links);
    let motions = motions(&exc);
    let pressures = [[6e6, 2e6], [14e6, 3e6], [9e6, 4e6], [8e6, 2e6]];

    let mut group = c.benchmark_group("force_estimate");
    let statics = ForceEstimator::new(
        &exc,
        exc_arm,
        Box::new(Parameterised {
            model: ExcavatorGravity,
            parameters: exc_p,
        }),
    )
    .unwrap();
    let mut i = 0;
    group.bench_function("excavator_static", |b| {
        b.iter(|| {
            i = (i + 1) % motions.len();
            statics.estimate(black_box(&motions[i]), &pressures)
        })
    });
    let dynamic = ForceEstimator::new(&exc, exc_arm, Box::new(body.clone())).unwrap();
    group.bench_function("excavator_dynamic", |b| {
        b.iter(|| {
            i = (i + 1) % motions.len();
            dynamic.estimate(black_box(&motions[i]), &pressures)
        })
    });
    let fb_estimator = ForceEstimator::new(
        &fb,
        fb_arm,
        Box::new(Parameterised {
            model: FellerBuncherGravity,
            parameters: fb_p,
        }),
    )
    .unwrap();
    let fb_motion = JointMotion::at_rest([0.1, 0.5, -1.6, 1.1, 0.1]);
    let fb_pressures = [[6e6, 2e6], [14e6, 3e6], [9e6, 4e6], [8e6, 2e6], [5e6, 5e6]];
    group.bench_function("feller_buncher_static", |b| {
        b.iter(|| fb_estimator.estimate(black_box(&fb_motion), &fb_pressures))
    });
    group.finish();

    let mut group = c.benchmark_group("rls_update");
    let config = RlsConfig {
        forgetting_factor: 0.999,
        outlier_threshold: 1e12,
        ..RlsConfig::default()
    };
    let exc_samples: Vec<(SMatrix<f64, 4, 6>, SVector<f64, 4>)> = motions
        .iter()
        .map(|m| {
            let y = ExcavatorGravity.regressor(&JointMotion::at_rest(m.q_rad));
            (y, y * exc_p)
        })
        .collect();
    let mut rls = Rls::<4, 6>::new(config, None).unwrap();
    for (y, tau) in &exc_samples {
        rls.update(y, tau).unwrap();
    }
    group.bench_function("excavator_static_6", |b| {
        b.iter(|| {
            i = (i + 1) % exc_samples.len();
            rls.update(black_box(&exc_samples[i].0), &exc_samples[i].1)
        })
    });
    let fb_samples: Vec<(SMatrix<f64, 5, 7>, SVector<f64, 5>)> = motions
        .iter()
        .map(|m| {
            let q = [
                m.q_rad[0],
                m.q_rad[1],
                m.q_rad[2],
                1.0 + 0.3 * m.q_rad[3],
                0.3 * m.q_rad[0].sin(),
            ];
            let y = FellerBuncherGravity.regressor(&JointMotion::at_rest(q));
            (y, y * fb_p)
        })
        .collect();
    let mut rls7 = Rls::<5, 7>::new(config, None).unwrap();
    for (y, tau) in &fb_samples {
        rls7.update(y, tau).unwrap();
    }
    group.bench_function("feller_buncher_static_7", |b| {
        b.iter(|| {
            i = (i + 1) % fb_samples.len();
            rls7.update(black_box(&fb_samples[i].0), &fb_samples[i].1)
        })
    });
    let dynamic_regressor = DynamicRegressor::<4, 40>::new(*exc_arm.chain()).unwrap();
    let theta = SVector::<f64, 40>::from_column_slice(&body.parameters());
    let dyn_samples: Vec<(SMatrix<f64, 4, 40>, SVector<f64, 4>)> = motions
        .iter()
        .map(|m| {
            let y = dynamic_regressor.regressor(m);
            (y, y * theta)
        })
        .collect();
    let prior = control_core::estimation::Prior {
        mean: theta,
        variance: SVector::repeat(1e6),
    };
    let mut rls40 = Rls::<4, 40>::new(config, Some(prior)).unwrap();
    for (y, tau) in &dyn_samples {
        rls40.update(y, tau).unwrap();
    }
    group.bench_function("excavator_rigid_body_40", |b| {
        b.iter(|| {
            i = (i + 1) % dyn_samples.len();
            rls40.update(black_box(&dyn_samples[i].0), &dyn_samples[i].1)
        })
    });
    group.finish();

    let mut group = c.benchmark_group("models");
    let Actuator::Cylinder { linkage: boom, .. } = &exc.actuators[1] else {
        panic!("boom")
    };
    let Actuator::Cylinder {
        linkage: bucket, ..
    } = &exc.actuators[3]
    else {
        panic!("bucket")
    };
    group.bench_function("two_bar_geometry", |b| {
        b.iter(|| boom.geometry(black_box(0.3)))
    });
    group.bench_function("four_bar_geometry", |b| {
        b.iter(|| bucket.geometry(black_box(-0.6)))
    });
    group.bench_function("gravity_regressor_6_8", |b| {
        b.iter(|| ExcavatorGravity.regressor(black_box(&motions[3])))
    });
    group.bench_function("newton_euler_4", |b| {
        b.iter(|| body.torques(black_box(&motions[3])))
    });
    group.bench_function("dynamic_regressor_4x40", |b| {
        b.iter(|| dynamic_regressor.regressor(black_box(&motions[3])))
    });
    group.finish();
}

criterion_group! {
    name = estimation;
    config = Criterion::default().warm_up_time(std::time::Duration::from_secs(1)).measurement_time(std::time::Duration::from_secs(3));
    targets = benches
}
criterion_main!(estimation);
