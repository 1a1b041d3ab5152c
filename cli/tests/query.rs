//! `flapfarm query` end to end: the real binary against a populated store on both
//! backends; output formats, refused writes, database errors, and reading while a
//! writer is ingesting.

use flapfarm_tests::both_backends;
use flapfarm_tests::testdb as store_support;

use std::process::{Command, Output};

use serde_json::Value;
use store::Store;
use store_support::{individual, key, new_campaign, ok_eval, populate};

both_backends!(
    formats,
    writes_are_refused,
    syntax_errors_are_shown,
    a_slow_query_stops_at_the_timeout_flag,
);

fn flapfarm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_flapfarm"))
        .args(args)
        .env_remove("FLAPFARM_DB")
        .output()
        .expect("run flapfarm")
}

fn stdout(o: &Output) -> String {
    assert!(
        o.status.success(),
        "flapfarm failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout.clone()).expect("UTF-8 output")
}

const SQL: &str = "SELECT transfer_id, l_s_n, l_r_n, str, emulated, rig \
                   FROM transfer_gap ORDER BY transfer_id";

async fn formats(url: &str) {
    let store = Store::open(url).await.expect("open");
    populate(&store).await;
    let url = url.to_string();
    let (table, csv, json) = tokio::task::spawn_blocking(move || {
        (
            stdout(&flapfarm(&["query", SQL, "--db", &url])),
            stdout(&flapfarm(&["query", SQL, "--db", &url, "--format", "csv"])),
            stdout(&flapfarm(&["query", SQL, "--db", &url, "--format", "json"])),
        )
    })
    .await
    .expect("join");

    let lines: Vec<&str> = table.lines().collect();
    assert!(
        lines[0].contains("transfer_id") && lines[0].contains("str"),
        "{table}"
    );
    assert!(lines[1].starts_with("---"));
    assert_eq!(lines.len(), 2 + 3 + 1, "{table}");
    assert_eq!(*lines.last().expect("a last line"), "(3 rows)");
    // Aligned: every data line is as long as the rule line (trailing text columns aside).
    let rig_col = lines[0].find("rig").expect("rig column");
    for l in &lines[2..5] {
        assert_eq!(&l[rig_col..rig_col + 5], "rig-a", "{table}");
    }

    let mut rd = csv::Reader::from_reader(csv.as_bytes());
    assert_eq!(
        rd.headers().expect("header").iter().collect::<Vec<_>>(),
        ["transfer_id", "l_s_n", "l_r_n", "str", "emulated", "rig"]
    );
    let recs: Vec<csv::StringRecord> = rd.records().map(|r| r.expect("record")).collect();
    assert_eq!(recs.len(), 3);
    let str_2: f64 = recs[2][3].parse().expect("a number");
    assert!((str_2 + 0.75).abs() < 1e-12);

    let v: Value = serde_json::from_str(&json).expect("JSON output");
    let rows = v.as_array().expect("an array");
    assert_eq!(rows.len(), 3);
    assert_eq!(rows[0]["transfer_id"], 1);
    assert_eq!(rows[1]["l_s_n"], 2.0);
    assert!((rows[1]["str"].as_f64().expect("a number") - 0.05).abs() < 1e-12);
    assert_eq!(rows[2]["rig"], "rig-a");

    // JSON columns come out as JSON.
    let url2 = store.url().to_string();
    let out = tokio::task::spawn_blocking(move || {
        stdout(&flapfarm(&[
            "query",
            "SELECT config_json, NULL AS empty FROM campaigns",
            "--db",
            &url2,
            "--format",
            "json",
        ]))
    })
    .await
    .expect("join");
    let v: Value = serde_json::from_str(&out).expect("JSON output");
    assert_eq!(v[0]["config_json"]["nsga"]["population"], 4);
    assert!(v[0]["empty"].is_null());
}

async fn writes_are_refused(url: &str) {
    let store = Store::open(url).await.expect("open");
    populate(&store).await;
    let url = url.to_string();
    let outs = tokio::task::spawn_blocking(move || {
        [
            "DELETE FROM evaluations",
            "DROP VIEW transfer_gap",
            "PRAGMA query_only=OFF; DELETE FROM evaluations",
            "WITH x AS (SELECT 1) DELETE FROM evaluations",
        ]
        .map(|sql| flapfarm(&["query", sql, "--db", &url]))
    })
    .await
    .expect("join");
    for o in outs {
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("the query path is read-only"), "{err}");
        assert!(o.stdout.is_empty());
    }
    let n = store
        .evaluations_for_generation(store::CampaignId(1), 0)
        .await
        .expect("read");
    assert_eq!(n.len(), 4);
}

