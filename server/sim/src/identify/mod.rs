//! Load-model identification by recursive least squares (thesis 6.1.3) from recorded
//! joints and pressures: a CSV file `t,q1..qn,p_head1,p_rod1,…` (header required; columns
//! found by name, others ignored), an MCAP recording of `hydrotwin sim run` (topics
//! `/machine/joints` and `/machine/pressures`, the measured values, and the base's tilt on
//! `/machine/tip`), or samples in memory.
//!
//! The fit is the full model — rigid body on the recorded base, each actuator's friction and
//! force offset — with the description's parameters as a weak prior: the model evaluated on
//! the recorded angles (and base) smoothed by a narrow Gaussian (`derivative_smoothing_s`)
//! with its derivatives for rates and accelerations ([`GaussianKernel`]), its rows smoothed
//! by a wide one (`smoothing_s`) and the measured torques by both, so that the inertia's and
//! the base's rocking terms are filtered alike on both sides of `τ = Y·θ` (a sample that
//! cannot be read spoils the ±4σ around it); the static parameters (6.8 / 6.9) follow from
//! it. `--fit gravity` is the thesis's own estimator, the static regressor alone, for
//! recordings of poses held still. After the pass, the final estimate predicts every used
//! sample's joint torques:
//! `torque_error_rms_nm` is the RMS of `τ_measured − Y·P̂` per joint (in free motion, the
//! force the model would wrongly report). Each parameter's covariance comes from the
//! residuals themselves (a block sandwich), so that its error lies within a few σ.

mod fit;
mod read;
mod set;

use crate::failure::Failure;
use control_core::dynamics::{
    ACTUATOR_PARAMETERS, ActuatorTerms, DescribedDynamics, DynamicRegressor, ExcavatorGravity,
    FellerBuncherGravity, JointMotion, PARAMETERS_PER_LINK, Regressor, WithActuators,
};
use control_core::estimation::{Prior, RlsConfig};
use control_core::kinematics::DhChain;
use control_core::machine::{Actuator, Arm, LinkInertia, Machine};
use fit::fit;
use nalgebra::{SMatrix, SVector};
pub use read::{Samples, read_csv, read_mcap};
use serde_json::{Value, json};
pub use set::{IDENTIFIED_SET_FORMAT, IdentifiedSet, LoadModelChoice};
use std::path::PathBuf;

/// Which load model's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum IdentifyModel {
    /// τ = Y(q)·P (6.8 / 6.9).
    Static,
    /// τ = D(q)q̈ + C(q,q̇)q̇ + g(q) + each actuator's friction and offset.
    Dynamic,
}

/// Which model the recording is fitted with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum IdentifyFit {
    /// The rigid body and each actuator's `[F_v, F_c, F_0]`, from the joints' rates and
    /// accelerations; the static parameters follow from its first moments. Needs a
    /// recording of continuous motion.
    Full,
    /// The thesis's estimator: the static regressor alone on the recorded angles (for a
    /// recording of poses held still; in motion, inertia, friction and the transducers'
    /// offsets read as gravity).
    Gravity,
}

/// How to identify.
#[derive(Debug, Clone)]
pub struct IdentifyOptions {
    /// Which parameters.
    pub model: IdentifyModel,
    /// Fitted with which model.
    pub fit: IdentifyFit,
    /// Forgetting factor λ in (0, 1].
    pub forgetting: f64,
    /// Samples in the initial batch fit.
    pub batch: usize,
    /// Outlier threshold, in standard deviations of the predicted residual.
    pub outlier_threshold: f64,
    /// Width σ of the Gaussian that smooths the model's rows (and, with the next, the
    /// measured torques), s.
    pub smoothing_s: f64,
    /// Width σ_d of the Gaussian whose derivatives give the joints' and the base's rates and
    /// accelerations, s.
    pub derivative_smoothing_s: f64,
    /// Use every K-th sample (≥ 1); the smoothing still uses every sample.
    pub every: usize,
    /// Write the convergence trace here.
    pub trace: Option<PathBuf>,
}

