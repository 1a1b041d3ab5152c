//! The one authorisation layer of a server: a tower layer over every service that
//! reads the gRPC method path, looks it up in the server's [`AccessTable`], checks the
//! `authorization: Bearer <token>` header against the [`TokenStore`], and puts the
//! [`Caller`] into the request's extensions for the handlers (tonic hands HTTP
//! extensions on to `tonic::Request::extensions`).
//!
//! | case | status |
//! | --- | --- |
//! | open method (health, reflection) | passes, caller `anonymous` |
//! | no `authorization` header | UNAUTHENTICATED |
//! | not `Bearer <token>`, unknown token | UNAUTHENTICATED |
//! | expired token | UNAUTHENTICATED, naming the token and its expiry |
//! | token without the method's role | PERMISSION_DENIED, naming the role needed |
//! | method not in the table | PERMISSION_DENIED |
//!
//! A server without a token store lets every call through as `anonymous`.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::SystemTime;

use tonic::Status;
use tower_layer::Layer;
use tower_service::Service;

use super::roles::{Access, AccessTable, Caller};
use super::tokens::{TokenRejection, TokenStore};

/// The layer: one per server, given to `Server::builder().layer(..)`.
#[derive(Clone)]
pub struct AuthLayer {
    tokens: Option<Arc<TokenStore>>,
    table: &'static AccessTable,
}

impl AuthLayer {
    /// Check calls against `tokens` (`None`: let everything through as `anonymous`)
    /// and `table`.
    pub fn new(tokens: Option<Arc<TokenStore>>, table: &'static AccessTable) -> AuthLayer {
        AuthLayer { tokens, table }
    }
}

impl<S> Layer<S> for AuthLayer {
    type Service = AuthService<S>;

    fn layer(&self, inner: S) -> AuthService<S> {
        AuthService {
            inner,
            tokens: self.tokens.clone(),
            table: self.table,
        }
    }
}

/// The service [`AuthLayer`] wraps around a server's routes.
#[derive(Clone)]
pub struct AuthService<S> {
    inner: S,
    tokens: Option<Arc<TokenStore>>,
    table: &'static AccessTable,
}

/// Decide one call: the caller, or the status refusing it.
pub fn authorize(
    tokens: Option<&TokenStore>,
    table: &AccessTable,
    path: &str,
    authorization: Option<&[u8]>,
    now: SystemTime,
) -> Result<Caller, Status> {
    let Some(tokens) = tokens else {
        return Ok(Caller::anonymous());
    };
    let access = table.lookup(path);
    if access == Some(Access::Open) {
        return Ok(Caller::anonymous());
    }
    let Some(header) = authorization else {
        let needs = match access {
            Some(Access::Role(r)) => format!(" with role {r}"),
            _ => String::new(),
        };
        return Err(Status::unauthenticated(format!(
            "{path} needs a bearer token{needs}: send the header `authorization: Bearer <token>`"
        )));
    };
    let header = std::str::from_utf8(header).unwrap_or("");
    let token = match header.split_once(' ') {
        Some((scheme, t)) if scheme.eq_ignore_ascii_case("bearer") && !t.trim().is_empty() => {
            t.trim()
        }
        _ => {
            return Err(Status::unauthenticated(
                "the authorization header must be `Bearer <token>`",
            ));
        }
    };
    let entry = match tokens.verify(token, now) {
        Ok(e) => e,
        Err(TokenRejection::Unknown) => {
            return Err(Status::unauthenticated(
                "the bearer token is not valid on this server (unknown or revoked)",
            ));
        }
        Err(TokenRejection::Expired { name, at }) => {
            return Err(Status::unauthenticated(format!(
                "the bearer token {name:?} expired at {at}; ask for a new one"
            )));
        }
    };
    match access {
        Some(Access::Role(role)) if entry.has_role(role) => Ok(Caller {
            name: entry.name.clone(),
            role: Some(role),
        }),
        Some(Access::Role(role)) => Err(Status::permission_denied(format!(
            "token {:?} (roles {}) may not call {path}: it needs role {role}",
            entry.name,
            entry.roles_text()
        ))),
        Some(Access::Open) => Ok(Caller::anonymous()),
        None => Err(Status::permission_denied(format!(
            "{path} is not in this server's access table; no token may call it"
        ))),
    }
}

