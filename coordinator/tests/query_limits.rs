//! Reads that cannot hurt the service, over real gRPC on 127.0.0.1:0: a client firing
//! twelve endless queries gets two running (each stopped at the statement timeout,
//! `DEADLINE_EXCEEDED`) and ten refused at once (`RESOURCE_EXHAUSTED`), while another
//! client's `SELECT 1` is answered at once.

use std::time::{Duration, Instant};

use coordinator::config::ServerLimits;
use coordinator::farm::server::{ServerConfig, serve};
use coordinator::farm::{Farm, FarmConfig};
use flapfarm_proto::v1;
use flapfarm_proto::v1::query_service_client::QueryServiceClient;
use store::Store;
use tonic::Code;
use tonic::transport::Channel;

const ENDLESS: &str =
    "WITH RECURSIVE c(n) AS (SELECT 1 UNION ALL SELECT n + 1 FROM c) SELECT count(*) FROM c";

async fn channel(url: &str) -> Channel {
    flapfarm_tests::rpc::connect(url, Duration::from_secs(5))
        .await
        .unwrap_or_else(|e| panic!("{e}"))
}

async fn query(ch: Channel, sql: &str) -> Result<v1::QueryResponse, tonic::Status> {
    let req = v1::QueryRequest {
        sql: sql.into(),
        max_rows: 0,
    };
    QueryServiceClient::new(ch)
        .query(req)
        .await
        .map(|r| r.into_inner())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_queries_neither_block_others_nor_outlive_their_timeout() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("farm.db").to_string_lossy().into_owned();
    let farm = Farm::start(Store::open(&db).await.unwrap(), FarmConfig::default())
        .await
        .unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let config = ServerConfig {
        limits: ServerLimits {
            query_timeout_ms: 1500,
            ..ServerLimits::default()
        },
        ..ServerConfig::default()
    };
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(serve(
        farm.clone(),
        Store::open_read_only(&db).await.unwrap(),
        listener,
        config,
        async move {
            let _ = stopped.await;
        },
    ));

    // One client (one connection), twelve endless queries at once.
    let greedy = channel(&url).await;
    let started = Instant::now();
    let slow: Vec<_> = (0..12)
        .map(|_| tokio::spawn(query(greedy.clone(), ENDLESS)))
        .collect();
    tokio::time::sleep(Duration::from_millis(300)).await;

    // Another client is served at once.
    let other = channel(&url).await;
    let asked = Instant::now();
    let one = query(other, "SELECT 1").await.expect("SELECT 1");
    assert_eq!(
        one.rows[0].values[0].kind,
        Some(v1::value::Kind::Integer(1))
    );
    assert!(
        asked.elapsed() < Duration::from_secs(1),
        "{:?}",
        asked.elapsed()
    );

    let mut codes = Vec::new();
    for q in slow {
        codes.push(q.await.unwrap().expect_err("an endless query").code());
    }
    let took = started.elapsed();
    let timed_out = codes
        .iter()
        .filter(|c| **c == Code::DeadlineExceeded)
        .count();
    let refused = codes
        .iter()
        .filter(|c| **c == Code::ResourceExhausted)
        .count();
    assert_eq!((timed_out, refused), (2, 10), "{codes:?}");
    assert!(
        took < Duration::from_secs(10),
        "the slow queries took {took:?}"
    );

    farm.shutdown();
    let _ = stop.send(());
    let _ = server.await;
}
