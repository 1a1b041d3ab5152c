//! The coordinator's one error type. Conversions to gRPC statuses and CLI exit codes
//! happen at the boundary, from this type only.

use thiserror::Error;

/// Result with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in the coordinator.
#[derive(Debug, Error)]
pub enum Error {
    /// A request, config or argument is invalid; the message names the field.
    #[error("invalid {field}: {reason}")]
    Invalid {
        /// Which field or argument.
        field: String,
        /// Why, with the allowed range.
        reason: String,
    },
    /// The engine refused a setting or a result.
    #[error(transparent)]
    Nsga(#[from] nsga::Error),
    /// A campaign config or task that cannot be evaluated.
    #[error(transparent)]
    Eval(#[from] eval::Error),
    /// The store failed; its error says how (and picks the gRPC code).
    #[error(transparent)]
    Store(#[from] store::Error),
    /// An error from the wing crate (validation, simulation).
    #[error(transparent)]
    Wing(#[from] wing::Error),
    /// The request is well-formed but the system is not in a state to serve it (e.g. a
    /// worker whose simulator version cannot run the campaign).
    #[error("{reason}")]
    Precondition {
        /// Why, with what would make it work.
        reason: String,
    },
    /// A fault inside flapfarm itself (a task that died, a channel closed early, a
    /// server that stopped): not the caller's doing, and worth a bug report.
    #[error("internal error: {reason}")]
    Internal {
        /// What failed.
        reason: String,
    },
    /// A worker caught reporting a result that an independent recomputation did not
    /// reproduce: refused for good.
    #[error(
        "worker {worker} is quarantined: a result it reported differed from an independent \
         recomputation (see the worker.quarantined event)"
    )]
    Quarantined {
        /// The worker's id.
        worker: store::WorkerId,
    },
    /// A row the caller named does not exist.
    #[error("{what} not found")]
    NotFound {
        /// What was looked for, e.g. `campaign 7`.
        what: String,
    },
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Invalid {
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
}

impl From<Error> for tonic::Status {
    /// The one place errors become gRPC statuses: the message is the error's sentence.
    fn from(e: Error) -> Self {
        use tonic::Code;
        let code = match e {
            Error::Store(e) => return e.into(),
            Error::Eval(e) => return e.into(),
            Error::Invalid { .. }
            | Error::Wing(_)
            | Error::Nsga(nsga::Error::Invalid { .. })
            | Error::Nsga(nsga::Error::WrongGeneration { .. })
            | Error::Nsga(nsga::Error::UnknownKey { .. }) => Code::InvalidArgument,
            Error::Nsga(nsga::Error::DuplicateResult { .. }) => Code::AlreadyExists,
            Error::Nsga(nsga::Error::RunFinished) | Error::Precondition { .. } => {
                Code::FailedPrecondition
            }
            Error::NotFound { .. } => Code::NotFound,
            Error::Quarantined { .. } => Code::PermissionDenied,
            Error::Internal { .. } => Code::Internal,
        };
        tonic::Status::new(code, e.to_string())
    }
}
