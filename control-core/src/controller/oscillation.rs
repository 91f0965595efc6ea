//! A watch on each joystick axis for a force-reflection loop that oscillates.
//!
//! Direct force feedback under rate control closes a loop with an integrator in it (thesis
//! 3.20–3.21) and a delayed line is not passive (3.8): with enough gain or delay the handle,
//! the machine and the contact force go round a limit cycle (the bucket leaving the ground in
//! each one, `rate-force-instability`). Stiffness feedback carries no such risk (4.14), and
//! puts no offset on the handle. The monitor watches the offset the reflection puts on the
//! handle — what can pump energy into the loop — for a sustained oscillation:
//!
//! - two first-order low-pass stages at [`CUTOFF_HZ`] (the estimate's transients while the arm
//!   accelerates, inertia read as force, are at 3–5 Hz and are not the loop going round);
//! - reversals of the filtered offset by at least [`SWING_SHARE`] of the axis's spring force
//!   at full deflection (`K_nom · range`), counted with that hysteresis;
//! - oscillating once [`REVERSALS`] reversals (two whole cycles) fall within [`WINDOW_S`].
//!
//! It stays oscillating until a new monitor replaces it (the session halts the machine and
//! holds it until the operator enables again).

/// Cut-off of each low-pass stage, Hz.
pub const CUTOFF_HZ: f64 = 1.0;
/// The swing between reversals that counts, as a share of the spring force at full deflection.
pub const SWING_SHARE: f64 = 0.2;
/// Reversals that make an oscillation: two whole cycles.
pub const REVERSALS: usize = 4;
/// The window the reversals must fall within, s (cycles up to 6.7 s long).
pub const WINDOW_S: f64 = 10.0;

/// Which way the filtered offset last went by a whole swing.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
enum Direction {
    /// Not yet by a whole swing either way.
    #[default]
    Unknown,
    Rising,
    Falling,
}

/// The oscillation monitor of one axis.
#[derive(Clone, Copy, Debug, Default)]
pub struct OscillationMonitor {
    time_s: f64,
    /// The two low-pass stages, in the offset's unit (None before the first sample).
    stages: Option<(f64, f64)>,
    direction: Direction,
    /// The extreme since the last reversal (highest while rising, lowest while falling).
    extreme: f64,
    /// While the direction is unknown, the range seen so far.
    low: f64,
    high: f64,
    /// Times of the last [`REVERSALS`] reversals, s, oldest first once full.
    reversals_s: [f64; REVERSALS],
    count: usize,
    /// Two whole cycles fell within the window once: latched.
    tripped: bool,
}

impl OscillationMonitor {
    /// Feeds one tick of the axis's offset (N or N·m), `scale` the spring force at full
    /// deflection (same unit); whether the axis is oscillating. A non-finite offset or scale
    /// is skipped.
    pub fn observe(&mut self, offset: f64, scale: f64, dt_s: f64) -> bool {
        if !(offset.is_finite() && scale.is_finite() && dt_s.is_finite() && dt_s > 0.0) {
            return self.oscillating();
        }
        self.time_s += dt_s;
        let alpha = (2.0 * std::f64::consts::PI * CUTOFF_HZ * dt_s).min(1.0);
        let (mut first, mut second) = self.stages.unwrap_or_else(|| {
            (self.low, self.high) = (offset, offset);
            (offset, offset)
        });
        first += alpha * (offset - first);
        second += alpha * (first - second);
        self.stages = Some((first, second));
        let swing = SWING_SHARE * scale.abs();
        let y = second;
        match self.direction {
            Direction::Unknown => {
                self.low = self.low.min(y);
                self.high = self.high.max(y);
                if y - self.low >= swing {
                    (self.direction, self.extreme) = (Direction::Rising, y);
                } else if self.high - y >= swing {
                    (self.direction, self.extreme) = (Direction::Falling, y);
                }
            }
            Direction::Rising => {
                self.extreme = self.extreme.max(y);
                if self.extreme - y >= swing {
                    self.reversal();
                    (self.direction, self.extreme) = (Direction::Falling, y);
                }
            }
            Direction::Falling => {
                self.extreme = self.extreme.min(y);
                if y - self.extreme >= swing {
                    self.reversal();
                    (self.direction, self.extreme) = (Direction::Rising, y);
                }
            }
        }
        self.oscillating()
    }

    /// Two whole cycles fell within the window (latched).
    pub fn oscillating(&self) -> bool {
        self.tripped
    }

    fn reversal(&mut self) {
        if self.count == REVERSALS {
            self.reversals_s.rotate_left(1);
            self.reversals_s[REVERSALS - 1] = self.time_s;
        } else {
            self.reversals_s[self.count] = self.time_s;
            self.count += 1;
        }
        self.tripped |= self.count == REVERSALS
            && self.reversals_s[REVERSALS - 1] - self.reversals_s[0] <= WINDOW_S;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A monitor fed `f(t)` for `seconds` at 1 kHz with a 3 N scale; when it first
    /// reported oscillating, s.
    fn first_trip(seconds: f64, f: impl Fn(f64) -> f64) -> Option<f64> {
        let mut m = OscillationMonitor::default();
        (0..(seconds * 1000.0) as usize).find_map(|i| {
            let t = i as f64 * 1e-3;
            m.observe(f(t), 3.0, 1e-3).then_some(t)
        })
    }

    #[test]
    fn a_sustained_slow_cycle_trips_after_two_cycles() {
        // 0 → 3 N → 0 every 4.4 s, as the 500 ms-delay limit cycle of direct force feedback.
        let period = 4.4;
        let at = first_trip(30.0, |t| {
            1.5 - 1.5 * (2.0 * std::f64::consts::PI * t / period).cos()
        })
        .expect("trips");
        assert!((period..3.0 * period).contains(&at), "{at}");
        // Latched: a cycle that goes on slowly, or stops, does not clear it.
        let mut m = OscillationMonitor::default();
        let two_pi = 2.0 * std::f64::consts::PI;
        for i in 0..60_000 {
            let t = f64::from(i) * 1e-3;
            let offset = if t < 20.0 {
                1.5 - 1.5 * (two_pi * t / period).cos()
            } else {
                1.5 - 1.5 * (two_pi * t / 25.0).cos()
            };
            m.observe(offset, 3.0, 1e-3);
        }
        assert!(m.oscillating());
    }

    #[test]
    fn steps_slow_drifts_fast_buzz_and_small_cycles_do_not_trip() {
        let two_pi = 2.0 * std::f64::consts::PI;
        // A contact made and held, then released, twice.
        assert_eq!(
            first_trip(30.0, |t| {
                if (2.0..8.0).contains(&t) || (15.0..20.0).contains(&t) {
                    2.5
                } else {
                    0.0
                }
            }),
            None
        );
        // The estimate's free-motion transients: ±1.5 N at 4 Hz.
        assert_eq!(first_trip(30.0, |t| 1.5 * (two_pi * 4.0 * t).sin()), None);
        // A slow cycle too small to count (±0.25 N), and one too slow (20 s).
        assert_eq!(first_trip(30.0, |t| 0.25 * (two_pi * 0.5 * t).sin()), None);
        assert_eq!(first_trip(60.0, |t| 1.5 * (two_pi * t / 20.0).sin()), None);
        // Not a number: skipped, nothing else happens.
        assert_eq!(first_trip(5.0, |_| f64::NAN), None);
    }
}
