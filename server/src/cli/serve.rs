//! `hydrotwin serve`: live sessions over HTTP and `foxglove.websocket.v1`, until SIGINT or
//! SIGTERM.

use super::Failure;
use crate::serve::{ServeConfig, start};
use serde_json::{Value, json};
use std::net::SocketAddr;

#[derive(Debug, clap::Args)]
pub(super) struct ServeArgs {
    /// Address and port to listen on.
    #[arg(long, default_value = "127.0.0.1:8080")]
    bind: SocketAddr,
}

pub(super) fn run(args: ServeArgs) -> Result<Value, Failure> {
    let runtime = tokio::runtime::Runtime::new()
        .map_err(|e| Failure::input("server", format!("the async runtime: {e}")))?;
    runtime.block_on(async {
        let config = ServeConfig {
            bind: args.bind,
            ..ServeConfig::default()
        };
        let running = start(config)
            .await
            .map_err(|e| Failure::input("server", e.to_string()))?;
        eprintln!(
            "hydrotwin: serving on http://{0} (foxglove.websocket.v1 at ws://{0}/ws)",
            running.addr
        );
        shutdown_signal().await;
        eprintln!("hydrotwin: shutting down");
        let addr = running.addr;
        running.shutdown().await;
        Ok(json!({"served": addr.to_string(), "stopped": true}))
    })
}

async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        if let Ok(mut term) = signal(SignalKind::terminate()) {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
            return;
        }
    }
    let _ = tokio::signal::ctrl_c().await;
}
