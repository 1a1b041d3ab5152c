//! The worker against a fake coordinator on 127.0.0.1: the whole protocol (register,
//! lease, evaluate, report, heartbeat, drain), refusals, a coordinator restart, and a
//! clean shutdown. No assertion depends on timing: the tests wait for states.

mod fake;

use std::time::Duration;

use fake::{Event, Fake, key_of, serve, zdt1_jobs};
use flapfarm_proto::v1::{self, Job, JobKey, job_result};
use tokio::sync::oneshot;
use worker::{Error, WorkerConfig, WorkerStats};

fn config(url: String, capacity: usize) -> WorkerConfig {
    WorkerConfig {
        coordinator_url: url,
        capacity,
        name: "test-worker".into(),
        lease_wait_ms: 100,
        report_flush_ms: 20,
        backoff_initial_ms: 10,
        backoff_max_ms: 100,
        drain_timeout_ms: 2000,
        ..WorkerConfig::default()
    }
}

/// Start `run` on its own task; send on the returned sender to shut it down.
fn start(
    cfg: WorkerConfig,
) -> (
    oneshot::Sender<()>,
    tokio::task::JoinHandle<worker::Result<WorkerStats>>,
) {
    let (tx, rx) = oneshot::channel::<()>();
    let handle = tokio::spawn(worker::run(cfg, async {
        let _ = rx.await;
    }));
    (tx, handle)
}

async fn finish(
    handle: tokio::task::JoinHandle<worker::Result<WorkerStats>>,
) -> worker::Result<WorkerStats> {
    tokio::time::timeout(Duration::from_secs(60), handle)
        .await
        .expect("worker returns")
        .expect("worker task does not panic")
}

