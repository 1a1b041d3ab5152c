//! The crate's one error type.

use thiserror::Error;

/// Result with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// A config, task or option that cannot be evaluated. A design that fails to simulate
/// is not an error: it is an [`crate::Outcome::Failed`].
#[derive(Debug, Error)]
pub enum Error {
    /// A config field, task field or option is invalid; the message names it.
    #[error("invalid {field}: {reason}")]
    Invalid {
        /// Which field.
        field: String,
        /// Why, with what is allowed.
        reason: String,
    },
    /// The wing crate refused a value (validation of a wing, an engine name, options).
    #[error(transparent)]
    Wing(#[from] wing::Error),
    /// The engine refused a setting (NSGA-II config, a test problem's name or input).
    #[error(transparent)]
    Nsga(#[from] nsga::Error),
    /// A wire wing could not become a domain wing.
    #[error("bad wing: {0}")]
    Convert(#[from] flapfarm_proto::ConvertError),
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

impl From<Error> for tonic::Status {
    fn from(e: Error) -> Self {
        tonic::Status::invalid_argument(e.to_string())
    }
}
