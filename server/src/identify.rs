//! Load-model identification by recursive least squares (thesis 6.1.3) from recorded
//! joints and pressures: a CSV file `t,q1..qn,p_head1,p_rod1,…` (header required; columns
//! found by name, others ignored), an MCAP recording of `hydrotwin sim run` (topics
//! `/machine/joints` and `/machine/pressures`, the measured values), or samples in memory.
//!
//! The static model is the thesis's regressor (6.8 / 6.9); the dynamic one is the full
//! rigid-body model with friction, identified from velocities and accelerations that a local
//! quadratic fit over ±`derivative_window` samples derives from the recorded angles, with
//! the description's parameters as a weak prior. After the pass, the final estimate predicts
//! every used sample's joint torques: `fit.torque_error_rms_nm` is the RMS of
//! `τ_measured − Y·P̂` per joint (in free motion, the force the model would wrongly report).

use crate::cli::Failure;
use crate::record::{self, Topic};
use control_core::dynamics::{
    DynamicRegressor, ExcavatorGravity, FellerBuncherGravity, JointMotion, Regressor, RigidBody,
};
use control_core::estimation::{Prior, Rls, RlsConfig, RlsError, RlsUpdate};
use control_core::machine::{Actuator, Arm, LinkInertia, Machine};
use control_core::signal::local_quadratic_derivatives;
use nalgebra::{SMatrix, SVector};
use serde_json::{Value, json};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Which load model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum IdentifyModel {
    /// τ = Y(q)·P (6.8 / 6.9).
    Static,
    /// τ = D(q)q̈ + C(q,q̇)q̇ + g(q) + friction.
    Dynamic,
}

/// How to identify.
#[derive(Debug, Clone)]
pub struct IdentifyOptions {
    /// Which model.
    pub model: IdentifyModel,
    /// Forgetting factor λ in (0, 1].
    pub forgetting: f64,
    /// Samples in the initial batch fit.
    pub batch: usize,
    /// Outlier threshold, in standard deviations of the predicted residual.
    pub outlier_threshold: f64,
    /// Half width, in samples, of the derivative fit (dynamic model).
    pub derivative_window: usize,
    /// Use every K-th sample (≥ 1); derivatives still use every sample.
    pub every: usize,
    /// Write the convergence trace here.
    pub trace: Option<PathBuf>,
}

impl Default for IdentifyOptions {
    /// Static, λ = 1, a batch of 50, 5σ outliers, ±5 samples, every sample, no trace.
    fn default() -> Self {
        Self {
            model: IdentifyModel::Static,
            forgetting: 1.0,
            batch: 50,
            outlier_threshold: 5.0,
            derivative_window: 5,
            every: 1,
            trace: None,
        }
    }
}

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
}

