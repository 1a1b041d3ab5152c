//! The real `flapfarm-bench-agent` binary on `127.0.0.1:0`: the operator CLI walks a
//! job through built / mounted / start on an agent without auto_operator, and an agent
//! SIGKILLed mid-run marks the job INTERRUPTED at its next start, stops the actuator
//! and has stored nothing of the run.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use flapfarm_proto::v1;
use flapfarm_proto::v1::bench_service_client::BenchServiceClient;

const BIN: &str = env!("CARGO_BIN_EXE_flapfarm-bench-agent");

/// A `serve` process, SIGKILLed when dropped.
struct AgentProc {
    child: Child,
    url: String,
}

impl AgentProc {
    fn start(config: &Path) -> AgentProc {
        let mut child = Command::new(BIN)
            .args(["serve", "--config"])
            .arg(config)
            .args(["--listen", "127.0.0.1:0"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn the agent");
        let stdout = child.stdout.take().expect("stdout piped");
        let mut lines = BufReader::new(stdout).lines();
        // Its ready line among what it prints (a metrics endpoint announces itself too).
        let addr = lines
            .by_ref()
            .map_while(Result::ok)
            .find_map(|l| flapfarm_rpc::ready::parse("bench-agent", &l))
            .expect("the agent printed its ready line");
        // Keep draining stdout so the pipe never fills.
        std::thread::spawn(move || for _ in lines {});
        AgentProc {
            child,
            url: format!("http://{addr}"),
        }
    }

    fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for AgentProc {
    fn drop(&mut self) {
        self.kill();
    }
}

fn example_wing(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../examples/wings")
        .join(format!("{name}.json"))
}

fn write_config(dir: &Path, extra: &str, time_scale: f64) -> PathBuf {
    let path = dir.join("agent.toml");
    std::fs::write(
        &path,
        format!(
            "agent_id = \"proc-rig\"\n{extra}\n[rig]\nkind = \"emulated\"\nseed = 5\n\
             time_scale = {time_scale}\n"
        ),
    )
    .expect("write config");
    path
}

fn cli(url: &str, args: &[&str]) -> Output {
    Command::new(BIN)
        .args(["--agent", url])
        .args(args)
        .output()
        .expect("run the CLI")
}

fn ok(url: &str, args: &[&str]) -> String {
    let out = cli(url, args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn the_operator_cli_walks_a_job_through_built_mounted_start() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = write_config(dir.path(), "", 0.0);
    let agent = AgentProc::start(&config);
    let url = agent.url.as_str();
    let wing = example_wing("cd-a");
    let wing = wing.to_str().expect("utf-8 path");
    let out = ok(
        url,
        &[
            "submit",
            "--wing",
            wing,
            "--sim-lift-n",
            "0.02",
            "--label",
            "CD-A bench",
        ],
    );
    assert!(out.contains("job 1"), "{out}");
    assert!(out.contains("awaiting_build"), "{out}");

    // Out of order: a clear one-sentence refusal, exit code 1.
    let bad = cli(url, &["start", "1"]);
    assert_eq!(bad.status.code(), Some(1));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.starts_with("error: ") && err.contains("BUILT"), "{err}");
    let bad = cli(url, &["built", "42"]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not found"));

    let sheet_dir = dir.path().join("sheet");
    let out = ok(
        url,
        &["sheet", "1", "--out", sheet_dir.to_str().expect("utf-8")],
    );
    assert!(out.contains("job-1-template.svg"), "{out}");
    let svg = std::fs::read_to_string(sheet_dir.join("job-1-template.svg")).expect("svg");
    assert!(svg.contains("<svg"), "{svg}");
    let md = std::fs::read_to_string(sheet_dir.join("job-1-sheet.md")).expect("markdown");
    // Titled with the design, naming the template as it was written beside it.
    assert!(md.starts_with("# Build sheet: CD-A"), "{md}");
    assert!(md.contains("`job-1-template.svg` at 100 %"), "{md}");

    assert!(ok(url, &["built", "1"]).contains("awaiting_mount"));
    assert!(ok(url, &["mounted", "1", "--note", "clamped at the root"]).contains("mounted = true"));
    ok(url, &["start", "1"]);
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let out = ok(url, &["show", "1"]);
        if out.contains("— measured") {
            assert!(out.contains("EMULATED rig"), "{out}");
            assert!(
                out.contains("clamped at the root"),
                "the note is in the history: {out}"
            );
            break;
        }
        assert!(!out.contains("— failed"), "{out}");
        assert!(Instant::now() < deadline, "never measured: {out}");
        std::thread::sleep(Duration::from_millis(50));
    }
    let jobs = ok(url, &["jobs"]);
    assert!(
        jobs.contains("measured") && jobs.contains("CD-A bench"),
        "{jobs}"
    );
    let status = ok(url, &["status"]);
    assert!(
        status.contains("EMULATED") && status.contains("1 pending"),
        "{status}"
    );
}

#[test]
fn auto_operator_is_refused_for_a_hardware_rig() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("agent.toml");
    std::fs::write(
        &path,
        "agent_id = \"hw\"\nauto_operator = true\n[rig]\nkind = \"hardware\"\n\
         controller = { port = \"/dev/ttyACM0\" }\n\
         sensor = { kind = \"net_ft\", addr = \"192.0.2.1:49152\", counts_per_force = 1000000.0, \
         counts_per_torque = 1000000.0 }\n",
    )
    .expect("write");
    let out = Command::new(BIN)
        .args(["serve", "--config"])
        .arg(&path)
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("auto_operator"), "{err}");
    assert!(out.stdout.is_empty(), "it never listened");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_killed_mid_run_marks_the_job_interrupted_and_stores_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    // Real time and many cycles: the run lasts long enough to be killed inside it.
    let config = write_config(dir.path(), "auto_operator = true", 1.0);
    let mut agent = AgentProc::start(&config);
    let mut c = BenchServiceClient::connect(agent.url.clone())
        .await
        .expect("connect");
    let wing = std::fs::read_to_string(example_wing("cd-a")).expect("wing");
    let job = c
        .submit_job(v1::SubmitJobRequest {
            design: Some(v1::submit_job_request::Design::WingJson(wing)),
            sim_lift_n: Some(0.02),
            cycles: 100,
            ..Default::default()
        })
        .await
        .expect("submit")
        .into_inner();
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let j = c
            .get_job(v1::GetJobRequest { job_id: job.job_id })
            .await
            .expect("get")
            .into_inner();
        let measuring = j.progress.as_ref().is_some_and(|p| p.phase == "measuring");
        if j.state == v1::JobState::Running as i32 && measuring {
            break;
        }
        assert!(Instant::now() < deadline, "never measuring: {j:?}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    agent.kill();
    drop(c);

    let agent = AgentProc::start(&config);
    let mut c = BenchServiceClient::connect(agent.url.clone())
        .await
        .expect("reconnect");
    let j = c
        .get_job(v1::GetJobRequest { job_id: job.job_id })
        .await
        .expect("get after restart")
        .into_inner();
    assert_eq!(j.state, v1::JobState::Interrupted as i32, "{j:?}");
    assert!(
        j.reason.contains("stopped while this job was running"),
        "{}",
        j.reason
    );
    assert!(j.result.is_none(), "nothing of the run is stored");
    assert_eq!(j.delivery_attempts, 0);
    let stop = j
        .events
        .iter()
        .find(|e| e.kind == "actuator_stop")
        .expect("an actuator_stop event");
    assert!(stop.detail.ends_with(": ok"), "{}", stop.detail);
    let archives = std::fs::read_dir(dir.path().join("bench-archive"))
        .expect("archive dir")
        .count();
    assert_eq!(archives, 0, "no archive of the killed run");
    let status = c
        .get_rig_status(v1::GetRigStatusRequest {})
        .await
        .expect("status")
        .into_inner();
    assert!(!status.running, "the rig is idle after the restart");
    assert_eq!(status.outbox_pending, 0);
}

/// `watch` exits 1, naming the state, when the job ends anything but reported (here:
/// cancelled by the operator), so a script waiting on it sees the failure.
#[test]
fn watch_exits_non_zero_when_the_job_did_not_end_reported() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = write_config(dir.path(), "", 0.0);
    let agent = AgentProc::start(&config);
    let url = agent.url.as_str();
    let wing = example_wing("cd-a");
    let wing = wing.to_str().expect("utf-8 path");
    ok(
        url,
        &[
            "submit",
            "--wing",
            wing,
            "--sim-lift-n",
            "0.02",
            "--label",
            "CD-A",
        ],
    );
    ok(url, &["cancel", "1", "--reason", "the spar cracked"]);
    let out = cli(url, &["watch", "1"]);
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("job 1 ended cancelled") && err.contains("the spar cracked"),
        "{err}"
    );
}
