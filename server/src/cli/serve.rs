//! `hydrotwin serve`: live sessions over HTTP and `foxglove.websocket.v1`, until SIGINT or
//! SIGTERM.

use super::Failure;
use hydrotwin_serve::auth::{TokenEntry, Tokens};
use hydrotwin_serve::hub::HubConfig;
use hydrotwin_serve::{LogFormat, ServeConfig, start};
use hydrotwin_sim::input::parse_toml;
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

#[derive(Debug, clap::Args)]
pub(super) struct ServeArgs {
    /// Settings file (TOML; every key and its default: assets/serve.toml). Flags win over it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Address and port to listen on [default: 127.0.0.1:8080].
    #[arg(long)]
    bind: Option<SocketAddr>,
    /// Data directory: tokens in `tokens.toml` (generated and printed on first start),
    /// session recordings in `recordings/`, the catalog in `hydrotwin.sqlite`
    /// [default: data].
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// Let clients without a token watch [default: only when bound to loopback].
    #[arg(long)]
    allow_anonymous_watch: Option<bool>,
    /// Serve the browser console from this `web/` directory instead of the built-in copy
    /// (for working on the console without rebuilding).
    #[arg(long)]
    web_dir: Option<PathBuf>,
    /// Join a site: its NATS bus (`nats://HOST:PORT`, several comma-separated), with
    /// `--site` and `--server-name` (or the config file's `[site]`).
    #[arg(long, requires_all = ["site", "server_name"])]
    nats: Option<String>,
    /// The site's name on the bus.
    #[arg(long, requires = "nats")]
    site: Option<String>,
    /// This server's name on the site.
    #[arg(long, requires = "nats")]
    server_name: Option<String>,
}

#[derive(Debug, clap::Args)]
pub(super) struct HubArgs {
    /// Settings file (TOML: `bind`, `data_dir`, `tokens`, `[site]` with the bus's credentials
    /// and TLS, …; every key: assets/hub.toml). Flags win over it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The site's NATS bus (`nats://HOST:PORT`, several comma-separated).
    #[arg(long)]
    nats: Option<String>,
    /// The site's name on the bus.
    #[arg(long)]
    site: Option<String>,
    /// The hub's own name on the bus (what it logs under) [default: hub].
    #[arg(long)]
    name: Option<String>,
    /// Address and port to listen on [default: 127.0.0.1:8090].
    #[arg(long)]
    bind: Option<SocketAddr>,
    /// Data directory: tokens in `tokens.toml` (generated and printed on first start), the
    /// hub's own events in `hub.sqlite` [default: hub-data].
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// Let clients without a token watch [default: only when bound to loopback].
    #[arg(long)]
    allow_anonymous_watch: Option<bool>,
    /// Serve the browser console from this `web/` directory instead of the built-in copy.
    #[arg(long)]
    web_dir: Option<PathBuf>,
}

/// A settings file (TOML): its form, or why not (the file, the line, the field).
fn read_config<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, Failure> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Failure::input("config", format!("{}: {e}", path.display())))?;
    parse_toml::<T>(&path.display().to_string(), &text)
        .map_err(|e| Failure::input("config", e.to_string()))
}

/// The hub's settings: the defaults, then the file, then the flags.
fn hub_settings(args: &HubArgs) -> Result<HubConfig, Failure> {
    let mut config = match &args.config {
        Some(path) => read_config::<HubConfig>(path)?,
        None => {
            if args.nats.is_none() || args.site.is_none() {
                return Err(Failure::input(
                    "hub",
                    "--nats URL and --site NAME are needed (or a --config with [site])",
                ));
            }
            HubConfig::default()
        }
    };
    if let Some(url) = &args.nats {
        config.site.url = url.clone();
    }
    if let Some(site) = &args.site {
        config.site.site = site.clone();
    }
    if let Some(name) = &args.name {
        config.site.server_name = name.clone();
    }
    if let Some(bind) = args.bind {
        config.bind = bind;
    }
    if let Some(dir) = &args.data_dir {
        config.data_dir = Some(dir.clone());
    }
    if config.data_dir.is_none() {
        config.data_dir = Some("hub-data".into());
    }
    if let Some(dir) = &args.web_dir {
        config.web_dir = Some(dir.clone());
    }
    if args.allow_anonymous_watch.is_some() {
        config.anonymous_watch = args.allow_anonymous_watch;
    }
    config
        .site
        .check()
        .map_err(|e| Failure::input("config", e))?;
    Ok(config)
}

/// Runs the site console; its logs as `log_format` says, else as its config says.
pub(super) fn run_hub(args: HubArgs, log_format: Option<LogFormat>) -> Result<Value, Failure> {
    let runtime = tokio::runtime::Runtime::new()
        .map_err(|e| Failure::input("hub", format!("the async runtime: {e}")))?;
    runtime.block_on(async {
        let mut config = hub_settings(&args)?;
        let format = log_format.unwrap_or(config.log_format);
        super::init_logging(format);
        if config.tokens.is_empty()
            && let Some(dir) = &config.data_dir
        {
            config.tokens = load_or_create_tokens(dir, format)?;
        }
        let running = hydrotwin_serve::hub::start(config)
            .await
            .map_err(|e| Failure::input("hub", e.to_string()))?;
        notice(
            format,
            &format!(
                "the site console is at http://{} (site {})",
                running.addr, running.state.link.config.site
            ),
        );
        shutdown_signal().await;
        notice(format, "shutting down");
        let addr = running.addr;
        running.shutdown().await;
        Ok(json!({"served": addr.to_string(), "stopped": true}))
    })
}

