//! Least privilege for user SQL on PostgreSQL, end to end: `flapfarm db
//! create-reader-role` makes the role, a `flapfarm coordinator` serves Query as it, and
//! through gRPC a reader cannot read server files or undocumented catalogs, cannot keep
//! an advisory lock, and can read the documented views. A coordinator whose Query role
//! is a superuser refuses to start in one sentence, unless its config opts in.

use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};

use flapfarm_proto::v1;
use flapfarm_tests::binary;
use flapfarm_tests::process::{Coordinator, CoordinatorOptions};
use flapfarm_tests::rpc::Clients;
use flapfarm_tests::testdb::{self, TestDb};
use sqlx::Connection;
use store::Store;
use tonic::Code;

/// A login role of the shared server for one test; dropped with it.
struct Role {
    name: String,
    db_url: String,
}

impl Role {
    fn unique() -> String {
        static N: AtomicU32 = AtomicU32::new(0);
        format!(
            "flapfarm_reader_t{}_{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        )
    }
}

impl Drop for Role {
    fn drop(&mut self) {
        let (db_url, name) = (self.db_url.clone(), self.name.clone());
        let admin = std::env::var("DATABASE_URL").unwrap_or_default();
        let _ = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .expect("a runtime for cleanup");
            rt.block_on(async {
                // Its grants live in the test's database; the role in the cluster.
                if let Ok(mut c) = sqlx::PgConnection::connect(&db_url).await {
                    let sql = format!("DROP OWNED BY {name}");
                    let _ = sqlx::raw_sql(sqlx::AssertSqlSafe(sql))
                        .execute(&mut c)
                        .await;
                }
                if let Ok(mut c) = sqlx::PgConnection::connect(&admin).await {
                    let sql = format!("DROP ROLE IF EXISTS {name}");
                    let _ = sqlx::raw_sql(sqlx::AssertSqlSafe(sql))
                        .execute(&mut c)
                        .await;
                }
            });
        })
        .join();
    }
}

/// `url` logging in as `user` (no password: the test server trusts loopback).
fn as_user(url: &str, user: &str) -> String {
    let (scheme, rest) = url.split_once("://").expect("a URL");
    let host = rest.split_once('@').map_or(rest, |(_, h)| h);
    format!("{scheme}://{user}@{host}")
}

fn coordinator(db: &TestDb, extra: &[&str]) -> flapfarm_tests::Result<Coordinator> {
    let mut options = CoordinatorOptions::new(db.url.clone());
    options.extra_args = extra.iter().map(|s| s.to_string()).collect();
    Coordinator::start(options)
}

async fn query(clients: &mut Clients, sql: &str) -> Result<v1::QueryResponse, tonic::Status> {
    clients
        .query
        .query(v1::QueryRequest {
            sql: sql.into(),
            max_rows: 0,
        })
        .await
        .map(|r| r.into_inner())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(
    not(pg_tests),
    ignore = "needs PostgreSQL: build and run with DATABASE_URL set"
)]
async fn user_sql_runs_as_a_least_privilege_role() {
    let db = testdb::postgres().await;
    let store = Store::open(&db.url).await.expect("open");
    let campaign = testdb::populate(&store).await;
    let role = Role {
        name: Role::unique(),
        db_url: db.url.clone(),
    };

    // The role, made by the documented command.
    let out = Command::new(binary("flapfarm"))
        .args([
            "db",
            "create-reader-role",
            "--db",
            &db.url,
            "--role",
            &role.name,
        ])
        .output()
        .expect("run flapfarm db create-reader-role");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("may SELECT 17 documented tables and views"),
        "{stdout}"
    );
    let reader_url = as_user(&db.url, &role.name);

    // As the server's superuser, without the opt-in: refused, in one sentence.
    let refused = coordinator(&db, &[]).expect_err("a superuser Query role is refused");
    let msg = refused.to_string();
    assert!(msg.contains("privileged (superuser"), "{msg}");
    assert!(msg.contains("allow_privileged_role"), "{msg}");
    assert!(msg.contains("flapfarm db create-reader-role"), "{msg}");

    // As the reader role.
    let served = coordinator(&db, &["--query-db", &reader_url]).expect("served as the reader");
    let mut clients = Clients::connect(&served.url()).await.unwrap();
    let denied = query(&mut clients, "SELECT pg_read_file('/etc/passwd')")
        .await
        .expect_err("a reader cannot read server files");
    assert_eq!(denied.code(), Code::PermissionDenied, "{denied}");
    assert!(denied.message().contains("pg_read_file"), "{denied}");
    assert!(denied.message().contains("docs/schema.md"), "{denied}");
    let catalog = query(&mut clients, "SELECT rolpassword FROM pg_authid")
        .await
        .expect_err("a reader cannot read an undocumented catalog");
    assert_eq!(catalog.code(), Code::PermissionDenied, "{catalog}");

    let count = format!(
        "SELECT count(*) FROM latest_front WHERE campaign_id = {}",
        campaign.0
    );
    let front = query(&mut clients, &count)
        .await
        .expect("a documented view is readable");
    let as_owner = store.query_read_only(&count).await.unwrap();
    let store::Cell::Int(members) = as_owner.rows[0][0] else {
        panic!("{as_owner:?}")
    };
    assert!(members > 0, "the populated store has a front");
    assert_eq!(
        front.rows[0].values[0].kind,
        Some(v1::value::Kind::Integer(members)),
        "{front:?}"
    );

    query(&mut clients, "SELECT pg_advisory_lock(42)")
        .await
        .expect("a query may take an advisory lock for itself");
    let mut other = sqlx::PgConnection::connect(&db.url).await.unwrap();
    let taken: bool = sqlx::query_scalar("SELECT pg_try_advisory_lock(42)")
        .fetch_one(&mut other)
        .await
        .unwrap();
    assert!(taken, "the reader's advisory lock outlived its query");
    drop(served);

    // As the superuser with the opt-in: served.
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("coordinator.toml");
    std::fs::write(&config, "[query]\nallow_privileged_role = true\n").unwrap();
    let opted_in = coordinator(&db, &["--config", &config.to_string_lossy()])
        .expect("served as a superuser with allow_privileged_role");
    let mut clients = Clients::connect(&opted_in.url()).await.unwrap();
    let one = query(&mut clients, "SELECT 1").await.expect("SELECT 1");
    assert_eq!(
        one.rows[0].values[0].kind,
        Some(v1::value::Kind::Integer(1))
    );
}
