//! The read-only SQL path behind `flapfarm query`.
//!
//! Read-only by construction, in three layers:
//! 1. the statement is checked to be exactly one statement starting with `SELECT`,
//!    `WITH`, `VALUES`, `EXPLAIN` or `TABLE` (comments and quoted text are skipped), so
//!    `DROP ...`, `PRAGMA query_only=OFF; ...`, `ATTACH ...` and multi-statement strings
//!    are refused before they reach the database;
//! 2. the connection cannot write: SQLite is opened with `mode=ro` and
//!    `PRAGMA query_only=ON`; PostgreSQL runs the statement inside `BEGIN READ ONLY`
//!    (rolled back afterwards), after PostgreSQL itself has confirmed it is a single
//!    statement by preparing it;
//! 3. a write that passes layer 1 (e.g. `WITH d AS (DELETE ... RETURNING *) SELECT ...`)
//!    is refused by the database, and reported as read-only, not as a generic error.
//!
//! What a statement may read is the database role's business: on PostgreSQL the
//! coordinator's query pool logs in as a reader role ([`crate::roles`]), and what that
//! role may not do (`pg_read_file`, an undocumented table) is [`Error::QueryDenied`].
//!
//! A user's query cannot hurt the service: every statement has a timeout
//! ([`QueryOptions::timeout`]; on SQLite a progress handler interrupts it, on PostgreSQL
//! `SET LOCAL statement_timeout`), a query whose future is dropped (its client's
//! deadline passed, or it went away) is interrupted at once on SQLite, and on PostgreSQL
//! the connection is reset around every user query (advisory locks released, settings
//! reset, temporary tables dropped) so nothing a query leaves behind reaches the next.
//!
//! Results are typed: integers, reals, text, NULL, JSON (PostgreSQL `json`/`jsonb`
//! columns, and on SQLite text in a column whose name ends in `_json`), booleans.

use std::time::{Duration, Instant};

use serde_json::Value;
use sqlx::postgres::PgRow;
use sqlx::sqlite::SqliteRow;
use sqlx::{AssertSqlSafe, Column, Executor, Row, SqlSafeStr, TypeInfo, ValueRef};

use super::{Pool, Store, db_err, is_read_only_error};
use crate::error::{Error, Result};

/// One value of a query result.
#[derive(Debug, Clone, PartialEq)]
pub enum Cell {
    /// SQL NULL.
    Null,
    /// An integer.
    Int(i64),
    /// A real number (may be non-finite on PostgreSQL).
    Real(f64),
    /// A boolean (PostgreSQL).
    Bool(bool),
    /// Text (times are text too).
    Text(String),
    /// A JSON value.
    Json(Value),
    /// Bytes (shown as hex).
    Blob(Vec<u8>),
}

/// A query's result: column names and rows of cells.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct QueryResult {
    /// Column names, in order.
    pub columns: Vec<String>,
    /// Rows, each with one cell per column.
    pub rows: Vec<Vec<Cell>>,
}

/// How a user's query may run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct QueryOptions {
    /// Read at most this many rows (all with `None`); the result says whether there
    /// were more.
    pub max_rows: Option<usize>,
    /// Stop the statement after this long (`None`: no limit, for trusted callers).
    pub timeout: Option<Duration>,
}

/// How often (in SQLite virtual-machine instructions) the progress handler looks at
/// the deadline: often enough to stop within milliseconds, rarely enough to cost
/// nothing measurable.
const PROGRESS_OPS: i32 = 10_000;

/// What PostgreSQL runs around every user query so a pooled connection carries nothing
/// of one query into the next. Sent as one simple-protocol batch (no prepared
/// statements, which `DISCARD ALL` would also drop from under sqlx's cache).
const PG_RESET: &str = "SELECT pg_advisory_unlock_all(); RESET ALL; DISCARD TEMP";

/// Statement kinds the query path accepts.
const READ_KEYWORDS: [&str; 5] = ["SELECT", "WITH", "VALUES", "EXPLAIN", "TABLE"];

