//! `flapfarm wing ...`: express a genotype, write a build sheet, check a wing file.
//!
//! Thin wrappers around `wing::morphospace` and `wing::fabrication`: read a file, call
//! the library, print. Every error is one sentence naming the file and the field.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use wing::Wing;
use wing::fabrication::{WireCatalogue, build_sheet};
use wing::metrics::{PAPER_B_MAX, PAPER_S_MAX_M, wing_c_ms};
use wing::morphospace::{Genotype, Morphospace};

/// `flapfarm wing` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Print the wing (JSON) a genotype expresses, twist snapped to stock wire gauges.
    Express(ExpressArgs),
    /// Write a wing's build sheet (Markdown) and 1:1 planform template (SVG).
    BuildSheet(BuildSheetArgs),
    /// Validate a wing file and print its blades, span, area, mass and C_MS.
    Check(CheckArgs),
}

/// Arguments of `flapfarm wing express`.
#[derive(Debug, clap::Args)]
pub struct ExpressArgs {
    /// Genotype file: `{"genes": [...]}`, optionally with `"label"` and `"morphospace"`.
    pub genotype: PathBuf,
    /// Morphospace file (JSON); overrides the genotype file's own. Default: the built-in.
    #[arg(long)]
    pub morphospace: Option<PathBuf>,
    /// Print the continuous phenotype, without snapping twist to wire gauges.
    #[arg(long)]
    pub unsnapped: bool,
}

/// Arguments of `flapfarm wing build-sheet`.
#[derive(Debug, clap::Args)]
pub struct BuildSheetArgs {
    /// Wing file (JSON).
    pub wing: PathBuf,
    /// Directory to write `build-sheet.md` and `planform.svg` into (created if absent).
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `flapfarm wing check`.
#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// Wing file (JSON).
    pub wing: PathBuf,
    /// B_max normaliser of C_MS (the paper's: 6).
    #[arg(long, default_value_t = PAPER_B_MAX)]
    pub b_max: usize,
    /// S_max normaliser of C_MS in metres (the paper's: 0.526).
    #[arg(long, default_value_t = PAPER_S_MAX_M)]
    pub s_max_m: f64,
}

/// Run a `flapfarm wing` subcommand.
pub fn run(cmd: Command) -> anyhow::Result<ExitCode> {
    match cmd {
        Command::Express(a) => express(a),
        Command::BuildSheet(a) => write_build_sheet(a),
        Command::Check(a) => check(a),
    }
}

fn read(path: &Path, what: &str) -> anyhow::Result<String> {
    std::fs::read_to_string(path)
        .with_context(|| format!("cannot read {what} file {}", path.display()))
}

/// A wing-crate error as one sentence with `what` in front. The error's own message
/// already includes its cause, so it is not chained again (that would repeat it).
fn sentence(what: String) -> impl FnOnce(wing::Error) -> anyhow::Error {
    move |e| anyhow::anyhow!("{what}: {e}")
}

fn read_wing(path: &Path) -> anyhow::Result<Wing> {
    let text = read(path, "wing")?;
    Wing::from_json(&text).map_err(sentence(format!("{} is not a valid wing", path.display())))
}

fn express(a: ExpressArgs) -> anyhow::Result<ExitCode> {
    let text = read(&a.genotype, "genotype")?;
    let genotype = Genotype::from_json(&text).map_err(sentence(format!(
        "{} is not a valid genotype",
        a.genotype.display()
    )))?;
    let space = match &a.morphospace {
        Some(p) => Morphospace::from_json(&read(p, "morphospace")?).map_err(sentence(format!(
            "{} is not a valid morphospace",
            p.display()
        )))?,
        None => genotype.morphospace.clone().unwrap_or_default(),
    };
    let expressed = if a.unsnapped {
        space.express_unsnapped(&genotype.genes)
    } else {
        space.express(&genotype.genes)
    };
    let mut wing = expressed.map_err(sentence(format!(
        "the genotype in {} cannot be expressed",
        a.genotype.display()
    )))?;
    wing.label = genotype.label;
    println!("{}", serde_json::to_string_pretty(&wing)?);
    Ok(ExitCode::SUCCESS)
}

fn write_build_sheet(a: BuildSheetArgs) -> anyhow::Result<ExitCode> {
    let wing = read_wing(&a.wing)?;
    let sheet = build_sheet(&wing).map_err(sentence(format!(
        "cannot make a build sheet for {}",
        a.wing.display()
    )))?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create directory {}", a.out.display()))?;
    let md = a.out.join("build-sheet.md");
    let svg = a.out.join("planform.svg");
    std::fs::write(&md, sheet.to_markdown())
        .with_context(|| format!("cannot write {}", md.display()))?;
    std::fs::write(&svg, sheet.to_svg())
        .with_context(|| format!("cannot write {}", svg.display()))?;
    println!("{}", md.display());
    println!("{}", svg.display());
    for note in &sheet.notes {
        eprintln!("note: {note}");
    }
    Ok(ExitCode::SUCCESS)
}

fn check(a: CheckArgs) -> anyhow::Result<ExitCode> {
    let wing = read_wing(&a.wing)?;
    let c = wing_c_ms(&wing, a.b_max, a.s_max_m)
        .map_err(sentence("cannot compute C_MS".to_string()))?;
    let catalogue = WireCatalogue::default();
    let elastic = wing.blades.iter().filter(|b| b.twist.is_some()).count();
    let stock = wing
        .blades
        .iter()
        .filter_map(|b| b.twist.as_ref())
        .filter(|s| catalogue.exact_gauge(s.stiffness_nm_per_rad).is_some())
        .count();
    let label = if wing.label.is_empty() {
        a.wing.display().to_string()
    } else {
        wing.label.clone()
    };
    println!("{label}: valid");
    println!("blades B: {}", wing.blade_count());
    println!("span S: {:.1} mm", wing.span_m() * 1e3);
    println!("area: {:.1} cm²", wing.area_m2() * 1e4);
    println!("mass: {:.3} g", wing.mass_kg() * 1e3);
    println!(
        "C_MS: {c:.3} (B_max {}, S_max {:.0} mm)",
        a.b_max,
        a.s_max_m * 1e3
    );
    println!(
        "twist joints: {elastic} elastic ({stock} on stock wire gauges), {} rigid",
        wing.blade_count() - elastic
    );
    Ok(ExitCode::SUCCESS)
}
