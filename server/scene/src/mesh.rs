//! Triangle meshes built from simple solids: hexahedra (boxes, tapered beams), capped
//! cylinders, cones, spheres and extruded outlines, with flat normals on flat faces and
//! smooth ones on round faces. Metres; `f32` as GPUs and glTF take them.

use nalgebra::{Point3, Vector3};

/// An indexed triangle list, counter-clockwise seen from outside.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions, m.
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals.
    pub normals: Vec<[f32; 3]>,
    /// Three per triangle.
    pub indices: Vec<u32>,
}

fn f32x3(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// Any unit vector perpendicular to `v`.
fn perpendicular(v: &Vector3<f64>) -> Vector3<f64> {
    let other = if v.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    v.cross(&other).normalize()
}

impl Mesh {
    fn vertex(&mut self, p: &Point3<f64>, n: &Vector3<f64>) -> u32 {
        let i = self.positions.len() as u32;
        self.positions.push(f32x3(&p.coords));
        self.normals.push(f32x3(n));
        i
    }

    /// A flat polygon (convex, counter-clockwise seen from outside), fanned.
    fn polygon(&mut self, corners: &[Point3<f64>]) {
        if corners.len() < 3 {
            return;
        }
        let normal = (corners[1] - corners[0]).cross(&(corners[2] - corners[0]));
        let normal = if normal.norm() > 0.0 {
            normal.normalize()
        } else {
            Vector3::z()
        };
        let first = self.positions.len() as u32;
        for c in corners {
            self.vertex(c, &normal);
        }
        for k in 1..corners.len() as u32 - 1 {
            self.indices.extend([first, first + k, first + k + 1]);
        }
    }

    /// Appends `other`.
    pub fn append(&mut self, other: &Mesh) {
        let offset = self.positions.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.normals.extend_from_slice(&other.normals);
        self.indices
            .extend(other.indices.iter().map(|i| i + offset));
    }

    /// A hexahedron from its corners: the face `c[0..4]` and the opposite face `c[4..8]`,
    /// `c[i + 4]` across from `c[i]`, the first face counter-clockwise seen from outside it.
    pub fn hexahedron(corners: [Point3<f64>; 8]) -> Mesh {
        let c = corners;
        let mut m = Mesh::default();
        m.polygon(&[c[0], c[1], c[2], c[3]]);
        m.polygon(&[c[7], c[6], c[5], c[4]]);
        for i in 0..4 {
            let j = (i + 1) % 4;
            m.polygon(&[c[j], c[i], c[i + 4], c[j + 4]]);
        }
        m
    }

    /// An axis-aligned box.
    pub fn cuboid(min: [f64; 3], max: [f64; 3]) -> Mesh {
        let p = |x: f64, y: f64, z: f64| Point3::new(x, y, z);
        let ([x0, y0, z0], [x1, y1, z1]) = (min, max);
        Self::hexahedron([
            p(x0, y0, z0),
            p(x0, y1, z0),
            p(x1, y1, z0),
            p(x1, y0, z0),
            p(x0, y0, z1),
            p(x0, y1, z1),
            p(x1, y1, z1),
            p(x1, y0, z1),
        ])
    }

    /// A beam of rectangular section from `from` to `to`: `height` along `up` (made
    /// perpendicular to the beam) and `width` across both, each tapering linearly from the
    /// first value at `from` to the second at `to`.
    pub fn beam(
        from: Point3<f64>,
        to: Point3<f64>,
        up: Vector3<f64>,
        height: (f64, f64),
        width: (f64, f64),
    ) -> Mesh {
        let axis = to - from;
        let along = if axis.norm() > 0.0 {
            axis.normalize()
        } else {
            Vector3::x()
        };
        let up = up - along * up.dot(&along);
        let up = if up.norm() > 1e-9 {
            up.normalize()
        } else {
            perpendicular(&along)
        };
        let side = along.cross(&up);
        let ring = |c: Point3<f64>, h: f64, w: f64| {
            let (u, s) = (up * (h / 2.0), side * (w / 2.0));
            [c - u - s, c + u - s, c + u + s, c - u + s]
        };
        let a = ring(from, height.0, width.0);
        let b = ring(to, height.1, width.1);
        // The first face (at `from`) must turn counter-clockwise seen from behind `from`.
        Self::hexahedron([a[0], a[3], a[2], a[1], b[0], b[3], b[2], b[1]])
    }

    /// A capped cylinder of `radius` from `from` to `to`, `segments` around.
    pub fn cylinder(from: Point3<f64>, to: Point3<f64>, radius: f64, segments: u32) -> Mesh {
        Self::frustum(from, to, radius, radius, segments)
    }

    /// A cone from a disc of `radius` at `base` to a point at `tip`.
    pub fn cone(base: Point3<f64>, tip: Point3<f64>, radius: f64, segments: u32) -> Mesh {
        Self::frustum(base, tip, radius, 0.0, segments)
    }

    /// A capped frustum: radius `r0` at `from`, `r1` at `to`.
    pub fn frustum(from: Point3<f64>, to: Point3<f64>, r0: f64, r1: f64, segments: u32) -> Mesh {
        let segments = segments.max(3);
        let axis = to - from;
        let length = axis.norm();
        let along = if length > 0.0 {
            axis / length
        } else {
            Vector3::z()
        };
        let u = perpendicular(&along);
        let v = along.cross(&u);
        let mut m = Mesh::default();
        let slope = if length > 0.0 {
            (r0 - r1) / length
        } else {
            0.0
        };
        let dir = |k: u32| {
            let a = std::f64::consts::TAU * f64::from(k) / f64::from(segments);
            u * a.cos() + v * a.sin()
        };
        // The side, smooth.
        let first = m.positions.len() as u32;
        for k in 0..=segments {
            let d = dir(k);
            let n = (d + along * slope).normalize();
            m.vertex(&(from + d * r0), &n);
            m.vertex(&(to + d * r1), &n);
        }
        for k in 0..segments {
            let (a, b, c, d) = (
                first + 2 * k,
                first + 2 * k + 1,
                first + 2 * k + 2,
                first + 2 * k + 3,
            );
            m.indices.extend([a, c, b, b, c, d]);
        }
        // The caps, flat.
        for (centre, r, normal) in [(from, r0, -along), (to, r1, along)] {
            if r <= 0.0 {
                continue;
            }
            let mut ring: Vec<Point3<f64>> = (0..segments).map(|k| centre + dir(k) * r).collect();
            if normal.dot(&along) < 0.0 {
                ring.reverse();
            }
            m.polygon(&ring);
        }
        m
    }

    /// A UV sphere.
    pub fn sphere(centre: Point3<f64>, radius: f64, rings: u32, segments: u32) -> Mesh {
        let (rings, segments) = (rings.max(2), segments.max(3));
        let mut m = Mesh::default();
        for i in 0..=rings {
            let polar = std::f64::consts::PI * f64::from(i) / f64::from(rings);
            for k in 0..=segments {
                let azimuth = std::f64::consts::TAU * f64::from(k) / f64::from(segments);
                let n = Vector3::new(
                    polar.sin() * azimuth.cos(),
                    polar.sin() * azimuth.sin(),
                    polar.cos(),
                );
                m.vertex(&(centre + n * radius), &n);
            }
        }
        let row = segments + 1;
        for i in 0..rings {
            for k in 0..segments {
                let (a, b) = (i * row + k, (i + 1) * row + k);
                m.indices.extend([a, b, a + 1, a + 1, b, b + 1]);
            }
        }
        m
    }

    /// A flat outline (convex, in the plane z = 0 of its coordinates, counter-clockwise seen
    /// from +z) extruded from `z0` to `z1` (z0 < z1).
    pub fn extrusion(outline: &[[f64; 2]], z0: f64, z1: f64) -> Mesh {
        let mut m = Mesh::default();
        let at = |p: &[f64; 2], z: f64| Point3::new(p[0], p[1], z);
        let top: Vec<Point3<f64>> = outline.iter().map(|p| at(p, z1)).collect();
        let bottom: Vec<Point3<f64>> = outline.iter().rev().map(|p| at(p, z0)).collect();
        m.polygon(&top);
        m.polygon(&bottom);
        for i in 0..outline.len() {
            let j = (i + 1) % outline.len();
            m.polygon(&[
                at(&outline[i], z0),
                at(&outline[j], z0),
                at(&outline[j], z1),
                at(&outline[i], z1),
            ]);
        }
        m
    }

    /// The smallest box holding every vertex (`None`: no vertex).
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let first = *self.positions.first()?;
        Some(self.positions.iter().fold((first, first), |(lo, hi), p| {
            (
                [lo[0].min(p[0]), lo[1].min(p[1]), lo[2].min(p[2])],
                [hi[0].max(p[0]), hi[1].max(p[1]), hi[2].max(p[2])],
            )
        }))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "test code")]
    use super::*;

    /// Every triangle's winding agrees with its vertices' normals (outward).
    fn outward(m: &Mesh) -> bool {
        m.indices.chunks(3).all(|t| {
            let p = |i: u32| Vector3::from(m.positions[i as usize].map(f64::from));
            let n = |i: u32| Vector3::from(m.normals[i as usize].map(f64::from));
            let face = (p(t[1]) - p(t[0])).cross(&(p(t[2]) - p(t[0])));
            face.norm() < 1e-12 || face.dot(&(n(t[0]) + n(t[1]) + n(t[2]))) > 0.0
        })
    }

    #[test]
    fn solids_face_outwards_and_are_where_asked() {
        let solids = [
            Mesh::cuboid([0.0, 0.0, 0.0], [1.0, 2.0, 3.0]),
            Mesh::beam(
                Point3::origin(),
                Point3::new(5.0, 1.0, 0.0),
                Vector3::y(),
                (0.6, 0.4),
                (0.5, 0.3),
            ),
            Mesh::cylinder(Point3::origin(), Point3::new(0.0, 0.0, 2.0), 0.1, 16),
            Mesh::cone(Point3::origin(), Point3::new(1.0, 1.0, 1.0), 0.5, 12),
            Mesh::sphere(Point3::new(1.0, 0.0, 0.0), 0.5, 8, 12),
            Mesh::extrusion(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]], -0.1, 0.1),
        ];
        for (i, m) in solids.iter().enumerate() {
            assert!(outward(m), "solid {i} has inward faces");
            assert!(m.indices.iter().all(|&k| (k as usize) < m.positions.len()));
            assert_eq!(m.positions.len(), m.normals.len());
        }
        assert_eq!(solids[0].bounds(), Some(([0.0; 3], [1.0, 2.0, 3.0])));
        let (lo, hi) = solids[2].bounds().unwrap();
        assert!((lo[2] - 0.0).abs() < 1e-6 && (hi[2] - 2.0).abs() < 1e-6 && hi[0] <= 0.1 + 1e-6);
    }
}
