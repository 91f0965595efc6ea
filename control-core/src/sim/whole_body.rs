//! The whole machine's dynamics on its moving base: the generalised forces by recursive
//! Newton–Euler on the base's `(z, ω_x, ω_y)` plus the undercarriage's own inertia, and the
//! mass matrix by unit accelerations, inverted in blocks by the joints' Schur complement and
//! refreshed once a joint or the base has turned [`MASS_MATRIX_TOLERANCE_RAD`].

use super::{MachineSim, SimError};
use crate::dynamics::{BaseMotion, GRAVITY_M_PER_S2, JointMotion};
use nalgebra::{IsometryMatrix3, Matrix3, SMatrix, SVector, Vector3};

/// The mass matrix is recomputed once a joint or the base has turned this far since the
/// last time, rad. It changes by well under 0.3 % over it: the inertia torque it leaves out is
/// under the few N·m that identification resolves (2 mrad and bias forces held over a
/// control period left 21 N·m of the boom's torque unexplained on ideal sensors).
const MASS_MATRIX_TOLERANCE_RAD: f64 = 5e-4;

/// The inverse of the whole mass matrix `[[M_bb, M_bq], [M_qb, M_qq]]` (base first), in
/// blocks: `P_bb = S⁻¹`, `P_bq = −S⁻¹·M_bq·M_qq⁻¹`, `P_qq = M_qq⁻¹ − M_qq⁻¹·M_qb·P_bq` with
/// the Schur complement `S = M_bb − M_bq·M_qq⁻¹·M_qb`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct MassInverse<const N: usize> {
    pub(super) bb: Matrix3<f64>,
    pub(super) bq: SMatrix<f64, 3, N>,
    pub(super) qq: SMatrix<f64, N, N>,
    /// The mass matrix itself, `[[bb, bq], [bqᵀ, qq]]`, for the kinetic energy.
    pub(super) mass: (Matrix3<f64>, SMatrix<f64, 3, N>, SMatrix<f64, N, N>),
}

/// Generalised forces on the base's `(z, ω_x, ω_y)` and on the joints.
pub(super) type Generalised<const N: usize> = (Vector3<f64>, SVector<f64, N>);

impl<const N: usize> MachineSim<N> {
    /// The diagonal of the joint-space mass matrix at the joints as they are, kg·m² (or kg);
    /// zeros where the mass matrix is singular.
    pub(super) fn joint_inertias(&self) -> [f64; N] {
        self.mass_inverse_now()
            .map_or([0.0; N], |m| std::array::from_fn(|j| m.mass.2[(j, j)]))
    }

    /// Whole-machine inverse dynamics: the generalised forces that give joint accelerations
    /// `qdd` and base accelerations `base_acceleration` at joint rates `qd` and base velocity
    /// `base_velocity` (with gravity, or without for the mass matrix's columns).
    pub(super) fn inverse_dynamics(
        &self,
        frames: &[IsometryMatrix3<f64>; N],
        qd: &[f64; N],
        qdd: &[f64; N],
        base_velocity: &[f64; 3],
        base_acceleration: &[f64; 3],
        gravity: bool,
    ) -> Generalised<N> {
        let rotation = self.base.state.rotation;
        let inverse = rotation.inverse();
        let omega = Vector3::new(base_velocity[1], base_velocity[2], 0.0);
        let alpha = Vector3::new(base_acceleration[1], base_acceleration[2], 0.0);
        let linear = Vector3::new(0.0, 0.0, base_acceleration[0]);
        let up = Vector3::new(0.0, 0.0, if gravity { GRAVITY_M_PER_S2 } else { 0.0 });
        let accel_at =
            |r: &Vector3<f64>| linear + alpha.cross(r) + omega.cross(&omega.cross(r)) + up;
        let r_c0 = self.base.from_origin_w(&Vector3::zeros());
        let motion = BaseMotion {
            omega_rad_per_s: inverse * omega,
            omega_dot_rad_per_s2: inverse * alpha,
            accel_m_per_s2: inverse * accel_at(&r_c0),
        };
        let (torques, force, moment) = self.body.torques_on_base_at(
            frames,
            &JointMotion {
                q_rad: self.q,
                qd_rad_per_s: *qd,
                qdd_rad_per_s2: *qdd,
            },
            &motion,
        );
        let force_w = rotation * force;
        let mut moment_o = rotation * moment + r_c0.cross(&force_w);
        let mut force_w = force_w;
        // The undercarriage itself.
        let u = &self.base.undercarriage;
        let rho = self.base.from_origin_w(&u.com_in_base_m);
        let f = u.mass_kg * accel_at(&rho);
        let inertia = rotation.matrix() * u.inertia_kg_m2 * rotation.matrix().transpose();
        force_w += f;
        moment_o += rho.cross(&f) + inertia * alpha + omega.cross(&(inertia * omega));
        (
            Vector3::new(force_w.z, moment_o.x, moment_o.y),
            SVector::from(torques),
        )
    }

