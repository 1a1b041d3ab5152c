//! `flapfarm run CAMPAIGN.toml [--workers N] [--db URL] [--out DIR] [--json]`: the main
//! job on one machine. Starts a coordinator on the store (default: the embedded SQLite
//! file `flapfarm.db`) serving gRPC on a loopback port, and `N` local worker processes
//! (default: one per core) that dial it, exactly as a cluster would; runs (or resumes)
//! the campaign to the end with a progress bar (generation, evaluations/s,
//! hypervolume, best lift), and writes the final front to `DIR/front.csv` (the columns
//! of `flapfarm export --what front`: one per gene, objective and figure, B, S, C_MS,
//! the simulator version) and `DIR/front.json`.
//!
//! Killing the command loses nothing acknowledged: running it again resumes the
//! campaign from the store. `--in-process` evaluates on threads of this process
//! instead, without gRPC (the baseline the farm's overhead is measured against); both
//! give the same front bit for bit.
//!
//! With a `[transfers]` section in the config (farm mode only), once the campaign has
//! finished the workers are stopped and, while the coordinator still serves, the
//! transfers step runs ([`super::transfer::after_campaign`]): k designs of the final
//! front and the hand designs go to a bench-agent (spawned with the emulated rig for
//! `agent = "spawn"`), each job is followed until reported or failed, and
//! `DIR/report.md` is written. The spawned agent's binary is checked before the
//! campaign starts, so a missing `flapfarm-bench-agent` is an error up front.

use std::path::PathBuf;
use std::process::{ExitCode, Stdio};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use super::coordinator::FarmArgs;
use super::transfer::{AfterCampaign, AfterCampaignOutcome};
use analysis::report::ReportOptions;
use coordinator::campaign::runner::{Progress, RunOptions, RunSummary, run_campaign};
use coordinator::farm::server::serve;
use coordinator::farm::{Event, Farm};
use store::Store;

/// Arguments of `flapfarm run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The campaign config (TOML, see docs/campaign.md), e.g. examples/paper.toml.
    pub config: PathBuf,
    /// Local worker processes (or threads with --in-process). Default: one per core.
    #[arg(long)]
    pub workers: Option<usize>,
    /// The store: a SQLite path or sqlite:// URL, or postgres://... .
    #[arg(long, default_value = "flapfarm.db", env = "FLAPFARM_DB")]
    pub db: String,
    /// Where to write the final front. Default: out/<campaign name>.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the summary as one JSON object instead of text; no progress bar.
    #[arg(long)]
    pub json: bool,
    /// Evaluate on threads of this process, without the coordinator and workers.
    #[arg(long)]
    pub in_process: bool,
    /// Leasing and message-size settings of the coordinator.
    #[command(flatten)]
    pub farm: FarmArgs,
}

