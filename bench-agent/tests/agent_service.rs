//! The agent's gRPC service against an in-process agent on `127.0.0.1:0` with the
//! emulated rig (no coordinator): limits refused at submit, malformed requests named,
//! one rig = one job with the operator's steps checked in order, sensor faults failing
//! the job with the rig's reason, the job database surviving a restart, idempotent submits.

use std::path::Path;
use std::time::{Duration, Instant};

use bench_agent::agent::Agent;
use bench_agent::config::AgentConfig;
use flapfarm_proto::v1;
use flapfarm_proto::v1::bench_service_client::BenchServiceClient;
use tokio::net::TcpListener;
use tokio::sync::oneshot;
use tonic::Code;
use tonic::transport::Channel;

/// An agent serving on loopback; stopped (and its state file closed) by [`Served::stop`].
struct Served {
    agent: Agent,
    client: BenchServiceClient<Channel>,
    url: String,
    stop: Option<oneshot::Sender<()>>,
    server: tokio::task::JoinHandle<()>,
}

impl Served {
    async fn start(dir: &Path, extra_toml: &str) -> Served {
        let text = format!(
            "agent_id = \"test-rig\"\nlisten = \"127.0.0.1:0\"\n{extra_toml}\n\
             [rig]\nkind = \"emulated\"\nseed = 3\ntime_scale = 0.0\n"
        );
        Served::start_with(dir, &text).await
    }

    async fn start_with(dir: &Path, toml_text: &str) -> Served {
        let cfg = AgentConfig::from_toml(toml_text, dir).expect("config");
        let agent = Agent::start(cfg).await.expect("agent starts");
        let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
        let addr = listener.local_addr().expect("addr");
        let (tx, rx) = oneshot::channel::<()>();
        let a = agent.clone();
        let server = tokio::spawn(async move {
            let open = flapfarm_rpc::security::ServerSecurity::open(
                &flapfarm_rpc::security::BENCH_AGENT_ACCESS,
            );
            bench_agent::server::serve(a, listener, &open, async {
                let _ = rx.await;
            })
            .await
            .expect("server");
        });
        let url = format!("http://{addr}");
        let client = BenchServiceClient::connect(url.clone())
            .await
            .expect("connect");
        Served {
            agent,
            client,
            url,
            stop: Some(tx),
            server,
        }
    }

    async fn stop(mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        let _ = self.server.await;
        self.agent.shutdown(Duration::from_secs(10)).await;
        self.agent.jobdb().close().await;
    }
}

