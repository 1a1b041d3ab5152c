//! # The results store: one schema on SQLite and PostgreSQL, one API over both
//!
//! Every campaign, generation, individual, evaluation, front, worker, transfer and event
//! lands here. The coordinator is the only writer; users read with `sqlite3`, `psql` or
//! `flapfarm query` through the views documented in `docs/schema.md`.
//!
//! # Layout
//!
//! | module | what it holds |
//! | --- | --- |
//! | [`types`] | newtype ids, status enums, row structs (units in field names) |
//! | `campaigns` | campaigns, generations, individuals, fronts, engine state |
//! | `lineage` | derived campaigns (extensions, forks): a parent's generations copied, the lineage row |
//! | `ingest` | batched, idempotent evaluation ingest; evaluation reads; the cache |
//! | `bench` | workers, transfers (bench jobs), the event log |
//! | `profiles` | simulator profiles (`sim_profiles`) and the measured transfers calibration reads |
//! | `report` | reads behind `flapfarm report`/`transfer`: stats, latest front, HV, transfers |
//! | `dashboard` | reads behind the web dashboard: progress from tallies, designs, keyset pages |
//! | [`readonly`] | the read-only SQL path behind `flapfarm query` |
//! | [`roles`] | PostgreSQL's least-privilege reader role for user SQL, and the audit of a role |
//! | [`retry`] | transient faults (dropped connections, restarts, busy files) retried with backoff |
//! | `stats` | PostgreSQL's planner statistics, refreshed when the store has grown |
//!
//! # Backends
//!
//! [`Store::open`] takes `postgres://...` (or `postgresql://`), `sqlite://path`, or a plain
//! path (created if absent). SQLite runs in WAL mode with `synchronous=NORMAL`
//! (checkpointed every 10,000 pages), foreign keys on and a busy timeout, through a
//! single writer connection; the migrations in
//! `migrations/<backend>/` are embedded in the binary and applied at open. A database
//! whose schema is newer than the binary is refused rather than touched.
//!
//! SQL is written once with `$1`-style binds, which both sqlx drivers accept; the only
//! per-backend text is "now" and the rendering of times (ISO-8601 UTC text on SQLite,
//! `timestamptz` on PostgreSQL), produced by [`Backend`].

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use sqlx::AssertSqlSafe;
use sqlx::migrate::Migrator;
use sqlx::postgres::{PgConnectOptions, PgPool, PgPoolOptions};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};

mod bench;
mod campaigns;
mod dashboard;
mod error;
mod farm;
mod guided;
mod ingest;
mod lineage;
mod profiles;
pub mod readonly;
mod report;
pub mod retry;
pub mod roles;
mod stats;
pub mod types;
mod verification;
pub mod writer;

pub use dashboard::{CampaignOverview, DesignRow, EvaluationBrief, TransferCounts, WorkerActivity};
pub use error::{Error, Result};
pub use eval::JsonText;
pub use farm::{CampaignProgressRow, FrontDetail, FrontRow};
pub use guided::{GuidedPick, GuidedRound, NewGuidedPick, PickStatus};
pub use lineage::{Lineage, LineageKind};
pub use profiles::{MeasuredTransfer, NewProfile, ProfileRow};
pub use readonly::{Cell, QueryOptions, QueryResult};
pub use report::{CampaignStats, HypervolumeRow, LatestFrontRow, TransferGapRow};
pub use types::*;
pub use verification::InvalidatedEvaluation;

/// Migrations for SQLite, embedded at build time.
pub static SQLITE_MIGRATOR: Migrator = sqlx::migrate!("../migrations/sqlite");
/// Migrations for PostgreSQL, embedded at build time.
pub static POSTGRES_MIGRATOR: Migrator = sqlx::migrate!("../migrations/postgres");

/// The store's default location when no URL is given.
pub const DEFAULT_URL: &str = "flapfarm.db";

/// Which database a [`Store`] talks to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// An SQLite file.
    Sqlite,
    /// A PostgreSQL server.
    Postgres,
}

impl Backend {
    /// SQL for "the current time" in the column representation of this backend.
    pub fn now_sql(self) -> &'static str {
        match self {
            Backend::Sqlite => "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')",
            Backend::Postgres => "now()",
        }
    }

    /// SQL rendering the time column `col` as ISO-8601 UTC text with milliseconds.
    pub fn ts_sql(self, col: &str) -> String {
        match self {
            Backend::Sqlite => col.to_string(),
            Backend::Postgres => {
                format!("to_char({col} AT TIME ZONE 'UTC', 'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"')")
            }
        }
    }
}

