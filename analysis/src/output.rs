//! Writing a gap analysis to a directory: Fig. 4, planform thumbnails, Table II,
//! `gap.json` and `gap.md`. Shared by `flapfarm gap` and (later) `flapfarm report`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

use super::bootstrap::Bootstrap;
use super::planform::{self, Planform};
use super::{GapAnalysis, formula, plots, tables};

/// What [`write_dir`] wrote, paths relative to the output directory.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Outputs {
    /// `gap.md`.
    pub markdown: PathBuf,
    /// `gap.json`.
    pub json: PathBuf,
    /// `fig4_str_vs_cms.svg` and `.png`.
    pub fig4: (PathBuf, PathBuf),
    /// `table2.md` and `table2.csv`.
    pub table2: (PathBuf, PathBuf),
    /// Planform PNG per label.
    pub planforms: BTreeMap<String, PathBuf>,
}

/// A file-name-safe form of a label: lower case, anything but letters and digits `-`.
pub fn slug(label: &str) -> String {
    label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect()
}

fn io_err(path: &Path, e: std::io::Error) -> Error {
    Error::invalid("output", format!("cannot write {}: {e}", path.display()))
}

/// Write everything for `a` into `dir` (created if needed). `wing_of(label)` gives the
/// design's wing when it is known (its planform is then drawn as built).
pub fn write_dir(
    a: &GapAnalysis,
    dir: &Path,
    wing_of: impl Fn(&str) -> Option<wing::Wing>,
) -> Result<Outputs> {
    std::fs::create_dir_all(dir.join("planforms")).map_err(|e| io_err(dir, e))?;
    let fig4 = plots::fig4(a, &dir.join("fig4_str_vs_cms"))?;
    let mut planforms = BTreeMap::new();
    for t in &a.transfers {
        let l = &t.record.label;
        let p = match wing_of(l) {
            Some(w) => Planform::of_wing(&w),
            None => Planform::nominal(t.record.blades, t.record.span_mm),
        };
        let rel = PathBuf::from("planforms").join(slug(l));
        planform::thumbnail(&p, &dir.join(&rel))?;
        planforms.insert(l.clone(), rel.with_extension("png"));
    }
    let rows = tables::table2(&a.transfers, |l| {
        planforms.get(l).map(|p| p.display().to_string())
    });
    let t_md = tables::markdown(&rows);
    let t_csv = tables::csv(&rows)?;
    let write = |name: &str, text: &str| -> Result<PathBuf> {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(|e| io_err(&p, e))?;
        Ok(PathBuf::from(name))
    };
    let table2 = (write("table2.md", &t_md)?, write("table2.csv", &t_csv)?);
    let json =
        serde_json::to_string_pretty(a).map_err(|e| Error::invalid("gap.json", e.to_string()))?;
    let json = write("gap.json", &json)?;
    let markdown = write("gap.md", &markdown(a, &t_md))?;
    let rel = |p: &Path| p.strip_prefix(dir).unwrap_or(p).to_path_buf();
    Ok(Outputs {
        markdown,
        json,
        fig4: (rel(&fig4.0), rel(&fig4.1)),
        table2,
        planforms,
    })
}

/// A few lines for the terminal.
pub fn summary(a: &GapAnalysis) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} transfers{} (B_max = {}, S_max = {} mm, L_max = {} g)",
        a.transfers.len(),
        if a.evolved_only { ", evolved only" } else { "" },
        a.normalisers.b_max,
        a.normalisers.s_max_mm,
        a.normalisers.l_max_g
    );
    let _ = writeln!(
        s,
        "fit: order {} (AICc; LOO-CV best: {}), {}, R² = {:.3}, RMSE = {:.3}",
        a.fit.order,
        a.selection
            .loo_best_order
            .map_or("n/a".to_string(), |o| o.to_string()),
        formula(&a.fit),
        a.fit.r2,
        a.fit.rmse
    );
    if let Some(v) = a.vertex {
        let _ = writeln!(
            s,
            "vertex: {} at C_MS = {:.3} (STR = {:.3}), {} the C_MS range [{:.2}, {:.2}]",
            if v.is_maximum { "maximum" } else { "minimum" },
            v.c_ms,
            v.str_gap,
            if v.inside_range { "inside" } else { "outside" },
            a.c_ms_range.0,
            a.c_ms_range.1
        );
    }
    if let Some(b) = &a.bootstrap {
        s.push_str(&bootstrap_summary(a, b));
    }
    let _ = writeln!(s, "slope of the fit at C_MS = 0.7: {:.2}", a.slope_at_0_7);
    let _ = writeln!(
        s,
        "linear decay from {}: STR = {:.3} {:+.3}·(C_MS − {:.2})",
        a.linear.anchor_label, a.linear.anchor_str, a.linear.slope, a.linear.anchor_c_ms
    );
    let zone: Vec<String> = a
        .positive_zone
        .iter()
        .map(|z| format!("[{:.3}, {:.3}]", z.lo, z.hi))
        .collect();
    let _ = writeln!(
        s,
        "reality beats simulation (fit > 0) for C_MS in {}",
        if zone.is_empty() {
            "no interval".to_string()
        } else {
            zone.join(" ∪ ")
        }
    );
    s
}

