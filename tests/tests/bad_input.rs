//! Bad input over real gRPC: every malformed or misdirected request gets a clear status
//! naming what is wrong, the coordinator keeps serving, and nothing is stored wrongly.
//!
//! Each test starts its own coordinator with no workers; where jobs are needed, the test
//! itself plays the worker (register, lease) with the generated client.

use flapfarm_proto::PROTOCOL_VERSION;
use flapfarm_proto::v1;
use flapfarm_tests::campaigns;
use flapfarm_tests::farm::Farm;
use flapfarm_tests::rpc::{Clients, reflection_services};
use flapfarm_tests::store;
use flapfarm_tests::zdt::zdt1;
use tonic::Code;
use tonic_health::pb::health_check_response::ServingStatus;

/// A coordinator without checked jobs: these tests report results by hand and read them
/// back at once, while a checked job's first result is only an opinion (that path is
/// `tests/tests/verification.rs`'s).
fn lone_coordinator() -> Farm {
    Farm::start_with_args(0, None, None, &["--verify-sample", "0"]).expect("coordinator")
}

/// Assert `result` is an error with `code` whose message mentions every one of `words`.
#[track_caller]
fn assert_status<T: std::fmt::Debug>(result: Result<T, tonic::Status>, code: Code, words: &[&str]) {
    match result {
        Ok(v) => panic!("expected {code:?}, got Ok({v:?})"),
        Err(s) => {
            assert_eq!(s.code(), code, "wrong code for {s:?}");
            for w in words {
                assert!(
                    s.message().contains(w),
                    "the {code:?} message {:?} does not name {w:?}",
                    s.message()
                );
            }
        }
    }
}

async fn register(clients: &mut Clients, sim_version: &str, name: &str) -> v1::RegisterResponse {
    clients
        .workers
        .register(v1::RegisterRequest {
            protocol_version: PROTOCOL_VERSION,
            sim_version: sim_version.into(),
            capacity: 2,
            hostname: "localhost".into(),
            name: name.into(),
            problems: Vec::new(),
        })
        .await
        .expect("register")
        .into_inner()
}

async fn lease(clients: &mut Clients, worker_id: i64, max_jobs: u32) -> v1::LeaseResponse {
    clients
        .workers
        .lease(v1::LeaseRequest {
            worker_id,
            max_jobs,
            wait_ms: 10_000,
        })
        .await
        .expect("lease")
        .into_inner()
}

/// The ZDT1 result of a leased job, as a worker would report it.
fn result_of(job: &v1::Job) -> v1::JobResult {
    let x = match &job.task {
        Some(v1::job::Task::TestProblem(t)) => t.x.clone(),
        other => panic!("not a test-problem job: {other:?}"),
    };
    let f = zdt1(&x).expect("non-empty x");
    v1::JobResult {
        key: job.key,
        attempt: job.attempt,
        wall_time_ms: 0.01,
        outcome: Some(v1::job_result::Outcome::Objectives(v1::Objectives {
            values: f.to_vec(),
        })),
    }
}

fn key_sql(k: &v1::JobKey) -> String {
    format!(
        "campaign_id = {} AND generation = {} AND idx = {}",
        k.campaign_id, k.generation, k.index
    )
}

async fn submit_small(clients: &mut Clients) -> v1::Campaign {
    clients
        .submit(&campaigns::zdt1("bad-input", 3, 8, 3))
        .await
        .expect("submit a valid campaign")
}

#[tokio::test]
async fn health_is_serving_and_reflection_lists_the_services() {
    let farm = lone_coordinator();
    let mut clients = farm.clients().await.expect("connect");
    assert_eq!(
        clients.health().await.expect("health"),
        ServingStatus::Serving
    );
    let mut services = reflection_services(clients.channel.clone())
        .await
        .expect("reflection");
    services.sort();
    // Exactly what the coordinator serves: not BenchService (the bench-agent's), which
    // it would answer UNIMPLEMENTED.
    assert_eq!(
        services,
        [
            "flapfarm.v1.CampaignService",
            "flapfarm.v1.QueryService",
            "flapfarm.v1.TransferService",
            "flapfarm.v1.WorkerService",
            "grpc.health.v1.Health",
            "grpc.reflection.v1.ServerReflection",
        ]
    );
}

