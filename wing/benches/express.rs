//! Genotype → buildable wing: [`Morphospace::express`] (decode, validate, snap twist
//! stiffness to the wire catalogue) and the wing's JSON, per genotype. The coordinator
//! expresses every design of a generation while the workers wait for its jobs, so this
//! is on the farm's critical path between two generations.
//!
//! `cargo bench -p wing --bench express`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use wing::morphospace::Morphospace;

/// `n` genotypes spread over the morphospace's gene bounds (a fixed LCG: the same set
/// every run).
fn genotypes(m: &Morphospace, n: usize) -> Vec<Vec<f64>> {
    let specs = m.genes();
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| {
            specs
                .iter()
                .map(|g| g.lo + (g.hi - g.lo) * next())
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
