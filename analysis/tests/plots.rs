//! Figures and planforms on synthetic data: the images have the documented size, bad
//! data is refused, and planform geometry matches the wing.

use analysis::planform::{NOMINAL_CHORD_MM, Planform};
use analysis::plots::{self, FrontPoint, HEIGHT_PX, WIDTH_PX};

/// Width and height from a PNG's IHDR chunk.
fn png_size(path: &std::path::Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n");
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

#[test]
fn front_and_hypervolume_from_synthetic_data() {
    // Kept under target/tmp so the images can be looked at after the run.
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("analysis_plots");
    std::fs::create_dir_all(&dir).unwrap();
    // A convex trade-off: power grows with the square of lift, C_MS with lift.
    let pts: Vec<FrontPoint> = (0..30)
        .map(|i| {
            let l = 0.5 * i as f64;
            FrontPoint {
                lift_g: l,
                cost: 0.01 * l * l,
                c_ms: 0.2 + 0.02 * i as f64,
            }
        })
        .collect();
    let (svg, png) = plots::front(&pts, "mean drive power (W)", &dir.join("front")).unwrap();
    assert_eq!(png_size(&png), (WIDTH_PX, HEIGHT_PX));
    let svg = std::fs::read_to_string(svg).unwrap();
    assert!(svg.contains("mean drive power (W)") && svg.contains("Cₘₛ"));
    let hv: Vec<(u64, f64)> = (0..40)
        .map(|g| (g, 1.0 - (-0.1 * g as f64).exp()))
        .collect();
    let (_, png) = plots::hypervolume(&hv, "hypervolume (g·W)", &dir.join("hv")).unwrap();
    assert_eq!(png_size(&png), (WIDTH_PX, HEIGHT_PX));

    assert!(plots::front(&[], "x", &dir.join("e")).is_err());
    let bad = [FrontPoint {
        lift_g: f64::NAN,
        cost: 1.0,
        c_ms: 0.5,
    }];
    assert!(plots::front(&bad, "x", &dir.join("e")).is_err());
    assert!(plots::hypervolume(&[(0, f64::INFINITY)], "x", &dir.join("e")).is_err());
}

#[test]
fn planform_geometry() {
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/wings/ev-c.json"),
    )
    .unwrap();
    let w = wing::Wing::from_json(&text).unwrap();
    let p = Planform::of_wing(&w);
    let rects = p.rects_mm();
    assert_eq!(rects.len(), w.blade_count());
    let tip = rects.last().unwrap().2;
    assert!((tip - 1000.0 * (w.root_offset_m + w.span_m())).abs() < 1e-9);
    // Blades abut: each starts where the previous ended.
    for pair in rects.windows(2) {
        assert!((pair[0].2 - pair[1].0).abs() < 1e-12);
    }
    let n = Planform::nominal(3, 300.0);
    assert!(n.nominal);
    assert_eq!(n.rects_mm().len(), 3);
    assert!((n.rects_mm()[2].2 - 300.0).abs() < 1e-9);
    assert!(
        n.rects_mm()
            .iter()
            .all(|r| (r.3 - NOMINAL_CHORD_MM).abs() < 1e-12)
    );
}

#[test]
fn fig4_has_real_subscripts_and_labels_that_do_not_collide() {
    let p = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/transfers/paper_table2.csv"
    );
    let recs = analysis::transfers::read_csv_path(std::path::Path::new(p)).unwrap();
    let a = analysis::analyse(&recs, &analysis::GapOptions::default()).unwrap();
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("analysis_fig4");
    std::fs::create_dir_all(&dir).unwrap();
    let (svg, png) = plots::fig4(&a, &dir.join("fig4")).unwrap();
    assert_eq!(png_size(&png), (WIDTH_PX, HEIGHT_PX));
    let text = std::fs::read_to_string(svg).unwrap();
    let doc = roxmltree::Document::parse(&text).unwrap();
    // (content, x, y, font size) of every text element.
    let texts: Vec<(String, f64, f64, f64)> = doc
        .descendants()
        .filter(|n| n.has_tag_name("text"))
        .map(|n| {
            let num = |k: &str| n.attribute(k).unwrap().parse::<f64>().unwrap();
            (
                n.text().unwrap_or("").trim().to_string(),
                num("x"),
                num("y"),
                num("font-size"),
            )
        })
        .collect();
    for (t, ..) in &texts {
        for bad in ["C_MS", "L_R", "L_S", "L_max"] {
            assert!(!t.contains(bad), "{t:?} prints {bad} with an underscore");
        }
    }
    assert!(texts.iter().any(|t| t.0.contains("Cₘₛ")));
    assert!(texts.iter().any(|t| t.0.contains("Lᵣ − Lₛ")));
    // Point labels: one per transfer; boxes (top-left x, y; 0.55 em per character,
    // 1 em high) pairwise disjoint and anchors at least 12 px apart.
    let labels: Vec<&(String, f64, f64, f64)> = texts
        .iter()
        .filter(|t| a.transfers.iter().any(|tr| tr.record.label == t.0))
        .collect();
    assert_eq!(labels.len(), a.transfers.len());
    let boxed = |t: &(String, f64, f64, f64)| {
        let w = t.0.chars().count() as f64 * 0.55 * t.3;
        (t.1, t.2, t.1 + w, t.2 + t.3)
    };
    for (i, p) in labels.iter().enumerate() {
        for q in &labels[i + 1..] {
            let (b, c) = (boxed(p), boxed(q));
            let disjoint = b.2 <= c.0 || c.2 <= b.0 || b.3 <= c.1 || c.3 <= b.1;
            assert!(disjoint, "labels {} and {} overlap", p.0, q.0);
            let d = ((p.1 - q.1).powi(2) + (p.2 - q.2).powi(2)).sqrt();
            assert!(d > 12.0, "labels {} and {} {d} px apart", p.0, q.0);
        }
    }
    // The legend (its "reality beats sim" entry included) lies under every point label
    // and every point: in the strip below the plot, off the data and the STR > 0 zone.
    let legend_y = texts
        .iter()
        .find(|t| t.0.contains("reality beats sim"))
        .unwrap()
        .2;
    assert!(labels.iter().all(|l| l.2 + l.3 < legend_y));
    assert!(legend_y > f64::from(HEIGHT_PX) - 140.0);
    // The band and the error bars are drawn: a legend entry for each.
    assert!(texts.iter().any(|t| t.0.contains("bootstrap band")));
    assert!(texts.iter().any(|t| t.0.contains("± sd of Lᵣ")));
}
