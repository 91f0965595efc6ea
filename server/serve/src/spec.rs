//! What a session is asked to be — the body of `POST /api/sessions` and a `[[sessions]]`
//! entry of the config file — and starting one from it.

use super::parameters::Parameters;
use super::session::{EventSink, HandleInfo, LiveSession, Modes, NoteSink, SessionInfo, Source};
use crate::attempt::{AttemptSetup, AttemptSink, LiveAttempt};
use crate::catalog::{Catalog, SessionEntry};
use crate::launch::{BackendChoice, ControllerSetup, soil, spawn_machine_with};
use control_core::controller::{ControlMode, ControllerConfig, ReflectionMode};
use control_core::machine::{DEFAULT_GAIN_PROFILE, Machine};
use hydrotwin_hardware::protocol::LinkKey;
use hydrotwin_record::{Recorder, RecordingInfo};
use hydrotwin_session::live::{SessionCommand, SessionEvent, SessionHandle};
use hydrotwin_sim::identify::LoadModelChoice;
use hydrotwin_sim::machines;
use hydrotwin_sim::scenario::Scenario;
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

/// A session to start, as written: the body of `POST /api/sessions` and a `[[sessions]]`
/// entry. Flat, with `backend` (default `sim`) naming which of the other fields apply;
/// [`SessionSpec`] is its checked, tagged form, and refuses a field its backend does not take.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SessionRequest {
    /// Machine id (default: the scenario's machine, else `excavator-cat215`; a replay uses
    /// the recording's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub machine: Option<String>,
    /// `sim` (default), `hardware` or `replay`.
    #[serde(default)]
    pub backend: BackendKind,
    /// Sim: the scenario (built-in name) whose world and start pose to use (its scripted
    /// operator is not: a trainee drives). Default: flat soil, home pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenario: Option<String>,
    /// Sim and hardware: `rate` (default, or the scenario's) or `position`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control_mode: Option<ControlMode>,
    /// Sim and hardware: reflection mode (default `stiffness`, or the scenario's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reflection: Option<ReflectionMode>,
    /// Who drives it (kept in the catalog with the session).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trainee: Option<String>,
    /// Hardware: the machine's UDP address, `host:port`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub address: Option<String>,
    /// Sim and hardware: a joystick gateway's UDP address, `host:port`: it drives the
    /// session instead of published input, and feels the laws.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joystick: Option<String>,
    /// Replay: the recording's catalog id.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording: Option<i64>,
    /// Replay: playback speed (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed: Option<f64>,
    /// Sim: sensor-noise seed (default: the scenario's, else 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Sim and hardware: the machine file's joystick gain profile to start with (default
    /// `default`, certified on the built-in machines; `thesis-table-6-7` /
    /// `thesis-table-6-9` are the thesis's tables as printed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain_profile: Option<String>,
    /// Sim and hardware: start even though the profile breaks the certificate (4.14): a
    /// trainer's knowing choice, kept in the event log; the session shows itself uncertified.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub force_uncertified: bool,
    /// Sim and hardware: the force estimate's free-motion model: `dynamic` (default: the
    /// machine file's rigid body and friction), `static` (the thesis's g(q), 6.5–6.9) or an
    /// identified set `NAME.json`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_model: Option<String>,
}

/// A session to start, by where its machine is, each backend with only what it takes.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(try_from = "SessionRequest", into = "SessionRequest")]
pub enum SessionSpec {
    /// The simulator, in a scenario's world and start pose or on flat soil at home.
    Sim {
        /// The scenario (a built-in name).
        scenario: Option<String>,
        /// Sensor-noise seed (default: the scenario's, else 1).
        seed: Option<u64>,
        /// How it is driven.
        live: LiveSpec,
    },
    /// A machine over UDP (docs/hardware-protocol.md).
    Hardware {
        /// The machine's address, `host:port`.
        address: String,
        /// How it is driven.
        live: LiveSpec,
    },
    /// An MCAP recording played back.
    Replay {
        /// The recording's catalog id.
        recording: i64,
        /// Playback speed (default 1).
        speed: Option<f64>,
        /// The machine it must be of, if given.
        machine: Option<String>,
        /// Who watches it.
        trainee: Option<String>,
    },
}

