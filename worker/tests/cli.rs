//! The `flapfarm-worker` binary: bad arguments exit 2 with a sentence, a refusal exits
//! 1, and SIGTERM drains and exits 0.

mod fake;

use std::process::{Command, Stdio};
use std::time::Duration;

use fake::{Fake, serve, zdt1_jobs};

const BIN: &str = env!("CARGO_BIN_EXE_flapfarm-worker");

fn run_args(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(BIN)
        .args(args)
        .env_remove("FLAPFARM_COORDINATOR")
        .output()
        .expect("run flapfarm-worker");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_arguments_exit_2_with_a_sentence() {
    let (code, err) = run_args(&[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--coordinator"), "{err}");
    let (code, err) = run_args(&["--coordinator", "http://127.0.0.1:1", "--capacity", "0"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("capacity"), "{err}");
    let (code, err) = run_args(&["--coordinator", "127.0.0.1:50051"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("coordinator"), "{err}");
    let (code, _) = run_args(&["--help"]);
    assert_eq!(code, Some(0));
}

async fn wait_exit(child: &mut tokio::process::Child) -> Option<i32> {
    tokio::time::timeout(Duration::from_secs(60), child.wait())
        .await
        .expect("worker exits")
        .expect("wait")
        .code()
}

fn spawn_worker(url: &str) -> tokio::process::Child {
    tokio::process::Command::new(BIN)
        .args([
            "--coordinator",
            url,
            "--capacity",
            "2",
            "--name",
            "cli-test",
        ])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .expect("spawn flapfarm-worker")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_drains_and_exits_0() {
    let fake = Fake::new(1, zdt1_jobs(1, 500));
    let served = serve(fake.clone(), "127.0.0.1:0").await;
    let mut child = spawn_worker(&served.url());
    fake.wait_until("all results", |s| s.results.len() == 500)
        .await;
    let pid = child.id().expect("pid").to_string();
    let status = Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .expect("kill");
    assert!(status.success());
    assert_eq!(wait_exit(&mut child).await, Some(0));
    {
        let s = fake.lock();
        assert_eq!(s.registrations[0].name, "cli-test");
        assert_eq!(s.drains().len(), 1);
    }
    served.shut_down().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refusal_exits_1() {
    let fake = Fake::new(1, Vec::new());
    fake.lock().refuse_register = Some("protocol 0 required".into());
    let served = serve(fake.clone(), "127.0.0.1:0").await;
    let mut child = spawn_worker(&served.url());
    assert_eq!(wait_exit(&mut child).await, Some(1));
    served.shut_down().await;
}
