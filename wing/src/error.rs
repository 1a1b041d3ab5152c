//! The one error type of the `wing` crate. Every variant is a sentence a user can act on.

use thiserror::Error;

/// Result with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in the wing crate.
#[derive(Debug, Error)]
pub enum Error {
    /// A wing, genotype, stroke or option has a field outside its allowed range.
    #[error("invalid {field}: {reason}")]
    Invalid {
        /// Dotted path of the offending field, e.g. `blades[2].chord_m`.
        field: String,
        /// Why it is invalid, with the allowed range.
        reason: String,
    },
    /// A simulation diverged (non-finite state); the parameters are unstable for this engine.
    #[error("simulation unstable: {0}")]
    Unstable(String),
    /// JSON could not be parsed into the expected type.
    #[error("malformed JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file concerned.
        path: String,
        /// The underlying I/O error.
        source: std::io::Error,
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
}
