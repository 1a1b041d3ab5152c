//! Physics of the chain engine against analytic cases and invariants (not snapshots).

use std::f64::consts::PI;

use wing::aero::{self, AeroParams, BladeKinematics};
use wing::morphospace::Morphospace;
use wing::sim::{EngineKind, SimOptions, simulate};
use wing::stroke::Stroke;
use wing::{Blade, Spring, Wing};

use flapfarm_tests::rng::SplitMix64 as Rng;

fn random_genes(space: &Morphospace, rng: &mut Rng) -> Vec<f64> {
    space
        .genes()
        .iter()
        .map(|g| g.lo + (g.hi - g.lo) * rng.next_f64())
        .collect()
}

fn spring(k: f64, c: f64) -> Option<Spring> {
    Some(Spring {
        stiffness_nm_per_rad: k,
        damping_nms_per_rad: c,
    })
}

/// CD-A-like: a square 250 mm plate of two blades with rigid ribs.
fn cd_a() -> Wing {
    let blade = Blade {
        span_m: 0.125,
        chord_m: 0.125,
        mass_kg: 0.6e-3,
        pitch_axis_chords: 0.0,
        twist: None,
        bend: spring(0.5, 1e-4),
    };
    Wing {
        label: "CD-A-like".into(),
        root_offset_m: 0.0,
        blades: vec![blade.clone(), blade],
    }
}

/// CD-B-like: a DelFly-like elastic 3-blade 250 mm wing, tapering chord, soft ribs.
fn cd_b() -> Wing {
    let b = |chord: f64, k: f64| Blade {
        span_m: 0.25 / 3.0,
        chord_m: chord,
        mass_kg: 0.35e-3,
        pitch_axis_chords: 0.0,
        twist: spring(k, 2e-5),
        bend: spring(0.5, 1e-4),
    };
    Wing {
        label: "CD-B-like".into(),
        root_offset_m: 0.0,
        blades: vec![b(0.08, 2.05e-2), b(0.07, 2.05e-2), b(0.05, 2.05e-2)],
    }
}

#[test]
fn revolving_rigid_wing_matches_the_analytic_lift() {
    // A rigid wing of three rectangles revolving at Ω with the chord tilted to a fixed α:
    // mean lift = ½ ρ Ω² C_L(α) ∫ c r² dr = ½ ρ S R² r̂₂² Ω² C_L(α).
    let params = AeroParams::default();
    let omega = 20.0;
    let chords = [0.06, 0.05, 0.03];
    let span = 0.06;
    let root = 0.02;
    for alpha_deg in [10.0f64, 30.0, 45.0, 60.0] {
        let alpha = alpha_deg.to_radians();
        // Moving +y at φ = 0: tilt the chord so the trailing edge trails by (90° − α).
        let th = -(PI / 2.0 - alpha);
        let chord_axis = [0.0, th.sin(), -th.cos()];
        let normal = [0.0, th.cos(), th.sin()];
        let mut lift = 0.0;
        let mut moment = 0.0;
        for (i, &c) in chords.iter().enumerate() {
            let r0 = root + span * i as f64;
            let blade = Blade {
                span_m: span,
                chord_m: c,
                mass_kg: 1e-3,
                pitch_axis_chords: 0.25,
                twist: None,
                bend: None,
            };
            let kin = BladeKinematics {
                origin_m: [r0, 0.0, 0.0],
                span_axis: [1.0, 0.0, 0.0],
                chord_axis,
                normal,
                origin_velocity_m_per_s: [0.0, omega * r0, 0.0],
                angular_velocity_rad_per_s: [0.0, 0.0, omega],
            };
            let load = aero::blade_load(&params, &blade, &kin);
            lift += load.force_n[2];
            moment += load.moment_origin_nm[2];
            assert!(load.force_n[0].abs() < 1e-12, "no spanwise force");
        }
        let second_moment: f64 = chords
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let (a, b) = (root + span * i as f64, root + span * (i as f64 + 1.0));
                c * (b.powi(3) - a.powi(3)) / 3.0
            })
            .sum();
        let expect = 0.5 * 1.225 * omega * omega * aero::lift_coefficient(alpha) * second_moment;
        assert!(
            (lift - expect).abs() < 0.03 * expect,
            "α = {alpha_deg}°: lift {lift} vs {expect}"
        );
        assert!(moment < 0.0, "drag resists the revolution");
    }
}

