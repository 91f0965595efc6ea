//! `hydrotwin snapshot`: a PNG of the twin at given joints or at a moment of a recording.

use super::{Failure, MachineArg, load};
use hydrotwin_record::Topic;
use hydrotwin_render::{Camera, Overlays, Renderer, StreamedState};
use serde_json::{Value, json};
use std::path::PathBuf;

#[derive(Debug, clap::Args)]
pub(super) struct SnapshotArgs {
    #[command(flatten)]
    machine: MachineArg,
    /// Joint angles, rad, comma-separated (one per joint).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        conflicts_with = "mcap"
    )]
    joints: Option<Vec<f64>>,
    /// A recording: the state at `--t` (joints, force estimate, target, stiffness).
    #[arg(long, requires = "t")]
    mcap: Option<PathBuf>,
    /// Seconds into the recording (its first message is 0).
    #[arg(long)]
    t: Option<f64>,
    /// `side`, `top`, `operator` or `iso`.
    #[arg(long, default_value = "iso")]
    camera: String,
    /// Width×height in pixels, e.g. 1280x720.
    #[arg(long, default_value = "1280x720")]
    size: String,
    /// A built-in scenario whose world (ground, rocks, trees) to show.
    #[arg(long)]
    scenario: Option<String>,
    /// The PNG to write.
    #[arg(long)]
    out: PathBuf,
}

/// `WxH` → (w, h).
pub(crate) fn parse_size(size: &str) -> Option<(u32, u32)> {
    let (w, h) = size.split_once(['x', 'X', '×'])?;
    Some((w.trim().parse().ok()?, h.trim().parse().ok()?))
}

/// The state at `t_s` into a recording (the latest message of each topic at or before it).
fn recorded_state(path: &std::path::Path, t_s: f64) -> Result<StreamedState, Failure> {
    let recording =
        hydrotwin_record::read(path).map_err(|e| Failure::input("mcap", e.to_string()))?;
    let start = recording
        .messages
        .first()
        .map(|m| m.log_time_ns)
        .ok_or_else(|| Failure::input("mcap", format!("{} holds no message", path.display())))?;
    let at = start.saturating_add((t_s.max(0.0) * 1e9) as u64);
    let latest = |topic: Topic| {
        recording
            .topic(topic)
            .take_while(|m| m.log_time_ns <= at)
            .last()
            .map(|m| m.message())
    };
    let state = StreamedState::from_latest(latest);
    if state.joints_rad.is_empty() {
        return Err(Failure::input(
            "mcap",
            format!("no /machine/joints at or before t = {t_s} s"),
        ));
    }
    Ok(state)
}

pub(super) fn run(args: SnapshotArgs) -> Result<Value, Failure> {
    let machine = load(&args.machine)?;
    let camera = Camera::from_name(&args.camera).ok_or_else(|| {
        let known: Vec<&str> = Camera::ALL.iter().map(|(n, _)| *n).collect();
        Failure::usage(format!(
            "--camera {:?}: expected {}",
            args.camera,
            known.join(", ")
        ))
    })?;
    let (width, height) = parse_size(&args.size).ok_or_else(|| {
        Failure::usage(format!(
            "--size {:?}: expected WxH, e.g. 1280x720",
            args.size
        ))
    })?;
    let n = machine.joints.len();
    let (joints, overlays) = match (&args.joints, &args.mcap, args.t) {
        (Some(q), None, _) => {
            if q.len() != n || q.iter().any(|v| !v.is_finite()) {
                return Err(Failure::usage(format!(
                    "--joints needs {n} finite angles (rad) for {}, got {q:?}",
                    machine.id
                )));
            }
            (q.clone(), Overlays::default())
        }
        (None, Some(path), Some(t)) => {
            let state = recorded_state(path, t)?;
            if state.joints_rad.len() != n {
                return Err(Failure::input(
                    "mcap",
                    format!(
                        "the recording has {} joints, {} has {n}",
                        state.joints_rad.len(),
                        machine.id
                    ),
                ));
            }
            (state.joints_rad.clone(), state.overlays(&machine))
        }
        _ => return Err(Failure::usage("give --joints, or --mcap with --t")),
    };
    let world = match &args.scenario {
        Some(name) => {
            let s = hydrotwin_sim::scenario::load(name)
                .map_err(|e| Failure::input("scenario", e.to_string()))?;
            Some(s.world(&machine))
        }
        None => None,
    };
    let renderer = Renderer::new().map_err(|e| Failure::input("render", e.to_string()))?;
    let started = std::time::Instant::now();
    let bytes = hydrotwin_render::snapshot(
        &renderer,
        &machine,
        &joints,
        overlays,
        world.as_ref(),
        camera,
        (width, height),
    )
    .map_err(|e| match e {
        hydrotwin_render::RenderError::Size { .. } => Failure::usage(e.to_string()),
        other => Failure::input("render", other.to_string()),
    })?;
    let rendered_s = started.elapsed().as_secs_f64();
    std::fs::write(&args.out, &bytes)
        .map_err(|e| Failure::input("output", format!("{}: {e}", args.out.display())))?;
    Ok(json!({
        "out": args.out.display().to_string(),
        "width": width,
        "height": height,
        "camera": args.camera,
        "adapter": renderer.adapter,
        "render_s": rendered_s,
        "bytes": bytes.len(),
    }))
}
