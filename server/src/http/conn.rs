//! Serving connections: hyper's HTTP/1 server with a header-read timeout, an idle timeout and a cap on open
//! connections, and the graceful shutdown that drains them.
//!
//! A connection waiting for a request head (a new one, or a keep-alive one between requests) is closed when
//! the head has not arrived within [`ConnLimits::header_read_timeout`] (hyper's timer; a slowloris client
//! that sends a byte a second is cut off like an idle one). A connection that moves no bytes in either
//! direction for [`ConnLimits::idle_timeout`] while a request is in progress (a client that stops reading
//! its response) is dropped. At most [`ConnLimits::max_connections`] connections are served; beyond, up to
//! [`OVERFLOW_CONNECTIONS`] more are answered 503 with Retry-After (except `GET /api/health`, which is
//! served as usual) and closed. When those places are all taken, the oldest overflow connection that has not
//! sent a byte is closed to make room, so a flood of idle sockets cannot keep a health check out; only when
//! every overflow connection is mid-request is a new one closed at once.
//! The errors hyper answers by itself (400, 414, 431) get JSON bodies like every other error
//! (`bare_errors`).

use std::collections::VecDeque;
use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::Request;
use axum::response::{IntoResponse, Response};
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, oneshot};
use tower::ServiceExt;

use super::bare_errors;
use super::error::busy_response;

/// Connections beyond the cap that are still read and answered (503, or the health check): enough for
/// health checks and load balancers to get through a flood, few enough to cost little.
pub const OVERFLOW_CONNECTIONS: usize = 32;

/// Header-read timeout of an overflow connection: it is answered once and closed, so it gets no patience.
const OVERFLOW_HEADER_TIMEOUT: Duration = Duration::from_secs(2);

/// Pause after an accept error other than a failed handshake (out of file descriptors, EMFILE, or memory):
/// the listener would report the same error at once, and retrying at once would spin a core.
const ACCEPT_BACKOFF: Duration = Duration::from_millis(50);

/// Shortest interval between two log lines about refused connections or accept errors.
const LOG_INTERVAL: Duration = Duration::from_secs(1);

/// The connection limits of [`serve_connections`].
#[derive(Clone, Copy, Debug)]
pub struct ConnLimits {
    /// Deadline for a request head, from the moment the connection waits for one.
    pub header_read_timeout: Duration,
    /// A connection with a request in progress that moves no bytes for this long is dropped.
    pub idle_timeout: Duration,
    /// Most connections served at once.
    pub max_connections: usize,
}

/// How a connection is served.
#[derive(Debug)]
enum Slot {
    /// Within the cap, holding its place until it closes: the whole application, keep-alive.
    Regular(OwnedSemaphorePermit),
    /// Beyond the cap: one request, 503 unless it is the health check; closed early when the receiver fires.
    Overflow(oneshot::Receiver<()>),
}

/// The overflow connections, oldest first, each with the switch that closes it.
#[derive(Default)]
struct OverflowQueue {
    entries: VecDeque<(Arc<Activity>, oneshot::Sender<()>)>,
}

impl OverflowQueue {
    /// A place for one more overflow connection: closed ones are forgotten, and when every place is taken the
    /// oldest connection that has not sent a byte is closed to make room. `None` when all are mid-request.
    fn admit(&mut self, activity: &Arc<Activity>) -> Option<oneshot::Receiver<()>> {
        self.entries.retain(|(_, close)| !close.is_closed());
        if self.entries.len() >= OVERFLOW_CONNECTIONS {
            let silent = self.entries.iter().position(|(a, _)| !a.has_read())?;
            if let Some((_, close)) = self.entries.remove(silent) {
                let _ = close.send(());
            }
        }
        let (close, closed) = oneshot::channel();
        self.entries.push_back((activity.clone(), close));
        Some(closed)
    }
}

