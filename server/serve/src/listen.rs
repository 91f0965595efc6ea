//! The accept loop: every connection read within a deadline, and a cap on connections with
//! headroom kept for the clients that may stop a machine.
//!
//! A connection is *pending* from its accept to its first request's headers, and *held* from
//! then until it closes (a WebSocket's included: its [`Slot`] travels with the upgrade).
//!
//! - Headers must arrive within [`Limits::read_timeout`] — the first request's and, on an idle
//!   keep-alive connection, the next one's (hyper's header read timer) — and a body within as
//!   long again; otherwise the connection is closed (a body too slow is answered 408 first).
//! - At most [`Limits::pending`] connections are pending. When they are, a new one pushes out
//!   the oldest once that has waited [`MIN_PENDING`] (until then the loop accepts no more, and
//!   a burst of real clients waits in the kernel's queue): sockets that never speak cannot
//!   keep a client who does from being read.
//! - At most [`Limits::held`] are held; the last [`Limits::reserved`] of those only for a
//!   request whose token may e-stop (supervisor, operator, trainer). Any other request there is
//!   answered 503 and its connection closed.
//! - Pending and held together stay under the process's descriptor limit
//!   ([`Limits::within_descriptors`]), so the server never runs out of descriptors and stops
//!   accepting, e-stops included.

use super::{MAX_REQUEST_BYTES, SEND_BUFFER_BYTES, error};
use axum::Router;
use axum::body::Body;
use axum::http::{Request, StatusCode, header, request::Parts};
use axum::response::Response;
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use std::collections::VecDeque;
use std::convert::Infallible;
use std::pin::pin;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;
use tokio::net::TcpListener;
use tokio::sync::{oneshot, watch};

/// Descriptors kept for everything but client connections: the catalog, recordings, machine
/// links, the renderer, the runtime.
pub const SPARE_DESCRIPTORS: u64 = 64;
/// How long a pending connection may wait for its first request before a new one may push it
/// out.
pub const MIN_PENDING: Duration = Duration::from_millis(250);
/// How long a shutdown waits for open requests to finish.
const SHUTDOWN_WAIT: Duration = Duration::from_secs(5);

/// The connection limits in force.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Most connections held (past their first request's headers).
    pub held: usize,
    /// Of `held`, how many only a client who may e-stop gets.
    pub reserved: usize,
    /// Most connections accepted and not yet past their first request's headers.
    pub pending: usize,
    /// Longest wait for a request's headers (the first, or the next on a kept-alive
    /// connection) and, again, for its body.
    pub read_timeout: Duration,
}

impl Limits {
    /// The limits for `max_connections` (`reserved` of them kept for safety) with at most
    /// `descriptors` open files: pending and held together within `descriptors −`
    /// [`SPARE_DESCRIPTORS`], an eighth of that (4 to 256) for pending ones; or why they do
    /// not fit.
    pub fn within_descriptors(
        max_connections: usize,
        reserved: usize,
        read_timeout: Duration,
        descriptors: u64,
    ) -> Result<Self, String> {
        let budget =
            usize::try_from(descriptors.saturating_sub(SPARE_DESCRIPTORS)).unwrap_or(usize::MAX);
        let pending = (budget / 8).clamp(4, 256);
        let held = max_connections.min(budget.saturating_sub(pending));
        if held < 2 * reserved.max(1) {
            return Err(format!(
                "the process may open {descriptors} files: room for {held} connections, too \
                 few for reserved_connections = {reserved} (raise the limit, ulimit -n)"
            ));
        }
        Ok(Self {
            held,
            reserved,
            pending,
            read_timeout,
        })
    }
}

/// Raises the soft limit on open files to the hard one and returns the limit in force.
pub fn raise_descriptor_limit() -> u64 {
    use rustix::process::{Resource, Rlimit, getrlimit, setrlimit};
    let limit = getrlimit(Resource::Nofile);
    if limit.current.is_some() && limit.current != limit.maximum {
        let raised = Rlimit {
            current: limit.maximum,
            maximum: limit.maximum,
        };
        if setrlimit(Resource::Nofile, raised).is_ok() {
            return limit.maximum.unwrap_or(u64::MAX);
        }
    }
    limit.current.unwrap_or(u64::MAX)
}

