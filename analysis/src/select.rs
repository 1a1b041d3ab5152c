//! Transfer selection: which designs of a campaign's final front to build and measure.
//!
//! The paper transferred 13 evolved designs "spread over" the front. Here that is a
//! **maximin (farthest-point) selection in normalised (C_MS, predicted lift) space**:
//!
//! 1. the candidates are sorted by (generation, index) and de-duplicated, so the input's
//!    row order never matters;
//! 2. both axes are scaled to [0, 1] by the front's own minimum and maximum (an axis
//!    with no spread scales to 0);
//! 3. the **extremes** are picked first, in this order: smallest C_MS, largest C_MS,
//!    largest lift, smallest lift (skipping one already picked);
//! 4. then, repeatedly, the candidate whose distance to its nearest pick is largest;
//! 5. every tie (equal coordinate, equal distance) goes to the smaller (generation, index).
//!
//! k ≥ the front's size picks the whole front (with a note saying so). The picks are
//! labelled `EV-A`, `EV-B`, … in ascending C_MS (ties by generation, index), the paper's
//! naming; past `EV-Z` the letters continue `EV-AA`, `EV-AB`, ….

use serde::Serialize;

use crate::error::{Error, Result};

/// A design of the front that may be picked.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Candidate {
    /// Generation the design was born in.
    pub generation: u32,
    /// Its index in that generation.
    pub index: u32,
    /// B, its number of blades, if known.
    pub blades: Option<u32>,
    /// S, its total span in metres, if known.
    pub span_m: Option<f64>,
    /// Its C_MS.
    pub c_ms: f64,
    /// Its predicted (simulated) mean lift L_S, N.
    pub lift_n: f64,
}

/// A picked design.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Pick {
    /// Its label, `EV-A`, `EV-B`, … in C_MS order.
    pub label: String,
    /// When it was picked: 0 for the first pick.
    pub pick_order: usize,
    /// The candidate.
    #[serde(flatten)]
    pub design: Candidate,
}

/// The result of [`select`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Selection {
    /// The k asked for.
    pub k_requested: usize,
    /// Distinct designs on the front.
    pub front_size: usize,
    /// The picks, in ascending C_MS (the label order).
    pub picks: Vec<Pick>,
    /// Smallest distance between two picks in the normalised space (`None` for < 2).
    pub min_pairwise_distance: Option<f64>,
    /// Said when k exceeds the front (every design is then picked).
    pub note: Option<String>,
}

/// The label of the `i`-th pick (0-based): `EV-A` … `EV-Z`, `EV-AA`, ….
pub fn label(i: usize) -> String {
    let mut n = i + 1;
    let mut s = Vec::new();
    while n > 0 {
        n -= 1;
        s.push(b'A' + (n % 26) as u8);
        n /= 26;
    }
    s.reverse();
    format!("EV-{}", String::from_utf8_lossy(&s))
}

/// Normalised coordinates of `cands` (already sorted).
fn normalised(cands: &[Candidate]) -> Vec<(f64, f64)> {
    let range = |f: &dyn Fn(&Candidate) -> f64| {
        let lo = cands.iter().map(f).fold(f64::INFINITY, f64::min);
        let hi = cands.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        (lo, hi - lo)
    };
    let (c0, cw) = range(&|c| c.c_ms);
    let (l0, lw) = range(&|c| c.lift_n);
    let scale = |v: f64, lo: f64, w: f64| if w > 0.0 { (v - lo) / w } else { 0.0 };
    cands
        .iter()
        .map(|c| (scale(c.c_ms, c0, cw), scale(c.lift_n, l0, lw)))
        .collect()
}

fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()
}

/// The smallest pairwise distance among `points` (`None` for fewer than two).
pub fn min_pairwise_distance(points: &[(f64, f64)]) -> Option<f64> {
    let mut best: Option<f64> = None;
    for i in 0..points.len() {
        for j in i + 1..points.len() {
            let d = dist(points[i], points[j]);
            best = Some(best.map_or(d, |b| b.min(d)));
        }
    }
    best
}

