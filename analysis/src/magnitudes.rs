//! Magnitudes against the paper: the few absolute figures the paper reports about its
//! study (the front's lift range, the largest transferred L_S, the front's spread in B
//! and C_MS, the hand designs' simulated lift), side by side with a campaign's own, and
//! which genotype bounds the final front presses against.
//!
//! Why: a reproduction that reaches the paper's trends with lifts five times the
//! paper's is not the paper's experiment. This table makes the difference visible
//! wherever a report is written (`flapfarm report`, `flapfarm run`) and on its own
//! (`flapfarm magnitudes`); `docs/physics.md` says, for each choice behind these
//! magnitudes, whether the paper states it, it is inferred, or it is chosen here.
//!
//! The paper's figures are constants below, each with where in the paper it comes from.

use serde::Serialize;
use wing::metrics::grams_of_newtons;
use wing::morphospace::Morphospace;

use crate::report::{PAPER_HAND_DESIGNS, ReportTransfer};
use store::LatestFrontRow;

/// The paper's final front: "efficient lift between 10mN and 200mN" (Results), N.
pub const PAPER_FRONT_LIFT_N: (f64, f64) = (0.010, 0.200);
/// The largest L_S the paper transferred (EV-M, Table II), g.
pub const PAPER_LARGEST_TRANSFERRED_LS_G: f64 = 13.9;
/// The largest blade count among the paper's transferred front designs (EV-L, EV-M), –.
pub const PAPER_FRONT_MAX_BLADES: u32 = 5;
/// The largest C_MS among the paper's transferred front designs (EV-M), –.
pub const PAPER_FRONT_MAX_C_MS: f64 = 0.92;

/// A gene counts as pressing against a bound when it lies within this share of its
/// range from the bound (this project's choice: 2 %).
pub const BOUND_SHARE: f64 = 0.02;

/// One row of the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MagnitudeRow {
    /// What is compared.
    pub quantity: String,
    /// The paper's figure, as text with units.
    pub paper: String,
    /// This campaign's figure, as text with units.
    pub here: String,
    /// here ÷ paper where both are numbers, else `None`.
    pub ratio: Option<f64>,
}

/// How often the final front's genes sit at one bound of the morphospace.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BoundPressure {
    /// The gene kind (`span_m`, `blades`, `chord_m`, `log10_twist_nm_per_rad`, ...).
    pub gene: String,
    /// `lower` or `upper`.
    pub bound: &'static str,
    /// The bound's value, in the gene's units.
    pub value: f64,
    /// Share of the front's genes of this kind (active blade slots only) at the bound.
    pub share: f64,
    /// Genes counted.
    pub count: usize,
}

/// The whole comparison.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Magnitudes {
    /// Paper against here.
    pub rows: Vec<MagnitudeRow>,
    /// Bounds at least a quarter of the front presses against, most pressed first.
    pub bounds: Vec<BoundPressure>,
}

/// Compare a campaign's final front and transfers with the paper's figures. The bound
/// count reads the members' genes in `morphospace`'s layout (members without genes, or
/// with genes of another layout, are left out of it).
pub fn compare(
    front: &[LatestFrontRow],
    transfers: &[ReportTransfer],
    morphospace: &Morphospace,
) -> Magnitudes {
    let genotypes: Vec<Vec<f64>> = front.iter().filter_map(|m| m.genotype.clone()).collect();
    let mut rows = vec![
        front_lift_row(front),
        largest_transferred_row(transfers),
        front_blades_row(front),
        front_c_ms_row(front),
    ];
    rows.extend(hand_design_rows(transfers));
    Magnitudes {
        rows,
        bounds: bound_pressure(&genotypes, morphospace),
    }
}