#[tokio::test]
async fn bad_configs_are_invalid_argument_naming_the_field() {
    let farm = lone_coordinator();
    let mut clients = farm.clients().await.expect("connect");
    let good = campaigns::zdt1("bad-config", 1, 8, 3);
    let cases: [(String, &[&str]); 4] = [
        ("name = \"x\"\nseed = [unclosed".into(), &["TOML"]),
        (
            good.replace("generations = 3", "generations = 3\nflavour = 2"),
            &["flavour"],
        ),
        (
            good.replace("population_size = 8", "population_size = 2"),
            &["population_size"],
        ),
        (
            good.replace("name = \"zdt1\"", "name = \"zdt99\""),
            &["zdt99"],
        ),
    ];
    for (config, words) in cases {
        let r = clients
            .campaigns
            .submit_campaign(v1::SubmitCampaignRequest {
                config_toml: config.clone(),
            })
            .await;
        match r {
            Err(s) if s.code() == Code::InvalidArgument => {
                let msg = s.message().to_lowercase();
                assert!(
                    words.iter().any(|w| msg.contains(&w.to_lowercase())),
                    "message {:?} names none of {words:?} for config:\n{config}",
                    s.message()
                );
            }
            other => panic!("expected INVALID_ARGUMENT for:\n{config}\ngot {other:?}"),
        }
    }
    // Nothing was stored for any of them.
    let n = store::scalar(&farm.db, "SELECT COUNT(*) FROM campaigns").expect("count");
    assert_eq!(n, 0, "a refused config left a campaign behind");
    assert_eq!(
        clients.health().await.expect("health"),
        ServingStatus::Serving
    );
}

#[tokio::test]
async fn unknown_campaign_ids_are_not_found() {
    let farm = lone_coordinator();
    let mut clients = farm.clients().await.expect("connect");
    let id = 987_654;
    let c = &mut clients.campaigns;
    assert_status(
        c.get_campaign(v1::GetCampaignRequest { campaign_id: id })
            .await,
        Code::NotFound,
        &["987654"],
    );
    assert_status(
        c.get_front(v1::GetFrontRequest {
            campaign_id: id,
            generation: None,
        })
        .await,
        Code::NotFound,
        &["987654"],
    );
    assert_status(
        c.cancel_campaign(v1::CancelCampaignRequest { campaign_id: id })
            .await,
        Code::NotFound,
        &["987654"],
    );
    let watch = c
        .watch_campaign(v1::WatchCampaignRequest { campaign_id: id })
        .await;
    match watch {
        Err(s) => assert_eq!(s.code(), Code::NotFound, "{s:?}"),
        Ok(r) => {
            // A server may fail the stream's first message instead of the call.
            let mut stream = r.into_inner();
            let first = stream.message().await;
            match first {
                Err(s) => assert_eq!(s.code(), Code::NotFound, "{s:?}"),
                Ok(m) => panic!("WatchCampaign of an unknown id streamed {m:?}"),
            }
        }
    }
}

