//! `flapfarm report`: every figure and table of one campaign and its transfers, from the
//! store.
//!
//! [`gather`] reads (through the documented views) the campaign summary, the final
//! front (`latest_front`), the hypervolume curve (`hypervolume_by_generation`), the
//! transfer selection, and the transfers (`transfer_gap`), and runs the gap analysis on
//! the measured ones; [`write_dir`] writes `report.md`, `report.json`, Fig. 1c, the
//! hypervolume curve, Fig. 4, Table II and the planform thumbnails.
//!
//! Transfer labels: evolved transfers are labelled `EV-A`, `EV-B`, … in ascending C_MS
//! of their source designs (ties by generation, index) — the paper's naming and the
//! same labels [`super::select`] gives when the transferred designs are its picks (the
//! label a bench-agent stored is kept beside it as `submitted_label`); a hand design
//! keeps the label it was submitted with, else its wing's. When a design was measured more than once, the
//! latest measurement enters the analysis. Emulated results are labelled "emulated" in
//! Table II and in every caption.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::error::{Error, Result};
use eval::{ProblemConfig, WingObjective};
use store::{
    CampaignId, CampaignStats, HypervolumeRow, LatestFrontRow, Store, TransferGapRow,
    TransferStatus,
};

use super::campaign::{self, CampaignSelection, StoredCampaign, grams_of_newtons};
use super::magnitudes::Magnitudes;
use super::output::slug;
use super::planform::{self, Planform};
use super::plots::{self, FrontFigure, FrontPoint};
use super::transfers::{self, Normalisers, TransferRecord};
use super::{GapAnalysis, GapOptions, formula, tables};

/// Options of [`gather`].
#[derive(Debug, Clone, PartialEq)]
pub struct ReportOptions {
    /// k of the transfer selection shown (and marked when nothing is transferred yet).
    pub k: usize,
    /// Highest polynomial order of the gap fit.
    pub max_order: usize,
    /// Hand-design transfers (stored with no campaign) to include beside the
    /// campaign's own.
    pub hand: HandTransfers,
}

/// Which campaign-less (hand-design) transfers a report includes.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum HandTransfers {
    /// None (default).
    #[default]
    None,
    /// Every transfer of no campaign in the store.
    All,
    /// These transfer ids (each must be a transfer of no campaign).
    Ids(Vec<i64>),
}

impl Default for ReportOptions {
    fn default() -> Self {
        ReportOptions {
            k: 13,
            max_order: 4,
            hand: HandTransfers::None,
        }
    }
}

/// The campaign part of a report.
#[derive(Debug, Clone, Serialize)]
pub struct CampaignSummary {
    /// Its id.
    pub id: i64,
    /// Its name.
    pub name: String,
    /// Its status.
    pub status: String,
    /// Seed of every random stream.
    pub seed: u64,
    /// Simulator version/config hash.
    pub sim_version: String,
    /// Submission time.
    pub created_at: String,
    /// When it finished, if it did.
    pub finished_at: Option<String>,
    /// Problem: `wing` or the test problem's name.
    pub problem: String,
    /// Objective names with units, in order.
    pub objectives: Vec<String>,
    /// Population size.
    pub population_size: usize,
    /// Generations configured.
    pub generations: u64,
    /// Run statistics.
    pub stats: CampaignStats,
    /// The config as submitted.
    pub config_toml: String,
}

/// A transfer as the report shows it.
#[derive(Debug, Clone, Serialize)]
pub struct ReportTransfer {
    /// Its label (see the module docs).
    pub label: String,
    /// `evolved` or `hand`.
    pub origin: String,
    /// Whether it enters the analysis (measured, and the latest measurement of its
    /// design).
    pub analysed: bool,
    /// The store's row.
    #[serde(flatten)]
    pub row: TransferGapRow,
}

/// Everything of a report, as `report.json` holds it.
#[derive(Debug, Clone, Serialize)]
pub struct CampaignReport {
    /// The campaign.
    pub campaign: CampaignSummary,
    /// The final front, exactly the `latest_front` view's rows.
    pub front: Vec<LatestFrontRow>,
    /// The hypervolume curve, exactly the `hypervolume_by_generation` view's rows.
    pub hypervolume: Vec<HypervolumeRow>,
    /// The transfer selection of the final front (`None` with `selection_note` if
    /// there is none).
    pub selection: Option<CampaignSelection>,
    /// Why there is no selection, if so.
    pub selection_note: Option<String>,
    /// The campaign's transfers, every status.
    pub transfers: Vec<ReportTransfer>,
    /// The normalisers of C_MS and STR used for Table II and Fig. 4 (`None` with no
    /// measured transfer).
    pub normalisers: Option<Normalisers>,
    /// Whether any analysed result comes from the emulated rig.
    pub any_emulated: bool,
    /// The gap analysis (`None` with `gap_note` when there are too few transfers).
    pub gap: Option<GapAnalysis>,
    /// Why there is no gap analysis, if so.
    pub gap_note: Option<String>,
    /// A wing campaign's absolute figures against the paper's.
    pub magnitudes: Option<Magnitudes>,
    /// A guided campaign's rig rounds (empty for an open-loop one).
    pub guided_rounds: Vec<crate::guided::RoundReport>,
}

impl CampaignReport {
    /// The transfers that enter the analysis.
    pub fn analysed(&self) -> impl Iterator<Item = &ReportTransfer> {
        self.transfers.iter().filter(|t| t.analysed)
    }
}

fn objective_names(config: &eval::CampaignConfig) -> Vec<String> {
    match &config.problem {
        ProblemConfig::Wing(w) => w.objectives.iter().map(|o| o.name().to_string()).collect(),
        ProblemConfig::Test { .. } => Vec::new(),
        ProblemConfig::External(p) => p.objectives.iter().map(|o| o.name.clone()).collect(),
    }
}

