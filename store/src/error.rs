//! The store's one error type; [`From<Error> for tonic::Status`](Error) picks the
//! gRPC code where the error is made, so every server maps a store fault the same way.

use thiserror::Error;

/// Result with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong opening, writing or reading the store.
#[derive(Debug, Error)]
pub enum Error {
    /// A request, config or argument is invalid; the message names the field.
    #[error("invalid {field}: {reason}")]
    Invalid {
        /// Which field or argument.
        field: String,
        /// Why, with the allowed range.
        reason: String,
    },
    /// The store's database could not be opened or reached.
    #[error("cannot open the store at {url}: {cause}")]
    StoreOpen {
        /// The URL or path, with any password removed.
        url: String,
        /// What the driver said (shown in the message, so not chained again).
        cause: sqlx::Error,
    },
    /// The store file or directory does not allow writing.
    #[error(
        "the store at {url} is read-only ({cause}); open it with `flapfarm query`, or fix its permissions"
    )]
    StoreReadOnly {
        /// The URL or path.
        url: String,
        /// What the driver said (shown in the message, so not chained again).
        cause: sqlx::Error,
    },
    /// The database's schema was written by a newer flapfarm than this binary.
    #[error(
        "the store's schema is version {database_version}, newer than this binary's {binary_version}; \
         use a flapfarm built with that migration"
    )]
    SchemaTooNew {
        /// Highest migration version recorded in the database.
        database_version: i64,
        /// Highest migration version this binary embeds.
        binary_version: i64,
    },
    /// A read-only open of a store whose schema predates this binary's: its queries would
    /// name columns and views the store does not have yet.
    #[error(
        "the store's schema is version {database_version}, older than this binary's {binary_version}; \
         open it once with a command that writes (`flapfarm run`, `flapfarm coordinator`) to migrate it"
    )]
    SchemaTooOld {
        /// Highest migration version recorded in the database.
        database_version: i64,
        /// Highest migration version this binary embeds.
        binary_version: i64,
    },
    /// Applying the embedded migrations failed.
    #[error("migrating the store failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// The disk, or the SQLite page limit, is full; the failed batch was rolled back.
    #[error("the store is full while {op} (nothing of this batch was written): {cause}")]
    StoreFull {
        /// What the store was doing.
        op: String,
        /// What the driver said (shown in the message, so not chained again).
        cause: sqlx::Error,
    },
    /// A database statement failed; the message is the database's own.
    #[error("store error while {op}: {cause}")]
    Database {
        /// What the store was doing.
        op: String,
        /// What the driver said (shown in the message, so not chained again).
        cause: sqlx::Error,
    },
    /// A statement given to the read-only query path would write, or is not one query.
    #[error("the query path is read-only: {reason}")]
    ReadOnlyQuery {
        /// Why it was refused.
        reason: String,
    },
    /// The database refused a user's query for its role's privileges (a server file, a
    /// table the reader role may not read).
    #[error(
        "the query's database role may not do this ({reason}); user SQL may read only the \
         tables and views of docs/schema.md"
    )]
    QueryDenied {
        /// The database's own message.
        reason: String,
    },
    /// A user's query ran past its statement timeout (or its caller went away) and was
    /// stopped by the database.
    #[error(
        "the query was stopped after {limit_s} s (its statement timeout); narrow it or raise the timeout"
    )]
    QueryTimeout {
        /// The timeout, s.
        limit_s: f64,
    },
    /// The request is well-formed but the system is not in a state to serve it (e.g. a
    /// worker whose simulator version cannot run the campaign).
    #[error("{reason}")]
    Precondition {
        /// Why, with what would make it work.
        reason: String,
    },
    /// A fault inside flapfarm itself (a task that died, a channel closed early, a
    /// server that stopped): not the caller's doing, and worth a bug report.
    #[error("internal error: {reason}")]
    Internal {
        /// What failed.
        reason: String,
    },
    /// A row the caller named does not exist.
    #[error("{what} not found")]
    NotFound {
        /// What was looked for, e.g. `campaign 7`.
        what: String,
    },
    /// The database kept failing with transient faults (a dropped connection, a
    /// restarting server, a busy file) for the whole retry budget.
    #[error(
        "the store was unavailable while {op}: gave up after {attempts} attempt(s) in {waited_s:.1} s \
         (the retry budget, store.retry_budget_s); last error: {cause}"
    )]
    Unavailable {
        /// What the store was doing.
        op: String,
        /// Attempts made.
        attempts: u32,
        /// Time from the first failure to giving up, s.
        waited_s: f64,
        /// The last error (text: it is copied to every request that waited on it).
        cause: String,
    },
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Invalid {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// Whether trying the same thing again may succeed: the database was unreachable,
    /// dropped the connection, is restarting, or lost a serialisation race or a lock.
    pub fn is_transient(&self) -> bool {
        match self {
            Error::Database { cause, .. } => is_transient_sqlx(cause),
            _ => false,
        }
    }

    /// Whether this is a fault of the database (unreachable, full, a statement it
    /// failed) rather than of the request: a campaign that fails for one may be resumed
    /// once the database is well, and will not fail the same way by itself.
    pub fn is_store_fault(&self) -> bool {
        matches!(
            self,
            Error::Database { .. }
                | Error::Unavailable { .. }
                | Error::StoreFull { .. }
                | Error::StoreOpen { .. }
                | Error::StoreReadOnly { .. }
        )
    }

    /// The same error for another caller that waited on the same failed write (the
    /// writer's merged batches, the campaigns whose results it held):
    /// [`Error::Unavailable`] is copied, anything else becomes [`Error::Internal`] text.
    pub fn duplicate(&self) -> Error {
        match self {
            Error::Unavailable {
                op,
                attempts,
                waited_s,
                cause,
            } => Error::Unavailable {
                op: op.clone(),
                attempts: *attempts,
                waited_s: *waited_s,
                cause: cause.clone(),
            },
            other => Error::Internal {
                reason: format!("a merged write failed: {other}"),
            },
        }
    }
}

