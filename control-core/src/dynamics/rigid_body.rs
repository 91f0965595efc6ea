//! Full rigid-body dynamics by recursive Newton–Euler in base-frame coordinates, and its
//! regressor: each link carries ten inertial parameters (mass, first moment, inertia about
//! the link frame's origin). Friction belongs to the actuators ([`super::ActuatorTerms`]).

use super::{GRAVITY_M_PER_S2, JointMotion, LoadModel, Regressor};
use crate::kinematics::DhChain;
use crate::machine::LinkInertia;
use nalgebra::{IsometryMatrix3, Matrix3, SMatrix, SVector, Vector3};

/// Inertial parameters per link in the rigid-body model.
pub const PARAMETERS_PER_LINK: usize = 10;

/// The ten inertial parameters of one link, in its DH frame Cᵢ, about the frame's origin:
/// `[m, hx, hy, hz, Ixx, Ixy, Ixz, Iyy, Iyz, Izz]` with `h = m·c` (kg·m) and I (kg·m²) about
/// the origin of Cᵢ. The dynamics are linear in them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InertialParameters {
    /// Mass, kg.
    pub mass_kg: f64,
    /// First moment `m·c` in Cᵢ, kg·m.
    pub first_moment_kg_m: Vector3<f64>,
    /// Inertia about the origin of Cᵢ, kg·m².
    pub inertia_about_origin_kg_m2: Matrix3<f64>,
}

impl InertialParameters {
    /// From mass, centre of mass and inertia about it, by the parallel-axis theorem
    /// `I_o = I_c + m·(|c|²·1 − c·cᵀ)`.
    pub fn from_link(link: &LinkInertia) -> Self {
        let (m, c) = (link.mass_kg, link.com_in_link_m);
        Self {
            mass_kg: m,
            first_moment_kg_m: m * c,
            inertia_about_origin_kg_m2: link.inertia_about_com_kg_m2
                + m * (c.norm_squared() * Matrix3::identity() - c * c.transpose()),
        }
    }

    /// The ten-vector form.
    pub fn to_array(&self) -> [f64; 10] {
        let (h, i) = (self.first_moment_kg_m, self.inertia_about_origin_kg_m2);
        [
            self.mass_kg,
            h.x,
            h.y,
            h.z,
            i[(0, 0)],
            i[(0, 1)],
            i[(0, 2)],
            i[(1, 1)],
            i[(1, 2)],
            i[(2, 2)],
        ]
    }

    /// From the ten-vector form.
    pub fn from_array(p: &[f64; 10]) -> Self {
        #[rustfmt::skip]
        let inertia = Matrix3::new(
            p[4], p[5], p[6],
            p[5], p[7], p[8],
            p[6], p[8], p[9],
        );
        Self {
            mass_kg: p[0],
            first_moment_kg_m: Vector3::new(p[1], p[2], p[3]),
            inertia_about_origin_kg_m2: inertia,
        }
    }
}

/// Motion of link i (the body moved by joint i), all in C0.
#[derive(Clone, Copy, Debug)]
struct LinkState {
    /// Joint i's axis z_{i−1} and the point o_{i−1} on it.
    axis: Vector3<f64>,
    joint_origin: Vector3<f64>,
    /// Orientation of Cᵢ and position of its origin oᵢ.
    rotation: Matrix3<f64>,
    origin: Vector3<f64>,
    omega: Vector3<f64>,
    omega_dot: Vector3<f64>,
    /// Acceleration of oᵢ plus the upward gravity acceleration (so weight appears as inertia).
    accel: Vector3<f64>,
}

/// The motion of the base frame C0, in C0 coordinates: its angular velocity and
/// acceleration, and the acceleration of its origin with gravity's `+g` added (so weight
/// appears as inertia). A fixed, level base is [`BaseMotion::FIXED`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaseMotion {
    /// ω₀, rad/s.
    pub omega_rad_per_s: Vector3<f64>,
    /// ω̇₀, rad/s².
    pub omega_dot_rad_per_s2: Vector3<f64>,
    /// `a₀ − g` (gravity pointing down, so a base at rest has `+g` along up), m/s².
    pub accel_m_per_s2: Vector3<f64>,
}

