//! The cluster recipe for real: `deploy/slurm/flapfarm.sbatch` submitted with `sbatch`
//! to a one-node Slurm cluster on this machine (`deploy/slurm/one-node-cluster.sh`,
//! which `.ci/run` starts after installing the distribution's slurm-wlm and munge),
//! with TLS and tokens from `deploy/gen-secrets.sh`. The job starts the coordinator and
//! a worker per task, submits and follows the campaign with `flapfarm campaign submit
//! --watch`, writes its front, and must end with the front of `flapfarm run` of the
//! same config, bit for bit.
//!
//! Without a Slurm cluster (no `sinfo`, or it answers nothing) the test says how to
//! start one and passes without running, except in CI (`CI` set), where it fails.

use std::path::Path;
use std::process::Command;

use flapfarm_tests::campaigns;
use flapfarm_tests::rpc::FrontBits;
use flapfarm_tests::{binary, store};

/// Is there a Slurm cluster with a usable node?
fn cluster_up() -> bool {
    Command::new("sinfo")
        .args(["-h", "-o", "%T"])
        .output()
        .is_ok_and(|o| {
            o.status.success()
                && String::from_utf8_lossy(&o.stdout)
                    .lines()
                    .any(|l| matches!(l.trim(), "idle" | "mixed" | "allocated"))
        })
}

/// A port free on every interface now (the coordinator listens on 0.0.0.0).
fn free_port() -> u16 {
    std::net::TcpListener::bind("0.0.0.0:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn hostname() -> String {
    let out = Command::new("hostname")
        .arg("-s")
        .output()
        .expect("hostname");
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

fn run_ok(what: &str, cmd: &mut Command) -> std::process::Output {
    let out = cmd.output().unwrap_or_else(|e| panic!("{what}: {e}"));
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The front the job wrote (`flapfarm campaign front --format csv`).
fn csv_front(path: &Path) -> FrontBits {
    let text = std::fs::read_to_string(path).expect("the job's front.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let genes = header.iter().filter(|h| h.starts_with('x')).count();
    FrontBits::new(lines.map(|l| {
        let v: Vec<f64> = l.split(',').map(|s| s.parse().expect("a number")).collect();
        (
            v[0] as u32,
            v[1] as u32,
            v[2..2 + genes].to_vec(),
            v[2 + genes..].to_vec(),
        )
    }))
}

#[test]
fn the_slurm_recipe_ends_with_the_front_of_flapfarm_run() {
    if !cluster_up() {
        let how = "start one with `deploy/slurm/one-node-cluster.sh` as root (after \
                   `apt-get install slurm-wlm munge`), as .ci/run does";
        assert!(
            std::env::var_os("CI").is_none(),
            "no Slurm cluster in CI: {how}"
        );
        eprintln!("skipped: no Slurm cluster here; {how}");
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let root = dir.path();
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let secrets = root.join("secrets");
    run_ok(
        "deploy/gen-secrets.sh",
        Command::new("bash")
            .arg(repo.join("deploy/gen-secrets.sh"))
            .arg(&secrets)
            .arg(hostname())
            .arg("localhost"),
    );
    let config = root.join("campaign.toml");
    std::fs::write(&config, campaigns::zdt1("slurm-zdt1", 5, 20, 12)).expect("config");
    let db = root.join("slurm.db");
    let bin_dir = binary("flapfarm")
        .parent()
        .expect("the binaries' directory")
        .to_path_buf();
    let path = format!(
        "{}:{}",
        bin_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let out = run_ok(
        "sbatch --wait deploy/slurm/flapfarm.sbatch",
        Command::new("sbatch")
            .args([
                "--wait",
                "--nodes=1",
                "--ntasks-per-node=2",
                "--time=00:15:00",
            ])
            .arg(repo.join("deploy/slurm/flapfarm.sbatch"))
            .current_dir(root)
            .env("PATH", &path)
            .env("CAMPAIGN", &config)
            .env("FLAPFARM_SECRETS", &secrets)
            .env("FLAPFARM_DB", &db)
            .env("FLAPFARM_PORT", free_port().to_string())
            .env("FLAPFARM_METRICS_PORT", free_port().to_string())
            .env_remove("FLAPFARM_TOKEN"),
    );
    let job: String = String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .last()
        .expect("sbatch prints the job id")
        .to_string();
    let log = std::fs::read_to_string(root.join(format!("flapfarm-{job}.out"))).unwrap_or_default();
    assert!(
        log.lines().any(|l| l.starts_with("campaign 1 finished:")),
        "the job followed its campaign to the end:\n{log}"
    );
    let db = db.display().to_string();
    let id = store::only_campaign(&db).expect("one campaign in the job's store");
    let from_job = store::front(&db, id).expect("the job's stored front");
    assert!(!from_job.is_empty());
    assert_eq!(
        csv_front(&root.join(format!("flapfarm-{job}/front.csv"))),
        from_job,
        "the front the job wrote vs its store"
    );

    // `flapfarm run` of the same config, its own store.
    let run_db = root.join("run.db").display().to_string();
    run_ok(
        "flapfarm run",
        Command::new(binary("flapfarm"))
            .arg("run")
            .arg(&config)
            .args(["--workers", "2", "--json", "--db", &run_db])
            .arg("--out")
            .arg(root.join("out")),
    );
    let run_id = store::only_campaign(&run_db).expect("one campaign");
    assert_eq!(
        store::front(&run_db, run_id).expect("run's front"),
        from_job,
        "the Slurm job vs flapfarm run of the same config"
    );
}