/// Options for [`Store::open_with`]; [`Default`] is what [`Store::open`] uses.
#[derive(Debug, Clone)]
pub struct OpenOptions {
    /// How long to wait for a connection (PostgreSQL) or a lock (SQLite busy timeout), s.
    /// Default 10.
    pub timeout_s: f64,
    /// SQLite only: cap the file at this many pages (`PRAGMA max_page_count`), to guard
    /// a small disk or to test disk-full behaviour. Default none.
    pub sqlite_max_page_count: Option<u64>,
    /// PostgreSQL only: connections in the pool. Default 8.
    pub pg_max_connections: u32,
    /// How long transient faults (a dropped connection, a restarting server, a busy
    /// file) are retried before an operation fails, s, ≥ 0 ([`retry`]). Default 60.
    pub retry_budget_s: f64,
}

impl Default for OpenOptions {
    fn default() -> Self {
        OpenOptions {
            timeout_s: 10.0,
            sqlite_max_page_count: None,
            pg_max_connections: 8,
            retry_budget_s: retry::DEFAULT_RETRY_BUDGET_S,
        }
    }
}

#[derive(Debug, Clone)]
enum Pool {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

/// The store: a connection pool to one database, SQLite or PostgreSQL. Cheap to clone
/// (the pool is shared).
#[derive(Debug, Clone)]
pub struct Store {
    pool: Pool,
    url: String,
    read_only: bool,
    stats: std::sync::Arc<stats::PlannerStats>,
    /// How long [`Store::retrying`] retries transient faults.
    retry_budget: Duration,
}

/// Run `$body` with `$pool` bound to the backend's pool; the body is compiled once per
/// backend, so it must be valid for both (same SQL with `$n` binds).
macro_rules! with_pool {
    ($store:expr, $pool:ident => $body:expr) => {
        match &$store.pool {
            $crate::Pool::Sqlite($pool) => $body,
            $crate::Pool::Postgres($pool) => $body,
        }
    };
}
pub(crate) use with_pool;

/// Is this URL a PostgreSQL one?
fn is_postgres(url: &str) -> bool {
    url.starts_with("postgres://") || url.starts_with("postgresql://")
}

/// The URL with any password replaced, for messages.
pub fn redact_url(url: &str) -> String {
    if let Some((scheme, rest)) = url.split_once("://")
        && let Some((userinfo, host)) = rest.split_once('@')
        && let Some((user, _password)) = userinfo.split_once(':')
    {
        return format!("{scheme}://{user}:***@{host}");
    }
    url.to_string()
}

/// SQLite connect options from a `sqlite:` URL or a plain path.
fn sqlite_options(url: &str) -> Result<SqliteConnectOptions> {
    if url.starts_with("sqlite:") {
        SqliteConnectOptions::from_str(url).map_err(|source| Error::StoreOpen {
            url: url.to_string(),
            cause: source,
        })
    } else {
        Ok(SqliteConnectOptions::new().filename(url))
    }
}

/// Map an sqlx error to the crate error, recognising a full disk/page limit.
pub(crate) fn db_err(op: &str, source: sqlx::Error) -> Error {
    let full = match &source {
        sqlx::Error::Database(e) => {
            let code = e.code();
            // SQLITE_FULL is 13; PostgreSQL's disk_full is SQLSTATE 53100.
            matches!(code.as_deref(), Some("13") | Some("53100"))
        }
        _ => false,
    };
    if full {
        Error::StoreFull {
            op: op.to_string(),
            cause: source,
        }
    } else {
        Error::Database {
            op: op.to_string(),
            cause: source,
        }
    }
}

/// Is this sqlx error "you may not write here" (SQLITE_READONLY family, or PostgreSQL's
/// read_only_sql_transaction)?
pub(crate) fn is_read_only_error(e: &sqlx::Error) -> bool {
    match e {
        sqlx::Error::Database(d) => {
            let code = d.code();
            let code = code.as_deref().unwrap_or("");
            // SQLite extended codes of SQLITE_READONLY (8) are 8 + 256·k.
            let sqlite_ro = code.parse::<i64>().is_ok_and(|c| c & 0xff == 8);
            sqlite_ro || code == "25006"
        }
        _ => false,
    }
}

/// Connections of a read-only store (the coordinator's pool for user queries): twice a
/// caller's default `max_queries_per_client`, so one caller's slow queries leave
/// connections for everyone else.
pub const READ_ONLY_CONNECTIONS: u32 = 4;

impl Store {
    /// Open (creating and migrating if needed) the store at `url` with default options.
    pub async fn open(url: &str) -> Result<Store> {
        Store::open_with(url, &OpenOptions::default()).await
    }