#[tokio::test]
async fn an_oversized_request_is_refused_cleanly_and_the_server_stays_up() {
    let farm = lone_coordinator();
    let mut clients = farm.clients().await.expect("connect");
    // 32 MiB: past tonic's 4 MiB default and any sane configured limit.
    let huge = format!("name = \"big\"\n# {}\n", "x".repeat(32 << 20));
    let r = clients
        .campaigns
        .submit_campaign(v1::SubmitCampaignRequest { config_toml: huge })
        .await;
    // RESOURCE_EXHAUSTED, as the gRPC spec has it for a message over the limit (tonic
    // itself says OUT_OF_RANGE), naming the method and the setting.
    assert_status(
        r,
        Code::ResourceExhausted,
        &["SubmitCampaign", "too large", "limits.max_message_mib"],
    );
    assert_eq!(
        clients.health().await.expect("health after"),
        ServingStatus::Serving
    );
    // A response over the limit (one 18 MB cell; the limit is 16 MiB) is refused the
    // same way, and the server keeps serving.
    let r = clients
        .query
        .query(v1::QueryRequest {
            sql: "SELECT hex(zeroblob(9000000)) AS big".into(),
            max_rows: 0,
        })
        .await;
    assert_status(
        r,
        Code::ResourceExhausted,
        &[
            "Query",
            "response would be too large",
            "limits.max_message_mib",
        ],
    );
    assert_eq!(
        clients
            .health()
            .await
            .expect("health after the big response"),
        ServingStatus::Serving
    );
    // And a normal request still works on a fresh connection.
    let mut again = farm.clients().await.expect("reconnect");
    submit_small(&mut again).await;
    assert_eq!(
        store::scalar(&farm.db, "SELECT COUNT(*) FROM campaigns").expect("count"),
        1
    );
}

#[tokio::test]
async fn malformed_worker_requests_are_invalid_argument_naming_the_field() {
    let farm = lone_coordinator();
    let mut clients = farm.clients().await.expect("connect");
    let campaign = submit_small(&mut clients).await;
    let me = register(&mut clients, &campaign.sim_version, "malformed").await;
    let w = &mut clients.workers;
    assert_status(
        w.lease(v1::LeaseRequest {
            worker_id: me.worker_id,
            max_jobs: 0,
            wait_ms: 0,
        })
        .await,
        Code::InvalidArgument,
        &["max_jobs"],
    );
    assert_status(
        w.register(v1::RegisterRequest {
            protocol_version: PROTOCOL_VERSION,
            sim_version: campaign.sim_version.clone(),
            capacity: 0,
            hostname: "h".into(),
            name: "zero".into(),
            problems: Vec::new(),
        })
        .await,
        Code::InvalidArgument,
        &["capacity"],
    );
    assert_status(
        w.report(v1::ReportRequest {
            worker_id: me.worker_id,
            results: vec![v1::JobResult {
                key: None,
                attempt: 1,
                wall_time_ms: 1.0,
                outcome: Some(v1::job_result::Outcome::Objectives(v1::Objectives {
                    values: vec![0.5, 0.5],
                })),
            }],
        })
        .await,
        Code::InvalidArgument,
        &["key"],
    );
    assert_eq!(
        store::scalar(&farm.db, "SELECT COUNT(*) FROM evaluations").expect("count"),
        0
    );
}

#[tokio::test]
async fn a_wrong_protocol_is_failed_precondition_and_unknown_workers_not_found() {
    let farm = lone_coordinator();
    let mut clients = farm.clients().await.expect("connect");
    let w = &mut clients.workers;
    assert_status(
        w.register(v1::RegisterRequest {
            protocol_version: PROTOCOL_VERSION + 41,
            sim_version: "whatever".into(),
            capacity: 1,
            hostname: "h".into(),
            name: "future".into(),
            problems: Vec::new(),
        })
        .await,
        Code::FailedPrecondition,
        &[&(PROTOCOL_VERSION + 41).to_string()],
    );
    let ghost = 424_242;
    assert_status(
        w.lease(v1::LeaseRequest {
            worker_id: ghost,
            max_jobs: 1,
            wait_ms: 0,
        })
        .await,
        Code::NotFound,
        &["424242"],
    );
    assert_status(
        w.heartbeat(v1::HeartbeatRequest { worker_id: ghost }).await,
        Code::NotFound,
        &["424242"],
    );
    assert_status(
        w.report(v1::ReportRequest {
            worker_id: ghost,
            results: vec![],
        })
        .await,
        Code::NotFound,
        &["424242"],
    );
    assert_status(
        w.drain(v1::DrainRequest { worker_id: ghost }).await,
        Code::NotFound,
        &["424242"],
    );
}

