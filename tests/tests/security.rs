//! Security over real processes: a `flapfarm coordinator` started with a config file
//! (TLS from certificates made here with rcgen, a token file with one token per role)
//! on 127.0.0.1:0, called with real gRPC clients and real workers.
//!
//! Every role against every rpc (allowed: the handler answers; refused:
//! PERMISSION_DENIED), no / garbage / expired tokens (UNAUTHENTICATED), a plaintext
//! client to the TLS port, an untrusted client certificate under mutual TLS, the
//! exposure rule (a non-loopback listen without protection exits ≠ 0), limits, the
//! actor in the event log, and a whole campaign run by a TLS + token worker. After
//! every refusal the store's row counts are unchanged.

use std::path::{Path, PathBuf};
use std::time::Duration;

use flapfarm_proto::v1;
use flapfarm_proto::v1::campaign_service_client::CampaignServiceClient;
use flapfarm_proto::v1::query_service_client::QueryServiceClient;
use flapfarm_proto::v1::worker_service_client::WorkerServiceClient;
use flapfarm_rpc::security::{
    Access, BENCH_AGENT_ACCESS, COORDINATOR_ACCESS, ClientSecurity, ClientSecurityArgs,
};
use flapfarm_tests::campaigns;
use flapfarm_tests::pki::{self, Pki, TestToken};
use flapfarm_tests::process::{Coordinator, CoordinatorOptions, Proc};
use flapfarm_tests::store;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint, Identity};
use tonic::{Code, Request};

/// The tokens of the tests.
const TOKENS: &[TestToken] = &[
    TestToken {
        name: "w",
        roles: &["worker"],
        token: "tok-worker-0123456789abcdef",
    },
    TestToken {
        name: "alice",
        roles: &["submitter"],
        token: "tok-submitter-0123456789abcdef",
    },
    TestToken {
        name: "op",
        roles: &["operator"],
        token: "tok-operator-0123456789abcdef",
    },
    TestToken {
        name: "r",
        roles: &["reader"],
        token: "tok-reader-0123456789abcdef",
    },
    TestToken {
        name: "root",
        roles: &["admin"],
        token: "tok-admin-0123456789abcdef",
    },
];
const EXPIRED: &str = "tok-expired-0123456789abcdef";

fn token(name: &str) -> &'static str {
    TOKENS
        .iter()
        .find(|t| t.name == name)
        .map(|t| t.token)
        .expect("a test token")
}

fn write_tokens(dir: &Path) -> PathBuf {
    pki::write_tokens(dir, TOKENS, &[EXPIRED])
}

/// A coordinator with TLS and tokens (and mutual TLS if `mtls`), `extra` appended to
/// its config file.
fn secure_coordinator(pki: &Pki, mtls: bool, extra: &str) -> (Coordinator, String) {
    let tokens = write_tokens(pki.dir.path());
    let client_ca = if mtls {
        format!("tls_client_ca = {:?}\n", pki.ca)
    } else {
        String::new()
    };
    let config = format!(
        "{extra}\n[security]\ntls_cert = {:?}\ntls_key = {:?}\ntokens_file = {:?}\n{client_ca}",
        pki.server_cert, pki.server_key, tokens
    );
    let path = pki.path("coordinator.toml");
    std::fs::write(&path, config).expect("write config");
    let db = pki.path("store.db").display().to_string();
    let mut options = CoordinatorOptions::new(db.clone());
    options.extra_args = vec!["--config".into(), path.display().to_string()];
    (Coordinator::start(options).expect("coordinator starts"), db)
}

fn tls(pki: &Pki, client: Option<(&Path, &Path)>) -> ClientTlsConfig {
    let mut t = ClientTlsConfig::new()
        .ca_certificate(Certificate::from_pem(std::fs::read(&pki.ca).unwrap()))
        .domain_name("localhost");
    if let Some((c, k)) = client {
        t = t.identity(Identity::from_pem(
            std::fs::read(c).unwrap(),
            std::fs::read(k).unwrap(),
        ));
    }
    t
}

async fn channel(url: &str, tls: Option<ClientTlsConfig>) -> Result<Channel, String> {
    let mut e = Endpoint::from_shared(url.to_string())
        .unwrap()
        .connect_timeout(Duration::from_secs(5))
        .timeout(Duration::from_secs(10));
    if let Some(t) = tls {
        e = e.tls_config(t).map_err(|e| format!("{e:?}"))?;
    }
    e.connect().await.map_err(|e| format!("{e:?}"))
}

