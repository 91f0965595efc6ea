//! Chapter 3 and 4 claims: transparency Z_t = Z_m + Z_e of the intervenient (3.39) and the
//! transparent rate-control structure (3.61) with identical master and slave, the lossless
//! transparent two-port (3.28, ‖S‖ = 1), the delay line not passive (3.8), rate-force
//! destabilised by K_f (3.21), and the stiffness-feedback certificate (4.14).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use control_core::analysis::{Structure, TwoPortParams, certify_axis, encirclements_of_minus_one};
use nalgebra::Complex;

fn identical() -> TwoPortParams {
    let p = TwoPortParams {
        Bmc: 20.0,
        Kmc: 300.0,
        ..TwoPortParams::default()
    };
    TwoPortParams {
        Ms: p.Mm,
        Bs: p.Bm,
        Ks: p.Km,
        Bsc: p.Bmc,
        Ksc: p.Kmc,
        Me: 2.0,
        Be: 40.0,
        Ke: 5e3,
        ..p
    }
}

fn frequencies() -> impl Iterator<Item = Complex<f64>> {
    (0..60).map(|k| {
        Complex::new(
            0.0,
            2.0 * std::f64::consts::PI * 10f64.powf(-2.0 + f64::from(k) / 10.0),
        )
    })
}

#[test]
fn intervenient_and_transparent_rate_feel_master_plus_task() {
    let p = identical();
    for s in frequencies() {
        let zm = s * p.Mm + p.Bmc + Complex::from(p.Kmc) / s;
        let ze = s * p.Me + p.Be + Complex::from(p.Ke) / s;
        for structure in [Structure::Intervenient, Structure::TransparentRate] {
            let zt = p.transmitted_impedance(structure, s);
            assert!(
                (zt - (zm + ze)).norm() <= 1e-9 * (zm + ze).norm(),
                "{structure:?} at {s}: {zt} vs {}",
                zm + ze
            );
        }
    }
    // With a different slave the rate structure is no longer transparent.
    let unequal = TwoPortParams {
        Ms: 3.0 * identical().Ms,
        ..identical()
    };
    let s = Complex::new(0.0, 10.0);
    let zm = s * unequal.Mm + unequal.Bmc + Complex::from(unequal.Kmc) / s;
    let ze = s * unequal.Me + unequal.Be + Complex::from(unequal.Ke) / s;
    assert!(
        (unequal.transmitted_impedance(Structure::TransparentRate, s) - (zm + ze)).norm()
            > 1e-3 * (zm + ze).norm()
    );
}

#[test]
fn transparent_position_is_lossless_and_the_delay_line_is_not_passive() {
    let p = TwoPortParams::default();
    for s in frequencies() {
        let h = p.hybrid(Structure::TransparentPosition, s);
        assert!(
            (h[0][0]).norm() < 1e-9
                && (h[0][1] - 1.0).norm() < 1e-9
                && (h[1][0] + 1.0).norm() < 1e-9
                && h[1][1].norm() < 1e-9
        );
        assert!(
            (p.scattering_norm(Structure::TransparentPosition, s) - 1.0).abs() < 1e-9,
            "‖S‖ = 1 (3.33)"
        );
    }
    let delayed = TwoPortParams { T: 0.1, ..p };
    let worst = frequencies()
        .map(|s| delayed.scattering_norm(Structure::DelayLine, s))
        .fold(0.0, f64::max);
    assert!(worst > 1.5, "the delay line's ‖S‖ reaches {worst}");
    let hz: Vec<f64> = (1..200).map(|k| 0.05 * f64::from(k)).collect();
    assert!(!delayed.response(Structure::DelayLine, &hz).passive);
    assert!(p.response(Structure::TransparentPosition, &hz).passive);
    let undelayed = TwoPortParams { T: 0.0, ..p };
    assert!(
        undelayed.response(Structure::DelayLine, &hz).passive,
        "without delay the line is lossless"
    );
}

#[test]
fn encirclements_count_a_known_loop() {
    // k/(s+1)³ encircles −1 twice (clockwise) for k > 8 and not at all below.
    let plant =
        |k: f64| move |s: Complex<f64>| Complex::from(k) / ((s + 1.0) * (s + 1.0) * (s + 1.0));
    assert_eq!(encirclements_of_minus_one(plant(4.0)), 0);
    assert_eq!(encirclements_of_minus_one(plant(20.0)), 2);
    // An integrator at the origin is kept outside the contour: k/(s(s+1)²), unstable for k > 2.
    let integrating =
        |k: f64| move |s: Complex<f64>| Complex::from(k) / (s * (s + 1.0) * (s + 1.0));
    assert_eq!(encirclements_of_minus_one(integrating(1.0)), 0);
    assert_eq!(encirclements_of_minus_one(integrating(5.0)), 2);
}

/// The counts agree with the closed-loop poles found independently (roots of the
/// characteristic polynomial for these defaults): rate-force (3.20) turns unstable between
/// K_f = 1e-3 and 3e-3, position-force (3.15) between 3e-4 and 1e-3.
#[test]
fn force_feedback_loses_stability_as_its_gain_grows() {
    let count = |structure: Structure, kf: f64| {
        let q = TwoPortParams {
            Kf: kf,
            ..TwoPortParams::default()
        };
        encirclements_of_minus_one(move |s| q.loop_gains(structure, s).1)
    };
    for kf in [1e-5, 1e-4, 1e-3] {
        assert_eq!(
            count(Structure::RateForce, kf),
            0,
            "rate-force K_f = {kf} is stable"
        );
    }
    for kf in [3e-3, 1e-2] {
        assert!(
            count(Structure::RateForce, kf) > 0,
            "rate-force K_f = {kf} is unstable"
        );
    }
    assert_eq!(count(Structure::PositionForce, 3e-4), 0);
    assert!(count(Structure::PositionForce, 1e-3) > 0);
    // Coordinating force with identical passive blocks never encircles.
    let p = TwoPortParams::default();
    assert_eq!(
        encirclements_of_minus_one(move |s| p.loop_gains(Structure::PositionPosition, s).0),
        0
    );
}

#[test]
fn the_certificate_is_b_squared_minus_four_m_k_max() {
    let overdamped = certify_axis(0.2, 60.0, 4000.0, (0.0, 0.0, 0.0));
    assert_eq!(overdamped.margin, 3600.0 - 3200.0);
    assert!(overdamped.certified);
    assert!((overdamped.largest_certified_k_max - 4500.0).abs() < 1e-9);
    let heavy = certify_axis(0.6, 60.0, 4000.0, (0.3, 8.0, 150.0));
    assert!(!heavy.certified && heavy.margin < 0.0);
    let rotation = certify_axis(6e-4, 3.0, 10.0, (1e-4, 0.05, 1.0));
    assert!(rotation.certified && rotation.margin_with_hand > 0.0);
}
