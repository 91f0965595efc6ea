//! What is drawn besides the machine — the contact-force arrow, the commanded target's ghost,
//! the stiffness gauge — from a session's state: one decision for the renderer's snapshots
//! and Foxglove's `/scene`.

use nalgebra::{Point3, Vector3};

/// What to draw besides the machine.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overlays {
    /// The contact force at the tool in the world (base) frame, N: drawn as an arrow.
    pub force_n: Option<Vector3<f64>>,
    /// The commanded tool position in the base frame C0, m: drawn as a ghost marker.
    pub target_m: Option<Point3<f64>>,
    /// Joystick stiffness as a share of its range, 0 (K_min) … 1 (K_max): the gauge.
    pub stiffness: Option<f64>,
}

impl Overlays {
    /// The overlays of a session's state: the force estimate in operator coordinates
    /// (`r, θ, z, …`: the first three, N, turned into a Cartesian force at the tool with
    /// `F = F_r·r̂ + F_θ·θ̂ + F_z·ẑ` at the swing angle `joints_rad[0]`), the task target
    /// (`r, θ, z, …` → `(r cos θ, r sin θ, z)` in C0) and the joystick laws (the stiffest
    /// translation axis's share of its `K_min … K_max`).
    pub fn from_state(
        machine: &control_core::machine::Machine,
        joints_rad: &[f64],
        force: &[f64],
        target: &[f64],
        laws: Option<&[[f64; 3]; 6]>,
    ) -> Overlays {
        let swing = joints_rad.first().copied().unwrap_or(0.0);
        let (s, c) = swing.sin_cos();
        let force_n = (force.len() >= 3).then(|| {
            Vector3::new(c, s, 0.0) * force[0]
                + Vector3::new(-s, c, 0.0) * force[1]
                + Vector3::z() * force[2]
        });
        let target_m = (target.len() >= 3).then(|| {
            Point3::new(
                target[0] * target[1].cos(),
                target[0] * target[1].sin(),
                target[2],
            )
        });
        let stiffness = laws.map(|laws| {
            (0..3)
                .map(|a| {
                    let g = &machine.joystick.gains[a];
                    let span = (g.kp_max - g.kp_min).max(f64::MIN_POSITIVE);
                    ((laws[a][0] - g.kp_min) / span).clamp(0.0, 1.0)
                })
                .fold(0.0, f64::max)
        });
        Overlays {
            force_n: force_n.filter(|f| f.iter().all(|v| v.is_finite())),
            target_m: target_m.filter(|t| t.iter().all(|v| v.is_finite())),
            stiffness,
        }
    }
}

/// The force arrow as drawn: 1 m per 20 kN, from 0.5 to 4 m, for forces over 1 N; its shaft
/// [`ForceArrow::SHAFT_SHARE`] of the length, the head the rest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceArrow {
    /// Where the tool pushes, in the frame of [`Overlays::force_n`].
    pub direction: nalgebra::Unit<Vector3<f64>>,
    /// The force, N.
    pub magnitude_n: f64,
    /// The arrow's length, m.
    pub length_m: f64,
}

impl ForceArrow {
    /// The shaft's share of the length.
    pub const SHAFT_SHARE: f64 = 0.75;
    /// The shaft's radius, m.
    pub const SHAFT_RADIUS_M: f64 = 0.06;
    /// The head's radius at its base, m.
    pub const HEAD_RADIUS_M: f64 = 0.16;
    /// Linear RGBA.
    pub const COLOR: [f32; 4] = [0.9, 0.08, 0.05, 1.0];
}

/// The target's ghost: a sphere of this radius, m, with three axes of ±0.4 m.
pub const GHOST_RADIUS_M: f64 = 0.18;
/// The ghost's colour, linear RGBA.
pub const GHOST_COLOR: [f32; 4] = [0.1, 0.85, 0.95, 0.55];

impl Overlays {
    /// The force arrow, if there is a force over 1 N.
    pub fn force_arrow(&self) -> Option<ForceArrow> {
        let f = self.force_n?;
        let magnitude_n = f.norm();
        (magnitude_n > 1.0).then(|| ForceArrow {
            direction: nalgebra::Unit::new_normalize(f),
            magnitude_n,
            length_m: (magnitude_n / 20e3).clamp(0.5, 4.0),
        })
    }
}