fn https(c: &Coordinator) -> String {
    format!("https://localhost:{}", c.addr.port())
}

fn with_token<T>(msg: T, tok: Option<&str>) -> Request<T> {
    let mut r = Request::new(msg);
    if let Some(t) = tok {
        r.metadata_mut()
            .insert("authorization", format!("Bearer {t}").parse().unwrap());
    }
    r
}

/// Open a `Work` stream for an unknown worker: the status of the call, or of the
/// stream's first answer once the call is let through.
async fn work_stream_code(w: &mut WorkerServiceClient<Channel>, tok: Option<&str>) -> Code {
    let open = v1::WorkerMessage {
        message: Some(v1::worker_message::Message::Open(v1::WorkOpen {
            worker_id: 987_654,
            credit: 1,
            held: Vec::new(),
        })),
    };
    let outbound = tokio_stream::iter(vec![open]);
    match w.work(with_token(outbound, tok)).await {
        Err(s) => s.code(),
        Ok(r) => match r.into_inner().message().await {
            Err(s) => s.code(),
            Ok(_) => Code::Ok,
        },
    }
}

/// Row counts of every table a call could write.
fn rows(db: &str) -> Vec<(String, i64)> {
    [
        "campaigns",
        "individuals",
        "evaluations",
        "events",
        "generations",
    ]
    .iter()
    .map(|t| {
        (
            t.to_string(),
            store::scalar(db, &format!("SELECT COUNT(*) FROM {t}")).expect("count"),
        )
    })
    .collect()
}

/// Call every coordinator rpc with `tok`; each call's status code (`Code::Ok` when
/// it succeeded). Requests are chosen so an allowed call stores nothing (unknown ids,
/// an invalid campaign config).
async fn call_every_rpc(ch: &Channel, tok: Option<&str>) -> Vec<(&'static str, Code)> {
    let mut w = WorkerServiceClient::new(ch.clone());
    let mut c = CampaignServiceClient::new(ch.clone());
    let mut q = QueryServiceClient::new(ch.clone());
    let code = |r: Result<(), tonic::Status>| r.err().map_or(Code::Ok, |s| s.code());
    let mut out = Vec::new();
    out.push((
        "WorkerService/Register",
        code(
            w.register(with_token(
                v1::RegisterRequest {
                    protocol_version: 0,
                    ..Default::default()
                },
                tok,
            ))
            .await
            .map(drop),
        ),
    ));
    out.push((
        "WorkerService/Lease",
        code(
            w.lease(with_token(
                v1::LeaseRequest {
                    worker_id: 987_654,
                    max_jobs: 1,
                    wait_ms: 0,
                },
                tok,
            ))
            .await
            .map(drop),
        ),
    ));
    out.push((
        "WorkerService/Report",
        code(
            w.report(with_token(
                v1::ReportRequest {
                    worker_id: 987_654,
                    results: vec![],
                },
                tok,
            ))
            .await
            .map(drop),
        ),
    ));
    out.push((
        "WorkerService/Heartbeat",
        code(
            w.heartbeat(with_token(v1::HeartbeatRequest { worker_id: 987_654 }, tok))
                .await
                .map(drop),
        ),
    ));
    out.push(("WorkerService/Work", work_stream_code(&mut w, tok).await));
    out.push((
        "WorkerService/Drain",
        code(
            w.drain(with_token(v1::DrainRequest { worker_id: 987_654 }, tok))
                .await
                .map(drop),
        ),
    ));
    out.push((
        "CampaignService/SubmitCampaign",
        code(
            c.submit_campaign(with_token(
                v1::SubmitCampaignRequest {
                    config_toml: "not = [valid".into(),
                },
                tok,
            ))
            .await
            .map(drop),
        ),
    ));
    out.push((
        "CampaignService/ListCampaigns",
        code(
            c.list_campaigns(with_token(v1::ListCampaignsRequest { limit: 1 }, tok))
                .await
                .map(drop),
        ),
    ));
    out.push((
        "CampaignService/GetCampaign",
        code(
            c.get_campaign(with_token(
                v1::GetCampaignRequest {
                    campaign_id: 987_654,
                },
                tok,
            ))
            .await
            .map(drop),
        ),
    ));
    out.push((
        "CampaignService/WatchCampaign",
        code(
            c.watch_campaign(with_token(
                v1::WatchCampaignRequest {
                    campaign_id: 987_654,
                },
                tok,
            ))
            .await
            .map(drop),
        ),
    ));
    out.push((
        "CampaignService/CancelCampaign",
        code(
            c.cancel_campaign(with_token(
                v1::CancelCampaignRequest {
                    campaign_id: 987_654,
                },
                tok,
            ))
            .await
            .map(drop),
        ),
    ));
    out.push((
        "CampaignService/ResumeCampaign",
        code(
            c.resume_campaign(with_token(
                v1::ResumeCampaignRequest {
                    campaign_id: 987_654,
                },
                tok,
            ))
            .await
            .map(drop),
        ),
    ));
    out.push((
        "CampaignService/GetFront",
        code(
            c.get_front(with_token(
                v1::GetFrontRequest {
                    campaign_id: 987_654,
                    generation: None,
                },
                tok,
            ))
            .await
            .map(drop),
        ),
    ));
    out.push((
        "QueryService/Query",
        code(
            q.query(with_token(
                v1::QueryRequest {
                    sql: "SELECT 1".into(),
                    max_rows: 1,
                },
                tok,
            ))
            .await
            .map(drop),
        ),
    ));
    out
}

