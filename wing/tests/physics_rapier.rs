//! Physics of the rapier3d engine: cross-validation against the chain engine, an
//! analytic revolving-blade case, stroke-mirror invariance, time-step convergence and
//! no blow-up across random genotypes of the default morphospace.
//!
//! Cross-validation runs both engines at dt = 0.25 ms. Both are first-order in dt, and
//! at the default 1 ms their discretisation errors are of the order of the tolerance:
//! rapier's (explicit aerodynamics, the lagged in-plane added-mass correction; see
//! `wing::sim::rapier`) puts it 1.7–3.2 % below chain on the shipped wings, where chain
//! has converged to < 0.5 %, while on some random genotypes chain's own 1 ms error is
//! larger (random-7 below: chain −8 %, rapier −2 % against the 0.125 ms values). At
//! 0.25 ms both are within ~1 % of their converged values, so a disagreement there is a
//! modelling difference, not a step-size one. A few random genotypes are not dt-converged
//! even in chain (soft ribs slapping the end-stops: mean lift moves by > 1 % and peak
//! torque by up to 2× between 0.25 and 0.125 ms); no engine comparison there means
//! anything, so each quantity is compared only where chain's value is converged (lift
//! and power must be compared on ≥ 85 % of the wings). A quantity outside tolerance is a
//! failure unless rapier's own value is not dt-converged there either (then it is
//! listed; at most 5 % of the wings may be): on the stop-riding random-18 rapier's lift
//! still moves 3 % from 0.25 to 0.125 ms, towards chain. Likewise where rapier's own value
//! is not reproducible at the round-off level (a 1e-7 change of the blade masses moves it
//! by more than the convergence criterion: chaotic stop-slapping, random-12's lift).
//! Figures: BENCHMARKS.md, Simulator.

use std::f64::consts::PI;

use wing::aero;
use wing::morphospace::Morphospace;
use wing::sim::{EngineKind, SimOptions, SimResult, simulate};
use wing::stroke::Stroke;
use wing::{Blade, Spring, Wing};

use flapfarm_tests::rng::SplitMix64 as Rng;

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

/// One engine-vs-engine comparison: rapier − chain, relative to chain's value (lift
/// floored at [`LIFT_FLOOR_N`]); `None` where chain's own value is not dt-converged.
struct Diff {
    label: String,
    lift: Option<f64>,
    power: Option<f64>,
    torque: Option<f64>,
}

/// Chain's results at `opts.dt_s` and dt/2, and per quantity whether it is converged:
/// mean lift within 1 % (floored at 1 mN), mean power and peak torque within 2 %.
/// Peak torque is the quantity that most often fails: a soft rib slapping its end-stop
/// gives a near-impulsive torque whose peak grows as dt shrinks.
fn chain_convergence(w: &Wing, opts: &SimOptions) -> (SimResult, [bool; 3]) {
    let a = simulate(EngineKind::Chain, w, opts).expect("chain");
    let b = simulate(
        EngineKind::Chain,
        w,
        &SimOptions {
            dt_s: opts.dt_s / 2.0,
            ..*opts
        },
    )
    .expect("chain dt/2");
    let rel = |x: f64, y: f64, floor: f64| (x - y).abs() / y.abs().max(floor);
    let ok = [
        rel(a.mean_lift_n, b.mean_lift_n, LIFT_FLOOR_N) < 0.01,
        rel(a.mean_power_w, b.mean_power_w, 1e-6) < 0.02,
        rel(a.peak_torque_nm, b.peak_torque_nm, 1e-7) < 0.02,
    ];
    (a, ok)
}

fn compare(w: &Wing, opts: &SimOptions) -> (Diff, SimResult, SimResult) {
    let (c, ok) = chain_convergence(w, opts);
    let r = simulate(EngineKind::Rapier, w, opts)
        .unwrap_or_else(|e| panic!("rapier on {}: {e}", w.label));
    assert_eq!(r.engine, EngineKind::Rapier);
    let d = Diff {
        label: w.label.clone(),
        lift: ok[0]
            .then(|| (r.mean_lift_n - c.mean_lift_n) / c.mean_lift_n.abs().max(LIFT_FLOOR_N)),
        power: ok[1].then(|| (r.mean_power_w - c.mean_power_w) / c.mean_power_w.abs().max(1e-6)),
        torque: ok[2]
            .then(|| (r.peak_torque_nm - c.peak_torque_nm) / c.peak_torque_nm.abs().max(1e-7)),
    };
    (d, c, r)
}

