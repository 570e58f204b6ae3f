//! Accepting and serving the TCP connections of one port, for either protocol, under the limits
//! a public endpoint needs. tonic's and axum's own serve loops have none of them: a connection
//! that sends nothing, half a header or a slow body is kept forever, nothing caps how many are
//! open, and an accept error such as `EMFILE` is retried at once (one core spinning while both
//! ports stop answering).
//!
//! Here every connection gets a deadline for its first request's headers, is closed once no
//! request has been in flight on it for the idle timeout, and is pinged (HTTP/2) so that a dead
//! peer is noticed; a request body must arrive whole within the body timeout; at most
//! `max_connections` are open (the rest wait in the kernel's backlog); failed accepts back off.
//! On shutdown the listener closes at once and connections close as soon as nothing is in
//! flight on them, so draining takes as long as the in-flight work only.

use std::{
    convert::Infallible,
    future::Future,
    pin::{Pin, pin},
    sync::{Arc, Mutex},
    task::{Context, Poll},
    time::{Duration, Instant},
};

use bytes::Bytes;
use http::{Request, Response};
use http_body::{Body, Frame, SizeHint};
use hyper::body::Incoming;
use hyper_util::{
    rt::{TokioExecutor, TokioIo, TokioTimer},
    server::conn::auto,
};
use tokio::{
    net::{TcpListener, TcpStream},
    sync::{OwnedSemaphorePermit, Semaphore, watch},
    task::JoinSet,
    time::Sleep,
};
use tokio_rustls::TlsAcceptor;

type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// What a port serves: an HTTP service (an axum router, tonic's routes) over request bodies
/// held to the body timeout.
pub(crate) trait PortService<B>:
    tower_service::Service<
        Request<Timed<Incoming>>,
        Response = Response<B>,
        Error = Infallible,
        Future: Send,
    > + Clone
    + Send
    + 'static
{
}

impl<S, B> PortService<B> for S where
    S: tower_service::Service<
            Request<Timed<Incoming>>,
            Response = Response<B>,
            Error = Infallible,
            Future: Send,
        > + Clone
        + Send
        + 'static
{
}

/// A response body a port can send.
pub(crate) trait PortBody:
    Body<Data = Bytes, Error: Into<BoxError>> + Unpin + Send + 'static
{
}

impl<B> PortBody for B where B: Body<Data = Bytes, Error: Into<BoxError>> + Unpin + Send + 'static {}

/// The first wait after a failed accept; it doubles up to [`MAX_ACCEPT_BACKOFF`].
const MIN_ACCEPT_BACKOFF: Duration = Duration::from_millis(10);
/// The longest wait after failed accepts in a row.
const MAX_ACCEPT_BACKOFF: Duration = Duration::from_secs(1);

/// The limits every connection of a port is held to.
#[derive(Debug, Clone, Copy)]
pub struct ConnectionLimits {
    /// Connections open at once at most.
    pub max_connections: usize,
    /// From accepting a connection to its first request's complete headers, and for every
    /// later HTTP/1 request head (a keep-alive connection waiting for its next request is
    /// reading a head).
    pub header_timeout: Duration,
    /// A connection with no request in flight for this long is closed.
    pub idle_timeout: Duration,
    /// From a request's headers to the end of its body.
    pub body_timeout: Duration,
    /// HTTP/2 keep-alive: a ping after this much silence, and the connection closed when the
    /// peer has not answered within as long again.
    pub keepalive: Duration,
}

/// What a port speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Protocols {
    /// HTTP/1.1 and HTTP/2 (prior knowledge), told apart by the first bytes.
    Any,
    /// HTTP/2 only (gRPC).
    Http2,
}

/// Serves `service` on every connection `listener` accepts (over TLS with `tls`) until `stop`
/// resolves; then stops accepting, lets each connection finish what is in flight on it, and
/// returns when all are closed.
pub(crate) async fn serve<S, B>(
    listener: TcpListener,
    service: S,
    limits: ConnectionLimits,
    protocols: Protocols,
    tls: Option<TlsAcceptor>,
    stop: impl Future<Output = ()>,
) where
    S: PortService<B>,
    B: PortBody,
{
    let builder = builder(&limits, protocols);
    let permits = Arc::new(Semaphore::new(limits.max_connections));
    let (closing, closing_seen) = watch::channel(false);
    let mut connections = JoinSet::new();
    let mut stop = pin!(stop);
    let mut backoff = MIN_ACCEPT_BACKOFF;
    loop {
        while connections.try_join_next().is_some() {}
        let permit = tokio::select! {
            () = &mut stop => break,
            permit = permits.clone().acquire_owned() => match permit {
                Ok(permit) => permit,
                Err(_) => break,
            },
        };
        let accepted = tokio::select! {
            () = &mut stop => break,
            accepted = listener.accept() => accepted,
        };
        match accepted {
            Ok((tcp, _)) => {
                backoff = MIN_ACCEPT_BACKOFF;
                connections.spawn(connection(
                    tcp,
                    tls.clone(),
                    Tracked::new(service.clone(), limits.body_timeout),
                    builder.clone(),
                    limits,
                    closing_seen.clone(),
                    permit,
                ));
            }
            Err(e) => {
                // Out of file descriptors, typically: the next accept would fail the same way.
                tracing::warn!(error = %e, backoff_ms = backoff.as_millis() as u64, "accepting a connection failed");
                tokio::select! {
                    () = &mut stop => break,
                    () = tokio::time::sleep(backoff) => {}
                }
                backoff = (backoff * 2).min(MAX_ACCEPT_BACKOFF);
            }
        }
    }
    drop(listener);
    let _ = closing.send(true);
    while connections.join_next().await.is_some() {}
}

