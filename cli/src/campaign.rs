//! `flapfarm campaign`: campaigns on a remote coordinator, over its `CampaignService`
//! with the same TLS and token options as `flapfarm worker` (`--tls-ca`,
//! `--token-file`, ... or `$FLAPFARM_TOKEN`).
//!
//! | command | what it prints |
//! | --- | --- |
//! | `submit CONFIG.toml [--watch]` | the new campaign's id (then follows it); `-` reads the config from stdin |
//! | `list [--limit N]` | one line per campaign, newest first |
//! | `show ID` | the campaign's details, its config last |
//! | `watch ID` | a progress bar on a terminal, else one line per generation; `--json`: one JSON object per generation |
//! | `cancel ID` | the cancelled campaign's line |
//! | `resume ID [--watch]` | the resumed campaign's line: one the database failed starts again from the store |
//! | `front ID [--generation G] [--format table\|csv\|json]` | the front, one row per member |
//! | `extend ID --generations N [--watch]` | the extension's id: N more generations of a finished campaign |
//! | `fork ID --from-generation G [--set key=value]... [--config new.toml] [--watch]` | the fork's id |
//!
//! `--json` prints the campaign (or each progress message) as JSON instead. Every
//! command exits 0 on success; on error it prints one sentence (the coordinator's gRPC
//! status message passed through) and exits non-zero; `watch` (and `--watch`) exits
//! non-zero when the campaign ends failed or cancelled. Extensions and forks are new
//! campaigns seeded from the parent's stored generations (see
//! `coordinator::campaign::lineage`).

use std::fmt::Write as _;
use std::io::IsTerminal as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context as _, bail};
use flapfarm_proto::v1;
use flapfarm_proto::v1::campaign_service_client::CampaignServiceClient;
use flapfarm_rpc::security::{ClientSecurityArgs, TokenInterceptor};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{Value, json};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

use crate::export::{Kind, Table, Value as Cell};

/// The coordinator to talk to: shared by every subcommand.
#[derive(Debug, Clone, clap::Args)]
pub struct Conn {
    /// The coordinator's gRPC address (https:// needs --tls-ca).
    #[arg(
        long,
        env = "FLAPFARM_COORDINATOR",
        default_value = "http://127.0.0.1:50051"
    )]
    pub coordinator: String,
    /// TLS and bearer-token settings (submit, cancel, resume, extend and fork need the
    /// `submitter` role, the others `reader`).
    #[command(flatten)]
    pub security: ClientSecurityArgs,
}

/// How to follow a campaign: shared by `watch` and the `--watch` of submit, extend, fork.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct Follow {
    /// Print JSON (the campaign; with watching, one progress object per line).
    #[arg(long)]
    pub json: bool,
}

