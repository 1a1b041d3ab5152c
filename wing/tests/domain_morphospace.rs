//! Genotype expression: bounds, determinism, the integer gene, blade extents, damping,
//! and a few thousand random genotypes that must all give valid, buildable wings.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wing::fabrication::{WireCatalogue, build_sheet};
use wing::morphospace::{GENES_PER_SLOT, HEADER_GENES, Morphospace};

fn random_genes(space: &Morphospace, rng: &mut ChaCha8Rng) -> Vec<f64> {
    space
        .genes()
        .iter()
        .map(|g| {
            if g.lo == g.hi {
                g.lo
            } else {
                rng.random_range(g.lo..=g.hi)
            }
        })
        .collect()
}

fn mid_genes(space: &Morphospace) -> Vec<f64> {
    space.genes().iter().map(|g| 0.5 * (g.lo + g.hi)).collect()
}

#[test]
fn gene_layout_is_documented_and_bounded() {
    let m = Morphospace::default();
    let g = m.genes();
    assert_eq!(g.len(), m.gene_count());
    assert_eq!(g.len(), HEADER_GENES + GENES_PER_SLOT * m.b_max);
    assert_eq!(
        (g[0].name.as_str(), g[0].lo, g[0].hi),
        ("span_m", 0.05, 0.526)
    );
    assert_eq!(g[1].name, "blades");
    assert!(g[1].integer && g[1].lo == 1.0 && g[1].hi == 6.0);
    assert_eq!(g.iter().filter(|s| s.integer).count(), 1);
    assert_eq!(g[2 + 5 * 3 + 2].name, "slot[3].log10_twist_nm_per_rad");
    for s in &g {
        assert!(
            s.lo <= s.hi && s.lo.is_finite() && s.hi.is_finite(),
            "{}",
            s.name
        );
    }
}

#[test]
fn documented_defaults_are_the_real_ones() {
    // Every field doc in the Morphospace struct ends with "Default <value>."; compare
    // each with the serialised Default.
    let src = include_str!("../src/morphospace.rs");
    let start = src
        .find("pub struct Morphospace {")
        .expect("struct present");
    let end = start + src[start..].find("\n}").expect("struct end");
    let defaults = serde_json::to_value(Morphospace::default()).expect("serialise");
    let mut doc = String::new();
    let mut checked = 0;
    for line in src[start..end].lines().skip(1).map(str::trim) {
        if let Some(d) = line.strip_prefix("///") {
            doc.push_str(d);
            doc.push(' ');
        } else if let Some(field) = line.strip_prefix("pub ") {
            let name = field.split(':').next().expect("field name").trim();
            let tail = doc.rsplit("Default ").next().expect("a default");
            let value: f64 = tail
                .trim()
                .split([' ', '('])
                .next()
                .expect("a value")
                .trim_end_matches('.')
                .parse()
                .unwrap_or_else(|_| panic!("{name}: cannot parse default from {doc:?}"));
            let real = defaults[name].as_f64().expect("numeric field");
            assert_eq!(value, real, "{name}");
            checked += 1;
            doc.clear();
        }
    }
    assert_eq!(checked, 14);
}

#[test]
fn express_is_deterministic_and_gives_b_blades_summing_to_s() {
    let m = Morphospace::default();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..200 {
        let genes = random_genes(&m, &mut rng);
        let a = m.express(&genes).expect("valid genes");
        let b = m.express(&genes).expect("valid genes");
        assert_eq!(a, b);
        assert_eq!(a.blade_count(), genes[1].round() as usize);
        assert!((a.span_m() - genes[0]).abs() < 1e-12 * genes[0]);
    }
}

#[test]
fn the_integer_gene_is_rounded() {
    let m = Morphospace::default();
    let mut g = mid_genes(&m);
    for (gene, blades) in [(1.0, 1), (1.49, 1), (1.5, 2), (2.5, 3), (4.51, 5), (6.0, 6)] {
        g[1] = gene;
        assert_eq!(
            m.express(&g).expect("in range").blade_count(),
            blades,
            "{gene}"
        );
    }
}

