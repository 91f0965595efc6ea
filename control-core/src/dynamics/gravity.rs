//! The static model: `g(q) = ∂V/∂q` (6.7) for any DH chain from link masses and centres of
//! mass, and the regressor forms of the thesis, (6.8) for the excavator and (6.9) for the
//! feller-buncher, with their parameters computed from a machine description.

use super::{GRAVITY_M_PER_S2, JointMotion, Regressor};
use crate::kinematics::DhChain;
use crate::machine::LinkInertia;
use crate::trig::sin_cos;
use nalgebra::{SMatrix, SVector, Vector3};

/// `g(q) = ∂V/∂q` with `V = g·Σ mᵢ·zᵢ(q)` (6.7): for joint j (axis z_{j−1} through o_{j−1}),
/// `g_j = g·[z_{j−1} × (Σ_{i≥j} mᵢ·pᵢ − M_j·o_{j−1})]_z`, pᵢ the centre of mass of link i in
/// C0 and M_j the mass outboard of joint j. N·m.
pub fn gravity_torques<const N: usize>(
    chain: &DhChain<N>,
    links: &[LinkInertia; N],
    q_rad: &[f64; N],
) -> [f64; N] {
    let frames = chain.frames(q_rad);
    let mut weighted = Vector3::zeros(); // Σ_{i≥j} mᵢ·pᵢ
    let mut mass = 0.0; // Σ_{i≥j} mᵢ
    let mut torques = [0.0; N];
    for j in (0..N).rev() {
        let link = &links[j];
        let com = frames[j] * nalgebra::Point3::from(link.com_in_link_m);
        weighted += link.mass_kg * com.coords;
        mass += link.mass_kg;
        let (axis, origin) = if j == 0 {
            (Vector3::z(), Vector3::zeros())
        } else {
            (
                frames[j - 1].rotation * Vector3::z(),
                frames[j - 1].translation.vector,
            )
        };
        torques[j] = GRAVITY_M_PER_S2 * axis.cross(&(weighted - mass * origin)).z;
    }
    torques
}

fn sums(q: &[f64]) -> [(f64, f64); 3] {
    let (t2, t23, t234) = (q[1], q[1] + q[2], q[1] + q[2] + q[3]);
    [sin_cos(t2), sin_cos(t23), sin_cos(t234)]
}

/// The excavator's static regressor (6.8): rows τ1..τ4, columns
/// `[C234, S234, C23, S23, C2, S2]`, P = `[P1 … P6]`, N·m.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ExcavatorGravity;

impl ExcavatorGravity {
    /// P from a description: with link i's centre of mass (cxᵢ, cyᵢ) in Cᵢ and g = 9.806 65,
    /// `P1 = g·m4(a4 + cx4)`, `P2 = −g·m4·cy4`, `P3 = g·(m4·a3 + m3(a3 + cx3))`,
    /// `P4 = −g·m3·cy3`, `P5 = g·((m3 + m4)·a2 + m2(a2 + cx2))`, `P6 = −g·m2·cy2`.
    pub fn parameters(chain: &DhChain<4>, links: &[LinkInertia; 4]) -> SVector<f64, 6> {
        let g = GRAVITY_M_PER_S2;
        let a = chain.links().map(|l| l.a_m);
        let (m, c) = (
            links.each_ref().map(|l| l.mass_kg),
            links.each_ref().map(|l| l.com_in_link_m),
        );
        SVector::from([
            g * m[3] * (a[3] + c[3].x),
            -g * m[3] * c[3].y,
            g * (m[3] * a[2] + m[2] * (a[2] + c[2].x)),
            -g * m[2] * c[2].y,
            g * ((m[2] + m[3]) * a[1] + m[1] * (a[1] + c[1].x)),
            -g * m[1] * c[1].y,
        ])
    }
}

impl Regressor<4, 6> for ExcavatorGravity {
    const USES_MOTION: bool = false;