/// Label and analyse the transfers (see the module docs).
fn label_transfers(rows: Vec<TransferGapRow>, front: &[LatestFrontRow]) -> Vec<ReportTransfer> {
    // Evolved sources in ascending C_MS, ties by (generation, index).
    let mut sources: Vec<((u32, u32), f64)> = Vec::new();
    for r in &rows {
        if let Some(s) = r.source
            && !sources.iter().any(|(k, _)| *k == s)
        {
            let c = r
                .c_ms
                .or_else(|| {
                    front
                        .iter()
                        .find(|f| (f.member_generation, f.member_idx) == s)
                        .and_then(|f| f.c_ms)
                })
                .unwrap_or(f64::INFINITY);
            sources.push((s, c));
        }
    }
    sources.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    let label_of: BTreeMap<(u32, u32), String> = sources
        .iter()
        .enumerate()
        .map(|(i, (k, _))| (*k, super::select::label(i)))
        .collect();
    // The latest measured transfer of each design.
    let mut latest: BTreeMap<String, i64> = BTreeMap::new();
    let mut out: Vec<ReportTransfer> = rows
        .into_iter()
        .map(|r| {
            let (label, origin) = match r.source {
                Some(s) => (label_of[&s].clone(), "evolved"),
                None => {
                    let l = r
                        .submitted_label
                        .as_deref()
                        .or_else(|| r.design_wing.get("label").and_then(|v| v.as_str()))
                        .filter(|s| !s.trim().is_empty())
                        .map(str::to_string)
                        .unwrap_or_else(|| format!("HAND-{}", r.transfer_id));
                    (l, "hand")
                }
            };
            let measured = r.status == TransferStatus::Measured
                && r.l_r_n.is_some()
                && r.blades.is_some()
                && r.span_m.is_some();
            if measured {
                let e = latest.entry(label.clone()).or_insert(r.transfer_id);
                *e = (*e).max(r.transfer_id);
            }
            ReportTransfer {
                label,
                origin: origin.to_string(),
                analysed: false,
                row: r,
            }
        })
        .collect();
    for t in &mut out {
        t.analysed = latest.get(&t.label) == Some(&t.row.transfer_id);
    }
    out
}

fn record_of(t: &ReportTransfer) -> Option<TransferRecord> {
    Some(TransferRecord {
        label: t.label.clone(),
        origin: t.origin.clone(),
        blades: t.row.blades? as usize,
        span_mm: t.row.span_m? * 1000.0,
        lift_sim_g: grams_of_newtons(t.row.l_s_n),
        lift_real_g: grams_of_newtons(t.row.l_r_n?),
        lift_real_sd_g: t.row.l_r_sd_n.map(grams_of_newtons),
        c_ms_given: t.row.c_ms,
        str_given: t.row.str_gap,
        wing_path: None,
    })
}

/// Give a transfer the analysis' STR: L_max is the largest L_S of every design in the
/// analysis, hand designs included (the paper's definition), so the report's Transfers
/// table, Table II, Fig. 4 and `report.json` show one STR per transfer.
fn one_str(row: &mut TransferGapRow, n: &Normalisers) {
    let l_max_n = n.l_max_g / grams_of_newtons(1.0);
    row.l_max_n = Some(l_max_n);
    row.str_gap = row.l_r_n.map(|l_r| (l_r - row.l_s_n) / l_max_n);
}

/// Read everything of campaign `id` and analyse its transfers.
pub async fn gather(store: &Store, id: CampaignId, opts: &ReportOptions) -> Result<CampaignReport> {
    let sc = StoredCampaign::load(store, id).await?;
    let stats = store.campaign_stats(id).await?;
    let front = store.latest_front_rows(id).await?;
    let hypervolume = store.hypervolume_rows(id).await?;
    let cfg = &sc.config;
    let summary = CampaignSummary {
        id: id.0,
        name: sc.row.name.clone(),
        status: sc.row.status.to_string(),
        seed: sc.row.seed,
        sim_version: sc.row.sim_version.clone(),
        created_at: sc.row.created_at.clone(),
        finished_at: sc.row.finished_at.clone(),
        problem: match &cfg.problem {
            ProblemConfig::Wing(_) => "wing".to_string(),
            ProblemConfig::Test { name, .. } => name.clone(),
            ProblemConfig::External(p) => p.name.clone(),
        },
        objectives: objective_names(cfg),
        population_size: cfg.nsga.population_size,
        generations: cfg.nsga.generations,
        stats,
        config_toml: sc.row.config_toml.clone(),
    };
    let wing = sc.wing().ok();
    let (selection, selection_note) = match (wing, front.is_empty()) {
        (None, _) => (
            None,
            Some("not a wing campaign: nothing to transfer".to_string()),
        ),
        (Some(_), true) => (
            None,
            Some("no generation has completed: there is no front yet".to_string()),
        ),
        (Some(_), false) => match campaign::selection(store, id, opts.k).await {
            Ok((s, _)) => (Some(s), None),
            Err(e) => (None, Some(e.to_string())),
        },
    };
    let TransferSection {
        transfers,
        normalisers,
        any_emulated,
        gap,
        gap_note,
    } = transfer_section(store, &sc, &front, opts).await?;
    let magnitudes = sc
        .wing()
        .ok()
        .map(|w| crate::magnitudes::compare(&front, &transfers, &w.morphospace));
    let guided_rounds = crate::guided::rounds(&store.guided_rounds(id).await?);
    Ok(CampaignReport {
        guided_rounds,
        campaign: summary,
        magnitudes,
        front,
        hypervolume,
        selection,
        selection_note,
        transfers,
        normalisers,
        any_emulated,
        gap,
        gap_note,
    })
}

/// The transfers part of a report: the campaign's transfers (and the hand designs
/// `opts` names) labelled, with one STR, and the gap analysis of the measured ones.
#[derive(Debug, Clone, Serialize)]
pub struct TransferSection {
    /// The transfers, every status.
    pub transfers: Vec<ReportTransfer>,
    /// The normalisers of C_MS and STR (`None` with no measured transfer).
    pub normalisers: Option<Normalisers>,
    /// Whether any analysed result comes from the emulated rig.
    pub any_emulated: bool,
    /// The gap analysis (`None` with `gap_note` when there are too few transfers).
    pub gap: Option<GapAnalysis>,
    /// Why there is no gap analysis, if so.
    pub gap_note: Option<String>,
}