    /// Open (creating and migrating if needed) the store at `url`.
    pub async fn open_with(url: &str, opts: &OpenOptions) -> Result<Store> {
        let timeout = Duration::from_secs_f64(opts.timeout_s.clamp(0.1, 3600.0));
        let shown = redact_url(url);
        let pool = if is_postgres(url) {
            let connect = PgConnectOptions::from_str(url).map_err(|source| Error::StoreOpen {
                url: shown.clone(),
                cause: source,
            })?;
            let pool = PgPoolOptions::new()
                .max_connections(opts.pg_max_connections.max(1))
                .acquire_timeout(timeout)
                .connect_with(connect)
                .await
                .map_err(|source| Error::StoreOpen {
                    url: shown.clone(),
                    cause: source,
                })?;
            Pool::Postgres(pool)
        } else {
            let mut connect = sqlite_options(url)?
                .create_if_missing(true)
                .journal_mode(SqliteJournalMode::Wal)
                .synchronous(SqliteSynchronous::Normal)
                // Checkpoint every 10,000 WAL pages (≈ 40 MB) instead of 1,000: the
                // group commits rewrite the same few tail pages, and each checkpoint
                // copies and syncs them again.
                .pragma("wal_autocheckpoint", "10000")
                .foreign_keys(true)
                .busy_timeout(timeout);
            if let Some(pages) = opts.sqlite_max_page_count {
                connect = connect.pragma("max_page_count", pages.to_string());
            }
            // One writer connection: SQLite has one writer anyway, and this keeps
            // transactions from racing to upgrade their locks.
            let pool = SqlitePoolOptions::new()
                .max_connections(1)
                // The connection is in this process: a ping before every use is a
                // round trip to its thread for nothing (SQLite reports a broken file on
                // the statement itself).
                .test_before_acquire(false)
                .acquire_timeout(timeout)
                .connect_with(connect)
                .await
                .map_err(|source| {
                    if is_read_only_error(&source) {
                        Error::StoreReadOnly {
                            url: shown.clone(),
                            cause: source,
                        }
                    } else {
                        Error::StoreOpen {
                            url: shown.clone(),
                            cause: source,
                        }
                    }
                })?;
            Pool::Sqlite(pool)
        };
        let store = Store {
            pool,
            url: shown,
            read_only: false,
            stats: Default::default(),
            retry_budget: Duration::try_from_secs_f64(opts.retry_budget_s.clamp(0.0, 86_400.0))
                .unwrap_or(Duration::ZERO),
        };
        store.check_writable().await?;
        store.migrate().await?;
        if let Pool::Postgres(pool) = &store.pool {
            stats::refresh_if_stale(pool, &store.stats).await?;
        }
        Ok(store)
    }

    /// Open an existing store for reading only ([`READ_ONLY_CONNECTIONS`] connections): SQLite with `mode=ro` and
    /// `PRAGMA query_only=ON` (never created, readable while a writer runs, thanks to
    /// WAL); PostgreSQL with `default_transaction_read_only=on`. No migration is run.
    pub async fn open_read_only(url: &str) -> Result<Store> {
        let shown = redact_url(url);
        let timeout = Duration::from_secs(10);
        let pool = if is_postgres(url) {
            let connect = PgConnectOptions::from_str(url)
                .map_err(|source| Error::StoreOpen {
                    url: shown.clone(),
                    cause: source,
                })?
                .options([("default_transaction_read_only", "on")]);
            let pool = PgPoolOptions::new()
                .max_connections(READ_ONLY_CONNECTIONS)
                .acquire_timeout(timeout)
                .connect_with(connect)
                .await
                .map_err(|source| Error::StoreOpen {
                    url: shown.clone(),
                    cause: source,
                })?;
            Pool::Postgres(pool)
        } else {
            let connect = sqlite_options(url)?
                .read_only(true)
                .create_if_missing(false)
                .pragma("query_only", "ON")
                .busy_timeout(timeout);
            let file = connect.get_filename();
            if file != Path::new(":memory:") && !file.exists() {
                return Err(Error::NotFound {
                    what: format!("store file {}", file.display()),
                });
            }
            let pool = SqlitePoolOptions::new()
                .max_connections(READ_ONLY_CONNECTIONS)
                .acquire_timeout(timeout)
                .connect_with(connect)
                .await
                .map_err(|source| Error::StoreOpen {
                    url: shown.clone(),
                    cause: source,
                })?;
            Pool::Sqlite(pool)
        };
        let store = Store {
            pool,
            url: shown,
            read_only: true,
            stats: Default::default(),
            retry_budget: Duration::from_secs_f64(retry::DEFAULT_RETRY_BUDGET_S),
        };
        store.refuse_an_older_schema().await?;
        Ok(store)
    }

    /// A reader cannot migrate: refuse a store whose schema predates this binary's, in
    /// one sentence, rather than fail later on a column it does not have yet.
    async fn refuse_an_older_schema(&self) -> Result<()> {
        let binary_version = self.binary_schema_version();
        match self.database_schema_version().await? {
            Some(database_version) if database_version < binary_version => {
                Err(Error::SchemaTooOld {
                    database_version,
                    binary_version,
                })
            }
            _ => Ok(()),
        }
    }