/// Is rapier's quantity `q` (0 lift, 1 power, 2 peak torque) converged at `opts.dt_s`,
/// by the same criterion as [`chain_convergence`]?
fn rapier_converged(w: &Wing, opts: &SimOptions, r: &SimResult, q: usize) -> bool {
    let half = SimOptions {
        dt_s: opts.dt_s / 2.0,
        ..*opts
    };
    let b = simulate(EngineKind::Rapier, w, &half).expect("rapier dt/2");
    let rel = |x: f64, y: f64, floor: f64| (x - y).abs() / y.abs().max(floor);
    match q {
        0 => rel(r.mean_lift_n, b.mean_lift_n, LIFT_FLOOR_N) < 0.01,
        1 => rel(r.mean_power_w, b.mean_power_w, 1e-6) < 0.02,
        _ => rel(r.peak_torque_nm, b.peak_torque_nm, 1e-7) < 0.02,
    }
}

/// Is rapier's quantity `q` reproducible at the round-off level: does it move by less
/// than the [`rapier_converged`] criterion when every blade mass is scaled by 1 + 1e-7
/// (about one f32 ulp)? On a wing whose soft ribs slap the end-stops at every reversal
/// the motion is chaotic, and a figure that round-off alone moves by several per cent
/// says nothing either way: on random-12 at 0.25 ms such a change, or summing rapier3d's
/// mass matrices in another order, moves the lift by a few per cent, while at 0.125 ms
/// the variants agree within 0.3 %.
fn rapier_reproducible(w: &Wing, opts: &SimOptions, r: &SimResult, q: usize) -> bool {
    let mut nudged = w.clone();
    for b in &mut nudged.blades {
        b.mass_kg *= 1.0 + 1e-7;
    }
    let b = simulate(EngineKind::Rapier, &nudged, opts).expect("rapier, nudged masses");
    let rel = |x: f64, y: f64, floor: f64| (x - y).abs() / y.abs().max(floor);
    match q {
        0 => rel(r.mean_lift_n, b.mean_lift_n, LIFT_FLOOR_N) < 0.01,
        1 => rel(r.mean_power_w, b.mean_power_w, 1e-6) < 0.02,
        _ => rel(r.peak_torque_nm, b.peak_torque_nm, 1e-7) < 0.02,
    }
}

fn pct(x: Option<f64>) -> String {
    x.map_or("not converged".into(), |v| format!("{:+.2} %", 100.0 * v))
}

