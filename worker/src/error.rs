//! The worker crate's one error type. The binary maps it to an exit code (2 for bad
//! arguments, 1 for everything else). A design that fails to evaluate is not an error
//! here: it is a `failure` result.

use thiserror::Error;

/// Result with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in the worker.
#[derive(Debug, Error)]
pub enum Error {
    /// A task, option or argument is invalid; the message names the field.
    #[error("invalid {field}: {reason}")]
    Invalid {
        /// Which field or argument.
        field: String,
        /// Why, with what is allowed.
        reason: String,
    },
    /// The coordinator refused this worker (`FAILED_PRECONDITION`): its protocol or
    /// simulator version cannot run what the coordinator holds.
    #[error("the coordinator refused this worker at {call}: {message}")]
    Refused {
        /// The rpc that was refused.
        call: &'static str,
        /// The coordinator's message.
        message: String,
    },
    /// The coordinator leased a job of another simulator version (a coordinator bug):
    /// the worker did not run it and left.
    #[error("job sim_version {job:?} differs from this worker's {worker:?}; not run")]
    SimVersionMismatch {
        /// What the job asked for.
        job: String,
        /// What this worker would have produced.
        worker: String,
    },
    /// The evaluation threads could not be started.
    #[error("cannot start evaluation thread: {0}")]
    Thread(#[source] std::io::Error),
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Invalid {
            field: field.into(),
            reason: reason.into(),
        }
    }
}