impl Default for IdentifyOptions {
    /// Static from the full fit, λ = 1, a batch of 50, 5σ outliers, σ = 0.1 s and
    /// σ_d = 0.02 s, every sample, no trace.
    fn default() -> Self {
        Self {
            model: IdentifyModel::Static,
            fit: IdentifyFit::Full,
            forgetting: 1.0,
            batch: 50,
            outlier_threshold: 5.0,
            smoothing_s: SMOOTHING_S,
            derivative_smoothing_s: DERIVATIVE_SMOOTHING_S,
            every: 1,
            trace: None,
        }
    }
}

/// The smallest noise scale of a joint torque, N·m: far below any transducer's, far above
/// rounding (see [`RlsConfig::min_noise_std`]).
const MIN_TORQUE_NOISE_NM: f64 = 1.0;

/// Default width σ of the smoothing of the model's rows and the torques, s (it passes 82 %
/// at 1 Hz, 17 % at 3 Hz, 0.7 % at 5 Hz): it averages the transducers' noise and the
/// resolvers' steps, differenced twice, down beside the motion's torques, and keeps the
/// excitation (periods of 13 s and more). What it takes of the base's rocking on its tracks
/// (2–5 Hz) it takes from both sides.
pub const SMOOTHING_S: f64 = 0.1;

/// Default width σ_d of the Gaussian whose derivatives give the rates and accelerations, s:
/// narrow, so that the terms not linear in q̈ (Coriolis, friction's sign) see the motion
/// nearly as it was. With one wide Gaussian for both, a motion twice as fast left the swing
/// 4 kN·m unexplained on ideal sensors (50 N·m with this one); a flat window that derived
/// and smoothed with different filters left the feller-buncher's boom and stick 1–1.2 kN·m
/// unexplained at this excitation's speed.
pub const DERIVATIVE_SMOOTHING_S: f64 = 0.02;

/// Identifies `options.model` from `samples` of `machine`.
///
/// The full fit carries each actuator's `[F_v, F_c, F_0]` ([`ActuatorTerms`]) beside the
/// rigid body: friction and the transducers' force offsets act through the actuators'
/// levers, and a model without them, or without inertia, reads them as gravity (the
/// thesis's static fit of a moving recording is off by tens of per cent). The static
/// parameters are then the combination of the rigid body's that gravity sees,
/// `P = G·θ` with `G` from `Y_s(q)·G = Y_d(q, 0, 0)` over the joint ranges, and
/// `Σ_P = G·Σ_θ·Gᵀ`.
pub fn identify(
    machine: &Machine,
    recording: &Samples,
    options: &IdentifyOptions,
) -> Result<Value, Failure> {
    let reports = identify_all(machine, recording, options)?;
    Ok(match options.model {
        IdentifyModel::Static => reports.statics,
        IdentifyModel::Dynamic => reports.dynamic.unwrap_or(Value::Null),
    })
}

/// The reports of one fit: the static parameters and, from the full fit, the dynamic set.
pub struct Reports {
    /// The static parameters (6.8 / 6.9).
    pub statics: Value,
    /// The full model's set; `None` from `--fit gravity`.
    pub dynamic: Option<Value>,
}

