//! Chapter 3 and 4 claims: transparency Z_t = Z_m + Z_e of the intervenient (3.39) and the
//! transparent rate-control structure (3.61) with identical master and slave, the lossless
//! transparent two-port (3.28, ‖S‖ = 1), the delay line not passive (3.8), rate-force
//! destabilised by K_f (3.21), and the stiffness-feedback certificate (4.14).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use control_core::analysis::{
    LoopVerdict, Structure, TwoPortParams, certify_axis, encirclements_of_minus_one,
};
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

fn hz() -> Vec<f64> {
    (0..=200)
        .map(|k| 0.01 * 10f64.powf(f64::from(k) / 50.0))
        .collect()
}

/// Lossless networks are passive to rounding — position-position and intervenient with
/// equal master and slave, transparent position control — and the tolerance that allows
/// for rounding is far too small to pass a network that is active by a millionth.
#[test]
fn lossless_networks_are_passive_and_the_rounding_allowance_is_tight() {
    let equal = TwoPortParams {
        Ms: 0.6,
        Bs: 60.0,
        Ks: 600.0,
        ..TwoPortParams::default()
    };
    let identical = identical();
    for (label, p, structure) in [
        (
            "position-position, Zm = Zs",
            equal,
            Structure::PositionPosition,
        ),
        ("intervenient, Zm = Zs", equal, Structure::Intervenient),
        (
            "intervenient, identical",
            identical,
            Structure::Intervenient,
        ),
        (
            "transparent position",
            TwoPortParams::default(),
            Structure::TransparentPosition,
        ),
    ] {
        let response = p.response(structure, &hz());
        let worst = response.scattering.iter().copied().fold(0.0, f64::max);
        assert!(response.passive, "{label}: max ‖S‖ = 1 + {:e}", worst - 1.0);
        assert!((worst - 1.0).abs() < 1e-9, "{label} is lossless: {worst}");
        for f in hz() {
            let s = Complex::new(0.0, 2.0 * std::f64::consts::PI * f);
            let tolerance = p.passivity_tolerance(structure, s);
            assert!(tolerance < 1e-9, "{label} at {f} Hz allows {tolerance:e}");
        }
    }
    // The default intervenient (master and slave differ) is active by 0.8 %: not passive.
    let unequal = TwoPortParams::default().response(Structure::Intervenient, &hz());
    assert!(!unequal.passive);
}

/// For every structure and a spread of gains, masses and environments, Nyquist's
/// Z = N + P equals the closed-loop right-half-plane poles found directly, and those poles
/// are zeros of 1 + LG (checked by evaluating the loop gain there).
#[test]
fn nyquist_decides_and_agrees_with_the_closed_loop_poles() {
    let structures = [
        Structure::PositionPosition,
        Structure::RatePosition,
        Structure::PositionForce,
        Structure::RateForce,
        Structure::TransparentPosition,
        Structure::Intervenient,
        Structure::TransparentRate,
    ];
    let mut unstable = 0;
    let mut open_loop_unstable = 0;
    for structure in structures {
        for kf in [1e-5, 1e-4, 1e-3, 3e-3, 1e-2] {
            for (mm, ke, kv) in [(0.6, 1e5, 0.01), (0.2, 1e4, 0.05), (2.0, 1e6, 0.002)] {
                let p = TwoPortParams {
                    Kf: kf,
                    Mm: mm,
                    Ke: ke,
                    Kv: kv,
                    ..TwoPortParams::default()
                };
                let (r1, r2) = p.loop_gain_rationals(structure);
                for (k, rational) in [(0, r1), (1, r2)] {
                    let lg = |s: Complex<f64>| {
                        let (a, b) = p.loop_gains(structure, s);
                        if k == 0 { a } else { b }
                    };
                    let v = LoopVerdict::of(lg, &rational);
                    let label =
                        format!("{structure:?} LG{} Kf {kf} Mm {mm} Ke {ke} Kv {kv}", k + 1);
                    assert!(v.agrees, "{label}: {v:?}");
                    assert_eq!(
                        v.closed_loop_rhp_poles,
                        v.encirclements + v.open_loop_rhp_poles as i32
                    );
                    for pole in &v.closed_loop_poles {
                        if pole.norm() < 1e-6 {
                            continue;
                        }
                        // A zero of 1 + LG's numerator, den + num, to the rounding of its terms.
                        let characteristic = rational.characteristic();
                        let residual = characteristic.at(*pole).norm();
                        let size: f64 = characteristic
                            .0
                            .iter()
                            .enumerate()
                            .map(|(k, c)| c.abs() * pole.norm().powi(k as i32))
                            .sum();
                        assert!(
                            residual <= 1e-6 * size,
                            "{label}: pole {pole} leaves {residual:e} of {size:e}"
                        );
                    }
                    unstable += usize::from(!v.stable);
                    open_loop_unstable += usize::from(v.open_loop_rhp_poles > 0);
                }
            }
        }
    }
    assert!(
        unstable > 10 && open_loop_unstable > 10,
        "{unstable} unstable, {open_loop_unstable} open-loop unstable"
    );
    // Rate-force: stable at K_f = 1e-3, unstable at 3e-3 with a complex pair in the RHP.
    let rate_force = |kf: f64| {
        let p = TwoPortParams {
            Kf: kf,
            ..TwoPortParams::default()
        };
        p.response(Structure::RateForce, &hz()).lg2.unwrap()
    };
    assert!(rate_force(1e-3).stable);
    let v = rate_force(3e-3);
    assert!(!v.stable && v.closed_loop_rhp_direct == 2, "{v:?}");
}