/// The [`TransferSection`] of campaign `sc` whose latest front is `front`: reads only
/// the transfers, so it stays cheap however many evaluations the campaign has.
pub async fn transfer_section(
    store: &Store,
    sc: &StoredCampaign,
    front: &[LatestFrontRow],
    opts: &ReportOptions,
) -> Result<TransferSection> {
    let id = sc.row.id;
    let wing = sc.wing().ok();
    let mut rows = store.campaign_transfers(Some(id)).await?;
    match &opts.hand {
        HandTransfers::None => {}
        HandTransfers::All => rows.extend(store.campaign_transfers(None).await?),
        HandTransfers::Ids(ids) => {
            let hand = store.campaign_transfers(None).await?;
            for want in ids {
                let row = hand.iter().find(|r| r.transfer_id == *want).ok_or_else(|| {
                    Error::invalid(
                        "hand transfer",
                        format!("transfer {want} is not a hand-design transfer (one of no campaign) in the store"),
                    )
                })?;
                if !rows.iter().any(|r| r.transfer_id == *want) {
                    rows.push(row.clone());
                }
            }
        }
    }
    rows.sort_by_key(|r| r.transfer_id);
    let mut transfers = label_transfers(rows, front);
    let any_emulated = transfers
        .iter()
        .any(|t| t.analysed && t.row.emulated == Some(true));
    let records: Vec<TransferRecord> = transfers
        .iter()
        .filter(|t| t.analysed)
        .filter_map(record_of)
        .collect();
    let (b_max, s_max_mm) = match wing {
        Some(w) => (
            Some(w.morphospace.b_max),
            Some(w.morphospace.span_max_m * 1000.0),
        ),
        None => (None, None),
    };
    let normalisers = if records.is_empty() {
        None
    } else {
        Normalisers::for_records(&records, b_max, s_max_mm).ok()
    };
    if let Some(n) = &normalisers {
        for t in &mut transfers {
            one_str(&mut t.row, n);
        }
    }
    let (gap, gap_note) = if records.is_empty() {
        (
            None,
            Some(
                "no measured transfers yet: Table II and Fig. 4 need designs built and \
                 measured (see `flapfarm transfer submit`)"
                    .to_string(),
            ),
        )
    } else {
        let gopts = GapOptions {
            b_max,
            s_max_mm,
            max_order: opts.max_order,
            ..GapOptions::default()
        };
        match super::analyse(&records, &gopts) {
            Ok(a) => (Some(a), None),
            Err(e) => (
                None,
                Some(format!(
                    "{} measured transfer{}: too few for the gap fit ({e}); Table II is shown, \
                     Fig. 4 is not drawn",
                    records.len(),
                    if records.len() == 1 { "" } else { "s" }
                )),
            ),
        }
    };
    Ok(TransferSection {
        transfers,
        normalisers,
        any_emulated,
        gap,
        gap_note,
    })
}

/// Table II of the analysed transfers of `transfers` under `norm`, each row saying where
/// it was measured; `planform(label)` gives each thumbnail's file.
pub fn table2_rows(
    transfers: &[ReportTransfer],
    norm: &Normalisers,
    planform: impl Fn(&str) -> Option<String>,
) -> Result<Vec<tables::Table2Row>> {
    let measured_on = |t: &ReportTransfer| match t.row.emulated {
        Some(true) => "emulated".to_string(),
        _ => format!("{} (physical rig)", t.row.rig),
    };
    let analysed: Vec<&ReportTransfer> = transfers.iter().filter(|t| t.analysed).collect();
    let records: Vec<TransferRecord> = analysed.iter().filter_map(|t| record_of(t)).collect();
    let computed = transfers::compute(&records, norm)?;
    let mut rows = tables::table2(&computed, planform);
    for row in &mut rows {
        row.measured_on = analysed
            .iter()
            .find(|t| t.label == row.label)
            .map(|t| measured_on(t));
    }
    Ok(rows)
}

/// What [`write_dir`] wrote, paths relative to the output directory.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReportFiles {
    /// `report.md`.
    pub markdown: PathBuf,
    /// `report.json`.
    pub json: PathBuf,
    /// Fig. 1c (SVG, PNG), if the campaign has a wing front.
    pub fig1c: Option<(PathBuf, PathBuf)>,
    /// The hypervolume curve (SVG, PNG), if any generation has a hypervolume.
    pub hypervolume: Option<(PathBuf, PathBuf)>,
    /// Fig. 4 (SVG, PNG), if the gap was fitted.
    pub fig4: Option<(PathBuf, PathBuf)>,
    /// Table II (Markdown, CSV), if any transfer was measured.
    pub table2: Option<(PathBuf, PathBuf)>,
    /// Planform PNG per label.
    pub planforms: BTreeMap<String, PathBuf>,
}

fn io_err(path: &Path, e: std::io::Error) -> Error {
    Error::invalid("output", format!("cannot write {}: {e}", path.display()))
}

fn unit_of(name: &str) -> &'static str {
    if name.ends_with("_nm") {
        "N·m"
    } else if name.ends_with("_w") {
        "W"
    } else if name.ends_with("_n") {
        "N"
    } else {
        "–"
    }
}

fn cost_of(objective: WingObjective, r: &LatestFrontRow) -> Option<f64> {
    match objective {
        WingObjective::Power => r.power_mean_w,
        WingObjective::PeakTorque => r.peak_torque_nm,
        WingObjective::Lift => r.lift_mean_n,
    }
}

fn cost_label(objective: WingObjective) -> &'static str {
    match objective {
        WingObjective::Power => "mean drive power (W)",
        WingObjective::PeakTorque => "peak drive torque (N·m)",
        WingObjective::Lift => "mean lift (N)",
    }
}