/// [`identify`] with both reports of the one fit.
pub fn identify_all(
    machine: &Machine,
    recording: &Samples,
    options: &IdentifyOptions,
) -> Result<Reports, Failure> {
    let config = RlsConfig {
        forgetting_factor: options.forgetting,
        batch_samples: options.batch,
        outlier_threshold: options.outlier_threshold,
        min_noise_std: MIN_TORQUE_NOISE_NM,
        ..RlsConfig::default()
    };
    for (flag, width) in [
        ("--smoothing-s", options.smoothing_s),
        ("--derivative-smoothing-s", options.derivative_smoothing_s),
    ] {
        if !(width.is_finite() && width > 0.0) {
            return Err(Failure::usage(format!(
                "{flag} {width}: expected a width in seconds above 0"
            )));
        }
    }
    let p = |i| format!("P{i}");
    match (machine.arm, options.fit) {
        (_, IdentifyFit::Gravity) if options.model == IdentifyModel::Dynamic => {
            Err(Failure::usage(
                "--fit gravity identifies only the static model (its regressor has no inertia)",
            ))
        }
        (Arm::Excavator(arm), IdentifyFit::Gravity) => {
            let own = ExcavatorGravity::parameters(arm.chain(), &links::<4>(machine)?);
            let layout = Layout::own((1..=6).map(p).collect(), own.as_slice());
            gravity_only::<4, 6, _>(
                machine,
                recording,
                options,
                config,
                ExcavatorGravity,
                layout,
            )
        }
        (Arm::FellerBuncher(arm), IdentifyFit::Gravity) => {
            let own = FellerBuncherGravity::parameters(arm.chain(), &links::<5>(machine)?)
                .map_err(|e| Failure::input("machine_description", e.to_string()))?;
            let layout = Layout::own((1..=7).map(p).collect(), own.as_slice());
            gravity_only::<5, 7, _>(
                machine,
                recording,
                options,
                config,
                FellerBuncherGravity,
                layout,
            )
        }
        (Arm::Excavator(arm), IdentifyFit::Full) => {
            let own = ExcavatorGravity::parameters(arm.chain(), &links::<4>(machine)?);
            full::<4, 40, 52, 6, _>(
                machine,
                recording,
                options,
                config,
                *arm.chain(),
                ExcavatorGravity,
                Layout::own((1..=6).map(p).collect(), own.as_slice()),
            )
        }
        (Arm::FellerBuncher(arm), IdentifyFit::Full) => {
            let own = FellerBuncherGravity::parameters(arm.chain(), &links::<5>(machine)?)
                .map_err(|e| Failure::input("machine_description", e.to_string()))?;
            full::<5, 50, 65, 7, _>(
                machine,
                recording,
                options,
                config,
                *arm.chain(),
                FellerBuncherGravity,
                Layout::own((1..=7).map(p).collect(), own.as_slice()),
            )
        }
    }
}

/// The thesis's fit: the static regressor `gravity` alone (S parameters), at rest.
fn gravity_only<const N: usize, const S: usize, G: Regressor<N, S>>(
    machine: &Machine,
    recording: &Samples,
    options: &IdentifyOptions,
    config: RlsConfig,
    gravity: G,
    layout: Layout,
) -> Result<Reports, Failure> {
    let fit = fit::<N, S, _>(machine, recording, options, config, &gravity, &layout, None)?;
    Ok(Reports {
        statics: fit.report(
            IdentifyModel::Static,
            options,
            machine,
            &layout,
            fit.estimate,
            fit.covariance,
            |_, m| gravity.regressor(&m.motion),
        ),
        dynamic: None,
    })
}

/// The full fit (I inertial parameters, Q with the actuators'), reported as the dynamic
/// set and as the S static parameters of `gravity` that follow from it.
fn full<const N: usize, const I: usize, const Q: usize, const S: usize, G: Regressor<N, S>>(
    machine: &Machine,
    recording: &Samples,
    options: &IdentifyOptions,
    config: RlsConfig,
    chain: DhChain<N>,
    gravity: G,
    statics: Layout,
) -> Result<Reports, Failure> {
    let described = DescribedDynamics::<N>::new(machine, chain).ok_or_else(count)?;
    let layout = Layout::full(&described);
    let inertial = DynamicRegressor::<N, I>::new(chain).ok_or_else(count)?;
    let regressor = WithActuators::<_, N, I>::new(inertial, terms(machine)?);
    let prior = layout.prior::<Q>();
    let fit = fit::<N, Q, _>(
        machine, recording, options, config, &regressor, &layout, prior,
    )?;
    let g = gravity_map::<N, I, S, _>(machine, inertial, &gravity)?;
    let theta = fit.estimate.fixed_rows::<I>(0).into_owned();
    let sigma = fit.covariance.fixed_view::<I, I>(0, 0).into_owned();
    Ok(Reports {
        statics: fit.report(
            IdentifyModel::Static,
            options,
            machine,
            &statics,
            g * theta,
            g * sigma * g.transpose(),
            |_, m| gravity.regressor(&m.motion),
        ),
        dynamic: Some({
            let mut report = fit.report(
                IdentifyModel::Dynamic,
                options,
                machine,
                &layout,
                fit.estimate,
                fit.covariance,
                |n, _| fit.rows[n],
            );
            let base = base_parameters::<N, I>(machine, &inertial, &layout.names);
            let described: Vec<f64> = layout.described[..I]
                .iter()
                .map(|d| d.unwrap_or(0.0))
                .collect();
            let described = nalgebra::DVector::from_vec(described);
            let theta = nalgebra::DVector::from_column_slice(theta.as_slice());
            let sigma = nalgebra::DMatrix::from_column_slice(I, I, sigma.as_slice());
            let (estimate, truth) = (&base.map * theta, &base.map * described);
            let variance = (&base.map * sigma * base.map.transpose()).diagonal();
            let rows: Vec<Value> = (0..base.names.len())
                .map(|j| {
                    let std = variance[j].max(0.0).sqrt();
                    let error = estimate[j] - truth[j];
                    json!({
                        "name": base.names[j],
                        "leading": layout.names[base.leading[j]],
                        "estimate": estimate[j],
                        "std": std,
                        "described": truth[j],
                        "error": error,
                        "relative_error": (truth[j] != 0.0).then(|| error / truth[j].abs()),
                        "error_over_std": error / std.max(f64::MIN_POSITIVE),
                    })
                })
                .collect();
            if let Some(object) = report.as_object_mut() {
                object.insert("base_parameters".into(), Value::Array(rows));
            }
            report
        }),
    })
}

