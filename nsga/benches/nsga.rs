//! Criterion benchmarks of the NSGA-II engine: non-dominated sorting of 10,000 random
//! points (2 and 3 objectives) and a whole 25,000-evaluation ZDT1 run in-process.

use criterion::{Criterion, criterion_group, criterion_main};
use nsga::sort::non_dominated_ranks;
use nsga::{Config, RunOptions, TestProblem, run_with};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha12Rng;
use std::hint::black_box;

fn sorting(c: &mut Criterion) {
    let mut rng = ChaCha12Rng::seed_from_u64(1);
    for m in [2usize, 3] {
        let pts: Vec<f64> = (0..10_000 * m).map(|_| rng.random::<f64>()).collect();
        c.bench_function(&format!("nds_10000_random_m{m}"), |b| {
            b.iter(|| non_dominated_ranks(black_box(&pts), m))
        });
    }
}

fn whole_run(c: &mut Criterion) {
    let mut group = c.benchmark_group("zdt1_pop100_gen250");
    group.sample_size(20);
    let only_final = RunOptions {
        reference_point: None,
        per_generation: false,
    };
    let every = RunOptions {
        reference_point: None,
        per_generation: true,
    };
    group.bench_function("final_indicators", |b| {
        b.iter(|| {
            run_with(
                &TestProblem::Zdt1,
                Config::default(),
                black_box(1),
                &only_final,
            )
        })
    });
    group.bench_function("per_generation_hv_igd", |b| {
        b.iter(|| run_with(&TestProblem::Zdt1, Config::default(), black_box(1), &every))
    });
    group.finish();
}

criterion_group!(benches, sorting, whole_run);
criterion_main!(benches);