    fn regressor(&self, motion: &JointMotion<4>) -> SMatrix<f64, 4, 6> {
        let [(s2, c2), (s23, c23), (s234, c234)] = sums(&motion.q_rad);
        #[rustfmt::skip]
        let y = SMatrix::<f64, 4, 6>::from_row_slice(&[
            0.0,  0.0,  0.0, 0.0, 0.0, 0.0,
            c234, s234, c23, s23, c2,  s2,
            c234, s234, c23, s23, 0.0, 0.0,
            c234, s234, 0.0, 0.0, 0.0, 0.0,
        ]);
        y
    }
}

/// The feller-buncher's static regressor (6.9): rows τ1..τ5, columns
/// `[C234·C5, C234, S234, C23, S23, C2, S2]`, with τ5 = −S234·S5·P1, N·m.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FellerBuncherGravity;

/// The description cannot be written in the form (6.9).
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("the head's centre of mass has y = {y_m} m in C5; the structure of (6.9) needs y = 0")]
pub struct NotInRegressorForm {
    /// The offending coordinate, m.
    pub y_m: f64,
}

impl FellerBuncherGravity {
    /// P from a description (link i's centre of mass (cxᵢ, cyᵢ, czᵢ) in Cᵢ; d_o = [a5, 0, d5]):
    /// `P1 = g·m5(a5 + cx5)`, `P2 = g·(m4(a4 + cx4) + m5·a4)`, `P3 = −g·(m4·cz4 + m5(cz5 + d5))`,
    /// `P4 = g·((m4 + m5)·a3 + m3(a3 + cx3))`, `P5 = −g·m3·cy3`,
    /// `P6 = g·((m3 + m4 + m5)·a2 + m2(a2 + cx2))`, `P7 = −g·m2·cy2`. Needs cy5 = 0.
    pub fn parameters(
        chain: &DhChain<5>,
        links: &[LinkInertia; 5],
    ) -> Result<SVector<f64, 7>, NotInRegressorForm> {
        let g = GRAVITY_M_PER_S2;
        let a = chain.links().map(|l| l.a_m);
        let d5 = chain.links()[4].d_m;
        let (m, c) = (
            links.each_ref().map(|l| l.mass_kg),
            links.each_ref().map(|l| l.com_in_link_m),
        );
        if c[4].y != 0.0 {
            return Err(NotInRegressorForm { y_m: c[4].y });
        }
        Ok(SVector::from([
            g * m[4] * (a[4] + c[4].x),
            g * (m[3] * (a[3] + c[3].x) + m[4] * a[3]),
            -g * (m[3] * c[3].z + m[4] * (c[4].z + d5)),
            g * ((m[3] + m[4]) * a[2] + m[2] * (a[2] + c[2].x)),
            -g * m[2] * c[2].y,
            g * ((m[2] + m[3] + m[4]) * a[1] + m[1] * (a[1] + c[1].x)),
            -g * m[1] * c[1].y,
        ]))
    }
}

impl Regressor<5, 7> for FellerBuncherGravity {
    const USES_MOTION: bool = false;

    fn regressor(&self, motion: &JointMotion<5>) -> SMatrix<f64, 5, 7> {
        let [(s2, c2), (s23, c23), (s234, c234)] = sums(&motion.q_rad);
        let (s5, c5) = sin_cos(motion.q_rad[4]);
        #[rustfmt::skip]
        let y = SMatrix::<f64, 5, 7>::from_row_slice(&[
            0.0,           0.0,  0.0,  0.0, 0.0, 0.0, 0.0,
            c234 * c5,     c234, s234, c23, s23, c2,  s2,
            c234 * c5,     c234, s234, c23, s23, 0.0, 0.0,
            c234 * c5,     c234, s234, 0.0, 0.0, 0.0, 0.0,
            -s234 * s5,    0.0,  0.0,  0.0, 0.0, 0.0, 0.0,
        ]);
        y
    }
}