/// What a session that drives a machine (simulated or real) takes besides its backend.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LiveSpec {
    /// Machine id (default: the scenario's, else `excavator-cat215`).
    pub machine: Option<String>,
    /// Control mode (default `rate`, or the scenario's).
    pub control_mode: Option<ControlMode>,
    /// Reflection mode (default `stiffness`, or the scenario's).
    pub reflection: Option<ReflectionMode>,
    /// Who drives it.
    pub trainee: Option<String>,
    /// A joystick gateway's address, `host:port`.
    pub joystick: Option<String>,
    /// The gain profile to start with (default `default`).
    pub gain_profile: Option<String>,
    /// Start even though the profile breaks the certificate.
    pub force_uncertified: bool,
    /// The free-motion model (default `dynamic`).
    pub load_model: Option<String>,
}

impl Default for SessionSpec {
    /// A simulated excavator on flat soil.
    fn default() -> Self {
        Self::Sim {
            scenario: None,
            seed: None,
            live: LiveSpec::default(),
        }
    }
}

impl SessionSpec {
    /// A simulated session of `machine` in `scenario`'s world (each as by default when
    /// `None`).
    pub fn sim(machine: Option<&str>, scenario: Option<&str>) -> Self {
        Self::Sim {
            scenario: scenario.map(str::to_owned),
            seed: None,
            live: LiveSpec {
                machine: machine.map(str::to_owned),
                ..LiveSpec::default()
            },
        }
    }

    /// Where its machine is.
    pub fn backend(&self) -> BackendKind {
        match self {
            Self::Sim { .. } => BackendKind::Sim,
            Self::Hardware { .. } => BackendKind::Hardware,
            Self::Replay { .. } => BackendKind::Replay,
        }
    }
}

impl TryFrom<SessionRequest> for SessionSpec {
    type Error = SpecError;

    /// The request's backend with its fields; a field that backend does not take is refused,
    /// named, with why.
    fn try_from(r: SessionRequest) -> Result<Self, SpecError> {
        let refuse = |given: bool, name: &'static str, why: &str| {
            if given { Err(field(name, why)) } else { Ok(()) }
        };
        let simulated = r.scenario.is_some() || r.seed.is_some();
        let replayed = r.recording.is_some() || r.speed.is_some();
        if r.backend != BackendKind::Sim {
            refuse(
                simulated,
                "scenario",
                "scenario and seed are for simulated sessions",
            )?;
        }
        if r.backend != BackendKind::Hardware {
            refuse(
                r.address.is_some(),
                "address",
                "only a hardware session has an address",
            )?;
        }
        if r.backend != BackendKind::Replay {
            refuse(
                replayed,
                "recording",
                "recording and speed are for replay sessions",
            )?;
        }
        let live = LiveSpec {
            machine: r.machine,
            control_mode: r.control_mode,
            reflection: r.reflection,
            trainee: r.trainee,
            joystick: r.joystick,
            gain_profile: r.gain_profile,
            force_uncertified: r.force_uncertified,
            load_model: r.load_model,
        };
        Ok(match r.backend {
            BackendKind::Sim => Self::Sim {
                scenario: r.scenario,
                seed: r.seed,
                live,
            },
            BackendKind::Hardware => Self::Hardware {
                address: r.address.ok_or_else(|| {
                    field("address", "a hardware session needs the machine's address")
                })?,
                live,
            },
            BackendKind::Replay => {
                refuse(
                    live.load_model.is_some(),
                    "load_model",
                    "a replay estimates nothing",
                )?;
                refuse(
                    live.joystick.is_some(),
                    "joystick",
                    "a replay has no joystick",
                )?;
                let plays_as_recorded = "a replay plays the modes and gains it recorded";
                refuse(
                    live.control_mode.is_some(),
                    "control_mode",
                    plays_as_recorded,
                )?;
                refuse(live.reflection.is_some(), "reflection", plays_as_recorded)?;
                refuse(
                    live.gain_profile.is_some(),
                    "gain_profile",
                    plays_as_recorded,
                )?;
                refuse(
                    live.force_uncertified,
                    "force_uncertified",
                    plays_as_recorded,
                )?;
                Self::Replay {
                    recording: r.recording.ok_or_else(|| {
                        field(
                            "recording",
                            "a replay needs a recording id (GET /api/recordings)",
                        )
                    })?,
                    speed: r.speed,
                    machine: live.machine,
                    trainee: live.trainee,
                }
            }
        })
    }
}