/// Reads a CSV recording.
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
    let mut recording = Samples {
        line: Vec::new(),
        t_s: Vec::new(),
        q_rad: Vec::new(),
        pressures_pa: Vec::new(),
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
/// and `/machine/pressures` at the same log times (a file cut short reads up to its last
/// whole chunk).
pub fn read_mcap(path: &Path, dof: usize) -> Result<Samples, Failure> {
    let name = path.display();
    let recording = record::read(path).map_err(|e| Failure::input("input", e.to_string()))?;
    let numbers = |v: Option<&Value>| -> Option<Vec<f64>> {
        v?.as_array()?.iter().map(Value::as_f64).collect()
    };
    let mut pressures = std::collections::BTreeMap::new();
    for (n, m) in recording.topic(Topic::Pressures).enumerate() {
        let pairs: Option<Vec<[f64; 2]>> = m
            .message
            .get("measured_pa")
            .and_then(Value::as_array)
            .and_then(|a| {
                a.iter()
                    .map(|pair| {
                        let pair = numbers(Some(pair))?;
                        Some([*pair.first()?, *pair.get(1)?])
                    })
                    .collect()
            });
        match pairs {
            Some(p) if p.len() == dof => {
                pressures.insert(m.log_time_ns, p);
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
    let mut samples = Samples::default();
    for (n, m) in recording.topic(Topic::Joints).enumerate() {
        let q = numbers(m.message.get("measured_rad"))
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
        samples.line.push(n + 1);
        samples.t_s.push(t);
        samples.q_rad.push(q);
        samples.pressures_pa.push(p.clone());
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
pub fn identify(
    machine: &Machine,
    recording: &Samples,
    options: &IdentifyOptions,
) -> Result<Value, Failure> {
    let args = options;
    let config = RlsConfig {
        forgetting_factor: args.forgetting,
        batch_samples: args.batch,
        outlier_threshold: args.outlier_threshold,
        ..RlsConfig::default()
    };
    let p = |i| format!("P{i}");
    match (machine.arm, args.model) {
        (Arm::Excavator(arm), IdentifyModel::Static) => {
            let nominal = ExcavatorGravity::parameters(arm.chain(), &links::<4>(machine)?);
            identify_with::<4, 6, _>(
                machine,
                recording,
                args,
                config,
                ExcavatorGravity,
                (1..=6).map(p).collect(),
                nominal,
                None,
            )
        }
        (Arm::FellerBuncher(arm), IdentifyModel::Static) => {
            let nominal = FellerBuncherGravity::parameters(arm.chain(), &links::<5>(machine)?)
                .map_err(|e| Failure::input("machine_description", e.to_string()))?;
            identify_with::<5, 7, _>(
                machine,
                recording,
                args,
                config,
                FellerBuncherGravity,
                (1..=7).map(p).collect(),
                nominal,
                None,
            )
        }
        (Arm::Excavator(arm), IdentifyModel::Dynamic) => {
            let body = RigidBody::from_links(*arm.chain(), &links::<4>(machine)?);
            let regressor =
                DynamicRegressor::<4, 48>::new(*arm.chain()).ok_or_else(parameter_count)?;
            let prior = body.weak_prior::<48>().ok_or_else(parameter_count)?;
            let nominal = prior.mean;
            identify_with::<4, 48, _>(
                machine,
                recording,
                args,
                config,
                regressor,
                dynamic_names(4),
                nominal,
                Some(prior),
            )
        }
        (Arm::FellerBuncher(arm), IdentifyModel::Dynamic) => {
            let body = RigidBody::from_links(*arm.chain(), &links::<5>(machine)?);
            let regressor =
                DynamicRegressor::<5, 60>::new(*arm.chain()).ok_or_else(parameter_count)?;
            let prior = body.weak_prior::<60>().ok_or_else(parameter_count)?;
            let nominal = prior.mean;
            identify_with::<5, 60, _>(
                machine,
                recording,
                args,
                config,
                regressor,
                dynamic_names(5),
                nominal,
                Some(prior),
            )
        }
    }
}

fn parameter_count() -> Failure {
    Failure::input(
        "identification",
        "internal: the dynamic model's parameter count does not match the joints",
    )
}

/// Names in the layout of the dynamic regressor.
fn dynamic_names(dof: usize) -> Vec<String> {
    let inertial = [
        "m", "hx", "hy", "hz", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz",
    ];
    let mut names: Vec<String> = (1..=dof)
        .flat_map(|i| inertial.iter().map(move |p| format!("link{i}.{p}")))
        .collect();
    names.extend((1..=dof).flat_map(|j| [format!("joint{j}.fv"), format!("joint{j}.fc")]));
    names
}

#[allow(
    clippy::too_many_arguments,
    reason = "one call site per machine and model"
)]
fn identify_with<const N: usize, const P: usize, R: Regressor<N, P>>(
    machine: &Machine,
    recording: &Samples,
    args: &IdentifyOptions,
    config: RlsConfig,
    regressor: R,
    names: Vec<String>,
    nominal: SVector<f64, P>,
    prior: Option<Prior<P>>,
) -> Result<Value, Failure> {
    let actuators: [Actuator; N] = <[Actuator; N]>::try_from(machine.actuators.clone())
        .map_err(|_| Failure::input("machine_description", "one actuator per joint expected"))?;
    let mut rls = Rls::<N, P>::new(config, prior).map_err(|e| Failure::usage(e.to_string()))?;
    let dynamic = matches!(args.model, IdentifyModel::Dynamic);
    let mut trace = match &args.trace {
        Some(path) => Some(Trace::create(path, &names)?),
        None => None,
    };
    let (mut invalid, mut first_invalid) = (0usize, None);
    let mut used = 0usize;
    let columns: Vec<Vec<f64>> = (0..N)
        .map(|j| recording.q_rad.iter().map(|q| q[j]).collect())
        .collect();
    let mut unexcited_batches = 0usize;
    let mut fitted: Vec<(JointMotion<N>, SVector<f64, N>)> = Vec::new();
    for k in (0..recording.t_s.len()).step_by(args.every.max(1)) {
        let q: [f64; N] = std::array::from_fn(|j| recording.q_rad[k][j]);
        let mut motion = JointMotion::at_rest(q);
        if dynamic {
            let mut complete = true;
            for (j, column) in columns.iter().enumerate() {
                match local_quadratic_derivatives(&recording.t_s, column, k, args.derivative_window)
                {
                    Some((v, a)) => {
                        motion.qd_rad_per_s[j] = v;
                        motion.qdd_rad_per_s2[j] = a;
                    }
                    None => complete = false,
                }
            }
            if !complete {
                continue; // the ends of the recording, where the derivative window does not fit
            }
        }
        let mut tau = SVector::<f64, N>::zeros();
        let mut valid = true;
        for j in 0..N {
            let [head, rod] = recording.pressures_pa[k][j];
            match actuators[j].load(q[j], head, rod) {
                Ok(load) => tau[j] = load.joint_torque_nm,
                Err(_) => valid = false,
            }
        }
        if !valid {
            invalid += 1;
            first_invalid.get_or_insert(recording.line[k]);
            continue;
        }
        used += 1;
        fitted.push((motion, tau));
        let y: SMatrix<f64, N, P> = regressor.regressor(&motion);
        let outcome = match rls.update(&y, &tau) {
            Ok(outcome) => outcome,
            Err(RlsError::NotExcited { .. }) => {
                unexcited_batches += 1; // the batch restarts with the next samples
                continue;
            }
            Err(e) => return Err(Failure::input("identification", e.to_string())),
        };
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
    let mut squared = [0.0; N];
    for (motion, tau) in &fitted {
        let predicted = regressor.regressor(motion) * rls.estimate();
        for (sum, (measured, model)) in squared.iter_mut().zip(tau.iter().zip(predicted.iter())) {
            *sum += (measured - model).powi(2);
        }
    }
    let torque_error_rms_nm = squared.map(|s| (s / fitted.len().max(1) as f64).sqrt());
    let stats = rls.stats();
    let variance = rls.covariance_diagonal();
    Ok(json!({
        "model": if dynamic { "dynamic" } else { "static" },
        "parameters": {
            "names": names,
            "estimate": rls.estimate().as_slice(),
            "covariance_diagonal": variance.as_slice(),
            "std": variance.map(f64::sqrt).as_slice(),
            "description": nominal.as_slice(),
        },
        "samples": {
            "lines": recording.t_s.len(),
            "used": used,
            "accepted": stats.accepted,
            "rejected": stats.rejected,
            "invalid": invalid,
            "first_invalid_line": first_invalid,
            "batch": config.batch_samples,
            "unexcited_batches": unexcited_batches,
        },
        "fit": {
            "torque_error_rms_nm": &torque_error_rms_nm[..],
        },
        "residuals": {
            "rms": stats.rms_residual.as_slice(),
            "max": stats.max_residual.as_slice(),
            "noise_std": stats.noise_std.as_slice(),
        },
    }))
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

fn links<const N: usize>(machine: &Machine) -> Result<[LinkInertia; N], Failure> {
    <[LinkInertia; N]>::try_from(machine.links.clone())
        .map_err(|_| Failure::input("machine_description", "one link per joint expected"))
}
