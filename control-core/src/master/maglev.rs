//! The simulated maglev joystick (thesis 5.1): a free flotor (5.5) flown by six Lorentz
//! actuators, `[ᶠf; ᶠτ] = M·I` (5.1), under remote-centre-of-compliance control about the
//! handle (5.8–5.10), with per-coil current limits, ±5 mm / ±7° hard stops, sensor
//! resolution, and the operator's hand.

use super::{HandInput, Master, MasterCommand, MasterState};
use crate::analysis::HandModel;
use crate::machine::Joystick;
use nalgebra::{Matrix6, UnitQuaternion, Vector3, Vector6};

/// Longest integration substep of the flotor, s (its oscillating modes stay below about
/// 30 Hz; the damped ones set the substep, [`MaglevJoystick::substep_s`]).
const MAX_SUBSTEP_S: f64 = 1e-3;
/// Shortest substep, s: bounds the work of a tick under a damping far beyond the tables'.
const MIN_SUBSTEP_S: f64 = 1e-5;
/// Gravity in the stator frame (Z up), m/s².
const GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.806_65);

/// The current-to-wrench map of (5.1), `[ᶠf; ᶠτ] = M·I`, with its precomputed inverse.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CoilMap {
    /// M: N per A (rows f) and N·m per A (rows τ).
    pub wrench_per_current: Matrix6<f64>,
    /// M⁻¹ (5.11).
    pub current_per_wrench: Matrix6<f64>,
    /// Largest current of one coil, A.
    pub max_current_a: f64,
}

impl CoilMap {
    /// An assumed, well-conditioned map: three vertical coils at 120° on a 60 mm radius in
    /// the flotor's mid-plane and three tangential ones 20 mm above it, 4 N/A each, limited to
    /// ±3 A. `None` if singular.
    pub fn assumed() -> Option<Self> {
        let (radius_m, height_m, gain_n_per_a) = (0.06, 0.02, 4.0);
        let mut m = Matrix6::zeros();
        for k in 0..3 {
            let angle = (k as f64) * 2.0 * std::f64::consts::PI / 3.0;
            let (s, c) = crate::trig::sin_cos(angle);
            let coils = [
                (
                    k,
                    Vector3::new(radius_m * c, radius_m * s, 0.0),
                    Vector3::z() * gain_n_per_a,
                ),
                (
                    k + 3,
                    Vector3::new(radius_m * c, radius_m * s, height_m),
                    Vector3::new(-s, c, 0.0) * gain_n_per_a,
                ),
            ];
            for (column, position, force) in coils {
                m.fixed_view_mut::<3, 1>(0, column).copy_from(&force);
                m.fixed_view_mut::<3, 1>(3, column)
                    .copy_from(&position.cross(&force));
            }
        }
        let inverse = m.try_inverse()?;
        Some(Self {
            wrench_per_current: m,
            current_per_wrench: inverse,
            max_current_a: 3.0,
        })
    }
}

/// Physical data of the flotor and its sensors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaglevParams {
    /// Flotor mass, kg.
    pub mass_kg: f64,
    /// Principal inertias about the centre of gravity (flotor axes), kg·m².
    pub inertia_kg_m2: Vector3<f64>,
    /// Centre of gravity relative to the handle (the remote centre of compliance), flotor
    /// axes, m.
    pub gravity_centre_from_handle_m: Vector3<f64>,
    /// ± translation range, m; ± rotation range, rad (hard stops beyond).
    pub translation_range_m: f64,
    /// ± rotation range, rad.
    pub rotation_range_rad: f64,
    /// Sensor resolution: translation m, rotation rad (thesis: ~1 µm, 0.001°).
    pub resolution: (f64, f64),
    /// Coil map.
    pub coils: CoilMap,
}

