//! `flapfarm magnitudes [--campaign ID | --name NAME] [--db URL] [--json]`: a wing
//! campaign's absolute figures beside the paper's (the front's lift range, the largest
//! transferred L_S, the front's B and C_MS, the hand designs' L_S) and the genotype
//! bounds its final front presses against ([`analysis::magnitudes`]). Every hand-design
//! transfer in the store is considered, the newest per label.

use std::io::Write as _;
use std::process::ExitCode;

use analysis::report::{self, HandTransfers, ReportOptions};
use store::{CampaignId, Store};

/// Arguments of `flapfarm magnitudes`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The campaign's id (`campaigns.campaign_id`).
    #[arg(long, conflicts_with = "name")]
    pub campaign: Option<i64>,
    /// The newest campaign with this name (default: `paper-lift-power`, the name of
    /// `examples/paper.toml`).
    #[arg(long)]
    pub name: Option<String>,
    /// The store: `sqlite://path`, a plain path, or `postgres://...`.
    #[arg(long, env = "FLAPFARM_DB", default_value = store::DEFAULT_URL)]
    pub db: String,
    /// Print the comparison as JSON instead of a Markdown table.
    #[arg(long)]
    pub json: bool,
}

/// The name `examples/paper.toml` gives its campaign.
const PAPER_CAMPAIGN: &str = "paper-lift-power";

/// Run `flapfarm magnitudes`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let (id, r) = rt.block_on(async {
        let store = Store::open_read_only(&args.db).await?;
        let result = gather(&store, &args).await;
        store.close().await;
        result
    })?;
    let Some(m) = r.magnitudes else {
        anyhow::bail!(
            "campaign {id} optimises a test problem: it has no wing magnitudes to compare"
        );
    };
    let mut out = std::io::stdout().lock();
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&m)?)?;
    } else {
        writeln!(
            out,
            "campaign {} ({}), simulator {}\n",
            r.campaign.id, r.campaign.name, r.campaign.sim_version
        )?;
        write!(out, "{}", analysis::magnitudes::markdown(&m))?;
    }
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

async fn gather(
    store: &Store,
    args: &Args,
) -> anyhow::Result<(CampaignId, report::CampaignReport)> {
    let id = match args.campaign {
        Some(id) => CampaignId(id),
        None => newest_named(store, args.name.as_deref().unwrap_or(PAPER_CAMPAIGN)).await?,
    };
    let opts = ReportOptions {
        hand: HandTransfers::All,
        ..ReportOptions::default()
    };
    Ok((id, report::gather(store, id, &opts).await?))
}

async fn newest_named(store: &Store, name: &str) -> anyhow::Result<CampaignId> {
    store
        .list_campaigns()
        .await?
        .into_iter()
        .filter(|c| c.name == name)
        .map(|c| c.id)
        .max_by_key(|id| id.0)
        .ok_or_else(|| {
            anyhow::anyhow!(
                "the store has no campaign named {name:?}: run `flapfarm run examples/paper.toml` \
                 first, or give --campaign ID"
            )
        })
}
