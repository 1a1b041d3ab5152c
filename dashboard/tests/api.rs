//! The dashboard's API against a real server on 127.0.0.1:0 over a store filled by the
//! test support library, on SQLite and PostgreSQL: what each page reads, incremental
//! fetches, the live stream, bad input, and who may do what.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use dashboard::{AgentLink, Dashboard, DashboardSecurity, LiveFarm, LiveLease, LiveWorker};
use flapfarm_rpc::security::{ClientSecurityArgs, Role, ServerSecurityConfig, TokenStore};
use flapfarm_tests::http::{self, Response};
use flapfarm_tests::testdb::{individual, key, ok_eval, parsable_campaign, populate_campaign};
use flapfarm_tests::{both_backends, pki};
use store::{CampaignId, Store, WorkerRegistration};

/// Serve a dashboard over `url` (read-only) with `tokens`; its address.
async fn start(url: &str, tokens: Option<TokenStore>, agents: Vec<AgentLink>) -> SocketAddr {
    let store = Store::open_read_only(url).await.expect("open read-only");
    serve(Dashboard::new(store).with_agents(agents), tokens).await
}

/// Serve `d` with `tokens`; its address.
async fn serve(mut d: Dashboard, tokens: Option<TokenStore>) -> SocketAddr {
    d.live_interval = Duration::from_millis(100);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let addr = listener.local_addr().expect("address");
    let router = dashboard::router(d, tokens.map(Arc::new));
    tokio::spawn(dashboard::serve(
        listener,
        router,
        None,
        std::future::pending(),
    ));
    addr
}

async fn get(addr: SocketAddr, path: &str, token: Option<&'static str>) -> Response {
    let path = path.to_string();
    tokio::task::spawn_blocking(move || http::get(addr, &path, token))
        .await
        .expect("join")
        .expect("request")
}

async fn post(addr: SocketAddr, path: &str, token: Option<&'static str>, body: &str) -> Response {
    let (path, body) = (path.to_string(), body.to_string());
    tokio::task::spawn_blocking(move || http::request(addr, "POST", &path, token, Some(&body)))
        .await
        .expect("join")
        .expect("request")
}

async fn filled(url: &str) -> CampaignId {
    let store = Store::open(url).await.expect("open");
    let c = populate_campaign(&store, &parsable_campaign("demo")).await;
    store.close().await;
    c
}

async fn pages_read_progress_curves_fronts_and_designs(url: &str) {
    let c = filled(url).await;
    let addr = start(url, None, Vec::new()).await;

    let page = get(addr, "/", None).await;
    assert_eq!(page.status, 200);
    assert!(page.body.contains("/assets/app.js"), "{}", page.body);
    let js = get(addr, "/assets/app.js", None).await;
    assert_eq!(js.status, 200);
    assert!(
        js.header("content-type")
            .unwrap_or("")
            .contains("javascript")
    );

    let list = get(addr, "/api/campaigns", None).await.json();
    let first = &list["campaigns"][0];
    assert_eq!(first["id"], c.0);
    assert_eq!(first["generations_done"], 2);
    assert_eq!(first["evaluations"], 8);
    assert_eq!(first["hypervolume"], 2.5);
    assert_eq!(first["status"], "pending");

    let hv = get(addr, &format!("/api/campaigns/{}/hypervolume", c.0), None)
        .await
        .json();
    assert_eq!(hv.as_array().unwrap().len(), 2);
    let newer = get(
        addr,
        &format!("/api/campaigns/{}/hypervolume?after=0", c.0),
        None,
    )
    .await
    .json();
    assert_eq!(newer.as_array().unwrap().len(), 1, "{newer}");
    assert_eq!(newer[0]["generation"], 1);

    let front = get(addr, &format!("/api/campaigns/{}/front", c.0), None)
        .await
        .json();
    assert_eq!(front["generation"], 1);
    let members = front["members"].as_array().unwrap();
    assert_eq!(members.len(), 2);
    assert!(members.iter().all(|m| m["c_ms"].is_number()));

    // The evaluation feed pages on from the last key it gave.
    let p1 = get(
        addr,
        &format!("/api/campaigns/{}/evaluations?limit=3", c.0),
        None,
    )
    .await
    .json();
    assert_eq!(p1["evaluations"].as_array().unwrap().len(), 3);
    assert_eq!(p1["next_after"], "0:2");
    let p2 = get(
        addr,
        &format!("/api/campaigns/{}/evaluations?after=0:2&limit=1000", c.0),
        None,
    )
    .await
    .json();
    let rest = p2["evaluations"].as_array().unwrap();
    assert_eq!(rest.len(), 5);
    assert_eq!(
        (rest[0]["generation"].clone(), rest[0]["index"].clone()),
        (0.into(), 3.into())
    );

    // A design card; this test wing is not buildable, which the card says.
    let card = get(addr, &format!("/api/campaigns/{}/designs/1/3", c.0), None)
        .await
        .json();
    assert_eq!(card["lift_mean_n"], 5.0);
    assert_eq!(card["blades"], 4);
    assert!(card["build_sheet_error"].is_string(), "{card}");
    let svg = get(
        addr,
        &format!("/api/campaigns/{}/designs/1/3/planform.svg", c.0),
        None,
    )
    .await;
    assert_eq!(svg.status, 400, "{}", svg.body);
}

