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

use crate::failure::Failure;
use crate::record;
use crate::topics::{self, Message, Topic};
use control_core::dynamics::{
    ACTUATOR_PARAMETERS, ActuatorTerms, BaseMotion, DescribedDynamics, DynamicRegressor,
    ExcavatorGravity, FellerBuncherGravity, FreeMotion, JointMotion, PARAMETERS_PER_LINK,
    Regressor, WithActuators,
};
use control_core::estimation::{Prior, Rls, RlsConfig, RlsError, RlsStats, RlsUpdate};
use control_core::kinematics::DhChain;
use control_core::machine::{Actuator, Arm, LinkInertia, Machine};
use control_core::signal::GaussianKernel;
use nalgebra::{SMatrix, SVector};
use serde_json::{Value, json};
use std::io::Write;
use std::path::{Path, PathBuf};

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

/// Recorded samples: one entry per sample, `line` naming it in messages (a CSV line, an MCAP
/// message number).
#[derive(Debug, Clone, Default)]
pub struct Samples {
    /// Where each sample came from.
    pub line: Vec<usize>,
    /// Time, s (increasing).
    pub t_s: Vec<f64>,
    /// Joint angles, rad.
    pub q_rad: Vec<Vec<f64>>,
    /// `[head, rod]` pressures per joint, Pa.
    pub pressures_pa: Vec<Vec<[f64; 2]>>,
    /// The base's `[roll, pitch, heave]` (rad, rad, m; as [`control_core::sim::BaseTilt`])
    /// per sample, where the recording has it (an inclinometer on the upper structure, the
    /// simulator's base); without it the base counts as level and fixed.
    pub base: Option<Vec<[f64; 3]>>,
}

/// Reads a CSV recording; columns `base_roll,base_pitch,base_heave` (rad, rad, m), when all
/// three are there, give the base's tilt.
pub fn read_csv(path: &Path, dof: usize) -> Result<Samples, Failure> {
    let name = path.display();
    let text = std::fs::read_to_string(path)
        .map_err(|e| Failure::input("input", format!("{name}: {e}")))?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(Failure::input(
            "input",
            format!("{name}: empty file; the first line must be a header"),
        ));
    };
    let columns: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut wanted = vec!["t".to_owned()];
    wanted.extend((1..=dof).map(|j| format!("q{j}")));
    for j in 1..=dof {
        wanted.extend([format!("p_head{j}"), format!("p_rod{j}")]);
    }
    let mut index = Vec::with_capacity(wanted.len());
    for w in &wanted {
        let Some(i) = columns.iter().position(|c| c == w) else {
            return Err(Failure::input(
                "input",
                format!(
                    "{name}: line 1: the header has no column {w:?} (needs {})",
                    wanted.join(",")
                ),
            ));
        };
        index.push(i);
    }
    let base_columns: Option<Vec<usize>> = ["base_roll", "base_pitch", "base_heave"]
        .iter()
        .map(|w| columns.iter().position(|c| c == w))
        .collect();
    if let Some(found) = &base_columns {
        wanted.extend(["base_roll", "base_pitch", "base_heave"].map(str::to_owned));
        index.extend(found);
    }
    let mut recording = Samples {
        base: base_columns.as_ref().map(|_| Vec::new()),
        ..Samples::default()
    };
    for (n, line) in lines {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let mut values = Vec::with_capacity(index.len());
        for (w, &i) in wanted.iter().zip(&index) {
            let field = fields.get(i).ok_or_else(|| {
                Failure::input(
                    "input",
                    format!(
                        "{name}: line {}: {} fields, no value for {w:?}",
                        n + 1,
                        fields.len()
                    ),
                )
            })?;
            let value: f64 = field.parse().map_err(|_| {
                Failure::input(
                    "input",
                    format!("{name}: line {}: {w} = {field:?} is not a number", n + 1),
                )
            })?;
            if !value.is_finite() {
                return Err(Failure::input(
                    "input",
                    format!("{name}: line {}: {w} = {field} is not finite", n + 1),
                ));
            }
            values.push(value);
        }
        if let Some(previous) = recording.t_s.last()
            && values[0] <= *previous
        {
            return Err(Failure::input(
                "input",
                format!(
                    "{name}: line {}: t = {} does not increase (previous {previous})",
                    n + 1,
                    values[0]
                ),
            ));
        }
        recording.line.push(n + 1);
        recording.t_s.push(values[0]);
        recording.q_rad.push(values[1..=dof].to_vec());
        recording.pressures_pa.push(
            (0..dof)
                .map(|j| [values[1 + dof + 2 * j], values[2 + dof + 2 * j]])
                .collect(),
        );
        if let Some(base) = recording.base.as_mut() {
            let at = 1 + 3 * dof;
            base.push([values[at], values[at + 1], values[at + 2]]);
        }
    }
    if recording.t_s.is_empty() {
        return Err(Failure::input(
            "input",
            format!("{name}: no data lines after the header"),
        ));
    }
    Ok(recording)
}