async fn syntax_errors_are_shown(url: &str) {
    let _store = Store::open(url).await.expect("open");
    let url = url.to_string();
    let o = tokio::task::spawn_blocking(move || {
        flapfarm(&["query", "SELECT FROM WHERE campaigns", "--db", &url])
    })
    .await
    .expect("join");
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("syntax error"), "{err}");
}

async fn a_slow_query_stops_at_the_timeout_flag(url: &str) {
    let _store = Store::open(url).await.expect("open");
    let url = url.to_string();
    let endless =
        "WITH RECURSIVE c(n) AS (SELECT 1 UNION ALL SELECT n + 1 FROM c) SELECT count(*) FROM c";
    let (slow, commented) = tokio::task::spawn_blocking(move || {
        (
            flapfarm(&["query", endless, "--db", &url, "--timeout-s", "0.5"]),
            flapfarm(&["query", "-- a comment first\nSELECT 42", "--db", &url]),
        )
    })
    .await
    .expect("join");
    let err = String::from_utf8_lossy(&slow.stderr);
    assert!(!slow.status.success());
    assert!(err.contains("stopped after 0.5 s"), "{err}");
    assert!(
        stdout(&commented).contains("42"),
        "SQL starting with -- is not a flag"
    );
}

#[test]
fn a_missing_sqlite_file_is_not_created() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("absent.db");
    let o = flapfarm(&[
        "query",
        "SELECT 1",
        "--db",
        path.to_str().expect("UTF-8 path"),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not found"));
    assert!(!path.exists());
}

/// Queries succeed, and see only whole batches, while a writer keeps ingesting.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn queries_work_while_a_campaign_runs() {
    let db = store_support::sqlite();
    let store = Store::open(&db.url).await.expect("open");
    let c = store
        .create_campaign(&new_campaign("live"))
        .await
        .expect("create");
    let writer = {
        let store = store.clone();
        tokio::spawn(async move {
            for g in 0..40u32 {
                let inds: Vec<_> = (0..200).map(|i| individual(g, i)).collect();
                store
                    .insert_generation_individuals(c, g, &inds)
                    .await
                    .expect("individuals");
                let evals: Vec<_> = (0..200).map(|i| ok_eval(key(c, g, i), 1.0, None)).collect();
                store.ingest_evaluations(&evals).await.expect("ingest");
            }
        })
    };
    let url = db.url.clone();
    let counts = tokio::task::spawn_blocking(move || {
        (0..8)
            .map(|_| {
                let out = stdout(&flapfarm(&[
                    "query",
                    "SELECT COUNT(*) AS n FROM evaluations",
                    "--db",
                    &url,
                    "--format",
                    "csv",
                ]));
                out.lines()
                    .nth(1)
                    .expect("a count")
                    .parse::<u64>()
                    .expect("a number")
            })
            .collect::<Vec<_>>()
    })
    .await
    .expect("join");
    writer.await.expect("writer");
    for n in &counts {
        assert_eq!(n % 200, 0, "a reader saw part of a batch: {counts:?}");
    }
    assert!(counts.windows(2).all(|w| w[0] <= w[1]), "{counts:?}");
}