/// What the connections use, shared by the accept loop and every connection.
pub struct Gate {
    limits: Limits,
    /// Connections held now.
    held: AtomicUsize,
    /// Pending connections, oldest first, each with when it came and what pushes it out.
    pending: Mutex<VecDeque<Pending>>,
    /// Told when a connection stops pending.
    left: tokio::sync::Notify,
    next_id: AtomicU64,
    /// Requests refused for want of a connection slot.
    refused: AtomicU64,
    /// Pending connections pushed out by newer ones.
    pushed_out: AtomicU64,
}

/// A pending connection.
struct Pending {
    id: u64,
    since: tokio::time::Instant,
    push: oneshot::Sender<()>,
}

/// A held connection's place; given back when the connection (and the WebSocket it became)
/// lets go of it.
pub struct Slot {
    gate: Arc<Gate>,
}

impl Drop for Slot {
    fn drop(&mut self) {
        self.gate.held.fetch_sub(1, Ordering::AcqRel);
    }
}

/// The [`Slot`] of the connection a request came on (a request extension).
#[derive(Clone)]
pub struct HeldSlot(pub Arc<Slot>);

/// How many connections are held and pending, and how many were refused or pushed out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Counts {
    pub held: usize,
    pub pending: usize,
    pub refused: u64,
    pub pushed_out: u64,
}

impl Gate {
    /// A gate with no connections.
    pub fn new(limits: Limits) -> Arc<Self> {
        Arc::new(Self {
            limits,
            held: AtomicUsize::new(0),
            pending: Mutex::new(VecDeque::new()),
            left: tokio::sync::Notify::new(),
            next_id: AtomicU64::new(1),
            refused: AtomicU64::new(0),
            pushed_out: AtomicU64::new(0),
        })
    }

    /// The limits in force.
    pub fn limits(&self) -> Limits {
        self.limits
    }

    /// The counts now.
    pub fn counts(&self) -> Counts {
        Counts {
            held: self.held.load(Ordering::Acquire),
            pending: self.pending.lock().map_or(0, |p| p.len()),
            refused: self.refused.load(Ordering::Relaxed),
            pushed_out: self.pushed_out.load(Ordering::Relaxed),
        }
    }

    /// A new pending connection: its id, and what says it was pushed out. When
    /// `limits.pending` are pending already, the oldest is pushed out once it has waited
    /// [`MIN_PENDING`]; until then, or until one leaves, this waits.
    async fn enter(&self) -> (u64, oneshot::Receiver<()>) {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let (push, pushed) = oneshot::channel();
        loop {
            let left = self.left.notified();
            let now = tokio::time::Instant::now();
            let wait = {
                let Ok(mut pending) = self.pending.lock() else {
                    return (id, pushed);
                };
                match pending.front() {
                    Some(oldest) if pending.len() >= self.limits.pending => {
                        let waited = now - oldest.since;
                        if waited >= MIN_PENDING {
                            if let Some(oldest) = pending.pop_front() {
                                let _ = oldest.push.send(());
                                self.pushed_out.fetch_add(1, Ordering::Relaxed);
                            }
                            None
                        } else {
                            Some(MIN_PENDING - waited)
                        }
                    }
                    _ => {
                        pending.push_back(Pending {
                            id,
                            since: now,
                            push,
                        });
                        return (id, pushed);
                    }
                }
            };
            if let Some(wait) = wait {
                tokio::select! {
                    () = tokio::time::sleep(wait) => {}
                    () = left => {}
                }
            }
        }
    }

    /// Connection `id` is pending no more (its first request came, or it closed).
    fn leave(&self, id: u64) {
        if let Ok(mut pending) = self.pending.lock()
            && let Some(at) = pending.iter().position(|p| p.id == id)
        {
            pending.remove(at);
            self.left.notify_one();
        }
    }

    /// A held place, if there is one for this request: below `held − reserved` for anyone,
    /// up to `held` when `may_stop` (asked only then).
    fn take(self: &Arc<Self>, may_stop: impl FnOnce() -> bool) -> Option<Arc<Slot>> {
        let mut limit = self.limits.held - self.limits.reserved;
        let mut may_stop = Some(may_stop);
        let mut now = self.held.load(Ordering::Acquire);
        loop {
            if now >= limit {
                if now < self.limits.held
                    && let Some(may_stop) = may_stop.take()
                    && may_stop()
                {
                    limit = self.limits.held;
                    continue;
                }
                self.refused.fetch_add(1, Ordering::Relaxed);
                return None;
            }
            match self
                .held
                .compare_exchange(now, now + 1, Ordering::AcqRel, Ordering::Acquire)
            {
                Ok(_) => {
                    return Some(Arc::new(Slot {
                        gate: Arc::clone(self),
                    }));
                }
                Err(actual) => now = actual,
            }
        }
    }
}

