//! Regression and CPU-time check for the rapier3d engine (a developer tool, not a test).
//!
//! `cargo run --release -p wing --example rapier_check -- dump FILE` writes, for every
//! shipped example wing and 100 random genotypes of the default morphospace (SplitMix64
//! seed 7), the rapier engine's mean lift (N), mean power (W), peak torque (N·m) and peak
//! twist (rad) at full precision. `... -- compare OLD NEW` prints the largest relative
//! change of each quantity between two dumps (relative to max(|old|, 1e-6)), so a change
//! of the engine or of rapier3d itself can be checked against the build it replaces;
//! `RAPIER_CHECK_PERTURB=1e-7 ... dump FILE` scales every blade mass by 1 + 1e-7 first,
//! to see how far f32 round-off alone moves each wing (some random genotypes are chaotic);
//! `RAPIER_CHECK_DT=2.5e-4` sets the time step.
//! `... -- cpu WING...` prints the on-CPU time per 2 s evaluation of each named wing
//! (`B1`…`B10`: the bench wings of `wing/benches/sim.rs`, every twist and bend joint
//! elastic; `T5`: the 5-blade bench wing with rigid bend joints), measured exactly as the
//! bench does (`/proc/thread-self/schedstat` around 3 batches of ≥ 0.3 s of evaluations,
//! median). Two builds of this tool run alternately per wing give an interleaved
//! before/after comparison on a shared machine (BENCHMARKS.md, Rapier engine).
//! `... -- run WING N` just evaluates WING N times (for `perf stat` / `perf record`).

use std::hint::black_box;

use wing::morphospace::Morphospace;
use wing::sim::{EngineKind, SimOptions, simulate};
use wing::{Blade, Spring, Wing};

use flapfarm_tests::rng::SplitMix64 as Rng;

fn examples_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/wings")
}

fn wings() -> Vec<Wing> {
    let mut out = Vec::new();
    let mut paths: Vec<_> = std::fs::read_dir(examples_dir())
        .expect("examples/wings")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    paths.sort();
    for p in paths {
        let text = std::fs::read_to_string(&p).expect("read");
        let mut w = Wing::from_json(&text).expect("wing");
        w.label = p.file_stem().expect("stem").to_string_lossy().into_owned();
        out.push(w);
    }
    let space = Morphospace::default();
    let mut rng = Rng::new(7);
    for i in 0..100 {
        let genes: Vec<f64> = space
            .genes()
            .iter()
            .map(|g| g.lo + (g.hi - g.lo) * rng.next_f64())
            .collect();
        let mut w = space.express(&genes).expect("express");
        w.label = format!("g{i}");
        out.push(w);
    }
    for b in [1, 3, 5, 10] {
        out.push(bench_wing(b));
    }
    out
}

/// The bench wing of `wing/benches/sim.rs` (kept identical): a 250 mm wing of `b` equal
/// blades, every twist and bend joint elastic.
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

fn dump(path: &str) {
    // RAPIER_CHECK_DT=seconds overrides the time step (default 1 ms).
    let opts = SimOptions {
        dt_s: std::env::var("RAPIER_CHECK_DT")
            .ok()
            .map_or(SimOptions::default().dt_s, |s| {
                s.parse().expect("RAPIER_CHECK_DT is a number")
            }),
        ..SimOptions::default()
    };
    let mut text = String::new();
    // RAPIER_CHECK_PERTURB=eps scales every blade mass by 1 + eps: with eps ~ 1e-7 (f32
    // round-off) it shows how far round-off alone moves each wing's results.
    let eps: f64 = std::env::var("RAPIER_CHECK_PERTURB").ok().map_or(0.0, |s| {
        s.parse().expect("RAPIER_CHECK_PERTURB is a number")
    });
    for mut w in wings() {
        for b in &mut w.blades {
            b.mass_kg *= 1.0 + eps;
        }
        match simulate(EngineKind::Rapier, &w, &opts) {
            Ok(r) => text.push_str(&format!(
                "{} {:e} {:e} {:e} {:e}\n",
                w.label, r.mean_lift_n, r.mean_power_w, r.peak_torque_nm, r.peak_twist_rad
            )),
            Err(e) => text.push_str(&format!("{} error {e}\n", w.label)),
        }
    }
    std::fs::write(path, text).expect("write");
}