/// Pick `k` designs of `front` spread over C_MS and lift (see the module docs).
/// Errors on k = 0, an empty front, or a non-finite C_MS or lift.
pub fn select(front: &[Candidate], k: usize) -> Result<Selection> {
    if k == 0 {
        return Err(Error::invalid("k", "pick at least 1 design"));
    }
    if front.is_empty() {
        return Err(Error::invalid(
            "front",
            "the campaign's front is empty: nothing to transfer",
        ));
    }
    if let Some(c) = front
        .iter()
        .find(|c| !(c.c_ms.is_finite() && c.lift_n.is_finite()))
    {
        return Err(Error::invalid(
            "front",
            format!(
                "design {}/{} has a non-finite C_MS or lift ({}, {})",
                c.generation, c.index, c.c_ms, c.lift_n
            ),
        ));
    }
    let mut cands = front.to_vec();
    cands.sort_by_key(|c| (c.generation, c.index));
    cands.dedup_by_key(|c| (c.generation, c.index));
    let n = cands.len();
    let pts = normalised(&cands);
    let mut picked: Vec<usize> = Vec::with_capacity(k.min(n));
    let note = (k > n).then(|| {
        format!("k = {k} exceeds the front's {n} designs: every design of the front is picked")
    });
    // Extremes, ties to the smaller (generation, index) = the earlier in `cands`.
    let argbest = |key: &dyn Fn(usize) -> f64| -> usize {
        let mut best = 0;
        for i in 1..n {
            if key(i) > key(best) {
                best = i;
            }
        }
        best
    };
    let extremes = [
        argbest(&|i| -cands[i].c_ms),
        argbest(&|i| cands[i].c_ms),
        argbest(&|i| cands[i].lift_n),
        argbest(&|i| -cands[i].lift_n),
    ];
    for e in extremes {
        if picked.len() < k && !picked.contains(&e) {
            picked.push(e);
        }
    }
    // Farthest point from the picks, ties to the earlier candidate.
    let mut nearest: Vec<f64> = (0..n)
        .map(|i| {
            picked
                .iter()
                .map(|&p| dist(pts[i], pts[p]))
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    while picked.len() < k.min(n) {
        let mut best: Option<usize> = None;
        for i in 0..n {
            if picked.contains(&i) {
                continue;
            }
            if best.is_none_or(|b| nearest[i] > nearest[b]) {
                best = Some(i);
            }
        }
        let Some(b) = best else { break };
        picked.push(b);
        for i in 0..n {
            nearest[i] = nearest[i].min(dist(pts[i], pts[b]));
        }
    }
    let min_d = min_pairwise_distance(&picked.iter().map(|&i| pts[i]).collect::<Vec<_>>());
    let mut picks: Vec<Pick> = picked
        .iter()
        .enumerate()
        .map(|(order, &i)| Pick {
            label: String::new(),
            pick_order: order,
            design: cands[i].clone(),
        })
        .collect();
    picks.sort_by(|a, b| {
        a.design
            .c_ms
            .total_cmp(&b.design.c_ms)
            .then((a.design.generation, a.design.index).cmp(&(b.design.generation, b.design.index)))
    });
    for (i, p) in picks.iter_mut().enumerate() {
        p.label = label(i);
    }
    Ok(Selection {
        k_requested: k,
        front_size: n,
        picks,
        min_pairwise_distance: min_d,
        note,
    })
}

/// The normalised (C_MS, lift) coordinates of a subset `keys` of `front`, in the
/// front's own scaling (what [`select`] measures distances in). Keys not on the front
/// are skipped.
pub fn normalised_points(front: &[Candidate], keys: &[(u32, u32)]) -> Vec<(f64, f64)> {
    let mut cands = front.to_vec();
    cands.sort_by_key(|c| (c.generation, c.index));
    cands.dedup_by_key(|c| (c.generation, c.index));
    let pts = normalised(&cands);
    keys.iter()
        .filter_map(|k| {
            cands
                .iter()
                .position(|c| (c.generation, c.index) == *k)
                .map(|i| pts[i])
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_continue_past_z() {
        assert_eq!(label(0), "EV-A");
        assert_eq!(label(12), "EV-M");
        assert_eq!(label(25), "EV-Z");
        assert_eq!(label(26), "EV-AA");
        assert_eq!(label(27), "EV-AB");
        assert_eq!(label(26 + 26 * 26), "EV-AAA");
    }
}
