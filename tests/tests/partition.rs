//! Real network faults between the coordinator and its workers: each test makes a Linux
//! network namespace for the workers, joined to this one by a veth pair whose two ends
//! hold the only addresses the farm uses (10.231.K.1 here, 10.231.K.2 there; no
//! loopback between them), and cuts the link by taking the workers' end down: their
//! packets fail at once, the coordinator's go nowhere (a partition, as the coordinator
//! sees it: silence). The coordinator listens on its end of the link; the test's own
//! client reaches it on the same address, locally, through the cut. Every campaign must
//! end with the front an undisturbed in-process run gives, bit for bit, and one
//! evaluation per job key.
//!
//! Needs root (CI runs as root) and iproute2 (`.ci/run` installs it); without them the
//! tests fail, naming what is missing. Delay and loss (`tc netem`) are not tested: the
//! kernels this project's CI runs on have no netem qdisc.

use std::process::Command;
use std::time::{Duration, Instant};

use flapfarm_tests::campaigns::{self, expected_evaluations};
use flapfarm_tests::farm::run_in_process;
use flapfarm_tests::process::{Coordinator, CoordinatorOptions, Proc, worker_command};
use flapfarm_tests::rpc::{Clients, WatchEnd, watch_to_end};
use flapfarm_tests::store;

const TIMEOUT: Duration = Duration::from_secs(300);
const LEASE_TIMEOUT_MS: u64 = 2000;

