//! The bootstrap of the gap fit: on the paper's Table II, on a noiseless quadratic, its
//! determinism, degenerate resamples, and the same numbers in gap.json and report.json.

use analysis::bootstrap::{Bootstrap, BootstrapOptions};
use analysis::transfers::TransferRecord;
use analysis::{GapOptions, analyse, transfers};

fn paper() -> Vec<TransferRecord> {
    let p = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/transfers/paper_table2.csv"
    );
    transfers::read_csv_path(std::path::Path::new(p)).unwrap()
}

fn boot(records: &[TransferRecord], opts: &GapOptions) -> Bootstrap {
    analyse(records, opts).unwrap().bootstrap.unwrap()
}

/// A record whose C_MS is `(b/6 + s/526)/2` and whose STR is `(real − sim)/L_max`.
fn record(label: &str, blades: usize, span_mm: f64, sim: f64, real: f64) -> TransferRecord {
    TransferRecord {
        label: label.to_string(),
        origin: "evolved".to_string(),
        blades,
        span_mm,
        lift_sim_g: sim,
        lift_real_g: real,
        lift_real_sd_g: None,
        c_ms_given: None,
        str_given: None,
        wing_path: None,
    }
}

#[test]
fn paper_vertex_is_inside_the_range_in_most_but_not_all_resamples() {
    let a = analyse(&paper(), &GapOptions::default()).unwrap();
    let b = a.bootstrap.as_ref().unwrap();
    assert_eq!((b.resamples, b.seed, b.order), (2000, 1, 2));
    assert_eq!(b.valid + b.degenerate, 2000);
    let v = b.vertex.unwrap();
    assert!(
        v.inside_share > 0.6 && v.inside_share < 0.95,
        "inside share {}",
        v.inside_share
    );
    assert!(v.inside_count <= v.maximum_count);
    // The point estimate lies inside its own vertex interval.
    let (c0, c1) = v.c_ms_ci.unwrap();
    let x = a.vertex.unwrap().c_ms;
    assert!(c0 < x && x < c1, "{x} outside [{c0}, {c1}]");
    // Order shares: a distribution over the candidate orders 1..=4. Resampling with
    // replacement ties points, which flatters the higher orders (docs/analysis.md): the
    // rule re-run picks 2 in only about a quarter of the resamples.
    let total: f64 = b.order_shares.iter().map(|s| s.share).sum();
    assert!((total - 1.0).abs() < 1e-9);
    let orders: Vec<usize> = b.order_shares.iter().map(|s| s.order).collect();
    assert_eq!(orders, [1, 2, 3, 4]);
    assert!(b.share_of(2) > 0.1, "{:?}", b.order_shares);
    assert!(b.share_of(2) < 1.0);
}

#[test]
fn band_contains_the_point_estimate_everywhere() {
    let a = analyse(&paper(), &GapOptions::default()).unwrap();
    let band = &a.bootstrap.unwrap().band;
    assert_eq!(band.c_ms.len(), analysis::bootstrap::GRID_POINTS);
    assert!((band.c_ms[0] - a.c_ms_range.0).abs() < 1e-12);
    assert!((band.c_ms[band.c_ms.len() - 1] - a.c_ms_range.1).abs() < 1e-12);
    for i in 0..band.c_ms.len() {
        assert!((band.fit[i] - a.fit.eval(band.c_ms[i])).abs() < 1e-12);
        assert!(
            band.lower[i] <= band.fit[i] && band.fit[i] <= band.upper[i],
            "C_MS {}: {} not in [{}, {}]",
            band.c_ms[i],
            band.fit[i],
            band.lower[i],
            band.upper[i]
        );
        assert!(band.upper[i] - band.lower[i] > 0.0);
    }
}

#[test]
fn noiseless_quadratic_gives_a_zero_width_band_and_the_true_vertex() {
    // STR = −2 (C − 0.45)² + 0.2 exactly: set L_R from L_S so that STR is that value.
    // L_max = the largest L_S (20 g); C_MS from B and S with B_max 6, S_max 500 mm.
    let mut recs = Vec::new();
    for (i, (b, s)) in [
        (1, 60.0),
        (1, 150.0),
        (2, 120.0),
        (2, 220.0),
        (2, 300.0),
        (3, 250.0),
        (3, 330.0),
        (3, 400.0),
        (4, 380.0),
        (4, 460.0),
        (5, 430.0),
        (5, 500.0),
    ]
    .into_iter()
    .enumerate()
    {
        let c = 0.5 * (b as f64 / 6.0 + s / 500.0);
        let str_gap = -2.0 * (c - 0.45f64).powi(2) + 0.2;
        let sim = 20.0 - i as f64;
        recs.push(record(&format!("Q{i}"), b, s, sim, sim + 20.0 * str_gap));
    }
    // max_order 2: on exact data every order ≥ 2 fits to rounding, and AICc would then
    // choose among rounding errors.
    let opts = GapOptions {
        max_order: 2,
        ..GapOptions::default()
    };
    let a = analyse(&recs, &opts).unwrap();
    assert_eq!(a.fit.order, 2);
    let b = a.bootstrap.unwrap();
    let width = b
        .band
        .lower
        .iter()
        .zip(&b.band.upper)
        .map(|(l, u)| u - l)
        .fold(0.0, f64::max);
    assert!(width < 1e-9, "band width {width}");
    let v = b.vertex.unwrap();
    let (c0, c1) = v.c_ms_ci.unwrap();
    assert!(c0 - 1e-9 <= 0.45 && 0.45 <= c1 + 1e-9, "[{c0}, {c1}]");
    assert!(c1 - c0 < 1e-9);
    let (s0, s1) = v.str_ci.unwrap();
    assert!(s0 - 1e-9 <= 0.2 && 0.2 <= s1 + 1e-9, "[{s0}, {s1}]");
    assert_eq!(v.maximum_count, b.valid);
    assert_eq!(v.inside_share, 1.0);
    assert_eq!(b.share_of(2), 1.0);
}

