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
    /// An error from the wing crate (validation, simulation).
    #[error(transparent)]
    Wing(#[from] wing::Error),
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
