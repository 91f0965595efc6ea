//! What a session is asked to be — the body of `POST /api/sessions` and a `[[sessions]]`
//! entry of the config file — and starting one from it.

use super::parameters::Parameters;
use super::session::{EventSink, HandleInfo, LiveSession, Modes, NoteSink, SessionInfo, Source};
use crate::catalog::{Catalog, SessionEntry};
use crate::launch::{BackendChoice, soil, spawn_machine_with};
use control_core::controller::{ControlMode, ControllerConfig, ReflectionMode};
use control_core::machine::{DEFAULT_GAIN_PROFILE, Machine};
use hydrotwin_hardware::protocol::LinkKey;
use hydrotwin_record::Recorder;
use hydrotwin_session::live::{SessionCommand, SessionEvent};
use hydrotwin_sim::identify::LoadModelChoice;
use hydrotwin_sim::machines;
use serde::{Deserialize, Serialize};
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;

/// Where a session's machine is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BackendKind {
    /// The simulator.
    #[default]
    Sim,
    /// A machine over UDP (docs/hardware-protocol.md).
    Hardware,
    /// An MCAP recording played back.
    Replay,
}

impl BackendKind {
    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::Hardware => "hardware",
            Self::Replay => "replay",
        }
    }
}

/// A session to start.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SessionSpec {
    /// Machine id (default: the scenario's machine, else `excavator-cat215`; a replay uses
    /// the recording's).
    #[serde(default)]
    pub machine: Option<String>,
    /// `sim` (default), `hardware` or `replay`.
    #[serde(default)]
    pub backend: BackendKind,
    /// Sim: the scenario (built-in name) whose world and start pose to use (its scripted
    /// operator is not: a trainee drives). Default: flat soil, home pose.
    #[serde(default)]
    pub scenario: Option<String>,
    /// `rate` (default, or the scenario's) or `position`.
    #[serde(default)]
    pub control_mode: Option<ControlMode>,
    /// Reflection mode (default `stiffness`, or the scenario's).
    #[serde(default)]
    pub reflection: Option<ReflectionMode>,
    /// Who drives it (kept in the catalog with the session).
    #[serde(default)]
    pub trainee: Option<String>,
    /// Hardware: the machine's UDP address, `host:port`.
    #[serde(default)]
    pub address: Option<String>,
    /// A joystick gateway's UDP address, `host:port` (sim or hardware): it drives the
    /// session instead of published input, and feels the laws.
    #[serde(default)]
    pub joystick: Option<String>,
    /// Replay: the recording's catalog id.
    #[serde(default)]
    pub recording: Option<i64>,
    /// Replay: playback speed (default 1).
    #[serde(default)]
    pub speed: Option<f64>,
    /// Sim: sensor-noise seed (default: the scenario's, else the session number).
    #[serde(default)]
    pub seed: Option<u64>,
    /// The machine file's joystick gain profile to start with (default `default`, certified
    /// on the built-in machines; `thesis-table-6-7` / `thesis-table-6-9` are the thesis's
    /// tables as printed).
    #[serde(default)]
    pub gain_profile: Option<String>,
    /// Start even though the profile breaks the certificate (4.14): a trainer's knowing
    /// choice, kept in the event log; the session shows itself uncertified.
    #[serde(default)]
    pub force_uncertified: bool,
    /// The force estimate's free-motion model: `dynamic` (default: the machine file's rigid
    /// body and friction) or `static` (the thesis's g(q), 6.5–6.9).
    #[serde(default)]
    pub load_model: Option<String>,
}

/// Why a session cannot start: the field at fault and why, or the machinery behind it.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// A field of the spec.
    #[error("{field}: {reason}")]
    Field {
        /// The field.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// The session could not start (its thread, socket or file).
    #[error("{0}")]
    Start(String),
}

/// The key of `machine`'s links (its I/O computer's and its joystick gateway's):
/// `<data_dir>/link-keys/<machine id>.key`, readable by the server's user only.
fn link_key(
    ctx: &Context<'_>,
    machine: &Machine,
    for_field: &'static str,
) -> Result<LinkKey, SpecError> {
    let dir = ctx.link_keys.ok_or_else(|| {
        field(
            for_field,
            "a link needs its key, and this server has no data directory",
        )
    })?;
    LinkKey::read(&dir.join(format!("{}.key", machine.id))).map_err(|e| {
        field(
            for_field,
            format!("{e} (create it with `hydrotwin link-key --out FILE`)"),
        )
    })
}

fn field(field: &'static str, reason: impl Into<String>) -> SpecError {
    SpecError::Field {
        field,
        reason: reason.into(),
    }
}