fn compare(a: &str, b: &str) {
    let read = |p: &str| std::fs::read_to_string(p).expect("read");
    let (ta, tb) = (read(a), read(b));
    let names = ["lift", "power", "torque", "twist"];
    let mut worst: [(f64, String); 4] = std::array::from_fn(|_| (0.0, String::new()));
    let mut shipped: [f64; 4] = [0.0; 4];
    let mut rels: [Vec<f64>; 4] = std::array::from_fn(|_| Vec::new());
    for (la, lb) in ta.lines().zip(tb.lines()) {
        let fa: Vec<&str> = la.split_whitespace().collect();
        let fb: Vec<&str> = lb.split_whitespace().collect();
        assert_eq!(fa[0], fb[0], "same wing order");
        if fa[1] == "error" || fb[1] == "error" {
            println!("{}: {la} | {lb}", fa[0]);
            continue;
        }
        for k in 0..4 {
            let x: f64 = fa[k + 1].parse().expect("number");
            let y: f64 = fb[k + 1].parse().expect("number");
            let rel = (x - y).abs() / x.abs().max(1e-6);
            rels[k].push(rel);
            if !fa[0].starts_with('g') && !fa[0].starts_with("bench") {
                shipped[k] = shipped[k].max(rel);
            }
            if rel > worst[k].0 {
                worst[k] = (rel, fa[0].to_string());
            }
        }
    }
    for k in 0..4 {
        rels[k].sort_by(f64::total_cmp);
        println!(
            "{}: max relative change {:.3e} ({}), median {:.3e}, max over the shipped wings {:.3e}",
            names[k],
            worst[k].0,
            worst[k].1,
            rels[k][rels[k].len() / 2],
            shipped[k]
        );
    }
}

/// On-CPU time of the calling thread, ns (Linux `/proc/thread-self/schedstat`).
fn thread_cpu_ns() -> u64 {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").expect("schedstat");
    text.split_whitespace()
        .next()
        .and_then(|s| s.parse().ok())
        .expect("schedstat field")
}

/// Median over 3 batches of ≥ 0.3 s wall each, ms of CPU per evaluation (as the bench).
fn cpu_ms_per_eval(wing: &Wing) -> f64 {
    let opts = SimOptions::default();
    let t = std::time::Instant::now();
    simulate(EngineKind::Rapier, wing, &opts).expect("sim");
    let once = t.elapsed().as_secs_f64().max(1e-5);
    let n = ((0.3 / once).ceil() as usize).max(1);
    let mut ms = Vec::with_capacity(3);
    for _ in 0..3 {
        let t0 = thread_cpu_ns();
        for _ in 0..n {
            black_box(simulate(EngineKind::Rapier, black_box(wing), &opts)).expect("sim");
        }
        let t1 = thread_cpu_ns();
        ms.push((t1 - t0) as f64 / 1e6 / n as f64);
    }
    ms.sort_by(f64::total_cmp);
    ms[1]
}

fn named_wing(name: &str) -> Wing {
    if let Some(b) = name.strip_prefix('B') {
        bench_wing(b.parse().expect("blade count"))
    } else if let Some(b) = name.strip_prefix('T') {
        let mut w = bench_wing(b.parse().expect("blade count"));
        for blade in &mut w.blades {
            blade.bend = None;
        }
        w
    } else {
        panic!("wing names are B<n> or T<n>");
    }
}

fn cpu(names: &[String]) {
    for name in names {
        let wing = named_wing(name);
        let ms = cpu_ms_per_eval(&wing);
        println!("{name} {ms:.3} ms {:.1}/s", 1e3 / ms);
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    match args.get(1).map(String::as_str) {
        Some("dump") => dump(&args[2]),
        Some("compare") => compare(&args[2], &args[3]),
        Some("cpu") => cpu(&args[2..]),
        Some("run") => {
            let w = named_wing(&args[2]);
            let n: usize = args[3].parse().expect("count");
            for _ in 0..n {
                black_box(simulate(
                    EngineKind::Rapier,
                    black_box(&w),
                    &SimOptions::default(),
                ))
                .expect("sim");
            }
        }
        _ => {
            eprintln!("usage: rapier_check dump FILE | compare OLD NEW | cpu WING... | run WING N")
        }
    }
}
