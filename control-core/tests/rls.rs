//! Recursive least squares: known parameters recovered from synthetic data (1e-6 relative
//! without noise; within the covariance bounds with noise and 5 % outliers), a covariance
//! that stays symmetric positive definite over 10⁷ updates, agreement with the textbook
//! covariance-form RLS, forgetting, reset and bad samples; a batch quieter than the data that
//! follow does not freeze the estimate.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use control_core::description::MachineFile;
use control_core::dynamics::{ExcavatorGravity, JointMotion, Regressor};
use control_core::estimation::{Rls, RlsConfig, RlsError, RlsUpdate};
use control_core::machine::{Arm, LinkInertia};
use nalgebra::{SMatrix, SVector};

/// SplitMix64 for reproducible synthetic data.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal by Box–Muller.
    fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// The excavator's true static parameters (6.8) from its description, and a pose sampler
/// within the joint limits.
fn excavator() -> (SVector<f64, 6>, impl Fn(&mut Rng) -> SMatrix<f64, 4, 6>) {
    let text = include_str!("../../assets/machines/excavator-cat215.toml");
    let machine = toml::from_str::<MachineFile>(text)
        .unwrap()
        .into_machine()
        .unwrap();
    let Arm::Excavator(arm) = machine.arm else {
        panic!("excavator")
    };
    let links: [LinkInertia; 4] = machine.links.clone().try_into().unwrap();
    let p = ExcavatorGravity::parameters(arm.chain(), &links);
    let limits = *arm.limits();
    (p, move |rng: &mut Rng| {
        let q = std::array::from_fn(|i| {
            rng.range(limits[i].min_rad.max(-3.0), limits[i].max_rad.min(3.0))
        });
        ExcavatorGravity.regressor(&JointMotion::at_rest(q))
    })
}

#[test]
fn noise_free_data_recovers_the_parameters_to_1e_6() {
    let (truth, sample) = excavator();
    let mut rng = Rng(1);
    let mut rls = Rls::<4, 6>::new(RlsConfig::default(), None).unwrap();
    for k in 0..600 {
        let y = sample(&mut rng);
        let outcome = rls.update(&y, &(y * truth)).unwrap();
        if k == 49 {
            assert_eq!(outcome, RlsUpdate::Initialised { rejected: 0 });
            let error = (rls.estimate() - truth).norm() / truth.norm();
            assert!(error < 1e-6, "after the batch fit: {error}");
        }
    }
    // Relative per parameter; a parameter that is zero (P4 = −g·m3·cy3 with cy3 = 0) is held
    // to the same bound relative to 1e-3 of the whole vector.
    let floor = 1e-3 * truth.norm();
    let relative = (rls.estimate() - truth)
        .zip_map(&truth, |e, t| e.abs() / t.abs().max(floor))
        .max();
    assert!(
        relative < 1e-6,
        "largest relative error {relative}: {} vs {truth}",
        rls.estimate()
    );
    assert_eq!(rls.stats().rejected, 0);
}

#[test]
fn noisy_data_with_five_percent_outliers_lands_within_the_covariance_bounds() {
    let (truth, sample) = excavator();
    let mut rng = Rng(7);
    let sigma = 2.0e3; // N·m, about 1 % of the boom torque
    let mut rls = Rls::<4, 6>::new(RlsConfig::default(), None).unwrap();
    let (samples, mut outliers) = (4000, 0);
    for _ in 0..samples {
        let y = sample(&mut rng);
        let mut tau = y * truth;
        for j in 1..4 {
            tau[j] += sigma * rng.normal();
        }
        if rng.uniform() < 0.05 {
            outliers += 1;
            let joint = 1 + (rng.uniform() * 3.0) as usize % 3;
            tau[joint] +=
                sigma * rng.range(30.0, 80.0) * if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        }
        rls.update(&y, &tau).unwrap();
    }
    let stats = rls.stats();
    assert!(
        stats.rejected >= outliers * 95 / 100 && stats.rejected <= outliers + samples / 100,
        "rejected {} of {outliers} outliers",
        stats.rejected
    );
    let std = rls.covariance_diagonal().map(f64::sqrt);
    for i in 0..6 {
        let error = (rls.estimate()[i] - truth[i]).abs();
        assert!(
            error < 4.0 * std[i],
            "P{}: error {error}, σ {}",
            i + 1,
            std[i]
        );
    }
    for j in 1..4 {
        assert!(
            (stats.noise_std[j] / sigma - 1.0).abs() < 0.25,
            "noise scale {} vs {sigma}",
            stats.noise_std[j]
        );
    }
}

