//! The crate's one error type.

use std::net::SocketAddr;
use std::path::PathBuf;

use thiserror::Error;

/// What can go wrong loading security settings or running a server; every message
/// names the file or setting at fault.
#[derive(Debug, Error)]
pub enum Error {
    /// A file named in the config cannot be read.
    #[error("cannot read {what} {path}: {source}")]
    Read {
        /// What the file is (e.g. "the TLS certificate").
        what: &'static str,
        /// The path.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A setting or file is present but wrong.
    #[error("invalid {field}: {reason}")]
    Invalid {
        /// The setting or file.
        field: String,
        /// Why, and what is expected.
        reason: String,
    },
    /// A non-loopback server without TLS and tokens, and no `insecure = true`.
    #[error(
        "refusing to serve on {addr} without {missing}: this address is reachable from other \
         machines. Configure tls_cert/tls_key and tokens_file, or set insecure = true in the \
         [security] section to accept the risk"
    )]
    Insecure {
        /// The address asked for.
        addr: SocketAddr,
        /// What is missing ("TLS", "tokens" or both).
        missing: String,
    },
    /// tonic refused the TLS settings (a bad certificate or key).
    #[error("the TLS settings were refused: {0}")]
    Transport(#[from] tonic::transport::Error),
    /// The reflection service could not be built from the descriptor sets.
    #[error("building the reflection service failed: {0}")]
    Reflection(String),
    /// The server stopped with a transport error (not a requested shutdown).
    #[error("the gRPC server stopped: {0}")]
    Serve(String),
}

impl From<Error> for tonic::Status {
    fn from(e: Error) -> Self {
        let code = match &e {
            Error::Read { .. } | Error::Invalid { .. } | Error::Insecure { .. } => {
                tonic::Code::FailedPrecondition
            }
            _ => tonic::Code::Internal,
        };
        tonic::Status::new(code, e.to_string())
    }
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