const EMULATED_NOTE: &str = "L_R comes from the **emulated rig** (a model of the force rig, \
    not a physical measurement); read STR as a test of the pipeline, not as a reality gap.";

/// Write the report of `r` into `dir` (created if needed).
pub fn write_dir(r: &CampaignReport, dir: &Path, config: &ProblemConfig) -> Result<ReportFiles> {
    std::fs::create_dir_all(dir.join("planforms")).map_err(|e| io_err(dir, e))?;
    let fig1c = write_fig1c(r, dir, config)?;
    let hypervolume = write_hypervolume(r, dir)?;
    let table2 = write_table2(r, dir)?;
    let fig4 = write_fig4(r, dir)?;
    let files = ReportFiles {
        markdown: PathBuf::from("report.md"),
        json: PathBuf::from("report.json"),
        fig1c: fig1c.files.map(|f| relative(dir, f)),
        hypervolume: hypervolume.files.map(|f| relative(dir, f)),
        fig4: fig4.map(|f| relative(dir, f)),
        table2: table2.files,
        planforms: table2.planforms,
    };
    write_json(r, &files, dir)?;
    let md = markdown(
        r,
        &files,
        &Captions {
            table_md: &table2.markdown,
            fig1c_note: fig1c.note.as_deref(),
            fig1c_marked: &fig1c.marked_what,
            hv_label: &hypervolume.label,
        },
    );
    std::fs::write(dir.join("report.md"), md).map_err(|e| io_err(&dir.join("report.md"), e))?;
    Ok(files)
}

/// A figure's (SVG, PNG) paths relative to the output directory.
fn relative(dir: &Path, (a, b): (PathBuf, PathBuf)) -> (PathBuf, PathBuf) {
    let rel = |p: &Path| p.strip_prefix(dir).unwrap_or(p).to_path_buf();
    (rel(&a), rel(&b))
}

/// Fig. 1c as written: its files, or why there are none, and what its rings mark.
struct Fig1c {
    files: Option<(PathBuf, PathBuf)>,
    note: Option<String>,
    marked_what: String,
}

/// Draw Fig. 1c, the final front, its transferred (else selected) designs ringed.
fn write_fig1c(r: &CampaignReport, dir: &Path, config: &ProblemConfig) -> Result<Fig1c> {
    let ProblemConfig::Wing(w) = config else {
        return Ok(Fig1c {
            files: None,
            note: Some("not a wing campaign: no lift/power front to draw".to_string()),
            marked_what: String::new(),
        });
    };
    let cost_obj = w
        .objectives
        .iter()
        .copied()
        .find(|o| *o != WingObjective::Lift)
        .unwrap_or(WingObjective::Power);
    let mut pts = Vec::new();
    let mut keys = Vec::new();
    for m in &r.front {
        if let (Some(l), Some(c), Some(cms)) = (m.lift_mean_n, cost_of(cost_obj, m), m.c_ms) {
            pts.push(FrontPoint {
                lift_g: grams_of_newtons(l),
                cost: c,
                c_ms: cms,
            });
            keys.push((m.member_generation, m.member_idx));
        }
    }
    let marks = fig1c_marks(r, &keys);
    if pts.is_empty() {
        return Ok(Fig1c {
            files: None,
            note: Some("the final front has no evaluated member to plot".to_string()),
            marked_what: marks.what,
        });
    }
    let files = plots::front_marked(
        &FrontFigure {
            points: &pts,
            cost_label: cost_label(cost_obj),
            marked: &marks.marked,
            marked_legend: &marks.legend,
        },
        &dir.join("fig1c_front"),
    )?;
    Ok(Fig1c {
        files: Some(files),
        note: None,
        marked_what: marks.what,
    })
}

/// The designs Fig. 1c rings: (position among the plotted points, label), their legend
/// and what the caption says of them.
struct Fig1cMarks {
    marked: Vec<(usize, String)>,
    legend: String,
    what: String,
}

/// The transferred designs on the front, else the ones selected for transfer; `keys`
/// are the plotted points' (generation, index).
fn fig1c_marks(r: &CampaignReport, keys: &[(u32, u32)]) -> Fig1cMarks {
    let mut transferred: Vec<(usize, String)> = Vec::new();
    for t in &r.transfers {
        if let Some(s) = t.row.source
            && let Some(i) = keys.iter().position(|k| *k == s)
            && !transferred.iter().any(|(j, _)| *j == i)
        {
            transferred.push((i, t.label.clone()));
        }
    }
    if !transferred.is_empty() {
        let what = format!(
            "ringed: the {} transferred designs on this front{}",
            transferred.len(),
            if r.any_emulated {
                " (measured on the emulated rig)"
            } else {
                ""
            }
        );
        let legend = if r.any_emulated {
            "transferred (emulated rig)".to_string()
        } else {
            "transferred".to_string()
        };
        return Fig1cMarks {
            marked: transferred,
            legend,
            what,
        };
    }
    let Some(s) = &r.selection else {
        return Fig1cMarks {
            marked: Vec::new(),
            legend: String::new(),
            what: String::new(),
        };
    };
    let marked: Vec<(usize, String)> = s
        .selection
        .picks
        .iter()
        .filter_map(|p| {
            keys.iter()
                .position(|k| *k == (p.design.generation, p.design.index))
                .map(|i| (i, p.label.clone()))
        })
        .collect();
    Fig1cMarks {
        what: format!(
            "ringed: the {} designs selected for transfer (none transferred yet)",
            marked.len()
        ),
        legend: format!("selected for transfer (k = {})", s.selection.k_requested),
        marked,
    }
}

/// The hypervolume curve as written: its files (if any generation has a hypervolume)
/// and its axis label.
struct HypervolumeFigure {
    files: Option<(PathBuf, PathBuf)>,
    label: String,
}