/// The identifiable combinations of the rigid body's parameters (its base parameters) and
/// the map from all of them: `b = K·θ`, one row per base parameter, named after its leading
/// parameter and the others it absorbs.
struct BaseParameters {
    names: Vec<String>,
    map: nalgebra::DMatrix<f64>,
    /// The parameter of each row's leading column.
    leading: Vec<usize>,
}

/// [`BaseParameters`] of the rigid body's regressor, by pivoted Gram–Schmidt on its columns
/// (scaled to unit norm) over motions spread through the joint ranges, rates and
/// accelerations: a column that adds less than 1e-6 of its norm to the span of the chosen
/// ones depends on them, `Y_D = Y_B·β`, and `b = θ_B + β·θ_D` (Gautier's numerical base
/// parameters). Which combinations a recording determines is its excitation's business;
/// these are the ones any motion could.
fn base_parameters<const N: usize, const I: usize>(
    machine: &Machine,
    inertial: &DynamicRegressor<N, I>,
    names: &[String],
) -> BaseParameters {
    let mut state = 0x9e37_79b9_7f4a_7c15_u64;
    let mut uniform = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let samples = 200;
    let mut w = nalgebra::DMatrix::<f64>::zeros(samples * N, I);
    for k in 0..samples {
        let mut motion = JointMotion::at_rest([0.0; N]);
        for j in 0..N {
            let limit = &machine.joints[j].limit;
            motion.q_rad[j] = if limit.continuous {
                std::f64::consts::TAU * uniform()
            } else {
                limit.min_rad + (limit.max_rad - limit.min_rad) * uniform()
            };
            motion.qd_rad_per_s[j] = 2.0 * uniform() - 1.0;
            motion.qdd_rad_per_s2[j] = 4.0 * uniform() - 2.0;
        }
        let y = inertial.regressor(&motion);
        for r in 0..N {
            for c in 0..I {
                w[(k * N + r, c)] = y[(r, c)];
            }
        }
    }
    // A column within rounding of zero (link 1's mass and first moment under a vertical
    // swing axis) names a parameter no motion shows.
    let largest = (0..I).map(|c| w.column(c).norm()).fold(0.0, f64::max);
    let scale: Vec<f64> = (0..I)
        .map(|c| w.column(c).norm())
        .map(|n| if n > 1e-9 * largest { n } else { 0.0 })
        .collect();
    let mut residual = w.clone();
    for (c, s) in scale.iter().enumerate() {
        if *s > 0.0 {
            residual.column_mut(c).scale_mut(1.0 / s);
        }
    }
    let scaled = residual.clone();
    let mut chosen: Vec<usize> = Vec::new();
    loop {
        // The largest residual leads; of columns within rounding of it (one combination
        // seen from several parameters) the last, so that an ulp does not pick the name.
        let norms: Vec<(usize, f64)> = (0..I)
            .filter(|c| !chosen.contains(c) && scale[*c] > 0.0)
            .map(|c| (c, residual.column(c).norm()))
            .collect();
        let largest_residual = norms.iter().map(|n| n.1).fold(0.0, f64::max);
        let next = norms
            .into_iter()
            .rfind(|(_, n)| *n >= largest_residual * (1.0 - 1e-9));
        let Some((c, norm)) = next.filter(|(_, n)| *n > 1e-6) else {
            break;
        };
        chosen.push(c);
        let q = residual.column(c) / norm;
        for k in 0..I {
            let along = q.dot(&residual.column(k));
            let mut column = residual.column_mut(k);
            column.axpy(-along, &q, 1.0);
        }
    }
    chosen.sort_unstable();
    let dependent: Vec<usize> = (0..I)
        .filter(|c| !chosen.contains(c) && scale[*c] > 0.0)
        .collect();
    let basis = scaled.select_columns(&chosen);
    let rest = scaled.select_columns(&dependent);
    let beta = (basis.transpose() * &basis)
        .cholesky()
        .map(|c| c.solve(&(basis.transpose() * &rest)))
        .unwrap_or_else(|| nalgebra::DMatrix::zeros(chosen.len(), dependent.len()));
    let mut map = nalgebra::DMatrix::<f64>::zeros(chosen.len(), I);
    let mut base_names = Vec::with_capacity(chosen.len());
    for (j, &b) in chosen.iter().enumerate() {
        map[(j, b)] = 1.0;
        let mut name = names[b].clone();
        for (k, &d) in dependent.iter().enumerate() {
            let coefficient = beta[(j, k)] * scale[d] / scale[b];
            if coefficient.abs() > 1e-9 {
                map[(j, d)] = coefficient;
                let sign = if coefficient < 0.0 { '−' } else { '+' };
                name += &format!(" {sign} {:.4}·{}", coefficient.abs(), names[d]);
            }
        }
        base_names.push(name);
    }
    BaseParameters {
        names: base_names,
        map,
        leading: chosen,
    }
}

