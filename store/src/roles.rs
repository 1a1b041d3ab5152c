//! Least privilege for user SQL on PostgreSQL: the reader role the coordinator's Query
//! pool logs in as, and the audit of whatever role it does log in as.
//!
//! The query path is read-only by construction ([`crate::readonly`]), but what a
//! statement may *read* is the database role's business: as a superuser,
//! `SELECT pg_read_file('/etc/passwd')` is a read. A superuser's `SET ROLE` would not
//! help (`RESET ROLE` undoes it), so the Query pool gets a login role of its own
//! ([`Store::create_reader_role`], behind `flapfarm db create-reader-role`) that can
//! SELECT the tables and views `docs/schema.md` documents ([`READER_RELATIONS`]) and
//! nothing else: no superuser or role attributes, no membership of the server-file,
//! program or signal roles, no write privilege, `default_transaction_read_only`, a
//! statement timeout and a connection limit of its own. [`Store::audit_role`] tells
//! the coordinator at start how far the role it was given is from that.
//!
//! SQLite has no roles: who may read the file is the file system's business.

use sqlx::{AssertSqlSafe, Row};

use super::{Pool, Store, db_err};
use crate::{Error, Result};

/// The tables and views a reader may SELECT: those of `docs/schema.md`, and
/// `_sqlx_migrations`, which a reader checks its schema version against.
pub const READER_RELATIONS: [&str; 17] = [
    "campaigns",
    "generations",
    "individuals",
    "evaluations",
    "fronts",
    "workers",
    "transfers",
    "sim_profiles",
    "guided_rounds",
    "guided_picks",
    "campaign_lineage",
    "events",
    "latest_front",
    "hypervolume_by_generation",
    "transfer_gap",
    "guided_round_summary",
    "_sqlx_migrations",
];

/// Predefined roles whose members reach beyond the store: server files and programs,
/// other sessions' backends, every table of the database.
const PRIVILEGED_MEMBERSHIPS: [&str; 6] = [
    "pg_read_server_files",
    "pg_write_server_files",
    "pg_execute_server_program",
    "pg_signal_backend",
    "pg_read_all_data",
    "pg_write_all_data",
];

/// The reader role to create (or bring back to least privilege).
#[derive(Debug, Clone, PartialEq)]
pub struct ReaderRole<'a> {
    /// Its name: lower-case letters, digits and `_`, starting with a letter or `_`, at
    /// most 63 bytes.
    pub name: &'a str,
    /// Its password (`None`: leave it as it is, e.g. for `trust` or certificate auth).
    pub password: Option<&'a str>,
    /// Connections it may hold at once (the coordinator's Query pool needs
    /// [`crate::READ_ONLY_CONNECTIONS`]).
    pub connection_limit: u32,
    /// Its own statement timeout, ms: a bound even for a client that sets none.
    pub statement_timeout_ms: u64,
}

/// How far the role a store is connected as is from a reader's least privilege.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RoleAudit {
    /// The role (`current_user`).
    pub role: String,
    /// What makes it privileged: `superuser`, `createrole`, `replication`,
    /// `bypassrls`, or `member of pg_read_server_files` and the like.
    pub privileged: Vec<String>,
    /// Documented relations it may write (INSERT, UPDATE, DELETE or TRUNCATE).
    pub writable: Vec<String>,
    /// Documented relations it may not SELECT.
    pub unreadable: Vec<String>,
}

/// Check a role name, so that it can be shown and created as it is.
fn check_role_name(name: &str) -> Result<()> {
    let mut chars = name.chars();
    let first_ok = chars
        .next()
        .is_some_and(|c| c.is_ascii_lowercase() || c == '_');
    let rest_ok = chars.all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
    if !(first_ok && rest_ok && name.len() <= 63) {
        return Err(Error::invalid(
            "role",
            format!(
                "{name:?} is not a plain role name (lower-case letters, digits and _, \
                 starting with a letter or _, at most 63 bytes)"
            ),
        ));
    }
    if name.starts_with("pg_") {
        return Err(Error::invalid(
            "role",
            format!("{name:?}: names starting with pg_ are PostgreSQL's own"),
        ));
    }
    Ok(())
}