#[test]
fn out_of_range_nan_and_wrong_length_are_refused_naming_the_gene() {
    let m = Morphospace::default();
    let ok = mid_genes(&m);
    let cases = [
        (0, 0.6, "genes[0] (span_m)"),
        (1, 0.4, "genes[1] (blades)"),
        (1, 6.6, "genes[1] (blades)"),
        (2 + 5 * 4, -0.01, "genes[22] (slot[4].position)"),
        (3, f64::NAN, "genes[3] (slot[0].chord_m)"),
        (4, -1.0, "genes[4] (slot[0].log10_twist_nm_per_rad)"),
        (
            5 + 5,
            f64::INFINITY,
            "genes[10] (slot[1].log10_bend_nm_per_rad)",
        ),
        (6, 1e-3, "genes[6] (slot[0].rib_mass_kg)"),
    ];
    for (i, v, name) in cases {
        let mut g = ok.clone();
        g[i] = v;
        let e = m.express(&g).expect_err("out of range").to_string();
        assert!(e.contains(name), "{e}");
        assert!(m.express_unsnapped(&g).is_err());
    }
    let e = m.express(&ok[..10]).expect_err("short").to_string();
    assert!(e.contains("10 genes") && e.contains("32"), "{e}");
    // Unexpressed slots are still checked: bounds hold for the whole genotype.
    let mut g = ok.clone();
    g[1] = 1.0;
    g[2 + 5 * 5 + 1] = 5.0;
    assert!(m.express(&g).is_err());
}

#[test]
fn blades_follow_sorted_positions_and_respect_the_minimum_share() {
    let m = Morphospace::default();
    let mut g = mid_genes(&m);
    g[0] = 0.3;
    g[1] = 3.0;
    // Slots out of order: positions 0.9, 0.1, 0.5 with distinct chords 0.03, 0.09, 0.06.
    for (k, (p, c)) in [(0.9, 0.03), (0.1, 0.09), (0.5, 0.06)].iter().enumerate() {
        g[2 + 5 * k] = *p;
        g[3 + 5 * k] = *c;
    }
    let w = m.express(&g).expect("valid");
    let chords: Vec<f64> = w.blades.iter().map(|b| b.chord_m).collect();
    assert_eq!(chords, vec![0.09, 0.06, 0.03]);
    // Midpoint boundaries 0.3, 0.7 -> shares 0.3, 0.4, 0.3; blended half with 1/3 each.
    let want = [
        0.5 * 0.3 + 0.5 / 3.0,
        0.5 * 0.4 + 0.5 / 3.0,
        0.5 * 0.3 + 0.5 / 3.0,
    ];
    for (b, f) in w.blades.iter().zip(want) {
        assert!(
            (b.span_m - f * 0.3).abs() < 1e-12,
            "{} vs {}",
            b.span_m,
            f * 0.3
        );
    }
    // All positions equal: both boundaries at 0.42, so the middle blade gets only the
    // guaranteed minimum λ·S/B.
    for k in 0..3 {
        g[2 + 5 * k] = 0.42;
    }
    let w = m.express(&g).expect("valid");
    let want = [0.5 * 0.42 + 0.5 / 3.0, 0.5 / 3.0, 0.5 * 0.58 + 0.5 / 3.0];
    for (b, f) in w.blades.iter().zip(want) {
        assert!(
            (b.span_m - f * 0.3).abs() < 1e-12,
            "{} vs {}",
            b.span_m,
            f * 0.3
        );
    }
}

#[test]
fn express_snaps_twist_and_unsnapped_does_not() {
    let m = Morphospace::default();
    let mut g = mid_genes(&m);
    g[1] = 1.0;
    g[4] = (0.006f64).log10(); // between the 0.30 and 0.35 mm gauges
    let raw = m.express_unsnapped(&g).expect("valid");
    let built = m.express(&g).expect("valid");
    let k_raw = raw.blades[0].twist.expect("elastic").stiffness_nm_per_rad;
    let k_built = built.blades[0].twist.expect("elastic").stiffness_nm_per_rad;
    assert!((k_raw - 0.006).abs() < 1e-12);
    let c = WireCatalogue::default();
    assert_eq!(c.exact_gauge(k_built).expect("a gauge").diameter_m, 0.00035);
    assert_eq!(raw.blades[0].mass_kg, built.blades[0].mass_kg);
}