impl MaglevParams {
    /// From the machine description's joystick, with the assumed coil map, a handle 30 mm
    /// above the centre of gravity, and the thesis's sensor resolution.
    pub fn from_description(joystick: &Joystick) -> Option<Self> {
        Some(Self {
            mass_kg: joystick.flotor_mass_kg,
            inertia_kg_m2: joystick.flotor_inertia_kg_m2,
            gravity_centre_from_handle_m: Vector3::new(0.0, 0.0, -0.03),
            translation_range_m: joystick.translation_range_m,
            rotation_range_rad: joystick.rotation_range_rad,
            resolution: (1e-6, 0.001f64.to_radians()),
            coils: CoilMap::assumed()?,
        })
    }
}

/// The flotor's state and its local controller.
#[derive(Clone, Debug, PartialEq)]
pub struct MaglevJoystick {
    params: MaglevParams,
    hand: HandModel,
    command: MasterCommand,
    /// Handle (RCC point) position in the stator frame, m.
    handle_m: Vector3<f64>,
    /// Handle velocity, m/s.
    velocity_m_per_s: Vector3<f64>,
    attitude: UnitQuaternion<f64>,
    /// The attitude's rotation vector (axis × angle), rad: the rotation part of the pose.
    rotation_rad: Vector3<f64>,
    /// Angular velocity in the stator frame, rad/s.
    omega_rad_per_s: Vector3<f64>,
    /// The last coil currents, A.
    currents_a: Vector6<f64>,
    /// `true` when a coil current was clipped in the last step.
    current_limited: bool,
}

/// The rotation vector (axis × angle) of a unit quaternion, from its vector part (5.6–5.7).
fn rotation_vector(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    q.scaled_axis()
}

impl MaglevJoystick {
    /// A centred, resting flotor under `command`, gripped by a hand with `hand`'s impedance.
    pub fn new(params: MaglevParams, hand: HandModel, command: MasterCommand) -> Self {
        Self {
            params,
            hand,
            command,
            handle_m: Vector3::zeros(),
            velocity_m_per_s: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            rotation_rad: Vector3::zeros(),
            omega_rad_per_s: Vector3::zeros(),
            currents_a: Vector6::zeros(),
            current_limited: false,
        }
    }

    /// The last coil currents, A.
    pub fn currents_a(&self) -> &Vector6<f64> {
        &self.currents_a
    }

    /// `true` when the last step clipped a coil current.
    pub fn current_limited(&self) -> bool {
        self.current_limited
    }

    /// Changes the hand's impedance.
    pub fn set_hand(&mut self, hand: HandModel) {
        self.hand = hand;
    }

    /// Advances by `dt_s` in equal substeps no longer than [`Self::substep_s`] with the
    /// hand's input held.
    pub fn step(&mut self, hand: &HandInput, dt_s: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let substeps = (dt_s / self.substep_s(hand)).ceil().max(1.0);
        let h = dt_s / substeps;
        for _ in 0..substeps as u64 {
            self.substep(hand, h);
        }
    }

    /// The longest substep under which every damped axis decays without changing sign
    /// under semi-implicit Euler, `h·B/m ≤ 1`: B the commanded damping plus the hand's, m
    /// the flotor's own mass or smallest principal inertia (the hand's adds to it, so this
    /// holds gripped or not); within [`MIN_SUBSTEP_S`, `MAX_SUBSTEP_S`]. The thesis's
    /// rotation damping (3–4 N·m·s/rad on 6·10⁻⁴ kg·m²) gives 0.15–0.2 ms.
    fn substep_s(&self, hand: &HandInput) -> f64 {
        let p = &self.params;
        let inertia = p.inertia_kg_m2.min();
        let (hand_b, hand_b_rotation) = if hand.gripping {
            (self.hand.damping_n_s_per_m, self.hand.damping_nm_s_per_rad)
        } else {
            (0.0, 0.0)
        };
        self.command
            .axes
            .iter()
            .enumerate()
            .map(|(k, law)| {
                let (m, b) = if k < 3 {
                    (p.mass_kg, law.damping.abs() + hand_b)
                } else {
                    (inertia, law.damping.abs() + hand_b_rotation)
                };
                if b > 0.0 { m / b } else { MAX_SUBSTEP_S }
            })
            .fold(MAX_SUBSTEP_S, f64::min)
            .max(MIN_SUBSTEP_S)
    }