    /// The mass matrix's inverse by unit accelerations: column k of M is the inverse
    /// dynamics with a unit acceleration k, no velocity and no gravity.
    pub(super) fn mass_inverse_now(&self) -> Result<MassInverse<N>, SimError> {
        let frames = self.frames_now;
        let zero_q = [0.0; N];
        let zero_b = [0.0; 3];
        let mut m_bb = Matrix3::zeros();
        let mut m_qb = SMatrix::<f64, N, 3>::zeros();
        for k in 0..3 {
            let mut unit = zero_b;
            unit[k] = 1.0;
            let (b, q) = self.inverse_dynamics(&frames, &zero_q, &zero_q, &zero_b, &unit, false);
            m_bb.set_column(k, &b);
            m_qb.set_column(k, &q);
        }
        let mut m_qq = SMatrix::<f64, N, N>::zeros();
        let mut m_bq = SMatrix::<f64, 3, N>::zeros();
        for k in 0..N {
            let mut unit = zero_q;
            unit[k] = 1.0;
            let (b, q) = self.inverse_dynamics(&frames, &zero_q, &unit, &zero_b, &zero_b, false);
            m_qq.set_column(k, &q);
            m_bq.set_column(k, &b);
        }
        // M is symmetric; average the two halves' rounding.
        let m_bq = 0.5 * (m_bq + m_qb.transpose());
        let m_qq = 0.5 * (m_qq + m_qq.transpose());
        let a = m_qq.try_inverse().ok_or(SimError::Singular)?;
        let s = m_bb - m_bq * a * m_bq.transpose();
        let bb = s.try_inverse().ok_or(SimError::Singular)?;
        let bq = -bb * m_bq * a;
        let qq = a - a * m_bq.transpose() * bq;
        Ok(MassInverse {
            bb,
            bq,
            qq,
            mass: (m_bb, m_bq, m_qq),
        })
    }

    /// The mass matrix's inverse, recomputed once a joint or the base has turned
    /// [`MASS_MATRIX_TOLERANCE_RAD`] since it last was.
    pub(super) fn mass_inverse_within_tolerance(&mut self) -> Result<MassInverse<N>, SimError> {
        let tilt = self.tilt_vector();
        match self.mass_inverse {
            Some(inverse)
                if self
                    .q
                    .iter()
                    .zip(&self.mass_at.0)
                    .all(|(q, at)| (q - at).abs() <= MASS_MATRIX_TOLERANCE_RAD)
                    && (tilt - self.mass_at.1).amax() <= MASS_MATRIX_TOLERANCE_RAD =>
            {
                Ok(inverse)
            }
            _ => {
                let inverse = self.mass_inverse_now()?;
                self.mass_inverse = Some(inverse);
                self.mass_at = (self.q, tilt);
                Ok(inverse)
            }
        }
    }

    /// The base's rotation vector relative to the level pose, for the mass matrix's refresh.
    pub(super) fn tilt_vector(&self) -> Vector3<f64> {
        self.base.state.rotation.scaled_axis()
    }
}
