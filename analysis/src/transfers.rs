//! Transfers: one row per design built and measured on the rig, beside its simulated
//! result. Read from (and written to) CSV with the paper's columns
//! (`label,origin,c_ms,blades,span_mm,lift_sim_g,lift_real_g,lift_real_sd_g,str`).
//!
//! C_MS and STR are **recomputed** from B, S, L_S and L_R with explicit normalisers
//! ([`Normalisers`]); a file's own `c_ms` and `str` columns, when present, are kept only
//! as `*_given` for comparison. An optional `wing` column names a wing JSON (relative to
//! the CSV's directory) whose planform is drawn in Table II.

use std::io::Read;
use std::path::Path;

use serde::Serialize;

use crate::error::{Error, Result};

/// One transfer as read: what was built and what was measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransferRecord {
    /// Design label, e.g. `EV-C`.
    pub label: String,
    /// Where the design came from: `hand`, `evolved`, or anything else the file says.
    pub origin: String,
    /// Number of blades B (>= 1).
    pub blades: usize,
    /// Total span S in millimetres (> 0).
    pub span_mm: f64,
    /// Simulated mean lift L_S in grams-force.
    pub lift_sim_g: f64,
    /// Measured mean lift L_R in grams-force.
    pub lift_real_g: f64,
    /// Standard deviation of the measured lift in grams-force, if known (>= 0).
    pub lift_real_sd_g: Option<f64>,
    /// The file's own C_MS column, if any (not used in the analysis).
    pub c_ms_given: Option<f64>,
    /// The file's own STR column, if any (not used in the analysis).
    pub str_given: Option<f64>,
    /// Path of the design's wing JSON, if the file names one (`wing` column).
    pub wing_path: Option<String>,
}

impl TransferRecord {
    /// Whether the design came out of the evolutionary search (`origin == "evolved"`).
    pub fn is_evolved(&self) -> bool {
        self.origin.eq_ignore_ascii_case("evolved")
    }
}

/// A transfer with its recomputed metrics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Transfer {
    /// The row as read.
    #[serde(flatten)]
    pub record: TransferRecord,
    /// C_MS = ½ (B/B_max + S/S_max), dimensionless.
    pub c_ms: f64,
    /// STR = (L_R − L_S)/L_max, dimensionless; > 0 when reality beats simulation.
    pub str_gap: f64,
}

/// The normalisers of C_MS and STR.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Normalisers {
    /// B_max, blades (> 0). The paper's is 6 (the morphospace's largest blade count).
    pub b_max: usize,
    /// S_max in millimetres (> 0). The paper's is 526 mm, the largest transferred span.
    pub s_max_mm: f64,
    /// L_max in grams-force (> 0): the largest simulated lift of the set.
    pub l_max_g: f64,
}

impl Normalisers {
    /// Normalisers for `records`: `b_max` (default 6), `s_max_mm` (default the largest
    /// span of the set), and L_max = the largest simulated lift of the set. Errors on an
    /// empty set or when the largest simulated lift is not > 0 (STR is then undefined).
    pub fn for_records(
        records: &[TransferRecord],
        b_max: Option<usize>,
        s_max_mm: Option<f64>,
    ) -> Result<Self> {
        if records.is_empty() {
            return Err(Error::invalid("transfers", "the set of transfers is empty"));
        }
        let b_max = b_max.unwrap_or(wing::metrics::PAPER_B_MAX);
        let s_max_mm = match s_max_mm {
            Some(s) => s,
            None => records.iter().map(|r| r.span_mm).fold(f64::MIN, f64::max),
        };
        let l_max_g = records
            .iter()
            .map(|r| r.lift_sim_g)
            .fold(f64::MIN, f64::max);
        if !(l_max_g.is_finite() && l_max_g > 0.0) {
            return Err(Error::invalid(
                "lift_sim_g",
                format!("the largest simulated lift is {l_max_g} g; STR needs L_max > 0"),
            ));
        }
        Ok(Normalisers {
            b_max,
            s_max_mm,
            l_max_g,
        })
    }
}

/// Compute C_MS and STR of every record with `norm` (wing crate's formulas).
pub fn compute(records: &[TransferRecord], norm: &Normalisers) -> Result<Vec<Transfer>> {
    records
        .iter()
        .map(|r| {
            let c_ms = wing::metrics::c_ms(
                r.blades,
                r.span_mm / 1000.0,
                norm.b_max,
                norm.s_max_mm / 1000.0,
            )?;
            let str_gap = wing::metrics::str_gap(r.lift_real_g, r.lift_sim_g, norm.l_max_g)?;
            Ok(Transfer {
                record: r.clone(),
                c_ms,
                str_gap,
            })
        })
        .collect()
}

/// Columns a transfers CSV must have.
pub const REQUIRED_COLUMNS: [&str; 6] = [
    "label",
    "origin",
    "blades",
    "span_mm",
    "lift_sim_g",
    "lift_real_g",
];

