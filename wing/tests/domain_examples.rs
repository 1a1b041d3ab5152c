//! The example wings and genotypes: they parse, match the paper's table, are what their
//! genotypes express, and yield consistent build sheets and well-formed 1:1 SVG.

use std::path::PathBuf;

use wing::Wing;
use wing::fabrication::{SPRING_SECTION_LENGTH_M, WireCatalogue, build_sheet};
use wing::morphospace::{Genotype, Morphospace};

/// (file stem, label, blades, span in mm) from the paper's Table 2.
const EXAMPLES: [(&str, &str, usize, f64); 8] = [
    ("min", "MIN", 1, 50.0),
    ("cd-a", "CD-A", 2, 250.0),
    ("cd-b", "CD-B", 3, 250.0),
    ("ev-a", "EV-A", 2, 308.0),
    ("ev-c", "EV-C", 3, 308.0),
    ("ev-i", "EV-I", 4, 443.0),
    ("ev-l", "EV-L", 5, 509.0),
    ("ev-m", "EV-M", 5, 526.0),
];

fn examples_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

/// Equal JSON values, numbers to 1e-12 relative (serde_json's default float parser may
/// be off by one ulp on a round trip).
fn same_json(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    use serde_json::Value::*;
    match (a, b) {
        (Number(x), Number(y)) => {
            let (x, y) = (
                x.as_f64().unwrap_or(f64::NAN),
                y.as_f64().unwrap_or(f64::NAN),
            );
            (x - y).abs() <= 1e-12 * x.abs().max(y.abs())
        }
        (Array(x), Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(p, q)| same_json(p, q)),
        (Object(x), Object(y)) => {
            x.len() == y.len()
                && x.iter()
                    .all(|(k, v)| y.get(k).is_some_and(|w| same_json(v, w)))
        }
        _ => a == b,
    }
}

fn load_wing(stem: &str) -> Wing {
    let path = examples_dir().join("wings").join(format!("{stem}.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    Wing::from_json(&text).unwrap_or_else(|e| panic!("{path:?}: {e}"))
}

#[test]
fn every_example_wing_is_listed_and_matches_the_paper_table() {
    let mut files: Vec<String> = std::fs::read_dir(examples_dir().join("wings"))
        .expect("examples/wings")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".json"))
        .collect();
    files.sort();
    let mut listed: Vec<String> = EXAMPLES.iter().map(|e| format!("{}.json", e.0)).collect();
    listed.sort();
    assert_eq!(files, listed, "every example wing must be checked here");
    for (stem, label, blades, span_mm) in EXAMPLES {
        let w = load_wing(stem);
        assert_eq!(w.label, label);
        assert_eq!(w.blade_count(), blades, "{label}");
        assert!(
            (w.span_m() * 1e3 - span_mm).abs() < 1e-9,
            "{label}: {}",
            w.span_m()
        );
    }
}

#[test]
fn example_wings_are_what_their_genotypes_express() {
    let dir = examples_dir().join("genotypes");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).expect("examples/genotypes") {
        let path = entry.expect("entry").path();
        let text = std::fs::read_to_string(&path).expect("readable");
        let g = Genotype::from_json(&text).unwrap_or_else(|e| panic!("{path:?}: {e}"));
        let space = g.morphospace.clone().unwrap_or_default();
        let mut w = space
            .express(&g.genes)
            .unwrap_or_else(|e| panic!("{path:?}: {e}"));
        w.label = g.label.clone();
        let stem = path
            .file_stem()
            .expect("stem")
            .to_string_lossy()
            .into_owned();
        let file = serde_json::to_value(load_wing(&stem)).expect("serialise");
        let expressed = serde_json::to_value(&w).expect("serialise");
        assert!(
            same_json(&file, &expressed),
            "{stem}: regenerate with `flapfarm wing express`"
        );
        n += 1;
    }
    assert!(n >= 5);
    assert_eq!(Morphospace::default().gene_count(), 32);
}

#[test]
fn hand_designs_have_the_papers_character() {
    let c = WireCatalogue::default();
    // CD-A: rigid ribbed plate, no twist anywhere, constant chord.
    let a = load_wing("cd-a");
    assert!(a.blades.iter().all(|b| b.twist.is_none()));
    assert!(a.blades.iter().all(|b| b.chord_m == a.blades[0].chord_m));
    // CD-B: elastic, every rib on a stock gauge, softening towards the tip, root pitch
    // spring near 0.01 N·m/rad, where a blade of this size pitches enough for clear lift.
    let b = load_wing("cd-b");
    let ks: Vec<f64> = b
        .blades
        .iter()
        .map(|bl| bl.twist.expect("elastic").stiffness_nm_per_rad)
        .collect();
    assert!(ks.iter().all(|k| c.exact_gauge(*k).is_some()));
    assert!(ks.windows(2).all(|w| w[1] < w[0]));
    assert!(ks[0] > 0.004 && ks[0] < 0.02, "{ks:?}");
    // A 1 g-class wing.
    assert!(b.mass_kg() > 3e-4 && b.mass_kg() < 2e-3);
}

/// Parse a length attribute in millimetres ("529.00mm").
fn mm(attr: Option<&str>) -> f64 {
    attr.and_then(|s| s.strip_suffix("mm"))
        .and_then(|s| s.parse().ok())
        .expect("a length in mm")
}

