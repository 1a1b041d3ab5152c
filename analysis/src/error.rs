//! The crate's one error type.

use thiserror::Error;

/// Result with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What the analysis refuses or fails at.
#[derive(Debug, Error)]
pub enum Error {
    /// An input (a transfer, a setting, a file's content) is invalid; the message names
    /// the field.
    #[error("invalid {field}: {reason}")]
    Invalid {
        /// Which field or input.
        field: String,
        /// Why, with what is allowed.
        reason: String,
    },
    /// The data cannot support what was asked (e.g. too few transfers for a fit).
    #[error("{reason}")]
    Precondition {
        /// Why, with what would make it work.
        reason: String,
    },
    /// Something the caller named does not exist.
    #[error("{what} not found")]
    NotFound {
        /// What was looked for, e.g. `campaign 7`.
        what: String,
    },
    /// A stored campaign's config cannot be read back.
    #[error(transparent)]
    Eval(#[from] eval::Error),
    /// The store failed.
    #[error(transparent)]
    Store(#[from] store::Error),
    /// The wing crate refused a value.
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