#[test]
fn revolving_vertical_plate_torque_matches_drag_analytically() {
    // The engine itself: a rigid vertical plate revolving steadily has α = 90°, no lift,
    // and a drag torque ½ ρ Ω² C_D(90°) ∫ c r³ dr.
    let wing = Wing {
        label: String::new(),
        root_offset_m: 0.01,
        blades: vec![Blade {
            span_m: 0.1,
            chord_m: 0.04,
            mass_kg: 1e-3,
            pitch_axis_chords: 0.0,
            twist: None,
            bend: None,
        }],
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
    let r = simulate(EngineKind::Chain, &wing, &opts).expect("simulate");
    let (a, b): (f64, f64) = (0.01, 0.11);
    let expect = 0.5
        * 1.225
        * omega
        * omega
        * aero::drag_coefficient(PI / 2.0)
        * 0.04
        * (b.powi(4) - a.powi(4))
        / 4.0;
    assert!(
        (r.peak_torque_nm - expect).abs() < 0.03 * expect,
        "{} vs {expect}",
        r.peak_torque_nm
    );
    assert!(r.mean_lift_n.abs() < 1e-9, "lift {}", r.mean_lift_n);
    assert!((r.mean_power_w - expect * omega).abs() < 0.03 * expect * omega);
}

#[test]
fn rigid_plate_makes_no_lift_elastic_wing_does() {
    let opts = SimOptions::default();
    let a = simulate(EngineKind::Chain, &cd_a(), &opts).expect("CD-A");
    let b = simulate(EngineKind::Chain, &cd_b(), &opts).expect("CD-B");
    assert!(b.mean_lift_n > 0.005, "CD-B lift {} N", b.mean_lift_n);
    assert!(
        a.mean_lift_n.abs() < 0.15 * b.mean_lift_n,
        "CD-A {} vs CD-B {}",
        a.mean_lift_n,
        b.mean_lift_n
    );
    assert!(b.peak_twist_rad > 0.1, "CD-B pitches passively");
    assert!(b.peak_twist_rad < PI / 2.0, "pitch within ±90°");
    assert_eq!(a.peak_twist_rad, 0.0);
}

#[test]
fn mirrored_stroke_gives_the_same_lift() {
    let base = SimOptions::default();
    let l0 = simulate(EngineKind::Chain, &cd_b(), &base)
        .expect("base")
        .mean_lift_n;
    let phase = SimOptions {
        stroke: Stroke::Sinusoid {
            frequency_hz: 5.0,
            amplitude_rad: 40f64.to_radians(),
            phase_rad: PI,
        },
        ..base
    };
    let mirror = SimOptions {
        stroke: base.stroke.mirrored(),
        ..base
    };
    for o in [phase, mirror] {
        let l = simulate(EngineKind::Chain, &cd_b(), &o)
            .expect("mirrored")
            .mean_lift_n;
        assert!((l - l0).abs() < 0.01 * l0.abs(), "{l} vs {l0}");
    }
}

#[test]
fn halving_dt_changes_lift_by_under_two_percent() {
    // The CD-B-like wing and the shipped CD-B example at 1 ms vs 0.5 ms. (Across random morphospace wings the chain
    // engine is first order in dt and some soft multi-blade wings move by more: the
    // distribution is recorded in BENCHMARKS.md.)
    let o = SimOptions::default();
    let shipped = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/wings/cd-b.json"
    ))
    .expect("examples/wings/cd-b.json");
    let shipped = wing::fabrication::snap_wing(&Wing::from_json(&shipped).expect("CD-B parses"))
        .expect("CD-B snaps");
    for w in [cd_b(), shipped] {
        let a = simulate(EngineKind::Chain, &w, &o)
            .expect("dt 1 ms")
            .mean_lift_n;
        let b = simulate(EngineKind::Chain, &w, &SimOptions { dt_s: 5e-4, ..o })
            .expect("dt 0.5 ms")
            .mean_lift_n;
        assert!((a - b).abs() < 0.02 * b.abs(), "{}: {a} vs {b}", w.label);
    }
}

