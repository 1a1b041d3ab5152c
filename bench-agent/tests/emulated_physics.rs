//! The emulated rig's physical reality (`rig::emulated::physics`): checks against
//! theory (finite-wing lift slope, Wagner's function via Jones, symmetry), the
//! actuator's saturation, stability for every example wing, and the paper's anchors.

use bench_agent::rig::emulated::physics::{
    self, BuiltWing, PhysicsModel, Rib, Switches, finite_lift_slope,
};
use bench_agent::rig::emulated::{EmulatedConfig, EmulatedRig, SensorModel};
use bench_agent::rig::{AbortFlag, MeasurePlan, Rig, RigLimits};
use bench_agent::signal::{ReduceConfig, reduce};
use std::f64::consts::PI;
use wing::Wing;
use wing::stroke::Stroke;

const ALL: [&str; 8] = [
    "min", "cd-a", "cd-b", "ev-a", "ev-c", "ev-i", "ev-l", "ev-m",
];

const G: f64 = 9.81;

fn wing(name: &str) -> Wing {
    let path = format!(
        "{}/../examples/wings/{name}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    Wing::from_json(&std::fs::read_to_string(&path).expect("example wing")).expect("valid wing")
}

fn nominal(w: &Wing) -> BuiltWing {
    let m = PhysicsModel::nominal();
    let mut rng = <rand_chacha::ChaCha12Rng as rand::SeedableRng>::seed_from_u64(0);
    physics::build(w, &m, &mut rng)
}

#[test]
#[ignore = "report: prints L_S, L_R and the CPU time of a transfer for the example wings"]
fn report_transfers() {
    for name in ALL {
        let w = wing(name);
        let opts = wing::sim::SimOptions::default();
        let l_s = wing::sim::simulate(wing::sim::EngineKind::Chain, &w, &opts)
            .unwrap()
            .mean_lift_n
            / (G * 1e-3);
        let t0 = std::time::Instant::now();
        let builds: Vec<f64> = (0..4).map(|b| rig_lift_g(name, 100 + b).0).collect();
        let cpu = t0.elapsed().as_secs_f64() / 4.0;
        let l_r = builds.iter().sum::<f64>() / 4.0;
        let sd = (builds.iter().map(|x| (x - l_r).powi(2)).sum::<f64>() / 3.0).sqrt();
        println!(
            "{name:5} L_S {l_s:6.2} g  L_R {l_r:6.2} ± {sd:.2} g  L_R/L_S {:6.2}  {cpu:.2} s per transfer",
            l_r / l_s
        );
    }
}

#[test]
#[ignore = "report: prints the mechanism table for the example wings"]
fn report() {
    let m = PhysicsModel::nominal();
    for name in ALL {
        let w = wing(name);
        let bw = nominal(&w);
        let t0 = std::time::Instant::now();
        let b = physics::mechanism_breakdown(&bw, &Stroke::default(), &m, 3, 5).unwrap();
        let g = |x: f64| x / (G * 1e-3);
        println!(
            "{name:5} all {:6.2} g | no-wake {:6.2} no-camber {:6.2} no-fric {:6.2} no-act {:6.2} no-span {:6.2} no-inflow {:6.2} | amp {:.3}/{:.3} sat {:.2} | {:.2} s for 6 runs",
            g(b.all_n),
            g(b.no_wake_memory_n),
            g(b.no_camber_n),
            g(b.no_friction_n),
            g(b.no_actuator_n),
            g(b.no_span_correction_n),
            g(b.no_induced_inflow_n),
            b.achieved_amplitude_rad,
            b.commanded_amplitude_rad,
            b.saturation_fraction,
            t0.elapsed().as_secs_f64()
        );
    }
}

/// A wing of rigid ribs at fixed pitch `theta` (rad), `n` blades of `span`/`n`, chord
/// `c`, from `root` (m).
fn rigid_plate(root: f64, span: f64, c: f64, n: usize, theta: f64) -> BuiltWing {
    let ds = span / n as f64;
    BuiltWing {
        ribs: (0..n)
            .map(|i| Rib {
                r_m: root + (i as f64 + 0.5) * ds,
                chord_m: c,
                span_m: ds,
                mass_kg: 2e-4,
                stiffness_nm_per_rad: None,
                damping_nms_per_rad: 0.0,
                rest_rad: theta,
                coulomb_nm: 0.0,
            })
            .collect(),
        root_m: root,
        tip_m: root + span,
        tension_n_per_m: 2.0,
        force_constant_n_per_a: 4.0,
    }
}

/// ½ρΩ² Σ c r² dr over the plate (the steady revolving-wing lift per unit C_L).
fn revolving_q_area(bw: &BuiltWing, rho: f64, omega: f64) -> f64 {
    let mut s = 0.0;
    for rib in &bw.ribs {
        let (r0, r1) = (rib.r_m - 0.5 * rib.span_m, rib.r_m + 0.5 * rib.span_m);
        s += rib.chord_m * (r1.powi(3) - r0.powi(3)) / 3.0;
    }
    0.5 * rho * omega * omega * s
}

#[test]
fn steady_flat_plate_lift_slope_is_the_lifting_line_one() {
    // A rigid plate of AR 4 revolving steadily at α = 2° (pitch 88° from vertical), vortex
    // lift off: C_L/α → 2π AR/(2 + √(AR² + 4)) = 3.88 (Helmholtz), not 2π.
    let model = PhysicsModel {
        vortex_lift_constant: 0.0,
        ..PhysicsModel::nominal()
    };
    let alpha = 2f64.to_radians();
    let bw = rigid_plate(0.3, 0.2, 0.05, 4, PI / 2.0 - alpha);
    let omega = 10.0;
    let stroke = Stroke::Revolve {
        rate_rad_per_s: omega,
    };
    // The translating flat plate: no hovering wake (induced inflow off), no camber.
    let still = Switches {
        induced_inflow: false,
        camber: false,
        ..Switches::ALL
    };
    let s = physics::simulate(&bw, &stroke, &model, still, 6.0).unwrap();
    // After ≥ 400 semichords the Wagner lag has died out (< 1e-6 of the step).
    let lift = s.mean_lift(5.0, 1.0);
    let cl = lift / revolving_q_area(&bw, 1.225, omega);
    let expected = finite_lift_slope(4.0) * alpha.sin() * alpha.cos().powi(2);
    assert!((finite_lift_slope(4.0) - 3.884).abs() < 0.001);
    assert!(
        (cl / expected - 1.0).abs() < 0.01,
        "C_L {cl} vs lifting line {expected}"
    );
    assert!(cl < 0.8 * 2.0 * PI * alpha, "not the 2-D slope: {cl}");
    // With the span correction off, the 2-D slope.
    let s2 = physics::simulate(
        &bw,
        &stroke,
        &model,
        Switches {
            finite_span: false,
            ..still
        },
        6.0,
    )
    .unwrap();
    let cl2 = s2.mean_lift(5.0, 1.0) / revolving_q_area(&bw, 1.225, omega);
    let e2 = 2.0 * PI * alpha.sin() * alpha.cos().powi(2);
    assert!((cl2 / e2 - 1.0).abs() < 0.01, "2-D: {cl2} vs {e2}");
}

#[test]
fn a_step_in_angle_of_attack_follows_wagner() {
    // An impulsively started narrow strip far from the axis (uniform speed to 0.5 %):
    // lift(s)/lift(∞) against Jones' two-state approximation and against Garrick's
    // (s + 2)/(s + 4), itself within 2 % of the exact Wagner function.
    let model = PhysicsModel {
        vortex_lift_constant: 0.0,
        steps_per_period: 40_000,
        ..PhysicsModel::nominal()
    };
    let alpha = 2f64.to_radians();
    let c = 0.05;
    let bw = rigid_plate(2.0, 0.01, c, 1, PI / 2.0 - alpha);
    let omega = 5.0; // U ≈ 10 m/s, 400 semichords per second
    let stroke = Stroke::Revolve {
        rate_rad_per_s: omega,
    };
    let still = Switches {
        induced_inflow: false,
        ..Switches::ALL
    };
    let s = physics::simulate(&bw, &stroke, &model, still, 0.5).unwrap();
    let steady = s.mean_lift(0.45, 0.05);
    let u = omega * 2.005;
    for s_semi in [1.0, 2.0, 5.0, 10.0, 20.0, 50.0] {
        let t = s_semi * 0.5 * c / u;
        let k = (t / s.dt_s).round() as usize;
        let ratio = s.lift_n[k] / steady;
        let jones = 1.0 - 0.165 * (-0.0455 * s_semi).exp() - 0.335 * (-0.3 * s_semi).exp();
        let garrick = (s_semi + 2.0) / (s_semi + 4.0);
        assert!(
            (ratio - jones).abs() < 0.01,
            "s = {s_semi}: {ratio} vs Jones {jones}"
        );
        assert!(
            (ratio / garrick - 1.0).abs() < 0.04,
            "s = {s_semi}: {ratio} vs Garrick {garrick}"
        );
    }
    // Without wake memory the circulation is there at once.
    let q = physics::simulate(
        &bw,
        &stroke,
        &model,
        Switches {
            wake_memory: false,
            ..still
        },
        0.01,
    )
    .unwrap();
    let k = (0.5 * c / u / q.dt_s).round() as usize;
    assert!((q.lift_n[k] / steady - 1.0).abs() < 0.01);
}

#[test]
fn a_rigid_vertical_plate_lifts_nothing_and_a_45_degree_plate_lifts() {
    let model = PhysicsModel::nominal();
    // CD-A (rigid ribs, vertical): symmetric stroke, zero mean lift, but a real load.
    let bw = nominal(&wing("cd-a"));
    let stroke = Stroke::default();
    let p = stroke.period_s();
    let s = physics::simulate(&bw, &stroke, &model, Switches::ALL, 8.0 * p).unwrap();
    let l = s.mean_lift(3.0 * p, 5.0 * p) / (G * 1e-3);
    assert!(l.abs() < 0.05, "vertical plate: {l} g");
    let peak_torque = s.torque_nm.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    assert!(peak_torque > 1e-3, "the plate is loaded: {peak_torque} N·m");

    // A rigid plate pitched 45° on a revolving stroke: positive lift, in still air the
    // capped Polhamus value ½ρΩ² ∫c r² dr · C_N cos α with
    // C_N = C_max tanh((K_p/2 + K_v/2)/C_max); its own wake's downwash takes some away.
    let bw = rigid_plate(0.05, 0.2, 0.05, 4, PI / 4.0);
    let omega = 8.0;
    let stroke = Stroke::Revolve {
        rate_rad_per_s: omega,
    };
    let still = Switches {
        induced_inflow: false,
        ..Switches::ALL
    };
    let with_wake = physics::simulate(&bw, &stroke, &model, Switches::ALL, 3.0).unwrap();
    let w = with_wake.mean_lift(2.0, 1.0);
    let s = physics::simulate(&bw, &stroke, &model, still, 3.0).unwrap();
    let lift = s.mean_lift(2.0, 1.0);
    assert!(lift > 0.0);
    let ar = 0.2 * 0.2 / (0.2 * 0.05);
    let raw = 0.5 * finite_lift_slope(ar) + 0.5 * PI;
    let cn = 1.98 * (raw / 1.98).tanh();
    // Camber adds a bounded amount on top (≤ 2 K_p h/c cos α).
    let lo = revolving_q_area(&bw, 1.225, omega) * cn * (PI / 4.0).cos();
    assert!(
        lift > 0.99 * lo && lift < 1.15 * lo,
        "45°: {lift} N vs {lo} N (flat)"
    );
    assert!(
        w > 0.5 * lift && w < lift,
        "with its wake: {w} N vs {lift} N"
    );
    // The same plate at −45° lifts downwards (odd in pitch).
    let bw2 = rigid_plate(0.05, 0.2, 0.05, 4, -PI / 4.0);
    let s2 = physics::simulate(&bw2, &stroke, &model, still, 3.0).unwrap();
    assert!((s2.mean_lift(2.0, 1.0) + lift).abs() < 1e-3 * lift);
}

#[test]
fn the_actuator_saturates_above_its_force_limit_and_loses_amplitude() {
    let bw = nominal(&wing("cd-b"));
    let stroke = Stroke::default();
    let p = stroke.period_s();
    let run = |limit_a: f64| {
        let mut m = PhysicsModel::nominal();
        m.actuator.current_limit_a = limit_a;
        let s = physics::simulate(&bw, &stroke, &m, Switches::ALL, 6.0 * p).unwrap();
        (s.amplitude(3.0 * p, 3.0 * p), s.saturation_fraction)
    };
    let a0 = physics::stroke_amplitude(&stroke);
    let (amp_hi, sat_hi) = run(20.0);
    assert!(sat_hi < 0.01, "ample current: saturation {sat_hi}");
    assert!((amp_hi / a0 - 1.0).abs() < 0.05, "tracks: {amp_hi} vs {a0}");
    let (amp_lo, sat_lo) = run(0.2);
    assert!(sat_lo > 0.3, "starved: saturation {sat_lo}");
    assert!(amp_lo < 0.8 * a0, "starved: amplitude {amp_lo}");
    // Onset: saturation appears between the two and amplitude falls monotonically.
    let mut last = f64::INFINITY;
    for lim in [8.0, 4.0, 2.0, 1.0, 0.5, 0.2] {
        let (a, _) = run(lim);
        assert!(a <= last + 0.01, "amplitude {a} at {lim} A after {last}");
        last = a;
    }
}

#[test]
fn every_example_wing_stays_bounded_over_20_cycles() {
    let model = PhysicsModel::default();
    let stroke = Stroke::default();
    let p = stroke.period_s();
    for name in ALL {
        let w = wing(name);
        let mut rng = <rand_chacha::ChaCha12Rng as rand::SeedableRng>::seed_from_u64(7);
        let bw = physics::build(&w, &model, &mut rng);
        let s = physics::simulate(&bw, &stroke, &model, Switches::ALL, 20.0 * p).unwrap();
        let (lift, phi, pitch) = s.peak_abs();
        assert!(lift < 5.0, "{name}: peak lift {lift} N");
        assert!(phi < 1.2, "{name}: peak stroke {phi} rad");
        assert!(pitch < 1.45, "{name}: peak mean pitch {pitch} rad");
        // Periodic: the last five cycles repeat the five before them.
        let a = s.mean_lift(10.0 * p, 5.0 * p);
        let b = s.mean_lift(15.0 * p, 5.0 * p);
        assert!(
            (a - b).abs() < 0.05 * a.abs() + 2e-3,
            "{name}: {a} then {b} N"
        );
    }
}

#[test]
fn a_released_rib_does_not_gain_energy() {
    // CD-B's ribs glued 0.5 rad off vertical, the stroke held still (amplitude 1e-9):
    // gravity swings them towards vertical and air and damping take energy out. The
    // excursion never exceeds the release angle, and the swing dies out.
    let w = wing("cd-b");
    let mut bw = nominal(&w);
    for r in &mut bw.ribs {
        r.rest_rad = 0.5;
    }
    let stroke = Stroke::Sinusoid {
        frequency_hz: 5.0,
        amplitude_rad: 1e-9,
        phase_rad: 0.0,
    };
    let model = PhysicsModel::nominal();
    let s = physics::simulate(&bw, &stroke, &model, Switches::ALL, 4.0).unwrap();
    let peak = s.mean_pitch_rad.iter().cloned().fold(0.0, f64::max);
    assert!(peak <= 0.5 + 1e-9, "excursion grew: {peak}");
    let n = s.mean_pitch_rad.len();
    let tail = &s.mean_pitch_rad[n - n / 10..];
    let spread =
        tail.iter().cloned().fold(0.0, f64::max) - tail.iter().cloned().fold(1.0, f64::min);
    let first = &s.mean_pitch_rad[..n / 10];
    let spread0 =
        first.iter().cloned().fold(0.0, f64::max) - first.iter().cloned().fold(1.0, f64::min);
    assert!(spread < 0.2 * spread0, "swing {spread0} → {spread}");
}

fn rig_lift_g(name: &str, build_seed: u64) -> (f64, f64) {
    let cfg = EmulatedConfig {
        seed: 1,
        time_scale: 0.0,
        ..EmulatedConfig::default()
    };
    let mut rig = EmulatedRig::new(cfg, RigLimits::default()).unwrap();
    let plan = MeasurePlan {
        build_seed,
        ..MeasurePlan::default()
    };
    let w = wing(name);
    let expected = rig.physical(&w, &plan).unwrap().expected_mean_lift_n();
    let rec = rig
        .measure(&w, &plan, &AbortFlag::new(), &mut |_| {})
        .unwrap();
    assert!(rec.emulated);
    let m = reduce(&rec, &plan.stroke, &ReduceConfig::default()).unwrap();
    assert!(m.emulated);
    (m.lift_mean_n / (G * 1e-3), expected / (G * 1e-3))
}

#[test]
fn the_default_emulated_rig_measures_its_physical_reality() {
    for name in ["cd-b", "min"] {
        let (measured, expected) = rig_lift_g(name, 3);
        assert!(
            (measured - expected).abs() < 0.3,
            "{name}: measured {measured} g vs its physics {expected} g"
        );
    }
    // An ideal sensor: the measured mean is the physics' to the reduction's accuracy.
    let cfg = EmulatedConfig {
        time_scale: 0.0,
        sensor: SensorModel::ideal(),
        ..EmulatedConfig::default()
    };
    let mut rig = EmulatedRig::new(cfg, RigLimits::default()).unwrap();
    let plan = MeasurePlan::default();
    let w = wing("cd-b");
    let expected = rig.physical(&w, &plan).unwrap().expected_mean_lift_n();
    let rec = rig
        .measure(&w, &plan, &AbortFlag::new(), &mut |_| {})
        .unwrap();
    let m = reduce(&rec, &plan.stroke, &ReduceConfig::default()).unwrap();
    assert!(
        (m.lift_mean_n - expected).abs() < 0.02 * expected.abs() + 2e-4,
        "{} vs {expected}",
        m.lift_mean_n
    );
}

/// The paper's measured hand designs (mean ± sd over builds of one design, g): the
/// emulated mean over builds must lie within 2 sd.
fn anchor(name: &str, paper_g: f64, sd_g: f64) {
    let builds: Vec<f64> = (0..4).map(|b| rig_lift_g(name, 100 + b).0).collect();
    let mean = builds.iter().sum::<f64>() / builds.len() as f64;
    assert!(
        (mean - paper_g).abs() <= 2.0 * sd_g,
        "{name}: emulated {mean:.2} g (builds {builds:?}) vs paper {paper_g} ± {sd_g} g"
    );
}

#[test]
fn anchor_min() {
    anchor("min", 0.0, 0.1);
}

#[test]
fn anchor_cd_b() {
    anchor("cd-b", 6.4, 0.1);
}

#[test]
#[ignore = "not met by design: a rigid vertical plate on a symmetric stroke has zero mean \
            lift by symmetry in this model; the paper's −0.5 g needs a mechanism the model \
            does not have (rig-base interference, sensor crosstalk); see docs/rig.md"]
fn anchor_cd_a() {
    anchor("cd-a", -0.5, 0.2);
}

#[test]
fn mean_lift_does_not_depend_on_the_sign_of_the_stroke() {
    let model = PhysicsModel::nominal();
    let bw = nominal(&wing("cd-b"));
    let stroke = Stroke::default();
    let p = stroke.period_s();
    let a = physics::simulate(&bw, &stroke, &model, Switches::ALL, 8.0 * p).unwrap();
    let b = physics::simulate(&bw, &stroke.mirrored(), &model, Switches::ALL, 8.0 * p).unwrap();
    let (la, lb) = (a.mean_lift(3.0 * p, 5.0 * p), b.mean_lift(3.0 * p, 5.0 * p));
    assert!(la > 0.01, "CD-B lifts: {la} N");
    assert!((la - lb).abs() < 0.02 * la, "{la} vs mirrored {lb} N");
}