impl From<SessionSpec> for SessionRequest {
    fn from(spec: SessionSpec) -> Self {
        let backend = spec.backend();
        let live = |request: Self, live: LiveSpec| Self {
            machine: live.machine,
            control_mode: live.control_mode,
            reflection: live.reflection,
            trainee: live.trainee,
            joystick: live.joystick,
            gain_profile: live.gain_profile,
            force_uncertified: live.force_uncertified,
            load_model: live.load_model,
            ..request
        };
        let request = Self {
            backend,
            ..Self::default()
        };
        match spec {
            SessionSpec::Sim {
                scenario,
                seed,
                live: driven,
            } => live(
                Self {
                    scenario,
                    seed,
                    ..request
                },
                driven,
            ),
            SessionSpec::Hardware {
                address,
                live: driven,
            } => live(
                Self {
                    address: Some(address),
                    ..request
                },
                driven,
            ),
            SessionSpec::Replay {
                recording,
                speed,
                machine,
                trainee,
            } => Self {
                recording: Some(recording),
                speed,
                machine,
                trainee,
                ..request
            },
        }
    }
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
    let (live, scenario, address, seed) = match spec {
        SessionSpec::Replay {
            recording,
            speed,
            machine,
            trainee,
        } => {
            let asked = (machine.as_deref(), trainee.clone());
            return start_replay(*recording, speed.unwrap_or(1.0), asked, id, ctx);
        }
        SessionSpec::Sim {
            scenario,
            seed,
            live,
        } => (
            live,
            scenario.as_deref().map(scenario_named).transpose()?,
            None,
            *seed,
        ),
        SessionSpec::Hardware { address, live } => (live, None, Some(address.as_str()), None),
    };
    let scenario = scenario.as_ref();
    let machine = machine_for(live, scenario)?;
    let control = live
        .control_mode
        .or_else(|| scenario.map(|s| s.file.mode))
        .unwrap_or(ControlMode::Rate);
    let reflection = live
        .reflection
        .or_else(|| scenario.map(|s| s.file.reflection))
        .unwrap_or(ReflectionMode::Stiffness);
    let choice = backend_choice(ctx, &machine, scenario, address, seed)?;
    // What its recording keeps: the simulator's seed and world (a real machine's: the soil).
    let (seed, world) = match &choice {
        BackendChoice::Sim { seed, world, .. } => (Some(*seed), world.clone()),
        BackendChoice::Hardware { .. } => (None, soil(&machine)),
    };
    let joystick = live
        .joystick
        .as_deref()
        .map(|a| {
            Ok((
                socket_address(a, "joystick")?,
                link_key(ctx, &machine, "joystick")?,
            ))
        })
        .transpose()?;
    // The model asked for, else the scenario's (as its scripted run uses), else the default.
    let load_model_choice = match (live.load_model.as_deref(), scenario) {
        (Some(name), _) => {
            session_load_model(name, ctx.identified).map_err(|why| field("load_model", why))?
        }
        (None, Some(s)) => session_load_model(&s.file.load_model, ctx.identified)
            .map_err(|why| field("scenario", format!("{}'s load_model: {why}", s.file.name)))?,
        (None, None) => LoadModelChoice::default(),
    };
    let load_model = load_model_choice.kind();
    let controller = ControllerSetup::of(scenario, load_model_choice.clone());
    let (parameters, forced) = starting_gains(&machine, live)?;
    let setup = attempt_of(scenario, &machine, ctx, &choice, &controller, &joystick);
    let handle = spawn_machine_with(&machine, ctx.control_rate_hz, choice, joystick, &controller)
        .map_err(|e| SpecError::Start(e.to_string()))?;
    let modes_asked = [
        SessionCommand::SetMode(control),
        SessionCommand::SetReflection(reflection),
        SessionCommand::SetLoadModel(load_model),
    ];
    configure(&handle, &machine, modes_asked, &parameters, forced)?;
    let mut info = SessionInfo {
        id,
        machine: machine.id.clone(),
        backend: spec.backend().name().into(),
        scenario: scenario.map(|s| s.file.name.clone()),
        trainee: live.trainee.clone(),
        recording: None,
        joystick: live.joystick.clone(),
        coordinates: machine
            .task_coordinates()
            .iter()
            .map(|c| c.name().to_owned())
            .collect(),
        handle: Some(HandleInfo::of(&machine)),
        started_ms: crate::catalog::now_ms(),
        start_unix_ns: hydrotwin_record::unix_now_ns(),
        lease_key: address.map_or_else(String::new, machine_lease_key),
    };
    let modes = Modes {
        control_mode: control.name().into(),
        reflection: reflection.name().into(),
        load_model: load_model_choice.describe(),
    };
    let recording = start_recording(ctx, (&info, &modes, seed), &machine, &world);
    info.recording = recording
        .as_ref()
        .ok()
        .and_then(|r| r.as_ref().map(|r| r.2));
    catalog_started(ctx, &info, &modes)?;
    let recording = recording.map(|r| r.map(|(r, every, _)| (r, every)));
    let source = live_source(ctx, &info, (&machine, &world), (handle, recording), setup);
    LiveSession::new(info, modes, Some(parameters), source)
        .map(|session| session.with_lease_timeout(ctx.lease_timeout))
        .map_err(|e| SpecError::Start(e.to_string()))
}

