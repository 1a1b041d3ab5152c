//! `flapfarm transfer`: pick designs of a campaign's final front for the rig.
//!
//! * `flapfarm transfer select --campaign ID [-k 13] [--hand WING.json ...] [--db URL]
//!   [--json]` prints the picks (label, generation, index, B, S, C_MS, L_S): k designs
//!   spread over C_MS and predicted lift (see [`analysis::select`]), plus any
//!   hand designs, simulated with the campaign's own engine and options.
//!
//! * `flapfarm transfer submit --campaign ID [-k 13] [--hand WING.json ...] --agent
//!   http://HOST:PORT [--cycles N] [--wait] [--json]` submits the same picks as bench
//!   jobs (`BenchService.SubmitJob`) to a bench-agent: evolved picks by campaign
//!   reference (the agent reads wing and L_S from the coordinator), hand designs as
//!   explicit wings with their L_S. Every job carries a `client_key` derived from
//!   (campaign, generation, index) — or (campaign, label, wing) for a hand design — so
//!   submitting again returns the jobs already created instead of adding new ones.
//!   The stroke is the campaign's simulated stroke, so L_R and L_S are comparable.
//!   `--wait` follows every job (`WatchJob`) until it is terminal.
//!
//! The store is opened read-only.
//!
//! [`after_campaign`] is the same pipeline as the transfers step of `flapfarm run`
//! (`[transfers]` in the campaign config): select, submit (to an agent [`spawn`]ed with
//! the emulated rig, or a running one), follow every job, write the report.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use flapfarm_proto::v1;
use flapfarm_proto::v1::bench_service_client::BenchServiceClient;
use flapfarm_rpc::security::{ClientSecurityArgs, TokenInterceptor};
use serde::Serialize;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

use analysis::campaign::grams_of_newtons;
use analysis::campaign::{self, CampaignSelection, HandDesign, StoredCampaign};
use analysis::report::{HandTransfers, ReportFiles, ReportOptions};
use eval::config::TransfersConfig;
use store::{CampaignId, LatestFrontRow, Store};

pub mod spawn;

/// The `transfer` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Print the designs of a campaign's final front picked for transfer.
    Select(SelectArgs),
    /// Submit the picks as bench jobs to a bench-agent (idempotent).
    Submit(SubmitArgs),
}

/// Which designs: shared by `select` and `submit`.
#[derive(Debug, clap::Args)]
pub struct Which {
    /// The campaign's id (`campaigns.campaign_id`).
    #[arg(long)]
    pub campaign: i64,
    /// How many evolved designs to pick (the paper transferred 13).
    #[arg(short = 'k', long = "k", default_value_t = 13)]
    pub k: usize,
    /// A hand-made design (wing JSON, e.g. examples/wings/min.json) to add; repeatable.
    #[arg(long = "hand", value_name = "WING.json")]
    pub hand: Vec<PathBuf>,
    /// The store: `sqlite://path`, a plain path, or `postgres://...`.
    #[arg(long, env = "FLAPFARM_DB", default_value = store::DEFAULT_URL)]
    pub db: String,
}

