//! Per-generation coordinator time on a store preloaded with millions of evaluations,
//! beside an empty store, on SQLite and PostgreSQL.
//!
//! The same ZDT1 campaign (population 1000, `FLAPFARM_BENCH_GENERATIONS` generations,
//! default 20) runs with `flapfarm run --in-process --workers 2` (the coordinator's
//! campaign driver and store path; ZDT1's evaluations cost next to nothing) on a fresh
//! empty store and on a store preloaded with `FLAPFARM_BENCH_PRELOAD` evaluations
//! (default 10,000,000) of the same simulator version, alternately, with seeds 1, 2, …
//! (`FLAPFARM_BENCH_REPEATS`, default 3). Every generation's cache lookup asks the store
//! for the generation's 1000 genotype hashes, so a lookup whose cost grew with the
//! store would show here. The time per generation is the span of the campaign's
//! `generations` rows (first `started_at` to last `completed_at`) ÷ generations, read
//! back from the store; the process's wall time is printed beside it.
//!
//! The preloaded store is made once ([`flapfarm_tests::preload`]) and kept for the next
//! run: `FLAPFARM_BENCH_DIR/scale-N.db` (default the system temp dir) and the
//! PostgreSQL database `flapfarm_scale_N` next to `DATABASE_URL`'s. Drop them to
//! start afresh. `FLAPFARM_BENCH_BACKENDS=sqlite` (or `postgres`) runs one backend;
//! PostgreSQL needs `DATABASE_URL`.
//!
//! ```sh
//! cargo build --release --bins -p flapfarm-cli -p worker
//! DATABASE_URL=postgres://postgres@127.0.0.1/test cargo bench -p flapfarm-tests --bench store_scale
//! ```

use std::path::PathBuf;
use std::process::{Command, ExitCode};
use std::time::Instant;

use sqlx::Connection;

use flapfarm_tests::campaigns;
use flapfarm_tests::farm::write_config;
use flapfarm_tests::preload::preload;
use flapfarm_tests::testdb::with_database;
use flapfarm_tests::{Error, Result, binary, store};

const POPULATION: u32 = 1000;

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

fn db_error(what: &str, e: sqlx::Error) -> Error {
    Error::Query(format!("{what}: {e}"))
}

/// One backend's pair of stores: the preloaded one, and where fresh empty ones go.
struct Stores {
    backend: &'static str,
    preloaded: String,
    empty: Empty,
}

enum Empty {
    /// SQLite files in this directory.
    Sqlite(PathBuf),
    /// PostgreSQL databases made through this admin URL.
    Postgres(String),
}

impl Empty {
    /// A fresh empty store for run `r`: its URL.
    async fn make(&self, r: usize) -> Result<String> {
        match self {
            Empty::Sqlite(dir) => {
                let path = dir.join(format!("scale-empty-{}-{r}.db", std::process::id()));
                for suffix in ["", "-wal", "-shm"] {
                    let _ = std::fs::remove_file(format!("{}{suffix}", path.display()));
                }
                Ok(path.display().to_string())
            }
            Empty::Postgres(admin) => {
                let name = format!("flapfarm_scale_empty_{}_{r}", std::process::id());
                admin_sql(admin, &format!("CREATE DATABASE {name}")).await?;
                Ok(with_database(admin, &name))
            }
        }
    }

    /// Remove the store of [`Empty::make`].
    async fn remove(&self, url: &str) -> Result<()> {
        match self {
            Empty::Sqlite(_) => {
                for suffix in ["", "-wal", "-shm"] {
                    let _ = std::fs::remove_file(format!("{url}{suffix}"));
                }
                Ok(())
            }
            Empty::Postgres(admin) => {
                let name = url
                    .rsplit('/')
                    .next()
                    .and_then(|n| n.split('?').next())
                    .unwrap_or_default();
                admin_sql(
                    admin,
                    &format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)"),
                )
                .await
            }
        }
    }
}

