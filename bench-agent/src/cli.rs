//! The `flapfarm-bench-agent` command line: `serve` runs the agent; every other
//! subcommand is the operator's client of a running agent over gRPC (`--agent URL`, or
//! `FLAPFARM_AGENT`, default `http://127.0.0.1:7070`).
//!
//! The operator subcommands take the same TLS and token options as every flapfarm
//! client (`--tls-ca FILE` for an `https://` agent, `--token-file FILE` or
//! `$FLAPFARM_TOKEN`; never a token on the command line). `serve` reads its
//! `[security]`, `[coordinator_client]` and `metrics_listen` from the config file.
//!
//! Exit codes: 0 done, 1 the agent or the request failed (one sentence on stderr),
//! 2 bad command line (clap's usage message).

use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, Parser, Subcommand};
use flapfarm_proto::v1;
use flapfarm_proto::v1::bench_service_client::BenchServiceClient;
use flapfarm_rpc::security::{
    BENCH_AGENT_ACCESS, ClientSecurity, ClientSecurityArgs, ServerSecurity, TokenInterceptor,
};
use flapfarm_rpc::telemetry;
use tokio::net::TcpListener;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

use crate::agent::Agent;
use crate::config::AgentConfig;
use crate::error::Error;
use crate::jobs::JobState;
use wing::metrics::grams_of_newtons;

/// flapfarm bench-agent: transfer jobs on the force rig's host.
#[derive(Debug, Parser)]
#[command(name = "flapfarm-bench-agent", version, about)]
pub struct Cli {
    /// The agent to talk to (operator subcommands).
    #[arg(
        long,
        global = true,
        env = "FLAPFARM_AGENT",
        default_value = "http://127.0.0.1:7070"
    )]
    pub agent: String,
    /// TLS and bearer-token settings of the operator subcommands (the token:
    /// --token-file or $FLAPFARM_TOKEN).
    #[command(flatten)]
    pub security: ClientSecurityArgs,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

impl Cli {
    /// Whether this runs the agent (`serve`) rather than a one-shot operator command.
    pub fn serves(&self) -> bool {
        matches!(self.command, Command::Serve(_))
    }
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the agent: serve BenchService, drive the rig, deliver results.
    Serve(ServeArgs),
    /// List jobs, newest first.
    Jobs {
        /// Only jobs in this state (queued, awaiting_build, awaiting_mount, running,
        /// measured, reported, failed, cancelled, interrupted); repeatable.
        #[arg(long = "state")]
        states: Vec<String>,
        /// At most this many.
        #[arg(long, default_value_t = 100)]
        limit: u32,
    },
    /// Show a job and its build sheet (Markdown); `--svg FILE` writes the 1:1 template.
    Show {
        /// Job id.
        id: i64,
        /// Write the SVG template here.
        #[arg(long)]
        svg: Option<PathBuf>,
    },
    /// Write job ID's build sheet into DIR: `job-ID-sheet.md` and the 1:1 template
    /// `job-ID-template.svg` (print at 100 %).
    Sheet {
        /// Job id.
        id: i64,
        /// Directory to write into (created if missing).
        #[arg(long)]
        out: PathBuf,
    },
    /// Confirm the wing of job ID is built.
    Built(StepArgs),
    /// Confirm the wing of job ID is mounted on the rig.
    Mounted(StepArgs),
    /// Start the measurement of job ID.
    Start(StepArgs),
    /// Abort the running measurement of job ID (the actuator stops).
    Abort(StepArgs),
    /// Measure a failed or interrupted job again.
    Remeasure(StepArgs),
    /// Cancel job ID.
    Cancel {
        /// Job id.
        id: i64,
        /// Why.
        #[arg(long, default_value = "")]
        reason: String,
    },
    /// Submit a job: an explicit wing (`--wing FILE`) or a campaign design.
    Submit(SubmitArgs),
    /// Follow job ID until it finishes.
    Watch {
        /// Job id.
        id: i64,
    },
    /// The rig and the agent: limits, active job, queued jobs, outbox.
    Status,
}