/// What the bridge of the session `info` publishes from: its loop, its recording, its
/// event log, its frames and scene, its attempt.
fn live_source(
    ctx: &Context<'_>,
    info: &SessionInfo,
    (machine, world): (&Machine, &control_core::sim::Environment),
    (handle, recording): (SessionHandle, Result<Option<(Recorder, u64)>, String>),
    attempt: Option<AttemptSetup>,
) -> Source {
    Source::Live {
        handle,
        stream_every: (ctx.control_rate_hz / ctx.stream_rate_hz).round().max(1.0) as u64,
        recording,
        events: machine_event_log(ctx, &info.id, machine.clone()),
        notes: session_notes(ctx, &info.id),
        frames: hydrotwin_scene::urdf::Frames::of(machine),
        scene: hydrotwin_sim::described::Scene::new(machine, world),
        attempt: attempt.map(|s| live_attempt(ctx, info, s)),
    }
}

/// A simulated scenario session's attempt at the scenario's task, as it is started (its
/// input log replays it unless a joystick gateway drives it).
fn attempt_of(
    scenario: Option<&Scenario>,
    machine: &Machine,
    ctx: &Context<'_>,
    choice: &BackendChoice,
    controller: &ControllerSetup,
    joystick: &Option<(SocketAddr, LinkKey)>,
) -> Option<AttemptSetup> {
    match (choice, scenario) {
        (BackendChoice::Sim { .. }, Some(scenario)) => Some(AttemptSetup {
            scenario: scenario.clone(),
            machine: machine.clone(),
            rate_hz: ctx.control_rate_hz,
            choice: choice.clone(),
            controller: controller.clone(),
            replayable: joystick.is_none(),
        }),
        _ => None,
    }
}

/// The attempt of the session `info`, kept in the catalog.
fn live_attempt(ctx: &Context<'_>, info: &SessionInfo, setup: AttemptSetup) -> LiveAttempt {
    LiveAttempt::new(
        setup,
        AttemptSink {
            catalog: std::sync::Arc::clone(ctx.catalog),
            server: ctx.server_id.to_owned(),
            session: info.id.clone(),
            trainee: info.trainee.clone(),
            recording: info.recording,
            started_ms: info.started_ms,
        },
    )
}

/// A real machine's name for its site-wide operator lease: `machine-<address>`, every
/// character but letters and digits as `_` (`machine-127_0_0_1_9000`).
fn machine_lease_key(address: &str) -> String {
    let name: String = address
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    format!("machine-{name}")
}

