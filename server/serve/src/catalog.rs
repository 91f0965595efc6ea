//! The catalog: sessions, recordings, trainees, scenario scores and the event log in an
//! embedded SQLite database (`DATA_DIR/hydrotwin.sqlite`, WAL). The schema grows by numbered
//! migrations, applied in order at open; `PRAGMA user_version` says how many are applied.

use rusqlite::{Connection, OptionalExtension, params};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The migrations, in order. Never edit one that has shipped: add the next.
const MIGRATIONS: [&str; 2] = [
    "
CREATE TABLE trainees (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    created_ms INTEGER NOT NULL
);
CREATE TABLE sessions (
    server TEXT NOT NULL,
    id TEXT NOT NULL,
    machine TEXT NOT NULL,
    backend TEXT NOT NULL,
    scenario TEXT,
    control_mode TEXT NOT NULL,
    reflection TEXT NOT NULL,
    trainee_id INTEGER REFERENCES trainees(id),
    started_ms INTEGER NOT NULL,
    ended_ms INTEGER,
    PRIMARY KEY (server, id)
);
CREATE TABLE recordings (
    id INTEGER PRIMARY KEY,
    server TEXT NOT NULL,
    session_id TEXT NOT NULL,
    machine TEXT NOT NULL,
    path TEXT NOT NULL UNIQUE,
    started_ms INTEGER NOT NULL,
    ended_ms INTEGER,
    messages INTEGER,
    dropped INTEGER
);
CREATE TABLE scores (
    id INTEGER PRIMARY KEY,
    trainee_id INTEGER REFERENCES trainees(id),
    scenario TEXT NOT NULL,
    metric TEXT NOT NULL,
    value REAL,
    passed INTEGER NOT NULL,
    at_ms INTEGER NOT NULL
);
CREATE TABLE events (
    id INTEGER PRIMARY KEY,
    at_ms INTEGER NOT NULL,
    server TEXT NOT NULL,
    session_id TEXT,
    role TEXT NOT NULL,
    principal TEXT NOT NULL,
    action TEXT NOT NULL,
    detail TEXT NOT NULL,
    outcome TEXT NOT NULL
);
CREATE INDEX events_by_session ON events (server, session_id, id);
",
    "
CREATE TABLE attempts (
    id INTEGER PRIMARY KEY,
    server TEXT NOT NULL,
    session_id TEXT NOT NULL,
    trainee_id INTEGER REFERENCES trainees(id),
    scenario TEXT NOT NULL,
    started_ms INTEGER NOT NULL,
    ended_ms INTEGER NOT NULL,
    elapsed_s REAL NOT NULL,
    completed INTEGER NOT NULL,
    passed INTEGER NOT NULL,
    metrics TEXT NOT NULL,
    incidents TEXT NOT NULL,
    recording_id INTEGER,
    setup TEXT NOT NULL,
    inputs BLOB,
    ended TEXT NOT NULL,
    notes TEXT NOT NULL
);
CREATE INDEX attempts_by_trainee ON attempts (trainee_id, id);
CREATE TABLE curricula (
    name TEXT PRIMARY KEY,
    title TEXT NOT NULL,
    steps TEXT NOT NULL,
    updated_ms INTEGER NOT NULL
);
CREATE TABLE assignments (
    trainee_id INTEGER PRIMARY KEY REFERENCES trainees(id),
    curriculum TEXT NOT NULL REFERENCES curricula(name),
    assigned_ms INTEGER NOT NULL
);
ALTER TABLE scores ADD COLUMN attempt_id INTEGER REFERENCES attempts(id);
",
];