#[tokio::test]
async fn results_for_jobs_not_leased_to_the_reporter_are_rejected_and_not_stored() {
    let farm = lone_coordinator();
    let mut clients = farm.clients().await.expect("connect");
    let campaign = submit_small(&mut clients).await;
    let a = register(&mut clients, &campaign.sim_version, "holder").await;
    let b = register(&mut clients, &campaign.sim_version, "intruder").await;
    assert_ne!(a.worker_id, b.worker_id);
    let leased = lease(&mut clients, a.worker_id, 3).await;
    assert!(!leased.jobs.is_empty(), "no jobs leased");
    let results: Vec<v1::JobResult> = leased.jobs.iter().map(result_of).collect();

    // B reports A's jobs: all rejected, nothing stored.
    let r = clients
        .workers
        .report(v1::ReportRequest {
            worker_id: b.worker_id,
            results: results.clone(),
        })
        .await
        .expect("report")
        .into_inner();
    assert_eq!(r.accepted, 0, "{r:?}");
    assert_eq!(r.rejected.len(), results.len(), "{r:?}");
    for res in &results {
        let k = res.key.as_ref().expect("key");
        let n = store::scalar(
            &farm.db,
            &format!("SELECT COUNT(*) FROM evaluations WHERE {}", key_sql(k)),
        )
        .expect("count");
        assert_eq!(n, 0, "an intruder's result was stored for {k:?}");
    }

    // A stale attempt and a job that does not exist: rejected too.
    let mut stale = results[0].clone();
    stale.attempt += 1;
    let mut unknown = results[0].clone();
    if let Some(k) = unknown.key.as_mut() {
        k.generation = 999;
    }
    let r = clients
        .workers
        .report(v1::ReportRequest {
            worker_id: a.worker_id,
            results: vec![stale, unknown],
        })
        .await
        .expect("report")
        .into_inner();
    assert_eq!((r.accepted, r.rejected.len()), (0, 2), "{r:?}");

    // The holder's report is accepted, a repeat is a duplicate, and the intruder's
    // late copy changes nothing.
    let r = clients
        .workers
        .report(v1::ReportRequest {
            worker_id: a.worker_id,
            results: results.clone(),
        })
        .await
        .expect("report")
        .into_inner();
    assert_eq!(r.accepted as usize, results.len(), "{r:?}");
    let r = clients
        .workers
        .report(v1::ReportRequest {
            worker_id: a.worker_id,
            results: results.clone(),
        })
        .await
        .expect("report")
        .into_inner();
    assert_eq!(
        (r.accepted, r.duplicates as usize),
        (0, results.len()),
        "{r:?}"
    );
    let r = clients
        .workers
        .report(v1::ReportRequest {
            worker_id: b.worker_id,
            results: results.clone(),
        })
        .await
        .expect("report")
        .into_inner();
    assert_eq!(r.accepted, 0, "{r:?}");
    for res in &results {
        let k = res.key.as_ref().expect("key");
        let rows = store::query(
            &farm.db,
            &format!(
                "SELECT worker_id, status, objectives_json FROM evaluations WHERE {}",
                key_sql(k)
            ),
        )
        .expect("rows");
        assert_eq!(rows.len(), 1, "{k:?}: {rows:?}");
        assert_eq!(rows[0]["status"], "ok");
        assert_eq!(
            rows[0]["worker_id"], a.worker_id,
            "{k:?}: stored for the wrong worker"
        );
        let stored: Vec<f64> = rows[0]["objectives_json"]
            .as_array()
            .map(|a| a.iter().filter_map(serde_json::Value::as_f64).collect())
            .unwrap_or_default();
        let sent = match &res.outcome {
            Some(v1::job_result::Outcome::Objectives(o)) => o.values.clone(),
            _ => Vec::new(),
        };
        assert_eq!(stored, sent, "{k:?}");
    }
    assert_eq!(
        clients.health().await.expect("health"),
        ServingStatus::Serving
    );
}