/// `serve` arguments.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// The config file (TOML; see examples/bench-agent.toml).
    #[arg(long)]
    pub config: PathBuf,
    /// Override `listen`.
    #[arg(long)]
    pub listen: Option<String>,
    /// Override `coordinator`.
    #[arg(long)]
    pub coordinator: Option<String>,
    /// Override `state_db`.
    #[arg(long)]
    pub state_db: Option<PathBuf>,
    /// Stop (as on SIGTERM) when the process of this id, this agent's parent, ends:
    /// `flapfarm run` passes its own for the agent it spawns, so none outlives it.
    #[arg(long, value_name = "PID", hide = true)]
    pub exit_with_parent: Option<u32>,
}

/// An operator step's arguments.
#[derive(Debug, Args)]
pub struct StepArgs {
    /// Job id.
    pub id: i64,
    /// A note stored with the step.
    #[arg(long, default_value = "")]
    pub note: String,
}

/// `submit` arguments.
#[derive(Debug, Args)]
pub struct SubmitArgs {
    /// A wing JSON file (as `flapfarm wing` writes).
    #[arg(long, conflicts_with_all = ["campaign", "generation", "index"])]
    pub wing: Option<PathBuf>,
    /// Campaign id of a design in the coordinator's store.
    #[arg(long, requires_all = ["generation", "index"])]
    pub campaign: Option<i64>,
    /// Its generation.
    #[arg(long)]
    pub generation: Option<u32>,
    /// Its index.
    #[arg(long)]
    pub index: Option<u32>,
    /// L_S, N, for an explicit wing (default: the agent simulates it).
    #[arg(long)]
    pub sim_lift_n: Option<f64>,
    /// Label shown to the operator.
    #[arg(long, default_value = "")]
    pub label: String,
    /// Cycles to measure (default 5).
    #[arg(long, default_value_t = 0)]
    pub cycles: u32,
    /// Stroke frequency, Hz (default 5).
    #[arg(long, default_value_t = 0.0)]
    pub frequency_hz: f64,
    /// Stroke amplitude, degrees (default 40).
    #[arg(long, default_value_t = 0.0)]
    pub amplitude_deg: f64,
    /// Idempotency key.
    #[arg(long, default_value = "")]
    pub client_key: String,
}

/// Run the command line; the process exit code.
pub async fn run(cli: Cli) -> i32 {
    let result = match cli.command {
        Command::Serve(args) => serve(args, &cli.security).await,
        other => operator(&cli.agent, &cli.security, other).await,
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e}");
            1
        }
    }
}