#[test]
fn a_quiet_batch_does_not_freeze_the_estimate_when_the_noise_grows() {
    let (truth, sample) = excavator();
    let mut rng = Rng(11);
    let mut rls = Rls::<4, 6>::new(RlsConfig::default(), None).unwrap();
    let samples = 6000;
    let mut rejected_in_first_half = 0;
    for k in 0..samples {
        if k == samples / 2 {
            rejected_in_first_half = rls.stats().rejected;
        }
        let y = sample(&mut rng);
        // The batch sees 1/50 of the noise that follows (a slow start of the motion).
        let sigma = if k < 50 { 40.0 } else { 2.0e3 };
        let mut tau = y * truth;
        for j in 1..4 {
            tau[j] += sigma * rng.normal();
        }
        rls.update(&y, &tau).unwrap();
    }
    let stats = rls.stats();
    assert!(
        rejected_in_first_half < samples / 10,
        "{rejected_in_first_half} rejected while the scale caught up"
    );
    assert!(
        stats.rejected - rejected_in_first_half < samples / 200,
        "{} rejected after it had caught up",
        stats.rejected - rejected_in_first_half
    );
    for j in 1..4 {
        assert!(
            (stats.noise_std[j] / 2.0e3 - 1.0).abs() < 0.25,
            "noise scale {}",
            stats.noise_std[j]
        );
    }
    let std = rls.covariance_diagonal().map(f64::sqrt);
    for i in 0..6 {
        let error = (rls.estimate()[i] - truth[i]).abs();
        assert!(
            error < 4.0 * std[i],
            "P{}: error {error}, σ {}",
            i + 1,
            std[i]
        );
    }
}

