//! # analysis — the sim2real gap of a set of transfers
//!
//! What the users of flapfarm exist for: how the gap between simulation and reality
//! changes with design complexity (the paper's Fig. 4 and Table II). The analysis works
//! on plain rows ([`transfers::TransferRecord`]), read from a CSV by `flapfarm gap` or
//! from the store by `flapfarm report` ([`report`], [`campaign`]: the only modules that
//! read the store), so the numeric modules have no I/O besides the figure and table
//! writers.
//!
//! # Layout
//!
//! | module | what it is for |
//! | --- | --- |
//! | [`transfers`] | the transfer row, CSV in and out, C_MS and STR recomputed |
//! | [`fit`] | polynomial least squares (QR), order chosen by AICc, LOO-CV reported |
//! | [`bootstrap`] | resampling the transfers: order shares, the fit's band, the vertex's interval |
//! | [`calibrate`] | simulator profiles fitted to transfers: Laplace uncertainty, leave-one-design-out L_R |
//! | [`guided`] | a guided campaign's rounds: picks, predictions, measurements, the surrogate's error |
//! | [`region`] | neighbour bound region, linear-decay prediction, STR > 0 zone |
//! | [`plots`] | Fig. 4, the front coloured by C_MS (Fig. 1c), hypervolume per generation |
//! | [`planform`] | top-view thumbnails of transferred wings |
//! | [`tables`] | Table II as Markdown and CSV |
//! | [`magnitudes`] | a campaign's absolute figures against the paper's, and the bounds its front presses |
//! | [`output`] | writing an analysis to a directory (figures, tables, gap.md, gap.json) |
//! | [`select`] | transfer selection: k designs of a front spread over C_MS and lift |
//! | [`campaign`] | a stored campaign for analysis: config, front candidates, hand designs |
//! | [`report`] | `flapfarm report`: every figure and table of a campaign, from the store |
//!
//! [`analyse`] runs everything numeric and returns a [`GapAnalysis`]; the formulas and
//! the order-selection rule are in `docs/analysis.md`.

pub mod bootstrap;
pub mod calibrate;
pub mod campaign;
mod error;
pub mod fit;
pub mod guided;
pub mod magnitudes;
pub mod output;
pub mod planform;
pub mod plots;
pub mod region;
pub mod report;
pub mod select;
pub mod tables;
pub mod transfers;

use serde::Serialize;

pub use error::{Error, Result};

use bootstrap::{Bootstrap, BootstrapOptions};
use fit::{OrderSelection, PolyFit};
use region::{Interval, LinearPrediction, NeighbourRegion};
use transfers::{Normalisers, Transfer, TransferRecord};

/// Options of [`analyse`].
#[derive(Debug, Clone, PartialEq)]
pub struct GapOptions {
    /// B_max; `None` = the paper's 6 (from a campaign: the morphospace's largest B).
    pub b_max: Option<usize>,
    /// S_max in mm; `None` = the largest span of the set (526 mm for the paper's data).
    pub s_max_mm: Option<f64>,
    /// Analyse only the evolved transfers (normalisers still from the whole set).
    pub evolved_only: bool,
    /// Highest polynomial order considered. Default 4.
    pub max_order: usize,
    /// Force this order instead of choosing one. Default `None`.
    pub order: Option<usize>,
    /// The bootstrap of the fit (resamples, seed). Default 2000 resamples, seed 1;
    /// 0 resamples turns it off.
    pub bootstrap: BootstrapOptions,
}

impl Default for GapOptions {
    fn default() -> Self {
        GapOptions {
            b_max: None,
            s_max_mm: None,
            evolved_only: false,
            max_order: 4,
            order: None,
            bootstrap: BootstrapOptions::default(),
        }
    }
}

/// The vertex of a 2nd-order fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Vertex {
    /// C_MS of the vertex.
    pub c_ms: f64,
    /// Fitted STR at the vertex.
    pub str_gap: f64,
    /// Whether it is a maximum (negative quadratic coefficient).
    pub is_maximum: bool,
    /// Whether it lies within the C_MS range of the analysed transfers.
    pub inside_range: bool,
}