/// The settings: the defaults (data in `./data`), then the file, then the flags.
fn settings(args: &ServeArgs) -> Result<ServeConfig, Failure> {
    let mut config = match &args.config {
        Some(path) => read_config::<ServeConfig>(path)?,
        None => ServeConfig::cli_default(),
    };
    if let Some(bind) = args.bind {
        config.bind = bind;
    }
    if let Some(dir) = &args.data_dir {
        config.data_dir = Some(dir.clone());
    }
    if config.data_dir.is_none() {
        config.data_dir = ServeConfig::cli_default().data_dir;
    }
    if let Some(dir) = &args.web_dir {
        config.web_dir = Some(dir.clone());
    }
    if args.allow_anonymous_watch.is_some() {
        config.anonymous_watch = args.allow_anonymous_watch;
    }
    if let (Some(url), Some(site), Some(server)) = (&args.nats, &args.site, &args.server_name) {
        // The flags name the bus and the names; credentials stay in the file's `[site]`.
        let mut joined = config
            .site
            .take()
            .unwrap_or_else(|| hydrotwin_serve::site::SiteConfig::new(url, site, server));
        (joined.url, joined.site, joined.server_name) = (url.clone(), site.clone(), server.clone());
        config.site = Some(joined);
    }
    config.check().map_err(|e| Failure::input("config", e))?;
    Ok(config)
}

/// The tokens file's form.
#[derive(serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
struct TokensFile {
    tokens: Vec<TokenEntry>,
}

/// Reads `DIR/tokens.toml`, or creates it with one fresh token per role and prints them (as
/// log events in JSON logs).
fn load_or_create_tokens(dir: &Path, format: LogFormat) -> Result<Vec<TokenEntry>, Failure> {
    let path = dir.join("tokens.toml");
    let io = |e: std::io::Error| Failure::input("data_dir", format!("{}: {e}", path.display()));
    if path.exists() {
        refuse_if_others_may_read(&path)?;
        let text = std::fs::read_to_string(&path).map_err(io)?;
        let file: TokensFile = parse_toml(&path.display().to_string(), &text)
            .map_err(|e| Failure::input("tokens", e.to_string()))?;
        return Ok(file.tokens);
    }
    std::fs::create_dir_all(dir).map_err(io)?;
    let tokens = Tokens::generate();
    let text = toml::to_string(&TokensFile {
        tokens: tokens.clone(),
    })
    .map_err(|e| Failure::input("tokens", e.to_string()))?;
    write_private(&path, &text).map_err(io)?;
    match format {
        LogFormat::Text => {
            eprintln!("hydrotwin: created {} with these tokens:", path.display());
            for t in &tokens {
                eprintln!("  {:<10} {}", t.name, t.token);
            }
        }
        LogFormat::Json => {
            for t in &tokens {
                tracing::info!(file = %path.display(), role = %t.name, token = %t.token, "token created");
            }
        }
    }
    Ok(tokens)
}

/// Writes a new file readable by its owner only (mode 0600 on Unix).
fn write_private(path: &Path, text: &str) -> std::io::Result<()> {
    use std::io::Write;
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
    options.open(path)?.write_all(text.as_bytes())
}

/// Refuses a secrets file that others than its owner may read (Unix).
fn refuse_if_others_may_read(path: &Path) -> Result<(), Failure> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path)
            .map_err(|e| Failure::input("tokens", format!("{}: {e}", path.display())))?
            .permissions()
            .mode();
        if mode & 0o077 != 0 {
            return Err(Failure::input(
                "tokens",
                format!(
                    "{} is readable by others (mode {:o}): chmod 600 it",
                    path.display(),
                    mode & 0o777
                ),
            ));
        }
    }
    Ok(())
}

/// Runs the server; its logs as `log_format` says, else as its config says.
pub(super) fn run(args: ServeArgs, log_format: Option<LogFormat>) -> Result<Value, Failure> {
    let runtime = tokio::runtime::Runtime::new()
        .map_err(|e| Failure::input("server", format!("the async runtime: {e}")))?;
    runtime.block_on(async {
        let mut config = settings(&args)?;
        let format = log_format.unwrap_or(config.log_format);
        super::init_logging(format);
        if config.tokens.is_empty()
            && let Some(dir) = &config.data_dir
        {
            config.tokens = load_or_create_tokens(dir, format)?;
        }
        let running = start(config)
            .await
            .map_err(|e| Failure::input("server", e.to_string()))?;
        notice(
            format,
            &format!(
                "the console is at http://{0} (foxglove.websocket.v1 at ws://{0}/ws)",
                running.addr
            ),
        );
        shutdown_signal().await;
        notice(format, "shutting down");
        let addr = running.addr;
        running.shutdown().await;
        Ok(json!({"served": addr.to_string(), "stopped": true}))
    })
}

/// A notice for whoever started the command: a line on stderr, or an `info` event in JSON
/// logs (so that a log collector reads every line).
fn notice(format: LogFormat, text: &str) {
    match format {
        LogFormat::Text => eprintln!("hydrotwin: {text}"),
        LogFormat::Json => tracing::info!("{text}"),
    }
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
