//! Transfer selection: the picks spread over (C_MS, lift) better than random picks,
//! include the extremes, do not depend on the input's row order, and the edge cases
//! (k > front, k = 0, empty, non-finite, duplicates, ties) behave as documented.

use analysis::select::{self, Candidate, label, min_pairwise_distance, select};

/// A deterministic pseudo-random stream (64-bit LCG, Knuth's constants), in [0, 1).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn cand(generation: u32, index: u32, c_ms: f64, lift_n: f64) -> Candidate {
    Candidate {
        generation,
        index,
        blades: Some(1 + index % 6),
        span_m: Some(0.1 + 0.004 * f64::from(index)),
        c_ms,
        lift_n,
    }
}

/// A 60-design front: C_MS clustered at low values (as fronts are), lift rising with
/// C_MS with scatter.
fn fixed_front() -> Vec<Candidate> {
    let mut r = Lcg(2026);
    (0..60)
        .map(|i| {
            let u = r.next();
            let c = 0.12 + 0.8 * u * u;
            let lift = 0.14 * c * c + 0.01 * r.next();
            cand(i / 20, i % 20, c, lift)
        })
        .collect()
}

fn keys(s: &select::Selection) -> Vec<(u32, u32)> {
    s.picks
        .iter()
        .map(|p| (p.design.generation, p.design.index))
        .collect()
}

#[test]
fn picks_spread_better_than_random_and_include_the_extremes() {
    let front = fixed_front();
    let s = select(&front, 13).unwrap();
    assert_eq!(s.picks.len(), 13);
    assert_eq!(s.front_size, 60);
    assert!(s.note.is_none());
    let picked = keys(&s);
    let d_sel = min_pairwise_distance(&select::normalised_points(&front, &picked)).unwrap();
    assert!((d_sel - s.min_pairwise_distance.unwrap()).abs() < 1e-15);
    // 500 random 13-subsets of the same front: at least 95 % are less spread than the
    // maximin pick.
    let mut r = Lcg(7);
    let mut worse = 0;
    for _ in 0..500 {
        let mut idx: Vec<usize> = (0..front.len()).collect();
        for i in (1..idx.len()).rev() {
            let j = (r.next() * (i + 1) as f64) as usize;
            idx.swap(i, j);
        }
        let ks: Vec<(u32, u32)> = idx[..13]
            .iter()
            .map(|&i| (front[i].generation, front[i].index))
            .collect();
        let d = min_pairwise_distance(&select::normalised_points(&front, &ks)).unwrap();
        if d < d_sel {
            worse += 1;
        }
    }
    // Not every one: the four extremes are forced in first, and two of them can sit
    // close together (the smallest-C_MS and the smallest-lift design), which caps the
    // smallest distance; on this front 494 of the 500 are less spread.
    assert!(
        worse >= 475,
        "only {worse} of 500 random picks are less spread than the maximin one"
    );
    // The extremes of both axes are among the picks.
    let by = |f: &dyn Fn(&Candidate) -> f64, max: bool| {
        let c = front
            .iter()
            .max_by(|a, b| {
                let (x, y) = (f(a), f(b));
                if max {
                    x.total_cmp(&y)
                } else {
                    y.total_cmp(&x)
                }
            })
            .unwrap();
        (c.generation, c.index)
    };
    for e in [
        by(&|c| c.c_ms, false),
        by(&|c| c.c_ms, true),
        by(&|c| c.lift_n, false),
        by(&|c| c.lift_n, true),
    ] {
        assert!(picked.contains(&e), "extreme {e:?} not picked: {picked:?}");
    }
    // The first picks are the extremes, in the documented order.
    let first: Vec<(u32, u32)> = {
        let mut p = s.picks.clone();
        p.sort_by_key(|p| p.pick_order);
        p.iter()
            .take(2)
            .map(|p| (p.design.generation, p.design.index))
            .collect()
    };
    assert_eq!(first, vec![by(&|c| c.c_ms, false), by(&|c| c.c_ms, true)]);
}

#[test]
fn labels_follow_c_ms() {
    let s = select(&fixed_front(), 13).unwrap();
    for (i, p) in s.picks.iter().enumerate() {
        assert_eq!(p.label, label(i));
        if i > 0 {
            assert!(s.picks[i - 1].design.c_ms <= p.design.c_ms);
        }
    }
    assert_eq!(s.picks[0].label, "EV-A");
    assert_eq!(s.picks[12].label, "EV-M");
}

#[test]
fn independent_of_row_order() {
    let front = fixed_front();
    let a = select(&front, 13).unwrap();
    let mut rev = front.clone();
    rev.reverse();
    let b = select(&rev, 13).unwrap();
    let mut shuffled = front.clone();
    let mut r = Lcg(99);
    for i in (1..shuffled.len()).rev() {
        let j = (r.next() * (i + 1) as f64) as usize;
        shuffled.swap(i, j);
    }
    let c = select(&shuffled, 13).unwrap();
    assert_eq!(a, b);
    assert_eq!(a, c);
    // And the same call twice gives the same answer.
    assert_eq!(a, select(&front, 13).unwrap());
}

#[test]
fn k_beyond_the_front_picks_everything_with_a_note() {
    let front: Vec<Candidate> = (0..5)
        .map(|i| cand(0, i, 0.1 * f64::from(i + 1), 0.01 * f64::from(i)))
        .collect();
    let s = select(&front, 13).unwrap();
    assert_eq!(s.picks.len(), 5);
    let note = s.note.expect("a note");
    assert!(note.contains("13") && note.contains('5'), "{note}");
    // Exactly the front's size: no note.
    assert!(select(&front, 5).unwrap().note.is_none());
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let front = fixed_front();
    let e = select(&front, 0).unwrap_err().to_string();
    assert!(e.contains('k'), "{e}");
    let e = select(&[], 3).unwrap_err().to_string();
    assert!(e.contains("empty"), "{e}");
    let mut bad = front.clone();
    bad[7].lift_n = f64::NAN;
    let e = select(&bad, 3).unwrap_err().to_string();
    assert!(e.contains("non-finite") && e.contains("0/7"), "{e}");
}

#[test]
fn duplicates_and_ties() {
    // The same design twice counts once.
    let mut front: Vec<Candidate> = (0..4)
        .map(|i| cand(1, i, 0.2 + 0.2 * f64::from(i), 0.05 * f64::from(i)))
        .collect();
    front.push(front[2].clone());
    let s = select(&front, 10).unwrap();
    assert_eq!(s.front_size, 4);
    assert_eq!(s.picks.len(), 4);
    // Two designs at the same point: the smaller (generation, index) wins.
    let front = vec![
        cand(3, 1, 0.5, 0.05),
        cand(2, 9, 0.5, 0.05),
        cand(0, 0, 0.1, 0.0),
        cand(0, 1, 0.9, 0.1),
    ];
    let s = select(&front, 3).unwrap();
    let k = keys(&s);
    assert!(k.contains(&(2, 9)) && !k.contains(&(3, 1)), "{k:?}");
    // k = 1 is the smallest C_MS.
    let s = select(&front, 1).unwrap();
    assert_eq!(keys(&s), vec![(0, 0)]);
    // A front with no spread at all still picks k distinct designs.
    let flat: Vec<Candidate> = (0..6).map(|i| cand(0, i, 0.4, 0.02)).collect();
    let s = select(&flat, 3).unwrap();
    assert_eq!(keys(&s).len(), 3);
    assert_eq!(s.min_pairwise_distance, Some(0.0));
}
