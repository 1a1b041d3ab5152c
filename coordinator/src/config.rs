//! The coordinator's config file (`flapfarm coordinator --config coordinator.toml`):
//! where to serve, the store (and how long it rides out database faults), the database
//! role of user SQL, the metrics endpoint, leasing, the limits every client is held to,
//! and the `[security]` section (TLS, tokens, `insecure`). Every key is
//! optional; a command-line flag wins over the file, the file over the default.
//! Unknown keys are refused (a typo must not silently disable a limit).
//!
//! ```toml
//! listen = "0.0.0.0:50051"
//! metrics_listen = "0.0.0.0:9100"
//! # db: prefer $FLAPFARM_DB (a Secret) for a postgres:// URL with a password
//!
//! [lease]
//! lease_timeout_ms = 10000
//! max_attempts = 3
//! backup_leases = true
//!
//! [verification]
//! sample = 0.02
//! cache = true
//!
//! [limits]
//! max_message_mib = 16
//! max_config_kib = 256
//! max_population = 10000
//! max_generations = 100000
//! max_jobs_per_campaign = 10000000
//! max_watch_streams_per_client = 16
//! query_timeout_ms = 30000
//! max_queries_per_client = 2
//! idle_connection_timeout_s = 300
//! keepalive_interval_s = 30
//! keepalive_timeout_s = 20
//!
//! [store]
//! retry_budget_s = 60
//!
//! [query]
//! # prefer $FLAPFARM_QUERY_DB: postgres://flapfarm_reader:PASSWORD@db/flapfarm
//! allow_privileged_role = false
//!
//! [security]
//! tls_cert = "/etc/flapfarm/tls/tls.crt"
//! tls_key = "/etc/flapfarm/tls/tls.key"
//! tokens_file = "/etc/flapfarm/tokens/tokens.toml"
//! ```

use std::path::Path;

use flapfarm_rpc::security::ServerSecurityConfig;
use serde::Deserialize;

use crate::{Error, Result};

/// The whole file.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoordinatorConfig {
    /// Address to serve gRPC on. Default `127.0.0.1:50051`.
    pub listen: Option<String>,
    /// The store (SQLite path or postgres:// URL). Default `$FLAPFARM_DB`, else `flapfarm.db`.
    pub db: Option<String>,
    /// Address of the Prometheus endpoint (`GET /metrics`). Default: none.
    pub metrics_listen: Option<String>,
    /// Leasing.
    #[serde(default)]
    pub lease: LeaseSettings,
    /// Which results are checked by recomputation.
    #[serde(default)]
    pub verification: VerificationSettings,
    /// What a client may ask for.
    #[serde(default)]
    pub limits: ServerLimits,
    /// TLS, tokens, exposure.
    #[serde(default)]
    pub security: ServerSecurityConfig,
    /// How the store rides out database faults.
    #[serde(default)]
    pub store: StoreSettings,
    /// The database role user SQL (`Query`) runs as.
    #[serde(default)]
    pub query: QuerySettings,
}

/// `[store]`: how the coordinator's store rides out database faults.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StoreSettings {
    /// How long transient database errors (a dropped connection, a restarting
    /// PostgreSQL, a busy SQLite file) are retried with backoff before the operation
    /// fails, s, in [0, 86400]; a campaign failed by one is resumed at the next start or
    /// by `ResumeCampaign`. Default 60 (`--store-retry-budget-s` wins).
    pub retry_budget_s: Option<f64>,
}

/// `[query]`: the database role of the `Query` service's own pool.
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuerySettings {
    /// The store's URL as the query pool logs in: on PostgreSQL a least-privilege
    /// reader role (`flapfarm db create-reader-role`). Default `$FLAPFARM_QUERY_DB`,
    /// else the coordinator's own `db` (`--query-db` wins).
    pub db: Option<String>,
    /// Serve `Query` even when the query pool's PostgreSQL role is privileged (a
    /// superuser, or a member of pg_read_server_files, pg_execute_server_program,
    /// pg_signal_backend, ...): user SQL could then read server files. Default false.
    #[serde(default)]
    pub allow_privileged_role: bool,
}

