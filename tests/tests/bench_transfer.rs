//! Transfers to the rig end to end, with the real binaries on loopback: a small wing
//! campaign on `flapfarm coordinator` + a worker → its front → transfer jobs for
//! designs spread over C_MS → `flapfarm-bench-agent` (emulated rig, auto_operator) →
//! REPORTED → rows in `transfers` / `transfer_gap` with L_S, L_R ± sd, C_MS, STR and the
//! emulated flag. Then the faults of delivery: a coordinator down while the rig measures
//! (the result is delivered once it is back, exactly once in the store, and a
//! redelivery writes nothing), and RecordTransfer's validation.
//!
//! Run `cargo build --workspace --bins` first (as `.ci/run` does): the agent binary is
//! found beside the test executable.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use flapfarm_proto::v1;
use flapfarm_proto::v1::bench_service_client::BenchServiceClient;
use flapfarm_proto::v1::transfer_service_client::TransferServiceClient;
use flapfarm_tests::farm::Farm;
use flapfarm_tests::process::{Coordinator, CoordinatorOptions, start_bench_agent as start_agent};
use flapfarm_tests::rpc::wait_until_done;
use flapfarm_tests::{campaigns, store};
use serde_json::Value;
use tonic::Code;
use tonic::transport::Channel;

async fn bench(url: &str) -> BenchServiceClient<Channel> {
    BenchServiceClient::connect(url.to_string())
        .await
        .expect("connect to the agent")
}

