//! # Transport security shared by every flapfarm process
//!
//! TLS (rustls through tonic), bearer tokens per [`Role`], the server-side
//! authorisation layer and the client-side token attach. The coordinator, the worker
//! and the bench-agent all depend on this crate, never on each other. One implementation means one behaviour (and one
//! set of error messages) on every server.
//!
//! * [`roles`] — the four roles (plus `admin`), the caller's identity ([`Caller`]) and
//!   the method → role tables of the coordinator and the bench-agent;
//! * [`tokens`] — the server's token store (SHA-256 hashes, constant-time compare,
//!   optional expiry) and the client's token (from a file or `FLAPFARM_TOKEN`);
//! * [`tls`] — certificate/key loading for servers (optional mutual TLS) and clients;
//! * [`auth`] — the tower layer that checks every request against the table;
//! * [`client`] — an endpoint with TLS plus an interceptor that sends the token;
//! * [`refusals`] — the tower layer that gives tonic's own refusals the codes the
//!   protocol promises: a request over the message-size limit RESOURCE_EXHAUSTED (tonic
//!   says OUT_OF_RANGE), an undecodable request INVALID_ARGUMENT (tonic says INTERNAL).
//!
//! Wiring a server is one call: [`ServerSecurity::load`] with the server's config and
//! table, then [`ServerSecurity::server_builder`] gives a `tonic` server builder with
//! TLS, the auth layer and the refusal layer applied. Handlers read the [`Caller`]
//! from the request extensions ([`caller`]).
//!
//! **Secure by default**: a server bound to an address that is not loopback refuses to
//! start without TLS *and* tokens unless its config says `insecure = true`.

pub mod auth;
pub mod client;
pub mod refusals;
pub mod roles;
pub mod tls;
pub mod tokens;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use serde::Deserialize;

use crate::Error;

pub use auth::{AuthLayer, AuthService};
pub use refusals::{RefusalLayer, RefusalService};

/// The `tonic` server builder [`ServerSecurity::server_builder`] gives: TLS if
/// configured, then the auth layer and the refusal layer over every service.
pub type SecureServer = tonic::transport::Server<crate::server::SecurityLayers>;
pub use client::{ClientSecurity, ClientSecurityArgs, TokenInterceptor};
pub use roles::{
    Access, AccessTable, BENCH_AGENT_ACCESS, COORDINATOR_ACCESS, Caller, Role, caller,
};
pub use tokens::TokenStore;

/// The `[security]` section of a server's config file. Every path is read at start.
///
/// ```toml
/// [security]
/// tls_cert = "/etc/flapfarm/tls/server.crt"   # PEM certificate chain
/// tls_key = "/etc/flapfarm/tls/server.key"    # PEM private key
/// tls_client_ca = "/etc/flapfarm/tls/ca.crt"  # optional: require client certificates (mTLS)
/// tokens_file = "/etc/flapfarm/tokens.toml"   # SHA-256 of each accepted token, with roles
/// insecure = false                            # true: allow a non-loopback address without TLS/tokens
/// ```
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerSecurityConfig {
    /// Serve without TLS or tokens on a non-loopback address. Default false.
    #[serde(default)]
    pub insecure: bool,
    /// PEM certificate (chain) of the server; with `tls_key`, turns TLS on.
    pub tls_cert: Option<PathBuf>,
    /// PEM private key of `tls_cert`.
    pub tls_key: Option<PathBuf>,
    /// PEM CA certificate(s): when set, clients must present a certificate it signed.
    pub tls_client_ca: Option<PathBuf>,
    /// The token store (TOML, see [`TokenStore`]); when set, every call but health and
    /// reflection needs a bearer token with the method's role.
    pub tokens_file: Option<PathBuf>,
}

/// A server's loaded security: TLS settings (if any), token store (if any) and its
/// method → role table.
#[derive(Clone)]
pub struct ServerSecurity {
    tls: Option<tonic::transport::ServerTlsConfig>,
    mutual_tls: bool,
    tokens: Option<Arc<TokenStore>>,
    table: &'static AccessTable,
}