/// The `campaign` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Submit a campaign config (TOML); prints its id.
    Submit {
        /// The campaign config (`-`: read it from stdin).
        config: PathBuf,
        /// Follow it to its end (as `watch`).
        #[arg(long)]
        watch: bool,
        /// Output.
        #[command(flatten)]
        follow: Follow,
        /// The coordinator.
        #[command(flatten)]
        conn: Conn,
    },
    /// List campaigns, newest first.
    List {
        /// At most this many.
        #[arg(long, default_value_t = 100)]
        limit: u32,
        /// Output.
        #[command(flatten)]
        follow: Follow,
        /// The coordinator.
        #[command(flatten)]
        conn: Conn,
    },
    /// One campaign's details.
    Show {
        /// The campaign's id.
        id: i64,
        /// Output.
        #[command(flatten)]
        follow: Follow,
        /// The coordinator.
        #[command(flatten)]
        conn: Conn,
    },
    /// Follow a campaign until it ends.
    Watch {
        /// The campaign's id.
        id: i64,
        /// Output.
        #[command(flatten)]
        follow: Follow,
        /// The coordinator.
        #[command(flatten)]
        conn: Conn,
    },
    /// Cancel a running campaign (its stored results stay).
    Cancel {
        /// The campaign's id.
        id: i64,
        /// Output.
        #[command(flatten)]
        follow: Follow,
        /// The coordinator.
        #[command(flatten)]
        conn: Conn,
    },
    /// Start again a campaign the database failed (or one left unfinished that no
    /// coordinator runs); it resumes from the store.
    Resume {
        /// The campaign's id.
        id: i64,
        /// Follow it to its end (as `watch`).
        #[arg(long)]
        watch: bool,
        /// Output.
        #[command(flatten)]
        follow: Follow,
        /// The coordinator.
        #[command(flatten)]
        conn: Conn,
    },
    /// A campaign's non-dominated front.
    Front {
        /// The campaign's id.
        id: i64,
        /// The generation (default: the latest completed).
        #[arg(long)]
        generation: Option<u32>,
        /// Output format.
        #[arg(long, value_enum, default_value = "table")]
        format: FrontFormat,
        /// The coordinator.
        #[command(flatten)]
        conn: Conn,
    },
    /// Run N more generations of a finished campaign (a new campaign continuing from
    /// its stored engine state; the same front as asking for them at the start).
    Extend {
        /// The finished campaign's id.
        id: i64,
        /// How many more generations.
        #[arg(long)]
        generations: u32,
        /// Follow the extension to its end.
        #[arg(long)]
        watch: bool,
        /// Output.
        #[command(flatten)]
        follow: Follow,
        /// The coordinator.
        #[command(flatten)]
        conn: Conn,
    },
    /// A new campaign seeded from generation G of another's population.
    Fork {
        /// The parent campaign's id.
        id: i64,
        /// The parent's completed generation to continue from.
        #[arg(long)]
        from_generation: u32,
        /// Override a config key, e.g. `--set nsga.mutation_eta=30 --set seed=7`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// A whole config for the fork instead of the parent's (--set applies on top).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Follow the fork to its end.
        #[arg(long)]
        watch: bool,
        /// Output.
        #[command(flatten)]
        follow: Follow,
        /// The coordinator.
        #[command(flatten)]
        conn: Conn,
    },
}

/// `front`'s output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FrontFormat {
    /// An aligned text table (objectives, B, S, C_MS; no genes).
    Table,
    /// CSV with one column per gene and objective.
    Csv,
    /// One JSON object per member, one per line.
    Json,
}

type Client = CampaignServiceClient<InterceptedService<Channel, TokenInterceptor>>;

async fn connect(conn: &Conn) -> anyhow::Result<Client> {
    let (channel, token) =
        crate::client::dial(&conn.coordinator, &conn.security, "coordinator").await?;
    Ok(CampaignServiceClient::with_interceptor(channel, token))
}

/// The coordinator's refusal as one sentence: what was asked, then its status message.
fn refused(what: &str) -> impl FnOnce(tonic::Status) -> anyhow::Error + '_ {
    move |s| anyhow::anyhow!("{what}: {} ({:?})", s.message(), s.code())
}

/// Run a `campaign` subcommand.
pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    rt.block_on(dispatch(command))
}

