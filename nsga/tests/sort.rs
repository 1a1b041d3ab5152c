//! Property tests of non-dominated sorting and crowding against naive references.

use nsga::crowding::crowding_distances;
use nsga::sort::{constrained_ranks, dominates, non_dominated_ranks};
use proptest::prelude::*;

/// The textbook O(M N²)-per-front reference: peel off the non-dominated set repeatedly.
fn naive_ranks(obj: &[f64], m: usize) -> Vec<u32> {
    let n = obj.len() / m;
    let row = |i: usize| &obj[i * m..(i + 1) * m];
    let mut rank = vec![u32::MAX; n];
    let mut r = 0;
    while rank.contains(&u32::MAX) {
        let current: Vec<usize> = (0..n)
            .filter(|&i| rank[i] == u32::MAX)
            .filter(|&i| !(0..n).any(|j| (rank[j] == u32::MAX) && dominates(row(j), row(i))))
            .collect();
        for i in current {
            rank[i] = r;
        }
        r += 1;
    }
    rank
}

/// Points with few distinct values, so ties and exact duplicates are common.
fn points(m: usize) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(0u8..6, 0..60 * m).prop_map(move |mut v| {
        v.truncate(v.len() / m * m);
        v.into_iter().map(f64::from).collect()
    })
}

fn continuous(m: usize) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-1.0f64..1.0, 0..200 * m).prop_map(move |mut v| {
        v.truncate(v.len() / m * m);
        v
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn ranks_match_naive_with_ties(
        (m, pts) in (1usize..=5).prop_flat_map(|m| points(m).prop_map(move |p| (m, p)))
    ) {
        prop_assert_eq!(non_dominated_ranks(&pts, m), naive_ranks(&pts, m));
    }

    #[test]
    fn ranks_match_naive_2d(pts in points(2)) {
        prop_assert_eq!(non_dominated_ranks(&pts, 2), naive_ranks(&pts, 2));
    }

    #[test]
    fn ranks_match_naive_3d(pts in points(3)) {
        prop_assert_eq!(non_dominated_ranks(&pts, 3), naive_ranks(&pts, 3));
    }

    #[test]
    fn ranks_match_naive_continuous(pts2 in continuous(2), pts3 in continuous(3)) {
        prop_assert_eq!(non_dominated_ranks(&pts2, 2), naive_ranks(&pts2, 2));
        prop_assert_eq!(non_dominated_ranks(&pts3, 3), naive_ranks(&pts3, 3));
    }

    #[test]
    fn constrained_ranks_follow_deb_rules(
        pts in points(2),
        cv_raw in prop::collection::vec(0u8..4, 0..60),
    ) {
        let n = pts.len() / 2;
        let cv: Vec<f64> = (0..n).map(|i| f64::from(*cv_raw.get(i).unwrap_or(&0)) * 0.5).collect();
        let ranks = constrained_ranks(&pts, 2, &cv);
        // Reference: constrained domination, then naive peeling.
        let cdom = |a: usize, b: usize| {
            let (fa, fb) = (cv[a] <= 0.0, cv[b] <= 0.0);
            match (fa, fb) {
                (true, false) => true,
                (false, true) => false,
                (false, false) => cv[a] < cv[b],
                (true, true) => dominates(&pts[a * 2..a * 2 + 2], &pts[b * 2..b * 2 + 2]),
            }
        };
        let mut expect = vec![u32::MAX; n];
        let mut r = 0;
        while expect.contains(&u32::MAX) {
            let cur: Vec<usize> = (0..n)
                .filter(|&i| expect[i] == u32::MAX)
                .filter(|&i| !(0..n).any(|j| expect[j] == u32::MAX && cdom(j, i)))
                .collect();
            for i in cur { expect[i] = r; }
            r += 1;
        }
        prop_assert_eq!(ranks, expect);
    }

    #[test]
    fn crowding_boundaries_infinite_interior_finite(pts in continuous(2)) {
        let n = pts.len() / 2;
        prop_assume!(n >= 3);
        let members: Vec<usize> = (0..n).collect();
        let d = crowding_distances(&pts, 2, &members);
        for j in 0..2 {
            let lo = (0..n).min_by(|&a, &b| pts[a * 2 + j].total_cmp(&pts[b * 2 + j])).unwrap();
            let hi = (0..n).max_by(|&a, &b| pts[a * 2 + j].total_cmp(&pts[b * 2 + j])).unwrap();
            prop_assert!(d[lo].is_infinite() && d[hi].is_infinite());
        }
        prop_assert!(d.iter().all(|v| *v >= 0.0));
        // At most 2 * M boundary points are infinite.
        prop_assert!(d.iter().filter(|v| v.is_infinite()).count() <= 4);
    }
}

#[test]
fn ranks_match_naive_on_large_random_sets() {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha12Rng::seed_from_u64(5);
    for m in [2, 3, 4] {
        let pts: Vec<f64> = (0..1500 * m).map(|_| rng.random::<f64>()).collect();
        assert_eq!(
            non_dominated_ranks(&pts, m),
            naive_ranks(&pts, m),
            "m = {m}"
        );
    }
}
