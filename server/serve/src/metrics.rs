//! `GET /metrics`: the server in the Prometheus text format (0.0.4, written by
//! `prometheus-client`), for a scraper. Everything is read at scrape time from what exists
//! anyway — each session's figures as its bridge last published them (at the stream rate,
//! [`LoopFigures`]), the counters here, the connection gate — so a scrape never waits on,
//! nor asks anything of, a control loop.
//!
//! Per session (label `session`): the loop's period-error histogram
//! (`hydrotwin_loop_period_error_seconds`, buckets 10 µs … 10 ms), ticks, overruns, whether it
//! runs real-time; snapshots and machine events dropped between the loop and its bridge; the
//! recording's messages, payload bytes, drops and failure; each link's health and frame
//! counters (label `link`: `machine`, `joystick`); the WebSocket clients by role. Server-wide:
//! sessions, connections held and pending, connections refused at the cap or pushed out, and
//! refused requests by their error kind (`unauthorized`, `forbidden`, `invalid_input`, …;
//! `websocket` for what a stream client was refused).

use crate::session::LiveSession;
use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric};
use prometheus_client::metrics::MetricType;
use prometheus_client::metrics::counter::ConstCounter;
use prometheus_client::metrics::gauge::ConstGauge;
use prometheus_client::registry::{Registry, Unit};
use std::collections::BTreeMap;
use std::fmt::Error;
use std::sync::{Arc, Mutex};

