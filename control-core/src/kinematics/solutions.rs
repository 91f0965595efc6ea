//! Fixed-capacity sets of inverse-kinematics candidates, joint limits and the selector.

use super::error::KinematicsError;
use std::f64::consts::{PI, TAU};

/// At most this many candidates: two swing branches × two tilt branches × two elbows.
pub const MAX_SOLUTIONS: usize = 8;

/// Joint-space distance below which two candidates are the same solution, rad.
const SAME_SOLUTION_RAD: f64 = 1e-12;
/// Slack allowed at a joint limit, rad.
const LIMIT_SLACK_RAD: f64 = 1e-12;

/// Range of motion of one revolute joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimit {
    /// Lower limit, rad.
    pub min_rad: f64,
    /// Upper limit, rad.
    pub max_rad: f64,
    /// A joint that turns without end (a swing on a slewing ring); its limits are ignored
    /// and its angle is taken nearest to the seed.
    pub continuous: bool,
}

impl JointLimit {
    /// `angle + 2πk` nearest to `reference`; no `round` call in the common case of at most
    /// one turn apart.
    fn nearest_turn(angle_rad: f64, reference_rad: f64) -> f64 {
        let d = angle_rad - reference_rad;
        if d.abs() <= PI {
            angle_rad
        } else if d.abs() <= 3.0 * PI {
            angle_rad - TAU * d.signum()
        } else {
            angle_rad + TAU * (-d / TAU).round()
        }
    }

    fn within(&self, angle_rad: f64) -> bool {
        angle_rad >= self.min_rad - LIMIT_SLACK_RAD && angle_rad <= self.max_rad + LIMIT_SLACK_RAD
    }

    /// The representative of `angle_rad` (mod 2π) that lies within the limits, if any, else
    /// the one nearest to `reference_rad`; `true` when it is within the limits. A bounded
    /// joint spans at most one turn, so that representative is unique.
    fn place(&self, angle_rad: f64, reference_rad: f64) -> (f64, bool) {
        if self.continuous {
            return (Self::nearest_turn(angle_rad, reference_rad), true);
        }
        // Within two turns of the range a few additions decide; farther, one `fmod`.
        let offset = angle_rad - self.min_rad;
        if offset.abs() <= 2.0 * TAU {
            for turns in [0.0, -1.0, 1.0, -2.0, 2.0] {
                let candidate = angle_rad + turns * TAU;
                if self.within(candidate) {
                    return (candidate, true);
                }
            }
        } else {
            let low = self.min_rad + offset.rem_euclid(TAU);
            if self.within(low) {
                return (low, true);
            }
        }
        (Self::nearest_turn(angle_rad, reference_rad), false)
    }

    /// How far outside the limits `angle_rad` is, rad (0 inside).
    fn violation(&self, angle_rad: f64) -> f64 {
        if self.continuous {
            0.0
        } else {
            (self.min_rad - angle_rad)
                .max(angle_rad - self.max_rad)
                .max(0.0)
        }
    }
}

/// Up to `M` joint vectors of `N` joints, on the stack: each closed form holds as many as it
/// can give (two for the excavator, four for approach 1, [`MAX_SOLUTIONS`] for approach 2),
/// so that a result is cheap to move.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solutions<const N: usize, const M: usize = MAX_SOLUTIONS> {
    joints: [[f64; N]; M],
    len: usize,
}

impl<const N: usize, const M: usize> Default for Solutions<N, M> {
    fn default() -> Self {
        Self {
            joints: [[0.0; N]; M],
            len: 0,
        }
    }
}

impl<const N: usize, const M: usize> Solutions<N, M> {
    /// The candidates, selected first once [`Solutions::select`] has run.
    pub fn as_slice(&self) -> &[[f64; N]] {
        &self.joints[..self.len]
    }

    /// Number of candidates.
    pub fn len(&self) -> usize {
        self.len
    }

    /// `true` when there is none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The first (after selection: the selected) candidate.
    pub fn first(&self) -> Option<&[f64; N]> {
        self.as_slice().first()
    }

    /// Adds a candidate unless it duplicates one already held (or the set is full). Angles
    /// are compared as they are: the closed forms give equal solutions equal values, and the
    /// selector places equivalent angles on the same turn before it de-duplicates.
    pub(crate) fn push(&mut self, q_rad: [f64; N]) {
        let duplicate = self
            .as_slice()
            .iter()
            .any(|held| same_solution(held, &q_rad));
        if !duplicate && self.len < M {
            self.joints[self.len] = q_rad;
            self.len += 1;
        }
    }

