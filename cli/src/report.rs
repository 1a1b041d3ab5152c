//! `flapfarm report --campaign ID [--db URL] --out DIR [-k 13] [--json]`: every figure
//! and table of one campaign and its transfers, from the store (see
//! [`analysis::report`] and `docs/analysis.md`).
//!
//! Writes `DIR/report.md`, `DIR/report.json`, `DIR/fig1c_front.{svg,png}`,
//! `DIR/hypervolume.{svg,png}` and, once transfers are measured,
//! `DIR/table2.{md,csv}`, `DIR/planforms/*` and (with enough of them for a fit)
//! `DIR/fig4_str_vs_cms.{svg,png}`. The store is opened read-only, so a report can be
//! made while the campaign runs.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use analysis::campaign::StoredCampaign;
use analysis::report::{self, HandTransfers, ReportOptions};
use store::{CampaignId, Store};

/// Arguments of `flapfarm report`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The campaign's id (`campaigns.campaign_id`).
    #[arg(long)]
    pub campaign: i64,
    /// The store: `sqlite://path`, a plain path, or `postgres://...`.
    #[arg(long, env = "FLAPFARM_DB", default_value = store::DEFAULT_URL)]
    pub db: String,
    /// Output directory (created if needed).
    #[arg(long)]
    pub out: PathBuf,
    /// k of the transfer selection shown in the report.
    #[arg(short = 'k', long = "k", default_value_t = 13)]
    pub k: usize,
    /// Highest polynomial order considered by the gap fit.
    #[arg(long, default_value_t = 4)]
    pub max_order: usize,
    /// Also analyse this hand-design transfer (a transfer of no campaign, e.g. one
    /// submitted with `flapfarm transfer submit --hand`); repeatable.
    #[arg(long = "hand-transfer", value_name = "TRANSFER_ID")]
    pub hand_transfer: Vec<i64>,
    /// Also analyse every hand-design transfer in the store.
    #[arg(long, conflicts_with = "hand_transfer")]
    pub all_hand_transfers: bool,
    /// Print report.json on stdout instead of the summary.
    #[arg(long)]
    pub json: bool,
}

/// Write the report of `campaign` from the store at `db` into `out`; returns the
/// report and what was written. Used by `flapfarm report` and `flapfarm run`.
pub async fn make(
    store: &Store,
    campaign: CampaignId,
    out: &Path,
    opts: &ReportOptions,
) -> anyhow::Result<(report::CampaignReport, report::ReportFiles)> {
    let r = report::gather(store, campaign, opts).await?;
    let sc = StoredCampaign::load(store, campaign).await?;
    let files = report::write_dir(&r, out, &sc.config.problem)?;
    Ok((r, files))
}

/// Run `flapfarm report`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if args.k == 0 {
        anyhow::bail!("-k must be at least 1");
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let opts = ReportOptions {
        k: args.k,
        max_order: args.max_order,
        hand: if args.all_hand_transfers {
            HandTransfers::All
        } else if args.hand_transfer.is_empty() {
            HandTransfers::None
        } else {
            HandTransfers::Ids(args.hand_transfer.clone())
        },
    };
    let (r, files) = rt.block_on(async {
        let store = Store::open_read_only(&args.db).await?;
        let result = make(&store, CampaignId(args.campaign), &args.out, &opts).await;
        store.close().await;
        result
    })?;
    let mut out = std::io::stdout().lock();
    if args.json {
        let text = std::fs::read_to_string(args.out.join(&files.json))?;
        writeln!(out, "{text}")?;
    } else {
        writeln!(
            out,
            "campaign {} ({}): front of {} designs, {} generations, {} transfers ({} analysed{})",
            r.campaign.id,
            r.campaign.name,
            r.front.len(),
            r.hypervolume.len(),
            r.transfers.len(),
            r.analysed().count(),
            if r.any_emulated { ", emulated rig" } else { "" }
        )?;
        if let Some(n) = &r.gap_note {
            writeln!(out, "note: {n}")?;
        }
        writeln!(out, "wrote {}", args.out.join(&files.markdown).display())?;
    }
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}