    /// One substep: RCC control wrench at the handle from the commanded laws, plus gravity
    /// compensation; currents `I = M⁻¹[ᶠf; ᶠτ]` clipped per coil; the wrench the clipped
    /// currents make, the hand and gravity drive the rigid body (5.5); semi-implicit Euler;
    /// hard stops clamp the pose and stop motion into them.
    fn substep(&mut self, hand: &HandInput, h: f64) {
        let p = &self.params;
        let pose = self.true_pose();
        let velocity = self.true_velocity();
        // The commanded restoring wrench about the handle (5.9 in force units).
        let mut wrench = Vector6::zeros();
        for (k, law) in self.command.axes.iter().enumerate() {
            wrench[k] = law.force(pose[k], velocity[k]);
        }
        // Flotor axes → stator frame.
        let r = self.attitude.to_rotation_matrix().into_inner();
        let r_g = r * p.gravity_centre_from_handle_m; // handle → centre of gravity
        let f_handle = Vector3::new(wrench[0], wrench[1], wrench[2]) - p.mass_kg * GRAVITY;
        let tau_handle =
            Vector3::new(wrench[3], wrench[4], wrench[5]) + r_g.cross(&(p.mass_kg * GRAVITY));
        // Moved to the centre of gravity, expressed in flotor axes (5.10), then coils (5.11).
        let tau_g = tau_handle - r_g.cross(&f_handle);
        let mut flotor_wrench = Vector6::zeros();
        flotor_wrench
            .fixed_rows_mut::<3>(0)
            .copy_from(&(r.tr_mul(&f_handle)));
        flotor_wrench
            .fixed_rows_mut::<3>(3)
            .copy_from(&(r.tr_mul(&tau_g)));
        let demanded = p.coils.current_per_wrench * flotor_wrench;
        let limited = demanded.map(|i| i.clamp(-p.coils.max_current_a, p.coils.max_current_a));
        let current_limited = limited != demanded;
        // M·M⁻¹ = 1: the wrench is the demanded one unless a coil was clipped.
        let (force, torque_g) = if current_limited {
            let actual = p.coils.wrench_per_current * limited;
            (
                r * Vector3::new(actual[0], actual[1], actual[2]),
                r * Vector3::new(actual[3], actual[4], actual[5]),
            )
        } else {
            (f_handle, tau_g)
        };
        // The hand at the handle.
        let (mut hand_force, mut hand_torque) = (Vector3::zeros(), Vector3::zeros());
        let (mut added_mass, mut added_inertia) = (0.0, 0.0);
        if hand.gripping {
            let hm = &self.hand;
            for k in 0..3 {
                hand_force[k] = hand.force[k]
                    + hm.stiffness_n_per_m * (hand.intended_pose[k] - pose[k])
                    - hm.damping_n_s_per_m * velocity[k];
                hand_torque[k] = hand.force[k + 3]
                    + hm.stiffness_nm_per_rad * (hand.intended_pose[k + 3] - pose[k + 3])
                    - hm.damping_nm_s_per_rad * velocity[k + 3];
            }
            added_mass = hm.mass_kg;
            added_inertia = hm.inertia_kg_m2;
        }
        // Rigid body (5.5): rotation about the centre of gravity, translation of the handle.
        // The inertia in the stator frame is `R·(I_body + I_hand·1)·Rᵀ` (the hand's is
        // isotropic), so products with it and its inverse go through flotor axes.
        let principal = p.inertia_kg_m2.add_scalar(added_inertia);
        let total_torque = torque_g + hand_torque + (-r_g).cross(&hand_force);
        let omega_flotor = r.tr_mul(&self.omega_rad_per_s);
        let gyroscopic = self
            .omega_rad_per_s
            .cross(&(r * principal.component_mul(&omega_flotor)));
        let omega_dot = if principal.iter().all(|&i| i > 0.0) {
            r * r
                .tr_mul(&(total_torque - gyroscopic))
                .component_div(&principal)
        } else {
            Vector3::zeros()
        };
        let total_mass = p.mass_kg + added_mass;
        // The hand's own weight is carried by the operator's arm: gravity acts on the flotor.
        let accel_g = (force + hand_force + p.mass_kg * GRAVITY) / total_mass;
        self.current_limited = current_limited;
        self.currents_a = limited;
        // Rotate first, against the rotation stops; the handle then moves with the rotation
        // the flotor really makes: a_handle = a_G − ω̇ × r_G − ω × (ω × r_G).
        let omega_before = self.omega_rad_per_s;
        self.omega_rad_per_s += h * omega_dot;
        self.attitude = UnitQuaternion::from_scaled_axis(self.omega_rad_per_s * h) * self.attitude;
        self.rotation_stops();
        let omega_dot_actual = (self.omega_rad_per_s - omega_before) / h;
        let accel_handle =
            accel_g - omega_dot_actual.cross(&r_g) - omega_before.cross(&omega_before.cross(&r_g));
        self.velocity_m_per_s += h * accel_handle;
        self.handle_m += h * self.velocity_m_per_s;
        self.translation_stops();
    }

