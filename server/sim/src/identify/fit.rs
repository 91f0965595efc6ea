//! One pass of the estimator over the samples (recursive least squares with a weak prior,
//! thesis 6.1.3), the residuals' block-sandwich covariance and the convergence trace.

use super::{IdentifyFit, IdentifyModel, IdentifyOptions, Layout, Samples};
use crate::failure::Failure;
use control_core::dynamics::{BaseMotion, JointMotion, Regressor};
use control_core::estimation::{Prior, Rls, RlsConfig, RlsError, RlsStats, RlsUpdate};
use control_core::machine::{Actuator, Machine};
use control_core::signal::GaussianKernel;
use nalgebra::{SMatrix, SVector};
use serde_json::{Value, json};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Length of the blocks over which the score is summed for the covariance, s: longer than
/// the correlation of the residuals (the smoothing's ±4σ ≈ 0.4 s, the servos' and the oil
/// columns' time constants are well under a second), short enough for tens of blocks.
pub(super) const COVARIANCE_BLOCK_S: f64 = 2.0;

/// One accepted sample: its time, the joints' angles (at rest), the measured joint torques
/// as fitted (smoothed where the model has motion).
pub(super) struct Sample<const N: usize> {
    pub(super) t_s: f64,
    pub(super) motion: JointMotion<N>,
    pub(super) torque_nm: SVector<f64, N>,
}

/// What one pass of the estimator gives: the estimate, its covariance, the samples it
/// used and its counts.
pub(super) struct Fit<const N: usize, const P: usize> {
    pub(super) estimate: SVector<f64, P>,
    pub(super) covariance: SMatrix<f64, P, P>,
    /// The accepted samples.
    pub(super) samples: Vec<Sample<N>>,
    /// The model's row of each, as fitted.
    pub(super) rows: Vec<SMatrix<f64, N, P>>,
    pub(super) counts: Value,
    pub(super) stats: RlsStats<N>,
}

pub(super) fn fit<const N: usize, const P: usize, R: Regressor<N, P>>(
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
    let torque_columns = measured_torques(&actuators, recording);
    let narrow_rows = if R::USES_MOTION {
        motion_rows(machine, recording, args, regressor)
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
        let no_window = R::USES_MOTION && narrow_rows.iter().all(Option::is_none);
        return Err(too_few(
            used,
            unexcited_batches,
            no_window,
            config.batch_samples,
            args,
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

/// Why an RLS never started: `used` samples, of which `unexcited` batches of `batch` did not
/// excite every parameter, or (`no_window`) none had the smoothing's reach around it.
fn too_few(
    used: usize,
    unexcited_batches: usize,
    no_window: bool,
    batch: usize,
    args: &IdentifyOptions,
) -> Failure {
    let why = if unexcited_batches > 0 {
        format!("{unexcited_batches} batches of {batch} samples did not excite every parameter")
    } else if no_window {
        format!(
            "no sample has ±{:.3} s of others around it with 5 or more within it (the \
             reach of --derivative-smoothing-s {}: record longer or faster, or widen it)",
            4.0 * args.derivative_smoothing_s,
            args.derivative_smoothing_s
        )
    } else {
        format!("fewer than the batch of {batch}")
    };
    Failure::input("identification", format!("{used} usable samples: {why}"))
}

/// Each joint's measured torque at every sample, from its pressures through its linkage
/// (NaN where the linkage has no answer).
fn measured_torques<const N: usize>(
    actuators: &[Actuator; N],
    recording: &Samples,
) -> Vec<Vec<f64>> {
    (0..N)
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
        .collect()
}

/// A model of the motion in two stages. At every sample, the regressor at the angles (and
/// the base) smoothed by a narrow Gaussian, with its derivatives for rates and
/// accelerations; then the regressor's rows smoothed by the wide Gaussian and the measured
/// torques by both in turn (one Gaussian of √(σ² + σ_d²)): every term linear in q̈ — the
/// inertia, the base's rocking — is filtered alike on both sides, and the terms that are
/// not (Coriolis, friction) are evaluated on a motion smoothed only over σ_d. `None` where
/// a reach passes the recording's ends.
fn motion_rows<const N: usize, const P: usize, R: Regressor<N, P>>(
    machine: &Machine,
    recording: &Samples,
    args: &IdentifyOptions,
    regressor: &R,
) -> Vec<Option<SMatrix<f64, N, P>>> {
    let columns: Vec<Vec<f64>> = (0..N)
        .map(|j| recording.q_rad.iter().map(|q| q[j]).collect())
        .collect();
    let base_columns: Option<[Vec<f64>; 3]> = recording
        .base
        .as_ref()
        .map(|b| std::array::from_fn(|i| b.iter().map(|v| v[i]).collect()));
    let base_height_m = machine.undercarriage.base_height_m;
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
                base =
                    BaseMotion::on_supports([r.0, p.0], [r.1, p.1], [r.2, p.2], h.2, base_height_m);
            }
            Some(regressor.regressor_on_base(&motion, &base))
        })
        .collect()
}

impl<const N: usize, const P: usize> Fit<N, P> {
    /// The report of the parameter set `estimate` (with `covariance`, named by `layout`)
    /// that `model` turns into torques: each parameter with its standard deviation and,
    /// where the machine file says its value, its error; what the model leaves unexplained
    /// of the measured torques (in free motion, the force it would wrongly report).
    #[allow(clippy::too_many_arguments, reason = "one call per model and fit")]
    pub(super) fn report<const K: usize>(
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
pub(super) fn solve<const N: usize, const P: usize>(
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
pub(super) struct Trace {
    path: PathBuf,
    out: std::io::BufWriter<std::fs::File>,
}

impl Trace {
    pub(super) fn create(path: &Path, names: &[String]) -> Result<Self, Failure> {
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

    pub(super) fn row<const N: usize, const P: usize>(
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

    pub(super) fn finish(mut self) -> Result<(), Failure> {
        self.out
            .flush()
            .map_err(|e| Failure::input("io", format!("{}: {e}", self.path.display())))
    }
}
