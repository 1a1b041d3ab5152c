//! `flapfarm coordinator [--config FILE] [--listen ADDR] [--db URL]`: a lone
//! coordinator for a cluster.
//!
//! Serves the worker, campaign and query services (plus health and reflection) on
//! `--listen`, over the store at `--db` (a SQLite path, or `postgres://...` so several
//! machines' users can query it). User SQL (`Query`) runs on a small pool of its own,
//! logged in as `--query-db` (default `--db`): on PostgreSQL it refuses to start when
//! that role is privileged (a superuser, a member of pg_read_server_files, ...) unless
//! `[query] allow_privileged_role = true`; `flapfarm db create-reader-role` makes the
//! least-privilege one. Transient database errors are retried for
//! `--store-retry-budget-s` (60 s) before anything fails. `--config` names a TOML file
//! ([`coordinator::config::CoordinatorConfig`]: limits, metrics, `[security]` with TLS and
//! tokens); a flag wins over the file. A non-loopback `--listen` without TLS and tokens
//! is refused unless the file says `insecure = true`. At start it serves health as
//! NOT_SERVING, resumes every unfinished campaign in the store, then reports SERVING
//! and prints one line, `flapfarm coordinator listening on HOST:PORT`, on stdout (so
//! `--listen 127.0.0.1:0` can be used by scripts and tests); logs go to stderr.
//! SIGTERM or Ctrl-C stops it gracefully: running campaigns stay `running` in the
//! store and resume at the next start; workers are asked to drain.

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use flapfarm_rpc::security::{COORDINATOR_ACCESS, ServerSecurity};
use flapfarm_rpc::telemetry::{self, Readiness};

use coordinator::config::{CoordinatorConfig, ServerLimits};
use coordinator::farm::leases::{Holding, LeaseSnapshot};
use coordinator::farm::server::{ServerConfig, check_query_role, not_ready, serve, set_ready};
use coordinator::farm::{Farm, FarmConfig, LeaseConfig, VerifyConfig};
use store::Store;

/// Default `--listen`.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:50051";
/// Default `--db`.
pub const DEFAULT_DB: &str = "flapfarm.db";

/// Arguments of `flapfarm coordinator`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Config file (TOML: listen, db, metrics_listen, [lease], [limits], [security]).
    #[arg(long, env = "FLAPFARM_CONFIG", value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Address to serve on, e.g. 0.0.0.0:50051 or 127.0.0.1:0 (any free port)
    /// [default: 127.0.0.1:50051].
    #[arg(long, value_name = "ADDR")]
    pub listen: Option<String>,
    /// The store: a SQLite path or sqlite:// URL, or postgres://... [default: flapfarm.db].
    #[arg(long, env = "FLAPFARM_DB", value_name = "URL")]
    pub db: Option<String>,
    /// The store as the Query service logs in: on PostgreSQL a least-privilege reader
    /// role (`flapfarm db create-reader-role`) [default: --db].
    #[arg(long, env = "FLAPFARM_QUERY_DB", value_name = "URL")]
    pub query_db: Option<String>,
    /// Retry transient database errors (a dropped connection, a restarting PostgreSQL,
    /// a busy SQLite file) for this long before an operation fails, s [default: 60].
    #[arg(long, value_name = "S", value_parser = retry_budget)]
    pub store_retry_budget_s: Option<f64>,
    /// Serve Prometheus metrics on http://ADDR/metrics (e.g. 0.0.0.0:9100).
    #[arg(long, env = "FLAPFARM_METRICS_LISTEN", value_name = "ADDR")]
    pub metrics_listen: Option<String>,
    /// Serve the web dashboard (read-only over this store) on the metrics port too;
    /// its API calls need the reader role (operator for bench steps) when the
    /// `[security]` section has tokens.
    #[arg(long)]
    pub dashboard: bool,
    /// Leasing and message-size settings of the coordinator.
    #[command(flatten)]
    pub farm: FarmArgs,
}

fn retry_budget(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..=86_400.0).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not a number of seconds in [0, 86400]")),
    }
}