/// `serve`: the config file, with the command line's overrides; the top-level TLS and
/// token options (flags or `FLAPFARM_TLS_CA`, `FLAPFARM_TOKEN_FILE`, ...) given to
/// `serve` override `[coordinator_client]`: they are the agent's own client settings.
async fn serve(args: ServeArgs, client: &ClientSecurityArgs) -> Result<(), Error> {
    if let Some(parent) = args.exit_with_parent {
        flapfarm_rpc::shutdown::exit_with_parent(
            parent,
            flapfarm_rpc::shutdown::ParentDeathSignal::Term,
        )
        .map_err(Error::internal)?;
    }
    let mut cfg = AgentConfig::load(&args.config)?;
    let cc = &mut cfg.coordinator_client;
    let over = |to: &mut Option<PathBuf>, from: &Option<PathBuf>| {
        if from.is_some() {
            to.clone_from(from);
        }
    };
    over(&mut cc.tls_ca, &client.tls_ca);
    over(&mut cc.tls_cert, &client.tls_cert);
    over(&mut cc.tls_key, &client.tls_key);
    over(&mut cc.token_file, &client.token_file);
    if client.tls_domain.is_some() {
        cc.tls_domain.clone_from(&client.tls_domain);
    }
    if let Some(l) = args.listen {
        cfg.listen = l;
    }
    if let Some(c) = args.coordinator {
        cfg.coordinator = Some(c);
    }
    if let Some(p) = args.state_db {
        cfg.state_db = p;
    }
    cfg.validate()?;
    let listen: std::net::SocketAddr = cfg
        .listen
        .parse()
        .map_err(|_| Error::config("listen", format!("{:?} is not an address", cfg.listen)))?;
    // Security first: an exposed address without TLS and tokens fails before the rig
    // is opened or anything is bound.
    let security = ServerSecurity::load(&cfg.security, listen, &BENCH_AGENT_ACCESS)
        .map_err(|e| Error::config("security", e.to_string()))?;
    let agent = Agent::start(cfg.clone()).await?;
    let readiness = telemetry::Readiness::new();
    if let Some(m) = &cfg.metrics_listen {
        let metrics = crate::metrics::AgentMetrics::new();
        let bound = telemetry::spawn_metrics_server(m, metrics.registry(), None, readiness.clone())
            .await
            .map_err(|e| Error::io(format!("serve metrics on {m}"), e))?;
        crate::metrics::spawn_refresher(agent.clone(), metrics);
        tracing::info!(%bound, "metrics endpoint");
    }
    let listener = TcpListener::bind(&cfg.listen)
        .await
        .map_err(|e| Error::io(format!("listen on {}", cfg.listen), e))?;
    let addr = listener
        .local_addr()
        .map_err(|e| Error::io("read the listening address", e))?;
    tracing::info!(
        %addr,
        agent_id = %cfg.agent_id,
        rig = %agent.rig_info().name,
        emulated = agent.rig_info().emulated,
        auto_operator = cfg.auto_operator,
        tls = security.tls_enabled(),
        mutual_tls = security.mutual_tls(),
        tokens = security.tokens_enabled(),
        "bench-agent serving"
    );
    flapfarm_rpc::ready::announce("bench-agent", addr);
    let delivery = tokio::spawn(crate::delivery::run_delivery(agent.clone()));
    readiness.set(true);
    telemetry::systemd::notify_ready();
    telemetry::systemd::spawn_watchdog();
    let stopping = readiness.clone();
    let shutdown = async move {
        flapfarm_rpc::terminated().await;
        stopping.set(false);
        telemetry::systemd::notify_stopping();
    };
    let result = crate::server::serve(agent.clone(), listener, &security, shutdown).await;
    delivery.abort();
    agent.shutdown(Duration::from_secs(10)).await;
    agent.jobdb().close().await;
    result
}

fn rpc(what: &str) -> impl FnOnce(tonic::Status) -> Error + '_ {
    move |status| Error::Rpc {
        what: what.to_string(),
        status: Box::new(status),
    }
}

/// The operator's client: TLS for `https://`, the token on every call.
type AgentClient = BenchServiceClient<InterceptedService<Channel, TokenInterceptor>>;

async fn connect(url: &str, security: &ClientSecurityArgs) -> Result<AgentClient, Error> {
    let security =
        ClientSecurity::load(security, url).map_err(|e| Error::config("--agent", e.to_string()))?;
    let endpoint = security
        .endpoint(url)
        .map_err(|e| Error::config("--agent", e.to_string()))?
        .connect_timeout(Duration::from_secs(5));
    let token = security
        .interceptor()
        .map_err(|e| Error::config("--token-file", e.to_string()))?;
    let channel = endpoint.connect().await.map_err(|e| Error::Unavailable {
        reason: format!("cannot reach the bench-agent at {url}: {e}"),
    })?;
    Ok(BenchServiceClient::with_interceptor(channel, token))
}

fn state_name(n: i32) -> String {
    JobState::from_wire(n).map_or_else(|| format!("?{n}"), |s| s.as_str().to_string())
}

/// A lift as the paper gives it, in grams-force, with newtons beside.
fn lift(n: f64) -> String {
    format!("{:.3} g ({n:.6} N)", grams_of_newtons(n))
}

/// An event time as ISO-8601 UTC (RFC 3339; the wire carries Unix ms).
fn iso_utc(unix_ms: i64) -> String {
    let nanos = i128::from(unix_ms) * 1_000_000;
    time::OffsetDateTime::from_unix_timestamp_nanos(nanos)
        .ok()
        .and_then(|t| {
            t.format(&time::format_description::well_known::Rfc3339)
                .ok()
        })
        .unwrap_or_else(|| format!("{unix_ms} ms since 1970"))
}