/// Reads an MCAP recording of `hydrotwin sim run`: the measured values of `/machine/joints`
/// and `/machine/pressures` at the same log times, and the base's tilt from `/machine/tip`
/// where it has it (a file cut short reads up to its last whole chunk).
pub fn read_mcap(path: &Path, dof: usize) -> Result<Samples, Failure> {
    let name = path.display();
    let recording = record::read(path).map_err(|e| Failure::input("input", e.to_string()))?;
    let mut pressures = std::collections::BTreeMap::new();
    for (n, m) in recording.topic(Topic::Pressures).enumerate() {
        match topics::Pressures::decode(&m.message) {
            Ok(p) if p.measured_pa.len() == dof => {
                let pairs: Vec<[f64; 2]> = p.measured_pa.iter().map(|p| p.map(|r| r.0)).collect();
                pressures.insert(m.log_time_ns, pairs);
            }
            _ => {
                return Err(Failure::input(
                    "input",
                    format!(
                        "{name}: /machine/pressures message {}: no {dof} measured [head, rod] pairs",
                        n + 1
                    ),
                ));
            }
        }
    }
    let bases: std::collections::BTreeMap<u64, [f64; 3]> = recording
        .topic(Topic::Tip)
        .filter_map(|m| {
            let base = topics::Tip::decode(&m.message).ok()?.base?;
            Some((m.log_time_ns, [base.roll_rad, base.pitch_rad, base.heave_m]))
        })
        .collect();
    let mut samples = Samples {
        base: (!bases.is_empty()).then(Vec::new),
        ..Samples::default()
    };
    for (n, m) in recording.topic(Topic::Joints).enumerate() {
        let q = topics::Joints::decode(&m.message)
            .ok()
            .map(|j| topics::values(&j.measured_rad))
            .filter(|q| q.len() == dof)
            .ok_or_else(|| {
                Failure::input(
                    "input",
                    format!(
                        "{name}: /machine/joints message {}: no {dof} measured angles",
                        n + 1
                    ),
                )
            })?;
        let Some(p) = pressures.get(&m.log_time_ns) else {
            continue;
        };
        let t = m.log_time_ns as f64 * 1e-9;
        if samples.t_s.last().is_some_and(|last| t <= *last)
            || q.iter().chain(p.iter().flatten()).any(|v| !v.is_finite())
        {
            continue; // a repeated time or a faulted reading: not a usable sample
        }
        let base = match samples.base {
            Some(_) => match bases.get(&m.log_time_ns) {
                Some(b) if b.iter().all(|v| v.is_finite()) => Some(*b),
                _ => continue, // no tilt at this time
            },
            None => None,
        };
        samples.line.push(n + 1);
        samples.t_s.push(t);
        samples.q_rad.push(q);
        samples.pressures_pa.push(p.clone());
        if let (Some(all), Some(b)) = (samples.base.as_mut(), base) {
            all.push(b);
        }
    }
    if samples.t_s.is_empty() {
        return Err(Failure::input(
            "input",
            format!("{name}: no /machine/joints with matching /machine/pressures messages"),
        ));
    }
    Ok(samples)
}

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
        let next = (0..I)
            .filter(|c| !chosen.contains(c) && scale[*c] > 0.0)
            .map(|c| (c, residual.column(c).norm()))
            .max_by(|a, b| a.1.total_cmp(&b.1));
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

/// Length of the blocks over which the score is summed for the covariance, s: longer than
/// the correlation of the residuals (the smoothing's ±4σ ≈ 0.4 s, the servos' and the oil
/// columns' time constants are well under a second), short enough for tens of blocks.
const COVARIANCE_BLOCK_S: f64 = 2.0;