#[tokio::test]
async fn the_query_service_is_read_only() {
    let farm = lone_coordinator();
    let mut clients = farm.clients().await.expect("connect");
    submit_small(&mut clients).await;
    let ok = clients
        .query
        .query(v1::QueryRequest {
            sql: "SELECT COUNT(*) AS n FROM campaigns".into(),
            max_rows: 10,
        })
        .await
        .expect("select")
        .into_inner();
    assert_eq!(ok.columns, vec!["n".to_string()]);
    assert_eq!(
        ok.rows[0].values[0].kind,
        Some(v1::value::Kind::Integer(1)),
        "{ok:?}"
    );
    assert!(!ok.truncated);
    // max_rows cuts the result and says so; past the largest allowed is refused.
    let series = "WITH RECURSIVE n(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM n \
                  WHERE i < 50000) SELECT i FROM n";
    let cut = clients
        .query
        .query(v1::QueryRequest {
            sql: series.into(),
            max_rows: 7,
        })
        .await
        .expect("limited select")
        .into_inner();
    assert_eq!(cut.rows.len(), 7);
    assert_eq!(
        cut.rows[6].values[0].kind,
        Some(v1::value::Kind::Integer(7))
    );
    assert!(cut.truncated);
    let all = clients
        .query
        .query(v1::QueryRequest {
            sql: series.into(),
            max_rows: 50_000,
        })
        .await
        .expect("whole select")
        .into_inner();
    assert_eq!((all.rows.len(), all.truncated), (50_000, false));
    assert_status(
        clients
            .query
            .query(v1::QueryRequest {
                sql: series.into(),
                max_rows: 2_000_000,
            })
            .await,
        Code::InvalidArgument,
        &["max_rows"],
    );
    assert_status(
        clients
            .query
            .query(v1::QueryRequest {
                sql: "DELETE FROM campaigns".into(),
                max_rows: 10,
            })
            .await,
        Code::PermissionDenied,
        &[],
    );
    assert_status(
        clients
            .query
            .query(v1::QueryRequest {
                sql: "SELECT FROM WHERE nonsense".into(),
                max_rows: 10,
            })
            .await,
        Code::InvalidArgument,
        &[],
    );
    assert_eq!(
        store::scalar(&farm.db, "SELECT COUNT(*) FROM campaigns").expect("count"),
        1,
        "the DELETE went through"
    );
}

/// A codec that sends and receives raw bytes, to put what no generated client would
/// send on the wire.
#[derive(Default)]
struct RawCodec;

struct RawBytes;

impl tonic::codec::Encoder for RawBytes {
    type Item = Vec<u8>;
    type Error = tonic::Status;

    fn encode(
        &mut self,
        item: Vec<u8>,
        dst: &mut tonic::codec::EncodeBuf<'_>,
    ) -> Result<(), tonic::Status> {
        prost::bytes::BufMut::put_slice(dst, &item);
        Ok(())
    }
}

impl tonic::codec::Decoder for RawBytes {
    type Item = Vec<u8>;
    type Error = tonic::Status;

    fn decode(
        &mut self,
        src: &mut tonic::codec::DecodeBuf<'_>,
    ) -> Result<Option<Vec<u8>>, tonic::Status> {
        let mut v = vec![0; prost::bytes::Buf::remaining(src)];
        prost::bytes::Buf::copy_to_slice(src, &mut v);
        Ok(Some(v))
    }
}

