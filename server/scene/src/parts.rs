//! The machine's procedural meshes, part by part: the undercarriage, the upper structure
//! and cab, the boom and stick, the bucket with its teeth, the felling head with its saw
//! and grab arms.

use super::material;
use super::mesh::Mesh;
use super::p;
use control_core::machine::Machine;
use nalgebra::Vector3;

/// Tracks, carbody and slewing ring, in C0 (z = 0 at the boom-foot height).
pub(super) fn undercarriage(machine: &Machine) -> Vec<(usize, Mesh)> {
    let u = &machine.undercarriage;
    let ground = -u.base_height_m;
    let track_height = (u.base_height_m * 0.45).clamp(0.6, 1.1);
    let (half_l, shoe) = (u.track_length_m / 2.0, u.shoe_width_m);
    let mut steel = Mesh::default();
    let mut rubber = Mesh::default();
    for side in [-1.0, 1.0] {
        let y = side * u.track_gauge_m / 2.0;
        // The track: a flat-topped loop with rounded ends (idler and sprocket drums).
        let r = track_height / 2.0;
        let (z0, z1) = (ground, ground + track_height);
        steel.append(&Mesh::cuboid(
            [-half_l + r, y - shoe / 2.0, z0],
            [half_l - r, y + shoe / 2.0, z1],
        ));
        for x in [-half_l + r, half_l - r] {
            steel.append(&Mesh::cylinder(
                p(x, y - shoe / 2.0, z0 + r),
                p(x, y + shoe / 2.0, z0 + r),
                r,
                24,
            ));
        }
        // Grousers on the top run.
        let n = (u.track_length_m / 0.25) as usize;
        for k in 0..n {
            let x = -half_l + r + (u.track_length_m - 2.0 * r) * (k as f64 + 0.5) / n as f64;
            rubber.append(&Mesh::cuboid(
                [x - 0.04, y - shoe / 2.0 - 0.01, z1],
                [x + 0.04, y + shoe / 2.0 + 0.01, z1 + 0.04],
            ));
        }
        // Track frame between the runs.
        steel.append(&Mesh::cuboid(
            [-half_l + r, y - shoe * 0.35, z0 + track_height * 0.3],
            [half_l - r, y + shoe * 0.35 + 0.01, z1 + 0.01],
        ));
    }
    let mut paint = Mesh::cuboid(
        [
            -half_l * 0.45,
            -u.track_gauge_m / 2.0,
            ground + track_height * 0.35,
        ],
        [
            half_l * 0.45,
            u.track_gauge_m / 2.0,
            ground + track_height * 0.85,
        ],
    );
    // The slewing ring up to the turntable.
    paint.append(&Mesh::cylinder(
        p(0.0, 0.0, ground + track_height * 0.8),
        p(0.0, 0.0, ground + track_height + 0.2),
        (u.track_gauge_m * 0.4).min(1.2),
        32,
    ));
    vec![
        (material::STEEL, steel),
        (material::RUBBER, rubber),
        (material::PAINT, paint),
    ]
}

/// The meshes of link `i` in its joint node's frame (the arm plane is XY for links 2+).
pub(super) fn link_meshes(
    machine: &Machine,
    links: &[control_core::kinematics::DhLink],
    i: usize,
    excavator: bool,
) -> Vec<(usize, Mesh)> {
    let link = &links[i];
    match i {
        0 => upper_structure(machine, link),
        1 => {
            // The boom: two tapered boxes with a hump, foot to stick pivot.
            let (a, d) = (link.a_m, link.d_m);
            let knee = p(a * 0.5, a * 0.12, d * 0.5);
            let mut m = Mesh::beam(
                p(0.0, 0.0, 0.0),
                knee,
                Vector3::y(),
                (0.75, 0.7),
                (0.6, 0.55),
            );
            m.append(&Mesh::beam(
                knee,
                p(a, 0.0, d),
                Vector3::y(),
                (0.7, 0.4),
                (0.55, 0.4),
            ));
            let mut pins = Mesh::cylinder(p(0.0, 0.0, -0.4), p(0.0, 0.0, 0.4), 0.12, 16);
            pins.append(&Mesh::cylinder(
                p(a, 0.0, d - 0.35),
                p(a, 0.0, d + 0.35),
                0.1,
                16,
            ));
            vec![(material::PAINT, m), (material::STEEL, pins)]
        }
        2 => {
            // The stick, with the lever behind its pivot for the stick cylinder.
            let a = link.a_m;
            let mut m = Mesh::beam(
                p(-0.9, 0.1, 0.0),
                p(a, 0.0, 0.0),
                Vector3::y(),
                (0.5, 0.3),
                (0.4, 0.3),
            );
            m.append(&Mesh::beam(
                p(-0.9, 0.1, 0.0),
                p(-0.7, 0.6, 0.0),
                Vector3::x(),
                (0.3, 0.3),
                (0.4, 0.35),
            ));
            let pins = Mesh::cylinder(p(a, 0.0, -0.3), p(a, 0.0, 0.3), 0.08, 16);
            vec![(material::PAINT, m), (material::STEEL, pins)]
        }
        3 if excavator => bucket(link.a_m),
        3 => {
            // The feller-buncher's tilt bracket.
            let a = link.a_m;
            let m = Mesh::beam(
                p(0.0, 0.0, 0.0),
                p(a, 0.0, 0.0),
                Vector3::y(),
                (0.45, 0.45),
                (0.5, 0.5),
            );
            vec![(material::PAINT, m)]
        }
        _ => felling_head(link),
    }
}

