//! Real network faults between the coordinator and its workers: each test makes a Linux
//! network namespace for the workers, joined to this one by a link whose two ends hold
//! the only addresses the farm uses (10.231.K.1 here, 10.231.K.2 there; no loopback
//! between them; `flapfarm_tests::netns`). The coordinator listens on its end of the
//! link; the test's own client reaches it on the same address, locally. Every campaign
//! must end with the front an undisturbed in-process run gives, bit for bit, one
//! evaluation per job key, and the campaign finished.
//!
//! - A veth pair, cut by taking the workers' end down: their packets fail at once, the
//!   coordinator's go nowhere (a partition, as the coordinator sees it: silence); for
//!   30 s, and with the coordinator SIGKILLed and restarted meanwhile.
//! - A link with a 20 ms round trip and 1 % loss each way. The kernels this project's
//!   CI runs on have no netem qdisc (`tc qdisc add ... netem`: "Specified qdisc kind is
//!   unknown", no modules to load), so the link is emulated in user space: two TUN
//!   devices, one in each namespace, and a thread pair per direction in this process
//!   that reads each IP packet from one, drops 1 % of them (seeded), and writes the
//!   rest to the other 10 ms later, in order. The kernels' TCP sees real delay and
//!   loss. A campaign runs across it, undisturbed otherwise and with the coordinator
//!   SIGKILLed while the workers are cut off.
//!
//! Needs root (CI runs as root) and iproute2 (`.ci/run` installs it); without them the
//! tests fail, naming what is missing. The ignored test `report_throughput` measures
//! farm throughput over loopback against the emulated link (BENCHMARKS.md).

use std::time::{Duration, Instant};

use flapfarm_tests::campaigns::{self, expected_evaluations};
use flapfarm_tests::farm::{Farm, run_in_process};
use flapfarm_tests::netns::{Link, Shape, cannot_make_links};
use flapfarm_tests::process::{Coordinator, CoordinatorOptions};
use flapfarm_tests::rpc::{Clients, WatchEnd, wait_until_done, watch_to_end};
use flapfarm_tests::store;

const TIMEOUT: Duration = Duration::from_secs(300);
const LEASE_TIMEOUT_MS: u64 = 2000;

/// Panic, saying why, where this process cannot make links.
fn need_root() {
    if let Some(why) = cannot_make_links() {
        panic!("{why}");
    }
}

/// A veth link number `k`.
fn veth(k: u8) -> Link {
    need_root();
    Link::veth(k).expect("veth link")
}

/// An emulated link number `k` with the shape: 20 ms round trip, 1 % loss.
fn slow_lossy(k: u8) -> Link {
    need_root();
    let link =
        Link::emulated(k, Shape::rtt_20_ms_loss_1_percent(u64::from(k))).expect("emulated link");
    let rtt = link.round_trip(5).expect("round trip");
    // Above 20 ms by the time a loaded 2-core CI host takes to wake the emulator.
    assert!(
        rtt >= Duration::from_millis(20) && rtt < Duration::from_millis(100),
        "the emulated link's round trip is {rtt:?}, not 20 ms"
    );
    link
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
    let link = veth(2);
    let farm = Across::new();
    let coord = coordinator(&link, &farm.db, &farm.config, 0);
    let _w0 = link.worker(&coord.url(), "w0").expect("worker");
    let mut clients = Clients::connect(&coord.url()).await.expect("connect");
    let config = campaigns::zdt1("partition-cut", 4, pop, gens);
    let id = clients.submit(&config).await.expect("submit").campaign_id;
    wait_for_generation(&mut clients, id, 2).await;
    link.cut().expect("cut");
    assert_running(&mut clients, id).await;
    tokio::time::sleep(Duration::from_secs(30)).await;
    link.heal().expect("heal");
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
    killed_while_cut_off(&veth(3), "partition-kill").await;
}

/// The same across the 20 ms, 1 % loss link.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_coordinator_killed_while_workers_are_cut_off_over_a_slow_lossy_link_resumes() {
    let link = slow_lossy(5);
    killed_while_cut_off(&link, "partition-kill-slow").await;
    assert_lost_some(&link);
}