impl tonic::codec::Codec for RawCodec {
    type Encode = Vec<u8>;
    type Decode = Vec<u8>;
    type Encoder = RawBytes;
    type Decoder = RawBytes;

    fn encoder(&mut self) -> RawBytes {
        RawBytes
    }

    fn decoder(&mut self) -> RawBytes {
        RawBytes
    }
}

/// Send `body` as the request message of `method` (`/package.Service/Method`).
async fn raw_call(
    channel: tonic::transport::Channel,
    method: &'static str,
    body: Vec<u8>,
) -> Result<Vec<u8>, tonic::Status> {
    let mut grpc = tonic::client::Grpc::new(channel);
    grpc.ready()
        .await
        .map_err(|e| tonic::Status::unavailable(e.to_string()))?;
    let path = tonic::codegen::http::uri::PathAndQuery::from_static(method);
    Ok(grpc
        .unary(tonic::Request::new(body), path, RawCodec)
        .await?
        .into_inner())
}

#[tokio::test]
async fn undecodable_requests_and_invalid_utf8_are_invalid_argument() {
    let farm = lone_coordinator();
    let mut clients = farm.clients().await.expect("connect");
    // Field 1 (sql / config_toml / ...) declared 5 bytes long, 1 byte sent.
    let truncated = vec![0x0a, 0x05, b'S'];
    // Field 1 as a string of bytes that are not UTF-8.
    let not_utf8 = vec![0x0a, 0x02, 0xff, 0xfe];
    // Field 1 with wire type 7, which does not exist.
    let bad_wire_type = vec![0x0f, 0x00];
    // (Register's field 1 is a number, so there the first two are wire-type errors.)
    for method in [
        "/flapfarm.v1.QueryService/Query",
        "/flapfarm.v1.CampaignService/SubmitCampaign",
        "/flapfarm.v1.WorkerService/Register",
        "/flapfarm.v1.TransferService/RecordTransfer",
    ] {
        for (what, body) in [
            ("truncated", &truncated),
            ("not UTF-8", &not_utf8),
            ("a bad wire type", &bad_wire_type),
        ] {
            let status = raw_call(clients.channel.clone(), method, body.clone())
                .await
                .expect_err(what);
            assert_eq!(
                status.code(),
                Code::InvalidArgument,
                "{method} with {what}: {status:?}"
            );
            assert!(
                status.message().starts_with(method)
                    && status.message().contains("not a valid protobuf message"),
                "{method} with {what}: {:?}",
                status.message()
            );
        }
    }
    // The server keeps serving, and a well-formed request still works.
    submit_small(&mut clients).await;
}

#[tokio::test]
async fn a_toml_error_on_a_5_kb_line_is_a_short_invalid_argument() {
    let farm = lone_coordinator();
    let mut clients = farm.clients().await.expect("connect");
    let config = format!(
        "{}name = \"{}\" oops = 1\n",
        campaigns::zdt1("long-line", 3, 8, 3),
        "n".repeat(5_000)
    );
    let status = clients
        .campaigns
        .submit_campaign(v1::SubmitCampaignRequest {
            config_toml: config,
        })
        .await
        .expect_err("a TOML syntax error");
    assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
    let m = status.message();
    assert!(m.contains("TOML parse error at line"), "{m}");
    assert!(m.len() < 1_000, "{} bytes: {m}", m.len());
}

#[tokio::test]
async fn a_config_over_the_size_limit_is_refused_naming_it() {
    let farm = lone_coordinator();
    let mut clients = farm.clients().await.expect("connect");
    let config = format!(
        "{}# {}\n",
        campaigns::zdt1("padded", 3, 8, 3),
        "x".repeat(300 * 1024)
    );
    assert_status(
        clients
            .campaigns
            .submit_campaign(v1::SubmitCampaignRequest {
                config_toml: config,
            })
            .await,
        Code::InvalidArgument,
        &["config_toml", "max_config_kib = 256 KiB"],
    );
    assert_eq!(
        store::scalar(&farm.db, "SELECT COUNT(*) FROM campaigns").expect("count"),
        0
    );
}

