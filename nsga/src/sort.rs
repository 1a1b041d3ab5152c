//! Non-dominated sorting: the rank (front index, 0 = non-dominated) of every point.
//!
//! Objectives are minimised and stored row-major in one flat slice (`n * m` values).
//! The algorithms, all exact and all giving the same ranks as Deb's O(MN²) fast
//! non-dominated sort:
//!
//! - **M = 1:** rank = number of distinct smaller values.
//! - **M = 2:** sort lexicographically, then sweep: a point is dominated by front `k` iff
//!   the smallest f2 seen in front `k` is ≤ its f2; that predicate holds for a prefix of
//!   the fronts, so its front is found by binary search. O(N log N).
//! - **M = 3:** the same sweep, with each front keeping its 2-D staircase (the minimal
//!   points of its (f2, f3) projection, sorted by f2); a query is a binary search in
//!   the staircase. O(N log N · log F) for F fronts (the Jensen/Fortin idea of
//!   sweeping in f1 and answering 2-D dominance queries).
//! - **M ≥ 4:** Deb's fast non-dominated sort.
//!
//! Exact duplicates never dominate each other: they are collapsed before the sweep and
//! share a rank. Values are compared with `f64::total_cmp` for the sort, so NaN cannot
//! panic, but callers should pass finite values (the engine treats a non-finite
//! objective as a failed evaluation).

use std::cmp::Ordering;

/// A `u64` whose unsigned order is `f64::total_cmp`'s, with -0.0 taken as 0.0.
fn order_key(x: f64) -> u64 {
    let b = (x + 0.0).to_bits();
    if b >> 63 == 1 { !b } else { b | (1 << 63) }
}

fn lex_cmp(a: &[f64], b: &[f64]) -> Ordering {
    for (x, y) in a.iter().zip(b) {
        match (x + 0.0).total_cmp(&(y + 0.0)) {
            Ordering::Equal => continue,
            o => return o,
        }
    }
    Ordering::Equal
}

/// Whether `a` Pareto-dominates `b` (minimisation): no worse in every objective and
/// strictly better in at least one.
pub fn dominates(a: &[f64], b: &[f64]) -> bool {
    let mut strictly = false;
    for (x, y) in a.iter().zip(b) {
        if x > y {
            return false;
        }
        if x < y {
            strictly = true;
        }
    }
    strictly
}

/// The non-dominated rank of each of the `objectives.len() / m` points (row-major,
/// minimised). Rank 0 is the non-dominated front.
///
/// `m` must be ≥ 1; a trailing partial row (when `m` does not divide the length) is
/// ignored, and `m = 0` or an empty input gives an empty output.
pub fn non_dominated_ranks(objectives: &[f64], m: usize) -> Vec<u32> {
    if m == 0 {
        return Vec::new();
    }
    let n = objectives.len() / m;
    let row = |i: u32| &objectives[i as usize * m..(i as usize + 1) * m];
    // Lexicographic order. For 2 and 3 objectives sort packed integer keys (a monotone
    // map of the f64 order, -0.0 folded onto 0.0), much faster than indirect float
    // comparisons.
    let order: Vec<u32> = match m {
        2 => {
            let mut keyed: Vec<(u64, u64, u32)> = (0..n as u32)
                .map(|i| {
                    let r = row(i);
                    (order_key(r[0]), order_key(r[1]), i)
                })
                .collect();
            keyed.sort_unstable();
            keyed.into_iter().map(|k| k.2).collect()
        }
        3 => {
            let mut keyed: Vec<(u64, u64, u64, u32)> = (0..n as u32)
                .map(|i| {
                    let r = row(i);
                    (order_key(r[0]), order_key(r[1]), order_key(r[2]), i)
                })
                .collect();
            keyed.sort_unstable();
            keyed.into_iter().map(|k| k.3).collect()
        }
        _ => {
            let mut order: Vec<u32> = (0..n as u32).collect();
            order.sort_unstable_by(|&a, &b| lex_cmp(row(a), row(b)));
            order
        }
    };
    // Collapse exact duplicates: `unique` holds the first of each run, `rep` maps a
    // sorted position to its representative's position in `unique`.
    let mut unique: Vec<u32> = Vec::with_capacity(n);
    let mut rep: Vec<u32> = Vec::with_capacity(n);
    for &i in &order {
        let same = unique.last().is_some_and(|&u| row(u) == row(i));
        if !same {
            unique.push(i);
        }
        rep.push(unique.len() as u32 - 1);
    }
    let unique_ranks = match m {
        1 => (0..unique.len() as u32).collect(),
        2 => sweep2(objectives, &unique),
        3 => sweep3(objectives, &unique),
        _ => deb_fast(objectives, m, &unique),
    };
    let mut ranks = vec![0u32; n];
    for (pos, &i) in order.iter().enumerate() {
        ranks[i as usize] = unique_ranks[rep[pos] as usize];
    }
    ranks
}

