//! Transferability-guided campaigns end to end, with the real binaries on loopback: a
//! shrunk paper campaign with `[transferability]` under `flapfarm run` (which spawns the
//! emulated bench-agent) builds and measures its rounds between generations, stores each
//! round, its picks and its surrogate, and writes a report with a section per round; a
//! rerun submits nothing again. Killed with SIGKILL in the middle of a round, the run
//! resumes the round without a second job for any design. On a lone coordinator with an
//! agent whose sensor fails, a failed bench job is recorded and never fitted (and a
//! guided campaign that asks for an agent to be spawned is refused at submit).
//!
//! Run `cargo build --workspace --bins` first (as `.ci/run` does).

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use flapfarm_proto::v1;
use flapfarm_tests::farm::Farm;
use flapfarm_tests::process::start_bench_agent;
use flapfarm_tests::rpc::wait_until_done;
use flapfarm_tests::{binary, campaigns, store};

/// The paper's campaign shrunk to `population` × `generations`, with a
/// `[transferability]` section of `extra` lines.
fn guided(name: &str, population: u32, generations: u32, extra: &str) -> String {
    let base = campaigns::paper_shrunk(name, population, generations).expect("config");
    // The shipped [transfers] step is not part of a guided run's test.
    let cut = base.find("[transfers]").unwrap_or(base.len());
    format!("{}\n[transferability]\n{extra}\n", &base[..cut])
}

fn flapfarm_run(dir: &std::path::Path, config: &str) -> Command {
    let path = dir.join("guided.toml");
    std::fs::write(&path, config).expect("write config");
    let mut c = Command::new(binary("flapfarm"));
    c.arg("run")
        .arg(&path)
        .args(["--workers", "1", "--db"])
        .arg(dir.join("g.db"))
        .arg("--out")
        .arg(dir.join("out"));
    c
}

fn db(dir: &std::path::Path) -> String {
    store::db_arg(&dir.join("g.db"))
}

#[test]
fn a_guided_run_measures_its_rounds_and_a_rerun_builds_nothing_again() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = guided(
        "guided-e2e",
        12,
        6,
        "budget = 4\nbatch = 2\nevery_generations = 3",
    );
    let out = flapfarm_run(dir.path(), &config)
        .output()
        .expect("flapfarm run");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("guided rounds and report written"),
        "{stdout}"
    );
    let db = db(dir.path());
    let rounds = store::query(&db, "SELECT * FROM guided_round_summary ORDER BY round").unwrap();
    assert_eq!(rounds.len(), 2, "{rounds:?}");
    for (r, after) in rounds.iter().zip([2, 5]) {
        assert_eq!(r["after_generation"], after, "{r}");
        assert_eq!(r["status"], "fitted", "{r}");
        assert_eq!(r["picks"], 2, "{r}");
        assert_eq!(r["measured"], 2, "{r}");
    }
    // Every pick is a measured transfer of its own job, and says why it was chosen.
    let picks = store::query(
        &db,
        "SELECT p.job_id, p.why, p.real_lift_n, t.lift_mean_n FROM guided_picks p \
         JOIN transfers t ON t.transfer_id = p.transfer_id",
    )
    .unwrap();
    assert_eq!(picks.len(), 4);
    for p in &picks {
        assert_eq!(p["real_lift_n"], p["lift_mean_n"], "{p}");
        assert!(
            p["why"].as_str().unwrap().contains("predicted real lift"),
            "{p}"
        );
    }
    let jobs = store::scalar(&db, "SELECT COUNT(DISTINCT job_id) FROM guided_picks").unwrap();
    assert_eq!(jobs, 4);
    // The second round was picked with the first round's surrogate: its predictions
    // differ from L_S (the first round's are the prior's, equal to L_S).
    let learnt = store::scalar(
        &db,
        "SELECT COUNT(*) FROM guided_picks WHERE round = 1 AND predicted_real_lift_n <> sim_lift_n",
    )
    .unwrap();
    assert_eq!(learnt, 2);
    let surrogate = store::query(
        &db,
        "SELECT json_array_length(surrogate_json, '$.observations') AS n FROM guided_rounds ORDER BY round",
    )
    .unwrap();
    assert_eq!(surrogate[0]["n"], 2);
    assert_eq!(surrogate[1]["n"], 4);
    let report = std::fs::read_to_string(dir.path().join("out/report.md")).expect("report");
    assert!(
        report.contains("### Round 1 (after generation 2)"),
        "{report}"
    );
    assert!(
        report.contains("### Round 2 (after generation 5)"),
        "{report}"
    );

    // Again: the campaign is complete, and no design is built a second time.
    let again = flapfarm_run(dir.path(), &config).output().expect("rerun");
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    assert_eq!(
        store::scalar(&db, "SELECT COUNT(*) FROM transfers").unwrap(),
        4
    );
}

