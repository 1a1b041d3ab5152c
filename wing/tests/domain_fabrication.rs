//! Fabrication mapping: torsion formula against its tabulated values (`docs/physics.md`),
//! snapping to the wire catalogue.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wing::fabrication::{
    MUSIC_WIRE_SHEAR_MODULUS_PA, WireCatalogue, snap_wing, torsion_stiffness_nm_per_rad,
};
use wing::{Blade, Spring, Wing};

/// k_t = G π d⁴ / (32 L) tabulated for G = 81.7 GPa, L = 10 mm, (d in mm, k_t in N·m/rad) to 3 figures.
const PHYSICS_TABLE: [(f64, f64); 7] = [
    (0.2, 1.28e-3),
    (0.3, 6.50e-3),
    (0.4, 2.05e-2),
    (0.5, 5.01e-2),
    (0.6, 1.04e-1),
    (0.8, 3.29e-1),
    (1.0, 8.02e-1),
];

#[test]
fn torsion_formula_matches_the_physics_table() {
    for (d_mm, k) in PHYSICS_TABLE {
        let got = torsion_stiffness_nm_per_rad(d_mm * 1e-3, 0.010, MUSIC_WIRE_SHEAR_MODULUS_PA);
        assert!((got - k).abs() / k < 0.006, "d = {d_mm} mm: {got} vs {k}");
    }
}

#[test]
fn the_standard_catalogue_is_the_default_and_valid() {
    assert_eq!(WireCatalogue::standard(), &WireCatalogue::default());
    WireCatalogue::standard().validate().expect("valid");
}

#[test]
fn default_catalogue_uses_the_papers_15_mm_spring() {
    let c = WireCatalogue::default();
    assert_eq!(c.spring_length_m, 0.015);
    assert_eq!(c.diameters_m.len(), 13);
    // Same wire, 1.5x longer: 2/3 of the table's stiffness.
    for (d_mm, k) in PHYSICS_TABLE {
        let i = c
            .diameters_m
            .iter()
            .position(|d| (d - d_mm * 1e-3).abs() < 1e-12)
            .expect("every table gauge is in the catalogue");
        let got = c.gauge(i).stiffness_nm_per_rad;
        assert!((got - k * 10.0 / 15.0).abs() / k < 0.006, "{d_mm}: {got}");
    }
}

/// Nearest gauge in log stiffness, computed independently: k ∝ d⁴, so it is the gauge
/// nearest in log diameter to d(k) = (32 k L / (G π))^(1/4).
fn nearest_by_diameter(c: &WireCatalogue, k: f64) -> usize {
    let d = (32.0 * k * c.spring_length_m / (c.shear_modulus_pa * std::f64::consts::PI)).powf(0.25);
    let mut best = 0;
    for (i, di) in c.diameters_m.iter().enumerate() {
        if (di.ln() - d.ln()).abs() < (c.diameters_m[best].ln() - d.ln()).abs() {
            best = i;
        }
    }
    best
}

#[test]
fn snapping_picks_the_nearest_gauge_in_log_space_and_is_idempotent() {
    let c = WireCatalogue::default();
    let (lo, hi) = c.snappable_range_nm_per_rad();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..5000 {
        let k = (rng.random_range(lo.ln()..hi.ln())).exp();
        let g = c.snap("k", k).expect("in range");
        assert_eq!(g.index, nearest_by_diameter(&c, k), "k = {k}");
        let again = c.snap("k", g.stiffness_nm_per_rad).expect("a gauge snaps");
        assert_eq!(again, g);
    }
    // Between 0.30 mm and 0.35 mm the log-midpoint decides; the arithmetic midpoint of
    // the stiffnesses lies above it and must go to the thicker wire.
    let (a, b) = (
        c.gauge(2).stiffness_nm_per_rad,
        c.gauge(3).stiffness_nm_per_rad,
    );
    let geo = (a * b).sqrt();
    assert_eq!(c.snap("k", geo * 0.999).expect("in range").index, 2);
    assert_eq!(c.snap("k", geo * 1.001).expect("in range").index, 3);
    assert_eq!(c.snap("k", 0.5 * (a + b)).expect("in range").index, 3);
}

#[test]
fn out_of_catalogue_stiffness_is_a_clear_error() {
    let c = WireCatalogue::default();
    let soft = c.gauge(0).stiffness_nm_per_rad / 3.0;
    let e = c
        .snap("blades[0].twist", soft)
        .expect_err("too soft")
        .to_string();
    assert!(
        e.contains("blades[0].twist") && e.contains("cannot be built"),
        "{e}"
    );
    assert!(c.snap("k", 5.0).is_err());
    assert!(c.snap("k", -1.0).is_err());
    assert!(c.snap("k", 0.0).is_err());
}

fn blade(twist: Option<f64>) -> Blade {
    Blade {
        span_m: 0.1,
        chord_m: 0.05,
        mass_kg: 3e-4,
        pitch_axis_chords: 0.0,
        twist: twist.map(|k| Spring {
            stiffness_nm_per_rad: k,
            damping_nms_per_rad: 1e-5,
        }),
        bend: Some(Spring {
            stiffness_nm_per_rad: 0.7,
            damping_nms_per_rad: 1e-4,
        }),
    }
}

#[test]
fn snap_wing_keeps_rigid_joints_bend_and_damping_ratio() {
    let w = Wing {
        label: "t".into(),
        root_offset_m: 0.0,
        blades: vec![blade(Some(0.0101)), blade(None), blade(Some(0.003))],
    };
    let s = snap_wing(&w).expect("buildable");
    assert_eq!(s.blades[1].twist, None);
    let c = WireCatalogue::default();
    for i in [0, 2] {
        let (before, after) = (
            w.blades[i].twist.expect("elastic"),
            s.blades[i].twist.expect("elastic"),
        );
        assert!(c.exact_gauge(after.stiffness_nm_per_rad).is_some());
        // ζ ∝ c / √k is preserved.
        let zeta = |sp: Spring| sp.damping_nms_per_rad / sp.stiffness_nm_per_rad.sqrt();
        assert!((zeta(before) - zeta(after)).abs() < 1e-12 * zeta(before));
        assert_eq!(s.blades[i].bend, w.blades[i].bend);
    }
    assert_eq!(snap_wing(&s).expect("idempotent"), s);
    let mut bad = w.clone();
    bad.blades[2].twist = Some(Spring {
        stiffness_nm_per_rad: 10.0,
        damping_nms_per_rad: 0.0,
    });
    let e = snap_wing(&bad).expect_err("too stiff").to_string();
    assert!(e.contains("blades[2].twist"), "{e}");
}
