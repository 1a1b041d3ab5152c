//! Physics of the rapier3d engine: cross-validation against the chain engine, an
//! analytic revolving-blade case, stroke-mirror invariance, time-step convergence and
//! no blow-up across random genotypes of the default morphospace.
//!
//! Cross-validation runs both engines at dt = 0.5 ms. At the default 1 ms the rapier
//! engine's first-order time-discretisation error (explicit aerodynamics, the lagged
//! in-plane added-mass correction; see `wing::sim::rapier`) puts it 1.7–3.2 % below chain
//! on mean lift for the shipped wings, while chain has converged to < 0.5 %; at 0.25 ms
//! the two agree within 0.8 % (BENCHMARKS.md, Simulator). The test fails if the engines
//! disagree by more than the brief's tolerances at 0.5 ms.

use std::f64::consts::PI;

use wing::aero;
use wing::morphospace::Morphospace;
use wing::sim::{EngineKind, SimOptions, SimResult, simulate};
use wing::stroke::Stroke;
use wing::{Blade, Spring, Wing};

/// A deterministic uniform generator (SplitMix64), independent of any crate's API.
struct Rng(u64);
impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn random_wing(space: &Morphospace, rng: &mut Rng) -> Wing {
    let genes: Vec<f64> = space
        .genes()
        .iter()
        .map(|g| g.lo + (g.hi - g.lo) * rng.next_f64())
        .collect();
    space.express(&genes).expect("express")
}

fn shipped_wings() -> Vec<Wing> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/wings");
    let mut paths: Vec<_> = std::fs::read_dir(dir)
        .expect("examples/wings")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|p| {
            let w = Wing::from_json(&std::fs::read_to_string(p).expect("read")).expect("parse");
            wing::fabrication::snap_wing(&w).expect("snap")
        })
        .collect()
}

fn shipped(name: &str) -> Wing {
    shipped_wings()
        .into_iter()
        .find(|w| w.label == name)
        .unwrap_or_else(|| panic!("no shipped wing {name}"))
}

/// Absolute floor of the lift comparison, N: 1 mN, the floor the chain engine's own
/// dt-convergence figures use. It matters only for the wings whose lift is ~0 by design
/// (CD-A's rigid plate, ≈ 1e-9 N) or tiny (MIN, ≈ 1e-5 N, a 50 mm single blade): there a
/// relative bound would compare f32 round-off; 3 % of 1 mN = 30 µN is 0.2 % of the
/// weight of a 1.5 g wing.
const LIFT_FLOOR_N: f64 = 1e-3;

struct Diff {
    label: String,
    lift: f64,
    power: f64,
    torque: f64,
}

fn compare(w: &Wing, opts: &SimOptions) -> (Diff, SimResult, SimResult) {
    let c = simulate(EngineKind::Chain, w, opts).expect("chain");
    let r = simulate(EngineKind::Rapier, w, opts)
        .unwrap_or_else(|e| panic!("rapier on {}: {e}", w.label));
    assert_eq!(r.engine, EngineKind::Rapier);
    let d = Diff {
        label: w.label.clone(),
        lift: (r.mean_lift_n - c.mean_lift_n) / c.mean_lift_n.abs().max(LIFT_FLOOR_N),
        power: (r.mean_power_w - c.mean_power_w) / c.mean_power_w.abs().max(1e-6),
        torque: (r.peak_torque_nm - c.peak_torque_nm) / c.peak_torque_nm.abs().max(1e-7),
    };
    (d, c, r)
}

#[test]
fn engines_agree_on_shipped_and_random_wings() {
    let opts = SimOptions {
        dt_s: 5e-4,
        ..SimOptions::default()
    };
    let mut wings = shipped_wings();
    assert!(wings.len() >= 8, "MIN, CD-A, CD-B and the EV wings");
    let space = Morphospace::default();
    let mut rng = Rng(7);
    for i in 0..20 {
        let mut w = random_wing(&space, &mut rng);
        w.label = format!("random-{i}");
        wings.push(w);
    }
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    let mut failures = Vec::new();
    for w in &wings {
        let (d, c, r) = compare(w, &opts);
        println!(
            "{:10} B={} lift {:+.6} vs {:+.6} ({:+.2} %)  power {:.5} vs {:.5} ({:+.2} %)  torque {:.5} vs {:.5} ({:+.2} %)",
            d.label,
            w.blades.len(),
            c.mean_lift_n,
            r.mean_lift_n,
            100.0 * d.lift,
            c.mean_power_w,
            r.mean_power_w,
            100.0 * d.power,
            c.peak_torque_nm,
            r.peak_torque_nm,
            100.0 * d.torque
        );
        worst.0 = worst.0.max(d.lift.abs());
        worst.1 = worst.1.max(d.power.abs());
        worst.2 = worst.2.max(d.torque.abs());
        if d.lift.abs() >= 0.03 || d.power.abs() >= 0.05 || d.torque.abs() >= 0.05 {
            failures.push(d.label);
        }
    }
    println!(
        "worst |Δ|: lift {:.2} %, power {:.2} %, peak torque {:.2} %",
        100.0 * worst.0,
        100.0 * worst.1,
        100.0 * worst.2
    );
    assert!(failures.is_empty(), "engines disagree on {failures:?}");
}

