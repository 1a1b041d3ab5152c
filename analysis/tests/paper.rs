//! The gap analysis on the paper's own transfers (`examples/transfers/paper_table2.csv`,
//! a copy of Table II): STR and C_MS recomputed to the paper's column, the non-monotonic
//! 2nd-order shape, the region, the zone, the linear prediction.

use analysis::{GapOptions, analyse, transfers};

fn paper() -> Vec<transfers::TransferRecord> {
    let p = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/transfers/paper_table2.csv"
    );
    transfers::read_csv_path(std::path::Path::new(p)).unwrap()
}

#[test]
fn str_and_c_ms_match_the_paper_column() {
    let a = analyse(&paper(), &GapOptions::default()).unwrap();
    assert_eq!(a.transfers.len(), 16);
    assert_eq!(a.normalisers.b_max, 6);
    assert_eq!(a.normalisers.s_max_mm, 526.0);
    assert_eq!(a.normalisers.l_max_g, 13.9);
    for t in &a.transfers {
        let r = &t.record;
        assert!(
            (t.c_ms - r.c_ms_given.unwrap()).abs() <= 0.01,
            "{} C_MS {}",
            r.label,
            t.c_ms
        );
        assert!(
            (t.str_gap - r.str_given.unwrap()).abs() <= 0.01,
            "{} STR {}",
            r.label,
            t.str_gap
        );
    }
}

#[test]
fn chosen_fit_is_second_order_with_a_maximum_inside_and_a_fast_fall() {
    let a = analyse(&paper(), &GapOptions::default()).unwrap();
    assert_eq!(a.selection.chosen_order, 2);
    // LOO-CV agrees on the full set.
    assert_eq!(a.selection.loo_best_order, Some(2));
    // Coefficients from numpy.polyfit(c_ms, str, 2) run once by hand on C_MS and STR
    // recomputed from B, S, L_S, L_R (B_max 6, S_max 526 mm, L_max 13.9 g):
    // [-3.1644311561, 2.1975433917, -0.1912574684] (highest power first).
    let c = &a.fit.coeffs;
    assert!((c[2] + 3.1644311561).abs() < 1e-8, "{c:?}");
    assert!((c[1] - 2.1975433917).abs() < 1e-8, "{c:?}");
    assert!((c[0] + 0.1912574684).abs() < 1e-8, "{c:?}");
    // numpy: R² 0.6930, RMSE 0.2105.
    assert!((a.fit.r2 - 0.6930).abs() < 1e-3);
    assert!((a.fit.rmse - 0.2105).abs() < 1e-3);
    let v = a.vertex.unwrap();
    assert!(v.is_maximum && v.inside_range, "{v:?}");
    assert!(v.c_ms > 0.3 && v.c_ms < 0.4, "{v:?}");
    assert!(a.slope_at_0_7 < -2.0, "slope {}", a.slope_at_0_7);
    // Above ≈ 0.6 the fit falls, and faster the further right.
    assert!(a.fit.slope(0.6) < a.fit.slope(0.3));
    // Zone where reality beats simulation: from the range's left end to the root ≈ 0.592.
    assert_eq!(a.positive_zone.len(), 1);
    let z = a.positive_zone[0];
    assert!((z.lo - 0.13).abs() < 1e-3, "{z:?}");
    let root = (2.1975433917
        - (2.1975433917f64.powi(2) - 4.0 * 3.1644311561 * 0.1912574684).sqrt())
        / (2.0 * 3.1644311561);
    assert!(
        (z.hi
            - (2.1975433917
                + (2.1975433917f64.powi(2) - 4.0 * 3.1644311561 * 0.1912574684).sqrt())
                / (2.0 * 3.1644311561))
            .abs()
            < 1e-6,
        "{z:?}"
    );
    assert!(root < 0.13);
}