fn print_job(j: &v1::BenchJob) {
    let design = j.campaign.as_ref().map_or_else(
        || "explicit wing".to_string(),
        |c| {
            format!(
                "campaign {} generation {} index {}",
                c.campaign_id, c.generation, c.index
            )
        },
    );
    println!(
        "job {} on {} — {}",
        j.job_id,
        j.agent_id,
        state_name(j.state)
    );
    println!("  label: {}   design: {}", j.label, design);
    if let Some(s) = &j.stroke {
        println!(
            "  stroke: {} Hz ±{}°, {} cycles",
            s.frequency_hz, s.amplitude_deg, j.cycles
        );
    }
    println!(
        "  L_S = {} ({}), C_MS = {:.4}, mounted = {}",
        lift(j.sim_lift_n),
        j.sim_lift_source,
        j.c_ms,
        j.mounted
    );
    if !j.reason.is_empty() {
        println!("  reason: {}", j.reason);
    }
    if let Some(p) = &j.progress {
        println!(
            "  progress: {} {}/{}",
            p.phase, p.cycles_done, p.cycles_total
        );
    }
    if let Some(r) = &j.result {
        println!(
            "  L_R = {} ± {:.3} g over {} cycles{}; archive {} (sha256 {})",
            lift(r.lift_mean_n),
            grams_of_newtons(r.lift_sd_n),
            r.cycles,
            if r.emulated { " — EMULATED rig" } else { "" },
            r.artefact_path,
            r.artefact_sha256
        );
    }
    if j.transfer_id > 0 {
        println!("  coordinator transfer {}", j.transfer_id);
    } else if !j.last_delivery_error.is_empty() {
        println!(
            "  delivery: {} attempts, last error: {}",
            j.delivery_attempts, j.last_delivery_error
        );
    }
    for e in &j.events {
        println!(
            "  {} {:<14} {:<14} {:<13} {}",
            iso_utc(e.at_unix_ms),
            state_name(e.state),
            e.kind,
            e.actor,
            e.detail
        );
    }
}

async fn operator(url: &str, security: &ClientSecurityArgs, cmd: Command) -> Result<(), Error> {
    let mut c = connect(url, security).await?;
    match cmd {
        Command::Built(a) => step(&mut c, &a, v1::OperatorAction::Built).await,
        Command::Mounted(a) => step(&mut c, &a, v1::OperatorAction::Mounted).await,
        Command::Start(a) => step(&mut c, &a, v1::OperatorAction::Start).await,
        Command::Abort(a) => step(&mut c, &a, v1::OperatorAction::Abort).await,
        Command::Remeasure(a) => step(&mut c, &a, v1::OperatorAction::Remeasure).await,
        Command::Jobs { states, limit } => list_jobs(&mut c, &states, limit).await,
        Command::Show { id, svg } => show(&mut c, id, svg.as_deref()).await,
        Command::Sheet { id, out } => write_sheet(&mut c, id, &out).await,
        Command::Cancel { id, reason } => cancel(&mut c, id, reason).await,
        Command::Submit(a) => submit(&mut c, a).await,
        Command::Watch { id } => watch(&mut c, id).await,
        Command::Status => status(&mut c).await,
        Command::Serve(_) => Err(Error::internal(
            "`serve` reached the operator client; `run` dispatches it",
        )),
    }
}

/// `built`, `mounted`, `start`, `abort`, `remeasure`: one operator step.
async fn step(
    c: &mut AgentClient,
    args: &StepArgs,
    action: v1::OperatorAction,
) -> Result<(), Error> {
    let j = c
        .operator_step(v1::OperatorStepRequest {
            job_id: args.id,
            action: action.into(),
            note: args.note.clone(),
        })
        .await
        .map_err(rpc("operator step"))?
        .into_inner();
    print_job(&j);
    Ok(())
}