async fn dispatch(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::Submit {
            config,
            watch,
            follow,
            conn,
        } => {
            let text = if config.as_os_str() == "-" {
                std::io::read_to_string(std::io::stdin())
                    .context("cannot read the config from stdin")?
            } else {
                std::fs::read_to_string(&config)
                    .with_context(|| format!("cannot read {}", config.display()))?
            };
            let mut c = connect(&conn).await?;
            let campaign = c
                .submit_campaign(v1::SubmitCampaignRequest { config_toml: text })
                .await
                .map_err(refused("the campaign was refused"))?
                .into_inner();
            started(&mut c, &campaign, watch, follow).await
        }
        Command::List {
            limit,
            follow,
            conn,
        } => {
            let mut c = connect(&conn).await?;
            let list = c
                .list_campaigns(v1::ListCampaignsRequest { limit })
                .await
                .map_err(refused("cannot list campaigns"))?
                .into_inner();
            if follow.json {
                for campaign in &list.campaigns {
                    println!("{}", campaign_json(campaign, false));
                }
            } else {
                println!("{}", LIST_HEADER);
                for campaign in &list.campaigns {
                    println!("{}", list_line(campaign));
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Show { id, follow, conn } => {
            let mut c = connect(&conn).await?;
            let campaign = get(&mut c, id).await?;
            if follow.json {
                println!("{}", campaign_json(&campaign, true));
            } else {
                print!("{}", details(&campaign));
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Watch { id, follow, conn } => {
            let mut c = connect(&conn).await?;
            watch(&mut c, id, follow).await
        }
        Command::Cancel { id, follow, conn } => {
            let mut c = connect(&conn).await?;
            let campaign = c
                .cancel_campaign(v1::CancelCampaignRequest { campaign_id: id })
                .await
                .map_err(refused(&format!("cannot cancel campaign {id}")))?
                .into_inner();
            if follow.json {
                println!("{}", campaign_json(&campaign, false));
            } else {
                println!("{}", list_line(&campaign));
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Resume {
            id,
            watch: watch_it,
            follow,
            conn,
        } => {
            let mut c = connect(&conn).await?;
            let campaign = c
                .resume_campaign(v1::ResumeCampaignRequest { campaign_id: id })
                .await
                .map_err(refused(&format!("cannot resume campaign {id}")))?
                .into_inner();
            if follow.json {
                println!("{}", campaign_json(&campaign, false));
            } else {
                println!("{}", list_line(&campaign));
            }
            if watch_it {
                return watch(&mut c, id, follow).await;
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Front {
            id,
            generation,
            format,
            conn,
        } => {
            let mut c = connect(&conn).await?;
            let front = c
                .get_front(v1::GetFrontRequest {
                    campaign_id: id,
                    generation,
                })
                .await
                .map_err(refused(&format!("no front of campaign {id}")))?
                .into_inner();
            print_front(&front, format)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Extend {
            id,
            generations,
            watch,
            follow,
            conn,
        } => {
            let mut c = connect(&conn).await?;
            let campaign = c
                .extend_campaign(v1::ExtendCampaignRequest {
                    campaign_id: id,
                    generations,
                })
                .await
                .map_err(refused(&format!("cannot extend campaign {id}")))?
                .into_inner();
            started(&mut c, &campaign, watch, follow).await
        }
        Command::Fork {
            id,
            from_generation,
            set,
            config,
            watch,
            follow,
            conn,
        } => {
            let config_toml = match &config {
                Some(p) => std::fs::read_to_string(p)
                    .with_context(|| format!("cannot read {}", p.display()))?,
                None => String::new(),
            };
            let mut c = connect(&conn).await?;
            let campaign = c
                .fork_campaign(v1::ForkCampaignRequest {
                    campaign_id: id,
                    from_generation,
                    config_toml,
                    set,
                })
                .await
                .map_err(refused(&format!("cannot fork campaign {id}")))?
                .into_inner();
            started(&mut c, &campaign, watch, follow).await
        }
    }
}

/// After a campaign was created: print its id (or JSON), and follow it if asked.
async fn started(
    c: &mut Client,
    campaign: &v1::Campaign,
    watch_it: bool,
    follow: Follow,
) -> anyhow::Result<ExitCode> {
    if follow.json {
        println!("{}", campaign_json(campaign, false));
    } else {
        println!("{}", campaign.campaign_id);
    }
    if watch_it {
        return watch(c, campaign.campaign_id, follow).await;
    }
    Ok(ExitCode::SUCCESS)
}

async fn get(c: &mut Client, id: i64) -> anyhow::Result<v1::Campaign> {
    Ok(c.get_campaign(v1::GetCampaignRequest { campaign_id: id })
        .await
        .map_err(refused(&format!("no campaign {id}")))?
        .into_inner())
}

/// Follow campaign `id` to its end; success only if it finished.
async fn watch(c: &mut Client, id: i64, follow: Follow) -> anyhow::Result<ExitCode> {
    let mut stream = c
        .watch_campaign(v1::WatchCampaignRequest { campaign_id: id })
        .await
        .map_err(refused(&format!("cannot watch campaign {id}")))?
        .into_inner();
    let terminal = std::io::stderr().is_terminal() && !follow.json;
    let mut bar: Option<ProgressBar> = None;
    while let Some(p) = stream
        .message()
        .await
        .map_err(refused(&format!("watching campaign {id} failed")))?
    {
        if follow.json {
            println!("{}", progress_json(&p));
        } else if terminal {
            let b = bar.get_or_insert_with(|| new_bar(u64::from(p.generations_total)));
            b.set_position(u64::from(p.generation) + 1);
            b.set_message(progress_message(&p));
        } else {
            println!(
                "campaign {id}: generation {}/{}  {}",
                p.generation + 1,
                p.generations_total,
                progress_message(&p)
            );
        }
    }
    if let Some(b) = bar {
        b.finish();
    }
    let end = get(c, id).await?;
    match v1::CampaignStatus::try_from(end.status) {
        Ok(v1::CampaignStatus::Finished) => {
            if !follow.json {
                println!(
                    "campaign {id} finished: {} generations, {} evaluations, hypervolume {:.6}",
                    end.generations_done, end.evaluations, end.hypervolume
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Ok(v1::CampaignStatus::Failed) => bail!("campaign {id} failed: {}", end.error),
        Ok(v1::CampaignStatus::Cancelled) => bail!("campaign {id} was cancelled"),
        _ => bail!(
            "the coordinator stopped following campaign {id} before it ended ({}); watch it again",
            status_name(end.status)
        ),
    }
}

fn new_bar(generations: u64) -> ProgressBar {
    let b = ProgressBar::new(generations);
    b.set_style(
        ProgressStyle::with_template(
            "{spinner} gen {pos}/{len} [{bar:30}] {elapsed_precise} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    b
}

fn progress_message(p: &v1::CampaignProgress) -> String {
    let lift = if p.best_lift_n > 0.0 {
        format!("  best lift {:.1} mN", p.best_lift_n * 1e3)
    } else {
        String::new()
    };
    format!(
        "{} evaluations  {:.0} eval/s  HV {:.5}{lift}",
        p.evaluations, p.evaluations_per_s, p.hypervolume
    )
}

/// The wire status as a word.
pub fn status_name(status: i32) -> &'static str {
    match v1::CampaignStatus::try_from(status) {
        Ok(v1::CampaignStatus::Pending) => "pending",
        Ok(v1::CampaignStatus::Running) => "running",
        Ok(v1::CampaignStatus::Finished) => "finished",
        Ok(v1::CampaignStatus::Cancelled) => "cancelled",
        Ok(v1::CampaignStatus::Failed) => "failed",
        _ => "unknown",
    }
}

fn progress_json(p: &v1::CampaignProgress) -> Value {
    json!({
        "campaign_id": p.campaign_id,
        "generation": p.generation,
        "generations_total": p.generations_total,
        "evaluations": p.evaluations,
        "evaluations_per_s": p.evaluations_per_s,
        "hypervolume": p.hypervolume,
        "best_lift_n": p.best_lift_n,
        "status": status_name(p.status),
    })
}

fn campaign_json(c: &v1::Campaign, with_config: bool) -> Value {
    let mut v = json!({
        "campaign_id": c.campaign_id,
        "name": c.name,
        "status": status_name(c.status),
        "seed": c.seed,
        "sim_version": c.sim_version,
        "generations_done": c.generations_done,
        "generations_total": c.generations_total,
        "evaluations": c.evaluations,
        "hypervolume": c.hypervolume,
        "error": c.error,
        "failure_kind": (!c.failure_kind.is_empty()).then_some(&c.failure_kind),
        "created_unix_ms": c.created_unix_ms,
        "parent_campaign_id": (c.parent_campaign_id != 0).then_some(c.parent_campaign_id),
        "parent_generation": (c.parent_campaign_id != 0).then_some(c.parent_generation),
        "lineage": (!c.lineage.is_empty()).then_some(&c.lineage),
    });
    if with_config {
        v["config_toml"] = Value::from(c.config_toml.as_str());
    }
    v
}

const LIST_HEADER: &str = "    id  status     generations  evaluations  hypervolume  name";

fn list_line(c: &v1::Campaign) -> String {
    let from = if c.parent_campaign_id != 0 {
        format!(
            "  ({} of {} at generation {})",
            c.lineage, c.parent_campaign_id, c.parent_generation
        )
    } else {
        String::new()
    };
    format!(
        "{:>6}  {:<9}  {:>5}/{:<5}  {:>11}  {:>11.6}  {}{from}",
        c.campaign_id,
        status_name(c.status),
        c.generations_done,
        c.generations_total,
        c.evaluations,
        c.hypervolume,
        c.name
    )
}

fn details(c: &v1::Campaign) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "campaign     {}", c.campaign_id);
    let _ = writeln!(s, "name         {}", c.name);
    let _ = writeln!(s, "status       {}", status_name(c.status));
    if !c.error.is_empty() {
        let _ = writeln!(s, "error        {}", c.error);
    }
    let _ = writeln!(
        s,
        "generations  {}/{}",
        c.generations_done, c.generations_total
    );
    let _ = writeln!(s, "evaluations  {}", c.evaluations);
    let _ = writeln!(s, "hypervolume  {}", c.hypervolume);
    let _ = writeln!(s, "seed         {}", c.seed);
    let _ = writeln!(s, "simulator    {}", c.sim_version);
    let _ = writeln!(s, "created      {} (Unix ms)", c.created_unix_ms);
    if c.parent_campaign_id != 0 {
        let _ = writeln!(
            s,
            "derived      {} of campaign {} from its generation {}",
            c.lineage, c.parent_campaign_id, c.parent_generation
        );
    }
    let _ = writeln!(s, "config:\n{}", c.config_toml.trim_end());
    s
}

/// A wire front as a table: generation, index, genes (by name), objectives, and B, S,
/// C_MS for wing campaigns.
pub fn front_table(front: &v1::Front) -> Table {
    let wing = front.members.iter().any(|m| m.blades > 0);
    let n_genes = front.members.first().map_or(0, |m| m.genes.len());
    let genes: Vec<String> = if front.gene_names.len() == n_genes {
        front.gene_names.clone()
    } else {
        (0..n_genes).map(|i| format!("x{i}")).collect()
    };
    let mut columns = vec![
        ("generation".to_string(), Kind::Int),
        ("index".to_string(), Kind::Int),
    ];
    columns.extend(genes.into_iter().map(|g| (g, Kind::Real)));
    columns.extend(
        front
            .objective_names
            .iter()
            .map(|o| (o.clone(), Kind::Real)),
    );
    if wing {
        columns.push(("blades".into(), Kind::Int));
        columns.push(("span_m".into(), Kind::Real));
        columns.push(("c_ms".into(), Kind::Real));
    }
    let rows = front
        .members
        .iter()
        .map(|m| {
            let mut r = vec![
                Cell::Int(i64::from(m.generation)),
                Cell::Int(i64::from(m.index)),
            ];
            r.extend(m.genes.iter().map(|g| Cell::Real(*g)));
            r.extend(m.objectives.iter().map(|o| Cell::Real(*o)));
            if wing {
                r.push(Cell::Int(i64::from(m.blades)));
                r.push(Cell::Real(m.span_m));
                r.push(Cell::Real(m.c_ms));
            }
            r
        })
        .collect();
    Table { columns, rows }
}

fn print_front(front: &v1::Front, format: FrontFormat) -> anyhow::Result<()> {
    let table = front_table(front);
    let out = std::io::stdout().lock();
    match format {
        FrontFormat::Csv => table.write_csv(out),
        FrontFormat::Json => table.write_jsonl(out),
        FrontFormat::Table => {
            print!("{}", text_table(front));
            Ok(())
        }
    }
}

/// The front as aligned text: key, objectives, B, S (mm), C_MS; no genes (see `--format csv`).
fn text_table(front: &v1::Front) -> String {
    let wing = front.members.iter().any(|m| m.blades > 0);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "campaign {} generation {}: {} members, hypervolume {:.6}",
        front.campaign_id,
        front.generation,
        front.members.len(),
        front.hypervolume
    );
    let _ = write!(s, "{:>10} {:>6}", "generation", "index");
    for n in &front.objective_names {
        let _ = write!(s, " {n:>14}");
    }
    if wing {
        let _ = write!(s, " {:>3} {:>7} {:>6}", "B", "S_mm", "C_MS");
    }
    s.push('\n');
    for m in &front.members {
        let _ = write!(s, "{:>10} {:>6}", m.generation, m.index);
        for (o, n) in m.objectives.iter().zip(&front.objective_names) {
            let _ = write!(s, " {o:>width$.6}", width = n.len().max(14));
        }
        if wing {
            let _ = write!(
                s,
                " {:>3} {:>7.1} {:>6.3}",
                m.blades,
                m.span_m * 1e3,
                m.c_ms
            );
        }
        s.push('\n');
    }
    s
}
