//! The free-motion model a contact-force estimate subtracts from the actuators' torques, and
//! the filter that keeps what it is fed in phase.
//!
//! The thesis estimates with the static model `τ = g(q)` (6.5–6.9) and names the dynamic one
//! as further work: with it the arm's inertia, Coriolis and friction no longer read as
//! contact. [`DescribedDynamics`] is that model from the machine file: the rigid body of
//! [`RigidBody`] plus each actuator's friction, `τ = D(q)q̈ + C(q,q̇)q̇ + g(q) + τ_f(q, q̇)`.

use super::{
    ACTUATOR_PARAMETERS, ActuatorTerms, ExcavatorGravity, FellerBuncherGravity, JointMotion,
    LoadModel, PARAMETERS_PER_LINK, Parameterised, Regressor, RigidBody,
};
use crate::kinematics::{DhChain, Excavator, FellerBuncher};
use crate::machine::{LinkInertia, Machine};
use nalgebra::SVector;

/// Which free-motion model a session or scenario estimates the contact force with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum FreeMotion {
    /// `τ = g(q)`, the thesis's (6.5–6.9).
    Static,
    /// `τ = D(q)q̈ + C(q,q̇)q̇ + g(q) + τ_f` ([`DescribedDynamics`]), the default.
    #[default]
    Dynamic,
}

impl FreeMotion {
    /// Every model with its name.
    pub const ALL: [(&'static str, Self); 2] =
        [("static", Self::Static), ("dynamic", Self::Dynamic)];

    /// The model called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().find(|(n, _)| *n == name).map(|(_, m)| *m)
    }

    /// [`Self::from_name`], or why `name` is none.
    pub fn parse(name: &str) -> Result<Self, String> {
        Self::from_name(name).ok_or_else(|| format!("{name:?}: expected dynamic or static"))
    }

    /// The other kind.
    pub fn other(self) -> Self {
        match self {
            Self::Static => Self::Dynamic,
            Self::Dynamic => Self::Static,
        }
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Static => "static",
            Self::Dynamic => "dynamic",
        }
    }

    /// This model of the excavator `machine` with its `arm`, from the machine file's
    /// parameters; `None` unless the machine has four links, actuators and drives.
    pub fn excavator(self, machine: &Machine, arm: &Excavator) -> Option<Box<dyn LoadModel<4>>> {
        self.excavator_with(machine, arm, None)
    }

    /// The same with `identified` parameters instead of the machine file's (P1…P6 for the
    /// static model, the layout of [`DescribedDynamics::from_parameters`] for the dynamic
    /// one); `None` also when their count does not fit.
    pub fn excavator_with(
        self,
        machine: &Machine,
        arm: &Excavator,
        identified: Option<&[f64]>,
    ) -> Option<Box<dyn LoadModel<4>>> {
        self.build(machine, *arm.chain(), ExcavatorGravity, identified, || {
            let links: [LinkInertia; 4] = machine.links.clone().try_into().ok()?;
            Some(ExcavatorGravity::parameters(arm.chain(), &links))
        })
    }

    /// The same for the feller-buncher; `None` also when its links are not in the static
    /// regressor's form (6.9 needs cy5 = 0).
    pub fn feller_buncher(
        self,
        machine: &Machine,
        arm: &FellerBuncher,
    ) -> Option<Box<dyn LoadModel<5>>> {
        self.feller_buncher_with(machine, arm, None)
    }

    /// [`Self::feller_buncher`] with `identified` parameters (P1…P7 or the dynamic layout).
    pub fn feller_buncher_with(
        self,
        machine: &Machine,
        arm: &FellerBuncher,
        identified: Option<&[f64]>,
    ) -> Option<Box<dyn LoadModel<5>>> {
        self.build(
            machine,
            *arm.chain(),
            FellerBuncherGravity,
            identified,
            || {
                let links: [LinkInertia; 5] = machine.links.clone().try_into().ok()?;
                FellerBuncherGravity::parameters(arm.chain(), &links).ok()
            },
        )
    }

