//! The one error type of the `bench-agent` crate. Every variant is a sentence an operator
//! (or a gRPC client, through the agent's status mapping) can act on.
//!
//! Rig-side variants come first: a job refused by the rig's limits ([`Error::Limit`]), the
//! run-time safety aborts ([`Error::SensorLost`], [`Error::SensorSaturated`],
//! [`Error::SensorGarbage`], [`Error::ForceLimit`], [`Error::Aborted`]) — after each of
//! those the actuator has already been stopped — then signal-processing, archive,
//! protocol and I/O failures, then the service side: malformed requests
//! ([`Error::Invalid`]), refusals by a job's state ([`Error::State`]), unknown jobs,
//! an unreachable coordinator, the agent's own state file, and the agent's own faults
//! ([`Error::Internal`]: a task that died, a server that stopped, stored data that does
//! not decode).

use thiserror::Error;

/// Result with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in the bench-agent.
#[derive(Debug, Error)]
pub enum Error {
    /// A configuration field (rig config, reduce config, limits) is outside its range.
    #[error("invalid {field}: {reason}")]
    Config {
        /// Dotted path of the offending field, e.g. `rig.sample_rate_hz`.
        field: String,
        /// Why it is invalid, with the allowed range.
        reason: String,
    },
    /// A job asks for more than the rig allows; it is refused before anything moves.
    #[error("refused by the rig's limit {limit}: {reason}")]
    Limit {
        /// The [`crate::rig::RigLimits`] field that refused it, e.g. `max_amplitude_rad`.
        limit: &'static str,
        /// What was asked and what the limit is, with units.
        reason: String,
    },
    /// The wing or stroke itself is invalid (the wing crate's validation).
    #[error("invalid wing or stroke: {0}")]
    Wing(#[from] wing::Error),
    /// The run was aborted on request (operator ABORT, job cancelled); actuator stopped.
    #[error("measurement aborted on request; actuator stopped")]
    Aborted,
    /// The force sensor stopped streaming; actuator stopped.
    #[error(
        "force sensor lost: no valid sample for {silent_s:.3} s (timeout {timeout_s:.3} s) at t = {at_s:.3} s; actuator stopped"
    )]
    SensorLost {
        /// How long the stream had been silent, s.
        silent_s: f64,
        /// The configured timeout, s.
        timeout_s: f64,
        /// Rig time at which the loss was declared, s since the start of the run.
        at_s: f64,
    },
    /// The force sensor reported saturation (or a channel reached its range); stopped.
    #[error(
        "force sensor saturated on {channel} ({value:.4} at t = {at_s:.3} s, range ±{range:.4}); actuator stopped"
    )]
    SensorSaturated {
        /// Channel name: `Fx`..`Tz`, or `status` when the sensor's status word said so.
        channel: String,
        /// The offending reading (N or N·m).
        value: f64,
        /// The channel's calibrated range (N or N·m).
        range: f64,
        /// Rig time, s since the start of the run.
        at_s: f64,
    },
    /// The force sensor sent too many unusable samples (NaN, malformed packets); stopped.
    #[error("force sensor sends garbage: {detail} ({count} bad samples); actuator stopped")]
    SensorGarbage {
        /// What was wrong with the last bad sample.
        detail: String,
        /// Bad samples counted in this run.
        count: u64,
    },
    /// A force beyond the rig's `max_force_n`; actuator stopped.
    #[error(
        "force limit: |{channel}| = {force_n:.4} N exceeds max_force_n = {max_n:.4} N at t = {at_s:.3} s; actuator stopped"
    )]
    ForceLimit {
        /// Channel name `Fx`, `Fy` or `Fz`.
        channel: String,
        /// The reading, N.
        force_n: f64,
        /// The limit, N.
        max_n: f64,
        /// Rig time, s since the start of the run.
        at_s: f64,
    },
    /// The rig controller (actuator firmware) reported a fault or broke the protocol.
    #[error("rig controller: {0}")]
    Controller(String),
    /// The rig controller's link is silent or closed.
    #[error("rig controller not responding: {0}")]
    ControllerTimeout(String),
    /// A recording cannot be reduced to a measurement (too short, NaN, no cycles, ...).
    #[error("signal processing: {0}")]
    Signal(String),
    /// A calibration file (ATI `.cal`) is unreadable or malformed.
    #[error("calibration {path}: {reason}")]
    Calibration {
        /// The file.
        path: String,
        /// What is wrong with it.
        reason: String,
    },
    /// An archive file is malformed or fails its checksum.
    #[error("archive {path}: {reason}")]
    Archive {
        /// The file.
        path: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A request field (gRPC or CLI) is malformed; the message names the field.
    #[error("invalid {field}: {reason}")]
    Invalid {
        /// The field, e.g. `stroke.frequency_hz` or `client_key`.
        field: String,
        /// Why, with the allowed range.
        reason: String,
    },
    /// The request is well-formed but the job's state (or the agent's) refuses it.
    #[error("{reason}")]
    State {
        /// What is in the way, and what would make it work.
        reason: String,
    },
    /// A job, or a design in the coordinator's store, does not exist.
    #[error("{what} not found")]
    NotFound {
        /// What was looked for, e.g. `job 7`.
        what: String,
    },
    /// Something the request needs (the coordinator) is not configured or not reachable.
    #[error("{reason}")]
    Unavailable {
        /// What is missing and how to provide it.
        reason: String,
    },
    /// A gRPC call to another process (the coordinator, an agent) failed.
    #[error("{what}: {} ({:?})", .status.message(), .status.code())]
    Rpc {
        /// What was being done, with the address.
        what: String,
        /// The status the peer (or the transport) returned (boxed: it is large).
        status: Box<tonic::Status>,
    },
    /// The agent's state file cannot be opened (path, permissions, not SQLite).
    #[error("cannot open the agent's state db {path}: {cause}")]
    StateDb {
        /// The file.
        path: String,
        /// What the driver said.
        cause: sqlx::Error,
    },
    /// Applying the state file's embedded migrations failed (e.g. a newer agent wrote it).
    #[error("migrating the agent's state db failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// A statement on the agent's own state file failed.
    #[error("state database error while {op}: {cause}")]
    Database {
        /// What the job database was doing.
        op: &'static str,
        /// What the driver said.
        cause: sqlx::Error,
    },
    /// A fault of the agent itself, not of the request: a task that panicked, a server
    /// that stopped, stored data that no longer decodes, two parts of the agent that
    /// disagree. Nothing the caller can change; the sentence is for the log.
    #[error("internal error: {reason}")]
    Internal {
        /// What failed, and where.
        reason: String,
    },
    /// An I/O operation failed.
    #[error("{context}: {source}")]
    Io {
        /// What was being done, with the path or address.
        context: String,
        /// The underlying error.
        source: std::io::Error,
    },
}

impl Error {
    /// Shorthand for [`Error::Config`].
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Config {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// Shorthand for [`Error::Internal`].
    pub fn internal(reason: impl Into<String>) -> Self {
        Error::Internal {
            reason: reason.into(),
        }
    }

    /// Shorthand for [`Error::Io`].
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        Error::Io {
            context: context.into(),
            source,
        }
    }

    /// True for the run-time safety aborts after which the actuator was stopped because
    /// of the sensor or the force (not the operator): the job failed on the rig.
    pub fn is_safety_abort(&self) -> bool {
        matches!(
            self,
            Error::SensorLost { .. }
                | Error::SensorSaturated { .. }
                | Error::SensorGarbage { .. }
                | Error::ForceLimit { .. }
        )
    }
}
