//! Operators for scripted runs: a hand that follows a timed script, and a "trainee" who
//! tracks a reference (a task coordinate or a contact force) with a human's reaction delay,
//! gain and neuromuscular lag.

use crate::master::HandInput;
use crate::sim::sensors::Rng;

/// A scripted hand: keyframes of force (N, N·m) on each joystick axis and whether the hand
/// grips, linearly interpolated (the grip switches at a keyframe).
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptedHand {
    /// `(t_s, force per axis, gripping)`, sorted by time.
    pub keyframes: Vec<(f64, [f64; 6], bool)>,
}

impl ScriptedHand {
    /// The hand at `t_s`: before the first keyframe as the first, after the last as the last.
    pub fn at(&self, t_s: f64) -> HandInput {
        let Some(first) = self.keyframes.first() else {
            return HandInput::default();
        };
        let mut input = HandInput {
            gripping: first.2,
            force: first.1,
            ..HandInput::default()
        };
        for pair in self.keyframes.windows(2) {
            let ((t0, f0, g0), (t1, f1, _)) = (pair[0], pair[1]);
            if t_s >= t0 && t_s < t1 {
                let s = (t_s - t0) / (t1 - t0);
                input.force = std::array::from_fn(|k| f0[k] + s * (f1[k] - f0[k]));
                input.gripping = g0;
                return input;
            }
        }
        if let Some(last) = self.keyframes.last()
            && t_s >= last.0
        {
            input.force = last.1;
            input.gripping = last.2;
        }
        input
    }
}

/// How a trainee holds the handle when it steers by where the handle is rather than by how
/// hard it pushes: it wants the handle at `x_w = 0` for `|e| ≤ tolerance`, else
/// `sgn e·min(reach + reach_gain·(|e| − tolerance), range)`, and pushes with its grip's
/// stiffness towards it, `F = grip·(x_w − x)` (proprioception: the handle's position is felt
/// at once). Through a compliant grip a handle that stiffens pushes the hand back (thesis
/// 6.2): the harder the contact, the less far the same intent deflects it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grip {
    /// The grip's stiffness, N/m (or N·m/rad).
    pub stiffness: f64,
    /// The deflection wanted once the error is worth correcting: just past the deadband's
    /// edge, m (or rad).
    pub reach: f64,
    /// Further deflection per unit of error, m (or rad) per unit.
    pub reach_gain: f64,
    /// The handle's range, m (or rad).
    pub range: f64,
}

/// A trainee on one joystick axis: sees the error `e` between a reference and what the machine
/// does `delay_s` late and pushes the handle, through a first-order lag `lag_s` and with a
/// little tremor, with
/// `F = 0` for `|e| ≤ tolerance`, else `sgn e·(deadband_push + gain·(|e| − tolerance))`,
/// capped at `max_force`, where the seen error is low-passed over `perception_s` (a person
/// reads the trend of a plot or a feel, not its ripple): a trainee who has learnt the joystick's deadband pushes past its
/// edge once the error is worth correcting, and lets the handle recentre (hold) otherwise.
#[derive(Clone, Debug, PartialEq)]
pub struct Trainee {
    /// Joystick axis the trainee works.
    pub axis: usize,
    /// Reaction delay, s.
    pub delay_s: f64,
    /// Push per unit of error, N (or N·m).
    pub gain: f64,
    /// Largest push, N.
    pub max_force: f64,
    /// Time constant of the low-pass on the seen error, s (0: none).
    pub perception_s: f64,
    /// Errors this small are left alone (units of the error).
    pub tolerance: f64,
    /// Push that reaches the edge of the joystick's deadband, N (or N·m).
    pub deadband_push: f64,
    /// Neuromuscular lag, s.
    pub lag_s: f64,
    /// Tremor, standard deviation of the push, N.
    pub tremor: f64,
    /// Lead on the seen error, s (0: none): the push follows `e + T_L·ė`, ė filtered over
    /// `lag_s` — how a trained operator cancels the lag of what they drive (McRuer's crossover
    /// model: the handle's `B/K` lag is met with a lead of the same time).
    pub lead_s: f64,
    /// Steer by the handle's position through a compliant grip instead of by a push
    /// ([`Grip`]); `gain`, `deadband_push` and `max_force` then do not apply.
    pub grip: Option<Grip>,
    observed: Vec<(f64, f64)>,
    perceived: f64,
    /// The seen error low-passed over `lag_s`, for the lead's derivative.
    trend: f64,
    push: f64,
    rng: Rng,
}