/// A campaign across the 20 ms, 1 % loss link, two workers, nothing else disturbed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_campaign_over_a_20_ms_link_losing_1_percent_ends_as_undisturbed() {
    let (pop, gens) = (40, 100);
    let link = slow_lossy(4);
    let farm = Across::new();
    let coord = coordinator(&link, &farm.db, &farm.config, 0);
    let _w0 = link.worker(&coord.url(), "w0").expect("worker");
    let _w1 = link.worker(&coord.url(), "w1").expect("worker");
    let mut clients = Clients::connect(&coord.url()).await.expect("connect");
    let config = campaigns::zdt1("partition-slow", 6, pop, gens);
    let id = clients.submit(&config).await.expect("submit").campaign_id;
    let end = watch_to_end(&mut clients, id, TIMEOUT, |_| true)
        .await
        .expect("watch");
    assert!(
        matches!(end, WatchEnd::Ended),
        "{end:?}\n{}",
        coord.proc.stderr_tail()
    );
    assert_lost_some(&link);
    same_as_undisturbed(&farm.db, id, &config, pop, gens);
}

/// The emulator dropped packets: the campaign really crossed a lossy link.
fn assert_lost_some(link: &Link) {
    let counts = link.emulator_counts().expect("an emulated link");
    assert!(counts.dropped > 0, "no packet was dropped: {counts:?}");
    eprintln!("emulated link: {counts:?}");
}

/// A campaign on one worker across `link`; the link cut after generation 2, the
/// coordinator SIGKILLed and restarted on the same address, the link healed.
async fn killed_while_cut_off(link: &Link, name: &str) {
    let (pop, gens) = (40, 200);
    let farm = Across::new();
    let mut coord = coordinator(link, &farm.db, &farm.config, 0);
    let port = coord.addr.port();
    let _w0 = link.worker(&coord.url(), "w0").expect("worker");
    let mut clients = Clients::connect(&coord.url()).await.expect("connect");
    let config = campaigns::zdt1(name, 5, pop, gens);
    let id = clients.submit(&config).await.expect("submit").campaign_id;
    wait_for_generation(&mut clients, id, 2).await;
    link.cut().expect("cut");
    assert_running(&mut clients, id).await;
    tokio::time::sleep(Duration::from_secs(3)).await;
    coord.kill().expect("SIGKILL the coordinator");
    let coord = coordinator(link, &farm.db, &farm.config, port);
    tokio::time::sleep(Duration::from_secs(5)).await;
    link.heal().expect("heal");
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

/// A path from the coordinator to its workers, for the throughput report.
#[derive(Clone, Copy)]
enum Path {
    /// Coordinator and workers in this namespace, on 127.0.0.1.
    Loopback,
    /// Workers across an emulated link (index into the report's links), with more
    /// worker arguments.
    Emulated(usize, &'static [&'static str]),
}