impl BaseMotion {
    /// A base at rest and level: `a₀ = +g·Z0`.
    pub const FIXED: Self = Self {
        omega_rad_per_s: Vector3::new(0.0, 0.0, 0.0),
        omega_dot_rad_per_s2: Vector3::new(0.0, 0.0, 0.0),
        accel_m_per_s2: Vector3::new(0.0, 0.0, GRAVITY_M_PER_S2),
    };

    /// The motion of C0 on a base that rocks on its supports, as the simulator moves it: the
    /// base turned by `roll_pitch_rad` (about X_W, then Y_W) about its point O, turning at
    /// `rate_rad_per_s` and `accel_rad_per_s2` (the same two angles', about X_W and Y_W),
    /// O rising at `heave_accel_m_per_s2`, C0's origin `base_height_m` above O along the
    /// base's up `e_z`: with R the base's rotation, `r = R·h·e_z`,
    /// `ω₀ = Rᵀω`, `ω̇₀ = Rᵀα`, `a₀ = Rᵀ(z̈·e_z + α × r + ω × (ω × r) + g·e_z)`.
    pub fn on_supports(
        roll_pitch_rad: [f64; 2],
        rate_rad_per_s: [f64; 2],
        accel_rad_per_s2: [f64; 2],
        heave_accel_m_per_s2: f64,
        base_height_m: f64,
    ) -> Self {
        let rotation =
            nalgebra::Rotation3::from_euler_angles(roll_pitch_rad[0], roll_pitch_rad[1], 0.0);
        let omega = Vector3::new(rate_rad_per_s[0], rate_rad_per_s[1], 0.0);
        let alpha = Vector3::new(accel_rad_per_s2[0], accel_rad_per_s2[1], 0.0);
        let r = rotation * Vector3::new(0.0, 0.0, base_height_m);
        let accel = Vector3::new(0.0, 0.0, heave_accel_m_per_s2 + GRAVITY_M_PER_S2)
            + alpha.cross(&r)
            + omega.cross(&omega.cross(&r));
        let inverse = rotation.inverse();
        Self {
            omega_rad_per_s: inverse * omega,
            omega_dot_rad_per_s2: inverse * alpha,
            accel_m_per_s2: inverse * accel,
        }
    }
}

/// Forward recursion: `ωᵢ = ωᵢ₋₁ + z·q̇ᵢ`, `ω̇ᵢ = ω̇ᵢ₋₁ + z·q̈ᵢ + ωᵢ₋₁ × z·q̇ᵢ`,
/// `aᵢ = aᵢ₋₁ + ω̇ᵢ × r + ωᵢ × (ωᵢ × r)` with `r = oᵢ − oᵢ₋₁`, starting from the base's motion
/// (`a₀ = +g·Z0` for a fixed base).
fn link_states<const N: usize>(
    frames: &[IsometryMatrix3<f64>; N],
    motion: &JointMotion<N>,
    base: &BaseMotion,
) -> [LinkState; N] {
    let mut axis = Vector3::z();
    let mut joint_origin = Vector3::zeros();
    let mut omega = base.omega_rad_per_s;
    let mut omega_dot = base.omega_dot_rad_per_s2;
    let mut accel = base.accel_m_per_s2;
    let blank = LinkState {
        axis,
        joint_origin,
        rotation: Matrix3::identity(),
        origin: joint_origin,
        omega,
        omega_dot,
        accel,
    };
    let mut states = [blank; N];
    for (i, state) in states.iter_mut().enumerate() {
        let (qd, qdd) = (motion.qd_rad_per_s[i], motion.qdd_rad_per_s2[i]);
        let origin = frames[i].translation.vector;
        let r = origin - joint_origin;
        omega_dot += axis * qdd + omega.cross(&(axis * qd));
        omega += axis * qd;
        accel += omega_dot.cross(&r) + omega.cross(&omega.cross(&r));
        *state = LinkState {
            axis,
            joint_origin,
            rotation: frames[i].rotation.into_inner(),
            origin,
            omega,
            omega_dot,
            accel,
        };
        axis = frames[i].rotation * Vector3::z();
        joint_origin = origin;
    }
    states
}