/// Ranks of distinct 2-objective points given in lexicographic order.
fn sweep2(obj: &[f64], sorted: &[u32]) -> Vec<u32> {
    // min_f2[k]: smallest f2 in front k; non-decreasing in k.
    let mut min_f2: Vec<f64> = Vec::new();
    let mut ranks = Vec::with_capacity(sorted.len());
    for &i in sorted {
        let f2 = obj[i as usize * 2 + 1];
        // Every earlier point has f1 <= ours and differs from us, so it dominates us iff
        // its f2 <= ours.
        let k = min_f2.partition_point(|&l| l <= f2);
        if k == min_f2.len() {
            min_f2.push(f2);
        } else {
            min_f2[k] = f2;
        }
        ranks.push(k as u32);
    }
    ranks
}

/// One front's 2-D staircase for [`sweep3`]: the minimal (f2, f3) points of the front,
/// f2 ascending and f3 strictly descending, kept as two parallel arrays so the binary
/// search touches only the f2 column.
#[derive(Default)]
struct Stair {
    f2: Vec<f64>,
    f3: Vec<f64>,
}

impl Stair {
    /// Whether some point of the staircase weakly dominates `(f2, f3)`.
    fn dominates(&self, f2: f64, f3: f64) -> bool {
        let idx = self.f2.partition_point(|&x| x <= f2);
        idx > 0 && self.f3[idx - 1] <= f3
    }

    /// Insert `(f2, f3)`, which no point of the staircase dominates, removing the points
    /// it dominates.
    fn insert(&mut self, f2: f64, f3: f64) {
        let pos = self.f2.partition_point(|&x| x < f2);
        let end = pos + self.f3[pos..].iter().take_while(|&&x| x >= f3).count();
        if end > pos {
            self.f2[pos] = f2;
            self.f3[pos] = f3;
            self.f2.drain(pos + 1..end);
            self.f3.drain(pos + 1..end);
        } else {
            self.f2.insert(pos, f2);
            self.f3.insert(pos, f3);
        }
    }
}

/// Ranks of distinct 3-objective points given in lexicographic order.
fn sweep3(obj: &[f64], sorted: &[u32]) -> Vec<u32> {
    let mut stairs: Vec<Stair> = Vec::new();
    let mut ranks = Vec::with_capacity(sorted.len());
    for &i in sorted {
        let base = i as usize * 3;
        let (f2, f3) = (obj[base + 1], obj[base + 2]);
        // Every earlier point has f1 <= ours and differs from us, so it dominates us iff
        // its (f2, f3) weakly dominates ours; that holds for a prefix of the fronts.
        let k = stairs.partition_point(|s| s.dominates(f2, f3));
        if k == stairs.len() {
            stairs.push(Stair::default());
        }
        stairs[k].insert(f2, f3);
        ranks.push(k as u32);
    }
    ranks
}

