//! The crate's one error type.

use thiserror::Error;

/// Result with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What the engine refuses: a bad setting, or a result it cannot accept.
#[derive(Debug, Error)]
pub enum Error {
    /// A setting, problem or input is invalid; the message names the field.
    #[error("invalid {field}: {reason}")]
    Invalid {
        /// Which field or argument.
        field: String,
        /// Why, with the allowed range.
        reason: String,
    },
    /// A result was told for a generation other than the one in evaluation.
    #[error("result for generation {got}, but generation {expected} is in evaluation")]
    WrongGeneration {
        /// The generation of the key told.
        got: u64,
        /// The generation in evaluation.
        expected: u64,
    },
    /// A result was told for an index outside the generation.
    #[error("no design ({generation}, {index}) in this generation")]
    UnknownKey {
        /// Generation of the key.
        generation: u64,
        /// Index of the key.
        index: u32,
    },
    /// A result was told twice for the same key; the first one stands.
    #[error("result for ({generation}, {index}) was already told")]
    DuplicateResult {
        /// Generation of the key.
        generation: u64,
        /// Index of the key.
        index: u32,
    },
    /// A result was told after the last generation completed.
    #[error("the run is finished: every generation is complete")]
    RunFinished,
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
