//! Evaluations per second per core of the chain and rapier3d engines for B = 1…6 and 10
//! blades, and their time-step convergence (printed before the timings). The rapier
//! group also times the 5-blade wing with twist joints only (5 links instead of 10).
//!
//! `cargo bench -p wing --bench sim`

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use wing::sim::{EngineKind, SimOptions, simulate};
use wing::{Blade, Spring, Wing};

/// A 250 mm wing of `b` equal blades, every twist and bend joint elastic (2B DOFs), rib
/// springs on the 0.3 mm gauge: the most expensive wing of its blade count.
fn bench_wing(b: usize) -> Wing {
    let spring = |k: f64, c: f64| {
        Some(Spring {
            stiffness_nm_per_rad: k,
            damping_nms_per_rad: c,
        })
    };
    Wing {
        label: format!("bench-{b}"),
        root_offset_m: 0.0,
        blades: (0..b)
            .map(|i| Blade {
                span_m: 0.25 / b as f64,
                chord_m: 0.08 - 0.03 * i as f64 / b as f64,
                mass_kg: 1.2e-3 / b as f64,
                pitch_axis_chords: 0.0,
                twist: spring(6.5e-3, 2e-5),
                bend: spring(0.5, 1e-4),
            })
            .collect(),
    }
}

/// [`bench_wing`] with every bend joint rigid: B DOFs, no gimbal links in rapier.
fn twist_only_wing(b: usize) -> Wing {
    let mut w = bench_wing(b);
    w.label = format!("bench-twist-{b}");
    for blade in &mut w.blades {
        blade.bend = None;
    }
    w
}

fn convergence_of(engine: EngineKind) {
    println!(
        "time-step convergence, {} engine, 5-blade bench wing (mean lift N, power W, peak torque N·m):",
        engine.name()
    );
    for dt_ms in [2.0, 1.0, 0.5, 0.25, 0.125] {
        let opts = SimOptions {
            dt_s: dt_ms / 1000.0,
            ..SimOptions::default()
        };
        match simulate(engine, &bench_wing(5), &opts) {
            Ok(r) => println!(
                "  dt {dt_ms} ms: lift {:.6}  power {:.6}  torque {:.6}",
                r.mean_lift_n, r.mean_power_w, r.peak_torque_nm
            ),
            Err(e) => println!("  dt {dt_ms} ms: {e}"),
        }
    }
}

fn chain(c: &mut Criterion) {
    convergence_of(EngineKind::Chain);
    let opts = SimOptions::default();
    let mut group = c.benchmark_group("chain_2s_eval");
    for b in [1usize, 2, 3, 4, 5, 6, 10] {
        let wing = bench_wing(b);
        group.bench_with_input(BenchmarkId::from_parameter(b), &wing, |bench, w| {
            bench.iter(|| simulate(EngineKind::Chain, black_box(w), &opts))
        });
    }
    group.finish();
}

/// On-CPU time of the calling thread, ns (Linux `/proc/thread-self/schedstat`, first
/// field), or `None` where that file does not exist.
fn thread_cpu_ns() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

/// On-CPU time per evaluation, ms: the median over 3 batches, each of enough
/// evaluations to take ≥ 0.3 s of wall time (the kernel's per-thread run time is only
/// brought up to date at scheduler ticks, so one short evaluation cannot be timed
/// alone). On a loaded machine wall time overstates the cost by the share of the core
/// the process did not get; this does not.
fn cpu_ms_per_eval(engine: EngineKind, wing: &Wing) -> Option<f64> {
    let opts = SimOptions::default();
    let t = std::time::Instant::now();
    simulate(engine, wing, &opts).ok()?;
    let once = t.elapsed().as_secs_f64().max(1e-5);
    let n = ((0.3 / once).ceil() as usize).max(1);
    let mut ms = Vec::with_capacity(3);
    for _ in 0..3 {
        let t0 = thread_cpu_ns()?;
        for _ in 0..n {
            black_box(simulate(engine, black_box(wing), &opts)).ok()?;
        }
        let t1 = thread_cpu_ns()?;
        ms.push((t1 - t0) as f64 / 1e6 / n as f64);
    }
    ms.sort_by(f64::total_cmp);
    ms.get(1).copied()
}

fn cpu_table() {
    println!("on-CPU time per 2 s evaluation (median of 3 batches), ms, and evaluations/s/core:");
    let mut wings: Vec<(String, Wing)> = [1usize, 2, 3, 4, 5, 6, 10]
        .iter()
        .map(|&b| (format!("B={b}"), bench_wing(b)))
        .collect();
    wings.push(("B=5 twist only".into(), twist_only_wing(5)));
    for (name, w) in &wings {
        let c = cpu_ms_per_eval(EngineKind::Chain, w);
        let r = cpu_ms_per_eval(EngineKind::Rapier, w);
        match (c, r) {
            (Some(c), Some(r)) => println!(
                "  {name}: chain {c:.2} ms ({:.0}/s), rapier {r:.2} ms ({:.1}/s), ratio {:.1}",
                1e3 / c,
                1e3 / r,
                r / c
            ),
            _ => println!("  {name}: no per-thread CPU clock on this system"),
        }
    }
}

fn rapier(c: &mut Criterion) {
    convergence_of(EngineKind::Rapier);
    cpu_table();
    let opts = SimOptions::default();
    let mut group = c.benchmark_group("rapier_2s_eval");
    group.sample_size(10);
    for b in [1usize, 2, 3, 4, 5, 6, 10] {
        let wing = bench_wing(b);
        group.bench_with_input(BenchmarkId::from_parameter(b), &wing, |bench, w| {
            bench.iter(|| simulate(EngineKind::Rapier, black_box(w), &opts))
        });
    }
    let wing = twist_only_wing(5);
    group.bench_with_input(BenchmarkId::new("twist_only", 5), &wing, |bench, w| {
        bench.iter(|| simulate(EngineKind::Rapier, black_box(w), &opts))
    });
    group.finish();
}

criterion_group!(benches, chain, rapier);
criterion_main!(benches);
