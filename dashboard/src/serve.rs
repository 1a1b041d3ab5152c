//! Serving the dashboard: the exposure rule every flapfarm server follows, TLS, and a
//! graceful stop.
//!
//! The `[security]` settings are flapfarm-rpc's [`ServerSecurityConfig`] and are
//! loaded by its [`ServerSecurity::load`], so the rule and its messages are the gRPC
//! servers' own: loopback needs nothing; any other address needs TLS *and* tokens
//! unless `insecure = true`. TLS is rustls (the same build tonic uses), through
//! `tokio-rustls`, HTTP/1.1 and HTTP/2 by `hyper-util`.

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;

use axum::Router;
use flapfarm_rpc::security::tls::{read_certificate, read_private_key};
use flapfarm_rpc::security::{ServerSecurity, ServerSecurityConfig, TokenStore};
use hyper_util::rt::{TokioExecutor, TokioIo};
use hyper_util::server::conn::auto::Builder as ConnBuilder;
use hyper_util::service::TowerToHyperService;
use tokio::net::TcpListener;
use tokio_rustls::TlsAcceptor;
use tokio_rustls::rustls;
use tokio_rustls::rustls::pki_types::pem::PemObject;
use tokio_rustls::rustls::pki_types::{CertificateDer, PrivateKeyDer};

use crate::access::DASHBOARD_ACCESS;
use crate::error::{Error, Result};

/// A dashboard's loaded security: its token store and TLS acceptor, if any.
#[derive(Clone, Default)]
pub struct DashboardSecurity {
    /// Checked on every API call (`None`: every caller is `anonymous`).
    pub tokens: Option<Arc<TokenStore>>,
    /// TLS, if configured.
    pub tls: Option<TlsAcceptor>,
}

impl std::fmt::Debug for DashboardSecurity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DashboardSecurity")
            .field("tokens", &self.tokens.as_ref().map(|t| t.len()))
            .field("tls", &self.tls.is_some())
            .finish()
    }
}

impl DashboardSecurity {
    /// Read `config`'s files and apply the exposure rule for `listen`.
    pub fn load(config: &ServerSecurityConfig, listen: SocketAddr) -> Result<DashboardSecurity> {
        if config.tls_client_ca.is_some() {
            return Err(Error::Serve(
                "tls_client_ca: the dashboard serves browsers and does not ask for client \
                 certificates; leave it out of the dashboard's settings"
                    .into(),
            ));
        }
        let security = ServerSecurity::load(config, listen, &DASHBOARD_ACCESS)
            .map_err(|e| Error::Serve(e.to_string()))?;
        let tls = match (&config.tls_cert, &config.tls_key) {
            (Some(cert), Some(key)) => Some(acceptor(cert, key)?),
            _ => None,
        };
        Ok(DashboardSecurity {
            tokens: security.tokens(),
            tls,
        })
    }
}

fn acceptor(cert: &std::path::Path, key: &std::path::Path) -> Result<TlsAcceptor> {
    let bad = |what: &str, e: String| Error::Serve(format!("{what}: {e}"));
    let cert_pem = read_certificate("the TLS certificate", cert)
        .map_err(|e| bad("tls_cert", e.to_string()))?;
    let key_pem =
        read_private_key("the TLS key", key).map_err(|e| bad("tls_key", e.to_string()))?;
    let chain = CertificateDer::pem_slice_iter(&cert_pem)
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| bad("tls_cert", e.to_string()))?;
    let key = PrivateKeyDer::from_pem_slice(&key_pem).map_err(|e| bad("tls_key", e.to_string()))?;
    // The process's crypto provider: ring, the one the workspace builds rustls with.
    let mut config = rustls::ServerConfig::builder()
        .with_no_client_auth()
        .with_single_cert(chain, key)
        .map_err(|e| bad("tls_cert/tls_key", e.to_string()))?;
    config.alpn_protocols = vec![b"h2".to_vec(), b"http/1.1".to_vec()];
    Ok(TlsAcceptor::from(Arc::new(config)))
}

/// Serve `router` on `listener` (over TLS when `tls` is set) until `shutdown`
/// resolves; open connections (live streams) are then dropped.
pub async fn serve(
    listener: TcpListener,
    router: Router,
    tls: Option<TlsAcceptor>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<()> {
    let Some(tls) = tls else {
        return axum::serve(listener, router)
            .with_graceful_shutdown(shutdown)
            .await
            .map_err(|e| Error::Serve(format!("serving the dashboard: {e}")));
    };
    tokio::pin!(shutdown);
    loop {
        let (tcp, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(a) => a,
                Err(e) => {
                    tracing::warn!(error = %e, "accepting a dashboard connection failed");
                    continue;
                }
            },
            () = &mut shutdown => return Ok(()),
        };
        tokio::spawn(serve_tls_connection(tcp, peer, tls.clone(), router.clone()));
    }
}

async fn serve_tls_connection(
    tcp: tokio::net::TcpStream,
    peer: SocketAddr,
    tls: TlsAcceptor,
    router: Router,
) {
    let stream = match tls.accept(tcp).await {
        Ok(s) => s,
        Err(e) => {
            tracing::debug!(%peer, error = %e, "TLS handshake failed");
            return;
        }
    };
    let service = TowerToHyperService::new(router);
    if let Err(e) = ConnBuilder::new(TokioExecutor::new())
        .serve_connection_with_upgrades(TokioIo::new(stream), service)
        .await
    {
        tracing::debug!(%peer, error = %e, "dashboard connection ended with an error");
    }
}
