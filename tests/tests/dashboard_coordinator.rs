//! `flapfarm coordinator --metrics-listen 127.0.0.1:0 --dashboard` end to end: real
//! coordinator and worker processes on loopback, a wing campaign submitted over gRPC,
//! and the dashboard read on the metrics port while it runs:
//!
//! - the dashboard's API answers beside `/metrics`, which still works;
//! - the Workers page's API shows both workers connected, with the leases the
//!   coordinator holds for them (job keys of the campaign, attempts, ages), which a
//!   dashboard over the store alone cannot show;
//! - once the campaign is finished no lease is left, and the workers stay connected.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use flapfarm_tests::http;
use flapfarm_tests::process::{Coordinator, CoordinatorOptions, start_worker};
use flapfarm_tests::rpc::{Clients, wait_until_done};
use flapfarm_tests::{campaigns, store};
use serde_json::Value;

fn workers_page(addr: SocketAddr) -> Value {
    let r = http::get(addr, "/api/workers", None).expect("GET /api/workers");
    assert_eq!(r.status, 200, "{}", r.body);
    r.json()
}

/// The Workers page once `n` workers are connected (they register as they start).
fn page_with_connected(addr: SocketAddr, n: usize) -> Value {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let page = workers_page(addr);
        let connected = page["workers"].as_array().map_or(0, |ws| {
            ws.iter().filter(|w| w["live"]["connected"] == true).count()
        });
        if connected == n {
            return page;
        }
        assert!(
            Instant::now() < deadline,
            "{n} workers not connected after 60 s: {page}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The Workers page while some worker holds a lease (polled: leases come and go as
/// results arrive).
fn page_with_leases(addr: SocketAddr) -> Value {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let page = workers_page(addr);
        if page["leased"].as_u64().unwrap_or(0) > 0 {
            return page;
        }
        assert!(
            Instant::now() < deadline,
            "no lease seen on the Workers page in 120 s: {page}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn metric(text: &str, name: &str) -> f64 {
    text.lines()
        .find(|l| l.starts_with(name) && l[name.len()..].starts_with(' '))
        .and_then(|l| l.rsplit(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no {name} in\n{text}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_coordinators_dashboard_shows_a_running_campaign_its_workers_and_their_leases() {
    let dir = tempfile::tempdir().unwrap();
    let db = store::db_arg(&dir.path().join("farm.db"));
    let mut options = CoordinatorOptions::new(db.clone());
    options.extra_args = ["--metrics-listen", "127.0.0.1:0", "--dashboard"]
        .map(String::from)
        .to_vec();
    let mut coordinator = Coordinator::start(options).expect("start the coordinator");
    let web = coordinator
        .proc
        .wait_ready("metrics", Duration::from_secs(30))
        .expect("the metrics address");
    let _workers = ["w0", "w1"]
        .map(|name| start_worker(&coordinator.url(), Some(1), name).expect("start a worker"));

    // Before any campaign: connected, holding nothing.
    let idle = tokio::task::block_in_place(|| page_with_connected(web, 2));
    assert_eq!(
        (idle["live"].clone(), idle["leased"].clone()),
        (true.into(), 0.into()),
        "{idle}"
    );

    let mut clients = Clients::connect(&coordinator.url()).await.unwrap();
    let config = campaigns::paper_slow("coordinator-dashboard", 16, 10, 20).unwrap();
    let id = clients.submit(&config).await.expect("submit").campaign_id;

    let page = tokio::task::block_in_place(|| page_with_leases(web));
    assert_eq!(page["live"], true, "{page}");
    let workers = page["workers"].as_array().unwrap();
    let connected: Vec<&Value> = workers
        .iter()
        .filter(|w| w["live"]["connected"] == true)
        .collect();
    let mut names: Vec<&str> = connected
        .iter()
        .filter_map(|w| w["name"].as_str())
        .collect();
    names.sort_unstable();
    assert_eq!(names, ["w0", "w1"], "{page}");
    let holding: Vec<&Value> = connected
        .iter()
        .flat_map(|w| w["live"]["jobs"].as_array().unwrap())
        .collect();
    assert!(!holding.is_empty(), "{page}");
    for j in &holding {
        let key = j["key"].as_str().unwrap();
        assert!(
            key.starts_with(&format!("{id}/")),
            "{key} is not of campaign {id}"
        );
        assert!(j["attempt"].as_u64().unwrap() >= 1, "{j}");
        assert!(j["age_ms"].is_u64(), "{j}");
    }
    for w in &connected {
        let l = &w["live"];
        assert_eq!(
            l["leases"].as_u64().unwrap() as usize,
            l["jobs"].as_array().unwrap().len(),
            "{w}"
        );
    }

    // The other pages' calls answer on the same port, and /metrics still does.
    let list = http::get(web, "/api/campaigns", None).unwrap();
    assert_eq!(list.status, 200, "{}", list.body);
    assert_eq!(list.json()["campaigns"][0]["id"], id);
    let one = http::get(web, &format!("/api/campaigns/{id}"), None).unwrap();
    assert_eq!(one.status, 200, "{}", one.body);
    let metrics = http::get(web, "/metrics", None).unwrap();
    assert_eq!(metrics.status, 200);
    assert_eq!(metric(&metrics.body, "flapfarm_workers_connected"), 2.0);

    let done = wait_until_done(&mut clients, id, Duration::from_secs(300))
        .await
        .expect("the campaign finishes");
    assert_eq!(
        done.status,
        flapfarm_proto::v1::CampaignStatus::Finished as i32,
        "{done:?}"
    );
    let after = workers_page(web);
    assert_eq!(after["leased"], 0, "{after}");
    assert_eq!(after["pending"], 0, "{after}");
    let still = after["workers"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|w| w["live"]["connected"] == true)
        .count();
    assert_eq!(still, 2, "{after}");
    let stored = store::scalar(
        &db,
        &format!("SELECT COUNT(*) FROM evaluations WHERE campaign_id = {id}"),
    )
    .unwrap();
    let page = workers_page(web);
    let listed: u64 = page["workers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w["running_evaluations"].as_u64().unwrap())
        .sum();
    assert_eq!(listed, 0, "no generation is running any more: {page}");
    assert!(stored > 0);
    coordinator.kill().ok();
}