fn needed(rpc: &str) -> flapfarm_rpc::security::Role {
    match COORDINATOR_ACCESS.lookup(&format!("/flapfarm.v1.{rpc}")) {
        Some(Access::Role(r)) => r,
        other => panic!("{rpc} should need a role, table says {other:?}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_role_against_every_service_and_bad_tokens() {
    use flapfarm_rpc::security::Role;
    let pki = Pki::new();
    let (coord, db) = secure_coordinator(&pki, false, "");
    let ch = channel(&https(&coord), Some(tls(&pki, None)))
        .await
        .expect("TLS connects");
    let before = rows(&db);

    // Health and reflection are open: no token needed.
    let mut health = tonic_health::pb::health_client::HealthClient::new(ch.clone());
    let h = health
        .check(tonic_health::pb::HealthCheckRequest {
            service: String::new(),
        })
        .await
        .expect("health without a token")
        .into_inner();
    assert_eq!(h.status, 1, "SERVING after the listening line");
    let services = flapfarm_tests::rpc::reflection_services(ch.clone())
        .await
        .expect("reflection without a token");
    assert!(services.iter().any(|s| s == "flapfarm.v1.WorkerService"));

    let roles = [
        ("w", Role::Worker),
        ("alice", Role::Submitter),
        ("op", Role::Operator),
        ("r", Role::Reader),
        ("root", Role::Admin),
    ];
    for (name, role) in roles {
        for (rpc, code) in call_every_rpc(&ch, Some(token(name))).await {
            let need = needed(rpc);
            let allowed = role == Role::Admin || role == need;
            if allowed {
                assert!(
                    !matches!(code, Code::PermissionDenied | Code::Unauthenticated),
                    "{name} ({role}) must reach {rpc} (needs {need}), got {code:?}"
                );
            } else {
                assert_eq!(
                    code,
                    Code::PermissionDenied,
                    "{name} ({role}) must be refused {rpc} (needs {need})"
                );
            }
        }
    }
    // No token, a garbage token, an expired token: UNAUTHENTICATED everywhere.
    for tok in [None, Some("garbage"), Some(EXPIRED)] {
        for (rpc, code) in call_every_rpc(&ch, tok).await {
            assert_eq!(code, Code::Unauthenticated, "{rpc} with {tok:?}");
        }
    }
    let mut c = CampaignServiceClient::new(ch.clone());
    let e = c
        .list_campaigns(with_token(
            v1::ListCampaignsRequest { limit: 1 },
            Some(EXPIRED),
        ))
        .await
        .unwrap_err();
    assert!(
        e.message().contains("expired") && e.message().contains("old"),
        "{e:?}"
    );
    let e = c
        .list_campaigns(with_token(v1::ListCampaignsRequest { limit: 1 }, None))
        .await
        .unwrap_err();
    assert!(e.message().contains("Bearer"), "{e:?}");
    let e = c
        .submit_campaign(with_token(
            v1::SubmitCampaignRequest {
                config_toml: campaigns::zdt1("nope", 1, 8, 2),
            },
            Some(token("r")),
        ))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied);
    assert!(e.message().contains("submitter"), "{e:?}");
    assert_eq!(rows(&db), before, "refused and no-op calls stored nothing");

    // A real submission and cancel: the caller is the actor in the event log.
    let campaign = c
        .submit_campaign(with_token(
            v1::SubmitCampaignRequest {
                config_toml: campaigns::zdt1("secure", 1, 8, 2),
            },
            Some(token("alice")),
        ))
        .await
        .expect("submitter submits")
        .into_inner();
    c.cancel_campaign(with_token(
        v1::CancelCampaignRequest {
            campaign_id: campaign.campaign_id,
        },
        Some(token("root")),
    ))
    .await
    .expect("admin cancels");
    let events = store::query(
        &db,
        &format!(
            "SELECT actor, kind FROM events WHERE campaign_id = {} ORDER BY event_id",
            campaign.campaign_id
        ),
    )
    .expect("events");
    let pairs: Vec<(String, String)> = events
        .iter()
        .map(|e| {
            (
                e["actor"].as_str().unwrap_or_default().to_string(),
                e["kind"].as_str().unwrap_or_default().to_string(),
            )
        })
        .collect();
    assert!(
        pairs.contains(&("alice/submitter".into(), "campaign.submitted".into())),
        "{pairs:?}"
    );
    assert!(
        pairs.contains(&("root/submitter".into(), "campaign.cancelled".into())),
        "{pairs:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plaintext_client_to_a_tls_server_is_refused_and_stores_nothing() {
    let pki = Pki::new();
    let (coord, db) = secure_coordinator(&pki, false, "");
    let before = rows(&db);
    // Plain HTTP/2 to the TLS port: the handshake fails; no call reaches a handler.
    let plain = format!("http://127.0.0.1:{}", coord.addr.port());
    match channel(&plain, None).await {
        Err(_) => {}
        Ok(ch) => {
            let mut c = CampaignServiceClient::new(ch);
            let r = c
                .submit_campaign(with_token(
                    v1::SubmitCampaignRequest {
                        config_toml: campaigns::zdt1("plain", 1, 8, 2),
                    },
                    Some(token("alice")),
                ))
                .await;
            assert!(r.is_err(), "a plaintext call must fail");
        }
    }
    // TLS with a CA that did not sign the server's certificate: refused too.
    let other = Pki::new();
    assert!(
        channel(&https(&coord), Some(tls(&other, None)))
            .await
            .is_err(),
        "a client that does not trust the server's CA must not connect"
    );
    assert_eq!(rows(&db), before);
    // The server is still healthy for a proper client.
    assert!(channel(&https(&coord), Some(tls(&pki, None))).await.is_ok());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mutual_tls_refuses_untrusted_or_missing_client_certificates() {
    let pki = Pki::new();
    let (coord, db) = secure_coordinator(&pki, true, "");
    let before = rows(&db);
    let url = https(&coord);
    for (what, client) in [
        ("no client certificate", None),
        (
            "a certificate of another CA",
            Some((pki.rogue_cert.as_path(), pki.rogue_key.as_path())),
        ),
    ] {
        let refused = match channel(&url, Some(tls(&pki, client))).await {
            Err(_) => true,
            Ok(ch) => {
                // TLS 1.3: the server's refusal can arrive with the first request.
                let mut c = CampaignServiceClient::new(ch);
                c.submit_campaign(with_token(
                    v1::SubmitCampaignRequest {
                        config_toml: campaigns::zdt1("mtls", 1, 8, 2),
                    },
                    Some(token("root")),
                ))
                .await
                .is_err()
            }
        };
        assert!(refused, "{what} must be refused under mutual TLS");
    }
    assert_eq!(rows(&db), before, "nothing stored by refused clients");
    // The right certificate and a token: served.
    let ch = channel(
        &url,
        Some(tls(&pki, Some((&pki.client_cert, &pki.client_key)))),
    )
    .await
    .expect("trusted client certificate connects");
    let mut c = CampaignServiceClient::new(ch);
    c.list_campaigns(with_token(
        v1::ListCampaignsRequest { limit: 1 },
        Some(token("r")),
    ))
    .await
    .expect("served");
}

fn start_raw(args: &[&str]) -> Proc {
    let mut cmd = std::process::Command::new(flapfarm_tests::binary("flapfarm"));
    cmd.args(args).stdout(std::process::Stdio::piped());
    Proc::spawn("coordinator", cmd).expect("spawn")
}

#[test]
fn an_exposed_listen_without_protection_exits_nonzero_unless_insecure() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("s.db").display().to_string();
    let mut p = start_raw(&["coordinator", "--listen", "0.0.0.0:0", "--db", &db]);
    let status = p.wait_timeout(Duration::from_secs(30)).expect("exits");
    // Exit 2, as docs/security.md says of a coordinator that refuses to start.
    assert_eq!(status.code(), Some(2), "must refuse to start");
    let err = p.stderr_all();
    assert!(
        err.contains("refusing to serve") && err.contains("insecure = true"),
        "{err}"
    );
    assert!(
        !dir.path().join("s.db").exists(),
        "refused before the store was created"
    );
    // insecure = true: the operator accepted the risk; it serves.
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "[security]\ninsecure = true\n").unwrap();
    let mut options = CoordinatorOptions::new(db);
    options.listen = "0.0.0.0:0".into();
    options.extra_args = vec!["--config".into(), cfg.display().to_string()];
    let c = Coordinator::start(options).expect("insecure = true serves");
    assert_eq!(c.addr.ip().to_string(), "0.0.0.0");
    // A bad certificate file is named, exit ≠ 0.
    std::fs::write(
        &cfg,
        "[security]\ntls_cert = \"/nonexistent/x.crt\"\ntls_key = \"/nonexistent/x.key\"\n",
    )
    .unwrap();
    let db2 = dir.path().join("t.db").display().to_string();
    let cfg_s = cfg.display().to_string();
    let mut p = start_raw(&[
        "coordinator",
        "--listen",
        "127.0.0.1:0",
        "--db",
        &db2,
        "--config",
        &cfg_s,
    ]);
    let status = p.wait_timeout(Duration::from_secs(30)).expect("exits");
    assert_eq!(
        status.code(),
        Some(2),
        "a missing certificate stops it with exit 2"
    );
    assert!(p.stderr_all().contains("/nonexistent/x.crt"));
}

#[test]
fn a_token_on_the_command_line_is_not_accepted() {
    for (bin, args) in [
        (
            "flapfarm",
            vec![
                "worker",
                "--coordinator",
                "http://127.0.0.1:1",
                "--token",
                "x",
            ],
        ),
        (
            "flapfarm-worker",
            vec!["--coordinator", "http://127.0.0.1:1", "--token", "x"],
        ),
        ("flapfarm", vec!["coordinator", "--token", "x"]),
    ] {
        let out = std::process::Command::new(flapfarm_tests::binary(bin))
            .args(&args)
            .output()
            .expect("run");
        assert_eq!(out.status.code(), Some(2), "{bin} {args:?}");
        assert!(String::from_utf8_lossy(&out.stderr).contains("--token"));
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn limits_refuse_large_campaigns_and_too_many_streams() {
    let pki = Pki::new();
    let (coord, db) = secure_coordinator(
        &pki,
        false,
        "[limits]\nmax_population = 20\nmax_generations = 5\nmax_jobs_per_campaign = 60\n\
         max_watch_streams_per_client = 2\n",
    );
    let ch = channel(&https(&coord), Some(tls(&pki, None)))
        .await
        .unwrap();
    let mut c = CampaignServiceClient::new(ch.clone());
    let before = rows(&db);
    for (pop, gens, limit) in [
        (24, 2, "max_population"),
        (8, 6, "max_generations"),
        (20, 4, "max_jobs_per_campaign"),
    ] {
        let e = c
            .submit_campaign(with_token(
                v1::SubmitCampaignRequest {
                    config_toml: campaigns::zdt1("big", 1, pop, gens),
                },
                Some(token("alice")),
            ))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
        assert!(e.message().contains(limit), "{e:?} should name {limit}");
    }
    assert_eq!(rows(&db), before);
    // A campaign without workers stays running: its streams stay open.
    let id = c
        .submit_campaign(with_token(
            v1::SubmitCampaignRequest {
                config_toml: campaigns::zdt1("small", 1, 8, 2),
            },
            Some(token("alice")),
        ))
        .await
        .unwrap()
        .into_inner()
        .campaign_id;
    let watch = |tok: &'static str| {
        let mut c = c.clone();
        async move {
            c.watch_campaign(with_token(
                v1::WatchCampaignRequest { campaign_id: id },
                Some(tok),
            ))
            .await
        }
    };
    let s1 = watch(token("r")).await.expect("first stream");
    let _s2 = watch(token("r")).await.expect("second stream");
    let e = watch(token("r")).await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted);
    assert!(
        e.message().contains("max_watch_streams_per_client"),
        "{e:?}"
    );
    // Another identity has its own allowance.
    let _other = watch(token("root")).await.expect("another client");
    // Closing a stream frees its slot.
    drop(s1);
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        match watch(token("r")).await {
            Ok(_) => break,
            Err(e) if e.code() == Code::ResourceExhausted => {
                assert!(std::time::Instant::now() < deadline, "slot never released");
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            Err(e) => panic!("{e:?}"),
        }
    }
}

/// `GET path` on 127.0.0.1:port: the whole response (status line, headers, body).
fn http_get(port: u16, path: &str) -> String {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).expect("metrics port");
    s.write_all(
        format!("GET {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n").as_bytes(),
    )
    .unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    out
}

