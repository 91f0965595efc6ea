//! Where the camera looks from: the presets (`side`, `top`, `operator`, `iso`) and the eye
//! and projection × view that frame the machine's bounds.

use super::{Geometry, VERTEX_BYTES, View};
use nalgebra::{Isometry3, Matrix4, Perspective3, Point3, Vector3};

/// Where the camera looks from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Camera {
    /// From the machine's left, level.
    Side,
    /// From above.
    Top,
    /// From the operator's seat in the cab, forward along the swing.
    Operator,
    /// From front-left, above.
    Iso,
}

impl Camera {
    /// Every preset with its name.
    pub const ALL: [(&'static str, Camera); 4] = [
        ("side", Camera::Side),
        ("top", Camera::Top),
        ("operator", Camera::Operator),
        ("iso", Camera::Iso),
    ];

    /// By name.
    pub fn from_name(name: &str) -> Option<Camera> {
        Self::ALL.iter().find(|(n, _)| *n == name).map(|(_, c)| *c)
    }
}

/// The machine's bounds (centre, radius) from the world vertices near it.
pub(super) fn bounds(world: &Geometry) -> (Point3<f64>, f64) {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for v in world.bytes.chunks(VERTEX_BYTES as usize) {
        let f = |k: usize| {
            f64::from(f32::from_le_bytes([
                v[4 * k],
                v[4 * k + 1],
                v[4 * k + 2],
                v[4 * k + 3],
            ]))
        };
        let p = Vector3::new(f(0), f(1), f(2));
        // The machine, not the ground plate around it.
        if p.x.abs() < 20.0 && p.y.abs() < 20.0 && p.z > 0.01 {
            lo = lo.inf(&p);
            hi = hi.sup(&p);
        }
    }
    if !lo.x.is_finite() {
        return (Point3::new(0.0, 0.0, 1.0), 5.0);
    }
    (
        Point3::from((lo + hi) / 2.0),
        ((hi - lo).norm() / 2.0).max(1.0),
    )
}

/// The camera's eye and projection × view (wgpu's clip depth 0…1), framing the machine's
/// bounds (the operator's seat follows the swing).
pub(super) fn camera(
    view: &View<'_>,
    posed: &hydrotwin_scene::Posed,
    world: &Geometry,
    aspect: f64,
) -> (Point3<f64>, Matrix4<f64>) {
    let (c, r) = bounds(world);
    let swing = view
        .model
        .joint_nodes
        .first()
        .map_or(Isometry3::identity(), |&n| posed.nodes[n]);
    let (eye, target, up, fov) = match view.camera {
        Camera::Side => (
            c + Vector3::new(0.0, 2.6 * r, 0.15 * r),
            c,
            Vector3::z(),
            0.75,
        ),
        Camera::Top => (
            c + Vector3::new(-0.001, 0.0, 2.9 * r),
            c,
            Vector3::x(),
            0.75,
        ),
        Camera::Iso => (
            c + Vector3::new(1.7 * r, 1.7 * r, 1.25 * r),
            c,
            Vector3::z(),
            0.75,
        ),
        Camera::Operator => (
            swing * Point3::new(0.2, 0.6, 0.45),
            swing * Point3::new(6.0, 0.0, -0.8),
            Vector3::z(),
            1.1,
        ),
    };
    let distance = (eye - target).norm();
    let near = (distance - 3.0 * r).max(0.05);
    let far = distance + 40.0;
    let projection = Perspective3::new(aspect, fov, near, far).to_homogeneous();
    // OpenGL clip z −1…1 → 0…1.
    #[rustfmt::skip]
    let depth = Matrix4::new(
        1.0, 0.0, 0.0, 0.0,
        0.0, 1.0, 0.0, 0.0,
        0.0, 0.0, 0.5, 0.5,
        0.0, 0.0, 0.0, 1.0,
    );
    let look = Isometry3::look_at_rh(&eye, &target, &up).to_homogeneous();
    (eye, depth * projection * look)
}