/// Leasing settings shared by `flapfarm coordinator` and `flapfarm run`.
#[derive(Debug, Clone, clap::Args)]
pub struct FarmArgs {
    /// A lease not reported or heartbeated within this many milliseconds expires and
    /// its job returns to the queue (workers heartbeat at a third of it) [default: 10000].
    #[arg(long, value_parser = clap::value_parser!(u64).range(50..=3_600_000))]
    pub lease_timeout_ms: Option<u64>,
    /// Lost leases after which a job is stored as a failed evaluation [default: 3].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=100))]
    pub max_attempts: Option<u32>,
    /// Largest gRPC message accepted or sent, MiB [default: 16].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=1024))]
    pub max_message_mib: Option<u64>,
    /// Backup leases: a worker that is idle at a generation's end also runs the jobs
    /// other workers will reach last, and the first result is stored (`true` or
    /// `false`) [default: true].
    #[arg(long, value_name = "BOOL")]
    pub backup_leases: Option<bool>,
    /// The share of jobs computed a second time, by another worker or the
    /// coordinator, and compared bit for bit; a worker whose result differs is
    /// quarantined [default: 0.02 for `flapfarm coordinator`, 0 for `flapfarm run`].
    #[arg(long, value_name = "SHARE", value_parser = parse_share)]
    pub verify_sample: Option<f64>,
    /// Reuse a cached result a worker computed only once a second computation gave the
    /// same bits (`true` or `false`) [default: true for `flapfarm coordinator`, false
    /// for `flapfarm run`].
    #[arg(long, value_name = "BOOL")]
    pub verify_cache: Option<bool>,
}

impl FarmArgs {
    /// The farm settings, with `verify` where the flags say nothing of verification.
    pub fn farm_config(&self, resume: bool, verify: VerifyConfig) -> FarmConfig {
        let defaults = LeaseConfig::default();
        let verify = VerifyConfig {
            sample: self.verify_sample.unwrap_or(verify.sample),
            cache: self.verify_cache.unwrap_or(verify.cache),
        };
        FarmConfig {
            queue: LeaseConfig {
                lease_timeout: self
                    .lease_timeout_ms
                    .map_or(defaults.lease_timeout, Duration::from_millis),
                max_attempts: self.max_attempts.unwrap_or(defaults.max_attempts),
                backup_leases: self.backup_leases.unwrap_or(defaults.backup_leases),
                ..defaults
            },
            resume,
            verify,
            ..FarmConfig::default()
        }
    }

    /// The server settings (no TLS, no tokens, default limits: for loopback servers).
    pub fn server_config(&self) -> ServerConfig {
        let defaults = ServerLimits::default();
        let limits = ServerLimits {
            max_message_mib: self.max_message_mib.unwrap_or(defaults.max_message_mib),
            ..defaults
        };
        ServerConfig {
            max_message_bytes: limits.max_message_bytes(),
            limits,
            ..ServerConfig::default()
        }
    }

    /// These flags over a config file's `[lease]` and `[limits]`.
    fn over(&self, file: &CoordinatorConfig) -> FarmArgs {
        FarmArgs {
            lease_timeout_ms: self.lease_timeout_ms.or(file.lease.lease_timeout_ms),
            max_attempts: self.max_attempts.or(file.lease.max_attempts),
            max_message_mib: self.max_message_mib.or(Some(file.limits.max_message_mib)),
            backup_leases: self.backup_leases.or(file.lease.backup_leases),
            verify_sample: self.verify_sample,
            verify_cache: self.verify_cache,
        }
    }
}

/// A share in [0, 1], for `--verify-sample`.
fn parse_share(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if (0.0..=1.0).contains(&x) => Ok(x),
        _ => Err(format!("{text:?} is not a share in [0, 1]")),
    }
}

/// The dashboard's routes for the metrics port at `metrics_listen`, with the
/// coordinator's tokens and the farm's live leases. The metrics port is plain HTTP, so
/// on a non-loopback address the exposure rule asks for `insecure = true` (and tokens
/// should be configured).
fn dashboard_routes(
    file: &CoordinatorConfig,
    metrics_listen: &str,
    store: &Store,
    farm: &Farm,
) -> anyhow::Result<dashboard::Router> {
    let addr: std::net::SocketAddr = metrics_listen.parse().with_context(|| {
        format!("--metrics-listen {metrics_listen:?} is not HOST:PORT with an IP address")
    })?;
    let plain_http = flapfarm_rpc::security::ServerSecurityConfig {
        tls_cert: None,
        tls_key: None,
        tls_client_ca: None,
        ..file.security.clone()
    };
    let security = dashboard::DashboardSecurity::load(&plain_http, addr)
        .context("the dashboard on the metrics port")?;
    let farm = farm.clone();
    Ok(dashboard::router(
        dashboard::Dashboard::new(store.clone())
            .with_leases(move || live_farm(farm.lease_snapshot())),
        security.tokens,
    ))
}