impl<S, ReqBody, ResBody> Service<http::Request<ReqBody>> for AuthService<S>
where
    S: Service<http::Request<ReqBody>, Response = http::Response<ResBody>> + Clone + Send + 'static,
    S::Future: Send + 'static,
    S::Error: Send + 'static,
    ReqBody: Send + 'static,
    ResBody: Default + Send + 'static,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, mut req: http::Request<ReqBody>) -> Self::Future {
        let verdict = authorize(
            self.tokens.as_deref(),
            self.table,
            req.uri().path(),
            req.headers()
                .get(http::header::AUTHORIZATION)
                .map(|v| v.as_bytes()),
            SystemTime::now(),
        );
        match verdict {
            Ok(caller) => {
                req.extensions_mut().insert(caller);
                // The inner service was made ready by poll_ready; keep that one and leave
                // a fresh clone in its place for the next call.
                let clone = self.inner.clone();
                let mut inner = std::mem::replace(&mut self.inner, clone);
                Box::pin(inner.call(req))
            }
            Err(status) => {
                tracing::info!(path = req.uri().path(), code = ?status.code(), reason = status.message(), "call refused");
                let response = status.into_http::<ResBody>();
                Box::pin(std::future::ready(Ok(response)))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::security::roles::{COORDINATOR_ACCESS, Role};
    use std::time::Duration;
    use tonic::Code;

    fn store() -> TokenStore {
        let mut s = TokenStore::new();
        s.insert("w", &[Role::Worker], "tw", None);
        s.insert("r", &[Role::Reader], "tr", None);
        s.insert("a", &[Role::Admin], "ta", None);
        s.insert(
            "old",
            &[Role::Reader],
            "to",
            Some(SystemTime::UNIX_EPOCH + Duration::from_secs(10)),
        );
        s
    }

    fn check(path: &str, header: Option<&str>) -> Result<Caller, Code> {
        authorize(
            Some(&store()),
            &COORDINATOR_ACCESS,
            path,
            header.map(str::as_bytes),
            SystemTime::now(),
        )
        .map_err(|s| s.code())
    }

    #[test]
    fn the_table_of_outcomes() {
        let lease = "/flapfarm.v1.WorkerService/Lease";
        let query = "/flapfarm.v1.QueryService/Query";
        assert_eq!(check(lease, None), Err(Code::Unauthenticated));
        assert_eq!(
            check(lease, Some("Basic dzp0dw==")),
            Err(Code::Unauthenticated)
        );
        assert_eq!(
            check(lease, Some("Bearer nope")),
            Err(Code::Unauthenticated)
        );
        assert_eq!(check(lease, Some("Bearer tr")), Err(Code::PermissionDenied));
        assert_eq!(check(query, Some("Bearer to")), Err(Code::Unauthenticated));
        let ok = check(lease, Some("bearer tw")).expect("worker may lease");
        assert_eq!(ok.actor(), "w/worker");
        assert_eq!(check(query, Some("Bearer ta")).unwrap().actor(), "a/reader");
        assert_eq!(
            check("/grpc.health.v1.Health/Check", None).unwrap(),
            Caller::anonymous()
        );
        assert_eq!(
            check("/flapfarm.v1.Nope/X", Some("Bearer ta")),
            Err(Code::PermissionDenied)
        );
        // No token store: everything passes as anonymous.
        assert_eq!(
            authorize(None, &COORDINATOR_ACCESS, lease, None, SystemTime::now()).unwrap(),
            Caller::anonymous()
        );
    }
}