/// Accepts connections on `listener` and serves `app` on each until `shutdown` resolves; then stops
/// accepting, asks every connection to close after its current request, and returns once all have closed.
pub async fn serve_connections(
    listener: TcpListener,
    app: Router,
    limits: ConnLimits,
    shutdown: impl std::future::Future<Output = ()>,
) {
    let graceful = GracefulShutdown::new();
    let regular = Arc::new(Semaphore::new(limits.max_connections.max(1)));
    let mut overflow = OverflowQueue::default();
    let mut log = RateLimitedLog::default();
    tokio::pin!(shutdown);
    loop {
        let stream = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, _peer)) => stream,
                Err(e) => {
                    on_accept_error(&e, &mut log).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let activity = Arc::new(Activity::new());
        let slot = if let Ok(p) = regular.clone().try_acquire_owned() {
            Slot::Regular(p)
        } else if let Some(closed) = overflow.admit(&activity) {
            Slot::Overflow(closed)
        } else {
            if log.ready() {
                tracing::warn!(max_connections = limits.max_connections, "connection cap reached; closing new ones");
            }
            continue;
        };
        serve_one(stream, slot, activity, &app, &limits, &graceful);
    }
    drop(listener);
    graceful.shutdown().await;
}

/// Spawns the task that serves one accepted connection in its `slot`.
fn serve_one(
    stream: TcpStream,
    slot: Slot,
    activity: Arc<Activity>,
    app: &Router,
    limits: &ConnLimits,
    graceful: &GracefulShutdown,
) {
    let _ = stream.set_nodelay(true);
    let io = TokioIo::new(Tracked { inner: stream, activity: activity.clone(), pending: None });
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder.timer(TokioTimer::new());
    let idle_timeout = limits.idle_timeout;
    let (permit, evicted) = match slot {
        Slot::Regular(permit) => (Some(permit), None),
        Slot::Overflow(closed) => (None, Some(closed)),
    };
    let connection = match evicted {
        None => {
            builder.header_read_timeout(limits.header_read_timeout).keep_alive(true);
            let service = TowerToHyperService::new(app.clone());
            futures_util::future::Either::Left(graceful.watch(builder.serve_connection(io, service)))
        }
        Some(_) => {
            builder.header_read_timeout(OVERFLOW_HEADER_TIMEOUT.min(limits.header_read_timeout)).keep_alive(false);
            let app = app.clone();
            let service = tower::service_fn(move |req: Request<Incoming>| overflow_answer(app.clone(), req));
            let service = TowerToHyperService::new(service);
            futures_util::future::Either::Right(graceful.watch(builder.serve_connection(io, service)))
        }
    };
    tokio::spawn(async move {
        let _permit = permit;
        let evicted = async move {
            // A dropped switch (the accept loop has ended) is no eviction: shutdown drains gracefully.
            if let Some(closed) = evicted
                && closed.await.is_ok()
            {
                return;
            }
            std::future::pending::<()>().await
        };
        tokio::select! {
            served = connection => {
                if let Err(e) = served {
                    tracing::debug!(error = %e, "connection ended with an error");
                }
            }
            () = activity.idle_for(idle_timeout) => {
                tracing::debug!(?idle_timeout, "dropping a connection that moved no bytes within the idle timeout");
            }
            () = evicted => tracing::debug!("closing a silent overflow connection to make room for a new one"),
        }
    });
}

/// The answer on an overflow connection: the health check as usual, 503 with Retry-After for the rest.
async fn overflow_answer(app: Router, req: Request<Incoming>) -> Result<Response, std::convert::Infallible> {
    if req.uri().path() == "/api/health" {
        return app.oneshot(req.map(axum::body::Body::new)).await;
    }
    let also = ", on a new connection; keep-alive clients should close idle connections";
    Ok(busy_response("the server has too many open connections", also, 1).into_response())
}

/// Logs the accept error and, unless it is a handshake the peer gave up on, pauses before the next accept.
async fn on_accept_error(e: &io::Error, log: &mut RateLimitedLog) {
    let peer_gave_up = matches!(
        e.kind(),
        io::ErrorKind::ConnectionAborted | io::ErrorKind::ConnectionReset | io::ErrorKind::ConnectionRefused
    );
    if peer_gave_up {
        return;
    }
    if log.ready() {
        tracing::warn!(error = %e, "accepting a connection failed (out of file descriptors?); retrying shortly");
    }
    tokio::time::sleep(ACCEPT_BACKOFF).await;
}