/// Requests refused, by their error kind.
#[derive(Debug, Default)]
pub struct Refusals(Mutex<BTreeMap<&'static str, u64>>);

impl Refusals {
    /// Counts one refusal of `kind`.
    pub fn count(&self, kind: &'static str) {
        if let Ok(mut m) = self.0.lock() {
            *m.entry(kind).or_default() += 1;
        }
    }

    fn now(&self) -> Vec<(&'static str, u64)> {
        self.0
            .lock()
            .map(|m| m.iter().map(|(k, v)| (*k, *v)).collect())
            .unwrap_or_default()
    }
}

/// The error kind an error response carries (a response extension), for [`Refusals`].
#[derive(Clone, Copy, Debug)]
pub struct RefusedAs(pub &'static str);

/// Counts every response that carries [`RefusedAs`] in `refusals` (a middleware).
pub async fn count_refusals(
    axum::extract::State(refusals): axum::extract::State<Arc<Refusals>>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    let response = next.run(request).await;
    if let Some(RefusedAs(kind)) = response.extensions().get::<RefusedAs>() {
        refusals.count(kind);
    }
    response
}

/// One session at scrape time.
#[derive(Debug)]
struct SessionRow {
    id: String,
    machine: String,
    backend: String,
    figures: Option<crate::session::LoopFigures>,
    clients: [(&'static str, i64); 4],
}

/// Everything a scrape reports, gathered first (no lock is held while encoding).
#[derive(Debug)]
struct Scrape {
    sessions: Vec<SessionRow>,
    connections: crate::listen::Counts,
    refusals: Vec<(&'static str, u64)>,
}

/// The text a scrape answers for `sessions`, `connections` and `refusals`.
pub fn render(
    sessions: &[Arc<LiveSession>],
    connections: crate::listen::Counts,
    refusals: &Refusals,
) -> Result<String, Error> {
    let scrape = Scrape {
        sessions: sessions
            .iter()
            .map(|s| SessionRow {
                id: s.id().to_owned(),
                machine: s.info.machine.clone(),
                backend: s.info.backend.clone(),
                figures: s.figures(),
                clients: s.clients.now(),
            })
            .collect(),
        connections,
        refusals: refusals.now(),
    };
    let mut registry = Registry::default();
    registry.register_collector(Box::new(scrape));
    let mut text = String::new();
    prometheus_client::encoding::prometheus_text::encode(&mut text, &registry)?;
    Ok(text)
}

/// A gauge family: each label set and its value.
fn gauges<L: prometheus_client::encoding::EncodeLabelSet>(
    encoder: &mut DescriptorEncoder,
    name: &str,
    help: &str,
    rows: &[(L, f64)],
) -> Result<(), Error> {
    let mut family = encoder.encode_descriptor(name, help, None, MetricType::Gauge)?;
    for (labels, value) in rows {
        ConstGauge::new(*value).encode(family.encode_family(labels)?)?;
    }
    Ok(())
}

/// A counter family: each label set and its count (`_total` is added to `name`).
fn counters<L: prometheus_client::encoding::EncodeLabelSet>(
    encoder: &mut DescriptorEncoder,
    name: &str,
    help: &str,
    rows: &[(L, u64)],
) -> Result<(), Error> {
    let mut family = encoder.encode_descriptor(name, help, None, MetricType::Counter)?;
    for (labels, value) in rows {
        ConstCounter::new(*value).encode(family.encode_family(labels)?)?;
    }
    Ok(())
}

type Labels<'a> = Vec<(&'static str, &'a str)>;

impl Collector for Scrape {
    #[allow(
        clippy::too_many_lines,
        reason = "one family after another, in the order the module's doc names them"
    )]
    fn encode(&self, mut encoder: DescriptorEncoder) -> Result<(), Error> {
        let e = &mut encoder;
        fn session(r: &SessionRow) -> Labels<'_> {
            vec![("session", r.id.as_str())]
        }
        let live: Vec<(&SessionRow, &crate::session::LoopFigures)> = self
            .sessions
            .iter()
            .filter_map(|r| r.figures.as_ref().map(|f| (r, f)))
            .collect();

        gauges(
            e,
            "hydrotwin_sessions",
            "Sessions running (live and replays).",
            &[(Labels::new(), self.sessions.len() as f64)],
        )?;
        let info: Vec<(Labels, f64)> = self
            .sessions
            .iter()
            .map(|r| {
                let mut l = session(r);
                l.extend([
                    ("machine", r.machine.as_str()),
                    ("backend", r.backend.as_str()),
                ]);
                (l, 1.0)
            })
            .collect();
        gauges(
            e,
            "hydrotwin_session_info",
            "A session: its machine and backend.",
            &info,
        )?;

        {
            let mut family = e.encode_descriptor(
                "hydrotwin_loop_period_error",
                "The control loop's period error |actual - nominal| since it began.",
                Some(&Unit::Seconds),
                MetricType::Histogram,
            )?;
            for (r, f) in &live {
                let h = &f.period_errors;
                // The encoder adds the buckets up itself: each bucket's own count.
                let mut below = 0u64;
                let buckets: Vec<(f64, u64)> = hydrotwin_session::timing::PERIOD_ERROR_BOUNDS_US
                    .iter()
                    .zip(h.at_most)
                    .map(|(bound, at_most)| (*bound as f64 / 1e6, at_most))
                    .chain([(f64::INFINITY, h.count)])
                    .map(|(bound, at_most)| {
                        let own = at_most.saturating_sub(below);
                        below = at_most;
                        (bound, own)
                    })
                    .collect();
                let labels = session(r);
                family
                    .encode_family(&labels)?
                    .encode_histogram::<prometheus_client::encoding::NoLabelSet>(
                        h.sum_us as f64 * 1e-6,
                        h.count,
                        &buckets,
                        None,
                    )?;
            }
        }
        let per_live = |value: fn(&crate::session::LoopFigures) -> u64| -> Vec<(Labels, u64)> {
            live.iter().map(|(r, f)| (session(r), value(f))).collect()
        };
        counters(
            e,
            "hydrotwin_loop_ticks",
            "Control loop periods measured.",
            &per_live(|f| f.timing.ticks),
        )?;
        counters(
            e,
            "hydrotwin_loop_overruns",
            "Control loop ticks whose work outlasted the period.",
            &per_live(|f| f.timing.overruns),
        )?;
        let realtime: Vec<(Labels, f64)> = live
            .iter()
            .map(|(r, f)| (session(r), f64::from(u8::from(f.realtime))))
            .collect();
        gauges(
            e,
            "hydrotwin_loop_realtime",
            "1 when the loop thread runs under SCHED_FIFO.",
            &realtime,
        )?;
        counters(
            e,
            "hydrotwin_snapshots_dropped",
            "Loop snapshots the bridge could not take (its queue was full).",
            &per_live(|f| f.dropped_snapshots),
        )?;
        counters(
            e,
            "hydrotwin_machine_events_dropped",
            "Machine events dropped between the loop and the bridge.",
            &per_live(|f| f.dropped_events),
        )?;

        let recording: Vec<_> = live
            .iter()
            .filter_map(|(r, f)| f.recording.map(|rec| (session(r), rec)))
            .collect();
        let of = |value: fn(&crate::session::RecordingFigures) -> u64| -> Vec<(Labels, u64)> {
            recording
                .iter()
                .map(|(l, rec)| (l.clone(), value(rec)))
                .collect()
        };
        counters(
            e,
            "hydrotwin_recording_messages",
            "Messages queued for the session's recording.",
            &of(|r| r.messages),
        )?;
        counters(
            e,
            "hydrotwin_recording_payload_bytes",
            "Bytes of the recorded messages' JSON payloads (before compression).",
            &of(|r| r.payload_bytes),
        )?;
        counters(
            e,
            "hydrotwin_recording_messages_dropped",
            "Messages the recording dropped (a full queue, a writer that stopped).",
            &of(|r| r.dropped),
        )?;
        let failed: Vec<(Labels, f64)> = recording
            .iter()
            .map(|(l, rec)| (l.clone(), f64::from(u8::from(rec.failed))))
            .collect();
        gauges(
            e,
            "hydrotwin_recording_failed",
            "1 when the session's recording failed (the session goes on, not recording).",
            &failed,
        )?;

        let links: Vec<(Labels, hydrotwin_session::link::LinkReport)> = live
            .iter()
            .flat_map(|(r, f)| {
                [("machine", f.machine_link), ("joystick", f.joystick_link)]
                    .into_iter()
                    .filter_map(move |(name, link)| {
                        let mut l = session(r);
                        l.push(("link", name));
                        link.map(|link| (l, link))
                    })
            })
            .collect();
        let healthy: Vec<(Labels, f64)> = links
            .iter()
            .map(|(l, link)| {
                let up = link.health == hydrotwin_session::link::LinkHealth::Healthy;
                (l.clone(), f64::from(u8::from(up)))
            })
            .collect();
        gauges(
            e,
            "hydrotwin_link_healthy",
            "1 while fresh frames arrive on the link (0: waiting, stale or lost).",
            &healthy,
        )?;
        let frames: Vec<(Labels, u64)> = links
            .iter()
            .flat_map(|(l, link)| {
                let s = link.stats;
                [
                    ("accepted", s.accepted),
                    ("lost", s.lost),
                    ("stale", s.stale),
                    ("invalid", s.invalid),
                    ("unauthenticated", s.unauthenticated),
                    ("other_version", s.other_version),
                ]
                .map(|(outcome, n)| {
                    let mut l = l.clone();
                    l.push(("outcome", outcome));
                    (l, n)
                })
            })
            .collect();
        counters(
            e,
            "hydrotwin_link_frames",
            "Frames of the link by outcome (unauthenticated and other_version are invalid too).",
            &frames,
        )?;
        let restarts: Vec<(Labels, u64)> = links
            .iter()
            .map(|(l, link)| (l.clone(), link.stats.restarts))
            .collect();
        counters(
            e,
            "hydrotwin_link_peer_restarts",
            "Restarts of the link's peer (a fresh frame of a new epoch).",
            &restarts,
        )?;

        let clients: Vec<(Labels, f64)> = self
            .sessions
            .iter()
            .flat_map(|r| {
                r.clients.map(|(role, n)| {
                    let mut l = session(r);
                    l.push(("role", role));
                    (l, n as f64)
                })
            })
            .collect();
        gauges(
            e,
            "hydrotwin_clients",
            "WebSocket clients of the session by role.",
            &clients,
        )?;

        let c = self.connections;
        gauges(
            e,
            "hydrotwin_connections",
            "Client connections (HTTP and WebSocket): held, and pending for a place.",
            &[
                (vec![("state", "held")], c.held as f64),
                (vec![("state", "pending")], c.pending as f64),
            ],
        )?;
        counters(
            e,
            "hydrotwin_connections_refused",
            "Connections refused at the cap (answered 503).",
            &[(Labels::new(), c.refused)],
        )?;
        counters(
            e,
            "hydrotwin_connections_pushed_out",
            "Pending connections pushed out by newer ones.",
            &[(Labels::new(), c.pushed_out)],
        )?;
        let refused: Vec<(Labels, u64)> = self
            .refusals
            .iter()
            .map(|(kind, n)| (vec![("kind", *kind)], *n))
            .collect();
        counters(
            e,
            "hydrotwin_requests_refused",
            "Requests and stream calls refused, by error kind.",
            &refused,
        )?;
        gauges(
            e,
            "hydrotwin_build_info",
            "The server's version.",
            &[(vec![("version", env!("CARGO_PKG_VERSION"))], 1.0)],
        )
    }
}
