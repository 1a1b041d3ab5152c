//! `flapfarm gap TRANSFERS.csv [--b-max N --s-max-mm X] [--evolved-only] [--bootstrap N
//! --bootstrap-seed S] --out DIR [--json]`: the sim2real gap analysis of a CSV of transfers (see
//! [`analysis`] and `docs/analysis.md`).
//!
//! Writes `DIR/gap.md`, `DIR/gap.json`, `DIR/fig4_str_vs_cms.{svg,png}`,
//! `DIR/table2.{md,csv}` and `DIR/planforms/*.{svg,png}`, then prints a short summary
//! (or, with `--json`, the whole `gap.json`) on stdout. A wing JSON is found for a
//! transfer from the CSV's `wing` column (relative to the CSV) or as
//! `WINGS/<label in lower case>.json` with `--wings WINGS`; otherwise its planform is
//! drawn nominally from B and S.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use analysis::{self, GapOptions, output, transfers};

/// Arguments of `flapfarm gap`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The transfers CSV (columns label,origin,blades,span_mm,lift_sim_g,lift_real_g;
    /// optional lift_real_sd_g, c_ms, str, wing).
    pub transfers: PathBuf,
    /// B_max, the blade normaliser of C_MS. Default 6 (the paper's morphospace).
    #[arg(long)]
    pub b_max: Option<usize>,
    /// S_max in mm, the span normaliser of C_MS. Default: the largest span in the CSV.
    #[arg(long)]
    pub s_max_mm: Option<f64>,
    /// Analyse only transfers whose origin is `evolved`.
    #[arg(long)]
    pub evolved_only: bool,
    /// Highest polynomial order considered by the order selection.
    #[arg(long, default_value_t = 4)]
    pub max_order: usize,
    /// Use this polynomial order instead of choosing one by AICc.
    #[arg(long)]
    pub order: Option<usize>,
    /// Directory of wing JSONs named `<label in lower case>.json`, for planforms.
    #[arg(long)]
    pub wings: Option<PathBuf>,
    /// Output directory (created if needed).
    #[arg(long)]
    pub out: PathBuf,
    /// Bootstrap resamples of the fit (its band, order shares, vertex interval); 0 turns
    /// the bootstrap off.
    #[arg(long, default_value_t = analysis::bootstrap::DEFAULT_RESAMPLES)]
    pub bootstrap: usize,
    /// Seed of the bootstrap's resampling.
    #[arg(long, default_value_t = analysis::bootstrap::DEFAULT_SEED)]
    pub bootstrap_seed: u64,
    /// Print gap.json on stdout instead of the summary.
    #[arg(long)]
    pub json: bool,
}

/// Run `flapfarm gap`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let records = transfers::read_csv_path(&args.transfers)?;
    let opts = GapOptions {
        b_max: args.b_max,
        s_max_mm: args.s_max_mm,
        evolved_only: args.evolved_only,
        max_order: args.max_order,
        order: args.order,
        bootstrap: analysis::bootstrap::BootstrapOptions {
            resamples: args.bootstrap,
            seed: args.bootstrap_seed,
        },
    };
    let a = analysis::analyse(&records, &opts)?;
    let csv_dir = args
        .transfers
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let wing_of = |label: &str| -> Option<wing::Wing> {
        let from_column = records
            .iter()
            .find(|r| r.label == label)
            .and_then(|r| r.wing_path.as_ref())
            .map(|p| csv_dir.join(p));
        let from_dir = args
            .wings
            .as_ref()
            .map(|d| d.join(format!("{}.json", label.to_lowercase())));
        let path = from_column.or(from_dir)?;
        let text = std::fs::read_to_string(&path).ok()?;
        match wing::Wing::from_json(&text) {
            Ok(w) => Some(w),
            Err(e) => {
                tracing::warn!("{}: {e}; drawing a nominal planform", path.display());
                None
            }
        }
    };
    output::write_dir(&a, &args.out, wing_of)?;
    let mut out = std::io::stdout().lock();
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&a)?)?;
    } else {
        write!(out, "{}", output::summary(&a))?;
        writeln!(out, "wrote {}", args.out.join("gap.md").display())?;
    }
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}