/// Run a command to the end; panic with its stderr if it fails.
fn sh(program: &str, args: &[&str]) {
    let out = Command::new(program)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {program} (iproute2 is needed): {e}"));
    assert!(
        out.status.success(),
        "{program} {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A namespace for the workers and the veth link to it; removed on drop.
struct Link {
    ns: String,
    host_if: String,
    ns_if: String,
    host_ip: String,
    ns_ip: String,
}

impl Link {
    /// Link number `k` (each test its own, so tests can run at once).
    fn new(k: u8) -> Link {
        let id = std::process::id() % 100_000;
        let link = Link {
            ns: format!("ffw-{id}-{k}"),
            host_if: format!("ffh{id}{k}"),
            ns_if: format!("ffn{id}{k}"),
            host_ip: format!("10.231.{k}.1"),
            ns_ip: format!("10.231.{k}.2"),
        };
        sh("ip", &["netns", "add", &link.ns]);
        sh(
            "ip",
            &[
                "link",
                "add",
                &link.host_if,
                "type",
                "veth",
                "peer",
                "name",
                &link.ns_if,
            ],
        );
        sh("ip", &["link", "set", &link.ns_if, "netns", &link.ns]);
        sh(
            "ip",
            &[
                "addr",
                "add",
                &format!("{}/24", link.host_ip),
                "dev",
                &link.host_if,
            ],
        );
        sh("ip", &["link", "set", &link.host_if, "up"]);
        let in_ns = |args: &[&str]| {
            let mut all = vec!["netns", "exec", &link.ns];
            all.extend_from_slice(args);
            sh("ip", &all);
        };
        in_ns(&[
            "ip",
            "addr",
            "add",
            &format!("{}/24", link.ns_ip),
            "dev",
            &link.ns_if,
        ]);
        in_ns(&["ip", "link", "set", &link.ns_if, "up"]);
        in_ns(&["ip", "link", "set", "lo", "up"]);
        link
    }

    /// Cut the link: the workers' end goes down.
    fn cut(&self) {
        self.set_workers_end("down");
    }

    /// Heal it.
    fn heal(&self) {
        self.set_workers_end("up");
    }

    /// Take the workers' end of the link `up` or `down`.
    fn set_workers_end(&self, state: &str) {
        let ns = [
            "netns",
            "exec",
            &self.ns,
            "ip",
            "link",
            "set",
            &self.ns_if,
            state,
        ];
        sh("ip", &ns);
    }

    /// A worker in the namespace dialling `coordinator`.
    fn worker(&self, coordinator: &str, name: &str) -> Proc {
        let w = worker_command();
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", &self.ns]);
        cmd.arg(w.get_program());
        cmd.args(w.get_args());
        cmd.args([
            "--coordinator",
            coordinator,
            "--name",
            name,
            "--capacity",
            "2",
        ]);
        cmd.args(["--backoff-max-ms", "1000"]);
        cmd.stdout(std::process::Stdio::null());
        Proc::spawn(format!("worker {name}"), cmd).expect("worker in the namespace")
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        let _ = Command::new("ip")
            .args(["link", "del", &self.host_if])
            .output();
        let _ = Command::new("ip").args(["netns", "del", &self.ns]).output();
    }
}

/// A coordinator on the host end of `link`, over the SQLite store `db` (listening
/// on `port`, or any free port for 0).
fn coordinator(link: &Link, db: &str, config: &std::path::Path, port: u16) -> Coordinator {
    let mut options = CoordinatorOptions::new(db.to_string()).lease_timeout_ms(LEASE_TIMEOUT_MS);
    options.listen = format!("{}:{port}", link.host_ip);
    options.extra_args = vec!["--config".into(), config.display().to_string()];
    Coordinator::start(options).expect("coordinator on the link")
}

/// A farm across `link`: a temp dir with the store and the coordinator's config (a
/// non-loopback address needs `insecure = true` without TLS).
struct Across {
    /// Holds the store and the config; removed on drop.
    _dir: tempfile::TempDir,
    db: String,
    config: std::path::PathBuf,
}

impl Across {
    fn new() -> Across {
        let dir = tempfile::tempdir().expect("temp dir");
        let db = store::db_arg(&dir.path().join("farm.db"));
        let config = dir.path().join("coordinator.toml");
        std::fs::write(&config, "[security]\ninsecure = true\n").expect("config");
        Across {
            _dir: dir,
            db,
            config,
        }
    }
}

/// The stored result is the undisturbed run's, bit for bit, once per job key.
fn same_as_undisturbed(db: &str, id: i64, config: &str, pop: u32, gens: u32) {
    let reference = run_in_process(config, 2).expect("in-process run");
    let counts = store::job_counts(db, id).expect("counts");
    assert!(
        counts.exactly_once(expected_evaluations(pop, gens)),
        "{counts:?}"
    );
    assert_eq!(
        store::front(db, id).expect("front"),
        reference.front,
        "the front differs from the undisturbed run's"
    );
}

/// The workers cut off for 30 s mid-campaign, then healed: their leases expire, the
/// campaign waits, they come back and finish it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn workers_cut_off_for_30_s_come_back_and_finish() {
    let (pop, gens) = (40, 200);
    let link = Link::new(2);
    let farm = Across::new();
    let coord = coordinator(&link, &farm.db, &farm.config, 0);
    let _w0 = link.worker(&coord.url(), "w0");
    let mut clients = Clients::connect(&coord.url()).await.expect("connect");
    let config = campaigns::zdt1("partition-cut", 4, pop, gens);
    let id = clients.submit(&config).await.expect("submit").campaign_id;
    wait_for_generation(&mut clients, id, 2).await;
    link.cut();
    assert_running(&mut clients, id).await;
    tokio::time::sleep(Duration::from_secs(30)).await;
    link.heal();
    let end = watch_to_end(&mut clients, id, TIMEOUT, |_| true)
        .await
        .expect("watch");
    assert!(
        matches!(end, WatchEnd::Ended),
        "{end:?}\n{}",
        coord.proc.stderr_tail()
    );
    same_as_undisturbed(&farm.db, id, &config, pop, gens);
}

/// The coordinator SIGKILLed while its workers are cut off, restarted on the same
/// address, the link healed: the campaign resumes and ends as if nothing happened.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_coordinator_killed_while_workers_are_cut_off_resumes() {
    let (pop, gens) = (40, 200);
    let link = Link::new(3);
    let farm = Across::new();
    let mut coord = coordinator(&link, &farm.db, &farm.config, 0);
    let port = coord.addr.port();
    let _w0 = link.worker(&coord.url(), "w0");
    let mut clients = Clients::connect(&coord.url()).await.expect("connect");
    let config = campaigns::zdt1("partition-kill", 5, pop, gens);
    let id = clients.submit(&config).await.expect("submit").campaign_id;
    wait_for_generation(&mut clients, id, 2).await;
    link.cut();
    assert_running(&mut clients, id).await;
    tokio::time::sleep(Duration::from_secs(3)).await;
    coord.kill().expect("SIGKILL the coordinator");
    let coord = coordinator(&link, &farm.db, &farm.config, port);
    tokio::time::sleep(Duration::from_secs(5)).await;
    link.heal();
    let mut clients = Clients::connect(&coord.url()).await.expect("reconnect");
    let end = watch_to_end(&mut clients, id, TIMEOUT, |_| true)
        .await
        .expect("watch");
    assert!(
        matches!(end, WatchEnd::Ended),
        "{end:?}\n{}",
        coord.proc.stderr_tail()
    );
    same_as_undisturbed(&farm.db, id, &config, pop, gens);
}

/// The cut came before the end: campaign `id` has generations left.
async fn assert_running(clients: &mut Clients, id: i64) {
    let c = clients.campaign(id).await.expect("campaign");
    assert!(
        c.generations_done < c.generations_total,
        "campaign {id} ended before the link was cut"
    );
}

/// Wait until campaign `id` has completed generation `g`.
async fn wait_for_generation(clients: &mut Clients, id: i64, g: u64) {
    let deadline = Instant::now() + TIMEOUT;
    loop {
        let c = clients.campaign(id).await.expect("campaign");
        if u64::from(c.generations_done) > g {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "campaign {id} stalled before generation {g}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}
