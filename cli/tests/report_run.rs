//! `flapfarm run` with a `[transfers]` section: after the campaign it spawns the
//! bench-agent (here `FLAPFARM_BENCH_AGENT` points at a shell script standing in for
//! `flapfarm-bench-agent serve --config FILE`: it keeps the generated config, prints the
//! agent's listening line with the address of an in-test BenchService, and sleeps),
//! submits the picks of the final front with their client keys, follows every job and
//! writes report.md; a second run submits the same keys (nothing new on the agent). A
//! missing agent binary is refused before the campaign starts.

use flapfarm_tests::fake_agent;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use fake_agent::start_fake;
use serde_json::Value;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// examples/paper.toml with 8 wings × 2 generations, its own `[transfers]` replaced.
fn config(transfers: &str) -> String {
    let text = std::fs::read_to_string(repo().join("examples/paper.toml")).unwrap();
    let body = text.split("\n[transfers]").next().unwrap();
    let body = body
        .replace("population_size = 100", "population_size = 8")
        .replace("generations = 200", "generations = 2");
    assert!(body.contains("population_size = 8") && body.contains("generations = 2"));
    format!("{body}\n[transfers]\n{transfers}\n")
}

async fn output(mut cmd: Command) -> Output {
    tokio::task::spawn_blocking(move || cmd.output().unwrap())
        .await
        .unwrap()
}

#[cfg(unix)]
fn fake_agent_script(dir: &Path, agent_url: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt as _;
    let addr = agent_url.trim_start_matches("http://");
    let path = dir.join("fake-bench-agent");
    let seen = dir.join("seen-agent.toml");
    std::fs::write(
        &path,
        format!(
            "#!/bin/sh\n[ \"$1\" = serve ] && [ \"$2\" = --config ] || exit 3\n\
             cp \"$3\" '{}'\necho 'flapfarm bench-agent listening on {addr}'\nexec sleep 600\n",
            seen.display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    path
}

#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn run_with_transfers_submits_follows_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let (fake, url) = start_fake().await;
    let script = fake_agent_script(dir.path(), &url);
    let cfg = dir.path().join("campaign.toml");
    std::fs::write(&cfg, config("k = 3\ncycles = 2")).unwrap();
    let db = format!("sqlite://{}", dir.path().join("store.db").display());
    let out_dir = dir.path().join("out");
    let run = || {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_flapfarm"));
        cmd.arg("run")
            .arg(&cfg)
            .args(["--workers", "1", "--db", &db, "--json", "--out"])
            .arg(&out_dir)
            .env("FLAPFARM_BENCH_AGENT", &script);
        cmd
    };
    let out = output(run()).await;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let campaign = v["campaign_id"].as_i64().unwrap();

    // The generated agent config: emulated rig, auto-operator, the run's coordinator.
    let seen = std::fs::read_to_string(dir.path().join("seen-agent.toml")).unwrap();
    let t: toml::Table = toml::from_str(&seen).unwrap();
    assert_eq!(t["auto_operator"].as_bool(), Some(true));
    assert_eq!(t["rig"]["kind"].as_str(), Some("emulated"));
    assert!(
        t["coordinator"]
            .as_str()
            .unwrap()
            .starts_with("http://127.0.0.1:"),
        "{seen}"
    );
    assert_eq!(
        t["agent_id"].as_str(),
        Some("flapfarm-run-paper-lift-power")
    );
    assert!(out_dir.join("bench-agent/agent.toml").is_file());

    // Three picks of the final front, keyed campaign-C/gG/iI, the campaign's stroke.
    let reqs = fake.requests.lock().unwrap().clone();
    assert_eq!(reqs.len(), 3, "{reqs:?}");
    let sel_out = {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_flapfarm"));
        cmd.args([
            "transfer",
            "select",
            "--campaign",
            &campaign.to_string(),
            "-k",
            "3",
            "--json",
            "--db",
            &db,
        ]);
        output(cmd).await
    };
    assert!(sel_out.status.success());
    let sel: Value = serde_json::from_slice(&sel_out.stdout).unwrap();
    let keys: Vec<String> = sel["picks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| format!("campaign-{campaign}/g{}/i{}", p["generation"], p["index"]))
        .collect();
    let sent: Vec<String> = reqs.iter().map(|r| r.client_key.clone()).collect();
    assert_eq!(sent, keys);
    assert!(reqs.iter().all(|r| r.cycles == 2));

    // Every job followed to REPORTED; the report written (its transfers are not in this
    // store: the fake agent delivers nothing, so the report says there are none yet).
    let jobs = v["transfers"]["jobs"].as_array().unwrap();
    assert_eq!(jobs.len(), 3);
    assert!(jobs.iter().all(|j| j["state"] == "reported"), "{jobs:?}");
    let md = std::fs::read_to_string(out_dir.join("report.md")).unwrap();
    assert!(md.contains("fig1c_front.png"), "{md}");
    assert!(md.contains("No measured transfers"), "{md}");
    for p in sel["picks"].as_array().unwrap() {
        assert!(md.contains(p["label"].as_str().unwrap()));
    }
    assert!(out_dir.join("fig1c_front.png").is_file());
    assert!(out_dir.join("hypervolume.svg").is_file());

    // Again: the campaign is complete, the same keys go out, the agent has 3 jobs still.
    let again = output(run()).await;
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    assert_eq!(fake.requests.lock().unwrap().len(), 6);
    assert_eq!(fake.jobs.lock().unwrap().len(), 3);
    let sent2: Vec<String> = fake.requests.lock().unwrap()[3..]
        .iter()
        .map(|r| r.client_key.clone())
        .collect();
    assert_eq!(sent2, keys);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missing_agent_binary_is_refused_before_the_campaign() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("campaign.toml");
    std::fs::write(&cfg, config("k = 3")).unwrap();
    let db = format!("sqlite://{}", dir.path().join("store.db").display());
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_flapfarm"));
    cmd.arg("run")
        .arg(&cfg)
        .args(["--workers", "1", "--db", &db])
        .env("FLAPFARM_BENCH_AGENT", dir.path().join("no-such-agent"));
    let out = output(cmd).await;
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("FLAPFARM_BENCH_AGENT") && e.contains("no-such-agent"),
        "{e}"
    );
    assert!(!e.contains("panicked"), "{e}");
    // Nothing ran: the store was not even created.
    assert!(!dir.path().join("store.db").exists());
}