    /// ±translation range per axis: clamp the handle, stop motion further into the stop.
    fn translation_stops(&mut self) {
        let t = self.params.translation_range_m;
        for k in 0..3 {
            if self.handle_m[k].abs() > t {
                self.handle_m[k] = self.handle_m[k].clamp(-t, t);
                if self.velocity_m_per_s[k] * self.handle_m[k] > 0.0 {
                    self.velocity_m_per_s[k] = 0.0;
                }
            }
        }
    }

    /// ±rotation range per axis of the rotation vector: clamp it, stop turning further in;
    /// the rotation vector of the new attitude kept for the pose.
    fn rotation_stops(&mut self) {
        let a = self.params.rotation_range_rad;
        let mut rv = rotation_vector(&self.attitude);
        let mut clamped = false;
        for k in 0..3 {
            if rv[k].abs() > a {
                rv[k] = rv[k].clamp(-a, a);
                if self.omega_rad_per_s[k] * rv[k] > 0.0 {
                    self.omega_rad_per_s[k] = 0.0;
                }
                clamped = true;
            }
        }
        if clamped {
            self.attitude = UnitQuaternion::from_scaled_axis(rv);
        }
        self.rotation_rad = rv;
    }

    fn true_pose(&self) -> [f64; 6] {
        let rv = self.rotation_rad;
        [
            self.handle_m.x,
            self.handle_m.y,
            self.handle_m.z,
            rv.x,
            rv.y,
            rv.z,
        ]
    }

    fn true_velocity(&self) -> [f64; 6] {
        let (v, w) = (self.velocity_m_per_s, self.omega_rad_per_s);
        [v.x, v.y, v.z, w.x, w.y, w.z]
    }
}

impl Master for MaglevJoystick {
    /// The pose as the PSD sensors resolve it (quantised), and the velocity.
    fn state(&self) -> MasterState {
        let (step_m, step_rad) = self.params.resolution;
        let mut pose = self.true_pose();
        for (k, value) in pose.iter_mut().enumerate() {
            let step = if k < 3 { step_m } else { step_rad };
            *value = (*value / step).round() * step;
        }
        MasterState {
            pose,
            velocity: self.true_velocity(),
        }
    }

    fn command(&mut self, command: &MasterCommand) {
        self.command = *command;
    }
}