/// Sends a new session's loop its first commands: the modes asked for, then the gains of
/// the profile where they differ from the machine file's (`forced`: knowingly uncertified).
fn configure(
    handle: &SessionHandle,
    machine: &Machine,
    modes: [SessionCommand; 3],
    parameters: &Parameters,
    forced: bool,
) -> Result<(), SpecError> {
    let gains = parameters.current().axes;
    let set_gains = gains
        .iter()
        .enumerate()
        .filter(|(a, g)| machine.joystick.gains[*a] != **g)
        .map(|(axis, g)| SessionCommand::SetGains {
            axis,
            gains: *g,
            force: forced,
        });
    for command in modes.into_iter().chain(set_gains) {
        handle
            .commander()
            .send(command)
            .map_err(|e| SpecError::Start(e.to_string()))?;
    }
    Ok(())
}

/// Where a driven session's machine is: the machine at `address` (hardware, with its link
/// key), or the simulator in the scenario's world and start pose (else on soil at home),
/// with its sensor-noise `seed` (else the scenario's, else 1).
fn backend_choice(
    ctx: &Context<'_>,
    machine: &Machine,
    scenario: Option<&Scenario>,
    address: Option<&str>,
    seed: Option<u64>,
) -> Result<BackendChoice, SpecError> {
    Ok(match address {
        Some(address) => BackendChoice::Hardware {
            machine: socket_address(address, "address")?,
            key: link_key(ctx, machine, "address")?,
        },
        None => crate::launch::simulated(machine, scenario, seed),
    })
}

/// The machine a driven session asks for: its own, else the scenario's, else the excavator;
/// a built-in one.
fn machine_for(live: &LiveSpec, scenario: Option<&Scenario>) -> Result<Machine, SpecError> {
    let machine_id = live
        .machine
        .clone()
        .or_else(|| scenario.map(|s| s.file.machine.clone()))
        .unwrap_or_else(|| "excavator-cat215".into());
    if !machines::BUILTIN.iter().any(|(n, _, _)| *n == machine_id) {
        let known: Vec<&str> = machines::BUILTIN.iter().map(|(n, _, _)| *n).collect();
        return Err(field(
            "machine",
            format!("{machine_id:?} is not a machine ({})", known.join(", ")),
        ));
    }
    machines::load(&machine_id).map_err(|e| field("machine", e.to_string()))
}

/// `host:port` of `for_field`, resolved.
fn socket_address(address: &str, for_field: &'static str) -> Result<SocketAddr, SpecError> {
    address
        .to_socket_addrs()
        .ok()
        .and_then(|mut a| a.next())
        .ok_or_else(|| field(for_field, format!("{address:?} is not host:port")))
}

/// The joystick parameters a session starts with (the machine file's profile `live` names)
/// and whether they start uncertified, knowingly; a profile that breaks (4.14) is refused
/// unless `force_uncertified`.
fn starting_gains(machine: &Machine, live: &LiveSpec) -> Result<(Parameters, bool), SpecError> {
    let profile = live.gain_profile.as_deref().unwrap_or(DEFAULT_GAIN_PROFILE);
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
    let forced = match parameters.certify(&parameters.current().axes) {
        Ok(()) => false,
        Err(_) if live.force_uncertified => true,
        Err(why) => {
            return Err(field(
                "gain_profile",
                format!("{why}; set force_uncertified to start with it knowingly"),
            ));
        }
    };
    Ok((parameters, forced))
}

