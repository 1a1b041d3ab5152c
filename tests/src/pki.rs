//! Certificates, keys and token files for the TLS and token tests, made fresh in a
//! temporary directory for each test (rcgen, ring backend as rustls here).

use std::path::{Path, PathBuf};

use flapfarm_rpc::security::tokens::token_sha256_hex;
use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, Issuer, KeyPair};

/// Certificates and keys of one test, as PEM files in a temporary directory: a CA, a
/// server certificate for `localhost` / 127.0.0.1 and a client certificate it signed,
/// and a client certificate of another CA (a rogue client).
pub struct Pki {
    /// The directory (removed when this is dropped).
    pub dir: tempfile::TempDir,
    /// The CA's certificate.
    pub ca: PathBuf,
    /// The server's certificate, signed by the CA.
    pub server_cert: PathBuf,
    /// Its key.
    pub server_key: PathBuf,
    /// A client certificate (`worker-1`), signed by the CA.
    pub client_cert: PathBuf,
    /// Its key.
    pub client_key: PathBuf,
    /// A client certificate signed by another CA.
    pub rogue_cert: PathBuf,
    /// Its key.
    pub rogue_key: PathBuf,
}

fn ca(name: &str) -> (CertificateParams, KeyPair, String) {
    let key = KeyPair::generate().expect("ca key");
    let mut params = CertificateParams::new(Vec::<String>::new()).expect("ca params");
    params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    params.distinguished_name.push(DnType::CommonName, name);
    let pem = params.self_signed(&key).expect("ca cert").pem();
    (params, key, pem)
}

fn leaf(names: &[&str], issuer: &Issuer<'_, KeyPair>) -> (String, String) {
    let key = KeyPair::generate().expect("leaf key");
    let params = CertificateParams::new(names.iter().map(|s| s.to_string()).collect::<Vec<_>>())
        .expect("leaf params");
    let cert = params.signed_by(&key, issuer).expect("leaf cert");
    (cert.pem(), key.serialize_pem())
}

impl Pki {
    /// A fresh set, its CA named `flapfarm test CA`.
    pub fn new() -> Pki {
        let dir = tempfile::tempdir().expect("tempdir");
        let (params, key, ca_pem) = ca("flapfarm test CA");
        let issuer = Issuer::new(params, key);
        let (server_pem, server_key) = leaf(&["localhost", "127.0.0.1"], &issuer);
        let (client_pem, client_key) = leaf(&["worker-1"], &issuer);
        let (rparams, rkey, _) = ca("someone else's CA");
        let rogue_issuer = Issuer::new(rparams, rkey);
        let (rogue_pem, rogue_key) = leaf(&["worker-1"], &rogue_issuer);
        let w = |name: &str, text: &str| {
            let p = dir.path().join(name);
            std::fs::write(&p, text).expect("write pem");
            p
        };
        Pki {
            ca: w("ca.crt", &ca_pem),
            server_cert: w("server.crt", &server_pem),
            server_key: w("server.key", &server_key),
            client_cert: w("client.crt", &client_pem),
            client_key: w("client.key", &client_key),
            rogue_cert: w("rogue.crt", &rogue_pem),
            rogue_key: w("rogue.key", &rogue_key),
            dir,
        }
    }

    /// A file name in the directory.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }
}

impl Default for Pki {
    fn default() -> Self {
        Pki::new()
    }
}

/// A test token: its name, its roles, the secret a client sends.
#[derive(Debug, Clone, Copy)]
pub struct TestToken {
    /// The token's name (the caller's actor in the event log).
    pub name: &'static str,
    /// Its roles.
    pub roles: &'static [&'static str],
    /// The secret.
    pub token: &'static str,
}

/// Write `dir/tokens.toml`, the server's token store: the SHA-256 of each token with its
/// roles, and `expired` tokens (admin) that expired in 2020.
pub fn write_tokens(dir: &Path, tokens: &[TestToken], expired: &[&str]) -> PathBuf {
    let mut text = String::new();
    for t in tokens {
        let roles: Vec<String> = t.roles.iter().map(|r| format!("\"{r}\"")).collect();
        text.push_str(&format!(
            "[[token]]\nname = \"{}\"\nroles = [{}]\nsha256 = \"{}\"\n\n",
            t.name,
            roles.join(", "),
            token_sha256_hex(t.token)
        ));
    }
    for (i, tok) in expired.iter().enumerate() {
        text.push_str(&format!(
            "[[token]]\nname = \"old{}\"\nroles = [\"admin\"]\nsha256 = \"{}\"\nnot_after = 2020-01-01T00:00:00Z\n\n",
            if i == 0 { String::new() } else { i.to_string() },
            token_sha256_hex(tok)
        ));
    }
    let p = dir.join("tokens.toml");
    std::fs::write(&p, text).expect("write tokens");
    p
}
