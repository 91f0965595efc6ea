//! Plausibility of the machine's transducers, every tick, before the controller sees them: a
//! reading that is not finite, that jumps from the previous one further than the machine can
//! move in a tick, a pressure that reads exactly zero (a broken wire) or that repeats bit for
//! bit (a stuck transducer: a healthy one always carries some noise) is a sensor fault. The faulted
//! channel is raised (a bit per channel in the snapshot, `sensor_faults` in the status) and
//! its last plausible reading is held for the controller, so the force estimate holds
//! instead of following the fault. Allocation-free.
//!
//! A stuck *angle* cannot be told from a joint standing still (resolvers are quantised and
//! carry no noise), so it is not detected here; the set-points then hold it.

use super::backend::Measured;

/// An angle that moves more than this in one tick is implausible, rad (50 rad/s at 1 kHz:
/// ten times any joint's rate).
pub const ANGLE_JUMP_RAD: f64 = 0.05;
/// A pressure that moves more than this in one tick is implausible, Pa (3 MPa per tick).
pub const PRESSURE_JUMP_PA: f64 = 3e6;
/// A pressure that repeats bit for bit this many ticks is stuck (200 ms at 1 kHz; a
/// hardware machine's quantised transducers may need longer in a quiet system).
pub const STUCK_TICKS: u32 = 200;
/// A fault stays raised this many ticks after the last implausible reading.
pub const HOLD_TICKS: u32 = 100;

/// The channel bit of joint `j`'s angle (bits 0..N) or of its pressure `side` (0 head, 1
/// rod; bits N + 2j + side).
pub fn channel_bit(dof: usize, joint: usize, pressure_side: Option<usize>) -> u32 {
    match pressure_side {
        None => 1 << joint,
        Some(side) => 1 << (dof + 2 * joint + side),
    }
}

/// The monitor of one machine's N angles and 2N pressures.
#[derive(Clone, Copy, Debug)]
pub struct SensorMonitor<const N: usize> {
    /// The last plausible readings.
    good: Option<Measured<N>>,
    /// The last raw readings (for the stuck test).
    last_raw: Option<Measured<N>>,
    /// Per pressure channel: ticks it has repeated bit for bit.
    repeated: [[u32; 2]; N],
    /// Per channel bit: ticks left of the raised fault.
    raised: [u32; 32],
}

impl<const N: usize> Default for SensorMonitor<N> {
    fn default() -> Self {
        Self {
            good: None,
            last_raw: None,
            repeated: [[0; 2]; N],
            raised: [0; 32],
        }
    }
}

impl<const N: usize> SensorMonitor<N> {
    /// Checks this tick's readings; returns them with every faulted channel replaced by its
    /// last plausible reading, and the channel bits now raised.
    pub fn check(&mut self, raw: Measured<N>) -> (Measured<N>, u32) {
        let mut held = raw;
        let (good, previous) = (self.good, self.last_raw);
        for j in 0..N {
            let last_good = good.map(|g| g.joints_rad[j]);
            let q = raw.joints_rad[j];
            // Jumps are judged against the previous reading, so that a channel recovers
            // once its readings are consistent again, wherever the machine went meanwhile.
            let last_raw = previous.map_or(f64::NAN, |r| r.joints_rad[j]);
            let bad = !q.is_finite() || (q - last_raw).abs() > ANGLE_JUMP_RAD;
            if bad {
                self.raise(channel_bit(N, j, None));
                if let Some(g) = last_good {
                    held.joints_rad[j] = g;
                }
            }
            for side in 0..2 {
                let p = raw.pressures_pa[j][side];
                let last_good = good.map(|g| g.pressures_pa[j][side]);
                let last_raw = previous.map_or(f64::NAN, |r| r.pressures_pa[j][side]);
                let repeats = last_raw.to_bits() == p.to_bits();
                self.repeated[j][side] = if repeats {
                    self.repeated[j][side].saturating_add(1)
                } else {
                    0
                };
                let bad = !p.is_finite()
                    || p == 0.0
                    || self.repeated[j][side] >= STUCK_TICKS
                    || (p - last_raw).abs() > PRESSURE_JUMP_PA;
                if bad {
                    self.raise(channel_bit(N, j, Some(side)));
                    if let Some(g) = last_good {
                        held.pressures_pa[j][side] = g;
                    }
                }
            }
        }
        self.last_raw = Some(raw);
        // What is held is plausible by construction; the first reading is taken as it is
        // where it is finite.
        let finite = held.joints_rad.iter().all(|q| q.is_finite())
            && held.pressures_pa.iter().flatten().all(|p| p.is_finite());
        if finite {
            self.good = Some(held);
        }
        let mut bits = 0u32;
        for (bit, left) in self.raised.iter_mut().enumerate() {
            if *left > 0 {
                bits |= 1 << bit;
                *left -= 1;
            }
        }
        (held, bits)
    }

