//! `flapfarm run CONFIG --workers 2` end to end: one command starts a coordinator on an
//! embedded SQLite store and two local worker processes, runs the campaign to the end,
//! exits 0, writes the front, leaves the store consistent and leaves no process behind.
//! Its front equals the in-process run's, bit for bit. SIGTERM or SIGINT stops it and its
//! workers (it passes the signal on and waits), and a SIGKILLed run takes its workers
//! with it.

use std::process::Command;
use std::time::Duration;

use flapfarm_tests::campaigns::{self, expected_evaluations};
use flapfarm_tests::farm::{run_in_process, write_config};
use flapfarm_tests::rpc::FrontBits;
use flapfarm_tests::{binary, store};
use serde_json::Value;

/// Processes (other than this test) whose environment holds `tag`.
fn processes_tagged(tag: &str) -> Vec<u32> {
    let me = std::process::id();
    let needle = format!("FLAPFARM_E2E_TAG={tag}");
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    dir.filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()))
        .filter(|pid| *pid != me)
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/environ"))
                .map(|env| env.split(|b| *b == 0).any(|kv| kv == needle.as_bytes()))
                .unwrap_or(false)
        })
        .collect()
}

fn front_file(path: &std::path::Path) -> FrontBits {
    let text = std::fs::read_to_string(path).expect("front.json written");
    let doc: Value = serde_json::from_str(&text).expect("front.json is JSON");
    let floats = |v: &Value| -> Vec<f64> {
        v.as_array()
            .map(|a| a.iter().filter_map(Value::as_f64).collect())
            .unwrap_or_default()
    };
    let members = doc["front"]
        .as_array()
        .expect("a front array")
        .iter()
        .map(|m| {
            (
                m["generation"].as_u64().unwrap_or(u64::MAX) as u32,
                m["index"].as_u64().unwrap_or(u64::MAX) as u32,
                floats(&m["genes"]),
                floats(&m["objectives"]),
            )
        });
    FrontBits::new(members)
}