#[test]
fn covariance_stays_symmetric_positive_definite_over_ten_million_updates() {
    let truth = SVector::<f64, 6>::from([3.0, -1.0, 0.5, 2.0, -4.0, 1.5]);
    let mut rng = Rng(11);
    let config = RlsConfig {
        forgetting_factor: 0.999,
        batch_samples: 20,
        ..RlsConfig::default()
    };
    let mut rls = Rls::<1, 6>::new(config, None).unwrap();
    for k in 0..10_000_000u64 {
        // Long stretches of poor excitation (one direction only) test the wind-up guard.
        let y = if (k / 100_000) % 7 == 3 {
            SMatrix::<f64, 1, 6>::from_row_slice(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        } else {
            SMatrix::<f64, 1, 6>::from_fn(|_, _| rng.range(-1.0, 1.0))
        };
        let tau = y * truth + SVector::<f64, 1>::new(1e-3 * rng.normal());
        rls.update(&y, &tau).unwrap();
        if k % 1_000_000 == 999_999 {
            assert!(
                rls.d_factor().iter().all(|d| *d > 0.0 && d.is_finite()),
                "D at {k}: {}",
                rls.d_factor()
            );
            let sigma = rls.covariance();
            assert!((sigma - sigma.transpose()).norm() <= 1e-12 * sigma.norm());
            assert!(
                sigma.cholesky().is_some(),
                "Σ not positive definite at {k}: {sigma}"
            );
        }
    }
    assert!((rls.estimate() - truth).norm() < 1e-3, "{}", rls.estimate());
}

#[test]
fn agrees_with_the_covariance_form() {
    let (truth, sample) = excavator();
    let mut rng = Rng(3);
    let mut rls = Rls::<4, 6>::new(
        RlsConfig {
            forgetting_factor: 0.995,
            ..RlsConfig::default()
        },
        None,
    )
    .unwrap();
    let mut reference: Option<(SVector<f64, 6>, SMatrix<f64, 6, 6>)> = None;
    for _ in 0..300 {
        let y = sample(&mut rng);
        let mut tau = y * truth;
        for j in 1..4 {
            tau[j] += 500.0 * rng.normal();
        }
        rls.update(&y, &tau).unwrap();
        if !rls.is_initialised() {
            continue;
        }
        let Some((theta, p)) = reference.as_mut() else {
            reference = Some((*rls.estimate(), rls.covariance()));
            continue;
        };
        // Textbook RLS, rows whitened by the same noise scale, sequential rows.
        *p /= 0.995;
        let noise = rls.stats().noise_std;
        for j in 1..4 {
            let h = y.row(j).transpose() / noise[j];
            let e = tau[j] / noise[j] - h.dot(theta);
            let k = *p * h / (1.0 + h.dot(&(*p * h)));
            *theta += k * e;
            *p -= k * h.transpose() * *p;
        }
        let relative = (rls.estimate() - *theta).norm() / theta.norm();
        assert!(
            relative < 1e-9,
            "U-D and covariance form differ by {relative}"
        );
        assert!((rls.covariance() - *p).norm() < 1e-6 * p.norm());
    }
}

#[test]
fn forgetting_follows_a_change_and_reset_restores_the_covariance() {
    let before = SVector::<f64, 6>::from([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    let after = before * 1.2;
    let mut rng = Rng(5);
    let run = |lambda: f64, rng: &mut Rng| {
        let config = RlsConfig {
            forgetting_factor: lambda,
            batch_samples: 20,
            outlier_threshold: 1e9,
            ..RlsConfig::default()
        };
        let mut rls = Rls::<1, 6>::new(config, None).unwrap();
        for k in 0..3000 {
            let y = SMatrix::<f64, 1, 6>::from_fn(|_, _| rng.range(-1.0, 1.0));
            let truth = if k < 1500 { before } else { after };
            rls.update(
                &y,
                &(y * truth + SVector::<f64, 1>::new(1e-3 * rng.normal())),
            )
            .unwrap();
        }
        rls
    };
    let forgetting = run(0.98, &mut rng);
    let remembering = run(1.0, &mut rng);
    assert!((forgetting.estimate() - after).norm() < 1e-2 * after.norm());
    assert!(
        (remembering.estimate() - after).norm() > 5e-2 * after.norm(),
        "λ = 1 averages both halves"
    );

    let mut rls = forgetting;
    let variance = SVector::<f64, 6>::repeat(4.0);
    rls.reset_covariance(&variance);
    assert_eq!(rls.covariance_diagonal(), variance);
}

#[test]
fn bad_samples_are_counted_and_skipped() {
    let (truth, sample) = excavator();
    let mut rng = Rng(9);
    let mut rls = Rls::<4, 6>::new(RlsConfig::default(), None).unwrap();
    for _ in 0..60 {
        let y = sample(&mut rng);
        rls.update(&y, &(y * truth)).unwrap();
    }
    let before = *rls.estimate();
    let y = sample(&mut rng);
    let mut tau = y * truth;
    tau[2] = f64::NAN;
    assert_eq!(
        rls.update(&y, &tau).unwrap(),
        RlsUpdate::Rejected {
            normalized_residual: f64::INFINITY
        }
    );
    tau[2] = (y * truth)[2] + 1e6;
    assert!(
        matches!(rls.update(&y, &tau).unwrap(), RlsUpdate::Rejected { normalized_residual } if normalized_residual > 5.0)
    );
    assert_eq!(*rls.estimate(), before);
    assert_eq!(rls.stats().rejected, 2);
}

#[test]
fn too_little_excitation_is_an_error_and_collection_restarts() {
    let (truth, sample) = excavator();
    let mut rng = Rng(13);
    let y = sample(&mut rng);
    let mut rls = Rls::<4, 6>::new(
        RlsConfig {
            batch_samples: 10,
            ..RlsConfig::default()
        },
        None,
    )
    .unwrap();
    let mut outcome = Ok(RlsUpdate::Accepted);
    for _ in 0..10 {
        outcome = rls.update(&y, &(y * truth));
    }
    assert_eq!(
        outcome,
        Err(RlsError::NotExcited {
            samples: 10,
            parameters: 6
        })
    );
    assert_eq!(
        rls.update(&y, &(y * truth)),
        Ok(RlsUpdate::Collected { samples: 1 })
    );
    assert!(
        Rls::<4, 6>::new(
            RlsConfig {
                forgetting_factor: 0.0,
                ..RlsConfig::default()
            },
            None
        )
        .is_err()
    );
}

#[test]
fn updates_allocate_nothing() {
    let (truth, sample) = excavator();
    let mut rng = Rng(17);
    let mut rls = Rls::<4, 6>::new(RlsConfig::default(), None).unwrap();
    let data: Vec<_> = (0..400).map(|_| sample(&mut rng)).collect();
    let count = allocation_counter::measure(|| {
        for y in &data {
            rls.update(y, &(y * truth)).unwrap();
        }
    })
    .count_total;
    assert_eq!(
        count, 0,
        "{count} allocations in 400 updates (batch included)"
    );
}