/// Run `flapfarm run`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let text = std::fs::read_to_string(&args.config)
        .with_context(|| format!("cannot read the campaign config {}", args.config.display()))?;
    let config = eval::CampaignConfig::from_toml(&text)?;
    if let eval::ProblemConfig::External(p) = &config.problem {
        anyhow::bail!(
            "{} is an external problem ({}): its workers are yours, so start `flapfarm \
             coordinator`, your workers (e.g. flapfarm.Worker in Python) and submit it there",
            args.config.display(),
            p.name
        );
    }
    let workers = match args.workers {
        Some(0) => anyhow::bail!("--workers must be at least 1"),
        Some(n) => n,
        None => RunOptions::default().threads,
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(sanitise(&config.name)));
    if config.transferability.is_some() && args.in_process {
        anyhow::bail!(
            "{} is a guided campaign ([transferability]): its rounds go to a bench-agent over \
             gRPC, so it runs on the farm; run it without --in-process",
            args.config.display()
        );
    }
    let guided = match &config.transferability {
        Some(t) if t.spawns_agent() => Some(GuidedAgent {
            binary: super::transfer::spawn::agent_binary()?,
            rig: t.into(),
            dir: out.join("bench-agent"),
            agent_id: format!("flapfarm-run-{}", sanitise(&config.name)),
        }),
        _ => None,
    };
    let transfers = match &config.transfers {
        Some(_) if args.in_process => {
            eprintln!(
                "note: [transfers] is skipped with --in-process (a bench-agent delivers to a \
                 coordinator); run without it, or use `flapfarm transfer submit` afterwards"
            );
            None
        }
        Some(t) => {
            if t.spawns_agent() {
                super::transfer::spawn::agent_binary()?;
            }
            Some(TransferStep {
                config: t,
                config_dir: args
                    .config
                    .parent()
                    .map_or_else(|| PathBuf::from("."), std::path::Path::to_path_buf),
                out: out.clone(),
                agent_id: format!("flapfarm-run-{}", sanitise(&config.name)),
            })
        }
        None => None,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let bar = if args.json {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::new(config.nsga.generations);
        b.set_style(
            ProgressStyle::with_template(
                "{spinner} gen {pos}/{len} [{bar:30}] {elapsed_precise} {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b
    };
    let lift_in_n = matches!(config.problem, eval::ProblemConfig::Wing(_));
    let show = |p: &Progress| {
        bar.set_position(p.generation + 1);
        let best = match p.best_first_objective {
            Some(v) if lift_in_n => format!(" best lift {:.1} mN", v * 1e3),
            Some(v) => format!(" best f1 {v:.4}"),
            None => String::new(),
        };
        bar.set_message(format!(
            "{:.0} eval/s  HV {:.5}{best}",
            p.evaluations_per_s, p.hypervolume
        ));
    };
    let ended = rt.block_on(async {
        // From here on SIGTERM and SIGINT are caught: the run stops its workers, waits
        // for them and exits, instead of dying and leaving them behind.
        let stop = flapfarm_rpc::stop_signals().context("cannot catch SIGTERM and SIGINT")?;
        let store = Store::open(&args.db).await?;
        let result = if args.in_process {
            let opts = RunOptions {
                threads: workers,
                ..RunOptions::default()
            };
            tokio::select! {
                r = run_campaign(&store, &text, &opts, show) => r.map(|s| FarmEnd::Campaign(Box::new((s, None, None)))),
                signal = stop => Ok(FarmEnd::Stopped(signal)),
            }
        } else {
            run_farm(
                &store,
                &args,
                &text,
                FarmStart {
                    workers,
                    transfers: transfers.as_ref(),
                    guided: guided.as_ref(),
                    guided_report: (config.transferability.is_some() && config.transfers.is_none())
                        .then_some(out.as_path()),
                    stop,
                },
                &bar,
                show,
            )
            .await
        };
        store.close().await;
        anyhow::Ok(result?)
    });
    bar.finish_and_clear();
    let (summary, transferred, guided_report) = match ended? {
        FarmEnd::Campaign(done) => *done,
        FarmEnd::Stopped(signal) => {
            eprintln!(
                "flapfarm run: stopped by {}{}; what was stored is kept, and the same command \
                 resumes the campaign",
                signal.name(),
                if args.in_process {
                    ""
                } else {
                    ", after its workers exited"
                }
            );
            return Ok(ExitCode::from(128 + signal.number()));
        }
    };
    let front_csv = rt.block_on(async {
        let store = Store::open_read_only(&args.db).await?;
        let table = crate::export::front_table(&store, summary.campaign).await;
        store.close().await;
        table
    })?;
    write_front(&out, &summary, &front_csv)?;
    let transferred = transferred
        .transpose()
        .context("the transfers step failed (the campaign itself is stored; run again to retry)")?;
    let guided_report = guided_report
        .transpose()
        .context("the guided campaign's report could not be written (the campaign is stored)")?;
    if args.json {
        println!(
            "{}",
            json!({
                "campaign_id": summary.campaign.0,
                "resumed": summary.resumed,
                "evaluations": summary.evaluations,
                "evaluations_computed": summary.evaluations_computed,
                "hypervolume": summary.hypervolume,
                "front_size": summary.front.len(),
                "front_csv": out.join("front.csv"),
                "db": args.db,
                "transfers": transferred,
            })
        );
    } else {
        println!(
            "campaign {} {}: {} evaluations ({} computed now), front of {} designs, hypervolume {:.6}",
            summary.campaign,
            match (summary.resumed, summary.evaluations_computed) {
                (true, 0) => "was already complete in this store (nothing recomputed)",
                (true, _) => "resumed and finished",
                _ => "finished",
            },
            summary.evaluations,
            summary.evaluations_computed,
            summary.front.len(),
            summary.hypervolume
        );
        println!("front written to {}", out.join("front.csv").display());
        if let Some(t) = &transferred {
            print_transfers(t, &out);
        }
        if let Some(path) = &guided_report {
            println!("guided rounds and report written to {}", path.display());
        }
        println!(
            "query it: flapfarm query --db {} \"SELECT * FROM latest_front WHERE campaign_id = {}\"",
            args.db, summary.campaign
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// How `flapfarm run`'s campaign ended.
enum FarmEnd {
    /// It finished; with the transfers step's outcome when there was one (its error
    /// beside the campaign's summary: the campaign is stored either way).
    /// (Boxed: a summary is hundreds of bytes, a signal one.)
    Campaign(
        Box<(
            RunSummary,
            Option<anyhow::Result<AfterCampaignOutcome>>,
            GuidedReport,
        )>,
    ),
    /// A signal stopped the run before the end; every worker has exited.
    Stopped(flapfarm_rpc::StopSignal),
}

/// A guided campaign's report, written by `flapfarm run` when no `[transfers]` step
/// writes one: its path, or why it could not be written.
type GuidedReport = Option<anyhow::Result<PathBuf>>;

/// What the farm run starts and what stops it.
struct FarmStart<'a, S> {
    /// Worker processes to start.
    workers: usize,
    /// The transfers step, after the campaign.
    transfers: Option<&'a TransferStep<'a>>,
    /// The bench-agent a guided campaign's rounds use, spawned before it starts.
    guided: Option<&'a GuidedAgent>,
    /// Where a guided campaign's report goes (without a `[transfers]` step).
    guided_report: Option<&'a std::path::Path>,
    /// Resolves on SIGTERM or SIGINT.
    stop: S,
}

/// The emulated bench-agent `[transferability] agent = "spawn"` asks for.
struct GuidedAgent {
    binary: super::transfer::spawn::AgentCommand,
    rig: super::transfer::spawn::RigSpawn,
    dir: PathBuf,
    agent_id: String,
}

/// The `[transfers]` step of a farm run.
struct TransferStep<'a> {
    config: &'a eval::config::TransfersConfig,
    config_dir: PathBuf,
    out: PathBuf,
    agent_id: String,
}

fn print_transfers(t: &AfterCampaignOutcome, out: &std::path::Path) {
    let reported = t.jobs.iter().filter(|j| j.transfer_id.is_some()).count();
    println!(
        "transfers: {} jobs on the bench-agent at {}, {reported} reported",
        t.jobs.len(),
        t.agent
    );
    for j in t.not_reported() {
        println!(
            "  {} ({}) ended {}{}",
            j.label,
            j.client_key,
            j.state,
            if j.reason.is_empty() {
                String::new()
            } else {
                format!(": {}", j.reason)
            }
        );
    }
    println!(
        "report written to {}",
        out.join(&t.report.markdown).display()
    );
}

/// The farm on loopback: a coordinator in this process, `start.workers` worker
/// processes; then, with `start.transfers`, the transfers step while the coordinator
/// still serves. On `start.stop` (SIGTERM or SIGINT) the workers are sent SIGTERM, as
/// at the campaign's end, and waited for.
async fn run_farm(
    store: &Store,
    args: &Args,
    text: &str,
    start: FarmStart<'_, impl Future<Output = flapfarm_rpc::StopSignal>>,
    bar: &ProgressBar,
    show: impl Fn(&Progress),
) -> ::coordinator::Result<FarmEnd> {
    let FarmStart {
        workers,
        transfers,
        guided,
        guided_report,
        stop,
    } = start;
    let config = args
        .farm
        .farm_config(false, coordinator::farm::VerifyConfig::default());
    let farm = Farm::start(store.clone(), config).await?;
    let query_store = Store::open_read_only(&args.db).await?;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .map_err(|e| ::coordinator::Error::Internal {
            reason: format!("cannot listen on a loopback port: {e}"),
        })?;
    let addr = listener
        .local_addr()
        .map_err(|e| ::coordinator::Error::Internal {
            reason: format!("cannot read the bound address: {e}"),
        })?;
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(serve(
        farm.clone(),
        query_store,
        listener,
        args.farm.server_config(),
        async move {
            let _ = stop_rx.await;
        },
    ));
    let url = format!("http://{addr}");
    // The guided rounds' agent delivers to this coordinator, so it starts once it serves;
    // its state persists in the output directory, so a rerun after a crash finds the
    // jobs it already has (by their client keys) instead of building twice.
    let guided_agent = match guided {
        Some(g) => {
            let a = super::transfer::spawn::spawn(&g.binary, &g.dir, &g.agent_id, &url, &g.rig)
                .await
                .map_err(|e| ::coordinator::Error::Precondition {
                    reason: format!("cannot start the guided campaign's bench-agent: {e:#}"),
                })?;
            farm.set_spawned_agent(a.url.clone());
            Some(a)
        }
        None => None,
    };
    let handle = farm.submit_or_resume(text).await?;
    let subscription = farm.subscribe(handle.id);

    let exe = std::env::current_exe().map_err(|e| ::coordinator::Error::Internal {
        reason: format!("cannot find the flapfarm executable to start workers: {e}"),
    })?;
    let mut children = Vec::with_capacity(workers);
    for i in 0..workers {
        let child = tokio::process::Command::new(&exe)
            .args(["worker", "--coordinator", &url, "--capacity", "1"])
            .args(["--exit-with-parent", &std::process::id().to_string()])
            .args(["--name", &format!("local-{}-{i}", std::process::id())])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .kill_on_drop(true)
            .spawn()
            .map_err(|e| ::coordinator::Error::Internal {
                reason: format!("cannot start worker process {}: {e}", exe.display()),
            })?;
        children.push(child);
    }
    let progress = async {
        if let Some((latest, mut events)) = subscription {
            if let Some(p) = latest {
                show(&p);
            }
            while let Ok(ev) = events.recv().await {
                match ev {
                    Event::Progress(p) => show(&p),
                    Event::Finished(..) => break,
                }
            }
        }
        std::future::pending::<()>().await;
    };
    let watch_workers = async {
        // The campaign cannot finish if every worker died: say so instead of hanging.
        let mut exits = Vec::new();
        for c in &mut children {
            exits.push(c.wait().await);
        }
        exits
    };
    let mut stopped = None;
    let result = tokio::select! {
        r = handle.wait() => r,
        signal = stop => {
            stopped = Some(signal);
            Err(::coordinator::Error::Internal { reason: format!("stopped by {}", signal.name()) })
        }
        _ = progress => unreachable!("the progress loop never returns"),
        exits = watch_workers => {
            let codes: Vec<String> = exits
                .into_iter()
                .map(|e| e.map_or_else(|e| e.to_string(), |s| s.to_string()))
                .collect();
            Err(::coordinator::Error::Internal {
                reason: format!(
                    "every worker process exited before the campaign finished ({}); see their messages above",
                    codes.join(", ")
                ),
            })
        }
    };
    bar.set_message("stopping workers");
    farm.shutdown();
    stop_workers(&mut children).await;
    if let Some(a) = guided_agent {
        a.stop().await;
    }
    if let Some(signal) = stopped {
        let _ = stop_tx.send(());
        let _ = server.await;
        return Ok(FarmEnd::Stopped(signal));
    }
    let transferred = match (&result, transfers) {
        (Ok(summary), Some(t)) => {
            bar.set_message("transfers: selecting, submitting, measuring");
            Some(
                super::transfer::after_campaign(
                    store,
                    &AfterCampaign {
                        campaign: summary.campaign,
                        config: t.config,
                        config_dir: &t.config_dir,
                        coordinator_url: &url,
                        out: &t.out,
                        agent_id: &t.agent_id,
                    },
                )
                .await,
            )
        }
        _ => None,
    };
    let report = match (&result, guided_report) {
        (Ok(summary), Some(dir)) => Some(
            super::report::make(store, summary.campaign, dir, &ReportOptions::default())
                .await
                .map(|(_, files)| dir.join(files.markdown)),
        ),
        _ => None,
    };
    let _ = stop_tx.send(());
    let _ = server.await;
    result.map(|s| FarmEnd::Campaign(Box::new((s, transferred, report))))
}

/// SIGTERM to every worker (each finishes what it runs, reports and drains), then wait
/// for them all; one still running after 5 s is killed.
async fn stop_workers(children: &mut [tokio::process::Child]) {
    for c in children.iter() {
        if let Some(pid) = c
            .id()
            .and_then(|p| i32::try_from(p).ok())
            .and_then(rustix::process::Pid::from_raw)
        {
            let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
        }
    }
    for c in children.iter_mut() {
        if tokio::time::timeout(std::time::Duration::from_secs(5), c.wait())
            .await
            .is_err()
        {
            let _ = c.kill().await;
        }
    }
}

fn sanitise(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// `front.csv` (the columns of `flapfarm export --what front`, from the store) and
/// `front.json` (the run's summary).
fn write_front(
    out: &std::path::Path,
    s: &RunSummary,
    front_csv: &crate::export::Table,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut csv = Vec::new();
    front_csv.write_csv(&mut csv)?;
    let mut rows = Vec::new();
    for e in &s.front {
        rows.push(json!({
            "generation": e.member.generation,
            "index": e.member.index,
            "objectives": e.individual.objectives,
            "genes": e.individual.genes,
        }));
    }
    let csv_path = out.join("front.csv");
    std::fs::write(&csv_path, csv)
        .with_context(|| format!("cannot write {}", csv_path.display()))?;
    let json_path = out.join("front.json");
    let doc = json!({ "campaign_id": s.campaign.0, "objectives": s.objective_names, "hypervolume": s.hypervolume, "front": rows });
    std::fs::write(&json_path, serde_json::to_string_pretty(&doc)?)
        .with_context(|| format!("cannot write {}", json_path.display()))?;
    Ok(())
}