/// ZDT1 as written in Zitzler, Deb & Thiele (2000), independent of the worker's code.
fn zdt1(x: &[f64]) -> [f64; 2] {
    let f1 = x[0];
    let g = 1.0 + 9.0 * x[1..].iter().sum::<f64>() / (x.len() as f64 - 1.0);
    [f1, g * (1.0 - (f1 / g).sqrt())]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn zdt1_jobs_are_leased_evaluated_and_reported_in_batches() {
    const N: u32 = 3000;
    let jobs = zdt1_jobs(7, N);
    let fake = Fake::new(1, jobs.clone());
    let served = serve(fake.clone(), "127.0.0.1:0").await;
    let (stop, handle) = start(config(served.url(), 2));
    fake.wait_until("all ZDT1 results", |s| s.results.len() == N as usize)
        .await;
    let _ = stop.send(());
    let stats = finish(handle).await.expect("clean exit");

    let s = fake.lock();
    // Registration carried the versions and capacity.
    let reg = &s.registrations[0];
    assert_eq!(reg.protocol_version, flapfarm_proto::PROTOCOL_VERSION);
    assert_eq!(reg.sim_version, wing::sim::SIM_VERSION);
    assert_eq!(reg.capacity, 2);
    assert_eq!(reg.name, "test-worker");
    assert!(!reg.hostname.is_empty());
    // Every result holds the analytic objectives of its job.
    for job in &jobs {
        let r = &s.results[&key_of(job.key)];
        assert_eq!(r.attempt, 1);
        let Some(v1::job::Task::TestProblem(t)) = &job.task else {
            unreachable!()
        };
        let Some(job_result::Outcome::Objectives(o)) = &r.outcome else {
            panic!("not objectives: {:?}", r.outcome);
        };
        let want = zdt1(&t.x);
        assert_eq!(o.values.len(), 2);
        assert!((o.values[0] - want[0]).abs() <= 1e-12 * want[0].abs().max(1.0));
        assert!((o.values[1] - want[1]).abs() <= 1e-12 * want[1].abs().max(1.0));
        assert!(r.wall_time_ms >= 0.0 && r.wall_time_ms.is_finite());
    }
    assert_eq!(s.rejected, 0);
    assert_eq!(s.duplicates, 0);
    // Batched: far fewer Report calls than jobs, and leases of many jobs.
    let reports = s.report_calls();
    assert!(reports * 10 <= N as usize, "{reports} reports for {N} jobs");
    let leases = s
        .events
        .iter()
        .filter(|e| matches!(e, Event::Lease { .. }))
        .count();
    assert!(leases * 10 <= N as usize, "{leases} leases for {N} jobs");
    // Left with a Drain, after the last report, returning nothing.
    assert!(matches!(
        s.events.last(),
        Some(Event::Drain { returned: 0, .. })
    ));
    assert!(s.heartbeats >= 1 || stats.wall_s < 0.1);
    assert_eq!(stats.evaluated, u64::from(N));
    assert_eq!(stats.reported, u64::from(N));
    assert_eq!(stats.report_calls as usize, reports);
    assert_eq!((stats.failed, stats.rejected, stats.dropped), (0, 0, 0));
    assert_eq!(stats.registrations, 1);
    assert!(stats.utilisation() > 0.0 && stats.utilisation() <= 1.0);
    drop(s);
    // Dropping the stop handle shuts the fake down.
    drop(served);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn failed_precondition_at_register_is_an_error() {
    let fake = Fake::new(1, zdt1_jobs(1, 10));
    fake.lock().refuse_register = Some("sim version wing-sim/0.9 required".into());
    let served = serve(fake.clone(), "127.0.0.1:0").await;
    let (_stop, handle) = start(config(served.url(), 1));
    let err = finish(handle).await.expect_err("refused");
    match &err {
        Error::Refused { call, message } => {
            assert_eq!(*call, "Register");
            assert!(message.contains("wing-sim/0.9"), "{message}");
        }
        other => panic!("wrong error {other:?}"),
    }
    assert!(fake.lock().results.is_empty());
    served.shut_down().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn failed_precondition_at_lease_drains_and_is_an_error() {
    let fake = Fake::new(1, zdt1_jobs(1, 10));
    fake.lock().refuse_lease = Some("no campaign runs wing-sim/1.1.0".into());
    let served = serve(fake.clone(), "127.0.0.1:0").await;
    let (_stop, handle) = start(config(served.url(), 1));
    let err = finish(handle).await.expect_err("refused");
    assert!(
        matches!(&err, Error::Refused { call: "Work", message } if message.contains("no campaign")),
        "{err:?}"
    );
    let s = fake.lock();
    assert_eq!(s.drains().len(), 1, "{:?}", s.events);
    assert!(s.results.is_empty());
    drop(s);
    // Dropping the stop handle shuts the fake down.
    drop(served);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn coordinator_restart_on_the_same_port_makes_the_worker_register_again() {
    // First coordinator: 400 jobs, then it goes away with the worker connected.
    let first = Fake::new(1, zdt1_jobs(1, 400));
    let served = serve(first.clone(), "127.0.0.1:0").await;
    let addr = served.addr;
    let (stop, handle) = start(config(served.url(), 2));
    first
        .wait_until("first coordinator's jobs", |s| s.results.len() == 400)
        .await;
    served.shut_down().await;

    // A new coordinator on the same port knows nothing of the old worker id.
    let second = Fake::new(100, zdt1_jobs(2, 600));
    let served = serve(second.clone(), &addr.to_string()).await;
    second
        .wait_until("second coordinator's jobs", |s| s.results.len() == 600)
        .await;
    let _ = stop.send(());
    let stats = finish(handle).await.expect("clean exit");

    let s = second.lock();
    assert!(!s.registrations.is_empty());
    assert!(s.results.keys().all(|k| k.0 == 2));
    // Every report the second coordinator accepted came from an id it issued.
    for e in &s.events {
        if let Event::Report { worker, .. } = e {
            assert!(*worker >= 100, "report under the old id {worker}");
        }
    }
    assert!(stats.registrations >= 2, "{stats:?}");
    assert_eq!(stats.reported, 1000);
    drop(s);
    // Dropping the stop handle shuts the fake down.
    drop(served);
}

/// A job evaluating the EV-A wing of the paper with `opts` on the chain engine.
fn wing_job(index: u32, opts: &wing::sim::SimOptions) -> Job {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/wings/ev-a.json"
    ))
    .expect("examples/wings/ev-a.json");
    let w = wing::Wing::from_json(&text).expect("EV-A parses");
    Job {
        key: Some(JobKey {
            campaign_id: 3,
            generation: 1,
            index,
        }),
        attempt: 2,
        sim_version: format!(
            "{}+{}",
            wing::sim::SIM_VERSION,
            wing::sim::config_hash(wing::sim::EngineKind::Chain, opts)
        ),
        task: Some(v1::job::Task::Wing(v1::WingTask {
            wing: Some(v1::Wing::from(&w)),
            settings: Some(v1::SimSettings {
                engine: "chain".into(),
                options_json: serde_json::to_string(opts).expect("options serialise"),
            }),
        })),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_finishes_running_jobs_reports_them_and_drains() {
    // Long enough runs (20 measured cycles) that the shutdown lands amid the work.
    let opts = wing::sim::SimOptions {
        cycles: 20,
        ..wing::sim::SimOptions::default()
    };
    let jobs: Vec<Job> = (0..12).map(|i| wing_job(i, &opts)).collect();
    let fake = Fake::new(1, jobs);
    let served = serve(fake.clone(), "127.0.0.1:0").await;
    let (stop, handle) = start(config(served.url(), 1));
    fake.wait_until("a first report", |s| s.report_calls() >= 1)
        .await;
    let _ = stop.send(());
    let stats = finish(handle).await.expect("clean exit");

    let s = fake.lock();
    // Nothing lost: every job leased is either reported or was returned by Drain.
    let drains = s.drains();
    assert_eq!(drains.len(), 1, "{:?}", s.events);
    assert!(matches!(s.events.last(), Some(Event::Drain { .. })));
    let returned = drains[0].1;
    assert_eq!(s.leased_total(), s.results.len() + returned);
    // Everything the worker started, it finished and reported.
    assert_eq!(stats.evaluated as usize, s.results.len());
    assert_eq!(stats.reported, stats.evaluated);
    assert_eq!(stats.dropped, 0);
    assert!(!s.results.is_empty());
    // The farm's figures are the simulator's, bit for bit.
    let direct = wing::sim::simulate(
        wing::sim::EngineKind::Chain,
        &wing::Wing::from_json(
            &std::fs::read_to_string(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../examples/wings/ev-a.json"
            ))
            .expect("read"),
        )
        .expect("parse"),
        &opts,
    )
    .expect("EV-A simulates");
    for r in s.results.values() {
        assert_eq!(r.attempt, 2);
        let Some(job_result::Outcome::Wing(o)) = &r.outcome else {
            panic!("not a wing outcome: {:?}", r.outcome);
        };
        assert_eq!(o.mean_lift_n.to_bits(), direct.mean_lift_n.to_bits());
        assert_eq!(o.mean_power_w.to_bits(), direct.mean_power_w.to_bits());
        assert_eq!(o.peak_torque_nm.to_bits(), direct.peak_torque_nm.to_bits());
    }
    drop(s);
    // Dropping the stop handle shuts the fake down.
    drop(served);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn heartbeat_drain_request_makes_the_worker_leave_cleanly() {
    let fake = Fake::new(1, Vec::new());
    fake.lock().ask_drain = true;
    let served = serve(fake.clone(), "127.0.0.1:0").await;
    // No shutdown signal: the drain request alone ends the worker.
    let (_stop, handle) = start(config(served.url(), 1));
    let stats = finish(handle).await.expect("clean exit");
    assert_eq!(stats.registrations, 1);
    assert_eq!(fake.lock().drains().len(), 1);
    served.shut_down().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_jobs_become_failures_and_the_worker_goes_on() {
    let mut jobs = zdt1_jobs(5, 4);
    // Wrong variable count.
    if let Some(v1::job::Task::TestProblem(t)) = &mut jobs[1].task {
        t.x.truncate(7);
    }
    // Unknown problem (its version string cannot be checked: it fails as malformed).
    if let Some(v1::job::Task::TestProblem(t)) = &mut jobs[2].task {
        t.problem = "zdt5".into();
    }
    // A wing task whose options are not SimOptions JSON.
    let mut bad_wing = wing_job(3, &wing::sim::SimOptions::default());
    if let Some(v1::job::Task::Wing(w)) = &mut bad_wing.task {
        w.settings.as_mut().expect("settings").options_json = "{\"dt_s\": \"fast\"}".into();
    }
    bad_wing.key = Some(JobKey {
        campaign_id: 5,
        generation: 0,
        index: 3,
    });
    jobs[3] = bad_wing;
    let fake = Fake::new(1, jobs);
    let served = serve(fake.clone(), "127.0.0.1:0").await;
    let (stop, handle) = start(config(served.url(), 2));
    fake.wait_until("four results", |s| s.results.len() == 4)
        .await;
    let _ = stop.send(());
    let stats = finish(handle).await.expect("clean exit");
    let s = fake.lock();
    let failure = |i: u32| match &s.results[&(5, 0, i)].outcome {
        Some(job_result::Outcome::Failure(why)) => why.clone(),
        other => panic!("job {i} did not fail: {other:?}"),
    };
    assert!(matches!(
        s.results[&(5, 0, 0)].outcome,
        Some(job_result::Outcome::Objectives(_))
    ));
    assert!(failure(1).contains("30 variables"), "{}", failure(1));
    assert!(failure(2).contains("zdt5"), "{}", failure(2));
    assert!(failure(3).contains("options_json"), "{}", failure(3));
    assert_eq!(stats.failed, 3);
    drop(s);
    // Dropping the stop handle shuts the fake down.
    drop(served);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_of_another_sim_version_is_not_run_and_the_worker_leaves() {
    let mut jobs = zdt1_jobs(9, 3);
    jobs[1].sim_version = "test-problem/zdt2".into();
    let fake = Fake::new(1, jobs);
    let served = serve(fake.clone(), "127.0.0.1:0").await;
    let (_stop, handle) = start(config(served.url(), 1));
    let err = finish(handle).await.expect_err("mismatch is an error");
    assert!(
        matches!(&err, Error::SimVersionMismatch { job, worker } if job == "test-problem/zdt2" && worker == "test-problem/zdt1"),
        "{err:?}"
    );
    let s = fake.lock();
    // Nothing of that lease was run; Drain gave every lease back.
    assert!(s.results.is_empty(), "{:?}", s.results.keys());
    assert_eq!(s.drains(), vec![(1, 3)]);
    assert_eq!(s.queue.len(), 3);
    drop(s);
    // Dropping the stop handle shuts the fake down.
    drop(served);
}
