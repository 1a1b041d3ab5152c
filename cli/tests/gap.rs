//! `flapfarm gap` as a process: the paper's transfers give the paper's numbers in
//! gap.json, the files are written, and bad CSVs fail with a clear message.

use std::path::{Path, PathBuf};
use std::process::Command;

fn flapfarm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_flapfarm"))
}

fn paper_csv() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/transfers/paper_table2.csv")
}

#[test]
fn paper_transfers_give_the_paper_shape() {
    let dir = tempfile::tempdir().unwrap();
    let wings = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/wings");
    let out = flapfarm()
        .arg("gap")
        .arg(paper_csv())
        .arg("--wings")
        .arg(&wings)
        .arg("--out")
        .arg(dir.path())
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["fit"]["order"], 2);
    let c = v["fit"]["coeffs"].as_array().unwrap();
    // numpy.polyfit(c_ms, str, 2) on the recomputed values, run once by hand.
    assert!((c[2].as_f64().unwrap() + 3.1644311561).abs() < 1e-8);
    assert!(v["vertex"]["inside_range"].as_bool().unwrap());
    assert!(v["slope_at_0_7"].as_f64().unwrap() < -2.0);
    for t in v["transfers"].as_array().unwrap() {
        let d = t["str_gap"].as_f64().unwrap() - t["str_given"].as_f64().unwrap();
        assert!(d.abs() <= 0.01, "{t}");
    }
    // The same numbers on disk.
    let disk: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("gap.json")).unwrap())
            .unwrap();
    assert_eq!(disk, v);
    // Table II in C_MS order, STR to two decimals as in the paper.
    let t2 = std::fs::read_to_string(dir.path().join("table2.csv")).unwrap();
    let mut rdr = csv::Reader::from_reader(t2.as_bytes());
    let rows: Vec<csv::StringRecord> = rdr.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), 16);
    assert_eq!(&rows[0][0], "MIN");
    let ev_c = rows.iter().find(|r| &r[0] == "EV-C").unwrap();
    assert!((ev_c[9].parse::<f64>().unwrap() - 0.52).abs() <= 0.01);
    // Figures are real images: PNG signature, SVG root element.
    let png = std::fs::read(dir.path().join("fig4_str_vs_cms.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let svg = std::fs::read_to_string(dir.path().join("fig4_str_vs_cms.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("EV-M"));
    let md = std::fs::read_to_string(dir.path().join("gap.md")).unwrap();
    assert!(md.contains("fig4_str_vs_cms.png") && md.contains("planforms/ev-c.png"));
}

fn run_on(csv_text: &str) -> (bool, String) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.csv");
    std::fs::write(&p, csv_text).unwrap();
    let out = flapfarm()
        .arg("gap")
        .arg(&p)
        .arg("--out")
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

const HEADER: &str = "label,origin,c_ms,blades,span_mm,lift_sim_g,lift_real_g,lift_real_sd_g,str\n";

#[test]
fn bad_csvs_fail_clearly() {
    let (ok, err) = run_on("label,origin,blades,span_mm,lift_sim_g\nA,hand,1,50,1.0\n");
    assert!(!ok);
    assert!(err.contains("missing column `lift_real_g`"), "{err}");

    let (ok, err) = run_on(&format!("{HEADER}A,hand,0.1,1,fifty,1.0,1.0,0.1,0\n"));
    assert!(!ok);
    assert!(err.contains("span_mm") && err.contains("fifty"), "{err}");

    let (ok, err) = run_on(&format!("{HEADER}A,hand,0.1,1.5,50,1.0,1.0,0.1,0\n"));
    assert!(!ok);
    assert!(err.contains("blades"), "{err}");

    let (ok, err) = run_on(HEADER);
    assert!(!ok);
    assert!(err.contains("no transfers"), "{err}");

    let few = format!(
        "{HEADER}A,hand,,1,50,1.0,1.5,,\nB,hand,,2,100,2.0,1.0,,\nC,hand,,3,150,3.0,2.0,,\n"
    );
    let (ok, err) = run_on(&few);
    assert!(!ok);
    assert!(err.contains("too few"), "{err}");

    let (ok, err) = run_on(&format!("{HEADER}A,hand,,1,50,1.0,NaN,,\n"));
    assert!(!ok);
    assert!(err.contains("lift_real_g"), "{err}");
}