#[test]
fn engines_agree_on_shipped_and_random_wings() {
    let opts = SimOptions {
        dt_s: 2.5e-4,
        ..SimOptions::default()
    };
    let mut wings = shipped_wings();
    let shipped_count = wings.len();
    assert!(shipped_count >= 8, "MIN, CD-A, CD-B and the EV wings");
    let space = Morphospace::default();
    let mut rng = Rng::new(7);
    let random_count = 20;
    for i in 0..random_count {
        let mut w = random_wing(&space, &mut rng);
        w.label = format!("random-{i}");
        wings.push(w);
    }
    let mut worst = [0.0f64; 3];
    let mut compared = [0usize; 3];
    let mut failures = Vec::new();
    let mut rapier_unconverged = Vec::new();
    for (k, w) in wings.iter().enumerate() {
        let (d, c, r) = compare(w, &opts);
        println!(
            "{:10} B={} lift {:+.6} vs {:+.6} ({})  power {:.5} vs {:.5} ({})  torque {:.5} vs {:.5} ({})",
            d.label,
            w.blades.len(),
            c.mean_lift_n,
            r.mean_lift_n,
            pct(d.lift),
            c.mean_power_w,
            r.mean_power_w,
            pct(d.power),
            c.peak_torque_nm,
            r.peak_torque_nm,
            pct(d.torque)
        );
        let tolerances = [0.03, 0.05, 0.05];
        for (q, (v, tol)) in [d.lift, d.power, d.torque]
            .iter()
            .zip(tolerances)
            .enumerate()
        {
            match v {
                Some(v) => {
                    compared[q] += 1;
                    worst[q] = worst[q].max(v.abs());
                    if v.abs() >= tol {
                        // Outside the tolerance: is rapier's own value converged here,
                        // and reproducible at the round-off level?
                        let name = ["lift", "power", "torque"][q];
                        if !rapier_converged(w, &opts, &r, q) {
                            println!("  {}: rapier {name} not dt-converged at 0.25 ms", d.label);
                            rapier_unconverged.push(format!("{} ({name})", d.label));
                        } else if !rapier_reproducible(w, &opts, &r, q) {
                            println!(
                                "  {}: rapier {name} moved by > tolerance by a 1e-7 mass change",
                                d.label
                            );
                            rapier_unconverged.push(format!("{} ({name})", d.label));
                        } else {
                            failures.push(format!("{} ({name})", d.label));
                        }
                    }
                }
                None => assert!(k >= shipped_count, "shipped wing {} not converged", w.label),
            }
        }
    }
    println!(
        "worst |Δ| at dt 0.25 ms: lift {:.2} % ({} wings), power {:.2} % ({}), peak torque {:.2} % ({})",
        100.0 * worst[0],
        compared[0],
        100.0 * worst[1],
        compared[1],
        100.0 * worst[2],
        compared[2]
    );
    println!("rapier not dt-converged (not compared): {rapier_unconverged:?}");
    assert!(failures.is_empty(), "engines disagree: {failures:?}");
    // At most 2 of the 28 wings (7 %): random-18 (lift) and random-12 both ride their
    // pitch stops at every reversal, where rapier's own value still moves by several per
    // cent between dt = 0.25 and 0.125 ms (printed above), or under a round-off-sized
    // change of the masses (`rapier_reproducible`). Which of random-12's quantities is
    // flagged depends on rounding alone (its stop-slapping is chaotic), so the bound is
    // on the count. Neither is an agreement failure (those are `failures`).
    assert!(
        rapier_unconverged.len() <= 2,
        "rapier unconverged on too many: {rapier_unconverged:?}"
    );
    // Lift and power must be compared on nearly every wing, not skipped into a pass.
    let n = wings.len();
    assert!(
        compared[0] * 100 >= n * 85 && compared[1] * 100 >= n * 85,
        "{compared:?} of {n}"
    );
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
    // Added mass off: on a pitched plate the stations behind the spar have a centripetal
    // acceleration with a component along the plate normal, so the quasi-steady
    // added-mass term adds a steady vertical force (+3.9 % here, in both engines) that the
    // translational formula does not contain.
    let opts = SimOptions {
        aero: wing::aero::AeroParams {
            added_mass: false,
            ..wing::aero::AeroParams::default()
        },
        stroke: Stroke::Revolve {
            rate_rad_per_s: omega,
        },
        warmup_cycles: 4,
        cycles: 2,
        gravity_m_per_s2: 0.0,
        record_series: true,
        ..SimOptions::default()
    };
    for engine in [EngineKind::Chain, EngineKind::Rapier] {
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
    let mut rng = Rng::new(2027);
    // From rest, no warm-up: the first reversals are the hardest steps.
    let opts = SimOptions {
        warmup_cycles: 0,
        cycles: 4,
        ..SimOptions::default()
    };
    let n = 1000;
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

#[test]
fn rapier_rigid_revolving_plate_torque_matches_drag() {
    // Fixed joints only (no elastic DOF): a rigid vertical plate revolving steadily has
    // α = 90°, no lift, and a drag torque ½ ρ Ω² C_D(90°) c ((R₀+L)⁴ − R₀⁴)/4.
    let wing = Wing {
        label: String::new(),
        root_offset_m: 0.01,
        blades: vec![
            Blade {
                span_m: 0.05,
                chord_m: 0.04,
                mass_kg: 5e-4,
                pitch_axis_chords: 0.0,
                twist: None,
                bend: None,
            };
            2
        ],
    };
    let omega = 15.0;
    let opts = SimOptions {
        stroke: Stroke::Revolve {
            rate_rad_per_s: omega,
        },
        warmup_cycles: 1,
        cycles: 2,
        ..SimOptions::default()
    };
    let r = simulate(EngineKind::Rapier, &wing, &opts).expect("simulate");
    let (a, b): (f64, f64) = (0.01, 0.11);
    let expect = 0.5
        * 1.225
        * omega
        * omega
        * aero::drag_coefficient(PI / 2.0)
        * 0.04
        * (b.powi(4) - a.powi(4))
        / 4.0;
    println!("rigid plate: torque {} vs {expect} N·m", r.peak_torque_nm);
    assert!((r.peak_torque_nm - expect).abs() < 0.03 * expect);
    assert!(r.mean_lift_n.abs() < 1e-6, "lift {}", r.mean_lift_n);
    assert!((r.mean_power_w - expect * omega).abs() < 0.03 * expect * omega);
    assert_eq!(r.diagnostics.dofs, 0);
}