/// What a server needs to start a session.
pub struct Context<'a> {
    /// This server run's id.
    pub server_id: &'a str,
    /// Control rate, Hz.
    pub control_rate_hz: f64,
    /// Streaming rate, Hz.
    pub stream_rate_hz: f64,
    /// Where recordings go (`None`: not recorded).
    pub recordings: Option<&'a std::path::Path>,
    /// Where identified sets are (`None`: no data directory).
    pub identified: Option<&'a std::path::Path>,
    /// Where the machine links' keys are, `<machine id>.key` (`None`: no data directory).
    pub link_keys: Option<&'a std::path::Path>,
    /// How long an operator lease lasts without its holder's input or heartbeat.
    pub lease_timeout: std::time::Duration,
    /// The catalog.
    pub catalog: &'a std::sync::Arc<Catalog>,
}

/// Starts the session `spec` asks for as `id`.
pub fn start(spec: &SessionSpec, id: String, ctx: &Context<'_>) -> Result<LiveSession, SpecError> {
    if spec.backend != BackendKind::Sim && (spec.scenario.is_some() || spec.seed.is_some()) {
        return Err(field(
            "scenario",
            "scenario and seed are for simulated sessions",
        ));
    }
    if spec.backend == BackendKind::Replay && spec.load_model.is_some() {
        return Err(field("load_model", "a replay estimates nothing"));
    }
    if spec.backend == BackendKind::Replay && spec.joystick.is_some() {
        return Err(field("joystick", "a replay has no joystick"));
    }
    if spec.backend != BackendKind::Hardware && spec.address.is_some() {
        return Err(field("address", "only a hardware session has an address"));
    }
    if spec.backend != BackendKind::Replay && (spec.recording.is_some() || spec.speed.is_some()) {
        return Err(field(
            "recording",
            "recording and speed are for replay sessions",
        ));
    }
    if spec.backend == BackendKind::Replay {
        return start_replay(spec, id, ctx);
    }
    let scenario = spec
        .scenario
        .as_deref()
        .map(|name| {
            if !hydrotwin_sim::scenario::BUILTIN
                .iter()
                .any(|(n, _)| *n == name)
            {
                let known: Vec<&str> = hydrotwin_sim::scenario::BUILTIN
                    .iter()
                    .map(|(n, _)| *n)
                    .collect();
                return Err(field(
                    "scenario",
                    format!("{name:?} is not a scenario ({})", known.join(", ")),
                ));
            }
            hydrotwin_sim::scenario::load(name).map_err(|e| field("scenario", e.to_string()))
        })
        .transpose()?;
    let machine_id = spec
        .machine
        .clone()
        .or_else(|| scenario.as_ref().map(|s| s.file.machine.clone()))
        .unwrap_or_else(|| "excavator-cat215".into());
    if !machines::BUILTIN.iter().any(|(n, _, _)| *n == machine_id) {
        let known: Vec<&str> = machines::BUILTIN.iter().map(|(n, _, _)| *n).collect();
        return Err(field(
            "machine",
            format!("{machine_id:?} is not a machine ({})", known.join(", ")),
        ));
    }
    let machine = machines::load(&machine_id).map_err(|e| field("machine", e.to_string()))?;
    let control = spec
        .control_mode
        .or_else(|| scenario.as_ref().map(|s| s.file.mode))
        .unwrap_or(ControlMode::Rate);
    let reflection = spec
        .reflection
        .or_else(|| scenario.as_ref().map(|s| s.file.reflection))
        .unwrap_or(ReflectionMode::Stiffness);
    let choice = match spec.backend {
        BackendKind::Hardware => {
            let address = spec.address.as_deref().ok_or_else(|| {
                field("address", "a hardware session needs the machine's address")
            })?;
            let machine_addr: SocketAddr = address
                .to_socket_addrs()
                .ok()
                .and_then(|mut a| a.next())
                .ok_or_else(|| field("address", format!("{address:?} is not host:port")))?;
            BackendChoice::Hardware {
                machine: machine_addr,
                key: link_key(ctx, &machine, "address")?,
            }
        }
        _ => BackendChoice::Sim {
            world: scenario
                .as_ref()
                .map_or_else(|| soil(&machine), |s| s.world(&machine)),
            start_rad: scenario.as_ref().and_then(|s| s.start_rad()),
            payload_kg: scenario
                .as_ref()
                .and_then(|s| s.file.environment.payload_kg)
                .unwrap_or(0.0),
            seed: spec
                .seed
                .or_else(|| scenario.as_ref().map(|s| s.file.seed))
                .unwrap_or(1),
        },
    };
    let joystick = spec
        .joystick
        .as_deref()
        .map(|a| {
            a.to_socket_addrs()
                .ok()
                .and_then(|mut a| a.next())
                .ok_or_else(|| field("joystick", format!("{a:?} is not host:port")))
                .and_then(|address| Ok((address, link_key(ctx, &machine, "joystick")?)))
        })
        .transpose()?;
    let load_model_choice = match spec.load_model.as_deref() {
        None => LoadModelChoice::default(),
        Some(name) => {
            session_load_model(name, ctx.identified).map_err(|why| field("load_model", why))?
        }
    };
    let load_model = load_model_choice.kind();
    let profile = spec.gain_profile.as_deref().unwrap_or(DEFAULT_GAIN_PROFILE);
    let parameters = Parameters::new(
        machine.joystick.clone(),
        ControllerConfig::default().hand,
        profile,
    )
    .ok_or_else(|| {
        field(
            "gain_profile",
            format!(
                "{profile:?} is not a gain profile of {} ({})",
                machine.id,
                machine.joystick.profile_names().join(", ")
            ),
        )
    })?;
    let gains = parameters.current().axes;
    let forced = match parameters.certify(&gains) {
        Ok(()) => false,
        Err(_) if spec.force_uncertified => true,
        Err(why) => {
            return Err(field(
                "gain_profile",
                format!("{why}; set force_uncertified to start with it knowingly"),
            ));
        }
    };
    let handle = spawn_machine_with(
        &machine,
        ctx.control_rate_hz,
        choice,
        joystick,
        &load_model_choice,
    )
    .map_err(|e| SpecError::Start(e.to_string()))?;
    let set_gains = gains
        .iter()
        .enumerate()
        .filter(|(a, g)| machine.joystick.gains[*a] != **g)
        .map(|(axis, g)| SessionCommand::SetGains {
            axis,
            gains: *g,
            force: forced,
        });
    for command in [
        SessionCommand::SetMode(control),
        SessionCommand::SetReflection(reflection),
        SessionCommand::SetLoadModel(load_model),
    ]
    .into_iter()
    .chain(set_gains)
    {
        handle
            .commander()
            .send(command)
            .map_err(|e| SpecError::Start(e.to_string()))?;
    }
    // A recording that cannot start (a read-only or missing directory, a full disk) leaves
    // the session running, not recording: its status and the event log say why.
    let recording: Result<Option<(Recorder, u64, i64)>, String> = match ctx.recordings {
        Some(dir) => {
            let path = dir.join(format!("{}-{id}.mcap", ctx.server_id));
            Recorder::create(&path, 8192)
                .map_err(|e| hydrotwin_record::with_causes(&e))
                .and_then(|recorder| {
                    let record_every = (ctx.control_rate_hz / 100.0).round().max(1.0) as u64;
                    let catalog_id = ctx
                        .catalog
                        .recording_started(ctx.server_id, &id, &machine.id, &path)
                        .map_err(|e| e.to_string())?;
                    Ok(Some((recorder, record_every, catalog_id)))
                })
        }
        None => Ok(None),
    };
    let info = SessionInfo {
        id,
        machine: machine.id.clone(),
        backend: spec.backend.name().into(),
        scenario: scenario.as_ref().map(|s| s.file.name.clone()),
        trainee: spec.trainee.clone(),
        recording: recording
            .as_ref()
            .ok()
            .and_then(|r| r.as_ref().map(|r| r.2)),
        joystick: spec.joystick.clone(),
        coordinates: machine
            .task_coordinates()
            .iter()
            .map(|c| c.name().to_owned())
            .collect(),
        handle: Some(HandleInfo::of(&machine)),
        started_ms: crate::catalog::now_ms(),
    };
    let modes = Modes {
        control_mode: control.name().into(),
        reflection: reflection.name().into(),
        load_model: load_model_choice.describe(),
    };
    catalog_started(ctx, &info, &modes)?;
    let stream_every = (ctx.control_rate_hz / ctx.stream_rate_hz).round().max(1.0) as u64;
    let events = machine_event_log(ctx, &info.id, machine);
    let notes = session_notes(ctx, &info.id);
    LiveSession::new(
        info,
        modes,
        Some(parameters),
        Source::Live {
            handle,
            stream_every,
            recording: recording.map(|r| r.map(|(r, every, _)| (r, every))),
            events,
            notes,
        },
    )
    .map(|session| session.with_lease_timeout(ctx.lease_timeout))
    .map_err(|e| SpecError::Start(e.to_string()))
}