/// The session's recorder, its recording period in ticks and its catalog id, when the server
/// records: starting at the session's time 0, its metadata what `described` says of the
/// session (with its simulator's seed), the machine file, its URDF and its GLB in `world`
/// attached. A recording that cannot start (a read-only or missing directory, a full disk)
/// leaves the session running, not recording: its status and the event log say why.
fn start_recording(
    ctx: &Context<'_>,
    described: (&SessionInfo, &Modes, Option<u64>),
    machine: &Machine,
    world: &control_core::sim::Environment,
) -> Result<Option<(Recorder, u64, i64)>, String> {
    let (session, modes, seed) = described;
    let id = &session.id;
    let Some(dir) = ctx.recordings else {
        return Ok(None);
    };
    let path = dir.join(format!("{}-{id}.mcap", ctx.server_id));
    let metadata = [
        ("machine", Some(session.machine.clone())),
        ("session", Some(id.clone())),
        ("server", Some(ctx.server_id.to_owned())),
        ("backend", Some(session.backend.clone())),
        ("scenario", session.scenario.clone()),
        ("seed", seed.map(|s| s.to_string())),
        ("trainee", session.trainee.clone()),
        ("control_mode", Some(modes.control_mode.clone())),
        ("reflection", Some(modes.reflection.clone())),
        ("load_model", Some(modes.load_model.clone())),
        ("control_rate_hz", Some(ctx.control_rate_hz.to_string())),
    ]
    .into_iter()
    .filter_map(|(k, v)| Some((k.to_owned(), v?)))
    .collect();
    let info = RecordingInfo {
        start_unix_ns: session.start_unix_ns,
        metadata,
        attachments: hydrotwin_sim::described::machine_attachments(&machine.id, machine, world),
    };
    let recorder =
        Recorder::create(&path, 8192, &info).map_err(|e| hydrotwin_record::with_causes(&e))?;
    let record_every = (ctx.control_rate_hz / 100.0).round().max(1.0) as u64;
    let catalog_id = ctx
        .catalog
        .recording_started(ctx.server_id, id, &machine.id, &path)
        .map_err(|e| e.to_string())?;
    Ok(Some((recorder, record_every, catalog_id)))
}

/// The built-in scenario `name`, or why not (naming those there are).
fn scenario_named(name: &str) -> Result<Scenario, SpecError> {
    let builtin = hydrotwin_sim::scenario::BUILTIN;
    if !builtin.iter().any(|(n, _)| *n == name) {
        let known: Vec<&str> = builtin.iter().map(|(n, _)| *n).collect();
        return Err(field(
            "scenario",
            format!("{name:?} is not a scenario ({})", known.join(", ")),
        ));
    }
    hydrotwin_sim::scenario::load(name).map_err(|e| field("scenario", e.to_string()))
}