#[test]
fn deterministic_bit_identical() {
    let o = SimOptions {
        record_series: true,
        ..SimOptions::default()
    };
    let a = simulate(EngineKind::Chain, &cd_b(), &o).expect("a");
    let b = simulate(EngineKind::Chain, &cd_b(), &o).expect("b");
    assert_eq!(
        serde_json::to_string(&a).expect("json"),
        serde_json::to_string(&b).expect("json")
    );
    assert_eq!(a.mean_lift_n.to_bits(), b.mean_lift_n.to_bits());
}

#[test]
fn whole_morphospace_is_finite_and_never_tumbles() {
    let space = Morphospace::default();
    let mut rng = Rng::new(2026);
    // No warm-up: the peak pitch is then taken over every step from rest, including the
    // first stroke reversals, where an unstopped soft rib would flip.
    let opts = SimOptions {
        warmup_cycles: 0,
        cycles: 5,
        ..SimOptions::default()
    };
    let n = 2000;
    let mut worst: f64 = 0.0;
    for i in 0..n {
        let genes = random_genes(&space, &mut rng);
        let wing = space.express(&genes).expect("express");
        let r = simulate(EngineKind::Chain, &wing, &opts)
            .unwrap_or_else(|e| panic!("genotype {i} {genes:?}: {e}"));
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
        // Every blade's pitch relative to the root stays within ±90° (the skin's stops).
        assert!(
            r.peak_twist_rad < PI / 2.0,
            "genotype {i} {genes:?} pitches to {} rad",
            r.peak_twist_rad
        );
        worst = worst.max(r.peak_twist_rad);
    }
    println!("largest blade pitch over {n} genotypes: {worst:.3} rad");
}

#[test]
fn pitch_stops_hold_a_wing_that_tumbles_without_them() {
    // The softest morphospace rib (0.20 mm gauge) on long outboard blades: without the
    // skin's stops inertia at reversal flips it past 90°; with them it stays below.
    let mut w = cd_b();
    for b in &mut w.blades {
        b.twist = spring(8e-4, 1e-6);
    }
    let free = SimOptions {
        warmup_cycles: 0,
        pitch_stop: wing::sim::PitchStop {
            stiffness_nm_per_rad: 0.0,
            ..wing::sim::PitchStop::default()
        },
        ..SimOptions::default()
    };
    let stopped = SimOptions {
        warmup_cycles: 0,
        ..SimOptions::default()
    };
    let a = simulate(EngineKind::Chain, &w, &free).expect("free");
    let b = simulate(EngineKind::Chain, &w, &stopped).expect("stopped");
    assert!(a.peak_twist_rad > PI / 2.0, "free: {}", a.peak_twist_rad);
    assert!(b.peak_twist_rad < PI / 2.0, "stopped: {}", b.peak_twist_rad);
    // The stop does no more than stop: within its angle plus a small compression.
    let s = wing::sim::PitchStop::default();
    assert!(b.peak_twist_rad < s.pitch_angle_rad + 0.15);
}

#[test]
fn bad_options_and_wings_are_errors_not_nan() {
    let o = SimOptions {
        dt_s: f64::NAN,
        ..SimOptions::default()
    };
    assert!(simulate(EngineKind::Chain, &cd_b(), &o).is_err());
    let mut w = cd_b();
    w.blades[1].mass_kg = -1.0;
    assert!(simulate(EngineKind::Chain, &w, &SimOptions::default()).is_err());
}
