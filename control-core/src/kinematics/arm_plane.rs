//! The arm-plane problem that the excavator and the feller-buncher share: boom, stick and a
//! last link in the vertical plane of the swing, solved in closed form (thesis 2.3, 2.6, 2.25).
//!
//! ```text
//!            stick end (O3)
//!        a2 /  \ a3          θ2: boom from the swing plane's horizontal X1
//!          /    \            θ3: stick relative to the boom (elbow up: θ3 < 0)
//!  O1 ----●      ● tool      θ2+θ3+θ4: the last link's angle from X1
//!   a1   joint 2
//! ```

use super::error::KinematicsError;
use super::solutions::{JointLimit, Solutions};
use std::f64::consts::{PI, TAU};

/// Reach tolerance, m: a wrist this far outside the annulus is clamped onto it (FK then
/// misses by at most this much); farther is unreachable.
const REACH_TOLERANCE_M: f64 = 1e-10;

/// Which elbows a joint's limits leave possible: up (θ3 ≤ 0), down (θ3 ≥ 0) or both.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Elbows {
    /// Both.
    Both,
    /// Elbow up only.
    Up,
    /// Elbow down only.
    Down,
}

impl Elbows {
    /// The elbows whose θ3 (up in [−π, 0], down in [0, π], any turn of them) can lie
    /// within the stick's `limit` (its slack included).
    pub(crate) fn within(limit: &JointLimit) -> Self {
        if limit.continuous || limit.max_rad - limit.min_rad >= TAU {
            return Self::Both;
        }
        let slack = 1e-9;
        let reaches = |lo: f64, hi: f64| {
            (-2..=2).any(|turns| {
                let shift = f64::from(turns) * TAU;
                limit.min_rad - slack <= hi + shift && limit.max_rad + slack >= lo + shift
            })
        };
        match (reaches(-PI, 0.0), reaches(0.0, PI)) {
            (true, false) => Self::Up,
            (false, true) => Self::Down,
            _ => Self::Both,
        }
    }

    /// The selected solutions of the candidates `build` makes for these elbows (all of them
    /// with `ignore_limits`): within the limits, only the elbows allowed (`self`) are built;
    /// if none of theirs is within the limits, the whole set (`Elbows::Both`) says why, as
    /// it always has (its least violating candidate may be of an elbow left out).
    pub(crate) fn select<const N: usize, const M: usize>(
        self,
        (limits, seed_rad, ignore_limits): (&[JointLimit; N], &[f64; N], bool),
        build: impl Fn(Self) -> Result<Solutions<N, M>, KinematicsError>,
    ) -> Result<Solutions<N, M>, KinematicsError> {
        if !ignore_limits && self != Self::Both {
            let within = build(self).and_then(|s| s.select(limits, seed_rad, false));
            if within.is_ok() {
                return within;
            }
        }
        build(Self::Both)?.select(limits, seed_rad, ignore_limits)
    }

    /// Whether the elbow up (`true`) or down is among them.
    pub(crate) fn has(self, up: bool) -> bool {
        match self {
            Self::Both => true,
            Self::Up => up,
            Self::Down => !up,
        }
    }
}

/// The planar chain behind joint 1: boom foot offset a1, boom a2, stick a3, m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmPlane {
    /// Boom foot distance from the swing axis along X1, m.
    pub a1_m: f64,
    /// Boom length (joint 2 to joint 3), m.
    pub a2_m: f64,
    /// Stick length (joint 3 to the stick end O3), m.
    pub a3_m: f64,
}

impl ArmPlane {
    /// Both elbow solutions `[θ2, θ3, θ4]` that put the tool point at `(radial_m, height_m)`
    /// in the arm plane (radial from the swing axis along X1, height along Y1 = Z0) with the
    /// last link at `link_angle_rad` = θ2+θ3+θ4. The tool point is `(dx, dy)` from the stick
    /// end in the last link's frame (2.5); the elbow-up solution (θ3 ≤ 0, the thesis's
    /// θ3 = −(π−α)) comes first.
    ///
    /// With c = cos θ3 = (l² − a2² − a3²)/(2·a2·a3), sin θ3 = ∓√((1−c)(1+c)) is computed from
    /// the factored differences of squares, and θ2 = atan2(z, x) − atan2(a3·s3, a2 + a3·c3),
    /// which is (2.3)'s β + γ written with atan2 for every quadrant ([`Triangle::elbow`]).
    pub fn solve(
        &self,
        radial_m: f64,
        height_m: f64,
        link_angle_rad: f64,
        tool_offset_m: [f64; 2],
    ) -> Result<[[f64; 3]; 2], KinematicsError> {
        let triangle = self.triangle(
            radial_m,
            height_m,
            (link_angle_rad, crate::trig::sin_cos(link_angle_rad)),
            tool_offset_m,
        )?;
        Ok([triangle.elbow(true), triangle.elbow(false)])
    }

