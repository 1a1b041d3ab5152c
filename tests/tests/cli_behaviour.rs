//! How the command line behaves around its output, end to end with the real binaries:
//! one-shot commands whose stdout's reader has gone (`flapfarm bench-agent show 2 |
//! head`) end quietly, as every Unix filter does, instead of panicking in `println!`;
//! and `flapfarm worker` logs at the level documented for workers (`info`), as
//! `flapfarm-worker` does.
//!
//! The pipe tests run `flapfarm` with stdout a pipe whose read end is closed before the
//! command writes anything, so its first write meets a closed pipe. Run `cargo build
//! --workspace --bins` first (as `.ci/run` does).

use std::os::unix::process::ExitStatusExt;
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use flapfarm_proto::v1;
use flapfarm_proto::v1::bench_service_client::BenchServiceClient;
use flapfarm_tests::process::Proc;
use flapfarm_tests::{binary, campaigns, store};

const SIGPIPE: i32 = 13;

/// Run `flapfarm args...` with its stdout's reader closed at once; its exit status and
/// stderr.
fn run_into_closed_pipe(args: &[&str]) -> (ExitStatus, String) {
    let mut cmd = Command::new(binary("flapfarm"));
    cmd.args(args).stdout(Stdio::piped());
    let mut proc = Proc::spawn("flapfarm", cmd).expect("spawn flapfarm");
    drop(proc.child_mut().stdout.take());
    let status = proc
        .wait_timeout(Duration::from_secs(120))
        .expect("flapfarm ends");
    (status, proc.stderr_all())
}

/// The command ended as a filter whose reader left: killed by SIGPIPE (or done), with
/// no panic and no error sentence.
#[track_caller]
fn assert_quiet(status: ExitStatus, stderr: &str) {
    assert!(
        status.signal() == Some(SIGPIPE) || status.success(),
        "flapfarm ended {status:?} on a closed stdout; stderr:\n{stderr}"
    );
    assert!(
        !stderr.contains("panicked") && !stderr.contains("error"),
        "flapfarm complained about a closed stdout:\n{stderr}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bench_agent_show_into_a_closed_pipe_ends_quietly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("agent.toml");
    std::fs::write(
        &config,
        "agent_id = \"pipe-rig\"\ncoordinator = \"http://127.0.0.1:9\"\n\
         [rig]\nkind = \"emulated\"\nseed = 3\ntime_scale = 0.0\n",
    )
    .expect("write the agent config");
    let mut serve = Command::new(binary("flapfarm-bench-agent"));
    serve
        .args(["serve", "--listen", "127.0.0.1:0", "--state-db"])
        .arg(dir.path().join("agent.db"))
        .arg("--config")
        .arg(&config);
    let mut agent = Proc::spawn_announcing("bench-agent", serve).expect("spawn the agent");
    let addr = agent
        .wait_ready("bench-agent", Duration::from_secs(60))
        .expect("the agent listens");
    let url = format!("http://{addr}");
    let wing = std::fs::read_to_string(campaigns::examples_dir().join("wings/cd-a.json"))
        .expect("example wing");
    let job = BenchServiceClient::connect(url.clone())
        .await
        .expect("connect to the agent")
        .submit_job(v1::SubmitJobRequest {
            design: Some(v1::submit_job_request::Design::WingJson(wing)),
            sim_lift_n: Some(0.02),
            ..Default::default()
        })
        .await
        .expect("submit a job")
        .into_inner();

    let id = job.job_id.to_string();
    let (status, stderr) = tokio::task::spawn_blocking(move || {
        run_into_closed_pipe(&["bench-agent", "--agent", &url, "show", &id])
    })
    .await
    .expect("join");
    assert_quiet(status, &stderr);
}

#[test]
fn query_into_a_closed_pipe_ends_quietly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = store::db_arg(&dir.path().join("store.db"));
    create_store(&db);
    let sql = "WITH RECURSIVE n(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM n WHERE x < 100000) \
               SELECT x FROM n";
    let (status, stderr) = run_into_closed_pipe(&["query", "--db", &db, sql]);
    assert_quiet(status, &stderr);
}

/// An empty, migrated store at `db` (`flapfarm query` opens stores read-only).
fn create_store(db: &str) {
    let runtime = tokio::runtime::Runtime::new().expect("runtime");
    runtime
        .block_on(::store::Store::open(db))
        .expect("create the store");
}

/// Start `command` (a worker of an unreachable coordinator) without `RUST_LOG`, stop it
/// once it has said the coordinator is unreachable, and return its stderr.
fn worker_log_without_rust_log(mut command: Command) -> String {
    command
        .args(["--coordinator", "http://127.0.0.1:9", "--capacity", "1"])
        .env_remove("RUST_LOG");
    let mut worker = Proc::spawn("worker", command).expect("spawn the worker");
    let deadline = Instant::now() + Duration::from_secs(60);
    while !worker.stderr_all().contains("coordinator unreachable") {
        assert!(
            Instant::now() < deadline && worker.try_exit_status().is_none(),
            "the worker never tried the coordinator:\n{}",
            worker.stderr_all()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    worker.terminate().expect("SIGTERM");
    let status = worker
        .wait_timeout(Duration::from_secs(60))
        .expect("the worker stops");
    assert!(status.success(), "{status:?}: {}", worker.stderr_all());
    worker.stderr_all()
}

#[test]
fn flapfarm_worker_logs_at_info_by_default_like_flapfarm_worker() {
    let mut subcommand = Command::new(binary("flapfarm"));
    subcommand.arg("worker");
    for (which, command) in [
        ("flapfarm worker", subcommand),
        ("flapfarm-worker", Command::new(binary("flapfarm-worker"))),
    ] {
        let log = worker_log_without_rust_log(command);
        // Both INFO lines of a stop: the request and the exit summary.
        assert!(
            log.contains("shutdown requested") && log.contains("worker exiting"),
            "{which} did not log at info by default:\n{log}"
        );
    }
}
