//! Farm throughput and worker utilisation, through the whole path: a `flapfarm
//! coordinator` process on a SQLite store, 2 `flapfarm worker` processes, gRPC over
//! loopback, campaigns submitted and followed with `CampaignService`.
//!
//! 1. ZDT1, population 1000, `FLAPFARM_BENCH_GENERATIONS` generations (default 30):
//!    evaluations/s through the farm; in the same run the same campaign in-process
//!    (`flapfarm run --in-process --workers 2`: same driver and store, no gRPC, no
//!    worker processes) and the engine alone (`flapfarm optimize`, no store); the
//!    farm's overhead is the ratio of their times. Bar (issue #5): ≥ 20,000
//!    evaluations/s through the farm.
//! 2. A wing campaign (`examples/paper.toml` with population
//!    `FLAPFARM_BENCH_WING_POP` (100) and `FLAPFARM_BENCH_WING_GENERATIONS` (10)) on 2
//!    workers of capacity 1: worker utilisation = Σ simulation wall time / (campaign
//!    wall time, submit to finish, × 2). Bar: > 90 %.
//!
//! `FLAPFARM_BENCH_ONLY=zdt1` or `=wing` runs one section.
//!
//! Each measurement is repeated `FLAPFARM_BENCH_REPEATS` times (default 3); medians
//! are printed as a Markdown table. The binaries must be built first:
//!
//! ```sh
//! cargo build --release --bins -p flapfarm-cli -p worker
//! cargo bench -p flapfarm-tests --bench farm_throughput
//! ```

use std::process::{Command, ExitCode};
use std::time::{Duration, Instant};

use flapfarm_proto::v1::CampaignStatus;
use flapfarm_tests::campaigns::{self, expected_evaluations};
use flapfarm_tests::farm::{Farm, run_in_process};
use flapfarm_tests::process::cpu_seconds;
use flapfarm_tests::rpc::{WatchEnd, wait_until_done, watch_to_end};
use flapfarm_tests::{Error, Result, binary, store};

const TIMEOUT: Duration = Duration::from_secs(900);

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// One farm run of `config`: (wall seconds from submit to finished, evaluations,
/// coordinator CPU seconds, the farm for further questions).
async fn farm_run(
    config: &str,
    workers: usize,
    capacity: Option<u32>,
) -> Result<(f64, i64, f64, Farm)> {
    let farm = Farm::start(workers, capacity, None)?;
    let mut clients = farm.clients().await?;
    let cpu0 = cpu_seconds(farm.coordinator.pid()).unwrap_or(0.0);
    let started = Instant::now();
    let id = clients.submit(config).await?.campaign_id;
    let end = watch_to_end(&mut clients, id, TIMEOUT, |_| true).await?;
    let c = wait_until_done(&mut clients, id, TIMEOUT).await?;
    let wall = started.elapsed().as_secs_f64();
    let cpu = cpu_seconds(farm.coordinator.pid()).unwrap_or(0.0) - cpu0;
    if !matches!(end, WatchEnd::Ended) || c.status != CampaignStatus::Finished as i32 {
        return Err(Error::Process(format!(
            "campaign ended {end:?} / {c:?}\n{}",
            farm.logs()
        )));
    }
    let counts = farm.counts(id)?;
    Ok((wall, counts.evaluations, cpu, farm))
}

fn engine_alone(pop: u32, gens: u32, seed: u64) -> Result<f64> {
    let started = Instant::now();
    let out = Command::new(binary("flapfarm"))
        .args(["optimize", "--problem", "zdt1", "--json"])
        .args([
            "--pop",
            &pop.to_string(),
            "--generations",
            &gens.to_string(),
        ])
        .args(["--seed", &seed.to_string()])
        .output()
        .map_err(|source| Error::Io {
            what: "run flapfarm optimize".into(),
            source,
        })?;
    if !out.status.success() {
        return Err(Error::Process(format!(
            "flapfarm optimize failed: {}",
            String::from_utf8_lossy(&out.stderr)
        )));
    }
    Ok(started.elapsed().as_secs_f64())
}

