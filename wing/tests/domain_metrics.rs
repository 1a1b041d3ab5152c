//! C_MS and STR against the paper's transfer table.

use wing::metrics::{PAPER_B_MAX, PAPER_S_MAX_M, c_ms, str_gap};

/// The paper's Table 2 (as `examples/transfers/paper_table2.csv`).
pub const PAPER_TABLE: &str = "\
label,origin,c_ms,blades,span_mm,lift_sim_g,lift_real_g,lift_real_sd_g,str
MIN,hand,0.13,1,50,0.0,0.0,0.1,0.0
CD-A,hand,0.4,2,250,0.0,-0.5,0.2,-0.04
CD-B,hand,0.49,3,250,3.8,6.4,0.1,0.19
EV-A,evolved,0.46,2,308,3.4,7.3,0.3,0.28
EV-B,evolved,0.5,2,352,3.8,5.0,0.4,0.09
EV-C,evolved,0.54,3,308,2.9,10.1,0.7,0.52
EV-D,evolved,0.57,3,341,4.6,6.0,1.0,0.1
EV-E,evolved,0.6,3,365,7.0,6.3,0.1,-0.05
EV-F,evolved,0.61,3,383,5.2,6.2,4.8,0.07
EV-G,evolved,0.62,3,393,8.0,7.2,0.2,-0.06
EV-H,evolved,0.71,3,479,12.3,2.3,0.4,-0.72
EV-I,evolved,0.75,4,443,5.4,2.4,0.5,-0.22
EV-J,evolved,0.76,4,454,13.0,4.5,0.2,-0.61
EV-K,evolved,0.82,4,517,13.1,3.2,0.1,-0.71
EV-L,evolved,0.9,5,509,10.1,1.8,0.1,-0.6
EV-M,evolved,0.92,5,526,13.9,4.4,0.1,-0.68
";

/// One row of the table.
pub struct Row {
    /// Design label, e.g. `EV-C`.
    pub label: String,
    /// C_MS as printed (two decimals).
    pub c_ms: f64,
    /// Blade count B.
    pub blades: usize,
    /// Span S, metres.
    pub span_m: f64,
    /// Simulated lift, grams-force.
    pub lift_sim_g: f64,
    /// Measured lift, grams-force.
    pub lift_real_g: f64,
    /// STR as printed.
    pub str_: f64,
}

/// The table's rows.
pub fn rows() -> Vec<Row> {
    PAPER_TABLE
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let num = |i: usize| f[i].parse::<f64>().expect("numeric column");
            Row {
                label: f[0].to_string(),
                c_ms: num(2),
                blades: f[3].parse().expect("blade count"),
                span_m: num(4) * 1e-3,
                lift_sim_g: num(5),
                lift_real_g: num(6),
                str_: num(8),
            }
        })
        .collect()
}

#[test]
fn paper_c_ms_column_is_reproduced_with_b_max_6_and_s_max_526_mm() {
    let rows = rows();
    assert_eq!(rows.len(), 16);
    for r in &rows {
        let c = c_ms(r.blades, r.span_m, PAPER_B_MAX, PAPER_S_MAX_M).expect("valid");
        assert!(
            (c - r.c_ms).abs() <= 0.005 + 1e-9,
            "{}: {c} vs {}",
            r.label,
            r.c_ms
        );
    }
    // S_max is the largest transferred span.
    let s_max = rows.iter().map(|r| r.span_m).fold(0.0, f64::max);
    assert!((s_max - PAPER_S_MAX_M).abs() < 1e-12);
    // Other normalisers do not reproduce it.
    for (b_max, s_max) in [(5, 0.526), (7, 0.526), (6, 0.5), (6, 0.55)] {
        let misses = rows
            .iter()
            .filter(|r| {
                let c = c_ms(r.blades, r.span_m, b_max, s_max).expect("valid");
                (c - r.c_ms).abs() > 0.005 + 1e-9
            })
            .count();
        assert!(misses > 0, "B_max {b_max}, S_max {s_max} also fits");
    }
}

#[test]
fn paper_str_column_is_reproduced_with_l_max_the_largest_simulated_lift() {
    let rows = rows();
    let l_max = rows.iter().map(|r| r.lift_sim_g).fold(0.0, f64::max);
    for r in &rows {
        let s = str_gap(r.lift_real_g, r.lift_sim_g, l_max).expect("valid");
        assert!(
            (s - r.str_).abs() <= 0.005 + 1e-9,
            "{}: {s} vs {}",
            r.label,
            r.str_
        );
    }
}