/// Draw the hypervolume of each generation's front.
fn write_hypervolume(r: &CampaignReport, dir: &Path) -> Result<HypervolumeFigure> {
    let hv: Vec<(u64, f64)> = r
        .hypervolume
        .iter()
        .filter_map(|h| h.hypervolume.map(|v| (u64::from(h.generation), v)))
        .collect();
    let hv_unit = r
        .campaign
        .objectives
        .iter()
        .map(|n| unit_of(n))
        .collect::<Vec<_>>()
        .join("·");
    let label = if hv_unit.is_empty() {
        "hypervolume (–)".to_string()
    } else {
        format!("hypervolume ({hv_unit})")
    };
    let files = if hv.is_empty() {
        None
    } else {
        Some(plots::hypervolume(&hv, &label, &dir.join("hypervolume"))?)
    };
    Ok(HypervolumeFigure { files, label })
}

/// Table II as written: its files (Markdown, CSV) and Markdown text, empty without
/// measured transfers, and the planform thumbnail of each analysed transfer.
struct Table2 {
    files: Option<(PathBuf, PathBuf)>,
    markdown: String,
    planforms: BTreeMap<String, PathBuf>,
}

/// Write Table II of the analysed transfers and their planform thumbnails.
fn write_table2(r: &CampaignReport, dir: &Path) -> Result<Table2> {
    let mut planforms = BTreeMap::new();
    let Some(norm) = &r.normalisers else {
        return Ok(Table2 {
            files: None,
            markdown: String::new(),
            planforms,
        });
    };
    let analysed: Vec<&ReportTransfer> = r.analysed().collect();
    for t in &analysed {
        let p = match serde_json::from_value::<wing::Wing>(t.row.design_wing.clone()) {
            Ok(w) => Planform::of_wing(&w),
            Err(_) => match (t.row.blades, t.row.span_m) {
                (Some(b), Some(s)) => Planform::nominal(b as usize, s * 1000.0),
                _ => continue,
            },
        };
        let stem = PathBuf::from("planforms").join(slug(&t.label));
        planform::thumbnail(&p, &dir.join(&stem))?;
        planforms.insert(t.label.clone(), stem.with_extension("png"));
    }
    let rows = table2_rows(&r.transfers, norm, |l| {
        planforms.get(l).map(|p| p.display().to_string())
    })?;
    let markdown = tables::markdown(&rows);
    let csv = tables::csv(&rows)?;
    std::fs::write(dir.join("table2.md"), &markdown)
        .map_err(|e| io_err(&dir.join("table2.md"), e))?;
    std::fs::write(dir.join("table2.csv"), &csv).map_err(|e| io_err(&dir.join("table2.csv"), e))?;
    Ok(Table2 {
        files: Some((PathBuf::from("table2.md"), PathBuf::from("table2.csv"))),
        markdown,
        planforms,
    })
}

/// Draw Fig. 4, STR vs C_MS with the gap fit, if the gap was fitted.
fn write_fig4(r: &CampaignReport, dir: &Path) -> Result<Option<(PathBuf, PathBuf)>> {
    let Some(a) = &r.gap else {
        return Ok(None);
    };
    let legend = if r.any_emulated {
        "transfer (emulated rig)"
    } else {
        "transfer"
    };
    Ok(Some(plots::fig4_labelled(
        a,
        legend,
        &dir.join("fig4_str_vs_cms"),
    )?))
}

/// Write `report.json`: the report and the files written.
fn write_json(r: &CampaignReport, files: &ReportFiles, dir: &Path) -> Result<()> {
    let json = serde_json::to_string_pretty(&ReportJson { report: r, files })
        .map_err(|e| Error::invalid("report.json", e.to_string()))?;
    std::fs::write(dir.join("report.json"), json).map_err(|e| io_err(&dir.join("report.json"), e))
}

#[derive(Serialize)]
struct ReportJson<'a> {
    #[serde(flatten)]
    report: &'a CampaignReport,
    files: &'a ReportFiles,
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".to_string(), |v| format!("{v:.digits$}"))
}

fn duration(s: f64) -> String {
    if s >= 3600.0 {
        format!(
            "{:.0} h {:02.0} min",
            (s / 3600.0).floor(),
            (s % 3600.0) / 60.0
        )
    } else if s >= 60.0 {
        format!("{:.0} min {:02.0} s", (s / 60.0).floor(), s % 60.0)
    } else {
        format!("{s:.1} s")
    }
}

/// What the report's Markdown says of the files [`write_dir`] wrote beside it.
struct Captions<'a> {
    /// Table II as Markdown, empty without measured transfers.
    table_md: &'a str,
    /// Why Fig. 1c was not drawn, if so.
    fig1c_note: Option<&'a str>,
    /// What Fig. 1c's rings mark, empty if nothing.
    fig1c_marked: &'a str,
    /// The hypervolume curve's axis label.
    hv_label: &'a str,
}

/// `report.md`: a section each.
fn markdown(r: &CampaignReport, f: &ReportFiles, captions: &Captions<'_>) -> String {
    let mut s = String::new();
    summary_section(&mut s, r);
    fig1c_section(&mut s, r, f, captions);
    hypervolume_section(&mut s, r, f, captions.hv_label);
    guided_section(&mut s, r);
    selection_section(&mut s, r);
    transfers_section(&mut s, r);
    hand_designs_section(&mut s, r);
    mechanisms_section(&mut s, r);
    magnitudes_section(&mut s, r);
    table2_section(&mut s, r, captions.table_md);
    fig4_section(&mut s, r, f);
    s
}