async fn bad_requests_get_one_sentence_and_the_right_status(url: &str) {
    let c = filled(url).await;
    let addr = start(url, None, Vec::new()).await;
    let cases = [
        (
            format!("/api/campaigns/{}/designs/9/9", c.0),
            404,
            "design (9, 9)",
        ),
        ("/api/campaigns/999".to_string(), 404, "campaign 999"),
        (
            format!("/api/campaigns/{}/evaluations?after=x", c.0),
            400,
            "GENERATION:INDEX",
        ),
        (
            format!("/api/campaigns/{}/evaluations?limit=0", c.0),
            400,
            "limit",
        ),
        ("/api/live/campaigns/999".to_string(), 404, "campaign 999"),
        ("/api/nothing".to_string(), 404, "/api/nothing"),
        (
            format!("/api/campaigns/{}/designs/0/0/series", c.0),
            400,
            "no wing",
        ),
    ];
    for (path, status, needle) in cases {
        let r = get(addr, &path, None).await;
        assert_eq!(r.status, status, "{path}: {}", r.body);
        let msg = r.json()["error"].as_str().unwrap_or_default().to_string();
        assert!(msg.contains(needle), "{path}: {msg}");
    }
    let r = post(
        addr,
        "/api/bench/0/jobs/1/step",
        None,
        r#"{"action":"explode"}"#,
    )
    .await;
    assert_eq!(r.status, 400, "{}", r.body);
    let r = post(
        addr,
        "/api/bench/3/jobs/1/step",
        None,
        r#"{"action":"built"}"#,
    )
    .await;
    assert_eq!(r.status, 404, "{}", r.body);
    assert!(r.body.contains("bench-agent 3"), "{}", r.body);
}