fn builder(limits: &ConnectionLimits, protocols: Protocols) -> auto::Builder<TokioExecutor> {
    let mut builder = auto::Builder::new(TokioExecutor::new());
    if protocols == Protocols::Http2 {
        builder = builder.http2_only();
    }
    builder
        .http1()
        .timer(TokioTimer::new())
        .header_read_timeout(limits.header_timeout);
    builder
        .http2()
        .timer(TokioTimer::new())
        .keep_alive_interval(limits.keepalive)
        .keep_alive_timeout(limits.keepalive);
    builder
}

/// Serves one connection (after its TLS handshake, on a TLS port) until it ends, times out,
/// or the port closes.
async fn connection<S, B>(
    tcp: TcpStream,
    tls: Option<TlsAcceptor>,
    service: Tracked<S>,
    builder: auto::Builder<TokioExecutor>,
    limits: ConnectionLimits,
    closing: watch::Receiver<bool>,
    _permit: OwnedSemaphorePermit,
) where
    S: PortService<B>,
    B: PortBody,
{
    // Each streamed step is a small write: without TCP_NODELAY, Nagle's algorithm holds it
    // until the client's delayed ACK (~40 ms) arrives.
    if let Err(e) = tcp.set_nodelay(true) {
        tracing::debug!(error = %e, "could not set TCP_NODELAY");
    }
    let Some(acceptor) = tls else {
        return drive(TokioIo::new(tcp), service, &builder, &limits, closing).await;
    };
    // The handshake counts against the header timeout: a client that stalls in it is one that
    // never sends its request.
    match tokio::time::timeout(limits.header_timeout, acceptor.accept(tcp)).await {
        Ok(Ok(stream)) => drive(TokioIo::new(stream), service, &builder, &limits, closing).await,
        Ok(Err(e)) => tracing::debug!(error = %e, "TLS handshake failed"),
        Err(_) => tracing::debug!("TLS handshake did not finish within the header timeout"),
    }
}

/// Runs HTTP on an open connection under the limits.
async fn drive<I, S, B>(
    io: I,
    service: Tracked<S>,
    builder: &auto::Builder<TokioExecutor>,
    limits: &ConnectionLimits,
    mut closing: watch::Receiver<bool>,
) where
    I: hyper::rt::Read + hyper::rt::Write + Unpin + Send + 'static,
    S: PortService<B>,
    B: PortBody,
{
    let activity = service.activity.clone();
    let mut conn = pin!(builder.serve_connection(io, service));
    let check = (limits.header_timeout.min(limits.idle_timeout) / 4)
        .clamp(Duration::from_millis(20), Duration::from_secs(1));
    let mut ticks = tokio::time::interval(check);
    let mut draining = false;
    loop {
        tokio::select! {
            result = conn.as_mut() => {
                if let Err(e) = result {
                    tracing::debug!(error = %e, "connection ended with an error");
                }
                return;
            }
            _ = closing.wait_for(|closing| *closing), if !draining => {
                draining = true;
                conn.as_mut().graceful_shutdown();
            }
            _ = ticks.tick() => match activity.verdict(limits, draining) {
                Verdict::Keep => {}
                Verdict::Close => return,
                Verdict::Drain => {
                    draining = true;
                    conn.as_mut().graceful_shutdown();
                }
            },
        }
    }
}

/// What to do with a connection now.
#[derive(Debug, PartialEq, Eq)]
enum Verdict {
    Keep,
    /// Finish what is in flight, take nothing new.
    Drain,
    /// Drop it: nothing is in flight.
    Close,
}

/// Requests in flight on one connection, and since when it has had none.
#[derive(Debug)]
struct Activity {
    opened: Instant,
    state: Mutex<Counts>,
}

/// What [`Activity`] guards, together so that the two always agree.
#[derive(Debug, Default)]
struct Counts {
    in_flight: usize,
    /// When the last request in flight finished; `None` until a request has been made.
    idle_since: Option<Instant>,
}

impl Activity {
    fn new() -> Self {
        Self {
            opened: Instant::now(),
            state: Mutex::default(),
        }
    }

    fn counts(&self) -> std::sync::MutexGuard<'_, Counts> {
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn began(self: &Arc<Self>) -> InFlight {
        self.counts().in_flight += 1;
        InFlight(self.clone())
    }

    fn verdict(&self, limits: &ConnectionLimits, draining: bool) -> Verdict {
        let counts = self.counts();
        match counts.idle_since {
            _ if counts.in_flight > 0 => Verdict::Keep,
            _ if draining => Verdict::Close,
            None if self.opened.elapsed() >= limits.header_timeout => Verdict::Close,
            Some(since) if since.elapsed() >= limits.idle_timeout => Verdict::Drain,
            _ => Verdict::Keep,
        }
    }
}

