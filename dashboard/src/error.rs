//! The dashboard's one error type and the one place it becomes an HTTP answer: a status
//! code and a JSON body `{"error": "<one sentence>"}` the page shows as it is.

use axum::Json;
use axum::response::{IntoResponse, Response};
use http::StatusCode;

/// What can go wrong answering a dashboard request.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A request parameter is malformed or out of range.
    #[error("{field}: {reason}")]
    BadRequest {
        /// The parameter.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The thing asked for does not exist.
    #[error("{0} not found")]
    NotFound(String),
    /// No or an invalid token.
    #[error("{0}")]
    Unauthenticated(String),
    /// A valid token without the role the request needs.
    #[error("{0}")]
    Forbidden(String),
    /// A bench-agent refused or could not be reached.
    #[error("bench-agent {agent}: {message}")]
    Agent {
        /// The agent's address.
        agent: String,
        /// The agent's answer (its gRPC status message) or why it could not be reached.
        message: String,
        /// The HTTP status that best matches the agent's answer.
        status: StatusCode,
    },
    /// The store failed.
    #[error(transparent)]
    Store(#[from] store::Error),
    /// The analysis failed.
    #[error(transparent)]
    Analysis(#[from] analysis::Error),
    /// The simulator failed (a design's time series).
    #[error("simulating the design: {0}")]
    Simulation(String),
    /// Serving failed (binding, TLS).
    #[error("{0}")]
    Serve(String),
}

/// The dashboard's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// A malformed parameter.
    pub fn bad(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::BadRequest {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// The HTTP status of this error.
    pub fn status(&self) -> StatusCode {
        match self {
            Error::BadRequest { .. } => StatusCode::BAD_REQUEST,
            Error::NotFound(_) => StatusCode::NOT_FOUND,
            Error::Unauthenticated(_) => StatusCode::UNAUTHORIZED,
            Error::Forbidden(_) => StatusCode::FORBIDDEN,
            Error::Agent { status, .. } => *status,
            Error::Store(store::Error::NotFound { .. }) => StatusCode::NOT_FOUND,
            Error::Store(store::Error::Invalid { .. }) => StatusCode::BAD_REQUEST,
            Error::Store(_) | Error::Analysis(_) | Error::Simulation(_) | Error::Serve(_) => {
                StatusCode::INTERNAL_SERVER_ERROR
            }
        }
    }

    /// The answer for a bench-agent's gRPC status.
    pub fn agent(agent: &str, s: &tonic::Status) -> Self {
        let status = match s.code() {
            tonic::Code::InvalidArgument => StatusCode::BAD_REQUEST,
            tonic::Code::NotFound => StatusCode::NOT_FOUND,
            tonic::Code::FailedPrecondition => StatusCode::CONFLICT,
            tonic::Code::Unauthenticated | tonic::Code::PermissionDenied => {
                // The dashboard's own credentials at the agent: a configuration problem
                // of the server, not of the browser's caller.
                StatusCode::BAD_GATEWAY
            }
            _ => StatusCode::BAD_GATEWAY,
        };
        Error::Agent {
            agent: agent.to_string(),
            message: s.message().to_string(),
            status,
        }
    }
}

impl IntoResponse for Error {
    fn into_response(self) -> Response {
        let status = self.status();
        if status.is_server_error() {
            tracing::warn!(error = %self, "dashboard request failed");
        }
        (
            status,
            Json(serde_json::json!({ "error": self.to_string() })),
        )
            .into_response()
    }
}