#[tokio::test]
async fn large_stored_configs_do_not_break_the_default_list() {
    // A coordinator that accepts 10 MiB configs, with the default 16 MiB messages: two
    // such configs in one ListCampaigns answer would exceed the message limit.
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("coordinator.toml");
    std::fs::write(&path, "[limits]\nmax_config_kib = 16384\n").expect("write config");
    let farm = Farm::start_with_args(0, None, None, &["--config", &path.display().to_string()])
        .expect("coordinator");
    let mut clients = farm.clients().await.expect("connect");
    let mut large = Vec::new();
    for name in ["large-a", "large-b"] {
        let config = format!(
            "{}# {}\n",
            campaigns::zdt1(name, 3, 8, 3),
            "x".repeat(10 << 20)
        );
        let c = clients
            .campaigns
            .submit_campaign(v1::SubmitCampaignRequest {
                config_toml: config.clone(),
            })
            .await
            .expect("a 10 MiB config under a 16 MiB limit")
            .into_inner();
        large.push((c.campaign_id, config));
    }
    let small = submit_small(&mut clients).await;
    let listed = clients
        .campaigns
        .list_campaigns(v1::ListCampaignsRequest { limit: 0 })
        .await
        .expect("the default list")
        .into_inner()
        .campaigns;
    assert_eq!(listed.len(), 3);
    for c in &listed {
        if c.campaign_id == small.campaign_id {
            assert_eq!(c.config_toml, small.config_toml, "a small config is listed");
        } else {
            assert!(c.config_toml.is_empty(), "a 10 MiB config in the list");
        }
    }
    for (id, config) in large {
        let got = clients
            .campaigns
            .get_campaign(v1::GetCampaignRequest { campaign_id: id })
            .await
            .expect("get")
            .into_inner();
        assert_eq!(got.config_toml, config, "GetCampaign has the whole config");
    }
    assert_status(
        clients
            .campaigns
            .list_campaigns(v1::ListCampaignsRequest { limit: 1001 })
            .await,
        Code::InvalidArgument,
        &["limit", "1000"],
    );
}

#[tokio::test]
async fn worker_names_capacities_and_failure_texts_are_bounded() {
    let farm = lone_coordinator();
    let mut clients = farm.clients().await.expect("connect");
    let campaign = submit_small(&mut clients).await;
    let registration = |name: String, hostname: String, capacity: u32| v1::RegisterRequest {
        protocol_version: PROTOCOL_VERSION,
        sim_version: campaign.sim_version.clone(),
        capacity,
        hostname,
        name,
        problems: Vec::new(),
    };
    let w = &mut clients.workers;
    assert_status(
        w.register(registration("n".repeat(1 << 20), "h".into(), 2))
            .await,
        Code::InvalidArgument,
        &["name", "1048576 bytes, at most 200"],
    );
    assert_status(
        w.register(registration("w".into(), "h".repeat(201), 2))
            .await,
        Code::InvalidArgument,
        &["hostname", "at most 200"],
    );
    assert_status(
        w.register(registration("w".into(), "h".into(), 4_000_000_000))
            .await,
        Code::InvalidArgument,
        &["capacity", "4000000000 is outside [1, 4096]"],
    );
    assert_eq!(
        store::scalar(&farm.db, "SELECT COUNT(*) FROM workers").expect("count"),
        0,
        "a refused registration was stored"
    );
    // At the limits, a registration is accepted.
    let me = w
        .register(registration("w".repeat(200), "h".repeat(200), 4096))
        .await
        .expect("a registration at the limits")
        .into_inner();

    // A 1 MiB failure text is stored cut to 4 KiB, saying so.
    let leased = lease(&mut clients, me.worker_id, 1).await;
    let job = leased.jobs.first().expect("a job");
    let key = job.key.expect("key");
    let r = clients
        .workers
        .report(v1::ReportRequest {
            worker_id: me.worker_id,
            results: vec![v1::JobResult {
                key: Some(key),
                attempt: job.attempt,
                wall_time_ms: 1.0,
                outcome: Some(v1::job_result::Outcome::Failure("é".repeat(1 << 19))),
            }],
        })
        .await
        .expect("report")
        .into_inner();
    assert_eq!(r.accepted, 1, "{r:?}");
    let rows = store::query(
        &farm.db,
        &format!(
            "SELECT status, error FROM evaluations WHERE {}",
            key_sql(&key)
        ),
    )
    .expect("query");
    let error = rows[0]["error"].as_str().expect("an error text");
    assert!(error.len() <= 4096 + 100, "{} bytes stored", error.len());
    assert!(error.starts_with("éé"), "{error:.40}");
    assert!(
        error.ends_with("(truncated: the worker reported 1048576 bytes, the first 4096 are kept)"),
        "{}",
        &error[error.len() - 100..]
    );
}

