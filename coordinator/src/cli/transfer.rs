//! `flapfarm transfer`: pick designs of a campaign's final front for the rig.
//!
//! * `flapfarm transfer select --campaign ID [-k 13] [--hand WING.json ...] [--db URL]
//!   [--json]` prints the picks (label, generation, index, B, S, C_MS, L_S): k designs
//!   spread over C_MS and predicted lift (see [`crate::analysis::select`]), plus any
//!   hand designs, simulated with the campaign's own engine and options.
//!
//! The store is opened read-only.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use serde::Serialize;

use crate::analysis::campaign::{self, CampaignSelection, HandDesign, StoredCampaign};
use crate::analysis::campaign::grams_of_newtons;
use crate::store::{CampaignId, LatestFrontRow, Store};

/// The `transfer` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Print the designs of a campaign's final front picked for transfer.
    Select(SelectArgs),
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
    #[arg(long, env = "FLAPFARM_DB", default_value = crate::store::DEFAULT_URL)]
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

/// Pick `which.k` designs of the campaign in `store` and load the hand designs.
pub async fn pick(store: &Store, which: &Which) -> anyhow::Result<Picked> {
    let id = CampaignId(which.campaign);
    let sc = StoredCampaign::load(store, id).await?;
    let problem = sc.wing()?.clone();
    let (selection, front) = campaign::selection(store, id, which.k).await?;
    let mut hand = Vec::new();
    for p in &which.hand {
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

/// Run `flapfarm transfer ...`.
pub fn run(cmd: Command) -> anyhow::Result<ExitCode> {
    match cmd {
        Command::Select(a) => select(a),
    }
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
        let r = pick(&store, &args.which).await;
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
