//! The dashboard's config file (`flapfarm dashboard --config dashboard.toml`): where to
//! serve, the store, the bench-agents to show, and the `[security]` section every
//! flapfarm server has. Every key is optional; a command-line flag wins over the file,
//! the file over the default. Unknown keys are refused.
//!
//! ```toml
//! listen = "0.0.0.0:8443"
//! db = "postgres://reader@db/flapfarm"
//! agents = ["https://rig1:50061"]
//!
//! [security]
//! tls_cert = "/etc/flapfarm/tls/tls.crt"
//! tls_key = "/etc/flapfarm/tls/tls.key"
//! tokens_file = "/etc/flapfarm/tokens/tokens.toml"   # reader: pages; operator: steps
//! ```

use std::path::Path;

use flapfarm_rpc::security::ServerSecurityConfig;
use serde::Deserialize;

use crate::error::{Error, Result};

/// Where the dashboard listens when neither a flag nor the file says.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8080";

/// The whole file.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DashboardConfig {
    /// Address to serve on. Default `127.0.0.1:8080`.
    pub listen: Option<String>,
    /// The store: an SQLite path or a `postgres://` URL. Default `flapfarm.db`.
    pub db: Option<String>,
    /// Bench-agents to show, `http://HOST:PORT` or `https://`. Default none.
    #[serde(default)]
    pub agents: Vec<String>,
    /// TLS, tokens, `insecure`. Default: none (loopback only).
    #[serde(default)]
    pub security: ServerSecurityConfig,
}

impl DashboardConfig {
    /// Read and parse `path`.
    pub fn load(path: &Path) -> Result<DashboardConfig> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::Serve(format!("cannot read {}: {e}", path.display())))?;
        DashboardConfig::parse(&text).map_err(|e| Error::Serve(format!("{}: {e}", path.display())))
    }

    /// Parse TOML text.
    pub fn parse(text: &str) -> Result<DashboardConfig> {
        toml::from_str(text).map_err(|e| Error::bad("config", e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_documented_example_parses_and_typos_are_refused() {
        let doc = include_str!("config.rs");
        let example: String = doc
            .lines()
            .skip_while(|l| !l.starts_with("//! ```toml"))
            .skip(1)
            .take_while(|l| !l.starts_with("//! ```"))
            .map(|l| l.trim_start_matches("//!").trim_start())
            .collect::<Vec<_>>()
            .join("\n");
        let c = DashboardConfig::parse(&example).unwrap();
        assert_eq!(c.listen.as_deref(), Some("0.0.0.0:8443"));
        assert_eq!(c.agents, vec!["https://rig1:50061".to_string()]);
        assert!(c.security.tokens_file.is_some());
        assert!(DashboardConfig::parse("listn = \"x\"").is_err());
    }
}
