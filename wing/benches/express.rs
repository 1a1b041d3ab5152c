//! Genotype → buildable wing: [`Morphospace::express`] (decode, validate, snap twist
//! stiffness to the wire catalogue) and the wing's JSON, per genotype. The coordinator
//! expresses every design of a generation while the workers wait for its jobs, so this
//! is on the farm's critical path between two generations.
//!
//! `cargo bench -p wing --bench express`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use wing::morphospace::Morphospace;

/// `n` genotypes spread over the morphospace's gene bounds: one golden-ratio (Weyl)
/// sequence walked gene after gene, genotype after genotype (the same set every run).
fn genotypes(m: &Morphospace, n: usize) -> Vec<Vec<f64>> {
    const GOLDEN: f64 = 0.618_033_988_749_894_9;
    let specs = m.genes();
    (0..n)
        .map(|i| {
            specs
                .iter()
                .enumerate()
                .map(|(j, g)| {
                    let u = (0.5 + (i * specs.len() + j) as f64 * GOLDEN).fract();
                    g.lo + (g.hi - g.lo) * u
                })
                .collect()
        })
        .collect()
}

fn express(c: &mut Criterion) {
    let m = Morphospace::default();
    let genes = genotypes(&m, 100);
    let mut group = c.benchmark_group("express_100_genotypes");
    group.bench_function("express", |b| {
        b.iter(|| {
            for g in &genes {
                let _ = black_box(m.express(black_box(g)));
            }
        })
    });
    let wings: Vec<_> = genes.iter().filter_map(|g| m.express(g).ok()).collect();
    assert_eq!(wings.len(), genes.len(), "every genotype expresses");
    group.bench_function("to_json_value", |b| {
        b.iter(|| {
            for w in &wings {
                let _ = black_box(serde_json::to_value(black_box(w)));
            }
        })
    });
    group.bench_function("to_json_string", |b| {
        b.iter(|| {
            for w in &wings {
                let _ = black_box(serde_json::to_string(black_box(w)));
            }
        })
    });
    group.finish();
}

criterion_group!(benches, express);
criterion_main!(benches);