/// G with `Y_s(q)·G = Y_d(q, 0, 0)`: the static parameters as a linear map of the inertial
/// ones, by least squares over poses spread through the joint ranges (exact where the
/// static regressor spans gravity, as (6.8) does; for (6.9) while the head's centre of mass
/// lies in the arm's plane).
fn gravity_map<const N: usize, const I: usize, const S: usize, G: Regressor<N, S>>(
    machine: &Machine,
    inertial: DynamicRegressor<N, I>,
    gravity: &G,
) -> Result<SMatrix<f64, S, I>, Failure> {
    let (mut normal, mut cross) = (SMatrix::<f64, S, S>::zeros(), SMatrix::<f64, S, I>::zeros());
    // A Halton-like spread: joint j at the fractional part of k·φ_j through its range.
    let golden = [0.618_034, 0.414_214, 0.732_051, 0.236_068, 0.645_751];
    for k in 0..400 {
        let q: [f64; N] = std::array::from_fn(|j| {
            let limit = &machine.joints[j].limit;
            let u = (k as f64 * golden[j % golden.len()]).fract();
            if limit.continuous {
                std::f64::consts::TAU * u
            } else {
                limit.min_rad + (limit.max_rad - limit.min_rad) * u
            }
        });
        let motion = JointMotion::at_rest(q);
        let (ys, yd) = (gravity.regressor(&motion), inertial.regressor(&motion));
        normal += ys.transpose() * ys;
        cross += ys.transpose() * yd;
    }
    normal.cholesky().map(|c| c.solve(&cross)).ok_or_else(|| {
        Failure::input(
            "identification",
            "internal: the static regressor is singular over the joint ranges",
        )
    })
}

fn count() -> Failure {
    Failure::input(
        "identification",
        "internal: the dynamic model's parameter count does not match the joints",
    )
}

/// A parameter vector's names, what the machine file says of each (`None` for the
/// transducers' offsets, which it does not know) and, for a model with a prior, its
/// standard deviations.
struct Layout {
    names: Vec<String>,
    described: Vec<Option<f64>>,
    prior_std: Option<Vec<f64>>,
}

impl Layout {
    /// A model's own parameters, without a prior.
    fn own(names: Vec<String>, described: &[f64]) -> Self {
        Self {
            names,
            described: described.iter().copied().map(Some).collect(),
            prior_std: None,
        }
    }