    fn raise(&mut self, bit: u32) {
        let index = bit.trailing_zeros() as usize;
        if let Some(left) = self.raised.get_mut(index) {
            *left = HOLD_TICKS;
        }
    }
}

/// The names of the raised channels (`joint:<i>`, `pressure:<i>:head|rod`), as trainers
/// name them when they inject faults.
pub fn channel_names(dof: usize, bits: u32) -> Vec<String> {
    let mut names = Vec::new();
    for j in 0..dof {
        if bits & channel_bit(dof, j, None) != 0 {
            names.push(format!("joint:{j}"));
        }
        for (side, name) in [(0, "head"), (1, "rod")] {
            if bits & channel_bit(dof, j, Some(side)) != 0 {
                names.push(format!("pressure:{j}:{name}"));
            }
        }
    }
    names
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(t: f64) -> Measured<2> {
        // Moving joints and noisy pressures.
        Measured {
            joints_rad: [0.1 + 0.5 * t, -0.2],
            pressures_pa: [
                [5e6 + 1e3 * (t * 977.0).sin(), 2e6 + 1e3 * (t * 613.0).cos()],
                [4e6 + 1e3 * (t * 311.0).sin(), 3e6 + 1e3 * (t * 197.0).cos()],
            ],
        }
    }

    #[test]
    fn healthy_readings_raise_nothing_and_faults_are_raised_and_held() {
        let mut m = SensorMonitor::<2>::default();
        for k in 0..1000 {
            let (held, bits) = m.check(reading(k as f64 * 1e-3));
            assert_eq!(bits, 0, "tick {k}");
            assert_eq!(held, reading(k as f64 * 1e-3));
        }
        // A spike on joint 1, a NaN on pressure 0 rod, a dropout on pressure 1 head.
        let mut r = reading(1.0);
        r.joints_rad[1] += 0.3;
        r.pressures_pa[0][1] = f64::NAN;
        r.pressures_pa[1][0] = 0.0;
        let (held, bits) = m.check(r);
        assert_eq!(
            channel_names(2, bits),
            ["pressure:0:rod", "joint:1", "pressure:1:head"]
        );
        assert_eq!(held.joints_rad[1], reading(0.999).joints_rad[1]);
        assert!(
            held.pressures_pa
                .iter()
                .flatten()
                .all(|p| p.is_finite() && *p > 0.0)
        );
        // Raised for a while after (the readings' return is a jump too), then clear.
        for k in 0..HOLD_TICKS + 1 {
            let (_, bits) = m.check(reading(1.001 + k as f64 * 1e-3));
            assert_eq!(bits != 0, k < HOLD_TICKS, "tick {k} after");
        }
        // A pressure that repeats bit for bit.
        let mut stuck = None;
        for k in 0..300 {
            let mut r = reading(1.101 + k as f64 * 1e-3);
            r.pressures_pa[1][1] = 3.1e6;
            let (_, bits) = m.check(r);
            if bits != 0 && stuck.is_none() {
                stuck = Some(k);
                assert_eq!(channel_names(2, bits), ["pressure:1:rod"]);
            }
        }
        assert_eq!(stuck, Some(STUCK_TICKS as usize));
    }
}