/// Read a transfers CSV from `path`.
pub fn read_csv_path(path: &Path) -> Result<Vec<TransferRecord>> {
    let file = std::fs::File::open(path)
        .map_err(|e| Error::invalid("transfers", format!("cannot open {}: {e}", path.display())))?;
    read_csv(file)
}

/// Read a transfers CSV (header row, then one transfer per row). Errors name the line
/// and column: a missing required column, a non-number, a blade count that is not a
/// positive integer, a non-positive span, an empty file.
pub fn read_csv(reader: impl Read) -> Result<Vec<TransferRecord>> {
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(reader);
    let headers = rdr
        .headers()
        .map_err(|e| Error::invalid("transfers", format!("cannot read the header: {e}")))?
        .clone();
    let col = |name: &str| headers.iter().position(|h| h == name);
    let mut idx = Vec::new();
    for name in REQUIRED_COLUMNS {
        idx.push(col(name).ok_or_else(|| {
            Error::invalid(
                "transfers",
                format!(
                    "missing column `{name}` (the header must hold {})",
                    REQUIRED_COLUMNS.join(",")
                ),
            )
        })?);
    }
    let (sd, cms, strc, wingc) = (col("lift_real_sd_g"), col("c_ms"), col("str"), col("wing"));
    let mut out = Vec::new();
    for rec in rdr.records() {
        let rec = rec.map_err(|e| Error::invalid("transfers", format!("bad CSV: {e}")))?;
        let line = rec.position().map_or(0, |p| p.line());
        let field = |i: usize| rec.get(i).unwrap_or("");
        let num = |i: usize, name: &str| -> Result<f64> {
            let s = field(i);
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    Error::invalid(
                        format!("transfers line {line} column {name}"),
                        format!("`{s}` is not a finite number"),
                    )
                })
        };
        let opt_num = |i: Option<usize>, name: &str| -> Result<Option<f64>> {
            match i {
                Some(i) if !field(i).is_empty() => num(i, name).map(Some),
                _ => Ok(None),
            }
        };
        let label = field(idx[0]).to_string();
        if label.is_empty() {
            return Err(Error::invalid(
                format!("transfers line {line} column label"),
                "empty label",
            ));
        }
        let blades_s = field(idx[2]);
        let blades = blades_s
            .parse::<usize>()
            .ok()
            .filter(|b| *b >= 1)
            .ok_or_else(|| {
                Error::invalid(
                    format!("transfers line {line} column blades"),
                    format!("`{blades_s}` is not a blade count >= 1"),
                )
            })?;
        let span_mm = num(idx[3], "span_mm")?;
        if span_mm <= 0.0 {
            return Err(Error::invalid(
                format!("transfers line {line} column span_mm"),
                format!("{span_mm} must be > 0"),
            ));
        }
        let lift_real_sd_g = opt_num(sd, "lift_real_sd_g")?;
        if lift_real_sd_g.is_some_and(|s| s < 0.0) {
            return Err(Error::invalid(
                format!("transfers line {line} column lift_real_sd_g"),
                "a standard deviation must be >= 0",
            ));
        }
        out.push(TransferRecord {
            label,
            origin: field(idx[1]).to_string(),
            blades,
            span_mm,
            lift_sim_g: num(idx[4], "lift_sim_g")?,
            lift_real_g: num(idx[5], "lift_real_g")?,
            lift_real_sd_g,
            c_ms_given: opt_num(cms, "c_ms")?,
            str_given: opt_num(strc, "str")?,
            wing_path: wingc
                .map(|i| field(i).to_string())
                .filter(|s| !s.is_empty()),
        });
    }
    if out.is_empty() {
        return Err(Error::invalid(
            "transfers",
            "no transfers: the file has a header but no rows",
        ));
    }
    Ok(out)
}

/// Write transfers as CSV with the paper's columns, C_MS and STR recomputed.
pub fn write_csv(transfers: &[Transfer], writer: impl std::io::Write) -> Result<()> {
    let err = |e: csv::Error| Error::invalid("transfers CSV", e.to_string());
    let mut w = csv::Writer::from_writer(writer);
    w.write_record([
        "label",
        "origin",
        "c_ms",
        "blades",
        "span_mm",
        "lift_sim_g",
        "lift_real_g",
        "lift_real_sd_g",
        "str",
    ])
    .map_err(err)?;
    for t in transfers {
        let r = &t.record;
        w.write_record([
            r.label.clone(),
            r.origin.clone(),
            format!("{:.4}", t.c_ms),
            r.blades.to_string(),
            format!("{}", r.span_mm),
            format!("{}", r.lift_sim_g),
            format!("{}", r.lift_real_g),
            r.lift_real_sd_g.map(|s| s.to_string()).unwrap_or_default(),
            format!("{:.4}", t.str_gap),
        ])
        .map_err(err)?;
    }
    w.flush()
        .map_err(|e| Error::invalid("transfers CSV", e.to_string()))?;
    Ok(())
}
