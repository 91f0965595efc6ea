//! The world around the machine as solids — the ground plate, rocks, trees — and as meshes.

use super::material;
use super::mesh::Mesh;
use super::p;
use nalgebra::Point3;

/// A solid's shape in the scene's frame (ground at z = 0), m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// A box between two corners.
    Cuboid {
        /// The low corner.
        min: [f64; 3],
        /// The high corner.
        max: [f64; 3],
    },
    /// A sphere.
    Sphere {
        /// Its centre.
        centre: Point3<f64>,
        /// Its radius, m.
        radius_m: f64,
    },
    /// A truncated cone from `from` to `to` (radius 0 at `to`: a cone).
    Frustum {
        /// The base's centre.
        from: Point3<f64>,
        /// The top's centre.
        to: Point3<f64>,
        /// The base's radius, m.
        from_radius_m: f64,
        /// The top's radius, m.
        to_radius_m: f64,
    },
}

/// One solid of the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solid {
    /// What it is: `ground`, `rock`, `trunk` or `crown`.
    pub kind: &'static str,
    /// Its material ([`super::MATERIALS`]).
    pub material: usize,
    /// Its shape.
    pub shape: Shape,
}

/// The world around the machine in the scene's frame (ground at z = 0): the ground plate
/// (`extent_m` each way; at the soil's height, or under the tracks where the world has no
/// soil), then the rocks and the trees (a trunk tapering to 0.4 of its diameter, a crown
/// from 0.35 of its height to 5 % over it) of `world`, as they stand at its start. Their
/// positions are given in the machine's base frame C0, `base_height_m` above the ground.
pub fn solids(
    world: &control_core::sim::Environment,
    base_height_m: f64,
    extent_m: f64,
) -> Vec<Solid> {
    let floor = world
        .ground
        .as_ref()
        .map_or(0.0, |g| g.height_m + base_height_m);
    let mut out = vec![Solid {
        kind: "ground",
        material: material::GROUND,
        shape: Shape::Cuboid {
            min: [-extent_m, -extent_m, floor - 0.05],
            max: [extent_m, extent_m, floor],
        },
    }];
    out.extend(world.rocks.iter().map(|rock| {
        let c = rock.centre_m;
        Solid {
            kind: "rock",
            material: material::ROCK,
            shape: Shape::Sphere {
                centre: p(c.x, c.y, c.z + base_height_m),
                radius_m: rock.radius_m,
            },
        }
    }));
    for tree in &world.trees {
        let (x, y) = (tree.base_m.x, tree.base_m.y);
        let r = tree.diameter_m / 2.0;
        let top = floor + tree.height_m;
        out.push(Solid {
            kind: "trunk",
            material: material::BARK,
            shape: Shape::Frustum {
                from: p(x, y, floor),
                to: p(x, y, top),
                from_radius_m: r,
                to_radius_m: r * 0.4,
            },
        });
        out.push(Solid {
            kind: "crown",
            material: material::FOLIAGE,
            shape: Shape::Frustum {
                from: p(x, y, floor + tree.height_m * 0.35),
                to: p(x, y, top + tree.height_m * 0.05),
                from_radius_m: tree.height_m * 0.18,
                to_radius_m: 0.0,
            },
        });
    }
    out
}

impl Shape {
    /// As a mesh.
    pub fn mesh(&self) -> Mesh {
        match *self {
            Self::Cuboid { min, max } => Mesh::cuboid(min, max),
            Self::Sphere { centre, radius_m } => Mesh::sphere(centre, radius_m, 10, 16),
            Self::Frustum {
                from,
                to,
                from_radius_m,
                to_radius_m,
            } => Mesh::frustum(from, to, from_radius_m, to_radius_m, 16),
        }
    }
}

/// The world's [`solids`] as meshes, one per material (the ground's first).
pub fn environment(
    world: &control_core::sim::Environment,
    base_height_m: f64,
    extent_m: f64,
) -> Vec<(usize, Mesh)> {
    let mut out: Vec<(usize, Mesh)> = Vec::new();
    for solid in solids(world, base_height_m, extent_m) {
        let mesh = solid.shape.mesh();
        match out.iter_mut().find(|(m, _)| *m == solid.material) {
            Some((_, merged)) => merged.append(&mesh),
            None => out.push((solid.material, mesh)),
        }
    }
    out
}