impl Store {
    /// Create the login role `r` (or bring an existing one back to least privilege) and
    /// grant it SELECT on [`READER_RELATIONS`] of this database, nothing else. Run it as
    /// a role that may create roles and grant on the store's tables (the store's owner
    /// with CREATEROLE, or a superuser); idempotent, and to be run again after an upgrade
    /// that adds or replaces views. How many relations it may read.
    pub async fn create_reader_role(&self, r: &ReaderRole<'_>) -> Result<usize> {
        check_role_name(r.name)?;
        let Pool::Postgres(pool) = &self.pool else {
            return Err(Error::Precondition {
                reason: "SQLite has no database roles: who may read the store is the file \
                         system's business (make the file readable by the readers only)"
                    .into(),
            });
        };
        let op = "creating the reader role";
        let mut tx = pool.begin().await.map_err(|e| db_err(op, e))?;
        let exists: bool =
            sqlx::query_scalar("SELECT EXISTS (SELECT 1 FROM pg_roles WHERE rolname = $1)")
                .bind(r.name)
                .fetch_one(&mut *tx)
                .await
                .map_err(|e| db_err(op, e))?;
        let mut statements = Vec::new();
        if !exists {
            statements.push(quoted(&mut tx, "CREATE ROLE %I", r.name, None).await?);
        }
        let attributes = format!(
            "ALTER ROLE %I WITH LOGIN NOSUPERUSER NOCREATEDB NOCREATEROLE NOREPLICATION \
             NOBYPASSRLS NOINHERIT CONNECTION LIMIT {}{}",
            r.connection_limit.clamp(1, 10_000),
            if r.password.is_some() {
                " PASSWORD %L"
            } else {
                ""
            }
        );
        statements.push(quoted(&mut tx, &attributes, r.name, r.password).await?);
        for setting in [
            format!(
                "ALTER ROLE %I SET statement_timeout = {}",
                r.statement_timeout_ms.clamp(1, i32::MAX as u64)
            ),
            "ALTER ROLE %I SET default_transaction_read_only = on".into(),
            format!(
                "ALTER ROLE %I SET idle_in_transaction_session_timeout = {}",
                r.statement_timeout_ms.clamp(1, i32::MAX as u64)
            ),
        ] {
            statements.push(quoted(&mut tx, &setting, r.name, None).await?);
        }
        for membership in memberships(&mut tx, r.name).await? {
            let sql = format!("REVOKE {} FROM %I", quote_ident(&membership));
            statements.push(quoted(&mut tx, &sql, r.name, None).await?);
        }
        for grant in [
            "REVOKE ALL ON ALL TABLES IN SCHEMA public FROM %I",
            "REVOKE ALL ON ALL SEQUENCES IN SCHEMA public FROM %I",
            "REVOKE ALL ON SCHEMA public FROM %I",
            "GRANT USAGE ON SCHEMA public TO %I",
        ] {
            statements.push(quoted(&mut tx, grant, r.name, None).await?);
        }
        let database: String = sqlx::query_scalar("SELECT current_database()")
            .fetch_one(&mut *tx)
            .await
            .map_err(|e| db_err(op, e))?;
        let connect = format!("GRANT CONNECT ON DATABASE {} TO %I", quote_ident(&database));
        statements.push(quoted(&mut tx, &connect, r.name, None).await?);
        if public_may_create(&mut tx).await? {
            // PostgreSQL before 15 lets every role create objects in `public`.
            statements.push("REVOKE CREATE ON SCHEMA public FROM PUBLIC".into());
        }
        let present = present_relations(&mut tx).await?;
        for rel in &present {
            let sql = format!("GRANT SELECT ON {} TO %I", quote_ident(rel));
            statements.push(quoted(&mut tx, &sql, r.name, None).await?);
        }
        for sql in statements {
            sqlx::raw_sql(AssertSqlSafe(sql))
                .execute(&mut *tx)
                .await
                .map_err(|e| db_err(op, e))?;
        }
        tx.commit().await.map_err(|e| db_err(op, e))?;
        Ok(present.len())
    }