/// PostgreSQL SQLSTATEs worth another try: serialisation failure, deadlock, the server
/// shutting down or restarting (`admin_shutdown`, `crash_shutdown`, `cannot_connect_now`),
/// too many connections; and class 08, connection exceptions.
const PG_TRANSIENT: [&str; 6] = ["40001", "40P01", "57P01", "57P02", "57P03", "53300"];

/// SQLite's primary result codes `SQLITE_BUSY` and `SQLITE_LOCKED` (extended codes keep
/// them in their low byte).
const SQLITE_TRANSIENT: [i64; 2] = [5, 6];

/// Whether an sqlx error is a transient fault (see [`Error::is_transient`]).
pub(crate) fn is_transient_sqlx(e: &sqlx::Error) -> bool {
    match e {
        // Reset, refused, broken pipe, unexpected EOF: the connection, not the statement.
        sqlx::Error::Io(_) | sqlx::Error::PoolTimedOut => true,
        sqlx::Error::Database(d) => {
            let code = d.code();
            let code = code.as_deref().unwrap_or("");
            if d.try_downcast_ref::<sqlx::sqlite::SqliteError>().is_some() {
                code.parse::<i64>()
                    .is_ok_and(|c| SQLITE_TRANSIENT.contains(&(c & 0xff)))
            } else {
                PG_TRANSIENT.contains(&code) || code.starts_with("08")
            }
        }
        _ => false,
    }
}

impl From<Error> for tonic::Status {
    /// The one place errors become gRPC statuses: the message is the error's sentence.
    fn from(e: Error) -> Self {
        use tonic::Code;
        let code = match &e {
            Error::Invalid { .. } => Code::InvalidArgument,
            Error::Precondition { .. }
            | Error::SchemaTooNew { .. }
            | Error::SchemaTooOld { .. } => Code::FailedPrecondition,
            Error::NotFound { .. } => Code::NotFound,
            Error::ReadOnlyQuery { .. } | Error::QueryDenied { .. } => Code::PermissionDenied,
            Error::StoreFull { .. } => Code::ResourceExhausted,
            Error::QueryTimeout { .. } => Code::DeadlineExceeded,
            Error::StoreReadOnly { .. } | Error::StoreOpen { .. } | Error::Unavailable { .. } => {
                Code::Unavailable
            }
            Error::Database { cause, .. } => match cause {
                // A statement the database itself refused (a user's query): their error.
                sqlx::Error::Database(_) => Code::InvalidArgument,
                sqlx::Error::PoolTimedOut | sqlx::Error::Io(_) | sqlx::Error::PoolClosed => {
                    Code::Unavailable
                }
                _ => Code::Internal,
            },
            Error::Migrate(_) | Error::Internal { .. } => Code::Internal,
        };
        tonic::Status::new(code, e.to_string())
    }
}