#[test]
fn deterministic_for_a_seed_and_different_across_seeds() {
    let recs = paper();
    let with = |seed| GapOptions {
        bootstrap: BootstrapOptions {
            resamples: 300,
            seed,
        },
        ..GapOptions::default()
    };
    let a = boot(&recs, &with(7));
    assert_eq!(a, boot(&recs, &with(7)));
    assert_ne!(a, boot(&recs, &with(8)));
    assert_eq!(a.resamples, 300);
    // Off with 0 resamples.
    let off = GapOptions {
        bootstrap: BootstrapOptions {
            resamples: 0,
            seed: 1,
        },
        ..GapOptions::default()
    };
    assert!(analyse(&recs, &off).unwrap().bootstrap.is_none());
}

#[test]
fn degenerate_resamples_are_counted_not_fatal() {
    // Five transfers, three distinct C_MS: many resamples hold fewer than 3 distinct
    // C_MS (an order-1 fit would then have no residual).
    let recs = vec![
        record("A", 1, 100.0, 10.0, 9.0),
        record("B", 1, 100.0, 9.0, 9.5),
        record("C", 2, 200.0, 8.0, 7.0),
        record("D", 2, 200.0, 7.0, 7.5),
        record("E", 3, 300.0, 6.0, 4.0),
    ];
    let b = boot(&recs, &GapOptions::default());
    assert_eq!(b.order, 1);
    assert!(b.degenerate > 0, "{b:?}");
    assert!(b.valid > 0);
    assert_eq!(b.valid + b.degenerate, b.resamples);
    assert!(b.vertex.is_none());
}

#[test]
fn gap_json_and_report_json_hold_the_same_bootstrap() {
    let a = analyse(&paper(), &GapOptions::default()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    analysis::output::write_dir(&a, &dir.path().join("gap"), |_| None).unwrap();
    let read = |p: std::path::PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let gap = read(dir.path().join("gap/gap.json"));
    // A report of a (test-problem) campaign whose gap analysis is `a`, written by the
    // report's own writer.
    let r = analysis::report::CampaignReport {
        campaign: analysis::report::CampaignSummary {
            id: 1,
            name: "paper".into(),
            status: "finished".into(),
            seed: 1,
            sim_version: "test".into(),
            created_at: "2025-01-01T00:00:00Z".into(),
            finished_at: None,
            problem: "zdt1".into(),
            objectives: vec![],
            population_size: 0,
            generations: 0,
            stats: store::CampaignStats {
                generations_completed: 0,
                evaluations_ok: 0,
                evaluations_failed: 0,
                simulation_time_s: 0.0,
                elapsed_s: None,
                first_started_at: None,
                last_completed_at: None,
            },
            config_toml: String::new(),
        },
        front: vec![],
        hypervolume: vec![],
        selection: None,
        selection_note: None,
        transfers: vec![],
        normalisers: Some(a.normalisers),
        any_emulated: false,
        gap: Some(a.clone()),
        gap_note: None,
        magnitudes: None,
        guided_rounds: Vec::new(),
    };
    let config = eval::ProblemConfig::Test {
        name: "zdt1".into(),
        inject_panic_below_x0: None,
    };
    let rdir = dir.path().join("report");
    analysis::report::write_dir(&r, &rdir, &config).unwrap();
    let report = read(rdir.join("report.json"));
    assert!(gap["bootstrap"]["vertex"]["inside_share"].is_number());
    assert_eq!(report["gap"]["bootstrap"], gap["bootstrap"]);
    assert_eq!(report["gap"], gap);
    // And the same text in both Markdown files.
    let section = analysis::output::bootstrap_markdown(&a);
    assert!(section.contains("inside the observed C_MS range"));
    for md in [dir.path().join("gap/gap.md"), rdir.join("report.md")] {
        assert!(
            std::fs::read_to_string(&md).unwrap().contains(&section),
            "{md:?}"
        );
    }
}
