//! Crowding distance (Deb et al. 2002): how much room a point has around it in its front.
//!
//! For each objective the front is sorted; the two boundary points get `+∞` and each
//! interior point adds the gap between its neighbours divided by the objective's range in
//! the front. An objective whose range is zero contributes nothing. Fronts of one or two
//! points are all boundary. Larger is better (less crowded).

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
        assert!(crowding_distances(&obj, 2, &[0, 1]).iter().all(|d| d.is_infinite()));
    }
}
