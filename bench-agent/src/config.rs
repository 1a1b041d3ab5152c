//! The agent's config file (`flapfarm-bench-agent serve --config agent.toml`): TOML,
//! unknown keys refused. Relative paths in the file are relative to the file's own
//! directory; command-line overrides (`--listen`, `--coordinator`, `--state-db`) are
//! taken as given (relative to the working directory). See `examples/bench-agent.toml`
//! and `docs/bench-agent.md`.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use flapfarm_rpc::security::{ClientSecurityArgs, ServerSecurityConfig};

use crate::error::Error;
use crate::rig::{RigConfig, RigLimits};

fn default_listen() -> String {
    "127.0.0.1:7070".into()
}
fn default_state_db() -> PathBuf {
    PathBuf::from("bench-agent.db")
}
fn default_archive_dir() -> PathBuf {
    PathBuf::from("bench-archive")
}

/// How measured results are delivered to the coordinator.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeliveryConfig {
    /// First retry delay after a failed delivery, ms (doubles per attempt). Default 250.
    pub retry_initial_ms: u64,
    /// Longest retry delay, ms. Default 10 000.
    pub retry_max_ms: u64,
    /// Deadline of one RecordTransfer call, ms. Default 10 000.
    pub timeout_ms: u64,
}

impl Default for DeliveryConfig {
    fn default() -> Self {
        DeliveryConfig {
            retry_initial_ms: 250,
            retry_max_ms: 10_000,
            timeout_ms: 10_000,
        }
    }
}

/// How each run is measured (besides the job's stroke and cycles).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MeasureConfig {
    /// Cycles driven and discarded before measuring (the wing settles). Default 2.
    pub settle_cycles: u32,
    /// No-load window at the start, with the actuator still, for the tare, s. Default 0.5.
    pub tare_s: f64,
}

impl Default for MeasureConfig {
    fn default() -> Self {
        MeasureConfig {
            settle_cycles: 2,
            tare_s: 0.5,
        }
    }
}

/// How the agent connects to the coordinator: TLS files (for an `https://` URL) and
/// the bearer token's file (else `$FLAPFARM_TOKEN`). The token needs the `worker` role
/// (RecordTransfer) and `reader` (QueryService, design lookup). Never the token itself:
/// it stays out of config files and command lines.
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CoordinatorClientConfig {
    /// CA certificate (PEM) the coordinator's certificate must chain to.
    pub tls_ca: Option<PathBuf>,
    /// This agent's certificate (PEM), when the coordinator requires mutual TLS.
    pub tls_cert: Option<PathBuf>,
    /// The private key (PEM) of `tls_cert`.
    pub tls_key: Option<PathBuf>,
    /// Verify the coordinator's certificate against this name instead of the URL's host.
    pub tls_domain: Option<String>,
    /// File holding the bearer token.
    pub token_file: Option<PathBuf>,
}

impl CoordinatorClientConfig {
    /// As the client options every flapfarm client takes.
    pub fn args(&self) -> ClientSecurityArgs {
        ClientSecurityArgs {
            tls_ca: self.tls_ca.clone(),
            tls_cert: self.tls_cert.clone(),
            tls_key: self.tls_key.clone(),
            tls_domain: self.tls_domain.clone(),
            token_file: self.token_file.clone(),
        }
    }

    fn paths_mut(&mut self) -> [&mut Option<PathBuf>; 4] {
        [
            &mut self.tls_ca,
            &mut self.tls_cert,
            &mut self.tls_key,
            &mut self.token_file,
        ]
    }
}

/// The whole config file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentConfig {
    /// Address to serve gRPC on; `127.0.0.1:0` picks a free port. Default
    /// `127.0.0.1:7070`.
    #[serde(default = "default_listen")]
    pub listen: String,
    /// The agent's SQLite file (the job database: jobs, results, outbox). Default `bench-agent.db`.
    #[serde(default = "default_state_db")]
    pub state_db: PathBuf,
    /// Where raw-data archives are written. Default `bench-archive`.
    #[serde(default = "default_archive_dir")]
    pub archive_dir: PathBuf,
    /// The coordinator's URL (`http://HOST:PORT`): campaign designs are read from it and
    /// results delivered to it. Unset: explicit wings only, results stay MEASURED.
    #[serde(default)]
    pub coordinator: Option<String>,
    /// This agent's id, unique among the agents reporting to one coordinator (the
    /// coordinator keys transfers by (agent_id, job_id)). 1 to 200 bytes.
    pub agent_id: String,
    /// The rig: `kind = "emulated"` or `kind = "hardware"`.
    pub rig: RigConfig,
    /// The limits every job is checked against, at submit and again at START. Default:
    /// the paper's rig.
    #[serde(default)]
    pub limits: RigLimits,
    /// Confirm BUILT, MOUNTED and START without an operator. Emulated rig only.
    #[serde(default)]
    pub auto_operator: bool,
    /// Measurement settings.
    #[serde(default)]
    pub measure: MeasureConfig,
    /// Delivery settings.
    #[serde(default)]
    pub delivery: DeliveryConfig,
    /// Serve Prometheus metrics, `/healthz` and `/ready` on `http://ADDR/`. Default: off.
    #[serde(default)]
    pub metrics_listen: Option<String>,
    /// The gRPC server's TLS and tokens (same keys as the coordinator's `[security]`).
    /// A non-loopback `listen` needs TLS and tokens unless `insecure = true`.
    #[serde(default)]
    pub security: ServerSecurityConfig,
    /// TLS and token for the connection to `coordinator`.
    #[serde(default)]
    pub coordinator_client: CoordinatorClientConfig,
}

