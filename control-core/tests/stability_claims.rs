//! Chapter 4's time-domain claims, simulated: the damped system (4.6) that converges to 1,
//! not 0; a lightly damped spring switched high/low against its motion growing without bound
//! while the same switching under Theorem 4-2 (B² > 4K_max) converges; and rate control of a
//! slave against a stiff wall, where direct force feedback is driven unstable by its gain
//! K_f and stiffness feedback (4.1) under (4.14) settles.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use control_core::analysis::certify_axis;

/// Semi-implicit Euler for ẍ = −B(t)·ẋ − K(x, ẋ)·x (stable for the stiff damping of 4.6).
fn simulate(
    mut x: f64,
    mut v: f64,
    dt: f64,
    steps: usize,
    b: impl Fn(f64) -> f64,
    k: impl Fn(f64, f64) -> f64,
) -> (f64, f64, f64) {
    let mut peak_late: f64 = 0.0;
    for n in 0..steps {
        let t = (n + 1) as f64 * dt;
        v = (v - dt * k(x, v) * x) / (1.0 + dt * b(t));
        x += dt * v;
        if n > steps * 9 / 10 {
            peak_late = peak_late.max(x.abs());
        }
    }
    (x, v, peak_late)
}

#[test]
fn damping_that_grows_like_e_to_the_t_stops_the_mass_at_one() {
    // (4.6): ẍ + (2 + eᵗ)ẋ + x = 0, x(0) = 2, ẋ(0) = −1 has x(t) = 1 + e⁻ᵗ.
    let (x, _, _) = simulate(2.0, -1.0, 1e-5, 1_000_000, |t| 2.0 + t.exp(), |_, _| 1.0);
    assert!(
        (x - (1.0 + (-10.0f64).exp())).abs() < 1e-3,
        "x(10) = {x}, not 0"
    );
}

#[test]
fn a_spring_switched_against_the_motion_grows_unless_overdamped() {
    let (k_low, k_high) = (1.0, 9.0);
    // Stiff when moving towards the equilibrium, soft when moving away (x·ẋ < 0 is towards).
    let against = |x: f64, v: f64| if x * v < 0.0 { k_high } else { k_low };
    let (_, _, lightly) = simulate(1.0, 0.0, 1e-4, 400_000, |_| 0.1, against);
    assert!(
        lightly > 1e3,
        "lightly damped (B = 0.1): late amplitude {lightly}"
    );
    let b = 6.5; // B² = 42.25 > 4·K_max = 36: Theorem 4-2
    assert!(certify_axis(1.0, b, k_high, (0.0, 0.0, 0.0)).certified);
    let (_, _, overdamped) = simulate(1.0, 0.0, 1e-4, 400_000, |_| b, against);
    assert!(overdamped < 1e-6, "overdamped: late amplitude {overdamped}");
}

/// One axis of the master (mass M, damping B, stiffness K_m about the centre), held by a hand
/// that pushes with `push_n` through its own spring and damper, commanding a slave in rate
/// mode (slave speed = deflection beyond the deadband × gain, with a first-order servo lag)
/// towards a stiff wall. `run` returns the late peak-to-peak of the master deflection, m.
struct RateLoop {
    mass_kg: f64,
    damping: f64,
    k_nom: f64,
    k_min: f64,
    k_max: f64,
    k_r: f64,
    k_f: f64,
}

impl RateLoop {
    fn run(&self, stiffness_feedback: bool) -> f64 {
        let (dt, steps) = (1e-4, 200_000);
        let (hand_k, hand_b, push_n) = (150.0, 8.0, 3.0);
        let (deadband_m, rate_gain, servo_lag_s) = (1.5e-3, 200.0, 0.15); // full 5 mm → 0.7 m/s
        let (wall_m, wall_k) = (0.3, 2e5);
        let (mut x, mut v, mut slave, mut slave_v) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let (mut low, mut high) = (f64::INFINITY, f64::NEG_INFINITY);
        for n in 0..steps {
            let contact_n = wall_k * (slave - wall_m).max(0.0);
            let (k_m, feedback_n) = if stiffness_feedback {
                (
                    (self.k_nom + self.k_r * contact_n * x.signum()).clamp(self.k_min, self.k_max),
                    0.0,
                )
            } else {
                (self.k_nom, self.k_f * contact_n)
            };
            let hand_n = push_n - hand_k * x - hand_b * v;
            let a = (hand_n - feedback_n - self.damping * v - k_m * x) / self.mass_kg;
            v += dt * a;
            x = (x + dt * v).clamp(-5e-3, 5e-3);
            let command = rate_gain * (x.abs() - deadband_m).max(0.0) * x.signum();
            slave_v += dt * (command - slave_v) / servo_lag_s;
            slave += dt * slave_v;
            if n > steps * 3 / 4 {
                low = low.min(x);
                high = high.max(x);
            }
        }
        high - low
    }
}

#[test]
fn direct_force_feedback_under_rate_control_goes_unstable_where_stiffness_feedback_settles() {
    let mass = 0.2;
    let (k_min, k_nom, k_max) = (300.0, 600.0, 4000.0);
    let damping = 60.0;
    assert!(
        certify_axis(mass, damping, k_max, (0.0, 0.0, 0.0)).certified,
        "the master meets (4.14)"
    );
    let base = RateLoop {
        mass_kg: mass,
        damping,
        k_nom,
        k_min,
        k_max,
        k_r: 0.2,
        k_f: 0.0,
    };
    let stiffness = base.run(true);
    assert!(
        stiffness < 1e-5,
        "stiffness feedback settles: late swing {stiffness} m"
    );
    let gentle = RateLoop { k_f: 2e-4, ..base }.run(false);
    assert!(gentle < 1e-5, "a small force gain settles too: {gentle} m");
    let strong = RateLoop { k_f: 1e-2, ..base }.run(false);
    assert!(
        strong > 1e-3,
        "a large force gain keeps the master oscillating: {strong} m"
    );
}