/// Arguments of `flapfarm transfer select`.
#[derive(Debug, clap::Args)]
pub struct SelectArgs {
    /// Which designs.
    #[command(flatten)]
    pub which: Which,
    /// Print the selection as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `flapfarm transfer submit`.
#[derive(Debug, clap::Args)]
pub struct SubmitArgs {
    /// Which designs.
    #[command(flatten)]
    pub which: Which,
    /// The bench-agent's gRPC address, e.g. http://127.0.0.1:50061 (https:// needs
    /// --tls-ca).
    #[arg(long)]
    pub agent: String,
    /// TLS and bearer-token settings for the agent (the token needs the `submitter`
    /// role: --token-file or $FLAPFARM_TOKEN).
    #[command(flatten)]
    pub security: ClientSecurityArgs,
    /// Cycles the rig measures per job; default: the campaign's simulated cycles.
    #[arg(long)]
    pub cycles: Option<u32>,
    /// Follow every job until it is terminal (reported, failed, cancelled,
    /// interrupted) and print the outcome.
    #[arg(long)]
    pub wait: bool,
    /// Give up waiting after this many seconds.
    #[arg(long, default_value_t = 3600.0)]
    pub timeout_s: f64,
    /// Print the submitted jobs as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// A selection with the front it came from and the hand designs.
#[derive(Debug, Clone, Serialize)]
pub struct Picked {
    /// The evolved picks.
    #[serde(flatten)]
    pub selection: CampaignSelection,
    /// The hand designs.
    pub hand: Vec<HandDesign>,
    /// The front rows (each pick's wing is there).
    #[serde(skip)]
    pub front: Vec<LatestFrontRow>,
}

impl Picked {
    /// The front row of a pick.
    pub fn row_of(&self, generation: u32, index: u32) -> Option<&LatestFrontRow> {
        self.front
            .iter()
            .find(|r| r.member_generation == generation && r.member_idx == index)
    }
}

/// Pick `k` designs of campaign `id` in `store` and load the hand designs (wing JSON
/// paths), simulated with the campaign's engine and options.
pub async fn pick(
    store: &Store,
    id: CampaignId,
    k: usize,
    hand_paths: &[PathBuf],
) -> anyhow::Result<Picked> {
    let sc = StoredCampaign::load(store, id).await?;
    let problem = sc.wing()?.clone();
    let (selection, front) = campaign::selection(store, id, k).await?;
    let mut hand = Vec::new();
    for p in hand_paths {
        hand.push(campaign::hand_design(p, &problem)?);
    }
    Ok(Picked {
        selection,
        hand,
        front,
    })
}

/// The picks as an aligned text table.
pub fn render(p: &Picked) -> String {
    let mut s = String::new();
    let x = &p.selection.selection;
    let _ = writeln!(
        s,
        "campaign {}: {} of {} front designs (generation {}){}",
        p.selection.campaign_id,
        x.picks.len(),
        x.front_size,
        p.selection.front_generation.unwrap_or(0),
        x.min_pairwise_distance.map_or(String::new(), |d| format!(
            ", smallest normalised distance between picks {d:.3}"
        ))
    );
    if let Some(n) = &x.note {
        let _ = writeln!(s, "note: {n}");
    }
    if p.selection.skipped_members > 0 {
        let _ = writeln!(
            s,
            "note: {} front members without a lift or C_MS were left out",
            p.selection.skipped_members
        );
    }
    let _ = writeln!(
        s,
        "{:<8} {:>10} {:>6} {:>3} {:>7} {:>6} {:>9} {:>10}",
        "label", "generation", "index", "B", "S_mm", "C_MS", "L_S_g", "L_S_n"
    );
    let dash = |o: Option<String>| o.unwrap_or_else(|| "-".to_string());
    for pk in &x.picks {
        let d = &pk.design;
        let _ = writeln!(
            s,
            "{:<8} {:>10} {:>6} {:>3} {:>7} {:>6.3} {:>9.3} {:>10.5}",
            pk.label,
            d.generation,
            d.index,
            dash(d.blades.map(|b| b.to_string())),
            dash(d.span_m.map(|v| format!("{:.1}", v * 1000.0))),
            d.c_ms,
            grams_of_newtons(d.lift_n),
            d.lift_n
        );
    }
    for h in &p.hand {
        let _ = writeln!(
            s,
            "{:<8} {:>10} {:>6} {:>3} {:>7.1} {:>6.3} {:>9.3} {:>10.5}",
            h.label,
            "hand",
            "-",
            h.blades,
            h.span_m * 1000.0,
            h.c_ms,
            grams_of_newtons(h.lift_n),
            h.lift_n
        );
    }
    s
}

/// One submitted bench job.
#[derive(Debug, Clone, Serialize)]
pub struct Submitted {
    /// The design's label.
    pub label: String,
    /// (generation, index) of an evolved design; `None` for a hand design.
    pub source: Option<(u32, u32)>,
    /// The idempotency key it was submitted with.
    pub client_key: String,
    /// The agent's job id (0 for a design the agent refused at submit).
    pub job_id: i64,
    /// The job's state (as the agent answered, or after `--wait`).
    pub state: String,
    /// Why it failed, was cancelled or interrupted.
    pub reason: String,
    /// The coordinator's transfer id, once reported.
    pub transfer_id: Option<i64>,
}

pub use flapfarm_proto::bench::{client_key, hand_client_key};

fn state_name(state: i32) -> String {
    v1::JobState::try_from(state)
        .map(|s| {
            s.as_str_name()
                .trim_start_matches("JOB_STATE_")
                .to_ascii_lowercase()
        })
        .unwrap_or_else(|_| format!("state-{state}"))
}

fn is_terminal(state: i32) -> bool {
    matches!(
        v1::JobState::try_from(state),
        Ok(v1::JobState::Reported
            | v1::JobState::Failed
            | v1::JobState::Cancelled
            | v1::JobState::Interrupted)
    )
}

fn submitted_of(label: &str, source: Option<(u32, u32)>, key: &str, j: &v1::BenchJob) -> Submitted {
    Submitted {
        label: label.to_string(),
        source,
        client_key: key.to_string(),
        job_id: j.job_id,
        state: state_name(j.state),
        reason: j.reason.clone(),
        transfer_id: (j.transfer_id > 0).then_some(j.transfer_id),
    }
}

/// A client of a bench-agent: TLS for `https://`, the bearer token on every call.
pub type AgentClient = BenchServiceClient<InterceptedService<Channel, TokenInterceptor>>;

/// Connect to the bench-agent at `agent` (`http://HOST:PORT`, or `https://` with
/// `security.tls_ca`), sending the token `security` names (else `$FLAPFARM_TOKEN`).
pub async fn connect(agent: &str, security: &ClientSecurityArgs) -> anyhow::Result<AgentClient> {
    let (channel, token) = crate::client::dial(agent, security, "bench-agent").await?;
    Ok(BenchServiceClient::with_interceptor(channel, token))
}

/// Submit `picked` (of campaign `campaign`) to the agent, every job measured as `plan`
/// says ([`flapfarm_proto::bench::measure_plan`]). Returns the jobs in submission order
/// (evolved picks in label order, then hand designs). A design the agent refuses (its
/// limits or predicted loads, or an invalid wing) is returned as `refused` with the
/// agent's sentence, and the others go on; any other error ends the submission.
pub async fn submit(
    client: &mut AgentClient,
    campaign: i64,
    picked: &Picked,
    plan: (v1::StrokeSpec, u32),
) -> anyhow::Result<Vec<Submitted>> {
    let mut out = Vec::new();
    for p in &picked.selection.selection.picks {
        let (g, i) = (p.design.generation, p.design.index);
        let req = flapfarm_proto::bench::campaign_job(campaign, g, i, &p.label, plan);
        out.push(submit_one(client, req, Some((g, i))).await?);
    }
    for h in &picked.hand {
        let wing_json = serde_json::to_string(&h.wing)?;
        let key = hand_client_key(campaign, &h.label, &wing_json);
        let req = v1::SubmitJobRequest {
            design: Some(v1::submit_job_request::Design::WingJson(wing_json)),
            sim_lift_n: Some(h.lift_n),
            label: h.label.clone(),
            stroke: Some(plan.0),
            cycles: plan.1,
            client_key: key,
        };
        out.push(submit_one(client, req, None).await?);
    }
    Ok(out)
}

/// The state of a design the agent refused at submit (no job was created).
pub const REFUSED: &str = "refused";

/// Submit one job; a refusal of this design (FAILED_PRECONDITION, INVALID_ARGUMENT) is
/// a `refused` entry with job id 0.
async fn submit_one(
    client: &mut AgentClient,
    req: v1::SubmitJobRequest,
    source: Option<(u32, u32)>,
) -> anyhow::Result<Submitted> {
    let (label, key) = (req.label.clone(), req.client_key.clone());
    let what = source.map_or_else(
        || format!("hand design {label}"),
        |(g, i)| format!("{label} ({g}/{i})"),
    );
    match client.submit_job(req).await {
        Ok(job) => Ok(submitted_of(&label, source, &key, job.get_ref())),
        Err(s)
            if matches!(
                s.code(),
                tonic::Code::FailedPrecondition | tonic::Code::InvalidArgument
            ) =>
        {
            Ok(Submitted {
                label,
                source,
                client_key: key,
                job_id: 0,
                state: REFUSED.to_string(),
                reason: s.message().to_string(),
                transfer_id: None,
            })
        }
        Err(s) => anyhow::bail!("the bench-agent did not take {what}: {}", s.message()),
    }
}

/// Follow every job of `jobs` (`WatchJob`) until it is terminal, updating its state,
/// reason and transfer id; errors after `timeout`.
pub async fn wait(
    client: &mut AgentClient,
    jobs: &mut [Submitted],
    timeout: std::time::Duration,
) -> anyhow::Result<()> {
    let deadline = tokio::time::Instant::now() + timeout;
    for j in jobs.iter_mut().filter(|j| j.state != REFUSED) {
        let follow = async {
            let mut stream = client
                .watch_job(v1::WatchJobRequest { job_id: j.job_id })
                .await
                .map_err(|s| anyhow::anyhow!("cannot watch job {}: {}", j.job_id, s.message()))?
                .into_inner();
            let mut last = None;
            while let Some(b) = stream
                .message()
                .await
                .map_err(|s| anyhow::anyhow!("watching job {}: {}", j.job_id, s.message()))?
            {
                let done = is_terminal(b.state);
                last = Some(b);
                if done {
                    break;
                }
            }
            anyhow::Ok(last)
        };
        let last = tokio::time::timeout_at(deadline, follow)
            .await
            .map_err(|_| {
                anyhow::anyhow!(
                    "gave up after {:.0} s waiting for job {} ({})",
                    timeout.as_secs_f64(),
                    j.job_id,
                    j.label
                )
            })??;
        if let Some(b) = last {
            let (label, source, key) = (j.label.clone(), j.source, j.client_key.clone());
            *j = submitted_of(&label, source, &key, &b);
        }
    }
    Ok(())
}

/// Render submitted jobs as text.
pub fn render_submitted(jobs: &[Submitted]) -> String {
    let mut s = format!(
        "{:<8} {:>10} {:>7} {:<12} {:>9}  {}\n",
        "label", "design", "job", "state", "transfer", "reason"
    );
    for j in jobs {
        let _ = writeln!(
            s,
            "{:<8} {:>10} {:>7} {:<12} {:>9}  {}",
            j.label,
            j.source
                .map_or("hand".to_string(), |(g, i)| format!("{g}/{i}")),
            j.job_id,
            j.state,
            j.transfer_id.map_or("-".to_string(), |t| t.to_string()),
            j.reason
        );
    }
    s
}

/// Where [`after_campaign`] works.
#[derive(Debug, Clone)]
pub struct AfterCampaign<'a> {
    /// The campaign that has just finished.
    pub campaign: CampaignId,
    /// Its `[transfers]` section.
    pub config: &'a TransfersConfig,
    /// The directory the campaign config was read from (`hand` paths are relative to it).
    pub config_dir: &'a Path,
    /// The run's coordinator, `http://127.0.0.1:PORT` (a spawned agent delivers there).
    pub coordinator_url: &'a str,
    /// The run's output directory: the report goes here, a spawned agent's state under
    /// `bench-agent/`.
    pub out: &'a Path,
    /// The id a spawned agent gets (stable across runs: the coordinator keys delivered
    /// transfers by (agent id, job id)).
    pub agent_id: &'a str,
}

/// What [`after_campaign`] did.
#[derive(Debug, Clone, Serialize)]
pub struct AfterCampaignOutcome {
    /// The agent's URL.
    pub agent: String,
    /// Every submitted job, after following it.
    pub jobs: Vec<Submitted>,
    /// The report's files, relative to the output directory.
    pub report: ReportFiles,
}

impl AfterCampaignOutcome {
    /// Jobs that did not end reported.
    pub fn not_reported(&self) -> impl Iterator<Item = &Submitted> {
        self.jobs.iter().filter(|j| j.transfer_id.is_none())
    }
}

/// The transfers step of `flapfarm run`: pick `k` designs of the finished campaign's
/// front plus the hand designs, submit them (idempotently) to the bench-agent —
/// spawned with the emulated rig for `agent = "spawn"` — follow every job until it is
/// terminal (at most `timeout_s`), and write the report into `out`. The report is
/// written even when waiting fails (timeout, lost agent), then the error is returned.
pub async fn after_campaign(
    store: &Store,
    a: &AfterCampaign<'_>,
) -> anyhow::Result<AfterCampaignOutcome> {
    let cfg = a.config;
    let hand_paths: Vec<PathBuf> = cfg.hand.iter().map(|h| a.config_dir.join(h)).collect();
    let picked = pick(store, a.campaign, cfg.k, &hand_paths).await?;
    let sc = StoredCampaign::load(store, a.campaign).await?;
    let plan = flapfarm_proto::bench::measure_plan(&sc.wing()?.sim, cfg.cycles)?;
    let spawned = if cfg.spawns_agent() {
        let binary = spawn::agent_binary()?;
        Some(
            spawn::spawn(
                &binary,
                &a.out.join("bench-agent"),
                a.agent_id,
                a.coordinator_url,
                &cfg.into(),
            )
            .await?,
        )
    } else {
        None
    };
    let url = spawned
        .as_ref()
        .map_or(cfg.agent.clone(), |s| s.url.clone());
    let followed = async {
        // A spawned agent is loopback and open; a configured one gets $FLAPFARM_TOKEN.
        let mut client = connect(&url, &ClientSecurityArgs::default()).await?;
        let mut jobs = submit(&mut client, a.campaign.0, &picked, plan).await?;
        let waited = wait(
            &mut client,
            &mut jobs,
            std::time::Duration::from_secs_f64(cfg.timeout_s),
        )
        .await;
        anyhow::Ok((jobs, waited))
    }
    .await;
    if let Some(s) = spawned {
        s.stop().await;
    }
    let (jobs, waited) = followed?;
    let hand_ids: Vec<i64> = jobs
        .iter()
        .filter(|j| j.source.is_none())
        .filter_map(|j| j.transfer_id)
        .collect();
    let opts = ReportOptions {
        k: cfg.k,
        hand: if hand_ids.is_empty() {
            HandTransfers::None
        } else {
            HandTransfers::Ids(hand_ids)
        },
        ..ReportOptions::default()
    };
    let (_, report) = super::report::make(store, a.campaign, a.out, &opts).await?;
    waited?;
    Ok(AfterCampaignOutcome {
        agent: url,
        jobs,
        report,
    })
}

/// Run `flapfarm transfer ...`.
pub fn run(cmd: Command) -> anyhow::Result<ExitCode> {
    match cmd {
        Command::Select(a) => select(a),
        Command::Submit(a) => submit_cmd(a),
    }
}

fn submit_cmd(args: SubmitArgs) -> anyhow::Result<ExitCode> {
    if args.which.k == 0 {
        anyhow::bail!("-k must be at least 1");
    }
    if args.cycles == Some(0) {
        anyhow::bail!("--cycles must be at least 1");
    }
    if !(args.timeout_s.is_finite() && args.timeout_s > 0.0) {
        anyhow::bail!("--timeout-s must be a positive number of seconds");
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let jobs = rt.block_on(async {
        let store = Store::open_read_only(&args.which.db).await?;
        let picked = pick(
            &store,
            CampaignId(args.which.campaign),
            args.which.k,
            &args.which.hand,
        )
        .await;
        let sc = StoredCampaign::load(&store, CampaignId(args.which.campaign)).await;
        store.close().await;
        let (picked, sc) = (picked?, sc?);
        let plan = flapfarm_proto::bench::measure_plan(&sc.wing()?.sim, args.cycles)?;
        let mut client = connect(&args.agent, &args.security).await?;
        let mut jobs = submit(&mut client, args.which.campaign, &picked, plan).await?;
        if args.wait {
            wait(
                &mut client,
                &mut jobs,
                std::time::Duration::from_secs_f64(args.timeout_s),
            )
            .await?;
        }
        anyhow::Ok(jobs)
    })?;
    let mut out = std::io::stdout().lock();
    if args.json {
        writeln!(
            out,
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "campaign_id": args.which.campaign,
                "agent": args.agent,
                "jobs": jobs,
            }))?
        )?;
    } else {
        write!(out, "{}", render_submitted(&jobs))?;
    }
    out.flush()?;
    if args.wait {
        return Ok(waited_exit_code(&jobs));
    }
    Ok(ExitCode::SUCCESS)
}

