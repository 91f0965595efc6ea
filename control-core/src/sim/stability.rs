//! The tip-over margin (the thesis's motivation for force reflection, 6.3): where the ground
//! reaction acts, given the weight of every body and the contact force at the tool, and how
//! far that is inside the tracks' footprint. Static (inertial forces neglected).

use crate::kinematics::DhChain;
use crate::machine::{LinkInertia, Undercarriage};
use nalgebra::{IsometryMatrix3, Point3, Vector3};

const G: f64 = 9.806_65;

/// The ground reaction's centre of pressure and its margin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TipOver {
    /// Centre of pressure on the ground, C0 x–y, m.
    pub centre_of_pressure_m: [f64; 2],
    /// Distance from it to the nearest footprint edge, m: positive inside; negative outside
    /// (tipping), and negative infinity when the ground no longer carries the machine.
    pub margin_m: f64,
}

/// With weights `mᵢ·g` at the centres of mass and the environment's force `contact_n` on the
/// tool at `tool_m`, the ground reaction `R = −ΣF` acts on the plane z = z_g at
/// `c_x = (M_y + z_g·R_x)/R_z`, `c_y = (z_g·R_y − M_x)/R_z` (M the applied moment about C0);
/// the margin is `min(L/2 − |c_x|, W/2 − |c_y|)` for the footprint of track length L and
/// width W = gauge + shoe.
pub fn tip_over<const N: usize>(
    chain: &DhChain<N>,
    links: &[LinkInertia; N],
    undercarriage: &Undercarriage,
    q_rad: &[f64; N],
    tool_m: &Vector3<f64>,
    contact_n: &Vector3<f64>,
) -> TipOver {
    tip_over_at(
        &chain.frames(q_rad),
        links,
        undercarriage,
        &[(*tool_m, *contact_n)],
    )
}

/// [`tip_over`] with the chain's frames already solved and any number of external forces
/// `(point, force)` in C0 (the contact, a carried payload's weight at the tool point).
pub fn tip_over_at<const N: usize>(
    frames: &[IsometryMatrix3<f64>; N],
    links: &[LinkInertia; N],
    undercarriage: &Undercarriage,
    loads: &[(Vector3<f64>, Vector3<f64>)],
) -> TipOver {
    let weight = |m: f64| Vector3::new(0.0, 0.0, -m * G);
    let mut total = weight(undercarriage.mass_kg);
    let mut moment = undercarriage
        .com_in_base_m
        .cross(&weight(undercarriage.mass_kg));
    for (point, force) in loads {
        total += force;
        moment += point.cross(force);
    }
    for (frame, link) in frames.iter().zip(links) {
        let com = (frame * Point3::from(link.com_in_link_m)).coords;
        total += weight(link.mass_kg);
        moment += com.cross(&weight(link.mass_kg));
    }
    let reaction = -total;
    let z_ground = -undercarriage.base_height_m;
    if reaction.z <= 0.0 {
        return TipOver {
            centre_of_pressure_m: [0.0, 0.0],
            margin_m: f64::NEG_INFINITY,
        };
    }
    let cx = (moment.y + z_ground * reaction.x) / reaction.z;
    let cy = (z_ground * reaction.y - moment.x) / reaction.z;
    let half_length = undercarriage.track_length_m / 2.0;
    let half_width = (undercarriage.track_gauge_m + undercarriage.shoe_width_m) / 2.0;
    TipOver {
        centre_of_pressure_m: [cx, cy],
        margin_m: (half_length - cx.abs()).min(half_width - cy.abs()),
    }
}
