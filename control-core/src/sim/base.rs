//! The undercarriage on its tracks: a rigid body that can heave, pitch and roll on four
//! unilateral, stiff, damped supports at the corners of the track footprint, so the machine
//! rocks about its tipping lines, a track lifts when the load's moment exceeds the restoring
//! one, and it can fall over.
//!
//! Frames: the world W is C0 of the machine standing level at its nominal height (the ground
//! plane at `z = −h_b`). O is the point of the base on the ground below C0 (`(0, 0, −h_b)` in
//! C0); the base's pose is O's heave `z` and the rotation `R = W_from_C0` about O:
//! `p_W = (0, 0, z − h_b) + R·(p_C0 + h_b·Z0)`. Its velocity is `u = (ż, ω_x, ω_y)` in W;
//! the tracks' grip holds O's x, y and the yaw (workless constraints).
//!
//! Corner k at `r_k = (±L/2, ±W/2, 0)` from O penetrates the ground by
//! `δ_k = −z − (R·r_k)_z` and is pushed up by `F_k = max(0, k·δ_k + c·δ̇_k)` while δ_k > 0
//! (k and c a quarter of the file's footprint figures).

use crate::machine::Undercarriage;
use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};

/// Pose and velocity of the base.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaseState {
    /// Heave of O above its nominal height, m.
    pub heave_m: f64,
    /// `W_from_C0`.
    pub rotation: Rotation3<f64>,
    /// `(ż, ω_x, ω_y)`, m/s and rad/s in W.
    pub velocity: [f64; 3],
}

/// The base's tilt as a trainer reads it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BaseTilt {
    /// Rotation about X_W (positive lifts the +Y side), rad.
    pub roll_rad: f64,
    /// Rotation about Y_W (positive dips the front, +X, and lifts the rear), rad.
    pub pitch_rad: f64,
    /// Heave of O, m (negative: sunk into the ground).
    pub heave_m: f64,
    /// Height of the highest footprint corner above the ground, m (0 while all four bear).
    pub track_lift_m: f64,
}

/// What the supports do at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Support {
    /// Generalised force on `(z, ω_x, ω_y)`: the vertical sum and the moments about O in W.
    pub generalised: [f64; 3],
    /// Elastic energy in the four springs, J.
    pub elastic_j: f64,
    /// The dampers' share of `generalised` (their power `·u` is what they dissipate).
    pub damping_generalised: [f64; 3],
}

/// The undercarriage as the simulator moves it.
#[derive(Clone, Debug, PartialEq)]
pub struct Base {
    /// Its data.
    pub undercarriage: Undercarriage,
    /// The state.
    pub state: BaseState,
    corners_m: [Vector3<f64>; 4],
    corner_stiffness_n_per_m: f64,
    corner_damping_n_s_per_m: f64,
}

impl Base {
    /// Level at its nominal height, at rest.
    pub fn new(undercarriage: Undercarriage) -> Self {
        let (x, y) = (
            undercarriage.track_length_m / 2.0,
            (undercarriage.track_gauge_m + undercarriage.shoe_width_m) / 2.0,
        );
        Self {
            undercarriage,
            state: BaseState {
                heave_m: 0.0,
                rotation: Rotation3::identity(),
                velocity: [0.0; 3],
            },
            corners_m: [
                Vector3::new(x, y, 0.0),
                Vector3::new(x, -y, 0.0),
                Vector3::new(-x, y, 0.0),
                Vector3::new(-x, -y, 0.0),
            ],
            corner_stiffness_n_per_m: undercarriage.ground_stiffness_n_per_m / 4.0,
            corner_damping_n_s_per_m: undercarriage.ground_damping_n_s_per_m / 4.0,
        }
    }

    /// O in W, m.
    pub fn origin_w(&self) -> Vector3<f64> {
        Vector3::new(
            0.0,
            0.0,
            self.state.heave_m - self.undercarriage.base_height_m,
        )
    }

    /// A point given in C0 as a vector from O in W, m.
    pub fn from_origin_w(&self, p_c0: &Vector3<f64>) -> Vector3<f64> {
        self.state.rotation * (p_c0 + Vector3::new(0.0, 0.0, self.undercarriage.base_height_m))
    }

    /// A point given in C0, in W, m.
    pub fn to_world(&self, p_c0: &Vector3<f64>) -> Vector3<f64> {
        self.origin_w() + self.from_origin_w(p_c0)
    }

    /// ω in W, rad/s.
    pub fn omega_w(&self) -> Vector3<f64> {
        Vector3::new(self.state.velocity[1], self.state.velocity[2], 0.0)
    }