async fn zdt1_section(repeats: usize) -> Result<()> {
    let (pop, gens, seed) = (1000u32, env_or("FLAPFARM_BENCH_GENERATIONS", 30u32), 1u64);
    let config = campaigns::zdt1("bench-zdt1", seed, pop, gens);
    let evals = expected_evaluations(pop, gens) as f64;
    let (mut farm_s, mut farm_cpu, mut inproc_s, mut engine_s) = (vec![], vec![], vec![], vec![]);
    for r in 0..repeats {
        let (wall, stored, cpu, farm) = farm_run(&config, 2, None).await?;
        if stored as f64 != evals {
            return Err(Error::Process(format!("farm stored {stored} of {evals}")));
        }
        drop(farm);
        let inproc = run_in_process(&config, 2)?;
        let engine = engine_alone(pop, gens, seed)?;
        eprintln!(
            "zdt1 repeat {r}: farm {wall:.3} s ({:.0}/s, coordinator CPU {cpu:.2} s), \
             in-process {:.3} s, engine alone {engine:.3} s",
            evals / wall,
            inproc.seconds
        );
        farm_s.push(wall);
        farm_cpu.push(cpu);
        inproc_s.push(inproc.seconds);
        engine_s.push(engine);
    }
    let (f, i, e) = (median(farm_s), median(inproc_s), median(engine_s));
    println!(
        "\n### ZDT1, population {pop}, {gens} generations ({evals} evaluations), {repeats} runs\n"
    );
    println!("| path | median wall s | evaluations/s | time ÷ in-process |");
    println!("| --- | ---: | ---: | ---: |");
    println!(
        "| farm: coordinator + SQLite + 2 worker processes, gRPC | {f:.3} | {:.0} | {:.2} |",
        evals / f,
        f / i
    );
    println!(
        "| in-process: `flapfarm run --in-process --workers 2` (same store) | {i:.3} | {:.0} | 1.00 |",
        evals / i
    );
    println!(
        "| engine alone: `flapfarm optimize` (no store) | {e:.3} | {:.0} | {:.2} |",
        evals / e,
        e / i
    );
    println!(
        "\nCoordinator CPU per farm run (median): {:.2} s = {:.1} µs per evaluation.",
        median(farm_cpu.clone()),
        median(farm_cpu) / evals * 1e6
    );
    Ok(())
}

async fn wing_section(repeats: usize) -> Result<()> {
    let pop = env_or("FLAPFARM_BENCH_WING_POP", 100u32);
    let gens = env_or("FLAPFARM_BENCH_WING_GENERATIONS", 10u32);
    let config = campaigns::paper_shrunk("bench-wing", pop, gens)?;
    let (mut utils, mut walls, mut sims) = (vec![], vec![], vec![]);
    let (mut utils_in, mut walls_in) = (vec![], vec![]);
    for r in 0..repeats {
        let (wall, stored, _cpu, farm) = farm_run(&config, 2, Some(1)).await?;
        let id = store::only_campaign(&farm.db)?;
        // Busy time: the simulations' own wall time, summed (cache hits excluded: they
        // name no worker).
        let rows = store::query(
            &farm.db,
            &format!(
                "SELECT COALESCE(SUM(wall_time_ms), 0) AS busy_ms, COUNT(*) AS n \
                 FROM evaluations WHERE campaign_id = {id} AND worker_id IS NOT NULL"
            ),
        )?;
        let busy_ms = rows[0]["busy_ms"].as_f64().unwrap_or(0.0);
        let n = rows[0]["n"].as_i64().unwrap_or(0);
        let util = busy_ms / 1e3 / (wall * 2.0);
        eprintln!(
            "wing repeat {r}: {stored} evaluations ({n} simulated), wall {wall:.3} s, \
             busy {:.3} s, utilisation {:.1} %",
            busy_ms / 1e3,
            util * 100.0
        );
        drop(farm);
        // The same campaign in-process on 2 threads: its utilisation, the same way.
        let inproc = run_in_process(&config, 2)?;
        let busy_in = store::query(
            &inproc.db,
            "SELECT COALESCE(SUM(wall_time_ms), 0) AS busy_ms FROM evaluations",
        )?[0]["busy_ms"]
            .as_f64()
            .unwrap_or(0.0);
        let util_in = busy_in / 1e3 / (inproc.seconds * 2.0);
        eprintln!(
            "wing repeat {r}: in-process wall {:.3} s, busy {:.3} s, utilisation {:.1} %",
            inproc.seconds,
            busy_in / 1e3,
            util_in * 100.0
        );
        utils_in.push(util_in);
        walls_in.push(inproc.seconds);
        utils.push(util);
        walls.push(wall);
        sims.push(if n > 0 { busy_ms / n as f64 } else { 0.0 });
    }
    println!(
        "\n### Wing campaign (examples/paper.toml, population {pop}, {gens} generations), 2 workers × capacity 1, {repeats} runs\n"
    );
    println!("| path | median wall s | median simulation ms | utilisation (busy ÷ wall × 2) |");
    println!("| --- | ---: | ---: | ---: |");
    println!(
        "| farm: 2 worker processes × capacity 1 | {:.3} | {:.2} | {:.1} % |",
        median(walls),
        median(sims),
        median(utils) * 100.0
    );
    println!(
        "| in-process, 2 threads (process start included) | {:.3} | | {:.1} % |",
        median(walls_in),
        median(utils_in) * 100.0
    );
    Ok(())
}

fn main() -> ExitCode {
    // `cargo bench` passes `--bench`; a filter argument is not used.
    let path = binary("flapfarm");
    if !path.exists() {
        eprintln!(
            "{} is missing: run `cargo build --release --bins -p flapfarm-cli -p worker` first",
            path.display()
        );
        return ExitCode::FAILURE;
    }
    let repeats = env_or("FLAPFARM_BENCH_REPEATS", 3usize).max(1);
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("cannot start a runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let result: Result<()> = rt.block_on(async {
        let only = std::env::var("FLAPFARM_BENCH_ONLY").unwrap_or_default();
        if only.is_empty() || only == "zdt1" {
            zdt1_section(repeats).await?;
        }
        if only.is_empty() || only == "wing" {
            wing_section(repeats).await?;
        }
        Ok(())
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("farm bench failed: {e}");
            ExitCode::FAILURE
        }
    }
}