impl AgentConfig {
    /// Parse a config's text; `base` is the directory relative paths are taken from.
    pub fn from_toml(text: &str, base: &Path) -> Result<AgentConfig, Error> {
        let mut cfg: AgentConfig =
            toml::from_str(text).map_err(|e| Error::config("config", e.to_string()))?;
        for p in [&mut cfg.state_db, &mut cfg.archive_dir] {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        let sec = &mut cfg.security;
        let server_paths = [
            &mut sec.tls_cert,
            &mut sec.tls_key,
            &mut sec.tls_client_ca,
            &mut sec.tokens_file,
        ];
        for p in server_paths
            .into_iter()
            .chain(cfg.coordinator_client.paths_mut())
            .flatten()
        {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        cfg.validate()?;
        Ok(cfg)
    }

    /// Read and parse the file at `path`.
    pub fn load(path: &Path) -> Result<AgentConfig, Error> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| Error::io(format!("read the config {}", path.display()), source))?;
        let base = path.parent().unwrap_or_else(|| Path::new("."));
        AgentConfig::from_toml(&text, base).map_err(|e| match e {
            Error::Config { field, reason } => Error::Config {
                field: format!("{} ({})", field, path.display()),
                reason,
            },
            other => other,
        })
    }

    /// Check the fields serde cannot.
    pub fn validate(&self) -> Result<(), Error> {
        let bad = |field: &str, reason: String| Err(Error::config(field, reason));
        if self.agent_id.is_empty() || self.agent_id.len() > 200 {
            return bad("agent_id", "must be 1 to 200 bytes long".into());
        }
        if self.listen.parse::<std::net::SocketAddr>().is_err() {
            return bad(
                "listen",
                format!("{:?} is not an address like 127.0.0.1:7070", self.listen),
            );
        }
        if let Some(url) = &self.coordinator
            && !(url.starts_with("http://") || url.starts_with("https://"))
        {
            return bad(
                "coordinator",
                format!("{url:?} must be a URL like http://127.0.0.1:50051"),
            );
        }
        if let Some(m) = &self.metrics_listen
            && m.parse::<std::net::SocketAddr>().is_err()
        {
            return bad(
                "metrics_listen",
                format!("{m:?} is not an address like 127.0.0.1:9102"),
            );
        }
        let c = &self.coordinator_client;
        if c.tls_cert.is_some() != c.tls_key.is_some() {
            return bad(
                "coordinator_client",
                "tls_cert and tls_key must be set together".into(),
            );
        }
        if self.auto_operator && !self.rig.is_emulated() {
            return bad(
                "auto_operator",
                "true is only allowed with the emulated rig (kind = \"emulated\"): a real \
                 rig needs an operator to build, mount and start every wing"
                    .into(),
            );
        }
        self.limits.validate()?;
        let m = &self.measure;
        if !(m.tare_s.is_finite() && (0.05..=60.0).contains(&m.tare_s)) {
            return bad(
                "measure.tare_s",
                format!("{} s is outside [0.05, 60]", m.tare_s),
            );
        }
        if m.settle_cycles > 1000 {
            return bad(
                "measure.settle_cycles",
                format!("{} is more than 1000", m.settle_cycles),
            );
        }
        let d = &self.delivery;
        if d.retry_initial_ms == 0 || d.retry_max_ms < d.retry_initial_ms || d.timeout_ms == 0 {
            return bad(
                "delivery",
                "need 0 < retry_initial_ms <= retry_max_ms and timeout_ms > 0".into(),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = "agent_id = \"rig-a\"\n[rig]\nkind = \"emulated\"\n";

    #[test]
    fn every_shipped_agent_config_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
        let mut seen = 0;
        for entry in std::fs::read_dir(&dir).expect("examples/") {
            let path = entry.expect("entry").path();
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name.starts_with("bench-agent") && name.ends_with(".toml") {
                AgentConfig::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                seen += 1;
            }
        }
        assert!(seen >= 3, "only {seen} agent configs in examples/");
    }

    #[test]
    fn the_mini40_config_takes_its_sensor_ranges() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/bench-agent-mini40.toml");
        let cfg = AgentConfig::load(&path).expect("load");
        let crate::rig::RigConfig::Emulated(rig) = &cfg.rig else {
            panic!("the mini40 example is an emulated rig")
        };
        assert_eq!(rig.guard.range, [40.0, 40.0, 120.0, 2.0, 2.0, 2.0]);
    }

    #[test]
    fn a_minimal_config_takes_the_defaults_and_resolves_paths() {
        let cfg = AgentConfig::from_toml(MINIMAL, Path::new("/srv/agent")).expect("parse");
        assert_eq!(cfg.listen, "127.0.0.1:7070");
        assert_eq!(cfg.state_db, Path::new("/srv/agent/bench-agent.db"));
        assert_eq!(cfg.archive_dir, Path::new("/srv/agent/bench-archive"));
        assert!(!cfg.auto_operator);
        assert_eq!(cfg.delivery, DeliveryConfig::default());
        assert_eq!(cfg.security, ServerSecurityConfig::default());
        assert_eq!(cfg.metrics_listen, None);
    }

    #[test]
    fn security_paths_resolve_against_the_file_and_keys_are_checked() {
        let text = format!(
            "{MINIMAL}[security]\ntokens_file = \"tokens.toml\"\n\
             [coordinator_client]\ntoken_file = \"/etc/t\"\ntls_ca = \"ca.crt\"\n"
        );
        let cfg = AgentConfig::from_toml(&text, Path::new("/srv/agent")).expect("parse");
        assert_eq!(
            cfg.security.tokens_file.as_deref(),
            Some(Path::new("/srv/agent/tokens.toml"))
        );
        let args = cfg.coordinator_client.args();
        assert_eq!(args.token_file.as_deref(), Some(Path::new("/etc/t")));
        assert_eq!(args.tls_ca.as_deref(), Some(Path::new("/srv/agent/ca.crt")));
        let e = AgentConfig::from_toml(
            &format!("{MINIMAL}[security]\ntoken = \"secret\"\n"),
            Path::new("."),
        )
        .expect_err("no token values in the file");
        assert!(e.to_string().contains("token"), "{e}");
        let e = AgentConfig::from_toml(
            &format!("metrics_listen = \"nine\"\n{MINIMAL}"),
            Path::new("."),
        )
        .expect_err("bad metrics address");
        assert!(e.to_string().contains("metrics_listen"), "{e}");
    }

    #[test]
    fn unknown_keys_and_bad_fields_are_refused_naming_the_field() {
        let e = AgentConfig::from_toml(&format!("{MINIMAL}colour = 1\n"), Path::new("."))
            .expect_err("unknown key");
        assert!(e.to_string().contains("colour"), "{e}");
        let e = AgentConfig::from_toml(
            "agent_id = \"\"\n[rig]\nkind = \"emulated\"\n",
            Path::new("."),
        )
        .expect_err("empty id");
        assert!(e.to_string().contains("agent_id"), "{e}");
        let e = AgentConfig::from_toml(
            &format!("coordinator = \"127.0.0.1:1\"\n{MINIMAL}"),
            Path::new("."),
        )
        .expect_err("not a URL");
        assert!(e.to_string().contains("coordinator"), "{e}");
    }

    #[test]
    fn auto_operator_needs_the_emulated_rig() {
        let mut cfg = AgentConfig::from_toml(MINIMAL, Path::new(".")).expect("parse");
        cfg.auto_operator = true;
        cfg.validate().expect("emulated rig with auto_operator");
        let hardware = "agent_id = \"rig-b\"\nauto_operator = true\n[rig]\nkind = \"hardware\"\n\
                        controller = { port = \"/dev/ttyACM0\" }\n\
                        sensor = { kind = \"net_ft\", addr = \"192.168.1.1:49152\", \
                        counts_per_force = 1000000.0, counts_per_torque = 1000000.0 }\n";
        let e = AgentConfig::from_toml(hardware, Path::new(".")).expect_err("hardware + auto");
        assert!(matches!(e, Error::Config { .. }), "{e}");
        assert!(e.to_string().contains("auto_operator"), "{e}");
    }
}
