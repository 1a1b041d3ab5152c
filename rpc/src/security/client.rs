//! The client side: an [`Endpoint`](tonic::transport::Endpoint) with TLS when the URL is
//! `https://`, and an interceptor that sends the bearer token on every call.
//!
//! [`ClientSecurityArgs`] is the clap group every client command flattens
//! (`--tls-ca`, `--tls-cert`, `--tls-key`, `--tls-domain`, `--token-file`, each also an
//! environment variable). There is deliberately no `--token`: a token on the command
//! line is visible to every user in `ps`; it comes from `--token-file` or the
//! `FLAPFARM_TOKEN` variable.

use std::path::PathBuf;

use tonic::metadata::{Ascii, MetadataValue};
use tonic::service::Interceptor;
use tonic::transport::{ClientTlsConfig, Endpoint};

use super::tls::ClientTlsFiles;
use super::tokens::client_token;
use crate::Error;

/// TLS and token options of a client command.
#[derive(Debug, Clone, Default, PartialEq, Eq, clap::Args)]
pub struct ClientSecurityArgs {
    /// CA certificate (PEM) the server's certificate must chain to; needed for https://.
    #[arg(long, env = "FLAPFARM_TLS_CA", value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// This client's certificate (PEM), when the server requires mutual TLS.
    #[arg(
        long,
        env = "FLAPFARM_TLS_CERT",
        value_name = "FILE",
        requires = "tls_key"
    )]
    pub tls_cert: Option<PathBuf>,
    /// The private key (PEM) of --tls-cert.
    #[arg(
        long,
        env = "FLAPFARM_TLS_KEY",
        value_name = "FILE",
        requires = "tls_cert"
    )]
    pub tls_key: Option<PathBuf>,
    /// Verify the server's certificate against this name instead of the URL's host.
    #[arg(long, env = "FLAPFARM_TLS_DOMAIN", value_name = "NAME")]
    pub tls_domain: Option<String>,
    /// File holding the bearer token (else $FLAPFARM_TOKEN; never a command-line value).
    #[arg(long, env = "FLAPFARM_TOKEN_FILE", value_name = "FILE")]
    pub token_file: Option<PathBuf>,
}

impl ClientSecurityArgs {
    /// The TLS files named.
    pub fn tls_files(&self) -> ClientTlsFiles {
        ClientTlsFiles {
            ca: self.tls_ca.clone(),
            cert: self.tls_cert.clone(),
            key: self.tls_key.clone(),
            domain: self.tls_domain.clone(),
        }
    }
}

/// A client's loaded security: TLS settings for `https://` and the token.
#[derive(Clone, Default)]
pub struct ClientSecurity {
    tls: Option<ClientTlsConfig>,
    token: Option<String>,
}

impl std::fmt::Debug for ClientSecurity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never print the token.
        f.debug_struct("ClientSecurity")
            .field("tls", &self.tls.is_some())
            .field("token", &self.token.as_ref().map(|_| "<set>"))
            .finish()
    }
}

impl ClientSecurity {
    /// Read the files `args` names (and `$FLAPFARM_TOKEN`) for a client of `url`. An
    /// `https://` URL needs `--tls-ca`; TLS options with an `http://` URL are refused
    /// rather than silently ignored.
    pub fn load(args: &ClientSecurityArgs, url: &str) -> Result<ClientSecurity, Error> {
        let files = args.tls_files();
        let tls = if url.starts_with("https://") {
            Some(files.load()?)
        } else {
            if files.any() {
                return Err(Error::invalid(
                    "coordinator",
                    format!("TLS options are set but {url:?} is not an https:// URL"),
                ));
            }
            None
        };
        Ok(ClientSecurity {
            tls,
            token: client_token(args.token_file.as_deref())?,
        })
    }

    /// With this token (tests, embedding).
    pub fn with_token(mut self, token: impl Into<String>) -> ClientSecurity {
        self.token = Some(token.into());
        self
    }

    /// With these TLS settings (tests, embedding).
    pub fn with_tls(mut self, tls: ClientTlsConfig) -> ClientSecurity {
        self.tls = Some(tls);
        self
    }

    /// Whether a token will be sent.
    pub fn has_token(&self) -> bool {
        self.token.is_some()
    }

    /// An endpoint for `url`, with TLS applied when configured.
    pub fn endpoint(&self, url: &str) -> Result<Endpoint, Error> {
        let endpoint = Endpoint::from_shared(url.to_string())
            .map_err(|e| Error::invalid("coordinator", format!("{url:?}: {e}")))?;
        Ok(match &self.tls {
            Some(tls) => endpoint.tls_config(tls.clone())?,
            None => endpoint,
        })
    }

    /// The interceptor that sends the token (a no-op without one): give it to
    /// `XxxClient::with_interceptor(channel, security.interceptor()?)`.
    pub fn interceptor(&self) -> Result<TokenInterceptor, Error> {
        let header = match &self.token {
            Some(t) => {
                let mut v: MetadataValue<Ascii> = format!("Bearer {t}")
                    .parse()
                    .map_err(|_| Error::invalid("token", "is not a valid header value"))?;
                v.set_sensitive(true);
                Some(v)
            }
            None => None,
        };
        Ok(TokenInterceptor { header })
    }
}

/// Adds `authorization: Bearer <token>` to every request.
#[derive(Clone, Default)]
pub struct TokenInterceptor {
    header: Option<MetadataValue<Ascii>>,
}

impl std::fmt::Debug for TokenInterceptor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TokenInterceptor")
            .field("token", &self.header.as_ref().map(|_| "<set>"))
            .finish()
    }
}

impl Interceptor for TokenInterceptor {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(h) = &self.header {
            req.metadata_mut().insert("authorization", h.clone());
        }
        Ok(req)
    }
}