#[test]
fn damping_ratio_is_relative_to_outboard_inertia() {
    let m = Morphospace::default();
    let mut g = mid_genes(&m);
    g[1] = 1.0;
    let w = m.express_unsnapped(&g).expect("valid");
    let b = &w.blades[0];
    let (t, be) = (b.twist.expect("elastic"), b.bend.expect("elastic"));
    // One blade, spar on the leading edge: pitch inertia m c² / 3 about the spar and
    // m s² / 3 about the root's chord axis.
    let i_t = b.mass_kg * b.chord_m * b.chord_m / 3.0;
    let i_b = b.mass_kg * b.span_m * b.span_m / 3.0;
    let zeta_t = t.damping_nms_per_rad / (2.0 * (t.stiffness_nm_per_rad * i_t).sqrt());
    let zeta_b = be.damping_nms_per_rad / (2.0 * (be.stiffness_nm_per_rad * i_b).sqrt());
    assert!((zeta_t - m.damping_ratio).abs() < 1e-12, "{zeta_t}");
    assert!((zeta_b - m.damping_ratio).abs() < 1e-12, "{zeta_b}");
    // Snapping keeps the twist damping ratio.
    let s = m.express(&g).expect("valid");
    let ts = s.blades[0].twist.expect("elastic");
    let zeta_s = ts.damping_nms_per_rad / (2.0 * (ts.stiffness_nm_per_rad * i_t).sqrt());
    assert!((zeta_s - m.damping_ratio).abs() < 1e-12);
}

#[test]
fn thousands_of_random_genotypes_give_valid_buildable_wings() {
    let m = Morphospace::default();
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    // The corners of the box matter most: all-lo and all-hi.
    let corners = vec![
        m.genes().iter().map(|g| g.lo).collect::<Vec<_>>(),
        m.genes().iter().map(|g| g.hi).collect::<Vec<_>>(),
    ];
    let genotypes = corners
        .into_iter()
        .chain((0..3000).map(|_| random_genes(&m, &mut rng)));
    for genes in genotypes {
        let w = m
            .express(&genes)
            .unwrap_or_else(|e| panic!("{genes:?}: {e}"));
        w.validate().expect("valid wing");
        // Sensible masses: grams, not kilograms; a 1 g-class wing.
        assert!(
            w.mass_kg() > 5e-5 && w.mass_kg() < 5e-3,
            "mass {}",
            w.mass_kg()
        );
        for b in &w.blades {
            let t = b.twist.expect("expressed wings are elastic");
            let be = b.bend.expect("expressed wings are elastic");
            assert!(t.damping_nms_per_rad > 0.0 && be.damping_nms_per_rad > 0.0);
            assert!(b.span_m >= 0.5 * genes[0] / w.blade_count() as f64 - 1e-12);
        }
        // Buildable exactly as simulated: no snapping notes, no mass shortfall.
        let sheet = build_sheet(&w).expect("buildable");
        assert!(
            (sheet.estimated_mass_kg - w.mass_kg()).abs() < 1e-12,
            "{} vs {}",
            sheet.estimated_mass_kg,
            w.mass_kg()
        );
        assert!(sheet.ribs.iter().all(|r| r.wire.is_some()));
        assert_eq!(sheet.notes.len(), 1, "{:?}", sheet.notes); // only the bend note
    }
}

#[test]
fn morphospace_config_is_strict_and_validated() {
    assert!(Morphospace::from_json(r#"{"b_max": 4}"#).is_ok());
    assert_eq!(
        Morphospace::from_json(r#"{"b_max": 4}"#)
            .expect("valid")
            .gene_count(),
        22
    );
    assert!(Morphospace::from_json(r#"{"colour": 1}"#).is_err());
    for bad in [
        r#"{"b_max": 0}"#,
        r#"{"span_min_m": 0.3, "span_max_m": 0.2}"#,
        r#"{"chord_min_m": 0.01}"#,
        r#"{"twist_max_nm_per_rad": 5.0}"#,
        r#"{"rib_mass_min_kg": 1e-6}"#,
        r#"{"damping_ratio": -0.1}"#,
        r#"{"min_blade_share": 1.0}"#,
        r#"{"span_max_m": 3.0}"#,
    ] {
        let e = Morphospace::from_json(bad).expect_err(bad).to_string();
        assert!(e.contains("morphospace."), "{bad}: {e}");
    }
}