async fn admin_sql(admin: &str, sql: &str) -> Result<()> {
    let mut c = sqlx::PgConnection::connect(admin)
        .await
        .map_err(|e| db_error("connect to DATABASE_URL", e))?;
    sqlx::raw_sql(sqlx::AssertSqlSafe(sql.to_string()))
        .execute(&mut c)
        .await
        .map(|_| ())
        .map_err(|e| db_error(sql, e))
}

/// One run: process wall seconds and seconds per generation from the store.
struct Timing {
    wall_s: f64,
    per_generation_s: f64,
}

/// Does the store at `url` already hold a preload of `n` evaluations?
fn preloaded(url: &str, n: u64) -> bool {
    store::query(
        url,
        "SELECT COUNT(*) AS n FROM evaluations e JOIN campaigns c \
         ON c.campaign_id = e.campaign_id WHERE c.name = 'preload'",
    )
    .ok()
    .and_then(|rows| rows.first().and_then(|r| r["n"].as_i64()))
    .is_some_and(|have| have as u64 >= n)
}

async fn ensure_preloaded(url: &str, n: u64) -> Result<()> {
    if preloaded(url, n) {
        eprintln!("{url}: preload of {n} evaluations found, reused");
        return Ok(());
    }
    let started = Instant::now();
    let sim_version = nsga::TestProblem::Zdt1.sim_version();
    preload(url, &sim_version, n, POPULATION, true).await?;
    eprintln!(
        "{url}: preloaded {n} evaluations in {:.0} s",
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn sqlite_stores(n: u64, dir: &std::path::Path) -> Stores {
    Stores {
        backend: "SQLite",
        preloaded: dir.join(format!("scale-{n}.db")).display().to_string(),
        empty: Empty::Sqlite(dir.to_path_buf()),
    }
}

async fn postgres_stores(n: u64, admin: &str) -> Result<Stores> {
    let name = format!("flapfarm_scale_{n}");
    let mut c = sqlx::PgConnection::connect(admin)
        .await
        .map_err(|e| db_error("connect to DATABASE_URL", e))?;
    let exists: bool =
        sqlx::query_scalar("SELECT EXISTS (SELECT 1 FROM pg_database WHERE datname = $1)")
            .bind(&name)
            .fetch_one(&mut c)
            .await
            .map_err(|e| db_error("look for the preloaded database", e))?;
    if !exists {
        admin_sql(admin, &format!("CREATE DATABASE {name}")).await?;
    }
    Ok(Stores {
        backend: "PostgreSQL",
        preloaded: with_database(admin, &name),
        empty: Empty::Postgres(admin.to_string()),
    })
}

/// Run the campaign with `seed` on the store at `db`; its timing.
fn run(db: &str, seed: u64, generations: u32) -> Result<Timing> {
    let dir = tempfile::tempdir().map_err(|source| Error::Io {
        what: "create a temp dir".into(),
        source,
    })?;
    let name = format!("scale-{seed}");
    let config = write_config(
        dir.path(),
        &campaigns::zdt1(&name, seed, POPULATION, generations),
    )?;
    let started = Instant::now();
    let out = Command::new(binary("flapfarm"))
        .arg("run")
        .arg(&config)
        .args([
            "--in-process",
            "--json",
            "--workers",
            "2",
            "--db",
            db,
            "--out",
        ])
        .arg(dir.path().join("out"))
        .output()
        .map_err(|source| Error::Io {
            what: "run flapfarm run --in-process".into(),
            source,
        })?;
    let wall_s = started.elapsed().as_secs_f64();
    if !out.status.success() {
        return Err(Error::Process(format!(
            "flapfarm run failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        )));
    }
    let span = if db.starts_with("postgres") {
        "EXTRACT(EPOCH FROM MAX(g.completed_at) - MIN(g.started_at))::float8"
    } else {
        "(julianday(MAX(g.completed_at)) - julianday(MIN(g.started_at))) * 86400.0"
    };
    let rows = store::query(
        db,
        &format!(
            "SELECT {span} AS s, COUNT(*) AS n FROM generations g JOIN campaigns c \
             ON c.campaign_id = g.campaign_id WHERE c.name = '{name}'"
        ),
    )?;
    let seconds = rows[0]["s"].as_f64().unwrap_or(f64::NAN);
    let n = rows[0]["n"].as_i64().unwrap_or(0);
    if n != i64::from(generations) {
        return Err(Error::Process(format!(
            "{db}: {n} generations stored, {generations} expected (a campaign of that name \
             was there before: drop the preloaded store)"
        )));
    }
    Ok(Timing {
        wall_s,
        per_generation_s: seconds / f64::from(generations),
    })
}

async fn section(stores: Stores, n: u64, generations: u32, repeats: usize) -> Result<()> {
    ensure_preloaded(&stores.preloaded, n).await?;
    let (mut empty, mut full) = (Vec::new(), Vec::new());
    for r in 0..repeats {
        // Seeds the preloaded store has not seen (earlier bench runs used 1..).
        let seed = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(r as u64, |d| d.as_secs() * 100 + r as u64);
        let url = stores.empty.make(r).await?;
        let e = run(&url, seed, generations)?;
        stores.empty.remove(&url).await?;
        let f = run(&stores.preloaded, seed, generations)?;
        eprintln!(
            "{} run {r}: empty {:.1} ms/generation ({:.2} s wall), preloaded {:.1} ms/generation ({:.2} s wall)",
            stores.backend,
            e.per_generation_s * 1e3,
            e.wall_s,
            f.per_generation_s * 1e3,
            f.wall_s
        );
        empty.push(e);
        full.push(f);
    }
    let per = |v: &[Timing]| median(v.iter().map(|t| t.per_generation_s).collect());
    let wall = |v: &[Timing]| median(v.iter().map(|t| t.wall_s).collect());
    let ratios: Vec<f64> = empty
        .iter()
        .zip(&full)
        .map(|(e, f)| f.per_generation_s / e.per_generation_s)
        .collect();
    println!(
        "| {} | {:.1} ms ({:.2} s) | {:.1} ms ({:.2} s) | {:.2} |",
        stores.backend,
        per(&empty) * 1e3,
        wall(&empty),
        per(&full) * 1e3,
        wall(&full),
        median(ratios)
    );
    Ok(())
}

async fn main_async() -> Result<()> {
    let n: u64 = env_or("FLAPFARM_BENCH_PRELOAD", 10_000_000);
    let generations: u32 = env_or("FLAPFARM_BENCH_GENERATIONS", 20);
    let repeats: usize = env_or("FLAPFARM_BENCH_REPEATS", 3);
    let backends =
        std::env::var("FLAPFARM_BENCH_BACKENDS").unwrap_or_else(|_| "sqlite,postgres".to_string());
    let dir =
        std::env::var("FLAPFARM_BENCH_DIR").map_or_else(|_| std::env::temp_dir(), PathBuf::from);
    println!(
        "\n### ZDT1 {POPULATION} × {generations}, `flapfarm run --in-process`: time per generation \
         (wall per run), medians of {repeats}\n"
    );
    println!("| backend | empty store | {n} evaluations stored | preloaded ÷ empty |");
    println!("| --- | ---: | ---: | ---: |");
    for b in backends.split(',') {
        match b.trim() {
            "sqlite" => section(sqlite_stores(n, &dir), n, generations, repeats).await?,
            "postgres" => match std::env::var("DATABASE_URL") {
                Ok(admin) if !admin.is_empty() => {
                    section(postgres_stores(n, &admin).await?, n, generations, repeats).await?
                }
                _ => eprintln!("postgres skipped: set DATABASE_URL"),
            },
            other => eprintln!("unknown backend {other:?} (sqlite, postgres)"),
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    // `cargo bench` passes `--bench`; a filter that names no section runs nothing.
    if std::env::args().skip(1).any(|a| !a.starts_with('-')) {
        return ExitCode::SUCCESS;
    }
    let rt = match tokio::runtime::Runtime::new() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("cannot start a runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match rt.block_on(main_async()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("store_scale: {e}");
            ExitCode::FAILURE
        }
    }
}
