//! The crate's one error type.

/// What can go wrong fitting or using a surrogate.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum Error {
    /// An input is out of its domain; names the field.
    #[error("{field}: {message}")]
    Invalid {
        /// The offending field.
        field: String,
        /// Why, in one sentence.
        message: String,
    },
    /// The kernel matrix could not be factorised at any jitter tried.
    #[error("the surrogate's kernel matrix is not positive definite ({0} observations)")]
    NotPositiveDefinite(usize),
}

impl Error {
    /// An [`Error::Invalid`] naming `field`.
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Error {
        Error::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// The crate's result.
pub type Result<T> = std::result::Result<T, Error>;