/// The campaign's summary table and its config.
fn summary_section(s: &mut String, r: &CampaignReport) {
    let c = &r.campaign;
    let st = &c.stats;
    let _ = writeln!(s, "# Campaign {} — {}\n", c.id, c.name);
    s.push_str("## Summary\n\n| | |\n| --- | --- |\n");
    let mut row = |k: &str, v: String| {
        let _ = writeln!(s, "| {k} | {v} |");
    };
    row("status", c.status.clone());
    row("problem", c.problem.clone());
    row("objectives", c.objectives.join(", "));
    row("seed", c.seed.to_string());
    row("simulator version", format!("`{}`", c.sim_version));
    row(
        "population × generations",
        format!("{} × {}", c.population_size, c.generations),
    );
    row(
        "generations completed",
        st.generations_completed.to_string(),
    );
    row(
        "evaluations",
        format!("{} ok, {} failed", st.evaluations_ok, st.evaluations_failed),
    );
    row(
        "wall time",
        st.elapsed_s.map_or("–".to_string(), |e| {
            format!("{} (first generation start → last completion)", duration(e))
        }),
    );
    row(
        "simulation time",
        format!("{} (sum over evaluations)", duration(st.simulation_time_s)),
    );
    row("created", c.created_at.clone());
    row("finished", c.finished_at.clone().unwrap_or("–".to_string()));
    row("final front", format!("{} designs", r.front.len()));
    row(
        "final hypervolume",
        fmt_opt(r.hypervolume.last().and_then(|h| h.hypervolume), 6),
    );
    let _ = writeln!(
        s,
        "\n<details><summary>config</summary>\n\n```toml\n{}\n```\n</details>\n",
        c.config_toml.trim_end()
    );
}

/// Fig. 1c, the final front, or why it is missing.
fn fig1c_section(s: &mut String, r: &CampaignReport, f: &ReportFiles, captions: &Captions<'_>) {
    let (fig1c_note, fig1c_marked) = (captions.fig1c_note, captions.fig1c_marked);
    s.push_str("## Fig. 1c — final non-dominated front\n\n");
    match (&f.fig1c, fig1c_note) {
        (Some((_, png)), _) => {
            let _ = writeln!(
                s,
                "![Final front]({})\n\n*Simulated mean lift vs the cost objective of the {} \
                 designs of the final front (generation {}), coloured by C_MS; {}.*\n",
                png.display(),
                r.front.len(),
                r.front.first().map_or(0, |m| m.generation),
                if fig1c_marked.is_empty() {
                    "no design selected"
                } else {
                    fig1c_marked
                }
            );
        }
        (None, Some(n)) => {
            let _ = writeln!(s, "_No figure: {n}._\n");
        }
        (None, None) => {}
    }
}

/// The hypervolume curve.
fn hypervolume_section(s: &mut String, r: &CampaignReport, f: &ReportFiles, hv_label: &str) {
    s.push_str("## Hypervolume per generation\n\n");
    match &f.hypervolume {
        Some((_, png)) => {
            let _ = writeln!(
                s,
                "![Hypervolume]({})\n\n*{} of each generation's front, from \
                 `hypervolume_by_generation` ({} generations).*\n",
                png.display(),
                hv_label,
                r.hypervolume.len()
            );
        }
        None => s.push_str("_No generation has a hypervolume yet._\n\n"),
    }
}

/// The transfer selection of the final front, or why there is none.
fn selection_section(s: &mut String, r: &CampaignReport) {
    s.push_str("## Transfer selection\n\n");
    match (&r.selection, &r.selection_note) {
        (Some(sel), _) => {
            let x = &sel.selection;
            let _ = writeln!(
                s,
                "k = {} designs of the {}-design front (generation {}), maximin in normalised \
                 (C_MS, L_S) space starting from the extremes; smallest normalised distance \
                 between picks {}.{}\n",
                x.k_requested,
                x.front_size,
                sel.front_generation.unwrap_or(0),
                fmt_opt(x.min_pairwise_distance, 3),
                x.note.as_ref().map_or(String::new(), |n| format!(" {n}."))
            );
            s.push_str(
                "| label | generation | index | B | S (mm) | C_MS | L_S (g) |\n\
                 | --- | ---: | ---: | ---: | ---: | ---: | ---: |\n",
            );
            for p in &x.picks {
                let d = &p.design;
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} | {:.3} | {:.2} |",
                    p.label,
                    d.generation,
                    d.index,
                    d.blades.map_or("–".to_string(), |b| b.to_string()),
                    d.span_m
                        .map_or("–".to_string(), |v| format!("{:.0}", v * 1000.0)),
                    d.c_ms,
                    grams_of_newtons(d.lift_n)
                );
            }
            s.push('\n');
        }
        (None, Some(n)) => {
            let _ = writeln!(s, "_No selection: {n}._\n");
        }
        (None, None) => {}
    }
}

/// Every transfer of the campaign, whatever its status.
fn transfers_section(s: &mut String, r: &CampaignReport) {
    s.push_str("## Transfers\n\n");
    if r.transfers.is_empty() {
        s.push_str("_No transfers of this campaign in the store._\n\n");
    } else {
        s.push_str(
            "| id | label | design | rig | status | measured on | L_S (g) | L_R (g) | STR | in analysis |\n\
             | ---: | --- | --- | --- | --- | --- | ---: | ---: | ---: | --- |\n",
        );
        for t in &r.transfers {
            let x = &t.row;
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {}{} | {} | {:.2} | {} | {} | {} |",
                x.transfer_id,
                t.label,
                x.source
                    .map_or("hand".to_string(), |(g, i)| format!("{g}/{i}")),
                x.rig,
                x.status,
                x.reason
                    .as_ref()
                    .map_or(String::new(), |r| format!(" ({r})")),
                match x.emulated {
                    Some(true) => "emulated",
                    Some(false) => "physical rig",
                    None => "–",
                },
                grams_of_newtons(x.l_s_n),
                fmt_opt(x.l_r_n.map(grams_of_newtons), 2),
                fmt_opt(x.str_gap, 3),
                if t.analysed { "yes" } else { "no" }
            );
        }
        s.push('\n');
    }
}

/// The paper's hand designs as its Table II gives them: label, simulated lift L_S,
/// measured lift L_R and the sd of L_R, all in grams-force (also in
/// `examples/transfers/paper_table2.csv`).
pub const PAPER_HAND_DESIGNS: [(&str, f64, f64, f64); 3] = [
    ("MIN", 0.0, 0.0, 0.1),
    ("CD-A", 0.0, -0.5, 0.2),
    ("CD-B", 3.8, 6.4, 0.1),
];