/// Statement kinds of SQLite and PostgreSQL that are not reads: a query starting with
/// one is refused as a write ([`Error::ReadOnlyQuery`], PERMISSION_DENIED); a query
/// starting with any other word is not SQL (a syntax error, INVALID_ARGUMENT).
const NON_READ_KEYWORDS: [&str; 50] = [
    "ABORT",
    "ALTER",
    "ANALYSE",
    "ANALYZE",
    "ATTACH",
    "BEGIN",
    "CALL",
    "CHECKPOINT",
    "CLOSE",
    "CLUSTER",
    "COMMENT",
    "COMMIT",
    "COPY",
    "CREATE",
    "DEALLOCATE",
    "DECLARE",
    "DELETE",
    "DETACH",
    "DISCARD",
    "DO",
    "DROP",
    "END",
    "EXECUTE",
    "FETCH",
    "GRANT",
    "IMPORT",
    "INSERT",
    "LISTEN",
    "LOAD",
    "LOCK",
    "MERGE",
    "MOVE",
    "NOTIFY",
    "PRAGMA",
    "PREPARE",
    "REASSIGN",
    "REFRESH",
    "REINDEX",
    "RELEASE",
    "REPLACE",
    "RESET",
    "REVOKE",
    "ROLLBACK",
    "SAVEPOINT",
    "SECURITY",
    "SET",
    "SHOW",
    "START",
    "TRUNCATE",
    "UPDATE",
];

/// Check `sql` is one statement that starts like a read. This is layer 1 of 3: a
/// convenience that gives a clear message; the database enforces read-only anyway.
/// What is not a read (a write's keyword, a second statement) is
/// [`Error::ReadOnlyQuery`]; what is not SQL at all (an empty statement, an unknown first
/// word, unterminated quotes or comments) is [`Error::Invalid`] naming `sql`, as a syntax
/// error the database finds is.
pub fn check_read_statement(sql: &str) -> Result<()> {
    let refuse = |reason: String| Err(Error::ReadOnlyQuery { reason });
    let syntax = |reason: String| Err(Error::invalid("sql", reason));
    let bytes = sql.as_bytes();
    let mut i = 0;
    let mut first_word: Option<String> = None;
    let mut ended = false; // saw a top-level `;`
    while i < bytes.len() {
        let c = bytes[i];
        if c == b'-' && bytes.get(i + 1) == Some(&b'-') {
            while i < bytes.len() && bytes[i] != b'\n' {
                i += 1;
            }
            continue;
        }
        if c == b'/' && bytes.get(i + 1) == Some(&b'*') {
            match sql[i + 2..].find("*/") {
                Some(end) => i += 2 + end + 2,
                None => return syntax("unterminated /* comment".into()),
            }
            continue;
        }
        if c.is_ascii_whitespace() {
            i += 1;
            continue;
        }
        if ended {
            return refuse("only one statement is accepted; remove what follows the `;`".into());
        }
        match c {
            b'\'' | b'"' | b'`' | b'[' => {
                let close = if c == b'[' { b']' } else { c };
                i += 1;
                loop {
                    match bytes.get(i) {
                        None => return syntax("unterminated quoted text".into()),
                        Some(&b) if b == close => {
                            // a doubled quote is an escaped quote
                            if close != b']' && bytes.get(i + 1) == Some(&close) {
                                i += 2;
                                continue;
                            }
                            i += 1;
                            break;
                        }
                        Some(_) => i += 1,
                    }
                }
            }
            b'$' => {
                // PostgreSQL dollar quoting: $tag$ ... $tag$
                let tag_end = sql[i + 1..]
                    .find(|ch: char| !(ch.is_ascii_alphanumeric() || ch == '_'))
                    .map(|n| i + 1 + n);
                match tag_end {
                    Some(t)
                        if bytes[t] == b'$'
                            && !sql[i + 1..t].starts_with(|ch: char| ch.is_ascii_digit()) =>
                    {
                        let tag = &sql[i..=t];
                        match sql[t + 1..].find(tag) {
                            Some(end) => i = t + 1 + end + tag.len(),
                            None => return syntax("unterminated dollar-quoted text".into()),
                        }
                    }
                    _ => i += 1,
                }
            }
            b';' => {
                ended = true;
                i += 1;
            }
            _ if c.is_ascii_alphabetic() || c == b'_' => {
                let start = i;
                while i < bytes.len() && (bytes[i].is_ascii_alphanumeric() || bytes[i] == b'_') {
                    i += 1;
                }
                if first_word.is_none() {
                    first_word = Some(sql[start..i].to_ascii_uppercase());
                }
            }
            _ => {
                if first_word.is_none() {
                    return syntax(format!(
                        "a query starts with one of {}",
                        READ_KEYWORDS.join(", ")
                    ));
                }
                i += 1;
            }
        }
    }
    match first_word {
        None => syntax("the statement is empty".into()),
        Some(w) if READ_KEYWORDS.contains(&w.as_str()) => Ok(()),
        Some(w) if NON_READ_KEYWORDS.contains(&w.as_str()) => refuse(format!(
            "{w} statements are not accepted; only a single {} statement",
            READ_KEYWORDS.join("/")
        )),
        Some(w) => syntax(format!(
            "syntax error at {w:?}: a query starts with one of {}",
            READ_KEYWORDS.join(", ")
        )),
    }
}

