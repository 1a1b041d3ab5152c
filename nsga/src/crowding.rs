//! Crowding distance (Deb et al. 2002): how much room a point has around it in its front.
//!
//! For each objective the front is sorted; the two boundary points get `+∞` and each
//! interior point adds the gap between its neighbours divided by the objective's range in
//! the front. An objective whose range is zero contributes nothing. Fronts of one or two
//! points are all boundary. Larger is better (less crowded).

use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// Crowding distances of the points `members` (indices into the row-major, `m`-column
/// `objectives`), in the order of `members`.
pub fn crowding_distances(objectives: &[f64], m: usize, members: &[usize]) -> Vec<f64> {
    let k = members.len();
    let mut dist = vec![0.0; k];
    if k <= 2 {
        return vec![f64::INFINITY; k];
    }
    let mut order: Vec<usize> = (0..k).collect();
    for j in 0..m {
        let val = |p: usize| objectives[members[p] * m + j];
        order.sort_by(|&a, &b| val(a).total_cmp(&val(b)).then(a.cmp(&b)));
        let lo = val(order[0]);
        let hi = val(order[k - 1]);
        dist[order[0]] = f64::INFINITY;
        dist[order[k - 1]] = f64::INFINITY;
        let range = hi - lo;
        if range <= 0.0 || !range.is_finite() {
            continue;
        }
        for w in order.windows(3) {
            dist[w[1]] += (val(w[2]) - val(w[0])) / range;
        }
    }
    dist
}

/// Shrink a front to `keep` members by removing, one at a time, the member with the
/// smallest crowding distance and updating its neighbours' distances (the "pruning"
/// variant of NSGA-II's truncation, pymoo's `pcd`; Kukkonen & Deb 2006). Removing points
/// one by one never opens two adjacent gaps where one-shot truncation would, which
/// spreads the survivors better. Ties are broken by `tie_keys` (smaller goes first).
///
/// Objectives are normalised by the front's range at the start. Returns the kept
/// members (in the order of `members`) with their final crowding distances.
pub fn truncate_by_crowding(
    objectives: &[f64],
    m: usize,
    members: &[usize],
    keep: usize,
    tie_keys: &[u64],
) -> Vec<(usize, f64)> {
    let k = members.len();
    if keep >= k {
        return members
            .iter()
            .copied()
            .zip(crowding_distances(objectives, m, members))
            .collect();
    }
    const NONE: usize = usize::MAX;
    let val = |p: usize, j: usize| objectives[members[p] * m + j];
    // prev[j * k + p], next[j * k + p]: neighbours of p in objective j's order.
    let mut prev = vec![NONE; m * k];
    let mut next = vec![NONE; m * k];
    let mut range = vec![0.0; m];
    let mut order: Vec<usize> = (0..k).collect();
    for j in 0..m {
        order.sort_by(|&a, &b| val(a, j).total_cmp(&val(b, j)).then(a.cmp(&b)));
        for w in order.windows(2) {
            next[j * k + w[0]] = w[1];
            prev[j * k + w[1]] = w[0];
        }
        range[j] = val(order[k - 1], j) - val(order[0], j);
    }
    let distance = |p: usize, prev: &[usize], next: &[usize]| -> f64 {
        let mut d = 0.0;
        for j in 0..m {
            let (a, b) = (prev[j * k + p], next[j * k + p]);
            if a == NONE || b == NONE {
                return f64::INFINITY;
            }
            if range[j] > 0.0 && range[j].is_finite() {
                d += (val(b, j) - val(a, j)) / range[j];
            }
        }
        d
    };
    let mut dist: Vec<f64> = (0..k).map(|p| distance(p, &prev, &next)).collect();
    let mut alive = vec![true; k];
    // The next victim is the alive member smallest in (distance, tie key, position): a
    // min-heap with lazy deletion, an entry being current while its member is alive and
    // its distance key is the member's distance now (each update pushes a fresh entry).
    // O(k log k) over the whole truncation instead of a scan of all members per removal.
    let mut heap: BinaryHeap<Reverse<(u64, u64, usize)>> = (0..k)
        .map(|p| Reverse((total_order_key(dist[p]), tie_keys[p], p)))
        .collect();
    for _ in keep..k {
        let victim = loop {
            let Reverse((d, _, p)) = heap.pop().expect("every alive member has an entry");
            if alive[p] && d == total_order_key(dist[p]) {
                break p;
            }
        };
        alive[victim] = false;
        let mut touched = Vec::with_capacity(2 * m);
        for j in 0..m {
            let (a, b) = (prev[j * k + victim], next[j * k + victim]);
            if a != NONE {
                next[j * k + a] = b;
                touched.push(a);
            }
            if b != NONE {
                prev[j * k + b] = a;
                touched.push(b);
            }
        }
        for p in touched {
            dist[p] = distance(p, &prev, &next);
            heap.push(Reverse((total_order_key(dist[p]), tie_keys[p], p)));
        }
    }
    (0..k)
        .filter(|&p| alive[p])
        .map(|p| (members[p], dist[p]))
        .collect()
}