/// What the session's machine does goes to the event log as the machine's own entries
/// (role `machine`, principal the machine's id; outcome the session time it happened at).
fn machine_event_log(ctx: &Context<'_>, session: &str, machine: Machine) -> EventSink {
    let catalog = std::sync::Arc::clone(ctx.catalog);
    let (server, session) = (ctx.server_id.to_owned(), session.to_owned());
    Box::new(move |e: &SessionEvent| {
        let (kind, detail) = (e.event.kind().to_owned(), e.event.detail(&machine));
        if let Err(why) = catalog.log_event(
            &server,
            Some(&session),
            ("machine", &machine.id),
            &kind,
            &detail,
            &format!("at {:.3} s", e.time_s),
        ) {
            tracing::warn!("machine event not kept: {why}");
        }
        (kind, detail)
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

/// A replay of catalog recording `recording_id` at `speed`; `asked`: the machine it must be
/// of and who watches it.
fn start_replay(
    recording_id: i64,
    speed: f64,
    asked: (Option<&str>, Option<String>),
    id: String,
    ctx: &Context<'_>,
) -> Result<LiveSession, SpecError> {
    let (machine, trainee) = asked;
    let entry = ctx
        .catalog
        .recording(recording_id)
        .map_err(|e| SpecError::Start(e.to_string()))?
        .ok_or_else(|| field("recording", format!("no recording {recording_id}")))?;
    if machine.is_some_and(|m| m != entry.machine) {
        return Err(field(
            "machine",
            format!("recording {recording_id} is of {}", entry.machine),
        ));
    }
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
    // Its recorded time 0 and scenario (the world the console's twin shows: a built-in one).
    let head = recording_head(&path);
    let scenario = head
        .metadata
        .get("scenario")
        .filter(|name| {
            hydrotwin_sim::scenario::BUILTIN
                .iter()
                .any(|(n, _)| n == name)
        })
        .cloned();
    let info = SessionInfo {
        id,
        machine: entry.machine.clone(),
        backend: BackendKind::Replay.name().into(),
        scenario,
        trainee,
        recording: Some(recording_id),
        joystick: None,
        coordinates,
        handle: machine.as_ref().map(HandleInfo::of),
        started_ms: crate::catalog::now_ms(),
        start_unix_ns: head.start_unix_ns,
        lease_key: String::new(),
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

/// The metadata of the recording at `path` (it comes first: 64 KiB are read).
fn recording_head(path: &std::path::Path) -> RecordingInfo {
    use std::io::Read as _;
    let mut head = Vec::new();
    match std::fs::File::open(path).and_then(|f| f.take(64 * 1024).read_to_end(&mut head)) {
        Ok(_) => hydrotwin_record::info_of(&head),
        Err(_) => RecordingInfo::default(),
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn spec(body: serde_json::Value) -> Result<SessionSpec, String> {
        let request: SessionRequest = serde_json::from_value(body).map_err(|e| e.to_string())?;
        SessionSpec::try_from(request).map_err(|e| e.to_string())
    }

    #[test]
    fn each_backend_takes_only_its_fields_and_refuses_the_others_by_name() {
        assert_eq!(spec(json!({})), Ok(SessionSpec::default()));
        assert_eq!(
            spec(json!({"machine": "feller-buncher-cat325", "scenario": "tree-cutting"})),
            Ok(SessionSpec::sim(
                Some("feller-buncher-cat325"),
                Some("tree-cutting")
            ))
        );
        let Ok(SessionSpec::Hardware { address, live }) = spec(json!({
            "backend": "hardware", "address": "10.0.0.9:7000", "control_mode": "position"
        })) else {
            panic!("a hardware spec")
        };
        assert_eq!(address, "10.0.0.9:7000");
        assert_eq!(live.control_mode, Some(ControlMode::Position));
        assert_eq!(
            spec(json!({"backend": "replay", "recording": 3, "trainee": "tina"})),
            Ok(SessionSpec::Replay {
                recording: 3,
                speed: None,
                machine: None,
                trainee: Some("tina".into())
            })
        );
        for (body, refused) in [
            (json!({"backend": "hardware"}), "address"),
            (
                json!({"backend": "hardware", "address": "h:1", "seed": 2}),
                "scenario",
            ),
            (json!({"address": "h:1"}), "address"),
            (json!({"speed": 2.0}), "recording"),
            (json!({"backend": "replay"}), "recording"),
            (
                json!({"backend": "replay", "recording": 1, "load_model": "static"}),
                "load_model",
            ),
            (
                json!({"backend": "replay", "recording": 1, "joystick": "h:1"}),
                "joystick",
            ),
            (
                json!({"backend": "replay", "recording": 1, "reflection": "direct"}),
                "reflection",
            ),
            (
                json!({"backend": "replay", "recording": 1, "force_uncertified": true}),
                "force_uncertified",
            ),
        ] {
            let message = spec(body.clone()).expect_err(&body.to_string());
            assert!(
                message.starts_with(&format!("{refused}: ")),
                "{body}: {message}"
            );
        }
        let unknown = spec(json!({"backend": "submarine"})).unwrap_err();
        assert!(
            unknown.contains("unknown variant `submarine`") && unknown.contains("`replay`"),
            "{unknown}"
        );
    }

    #[test]
    fn a_spec_is_written_flat_with_only_what_it_says() {
        let hardware = SessionSpec::Hardware {
            address: "10.0.0.9:7000".into(),
            live: LiveSpec {
                trainee: Some("tina".into()),
                ..LiveSpec::default()
            },
        };
        let written = serde_json::to_value(&hardware).unwrap();
        assert_eq!(
            written,
            json!({"backend": "hardware", "address": "10.0.0.9:7000", "trainee": "tina"})
        );
        assert_eq!(
            serde_json::from_value::<SessionSpec>(written).unwrap(),
            hardware
        );
        let text = "backend = \"replay\"\nrecording = 4\nspeed = 2.0\n";
        let replay: SessionSpec = toml::from_str(text).unwrap();
        assert_eq!(replay.backend(), BackendKind::Replay);
        let refused =
            toml::from_str::<SessionSpec>("seed = 1\nbackend = \"replay\"\nrecording = 4\n")
                .unwrap_err()
                .to_string();
        assert!(
            refused.contains("scenario: scenario and seed are for simulated sessions"),
            "{refused}"
        );
    }
}