#[tokio::test]
async fn a_transfers_section_is_refused_over_grpc_saying_where_it_runs() {
    let farm = lone_coordinator();
    let mut clients = farm.clients().await.expect("connect");
    // The paper's config as shipped: its [transfers] section is for `flapfarm run`.
    let config = std::fs::read_to_string(campaigns::examples_dir().join("paper.toml"))
        .expect("examples/paper.toml");
    assert!(
        config.contains("\n[transfers]\n"),
        "the example lost its [transfers]"
    );
    assert_status(
        clients
            .campaigns
            .submit_campaign(v1::SubmitCampaignRequest {
                config_toml: config,
            })
            .await,
        Code::InvalidArgument,
        &["transfers", "flapfarm run", "flapfarm transfer submit"],
    );
    assert_eq!(
        store::scalar(&farm.db, "SELECT COUNT(*) FROM campaigns").expect("count"),
        0
    );
    // Without the section the same campaign is accepted.
    let alone = campaigns::paper_shrunk("no-transfers", 8, 2).expect("config");
    clients
        .submit(&alone)
        .await
        .expect("submit without [transfers]");
}

#[tokio::test]
async fn an_idle_connection_is_closed_and_a_long_call_is_not() {
    // A coordinator that closes connections idle for 1 s.
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("coordinator.toml");
    std::fs::write(&path, "[limits]\nidle_connection_timeout_s = 1\n").expect("write config");
    let farm = Farm::start_with_args(0, None, None, &["--config", &path.display().to_string()])
        .expect("coordinator");
    // A socket that never sends a byte (not even the HTTP/2 preface) is closed by the
    // server: the read ends (a hang would fail the test at the guard).
    let addr = farm.coordinator.addr;
    let mut idle = tokio::net::TcpStream::connect(addr).await.expect("connect");
    let mut buf = [0u8; 1024];
    let closed = tokio::time::timeout(std::time::Duration::from_secs(120), async {
        loop {
            match tokio::io::AsyncReadExt::read(&mut idle, &mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(_) => {} // the server's SETTINGS frame
            }
        }
    })
    .await;
    assert!(closed.is_ok(), "an idle connection stayed open");
    // A call in flight for longer than the idle timeout (a 3 s long-poll Lease with
    // nothing to lease) keeps its connection: it answers.
    let mut clients = farm.clients().await.expect("connect");
    let me = register(&mut clients, "any-sim", "long-poll").await;
    let answer = clients
        .workers
        .lease(v1::LeaseRequest {
            worker_id: me.worker_id,
            max_jobs: 1,
            wait_ms: 3_000,
        })
        .await
        .expect("a lease longer than the idle timeout completes");
    assert!(answer.into_inner().jobs.is_empty());
    // And the channel reconnects after its idle connection was closed.
    submit_small(&mut clients).await;
}