impl StoreSettings {
    /// Check the retry budget.
    pub fn validate(&self) -> Result<()> {
        if let Some(b) = self.retry_budget_s
            && !(0.0..=86_400.0).contains(&b)
        {
            return Err(Error::invalid(
                "store.retry_budget_s",
                format!("{b} is outside [0, 86400]"),
            ));
        }
        Ok(())
    }
}

/// `[lease]`: the flags `--lease-timeout-ms`, `--max-attempts` and `--backup-leases` win
/// over these.
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeaseSettings {
    /// A lease not reported or heartbeated in time expires, ms, in [50, 3600000]. Default 10000.
    pub lease_timeout_ms: Option<u64>,
    /// Lost leases after which a job is stored failed, in [1, 100]. Default 3.
    pub max_attempts: Option<u32>,
    /// Give workers idle at a generation's end backup leases of jobs other workers
    /// hold (first result stored). Default true.
    pub backup_leases: Option<bool>,
}

/// `[verification]`: results checked by recomputation (docs/security.md); the flags
/// `--verify-sample` and `--verify-cache` win over these.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VerificationSettings {
    /// The share of jobs a second worker (or the coordinator) computes again and
    /// compares bit for bit, in [0, 1]. Default 0.02.
    pub sample: Option<f64>,
    /// Reuse a cached result computed by a worker only once a second computation gave
    /// the same bits. Default true.
    pub cache: Option<bool>,
}

/// `[limits]`: what one request or client may ask for. Excess: INVALID_ARGUMENT (a
/// campaign too large) or RESOURCE_EXHAUSTED (a message too large, too many streams),
/// with the limit named.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServerLimits {
    /// Largest gRPC message accepted or sent, MiB, in [1, 1024]. Default 16
    /// (`--max-message-mib` wins).
    pub max_message_mib: u64,
    /// Largest campaign config (TOML text) `SubmitCampaign` accepts, KiB, in
    /// [1, 16384]. Default 256.
    pub max_config_kib: u64,
    /// Largest `nsga.population_size` of a submitted campaign. Default 10000.
    pub max_population: u64,
    /// Largest `nsga.generations` of a submitted campaign. Default 100000.
    pub max_generations: u64,
    /// Largest population × generations (jobs) of a submitted campaign. Default 10^7.
    pub max_jobs_per_campaign: u64,
    /// `WatchCampaign` streams one client identity (token name, or `anonymous`) may
    /// hold open at once. Default 16.
    pub max_watch_streams_per_client: u32,
    /// Statement timeout of every `Query`, ms, in [1, 3600000]: the database stops a
    /// query running longer (`DEADLINE_EXCEEDED`). Default 30000.
    pub query_timeout_ms: u64,
    /// `Query` calls one client identity may have running at once; one more is
    /// `RESOURCE_EXHAUSTED`. Default 2.
    pub max_queries_per_client: u32,
    /// Close a connection that has had no call in flight for this long, s (0: never).
    /// Default 300.
    pub idle_connection_timeout_s: u64,
    /// Send an HTTP/2 PING on every connection this often, s (0: never). Default 30.
    pub keepalive_interval_s: u64,
    /// Drop a connection whose peer has not answered a PING within this long, s, ≥ 1.
    /// Default 20.
    pub keepalive_timeout_s: u64,
}

impl Default for ServerLimits {
    fn default() -> Self {
        ServerLimits {
            max_message_mib: (flapfarm_rpc::DEFAULT_MAX_MESSAGE_BYTES >> 20) as u64,
            max_config_kib: 256,
            max_population: 10_000,
            max_generations: 100_000,
            max_jobs_per_campaign: 10_000_000,
            max_watch_streams_per_client: 16,
            query_timeout_ms: 30_000,
            max_queries_per_client: 2,
            idle_connection_timeout_s: 300,
            keepalive_interval_s: 30,
            keepalive_timeout_s: 20,
        }
    }
}