/// Turntable, counterweight, engine hood, cab with windows and the boom foot, in the swing
/// node's frame (z up, x forward along the boom).
pub(super) fn upper_structure(
    machine: &Machine,
    link: &control_core::kinematics::DhLink,
) -> Vec<(usize, Mesh)> {
    let u = &machine.undercarriage;
    let half_w = (u.track_gauge_m / 2.0 + u.shoe_width_m / 2.0) * 0.95;
    let deck = -0.75;
    let mut paint = Mesh::cuboid([-2.6, -half_w, deck - 0.25], [1.0, half_w, deck + 0.25]);
    // Engine hood at the back, the cab front-left.
    paint.append(&Mesh::cuboid(
        [-2.4, -half_w + 0.05, deck + 0.25],
        [-0.6, half_w - 0.05, deck + 1.05],
    ));
    let (cab_y0, cab_y1) = (half_w - 1.0, half_w - 0.05);
    paint.append(&Mesh::cuboid(
        [-0.55, cab_y0, deck + 0.25],
        [0.95, cab_y1, deck + 0.35],
    ));
    paint.append(&Mesh::cuboid(
        [-0.55, cab_y0, deck + 1.95],
        [0.95, cab_y1, deck + 2.05],
    ));
    for (x, y) in [
        (-0.55, cab_y0),
        (-0.55, cab_y1 - 0.08),
        (0.87, cab_y0),
        (0.87, cab_y1 - 0.08),
    ] {
        paint.append(&Mesh::cuboid(
            [x, y, deck + 0.35],
            [x + 0.08, y + 0.08, deck + 1.95],
        ));
    }
    // The boom foot bracket.
    paint.append(&Mesh::cuboid(
        [link.a_m - 0.5, -0.45, deck + 0.25],
        [link.a_m + 0.3, 0.45, 0.2],
    ));
    let glass = Mesh::cuboid(
        [-0.5, cab_y0 + 0.03, deck + 0.35],
        [0.9, cab_y1 - 0.03, deck + 1.95],
    );
    let counterweight = Mesh::cuboid([-3.0, -half_w, deck - 0.3], [-2.4, half_w, deck + 0.9]);
    let steel = Mesh::cylinder(p(link.a_m, -0.5, 0.0), p(link.a_m, 0.5, 0.0), 0.12, 16);
    vec![
        (material::PAINT, paint),
        (material::GLASS, glass),
        (material::RUBBER, counterweight),
        (material::STEEL, steel),
    ]
}