fn scrape(port: u16) -> String {
    http_get(port, "/metrics")
}

fn status_code(response: &str) -> u16 {
    response
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("not an HTTP response: {response:?}"))
}

fn metric(text: &str, name: &str) -> f64 {
    text.lines()
        .find(|l| l.starts_with(name) && l[name.len()..].starts_with(' '))
        .and_then(|l| l.rsplit(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no {name} in\n{text}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tls_token_worker_runs_a_campaign_and_metrics_count_it() {
    let pki = Pki::new();
    let (mut coord, db) = secure_coordinator(&pki, true, "metrics_listen = \"127.0.0.1:0\"\n");
    let cport = coord
        .proc
        .wait_ready("metrics", Duration::from_secs(30))
        .expect("the coordinator's metrics address")
        .port();
    let url = https(&coord);
    // A worker holding a reader token is refused at Register and exits 1.
    std::fs::write(pki.path("reader.token"), format!("{}\n", token("r"))).unwrap();
    let worker_args = |token_file: &str| {
        let mut cmd = std::process::Command::new(flapfarm_tests::binary("flapfarm-worker"));
        cmd.args(["--coordinator", &url, "--capacity", "2"])
            .arg("--tls-ca")
            .arg(&pki.ca)
            .arg("--tls-cert")
            .arg(&pki.client_cert)
            .arg("--tls-key")
            .arg(&pki.client_key)
            .arg("--token-file")
            .arg(pki.path(token_file));
        cmd
    };
    let mut bad = Proc::spawn("reader-worker", worker_args("reader.token")).unwrap();
    let status = bad.wait_timeout(Duration::from_secs(30)).expect("exits");
    assert_eq!(status.code(), Some(1), "{}", bad.stderr_all());
    assert!(bad.stderr_all().contains("worker"), "{}", bad.stderr_all());

    std::fs::write(pki.path("worker.token"), token("w")).unwrap();
    let mut cmd = worker_args("worker.token");
    cmd.args(["--metrics-listen", "127.0.0.1:0"]);
    let mut worker = Proc::spawn_announcing("worker", cmd).unwrap();
    let wport = worker
        .wait_ready("metrics", Duration::from_secs(30))
        .expect("the worker's metrics address")
        .port();

    std::fs::write(pki.path("submitter.token"), token("alice")).unwrap();
    let security = ClientSecurity::load(
        &ClientSecurityArgs {
            tls_ca: Some(pki.ca.clone()),
            tls_cert: Some(pki.client_cert.clone()),
            tls_key: Some(pki.client_key.clone()),
            tls_domain: None,
            token_file: Some(pki.path("submitter.token")),
        },
        &url,
    )
    .expect("client security");
    let ch = security.endpoint(&url).unwrap().connect().await.unwrap();
    let mut c = CampaignServiceClient::with_interceptor(ch, security.interceptor().unwrap());
    let campaign = c
        .submit_campaign(v1::SubmitCampaignRequest {
            config_toml: campaigns::zdt1("tls-run", 3, 16, 3),
        })
        .await
        .expect("submit with the token from a file")
        .into_inner();
    // A submitter token may not watch (reader's call).
    let e = c
        .watch_campaign(v1::WatchCampaignRequest {
            campaign_id: campaign.campaign_id,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied, "{e:?}");
    // Wait for the end, as a reader.
    let reader = ClientSecurity::default()
        .with_tls(tls(&pki, Some((&pki.client_cert, &pki.client_key))))
        .with_token(token("r"));
    let ch = reader.endpoint(&url).unwrap().connect().await.unwrap();
    let mut rc = CampaignServiceClient::with_interceptor(ch, reader.interceptor().unwrap());
    let deadline = std::time::Instant::now() + Duration::from_secs(120);
    loop {
        let got = rc
            .get_campaign(v1::GetCampaignRequest {
                campaign_id: campaign.campaign_id,
            })
            .await
            .expect("reader reads")
            .into_inner();
        if got.status == v1::CampaignStatus::Finished as i32 {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "campaign never finished: {got:?}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let stored = store::scalar(
        &db,
        &format!(
            "SELECT COUNT(*) FROM evaluations WHERE campaign_id = {}",
            campaign.campaign_id
        ),
    )
    .unwrap();
    assert_eq!(stored, campaigns::expected_evaluations(16, 3));

    // Both are ready: the coordinator serves, the worker is registered.
    assert_eq!(status_code(&http_get(cport, "/ready")), 200);
    assert_eq!(status_code(&http_get(wport, "/ready")), 200);
    assert_eq!(status_code(&http_get(cport, "/healthz")), 200);
    let text = scrape(cport);
    assert!(text.contains("application/openmetrics-text"), "{text}");
    assert_eq!(metric(&text, "flapfarm_evaluations_total"), stored as f64);
    for name in [
        "flapfarm_queue_depth",
        "flapfarm_leases_outstanding",
        "flapfarm_workers_connected",
        "flapfarm_lease_expiries_total",
        "flapfarm_campaigns_running",
    ] {
        let _ = metric(&text, name);
    }
    assert_eq!(metric(&text, "flapfarm_results_out_of_bounds_total"), 0.0);
    assert_eq!(metric(&text, "flapfarm_workers_connected"), 1.0);
    let wtext = scrape(wport);
    assert_eq!(
        metric(&wtext, "flapfarm_worker_evaluations_total"),
        stored as f64
    );
    assert!(metric(&wtext, "flapfarm_worker_busy_seconds_total") > 0.0);
    assert_eq!(metric(&wtext, "flapfarm_worker_reconnects_total"), 0.0);
}

#[test]
fn a_worker_is_not_ready_until_it_registers() {
    // A coordinator port that never answers (bound here, never accepted, so no other
    // process can take it): the worker keeps retrying, alive but not ready.
    let silent = std::net::TcpListener::bind("127.0.0.1:0").expect("a loopback port");
    let silent_addr = silent.local_addr().expect("its address");
    let mut cmd = std::process::Command::new(flapfarm_tests::binary("flapfarm-worker"));
    cmd.args([
        "--coordinator",
        &format!("http://{silent_addr}"),
        "--capacity",
        "1",
    ])
    .args(["--metrics-listen", "127.0.0.1:0"]);
    let mut worker = Proc::spawn_announcing("unregistered-worker", cmd).unwrap();
    let mport = worker
        .wait_ready("metrics", Duration::from_secs(30))
        .expect("the worker's metrics address")
        .port();
    let health = http_get(mport, "/healthz");
    assert_eq!(status_code(&health), 200, "{health}");
    let ready = http_get(mport, "/ready");
    assert_eq!(status_code(&ready), 503, "{ready}");
    assert!(ready.contains("not ready"), "{ready}");
}

/// Every rpc of every `flapfarm.v1` service is in a server's table (deny by default
/// would otherwise refuse it to everyone).
#[test]
fn every_rpc_of_the_protos_has_a_role() {
    use prost::Message;
    let set = prost_types::FileDescriptorSet::decode(flapfarm_proto::FILE_DESCRIPTOR_SET)
        .expect("descriptor set");
    let mut n = 0;
    for file in &set.file {
        for service in &file.service {
            for m in &service.method {
                let path = format!("/{}.{}/{}", file.package(), service.name(), m.name());
                let found = COORDINATOR_ACCESS
                    .lookup(&path)
                    .or(BENCH_AGENT_ACCESS.lookup(&path));
                assert!(
                    matches!(found, Some(Access::Role(_))),
                    "{path} is in no access table"
                );
                n += 1;
            }
        }
    }
    assert!(n >= 12, "only {n} rpcs found");
}
