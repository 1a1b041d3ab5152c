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
    assert!(svg.contains("mean drive power (W)") && svg.contains("C_MS"));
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