    /// The selector: places every angle in its joint's range (continuous joints nearest to
    /// the seed), drops candidates outside the limits unless `ignore_limits`, and orders the
    /// rest by squared joint-space distance to `seed_rad`, nearest first.
    ///
    /// Fails with [`KinematicsError::JointLimits`] (numbers of the least-violating candidate)
    /// when limits remove every candidate.
    pub fn select(
        mut self,
        limits: &[JointLimit; N],
        seed_rad: &[f64; N],
        ignore_limits: bool,
    ) -> Result<Self, KinematicsError> {
        // Kept candidates are compacted to the front in place: the k-th is read before any
        // write reaches index k.
        let mut kept = 0;
        let mut least_violation: Option<(f64, KinematicsError)> = None;
        for k in 0..self.len {
            let mut q = self.joints[k];
            let mut inside = true;
            for i in 0..N {
                let (angle, ok) = limits[i].place(q[i], seed_rad[i]);
                q[i] = angle;
                inside &= ok;
            }
            if inside || ignore_limits {
                if !self.joints[..kept]
                    .iter()
                    .any(|held| same_solution(held, &q))
                {
                    self.joints[kept] = q;
                    kept += 1;
                }
                continue;
            }
            let total: f64 = (0..N).map(|i| limits[i].violation(q[i])).sum();
            if least_violation.is_none_or(|(best, _)| total < best) {
                let i = (0..N)
                    .find(|&i| limits[i].violation(q[i]) > 0.0)
                    .unwrap_or(0);
                let error = KinematicsError::JointLimits {
                    joint_index: i,
                    value_rad: q[i],
                    min_rad: limits[i].min_rad,
                    max_rad: limits[i].max_rad,
                };
                least_violation = Some((total, error));
            }
        }
        self.len = kept;
        if let (0, Some((_, error))) = (kept, least_violation) {
            return Err(error);
        }
        // Insertion sort by squared joint-space distance to the seed: at most eight entries,
        // no allocation, stable.
        let mut distance = [0.0; M];
        for (d, q) in distance.iter_mut().zip(&self.joints[..kept]) {
            *d = q.iter().zip(seed_rad).map(|(a, b)| (a - b) * (a - b)).sum();
        }
        for i in 1..kept {
            let mut j = i;
            while j > 0 && distance[j] < distance[j - 1] {
                self.joints.swap(j, j - 1);
                distance.swap(j, j - 1);
                j -= 1;
            }
        }
        Ok(self)
    }
}

/// Two candidates closer than [`SAME_SOLUTION_RAD`] in every joint are one solution.
fn same_solution<const N: usize>(a: &[f64; N], b: &[f64; N]) -> bool {
    a.iter()
        .zip(b)
        .all(|(x, y)| (x - y).abs() <= SAME_SOLUTION_RAD)
}

/// `a − b` wrapped to (−π, π].
pub fn wrapped_difference(a_rad: f64, b_rad: f64) -> f64 {
    let d = (a_rad - b_rad).rem_euclid(TAU);
    if d > PI { d - TAU } else { d }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FREE: JointLimit = JointLimit {
        min_rad: -PI,
        max_rad: PI,
        continuous: true,
    };

    #[test]
    fn continuous_joint_is_taken_nearest_the_seed() {
        let (angle, inside) = FREE.place(0.1, 2.0 * TAU);
        assert!(inside);
        assert!((angle - (0.1 + 2.0 * TAU)).abs() < 1e-12);
    }

    #[test]
    fn bounded_joint_is_wrapped_into_its_range() {
        let limit = JointLimit {
            min_rad: 0.5,
            max_rad: 4.0,
            continuous: false,
        };
        let (angle, inside) = limit.place(3.5 - TAU, 0.0);
        assert!(inside);
        assert!((angle - 3.5).abs() < 1e-12);
        let (_, inside) = limit.place(-1.0, 0.0);
        assert!(!inside);
        let (angle, inside) = limit.place(1.0 + 10.0 * TAU, 0.0);
        assert!(
            inside && (angle - 1.0).abs() < 1e-9,
            "many turns away: {angle}"
        );
        let (angle, inside) = limit.place(1.0 - 2.0 * TAU, 0.0);
        assert!(
            inside && (angle - 1.0).abs() < 1e-12,
            "two turns away: {angle}"
        );
    }

    #[test]
    fn selector_orders_by_distance_and_reports_the_least_violation() {
        let limits = [
            FREE,
            JointLimit {
                min_rad: -1.0,
                max_rad: 1.0,
                continuous: false,
            },
        ];
        let mut s = Solutions::<2>::default();
        s.push([0.0, 0.9]);
        s.push([0.0, -0.2]);
        s.push([0.0, 0.9]);
        assert_eq!(s.len(), 2, "duplicates are dropped");
        let selected = s.select(&limits, &[0.0, 0.0], false).unwrap();
        assert_eq!(selected.as_slice(), &[[0.0, -0.2], [0.0, 0.9]]);

        let mut s = Solutions::<2>::default();
        s.push([0.0, 1.5]);
        s.push([0.0, -2.5]);
        let error = s.select(&limits, &[0.0, 0.0], false).unwrap_err();
        assert_eq!(
            error,
            KinematicsError::JointLimits {
                joint_index: 1,
                value_rad: 1.5,
                min_rad: -1.0,
                max_rad: 1.0
            }
        );
        let all = s.select(&limits, &[0.0, 0.0], true).unwrap();
        assert_eq!(all.len(), 2);
    }
}