/// Why the catalog failed.
#[derive(Debug, thiserror::Error)]
pub enum CatalogError {
    /// SQLite said no.
    #[error("catalog {path}: {source}")]
    Sqlite {
        /// The database file (`:memory:` for an in-memory one).
        path: String,
        /// SQLite's error.
        source: rusqlite::Error,
    },
    /// The database was written by a newer hydrotwin.
    #[error(
        "catalog {path}: schema version {found} is newer than this hydrotwin's {known}; upgrade hydrotwin"
    )]
    TooNew {
        /// The database file.
        path: String,
        /// Its `user_version`.
        found: i64,
        /// The migrations this build knows.
        known: usize,
    },
    /// The lock was poisoned by a panic elsewhere.
    #[error("catalog: unavailable after an earlier failure")]
    Poisoned,
}

/// One logged event: who asked for what, and what came of it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Event {
    /// Its number (increasing).
    pub id: i64,
    /// Wall-clock time, ms since the Unix epoch.
    pub at_ms: i64,
    /// The session it concerns, if any.
    pub session_id: Option<String>,
    /// The caller's role.
    pub role: String,
    /// The caller's token name.
    pub principal: String,
    /// What was asked (`service /session/estop`, `POST /api/sessions`, …).
    pub action: String,
    /// The arguments, as given.
    pub detail: String,
    /// `ok: …` or `refused: why`.
    pub outcome: String,
}

/// A recording in the catalog.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RecordingEntry {
    /// Its id (REST: `/api/recordings/{id}`).
    pub id: i64,
    /// The server run and session that made it.
    pub server: String,
    /// The session id within that run.
    pub session_id: String,
    /// Machine id.
    pub machine: String,
    /// The file.
    pub path: PathBuf,
    /// Started, ms since the Unix epoch.
    pub started_ms: i64,
    /// Finished cleanly (`None`: still recording, or the server died; recover the file).
    pub ended_ms: Option<i64>,
    /// Messages written (when finished).
    pub messages: Option<i64>,
}

/// A session as the catalog keeps it.
#[derive(Clone, Debug, PartialEq)]
pub struct SessionEntry<'a> {
    /// The server run.
    pub server: &'a str,
    /// The session id within it.
    pub id: &'a str,
    /// Machine id.
    pub machine: &'a str,
    /// `sim`, `hardware` or `replay`.
    pub backend: &'a str,
    /// The scenario, if any.
    pub scenario: Option<&'a str>,
    /// `rate` or `position`.
    pub control_mode: &'a str,
    /// Reflection mode.
    pub reflection: &'a str,
    /// The trainee, if any (created on first use).
    pub trainee: Option<&'a str>,
}

/// A scenario score to keep.
#[derive(Clone, Debug, PartialEq)]
pub struct Score<'a> {
    /// The trainee, if any.
    pub trainee: Option<&'a str>,
    /// The scenario name.
    pub scenario: &'a str,
    /// The metric name.
    pub metric: &'a str,
    /// Its value (`None` when it could not be computed).
    pub value: Option<f64>,
    /// Within its bounds.
    pub passed: bool,
}

/// A scored attempt to keep.
pub struct AttemptEntry<'a> {
    /// This server run.
    pub server: &'a str,
    /// The session it was driven in.
    pub session: &'a str,
    /// Who drove it (created on first use).
    pub trainee: Option<&'a str>,
    /// The scenario.
    pub scenario: &'a str,
    /// When it began, ms since the Unix epoch.
    pub started_ms: i64,
    /// Seconds driven.
    pub elapsed_s: f64,
    /// The scenario's whole time was driven.
    pub completed: bool,
    /// Completed with every metric passed.
    pub passed: bool,
    /// Its metrics.
    pub metrics: &'a [hydrotwin_sim::scenario::MetricResult],
    /// What happened in it.
    /// `[{t_s, kind, detail}]`.
    pub incidents: &'a serde_json::Value,
    /// The session's recording, if any.
    pub recording: Option<i64>,
    /// What its session was started from (the attempt's setup, described).
    pub setup: &'a serde_json::Value,
    /// Its input log (encoded by the attempt); `None` where it has gaps.
    pub inputs: Option<&'a [u8]>,
    /// How it ended: `time_up`, `ended_by_instructor` or `session_closed`.
    pub ended: &'a str,
    /// The instructor's notes (and controls) during it.
    /// `[{t_s, at_ms, by, text}]`.
    pub notes: &'a serde_json::Value,
}

