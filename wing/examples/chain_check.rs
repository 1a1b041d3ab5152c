//! Regression and timing check for the chain engine (a developer tool, not a test).
//!
//! `cargo run --release -p wing --example chain_check -- dump FILE` writes, for every
//! shipped example wing and 200 random genotypes of the default morphospace (SplitMix64
//! seed 7), the mean lift (N), mean power (W), peak torque (N·m) and peak twist (rad) at
//! full precision. `... -- compare OLD NEW` prints the largest relative change of each
//! quantity between two dumps (relative to max(|old|, floor): 1e-6 N, 1e-6 W, 1e-6 N·m,
//! 1e-6 rad), so a refactor of the engine can be checked against the model it replaces.
//! `... -- time N` evaluates `examples/wings/ev-l.json` N times and prints the median
//! wall time per evaluation (of batches of 20), for quick iteration; the recorded figures
//! come from `cargo bench -p wing --bench sim`. `... -- scan` prints, for the shipped
//! example wings, the mean lift in grams-force at the default stroke, at half the
//! amplitude, and with every chord scaled by 0.5 and 0.75 (skin mass rescaled with the
//! chord, [`wing::fabrication::Materials`]) — the numbers behind the morphospace
//! calibration in `wing/src/morphospace.rs`.

use std::time::Instant;

use wing::Wing;
use wing::morphospace::Morphospace;
use wing::sim::{EngineKind, SimOptions, simulate};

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
    for i in 0..200 {
        let genes: Vec<f64> = space
            .genes()
            .iter()
            .map(|g| g.lo + (g.hi - g.lo) * rng.next_f64())
            .collect();
        let mut w = space.express(&genes).expect("express");
        w.label = format!("g{i}");
        out.push(w);
    }
    out
}

fn dump(path: &str) {
    let opts = SimOptions::default();
    let mut text = String::new();
    for w in wings() {
        match simulate(EngineKind::Chain, &w, &opts) {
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
            if rel > worst[k].0 {
                worst[k] = (rel, fa[0].to_string());
            }
        }
    }
    for k in 0..4 {
        println!(
            "max relative change of {}: {:.3e} ({})",
            names[k], worst[k].0, worst[k].1
        );
    }
}

fn time(n: usize) {
    let text = std::fs::read_to_string(examples_dir().join("ev-l.json")).expect("read");
    let w = Wing::from_json(&text).expect("wing");
    let opts = SimOptions::default();
    let mut per_eval = Vec::new();
    for _ in 0..n.div_ceil(20) {
        let t0 = Instant::now();
        for _ in 0..20 {
            std::hint::black_box(simulate(EngineKind::Chain, std::hint::black_box(&w), &opts))
                .expect("sim");
        }
        per_eval.push(t0.elapsed().as_secs_f64() / 20.0);
    }
    per_eval.sort_by(f64::total_cmp);
    println!(
        "ev-l: median {:.3} ms per evaluation, min {:.3} ms ({} batches of 20)",
        1e3 * per_eval[per_eval.len() / 2],
        1e3 * per_eval[0],
        per_eval.len()
    );
}

fn scan() {
    let materials = wing::fabrication::Materials::default();
    let g = 9.81;
    let base = SimOptions::default();
    let half = SimOptions {
        stroke: wing::stroke::Stroke::Sinusoid {
            frequency_hz: 5.0,
            amplitude_rad: wing::stroke::DEFAULT_AMPLITUDE_RAD / 2.0,
            phase_rad: 0.0,
        },
        ..base
    };
    let lift_g = |w: &Wing, o: &SimOptions| {
        simulate(EngineKind::Chain, w, o).map_or(f64::NAN, |r| 1e3 * r.mean_lift_n / g)
    };
    println!("wing  mass_g  lift_g(±40°)  lift_g(±20°)  lift_g(chord×0.75)  lift_g(chord×0.5)");
    for w in wings().into_iter().filter(|w| !w.label.starts_with('g')) {
        let scaled = |k: f64| {
            let mut s = w.clone();
            for b in &mut s.blades {
                let skin = materials.skin_areal_density_kg_per_m2 * b.span_m * b.chord_m;
                b.mass_kg += skin * (k - 1.0);
                b.chord_m *= k;
            }
            s
        };
        println!(
            "{:5} {:6.2} {:12.1} {:13.1} {:19.1} {:18.1}",
            w.label,
            1e3 * w.mass_kg(),
            lift_g(&w, &base),
            lift_g(&w, &half),
            lift_g(&scaled(0.75), &base),
            lift_g(&scaled(0.5), &base)
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    match args.get(1).map(String::as_str) {
        Some("dump") => dump(&args[2]),
        Some("compare") => compare(&args[2], &args[3]),
        Some("scan") => scan(),
        Some("time") => time(args.get(2).map_or(200, |s| s.parse().expect("count"))),
        _ => eprintln!("usage: chain_check dump FILE | compare OLD NEW | time N | scan"),
    }
}