/// Map a database error of the query path: writes become [`Error::ReadOnlyQuery`], the
/// rest keep the database's own message.
fn query_err(e: sqlx::Error) -> Error {
    if is_read_only_error(&e) {
        Error::ReadOnlyQuery {
            reason: format!("the database refused a write ({e})"),
        }
    } else if is_permission_error(&e) {
        Error::QueryDenied {
            reason: e
                .as_database_error()
                .map_or_else(|| e.to_string(), |d| d.message().to_string()),
        }
    } else {
        db_err("running the query", e)
    }
}

/// Whether the database refused a statement for the role's privileges (PostgreSQL's
/// `insufficient_privilege`, SQLSTATE 42501).
fn is_permission_error(e: &sqlx::Error) -> bool {
    e.as_database_error()
        .and_then(|d| d.code())
        .is_some_and(|c| c == "42501")
}

impl Store {
    /// Run one read-only SQL statement and return its typed result. See the module doc
    /// for how writes are made impossible. Works on any store, but `flapfarm query` opens
    /// it with [`Store::open_read_only`].
    pub async fn query_read_only(&self, sql: &str) -> Result<QueryResult> {
        Ok(self.query_read_only_rows(sql, None).await?.0)
    }

    /// [`Store::query_read_only`] that reads at most `max_rows` rows of the result (all
    /// with `None`) and says whether there were more: the rows past the limit are never
    /// held in memory, so a query over a large table costs what it returns.
    pub async fn query_read_only_rows(
        &self,
        sql: &str,
        max_rows: Option<usize>,
    ) -> Result<(QueryResult, bool)> {
        self.query_read_only_with(
            sql,
            QueryOptions {
                max_rows,
                timeout: None,
            },
        )
        .await
    }

    /// [`Store::query_read_only_rows`] with a statement timeout: a user's query.
    pub async fn query_read_only_with(
        &self,
        sql: &str,
        opts: QueryOptions,
    ) -> Result<(QueryResult, bool)> {
        check_read_statement(sql)?;
        let timed_out = |e: Error| match (e, opts.timeout) {
            (Error::Database { cause, .. }, Some(limit)) if is_timeout_error(&cause) => {
                Error::QueryTimeout {
                    limit_s: limit.as_secs_f64(),
                }
            }
            (e, _) => e,
        };
        match &self.pool {
            Pool::Sqlite(pool) => {
                let mut conn = pool.acquire().await.map_err(query_err)?;
                let interrupt = Interrupt::arm(&mut conn, opts.timeout).await?;
                let result = self.sqlite_query(&mut conn, sql, opts.max_rows).await;
                interrupt.disarm(&mut conn).await;
                result.map_err(timed_out)
            }
            Pool::Postgres(pool) => {
                let mut conn = pool.acquire().await.map_err(query_err)?;
                pg_reset(&mut conn).await?;
                let result = pg_query(&mut conn, sql, opts).await;
                // A connection that cannot be reset must not serve another query.
                if pg_reset(&mut conn).await.is_err() {
                    conn.close_on_drop();
                }
                result.map_err(timed_out)
            }
        }
    }

    async fn sqlite_query(
        &self,
        conn: &mut sqlx::pool::PoolConnection<sqlx::Sqlite>,
        sql: &str,
        max_rows: Option<usize>,
    ) -> Result<(QueryResult, bool)> {
        {
            // Belt and braces on a writable store too.
            sqlx::query("PRAGMA query_only = ON")
                .execute(&mut **conn)
                .await
                .map_err(query_err)?;
            let result =
                first_rows(sqlx::query(AssertSqlSafe(sql)).fetch(&mut **conn), max_rows).await;
            let reset = sqlx::query(if self.read_only {
                "PRAGMA query_only = ON"
            } else {
                "PRAGMA query_only = OFF"
            })
            .execute(&mut **conn)
            .await;
            let (rows, truncated) = result.map_err(query_err)?;
            reset.map_err(query_err)?;
            let columns = sqlite_columns(conn, sql, &rows).await?;
            Ok((
                QueryResult {
                    rows: rows.iter().map(|r| sqlite_cells(r, &columns)).collect(),
                    columns,
                },
                truncated,
            ))
        }
    }
}