impl std::fmt::Debug for ServerSecurity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServerSecurity")
            .field("tls", &self.tls.is_some())
            .field("mutual_tls", &self.mutual_tls)
            .field("tokens", &self.tokens.as_ref().map(|t| t.len()))
            .finish()
    }
}

impl ServerSecurity {
    /// Read the files `config` names and check the exposure rule for `listen`: a
    /// non-loopback address needs TLS and tokens unless `insecure = true`.
    pub fn load(
        config: &ServerSecurityConfig,
        listen: SocketAddr,
        table: &'static AccessTable,
    ) -> Result<ServerSecurity, Error> {
        let tls = tls::server_tls(config)?;
        if let Some(t) = &tls {
            // rustls parses the certificate and key here: a bad file fails the start.
            tonic::transport::Server::builder().tls_config(t.clone())?;
        }
        let tokens = match &config.tokens_file {
            Some(path) => Some(Arc::new(TokenStore::load(path)?)),
            None => None,
        };
        if !listen.ip().is_loopback() && !config.insecure {
            let missing = match (tls.is_some(), tokens.is_some()) {
                (true, true) => None,
                (false, true) => Some("TLS"),
                (true, false) => Some("tokens"),
                (false, false) => Some("TLS and tokens"),
            };
            if let Some(missing) = missing {
                return Err(Error::Insecure {
                    addr: listen,
                    missing: missing.to_string(),
                });
            }
        }
        if !listen.ip().is_loopback() && config.insecure && (tls.is_none() || tokens.is_none()) {
            tracing::warn!(%listen, tls = tls.is_some(), tokens = tokens.is_some(),
                "insecure = true: serving a non-loopback address without full protection");
        }
        Ok(ServerSecurity {
            mutual_tls: config.tls_client_ca.is_some(),
            tls,
            tokens,
            table,
        })
    }

    /// No TLS, no tokens: every caller is `anonymous` with every role. For loopback
    /// servers started inside a command (`flapfarm run`) and tests.
    pub fn open(table: &'static AccessTable) -> ServerSecurity {
        ServerSecurity {
            tls: None,
            mutual_tls: false,
            tokens: None,
            table,
        }
    }

    /// With a token store built in memory (tests, embedding).
    pub fn with_tokens(mut self, tokens: TokenStore) -> ServerSecurity {
        self.tokens = Some(Arc::new(tokens));
        self
    }

    /// Whether TLS is on.
    pub fn tls_enabled(&self) -> bool {
        self.tls.is_some()
    }

    /// Whether client certificates are required.
    pub fn mutual_tls(&self) -> bool {
        self.mutual_tls
    }

    /// The token store, if tokens are checked (for servers that are not tonic ones,
    /// such as the dashboard's, which call [`auth::authorize`] themselves).
    pub fn tokens(&self) -> Option<Arc<TokenStore>> {
        self.tokens.clone()
    }

    /// Whether bearer tokens are checked.
    pub fn tokens_enabled(&self) -> bool {
        self.tokens.is_some()
    }

    /// The authorisation layer for this server (one per server, over every service).
    pub fn auth_layer(&self) -> AuthLayer {
        AuthLayer::new(self.tokens.clone(), self.table)
    }

    /// A `tonic` server builder with TLS (if configured), the auth layer and the
    /// refusal layer applied (its messages name `size_setting`, the server setting
    /// that raises the message-size limit, if there is one); add the services and
    /// serve.
    pub fn server_builder(
        &self,
        size_setting: Option<&'static str>,
    ) -> Result<SecureServer, Error> {
        let mut builder = tonic::transport::Server::builder();
        if let Some(tls) = &self.tls {
            builder = builder.tls_config(tls.clone())?;
        }
        Ok(builder
            .layer(self.auth_layer())
            .layer(RefusalLayer::new(size_setting)))
    }
}