impl ServerLimits {
    /// Check every field.
    pub fn validate(&self) -> Result<()> {
        if !(1..=1024).contains(&self.max_message_mib) {
            return Err(Error::invalid(
                "limits.max_message_mib",
                format!("{} is outside [1, 1024]", self.max_message_mib),
            ));
        }
        if !(1..=16_384).contains(&self.max_config_kib) {
            return Err(Error::invalid(
                "limits.max_config_kib",
                format!("{} is outside [1, 16384]", self.max_config_kib),
            ));
        }
        for (name, v) in [
            ("limits.max_population", self.max_population),
            ("limits.max_generations", self.max_generations),
            ("limits.max_jobs_per_campaign", self.max_jobs_per_campaign),
            (
                "limits.max_watch_streams_per_client",
                u64::from(self.max_watch_streams_per_client),
            ),
            (
                "limits.max_queries_per_client",
                u64::from(self.max_queries_per_client),
            ),
        ] {
            if v == 0 {
                return Err(Error::invalid(name, "must be at least 1"));
            }
        }
        if self.keepalive_timeout_s == 0 {
            return Err(Error::invalid(
                "limits.keepalive_timeout_s",
                "must be at least 1",
            ));
        }
        if !(1..=3_600_000).contains(&self.query_timeout_ms) {
            return Err(Error::invalid(
                "limits.query_timeout_ms",
                format!("{} is outside [1, 3600000]", self.query_timeout_ms),
            ));
        }
        Ok(())
    }

    /// How the server treats its connections (idle timeout, keepalive).
    pub fn connection_settings(&self) -> flapfarm_rpc::connections::ConnectionSettings {
        let secs = |s: u64| (s > 0).then(|| std::time::Duration::from_secs(s));
        flapfarm_rpc::connections::ConnectionSettings {
            idle_timeout: secs(self.idle_connection_timeout_s),
            keepalive_interval: secs(self.keepalive_interval_s),
            keepalive_timeout: std::time::Duration::from_secs(self.keepalive_timeout_s.max(1)),
        }
    }

    /// The largest message, bytes.
    pub fn max_message_bytes(&self) -> usize {
        usize::try_from(self.max_message_mib * 1024 * 1024).unwrap_or(usize::MAX)
    }

    /// Whether a campaign config of `bytes` may be submitted; the error names the limit.
    pub fn check_config_size(&self, bytes: usize) -> Result<()> {
        let max = self.max_config_kib.saturating_mul(1024);
        if bytes as u64 > max {
            return Err(Error::invalid(
                "config_toml",
                format!(
                    "the config is {bytes} bytes, more than this coordinator's limit \
                     max_config_kib = {} KiB ({max} bytes)",
                    self.max_config_kib
                ),
            ));
        }
        Ok(())
    }

    /// Whether a campaign of this size may be submitted; the error names the limit.
    pub fn check_campaign(&self, population: u64, generations: u64) -> Result<()> {
        if population > self.max_population {
            return Err(Error::invalid(
                "nsga.population_size",
                format!(
                    "{population} exceeds this coordinator's limit max_population = {}",
                    self.max_population
                ),
            ));
        }
        if generations > self.max_generations {
            return Err(Error::invalid(
                "nsga.generations",
                format!(
                    "{generations} exceeds this coordinator's limit max_generations = {}",
                    self.max_generations
                ),
            ));
        }
        let jobs = population.saturating_mul(generations);
        if jobs > self.max_jobs_per_campaign {
            return Err(Error::invalid(
                "nsga",
                format!(
                    "population_size × generations = {jobs} jobs exceeds this coordinator's \
                     limit max_jobs_per_campaign = {}",
                    self.max_jobs_per_campaign
                ),
            ));
        }
        Ok(())
    }
}

impl CoordinatorConfig {
    /// Parse and check a config file's text.
    pub fn from_toml(text: &str) -> Result<CoordinatorConfig> {
        let c: CoordinatorConfig = toml::from_str(text).map_err(|e| {
            Error::invalid("coordinator config", e.to_string().trim_end().to_string())
        })?;
        c.limits.validate()?;
        c.store.validate()?;
        if let Some(t) = c.lease.lease_timeout_ms
            && !(50..=3_600_000).contains(&t)
        {
            return Err(Error::invalid(
                "lease.lease_timeout_ms",
                format!("{t} is outside [50, 3600000]"),
            ));
        }
        if let Some(a) = c.lease.max_attempts
            && !(1..=100).contains(&a)
        {
            return Err(Error::invalid(
                "lease.max_attempts",
                format!("{a} is outside [1, 100]"),
            ));
        }
        c.verify().validate()?;
        Ok(c)
    }