/// Run a user's `sql` on PostgreSQL in a read-only transaction with its timeout.
async fn pg_query(
    conn: &mut sqlx::pool::PoolConnection<sqlx::Postgres>,
    sql: &str,
    opts: QueryOptions,
) -> Result<(QueryResult, bool)> {
    let max_rows = opts.max_rows;
    let mut tx = sqlx::Connection::begin(&mut **conn)
        .await
        .map_err(query_err)?;
    sqlx::query("SET TRANSACTION READ ONLY")
        .execute(&mut *tx)
        .await
        .map_err(query_err)?;
    if let Some(t) = opts.timeout {
        // SET LOCAL: it ends with the transaction. Integers only, not user text.
        let ms = t.as_millis().clamp(1, i32::MAX as u128);
        sqlx::raw_sql(AssertSqlSafe(format!("SET LOCAL statement_timeout = {ms}")))
            .execute(&mut *tx)
            .await
            .map_err(query_err)?;
    }
    // Preparing proves to PostgreSQL's own parser that this is one statement
    // ("cannot insert multiple commands into a prepared statement").
    let described = (&mut *tx)
        .describe(AssertSqlSafe(sql).into_sql_str())
        .await
        .map_err(query_err)?;
    let columns: Vec<String> = described
        .columns()
        .iter()
        .map(|c| c.name().to_string())
        .collect();
    // The simple protocol returns every value as text, whatever its type.
    let (rows, truncated): (Vec<PgRow>, bool) =
        first_rows(sqlx::raw_sql(AssertSqlSafe(sql)).fetch(&mut *tx), max_rows)
            .await
            .map_err(query_err)?;
    tx.rollback().await.map_err(query_err)?;
    let mut out = Vec::with_capacity(rows.len());
    for r in &rows {
        out.push(pg_cells(r)?);
    }
    Ok((QueryResult { columns, rows: out }, truncated))
}

/// Reset a PostgreSQL connection of the query pool (see [`PG_RESET`]).
async fn pg_reset(conn: &mut sqlx::pool::PoolConnection<sqlx::Postgres>) -> Result<()> {
    sqlx::raw_sql(PG_RESET)
        .execute(&mut **conn)
        .await
        .map_err(|e| db_err("resetting the query connection", e))?;
    Ok(())
}

/// Whether the database stopped a statement for its timeout or an interrupt (SQLite
/// `SQLITE_INTERRUPT`, PostgreSQL `query_canceled`).
fn is_timeout_error(e: &sqlx::Error) -> bool {
    match e {
        sqlx::Error::Database(d) => {
            matches!(d.code().as_deref(), Some("9") | Some("57014"))
                || d.message().contains("interrupted")
        }
        _ => false,
    }
}

/// The SQLite progress handler that stops a user's statement at its deadline, or at
/// once when the query's future is dropped (the flag is raised by `Drop`).
struct Interrupt {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl Interrupt {
    async fn arm(
        conn: &mut sqlx::pool::PoolConnection<sqlx::Sqlite>,
        timeout: Option<Duration>,
    ) -> Result<Interrupt> {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let deadline = timeout.map(|t| Instant::now() + t);
        let flag = stop.clone();
        let mut handle = conn
            .lock_handle()
            .await
            .map_err(|e| db_err("setting the query's timeout", e))?;
        handle.set_progress_handler(PROGRESS_OPS, move || {
            !(flag.load(std::sync::atomic::Ordering::Relaxed)
                || deadline.is_some_and(|d| Instant::now() >= d))
        });
        Ok(Interrupt { stop })
    }

    /// The query ended: remove the handler so the connection serves others unlimited.
    async fn disarm(self, conn: &mut sqlx::pool::PoolConnection<sqlx::Sqlite>) {
        let removed = match conn.lock_handle().await {
            Ok(mut handle) => {
                handle.remove_progress_handler();
                true
            }
            Err(_) => false,
        };
        // A connection whose handler cannot be removed must not serve again.
        if !removed {
            conn.close_on_drop();
        }
    }
}

impl Drop for Interrupt {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
    }
}