/// A kept attempt, as `GET /api/attempts/{id}` gives it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AttemptRecord {
    /// Its id.
    pub id: i64,
    /// The server run and the session it was driven in.
    pub server: String,
    /// The session.
    pub session: String,
    /// Who drove it.
    pub trainee: Option<String>,
    /// The scenario.
    pub scenario: String,
    /// When it began and ended, ms since the Unix epoch.
    pub started_ms: i64,
    /// When it ended.
    pub ended_ms: i64,
    /// Seconds driven.
    pub elapsed_s: f64,
    /// The scenario's whole time was driven.
    pub completed: bool,
    /// Completed with every metric passed.
    pub passed: bool,
    /// `{name: {kind, value, min, max, passed}}`.
    pub metrics: serde_json::Value,
    /// `[{t_s, kind, detail}]`.
    pub incidents: serde_json::Value,
    /// The session's recording, if any.
    pub recording: Option<i64>,
    /// What its session was started from.
    pub setup: serde_json::Value,
    /// Bytes of its input log (0: none kept).
    pub input_bytes: i64,
    /// How it ended: `time_up`, `ended_by_instructor` or `session_closed`.
    pub ended: String,
    /// `[{t_s, at_ms, by, text}]`: the instructor's notes, during it and after.
    pub notes: serde_json::Value,
}

/// The catalog database.
pub struct Catalog {
    connection: Mutex<Connection>,
    path: String,
    /// Where each event and score kept also goes (the site bus's spool), once joined.
    forward: std::sync::OnceLock<tokio::sync::mpsc::UnboundedSender<Kept>>,
}

/// An event or a score as kept, for the site's streams ([`Catalog::forward_to`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Kept {
    /// An event of the event log.
    Event {
        /// Its id in this server's catalog.
        id: i64,
        /// When, ms since the Unix epoch.
        at_ms: i64,
        /// The server run (`server_id`).
        server: String,
        /// The session, if any.
        session: Option<String>,
        /// Who: role and name.
        role: String,
        /// Who: name.
        principal: String,
        /// What.
        action: String,
        /// On what.
        detail: String,
        /// What came of it.
        outcome: String,
    },
    /// A scenario's scores.
    Scores {
        /// When, ms since the Unix epoch.
        at_ms: i64,
        /// The trainee, if any.
        trainee: Option<String>,
        /// `(scenario, metric, value, passed)`.
        scores: Vec<(String, String, Option<f64>, bool)>,
    },
}

/// Now, ms since the Unix epoch.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

impl Catalog {
    /// Opens (creating and migrating) the database at `path`.
    pub fn open(path: &Path) -> Result<Self, CatalogError> {
        let name = path.display().to_string();
        let connection = Connection::open(path).map_err(|source| CatalogError::Sqlite {
            path: name.clone(),
            source,
        })?;
        Self::prepare(connection, name)
    }

    /// An in-memory catalog (a server without a data directory, tests).
    pub fn in_memory() -> Result<Self, CatalogError> {
        let name = ":memory:".to_owned();
        let connection = Connection::open_in_memory().map_err(|source| CatalogError::Sqlite {
            path: name.clone(),
            source,
        })?;
        Self::prepare(connection, name)
    }