impl Trainee {
    /// A trainee with typical human figures: 0.25 s delay, 0.12 s lag, 0.05 N tremor; no
    /// tolerance and no deadband push (a plain proportional push).
    pub fn new(axis: usize, gain: f64, max_force: f64, seed: u64) -> Self {
        Self {
            axis,
            delay_s: 0.25,
            gain,
            max_force,
            perception_s: 0.0,
            perceived: 0.0,
            tolerance: 0.0,
            deadband_push: 0.0,
            lag_s: 0.12,
            tremor: 0.05,
            lead_s: 0.0,
            grip: None,
            trend: 0.0,
            observed: Vec::with_capacity(4096),
            push: 0.0,
            rng: Rng::new(seed),
        }
    }

    /// Observes `error = reference − actual` at `t_s` with the handle at `handle` (m or rad,
    /// the trainee's axis) and returns the hand for this tick.
    pub fn step(&mut self, t_s: f64, error: f64, handle: f64, dt_s: f64) -> HandInput {
        if self.observed.len() == self.observed.capacity() {
            self.observed.drain(..self.observed.len() / 2);
        }
        self.observed.push((t_s, error));
        let seen = self
            .observed
            .iter()
            .rev()
            .find(|(t, _)| *t <= t_s - self.delay_s)
            .map_or(0.0, |(_, e)| *e);
        self.perceived = if self.perception_s > 0.0 {
            self.perceived + (seen - self.perceived) * (dt_s / self.perception_s).min(1.0)
        } else {
            seen
        };
        // ė over lag_s: (e − trend)/lag_s is e·s/(lag_s·s + 1).
        self.trend += (self.perceived - self.trend) * (dt_s / self.lag_s).min(1.0);
        let seen = self.perceived + self.lead_s * (self.perceived - self.trend) / self.lag_s;
        let beyond = seen.abs() - self.tolerance;
        let wanted = match self.grip {
            Some(grip) => {
                let intent = if beyond <= 0.0 {
                    0.0
                } else {
                    seen.signum() * (grip.reach + grip.reach_gain * beyond).min(grip.range)
                };
                (grip.stiffness * (intent - handle)).clamp(-self.max_force, self.max_force)
            }
            None if beyond <= 0.0 => 0.0,
            None => (seen.signum() * (self.deadband_push + self.gain * beyond))
                .clamp(-self.max_force, self.max_force),
        };
        self.push += (wanted - self.push) * (dt_s / self.lag_s).min(1.0);
        let mut input = HandInput {
            gripping: true,
            ..HandInput::default()
        };
        if let Some(force) = input.force.get_mut(self.axis) {
            *force = self.push + self.tremor * self.rng.normal();
        }
        input
    }
}

#[cfg(test)]
mod tests {
    use super::Trainee;

    /// With a grip the push is `grip·(x_w − x)`: nothing inside the tolerance but the pull
    /// back to the centre, `reach + reach_gain·(|e| − tolerance)` wanted beyond it, capped
    /// at the handle's range and at the largest push.
    #[test]
    fn a_grip_pushes_towards_the_deflection_it_wants() {
        let mut trainee = Trainee::new(2, 0.0, 20.0, 1);
        (
            trainee.delay_s,
            trainee.tremor,
            trainee.lag_s,
            trainee.tolerance,
        ) = (0.0, 0.0, 1e-3, 1.0);
        trainee.grip = Some(super::Grip {
            stiffness: 4000.0,
            reach: 0.003,
            reach_gain: 0.001,
            range: 0.005,
        });
        let push = |t: &mut Trainee, e: f64, x: f64| {
            let mut f = 0.0;
            for i in 0..200 {
                f = t.step(f64::from(i) * 1e-3, e, x, 1e-3).force[2];
            }
            f
        };
        assert!((push(&mut trainee, 0.5, 0.001) + 4.0).abs() < 1e-6);
        assert!((push(&mut trainee, -2.0, -0.001) - 4000.0 * (-0.004 + 0.001)).abs() < 1e-6);
        assert!((push(&mut trainee, 10.0, 0.0) - 20.0).abs() < 1e-9);
    }

    /// On a ramp error `e = a·t` the push lags `gain·e` by `lag_s`; a lead of the same time
    /// cancels it (McRuer: the operator's lead meets the lag), without one it stays.
    #[test]
    fn a_lead_equal_to_the_lag_cancels_it_on_a_ramp() {
        let (a, dt) = (2.0, 1e-3);
        for (lead, expected_lag) in [(0.0, 0.12), (0.12, 0.0)] {
            let mut trainee = Trainee::new(0, 1.0, 1e9, 1);
            trainee.delay_s = 0.0;
            trainee.tremor = 0.0;
            trainee.lead_s = lead;
            let mut push = 0.0;
            let mut t = 0.0;
            for _ in 0..3000 {
                t += dt;
                push = trainee.step(t, a * t, 0.0, dt).force[0];
            }
            let lag = (a * t - push) / a;
            assert!((lag - expected_lag).abs() < 5e-3, "lead {lead}: lag {lag}");
        }
    }
}
