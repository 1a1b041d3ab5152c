//! Connections that cannot be kept for nothing: a server closes a connection that has
//! had no call in flight for [`ConnectionSettings::idle_timeout`], and pings its peers
//! (HTTP/2 keepalive) so a dead one is dropped after
//! [`ConnectionSettings::keepalive_timeout`].
//!
//! tonic (and hyper under it) offer the keepalive but no idle timeout for HTTP/2, so the
//! idle timeout is two small pieces that share one [`Activity`] per TCP connection:
//! [`IdleIo`], the accepted socket, which ends the connection (end of input, as if the
//! peer had closed it) once it has been idle that long; and [`ActivityLayer`], over every
//! route, which counts the calls in flight on the connection a request came in on (a
//! streaming call counts until its response body ends). A connection serving a
//! long-poll `Lease` or an open `WatchCampaign` is never idle; one that holds no call —
//! a client that opened it and stopped, a peer that never finished its handshake — is
//! closed.

use std::collections::HashMap;
use std::future::Future;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, LazyLock, Mutex, PoisonError};
use std::task::{Context, Poll, Waker};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::TcpStream;
use tokio::time::{Instant, Sleep};
use tonic::transport::server::{Connected, TcpConnectInfo};
use tower_layer::Layer;
use tower_service::Service;

/// How a server treats its connections.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnectionSettings {
    /// Close a connection with no call in flight for this long (`None`: never).
    pub idle_timeout: Option<Duration>,
    /// Send an HTTP/2 PING this often on every connection (`None`: never).
    pub keepalive_interval: Option<Duration>,
    /// Drop a connection whose peer has not answered a PING within this long.
    pub keepalive_timeout: Duration,
}

impl Default for ConnectionSettings {
    /// Idle connections closed after 5 minutes; a PING every 30 s, answered within 20 s.
    fn default() -> Self {
        ConnectionSettings {
            idle_timeout: Some(Duration::from_secs(300)),
            keepalive_interval: Some(Duration::from_secs(30)),
            keepalive_timeout: Duration::from_secs(20),
        }
    }
}

/// One TCP connection's calls in flight and since when it has had none.
#[derive(Debug)]
struct Activity {
    in_flight: AtomicUsize,
    idle_since: Mutex<Instant>,
    /// The connection's task, woken when its last call ends so its idle clock starts.
    waker: Mutex<Option<Waker>>,
}

impl Activity {
    fn new() -> Activity {
        Activity {
            in_flight: AtomicUsize::new(0),
            idle_since: Mutex::new(Instant::now()),
            waker: Mutex::new(None),
        }
    }

    fn begin(self: &Arc<Self>) -> CallGuard {
        self.in_flight.fetch_add(1, Ordering::SeqCst);
        CallGuard(self.clone())
    }

    /// When the connection becomes idle enough to close, if it has no call in flight.
    fn idle_deadline(&self, timeout: Duration) -> Option<Instant> {
        if self.in_flight.load(Ordering::SeqCst) > 0 {
            return None;
        }
        Some(
            *self
                .idle_since
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                + timeout,
        )
    }
}

/// A call in flight on a connection; its end (drop) may start the idle clock.
#[derive(Debug)]
pub struct CallGuard(Arc<Activity>);

impl Drop for CallGuard {
    fn drop(&mut self) {
        if self.0.in_flight.fetch_sub(1, Ordering::SeqCst) == 1 {
            *self
                .0
                .idle_since
                .lock()
                .unwrap_or_else(PoisonError::into_inner) = Instant::now();
            if let Some(w) = self
                .0
                .waker
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .take()
            {
                w.wake();
            }
        }
    }
}

/// A connection's identity: its (local, remote) addresses.
type ConnectionKey = (SocketAddr, SocketAddr);

/// The activity of every open connection of this process's servers, for the layer to
/// find the connection a request came in on.
static CONNECTIONS: LazyLock<Mutex<HashMap<ConnectionKey, Arc<Activity>>>> =
    LazyLock::new(Mutex::default);

fn connections() -> std::sync::MutexGuard<'static, HashMap<ConnectionKey, Arc<Activity>>> {
    CONNECTIONS.lock().unwrap_or_else(PoisonError::into_inner)
}

/// An accepted socket that ends (end of input) once its connection has had no call in
/// flight for the idle timeout.
#[derive(Debug)]
pub struct IdleIo {
    inner: TcpStream,
    key: Option<ConnectionKey>,
    activity: Arc<Activity>,
    timeout: Option<Duration>,
    sleep: Pin<Box<Sleep>>,
}

impl IdleIo {
    /// Wrap an accepted socket; `timeout: None` never closes it for idleness.
    pub fn new(inner: TcpStream, timeout: Option<Duration>) -> IdleIo {
        let key = inner.local_addr().ok().zip(inner.peer_addr().ok());
        let activity = Arc::new(Activity::new());
        if let Some(k) = key {
            connections().insert(k, activity.clone());
        }
        IdleIo {
            inner,
            key,
            activity,
            timeout,
            sleep: Box::pin(tokio::time::sleep(Duration::ZERO)),
        }
    }