/// After `--wait`: success only when every job ended reported; otherwise one sentence
/// on stderr naming the jobs that did not, and exit code 1, so a script sees a failed
/// measurement.
fn waited_exit_code(jobs: &[Submitted]) -> ExitCode {
    let unreported: Vec<String> = jobs
        .iter()
        .filter(|j| j.state != "reported")
        .map(|j| {
            if j.state == REFUSED {
                format!("{} was refused at submit: {}", j.label, j.reason)
            } else if j.reason.is_empty() {
                format!("job {} ({}) ended {}", j.job_id, j.label, j.state)
            } else {
                format!(
                    "job {} ({}) ended {}: {}",
                    j.job_id, j.label, j.state, j.reason
                )
            }
        })
        .collect();
    if unreported.is_empty() {
        return ExitCode::SUCCESS;
    }
    eprintln!(
        "flapfarm: {} of {} jobs did not end reported: {}",
        unreported.len(),
        jobs.len(),
        unreported.join("; ")
    );
    ExitCode::from(1)
}

fn select(args: SelectArgs) -> anyhow::Result<ExitCode> {
    if args.which.k == 0 {
        anyhow::bail!("-k must be at least 1");
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let picked = rt.block_on(async {
        let store = Store::open_read_only(&args.which.db).await?;
        let r = pick(
            &store,
            CampaignId(args.which.campaign),
            args.which.k,
            &args.which.hand,
        )
        .await;
        store.close().await;
        r
    })?;
    let mut out = std::io::stdout().lock();
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&picked)?)?;
    } else {
        write!(out, "{}", render(&picked))?;
    }
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}
