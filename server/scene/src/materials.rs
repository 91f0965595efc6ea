//! The scene's PBR materials (metallic-roughness) and their indices.

/// A PBR material (metallic-roughness).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Its name.
    pub name: &'static str,
    /// Linear RGBA.
    pub base_color: [f32; 4],
    /// 0 dielectric … 1 metal.
    pub metallic: f32,
    /// 0 mirror … 1 matte.
    pub roughness: f32,
}

/// The scene's materials, by index.
pub const MATERIALS: [Material; 10] = [
    Material {
        name: "paint",
        base_color: [0.93, 0.62, 0.05, 1.0],
        metallic: 0.1,
        roughness: 0.5,
    },
    Material {
        name: "steel",
        base_color: [0.18, 0.18, 0.19, 1.0],
        metallic: 0.8,
        roughness: 0.6,
    },
    Material {
        name: "chrome",
        base_color: [0.85, 0.86, 0.88, 1.0],
        metallic: 1.0,
        roughness: 0.15,
    },
    Material {
        name: "glass",
        base_color: [0.12, 0.2, 0.28, 1.0],
        metallic: 0.0,
        roughness: 0.05,
    },
    Material {
        name: "rubber",
        base_color: [0.05, 0.05, 0.05, 1.0],
        metallic: 0.0,
        roughness: 0.9,
    },
    Material {
        name: "ground",
        base_color: [0.36, 0.3, 0.22, 1.0],
        metallic: 0.0,
        roughness: 1.0,
    },
    Material {
        name: "rock",
        base_color: [0.45, 0.45, 0.43, 1.0],
        metallic: 0.0,
        roughness: 0.95,
    },
    Material {
        name: "bark",
        base_color: [0.3, 0.2, 0.12, 1.0],
        metallic: 0.0,
        roughness: 0.95,
    },
    Material {
        name: "foliage",
        base_color: [0.13, 0.35, 0.12, 1.0],
        metallic: 0.0,
        roughness: 0.9,
    },
    Material {
        name: "blade",
        base_color: [0.6, 0.6, 0.62, 1.0],
        metallic: 1.0,
        roughness: 0.35,
    },
];

/// Material indices.
pub mod material {
    /// Machine paint.
    pub const PAINT: usize = 0;
    /// Dark steel (tracks, pins, teeth).
    pub const STEEL: usize = 1;
    /// Cylinder rods.
    pub const CHROME: usize = 2;
    /// Cab windows.
    pub const GLASS: usize = 3;
    /// Counterweight, hoses, seals.
    pub const RUBBER: usize = 4;
    /// Soil.
    pub const GROUND: usize = 5;
    /// Rocks.
    pub const ROCK: usize = 6;
    /// Tree trunks.
    pub const BARK: usize = 7;
    /// Tree crowns.
    pub const FOLIAGE: usize = 8;
    /// The saw disc.
    pub const BLADE: usize = 9;
}