async fn the_running_generation_counts_and_the_live_stream_follows_it(url: &str) {
    let c = filled(url).await;
    let addr = start(url, None, Vec::new()).await;
    let first = tokio::task::spawn_blocking(move || {
        http::first_event(
            addr,
            &format!("/api/live/campaigns/{}", c.0),
            None,
            "progress",
            Duration::from_secs(20),
            |_| true,
        )
    })
    .await
    .unwrap()
    .expect("a first progress event");
    assert_eq!(first["campaign"]["evaluations"], 8);
    assert_eq!(first["transfers"]["measured"], 3);

    // A third generation starts and two of its evaluations arrive.
    let store = Store::open(url).await.unwrap();
    let w = store
        .upsert_worker(&WorkerRegistration {
            name: "w1".into(),
            host: "h".into(),
            sim_version: "sim-1".into(),
            protocol_version: 1,
            threads: 2,
        })
        .await
        .unwrap();
    let inds: Vec<_> = (0..4).map(|i| individual(2, i)).collect();
    store
        .insert_generation_individuals(c, 2, &inds)
        .await
        .unwrap();
    let evals: Vec<_> = (0..2)
        .map(|i| ok_eval(key(c, 2, i), 1.0, Some(w)))
        .collect();
    store.ingest_evaluations(&evals).await.unwrap();

    let next = tokio::task::spawn_blocking(move || {
        http::first_event(
            addr,
            &format!("/api/live/campaigns/{}", c.0),
            None,
            "progress",
            Duration::from_secs(20),
            |v| v["campaign"]["evaluations"] == 10,
        )
    })
    .await
    .unwrap()
    .expect("the stream shows the new evaluations");
    assert_eq!(next["campaign"]["running_generation"], 2);
    assert_eq!(next["campaign"]["running_evaluated"], 2);
    assert_eq!(next["campaign"]["running_population"], 4);

    let page = get(addr, "/api/workers", None).await.json();
    let workers = &page["workers"];
    assert_eq!(workers[0]["name"], "w1");
    assert_eq!(workers[0]["running_evaluations"], 2);
    assert_eq!(workers[0]["mean_wall_time_ms"], 12.5);
    // A store alone knows no leases, and the page says where they are.
    assert_eq!(page["live"], false);
    assert!(
        page["note"]
            .as_str()
            .unwrap_or_default()
            .contains("--dashboard"),
        "{page}"
    );
    assert_eq!(workers[0]["live"], serde_json::Value::Null);

    // Two more results, stored at least 50 ms after the generation started: its rate is
    // its results over that span.
    tokio::time::sleep(Duration::from_millis(50)).await;
    let later: Vec<_> = (2..4)
        .map(|i| ok_eval(key(c, 2, i), 1.0, Some(w)))
        .collect();
    store.ingest_evaluations(&later).await.unwrap();
    let workers = get(addr, "/api/workers", None).await.json()["workers"].clone();
    assert_eq!(workers[0]["running_evaluations"], 4);
    let rate = workers[0]["evaluations_per_s"].as_f64().expect("a rate");
    assert!(rate > 0.0 && rate <= 4.0 / 0.05, "{workers}");
}

/// A wing campaign (test rows, its config a real wing problem measured over 7 cycles)
/// and a design of a third generation that was never evaluated.
async fn wing_campaign(url: &str) -> CampaignId {
    let text = "name = \"wings\"\nseed = 7\n[problem]\ntype = \"wing\"\n[problem.sim]\n\
                cycles = 7\n[nsga]\npopulation_size = 4\ngenerations = 3\n";
    let config = eval::CampaignConfig::from_toml(text).expect("a wing config");
    let mut campaign = parsable_campaign("wings");
    campaign.config_toml = text.to_string();
    campaign.config_json = serde_json::to_value(&config).unwrap();
    let store = Store::open(url).await.expect("open");
    let c = populate_campaign(&store, &campaign).await;
    store
        .insert_generation_individuals(c, 2, &[individual(2, 0)])
        .await
        .unwrap();
    store.close().await;
    c
}