/// The bootstrap's lines of [`summary`]: resamples, order shares, band, vertex.
fn bootstrap_summary(a: &GapAnalysis, b: &Bootstrap) -> String {
    let mut s = String::new();
    let pct = |v: f64| format!("{:.1} %", 100.0 * v);
    let shares: Vec<String> = b
        .order_shares
        .iter()
        .map(|o| format!("{}: {}", o.order, pct(o.share)))
        .collect();
    let _ = writeln!(
        s,
        "bootstrap: {} resamples (seed {}), {} degenerate skipped; AICc re-run chooses order {}",
        b.resamples,
        b.seed,
        b.degenerate,
        shares.join(", ")
    );
    let (w, at) = b.band.widest();
    let mid = 0.5 * (a.c_ms_range.0 + a.c_ms_range.1);
    let _ = writeln!(
        s,
        "{:.0} % band of the order-{} fit: {:.3} wide at C_MS = {:.2} (mid-range), widest {:.3} at C_MS = {:.2}",
        100.0 * b.level,
        b.order,
        b.band.width_at(mid),
        mid,
        w,
        at
    );
    if let Some(v) = &b.vertex {
        let ci = |c: Option<(f64, f64)>| {
            c.map_or("n/a".to_string(), |(l, h)| format!("[{l:.3}, {h:.3}]"))
        };
        let _ = writeln!(
            s,
            "vertex: a maximum in {} of resamples, inside the C_MS range in {}; {:.0} % CI C_MS {}, STR {}",
            pct(v.maximum_share),
            pct(v.inside_share),
            100.0 * b.level,
            ci(v.c_ms_ci),
            ci(v.str_ci)
        );
    }
    s
}

/// The bootstrap as a Markdown section (`gap.md` and `report.md`), or "" without one.
pub fn bootstrap_markdown(a: &GapAnalysis) -> String {
    let Some(b) = &a.bootstrap else {
        return String::new();
    };
    let mut s = String::from(
        "## Bootstrap of the fit

",
    );
    let _ = writeln!(
        s,
        "{} resamples of the {} transfers with replacement (seed {}; {} degenerate, \
         skipped). Each resample re-runs the AICc order selection (the shares below) and \
         refits the order-{} fit (the band and the vertex). Percentile intervals, {:.0} %.\n",
        b.resamples,
        a.transfers.len(),
        b.seed,
        b.degenerate,
        b.order,
        100.0 * b.level
    );
    s.push_str("| order | resamples choosing it | share |\n| ---: | ---: | ---: |\n");
    for o in &b.order_shares {
        let _ = writeln!(
            s,
            "| {}{} | {} | {:.1} % |",
            o.order,
            if o.order == b.order { " (fitted)" } else { "" },
            o.count,
            100.0 * o.share
        );
    }
    if let Some(v) = &b.vertex {
        let ci = |c: Option<(f64, f64)>| {
            c.map_or("n/a".to_string(), |(l, h)| format!("[{l:.3}, {h:.3}]"))
        };
        let _ = writeln!(
            s,
            "\nVertex: the refit has a maximum in {:.1} % of the resamples and a maximum \
             inside the observed C_MS range [{:.2}, {:.2}] in {:.1} %; over the resamples \
             with a maximum its C_MS is in {} and its STR in {} ({:.0} %).",
            100.0 * v.maximum_share,
            a.c_ms_range.0,
            a.c_ms_range.1,
            100.0 * v.inside_share,
            ci(v.c_ms_ci),
            ci(v.str_ci),
            100.0 * b.level
        );
    }
    s.push_str("\n| C_MS | fit | band lower | band upper |\n| ---: | ---: | ---: | ---: |\n");
    let n = b.band.c_ms.len();
    for i in (0..n).step_by((n / 10).max(1)) {
        let _ = writeln!(
            s,
            "| {:.3} | {:+.3} | {:+.3} | {:+.3} |",
            b.band.c_ms[i], b.band.fit[i], b.band.lower[i], b.band.upper[i]
        );
    }
    s.push('\n');
    s
}

fn markdown(a: &GapAnalysis, table: &str) -> String {
    let mut s = String::from("# Sim2real gap: STR vs C_MS\n\n");
    let _ = writeln!(s, "```text\n{}```\n", summary(a));
    s.push_str("![STR vs C_MS](fig4_str_vs_cms.png)\n\n");
    s.push_str(
        "## Order selection\n\nOrder chosen by the smallest AICc; leave-one-out \
                cross-validation error reported beside it.\n\n\
                | order | AICc | LOO MSE | R² | RMSE | coefficients (c0, c1, …) |\n\
                | ---: | ---: | ---: | ---: | ---: | --- |\n",
    );
    for c in &a.selection.candidates {
        let coeffs: Vec<String> = c.fit.coeffs.iter().map(|v| format!("{v:.4}")).collect();
        let _ = writeln!(
            s,
            "| {}{} | {:.2} | {} | {:.3} | {:.3} | {} |",
            c.fit.order,
            if c.fit.order == a.selection.chosen_order {
                " (chosen)"
            } else {
                ""
            },
            c.aicc,
            c.loo_mse.map_or("n/a".to_string(), |v| format!("{v:.4}")),
            c.fit.r2,
            c.fit.rmse,
            coeffs.join(", ")
        );
    }
    s.push('\n');
    s.push_str(&bootstrap_markdown(a));
    s.push_str(
        "## Neighbour bound region\n\n| C_MS | lower STR | upper STR |\n| ---: | ---: | ---: |\n",
    );
    for i in 0..a.region.c_ms.len() {
        let _ = writeln!(
            s,
            "| {:.3} | {:+.3} | {:+.3} |",
            a.region.c_ms[i], a.region.lower[i], a.region.upper[i]
        );
    }
    let _ = writeln!(
        s,
        "\nTransfers with STR > 0 (reality beats simulation): {}.\n",
        if a.positive_labels.is_empty() {
            "none".to_string()
        } else {
            a.positive_labels.join(", ")
        }
    );
    s.push_str("## Table II\n\n");
    s.push_str(table);
    s
}
