//! # flapfarm-rpc — the transport every flapfarm process shares
//!
//! The coordinator, the worker and the bench-agent never import one another: they talk
//! over gRPC, and what each needs at that boundary lives here, written once so every
//! process behaves (and fails) the same way.
//!
//! | module | what it is for |
//! | --- | --- |
//! | [`security`] | TLS, bearer tokens per role, the server auth layer, the client token attach |
//! | [`server`] | the gRPC server builder: health, reflection, message limits, TCP_NODELAY, graceful shutdown |
//! | [`connections`] | idle connections closed, HTTP/2 keepalive |
//! | [`backoff`] | exponential backoff with jitter, for clients that redial |
//! | [`shutdown`] | a future that resolves on SIGTERM or SIGINT (and says which) |
//! | [`ready`] | the one-line "listening on ADDR" announcement a parent process reads |
//! | [`telemetry`] | logging, the Prometheus endpoint, systemd notifications |

pub mod backoff;
pub mod connections;
mod error;
pub mod ready;
pub mod security;
pub mod server;
pub mod shutdown;
pub mod telemetry;

/// Largest gRPC message any flapfarm server or client sends or accepts by default,
/// bytes: a lease of a few thousand wing jobs, a report of as many results, or a build
/// sheet's SVG are well under it. Servers let an operator raise it
/// (`limits.max_message_mib`).
pub const DEFAULT_MAX_MESSAGE_BYTES: usize = 16 * 1024 * 1024;

pub use backoff::Backoff;
pub use error::Error;
#[cfg(unix)]
pub use shutdown::stop_signals;
pub use shutdown::{StopSignal, stop_signal, terminated};
