//! TLS material from PEM files, for servers (certificate + key, optional client CA for
//! mutual TLS) and clients (CA to trust, optional client certificate + key, optional
//! domain override). The files are read here so a missing or mistaken file is named in
//! the error; rustls (through tonic) then parses them and refuses a bad key at start.

use std::path::{Path, PathBuf};

use tonic::transport::{Certificate, ClientTlsConfig, Identity, ServerTlsConfig};

use super::{Error, ServerSecurityConfig};

fn read_pem(what: &'static str, path: &Path, marker: &str) -> Result<Vec<u8>, Error> {
    let bytes = std::fs::read(path).map_err(|source| Error::Read {
        what,
        path: path.to_path_buf(),
        source,
    })?;
    let text = String::from_utf8_lossy(&bytes);
    if !(text.contains("-----BEGIN ") && text.contains(marker)) {
        return Err(Error::invalid(
            format!("{what} {}", path.display()),
            format!("is not a PEM file with a {marker} block"),
        ));
    }
    Ok(bytes)
}

/// Read a PEM certificate (chain).
pub fn read_certificate(what: &'static str, path: &Path) -> Result<Vec<u8>, Error> {
    read_pem(what, path, "CERTIFICATE-----")
}

/// Read a PEM private key (PKCS#8, PKCS#1 or SEC1).
pub fn read_private_key(what: &'static str, path: &Path) -> Result<Vec<u8>, Error> {
    read_pem(what, path, "PRIVATE KEY-----")
}

/// The server's TLS settings from its `[security]` section; `None` if TLS is off.
pub fn server_tls(config: &ServerSecurityConfig) -> Result<Option<ServerTlsConfig>, Error> {
    let (cert, key) = match (&config.tls_cert, &config.tls_key) {
        (Some(c), Some(k)) => (c, k),
        (None, None) => {
            if config.tls_client_ca.is_some() {
                return Err(Error::invalid(
                    "tls_client_ca",
                    "mutual TLS needs the server's own tls_cert and tls_key too",
                ));
            }
            return Ok(None);
        }
        (Some(_), None) => {
            return Err(Error::invalid(
                "tls_key",
                "tls_cert is set but tls_key is not",
            ));
        }
        (None, Some(_)) => {
            return Err(Error::invalid(
                "tls_cert",
                "tls_key is set but tls_cert is not",
            ));
        }
    };
    let identity = Identity::from_pem(
        read_certificate("the TLS certificate", cert)?,
        read_private_key("the TLS key", key)?,
    );
    let mut tls = ServerTlsConfig::new().identity(identity);
    if let Some(ca) = &config.tls_client_ca {
        tls = tls
            .client_ca_root(Certificate::from_pem(read_certificate(
                "the client CA certificate",
                ca,
            )?))
            .client_auth_optional(false);
    }
    Ok(Some(tls))
}

/// A client's TLS files.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ClientTlsFiles {
    /// CA certificate(s) the server's certificate must chain to.
    pub ca: Option<PathBuf>,
    /// The client's own certificate, for mutual TLS.
    pub cert: Option<PathBuf>,
    /// The key of `cert`.
    pub key: Option<PathBuf>,
    /// The name to verify the server's certificate against, instead of the URL's host.
    pub domain: Option<String>,
}

impl ClientTlsFiles {
    /// Whether any TLS setting is given.
    pub fn any(&self) -> bool {
        self.ca.is_some() || self.cert.is_some() || self.key.is_some() || self.domain.is_some()
    }

    /// The tonic client TLS settings.
    pub fn load(&self) -> Result<ClientTlsConfig, Error> {
        let Some(ca) = &self.ca else {
            return Err(Error::invalid(
                "tls_ca",
                "an https:// coordinator needs the CA certificate to trust (--tls-ca FILE)",
            ));
        };
        let mut tls = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(
            read_certificate("the CA certificate", ca)?,
        ));
        match (&self.cert, &self.key) {
            (Some(c), Some(k)) => {
                tls = tls.identity(Identity::from_pem(
                    read_certificate("the client certificate", c)?,
                    read_private_key("the client key", k)?,
                ));
            }
            (None, None) => {}
            _ => {
                return Err(Error::invalid(
                    "tls_cert",
                    "a client certificate needs both --tls-cert and --tls-key",
                ));
            }
        }
        if let Some(d) = &self.domain {
            tls = tls.domain_name(d.clone());
        }
        Ok(tls)
    }
}