#[test]
fn flapfarm_run_with_two_workers_finishes_and_matches_in_process() {
    let (pop, gens) = (20, 10);
    let config = campaigns::zdt1("e2e-run-cli", 9, pop, gens);
    let dir = tempfile::tempdir().expect("tempdir");
    let path = write_config(dir.path(), &config).expect("config");
    let db = store::db_arg(&dir.path().join("run.db"));
    let out_dir = dir.path().join("out");
    let tag = format!("{}-{}", std::process::id(), dir.path().display());
    let mut child = Command::new(binary("flapfarm"))
        .arg("run")
        .arg(&path)
        .args(["--workers", "2", "--json", "--db", &db, "--out"])
        .arg(&out_dir)
        .env("FLAPFARM_E2E_TAG", &tag)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn flapfarm run");
    // Bounded: a hung run fails the test instead of hanging CI.
    let deadline = std::time::Instant::now() + Duration::from_secs(180);
    while child.try_wait().expect("try_wait").is_none() {
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            for pid in processes_tagged(&tag) {
                let _ = Command::new("kill")
                    .arg("-KILL")
                    .arg(pid.to_string())
                    .status();
            }
            panic!("flapfarm run did not finish in 180 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let output = child.wait_with_output().expect("output");
    assert!(
        output.status.success(),
        "flapfarm run failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary: Value = serde_json::from_str(String::from_utf8_lossy(&output.stdout).trim())
        .expect("one JSON summary line");
    assert_eq!(summary["evaluations"], expected_evaluations(pop, gens));

    // No coordinator or worker outlives the command.
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        let left = processes_tagged(&tag);
        if left.is_empty() {
            break;
        }
        if std::time::Instant::now() > deadline {
            for pid in &left {
                let _ = Command::new("kill")
                    .arg("-KILL")
                    .arg(pid.to_string())
                    .status();
            }
            panic!("processes left behind by flapfarm run: {left:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }

    let id = store::only_campaign(&db).expect("one campaign");
    let counts = store::job_counts(&db, id).expect("counts");
    assert!(
        counts.exactly_once(expected_evaluations(pop, gens)),
        "{counts:?}"
    );
    assert_eq!(counts.generations_done, i64::from(gens));
    // Two worker processes registered and did the work.
    let workers = store::scalar(&db, "SELECT COUNT(*) FROM workers").expect("workers");
    assert_eq!(
        workers, 2,
        "flapfarm run --workers 2 registered {workers} worker(s)"
    );
    let attributed = store::scalar(
        &db,
        &format!(
            "SELECT COUNT(*) FROM evaluations WHERE campaign_id = {id} AND worker_id IS NOT NULL"
        ),
    )
    .expect("count");
    assert!(
        attributed > 0,
        "no evaluation names the worker that made it"
    );

    let written = front_file(&out_dir.join("front.json"));
    assert!(out_dir.join("front.csv").exists(), "front.csv not written");
    assert_eq!(
        written,
        store::front(&db, id).expect("stored front"),
        "front.json vs store"
    );
    let inproc = run_in_process(&config, 2).expect("in-process run");
    assert_eq!(written, inproc.front, "farm run vs in-process run");
}

/// `flapfarm run` of a campaign far too long to finish during the test, tagged, with
/// its stderr piped; returns once its workers are storing evaluations. The caller
/// waits for the child (clippy cannot see through the returned tuple).
#[allow(clippy::zombie_processes)]
fn start_long_run(dir: &std::path::Path, tag: &str) -> (std::process::Child, String) {
    let config = campaigns::zdt1("e2e-run-signal", 3, 100, 100_000);
    let path = write_config(dir, &config).expect("config");
    let db = store::db_arg(&dir.join("run.db"));
    let mut child = Command::new(binary("flapfarm"))
        .arg("run")
        .arg(&path)
        .args(["--workers", "2", "--json", "--db", &db, "--out"])
        .arg(dir.join("out"))
        .env("FLAPFARM_E2E_TAG", tag)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn flapfarm run");
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        let stored = store::scalar(&db, "SELECT COUNT(*) FROM evaluations").unwrap_or(0);
        // The run itself and its two workers, the workers at work.
        if stored > 0 && processes_tagged(tag).len() == 3 {
            return (child, db);
        }
        if std::time::Instant::now() > deadline {
            kill_tagged(tag);
            let _ = child.wait();
            panic!("flapfarm run stored nothing in 60 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn kill_tagged(tag: &str) {
    for pid in processes_tagged(tag) {
        let _ = Command::new("kill")
            .arg("-KILL")
            .arg(pid.to_string())
            .status();
    }
}

fn signal(pid: u32, name: &str) {
    let ok = Command::new("kill")
        .arg(format!("-{name}"))
        .arg(pid.to_string())
        .status()
        .is_ok_and(|s| s.success());
    assert!(ok, "kill -{name} {pid}");
}

/// Wait up to `seconds` for every tagged process to be gone; the ones left.
fn left_after(tag: &str, seconds: u64) -> Vec<u32> {
    let deadline = std::time::Instant::now() + Duration::from_secs(seconds);
    loop {
        let left = processes_tagged(tag);
        if left.is_empty() || std::time::Instant::now() > deadline {
            return left;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn sigterm_and_sigint_stop_the_run_and_its_workers() {
    for (name, code) in [("TERM", 143), ("INT", 130)] {
        let dir = tempfile::tempdir().expect("tempdir");
        let tag = format!("{}-{}", std::process::id(), dir.path().display());
        let (mut child, db) = start_long_run(dir.path(), &tag);
        signal(child.id(), name);
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        while child.try_wait().expect("try_wait").is_none() {
            if std::time::Instant::now() > deadline {
                kill_tagged(&tag);
                panic!("flapfarm run did not exit within 30 s of SIG{name}");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        // Exiting, the run had already waited for its workers: none is left at all.
        let left = processes_tagged(&tag);
        kill_tagged(&tag);
        let output = child.wait_with_output().expect("output");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(
            output.status.code(),
            Some(code),
            "SIG{name}: exit status {} (a signal's own death has no code): {stderr}",
            output.status
        );
        assert!(
            stderr.contains(&format!("stopped by SIG{name}, after its workers exited")),
            "{stderr}"
        );
        assert!(
            left.is_empty(),
            "SIG{name}: worker processes left behind: {left:?}"
        );
        // What was stored stays consistent: no job key twice, no orphan.
        let id = store::only_campaign(&db).expect("one campaign");
        let counts = store::job_counts(&db, id).expect("counts");
        assert_eq!(counts.evaluations, counts.distinct_keys, "{counts:?}");
        assert_eq!(counts.orphans, 0, "{counts:?}");
    }
}

#[test]
fn sigkill_of_the_run_takes_its_workers_with_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let tag = format!("{}-{}", std::process::id(), dir.path().display());
    let (mut child, _db) = start_long_run(dir.path(), &tag);
    let run_pid = child.id();
    signal(run_pid, "KILL");
    let _ = child.wait();
    let left = left_after(&tag, 10);
    kill_tagged(&tag);
    assert!(
        left.is_empty(),
        "worker processes outlived a SIGKILLed flapfarm run: {left:?}"
    );
}
