//! The world around the machine as meshes: the ground plate, rocks and trees.

use super::material;
use super::mesh::Mesh;
use super::p;

/// The world around the machine in the scene's frame (ground at z = 0): the ground plate
/// (`extent_m` each way; at the soil's height, or under the tracks where the world has no
/// soil), rocks and trees of `world`, whose positions are in the machine's base frame C0,
/// `base_height_m` above the ground.
pub fn environment(
    world: &control_core::sim::Environment,
    base_height_m: f64,
    extent_m: f64,
) -> Vec<(usize, Mesh)> {
    let top = world
        .ground
        .as_ref()
        .map_or(0.0, |g| g.height_m + base_height_m);
    let mut out = vec![(
        material::GROUND,
        Mesh::cuboid(
            [-extent_m, -extent_m, top - 0.05],
            [extent_m, extent_m, top],
        ),
    )];
    let floor = world
        .ground
        .as_ref()
        .map_or(0.0, |g| g.height_m + base_height_m);
    let mut rocks = Mesh::default();
    for rock in &world.rocks {
        let c = rock.centre_m;
        rocks.append(&Mesh::sphere(
            p(c.x, c.y, c.z + base_height_m),
            rock.radius_m,
            10,
            16,
        ));
    }
    let (mut bark, mut foliage) = (Mesh::default(), Mesh::default());
    for tree in &world.trees {
        let (x, y) = (tree.base_m.x, tree.base_m.y);
        let r = tree.diameter_m / 2.0;
        let top = floor + tree.height_m;
        bark.append(&Mesh::frustum(p(x, y, floor), p(x, y, top), r, r * 0.4, 16));
        foliage.append(&Mesh::cone(
            p(x, y, floor + tree.height_m * 0.35),
            p(x, y, top + tree.height_m * 0.05),
            tree.height_m * 0.18,
            16,
        ));
    }
    for (m, mesh) in [
        (material::ROCK, rocks),
        (material::BARK, bark),
        (material::FOLIAGE, foliage),
    ] {
        if !mesh.indices.is_empty() {
            out.push((m, mesh));
        }
    }
    out
}