#[test]
fn region_encloses_every_point_and_excludes_far_ones() {
    let a = analyse(&paper(), &GapOptions::default()).unwrap();
    for t in &a.transfers {
        assert!(
            a.region.contains(t.c_ms, t.str_gap, 1e-12),
            "{}",
            t.record.label
        );
    }
    let top = a
        .transfers
        .iter()
        .map(|t| t.str_gap)
        .fold(f64::MIN, f64::max);
    assert!(!a.region.contains(0.5, top + 0.1, 0.0));
    assert!(!a.region.contains(0.05, 0.0, 0.0));
    let poly = a.region.polygon();
    assert_eq!(poly.len(), 2 * a.region.c_ms.len());
    for i in 0..a.region.c_ms.len() {
        assert!(a.region.lower[i] <= a.region.upper[i]);
    }
}

#[test]
fn linear_prediction_goes_through_min_with_the_constrained_slope() {
    let a = analyse(&paper(), &GapOptions::default()).unwrap();
    assert_eq!(a.linear.anchor_label, "MIN");
    assert!(a.linear.eval(a.linear.anchor_c_ms).abs() < 1e-12);
    // Slope Σ dx·dy / Σ dx² computed directly here.
    let (x0, y0) = (a.linear.anchor_c_ms, a.linear.anchor_str);
    let (sxy, sxx) = a.transfers.iter().fold((0.0, 0.0), |(p, q), t| {
        (
            p + (t.c_ms - x0) * (t.str_gap - y0),
            q + (t.c_ms - x0).powi(2),
        )
    });
    assert!((a.linear.slope - sxy / sxx).abs() < 1e-12);
    assert!(a.linear.slope < 0.0, "a decay");
}

#[test]
fn evolved_only_is_reported_honestly() {
    let a = analyse(
        &paper(),
        &GapOptions {
            evolved_only: true,
            ..GapOptions::default()
        },
    )
    .unwrap();
    assert_eq!(a.transfers.len(), 13);
    // Normalisers still come from the whole set, so STR is the paper's.
    assert_eq!(a.normalisers.l_max_g, 13.9);
    // On the 13 evolved designs alone AICc prefers a straight line (numpy: AICc −33.17
    // for order 1 vs −29.58 for order 2), and LOO-CV a cubic (0.0515 vs 0.0531).
    assert_eq!(a.selection.chosen_order, 1);
    assert_eq!(a.selection.loo_best_order, Some(3));
    // A forced 2nd order: numpy.polyfit gives [2.5779047544, -6.0539393655, 2.6610831402].
    let f = analyse(
        &paper(),
        &GapOptions {
            evolved_only: true,
            order: Some(2),
            ..GapOptions::default()
        },
    )
    .unwrap()
    .fit;
    assert!((f.coeffs[2] - 2.5779047544).abs() < 1e-7, "{:?}", f.coeffs);
    assert!((f.coeffs[0] - 2.6610831402).abs() < 1e-7, "{:?}", f.coeffs);
}

#[test]
fn explicit_normalisers_change_c_ms() {
    let a = analyse(
        &paper(),
        &GapOptions {
            b_max: Some(5),
            s_max_mm: Some(600.0),
            ..GapOptions::default()
        },
    )
    .unwrap();
    let min = &a.transfers[0];
    assert!((min.c_ms - 0.5 * (1.0 / 5.0 + 50.0 / 600.0)).abs() < 1e-12);
}

#[test]
fn csv_round_trip_keeps_rows_and_writes_recomputed_metrics() {
    let recs = paper();
    let a = analyse(&recs, &GapOptions::default()).unwrap();
    let mut buf = Vec::new();
    transfers::write_csv(&a.all_transfers, &mut buf).unwrap();
    let back = transfers::read_csv(buf.as_slice()).unwrap();
    assert_eq!(back.len(), recs.len());
    for ((b, r), t) in back.iter().zip(&recs).zip(&a.all_transfers) {
        assert_eq!(
            (&b.label, &b.origin, b.blades),
            (&r.label, &r.origin, r.blades)
        );
        assert_eq!(
            (b.span_mm, b.lift_sim_g, b.lift_real_g),
            (r.span_mm, r.lift_sim_g, r.lift_real_g)
        );
        assert_eq!(b.lift_real_sd_g, r.lift_real_sd_g);
        // The written c_ms/str columns are the recomputed values (4 decimals).
        assert!((b.c_ms_given.unwrap() - t.c_ms).abs() < 1e-4);
        assert!((b.str_given.unwrap() - t.str_gap).abs() < 1e-4);
    }
}
