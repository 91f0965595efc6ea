//! The target's motion, one tick: the handle's command shaped (rate or position, the
//! deadband), ramped, integrated into a target that the closed-form IK reaches or that slides
//! along the workspace boundary, slowed as a whole by the joint-rate limits and braked into
//! the joint limits by the soft stops; and, with `hold_at_contact`, the lead into a contact
//! bounded ([`CONTACT_LEAD_M`]).

#![allow(
    clippy::needless_range_loop,
    reason = "task coordinates, rates, commands and drives are indexed together"
)]

use super::{ControlMode, Controller, Flags, Inputs, TaskSpace};
use crate::kinematics::{OperatorJacobian, wrapped_difference};

/// How far, in rate control, the target may lead the tool into a contact along a
/// translation (r, r·θ, z), m: the servo holds the force that this lead gives, so after the
/// handle returns to its deadband the force rises by no more than the environment's
/// stiffness times it (about 6 kN on a 1.3 MN/m rock) — not to the relief, as a target that
/// ran on at the commanded rate while the tool stalled would make it.
pub const CONTACT_LEAD_M: f64 = 0.005;
/// The same along an angle (bucket, pitch, roll), rad.
pub const CONTACT_LEAD_RAD: f64 = 0.005;
/// A coordinate is in contact when its estimated force exceeds this share of its saturation
/// (tables 6.8 / 6.10: 5 kN on the excavator, 3 kN on the feller-buncher) — above the dynamic
/// model's free-motion error (≤ 1.5 kN RMS).
const CONTACT_SHARE: f64 = 0.1;
/// Task offset at full deflection in position mode, as seconds of the full-scale rate.
const POSITION_SPAN_S: f64 = 1.0;
/// Soft stops: a joint set-point at its full rate brakes to rest at its limit over this
/// long (its deceleration is `q̇_max` over it), s.
pub const SOFT_STOP_S: f64 = 2.0;
/// Within this of its limit a joint set-point has arrived and the soft stop lets go (0.2°),
/// rad.
pub const SOFT_STOP_ARRIVED_RAD: f64 = 0.0035;

/// `sgn x·(|x| − d)/(range − d)` beyond the deadband d, clamped to ±1.
fn shaped(x: f64, deadband: f64, range: f64) -> f64 {
    (((x.abs() - deadband).max(0.0)) / (range - deadband)).min(1.0) * x.signum()
}

impl<const N: usize, T: TaskSpace<N>, A: OperatorJacobian<N>> Controller<N, T, A> {
    /// Rate (or position) command → ramped task rate → proposed target → IK, sliding along
    /// the workspace boundary and slowed by the joint-rate limits.
    pub(super) fn move_target(&mut self, inputs: &Inputs<N>, dt_s: f64, flags: &mut Flags) {
        let mut commanded = [0.0; N];
        let mut desired_target = self.target;
        for k in 0..N {
            let Some(drive) = self.drives[k] else {
                continue;
            };
            let a = drive.joystick_axis;
            let x = inputs.joystick.pose[a];
            let s = shaped(x, self.gains[a].deadband, self.ranges[a]);
            match self.config.mode {
                ControlMode::Rate => {
                    commanded[k] = if inputs.enabled {
                        drive.full_scale_rate * s
                    } else {
                        0.0
                    }
                }
                ControlMode::Position => {
                    if inputs.enabled {
                        desired_target[k] =
                            self.reference[k] + drive.full_scale_rate * POSITION_SPAN_S * s;
                    }
                    let error = self.difference(k, desired_target[k], self.target[k]);
                    let limit = drive.full_scale_rate.abs();
                    commanded[k] = (error / dt_s).clamp(-limit, limit);
                }
            }
        }
        flags.halted = !inputs.enabled;
        // Ramp each rate towards its command (smooth start and smooth halt).
        for k in 0..N {
            let Some(drive) = self.drives[k] else {
                continue;
            };
            let step = drive.full_scale_rate.abs() * dt_s / self.config.ramp_s;
            self.rate[k] += (commanded[k] - self.rate[k]).clamp(-step, step);
        }
        let mut proposed = self.target;
        for k in 0..N {
            proposed[k] += self.rate[k] * dt_s;
        }
        let Some((target, joints)) = self.reach(&proposed, &commanded, dt_s, flags) else {
            self.rate = [0.0; N];
            return;
        };
        // Joint-rate limits and soft stops: slow the whole task step so every joint stays
        // within its rate and can still stop at its limit.
        let ratio = (0..N)
            .map(|j| {
                let step = joints[j] - self.setpoints[j];
                step.abs() / self.allowed_step(j, step, dt_s).max(f64::MIN_POSITIVE)
            })
            .fold(0.0, f64::max);
        if ratio > 1.0 {
            flags.rate_limited = true;
            let mut slowed = self.target;
            for k in 0..N {
                slowed[k] += self.difference(k, target[k], self.target[k]) / ratio;
                self.rate[k] /= ratio;
            }
            if let Ok(q) = self.task.joints_for(&slowed, &self.setpoints) {
                let fits = (0..N).all(|j| {
                    let step = q[j] - self.setpoints[j];
                    step.abs() <= self.allowed_step(j, step, dt_s) * 1.000_001
                });
                if fits {
                    self.target = slowed;
                    self.setpoints = q;
                }
            }
            return;
        }
        self.target = target;
        self.setpoints = joints;
    }