/// Whether a request's token may e-stop (so it may use the reserved connections).
pub type MayStop = Arc<dyn Fn(&Parts) -> bool + Send + Sync>;

/// Serves `app` on `listener` until `shutdown` fires, then waits (at most
/// [`SHUTDOWN_WAIT`]) for the requests being answered.
pub async fn serve(
    listener: TcpListener,
    app: Router,
    gate: Arc<Gate>,
    may_stop: MayStop,
    shutdown: oneshot::Receiver<()>,
) {
    let (stop, stopping) = watch::channel(false);
    let mut shutdown = pin!(shutdown);
    let mut accept_errors = 0u64;
    loop {
        let tcp = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((tcp, _)) => tcp,
                Err(e) => {
                    // Out of descriptors or memory, or the peer gone before the accept: wait
                    // and go on (logging the first and then every thousandth).
                    if accept_errors.is_multiple_of(1000) {
                        tracing::warn!(error = %e, count = accept_errors + 1, "accept failed");
                    }
                    accept_errors += 1;
                    tokio::time::sleep(Duration::from_millis(20)).await;
                    continue;
                }
            },
            _ = &mut shutdown => break,
        };
        // Frames are small and latency matters: no Nagle delay. The kernel's send buffer is
        // part of a client's queue: bounded, so that a client that stops reading is found
        // out (ws::SEND_TIMEOUT) instead of buffered for minutes.
        let _ = tcp.set_nodelay(true);
        let _ = socket2::SockRef::from(&tcp).set_send_buffer_size(SEND_BUFFER_BYTES);
        let (id, pushed_out) = gate.enter().await;
        let connection = Arc::new(Connection {
            id,
            gate: Arc::clone(&gate),
            slot: OnceLock::new(),
            may_stop: Arc::clone(&may_stop),
            app: app.clone(),
        });
        tokio::spawn(run(tcp, connection, pushed_out, stopping.clone()));
    }
    drop(listener);
    let _ = stop.send(true);
    drop(stopping);
    let _ = tokio::time::timeout(SHUTDOWN_WAIT, stop.closed()).await;
}