/// A `u64` whose unsigned order is exactly `f64::total_cmp`'s.
fn total_order_key(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 { !b } else { b | (1 << 63) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boundary_points_are_infinite_and_interior_analytic() {
        // Linear front f2 = 1 - f1 at f1 = 0, 0.25, 0.5, 1 (given out of order).
        let obj = [0.5, 0.5, 0.0, 1.0, 1.0, 0.0, 0.25, 0.75];
        let d = crowding_distances(&obj, 2, &[0, 1, 2, 3]);
        assert!(d[1].is_infinite() && d[2].is_infinite());
        // Point 0 (0.5): neighbours 0.25 and 1.0 in both objectives -> 2 * 0.75.
        assert!((d[0] - 1.5).abs() < 1e-12);
        // Point 3 (0.25): neighbours 0 and 0.5 -> 2 * 0.5.
        assert!((d[3] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn small_fronts_are_all_boundary() {
        let obj = [0.0, 1.0, 1.0, 0.0];
        assert!(
            crowding_distances(&obj, 2, &[0, 1])
                .iter()
                .all(|d| d.is_infinite())
        );
    }

    #[test]
    fn truncation_removes_the_most_crowded_one_at_a_time() {
        // Linear front f2 = 1 - f1 at f1 = 0, 0.1, 0.2, 0.5, 1.
        let f1 = [0.0, 0.1, 0.2, 0.5, 1.0];
        let obj: Vec<f64> = f1.iter().flat_map(|&x| [x, 1.0 - x]).collect();
        let keys = [0u64; 5];
        let kept: Vec<usize> = truncate_by_crowding(&obj, 2, &[0, 1, 2, 3, 4], 4, &keys)
            .into_iter()
            .map(|(p, _)| p)
            .collect();
        assert_eq!(kept, vec![0, 2, 3, 4]);
        // Down to 3: after removing 0.1, 0.2 (gap 0.5) is more crowded than 0.5 (gap 0.8).
        let kept = truncate_by_crowding(&obj, 2, &[0, 1, 2, 3, 4], 3, &keys);
        let ids: Vec<usize> = kept.iter().map(|k| k.0).collect();
        assert_eq!(ids, vec![0, 3, 4]);
        assert!(kept[0].1.is_infinite() && kept[2].1.is_infinite());
        assert!((kept[1].1 - 2.0).abs() < 1e-12);
    }

    /// The truncation written the plain way, as the test's reference: a scan of all
    /// alive members for each victim.
    fn truncate_by_scan(
        objectives: &[f64],
        m: usize,
        members: &[usize],
        keep: usize,
        tie_keys: &[u64],
    ) -> Vec<(usize, f64)> {
        let k = members.len();
        if keep >= k {
            return members
                .iter()
                .copied()
                .zip(crowding_distances(objectives, m, members))
                .collect();
        }
        const NONE: usize = usize::MAX;
        let val = |p: usize, j: usize| objectives[members[p] * m + j];
        // prev[j * k + p], next[j * k + p]: neighbours of p in objective j's order.
        let mut prev = vec![NONE; m * k];
        let mut next = vec![NONE; m * k];
        let mut range = vec![0.0; m];
        let mut order: Vec<usize> = (0..k).collect();
        for j in 0..m {
            order.sort_by(|&a, &b| val(a, j).total_cmp(&val(b, j)).then(a.cmp(&b)));
            for w in order.windows(2) {
                next[j * k + w[0]] = w[1];
                prev[j * k + w[1]] = w[0];
            }
            range[j] = val(order[k - 1], j) - val(order[0], j);
        }
        let distance = |p: usize, prev: &[usize], next: &[usize]| -> f64 {
            let mut d = 0.0;
            for j in 0..m {
                let (a, b) = (prev[j * k + p], next[j * k + p]);
                if a == NONE || b == NONE {
                    return f64::INFINITY;
                }
                if range[j] > 0.0 && range[j].is_finite() {
                    d += (val(b, j) - val(a, j)) / range[j];
                }
            }
            d
        };
        let mut dist: Vec<f64> = (0..k).map(|p| distance(p, &prev, &next)).collect();
        let mut alive = vec![true; k];
        for _ in keep..k {
            let victim = (0..k)
                .filter(|&p| alive[p])
                .min_by(|&a, &b| {
                    dist[a]
                        .total_cmp(&dist[b])
                        .then(tie_keys[a].cmp(&tie_keys[b]))
                })
                .expect("more members alive than kept");
            alive[victim] = false;
            let mut touched = Vec::with_capacity(2 * m);
            for j in 0..m {
                let (a, b) = (prev[j * k + victim], next[j * k + victim]);
                if a != NONE {
                    next[j * k + a] = b;
                    touched.push(a);
                }
                if b != NONE {
                    prev[j * k + b] = a;
                    touched.push(b);
                }
            }
            for p in touched {
                dist[p] = distance(p, &prev, &next);
            }
        }
        (0..k)
            .filter(|&p| alive[p])
            .map(|p| (members[p], dist[p]))
            .collect()
    }

    #[test]
    fn heap_truncation_matches_a_full_rescan() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha12Rng::seed_from_u64(11);
        for case in 0..200 {
            let m = 2 + case % 2;
            let k = 3 + case % 40;
            // Coarse values so equal distances (and, with few keys, equal tie keys) occur.
            let obj: Vec<f64> = (0..k * m)
                .map(|_| f64::from(rng.random_range(0..8u32)))
                .collect();
            let keys: Vec<u64> = (0..k).map(|_| rng.random_range(0..3u64)).collect();
            let members: Vec<usize> = (0..k).collect();
            let keep = rng.random_range(1..k);
            // Same members, same final distances, bit for bit.
            let fast = truncate_by_crowding(&obj, m, &members, keep, &keys);
            let slow = truncate_by_scan(&obj, m, &members, keep, &keys);
            assert_eq!(fast, slow, "case {case}");
        }
    }
}