async fn a_design_goes_to_the_bench_once_under_its_client_key(url: &str) {
    let c = wing_campaign(url).await;
    let (fake, agent_url) = flapfarm_tests::fake_agent::start_fake().await;
    let agent = AgentLink::new(agent_url.clone(), ClientSecurityArgs::default());
    let addr = start(url, Some(tokens()), vec![agent]).await;

    let card = get(
        addr,
        &format!("/api/campaigns/{}/designs/1/3", c.0),
        Some(READER),
    )
    .await
    .json();
    assert_eq!(
        card["bench_agents"],
        serde_json::json!([agent_url]),
        "{card}"
    );

    let body = format!(r#"{{"campaign":{},"generation":1,"index":3}}"#, c.0);
    let r = post(addr, "/api/bench/0/jobs", Some(READER), &body).await;
    assert_eq!(r.status, 403, "{}", r.body);
    let why = r.json()["error"].as_str().unwrap_or_default().to_string();
    assert!(
        why.contains("a submission to the bench") && why.contains("operator"),
        "{why}"
    );
    assert!(
        fake.requests.lock().unwrap().is_empty(),
        "a reader reached the agent"
    );

    let first = post(addr, "/api/bench/0/jobs", Some(OPERATOR), &body).await;
    assert_eq!(first.status, 200, "{}", first.body);
    let again = post(addr, "/api/bench/0/jobs", Some(OPERATOR), &body).await;
    assert_eq!(again.status, 200, "{}", again.body);
    let (first, again) = (first.json(), again.json());
    assert_eq!(
        first["job"]["job_id"], again["job"]["job_id"],
        "one job for two clicks"
    );
    assert_eq!(first["url"], agent_url.as_str());

    let sent = fake.requests.lock().unwrap().clone();
    assert_eq!(sent.len(), 2);
    let expected_key = flapfarm_proto::bench::client_key(c.0, 1, 3);
    for r in &sent {
        assert_eq!(r.client_key, expected_key);
        assert_eq!(r.cycles, 7, "the campaign's simulated cycles");
        assert!(r.stroke.is_some(), "the campaign's stroke");
        match &r.design {
            Some(flapfarm_proto::v1::submit_job_request::Design::Campaign(d)) => {
                assert_eq!((d.campaign_id, d.generation, d.index), (c.0, 1, 3));
            }
            other => panic!("not by campaign reference: {other:?}"),
        }
    }
    assert_eq!(fake.jobs.lock().unwrap().len(), 1);

    // What cannot be measured is refused before the agent is called.
    let unevaluated = format!(r#"{{"campaign":{},"generation":2,"index":0}}"#, c.0);
    let r = post(addr, "/api/bench/0/jobs", Some(OPERATOR), &unevaluated).await;
    assert_eq!(r.status, 400, "{}", r.body);
    assert!(r.body.contains("no successful evaluation"), "{}", r.body);
    let missing = format!(r#"{{"campaign":{},"generation":9,"index":9}}"#, c.0);
    assert_eq!(
        post(addr, "/api/bench/0/jobs", Some(OPERATOR), &missing)
            .await
            .status,
        404
    );
    let test_problem = filled(url).await;
    let other = format!(
        r#"{{"campaign":{},"generation":1,"index":3}}"#,
        test_problem.0
    );
    let r = post(addr, "/api/bench/0/jobs", Some(OPERATOR), &other).await;
    assert_eq!(r.status, 400, "{}", r.body);
    assert!(r.body.contains("does not optimise wings"), "{}", r.body);
    let r = post(addr, "/api/bench/1/jobs", Some(OPERATOR), &body).await;
    assert_eq!(r.status, 404, "{}", r.body);
    let r = post(
        addr,
        "/api/bench/0/jobs",
        Some(OPERATOR),
        r#"{"campaign":1}"#,
    )
    .await;
    assert_eq!(r.status, 400, "{}", r.body);
    assert!(
        r.json()["error"]
            .as_str()
            .unwrap_or_default()
            .contains("generation"),
        "{}",
        r.body
    );
    assert_eq!(fake.requests.lock().unwrap().len(), 2);
}

async fn workers_show_the_coordinators_leases_when_it_serves_the_dashboard(url: &str) {
    let c = filled(url).await;
    let store = Store::open(url).await.unwrap();
    let registration = |name: &str| WorkerRegistration {
        name: name.into(),
        host: "h".into(),
        sim_version: "sim-1".into(),
        protocol_version: 1,
        threads: 2,
    };
    let gone = store.upsert_worker(&registration("gone")).await.unwrap();
    let busy = store.upsert_worker(&registration("busy")).await.unwrap();
    store.close().await;
    let lease = |i: u32, holding: &'static str, age: u64| LiveLease {
        key: format!("{}/2/{i}", c.0),
        attempt: 1,
        holding,
        age_ms: Some(age),
    };
    let snapshot = LiveFarm {
        workers: vec![LiveWorker {
            worker_id: busy.0,
            name: "busy".into(),
            capacity: 2,
            silent_ms: 15,
            jobs: vec![lease(0, "lease", 1500), lease(1, "backup", 700)],
        }],
        pending: 5,
    };
    let d = Dashboard::new(Store::open_read_only(url).await.unwrap())
        .with_leases(move || snapshot.clone());
    let addr = serve(d, None).await;

    let page = get(addr, "/api/workers", None).await.json();
    assert_eq!(page["live"], true, "{page}");
    assert_eq!(page["note"], serde_json::Value::Null);
    assert_eq!(
        (page["pending"].clone(), page["leased"].clone()),
        (5.into(), 2.into())
    );
    let workers = page["workers"].as_array().unwrap();
    assert_eq!(workers.len(), 2);
    assert_eq!(workers[0]["id"], busy.0, "connected workers first: {page}");
    let live = &workers[0]["live"];
    assert_eq!(live["connected"], true);
    assert_eq!(live["leases"], 2);
    assert_eq!(live["oldest_lease_ms"], 1500);
    assert_eq!(live["jobs"][1]["holding"], "backup");
    assert_eq!(live["jobs"][0]["key"], format!("{}/2/0", c.0));
    assert_eq!(workers[1]["id"], gone.0);
    assert_eq!(workers[1]["live"]["connected"], false);
}

async fn transfers_give_table_ii_and_the_gap(url: &str) {
    let c = filled(url).await;
    let addr = start(url, None, Vec::new()).await;
    let r = get(addr, &format!("/api/transfers?campaign={}", c.0), None).await;
    assert_eq!(r.status, 200, "{}", r.body);
    let t = r.json();
    assert_eq!(t["transfers"].as_array().unwrap().len(), 3, "{t}");
    let table2 = t["table2"].as_array().unwrap();
    assert_eq!(table2.len(), 3, "{t}");
    assert!(table2.iter().any(|r| r["measured_on"] == "emulated"), "{t}");
    assert_eq!(t["any_emulated"], true);
    // The newest campaign is the default.
    let d = get(addr, "/api/transfers", None).await.json();
    assert_eq!(d["campaign"], c.0);
}

both_backends!(
    pages_read_progress_curves_fronts_and_designs,
    bad_requests_get_one_sentence_and_the_right_status,
    the_running_generation_counts_and_the_live_stream_follows_it,
    transfers_give_table_ii_and_the_gap,
    a_design_goes_to_the_bench_once_under_its_client_key,
    workers_show_the_coordinators_leases_when_it_serves_the_dashboard,
);

const READER: &str = "reader-secret-0123456789";
const OPERATOR: &str = "operator-secret-0123456789";

fn tokens() -> TokenStore {
    let mut t = TokenStore::new();
    t.insert("alice", &[Role::Reader], READER, None);
    t.insert("olga", &[Role::Operator], OPERATOR, None);
    t
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reads_need_the_reader_role_and_steps_the_operator_role() {
    let db = flapfarm_tests::testdb::sqlite();
    filled(&db.url).await;
    // An agent nobody listens on: a permitted step gets as far as calling it.
    let dead = AgentLink::new("http://127.0.0.1:9", ClientSecurityArgs::default());
    let addr = start(&db.url, Some(tokens()), vec![dead]).await;

    assert_eq!(
        get(addr, "/", None).await.status,
        200,
        "the page itself is open"
    );
    let r = get(addr, "/api/campaigns", None).await;
    assert_eq!(r.status, 401, "{}", r.body);
    assert!(r.body.contains("bearer token"), "{}", r.body);
    assert_eq!(get(addr, "/api/campaigns", Some("wrong")).await.status, 401);
    assert_eq!(get(addr, "/api/campaigns", Some(READER)).await.status, 200);
    let r = get(addr, "/api/campaigns", Some(OPERATOR)).await;
    assert_eq!(
        r.status, 403,
        "an operator token is not a reader token: {}",
        r.body
    );

    let step = r#"{"action":"built"}"#;
    let r = post(addr, "/api/bench/0/jobs/1/step", Some(READER), step).await;
    assert_eq!(r.status, 403, "{}", r.body);
    assert!(r.body.contains("operator"), "{}", r.body);
    let r = post(addr, "/api/bench/0/jobs/1/step", Some(OPERATOR), step).await;
    assert_eq!(
        r.status, 502,
        "past the access check, the agent is unreachable: {}",
        r.body
    );
    assert!(r.body.contains("127.0.0.1:9"), "{}", r.body);
}

#[test]
fn an_exposed_dashboard_needs_tls_and_tokens_or_insecure() {
    let any: SocketAddr = "0.0.0.0:0".parse().unwrap();
    let e = DashboardSecurity::load(&ServerSecurityConfig::default(), any).unwrap_err();
    assert!(e.to_string().contains("TLS and tokens"), "{e}");
    let insecure = ServerSecurityConfig {
        insecure: true,
        ..ServerSecurityConfig::default()
    };
    assert!(DashboardSecurity::load(&insecure, any).is_ok());
    let loopback: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let open = DashboardSecurity::load(&ServerSecurityConfig::default(), loopback).unwrap();
    assert!(open.tokens.is_none() && open.tls.is_none());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn over_tls_a_client_that_trusts_the_ca_reads_the_api() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio_rustls::rustls;
    use tokio_rustls::rustls::pki_types::pem::PemObject;
    use tokio_rustls::rustls::pki_types::{CertificateDer, ServerName};

    let db = flapfarm_tests::testdb::sqlite();
    filled(&db.url).await;
    let pki = pki::Pki::new();
    let dir = tempfile::tempdir().unwrap();
    let tokens_file = pki::write_tokens(
        dir.path(),
        &[pki::TestToken {
            name: "alice",
            roles: &["reader"],
            token: READER,
        }],
        &[],
    );
    let config = ServerSecurityConfig {
        tls_cert: Some(pki.server_cert.clone()),
        tls_key: Some(pki.server_key.clone()),
        tokens_file: Some(tokens_file),
        ..ServerSecurityConfig::default()
    };
    let listener = tokio::net::TcpListener::bind("0.0.0.0:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    let security = DashboardSecurity::load(&config, listener.local_addr().unwrap())
        .expect("TLS and tokens satisfy the exposure rule");
    let store = Store::open_read_only(&db.url).await.unwrap();
    let router = dashboard::router(Dashboard::new(store), security.tokens.clone());
    tokio::spawn(dashboard::serve(
        listener,
        router,
        security.tls,
        std::future::pending(),
    ));

    let mut roots = rustls::RootCertStore::empty();
    let ca = std::fs::read(&pki.ca).unwrap();
    for c in CertificateDer::pem_slice_iter(&ca) {
        roots.add(c.unwrap()).unwrap();
    }
    let client = rustls::ClientConfig::builder()
        .with_root_certificates(roots)
        .with_no_client_auth();
    let connector = tokio_rustls::TlsConnector::from(Arc::new(client));
    let tcp = tokio::net::TcpStream::connect(("127.0.0.1", port))
        .await
        .unwrap();
    let mut tls = connector
        .connect(ServerName::try_from("localhost").unwrap(), tcp)
        .await
        .expect("TLS handshake with the dashboard");
    let req = format!(
        "GET /api/campaigns HTTP/1.1\r\nhost: localhost\r\nauthorization: Bearer {READER}\r\nconnection: close\r\n\r\n"
    );
    tls.write_all(req.as_bytes()).await.unwrap();
    let mut out = Vec::new();
    tls.read_to_end(&mut out).await.ok();
    let text = String::from_utf8_lossy(&out);
    assert!(text.starts_with("HTTP/1.1 200"), "{text}");
    assert!(text.contains("\"campaigns\""), "{text}");
}