    /// Whether the connection has been idle too long; arms the timer (and registers the
    /// task to be woken when the last call ends) otherwise.
    fn expired(&mut self, cx: &mut Context<'_>) -> bool {
        let Some(timeout) = self.timeout else {
            return false;
        };
        *self
            .activity
            .waker
            .lock()
            .unwrap_or_else(PoisonError::into_inner) = Some(cx.waker().clone());
        let Some(deadline) = self.activity.idle_deadline(timeout) else {
            return false;
        };
        if Instant::now() >= deadline {
            return true;
        }
        self.sleep.as_mut().reset(deadline);
        // Pending registers the timer; a timer already due means the deadline passed.
        self.sleep.as_mut().poll(cx).is_ready() && Instant::now() >= deadline
    }
}

impl Drop for IdleIo {
    fn drop(&mut self) {
        if let Some(k) = self.key {
            connections().remove(&k);
        }
    }
}

impl Connected for IdleIo {
    type ConnectInfo = TcpConnectInfo;

    fn connect_info(&self) -> TcpConnectInfo {
        self.inner.connect_info()
    }
}

impl AsyncRead for IdleIo {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        match Pin::new(&mut self.inner).poll_read(cx, buf) {
            Poll::Pending if self.expired(cx) => {
                tracing::debug!(peer = ?self.key.map(|k| k.1), "closing an idle connection");
                // End of input: the server closes the connection as if the peer had.
                Poll::Ready(Ok(()))
            }
            other => other,
        }
    }
}

impl AsyncWrite for IdleIo {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }
}

/// The layer that counts each connection's calls in flight (see the module doc).
#[derive(Debug, Clone, Copy, Default)]
pub struct ActivityLayer;

impl<S> Layer<S> for ActivityLayer {
    type Service = ActivityService<S>;

    fn layer(&self, inner: S) -> ActivityService<S> {
        ActivityService { inner }
    }
}

/// The service [`ActivityLayer`] wraps around a server's routes.
#[derive(Debug, Clone)]
pub struct ActivityService<S> {
    inner: S,
}

/// The connection (local, remote) a request came in on, plain or TLS.
fn connection_of<B>(req: &http::Request<B>) -> Option<ConnectionKey> {
    let ext = req.extensions();
    let info = ext.get::<TcpConnectInfo>().or_else(|| {
        ext.get::<tonic::transport::server::TlsConnectInfo<TcpConnectInfo>>()
            .map(|t| t.get_ref())
    })?;
    info.local_addr().zip(info.remote_addr())
}

impl<S, ReqBody, ResBody> Service<http::Request<ReqBody>> for ActivityService<S>
where
    S: Service<http::Request<ReqBody>, Response = http::Response<ResBody>>,
    S::Future: Send + 'static,
{
    type Response = http::Response<ActiveBody<ResBody>>;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<ReqBody>) -> Self::Future {
        let guard = connection_of(&req)
            .and_then(|k| connections().get(&k).cloned())
            .map(|a| a.begin());
        let fut = self.inner.call(req);
        Box::pin(async move {
            let response = fut.await?;
            Ok(response.map(|inner| ActiveBody {
                inner,
                _guard: guard,
            }))
        })
    }
}

/// A response body that keeps its call counted as in flight until it is dropped.
#[derive(Debug)]
pub struct ActiveBody<B> {
    inner: B,
    _guard: Option<CallGuard>,
}

/// An empty body (what a refusing layer answers with).
impl<B: Default> Default for ActiveBody<B> {
    fn default() -> Self {
        ActiveBody {
            inner: B::default(),
            _guard: None,
        }
    }
}

impl<B> http_body::Body for ActiveBody<B>
where
    B: http_body::Body + Unpin,
{
    type Data = B::Data;
    type Error = B::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<http_body::Frame<Self::Data>, Self::Error>>> {
        Pin::new(&mut self.inner).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.inner.size_hint()
    }
}

/// A listener's accepted sockets as [`IdleIo`]s with TCP_NODELAY.
pub(crate) struct IdleIncoming {
    inner: tonic::transport::server::TcpIncoming,
    timeout: Option<Duration>,
}

impl IdleIncoming {
    pub(crate) fn new(listener: tokio::net::TcpListener, timeout: Option<Duration>) -> Self {
        // TCP_NODELAY: a lease or a report is one small write; with Nagle's algorithm and
        // the peer's delayed ACK every exchange would stall by ~40 ms.
        IdleIncoming {
            inner: tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true)),
            timeout,
        }
    }
}

impl tokio_stream::Stream for IdleIncoming {
    type Item = std::io::Result<IdleIo>;

    fn poll_next(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Self::Item>> {
        let timeout = self.timeout;
        Pin::new(&mut self.inner)
            .poll_next(cx)
            .map(|next| next.map(|accepted| accepted.map(|s| IdleIo::new(s, timeout))))
    }
}
