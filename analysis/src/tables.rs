//! The paper's Table II for any set of transfers: label, planform thumbnail, C_MS, B,
//! S, L_S, L_R ± sd, STR — as Markdown (thumbnails embedded as images) and CSV.

use serde::Serialize;

use crate::error::{Error, Result};

use super::transfers::Transfer;

/// One row of Table II.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Table2Row {
    /// Design label.
    pub label: String,
    /// Origin (`hand`, `evolved`).
    pub origin: String,
    /// Planform thumbnail file, relative to the table, if drawn.
    pub planform: Option<String>,
    /// C_MS (–).
    pub c_ms: f64,
    /// Blades B.
    pub blades: usize,
    /// Span S in mm.
    pub span_mm: f64,
    /// Simulated lift L_S in g.
    pub lift_sim_g: f64,
    /// Measured lift L_R in g.
    pub lift_real_g: f64,
    /// Its standard deviation in g, if known.
    pub lift_real_sd_g: Option<f64>,
    /// STR (–).
    pub str_gap: f64,
    /// Where L_R was measured (e.g. `emulated`, or a rig name), when the table says so;
    /// `None` for the CSV-driven `flapfarm gap` (no such column then).
    pub measured_on: Option<String>,
}

/// Rows of Table II in C_MS order; `planform(label)` gives each thumbnail's file.
pub fn table2(transfers: &[Transfer], planform: impl Fn(&str) -> Option<String>) -> Vec<Table2Row> {
    let mut rows: Vec<Table2Row> = transfers
        .iter()
        .map(|t| Table2Row {
            label: t.record.label.clone(),
            origin: t.record.origin.clone(),
            planform: planform(&t.record.label),
            c_ms: t.c_ms,
            blades: t.record.blades,
            span_mm: t.record.span_mm,
            lift_sim_g: t.record.lift_sim_g,
            lift_real_g: t.record.lift_real_g,
            lift_real_sd_g: t.record.lift_real_sd_g,
            str_gap: t.str_gap,
            measured_on: None,
        })
        .collect();
    rows.sort_by(|a, b| a.c_ms.total_cmp(&b.c_ms));
    rows
}

fn real(r: &Table2Row) -> String {
    match r.lift_real_sd_g {
        Some(sd) => format!("{:.1} ± {:.1}", r.lift_real_g, sd),
        None => format!("{:.1}", r.lift_real_g),
    }
}

/// Table II as a Markdown table (with a "measured on" column when any row names one).
pub fn markdown(rows: &[Table2Row]) -> String {
    let on = rows.iter().any(|r| r.measured_on.is_some());
    let mut s = if on {
        String::from(
            "| design | origin | planform | C_MS | B | S (mm) | L_S (g) | L_R (g) | STR | measured on |\n\
             | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |\n",
        )
    } else {
        String::from(
            "| design | origin | planform | C_MS | B | S (mm) | L_S (g) | L_R (g) | STR |\n\
             | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |\n",
        )
    };
    for r in rows {
        let pf = r
            .planform
            .as_ref()
            .map(|p| format!("![{}]({})", r.label, p))
            .unwrap_or_default();
        s.push_str(&format!(
            "| {} | {} | {} | {:.2} | {} | {:.0} | {:.1} | {} | {:+.2} |",
            r.label,
            r.origin,
            pf,
            r.c_ms,
            r.blades,
            r.span_mm,
            r.lift_sim_g,
            real(r),
            r.str_gap
        ));
        if on {
            s.push_str(&format!(" {} |", r.measured_on.as_deref().unwrap_or("")));
        }
        s.push('\n');
    }
    s
}

/// Table II as CSV (full precision for C_MS and STR).
pub fn csv(rows: &[Table2Row]) -> Result<String> {
    let err = |e: csv::Error| Error::invalid("table2 CSV", e.to_string());
    let on = rows.iter().any(|r| r.measured_on.is_some());
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header = vec![
        "label",
        "origin",
        "planform",
        "c_ms",
        "blades",
        "span_mm",
        "lift_sim_g",
        "lift_real_g",
        "lift_real_sd_g",
        "str",
    ];
    if on {
        header.push("measured_on");
    }
    w.write_record(header).map_err(err)?;
    for r in rows {
        let mut rec = vec![
            r.label.clone(),
            r.origin.clone(),
            r.planform.clone().unwrap_or_default(),
            format!("{:.6}", r.c_ms),
            r.blades.to_string(),
            r.span_mm.to_string(),
            r.lift_sim_g.to_string(),
            r.lift_real_g.to_string(),
            r.lift_real_sd_g.map(|v| v.to_string()).unwrap_or_default(),
            format!("{:.6}", r.str_gap),
        ];
        if on {
            rec.push(r.measured_on.clone().unwrap_or_default());
        }
        w.write_record(rec).map_err(err)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| Error::invalid("table2 CSV", e.to_string()))?;
    String::from_utf8(bytes).map_err(|e| Error::invalid("table2 CSV", e.to_string()))
}