/// What the session's machine does goes to the event log as the machine's own entries
/// (role `machine`, principal the machine's id; outcome the session time it happened at).
fn machine_event_log(ctx: &Context<'_>, session: &str, machine: Machine) -> EventSink {
    let catalog = std::sync::Arc::clone(ctx.catalog);
    let (server, session) = (ctx.server_id.to_owned(), session.to_owned());
    Box::new(move |e: &SessionEvent| {
        if let Err(why) = catalog.log_event(
            &server,
            Some(&session),
            ("machine", &machine.id),
            e.event.kind(),
            &e.event.detail(&machine),
            &format!("at {:.3} s", e.time_s),
        ) {
            tracing::warn!("machine event not kept: {why}");
        }
    })
}

/// The session's own notes to the event log, as the server's.
fn session_notes(ctx: &Context<'_>, session: &str) -> NoteSink {
    let catalog = std::sync::Arc::clone(ctx.catalog);
    let (server, session) = (ctx.server_id.to_owned(), session.to_owned());
    Box::new(move |action: &str, outcome: &str| {
        if let Err(why) = catalog.log_event(
            &server,
            Some(&session),
            ("server", "recorder"),
            action,
            "",
            outcome,
        ) {
            tracing::warn!("event not kept: {why}");
        }
    })
}