    /// How far the role this store is connected as is from a reader's least privilege
    /// (see [`RoleAudit`]); `None` on SQLite.
    pub async fn audit_role(&self) -> Result<Option<RoleAudit>> {
        let Pool::Postgres(pool) = &self.pool else {
            return Ok(None);
        };
        let op = "auditing the query role";
        let mut conn = pool.acquire().await.map_err(|e| db_err(op, e))?;
        let attrs = sqlx::query(
            "SELECT current_user::text AS role, rolsuper, rolcreaterole, rolreplication, \
             rolbypassrls FROM pg_roles WHERE rolname = current_user",
        )
        .fetch_one(&mut *conn)
        .await
        .map_err(|e| db_err(op, e))?;
        let flag = |c: &str| attrs.try_get::<bool, _>(c).map_err(|e| db_err(op, e));
        let mut privileged = Vec::new();
        for (column, what) in [
            ("rolsuper", "superuser"),
            ("rolcreaterole", "createrole"),
            ("rolreplication", "replication"),
            ("rolbypassrls", "bypassrls"),
        ] {
            if flag(column)? {
                privileged.push(what.to_string());
            }
        }
        let role: String = attrs.try_get("role").map_err(|e| db_err(op, e))?;
        for m in memberships(&mut conn, &role).await? {
            privileged.push(format!("member of {m}"));
        }
        let names: Vec<String> = READER_RELATIONS.iter().map(|s| s.to_string()).collect();
        let with_privilege = |privilege: &'static str, wanted: bool| {
            format!(
                "SELECT n FROM unnest($1::text[]) AS n WHERE to_regclass(n) IS NOT NULL \
                 AND has_table_privilege(current_user, to_regclass(n), '{privilege}') = {wanted} \
                 ORDER BY n"
            )
        };
        let writable: Vec<String> = sqlx::query_scalar(AssertSqlSafe(with_privilege(
            "INSERT, UPDATE, DELETE, TRUNCATE",
            true,
        )))
        .bind(&names)
        .fetch_all(&mut *conn)
        .await
        .map_err(|e| db_err(op, e))?;
        let unreadable: Vec<String> =
            sqlx::query_scalar(AssertSqlSafe(with_privilege("SELECT", false)))
                .bind(&names)
                .fetch_all(&mut *conn)
                .await
                .map_err(|e| db_err(op, e))?;
        Ok(Some(RoleAudit {
            role,
            privileged,
            writable,
            unreadable,
        }))
    }
}

/// `template` with `%I` as the role's name and `%L` as `literal`, quoted by PostgreSQL
/// itself (`format()`), so no name or password is ever spliced into SQL by hand.
async fn quoted(
    conn: &mut sqlx::PgConnection,
    template: &str,
    name: &str,
    literal: Option<&str>,
) -> Result<String> {
    sqlx::query_scalar("SELECT format($1, $2::text, $3::text)")
        .bind(template)
        .bind(name)
        .bind(literal)
        .fetch_one(conn)
        .await
        .map_err(|e| db_err("quoting the reader role's statements", e))
}

/// The name as a quoted SQL identifier, for a [`quoted`] template (so a `%` in it is
/// doubled).
fn quote_ident(name: &str) -> String {
    format!("\"{}\"", name.replace('"', "\"\"")).replace('%', "%%")
}

/// The [`PRIVILEGED_MEMBERSHIPS`] (of this server's version) `role` is a member of.
async fn memberships(conn: &mut sqlx::PgConnection, role: &str) -> Result<Vec<String>> {
    let names: Vec<String> = PRIVILEGED_MEMBERSHIPS
        .iter()
        .map(|s| s.to_string())
        .collect();
    sqlx::query_scalar(
        "SELECT g.rolname::text FROM pg_roles g JOIN pg_roles r ON r.rolname = $2 \
         WHERE g.rolname = ANY($1) AND pg_has_role(r.oid, g.oid, 'MEMBER') ORDER BY 1",
    )
    .bind(&names)
    .bind(role)
    .fetch_all(conn)
    .await
    .map_err(|e| db_err("reading role memberships", e))
}

/// The [`READER_RELATIONS`] this database has.
async fn present_relations(conn: &mut sqlx::PgConnection) -> Result<Vec<String>> {
    let names: Vec<String> = READER_RELATIONS.iter().map(|s| s.to_string()).collect();
    sqlx::query_scalar(
        "SELECT n FROM unnest($1::text[]) AS n WHERE to_regclass(n) IS NOT NULL ORDER BY n",
    )
    .bind(&names)
    .fetch_all(conn)
    .await
    .map_err(|e| db_err("listing the store's relations", e))
}

/// Whether PUBLIC may create objects in schema `public` (the default before
/// PostgreSQL 15).
async fn public_may_create(conn: &mut sqlx::PgConnection) -> Result<bool> {
    sqlx::query_scalar(
        "SELECT COALESCE(bool_or(a.privilege_type = 'CREATE'), false) \
         FROM pg_namespace n, aclexplode(COALESCE(n.nspacl, acldefault('n', n.nspowner))) a \
         WHERE n.nspname = 'public' AND a.grantee = 0",
    )
    .fetch_one(conn)
    .await
    .map_err(|e| db_err("reading schema public's privileges", e))
}

#[cfg(test)]
mod tests {
    use super::check_role_name;

    #[test]
    fn role_names_are_plain_identifiers() {
        for ok in ["flapfarm_reader", "_r", "r2"] {
            check_role_name(ok).unwrap();
        }
        let long = "r".repeat(64);
        for bad in [
            "",
            "Reader",
            "2r",
            "a-b",
            "a\"b",
            "pg_reader",
            long.as_str(),
        ] {
            assert!(check_role_name(bad).is_err(), "{bad:?}");
        }
    }
}