    fn prepare(mut connection: Connection, path: String) -> Result<Self, CatalogError> {
        let sqlite = |source| CatalogError::Sqlite {
            path: path.clone(),
            source,
        };
        connection
            .execute_batch(
                "PRAGMA journal_mode = WAL; PRAGMA synchronous = NORMAL; PRAGMA foreign_keys = ON;",
            )
            .map_err(sqlite)?;
        connection
            .busy_timeout(std::time::Duration::from_secs(2))
            .map_err(sqlite)?;
        let applied: i64 = connection
            .query_row("PRAGMA user_version", [], |r| r.get(0))
            .map_err(sqlite)?;
        if applied > MIGRATIONS.len() as i64 {
            return Err(CatalogError::TooNew {
                path,
                found: applied,
                known: MIGRATIONS.len(),
            });
        }
        for (i, migration) in MIGRATIONS.iter().enumerate().skip(applied.max(0) as usize) {
            let tx = connection.transaction().map_err(sqlite)?;
            tx.execute_batch(migration).map_err(sqlite)?;
            tx.pragma_update(None, "user_version", i as i64 + 1)
                .map_err(sqlite)?;
            tx.commit().map_err(sqlite)?;
        }
        Ok(Self {
            forward: std::sync::OnceLock::new(),
            connection: Mutex::new(connection),
            path,
        })
    }

    /// The catalog takes a write: one is made in a transaction and rolled back (for
    /// `/readyz`).
    pub fn check_writable(&self) -> Result<(), CatalogError> {
        self.with(|c| {
            c.execute_batch("BEGIN IMMEDIATE")?;
            let wrote = c.execute(
                "INSERT INTO trainees (name, created_ms) VALUES ('readyz probe, rolled back', 0)",
                [],
            );
            c.execute_batch("ROLLBACK")?;
            wrote.map(|_| ())
        })
    }

    /// The schema version (migrations applied).
    pub fn schema_version(&self) -> Result<i64, CatalogError> {
        self.with(|c| c.query_row("PRAGMA user_version", [], |r| r.get(0)))
    }

    fn with<T>(
        &self,
        f: impl FnOnce(&Connection) -> rusqlite::Result<T>,
    ) -> Result<T, CatalogError> {
        let connection = self.connection.lock().map_err(|_| CatalogError::Poisoned)?;
        f(&connection).map_err(|source| CatalogError::Sqlite {
            path: self.path.clone(),
            source,
        })
    }

    fn trainee_id(c: &Connection, name: Option<&str>) -> rusqlite::Result<Option<i64>> {
        let Some(name) = name else { return Ok(None) };
        c.execute(
            "INSERT OR IGNORE INTO trainees (name, created_ms) VALUES (?1, ?2)",
            params![name, now_ms()],
        )?;
        c.query_row(
            "SELECT id FROM trainees WHERE name = ?1",
            params![name],
            |r| r.get(0),
        )
        .map(Some)
    }

    /// Records that a session started.
    pub fn session_started(&self, s: &SessionEntry<'_>) -> Result<(), CatalogError> {
        self.with(|c| {
            let trainee = Self::trainee_id(c, s.trainee)?;
            c.execute(
                "INSERT INTO sessions (server, id, machine, backend, scenario, control_mode, reflection, trainee_id, started_ms)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
                params![s.server, s.id, s.machine, s.backend, s.scenario, s.control_mode, s.reflection, trainee, now_ms()],
            )
            .map(|_| ())
        })
    }

    /// Records that a session ended.
    pub fn session_ended(&self, server: &str, id: &str) -> Result<(), CatalogError> {
        self.with(|c| {
            c.execute(
                "UPDATE sessions SET ended_ms = ?3 WHERE server = ?1 AND id = ?2 AND ended_ms IS NULL",
                params![server, id, now_ms()],
            )
            .map(|_| ())
        })
    }

    /// Adds a recording in progress; returns its id.
    pub fn recording_started(
        &self,
        server: &str,
        session_id: &str,
        machine: &str,
        path: &Path,
    ) -> Result<i64, CatalogError> {
        self.with(|c| {
            c.execute(
                "INSERT INTO recordings (server, session_id, machine, path, started_ms) VALUES (?1, ?2, ?3, ?4, ?5)",
                params![server, session_id, machine, path.display().to_string(), now_ms()],
            )?;
            Ok(c.last_insert_rowid())
        })
    }