/// Force and moment (about oᵢ) that link i's motion needs:
/// `F = m·a + ω̇ × h + ω × (ω × h)`, `M = I·ω̇ + ω × (I·ω) + h × a`, all in C0.
fn link_wrench(
    s: &LinkState,
    mass: f64,
    h_base: &Vector3<f64>,
    inertia_base: &Matrix3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let force = mass * s.accel + s.omega_dot.cross(h_base) + s.omega.cross(&s.omega.cross(h_base));
    let moment = inertia_base * s.omega_dot
        + s.omega.cross(&(inertia_base * s.omega))
        + h_base.cross(&s.accel);
    (force, moment)
}

/// The rigid-body model of a chain: `τ = D(q)q̈ + C(q,q̇)q̇ + g(q)`.
#[derive(Clone, Debug, PartialEq)]
pub struct RigidBody<const N: usize> {
    /// The chain.
    pub chain: DhChain<N>,
    /// Inertial parameters of links 1..=N.
    pub links: [InertialParameters; N],
}

impl<const N: usize> RigidBody<N> {
    /// From a machine description's links.
    pub fn from_links(chain: DhChain<N>, links: &[LinkInertia; N]) -> Self {
        Self {
            chain,
            links: links.each_ref().map(InertialParameters::from_link),
        }
    }

    /// From a parameter vector in the layout of [`DynamicRegressor`] (its first 10·N
    /// entries; any after them are not the rigid body's); `None` when it is shorter.
    pub fn from_parameters(chain: DhChain<N>, parameters: &[f64]) -> Option<Self> {
        if parameters.len() < PARAMETERS_PER_LINK * N {
            return None;
        }
        let links = std::array::from_fn(|i| {
            let mut p = [0.0; PARAMETERS_PER_LINK];
            p.copy_from_slice(&parameters[PARAMETERS_PER_LINK * i..PARAMETERS_PER_LINK * (i + 1)]);
            InertialParameters::from_array(&p)
        });
        Some(Self { chain, links })
    }

    /// The parameter vector in the layout of [`DynamicRegressor`], 10·N entries.
    pub fn parameters(&self) -> Vec<f64> {
        self.links.iter().flat_map(|l| l.to_array()).collect()
    }

    /// Standard deviations of a weak prior on [`Self::parameters`]: half a per-kind scale,
    /// the link mass for m and for each component of h (kg·m, about a metre of lever) and
    /// the largest inertia about the link origin for I.
    pub fn weak_prior_std(&self) -> Vec<f64> {
        self.links
            .iter()
            .flat_map(|link| {
                let mass = 0.5 * link.mass_kg.max(1.0);
                let inertia = 0.5 * link.inertia_about_origin_kg_m2.diagonal().max().max(1.0);
                [mass; 4].into_iter().chain([inertia; 6])
            })
            .collect()
    }

    /// Actuator torques by recursive Newton–Euler on a fixed, level base: the backward pass
    /// `fᵢ = Fᵢ + fᵢ₊₁`, `nᵢ = Mᵢ + nᵢ₊₁ + (oᵢ₊₁ − oᵢ) × fᵢ₊₁` (about oᵢ), then
    /// `τᵢ = zᵢ₋₁·(nᵢ + (oᵢ − oᵢ₋₁) × fᵢ) + τ_f,i`. N·m.
    pub fn torques(&self, motion: &JointMotion<N>) -> [f64; N] {
        self.torques_on_base(motion, &BaseMotion::FIXED).0
    }

    /// The same on a moving base, and the wrench the base must exert on link 1 for it —
    /// force and moment about the origin of C0, in C0 coordinates (the chain's push on the
    /// base is its opposite).
    pub fn torques_on_base(
        &self,
        motion: &JointMotion<N>,
        base: &BaseMotion,
    ) -> ([f64; N], Vector3<f64>, Vector3<f64>) {
        self.torques_on_base_at(&self.chain.frames(&motion.q_rad), motion, base)
    }