    /// The largest step joint j's set-point may take this tick in the direction of `step`:
    /// its rate limit, and near a limit the soft stop's `(√(2·a·d) + a·dt)·dt`, d the
    /// distance left to the limit and `a = q̇_max/`[`SOFT_STOP_S`] the deceleration that
    /// stops it there (the set-point brakes before the stop instead of halting on it while
    /// the arm, behind it, runs on; `a·dt` lets it close the last of the distance). Within
    /// [`SOFT_STOP_ARRIVED_RAD`] it has arrived and only the rate limit applies, so that a
    /// push going on along the limit (a full bucket curled in and lifted) is not held back.
    fn allowed_step(&self, j: usize, step: f64, dt_s: f64) -> f64 {
        let rate = self.max_rates[j] * dt_s;
        let limit = self.task.joint_limits()[j];
        if limit.continuous || step == 0.0 {
            return rate;
        }
        let left = if step > 0.0 {
            limit.max_rad - self.setpoints[j]
        } else {
            self.setpoints[j] - limit.min_rad
        };
        if left <= SOFT_STOP_ARRIVED_RAD {
            // Arrived: the workspace's own limits hold it there, and the other coordinates
            // go on (sliding along the limit) at their own rates.
            return rate;
        }
        let deceleration = self.max_rates[j] / SOFT_STOP_S;
        rate.min(((2.0 * deceleration * left.max(0.0)).sqrt() + deceleration * dt_s) * dt_s)
    }

    /// Rate control's anti-windup in contact: along each operator coordinate k in contact,
    /// the lead `Δx = J(q)·(q_set − q)` beyond [`CONTACT_LEAD_M`] / [`CONTACT_LEAD_RAD`] is
    /// taken back, either way (`Δq = −J⁻¹·excess`, slowed to the joint-rate limits), and the
    /// target follows the set-points. A coordinate is in contact while its estimated force
    /// exceeds [`CONTACT_SHARE`] of its saturation, and after that until the tool has backed
    /// off the point where it last did by the allowed lead: a pull-back eases the force off
    /// the surface at the lead's pace instead of throwing the tool off it at the commanded
    /// rate as soon as the estimate dips under the share. Free coordinates keep their lead.
    /// `actual` is the tool's task coordinates at `joints_rad`. `true` if it held the target.
    pub(super) fn hold_at_contact(
        &mut self,
        joints_rad: &[f64; N],
        actual: Option<[f64; N]>,
        dt_s: f64,
    ) -> bool {
        let Some(force) = self.last_force.as_ref() else {
            return false;
        };
        let saturation = self.estimator.saturation();
        let jacobian = self.estimator.operator_jacobian(joints_rad);
        let lead_q = nalgebra::SVector::<f64, N>::from_fn(|j, _| {
            wrapped_difference(self.setpoints[j], joints_rad[j])
        });
        let lead = jacobian * lead_q;
        let mut excess = nalgebra::SVector::<f64, N>::zeros();
        for k in 0..N {
            if self.drives[k].is_none() {
                continue;
            }
            let allowed = if k < 3 {
                CONTACT_LEAD_M
            } else {
                CONTACT_LEAD_RAD
            };
            let here = actual.map(|a| a[k]);
            let touching = if force.force[k].abs() > CONTACT_SHARE * saturation[k] {
                self.touched_at[k] = here;
                true
            } else {
                // Still in contact until the tool has backed off where it last touched by
                // the allowed lead.
                let near = matches!(
                    (self.touched_at[k], here),
                    (Some(at), Some(now)) if self.difference(k, now, at).abs() < allowed
                );
                if !near {
                    self.touched_at[k] = None;
                }
                near
            };
            if touching && lead[k].abs() > allowed {
                excess[k] = lead[k] - allowed * lead[k].signum();
            }
        }
        if excess.iter().all(|e| *e == 0.0) {
            return false;
        }
        let Some(inverse) = jacobian.try_inverse() else {
            return false;
        };
        let back = inverse * (-excess);
        let ratio = (0..N)
            .map(|j| back[j].abs() / (self.max_rates[j] * dt_s).max(f64::MIN_POSITIVE))
            .fold(1.0, f64::max);
        let setpoints: [f64; N] = std::array::from_fn(|j| self.setpoints[j] + back[j] / ratio);
        let Ok(target) = self.task.task_of(&setpoints) else {
            return false;
        };
        self.setpoints = setpoints;
        self.target = target;
        true
    }

