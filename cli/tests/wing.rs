//! `flapfarm wing ...` run as a real process: outputs, files written, and one-sentence
//! errors with a non-zero exit (never a panic) for bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn flapfarm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_flapfarm"))
        .args(args)
        .output()
        .expect("flapfarm runs")
}

fn examples() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// A failed run: exit code 2, one line on stderr naming `needle`, no panic, no stdout.
fn assert_clean_failure(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(stderr.starts_with("flapfarm: error: "), "{stderr}");
    assert!(stderr.contains(needle), "wanted {needle:?} in {stderr}");
    assert_eq!(
        stderr.trim_end().lines().count(),
        1,
        "one sentence: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(out.stdout.is_empty());
}

#[test]
fn express_prints_the_snapped_wing_and_unsnapped_differs() {
    let g = examples().join("genotypes/ev-c.json");
    let out = flapfarm(&["wing", "express", path(&g)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let w = wing::Wing::from_json(&String::from_utf8_lossy(&out.stdout)).expect("a wing");
    assert_eq!((w.label.as_str(), w.blade_count()), ("EV-C", 3));
    assert!((w.span_m() - 0.308).abs() < 1e-12);
    let cat = wing::fabrication::WireCatalogue::default();
    assert!(w.blades.iter().all(|b| {
        cat.exact_gauge(b.twist.expect("elastic").stiffness_nm_per_rad)
            .is_some()
    }));
    let raw = flapfarm(&["wing", "express", path(&g), "--unsnapped"]);
    assert!(raw.status.success());
    let r = wing::Wing::from_json(&String::from_utf8_lossy(&raw.stdout)).expect("a wing");
    assert_ne!(r, w, "EV-C's genes are not exactly on stock gauges");
}

#[test]
fn express_with_a_morphospace_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let m = dir.path().join("m.json");
    std::fs::write(&m, r#"{"b_max": 2, "span_max_m": 0.3}"#).expect("write");
    let g = dir.path().join("g.json");
    // 2 + 5·2 genes.
    std::fs::write(
        &g,
        r#"{"genes": [0.2, 2, 0.2, 0.05, -2.0, 0.0, 1e-4, 0.8, 0.04, -2.3, -0.5, 1e-4]}"#,
    )
    .expect("write");
    let out = flapfarm(&["wing", "express", path(&g), "--morphospace", path(&m)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let w = wing::Wing::from_json(&String::from_utf8_lossy(&out.stdout)).expect("a wing");
    assert_eq!(w.blade_count(), 2);
    // The same genes are too few for the default morphospace.
    assert_clean_failure(&flapfarm(&["wing", "express", path(&g)]), "12 genes");
    // Span beyond this morphospace's 0.3 m.
    std::fs::write(
        &g,
        r#"{"genes": [0.4, 2, 0.2, 0.05, -2.0, 0.0, 1e-4, 0.8, 0.04, -2.3, -0.5, 1e-4]}"#,
    )
    .expect("write");
    assert_clean_failure(
        &flapfarm(&["wing", "express", path(&g), "--morphospace", path(&m)]),
        "genes[0] (span_m)",
    );
}

#[test]
fn build_sheet_writes_markdown_and_svg() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out_dir = dir.path().join("sheet");
    let w = examples().join("wings/cd-b.json");
    let out = flapfarm(&["wing", "build-sheet", path(&w), "--out", path(&out_dir)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let md = out_dir.join("build-sheet.md");
    let svg = out_dir.join("planform.svg");
    assert!(
        stdout.contains(path(&md)) && stdout.contains(path(&svg)),
        "{stdout}"
    );
    let md = std::fs::read_to_string(md).expect("markdown written");
    assert!(md.starts_with("# Build sheet: CD-B"));
    assert!(md.contains("250.0 mm long"));
    let svg = std::fs::read_to_string(svg).expect("svg written");
    assert!(svg.contains("mm\" height=") && svg.trim_end().ends_with("</svg>"));
}

#[test]
fn check_prints_blades_span_and_c_ms() {
    let w = examples().join("wings/ev-l.json");
    let out = flapfarm(&["wing", "check", path(&w)]);
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("blades B: 5"), "{s}");
    assert!(s.contains("span S: 509.0 mm"), "{s}");
    // The paper's C_MS for EV-L is 0.90.
    assert!(s.contains("C_MS: 0.901"), "{s}");
    let out = flapfarm(&["wing", "check", path(&w), "--b-max", "0"]);
    assert_clean_failure(&out, "b_max");
}

#[test]
fn bad_inputs_fail_with_one_sentence() {
    let dir = tempfile::tempdir().expect("tempdir");
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).expect("write");
        p
    };
    let missing = dir.path().join("missing.json");
    assert_clean_failure(
        &flapfarm(&["wing", "check", path(&missing)]),
        "cannot read wing file",
    );
    assert_clean_failure(
        &flapfarm(&["wing", "express", path(&missing)]),
        "cannot read genotype file",
    );
    let malformed = write("bad.json", "{\"blades\": [");
    assert_clean_failure(
        &flapfarm(&["wing", "check", path(&malformed)]),
        "malformed JSON",
    );
    let nan = write(
        "nan.json",
        r#"{"blades":[{"span_m":NaN,"chord_m":0.05,"mass_kg":0.001}]}"#,
    );
    assert_clean_failure(&flapfarm(&["wing", "check", path(&nan)]), "malformed JSON");
    let negative = write(
        "neg.json",
        r#"{"blades":[{"span_m":0.1,"chord_m":-0.05,"mass_kg":0.001}]}"#,
    );
    assert_clean_failure(
        &flapfarm(&["wing", "check", path(&negative)]),
        "blades[0].chord_m",
    );
    let empty = write("empty.json", r#"{"blades":[]}"#);
    assert_clean_failure(
        &flapfarm(&["wing", "check", path(&empty)]),
        "at least one blade",
    );
    let out_dir = dir.path().join("o");
    assert_clean_failure(
        &flapfarm(&[
            "wing",
            "build-sheet",
            path(&negative),
            "--out",
            path(&out_dir),
        ]),
        "blades[0].chord_m",
    );
    assert!(!out_dir.exists(), "nothing written for an invalid wing");
    let mut genes = vec!["0.3".to_string(), "3".into()];
    genes.extend(
        std::iter::repeat_n(["0.5", "0.05", "-2.0", "0.0", "0.00015"], 6)
            .flatten()
            .map(String::from),
    );
    genes[3] = "0.5".into(); // slot[0].chord_m far above 0.10 m
    let g = write("g.json", &format!("{{\"genes\": [{}]}}", genes.join(",")));
    assert_clean_failure(
        &flapfarm(&["wing", "express", path(&g)]),
        "genes[3] (slot[0].chord_m)",
    );
    let unknown = write("u.json", r#"{"genes": [], "colour": 1}"#);
    assert_clean_failure(
        &flapfarm(&["wing", "express", path(&unknown)]),
        "unknown field",
    );
}
