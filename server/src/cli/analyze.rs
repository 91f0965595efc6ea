//! `hydrotwin analyze twoport|stiffness`: the chapter 3 network analysis of a named
//! structure over frequency, and the stiffness-feedback certificate (4.14) of a machine's
//! joystick axes.

use super::{Failure, MachineArg, load};
use clap::{Args, Subcommand};
use control_core::analysis::{HandModel, LoopVerdict, Structure, TwoPortParams};
use control_core::controller::{certify_gains, flotor_inertia};
use control_core::machine::DEFAULT_GAIN_PROFILE;
use control_core::machine::JOYSTICK_AXES;
use serde_json::{Value, json};

#[derive(Debug, Subcommand)]
pub(super) enum AnalyzeCommand {
    /// Hybrid matrix, transmitted impedance, scattering norm and loop gains of a structure.
    Twoport(TwoportArgs),
    /// The certificate B² − 4·M·K_max > 0 (4.14) of every joystick axis.
    Stiffness(StiffnessArgs),
}

#[derive(Debug, Args)]
pub(super) struct TwoportArgs {
    /// position-position, rate-position, position-force, rate-force, transparent-position,
    /// intervenient, transparent-rate or delay-line.
    #[arg(long)]
    structure: String,
    /// Parameters of (3.9) by their thesis names, SI: Mm, Bm, Km, Bmc, Kmc, Ms, Bs, Ks, Bsc,
    /// Ksc, Mh, Bh, Kh, Me, Be, Ke, Kv, Kf, Kp, T. Missing ones are defaulted and echoed back.
    #[arg(long, default_value = "{}")]
    params: String,
    /// LO:HI:N — N frequencies log-spaced from LO to HI Hz.
    #[arg(long, default_value = "0.01:100:50")]
    freqs: String,
}

#[derive(Debug, Args)]
pub(super) struct StiffnessArgs {
    #[command(flatten)]
    machine: MachineArg,
    /// The hand model as JSON: mass_kg, damping_n_s_per_m, stiffness_n_per_m,
    /// inertia_kg_m2, damping_nm_s_per_rad, stiffness_nm_per_rad (missing ones defaulted).
    #[arg(long, default_value = "{}")]
    hand: String,
    /// The machine file's gain profile to certify (`default`, or e.g. `thesis-table-6-7`).
    #[arg(long, default_value = DEFAULT_GAIN_PROFILE)]
    profile: String,
}

pub(super) fn run(command: AnalyzeCommand) -> Result<Value, Failure> {
    match command {
        AnalyzeCommand::Twoport(args) => twoport(&args),
        AnalyzeCommand::Stiffness(args) => stiffness(&args),
    }
}

fn frequencies(spec: &str) -> Result<Vec<f64>, Failure> {
    let bad = || {
        Failure::usage(format!(
            "--freqs {spec:?}: expected LO:HI:N with 0 < LO < HI and N ≥ 2"
        ))
    };
    let parts: Vec<&str> = spec.split(':').collect();
    let [lo, hi, n] = parts.as_slice() else {
        return Err(bad());
    };
    let (lo, hi): (f64, f64) = (
        lo.parse().map_err(|_| bad())?,
        hi.parse().map_err(|_| bad())?,
    );
    let n: usize = n.parse().map_err(|_| bad())?;
    if !(lo > 0.0 && hi > lo && hi.is_finite() && (2..=100_000).contains(&n)) {
        return Err(bad());
    }
    Ok((0..n)
        .map(|k| lo * (hi / lo).powf(k as f64 / (n - 1) as f64))
        .collect())
}

fn finite(value: f64) -> Value {
    if value.is_finite() {
        json!(value)
    } else {
        Value::Null
    }
}

fn twoport(args: &TwoportArgs) -> Result<Value, Failure> {
    let structure = Structure::from_name(&args.structure).ok_or_else(|| {
        let names: Vec<&str> = Structure::ALL.iter().map(|(n, _)| *n).collect();
        Failure::usage(format!(
            "--structure {:?} is not one of {}",
            args.structure,
            names.join(", ")
        ))
    })?;
    let params: TwoPortParams =
        serde_json::from_str(&args.params).map_err(|e| Failure::usage(format!("--params: {e}")))?;
    let echoed = serde_json::to_value(params).map_err(|e| Failure::usage(e.to_string()))?;
    if let Some((name, _)) = echoed.as_object().and_then(|o| {
        o.iter()
            .find(|(_, v)| !v.as_f64().is_some_and(f64::is_finite))
    }) {
        return Err(Failure::usage(format!("--params: {name} must be finite")));
    }
    let hz = frequencies(&args.freqs)?;
    let response = params.response(structure, &hz);
    Ok(json!({
        "structure": args.structure,
        "params": echoed,
        "freq_hz": hz,
        "zt": response.transmitted.iter().map(|z| json!([finite(z.re), finite(z.im)])).collect::<Vec<_>>(),
        "scattering_norm": response.scattering.iter().map(|n| finite(*n)).collect::<Vec<_>>(),
        "passive": response.passive,
        "lg1_encirclements": response.lg1.as_ref().map(|v| v.encirclements),
        "lg2_encirclements": response.lg2.as_ref().map(|v| v.encirclements),
        "lg1": response.lg1.as_ref().map(verdict),
        "lg2": response.lg2.as_ref().map(verdict),
    }))
}

/// A loop's Nyquist verdict: P, N, Z = N + P, the direct count and the poles (rad/s).
fn verdict(v: &LoopVerdict) -> Value {
    json!({
        "open_loop_rhp_poles": v.open_loop_rhp_poles,
        "encirclements": v.encirclements,
        "closed_loop_rhp_poles": v.closed_loop_rhp_poles,
        "closed_loop_rhp_direct": v.closed_loop_rhp_direct,
        "closed_loop_on_axis": v.closed_loop_on_axis,
        "closed_loop_poles": v.closed_loop_poles.iter().map(|p| json!([finite(p.re), finite(p.im)])).collect::<Vec<_>>(),
        "stable": v.stable,
        "agrees": v.agrees,
    })
}

fn stiffness(args: &StiffnessArgs) -> Result<Value, Failure> {
    let machine = load(&args.machine)?;
    let hand: HandModel =
        serde_json::from_str(&args.hand).map_err(|e| Failure::usage(format!("--hand: {e}")))?;
    let joystick = &machine.joystick;
    let gains = joystick.profile(&args.profile).ok_or_else(|| {
        Failure::usage(format!(
            "--profile: {:?} is not a gain profile of {} ({})",
            args.profile,
            machine.id,
            joystick.profile_names().join(", ")
        ))
    })?;
    let axes: Vec<Value> = JOYSTICK_AXES
        .iter()
        .zip(&gains)
        .enumerate()
        .map(|(k, (axis, g))| {
            let c = certify_gains(joystick, &hand, k, g);
            json!({
                "axis": axis,
                "margin": c.margin,
                "margin_with_hand": c.margin_with_hand,
                "certified": c.certified,
                "mass": flotor_inertia(joystick, k),
                "damping": g.kd,
                "k_max": g.kp_max,
                "largest_certified_k_max": c.largest_certified_k_max,
                "headroom": 1.0 - g.kp_max / c.largest_certified_k_max,
            })
        })
        .collect();
    Ok(json!({ "machine": machine.id, "profile": args.profile, "hand": hand, "axes": axes }))
}