/// One campaign of `config` over `path` on 2 workers of capacity 2, each in a fresh
/// store: wall seconds from submit to finished.
async fn timed_campaign(path: Path, links: &[Link], config: &str) -> f64 {
    let farm;
    let across;
    let coord;
    let mut workers = Vec::new();
    let url = match path {
        Path::Loopback => {
            farm = Farm::start(2, Some(2), Some(LEASE_TIMEOUT_MS)).expect("farm");
            farm.coordinator.url()
        }
        Path::Emulated(i, args) => {
            across = Across::new();
            coord = coordinator(&links[i], &across.db, &across.config, 0);
            for name in ["w0", "w1"] {
                let w = links[i].worker_with_args(&coord.url(), name, args);
                workers.push(w.expect("worker"));
            }
            coord.url()
        }
    };
    // Both paths alike: the workers have dialled and are waiting for work before the
    // clock starts, so what is timed is the campaign, not connection set-up.
    tokio::time::sleep(Duration::from_secs(1)).await;
    let mut clients = Clients::connect(&url).await.expect("connect");
    let started = Instant::now();
    let id = clients.submit(config).await.expect("submit").campaign_id;
    let c = wait_until_done(&mut clients, id, TIMEOUT)
        .await
        .expect("done");
    let wall = started.elapsed().as_secs_f64();
    assert_eq!(
        c.status,
        flapfarm_proto::v1::CampaignStatus::Finished as i32,
        "{c:?}"
    );
    wall
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Farm throughput over loopback, over an emulated link with no delay and no loss (the
/// emulator's own cost), and over the 20 ms, 1 % loss link: a ZDT1 campaign
/// (population 1,000, `FLAPFARM_BENCH_GENERATIONS` (30) generations) and a wing
/// campaign (`examples/paper.toml`, population 100, `FLAPFARM_BENCH_WING_GENERATIONS`
/// (10) generations), `FLAPFARM_BENCH_REPEATS` (3) runs of each path interleaved;
/// medians and the ratio to loopback as a Markdown table. Target (issue #24): under
/// 20 ms and 1 % loss, at least half of loopback's throughput.
///
/// `cargo test --release -p flapfarm-tests --test partition -- --ignored --nocapture report_throughput`
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "a benchmark: run it by name"]
async fn report_throughput() {
    need_root();
    let repeats = env_or("FLAPFARM_BENCH_REPEATS", 3usize).max(1);
    let gens = env_or("FLAPFARM_BENCH_GENERATIONS", 30u32);
    let wing_gens = env_or("FLAPFARM_BENCH_WING_GENERATIONS", 10u32);
    let clean = Shape {
        one_way_delay: Duration::ZERO,
        loss: 0.0,
        seed: 0,
    };
    let links = [
        Link::emulated(7, clean).expect("clean emulated link"),
        Link::emulated(8, Shape::rtt_20_ms_loss_1_percent(8)).expect("slow emulated link"),
    ];
    for link in &links {
        let rtt = link.round_trip(5).expect("round trip");
        println!("emulated link {}: round trip {rtt:?}", link.ns_ip);
    }
    let runs = [
        (
            format!("ZDT1, population 1,000, {gens} generations"),
            campaigns::zdt1("bench-link-zdt1", 1, 1000, gens),
            expected_evaluations(1000, gens),
        ),
        (
            format!("wing (examples/paper.toml), population 100, {wing_gens} generations"),
            campaigns::paper_shrunk("bench-link-wing", 100, wing_gens).expect("wing config"),
            expected_evaluations(100, wing_gens),
        ),
    ];
    let paths = [
        ("loopback (127.0.0.1)", Path::Loopback),
        ("emulated link, 0 ms, 0 % loss", Path::Emulated(0, &[])),
        ("emulated link, 20 ms RTT, 1 % loss", Path::Emulated(1, &[])),
        // Leases sized for a round trip of 20 ms rather than a LAN's (default 10 ms of
        // work per thread): is the gap latency the workers sit out between leases?
        (
            "the same, workers `--lease-target-ms 50`",
            Path::Emulated(1, &["--lease-target-ms", "50"]),
        ),
    ];
    for (what, config, evals) in &runs {
        let mut walls = vec![Vec::new(); paths.len()];
        for r in 0..repeats {
            for (p, (name, path)) in paths.iter().enumerate() {
                let wall = timed_campaign(*path, &links, config).await;
                eprintln!("{what}, run {r}, {name}: {wall:.3} s");
                walls[p].push(wall);
            }
        }
        println!("\n### {what} ({evals} evaluations), 2 workers × capacity 2, {repeats} runs\n");
        println!("| path | median wall s | evaluations/s | throughput ÷ loopback |");
        println!("| --- | ---: | ---: | ---: |");
        let loopback = median(walls[0].clone());
        for ((name, _), w) in paths.iter().zip(walls) {
            let m = median(w);
            println!(
                "| {name} | {m:.3} | {:.0} | {:.2} |",
                *evals as f64 / m,
                loopback / m
            );
        }
    }
    for link in &links {
        println!("{}: {:?}", link.ns_ip, link.emulator_counts());
    }
}