#[test]
fn revolving_pitched_blade_matches_the_analytic_lift() {
    // One blade on a soft twist spring revolving steadily: it settles at a pitch θ set
    // by the aerodynamic and centrifugal moments, α = 90° − |θ| along the whole span, and
    // the steady lift is ½ ρ Ω² C_L(α) c ((R₀+L)³ − R₀³)/3 = ½ρSR²r̂₂²Ω²C_L(α).
    let (r0, l, c) = (0.02, 0.1, 0.04);
    let wing = Wing {
        label: "revolver".into(),
        root_offset_m: r0,
        blades: vec![Blade {
            span_m: l,
            chord_m: c,
            mass_kg: 1e-3,
            pitch_axis_chords: 0.0,
            twist: Some(Spring {
                stiffness_nm_per_rad: 4e-4,
                damping_nms_per_rad: 3e-5,
            }),
            bend: None,
        }],
    };
    let omega = 20.0;
    let opts = SimOptions {
        stroke: Stroke::Revolve {
            rate_rad_per_s: omega,
        },
        warmup_cycles: 4,
        cycles: 2,
        gravity_m_per_s2: 0.0,
        record_series: true,
        ..SimOptions::default()
    };
    for engine in [EngineKind::Rapier, EngineKind::Chain] {
        let r = simulate(engine, &wing, &opts).expect("simulate");
        let series = r.series.as_ref().expect("series");
        let pitch = *series.tip_pitch_rad.last().expect("samples");
        let spread = series
            .tip_pitch_rad
            .iter()
            .fold(0.0f64, |a, p| a.max((p - pitch).abs()));
        assert!(spread < 1e-3, "{engine:?}: pitch settled ({spread} rad)");
        let alpha = PI / 2.0 - pitch.abs();
        assert!(
            (0.3..1.3).contains(&alpha),
            "{engine:?}: α = {alpha} rad, a lifting angle"
        );
        let expect = 0.5
            * 1.225
            * omega
            * omega
            * aero::lift_coefficient(alpha)
            * c
            * ((r0 + l).powi(3) - r0.powi(3))
            / 3.0;
        println!(
            "{engine:?}: α = {:.2}°, lift {:.6} N vs analytic {expect:.6} N",
            alpha.to_degrees(),
            r.mean_lift_n
        );
        assert!(
            (r.mean_lift_n - expect).abs() < 0.03 * expect,
            "{engine:?}: lift {} vs {expect}",
            r.mean_lift_n
        );
    }
}

#[test]
fn rapier_mirrored_stroke_gives_the_same_lift() {
    let w = shipped("CD-B");
    let base = SimOptions::default();
    let l0 = simulate(EngineKind::Rapier, &w, &base)
        .expect("base")
        .mean_lift_n;
    let mirror = SimOptions {
        stroke: base.stroke.mirrored(),
        ..base
    };
    let l = simulate(EngineKind::Rapier, &w, &mirror)
        .expect("mirrored")
        .mean_lift_n;
    println!("CD-B rapier lift {l0} N, mirrored {l} N");
    assert!(l0 > 0.005);
    assert!((l - l0).abs() < 0.01 * l0.abs(), "{l} vs {l0}");
}

#[test]
fn rapier_halving_dt_changes_lift_by_under_two_percent() {
    for name in ["CD-B", "EV-C"] {
        let w = shipped(name);
        let o = SimOptions::default();
        let a = simulate(EngineKind::Rapier, &w, &o)
            .expect("1 ms")
            .mean_lift_n;
        let b = simulate(EngineKind::Rapier, &w, &SimOptions { dt_s: 5e-4, ..o })
            .expect("0.5 ms")
            .mean_lift_n;
        println!("{name}: rapier lift {a} N at 1 ms, {b} N at 0.5 ms");
        assert!((a - b).abs() < 0.02 * b.abs(), "{name}: {a} vs {b}");
    }
}

#[test]
fn rapier_is_deterministic() {
    let w = shipped("EV-A");
    let o = SimOptions {
        record_series: true,
        warmup_cycles: 1,
        cycles: 2,
        ..SimOptions::default()
    };
    let a = simulate(EngineKind::Rapier, &w, &o).expect("a");
    let b = simulate(EngineKind::Rapier, &w, &o).expect("b");
    assert_eq!(
        serde_json::to_string(&a).expect("json"),
        serde_json::to_string(&b).expect("json")
    );
}

#[test]
fn rapier_random_genotypes_stay_finite() {
    let space = Morphospace::default();
    let mut rng = Rng(2027);
    // From rest, no warm-up: the first reversals are the hardest steps.
    let opts = SimOptions {
        warmup_cycles: 0,
        cycles: 4,
        ..SimOptions::default()
    };
    let n = 300;
    let mut worst_pitch: f64 = 0.0;
    for i in 0..n {
        let w = random_wing(&space, &mut rng);
        let r = simulate(EngineKind::Rapier, &w, &opts)
            .unwrap_or_else(|e| panic!("genotype {i} ({} blades): {e}", w.blades.len()));
        for v in [
            r.mean_lift_n,
            r.lift_cycle_sd_n,
            r.mean_power_w,
            r.peak_torque_nm,
            r.peak_twist_rad,
        ] {
            assert!(v.is_finite(), "genotype {i}");
        }
        assert!(r.mean_power_w >= 0.0);
        assert!(
            r.peak_twist_rad < PI / 2.0,
            "genotype {i} pitches to {} rad",
            r.peak_twist_rad
        );
        worst_pitch = worst_pitch.max(r.peak_twist_rad);
    }
    println!("largest blade pitch over {n} genotypes (rapier): {worst_pitch:.3} rad");
}

#[test]
fn rapier_refuses_bad_input() {
    let mut w = shipped("CD-B");
    let o = SimOptions {
        dt_s: f64::NAN,
        ..SimOptions::default()
    };
    assert!(simulate(EngineKind::Rapier, &w, &o).is_err());
    w.blades[0].chord_m = -1.0;
    assert!(simulate(EngineKind::Rapier, &w, &SimOptions::default()).is_err());
}