/// `jobs`: a table of jobs, newest first.
async fn list_jobs(c: &mut AgentClient, states: &[String], limit: u32) -> Result<(), Error> {
    let mut wire = Vec::new();
    for s in states {
        let st: JobState = s
            .parse()
            .map_err(|_| Error::config("--state", format!("{s:?} is not a job state")))?;
        wire.push(st.to_wire() as i32);
    }
    let r = c
        .list_jobs(v1::ListJobsRequest {
            states: wire,
            limit,
        })
        .await
        .map_err(rpc("listing jobs"))?
        .into_inner();
    println!(
        "{:>6}  {:<14}  {:<20}  {:>6}  {:>8}  {:>8}  reason",
        "job", "state", "label", "C_MS", "L_S (g)", "L_R (g)"
    );
    for j in r.jobs {
        let lr = j.result.as_ref().map_or_else(String::new, |r| {
            format!("{:.3}", grams_of_newtons(r.lift_mean_n))
        });
        println!(
            "{:>6}  {:<14}  {:<20}  {:>6.3}  {:>8.3}  {:>8}  {}",
            j.job_id,
            state_name(j.state),
            j.label,
            j.c_ms,
            grams_of_newtons(j.sim_lift_n),
            lr,
            j.reason
        );
    }
    Ok(())
}

/// `show`: the job, its build sheet, and with `svg` the 1:1 template.
async fn show(c: &mut AgentClient, id: i64, svg: Option<&std::path::Path>) -> Result<(), Error> {
    let j = c
        .get_job(v1::GetJobRequest { job_id: id })
        .await
        .map_err(rpc("reading the job"))?
        .into_inner();
    print_job(&j);
    let sheet = c
        .get_build_sheet(v1::GetBuildSheetRequest { job_id: id })
        .await
        .map_err(rpc("reading the build sheet"))?
        .into_inner();
    println!();
    println!("{}", sheet.markdown);
    if let Some(path) = svg {
        std::fs::write(path, &sheet.svg)
            .map_err(|e| Error::io(format!("write {}", path.display()), e))?;
        println!(
            "1:1 template written to {} (print at 100 %)",
            path.display()
        );
    }
    Ok(())
}

/// `sheet`: the build sheet and the 1:1 template as files in `out`.
async fn write_sheet(c: &mut AgentClient, id: i64, out: &std::path::Path) -> Result<(), Error> {
    let sheet = c
        .get_build_sheet(v1::GetBuildSheetRequest { job_id: id })
        .await
        .map_err(rpc("reading the build sheet"))?
        .into_inner();
    std::fs::create_dir_all(out).map_err(|e| Error::io(format!("create {}", out.display()), e))?;
    let md = out.join(format!("job-{id}-sheet.md"));
    let svg = out.join(crate::service::template_file_name(id));
    std::fs::write(&md, &sheet.markdown)
        .map_err(|e| Error::io(format!("write {}", md.display()), e))?;
    std::fs::write(&svg, &sheet.svg)
        .map_err(|e| Error::io(format!("write {}", svg.display()), e))?;
    println!("build sheet written to {}", md.display());
    println!("1:1 template written to {} (print at 100 %)", svg.display());
    Ok(())
}

/// `cancel`.
async fn cancel(c: &mut AgentClient, id: i64, reason: String) -> Result<(), Error> {
    let j = c
        .cancel_job(v1::CancelJobRequest { job_id: id, reason })
        .await
        .map_err(rpc("cancelling the job"))?
        .into_inner();
    print_job(&j);
    Ok(())
}

/// `submit`: an explicit wing from a file, or a campaign design.
async fn submit(c: &mut AgentClient, a: SubmitArgs) -> Result<(), Error> {
    let design = match (&a.wing, a.campaign) {
        (Some(path), None) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| Error::io(format!("read {}", path.display()), e))?;
            v1::submit_job_request::Design::WingJson(text)
        }
        (None, Some(campaign_id)) => v1::submit_job_request::Design::Campaign(v1::CampaignDesign {
            campaign_id,
            generation: a.generation.unwrap_or(0),
            index: a.index.unwrap_or(0),
        }),
        _ => {
            return Err(Error::config(
                "submit",
                "give --wing FILE, or --campaign C --generation G --index I",
            ));
        }
    };
    let j = c
        .submit_job(v1::SubmitJobRequest {
            design: Some(design),
            sim_lift_n: a.sim_lift_n,
            label: a.label,
            stroke: Some(v1::StrokeSpec {
                kind: v1::StrokeKind::Sinusoid.into(),
                frequency_hz: a.frequency_hz,
                amplitude_deg: a.amplitude_deg,
            }),
            cycles: a.cycles,
            client_key: a.client_key,
        })
        .await
        .map_err(rpc("submitting the job"))?
        .into_inner();
    print_job(&j);
    Ok(())
}