/// One accepted sample: its time, the joints' angles (at rest), the measured joint torques
/// as fitted (smoothed where the model has motion).
struct Sample<const N: usize> {
    t_s: f64,
    motion: JointMotion<N>,
    torque_nm: SVector<f64, N>,
}

/// What one pass of the estimator gives: the estimate, its covariance, the samples it
/// used and its counts.
struct Fit<const N: usize, const P: usize> {
    estimate: SVector<f64, P>,
    covariance: SMatrix<f64, P, P>,
    /// The accepted samples.
    samples: Vec<Sample<N>>,
    /// The model's row of each, as fitted.
    rows: Vec<SMatrix<f64, N, P>>,
    counts: Value,
    stats: RlsStats<N>,
}

fn fit<const N: usize, const P: usize, R: Regressor<N, P>>(
    machine: &Machine,
    recording: &Samples,
    args: &IdentifyOptions,
    config: RlsConfig,
    regressor: &R,
    layout: &Layout,
    prior: Option<Prior<P>>,
) -> Result<Fit<N, P>, Failure> {
    let actuators: [Actuator; N] = <[Actuator; N]>::try_from(machine.actuators.clone())
        .map_err(|_| Failure::input("machine_description", "one actuator per joint expected"))?;
    let mut rls = Rls::<N, P>::new(config, prior).map_err(|e| Failure::usage(e.to_string()))?;
    let mut trace = match &args.trace {
        Some(path) => Some(Trace::create(path, &layout.names)?),
        None => None,
    };
    let (mut invalid, mut first_invalid) = (0usize, None);
    let mut used = 0usize;
    let columns: Vec<Vec<f64>> = (0..N)
        .map(|j| recording.q_rad.iter().map(|q| q[j]).collect())
        .collect();
    let base_columns: Option<[Vec<f64>; 3]> = recording
        .base
        .as_ref()
        .map(|b| std::array::from_fn(|i| b.iter().map(|v| v[i]).collect()));
    let base_height_m = machine.undercarriage.base_height_m;
    // Each joint's measured torque at every sample (NaN where the linkage has no answer).
    let torque_columns: Vec<Vec<f64>> = (0..N)
        .map(|j| {
            (0..recording.t_s.len())
                .map(|i| {
                    let [head, rod] = recording.pressures_pa[i][j];
                    actuators[j]
                        .load(recording.q_rad[i][j], head, rod)
                        .map_or(f64::NAN, |l| l.joint_torque_nm)
                })
                .collect()
        })
        .collect();
    // A model of the motion in two stages. At every sample, the regressor at the angles (and
    // the base) smoothed by a narrow Gaussian, with its derivatives for rates and
    // accelerations; then the regressor's rows smoothed by the wide Gaussian and the measured
    // torques by both in turn (one Gaussian of √(σ² + σ_d²)): every term linear in q̈ — the
    // inertia, the base's rocking — is filtered alike on both sides, and the terms that are
    // not (Coriolis, friction) are evaluated on a motion smoothed only over σ_d. `None` where
    // a reach passes the recording's ends.
    let narrow_rows: Vec<Option<SMatrix<f64, N, P>>> = if R::USES_MOTION {
        (0..recording.t_s.len())
            .map(|i| {
                let kernel = GaussianKernel::at(&recording.t_s, i, args.derivative_smoothing_s)?;
                let mut motion = JointMotion::at_rest([0.0; N]);
                for (j, column) in columns.iter().enumerate() {
                    (
                        motion.q_rad[j],
                        motion.qd_rad_per_s[j],
                        motion.qdd_rad_per_s2[j],
                    ) = kernel.apply(column)?;
                }
                let mut base = BaseMotion::FIXED;
                if let Some([roll, pitch, heave]) = &base_columns {
                    let (r, p, h) = (
                        kernel.apply(roll)?,
                        kernel.apply(pitch)?,
                        kernel.apply(heave)?,
                    );
                    base = BaseMotion::on_supports(
                        [r.0, p.0],
                        [r.1, p.1],
                        [r.2, p.2],
                        h.2,
                        base_height_m,
                    );
                }
                Some(regressor.regressor_on_base(&motion, &base))
            })
            .collect()
    } else {
        Vec::new()
    };
    let torque_smoothing_s = args.smoothing_s.hypot(args.derivative_smoothing_s);
    let smoothed_at = |k: usize| -> Option<(SMatrix<f64, N, P>, SVector<f64, N>)> {
        let rows = GaussianKernel::at(&recording.t_s, k, args.smoothing_s)?;
        let torques = GaussianKernel::at(&recording.t_s, k, torque_smoothing_s)?;
        let mut row = SMatrix::<f64, N, P>::zeros();
        for (i, w) in (rows.from..).zip(&rows.value) {
            row += narrow_rows.get(i)?.as_ref()? * *w;
        }
        let mut tau = SVector::<f64, N>::zeros();
        for (j, column) in torque_columns.iter().enumerate() {
            tau[j] = torques.smooth(column)?;
        }
        Some((row, tau))
    };
    let mut unexcited_batches = 0usize;
    let mut samples = Vec::new();
    let mut rows = Vec::new();
    'samples: for k in (0..recording.t_s.len()).step_by(args.every.max(1)) {
        let motion = JointMotion::at_rest(std::array::from_fn(|j| recording.q_rad[k][j]));
        let (row, tau) = if R::USES_MOTION {
            let Some(smoothed) = smoothed_at(k) else {
                continue 'samples; // the ends of the recording
            };
            smoothed
        } else {
            (
                regressor.regressor(&motion),
                SVector::<f64, N>::from_fn(|j, _| torque_columns[j][k]),
            )
        };
        if !(tau.iter().all(|v| v.is_finite()) && row.iter().all(|v| v.is_finite())) {
            invalid += 1; // an unreadable torque or angle (within the window)
            first_invalid.get_or_insert(recording.line[k]);
            continue;
        }
        used += 1;
        let outcome = match rls.update(&row, &tau) {
            Ok(outcome) => outcome,
            Err(RlsError::NotExcited { .. }) => {
                unexcited_batches += 1; // the batch restarts with the next samples
                continue;
            }
            Err(e) => return Err(Failure::input("identification", e.to_string())),
        };
        if !matches!(outcome, RlsUpdate::Rejected { .. }) {
            samples.push(Sample {
                t_s: recording.t_s[k],
                motion,
                torque_nm: tau,
            });
            rows.push(row);
        }
        if let Some(trace) = trace.as_mut() {
            trace.row(used, recording.t_s[k], &outcome, &rls)?;
        }
    }
    if !rls.is_initialised() {
        let why = if unexcited_batches > 0 {
            format!(
                "{unexcited_batches} batches of {} samples did not excite every parameter",
                config.batch_samples
            )
        } else if R::USES_MOTION && narrow_rows.iter().all(Option::is_none) {
            format!(
                "no sample has ±{:.3} s of others around it with 5 or more within it (the \
                 reach of --derivative-smoothing-s {}: record longer or faster, or widen it)",
                4.0 * args.derivative_smoothing_s,
                args.derivative_smoothing_s
            )
        } else {
            format!("fewer than the batch of {}", config.batch_samples)
        };
        return Err(Failure::input(
            "identification",
            format!("{used} usable samples: {why}"),
        ));
    }
    if let Some(trace) = trace {
        trace.finish()?;
    }
    let stats = rls.stats();
    let (estimate, covariance) = solve(
        &samples,
        &rows,
        rls.estimate(),
        &stats.noise_std,
        prior.as_ref(),
    )
    .ok_or_else(|| {
        Failure::input(
            "identification",
            "the recording does not determine every parameter (its information matrix is singular)",
        )
    })?;
    let counts = json!({
        "lines": recording.t_s.len(),
        "used": used,
        "accepted": stats.accepted,
        "rejected": stats.rejected,
        "invalid": invalid,
        "first_invalid_line": first_invalid,
        "batch": config.batch_samples,
        "unexcited_batches": unexcited_batches,
        "smoothing_s": R::USES_MOTION.then_some(args.smoothing_s),
        "derivative_smoothing_s": R::USES_MOTION.then_some(args.derivative_smoothing_s),
    });
    Ok(Fit {
        estimate,
        covariance,
        samples,
        rows,
        counts,
        stats,
    })
}