/// Every number of the gap analysis.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GapAnalysis {
    /// The normalisers used.
    pub normalisers: Normalisers,
    /// Whether only evolved transfers were analysed.
    pub evolved_only: bool,
    /// Every transfer of the input, with recomputed C_MS and STR.
    pub all_transfers: Vec<Transfer>,
    /// The transfers analysed (all, or the evolved ones).
    pub transfers: Vec<Transfer>,
    /// Smallest and largest C_MS of the analysed transfers.
    pub c_ms_range: (f64, f64),
    /// Candidate orders and the chosen one.
    pub selection: OrderSelection,
    /// The fit used (the chosen order, or the forced one).
    pub fit: PolyFit,
    /// The vertex, when the fit is 2nd order.
    pub vertex: Option<Vertex>,
    /// The fit's slope dSTR/dC_MS at C_MS = 0.7 (the paper: STR falls fast above ≈ 0.6).
    pub slope_at_0_7: f64,
    /// The neighbour bound region.
    pub region: NeighbourRegion,
    /// The linear-decay prediction from the minimal design.
    pub linear: LinearPrediction,
    /// C_MS intervals where the fit is > 0 (reality beats simulation).
    pub positive_zone: Vec<Interval>,
    /// Labels of the transfers with STR > 0.
    pub positive_labels: Vec<String>,
    /// The bootstrap of the fit (`None` when turned off with 0 resamples).
    pub bootstrap: Option<Bootstrap>,
}

/// Run the gap analysis on `records` with `opts`.
pub fn analyse(records: &[TransferRecord], opts: &GapOptions) -> Result<GapAnalysis> {
    let norm = Normalisers::for_records(records, opts.b_max, opts.s_max_mm)?;
    let all = transfers::compute(records, &norm)?;
    let chosen: Vec<Transfer> = all
        .iter()
        .filter(|t| !opts.evolved_only || t.record.is_evolved())
        .cloned()
        .collect();
    if chosen.is_empty() {
        return Err(Error::invalid(
            "transfers",
            "no evolved transfers (origin = evolved) to analyse",
        ));
    }
    let x: Vec<f64> = chosen.iter().map(|t| t.c_ms).collect();
    let y: Vec<f64> = chosen.iter().map(|t| t.str_gap).collect();
    let selection = fit::select_order(&x, &y, opts.max_order)?;
    let fit = match opts.order {
        Some(o) => {
            let f = fit::fit(&x, &y, o)?;
            if f.n <= o + 1 {
                return Err(Error::invalid(
                    "order",
                    format!("an order-{o} fit of {} points leaves no residual", f.n),
                ));
            }
            f
        }
        None => selection.chosen().clone(),
    };
    let lo = x.iter().copied().fold(f64::MAX, f64::min);
    let hi = x.iter().copied().fold(f64::MIN, f64::max);
    let vertex = fit.vertex().map(|(vx, vy, max)| Vertex {
        c_ms: vx,
        str_gap: vy,
        is_maximum: max,
        inside_range: vx >= lo && vx <= hi,
    });
    let pts: Vec<(f64, f64)> = x.iter().copied().zip(y.iter().copied()).collect();
    let region = NeighbourRegion::from_points(&pts)?;
    let labelled: Vec<(String, f64, f64)> = chosen
        .iter()
        .map(|t| (t.record.label.clone(), t.c_ms, t.str_gap))
        .collect();
    let linear = LinearPrediction::fit(&labelled)?;
    let bootstrap = (opts.bootstrap.resamples > 0)
        .then(|| bootstrap::run(&x, &y, &fit, opts.max_order, &opts.bootstrap));
    Ok(GapAnalysis {
        normalisers: norm,
        evolved_only: opts.evolved_only,
        positive_zone: region::positive_zone(&fit, lo, hi),
        positive_labels: chosen
            .iter()
            .filter(|t| t.str_gap > 0.0)
            .map(|t| t.record.label.clone())
            .collect(),
        slope_at_0_7: fit.slope(0.7),
        all_transfers: all,
        transfers: chosen,
        c_ms_range: (lo, hi),
        selection,
        fit,
        vertex,
        region,
        linear,
        bootstrap,
    })
}

/// The fit as a formula, e.g. `STR = -0.1913 + 2.1975·C + -3.1644·C²`.
pub fn formula(fit: &PolyFit) -> String {
    let terms: Vec<String> = fit
        .coeffs
        .iter()
        .enumerate()
        .map(|(i, c)| match i {
            0 => format!("{c:.4}"),
            1 => format!("{c:+.4}·C"),
            _ => format!("{c:+.4}·C{}", superscript(i)),
        })
        .collect();
    format!("STR = {}", terms.join(" "))
}

fn superscript(i: usize) -> &'static str {
    match i {
        2 => "²",
        3 => "³",
        4 => "⁴",
        _ => "ⁿ",
    }
}