    /// This model on `chain` with the static regressor `gravity`: from `identified`
    /// parameters when given, else from the machine file (`described` for the static ones).
    fn build<const N: usize, const P: usize, R: Regressor<N, P> + Send + Sync + 'static>(
        self,
        machine: &Machine,
        chain: DhChain<N>,
        gravity: R,
        identified: Option<&[f64]>,
        described: impl FnOnce() -> Option<SVector<f64, P>>,
    ) -> Option<Box<dyn LoadModel<N>>> {
        Some(match (self, identified) {
            (Self::Static, None) => Box::new(Parameterised {
                model: gravity,
                parameters: described()?,
            }),
            (Self::Static, Some(p)) => Box::new(Parameterised {
                model: gravity,
                parameters: SVector::<f64, P>::from_column_slice(exactly(p, P)?),
            }),
            (Self::Dynamic, None) => Box::new(DescribedDynamics::new(machine, chain)?),
            (Self::Dynamic, Some(p)) => {
                Box::new(DescribedDynamics::from_parameters(machine, chain, p)?)
            }
        })
    }
}

/// `p` when it has `n` entries, all finite.
fn exactly(p: &[f64], n: usize) -> Option<&[f64]> {
    (p.len() == n && p.iter().all(|v| v.is_finite())).then_some(p)
}

/// The machine's free-motion dynamics: a rigid body and each actuator's terms,
/// `τ = D(q)q̈ + C(q,q̇)q̇ + g(q) + τ_a(q, q̇)` (Newton–Euler, 6.3, plus [`ActuatorTerms`]),
/// from the machine file ([`Self::new`]: its friction, no offset) or an identified set
/// ([`Self::from_parameters`]).
#[derive(Clone, Debug, PartialEq)]
pub struct DescribedDynamics<const N: usize> {
    body: RigidBody<N>,
    actuators: [(ActuatorTerms, [f64; ACTUATOR_PARAMETERS]); N],
}

impl<const N: usize> DescribedDynamics<N> {
    /// From `machine`'s links, actuators and drives on `chain`; `None` unless each has N.
    pub fn new(machine: &Machine, chain: DhChain<N>) -> Option<Self> {
        let links: [LinkInertia; N] = machine.links.clone().try_into().ok()?;
        let parameters: Vec<f64> = RigidBody::from_links(chain, &links)
            .parameters()
            .into_iter()
            .chain(
                machine
                    .drives
                    .iter()
                    .flat_map(|d| [d.viscous_friction, d.coulomb_friction, 0.0]),
            )
            .collect();
        Self::from_parameters(machine, chain, &parameters)
    }

    /// From a parameter vector in the layout of `WithActuators<DynamicRegressor>`: ten
    /// inertial parameters per link, then `[F_v, F_c, F_0]` per actuator (13·N); `None`
    /// unless it has that length, all finite, and `machine` N actuators.
    pub fn from_parameters(
        machine: &Machine,
        chain: DhChain<N>,
        parameters: &[f64],
    ) -> Option<Self> {
        let inertial = PARAMETERS_PER_LINK * N;
        exactly(parameters, (PARAMETERS_PER_LINK + ACTUATOR_PARAMETERS) * N)?;
        if machine.actuators.len() != N {
            return None;
        }
        Some(Self {
            body: RigidBody::from_parameters(chain, &parameters[..inertial])?,
            actuators: std::array::from_fn(|j| {
                let at = inertial + ACTUATOR_PARAMETERS * j;
                (
                    ActuatorTerms::new(machine.actuators[j].clone()),
                    [parameters[at], parameters[at + 1], parameters[at + 2]],
                )
            }),
        })
    }
}

impl<const N: usize> DescribedDynamics<N> {
    /// The parameter vector, in the layout of [`Self::from_parameters`].
    pub fn parameters(&self) -> Vec<f64> {
        let mut out = self.body.parameters();
        out.extend(self.actuators.iter().flat_map(|(_, p)| *p));
        out
    }

    /// Standard deviations of a weak prior on [`Self::parameters`]: the rigid body's
    /// ([`RigidBody::weak_prior_std`]), then [`ACTUATOR_PRIOR_STD`] per actuator.
    pub fn weak_prior_std(&self) -> Vec<f64> {
        let mut out = self.body.weak_prior_std();
        out.extend((0..N).flat_map(|_| ACTUATOR_PRIOR_STD));
        out
    }
}