/// A digging bucket from its pivot (origin) to the tooth tips at (a, 0): an arced shell,
/// side plates and five teeth.
fn bucket(a: f64) -> Vec<(usize, Mesh)> {
    let width = 1.1;
    let (z0, z1) = (-width / 2.0, width / 2.0);
    // The shell's profile in the arm plane: from behind the pivot round the back to the lip.
    let profile: Vec<[f64; 2]> = (0..=8)
        .map(|k| {
            let t = f64::from(k) / 8.0;
            let angle = std::f64::consts::PI * (0.15 + 0.85 * t);
            let (cx, cy, r) = (a * 0.5, -0.05, a * 0.5);
            [cx - r * angle.cos(), cy - 0.75 * r * angle.sin()]
        })
        .collect();
    let mut shell = Mesh::default();
    for w in profile.windows(2) {
        shell.append(&Mesh::beam(
            p(w[0][0], w[0][1], 0.0),
            p(w[1][0], w[1][1], 0.0),
            Vector3::z(),
            (width, width),
            (0.04, 0.04),
        ));
    }
    let mut sides = Mesh::default();
    let mut outline = profile.clone();
    outline.push([0.0, 0.0]);
    // Convex and counter-clockwise seen from +z.
    let area: f64 = outline
        .iter()
        .zip(outline.iter().cycle().skip(1))
        .map(|(p0, p1)| p0[0] * p1[1] - p1[0] * p0[1])
        .sum();
    if area < 0.0 {
        outline.reverse();
    }
    sides.append(&Mesh::extrusion(&outline, z0 - 0.03, z0));
    sides.append(&Mesh::extrusion(&outline, z1, z1 + 0.03));
    let mut steel = Mesh::default();
    let lip = profile[profile.len() - 1];
    for k in 0..5 {
        let z = z0 + width * (f64::from(k) + 0.5) / 5.0;
        let base = p(lip[0] - 0.05, lip[1], z);
        let dir = Vector3::new(a - lip[0] + 0.05, -lip[1], 0.0);
        let tip = base + dir.normalize() * (dir.norm().max(0.18));
        steel.append(&Mesh::beam(
            base,
            tip,
            Vector3::y(),
            (0.09, 0.03),
            (0.1, 0.05),
        ));
    }
    steel.append(&Mesh::cylinder(
        p(0.0, 0.0, z0 - 0.05),
        p(0.0, 0.0, z1 + 0.05),
        0.07,
        16,
    ));
    vec![
        (material::PAINT, shell),
        (material::PAINT, sides),
        (material::STEEL, steel),
    ]
}

/// The felling head in the head node's frame: the head hangs along −Z of the tilt frame
/// (`d₅ < 0`), the saw disc at its foot, grab arms in front.
fn felling_head(link: &control_core::kinematics::DhLink) -> Vec<(usize, Mesh)> {
    let (a, d) = (link.a_m, link.d_m);
    let bottom = d.min(-0.5) - 0.2;
    // The frame: a tall box behind the stem, a horn plate in front.
    let mut frame = Mesh::cuboid([-0.35, -0.65, bottom], [0.35, 0.65, 0.3]);
    frame.append(&Mesh::cuboid([0.35, -0.2, bottom + 0.3], [0.5, 0.2, 0.1]));
    frame.append(&Mesh::cuboid(
        [0.1, -0.7, bottom + 0.05],
        [0.8, 0.7, bottom + 0.3],
    ));
    // Grab arms: two pairs of curved bars reaching forward round the stem.
    let mut arms = Mesh::default();
    for z in [bottom * 0.3, bottom * 0.65] {
        for side in [-1.0, 1.0] {
            let root = p(0.35, side * 0.55, z);
            let mid = p(0.95, side * 0.85, z);
            let tip = p(1.35, side * 0.3, z);
            arms.append(&Mesh::beam(
                root,
                mid,
                Vector3::z(),
                (0.18, 0.14),
                (0.14, 0.12),
            ));
            arms.append(&Mesh::beam(
                mid,
                tip,
                Vector3::z(),
                (0.14, 0.1),
                (0.12, 0.1),
            ));
        }
    }
    // The saw: a housing and the disc under it, and the rotator at the top.
    let (sx, radius) = (a.max(0.3), 0.85);
    let housing = Mesh::cylinder(
        p(sx, 0.0, bottom - 0.02),
        p(sx, 0.0, bottom + 0.12),
        radius,
        40,
    );
    let disc = Mesh::cylinder(
        p(sx, 0.0, bottom - 0.1),
        p(sx, 0.0, bottom - 0.02),
        radius - 0.03,
        48,
    );
    let rotator = Mesh::cylinder(p(0.0, 0.0, 0.3), p(0.0, 0.0, 0.6), 0.3, 24);
    vec![
        (material::PAINT, frame),
        (material::PAINT, housing),
        (material::STEEL, arms),
        (material::BLADE, disc),
        (material::STEEL, rotator),
    ]
}