    /// The `[verification]` settings over the coordinator's defaults.
    pub fn verify(&self) -> crate::farm::VerifyConfig {
        let d = crate::farm::VerifyConfig::COORDINATOR;
        crate::farm::VerifyConfig {
            sample: self.verification.sample.unwrap_or(d.sample),
            cache: self.verification.cache.unwrap_or(d.cache),
        }
    }

    /// Read a config file.
    pub fn load(path: &Path) -> Result<CoordinatorConfig> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            Error::invalid("--config", format!("cannot read {}: {e}", path.display()))
        })?;
        CoordinatorConfig::from_toml(&text).map_err(|e| match e {
            Error::Invalid { field, reason } => Error::Invalid {
                field: format!("{field} in {}", path.display()),
                reason,
            },
            other => other,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_is_all_defaults_and_typos_are_refused() {
        let c = CoordinatorConfig::from_toml("").unwrap();
        assert_eq!(c.limits, ServerLimits::default());
        assert!(!c.security.insecure);
        let e = CoordinatorConfig::from_toml("[limits]\nmax_populaton = 3\n").unwrap_err();
        assert!(e.to_string().contains("max_populaton"), "{e}");
        let e = CoordinatorConfig::from_toml("[limits]\nmax_population = 0\n").unwrap_err();
        assert!(e.to_string().contains("max_population"), "{e}");
    }

    #[test]
    fn store_and_query_sections_are_read_and_checked() {
        let c = CoordinatorConfig::from_toml(
            "[store]\nretry_budget_s = 2.5\n[query]\ndb = \"postgres://r@h/db\"\n\
             allow_privileged_role = true\n",
        )
        .unwrap();
        assert_eq!(c.store.retry_budget_s, Some(2.5));
        assert_eq!(c.query.db.as_deref(), Some("postgres://r@h/db"));
        assert!(c.query.allow_privileged_role);
        assert!(!CoordinatorConfig::default().query.allow_privileged_role);
        let e = CoordinatorConfig::from_toml("[store]\nretry_budget_s = -1\n").unwrap_err();
        assert!(e.to_string().contains("store.retry_budget_s"), "{e}");
        let e = CoordinatorConfig::from_toml("[query]\nallow_privileged = true\n").unwrap_err();
        assert!(e.to_string().contains("allow_privileged"), "{e}");
    }

    #[test]
    fn the_config_size_limit_names_itself() {
        let l = ServerLimits {
            max_config_kib: 2,
            ..ServerLimits::default()
        };
        l.check_config_size(2048).unwrap();
        let e = l.check_config_size(2049).unwrap_err().to_string();
        assert!(e.contains("max_config_kib = 2 KiB"), "{e}");
        assert!(e.contains("2049 bytes"), "{e}");
        let e = CoordinatorConfig::from_toml("[limits]\nmax_config_kib = 0\n").unwrap_err();
        assert!(e.to_string().contains("max_config_kib"), "{e}");
        assert_eq!(ServerLimits::default().max_config_kib, 256);
    }

    #[test]
    fn connection_settings_come_from_the_limits() {
        let c = ServerLimits::default().connection_settings();
        assert_eq!(c, flapfarm_rpc::connections::ConnectionSettings::default());
        let l = CoordinatorConfig::from_toml(
            "[limits]\nidle_connection_timeout_s = 0\nkeepalive_interval_s = 0\n",
        )
        .unwrap()
        .limits
        .connection_settings();
        assert_eq!((l.idle_timeout, l.keepalive_interval), (None, None));
        let e = CoordinatorConfig::from_toml("[limits]\nkeepalive_timeout_s = 0\n").unwrap_err();
        assert!(e.to_string().contains("keepalive_timeout_s"), "{e}");
    }

    #[test]
    fn campaign_limits_name_the_limit() {
        let l = ServerLimits {
            max_population: 100,
            max_generations: 50,
            max_jobs_per_campaign: 1000,
            ..ServerLimits::default()
        };
        l.check_campaign(100, 10).unwrap();
        assert!(
            l.check_campaign(101, 1)
                .unwrap_err()
                .to_string()
                .contains("max_population")
        );
        assert!(
            l.check_campaign(1, 51)
                .unwrap_err()
                .to_string()
                .contains("max_generations")
        );
        assert!(
            l.check_campaign(100, 11)
                .unwrap_err()
                .to_string()
                .contains("max_jobs_per_campaign")
        );
    }
}