/// The emulated rig's per-mechanism breakdown of one transfer, as the agent delivers it
/// (`transfers.mechanisms_json`): mean lifts in N with each mechanism off in turn.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
struct Mechanisms {
    all_n: f64,
    no_wake_memory_n: f64,
    no_camber_n: f64,
    no_friction_n: f64,
    no_actuator_n: f64,
    no_span_correction_n: f64,
    no_induced_inflow_n: f64,
    commanded_amplitude_rad: f64,
    achieved_amplitude_rad: f64,
    saturation_fraction: f64,
}

impl Mechanisms {
    /// (name, all − without it, g) for each mechanism.
    fn contributions_g(&self) -> [(&'static str, f64); 6] {
        let c = |without: f64| grams_of_newtons(self.all_n - without);
        [
            ("wake memory", c(self.no_wake_memory_n)),
            ("membrane camber", c(self.no_camber_n)),
            ("friction", c(self.no_friction_n)),
            ("actuator", c(self.no_actuator_n)),
            ("finite-span lift slope", c(self.no_span_correction_n)),
            ("induced inflow", c(self.no_induced_inflow_n)),
        ]
    }

    /// What moves the rig's lift away from the simulator's L_S most, in words: the
    /// switchable mechanism with the largest effect, or the rest of the rig's model
    /// (its unsteady strips, rib dynamics and build) when that part, the gap the
    /// mechanisms leave unexplained, is larger. Effects under [`NEGLIGIBLE_G`] are none.
    fn largest(&self, l_s_n: f64) -> String {
        let contributions = self.contributions_g();
        let explained: f64 = contributions.iter().map(|c| c.1).sum();
        let structural = grams_of_newtons(self.all_n - l_s_n) - explained;
        let (name, g) = contributions
            .into_iter()
            .chain([("the rest of the rig's model", structural)])
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
            .unwrap_or(("none", 0.0));
        if g.abs() < NEGLIGIBLE_G {
            return format!("none above {NEGLIGIBLE_G} g");
        }
        let mut text = format!("{name} ({g:+.2} g)");
        if name == "actuator" {
            let _ = write!(
                text,
                ": reached ±{:.0}° of ±{:.0}°, at its current limit {:.0} % of the time",
                self.achieved_amplitude_rad.to_degrees(),
                self.commanded_amplitude_rad.to_degrees(),
                self.saturation_fraction * 100.0
            );
        }
        text
    }
}

/// An effect on lift smaller than this is shown as none, g: a Nano17's Fz resolution
/// (1/320 N ≈ 0.3 g) averaged over a run is about a tenth of it.
const NEGLIGIBLE_G: f64 = 0.05;

/// Per analysed transfer with a breakdown: what each mechanism of the emulated rig's
/// physics adds to its lift (the lift with everything on minus the lift without it),
/// and the largest, so the report names why L_R departs from L_S design by design.
fn mechanisms_section(s: &mut String, r: &CampaignReport) {
    let rows: Vec<(&ReportTransfer, Mechanisms)> = r
        .analysed()
        .filter_map(|t| {
            let m = serde_json::from_value(t.row.mechanisms.clone()?).ok()?;
            Some((t, m))
        })
        .collect();
    if rows.is_empty() {
        return;
    }
    s.push_str(
        "## Why reality differs, design by design\n\nThe emulated rig's physics run again on \
         the same build with one mechanism switched off at a time, noise-free: each column \
         is the lift with everything on minus the lift without that mechanism (g). The \
         simulator has none of these mechanisms in this form (`docs/rig.md`); what they \
         leave of L_R − L_S is the rest of the rig's model (unsteady strips, rib dynamics, \
         the build), named when it is the largest part. L_R / L_S is shown where L_S is at \
         least 0.5 g.\n\n\
         | design | L_S (g) | L_R (g) | L_R / L_S | wake memory | camber | friction | \
         actuator | span slope | inflow | amplitude | largest effect |\n\
         | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |\n",
    );
    for (t, m) in rows {
        let l_s = grams_of_newtons(t.row.l_s_n);
        let l_r = t.row.l_r_n.map(grams_of_newtons);
        let ratio = match l_r {
            Some(l_r) if l_s.abs() >= 10.0 * NEGLIGIBLE_G => format!("{:.2}", l_r / l_s),
            _ => "–".into(),
        };
        let _ = write!(
            s,
            "| {} | {l_s:.2} | {} | {ratio} |",
            t.label,
            l_r.map_or_else(|| "–".into(), |g| format!("{g:.2}"))
        );
        for (_, g) in m.contributions_g() {
            let _ = write!(s, " {g:+.2} |");
        }
        let _ = writeln!(
            s,
            " {:.0}° / {:.0}° | {} |",
            m.achieved_amplitude_rad.to_degrees(),
            m.commanded_amplitude_rad.to_degrees(),
            m.largest(t.row.l_s_n)
        );
    }
    s.push('\n');
}

/// The campaign's magnitudes against the paper's (`flapfarm magnitudes` prints the same).
/// A guided campaign's rounds, one table each.
fn guided_section(s: &mut String, r: &CampaignReport) {
    if r.guided_rounds.is_empty() {
        return;
    }
    s.push_str(
        "## Transferability-guided rounds\n\nThe designs each round built, why, what the \
         surrogate predicted and what the rig measured (`docs/transferability.md`); the \
         surrogate fitted after a round constrained every later generation. The rows are \
         `guided_picks` and `guided_round_summary` in the store.\n\n",
    );
    s.push_str(&crate::guided::markdown(&r.guided_rounds));
}

fn magnitudes_section(s: &mut String, r: &CampaignReport) {
    let Some(m) = &r.magnitudes else { return };
    s.push_str(
        "## Magnitudes against the paper\n\nThe paper's absolute figures beside this \
         campaign's (`docs/physics.md`, \"Magnitudes against the paper\", says which choices \
         make them differ):\n\n",
    );
    s.push_str(&crate::magnitudes::markdown(m));
    s.push('\n');
}

/// The analysed hand designs beside the paper's values for the same designs: the
/// anchors of a rig (emulated or real) against the paper's rig.
fn hand_designs_section(s: &mut String, r: &CampaignReport) {
    let hand: Vec<&ReportTransfer> = r.analysed().filter(|t| t.origin == "hand").collect();
    if hand.is_empty() {
        return;
    }
    s.push_str(
        "## Hand designs against the paper

",
    );
    s.push_str(
        "| design | L_S here (g) | L_R here (g) | measured on | paper L_S (g) | paper L_R (g) | \
         L_R within 2 sd of the paper |\n| --- | ---: | ---: | --- | ---: | ---: | --- |\n",
    );
    for t in hand {
        let x = &t.row;
        let l_r = x.l_r_n.map(grams_of_newtons);
        let paper = PAPER_HAND_DESIGNS
            .iter()
            .find(|(label, ..)| label.eq_ignore_ascii_case(&t.label));
        let (paper_ls, paper_lr, within) = match (paper, l_r) {
            (Some((_, ls, lr, sd)), Some(here)) => (
                format!("{ls:.1}"),
                format!("{lr:.1} ± {sd:.1}"),
                if (here - lr).abs() <= 2.0 * sd {
                    "yes"
                } else {
                    "no"
                }
                .to_string(),
            ),
            (Some((_, ls, lr, sd)), None) => (
                format!("{ls:.1}"),
                format!("{lr:.1} ± {sd:.1}"),
                "–".to_string(),
            ),
            (None, _) => ("–".into(), "–".into(), "not a design of the paper".into()),
        };
        let _ = writeln!(
            s,
            "| {} | {:.2} | {} | {} | {paper_ls} | {paper_lr} | {within} |",
            t.label,
            grams_of_newtons(x.l_s_n),
            fmt_opt(l_r, 2),
            match x.emulated {
                Some(true) => "emulated rig",
                Some(false) => "physical rig",
                None => "–",
            },
        );
    }
    s.push('\n');
}

/// Table II of the analysed transfers, with its normalisers.
fn table2_section(s: &mut String, r: &CampaignReport, table_md: &str) {
    s.push_str("## Table II — transfers\n\n");
    if table_md.is_empty() {
        s.push_str("_No measured transfers: no Table II yet._\n\n");
    } else {
        if let Some(n) = &r.normalisers {
            let _ = writeln!(
                s,
                "C_MS = ½(B/B_max + S/S_max) with the morphospace's B_max = {} and S_max = {} mm; \
                 STR = (L_R − L_S)/L_max with L_max = {:.2} g (largest L_S of the set).{}\n",
                n.b_max,
                n.s_max_mm,
                n.l_max_g,
                if r.any_emulated {
                    format!(" {EMULATED_NOTE}")
                } else {
                    String::new()
                }
            );
        }
        s.push_str(table_md);
        s.push_str("\n(also `table2.csv`)\n\n");
    }
}

/// Fig. 4 and the gap fit, or why there is none.
fn fig4_section(s: &mut String, r: &CampaignReport, f: &ReportFiles) {
    s.push_str("## Fig. 4 — STR vs C_MS\n\n");
    match (&r.gap, &f.fig4) {
        (Some(a), Some((_, png))) => {
            let _ = writeln!(
                s,
                "![STR vs C_MS]({})\n\n*STR of each analysed transfer against its C_MS, the \
                 order-{} least-squares fit chosen by AICc, the neighbour bound region, the \
                 linear-decay prediction from the minimal design and the zone where the fit \
                 is > 0.{}*\n",
                png.display(),
                a.fit.order,
                if r.any_emulated {
                    " L_R from the emulated rig, not a physical measurement."
                } else {
                    ""
                }
            );
            let _ = writeln!(s, "```text\n{}```\n", super::output::summary(a));
            let _ = writeln!(s, "Fit: {} (R² = {:.3}).\n", formula(&a.fit), a.fit.r2);
            s.push_str(&super::output::bootstrap_markdown(a));
        }
        _ => {
            let _ = writeln!(
                s,
                "_No Fig. 4: {}._\n",
                r.gap_note.as_deref().unwrap_or("no gap analysis")
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mechanisms(all_n: f64, no_actuator_n: f64) -> Mechanisms {
        Mechanisms {
            all_n,
            no_wake_memory_n: all_n,
            no_camber_n: all_n,
            no_friction_n: all_n,
            no_actuator_n,
            no_span_correction_n: all_n,
            no_induced_inflow_n: all_n,
            commanded_amplitude_rad: 40f64.to_radians(),
            achieved_amplitude_rad: 15f64.to_radians(),
            saturation_fraction: 0.9,
        }
    }

    #[test]
    fn the_largest_effect_is_named_with_the_actuators_amplitude() {
        // A saturated actuator takes 0.5 N of the 0.6 N the rig would make with the
        // commanded stroke; the simulator predicted that 0.6 N.
        let m = mechanisms(0.1, 0.6);
        let text = m.largest(0.6);
        assert!(text.starts_with("actuator (-50.99 g)"), "{text}");
        assert!(
            text.contains("reached ±15° of ±40°") && text.contains("90 %"),
            "{text}"
        );
    }

    #[test]
    fn a_gap_the_mechanisms_leave_unexplained_is_the_rest_of_the_model() {
        // No mechanism matters, yet the rig makes 0.2 N less than the simulator.
        let m = mechanisms(0.1, 0.1);
        let text = m.largest(0.3);
        assert!(
            text.starts_with("the rest of the rig's model (-20.39 g)"),
            "{text}"
        );
        // And nothing to speak of when the rig and the simulator agree.
        assert_eq!(mechanisms(0.1, 0.1).largest(0.1), "none above 0.05 g");
    }
}