    /// The triangle boom–stick–foot of [`Self::solve`], with the last link's angle given
    /// with its `(sin, cos)`, which the callers often know without trigonometry; each elbow's
    /// angles are then [`Triangle::elbow`], built only for the elbows wanted.
    pub(crate) fn triangle(
        &self,
        radial_m: f64,
        height_m: f64,
        (link_angle_rad, (s, c)): (f64, (f64, f64)),
        tool_offset_m: [f64; 2],
    ) -> Result<Triangle, KinematicsError> {
        let [dx, dy] = tool_offset_m;
        // Stick end O3 relative to joint 2.
        let x = radial_m - (dx * c - dy * s) - self.a1_m;
        let z = height_m - (dx * s + dy * c);
        let l = (x * x + z * z).sqrt();
        let (a2, a3) = (self.a2_m, self.a3_m);
        let (near, far) = ((a2 - a3).abs(), a2 + a3);
        if !(l >= near - REACH_TOLERANCE_M && l <= far + REACH_TOLERANCE_M) {
            return Err(KinematicsError::Unreachable {
                quantity: "distance from the boom foot to the stick end",
                value_m: l,
                min_m: near,
                max_m: far,
            });
        }
        if l == 0.0 {
            return Err(KinematicsError::Ambiguous {
                reason: "the stick end is on the boom foot, the boom angle is free",
            });
        }
        let denominator = 2.0 * a2 * a3;
        let cos3 = ((l * l - a2 * a2 - a3 * a3) / denominator).clamp(-1.0, 1.0);
        let product = ((far - l) * (far + l)).max(0.0) * ((l - near) * (l + near)).max(0.0);
        let sin3 = product.sqrt() / denominator;
        Ok(Triangle {
            stick_end_m: (x, z),
            stick_from_boom: (a2 + a3 * cos3, a3 * sin3),
            stick_rad: sin3.atan2(cos3),
            link_angle_rad,
        })
    }
}

/// The arm plane's triangle for one tool point ([`ArmPlane::triangle`]): what both elbows
/// share.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Triangle {
    /// The stick end O3 from joint 2, (x, z), m.
    stick_end_m: (f64, f64),
    /// `(a2 + a3·cos|θ3|, a3·sin|θ3|)`: the stick end in the boom's direction and across it.
    stick_from_boom: (f64, f64),
    /// |θ3|, rad.
    stick_rad: f64,
    /// θ2+θ3+θ4, rad.
    link_angle_rad: f64,
}

impl Triangle {
    /// One elbow's `[θ2, θ3, θ4]`, up (θ3 ≤ 0) or down: θ2 = atan2(z, x) ± atan2(B, A) with
    /// `(A, B)` = [`Self::stick_from_boom`], taken as one atan2 of the product of the two
    /// directions, `(x + iz)·(A ± iB)` (angles add as unit complex numbers multiply), so in
    /// (−π, π]; θ4 = (θ2+θ3+θ4) − θ2 − θ3.
    pub(crate) fn elbow(&self, up: bool) -> [f64; 3] {
        let (x, z) = self.stick_end_m;
        let (along, across) = self.stick_from_boom;
        let (across, theta3) = if up {
            (across, -self.stick_rad)
        } else {
            (-across, self.stick_rad)
        };
        let theta2 = (z * along + x * across).atan2(x * along - z * across);
        [theta2, theta3, self.link_angle_rad - theta2 - theta3]
    }