    /// The proposed target if IK reaches it. Otherwise: the farthest point towards it
    /// (bisection), then sliding: a coordinate the operator pushes whose own step leaves the
    /// workspace is *blocked* (its rate stops); every other remaining step is taken where it
    /// stays reachable, or kept by pulling the blocked coordinates back (bisection, at most
    /// two ticks of their full-scale rate) — which slides the target along a curved boundary.
    fn reach(
        &mut self,
        proposed: &[f64; N],
        commanded: &[f64; N],
        dt_s: f64,
        flags: &mut Flags,
    ) -> Option<([f64; N], [f64; N])> {
        if let Ok(q) = self.task.joints_for(proposed, &self.setpoints) {
            return Some((*proposed, q));
        }
        flags.at_boundary = true;
        let from = self.target;
        let step: [f64; N] = std::array::from_fn(|k| self.difference(k, proposed[k], from[k]));
        let at = |alpha: f64| -> [f64; N] { std::array::from_fn(|k| from[k] + alpha * step[k]) };
        // The current target is reachable: the set-points are its joints.
        let (mut target, mut joints) = (from, self.setpoints);
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..8 {
            let mid = 0.5 * (lo + hi);
            match self.task.joints_for(&at(mid), &self.setpoints) {
                Ok(q) => (lo, target, joints) = (mid, at(mid), q),
                Err(_) => hi = mid,
            }
        }
        let remaining: [f64; N] = std::array::from_fn(|k| (1.0 - lo) * step[k]);
        // Each remaining step alone, where it stays reachable. A coordinate the operator pushes
        // (commanded ≠ 0) whose own step — or one tick of its command — leaves the workspace
        // is blocked.
        let mut blocked = [false; N];
        let mut moved = [false; N];
        for k in 0..N {
            let own = if remaining[k] != 0.0 {
                remaining[k]
            } else {
                commanded[k] * dt_s
            };
            if own == 0.0 {
                continue;
            }
            let mut alone = target;
            alone[k] += own;
            match self.task.joints_for(&alone, &joints) {
                Ok(q) if remaining[k] != 0.0 => (target, joints, moved[k]) = (alone, q, true),
                Ok(_) => {}
                Err(_) => blocked[k] = true,
            }
        }
        // Progress of a displacement along the command, each coordinate in units of its
        // full-scale rate: only moves with positive progress slide.
        let progress = |from: &[f64; N], to: &[f64; N]| -> f64 {
            (0..N)
                .filter_map(|m| {
                    self.drives[m].map(|d| (m, d.full_scale_rate.abs().max(f64::MIN_POSITIVE)))
                })
                .map(|(m, rate)| (to[m] - from[m]) * commanded[m] / (rate * rate))
                .sum()
        };
        for k in 0..N {
            if remaining[k] == 0.0 || moved[k] || !(0..N).any(|m| m != k && blocked[m]) {
                continue;
            }
            // Keep k's step by pulling the other blocked coordinates back from the boundary.
            let mut slid = target;
            slid[k] += remaining[k];
            let retreat = |beta: f64| -> [f64; N] {
                std::array::from_fn(|m| match (m != k && blocked[m], self.drives[m]) {
                    (true, Some(d)) => {
                        slid[m]
                            - beta * 2.0 * d.full_scale_rate.abs() * dt_s * commanded[m].signum()
                    }
                    _ => slid[m],
                })
            };
            let Ok(mut found) = self.task.joints_for(&retreat(1.0), &joints) else {
                continue;
            };
            let (mut lo, mut hi) = (0.0, 1.0);
            for _ in 0..8 {
                let mid = 0.5 * (lo + hi);
                match self.task.joints_for(&retreat(mid), &joints) {
                    Ok(q) => (hi, found) = (mid, q),
                    Err(_) => lo = mid,
                }
            }
            let candidate = retreat(hi);
            if progress(&target, &candidate) > 0.0 {
                (target, joints, moved[k]) = (candidate, found, true);
            }
        }
        for k in 0..N {
            if blocked[k] && !moved[k] {
                self.rate[k] = 0.0;
            }
        }
        Some((target, joints))
    }
}
