//! Who may do what: the same bearer tokens and roles as every gRPC service, checked by
//! flapfarm-rpc's one [`authorize`] function against the dashboard's own method table.
//!
//! | request | needs |
//! | --- | --- |
//! | the page and its scripts (`/`, `/assets/*`) | nothing (they hold no data) |
//! | every `GET /api/*` (reads, live streams) | role `reader` |
//! | `POST /api/bench/*/jobs/*/step` (operator steps) | role `operator` |
//! | `POST /api/bench/*/jobs` (submit a design to the bench) | role `operator` |
//!
//! The browser sends `authorization: Bearer <token>` on every API call, live streams
//! included (they are read with `fetch`, not `EventSource`, so the token never goes into
//! a URL). Without a token store (a loopback dashboard) every caller is `anonymous` with
//! every role. The [`Caller`] goes into the request's extensions, so handlers that act
//! (operator steps, submissions) log and pass on who asked.

use std::sync::Arc;
use std::time::SystemTime;

use axum::extract::{Request, State};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use flapfarm_rpc::security::auth::authorize;
use flapfarm_rpc::security::{Access, AccessTable, Caller, Role, TokenStore};
use http::Method;

use crate::error::Error;

/// The dashboard's logical methods, named like gRPC paths so the shared table and
/// [`authorize`] apply unchanged.
pub const READ: &str = "/flapfarm.dashboard.v1.Dashboard/Read";
/// Operator steps on a bench job.
pub const OPERATOR_STEP: &str = "/flapfarm.dashboard.v1.Dashboard/OperatorStep";
/// Submitting a design to a bench-agent: it asks a person to build a wing, so it is
/// the operator's, like the steps that follow.
pub const SUBMIT_TO_BENCH: &str = "/flapfarm.dashboard.v1.Dashboard/SubmitToBench";

/// The method → role table of the dashboard.
pub static DASHBOARD_ACCESS: AccessTable = AccessTable(&[
    (READ, Access::Role(Role::Reader)),
    (OPERATOR_STEP, Access::Role(Role::Operator)),
    (SUBMIT_TO_BENCH, Access::Role(Role::Operator)),
]);

/// Which logical method an HTTP request is; `None` for the open page and assets.
pub fn method_of(method: &Method, path: &str) -> Option<&'static str> {
    if !path.starts_with("/api/") {
        return None;
    }
    if method == Method::POST && path.starts_with("/api/bench/") {
        return Some(if path.ends_with("/step") {
            OPERATOR_STEP
        } else {
            SUBMIT_TO_BENCH
        });
    }
    Some(READ)
}

/// The tower middleware: refuse with 401/403 and a JSON sentence, or pass the request
/// on with its [`Caller`].
pub async fn check(
    State(tokens): State<Option<Arc<TokenStore>>>,
    mut req: Request,
    next: Next,
) -> Response {
    let Some(method) = method_of(req.method(), req.uri().path()) else {
        return next.run(req).await;
    };
    let header = req
        .headers()
        .get(http::header::AUTHORIZATION)
        .map(|v| v.as_bytes());
    match authorize(
        tokens.as_deref(),
        &DASHBOARD_ACCESS,
        method,
        header,
        SystemTime::now(),
    ) {
        Ok(caller) => {
            req.extensions_mut().insert(caller);
            next.run(req).await
        }
        Err(status) => refusal(&status).into_response(),
    }
}

fn refusal(status: &tonic::Status) -> Error {
    let message = status.message().replace(READ, "reading the dashboard");
    let message = message.replace(OPERATOR_STEP, "an operator step");
    let message = message.replace(SUBMIT_TO_BENCH, "a submission to the bench");
    match status.code() {
        tonic::Code::PermissionDenied => Error::Forbidden(message),
        _ => Error::Unauthenticated(message),
    }
}

/// The caller of a request (set by [`check`]).
pub fn caller_of(extensions: &http::Extensions) -> Caller {
    extensions
        .get::<Caller>()
        .cloned()
        .unwrap_or_else(Caller::anonymous)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pages_are_open_reads_need_reader_and_steps_need_operator() {
        assert_eq!(method_of(&Method::GET, "/"), None);
        assert_eq!(method_of(&Method::GET, "/assets/app.js"), None);
        assert_eq!(method_of(&Method::GET, "/api/campaigns"), Some(READ));
        assert_eq!(method_of(&Method::GET, "/api/bench"), Some(READ));
        assert_eq!(
            method_of(&Method::POST, "/api/bench/0/jobs/3/step"),
            Some(OPERATOR_STEP)
        );
        assert_eq!(
            method_of(&Method::POST, "/api/bench/0/jobs"),
            Some(SUBMIT_TO_BENCH)
        );
        for m in [OPERATOR_STEP, SUBMIT_TO_BENCH] {
            assert_eq!(
                DASHBOARD_ACCESS.lookup(m),
                Some(Access::Role(Role::Operator))
            );
        }
    }

    #[test]
    fn refusals_name_the_dashboard_action_not_the_internal_path() {
        let e = refusal(&tonic::Status::permission_denied(format!(
            "token \"r\" may not call {OPERATOR_STEP}: it needs role operator"
        )));
        assert!(matches!(e, Error::Forbidden(_)));
        assert!(e.to_string().contains("an operator step"), "{e}");
        let e = refusal(&tonic::Status::permission_denied(format!(
            "token \"r\" may not call {SUBMIT_TO_BENCH}: it needs role operator"
        )));
        assert!(e.to_string().contains("a submission to the bench"), "{e}");
    }
}
