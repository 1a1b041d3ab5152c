//! Time-step convergence of the chain engine across the default morphospace: mean lift
//! at dt = 1 ms against dt = 0.5 ms over 200 uniform random genotypes (SplitMix64 seed
//! 99, the seed of the figures in BENCHMARKS.md). Prints median, p95 and max of the
//! relative change; asserts the bounds the pitch end-stops are meant to deliver (no
//! tumbling, so a converged mean lift for the bulk of the morphospace).

use wing::morphospace::Morphospace;
use wing::sim::{EngineKind, SimOptions, simulate};

use flapfarm_tests::rng::SplitMix64 as Rng;

#[test]
fn halving_dt_moves_mean_lift_little_across_the_morphospace() {
    let space = Morphospace::default();
    let mut rng = Rng::new(99);
    let coarse = SimOptions::default();
    let fine = SimOptions {
        dt_s: 5e-4,
        ..coarse
    };
    let mut changes = Vec::new();
    for i in 0..200 {
        let genes: Vec<f64> = space
            .genes()
            .iter()
            .map(|g| g.lo + (g.hi - g.lo) * rng.next_f64())
            .collect();
        let wing = space.express(&genes).expect("express");
        let a = simulate(EngineKind::Chain, &wing, &coarse).expect("1 ms");
        let b = simulate(EngineKind::Chain, &wing, &fine).expect("0.5 ms");
        // Relative to the finer lift, floored at 1 mN so near-zero-lift wings do not
        // divide by ~0 (an absolute 1 mN change there is what matters).
        let change = (a.mean_lift_n - b.mean_lift_n).abs() / b.mean_lift_n.abs().max(1e-3);
        assert!(change.is_finite(), "genotype {i}");
        changes.push(change);
    }
    changes.sort_by(f64::total_cmp);
    let q = |p: f64| changes[((changes.len() - 1) as f64 * p).round() as usize];
    let (median, p95, max) = (q(0.5), q(0.95), q(1.0));
    println!(
        "dt 1 ms → 0.5 ms, mean-lift change over 200 genotypes: median {:.2} %, p95 {:.2} %, max {:.2} %",
        100.0 * median,
        100.0 * p95,
        100.0 * max
    );
    assert!(median < 0.03, "median {median}");
    assert!(p95 < 0.15, "p95 {p95}");
}