#[test]
fn build_sheets_are_consistent_with_the_wings_and_svg_is_1_to_1() {
    for (stem, label, blades, span_mm) in EXAMPLES {
        let w = load_wing(stem);
        let sheet = build_sheet(&w).expect("buildable");
        assert_eq!(sheet.ribs.len(), blades);
        assert!((sheet.spar_length_m - w.span_m()).abs() < 1e-12);
        // Example wings are built exactly as simulated.
        assert!(
            (sheet.estimated_mass_kg - w.mass_kg()).abs() < 1e-12,
            "{label}: {} vs {}",
            sheet.estimated_mass_kg,
            w.mass_kg()
        );
        let parts = sheet.spar_mass_kg
            + sheet.skin_mass_kg
            + sheet
                .ribs
                .iter()
                .map(|r| r.structure_mass_kg + r.ballast_kg)
                .sum::<f64>();
        assert!((parts - sheet.estimated_mass_kg).abs() < 1e-15);
        let radii = w.blade_root_radii_m();
        for (r, b) in sheet.ribs.iter().zip(&w.blades) {
            assert_eq!(r.length_m, b.chord_m, "rib length = chord");
            let start = radii[r.blade] - w.root_offset_m;
            assert!((r.blade_start_m - start).abs() < 1e-12);
            assert!((r.position_m - (start + 0.5 * b.span_m)).abs() < 1e-12);
            match (&r.wire, &b.twist) {
                (Some(wire), Some(s)) => {
                    let (k, ks) = (wire.stiffness_nm_per_rad, s.stiffness_nm_per_rad);
                    assert!((k - ks).abs() < 1e-12 * k, "{label}: a stock gauge");
                    assert_eq!(wire.spring_length_m, SPRING_SECTION_LENGTH_M);
                    assert!(
                        (r.stiffener_length_m + wire.spring_length_m - b.chord_m).abs() < 1e-12
                    );
                }
                (None, None) => assert_eq!(r.stiffener_length_m, b.chord_m),
                _ => panic!("{label}: rib and joint disagree"),
            }
        }
        let md = sheet.to_markdown();
        assert!(md.contains(&format!("# Build sheet: {label}")));
        assert!(md.contains(&format!("{span_mm:.1} mm long")), "{md}");

        let svg = sheet.to_svg();
        let doc = roxmltree::Document::parse(&svg).unwrap_or_else(|e| panic!("{label}: {e}"));
        let root = doc.root_element();
        assert_eq!(root.tag_name().name(), "svg");
        let (width, height) = (mm(root.attribute("width")), mm(root.attribute("height")));
        let vb: Vec<f64> = root
            .attribute("viewBox")
            .expect("viewBox")
            .split(' ')
            .map(|v| v.parse().expect("number"))
            .collect();
        // 1 user unit = 1 mm.
        assert_eq!(vb, vec![0.0, 0.0, width, height]);
        assert!(width > span_mm, "{label}: the whole span fits");
        let by_id = |id: &str| doc.descendants().find(|n| n.attribute("id") == Some(id));
        let spar = by_id("spar").expect("spar line");
        let x1: f64 = spar.attribute("x1").expect("x1").parse().expect("number");
        let x2: f64 = spar.attribute("x2").expect("x2").parse().expect("number");
        assert!(
            (x2 - x1 - span_mm).abs() < 0.01,
            "{label}: spar drawn at 1:1"
        );
        let scale = by_id("scale-bar").expect("scale bar");
        let bar = scale.first_element_child().expect("bar line");
        let bx1: f64 = bar.attribute("x1").expect("x1").parse().expect("number");
        let bx2: f64 = bar.attribute("x2").expect("x2").parse().expect("number");
        assert!((bx2 - bx1 - 50.0).abs() < 1e-9);
        assert!(scale.descendants().any(|n| n.text() == Some("50 mm")));
        for r in &sheet.ribs {
            let rod = by_id(&format!("rib{}-rod", r.blade + 1)).expect("rib drawn");
            let y1: f64 = rod.attribute("y1").expect("y1").parse().expect("number");
            let y2: f64 = rod.attribute("y2").expect("y2").parse().expect("number");
            assert!((y2 - y1 - r.stiffener_length_m * 1e3).abs() < 0.011);
        }
    }
}

#[test]
fn build_sheet_notes_snapping_and_light_blades_and_refuses_short_elastic_ribs() {
    let mut w = load_wing("cd-b");
    w.blades[0].twist = Some(wing::Spring {
        stiffness_nm_per_rad: 0.006,
        damping_nms_per_rad: 0.0,
    });
    w.blades[1].mass_kg = 1e-6;
    let sheet = build_sheet(&w).expect("buildable");
    assert!(
        sheet
            .notes
            .iter()
            .any(|n| n.contains("Rib 1") && n.contains("0.35 mm"))
    );
    assert!(
        sheet
            .notes
            .iter()
            .any(|n| n.contains("Blade 2") && n.contains("heavier"))
    );
    assert!(sheet.estimated_mass_kg > w.mass_kg());
    let mut short = load_wing("cd-b");
    short.blades[2].chord_m = 0.012;
    let e = build_sheet(&short).expect_err("too short").to_string();
    assert!(e.contains("blades[2].chord_m"), "{e}");
    // Title text is escaped.
    let mut odd = load_wing("min");
    odd.label = "<a & b>".into();
    let svg = build_sheet(&odd).expect("buildable").to_svg();
    roxmltree::Document::parse(&svg).expect("escaped label keeps the SVG well-formed");
}