    /// The full model's parameters, [`DescribedDynamics::parameters`]: the rigid body's,
    /// then `[F_v, F_c, F_0]` per actuator, with its weak prior.
    fn full<const N: usize>(described: &DescribedDynamics<N>) -> Self {
        let mut names = inertial_names(N);
        names.extend((1..=N).flat_map(|a| {
            [
                format!("actuator{a}.viscous"),
                format!("actuator{a}.coulomb"),
                format!("actuator{a}.offset"),
            ]
        }));
        let offset = |i: usize| {
            i >= PARAMETERS_PER_LINK * N
                && (i - PARAMETERS_PER_LINK * N) % ACTUATOR_PARAMETERS == ACTUATOR_PARAMETERS - 1
        };
        Self {
            names,
            described: described
                .parameters()
                .into_iter()
                .enumerate()
                .map(|(i, v)| (!offset(i)).then_some(v))
                .collect(),
            prior_std: Some(described.weak_prior_std()),
        }
    }

    /// The prior: the machine file's values (0 for the offsets, which it does not know) with
    /// its standard deviations.
    fn prior<const P: usize>(&self) -> Option<Prior<P>> {
        let std = self.prior_std.as_ref()?;
        Some(Prior {
            mean: SVector::from_fn(|i, _| self.described[i].unwrap_or(0.0)),
            variance: SVector::from_fn(|i, _| std[i] * std[i]),
        })
    }
}

/// Names in the layout of the dynamic regressor's inertial part.
fn inertial_names(dof: usize) -> Vec<String> {
    let inertial = [
        "m", "hx", "hy", "hz", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz",
    ];
    (1..=dof)
        .flat_map(|i| inertial.iter().map(move |p| format!("link{i}.{p}")))
        .collect()
}

fn terms<const N: usize>(machine: &Machine) -> Result<[ActuatorTerms; N], Failure> {
    let actuators: [Actuator; N] =
        machine.actuators.clone().try_into().map_err(|_| {
            Failure::input("machine_description", "one actuator per joint expected")
        })?;
    Ok(actuators.map(ActuatorTerms::new))
}

fn links<const N: usize>(machine: &Machine) -> Result<[LinkInertia; N], Failure> {
    <[LinkInertia; N]>::try_from(machine.links.clone())
        .map_err(|_| Failure::input("machine_description", "one link per joint expected"))
}

#[cfg(test)]
mod tests {
    #![allow(
        clippy::unwrap_used,
        reason = "test code: a panic is the failure report"
    )]
    use super::*;

    /// The base parameters lose nothing: for any parameters θ and any motion, the rigid
    /// body's torques are those of its base parameters alone, `Y·θ = Y_B·(K·θ)`.
    #[test]
    fn the_base_parameters_give_every_torque_the_full_set_gives() {
        let machine = crate::machines::load("excavator-cat215").unwrap();
        let Arm::Excavator(arm) = machine.arm else {
            panic!("excavator")
        };
        let inertial = DynamicRegressor::<4, 40>::new(*arm.chain()).unwrap();
        let names: Vec<String> = (0..40).map(|i| format!("p{i}")).collect();
        let base = base_parameters::<4, 40>(&machine, &inertial, &names);
        assert!(
            base.names.len() < 40 && base.names.len() > 10,
            "{}",
            base.names.len()
        );
        let theta = nalgebra::DVector::from_fn(40, |i, _| ((i * 7919) % 113) as f64 - 50.0);
        let b = &base.map * &theta;
        for k in 0..20 {
            let t = f64::from(k);
            let motion = JointMotion {
                q_rad: [0.3 * t, 0.4 + 0.01 * t, -1.5 + 0.02 * t, -0.6 + 0.03 * t],
                qd_rad_per_s: [0.2, -0.1 * t.sin(), 0.3, 0.05 * t],
                qdd_rad_per_s2: [0.5 * t.cos(), 0.2, -0.4, 0.1],
            };
            let y = inertial.regressor(&motion);
            for r in 0..4 {
                let full: f64 = (0..40).map(|c| y[(r, c)] * theta[c]).sum();
                let reduced: f64 = base
                    .leading
                    .iter()
                    .enumerate()
                    .map(|(j, &c)| y[(r, c)] * b[j])
                    .sum();
                assert!(
                    (full - reduced).abs() <= 1e-6 * full.abs().max(1.0),
                    "joint {r}: {full} vs {reduced}"
                );
            }
        }
    }
}
