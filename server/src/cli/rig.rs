//! `hydrotwin rig`: the simulated machine behind the hardware protocol over UDP, with
//! injectable impairments, until killed.

use super::{Failure, MachineArg, load};
use hydrotwin_hardware::protocol::LinkKey;
use hydrotwin_hardware::rig::{Impairments, run};
use serde_json::{Value, json};
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

#[derive(Debug, clap::Args)]
pub(super) struct RigArgs {
    #[command(flatten)]
    machine: MachineArg,
    /// UDP address to listen on (port 0: any; the address is printed on stderr).
    #[arg(long)]
    listen: SocketAddr,
    /// The machine link's key file (`hydrotwin link-key --out FILE`; the server's is
    /// `<data_dir>/link-keys/<machine id>.key`).
    #[arg(long)]
    key_file: PathBuf,
    /// Share of sensor frames lost, 0–1.
    #[arg(long, default_value_t = 0.0)]
    loss: f64,
    /// Added delay of sensor frames, ms.
    #[arg(long, default_value_t = 0.0)]
    delay_ms: f64,
    /// Share of sensor frames sent twice, 0–1.
    #[arg(long, default_value_t = 0.0)]
    duplicate: f64,
    /// Share of sensor frames corrupted, 0–1.
    #[arg(long, default_value_t = 0.0)]
    corrupt: f64,
    /// Stop answering after this many seconds (the link cut).
    #[arg(long)]
    freeze_after_s: Option<f64>,
    /// Seed of the sensor noise and the impairments.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

pub(super) fn run_rig(args: RigArgs) -> Result<Value, Failure> {
    let share = |name: &str, v: f64| {
        if (0.0..=1.0).contains(&v) {
            Ok(v)
        } else {
            Err(Failure::usage(format!("--{name} {v} is not in [0, 1]")))
        }
    };
    let impairments = Impairments {
        loss: share("loss", args.loss)?,
        duplicate: share("duplicate", args.duplicate)?,
        corrupt: share("corrupt", args.corrupt)?,
        delay: Duration::try_from_secs_f64(args.delay_ms / 1e3)
            .map_err(|_| Failure::usage(format!("--delay-ms {} is not a delay", args.delay_ms)))?,
        freeze_after: args
            .freeze_after_s
            .map(|s| {
                Duration::try_from_secs_f64(s)
                    .map_err(|_| Failure::usage(format!("--freeze-after-s {s} is not a time")))
            })
            .transpose()?,
    };
    let machine = load(&args.machine)?;
    let key = LinkKey::read(&args.key_file).map_err(|e| Failure::input("link_key", e))?;
    let socket = UdpSocket::bind(args.listen)
        .map_err(|e| Failure::input("rig", format!("{}: {e}", args.listen)))?;
    let addr = socket
        .local_addr()
        .map_err(|e| Failure::input("rig", e.to_string()))?;
    eprintln!("hydrotwin rig: listening on {addr} ({})", machine.id);
    let stop = Arc::new(AtomicBool::new(false));
    run(&machine, socket, key, impairments, args.seed, &stop)
        .map_err(|e| Failure::input("rig", e))?;
    Ok(json!({"rig": addr.to_string(), "stopped": true}))
}

#[derive(Debug, clap::Args)]
pub(super) struct LinkKeyArgs {
    /// The key file to create (it must not exist).
    #[arg(long)]
    out: PathBuf,
}

pub(super) fn new_link_key(args: LinkKeyArgs) -> Result<Value, Failure> {
    LinkKey::write_new(&args.out).map_err(|e| Failure::input("link_key", e))?;
    Ok(json!({"link_key": args.out.display().to_string(), "mode": "0600"}))
}