impl<const N: usize, const P: usize> Fit<N, P> {
    /// The report of the parameter set `estimate` (with `covariance`, named by `layout`)
    /// that `model` turns into torques: each parameter with its standard deviation and,
    /// where the machine file says its value, its error; what the model leaves unexplained
    /// of the measured torques (in free motion, the force it would wrongly report).
    #[allow(clippy::too_many_arguments, reason = "one call per model and fit")]
    fn report<const K: usize>(
        &self,
        model_kind: IdentifyModel,
        options: &IdentifyOptions,
        machine: &Machine,
        layout: &Layout,
        estimate: SVector<f64, K>,
        covariance: SMatrix<f64, K, K>,
        model: impl Fn(usize, &Sample<N>) -> SMatrix<f64, N, K>,
    ) -> Value {
        let mut squared = [0.0; N];
        for (n, sample) in self.samples.iter().enumerate() {
            let residual = sample.torque_nm - model(n, sample) * estimate;
            for (sum, e) in squared.iter_mut().zip(residual.iter()) {
                *sum += e * e;
            }
        }
        let torque_error_rms_nm = squared.map(|s| (s / self.samples.len().max(1) as f64).sqrt());
        let parameters: Vec<Value> = (0..K)
            .map(|i| {
                let std = covariance[(i, i)].max(0.0).sqrt();
                let described = layout.described[i];
                let error = described.map(|d| estimate[i] - d);
                json!({
                    "name": layout.names[i],
                    "estimate": estimate[i],
                    "std": std,
                    "described": described,
                    "error": error,
                    "relative_error": described
                        .zip(error)
                        .and_then(|(d, e)| (d != 0.0).then(|| e / d.abs())),
                    "error_over_std": error.map(|e| e / std.max(f64::MIN_POSITIVE)),
                })
            })
            .collect();
        json!({
            "model": match model_kind {
                IdentifyModel::Static => "static",
                IdentifyModel::Dynamic => "dynamic",
            },
            "fit": match options.fit {
                IdentifyFit::Full => "full",
                IdentifyFit::Gravity => "gravity",
            },
            "machine": machine.id,
            "parameters": parameters,
            "samples": self.counts,
            "torque_error_rms_nm": &torque_error_rms_nm[..],
            "residuals": {
                "rms": self.stats.rms_residual.as_slice(),
                "max": self.stats.max_residual.as_slice(),
                "noise_std": self.stats.noise_std.as_slice(),
            },
        })
    }
}