/// Deb et al.'s fast non-dominated sort over distinct points, for any M.
fn deb_fast(obj: &[f64], m: usize, pts: &[u32]) -> Vec<u32> {
    let n = pts.len();
    let row = |k: usize| &obj[pts[k] as usize * m..(pts[k] as usize + 1) * m];
    let mut dominated_count = vec![0u32; n];
    let mut dominates_list: Vec<Vec<u32>> = vec![Vec::new(); n];
    for a in 0..n {
        for b in a + 1..n {
            if dominates(row(a), row(b)) {
                dominates_list[a].push(b as u32);
                dominated_count[b] += 1;
            } else if dominates(row(b), row(a)) {
                dominates_list[b].push(a as u32);
                dominated_count[a] += 1;
            }
        }
    }
    let mut ranks = vec![0u32; n];
    let mut current: Vec<u32> = (0..n as u32)
        .filter(|&i| dominated_count[i as usize] == 0)
        .collect();
    let mut rank = 0;
    while !current.is_empty() {
        let mut next = Vec::new();
        for &a in &current {
            ranks[a as usize] = rank;
            for &b in &dominates_list[a as usize] {
                dominated_count[b as usize] -= 1;
                if dominated_count[b as usize] == 0 {
                    next.push(b);
                }
            }
        }
        current = next;
        rank += 1;
    }
    ranks
}

/// Ranks under Deb's constrained domination: a feasible point (`violation[i] <= 0`)
/// beats every infeasible one; feasible points are ranked by their objectives; infeasible
/// points come after all feasible fronts, one front per distinct total violation
/// (smaller first). The objective rows of infeasible points are ignored.
pub fn constrained_ranks(objectives: &[f64], m: usize, violation: &[f64]) -> Vec<u32> {
    let n = violation.len();
    let feasible: Vec<usize> = (0..n).filter(|&i| violation[i] <= 0.0).collect();
    let mut flat = Vec::with_capacity(feasible.len() * m);
    for &i in &feasible {
        flat.extend_from_slice(&objectives[i * m..(i + 1) * m]);
    }
    let feasible_ranks = non_dominated_ranks(&flat, m);
    let mut ranks = vec![0u32; n];
    let mut next = 0;
    for (&i, &r) in feasible.iter().zip(&feasible_ranks) {
        ranks[i] = r;
        next = next.max(r + 1);
    }
    let mut infeasible: Vec<usize> = (0..n).filter(|&i| violation[i] > 0.0).collect();
    infeasible.sort_by(|&a, &b| violation[a].total_cmp(&violation[b]));
    let mut last: Option<f64> = None;
    for i in infeasible {
        if last.is_some_and(|l| l != violation[i]) {
            next += 1;
        }
        last = Some(violation[i]);
        ranks[i] = next;
    }
    ranks
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_objective_hand_case() {
        // (1,4) (2,2) (4,1) front 0; (3,3) front 1; (4,4) front 2; duplicate (2,2) front 0.
        let pts = [1., 4., 2., 2., 4., 1., 3., 3., 4., 4., 2., 2.];
        assert_eq!(non_dominated_ranks(&pts, 2), vec![0, 0, 0, 1, 2, 0]);
    }

    #[test]
    fn three_objective_ties() {
        // (0,0,1) dominates (0,0,2); (0,1,0) is incomparable with both; (1,0,0) too.
        let pts = [0., 0., 2., 0., 0., 1., 0., 1., 0., 1., 0., 0., 1., 1., 1.];
        assert_eq!(non_dominated_ranks(&pts, 3), vec![1, 0, 0, 0, 1]);
    }

    #[test]
    fn constrained_domination_puts_feasible_first() {
        // Point 0 is infeasible but has the best objectives; it must rank after every
        // feasible point, and a smaller violation ranks before a larger one.
        let obj = [0., 0., 1., 1., 2., 2., 0., 0., 0., 0.];
        let cv = [0.5, 0.0, 0.0, 0.1, 0.5];
        assert_eq!(constrained_ranks(&obj, 2, &cv), vec![3, 0, 1, 2, 3]);
    }
}