    /// Marks a recording finished with what it holds.
    pub fn recording_finished(
        &self,
        id: i64,
        messages: u64,
        dropped: u64,
    ) -> Result<(), CatalogError> {
        self.with(|c| {
            c.execute(
                "UPDATE recordings SET ended_ms = ?2, messages = ?3, dropped = ?4 WHERE id = ?1",
                params![id, now_ms(), messages as i64, dropped as i64],
            )
            .map(|_| ())
        })
    }

    /// Every recording, newest first.
    pub fn recordings(&self) -> Result<Vec<RecordingEntry>, CatalogError> {
        self.with(|c| {
            let mut statement = c.prepare(
                "SELECT id, server, session_id, machine, path, started_ms, ended_ms, messages FROM recordings ORDER BY id DESC",
            )?;
            let rows = statement.query_map([], recording_row)?;
            rows.collect()
        })
    }

    /// One recording.
    pub fn recording(&self, id: i64) -> Result<Option<RecordingEntry>, CatalogError> {
        self.with(|c| {
            c.query_row(
                "SELECT id, server, session_id, machine, path, started_ms, ended_ms, messages FROM recordings WHERE id = ?1",
                params![id],
                recording_row,
            )
            .optional()
        })
    }

    /// Appends an event; returns its id.
    pub fn log_event(
        &self,
        server: &str,
        session_id: Option<&str>,
        who: (&str, &str),
        action: &str,
        detail: &str,
        outcome: &str,
    ) -> Result<i64, CatalogError> {
        tracing::info!(
            session = session_id.unwrap_or("-"),
            role = who.0,
            principal = who.1,
            action,
            detail,
            outcome,
            "event"
        );
        let at_ms = now_ms();
        let id = self.with(|c| {
            c.execute(
                "INSERT INTO events (at_ms, server, session_id, role, principal, action, detail, outcome)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                params![at_ms, server, session_id, who.0, who.1, action, detail, outcome],
            )?;
            Ok(c.last_insert_rowid())
        })?;
        if let Some(forward) = self.forward.get() {
            let _ = forward.send(Kept::Event {
                id,
                at_ms,
                server: server.to_owned(),
                session: session_id.map(str::to_owned),
                role: who.0.to_owned(),
                principal: who.1.to_owned(),
                action: action.to_owned(),
                detail: detail.to_owned(),
                outcome: outcome.to_owned(),
            });
        }
        Ok(id)
    }

    /// Keeps what `who` did (`action` on `detail`, and its `outcome`) in `server`'s event log;
    /// an event that cannot be kept is a warning in the log, never a failed request.
    pub fn log_by(
        &self,
        server: &str,
        session: Option<&str>,
        who: &crate::auth::Principal,
        (action, detail, outcome): (&str, &str, &str),
    ) {
        let role = format!("{:?}", who.role).to_lowercase();
        if let Err(e) = self.log_event(server, session, (&role, &who.name), action, detail, outcome)
        {
            tracing::warn!("event not kept: {e}");
        }
    }

    /// From now on, sends each event and score it keeps to `to` too (once: a later call is
    /// ignored).
    pub fn forward_to(&self, to: tokio::sync::mpsc::UnboundedSender<Kept>) {
        let _ = self.forward.set(to);
    }

    /// The newest `limit` events of this server run (of one session when given), oldest first.
    pub fn events(
        &self,
        server: &str,
        session_id: Option<&str>,
        limit: usize,
    ) -> Result<Vec<Event>, CatalogError> {
        self.with(|c| {
            let mut statement = c.prepare(
                "SELECT id, at_ms, session_id, role, principal, action, detail, outcome FROM events
                 WHERE server = ?1 AND (?2 IS NULL OR session_id = ?2) ORDER BY id DESC LIMIT ?3",
            )?;
            let rows = statement.query_map(params![server, session_id, limit as i64], |r| {
                Ok(Event {
                    id: r.get(0)?,
                    at_ms: r.get(1)?,
                    session_id: r.get(2)?,
                    role: r.get(3)?,
                    principal: r.get(4)?,
                    action: r.get(5)?,
                    detail: r.get(6)?,
                    outcome: r.get(7)?,
                })
            })?;
            let mut events: Vec<Event> = rows.collect::<rusqlite::Result<_>>()?;
            events.reverse();
            Ok(events)
        })
    }