/// One request in flight, until its response body is done with (or it failed).
#[derive(Debug)]
struct InFlight(Arc<Activity>);

impl Drop for InFlight {
    fn drop(&mut self) {
        let mut counts = self.0.counts();
        counts.in_flight -= 1;
        if counts.in_flight == 0 {
            counts.idle_since = Some(Instant::now());
        }
    }
}

/// A connection's service: counts its requests in flight and puts each request body under the
/// body timeout.
#[derive(Debug, Clone)]
struct Tracked<S> {
    inner: S,
    activity: Arc<Activity>,
    body_timeout: Duration,
}

impl<S> Tracked<S> {
    fn new(inner: S, body_timeout: Duration) -> Self {
        Self {
            inner,
            activity: Arc::new(Activity::new()),
            body_timeout,
        }
    }
}

impl<S, B> hyper::service::Service<Request<Incoming>> for Tracked<S>
where
    S: tower_service::Service<
            Request<Timed<Incoming>>,
            Response = Response<B>,
            Error = Infallible,
            Future: Send,
        > + Clone
        + Send
        + 'static,
    B: Body + Unpin,
{
    type Response = Response<Counted<B>>;
    type Error = Infallible;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Infallible>> + Send>>;

    fn call(&self, request: Request<Incoming>) -> Self::Future {
        let in_flight = self.activity.began();
        let request = request.map(|body| Timed::new(body, self.body_timeout));
        let mut inner = self.inner.clone();
        Box::pin(async move {
            std::future::poll_fn(|cx| inner.poll_ready(cx)).await?;
            let response = inner.call(request).await?;
            Ok(response.map(|body| Counted {
                body,
                _in_flight: in_flight,
            }))
        })
    }
}

/// A response body that keeps its request counted as in flight until it is dropped.
#[derive(Debug)]
pub(crate) struct Counted<B> {
    body: B,
    _in_flight: InFlight,
}

impl<B: Body + Unpin> Body for Counted<B> {
    type Data = B::Data;
    type Error = B::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<B::Data>, B::Error>>> {
        Pin::new(&mut self.body).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.body.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.body.size_hint()
    }
}

/// A request body that fails once it has taken longer than the body timeout to arrive.
#[derive(Debug)]
pub(crate) struct Timed<B> {
    body: B,
    deadline: Pin<Box<Sleep>>,
    timeout: Duration,
}

impl<B> Timed<B> {
    fn new(body: B, timeout: Duration) -> Self {
        Self {
            body,
            deadline: Box::pin(tokio::time::sleep(timeout)),
            timeout,
        }
    }
}

/// The body of a request did not arrive within the body timeout.
#[derive(Debug, thiserror::Error)]
#[error("the request body did not arrive within {0:?}")]
pub(crate) struct BodyTimeout(Duration);

impl<B> Body for Timed<B>
where
    B: Body + Unpin,
    B::Error: Into<BoxError>,
{
    type Data = B::Data;
    type Error = BoxError;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<B::Data>, BoxError>>> {
        if let Poll::Ready(frame) = Pin::new(&mut self.body).poll_frame(cx) {
            return Poll::Ready(frame.map(|frame| frame.map_err(Into::into)));
        }
        if self.deadline.as_mut().poll(cx).is_ready() {
            let timeout = self.timeout;
            return Poll::Ready(Some(Err(BodyTimeout(timeout).into())));
        }
        Poll::Pending
    }

    fn is_end_stream(&self) -> bool {
        self.body.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.body.size_hint()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> ConnectionLimits {
        ConnectionLimits {
            max_connections: 4,
            header_timeout: Duration::from_millis(50),
            idle_timeout: Duration::from_millis(80),
            body_timeout: Duration::from_secs(1),
            keepalive: Duration::from_secs(1),
        }
    }

    #[test]
    fn a_connection_without_a_request_is_closed_after_the_header_timeout() {
        let activity = Activity::new();
        assert_eq!(activity.verdict(&limits(), false), Verdict::Keep);
        std::thread::sleep(Duration::from_millis(60));
        assert_eq!(activity.verdict(&limits(), false), Verdict::Close);
    }

    #[test]
    fn a_busy_connection_is_kept_and_an_idle_one_drained() {
        let activity = Arc::new(Activity::new());
        let request = activity.began();
        std::thread::sleep(Duration::from_millis(100));
        assert_eq!(activity.verdict(&limits(), false), Verdict::Keep, "busy");
        assert_eq!(
            activity.verdict(&limits(), true),
            Verdict::Keep,
            "in flight while draining"
        );
        drop(request);
        assert_eq!(
            activity.verdict(&limits(), false),
            Verdict::Keep,
            "just idle"
        );
        assert_eq!(
            activity.verdict(&limits(), true),
            Verdict::Close,
            "draining"
        );
        std::thread::sleep(Duration::from_millis(90));
        assert_eq!(activity.verdict(&limits(), false), Verdict::Drain);
    }
}