    /// Velocity in W of a point fixed to the base at `r_w` from O, m/s.
    pub fn point_velocity_w(&self, r_w: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, self.state.velocity[0]) + self.omega_w().cross(r_w)
    }

    /// The generalised force on `(z, ω_x, ω_y)` of a force `f_w` acting at `r_w` from O.
    pub fn generalised(r_w: &Vector3<f64>, f_w: &Vector3<f64>) -> [f64; 3] {
        let moment = r_w.cross(f_w);
        [f_w.z, moment.x, moment.y]
    }

    /// The footprint's corners seen from above (x, y in W from O), in order round it.
    pub fn footprint_w(&self) -> [Vector2<f64>; 4] {
        [0, 1, 3, 2].map(|i| (self.state.rotation * self.corners_m[i]).xy())
    }

    /// The four supports now.
    pub fn support(&self) -> Support {
        let mut out = Support::default();
        let (k, c) = (self.corner_stiffness_n_per_m, self.corner_damping_n_s_per_m);
        for corner in &self.corners_m {
            let r = self.state.rotation * corner;
            let penetration = -self.state.heave_m - r.z;
            if penetration <= 0.0 {
                continue;
            }
            let rate = -self.point_velocity_w(&r).z;
            let force = (k * penetration + c * rate).max(0.0);
            let g = Self::generalised(&r, &Vector3::new(0.0, 0.0, force));
            for (total, part) in out.generalised.iter_mut().zip(g) {
                *total += part;
            }
            out.elastic_j += 0.5 * k * penetration * penetration;
            let damping = Self::generalised(&r, &Vector3::new(0.0, 0.0, force - k * penetration));
            for (total, part) in out.damping_generalised.iter_mut().zip(damping) {
                *total += part;
            }
        }
        out
    }

    /// The tilt now.
    pub fn tilt(&self) -> BaseTilt {
        let (roll, pitch, _) = self.state.rotation.euler_angles();
        let lift = self
            .corners_m
            .iter()
            .map(|corner| self.state.heave_m + (self.state.rotation * corner).z)
            .fold(f64::NEG_INFINITY, f64::max)
            .max(0.0);
        BaseTilt {
            roll_rad: roll,
            pitch_rad: pitch,
            heave_m: self.state.heave_m,
            track_lift_m: lift,
        }
    }

    /// Advances the pose by `dt_s` at the velocity it has now (semi-implicit Euler: call
    /// after the velocity update); `R ← cay(ω·dt/2)·R`, the Cayley rotation
    /// `I + 2/(1 + |a|²)·([a]× + [a]×²)` (exactly orthogonal, the angle `2·atan|a|` differs
    /// from `|ω|·dt` by `|ω·dt|³/12`).
    pub fn advance(&mut self, dt_s: f64) {
        let a = self.omega_w() * (0.5 * dt_s);
        self.state.heave_m += self.state.velocity[0] * dt_s;
        if a != Vector3::zeros() {
            let skew = a.cross_matrix();
            let cayley =
                Matrix3::identity() + (skew + skew * skew) * (2.0 / (1.0 + a.norm_squared()));
            self.state.rotation =
                Rotation3::from_matrix_unchecked(cayley * self.state.rotation.matrix());
        }
    }

    /// Settles the base statically under a weight `weight_n` (N, downward) whose moment
    /// about O is `moment_nm` (W): with all four corners bearing,
    /// `z = −W/(4k)`, roll `= M_x/(4k·(W/2)²)`, pitch `= M_y/(4k·(L/2)²)` (small angles).
    /// If a corner would have to pull, the base stays level and the dynamics settle it.
    pub fn settle(&mut self, weight_n: f64, moment_nm: &Vector3<f64>) {
        let k = self.corner_stiffness_n_per_m;
        let (x, y) = (self.corners_m[0].x, self.corners_m[0].y);
        let heave = -weight_n / (4.0 * k);
        let roll = moment_nm.x / (4.0 * k * y * y);
        let pitch = moment_nm.y / (4.0 * k * x * x);
        let bears = self.corners_m.iter().all(|c| {
            // δ = −z − (ω × r)_z with ω = (roll, pitch, 0): (ω × r)_z = roll·r_y − pitch·r_x.
            -heave - (roll * c.y - pitch * c.x) > 0.0
        });
        if bears {
            self.state.heave_m = heave;
            self.state.rotation = Rotation3::new(Vector3::new(roll, pitch, 0.0));
        }
    }
}