#[test]
fn a_sigkill_mid_round_resumes_the_round_without_a_second_job() {
    let dir = tempfile::tempdir().expect("tempdir");
    // Real-time rig: each measurement takes seconds, so the kill lands mid-round.
    let config = guided(
        "guided-kill",
        12,
        6,
        "budget = 4\nbatch = 2\nevery_generations = 3\nrig_time_scale = 1.0",
    );
    let db = db(dir.path());
    let mut child = flapfarm_run(dir.path(), &config)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn flapfarm run");
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let submitted = store::scalar(
            &db,
            "SELECT COUNT(*) FROM guided_picks WHERE status = 'submitted'",
        )
        .unwrap_or(0);
        if submitted > 0 {
            break;
        }
        assert!(Instant::now() < deadline, "no round was submitted in 120 s");
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
    let open = store::scalar(
        &db,
        "SELECT COUNT(*) FROM guided_rounds WHERE status = 'picked'",
    )
    .unwrap();
    assert_eq!(open, 1, "killed with the round open");

    let out = flapfarm_run(dir.path(), &config).output().expect("rerun");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let measured = store::scalar(
        &db,
        "SELECT COUNT(*) FROM guided_picks WHERE status = 'measured'",
    )
    .unwrap();
    assert_eq!(measured, 4, "an interrupted build is measured again");
    // One job per pick on the agent, and one stored transfer per job.
    assert_eq!(
        store::scalar(&db, "SELECT COUNT(DISTINCT job_id) FROM guided_picks").unwrap(),
        4
    );
    assert_eq!(
        store::scalar(&db, "SELECT MAX(job_id) FROM guided_picks").unwrap(),
        4
    );
    assert_eq!(
        store::scalar(&db, "SELECT COUNT(*) FROM transfers").unwrap(),
        4
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failed_bench_job_is_not_a_result() {
    let farm = Farm::start(1, None, None).expect("farm");
    let dir = tempfile::tempdir().expect("tempdir");
    // The sensor stops streaming as soon as the run starts: every job ends FAILED.
    let agent = start_bench_agent(
        dir.path(),
        &format!(
            "agent_id = \"failing-rig\"\ncoordinator = \"{}\"\nauto_operator = true\n\
             [rig]\nkind = \"emulated\"\nseed = 3\ntime_scale = 0.0\n\
             [rig.guard]\nrange = [125.0, 125.0, 500.0, 3.0, 3.0, 3.0]\n\
             [rig.faults]\nsensor_drop_after_s = 0.0\n",
            farm.coordinator.url()
        ),
    );
    let config = guided(
        "guided-failing-rig",
        12,
        4,
        &format!(
            "budget = 2\nbatch = 2\nevery_generations = 2\nagent = \"{}\"",
            agent.url
        ),
    );
    let mut clients = farm.clients().await.expect("clients");
    // A lone coordinator has no agent to spawn: refused at submit, naming the key.
    let spawning = guided(
        "guided-spawn",
        12,
        4,
        "budget = 2\nbatch = 2\nevery_generations = 2",
    );
    match clients.submit(&spawning).await {
        Err(flapfarm_tests::Error::Rpc { status, .. }) => {
            assert_eq!(status.code(), tonic::Code::InvalidArgument, "{status:?}");
            assert!(
                status.message().contains("transferability.agent"),
                "{status:?}"
            );
        }
        other => panic!("a spawning guided campaign on a coordinator: {other:?}"),
    }
    let id = clients.submit(&config).await.expect("submit").campaign_id;
    let done = wait_until_done(&mut clients, id, Duration::from_secs(300))
        .await
        .expect("campaign finishes");
    assert_eq!(done.status, v1::CampaignStatus::Finished as i32, "{done:?}");
    let picks = store::query(
        &farm.db,
        "SELECT status, reason, transfer_id FROM guided_picks",
    )
    .unwrap();
    assert_eq!(picks.len(), 2);
    for p in &picks {
        assert_eq!(p["status"], "failed", "{p}");
        assert!(p["transfer_id"].is_null(), "{p}");
        assert!(!p["reason"].as_str().unwrap_or("").is_empty(), "{p}");
    }
    // The surrogate after the round fitted on nothing.
    let n = store::scalar(
        &farm.db,
        "SELECT json_array_length(surrogate_json, '$.observations') FROM guided_rounds",
    )
    .unwrap();
    assert_eq!(n, 0);
}