fn range_of(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

fn front_lift_row(front: &[LatestFrontRow]) -> MagnitudeRow {
    let (p_lo, p_hi) = PAPER_FRONT_LIFT_N;
    let here = range_of(front.iter().filter_map(|m| m.lift_mean_n));
    MagnitudeRow {
        quantity: "final front's lift range".into(),
        paper: format!(
            "{:.0}–{:.0} mN ({:.1}–{:.1} g)",
            p_lo * 1e3,
            p_hi * 1e3,
            grams_of_newtons(p_lo),
            grams_of_newtons(p_hi)
        ),
        here: match here {
            Some((lo, hi)) => format!(
                "{:.0}–{:.0} mN ({:.1}–{:.1} g)",
                lo * 1e3,
                hi * 1e3,
                grams_of_newtons(lo),
                grams_of_newtons(hi)
            ),
            None => "no front".into(),
        },
        ratio: here.map(|(_, hi)| hi / p_hi),
    }
}

fn largest_transferred_row(transfers: &[ReportTransfer]) -> MagnitudeRow {
    let here = transfers
        .iter()
        .filter(|t| t.analysed && t.origin == "evolved")
        .map(|t| grams_of_newtons(t.row.l_s_n))
        .fold(None, |acc: Option<f64>, v| {
            Some(acc.map_or(v, |a| a.max(v)))
        });
    MagnitudeRow {
        quantity: "largest transferred L_S".into(),
        paper: format!("{PAPER_LARGEST_TRANSFERRED_LS_G:.1} g"),
        here: here.map_or_else(|| "no transfer".into(), |g| format!("{g:.1} g")),
        ratio: here.map(|g| g / PAPER_LARGEST_TRANSFERRED_LS_G),
    }
}

fn front_blades_row(front: &[LatestFrontRow]) -> MagnitudeRow {
    let here = range_of(front.iter().filter_map(|m| m.blades.map(f64::from)));
    MagnitudeRow {
        quantity: "final front's blade count B".into(),
        paper: format!("up to {PAPER_FRONT_MAX_BLADES}"),
        here: here.map_or_else(|| "no front".into(), |(lo, hi)| format!("{lo}–{hi}")),
        ratio: here.map(|(_, hi)| hi / f64::from(PAPER_FRONT_MAX_BLADES)),
    }
}

fn front_c_ms_row(front: &[LatestFrontRow]) -> MagnitudeRow {
    let here = range_of(front.iter().filter_map(|m| m.c_ms));
    MagnitudeRow {
        quantity: "final front's C_MS".into(),
        paper: format!("up to {PAPER_FRONT_MAX_C_MS:.2}"),
        here: here.map_or_else(|| "no front".into(), |(lo, hi)| format!("{lo:.2}–{hi:.2}")),
        ratio: here.map(|(_, hi)| hi / PAPER_FRONT_MAX_C_MS),
    }
}

/// One row per paper hand design: its L_S here (the latest analysed transfer with its
/// label) against the paper's.
fn hand_design_rows(transfers: &[ReportTransfer]) -> Vec<MagnitudeRow> {
    PAPER_HAND_DESIGNS
        .iter()
        .map(|(label, paper_ls, ..)| {
            let here = transfers
                .iter()
                .rev()
                .find(|t| t.analysed && t.origin == "hand" && t.label.eq_ignore_ascii_case(label))
                .map(|t| grams_of_newtons(t.row.l_s_n));
            MagnitudeRow {
                quantity: format!("{label}'s L_S"),
                paper: format!("{paper_ls:.1} g"),
                here: here.map_or_else(|| "not transferred".into(), |g| format!("{g:.1} g")),
                ratio: here.filter(|_| *paper_ls > 0.0).map(|g| g / paper_ls),
            }
        })
        .collect()
}

/// The gene kind of gene `i` in the layout (`slot[k].chord_m` → `chord_m`) and, for
/// slot genes, the slot.
fn gene_kind(name: &str) -> (String, Option<usize>) {
    match name.strip_prefix("slot[").and_then(|r| r.split_once("].")) {
        Some((k, kind)) => (kind.to_string(), k.parse().ok()),
        None => (name.to_string(), None),
    }
}

/// Which bounds the front presses against: for each gene kind and bound, the share of
/// the front's genes (header genes, and slot genes of the first B slots, the ones that
/// become blades) within [`BOUND_SHARE`] of the range from it. Positions are left out:
/// 0 and 1 are the root and the tip, not limits of the design. Only bounds with a share
/// of at least a quarter are returned.
pub fn bound_pressure(genotypes: &[Vec<f64>], m: &Morphospace) -> Vec<BoundPressure> {
    let specs = m.genes();
    let blades_gene = specs.iter().position(|s| s.name == "blades");
    let mut tally: Vec<(String, &'static str, f64, usize, usize)> = Vec::new();
    for genes in genotypes.iter().filter(|g| g.len() == specs.len()) {
        let b = blades_gene.map_or(m.b_max, |i| {
            genes[i].round().clamp(1.0, m.b_max as f64) as usize
        });
        for (spec, &x) in specs.iter().zip(genes) {
            let (kind, slot) = gene_kind(&spec.name);
            if kind == "position" || slot.is_some_and(|k| k >= b) {
                continue;
            }
            let tol = BOUND_SHARE * (spec.hi - spec.lo);
            for (bound, value) in [("lower", spec.lo), ("upper", spec.hi)] {
                let at = (x - value).abs() <= tol;
                match tally.iter_mut().find(|t| t.0 == kind && t.1 == bound) {
                    Some(t) => {
                        t.3 += usize::from(at);
                        t.4 += 1;
                    }
                    None => tally.push((kind.clone(), bound, value, usize::from(at), 1)),
                }
            }
        }
    }
    let mut out: Vec<BoundPressure> = tally
        .into_iter()
        .map(|(gene, bound, value, at, count)| BoundPressure {
            gene,
            bound,
            value,
            share: at as f64 / count as f64,
            count,
        })
        .filter(|p| p.share >= 0.25)
        .collect();
    out.sort_by(|a, b| b.share.total_cmp(&a.share));
    out
}

/// The table as Markdown (no heading).
pub fn markdown(m: &Magnitudes) -> String {
    let mut s =
        String::from("| quantity | paper | here | here ÷ paper |\n| --- | --- | --- | ---: |\n");
    for r in &m.rows {
        let ratio = r.ratio.map_or_else(|| "–".into(), |x| format!("{x:.2}"));
        s.push_str(&format!(
            "| {} | {} | {} | {ratio} |\n",
            r.quantity, r.paper, r.here
        ));
    }
    s.push('\n');
    if m.bounds.is_empty() {
        s.push_str("No genotype bound holds a quarter of the final front.\n");
    } else {
        s.push_str(
            "Genotype bounds the final front presses against (genes within 2 % of the range \
             from the bound; active blade slots only):\n\n| gene | bound | value | share of the front |\n\
             | --- | --- | ---: | ---: |\n",
        );
        for b in &m.bounds {
            s.push_str(&format!(
                "| {} | {} | {} | {:.0} % of {} |\n",
                b.gene,
                b.bound,
                fmt_bound(b.value),
                b.share * 100.0,
                b.count
            ));
        }
    }
    s
}

fn fmt_bound(v: f64) -> String {
    if v != 0.0 && (v.abs() < 0.01 || v.abs() >= 1e4) {
        format!("{v:.3e}")
    } else {
        format!("{v:.3}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn member(lift: f64, blades: u32, c_ms: f64) -> LatestFrontRow {
        LatestFrontRow {
            generation: 1,
            member_generation: 1,
            member_idx: 0,
            genotype_hash: String::new(),
            objectives: None,
            lift_mean_n: Some(lift),
            power_mean_w: None,
            peak_torque_nm: None,
            blades: Some(blades),
            span_m: None,
            c_ms: Some(c_ms),
            wing: None,
            genotype: None,
        }
    }

    #[test]
    fn front_rows_give_ranges_and_ratios_against_the_paper() {
        let front = [member(0.02, 1, 0.2), member(0.4, 3, 0.7)];
        let m = compare(&front, &[], &Morphospace::default());
        assert_eq!(m.rows[0].here, "20–400 mN (2.0–40.8 g)");
        assert!((m.rows[0].ratio.unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(m.rows[2].here, "1–3");
        assert!((m.rows[2].ratio.unwrap() - 0.6).abs() < 1e-12);
        assert_eq!(m.rows[3].here, "0.20–0.70");
        assert_eq!(m.rows[1].here, "no transfer");
        assert_eq!(m.rows.len(), 4 + PAPER_HAND_DESIGNS.len());
    }

    #[test]
    fn bound_pressure_counts_only_active_slots_and_skips_positions() {
        let ms = Morphospace::default();
        let specs = ms.genes();
        // Two blades; both active chords at the upper bound, the inactive slots' chords
        // at the lower bound (must not count), every other gene mid-range.
        let mut g: Vec<f64> = specs.iter().map(|s| 0.5 * (s.lo + s.hi)).collect();
        let b = specs.iter().position(|s| s.name == "blades").unwrap();
        g[b] = 2.0;
        for (i, s) in specs.iter().enumerate() {
            if let (kind, Some(slot)) = gene_kind(&s.name) {
                if kind == "chord_m" {
                    g[i] = if slot < 2 { s.hi } else { s.lo };
                }
                if kind == "position" {
                    g[i] = 0.0;
                }
            }
        }
        let p = bound_pressure(&[g.clone(), g], &ms);
        assert_eq!(p.len(), 1, "{p:?}");
        assert_eq!(p[0].gene, "chord_m");
        assert_eq!(p[0].bound, "upper");
        assert_eq!(p[0].count, 4);
        assert!((p[0].share - 1.0).abs() < 1e-12);
    }

    #[test]
    fn genotypes_of_another_layout_are_ignored() {
        assert!(bound_pressure(&[vec![0.1, 0.2]], &Morphospace::default()).is_empty());
    }
}