/// The weighted least-squares solution of the accepted samples with the rows whitened by
/// the final noise scale σ of their output (`W = diag(1/σ²)`) and the prior, if any, as
/// data — one Gauss–Newton step from the recursive estimate, exact since the model is
/// linear — and its covariance by the sandwich `A⁻¹·B·A⁻¹`: `A = Σ Yᵀ·W·Y` and
/// `B = Σ_b g_b·g_bᵀ`, `g_b = Σ_{k∈b} Yₖᵀ·W·eₖ` over blocks of [`COVARIANCE_BLOCK_S`] (both
/// with the prior's precision added). The recursion's own covariance, `σ²·A⁻¹` for white
/// noise, was 7–132× too small for residuals that are correlated in time or not noise at
/// all (unmodelled dynamics); the step removes what the recursion lost to rounding where
/// the prior and the data differ by many orders of magnitude. `None` when A is singular.
fn solve<const N: usize, const P: usize>(
    samples: &[Sample<N>],
    rows: &[SMatrix<f64, N, P>],
    recursive: &SVector<f64, P>,
    noise_std: &SVector<f64, N>,
    prior: Option<&Prior<P>>,
) -> Option<(SVector<f64, P>, SMatrix<f64, P, P>)> {
    // Any weights give a consistent sandwich; these are the estimator's, floored at 1e-3 of
    // the largest so that an output the model fits exactly cannot swamp the others.
    let floor = 1e-3 * noise_std.max();
    let weight = SMatrix::<f64, N, N>::from_diagonal(
        &noise_std.map(|s| 1.0 / s.max(floor).max(f64::MIN_POSITIVE).powi(2)),
    );
    let mut precision = SMatrix::<f64, P, P>::zeros();
    let mut information = SMatrix::<f64, P, P>::zeros();
    let mut gradient = SVector::<f64, P>::zeros();
    if let Some(prior) = prior {
        for i in 0..P {
            precision[(i, i)] = 1.0 / prior.variance[i];
        }
        information = precision;
        gradient = precision * (prior.mean - recursive);
    }
    for (sample, y) in samples.iter().zip(rows) {
        let weighted = weight * y;
        information += y.transpose() * weighted;
        gradient += weighted.transpose() * (sample.torque_nm - y * recursive);
    }
    // Inverted with its diagonal scaled to 1: the prior's precision and the data's differ by
    // twenty orders of magnitude between a link mass and an actuator's friction.
    let scale = information
        .diagonal()
        .map(|v| 1.0 / v.max(f64::MIN_POSITIVE).sqrt());
    let scaling = SMatrix::<f64, P, P>::from_diagonal(&scale);
    let inverse = scaling * (scaling * information * scaling).cholesky()?.inverse() * scaling;
    let estimate = recursive + inverse * gradient;
    let mut meat = precision;
    let mut score = SVector::<f64, P>::zeros();
    let mut block_start = samples.first().map_or(0.0, |s| s.t_s);
    for (sample, y) in samples.iter().zip(rows) {
        if sample.t_s - block_start >= COVARIANCE_BLOCK_S {
            meat += score * score.transpose();
            score.fill(0.0);
            block_start = sample.t_s;
        }
        score += (weight * y).transpose() * (sample.torque_nm - y * estimate);
    }
    meat += score * score.transpose();
    Some((estimate, inverse * meat * inverse))
}