fn catalog_started(ctx: &Context<'_>, info: &SessionInfo, modes: &Modes) -> Result<(), SpecError> {
    ctx.catalog
        .session_started(&SessionEntry {
            server: ctx.server_id,
            id: &info.id,
            machine: &info.machine,
            backend: &info.backend,
            scenario: info.scenario.as_deref(),
            control_mode: &modes.control_mode,
            reflection: &modes.reflection,
            trainee: info.trainee.as_deref(),
        })
        .map_err(|e| SpecError::Start(e.to_string()))
}

fn start_replay(
    spec: &SessionSpec,
    id: String,
    ctx: &Context<'_>,
) -> Result<LiveSession, SpecError> {
    let recording_id = spec.recording.ok_or_else(|| {
        field(
            "recording",
            "a replay needs a recording id (GET /api/recordings)",
        )
    })?;
    let entry = ctx
        .catalog
        .recording(recording_id)
        .map_err(|e| SpecError::Start(e.to_string()))?
        .ok_or_else(|| field("recording", format!("no recording {recording_id}")))?;
    if spec.machine.as_ref().is_some_and(|m| *m != entry.machine) {
        return Err(field(
            "machine",
            format!("recording {recording_id} is of {}", entry.machine),
        ));
    }
    let speed = spec.speed.unwrap_or(1.0);
    if !(speed.is_finite() && (0.01..=100.0).contains(&speed)) {
        return Err(field("speed", format!("{speed}: expected 0.01 to 100")));
    }
    let path: PathBuf = entry.path.clone();
    if !path.is_file() {
        return Err(field(
            "recording",
            format!(
                "recording {recording_id}'s file {} is missing",
                path.display()
            ),
        ));
    }
    let machine = machines::load(&entry.machine).ok();
    let coordinates = machine
        .as_ref()
        .map(|m| {
            m.task_coordinates()
                .iter()
                .map(|c| c.name().to_owned())
                .collect()
        })
        .unwrap_or_default();
    let info = SessionInfo {
        id,
        machine: entry.machine.clone(),
        backend: BackendKind::Replay.name().into(),
        scenario: None,
        trainee: spec.trainee.clone(),
        recording: Some(recording_id),
        joystick: None,
        coordinates,
        handle: machine.as_ref().map(HandleInfo::of),
        started_ms: crate::catalog::now_ms(),
    };
    let modes = Modes {
        control_mode: "recorded".into(),
        reflection: "recorded".into(),
        load_model: "recorded".into(),
    };
    catalog_started(ctx, &info, &modes)?;
    LiveSession::new(info, modes, None, Source::Replay { path, speed })
        .map_err(|e| SpecError::Start(e.to_string()))
}

/// A session's `load_model`: `static`, `dynamic`, or an identified set `NAME.json` in the
/// server's `<data_dir>/identified` (a client names no other file on the server).
fn session_load_model(
    name: &str,
    identified: Option<&std::path::Path>,
) -> Result<LoadModelChoice, String> {
    if !name.ends_with(".json") {
        return LoadModelChoice::parse(name);
    }
    let plain = std::path::Path::new(name)
        .components()
        .all(|c| matches!(c, std::path::Component::Normal(_)))
        && !name.contains(['/', '\\']);
    if !plain {
        return Err(format!(
            "{name:?}: an identified set is named by its file name in the server's data directory (identified/)"
        ));
    }
    let dir = identified.ok_or_else(|| {
        format!("{name:?}: this server has no data directory for identified sets")
    })?;
    LoadModelChoice::parse(&dir.join(name).to_string_lossy())
}