fn wing_json(name: &str) -> String {
    let path = format!(
        "{}/../examples/wings/{name}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    std::fs::read_to_string(path).expect("example wing")
}

fn explicit(wing: &str, key: &str) -> v1::SubmitJobRequest {
    v1::SubmitJobRequest {
        design: Some(v1::submit_job_request::Design::WingJson(wing_json(wing))),
        sim_lift_n: Some(0.02),
        label: String::new(),
        stroke: None,
        cycles: 0,
        client_key: key.into(),
    }
}

fn state(j: &v1::BenchJob) -> v1::JobState {
    v1::JobState::try_from(j.state).expect("known state")
}

async fn get(c: &mut BenchServiceClient<Channel>, id: i64) -> v1::BenchJob {
    c.get_job(v1::GetJobRequest { job_id: id })
        .await
        .expect("get job")
        .into_inner()
}

/// Poll until job `id` is in one of `states` (bounded, so a hang fails the test).
async fn wait_for(
    c: &mut BenchServiceClient<Channel>,
    id: i64,
    states: &[v1::JobState],
) -> v1::BenchJob {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let j = get(c, id).await;
        if states.contains(&state(&j)) {
            return j;
        }
        assert!(
            Instant::now() < deadline,
            "job {id} never reached {states:?}; last {:?} ({})",
            state(&j),
            j.reason
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

async fn step(
    c: &mut BenchServiceClient<Channel>,
    id: i64,
    action: v1::OperatorAction,
) -> Result<v1::BenchJob, tonic::Status> {
    c.operator_step(v1::OperatorStepRequest {
        job_id: id,
        action: action.into(),
        note: String::new(),
    })
    .await
    .map(|r| r.into_inner())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reflection_lists_only_the_services_the_agent_serves() {
    let dir = tempfile::tempdir().expect("tempdir");
    let served = Served::start(dir.path(), "").await;
    let channel = flapfarm_tests::rpc::connect(&served.url, Duration::from_secs(30))
        .await
        .expect("connect");
    let mut services = flapfarm_tests::rpc::reflection_services(channel)
        .await
        .expect("reflection");
    services.sort();
    assert_eq!(
        services,
        [
            "flapfarm.v1.BenchService",
            "grpc.health.v1.Health",
            "grpc.reflection.v1.ServerReflection",
        ]
    );
    served.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn jobs_beyond_the_rigs_limits_are_refused_at_submit_naming_the_limit() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut s = Served::start(dir.path(), "").await;
    let with_stroke = |amplitude_deg: f64, frequency_hz: f64, cycles: u32| v1::SubmitJobRequest {
        stroke: Some(v1::StrokeSpec {
            kind: v1::StrokeKind::Sinusoid.into(),
            frequency_hz,
            amplitude_deg,
        }),
        cycles,
        ..explicit("cd-a", "")
    };
    for (req, limit) in [
        (with_stroke(80.0, 5.0, 5), "max_amplitude_rad"),
        (with_stroke(40.0, 25.0, 5), "max_frequency_hz"),
        (with_stroke(40.0, 5.0, 5000), "max_cycles"),
    ] {
        let e = s.client.submit_job(req).await.expect_err("refused");
        assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
        assert!(e.message().contains(limit), "{limit}: {}", e.message());
    }
    // A wing whose reach (root offset + span) does not fit the rig's enclosure.
    let mut wide: serde_json::Value = serde_json::from_str(&wing_json("cd-a")).expect("json");
    wide["root_offset_m"] = serde_json::json!(0.4);
    let e = s
        .client
        .submit_job(v1::SubmitJobRequest {
            design: Some(v1::submit_job_request::Design::WingJson(wide.to_string())),
            ..explicit("cd-a", "")
        })
        .await
        .expect_err("too wide");
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(e.message().contains("max_span_m"), "{}", e.message());
    // Nothing refused was queued.
    let jobs = s
        .client
        .list_jobs(v1::ListJobsRequest::default())
        .await
        .expect("list")
        .into_inner()
        .jobs;
    assert!(jobs.is_empty(), "{jobs:?}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_design_whose_predicted_loads_exceed_the_sensor_is_refused_in_one_sentence() {
    // A sensor whose Ty range (2 mN·m) CD-B's lift at r₂ exceeds; every other range a
    // Nano17's.
    let dir = tempfile::tempdir().expect("tempdir");
    let text = "agent_id = \"small-sensor\"\nlisten = \"127.0.0.1:0\"\n\
                [rig]\nkind = \"emulated\"\ntime_scale = 0.0\n\
                [rig.guard]\nrange = [12.0, 12.0, 17.0, 0.12, 0.002, 0.12]\n";
    let mut s = Served::start_with(dir.path(), text).await;
    let e = s
        .client
        .submit_job(v1::SubmitJobRequest {
            label: "CD-B".into(),
            ..explicit("cd-b", "")
        })
        .await
        .expect_err("over the sensor's range");
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    let m = e.message();
    for want in [
        "\"CD-B\"",
        "predicted peak Ty",
        "N·m exceeds the sensor's Ty range 0.002 N·m",
    ] {
        assert!(m.contains(want), "{want:?} missing in {m:?}");
    }
    assert_eq!(m.lines().count(), 1, "one sentence: {m:?}");
    // MIN (50 mm, no lift) fits the same sensor; nothing refused was queued.
    let ok = s
        .client
        .submit_job(explicit("min", ""))
        .await
        .expect("MIN fits")
        .into_inner();
    let jobs = s
        .client
        .list_jobs(v1::ListJobsRequest::default())
        .await
        .expect("list")
        .into_inner()
        .jobs;
    assert_eq!(
        jobs.iter().map(|j| j.job_id).collect::<Vec<_>>(),
        vec![ok.job_id]
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_result_of_the_emulated_physics_carries_what_each_mechanism_contributed() {
    let dir = tempfile::tempdir().expect("tempdir");
    let text = "agent_id = \"physics-rig\"\nlisten = \"127.0.0.1:0\"\nauto_operator = true\n\
                [rig]\nkind = \"emulated\"\ntime_scale = 0.0\n";
    let mut s = Served::start_with(dir.path(), text).await;
    let j = s
        .client
        .submit_job(explicit("cd-b", ""))
        .await
        .expect("submit")
        .into_inner();
    let j = wait_for(
        &mut s.client,
        j.job_id,
        &[v1::JobState::Measured, v1::JobState::Failed],
    )
    .await;
    assert_eq!(state(&j), v1::JobState::Measured, "{}", j.reason);
    let r = j.result.expect("a result");
    let m = r
        .mechanisms
        .expect("the physical reality explains its result");
    // The breakdown is of the same build, noise-free: its lift is the measured one up to
    // the sensor chain's noise (3 mN per sample, averaged over tens of thousands).
    assert!(
        (m.all_n - r.lift_mean_n).abs() < 0.1 * m.all_n.abs() + 0.003,
        "{m:?} vs {}",
        r.lift_mean_n
    );
    assert!((m.commanded_amplitude_rad - 40f64.to_radians()).abs() < 1e-9);
    assert!(
        m.achieved_amplitude_rad > 0.0
            && m.achieved_amplitude_rad <= 1.2 * m.commanded_amplitude_rad
    );
    assert!((0.0..=1.0).contains(&m.saturation_fraction));
    // And it survives a restart: it is stored with the result.
    let id = j.job_id;
    s.stop().await;
    let mut s = Served::start_with(dir.path(), text).await;
    let again = get(&mut s.client, id).await.result.expect("stored result");
    assert_eq!(again.mechanisms, Some(m));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_requests_are_invalid_arguments_naming_the_field() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut s = Served::start(dir.path(), "").await;
    let c = &mut s.client;
    let e = c
        .submit_job(v1::SubmitJobRequest {
            design: None,
            ..explicit("cd-a", "")
        })
        .await
        .expect_err("no design");
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("design"), "{}", e.message());
    let e = c
        .submit_job(v1::SubmitJobRequest {
            design: Some(v1::submit_job_request::Design::WingJson("{".into())),
            ..explicit("cd-a", "")
        })
        .await
        .expect_err("bad wing");
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("wing_json"), "{}", e.message());
    let e = c
        .submit_job(v1::SubmitJobRequest {
            stroke: Some(v1::StrokeSpec {
                kind: 0,
                frequency_hz: -3.0,
                amplitude_deg: 0.0,
            }),
            ..explicit("cd-a", "")
        })
        .await
        .expect_err("negative frequency");
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("frequency_hz"), "{}", e.message());
    let e = c
        .submit_job(v1::SubmitJobRequest {
            sim_lift_n: Some(f64::NAN),
            ..explicit("cd-a", "")
        })
        .await
        .expect_err("NaN lift");
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("sim_lift_n"), "{}", e.message());
    // A campaign design needs a coordinator; this agent has none.
    let e = c
        .submit_job(v1::SubmitJobRequest {
            design: Some(v1::submit_job_request::Design::Campaign(
                v1::CampaignDesign {
                    campaign_id: 1,
                    generation: 0,
                    index: 0,
                },
            )),
            ..explicit("cd-a", "")
        })
        .await
        .expect_err("no coordinator");
    assert_eq!(e.code(), Code::Unavailable);
    assert!(e.message().contains("coordinator"), "{}", e.message());
    let e = c
        .get_job(v1::GetJobRequest { job_id: 0 })
        .await
        .expect_err("id 0");
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("job_id"), "{}", e.message());
    let e = c
        .get_job(v1::GetJobRequest { job_id: 999 })
        .await
        .expect_err("unknown");
    assert_eq!(e.code(), Code::NotFound);
    let e = c
        .operator_step(v1::OperatorStepRequest {
            job_id: 1,
            action: 0,
            note: String::new(),
        })
        .await
        .expect_err("no action");
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("action"), "{}", e.message());
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_rig_runs_one_job_and_the_operator_steps_are_checked_in_order() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut s = Served::start(dir.path(), "").await;
    let a = s
        .client
        .submit_job(explicit("cd-a", "a"))
        .await
        .expect("submit a")
        .into_inner();
    let b = s
        .client
        .submit_job(explicit("cd-b", "b"))
        .await
        .expect("submit b")
        .into_inner();
    assert_eq!(state(&a), v1::JobState::AwaitingBuild, "the rig was free");
    assert_eq!(state(&b), v1::JobState::Queued, "the rig is taken by a");
    assert_eq!(a.sim_lift_source, "given");
    assert!(a.c_ms > 0.0 && a.c_ms <= 1.0, "{}", a.c_ms);

    let e = step(&mut s.client, b.job_id, v1::OperatorAction::Built)
        .await
        .expect_err("b waits for the rig");
    assert_eq!(e.code(), Code::FailedPrecondition);
    assert!(e.message().contains("QUEUED"), "{}", e.message());
    let e = step(&mut s.client, a.job_id, v1::OperatorAction::Start)
        .await
        .expect_err("not built");
    assert_eq!(e.code(), Code::FailedPrecondition);
    assert!(e.message().contains("BUILT"), "{}", e.message());

    let j = step(&mut s.client, a.job_id, v1::OperatorAction::Built)
        .await
        .expect("built");
    assert_eq!(state(&j), v1::JobState::AwaitingMount);
    let e = step(&mut s.client, a.job_id, v1::OperatorAction::Start)
        .await
        .expect_err("not mounted");
    assert!(e.message().contains("MOUNTED"), "{}", e.message());
    let j = step(&mut s.client, a.job_id, v1::OperatorAction::Mounted)
        .await
        .expect("mounted");
    assert!(j.mounted);
    step(&mut s.client, a.job_id, v1::OperatorAction::Start)
        .await
        .expect("start");
    // No coordinator: the measured result stays on the agent, MEASURED.
    let j = wait_for(
        &mut s.client,
        a.job_id,
        &[v1::JobState::Measured, v1::JobState::Failed],
    )
    .await;
    assert_eq!(state(&j), v1::JobState::Measured, "{}", j.reason);
    let r = j.result.as_ref().expect("result");
    assert!(r.emulated, "the emulated rig's result is labelled emulated");
    assert_eq!(r.cycles, 5);
    assert_eq!(r.per_cycle_lift_n.len(), 5);
    assert!(r.lift_mean_n.is_finite() && r.lift_sd_n >= 0.0);
    let archive = std::fs::read(&r.artefact_path).expect("the archive is on disk");
    assert_eq!(
        bench_agent::archive::sha256_hex(&archive),
        r.artefact_sha256
    );
    let kinds: Vec<(&str, &str)> = j
        .events
        .iter()
        .map(|e| (e.kind.as_str(), e.actor.as_str()))
        .collect();
    for want in [
        ("submitted", "client"),
        ("built", "operator"),
        ("mounted", "operator"),
        ("start", "operator"),
        ("measured", "rig"),
    ] {
        assert!(kinds.contains(&want), "{want:?} in {kinds:?}");
    }
    // The rig is free again: b is next (promoted right after a's result is stored).
    let b = wait_for(&mut s.client, b.job_id, &[v1::JobState::AwaitingBuild]).await;
    let b = s
        .client
        .cancel_job(v1::CancelJobRequest {
            job_id: b.job_id,
            reason: "wing damaged".into(),
        })
        .await
        .expect("cancel")
        .into_inner();
    assert_eq!(state(&b), v1::JobState::Cancelled);
    assert_eq!(b.reason, "wing damaged");
    let e = s
        .client
        .cancel_job(v1::CancelJobRequest {
            job_id: a.job_id,
            reason: String::new(),
        })
        .await
        .expect_err("a measured job cannot be cancelled");
    assert_eq!(e.code(), Code::FailedPrecondition);
    let status = s
        .client
        .get_rig_status(v1::GetRigStatusRequest {})
        .await
        .expect("status")
        .into_inner();
    assert!(status.emulated);
    assert_eq!(status.active_job_id, 0);
    assert_eq!(
        status.outbox_pending, 1,
        "a's result waits for a coordinator"
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lost_or_saturated_sensor_fails_the_job_with_the_rigs_reason() {
    for (fault, words) in [
        ("sensor_drop_after_s", "force sensor lost"),
        ("saturate_after_s", "saturated"),
    ] {
        let dir = tempfile::tempdir().expect("tempdir");
        let text = format!(
            "agent_id = \"fault-rig\"\nlisten = \"127.0.0.1:0\"\nauto_operator = true\n\
             [rig]\nkind = \"emulated\"\ntime_scale = 0.0\n[rig.faults]\n{fault} = 1.0\n"
        );
        let mut s = Served::start_with(dir.path(), &text).await;
        let j = s
            .client
            .submit_job(explicit("cd-a", ""))
            .await
            .expect("submit")
            .into_inner();
        let j = wait_for(
            &mut s.client,
            j.job_id,
            &[v1::JobState::Failed, v1::JobState::Measured],
        )
        .await;
        assert_eq!(state(&j), v1::JobState::Failed, "{fault}");
        assert!(j.reason.contains(words), "{fault}: {}", j.reason);
        assert!(j.reason.contains("actuator stopped"), "{}", j.reason);
        assert!(j.result.is_none(), "nothing stored for an aborted run");
        let archives = std::fs::read_dir(dir.path().join("bench-archive"))
            .expect("archive dir")
            .count();
        assert_eq!(archives, 0, "no archive for an aborted run");
        s.stop().await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_job_db_survives_a_restart_and_submits_are_idempotent_by_key() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut s = Served::start(dir.path(), "").await;
    let a = s
        .client
        .submit_job(explicit("cd-a", "campaign-x/g1/i1"))
        .await
        .expect("a")
        .into_inner();
    let b = s
        .client
        .submit_job(explicit("cd-b", "campaign-x/g1/i2"))
        .await
        .expect("b")
        .into_inner();
    step(&mut s.client, a.job_id, v1::OperatorAction::Built)
        .await
        .expect("built");
    s.stop().await;

    let mut s = Served::start(dir.path(), "").await;
    let a2 = get(&mut s.client, a.job_id).await;
    assert_eq!(state(&a2), v1::JobState::AwaitingMount, "a kept its step");
    assert_eq!(a2.wing_json, a.wing_json);
    assert_eq!(
        state(&get(&mut s.client, b.job_id).await),
        v1::JobState::Queued
    );
    // The same key again (with another wing) answers the job already created.
    let again = s
        .client
        .submit_job(explicit("ev-a", "campaign-x/g1/i2"))
        .await
        .expect("resubmit")
        .into_inner();
    assert_eq!(again.job_id, b.job_id);
    assert_eq!(again.wing_json, b.wing_json);
    let n = s
        .client
        .list_jobs(v1::ListJobsRequest::default())
        .await
        .expect("list")
        .into_inner()
        .jobs
        .len();
    assert_eq!(n, 2);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn abort_stops_a_running_measurement_and_fails_the_job() {
    let dir = tempfile::tempdir().expect("tempdir");
    // Real time: the run lasts seconds, long enough to abort it.
    let text = "agent_id = \"abort-rig\"\nlisten = \"127.0.0.1:0\"\n\
                [rig]\nkind = \"emulated\"\ntime_scale = 1.0\n";
    let mut s = Served::start_with(dir.path(), text).await;
    let j = s
        .client
        .submit_job(v1::SubmitJobRequest {
            cycles: 50,
            ..explicit("cd-a", "")
        })
        .await
        .expect("submit")
        .into_inner();
    for a in [
        v1::OperatorAction::Built,
        v1::OperatorAction::Mounted,
        v1::OperatorAction::Start,
    ] {
        step(&mut s.client, j.job_id, a).await.expect("step");
    }
    // The answer is RUNNING (stopping) or already FAILED, depending on how fast the
    // rig stopped.
    let r = step(&mut s.client, j.job_id, v1::OperatorAction::Abort)
        .await
        .expect("abort");
    assert!(
        [v1::JobState::Running, v1::JobState::Failed].contains(&state(&r)),
        "{r:?}"
    );
    let j = wait_for(
        &mut s.client,
        j.job_id,
        &[v1::JobState::Failed, v1::JobState::Measured],
    )
    .await;
    assert_eq!(state(&j), v1::JobState::Failed);
    assert!(j.reason.contains("aborted"), "{}", j.reason);
    assert!(j.result.is_none());
    // REMEASURE reopens it.
    let j = step(&mut s.client, j.job_id, v1::OperatorAction::Remeasure)
        .await
        .expect("remeasure");
    assert_eq!(
        state(&j),
        v1::JobState::AwaitingBuild,
        "queued and the rig is free"
    );
    s.stop().await;
}
