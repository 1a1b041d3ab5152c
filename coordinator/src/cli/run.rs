//! `flapfarm run CAMPAIGN.toml [--workers N] [--db URL] [--out DIR] [--json]`: the main
//! job on one machine. Runs (or resumes) a campaign to the end with every result in the
//! store (default: the embedded SQLite file `flapfarm.db`), shows a progress bar, and
//! writes the final front to `DIR/front.csv` and `DIR/front.json`.
//!
//! Evaluations run on `N` threads of this process (default: one per core). Killing the
//! command loses at most the chunk in flight: running it again resumes from the store.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use crate::campaign::runner::{Progress, RunOptions, RunSummary, run_campaign};
use crate::store::Store;

/// Arguments of `flapfarm run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The campaign config (TOML, see docs/campaign.md), e.g. examples/paper.toml.
    pub config: PathBuf,
    /// Evaluation threads. Default: one per core.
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
}

/// Run `flapfarm run`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let text = std::fs::read_to_string(&args.config)
        .with_context(|| format!("cannot read the campaign config {}", args.config.display()))?;
    let config = crate::campaign::CampaignConfig::from_toml(&text)?;
    let threads = match args.workers {
        Some(0) => anyhow::bail!("--workers must be at least 1"),
        Some(n) => n,
        None => RunOptions::default().threads,
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(sanitise(&config.name)));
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
    let lift_in_n = matches!(config.problem, crate::campaign::ProblemConfig::Wing(_));
    let summary = rt.block_on(async {
        let store = Store::open(&args.db).await?;
        let opts = RunOptions {
            threads,
            ..RunOptions::default()
        };
        let result = run_campaign(&store, &text, &opts, |p: &Progress| {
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
        })
        .await;
        store.close().await;
        result
    });
    bar.finish_and_clear();
    let summary = summary?;
    write_front(&out, &summary)?;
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
        println!(
            "query it: flapfarm query --db {} \"SELECT * FROM latest_front WHERE campaign_id = {}\"",
            args.db, summary.campaign
        );
    }
    Ok(ExitCode::SUCCESS)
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

fn write_front(out: &std::path::Path, s: &RunSummary) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut csv = String::from("generation,index");
    for n in &s.objective_names {
        let _ = write!(csv, ",{n}");
    }
    csv.push_str(",genes\n");
    let mut rows = Vec::new();
    for e in &s.front {
        let _ = write!(csv, "{},{}", e.member.generation, e.member.index);
        for v in e.individual.objectives.iter().flatten() {
            let _ = write!(csv, ",{v}");
        }
        let genes: Vec<String> = e.individual.genes.iter().map(|g| g.to_string()).collect();
        let _ = writeln!(csv, ",\"{}\"", genes.join(" "));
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
