//! `flapfarm transfer select` and `flapfarm transfer submit` as processes, on a store
//! holding a synthetic front whose maximin picks are known by hand, against a minimal
//! in-test `BenchService` (tonic on 127.0.0.1:0) that records every request and keeps
//! jobs by `client_key` as bench.proto specifies.
//!
//! The front: 9 designs on the diagonal of the normalised (C_MS, L_S) square at
//! t = 0, .05, .15, .3, .5, .62, .78, .9, 1 (C_MS = 0.1 + 0.8 t, L_S = 0.02 + 0.1 t N).
//! By the rule in docs/analysis.md the picks for k = 5 are, in pick order: t = 0 and 1
//! (the extremes), .5 (farthest from both, 0.5·√2), .78 (nearest pick .22·√2 away, beats
//! .3 at .2·√2), then .3 (.2·√2, beats .62 at .12·√2): indices 0, 8, 4, 6, 3.

use flapfarm_tests::fake_agent;
use flapfarm_tests::testdb as store_support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use fake_agent::start_fake;
use flapfarm_proto::v1;
use serde_json::{Value, json};
use store::{CampaignId, FrontMember, GenerationSummary, IndividualRow, NewCampaign, Store};
use store_support::{key, ok_eval};

const T: [f64; 9] = [0.0, 0.05, 0.15, 0.3, 0.5, 0.62, 0.78, 0.9, 1.0];

fn flapfarm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_flapfarm"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn wing_json(label: &str) -> Value {
    let text = std::fs::read_to_string(repo().join("examples/wings/ev-c.json")).unwrap();
    let mut w: Value = serde_json::from_str(&text).unwrap();
    w["label"] = json!(label);
    w
}

/// The synthetic front as generation 0 of a wing campaign (the paper's config).
async fn build(store: &Store) -> CampaignId {
    let config = std::fs::read_to_string(repo().join("examples/paper.toml")).unwrap();
    let c = store
        .create_campaign(&NewCampaign {
            name: "synthetic-front".into(),
            config_toml: config,
            config_json: json!({}),
            seed: 1,
            sim_version: "test-sim".into(),
        })
        .await
        .unwrap();
    let mut inds = Vec::new();
    let mut evals = Vec::new();
    for (i, t) in T.iter().enumerate() {
        let i = i as u32;
        inds.push(IndividualRow {
            index: i,
            genotype: json!([t]),
            genotype_hash: format!("h{i}"),
            wing: Some(wing_json(&format!("d{i}"))),
            blades: Some(1 + i % 6),
            span_m: Some(0.1 + 0.04 * f64::from(i)),
            c_ms: Some(0.1 + 0.8 * t),
        });
        let lift_n = 0.02 + 0.1 * t;
        let mut e = ok_eval(key(c, 0, i), lift_n, None);
        e.objectives = Some(vec![lift_n, 2.0 * lift_n]);
        evals.push(e);
    }
    store
        .insert_generation_individuals(c, 0, &inds)
        .await
        .unwrap();
    store.ingest_evaluations(&evals).await.unwrap();
    store
        .complete_generation(
            c,
            0,
            &GenerationSummary {
                engine_state: Some(json!({})),
                hypervolume: Some(0.1),
                igd: None,
                front: (0..T.len() as u32)
                    .map(|index| FrontMember {
                        generation: 0,
                        index,
                    })
                    .collect(),
            },
        )
        .await
        .unwrap();
    c
}

async fn output(mut cmd: Command) -> Output {
    tokio::task::spawn_blocking(move || cmd.output().unwrap())
        .await
        .unwrap()
}