/// The lease table as the dashboard shows it.
fn live_farm(s: LeaseSnapshot) -> dashboard::LiveFarm {
    let ms = |d: Duration| u64::try_from(d.as_millis()).unwrap_or(u64::MAX);
    dashboard::LiveFarm {
        pending: s.pending,
        workers: s
            .workers
            .into_iter()
            .map(|w| dashboard::LiveWorker {
                worker_id: w.worker.0,
                name: w.name,
                capacity: w.capacity,
                silent_ms: ms(w.silent_for),
                jobs: w
                    .jobs
                    .into_iter()
                    .map(|j| dashboard::LiveLease {
                        key: j.key.to_string(),
                        attempt: j.attempt,
                        holding: match j.holding {
                            Holding::Lease => "lease",
                            Holding::Backup => "backup",
                            Holding::Reporting => "reporting",
                        },
                        age_ms: j.age.map(ms),
                    })
                    .collect(),
            })
            .collect(),
    }
}

/// Run `flapfarm coordinator`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let file = match &args.config {
        Some(path) => CoordinatorConfig::load(path)?,
        None => CoordinatorConfig::default(),
    };
    let listen = args
        .listen
        .clone()
        .or_else(|| file.listen.clone())
        .unwrap_or_else(|| DEFAULT_LISTEN.to_string());
    let db = args
        .db
        .clone()
        .or_else(|| file.db.clone())
        .unwrap_or_else(|| DEFAULT_DB.to_string());
    let query_db = args
        .query_db
        .clone()
        .or_else(|| file.query.db.clone())
        .unwrap_or_else(|| db.clone());
    let store_options = store::OpenOptions {
        retry_budget_s: args
            .store_retry_budget_s
            .or(file.store.retry_budget_s)
            .unwrap_or(store::retry::DEFAULT_RETRY_BUDGET_S),
        ..store::OpenOptions::default()
    };
    let metrics_listen = args
        .metrics_listen
        .clone()
        .or_else(|| file.metrics_listen.clone());
    let farm_args = args.farm.over(&file);
    let limits = ServerLimits {
        max_message_mib: farm_args.max_message_mib.unwrap_or(16),
        ..file.limits
    };
    limits.validate()?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    rt.block_on(async {
        let listener = tokio::net::TcpListener::bind(&listen)
            .await
            .with_context(|| format!("cannot listen on {listen}"))?;
        let addr = listener
            .local_addr()
            .context("cannot read the bound address")?;
        // Before the store is touched: an exposed server without protection never starts.
        let security = ServerSecurity::load(&file.security, addr, &COORDINATOR_ACCESS)?;
        let store = Store::open_with(&db, &store_options).await?;
        let query_store = Store::open_read_only(&query_db).await?;
        check_query_role(&query_store, file.query.allow_privileged_role).await?;
        let farm = Farm::start(store.clone(), farm_args.farm_config(false, file.verify())).await?;
        let readiness = Readiness::new();
        if let Some(m) = &metrics_listen {
            let (registry, hook) = coordinator::farm::metrics::registry(&farm);
            let extra = match args.dashboard {
                true => Some(dashboard_routes(&file, m, &query_store, &farm)?),
                false => None,
            };
            let bound = telemetry::spawn_metrics_server_with(
                m,
                registry,
                Some(hook),
                readiness.clone(),
                extra,
            )
            .await
            .with_context(|| format!("cannot serve metrics on {m}"))?;
            tracing::info!(%bound, dashboard = args.dashboard, "metrics endpoint");
        } else if args.dashboard {
            anyhow::bail!(
                "--dashboard serves on the metrics port: give --metrics-listen ADDR (or metrics_listen in the config) too"
            );
        }
        let health = not_ready().await;
        let config = ServerConfig {
            max_message_bytes: limits.max_message_bytes(),
            limits,
            security: security.clone(),
            health: Some(health.clone()),
        };
        let f = farm.clone();
        let r = readiness.clone();
        let shutdown = async move {
            flapfarm_rpc::terminated().await;
            tracing::info!(
                "stopping: campaigns stay running in the store and resume at the next start"
            );
            r.set(false);
            telemetry::systemd::notify_stopping();
            f.shutdown();
        };
        let server = tokio::spawn(serve(farm.clone(), query_store, listener, config, shutdown));
        farm.resume_unfinished().await?;
        set_ready(&health).await;
        readiness.set(true);
        telemetry::systemd::notify_ready();
        telemetry::systemd::spawn_watchdog();
        flapfarm_rpc::ready::announce("coordinator", addr);
        let _ = std::io::stdout().flush();
        tracing::info!(
            %addr,
            db = %store::redact_url(&db),
            tls = security.tls_enabled(),
            mutual_tls = security.mutual_tls(),
            tokens = security.tokens_enabled(),
            "coordinator serving"
        );
        server.await.context("the gRPC server task failed")??;
        store.close().await;
        anyhow::Ok(())
    })?;
    Ok(ExitCode::SUCCESS)
}