/// Lets one log line through per [`LOG_INTERVAL`]: a flood must not turn into a flood of log lines.
#[derive(Default)]
struct RateLimitedLog {
    last: Option<Instant>,
}

impl RateLimitedLog {
    fn ready(&mut self) -> bool {
        let now = Instant::now();
        if self.last.is_some_and(|t| now.duration_since(t) < LOG_INTERVAL) {
            return false;
        }
        self.last = Some(now);
        true
    }
}

/// When a connection last moved a byte, in milliseconds since it was accepted, and whether it sent any.
struct Activity {
    start: Instant,
    last_ms: AtomicU64,
    has_read: AtomicBool,
}

impl Activity {
    fn new() -> Activity {
        Activity { start: Instant::now(), last_ms: AtomicU64::new(0), has_read: AtomicBool::new(false) }
    }

    /// True once the client has sent a byte.
    fn has_read(&self) -> bool {
        self.has_read.load(Ordering::Relaxed)
    }

    fn touch(&self) {
        let ms = u64::try_from(self.start.elapsed().as_millis()).unwrap_or(u64::MAX);
        self.last_ms.store(ms, Ordering::Relaxed);
    }

    /// Resolves once no byte has moved for `limit`.
    async fn idle_for(&self, limit: Duration) {
        loop {
            let last = self.start + Duration::from_millis(self.last_ms.load(Ordering::Relaxed));
            let idle = last.elapsed();
            if idle >= limit {
                return;
            }
            tokio::time::sleep(limit - idle).await;
        }
    }
}

/// A stream that records in [`Activity`] every read and write that moves bytes, and that writes the JSON
/// answer of [`bare_errors::rewrite`] in place of hyper's bare error heads.
struct Tracked {
    inner: TcpStream,
    activity: Arc<Activity>,
    /// A rewritten answer and how much of it is written: it goes out before anything else.
    pending: Option<(Vec<u8>, usize)>,
}

impl Tracked {
    /// Writes what is left of the pending rewritten answer.
    fn poll_pending(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        while let Some((answer, written)) = &mut self.pending {
            let n = std::task::ready!(Pin::new(&mut self.inner).poll_write(cx, &answer[*written..]))?;
            if n == 0 {
                return Poll::Ready(Err(io::ErrorKind::WriteZero.into()));
            }
            self.activity.touch();
            *written += n;
            if *written == answer.len() {
                self.pending = None;
            }
        }
        Poll::Ready(Ok(()))
    }

    /// Takes `head` as written when it is one of hyper's bare error heads, queueing its JSON answer instead.
    fn try_rewrite(&mut self, head: &[u8]) -> bool {
        match bare_errors::rewrite(head) {
            Some(answer) => {
                self.pending = Some((answer, 0));
                true
            }
            None => false,
        }
    }
}

impl AsyncRead for Tracked {
    fn poll_read(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let before = buf.filled().len();
        let polled = Pin::new(&mut this.inner).poll_read(cx, buf);
        if buf.filled().len() > before {
            this.activity.has_read.store(true, Ordering::Relaxed);
            this.activity.touch();
        }
        polled
    }
}

impl AsyncWrite for Tracked {
    fn poll_write(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        std::task::ready!(this.poll_pending(cx))?;
        if this.try_rewrite(buf) {
            return Poll::Ready(Ok(buf.len()));
        }
        let polled = Pin::new(&mut this.inner).poll_write(cx, buf);
        if matches!(polled, Poll::Ready(Ok(n)) if n > 0) {
            this.activity.touch();
        }
        polled
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        std::task::ready!(this.poll_pending(cx))?;
        if let Some(first) = bufs.iter().find(|b| !b.is_empty())
            && this.try_rewrite(first)
        {
            return Poll::Ready(Ok(first.len()));
        }
        let polled = Pin::new(&mut this.inner).poll_write_vectored(cx, bufs);
        if matches!(polled, Poll::Ready(Ok(n)) if n > 0) {
            this.activity.touch();
        }
        polled
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        std::task::ready!(this.poll_pending(cx))?;
        Pin::new(&mut this.inner).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        std::task::ready!(this.poll_pending(cx))?;
        Pin::new(&mut this.inner).poll_shutdown(cx)
    }
}