/// Prior standard deviations of each actuator's `[F_v, F_c, F_0]` in identification:
/// 5·10⁴ N·s/m, 5 kN and 5 kN at a rod (N·m·s/rad and N·m at the swing motor) — a few
/// times what the machines have.
pub const ACTUATOR_PRIOR_STD: [f64; ACTUATOR_PARAMETERS] = [5e4, 5e3, 1.4e3];

impl<const N: usize> LoadModel<N> for DescribedDynamics<N> {
    fn torques(&self, motion: &JointMotion<N>) -> SVector<f64, N> {
        let rigid = self.body.torques(motion);
        SVector::from_fn(|j, _| {
            let (terms, parameters) = &self.actuators[j];
            rigid[j] + terms.torque_nm(motion.q_rad[j], motion.qd_rad_per_s[j], parameters)
        })
    }
}

/// A critically damped second-order low-pass, `H(s) = ω²/(s + ω)²`, as a state-variable
/// filter: it gives a signal's filtered value, rate and acceleration from one state, all with
/// the same phase, and the same `H` on the actuator pressures keeps torques and motion in
/// phase (the estimate lags by about `2/ω`, but never reads its own lag as force).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StateVariableFilter {
    omega_rad_per_s: f64,
    value: f64,
    rate: f64,
    accel: f64,
}

impl StateVariableFilter {
    /// At rest at `value`, with corner `omega_rad_per_s`.
    pub fn at_rest(value: f64, omega_rad_per_s: f64) -> Self {
        Self {
            omega_rad_per_s,
            value,
            rate: 0.0,
            accel: 0.0,
        }
    }

    /// Advances by `dt_s` towards the input whose distance from the filtered value is
    /// `error = input − value` (so that a wrapping angle passes its wrapped difference):
    /// `ẍ_f = ω²·error − 2ω·ẋ_f`, semi-implicit Euler (exact at rest, stable for ω·dt < 1).
    pub fn step_error(&mut self, error: f64, dt_s: f64) {
        let w = self.omega_rad_per_s;
        self.accel = w * w * error - 2.0 * w * self.rate;
        self.rate += self.accel * dt_s;
        self.value += self.rate * dt_s;
    }

    /// [`Self::step_error`] for an input that does not wrap.
    pub fn step(&mut self, input: f64, dt_s: f64) {
        self.step_error(input - self.value, dt_s);
    }

    /// The filtered value.
    pub fn value(&self) -> f64 {
        self.value
    }

    /// Its rate.
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// Its acceleration.
    pub fn accel(&self) -> f64 {
        self.accel
    }
}

#[cfg(test)]
mod tests {
    use super::StateVariableFilter;

    /// What the filter gives of q and of a pure inertia's torque `τ = I·q̈` agree: the filtered
    /// τ is I times the filtered q̈ (in phase), while the raw τ leads it — the error that
    /// reads as phantom force.
    #[test]
    fn one_filter_keeps_torque_and_acceleration_in_phase() {
        let (inertia, dt, omega) = (1e4, 1e-3, 20.0);
        let q = |t: f64| (3.0 * t).sin() + 0.5 * (7.0 * t).sin();
        let qdd = |t: f64| -9.0 * (3.0 * t).sin() - 24.5 * (7.0 * t).sin();
        let mut on_q = StateVariableFilter::at_rest(q(0.0), omega);
        let mut on_tau = StateVariableFilter::at_rest(inertia * qdd(0.0), omega);
        let (mut in_phase, mut raw, mut scale) = (0.0_f64, 0.0_f64, 0.0_f64);
        for k in 1..=10_000 {
            let t = k as f64 * dt;
            on_q.step(q(t), dt);
            on_tau.step(inertia * qdd(t), dt);
            if t > 2.0 {
                in_phase = in_phase.max((on_tau.value() - inertia * on_q.accel()).abs());
                raw = raw.max((inertia * qdd(t) - inertia * on_q.accel()).abs());
                scale = scale.max((inertia * qdd(t)).abs());
            }
        }
        assert!(in_phase < 0.02 * scale, "in phase: {in_phase} of {scale}");
        assert!(raw > 0.3 * scale, "out of phase: {raw} of {scale}");
    }
}