    /// [`Self::torques_on_base`] with the chain's frames at `motion.q_rad` already solved
    /// (several calls at one pose share them).
    pub fn torques_on_base_at(
        &self,
        frames: &[IsometryMatrix3<f64>; N],
        motion: &JointMotion<N>,
        base: &BaseMotion,
    ) -> ([f64; N], Vector3<f64>, Vector3<f64>) {
        let states = link_states(frames, motion, base);
        let mut torques = [0.0; N];
        let (mut force, mut moment) = (Vector3::zeros(), Vector3::zeros());
        let mut next_origin = Vector3::zeros();
        for i in (0..N).rev() {
            let s = &states[i];
            let p = &self.links[i];
            let h = s.rotation * p.first_moment_kg_m;
            let inertia = s.rotation * p.inertia_about_origin_kg_m2 * s.rotation.transpose();
            let (f, m) = link_wrench(s, p.mass_kg, &h, &inertia);
            moment = m + moment + (next_origin - s.origin).cross(&force);
            force += f;
            next_origin = s.origin;
            torques[i] = s
                .axis
                .dot(&(moment + (s.origin - s.joint_origin).cross(&force)));
        }
        // About o₀ = 0: the moment about o₁ moved by the whole chain's force.
        let moment_about_base = moment + next_origin.cross(&force);
        (torques, force, moment_about_base)
    }
}

impl<const N: usize> LoadModel<N> for RigidBody<N> {
    fn torques(&self, motion: &JointMotion<N>) -> SVector<f64, N> {
        SVector::from(RigidBody::torques(self, motion))
    }
}

/// The regressor of [`RigidBody`]: `τ = Y(q, q̇, q̈)·θ` with θ = the ten inertial parameters
/// of each link in turn; P = 10·N.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DynamicRegressor<const N: usize, const P: usize> {
    chain: DhChain<N>,
}

impl<const N: usize, const P: usize> DynamicRegressor<N, P> {
    /// `None` unless P = 10·N.
    pub fn new(chain: DhChain<N>) -> Option<Self> {
        (P == PARAMETERS_PER_LINK * N).then_some(Self { chain })
    }
}

/// Symmetric unit bases of the six inertia parameters, in the order Ixx, Ixy, Ixz, Iyy, Iyz, Izz.
fn inertia_basis(k: usize) -> Matrix3<f64> {
    let (r, c) = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)][k];
    let mut e = Matrix3::zeros();
    e[(r, c)] = 1.0;
    e[(c, r)] = 1.0;
    e
}

impl<const N: usize, const P: usize> Regressor<N, P> for DynamicRegressor<N, P> {
    fn regressor(&self, motion: &JointMotion<N>) -> SMatrix<f64, N, P> {
        self.regressor_on_base(motion, &BaseMotion::FIXED)
    }

    /// Column (i, k) holds the torques that unit parameter k of link i alone causes: its
    /// wrench `(F, M)` about oᵢ moved to each joint j ≤ i, `z_{j−1}·(M + (oᵢ − o_{j−1}) × F)`.
    fn regressor_on_base(&self, motion: &JointMotion<N>, base: &BaseMotion) -> SMatrix<f64, N, P> {
        let states = link_states(&self.chain.frames(&motion.q_rad), motion, base);
        let mut y = SMatrix::<f64, N, P>::zeros();
        let zero = Vector3::zeros();
        for (i, s) in states.iter().enumerate() {
            for k in 0..10 {
                let (force, moment) = match k {
                    0 => link_wrench(s, 1.0, &zero, &Matrix3::zeros()),
                    1..=3 => link_wrench(
                        s,
                        0.0,
                        &s.rotation.column(k - 1).into_owned(),
                        &Matrix3::zeros(),
                    ),
                    _ => link_wrench(
                        s,
                        0.0,
                        &zero,
                        &(s.rotation * inertia_basis(k - 4) * s.rotation.transpose()),
                    ),
                };
                for (j, joint) in states[..=i].iter().enumerate() {
                    y[(j, 10 * i + k)] = joint
                        .axis
                        .dot(&(moment + (s.origin - joint.joint_origin).cross(&force)));
                }
            }
        }
        y
    }
}
