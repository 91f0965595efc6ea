//! `hydrotwin identify`: the load-model parameters by recursive least squares (thesis 6.1.3)
//! from a CSV or MCAP recording; see [`hydrotwin_sim::identify`].

use super::{Failure, MachineArg, load};
use hydrotwin_sim::identify::{
    DERIVATIVE_SMOOTHING_S, IdentifiedSet, IdentifyFit, IdentifyModel, IdentifyOptions,
    SMOOTHING_S, identify, read_csv, read_mcap,
};
use serde_json::Value;
use std::path::PathBuf;

#[derive(Debug, clap::Args)]
pub(super) struct IdentifyArgs {
    #[command(flatten)]
    machine: MachineArg,
    /// A CSV file (a header naming t, q1..qn, p_head1, p_rod1, …; seconds, radians, Pa) or an
    /// `.mcap` recording of `hydrotwin sim run` (its measured joints and pressures).
    #[arg(long)]
    input: PathBuf,
    /// Which load model's parameters to report.
    #[arg(long, value_enum, default_value = "static")]
    model: IdentifyModel,
    /// Fitted with which model: `full` (rigid body and actuators, from continuous motion)
    /// or `gravity` (the thesis's static regressor alone, for poses held still).
    #[arg(long, value_enum, default_value = "full")]
    fit: IdentifyFit,
    /// Write the convergence trace (estimate and standard deviations per sample) here.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Write the identified set here (JSON), for a session's or scenario's `load_model`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Forgetting factor λ in (0, 1].
    #[arg(long, default_value_t = 1.0)]
    forgetting: f64,
    /// Samples in the initial batch fit.
    #[arg(long, default_value_t = 50)]
    batch: usize,
    /// Outlier threshold, in standard deviations of the predicted residual.
    #[arg(long, default_value_t = 5.0)]
    outlier_threshold: f64,
    /// Width σ of the Gaussian that smooths the model's rows and, with the next, the
    /// measured torques, s.
    #[arg(long, default_value_t = SMOOTHING_S)]
    smoothing_s: f64,
    /// Width σ_d of the Gaussian whose derivatives give the joints' rates and
    /// accelerations from the recorded angles, s.
    #[arg(long, default_value_t = DERIVATIVE_SMOOTHING_S)]
    derivative_smoothing_s: f64,
    /// Use every K-th sample (the thesis subsampled its recordings); the smoothing still uses
    /// every sample.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    every: u32,
}

pub(super) fn run(args: IdentifyArgs) -> Result<Value, Failure> {
    let machine = load(&args.machine)?;
    let is_mcap = args
        .input
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    let samples = if is_mcap {
        read_mcap(&args.input, machine.dof())?
    } else {
        read_csv(&args.input, machine.dof())?
    };
    let options = IdentifyOptions {
        model: args.model,
        fit: args.fit,
        forgetting: args.forgetting,
        batch: args.batch,
        outlier_threshold: args.outlier_threshold,
        smoothing_s: args.smoothing_s,
        derivative_smoothing_s: args.derivative_smoothing_s,
        every: args.every as usize,
        trace: args.trace.clone(),
    };
    let report = identify(&machine, &samples, &options)?;
    if let Some(path) = &args.out {
        IdentifiedSet::from_report(&report)
            .ok_or_else(|| Failure::input("identification", "internal: the report has no set"))?
            .write(path)?;
    }
    Ok(report)
}