/// Poll job `id` until `done` says so (bounded: a hang fails the test).
async fn wait_job(
    c: &mut BenchServiceClient<Channel>,
    id: i64,
    what: &str,
    done: impl Fn(&v1::BenchJob) -> bool,
) -> v1::BenchJob {
    let deadline = Instant::now() + Duration::from_secs(180);
    loop {
        let j = c
            .get_job(v1::GetJobRequest { job_id: id })
            .await
            .expect("get job")
            .into_inner();
        if done(&j) {
            return j;
        }
        assert!(
            j.state != v1::JobState::Failed as i32,
            "job {id} failed: {}",
            j.reason
        );
        assert!(Instant::now() < deadline, "job {id} never {what}: {j:?}");
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
}

fn reported(j: &v1::BenchJob) -> bool {
    j.state == v1::JobState::Reported as i32
}

fn example_wing(name: &str) -> String {
    let path: PathBuf = campaigns::examples_dir()
        .join("wings")
        .join(format!("{name}.json"));
    std::fs::read_to_string(path).expect("example wing")
}

fn f64_of(row: &Value, col: &str) -> f64 {
    row[col]
        .as_f64()
        .unwrap_or_else(|| panic!("{col} is not a number in {row}"))
}

/// Pick `k` members evenly spaced by C_MS (lowest, highest and between), distinct.
fn spread_by_c_ms(front: &v1::Front, k: usize) -> Vec<v1::FrontMember> {
    let mut members = front.members.clone();
    members.sort_by(|a, b| a.c_ms.total_cmp(&b.c_ms));
    let n = members.len();
    let mut picked: Vec<usize> = (0..k.min(n))
        .map(|i| if k <= 1 { 0 } else { i * (n - 1) / (k - 1) })
        .collect();
    picked.dedup();
    picked.into_iter().map(|i| members[i].clone()).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_campaigns_front_goes_to_the_emulated_rig_and_back_into_the_store_with_str() {
    let farm = Farm::start(1, None, None).expect("farm");
    let mut clients = farm.clients().await.expect("clients");
    let config = campaigns::paper_shrunk("bench-e2e", 12, 3).expect("config");
    let campaign = clients.submit(&config).await.expect("submit").campaign_id;
    let done = wait_until_done(&mut clients, campaign, Duration::from_secs(300))
        .await
        .expect("campaign finishes");
    assert_eq!(done.status, v1::CampaignStatus::Finished as i32, "{done:?}");
    let front = clients.front(campaign).await.expect("front");
    assert!(
        front.members.len() >= 2,
        "a front to spread over: {front:?}"
    );
    let picks = spread_by_c_ms(&front, 3);
    assert!(picks.len() >= 2);

    let dir = tempfile::tempdir().expect("tempdir");
    // The front's largest wings need more drive torque than a Nano17's 0.12 N m Tz
    // range (the emulated rig then aborts them as saturated): this rig's sensor is given
    // the ranges of an ATI Nano25 SI-125-3 (125 / 125 / 500 N, 3 N m).
    let agent = start_agent(
        dir.path(),
        &format!(
            "agent_id = \"e2e-rig\"\ncoordinator = \"{}\"\nauto_operator = true\n\
             [rig]\nkind = \"emulated\"\nseed = 11\ntime_scale = 0.0\n\
             [rig.guard]\nrange = [125.0, 125.0, 500.0, 3.0, 3.0, 3.0]\n",
            farm.coordinator.url()
        ),
    );
    let mut c = bench(&agent.url).await;
    let mut jobs = Vec::new();
    for m in &picks {
        let j = c
            .submit_job(v1::SubmitJobRequest {
                design: Some(v1::submit_job_request::Design::Campaign(
                    v1::CampaignDesign {
                        campaign_id: campaign,
                        generation: m.generation,
                        index: m.index,
                    },
                )),
                client_key: format!("bench-e2e/{}/{}", m.generation, m.index),
                ..Default::default()
            })
            .await
            .expect("submit a campaign design")
            .into_inner();
        assert_eq!(j.sim_lift_source, "campaign");
        assert!(
            (j.c_ms - m.c_ms).abs() <= 1e-12,
            "the campaign's C_MS: {j:?}"
        );
        jobs.push(j);
    }
    for j in &jobs {
        let r = wait_job(&mut c, j.job_id, "reported", reported).await;
        assert!(r.transfer_id > 0);
        assert!(r.result.as_ref().is_some_and(|x| x.emulated));
    }

    // What the store holds: one measured, emulated row per job, beside its L_S.
    let rows = store::query(
        &farm.db,
        &format!(
            "SELECT t.agent_id, t.agent_job_id, t.generation, t.idx, t.emulated, \
             t.artefact_path, t.artefact_sha256, t.cycles, g.l_s_n, g.l_r_n, g.l_r_sd_n, \
             g.l_max_n, g.str, g.c_ms, e.lift_mean_n AS evaluated_lift_n \
             FROM transfers t JOIN transfer_gap g ON g.transfer_id = t.transfer_id \
             JOIN evaluations e ON e.campaign_id = t.campaign_id \
             AND e.generation = t.generation AND e.idx = t.idx \
             WHERE t.campaign_id = {campaign} ORDER BY t.agent_job_id"
        ),
    )
    .expect("transfer rows");
    assert_eq!(rows.len(), jobs.len(), "{rows:?}");
    let l_max = rows
        .iter()
        .map(|r| f64_of(r, "l_s_n"))
        .fold(f64::NEG_INFINITY, f64::max);
    for (row, job) in rows.iter().zip(&jobs) {
        assert_eq!(row["agent_id"], "e2e-rig");
        assert_eq!(row["agent_job_id"].as_i64(), Some(job.job_id));
        assert_eq!(row["emulated"].as_i64(), Some(1), "stored as emulated");
        assert_eq!(row["cycles"].as_i64(), Some(5));
        let l_s = f64_of(row, "l_s_n");
        assert_eq!(l_s.to_bits(), f64_of(row, "evaluated_lift_n").to_bits());
        let l_r = f64_of(row, "l_r_n");
        assert!(l_r.is_finite() && f64_of(row, "l_r_sd_n") >= 0.0);
        assert_eq!(f64_of(row, "l_max_n").to_bits(), l_max.to_bits());
        let str_gap = f64_of(row, "str");
        assert!(
            (str_gap - (l_r - l_s) / l_max).abs() <= 1e-12 * str_gap.abs().max(1.0),
            "STR = (L_R - L_S) / L_max: {row}"
        );
        assert_eq!(f64_of(row, "c_ms").to_bits(), job.c_ms.to_bits());
        let path = row["artefact_path"].as_str().expect("artefact path");
        assert!(
            Path::new(path).exists(),
            "the raw archive {path} is on the rig host"
        );
        assert_eq!(row["artefact_sha256"].as_str().map(str::len), Some(64));
    }
    // The picks are spread over C_MS.
    let c_ms: Vec<f64> = rows.iter().map(|r| f64_of(r, "c_ms")).collect();
    assert!(c_ms.windows(2).any(|w| w[0] != w[1]), "{c_ms:?}");

    // ListTransfers shows the same rows, labelled emulated, with STR.
    let mut t = TransferServiceClient::connect(farm.coordinator.url())
        .await
        .expect("connect transfer service");
    let listed = t
        .list_transfers(v1::ListTransfersRequest {
            campaign_id: Some(campaign),
            limit: 0,
        })
        .await
        .expect("list transfers")
        .into_inner()
        .transfers;
    assert_eq!(listed.len(), jobs.len());
    assert!(
        listed
            .iter()
            .all(|x| x.emulated && x.str.is_some() && x.status == "measured")
    );
    // The store's event log has one transfer.recorded event per job.
    let events = store::scalar(
        &farm.db,
        &format!(
            "SELECT COUNT(*) FROM events WHERE campaign_id = {campaign} \
             AND kind = 'transfer.recorded'"
        ),
    )
    .expect("events");
    assert_eq!(events, jobs.len() as i64);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_result_measured_while_the_coordinator_is_down_is_delivered_later_exactly_once() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = store::db_arg(&dir.path().join("store.db"));
    let mut coordinator = Coordinator::start(CoordinatorOptions::new(db.clone())).expect("up");
    let agent_dir = dir.path().join("agent");
    std::fs::create_dir_all(&agent_dir).expect("agent dir");
    // Real time: the run takes seconds, so the coordinator goes down during it.
    let agent = start_agent(
        &agent_dir,
        &format!(
            "agent_id = \"outage-rig\"\ncoordinator = \"{}\"\nauto_operator = true\n\
             [rig]\nkind = \"emulated\"\ntime_scale = 1.0\n\
             [delivery]\nretry_initial_ms = 50\nretry_max_ms = 400\ntimeout_ms = 2000\n",
            coordinator.url()
        ),
    );
    let mut c = bench(&agent.url).await;
    let job = c
        .submit_job(v1::SubmitJobRequest {
            design: Some(v1::submit_job_request::Design::WingJson(example_wing(
                "cd-b",
            ))),
            sim_lift_n: Some(0.03),
            ..Default::default()
        })
        .await
        .expect("submit")
        .into_inner();
    wait_job(&mut c, job.job_id, "running", |j| {
        j.state == v1::JobState::Running as i32
    })
    .await;
    coordinator.kill().expect("coordinator down");

    let waiting = wait_job(&mut c, job.job_id, "measured with failed deliveries", |j| {
        j.state == v1::JobState::Measured as i32 && j.delivery_attempts >= 2
    })
    .await;
    assert!(!waiting.last_delivery_error.is_empty());
    assert_eq!(waiting.transfer_id, 0);

    let coordinator = coordinator.restart_same_port().expect("coordinator back");
    let done = wait_job(&mut c, job.job_id, "reported", reported).await;
    assert!(done.transfer_id > 0);
    let count = |db: &str| {
        store::scalar(
            db,
            &format!(
                "SELECT COUNT(*) FROM transfers WHERE agent_id = 'outage-rig' \
                 AND agent_job_id = {}",
                job.job_id
            ),
        )
        .expect("count")
    };
    assert_eq!(count(&db), 1);
    let row = store::query(
        &db,
        &format!(
            "SELECT transfer_id, emulated, campaign_id, lift_mean_n FROM transfers \
             WHERE agent_job_id = {}",
            job.job_id
        ),
    )
    .expect("row");
    assert_eq!(row[0]["transfer_id"].as_i64(), Some(done.transfer_id));
    assert_eq!(row[0]["emulated"].as_i64(), Some(1));
    assert!(
        row[0]["campaign_id"].is_null(),
        "an explicit wing has no campaign"
    );
    let result = done.result.clone().expect("result");
    assert_eq!(
        f64_of(&row[0], "lift_mean_n").to_bits(),
        result.lift_mean_n.to_bits()
    );

    // The acknowledgement lost on the way back: the same delivery again writes nothing.
    let mut t = TransferServiceClient::connect(coordinator.url())
        .await
        .expect("connect");
    let again = t
        .record_transfer(v1::RecordTransferRequest {
            agent_id: "outage-rig".into(),
            job_id: done.job_id,
            campaign: None,
            wing_json: done.wing_json.clone(),
            label: done.label.clone(),
            sim_lift_n: done.sim_lift_n,
            stroke: done.stroke,
            result: Some(result.clone()),
        })
        .await
        .expect("redelivery")
        .into_inner();
    assert_eq!(again.transfer_id, done.transfer_id);
    assert!(!again.created);
    assert_eq!(count(&db), 1, "exactly once in the store");

    // The same key with a different measurement is refused, not silently merged.
    let mut other = result;
    other.artefact_sha256 = "0".repeat(64);
    let e = t
        .record_transfer(v1::RecordTransferRequest {
            agent_id: "outage-rig".into(),
            job_id: done.job_id,
            campaign: None,
            wing_json: done.wing_json.clone(),
            label: done.label.clone(),
            sim_lift_n: done.sim_lift_n,
            stroke: done.stroke,
            result: Some(other),
        })
        .await
        .expect_err("a different measurement under the same key");
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert_eq!(count(&db), 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn record_transfer_refuses_bad_requests_naming_the_field_and_writes_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = store::db_arg(&dir.path().join("store.db"));
    let coordinator = Coordinator::start(CoordinatorOptions::new(db.clone())).expect("up");
    let mut t = TransferServiceClient::connect(coordinator.url())
        .await
        .expect("connect");
    let good = v1::RecordTransferRequest {
        agent_id: "val-rig".into(),
        job_id: 1,
        campaign: None,
        wing_json: example_wing("cd-a"),
        label: "CD-A".into(),
        sim_lift_n: 0.02,
        stroke: None,
        result: Some(v1::BenchResult {
            lift_mean_n: 0.018,
            lift_sd_n: 0.001,
            per_cycle_lift_n: vec![0.017, 0.018, 0.019],
            drive_power_mean_w: Some(0.4),
            cycles: 3,
            artefact_path: "/var/lib/flapfarm/job-1.rec.gz".into(),
            artefact_sha256: "a".repeat(64),
            emulated: true,
            rig: "emulated (seed 1)".into(),
            measured_unix_ms: 1,
            bias_ft: vec![0.0; 6],
            mechanisms: Some(v1::EmulatedMechanisms {
                all_n: 0.018,
                no_wake_memory_n: 0.019,
                no_camber_n: 0.017,
                no_friction_n: 0.018,
                no_actuator_n: 0.018,
                no_span_correction_n: 0.02,
                no_induced_inflow_n: 0.019,
                commanded_amplitude_rad: 0.698,
                achieved_amplitude_rad: 0.69,
                saturation_fraction: 0.0,
            }),
        }),
    };
    let cases: Vec<(v1::RecordTransferRequest, Code, &str)> = vec![
        (
            v1::RecordTransferRequest {
                agent_id: String::new(),
                ..good.clone()
            },
            Code::InvalidArgument,
            "agent_id",
        ),
        (
            v1::RecordTransferRequest {
                job_id: 0,
                ..good.clone()
            },
            Code::InvalidArgument,
            "job_id",
        ),
        (
            v1::RecordTransferRequest {
                result: None,
                ..good.clone()
            },
            Code::InvalidArgument,
            "result",
        ),
        (
            v1::RecordTransferRequest {
                wing_json: "{\"blades\": []}".into(),
                ..good.clone()
            },
            Code::InvalidArgument,
            "wing_json",
        ),
        (
            v1::RecordTransferRequest {
                sim_lift_n: f64::NAN,
                ..good.clone()
            },
            Code::InvalidArgument,
            "sim_lift_n",
        ),
        (
            v1::RecordTransferRequest {
                result: good.result.clone().map(|r| v1::BenchResult {
                    lift_mean_n: f64::INFINITY,
                    ..r
                }),
                ..good.clone()
            },
            Code::InvalidArgument,
            "lift_mean_n",
        ),
        (
            v1::RecordTransferRequest {
                result: good.result.clone().map(|r| v1::BenchResult {
                    mechanisms: r.mechanisms.map(|m| v1::EmulatedMechanisms {
                        saturation_fraction: 2.0,
                        ..m
                    }),
                    ..r
                }),
                ..good.clone()
            },
            Code::InvalidArgument,
            "mechanisms.saturation_fraction",
        ),
        (
            v1::RecordTransferRequest {
                result: good.result.clone().map(|r| v1::BenchResult {
                    mechanisms: r.mechanisms.map(|m| v1::EmulatedMechanisms {
                        no_camber_n: f64::NAN,
                        ..m
                    }),
                    ..r
                }),
                ..good.clone()
            },
            Code::InvalidArgument,
            "mechanisms.no_camber_n",
        ),
        (
            v1::RecordTransferRequest {
                campaign: Some(v1::CampaignDesign {
                    campaign_id: 77,
                    generation: 0,
                    index: 0,
                }),
                ..good.clone()
            },
            Code::NotFound,
            "77/0/0",
        ),
    ];
    for (req, code, field) in cases {
        let e = t.record_transfer(req).await.expect_err(field);
        assert_eq!(e.code(), code, "{field}: {e:?}");
        assert!(e.message().contains(field), "{field}: {}", e.message());
    }
    assert_eq!(
        store::scalar(&db, "SELECT COUNT(*) FROM transfers").expect("count"),
        0,
        "nothing refused was stored"
    );
    let ok = t.record_transfer(good).await.expect("good").into_inner();
    assert!(ok.created);
    assert_eq!(
        store::scalar(
            &db,
            "SELECT COUNT(*) FROM transfers WHERE mechanisms_json IS NOT NULL"
        )
        .expect("count"),
        1,
        "the emulated rig's breakdown is stored with the transfer"
    );
    let gap = store::query(
        &db,
        "SELECT emulated, l_s_n, l_r_n, str, c_ms FROM transfer_gap",
    )
    .expect("gap");
    assert_eq!(gap.len(), 1);
    assert_eq!(gap[0]["emulated"].as_i64(), Some(1));
    let c_ms = f64_of(&gap[0], "c_ms");
    assert!(
        c_ms > 0.0 && c_ms <= 1.0,
        "C_MS from the paper's normalisers: {c_ms}"
    );
    let str_gap = f64_of(&gap[0], "str");
    assert!((str_gap - (0.018 - 0.02) / 0.02).abs() < 1e-12, "{str_gap}");
}