fn ok(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn pick_keys(selection: &Value) -> Vec<(u64, u64)> {
    selection["picks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["generation"].as_u64().unwrap(),
                p["index"].as_u64().unwrap(),
            )
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn select_gives_the_known_maximin_picks() {
    let db = store_support::sqlite();
    let store = Store::open(&db.url).await.unwrap();
    let c = build(&store).await;
    store.close().await;
    let mut cmd = flapfarm();
    cmd.args([
        "transfer",
        "select",
        "--campaign",
        &c.0.to_string(),
        "-k",
        "5",
        "--json",
        "--db",
        &db.url,
    ]);
    let v = ok(&output(cmd).await);
    // In label (C_MS) order: t = 0, .3, .5, .78, 1.
    assert_eq!(pick_keys(&v), vec![(0, 0), (0, 3), (0, 4), (0, 6), (0, 8)]);
    let labels: Vec<&str> = v["picks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["label"].as_str().unwrap())
        .collect();
    assert_eq!(labels, ["EV-A", "EV-B", "EV-C", "EV-D", "EV-E"]);
    let order: Vec<u64> = v["picks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["pick_order"].as_u64().unwrap())
        .collect();
    assert_eq!(order, [0, 4, 2, 3, 1]);
    // Smallest normalised distance: between t = .3 and .5, 0.2·√2.
    let d = v["min_pairwise_distance"].as_f64().unwrap();
    assert!((d - 0.2 * 2f64.sqrt()).abs() < 1e-9, "{d}");
    assert_eq!(v["front_size"], 9);
    // Reproducible: the same store gives the same picks.
    let mut again = flapfarm();
    again.args([
        "transfer",
        "select",
        "--campaign",
        &c.0.to_string(),
        "-k",
        "5",
        "--json",
        "--db",
        &db.url,
    ]);
    assert_eq!(ok(&output(again).await), v);
    // Text output names every pick.
    let mut text = flapfarm();
    text.args([
        "transfer",
        "select",
        "--campaign",
        &c.0.to_string(),
        "-k",
        "5",
        "--db",
        &db.url,
    ]);
    let out = output(text).await;
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    for l in labels {
        assert!(s.contains(l), "{s}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn submit_sends_the_picks_once_with_client_keys_and_follows_them() {
    let db = store_support::sqlite();
    let store = Store::open(&db.url).await.unwrap();
    let c = build(&store).await;
    store.close().await;
    let (fake, url) = start_fake().await;
    let submit = || {
        let mut cmd = flapfarm();
        cmd.args([
            "transfer",
            "submit",
            "--campaign",
            &c.0.to_string(),
            "-k",
            "5",
            "--agent",
            &url,
        ])
        .args(["--db", &db.url, "--wait", "--json"]);
        cmd
    };
    let first = ok(&output(submit()).await);
    let reqs = fake.requests.lock().unwrap().clone();
    assert_eq!(reqs.len(), 5);
    let want = [0u32, 3, 4, 6, 8];
    for (r, (i, label)) in reqs
        .iter()
        .zip(want.iter().zip(["EV-A", "EV-B", "EV-C", "EV-D", "EV-E"]))
    {
        assert_eq!(r.client_key, format!("campaign-{}/g0/i{i}", c.0));
        assert_eq!(r.label, label);
        match &r.design {
            Some(v1::submit_job_request::Design::Campaign(d)) => {
                assert_eq!((d.campaign_id, d.generation, d.index), (c.0, 0, *i));
            }
            other => panic!("expected a campaign design, got {other:?}"),
        }
        assert_eq!(
            r.sim_lift_n, None,
            "the agent reads L_S of a campaign design itself"
        );
        // The campaign's stroke (examples/paper.toml: 5 Hz, ±40°) and its 5 cycles.
        let s = r.stroke.expect("a stroke");
        assert_eq!(s.kind, i32::from(v1::StrokeKind::Sinusoid));
        assert!((s.frequency_hz - 5.0).abs() < 1e-12);
        assert!((s.amplitude_deg - 40.0).abs() < 1e-9);
        assert_eq!(r.cycles, 5);
    }
    let jobs = first["jobs"].as_array().unwrap();
    assert_eq!(jobs.len(), 5);
    for (n, j) in jobs.iter().enumerate() {
        assert_eq!(j["state"], "reported", "{j}");
        assert_eq!(j["job_id"].as_i64().unwrap(), n as i64 + 1);
        assert_eq!(j["transfer_id"].as_i64().unwrap(), 1001 + n as i64);
    }
    // Again: the same keys, so the agent answers with the jobs it has: nothing new.
    let second = ok(&output(submit()).await);
    assert_eq!(fake.requests.lock().unwrap().len(), 10);
    assert_eq!(fake.jobs.lock().unwrap().len(), 5, "a re-run adds no job");
    assert_eq!(second["jobs"], first["jobs"]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn submit_adds_hand_designs_as_explicit_wings() {
    let db = store_support::sqlite();
    let store = Store::open(&db.url).await.unwrap();
    let c = build(&store).await;
    store.close().await;
    let (fake, url) = start_fake().await;
    let mut cmd = flapfarm();
    cmd.args([
        "transfer",
        "submit",
        "--campaign",
        &c.0.to_string(),
        "-k",
        "2",
        "--agent",
        &url,
    ])
    .args(["--db", &db.url, "--json", "--cycles", "3", "--hand"])
    .arg(repo().join("examples/wings/min.json"));
    let v = ok(&output(cmd).await);
    let reqs = fake.requests.lock().unwrap().clone();
    assert_eq!(reqs.len(), 3);
    assert!(reqs.iter().all(|r| r.cycles == 3));
    let hand = &reqs[2];
    assert!(
        hand.client_key
            .starts_with(&format!("campaign-{}/hand/", c.0)),
        "{}",
        hand.client_key
    );
    let lift = hand.sim_lift_n.expect("L_S of a hand design is sent");
    assert!(lift.is_finite() && lift > 0.0, "{lift}");
    match &hand.design {
        Some(v1::submit_job_request::Design::WingJson(w)) => {
            let w: Value = serde_json::from_str(w).unwrap();
            assert_eq!(w["label"], hand.label.as_str());
        }
        other => panic!("expected an explicit wing, got {other:?}"),
    }
    // Without --wait the states are the agent's answer.
    assert!(
        v["jobs"]
            .as_array()
            .unwrap()
            .iter()
            .all(|j| j["state"] == "queued")
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_is_one_sentence_and_a_failure_exit() {
    let db = store_support::sqlite();
    let store = Store::open(&db.url).await.unwrap();
    let c = build(&store).await;
    store.close().await;
    for (args, needle) in [
        (vec!["-k", "0", "--agent", "http://127.0.0.1:9"], "-k"),
        (vec!["--agent", "not a url"], "not a url"),
        (
            vec!["--agent", "http://127.0.0.1:9"],
            "cannot reach the bench-agent",
        ),
        (
            vec!["--agent", "http://127.0.0.1:9", "--cycles", "0"],
            "--cycles",
        ),
    ] {
        let mut cmd = flapfarm();
        cmd.args([
            "transfer",
            "submit",
            "--campaign",
            &c.0.to_string(),
            "--db",
            &db.url,
        ])
        .args(&args);
        let out = output(cmd).await;
        assert!(!out.status.success(), "{args:?} should fail");
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(e.contains(needle), "{args:?}: {e}");
        assert!(!e.contains("panicked"), "{e}");
    }
    let mut cmd = flapfarm();
    cmd.args(["transfer", "select", "--campaign", "999", "--db", &db.url]);
    let out = output(cmd).await;
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("999"));
}

/// `transfer submit -k 5 --wait --json` of a fresh campaign against a fake agent that
/// `setup` configured.
async fn submit_five_and_wait(
    setup: impl FnOnce(&fake_agent::FakeAgent),
) -> (fake_agent::FakeAgent, Output) {
    let db = store_support::sqlite();
    let store = Store::open(&db.url).await.unwrap();
    let c = build(&store).await;
    store.close().await;
    let (fake, url) = start_fake().await;
    setup(&fake);
    let mut cmd = flapfarm();
    cmd.args([
        "transfer",
        "submit",
        "--campaign",
        &c.0.to_string(),
        "-k",
        "5",
    ])
    .args(["--agent", &url, "--db", &db.url, "--wait", "--json"]);
    let out = output(cmd).await;
    (fake, out)
}

/// `transfer submit --wait` exits 1 with one sentence naming each job that did not end
/// reported (here: a saturated sensor failed EV-B), and still prints every job.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn submit_wait_exits_non_zero_when_a_job_failed() {
    let (_, out) =
        submit_five_and_wait(|fake| fake.failing.lock().unwrap().push("EV-B".into())).await;
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("1 of 5 jobs did not end reported")
            && stderr.contains("(EV-B) ended failed: ")
            && stderr.contains(flapfarm_tests::fake_agent::FAKE_FAILURE),
        "{stderr}"
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let states: Vec<&str> = v["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["state"].as_str().unwrap())
        .collect();
    assert_eq!(
        states.iter().filter(|s| **s == "reported").count(),
        4,
        "{states:?}"
    );
    assert_eq!(
        states.iter().filter(|s| **s == "failed").count(),
        1,
        "{states:?}"
    );
}

/// A design the agent refuses at submit (its predicted loads exceed the sensor) is listed
/// as `refused` with the agent's sentence; the other designs are submitted and followed,
/// and `--wait` exits 1 naming the refused one.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn submit_lists_a_refused_design_and_goes_on_with_the_others() {
    let (fake, out) =
        submit_five_and_wait(|fake| fake.refusing.lock().unwrap().push("EV-C".into())).await;
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("1 of 5 jobs did not end reported: EV-C was refused at submit: ")
            && stderr.contains(flapfarm_tests::fake_agent::FAKE_REFUSAL),
        "{stderr}"
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let jobs = v["jobs"].as_array().unwrap();
    assert_eq!(jobs.len(), 5, "{jobs:?}");
    let refused: Vec<&Value> = jobs.iter().filter(|j| j["state"] == "refused").collect();
    assert_eq!(refused.len(), 1, "{jobs:?}");
    assert_eq!(refused[0]["label"], "EV-C");
    assert_eq!(refused[0]["job_id"], 0);
    assert_eq!(
        jobs.iter().filter(|j| j["state"] == "reported").count(),
        4,
        "{jobs:?}"
    );
    assert_eq!(
        fake.jobs.lock().unwrap().len(),
        4,
        "no job for the refused design"
    );
}