/// The convergence trace: `sample,t,status,<estimate…>,<std…>`.
struct Trace {
    path: PathBuf,
    out: std::io::BufWriter<std::fs::File>,
}

impl Trace {
    fn create(path: &Path, names: &[String]) -> Result<Self, Failure> {
        let io = |e: std::io::Error| Failure::input("io", format!("{}: {e}", path.display()));
        let file = std::fs::File::create(path).map_err(io)?;
        let mut out = std::io::BufWriter::new(file);
        let stds: Vec<String> = names.iter().map(|n| format!("std_{n}")).collect();
        writeln!(
            out,
            "sample,t,status,{},{}",
            names.join(","),
            stds.join(",")
        )
        .map_err(io)?;
        Ok(Self {
            path: path.to_owned(),
            out,
        })
    }

    fn row<const N: usize, const P: usize>(
        &mut self,
        sample: usize,
        t: f64,
        outcome: &RlsUpdate,
        rls: &Rls<N, P>,
    ) -> Result<(), Failure> {
        let status = match outcome {
            RlsUpdate::Collected { .. } => return Ok(()),
            RlsUpdate::Initialised { .. } => "initialised",
            RlsUpdate::Accepted => "accepted",
            RlsUpdate::Rejected { .. } => "rejected",
        };
        let estimate: Vec<String> = rls.estimate().iter().map(|v| v.to_string()).collect();
        let std: Vec<String> = rls
            .covariance_diagonal()
            .iter()
            .map(|v| v.sqrt().to_string())
            .collect();
        writeln!(
            self.out,
            "{sample},{t},{status},{},{}",
            estimate.join(","),
            std.join(",")
        )
        .map_err(|e| Failure::input("io", format!("{}: {e}", self.path.display())))
    }

    fn finish(mut self) -> Result<(), Failure> {
        self.out
            .flush()
            .map_err(|e| Failure::input("io", format!("{}: {e}", self.path.display())))
    }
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

/// The format tag of [`IdentifiedSet`] files.
pub const IDENTIFIED_SET_FORMAT: &str = "hydrotwin-identified-set/1";

/// An identified parameter set as `identify --out` writes it (JSON): which machine and
/// model, each parameter's name, value and standard deviation. A session or scenario loads
/// it as its free-motion model (`load_model = "FILE.json"`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentifiedSet {
    /// [`IDENTIFIED_SET_FORMAT`].
    pub format: String,
    /// The machine's ID.
    pub machine: String,
    /// `static` or `dynamic`.
    pub model: String,
    /// Each parameter's name, in the model's layout.
    pub names: Vec<String>,
    /// Its value.
    pub values: Vec<f64>,
    /// Its standard deviation.
    pub std: Vec<f64>,
}