/// The first `max_rows` rows of `stream` (all with `None`), and whether it had more.
/// The stream is dropped after the row past the limit, so the rest is never decoded.
async fn first_rows<R>(
    mut stream: impl tokio_stream::Stream<Item = std::result::Result<R, sqlx::Error>> + Unpin,
    max_rows: Option<usize>,
) -> std::result::Result<(Vec<R>, bool), sqlx::Error> {
    use tokio_stream::StreamExt;
    let mut rows = Vec::new();
    while let Some(row) = stream.next().await {
        if max_rows.is_some_and(|m| rows.len() >= m) {
            return Ok((rows, true));
        }
        rows.push(row?);
    }
    Ok((rows, false))
}

/// Column names of an SQLite result (from the rows, or by describing when empty).
async fn sqlite_columns(
    conn: &mut sqlx::pool::PoolConnection<sqlx::Sqlite>,
    sql: &str,
    rows: &[SqliteRow],
) -> Result<Vec<String>> {
    if let Some(r) = rows.first() {
        return Ok(r.columns().iter().map(|c| c.name().to_string()).collect());
    }
    let d = (&mut **conn)
        .describe(AssertSqlSafe(sql).into_sql_str())
        .await
        .map_err(query_err)?;
    Ok(d.columns().iter().map(|c| c.name().to_string()).collect())
}

fn sqlite_cells(r: &SqliteRow, columns: &[String]) -> Vec<Cell> {
    (0..r.len())
        .map(|i| {
            let Ok(v) = r.try_get_raw(i) else {
                return Cell::Null;
            };
            if v.is_null() {
                return Cell::Null;
            }
            // The value's own storage class, not the column's declared type.
            let kind = v.type_info().name().to_ascii_uppercase();
            let is_json = columns.get(i).is_some_and(|c| c.ends_with("_json"));
            match kind.as_str() {
                "INTEGER" | "BOOLEAN" => {
                    r.try_get::<i64, _>(i).map(Cell::Int).unwrap_or(Cell::Null)
                }
                "REAL" => r.try_get::<f64, _>(i).map(Cell::Real).unwrap_or(Cell::Null),
                "BLOB" => r
                    .try_get::<Vec<u8>, _>(i)
                    .map(Cell::Blob)
                    .unwrap_or(Cell::Null),
                _ => match r.try_get::<String, _>(i) {
                    Ok(s) if is_json => match serde_json::from_str(&s) {
                        Ok(j) => Cell::Json(j),
                        Err(_) => Cell::Text(s),
                    },
                    Ok(s) => Cell::Text(s),
                    Err(_) => Cell::Null,
                },
            }
        })
        .collect()
}

fn pg_cells(r: &PgRow) -> Result<Vec<Cell>> {
    let mut cells = Vec::with_capacity(r.len());
    for (i, col) in r.columns().iter().enumerate() {
        let v = r.try_get_raw(i).map_err(query_err)?;
        if v.is_null() {
            cells.push(Cell::Null);
            continue;
        }
        let text = v.as_str().map_err(|e| Error::Database {
            op: "decoding a query result".into(),
            cause: sqlx::Error::Decode(e),
        })?;
        let ty = col.type_info().name().to_ascii_uppercase();
        let cell = match ty.as_str() {
            "INT2" | "INT4" | "INT8" | "SMALLINT" | "INT" | "INTEGER" | "BIGINT" | "OID" => text
                .parse()
                .map(Cell::Int)
                .unwrap_or_else(|_| Cell::Text(text.into())),
            "FLOAT4" | "FLOAT8" | "REAL" | "DOUBLE PRECISION" | "NUMERIC" => text
                .parse::<f64>()
                .map(Cell::Real)
                .unwrap_or_else(|_| Cell::Text(text.into())),
            "BOOL" | "BOOLEAN" => Cell::Bool(text == "t"),
            "JSON" | "JSONB" => serde_json::from_str(text)
                .map(Cell::Json)
                .unwrap_or_else(|_| Cell::Text(text.into())),
            _ => Cell::Text(text.into()),
        };
        cells.push(cell);
    }
    Ok(cells)
}
