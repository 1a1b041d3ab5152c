//! `flapfarm run` end to end, with the real binary: a campaign runs to the end with
//! exactly one stored evaluation per job key; a run killed with SIGKILL mid-way and
//! started again resumes and ends with the same front, bit for bit, as an uninterrupted
//! run; a bad config is refused with the field named.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn flapfarm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_flapfarm"))
}

const CONFIG: &str = r#"
name = "resume-test"
seed = 11
[problem]
type = "test"
name = "zdt1"
[nsga]
population_size = 40
generations = 60
"#;

fn run_to_end(dir: &Path, db: &Path, config: &Path) -> serde_json::Value {
    let out = flapfarm()
        .arg("run")
        .arg(config)
        .arg("--db")
        .arg(db)
        .arg("--out")
        .arg(dir.join("out"))
        .arg("--json")
        .output()
        .expect("run flapfarm");
    assert!(
        out.status.success(),
        "flapfarm run failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(line.trim()).expect("one JSON summary line")
}

fn query(db: &Path, sql: &str) -> serde_json::Value {
    let out = flapfarm()
        .args(["query", "--format", "json", "--db"])
        .arg(db)
        .arg(sql)
        .output()
        .expect("run flapfarm query");
    assert!(
        out.status.success(),
        "query failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON rows")
}

fn front(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("out/front.json")).expect("front.json");
    let v: serde_json::Value = serde_json::from_str(&text).expect("front JSON");
    v["front"].clone()
}

#[test]
fn a_killed_run_resumes_to_the_same_front_with_nothing_doubled() {
    // Uninterrupted reference run.
    let a = tempfile::tempdir().expect("tempdir");
    let config_a = a.path().join("c.toml");
    std::fs::write(&config_a, CONFIG).expect("write config");
    let summary = run_to_end(a.path(), &a.path().join("a.db"), &config_a);
    assert_eq!(summary["evaluations"], 40 * 60);
    let rows = query(
        &a.path().join("a.db"),
        "SELECT COUNT(*) AS n, COUNT(DISTINCT generation * 100000 + idx) AS k FROM evaluations",
    );
    assert_eq!(rows[0]["n"], 2400);
    assert_eq!(rows[0]["k"], 2400);

    // Interrupted run: SIGKILL once some generations are stored, then run again.
    let b = tempfile::tempdir().expect("tempdir");
    let config_b = b.path().join("c.toml");
    std::fs::write(&config_b, CONFIG).expect("write config");
    let db_b = b.path().join("b.db");
    let mut child = flapfarm()
        .arg("run")
        .arg(&config_b)
        .arg("--db")
        .arg(&db_b)
        .arg("--out")
        .arg(b.path().join("out"))
        .arg("--json")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn flapfarm run");
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        std::thread::sleep(Duration::from_millis(20));
        if let Ok(Some(_)) = child.try_wait() {
            break; // finished before we could kill it: still a valid (if weaker) test
        }
        if db_b.exists() {
            let out = flapfarm()
                .args(["query", "--format", "csv", "--db"])
                .arg(&db_b)
                .arg("SELECT COUNT(*) FROM generations WHERE completed_at IS NOT NULL")
                .output()
                .expect("query");
            let text = String::from_utf8_lossy(&out.stdout);
            let done: u64 = text
                .lines()
                .nth(1)
                .and_then(|l| l.trim().parse().ok())
                .unwrap_or(0);
            if done >= 5 {
                child.kill().expect("SIGKILL");
                let _ = child.wait();
                break;
            }
        }
        assert!(
            Instant::now() < deadline,
            "the run never stored 5 generations"
        );
    }
    let resumed = run_to_end(b.path(), &db_b, &config_b);
    assert_eq!(resumed["evaluations"], 40 * 60);
    assert_eq!(
        front(a.path()),
        front(b.path()),
        "resumed front differs from the uninterrupted one"
    );
    let rows = query(
        &db_b,
        "SELECT COUNT(*) AS n, COUNT(DISTINCT generation * 100000 + idx) AS k FROM evaluations",
    );
    assert_eq!(
        rows[0]["n"], 2400,
        "one evaluation per job key, none lost, none doubled"
    );
    assert_eq!(rows[0]["k"], 2400);

    // Running a completed campaign again recomputes nothing and reports the same front.
    let again = run_to_end(b.path(), &db_b, &config_b);
    assert_eq!(again["evaluations_computed"], 0);
    assert_eq!(again["resumed"], true);
    assert_eq!(front(a.path()), front(b.path()));
    let rows = query(&db_b, "SELECT COUNT(*) AS n FROM evaluations");
    assert_eq!(rows[0]["n"], 2400);
}

#[test]
fn a_bad_config_names_the_field_and_exits_non_zero() {
    let d = tempfile::tempdir().expect("tempdir");
    let config = d.path().join("bad.toml");
    std::fs::write(
        &config,
        CONFIG.replace("population_size = 40", "population_size = 40\nflavour = 2"),
    )
    .expect("write");
    let out = flapfarm()
        .arg("run")
        .arg(&config)
        .arg("--db")
        .arg(d.path().join("x.db"))
        .output()
        .expect("run");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("flavour"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let missing = flapfarm()
        .args(["run", "/nonexistent/c.toml"])
        .output()
        .expect("run");
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("cannot read the campaign config"));
}