    /// [`Self::elbow`] of each of `elbows` to `take`, the elbow up first.
    pub(crate) fn each_elbow(&self, elbows: Elbows, mut take: impl FnMut([f64; 3])) {
        for up in [true, false] {
            if elbows.has(up) {
                take(self.elbow(up));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stick_s_limits_say_which_elbows_it_can_take() {
        let limit = |min_deg: f64, max_deg: f64| JointLimit {
            min_rad: min_deg.to_radians(),
            max_rad: max_deg.to_radians(),
            continuous: false,
        };
        assert_eq!(Elbows::within(&limit(-155.0, -30.0)), Elbows::Up);
        assert_eq!(Elbows::within(&limit(30.0, 150.0)), Elbows::Down);
        assert_eq!(Elbows::within(&limit(-30.0, 30.0)), Elbows::Both);
        // A turn away: 200° to 330° is −160° to −30°.
        assert_eq!(Elbows::within(&limit(200.0, 330.0)), Elbows::Up);
        assert_eq!(Elbows::within(&limit(-180.0, 180.0)), Elbows::Both);
        let free = JointLimit {
            continuous: true,
            ..limit(-155.0, -30.0)
        };
        assert_eq!(Elbows::within(&free), Elbows::Both);
        assert!(Elbows::Up.has(true) && !Elbows::Up.has(false) && Elbows::Both.has(false));
    }

    #[test]
    fn both_elbows_reach_the_point() {
        let arm = ArmPlane {
            a1_m: 0.3,
            a2_m: 5.0,
            a3_m: 2.5,
        };
        let (r, z, phi, offset) = (4.0, 1.0, -0.7, [1.4, 0.2]);
        for [t2, t3, t4] in arm.solve(r, z, phi, offset).unwrap() {
            let (t23, t234) = (t2 + t3, t2 + t3 + t4);
            let x = arm.a1_m + arm.a2_m * t2.cos() + arm.a3_m * t23.cos() + offset[0] * t234.cos()
                - offset[1] * t234.sin();
            let y = arm.a2_m * t2.sin()
                + arm.a3_m * t23.sin()
                + offset[0] * t234.sin()
                + offset[1] * t234.cos();
            assert!((x - r).abs() < 1e-12 && (y - z).abs() < 1e-12);
            assert!((t234 - phi).abs() < 1e-12);
        }
    }

    #[test]
    fn every_quadrant_is_reached_with_the_boom_in_one_turn() {
        // The stick end all around the boom foot, behind and above it too, where
        // atan2(z, x) + atan2(B, A) passes π: the product's one atan2 keeps θ2 in (−π, π].
        let arm = ArmPlane {
            a1_m: 0.3,
            a2_m: 5.0,
            a3_m: 2.5,
        };
        let (phi, offset) = (0.4, [0.0, 0.0]);
        for k in 0..72 {
            let bearing = f64::from(k) * 5f64.to_radians();
            for reach in [2.6, 4.0, 7.4] {
                let (r, z) = (arm.a1_m + reach * bearing.cos(), reach * bearing.sin());
                for [t2, t3, t4] in arm.solve(r, z, phi, offset).unwrap() {
                    assert!(t2 > -PI && t2 <= PI, "θ2 {t2} at bearing {bearing}");
                    let x = arm.a1_m + arm.a2_m * t2.cos() + arm.a3_m * (t2 + t3).cos();
                    let y = arm.a2_m * t2.sin() + arm.a3_m * (t2 + t3).sin();
                    assert!(
                        (x - r).abs() < 1e-12 && (y - z).abs() < 1e-12,
                        "at {bearing}"
                    );
                    assert!(((t2 + t3 + t4) - phi).abs() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn out_of_reach_is_reported_with_numbers() {
        let arm = ArmPlane {
            a1_m: 0.0,
            a2_m: 2.0,
            a3_m: 1.0,
        };
        let error = arm.solve(3.5, 0.0, 0.0, [0.0, 0.0]).unwrap_err();
        assert_eq!(
            error,
            KinematicsError::Unreachable {
                quantity: "distance from the boom foot to the stick end",
                value_m: 3.5,
                min_m: 1.0,
                max_m: 3.0
            }
        );
        assert!(
            arm.solve(0.5, 0.0, 0.0, [0.0, 0.0]).is_err(),
            "inside the inner radius"
        );
        assert!(arm.solve(f64::NAN, 0.0, 0.0, [0.0, 0.0]).is_err());
    }

    #[test]
    fn full_stretch_has_one_elbow() {
        let arm = ArmPlane {
            a1_m: 0.0,
            a2_m: 2.0,
            a3_m: 1.0,
        };
        let [up, down] = arm.solve(3.0, 0.0, 0.0, [0.0, 0.0]).unwrap();
        assert!(up.iter().zip(&down).all(|(a, b)| (a - b).abs() < 1e-7));
    }
}