/// `watch`: one line per change until the job is terminal.
async fn watch(c: &mut AgentClient, id: i64) -> Result<(), Error> {
    let mut s = c
        .watch_job(v1::WatchJobRequest { job_id: id })
        .await
        .map_err(rpc("watching the job"))?
        .into_inner();
    let mut last = None;
    while let Some(j) = s.message().await.map_err(rpc("watching the job"))? {
        let p = j.progress.as_ref().map_or_else(String::new, |p| {
            format!(" {} {}/{}", p.phase, p.cycles_done, p.cycles_total)
        });
        println!("job {}: {}{}", j.job_id, state_name(j.state), p);
        if !j.reason.is_empty() {
            println!("  reason: {}", j.reason);
        }
        if let Some(r) = &j.result
            && j.state == v1::JobState::Reported as i32
        {
            println!(
                "  L_R = {} ± {:.3} g{}; coordinator transfer {}",
                lift(r.lift_mean_n),
                grams_of_newtons(r.lift_sd_n),
                if r.emulated { " (EMULATED)" } else { "" },
                j.transfer_id
            );
        }
        last = Some((j.state, j.reason));
    }
    // A job that ended anything but reported is a failed watch for a script.
    match last {
        Some((state, _)) if state == v1::JobState::Reported as i32 => Ok(()),
        Some((state, reason)) => Err(Error::State {
            reason: format!(
                "job {id} ended {}{}",
                state_name(state),
                if reason.is_empty() {
                    String::new()
                } else {
                    format!(": {reason}")
                }
            ),
        }),
        None => Err(Error::State {
            reason: format!("the agent closed the watch of job {id} before it ended"),
        }),
    }
}

/// `status`: the rig, its limits, the active job, the queued jobs and the outbox.
async fn status(c: &mut AgentClient) -> Result<(), Error> {
    let s = c
        .get_rig_status(v1::GetRigStatusRequest {})
        .await
        .map_err(rpc("reading the rig status"))?
        .into_inner();
    print_status(&s);
    Ok(())
}

fn print_status(s: &v1::RigStatus) {
    println!(
        "agent {}: rig {}{} at {} Hz",
        s.agent_id,
        s.rig,
        if s.emulated { " (EMULATED)" } else { "" },
        s.sample_rate_hz
    );
    if let Some(l) = &s.limits {
        println!(
            "  limits: amplitude ≤ {:.1}°, frequency ≤ {} Hz, span ≤ {} m, force ≤ {} N, cycles ≤ {}",
            l.max_amplitude_deg, l.max_frequency_hz, l.max_span_m, l.max_force_n, l.max_cycles
        );
    }
    println!(
        "  active job: {}{}; queued: {}; auto_operator: {}",
        if s.active_job_id > 0 {
            s.active_job_id.to_string()
        } else {
            "none".into()
        },
        s.progress.as_ref().map_or_else(String::new, |p| format!(
            " ({} {}/{})",
            p.phase, p.cycles_done, p.cycles_total
        )),
        s.queued_jobs,
        s.auto_operator
    );
    println!(
        "  outbox: {} pending{}; coordinator: {}",
        s.outbox_pending,
        if s.last_delivery_error.is_empty() {
            String::new()
        } else {
            format!(" (last error: {})", s.last_delivery_error)
        },
        if s.coordinator.is_empty() {
            "none"
        } else {
            &s.coordinator
        }
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn event_times_print_as_iso_8601_utc() {
        assert_eq!(iso_utc(0), "1970-01-01T00:00:00Z");
        assert_eq!(iso_utc(1_798_089_936_123), "2026-12-24T05:25:36.123Z");
    }

    #[test]
    fn lifts_print_in_grams_with_newtons_beside() {
        assert_eq!(lift(0.0637432), "6.500 g (0.063743 N)");
    }
}
