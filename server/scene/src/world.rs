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
    let floor = floor_of(world, base_height_m);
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
        out.extend(tree_solids(tree, [tree.base_m.x, tree.base_m.y, floor]));
    }
    out
}

/// The ground's top in the scene's frame: the soil's height, or under the tracks where the
/// world has no soil.
fn floor_of(world: &control_core::sim::Environment, base_height_m: f64) -> f64 {
    world
        .ground
        .as_ref()
        .map_or(0.0, |g| g.height_m + base_height_m)
}

/// A tree standing at `base` (its trunk's foot): the trunk tapering to 0.4 of its diameter,
/// the crown from 0.35 of its height to 5 % over it.
fn tree_solids(tree: &control_core::sim::Tree, base: [f64; 3]) -> [Solid; 2] {
    let [x, y, z] = base;
    let r = tree.diameter_m / 2.0;
    let h = tree.height_m;
    [
        Solid {
            kind: "trunk",
            material: material::BARK,
            shape: Shape::Frustum {
                from: p(x, y, z),
                to: p(x, y, z + h),
                from_radius_m: r,
                to_radius_m: r * 0.4,
            },
        },
        Solid {
            kind: "crown",
            material: material::FOLIAGE,
            shape: Shape::Frustum {
                from: p(x, y, z + h * 0.35),
                to: p(x, y, z + h * 1.05),
                from_radius_m: h * 0.18,
                to_radius_m: 0.0,
            },
        },
    ]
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

/// The world as the twin's GLB holds it: the ground and the rocks as one mesh per material
/// (the ground's first), and each tree on its own, about its trunk's foot, so that a client
/// can move the tree that is cut, carried or bunched.
#[derive(Clone, Debug, Default)]
pub struct WorldMeshes {
    /// The ground and the rocks.
    pub fixed: Vec<(usize, Mesh)>,
    /// Per tree, in the world's order.
    pub trees: Vec<TreeMeshes>,
}

/// One tree of [`WorldMeshes`].
#[derive(Clone, Debug, Default)]
pub struct TreeMeshes {
    /// Its trunk's foot in the scene's frame, m.
    pub foot_m: [f64; 3],
    /// Its trunk and crown about the foot, one mesh per material.
    pub parts: Vec<(usize, Mesh)>,
}

/// The world's [`solids`] as [`WorldMeshes`].
pub fn environment(
    world: &control_core::sim::Environment,
    base_height_m: f64,
    extent_m: f64,
) -> WorldMeshes {
    let mut out = WorldMeshes::default();
    for solid in solids(world, base_height_m, extent_m)
        .into_iter()
        .filter(|s| !matches!(s.kind, "trunk" | "crown"))
    {
        let mesh = solid.shape.mesh();
        match out.fixed.iter_mut().find(|(m, _)| *m == solid.material) {
            Some((_, merged)) => merged.append(&mesh),
            None => out.fixed.push((solid.material, mesh)),
        }
    }
    let floor = floor_of(world, base_height_m);
    out.trees = world
        .trees
        .iter()
        .map(|tree| {
            let parts = tree_solids(tree, [0.0; 3])
                .iter()
                .map(|s| (s.material, s.shape.mesh()))
                .collect();
            TreeMeshes {
                foot_m: [tree.base_m.x, tree.base_m.y, floor],
                parts,
            }
        })
        .collect();
    out
}