impl IdentifiedSet {
    /// The set in an `identify` report.
    pub fn from_report(report: &Value) -> Option<Self> {
        let parameters = report.get("parameters")?.as_array()?;
        let pick = |key: &str| -> Option<Vec<f64>> {
            parameters.iter().map(|p| p.get(key)?.as_f64()).collect()
        };
        Some(Self {
            format: IDENTIFIED_SET_FORMAT.to_owned(),
            machine: report.get("machine")?.as_str()?.to_owned(),
            model: report.get("model")?.as_str()?.to_owned(),
            names: parameters
                .iter()
                .map(|p| Some(p.get("name")?.as_str()?.to_owned()))
                .collect::<Option<_>>()?,
            values: pick("estimate")?,
            std: pick("std")?,
        })
    }

    /// Writes it to `path`.
    pub fn write(&self, path: &Path) -> Result<(), Failure> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| Failure::input("io", format!("{}: {e}", path.display())))?;
        std::fs::write(path, text + "\n")
            .map_err(|e| Failure::input("io", format!("{}: {e}", path.display())))
    }

    /// Reads one from `path` and checks its shape: the format, a known model, as many names,
    /// values and deviations, all finite.
    pub fn read(path: &Path) -> Result<Self, String> {
        let name = path.display();
        let text = std::fs::read_to_string(path).map_err(|e| format!("{name}: {e}"))?;
        let set: Self = serde_json::from_str(&text).map_err(|e| format!("{name}: {e}"))?;
        if set.format != IDENTIFIED_SET_FORMAT {
            return Err(format!(
                "{name}: format {:?}, expected {IDENTIFIED_SET_FORMAT:?}",
                set.format
            ));
        }
        FreeMotion::parse(&set.model).map_err(|why| format!("{name}: model {why}"))?;
        if set.values.len() != set.names.len() || set.std.len() != set.names.len() {
            return Err(format!(
                "{name}: {} names, {} values, {} deviations",
                set.names.len(),
                set.values.len(),
                set.std.len()
            ));
        }
        if let Some(i) = set.values.iter().position(|v| !v.is_finite()) {
            return Err(format!("{name}: {} is not finite", set.names[i]));
        }
        Ok(set)
    }

    /// Its kind of model.
    pub fn kind(&self) -> FreeMotion {
        FreeMotion::from_name(&self.model).unwrap_or_default()
    }
}

/// Where a session's or scenario's free-motion model comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum LoadModelChoice {
    /// The machine file's parameters.
    Described(FreeMotion),
    /// An identified set, read from `path`.
    Identified {
        /// The file.
        path: PathBuf,
        /// What it holds.
        set: std::sync::Arc<IdentifiedSet>,
    },
}

impl Default for LoadModelChoice {
    fn default() -> Self {
        Self::Described(FreeMotion::default())
    }
}

impl LoadModelChoice {
    /// `static`, `dynamic` or the path of an identified set (a name ending in `.json`).
    pub fn parse(name: &str) -> Result<Self, String> {
        if name.ends_with(".json") {
            let path = PathBuf::from(name);
            let set = IdentifiedSet::read(&path)?;
            Ok(Self::Identified {
                path,
                set: std::sync::Arc::new(set),
            })
        } else {
            FreeMotion::parse(name)
                .map(Self::Described)
                .map_err(|why| format!("{why}, or an identified set FILE.json"))
        }
    }

    /// The kind of model.
    pub fn kind(&self) -> FreeMotion {
        match self {
            Self::Described(kind) => *kind,
            Self::Identified { set, .. } => set.kind(),
        }
    }

    /// How it is named in results: the kind, or the kind and the file.
    pub fn describe(&self) -> String {
        match self {
            Self::Described(kind) => kind.name().to_owned(),
            Self::Identified { path, set } => format!("{} ({})", set.model, path.display()),
        }
    }

    /// The identified parameters, checked against `machine`; `None` for the described model.
    pub fn parameters(&self, machine: &Machine) -> Result<Option<&[f64]>, String> {
        match self {
            Self::Described(_) => Ok(None),
            Self::Identified { path, set } if set.machine != machine.id => Err(format!(
                "{}: identified on {}, not {}",
                path.display(),
                set.machine,
                machine.id
            )),
            Self::Identified { set, .. } => Ok(Some(&set.values)),
        }
    }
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