    /// Keeps scenario scores.
    pub fn add_scores(&self, scores: &[Score<'_>]) -> Result<(), CatalogError> {
        let at = now_ms();
        self.with(|c| {
            for s in scores {
                let trainee = Self::trainee_id(c, s.trainee)?;
                c.execute(
                    "INSERT INTO scores (trainee_id, scenario, metric, value, passed, at_ms) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                    params![trainee, s.scenario, s.metric, s.value, s.passed, at],
                )?;
            }
            Ok(())
        })?;
        if let (Some(forward), Some(first)) = (self.forward.get(), scores.first()) {
            let _ = forward.send(Kept::Scores {
                at_ms: at,
                trainee: first.trainee.map(str::to_owned),
                scores: scores
                    .iter()
                    .map(|s| {
                        (
                            s.scenario.to_owned(),
                            s.metric.to_owned(),
                            s.value,
                            s.passed,
                        )
                    })
                    .collect(),
            });
        }
        Ok(())
    }

    /// Keeps a scored attempt and each of its metrics as a score of its trainee (linked to
    /// it), in one transaction; returns its id.
    pub fn add_attempt(&self, a: &AttemptEntry<'_>) -> Result<i64, CatalogError> {
        let at = now_ms();
        let metrics = serde_json::Value::Object(
            a.metrics
                .iter()
                .map(|m| (m.name.clone(), m.to_json()))
                .collect(),
        )
        .to_string();
        let (incidents, notes) = (a.incidents.to_string(), a.notes.to_string());
        let id = self.with(|c| {
            let tx = c.unchecked_transaction()?;
            let trainee = Self::trainee_id(&tx, a.trainee)?;
            tx.execute(
                "INSERT INTO attempts (server, session_id, trainee_id, scenario, started_ms, ended_ms, elapsed_s, completed, passed, metrics, incidents, recording_id, setup, inputs, ended, notes)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16)",
                params![a.server, a.session, trainee, a.scenario, a.started_ms, at, a.elapsed_s, a.completed, a.passed, metrics, incidents, a.recording, a.setup.to_string(), a.inputs, a.ended, notes],
            )?;
            let id = tx.last_insert_rowid();
            for m in a.metrics {
                tx.execute(
                    "INSERT INTO scores (trainee_id, scenario, metric, value, passed, at_ms, attempt_id) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
                    params![trainee, a.scenario, m.name, Some(m.value).filter(|v| v.is_finite()), m.passed, at, id],
                )?;
            }
            tx.commit()?;
            Ok(id)
        })?;
        if let Some(forward) = self.forward.get() {
            let _ = forward.send(Kept::Scores {
                at_ms: at,
                trainee: a.trainee.map(str::to_owned),
                scores: a
                    .metrics
                    .iter()
                    .map(|m| {
                        (
                            a.scenario.to_owned(),
                            m.name.clone(),
                            Some(m.value).filter(|v| v.is_finite()),
                            m.passed,
                        )
                    })
                    .collect(),
            });
        }
        Ok(id)
    }

    /// A kept attempt, if there is one of that id.
    pub fn attempt(&self, id: i64) -> Result<Option<AttemptRecord>, CatalogError> {
        self.with(|c| {
            c.query_row(
                &format!("{ATTEMPT_COLUMNS} WHERE a.id = ?1"),
                params![id],
                attempt_row,
            )
            .optional()
        })
    }

    /// Whether the catalog knows the trainee `name` (a session, a score or an attempt).
    pub fn trainee_known(&self, name: &str) -> Result<bool, CatalogError> {
        self.with(|c| {
            c.query_row(
                "SELECT EXISTS (SELECT 1 FROM trainees WHERE name = ?1)",
                params![name],
                |r| r.get(0),
            )
        })
    }

    /// A trainee's attempts, oldest first.
    pub fn attempts_of(&self, trainee: &str) -> Result<Vec<AttemptRecord>, CatalogError> {
        self.with(|c| {
            let mut statement = c.prepare(&format!(
                "{ATTEMPT_COLUMNS} WHERE t.name = ?1 ORDER BY a.id"
            ))?;
            let rows = statement.query_map(params![trainee], attempt_row)?;
            rows.collect()
        })
    }

    /// Adds an instructor's note to a kept attempt; `false` where there is no such attempt.
    pub fn add_attempt_note(
        &self,
        id: i64,
        note: &serde_json::Value,
    ) -> Result<bool, CatalogError> {
        let note = note.to_string();
        self.with(|c| {
            c.execute(
                "UPDATE attempts SET notes = json_insert(notes, '$[#]', json(?2)) WHERE id = ?1",
                params![id, note],
            )
            .map(|changed| changed == 1)
        })
    }

    /// Keeps the curriculum `name` (replacing one of that name): its title and its steps as
    /// JSON.
    pub fn put_curriculum(
        &self,
        name: &str,
        title: &str,
        steps: &serde_json::Value,
    ) -> Result<(), CatalogError> {
        self.with(|c| {
            c.execute(
                "INSERT INTO curricula (name, title, steps, updated_ms) VALUES (?1, ?2, ?3, ?4)
                 ON CONFLICT (name) DO UPDATE SET title = excluded.title, steps = excluded.steps, updated_ms = excluded.updated_ms",
                params![name, title, steps.to_string(), now_ms()],
            )
            .map(|_| ())
        })
    }

    /// Every curriculum: `(name, title, steps)`, by name.
    pub fn curricula(&self) -> Result<Vec<(String, String, serde_json::Value)>, CatalogError> {
        self.with(|c| {
            let mut statement =
                c.prepare("SELECT name, title, steps FROM curricula ORDER BY name")?;
            let rows = statement.query_map([], |r| {
                let steps: String = r.get(2)?;
                Ok((
                    r.get(0)?,
                    r.get(1)?,
                    serde_json::from_str(&steps).unwrap_or_default(),
                ))
            })?;
            rows.collect()
        })
    }

    /// Assigns `curriculum` to `trainee` (created on first use), replacing an earlier one;
    /// `false` where there is no such curriculum.
    pub fn assign(&self, trainee: &str, curriculum: &str) -> Result<bool, CatalogError> {
        self.with(|c| {
            let known: bool = c.query_row(
                "SELECT EXISTS (SELECT 1 FROM curricula WHERE name = ?1)",
                params![curriculum],
                |r| r.get(0),
            )?;
            if !known {
                return Ok(false);
            }
            let id = Self::trainee_id(c, Some(trainee))?;
            c.execute(
                "INSERT INTO assignments (trainee_id, curriculum, assigned_ms) VALUES (?1, ?2, ?3)
                 ON CONFLICT (trainee_id) DO UPDATE SET curriculum = excluded.curriculum, assigned_ms = excluded.assigned_ms",
                params![id, curriculum, now_ms()],
            )?;
            Ok(true)
        })
    }

    /// The curriculum assigned to `trainee`, if any.
    pub fn assignment(&self, trainee: &str) -> Result<Option<String>, CatalogError> {
        self.with(|c| {
            c.query_row(
                "SELECT a.curriculum FROM assignments a JOIN trainees t ON t.id = a.trainee_id WHERE t.name = ?1",
                params![trainee],
                |r| r.get(0),
            )
            .optional()
        })
    }

    /// Every trainee's name, by name.
    pub fn trainees(&self) -> Result<Vec<String>, CatalogError> {
        self.with(|c| {
            let mut statement = c.prepare("SELECT name FROM trainees ORDER BY name")?;
            let rows = statement.query_map([], |r| r.get(0))?;
            rows.collect()
        })
    }

    /// A kept attempt's input log, if it has one.
    pub fn attempt_inputs(&self, id: i64) -> Result<Option<Vec<u8>>, CatalogError> {
        self.with(|c| {
            c.query_row(
                "SELECT inputs FROM attempts WHERE id = ?1",
                params![id],
                |r| r.get::<_, Option<Vec<u8>>>(0),
            )
            .optional()
            .map(Option::flatten)
        })
    }

    /// A trainee's scores, oldest first: `(scenario, metric, value, passed, at_ms)`.
    pub fn scores_of(&self, trainee: &str) -> Result<Vec<ScoreEntry>, CatalogError> {
        self.with(|c| {
            let mut statement = c.prepare(
                "SELECT s.scenario, s.metric, s.value, s.passed, s.at_ms FROM scores s
                 JOIN trainees t ON t.id = s.trainee_id WHERE t.name = ?1 ORDER BY s.id",
            )?;
            let rows = statement.query_map(params![trainee], |r| {
                Ok(ScoreEntry {
                    scenario: r.get(0)?,
                    metric: r.get(1)?,
                    value: r.get(2)?,
                    passed: r.get(3)?,
                    at_ms: r.get(4)?,
                })
            })?;
            rows.collect()
        })
    }
}

/// A kept score.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScoreEntry {
    /// The scenario name.
    pub scenario: String,
    /// The metric.
    pub metric: String,
    /// Its value.
    pub value: Option<f64>,
    /// Within its bounds.
    pub passed: bool,
    /// When, ms since the Unix epoch.
    pub at_ms: i64,
}