/// One connection, served until it closes, is pushed out, or the server stops.
async fn run(
    tcp: tokio::net::TcpStream,
    connection: Arc<Connection>,
    pushed_out: oneshot::Receiver<()>,
    mut stopping: watch::Receiver<bool>,
) {
    let limits = connection.gate.limits;
    let service = {
        let connection = Arc::clone(&connection);
        hyper::service::service_fn(move |request| {
            let connection = Arc::clone(&connection);
            async move { Ok::<_, Infallible>(connection.answer(request).await) }
        })
    };
    let mut http = pin!(
        hyper::server::conn::http1::Builder::new()
            .timer(TokioTimer::new())
            .header_read_timeout(limits.read_timeout)
            .serve_connection(TokioIo::new(tcp), service)
            .with_upgrades()
    );
    // A closed channel (the connection left the pending list) is not a push.
    let pushed_out = async {
        if pushed_out.await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    let stop = async move {
        let _ = stopping.wait_for(|stop| *stop).await.map(|_| ());
    };
    tokio::select! {
        _ = http.as_mut() => {}
        () = pushed_out => {}
        () = stop => {
            http.as_mut().graceful_shutdown();
            let _ = tokio::time::timeout(SHUTDOWN_WAIT, http.as_mut()).await;
        }
    }
    connection.gate.leave(connection.id);
}

/// A connection's state.
struct Connection {
    id: u64,
    gate: Arc<Gate>,
    /// Its held place, from its first request on.
    slot: OnceLock<Arc<Slot>>,
    may_stop: MayStop,
    app: Router,
}

impl Connection {
    /// The answer to `request`: a held place for the connection first, then the body read
    /// within the timeout, then the router's answer.
    async fn answer(&self, request: Request<Incoming>) -> Response {
        let (mut parts, body) = request.into_parts();
        let slot = match self.slot.get() {
            Some(slot) => Arc::clone(slot),
            None => {
                self.gate.leave(self.id);
                let Some(slot) = self.gate.take(|| (self.may_stop)(&parts)) else {
                    let limits = self.gate.limits;
                    return closing(error(
                        StatusCode::SERVICE_UNAVAILABLE,
                        "busy",
                        format!(
                            "the server holds {} connections, the last {} of them for clients \
                             that may e-stop; try again later",
                            limits.held, limits.reserved
                        ),
                    ));
                };
                let _ = self.slot.set(Arc::clone(&slot));
                slot
            }
        };
        parts.extensions.insert(HeldSlot(slot));
        let limit = self.gate.limits.read_timeout;
        let bytes = match tokio::time::timeout(
            limit,
            axum::body::to_bytes(Body::new(body), MAX_REQUEST_BYTES),
        )
        .await
        {
            Ok(Ok(bytes)) => bytes,
            Ok(Err(e)) => {
                return closing(error(
                    StatusCode::PAYLOAD_TOO_LARGE,
                    "invalid_input",
                    format!("the body ({MAX_REQUEST_BYTES} bytes at most): {e}"),
                ));
            }
            Err(_) => {
                return closing(error(
                    StatusCode::REQUEST_TIMEOUT,
                    "timeout",
                    format!("the body did not arrive within {} s", limit.as_secs_f64()),
                ));
            }
        };
        let request = Request::from_parts(parts, Body::from(bytes));
        match tower::Service::call(&mut self.app.clone(), request).await {
            Ok(response) => response,
            Err(never) => match never {},
        }
    }
}

/// `response`, closing its connection.
fn closing(mut response: Response) -> Response {
    response.headers_mut().insert(
        header::CONNECTION,
        axum::http::HeaderValue::from_static("close"),
    );
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits(held: usize, reserved: usize, pending: usize) -> Limits {
        Limits {
            held,
            reserved,
            pending,
            read_timeout: Duration::from_secs(1),
        }
    }

    #[test]
    fn the_last_places_are_for_those_who_may_stop() {
        let gate = Gate::new(limits(4, 2, 2));
        let anyone: Vec<_> = (0..2).map(|_| gate.take(|| false)).collect();
        assert!(anyone.iter().all(Option::is_some));
        assert!(gate.take(|| false).is_none());
        let safety: Vec<_> = (0..2).map(|_| gate.take(|| true)).collect();
        assert!(safety.iter().all(Option::is_some));
        assert!(gate.take(|| true).is_none());
        assert_eq!(gate.counts().held, 4);
        assert_eq!(gate.counts().refused, 2);
        drop(anyone);
        assert_eq!(gate.counts().held, 2);
        // At the reserve still: asked.
        assert!(gate.take(|| false).is_none());
        drop(safety);
        // Below the reserve again: anyone, without asking.
        assert!(
            gate.take(|| panic!("not asked below the reserve"))
                .is_some()
        );
    }

    #[tokio::test(start_paused = true)]
    async fn a_new_pending_connection_pushes_out_the_oldest_once_it_has_waited() {
        let gate = Gate::new(limits(4, 1, 2));
        let (a, mut pushed_a) = gate.enter().await;
        let (b, mut pushed_b) = gate.enter().await;
        // Full, the oldest young: the third waits for it to have waited MIN_PENDING.
        let started = tokio::time::Instant::now();
        let (c, mut pushed_c) = gate.enter().await;
        assert_eq!(started.elapsed(), MIN_PENDING);
        assert_eq!(pushed_a.try_recv(), Ok(()));
        assert!(pushed_b.try_recv().is_err());
        gate.leave(c);
        // Leaving drops the push without sending it.
        assert_eq!(
            pushed_c.try_recv(),
            Err(oneshot::error::TryRecvError::Closed)
        );
        gate.leave(a);
        assert_eq!(gate.counts().pending, 1);
        assert_eq!(gate.counts().pushed_out, 1);
        // One that leaves lets a waiting one in at once.
        gate.leave(b);
        let (d, _) = gate.enter().await;
        let _e = gate.enter().await;
        let waiting = {
            let gate = Arc::clone(&gate);
            tokio::spawn(async move { gate.enter().await })
        };
        tokio::task::yield_now().await;
        let before = tokio::time::Instant::now();
        gate.leave(d);
        waiting.await.unwrap();
        assert_eq!(before.elapsed(), Duration::ZERO);
        assert_eq!(gate.counts().pushed_out, 1);
    }

    #[test]
    fn the_limits_fit_the_descriptors() {
        let t = Duration::from_secs(10);
        let l = Limits::within_descriptors(1024, 32, t, 20_000).unwrap();
        assert_eq!((l.held, l.pending), (1024, 256));
        let l = Limits::within_descriptors(1024, 32, t, 256).unwrap();
        assert_eq!((l.held, l.pending), (192 - 24, 24));
        assert!(Limits::within_descriptors(1024, 32, t, 100).is_err());
    }
}