    /// Which backend this store talks to.
    pub fn backend(&self) -> Backend {
        match self.pool {
            Pool::Sqlite(_) => Backend::Sqlite,
            Pool::Postgres(_) => Backend::Postgres,
        }
    }

    /// The URL it was opened with (password removed).
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Whether it was opened with [`Store::open_read_only`].
    pub fn is_read_only(&self) -> bool {
        self.read_only
    }

    /// Close the pool, waiting for connections to finish (SQLite checkpoints its WAL).
    pub async fn close(&self) {
        with_pool!(self, pool => pool.close().await)
    }

    /// The highest migration version embedded in this binary for this backend.
    pub fn binary_schema_version(&self) -> i64 {
        self.migrator().iter().map(|m| m.version).max().unwrap_or(0)
    }

    fn migrator(&self) -> &'static Migrator {
        match self.pool {
            Pool::Sqlite(_) => &SQLITE_MIGRATOR,
            Pool::Postgres(_) => &POSTGRES_MIGRATOR,
        }
    }

    /// The highest migration version recorded in the database (`None` if never migrated).
    pub async fn database_schema_version(&self) -> Result<Option<i64>> {
        let exists_sql = match self.backend() {
            Backend::Sqlite => {
                "SELECT COUNT(*) FROM sqlite_master WHERE type = 'table' AND name = '_sqlx_migrations'"
            }
            Backend::Postgres => {
                "SELECT COUNT(*) FROM pg_catalog.pg_tables \
                 WHERE schemaname = current_schema() AND tablename = '_sqlx_migrations'"
            }
        };
        with_pool!(self, pool => {
            let n: i64 = sqlx::query_scalar(exists_sql)
                .fetch_one(pool)
                .await
                .map_err(|e| db_err("reading the schema version", e))?;
            if n == 0 {
                return Ok(None);
            }
            sqlx::query_scalar("SELECT MAX(version) FROM _sqlx_migrations WHERE success")
                .fetch_one(pool)
                .await
                .map_err(|e| db_err("reading the schema version", e))
        })
    }

    /// SQLite: prove the file can be written (a read-only file, directory or `mode=ro`
    /// URL would otherwise only fail at the first write) by rewriting `user_version`.
    async fn check_writable(&self) -> Result<()> {
        let Pool::Sqlite(pool) = &self.pool else {
            return Ok(());
        };
        let probe = async {
            let v: i64 = sqlx::query_scalar("PRAGMA user_version")
                .fetch_one(pool)
                .await?;
            sqlx::query(AssertSqlSafe(format!("PRAGMA user_version = {v}")))
                .execute(pool)
                .await
        };
        probe.await.map(|_| ()).map_err(|source| {
            if is_read_only_error(&source) {
                Error::StoreReadOnly {
                    url: self.url.clone(),
                    cause: source,
                }
            } else {
                db_err("checking the store is writable", source)
            }
        })
    }

    /// Refuse a newer schema, then apply the embedded migrations.
    async fn migrate(&self) -> Result<()> {
        let binary_version = self.binary_schema_version();
        if let Some(database_version) = self.database_schema_version().await?
            && database_version > binary_version
        {
            return Err(Error::SchemaTooNew {
                database_version,
                binary_version,
            });
        }
        let migrator = self.migrator();
        let result = with_pool!(self, pool => migrator.run(pool).await);
        result.map_err(|e| match e {
            sqlx::migrate::MigrateError::Execute(source) if is_read_only_error(&source) => {
                Error::StoreReadOnly {
                    url: self.url.clone(),
                    cause: source,
                }
            }
            other => Error::Migrate(other),
        })
    }

    /// SQLite's `PRAGMA integrity_check` (`"ok"` when sound); PostgreSQL has no
    /// equivalent and always answers `"ok"` after a trivial query succeeds.
    pub async fn integrity_check(&self) -> Result<String> {
        match &self.pool {
            Pool::Sqlite(pool) => {
                let rows: Vec<String> = sqlx::query_scalar("PRAGMA integrity_check")
                    .fetch_all(pool)
                    .await
                    .map_err(|e| db_err("checking integrity", e))?;
                Ok(rows.join("; "))
            }
            Pool::Postgres(pool) => {
                sqlx::query("SELECT 1")
                    .execute(pool)
                    .await
                    .map_err(|e| db_err("checking integrity", e))?;
                Ok("ok".to_string())
            }
        }
    }
}

/// Convert a stored non-negative `BIGINT` to `u32`, naming the column otherwise.
pub(crate) fn to_u32(column: &str, v: i64) -> Result<u32> {
    u32::try_from(v).map_err(|_| {
        Error::invalid(
            column,
            format!("stored value {v} is outside 0..=4294967295"),
        )
    })
}