/// The columns [`attempt_row`] reads, with the trainee's name.
const ATTEMPT_COLUMNS: &str = "SELECT a.id, a.server, a.session_id, t.name, a.scenario, a.started_ms, a.ended_ms, a.elapsed_s, a.completed, a.passed, a.metrics, a.incidents, a.recording_id, a.setup, length(a.inputs), a.ended, a.notes
     FROM attempts a LEFT JOIN trainees t ON t.id = a.trainee_id";

fn attempt_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<AttemptRecord> {
    let json = |i: usize| -> rusqlite::Result<serde_json::Value> {
        let text: String = r.get(i)?;
        Ok(serde_json::from_str(&text).unwrap_or(serde_json::Value::Null))
    };
    Ok(AttemptRecord {
        id: r.get(0)?,
        server: r.get(1)?,
        session: r.get(2)?,
        trainee: r.get(3)?,
        scenario: r.get(4)?,
        started_ms: r.get(5)?,
        ended_ms: r.get(6)?,
        elapsed_s: r.get(7)?,
        completed: r.get(8)?,
        passed: r.get(9)?,
        metrics: json(10)?,
        incidents: json(11)?,
        recording: r.get(12)?,
        setup: json(13)?,
        input_bytes: r.get::<_, Option<i64>>(14)?.unwrap_or(0),
        ended: r.get(15)?,
        notes: json(16)?,
    })
}

impl AttemptRecord {
    /// The share of its metrics within their bounds, 0 … 1 (0 with none).
    pub fn score(&self) -> f64 {
        let Some(metrics) = self.metrics.as_object() else {
            return 0.0;
        };
        let passed = metrics.values().filter(|m| m["passed"] == true).count();
        passed as f64 / metrics.len().max(1) as f64
    }
}

fn recording_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<RecordingEntry> {
    Ok(RecordingEntry {
        id: r.get(0)?,
        server: r.get(1)?,
        session_id: r.get(2)?,
        machine: r.get(3)?,
        path: PathBuf::from(r.get::<_, String>(4)?),
        started_ms: r.get(5)?,
        ended_ms: r.get(6)?,
        messages: r.get(7)?,
    })
}
