//! `flapfarm report` and `flapfarm transfer select` as processes on a store built with
//! the store API (SQLite, and PostgreSQL from `DATABASE_URL`): the numbers in
//! report.json are the views' numbers, the selection is recorded and equals `transfer
//! select`'s, Table II's STR is (L_R − L_S)/L_max of what was stored, emulated results
//! are labelled, and too few / no transfers still give a report with a note.

use flapfarm_tests::both_backends;
use flapfarm_tests::testdb as store_support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::{Value, json};
use store::{
    CampaignId, Cell, EvaluationRow, FrontMember, GenerationSummary, IndividualRow, NewCampaign,
    NewTransfer, Store, TransferResult,
};
use store_support::{key, ok_eval};

const G0: f64 = 9.80665;

fn flapfarm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_flapfarm"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The paper's Table II rows: label, origin, B, S mm, L_S g, L_R g, sd g.
fn paper_rows() -> Vec<(String, String, u32, f64, f64, f64, f64)> {
    let text = std::fs::read_to_string(repo().join("examples/transfers/paper_table2.csv")).unwrap();
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[0].to_string(),
                f[1].to_string(),
                f[3].parse().unwrap(),
                f[4].parse().unwrap(),
                f[5].parse().unwrap(),
                f[6].parse().unwrap(),
                f[7].parse().unwrap(),
            )
        })
        .collect()
}

/// A wing of `blades` equal blades over `span_mm`, from ev-c.json's first blade.
fn wing_json(label: &str, blades: u32, span_mm: f64) -> Value {
    let text = std::fs::read_to_string(repo().join("examples/wings/ev-c.json")).unwrap();
    let mut w: Value = serde_json::from_str(&text).unwrap();
    let blade = w["blades"][0].clone();
    let mut bl = Vec::new();
    for _ in 0..blades {
        let mut b = blade.clone();
        b["span_m"] = json!(span_mm / 1000.0 / f64::from(blades));
        bl.push(b);
    }
    w["blades"] = Value::Array(bl);
    w["label"] = json!(label);
    w["root_offset_m"] = json!(0.0);
    w
}

fn c_ms(blades: u32, span_mm: f64) -> f64 {
    0.5 * (f64::from(blades) / 6.0 + span_mm / 526.0)
}

/// A wing campaign with 2 generations of 20; generation 1's front holds the paper's 13
/// evolved designs (indices 0..13 of generation 1, lift = the paper's L_S) and 4
/// generation-0 designs. `transfers` of the evolved designs are stored, measured on the
/// emulated rig with the paper's L_R.
async fn build(store: &Store, transfers: usize) -> CampaignId {
    let config = std::fs::read_to_string(repo().join("examples/paper.toml")).unwrap();
    let c = store
        .create_campaign(&NewCampaign {
            name: "paper-lift-power".into(),
            config_toml: config,
            config_json: json!({}),
            seed: 2026,
            sim_version: "test-sim".into(),
        })
        .await
        .unwrap();
    let evolved: Vec<_> = paper_rows()
        .into_iter()
        .filter(|r| r.1 == "evolved")
        .collect();
    assert_eq!(evolved.len(), 13);
    for g in 0..2u32 {
        let mut inds = Vec::new();
        let mut evals: Vec<EvaluationRow> = Vec::new();
        for i in 0..20u32 {
            let (label, b, s, ls) = match (g, evolved.get(i as usize)) {
                (1, Some(r)) => (r.0.clone(), r.2, r.3, r.4),
                _ => (
                    format!("g{g}i{i}"),
                    1 + i % 3,
                    60.0 + 10.0 * f64::from(i),
                    0.1 + 0.05 * f64::from(i + g),
                ),
            };
            inds.push(IndividualRow {
                index: i,
                genotype: json!([f64::from(i), f64::from(g)]),
                genotype_hash: format!("h{g}-{i}"),
                wing: Some(wing_json(&label, b, s)),
                blades: Some(b),
                span_m: Some(s / 1000.0),
                c_ms: Some(c_ms(b, s)),
            });
            let lift_n = ls * G0 / 1000.0;
            let mut e = ok_eval(key(c, g, i), lift_n, None);
            e.power_mean_w = Some(0.2 + 30.0 * lift_n * lift_n);
            e.objectives = Some(vec![lift_n, e.power_mean_w.unwrap()]);
            evals.push(e);
        }
        store
            .insert_generation_individuals(c, g, &inds)
            .await
            .unwrap();
        store.ingest_evaluations(&evals).await.unwrap();
        let front: Vec<FrontMember> = if g == 0 {
            (0..6)
                .map(|index| FrontMember {
                    generation: 0,
                    index,
                })
                .collect()
        } else {
            (0..13)
                .map(|index| FrontMember {
                    generation: 1,
                    index,
                })
                .chain((0..4).map(|index| FrontMember {
                    generation: 0,
                    index,
                }))
                .collect()
        };
        store
            .complete_generation(
                c,
                g,
                &GenerationSummary {
                    engine_state: Some(json!({"g": g})),
                    hypervolume: Some(0.5 + 0.25 * f64::from(g)),
                    igd: None,
                    front,
                },
            )
            .await
            .unwrap();
    }
    for (i, r) in evolved.iter().enumerate().take(transfers) {
        let t = store
            .create_transfer(&NewTransfer {
                source: Some(key(c, 1, i as u32)),
                design_wing: wing_json(&r.0, r.2, r.3),
                sim_lift_mean_n: r.4 * G0 / 1000.0,
                c_ms: Some(c_ms(r.2, r.3)),
                rig: "emulated".into(),
            })
            .await
            .unwrap();
        store
            .record_transfer_result(
                t,
                &TransferResult {
                    lift_mean_n: r.5 * G0 / 1000.0,
                    lift_sd_n: r.6 * G0 / 1000.0,
                    artefact_path: format!("raw/{i}.npz"),
                    artefact_sha256: "cd".repeat(32),
                    emulated: true,
                },
            )
            .await
            .unwrap();
    }
    c
}

fn run_ok(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn report(url: &str, c: CampaignId, dir: &Path) -> Value {
    let out = run_ok(
        flapfarm()
            .args([
                "report",
                "--campaign",
                &c.0.to_string(),
                "--db",
                url,
                "--out",
            ])
            .arg(dir)
            .arg("--json"),
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let disk: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(v, disk);
    v
}

fn num(c: &Cell) -> Option<f64> {
    match c {
        Cell::Int(i) => Some(*i as f64),
        Cell::Real(x) => Some(*x),
        Cell::Null => None,
        other => panic!("not a number: {other:?}"),
    }
}

fn opt(v: &Value) -> Option<f64> {
    v.as_f64()
}

async fn full_report(url: &str) {
    let store = Store::open(url).await.unwrap();
    let c = build(&store, 13).await;
    let dir = tempfile::tempdir().unwrap();
    let v = report(url, c, dir.path());

    // The front is the latest_front view, row for row.
    let q = store
        .query_read_only(&format!(
            "SELECT member_generation, member_idx, lift_mean_n, power_mean_w, c_ms, blades \
             FROM latest_front WHERE campaign_id = {} ORDER BY member_generation, member_idx",
            c.0
        ))
        .await
        .unwrap();
    let front = v["front"].as_array().unwrap();
    assert_eq!(front.len(), q.rows.len());
    assert_eq!(front.len(), 17);
    for (f, r) in front.iter().zip(&q.rows) {
        assert_eq!(opt(&f["member_generation"]), num(&r[0]));
        assert_eq!(opt(&f["member_idx"]), num(&r[1]));
        assert_eq!(opt(&f["lift_mean_n"]), num(&r[2]));
        assert_eq!(opt(&f["power_mean_w"]), num(&r[3]));
        assert_eq!(opt(&f["c_ms"]), num(&r[4]));
        assert_eq!(opt(&f["blades"]), num(&r[5]));
        assert_eq!(f["generation"], 1);
    }
    // The hypervolume curve is the view's.
    let q = store
        .query_read_only(&format!(
            "SELECT generation, hypervolume FROM hypervolume_by_generation \
             WHERE campaign_id = {} ORDER BY generation",
            c.0
        ))
        .await
        .unwrap();
    let hv = v["hypervolume"].as_array().unwrap();
    assert_eq!(hv.len(), 2);
    for (h, r) in hv.iter().zip(&q.rows) {
        assert_eq!(opt(&h["generation"]), num(&r[0]));
        assert_eq!(opt(&h["hypervolume"]), num(&r[1]));
    }
    // Campaign summary.
    assert_eq!(v["campaign"]["seed"], 2026);
    assert_eq!(v["campaign"]["sim_version"], "test-sim");
    assert_eq!(v["campaign"]["stats"]["evaluations_ok"], 40);
    assert_eq!(v["campaign"]["stats"]["generations_completed"], 2);
    assert_eq!(
        v["campaign"]["objectives"],
        json!(["mean_lift_n", "mean_power_w"])
    );

    // The selection is recorded, and is what `transfer select` prints.
    let out = run_ok(flapfarm().args([
        "transfer",
        "select",
        "--campaign",
        &c.0.to_string(),
        "--db",
        url,
        "--json",
    ]));
    let sel: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(sel["picks"], v["selection"]["picks"]);
    assert_eq!(sel["picks"].as_array().unwrap().len(), 13);
    assert_eq!(v["selection"]["front_size"], 17);

    // Transfers: the 13 evolved designs, labelled EV-A..EV-M in C_MS order = the
    // paper's labels; every one analysed and emulated.
    let ts = v["transfers"].as_array().unwrap();
    assert_eq!(ts.len(), 13);
    let evolved: Vec<_> = paper_rows()
        .into_iter()
        .filter(|r| r.1 == "evolved")
        .collect();
    let l_max_g = evolved.iter().map(|r| r.4).fold(f64::MIN, f64::max);
    for t in ts {
        let i = t["source"][1].as_u64().unwrap() as usize;
        assert_eq!(t["label"], evolved[i].0.as_str(), "{t}");
        assert_eq!(t["analysed"], true);
        assert_eq!(t["emulated"], true);
    }
    assert_eq!(v["any_emulated"], true);
    // Table II: STR = (L_R − L_S)/L_max of the stored lifts, labelled emulated.
    let csv = std::fs::read_to_string(dir.path().join("table2.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let mut n = 0;
    let mut prev_c = f64::MIN;
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let r = evolved.iter().find(|r| r.0 == f[col("label")]).unwrap();
        let str_gap: f64 = f[col("str")].parse().unwrap();
        let expect = (r.5 - r.4) / l_max_g;
        assert!((str_gap - expect).abs() < 1e-6, "{line}: {expect}");
        let cm: f64 = f[col("c_ms")].parse().unwrap();
        assert!((cm - c_ms(r.2, r.3)).abs() < 1e-6);
        assert!(cm >= prev_c);
        prev_c = cm;
        assert_eq!(f[col("measured_on")], "emulated");
        assert!(
            dir.path().join(f[col("planform")]).exists(),
            "planform {}",
            f[col("planform")]
        );
        n += 1;
    }
    assert_eq!(n, 13);
    // The gap analysis ran on them: AICc on the 13 evolved designs picks order 1
    // (docs/analysis.md), with the normalisers of the morphospace.
    assert_eq!(v["gap"]["fit"]["order"], 1);
    assert_eq!(v["normalisers"]["b_max"], 6);
    assert!((v["normalisers"]["s_max_mm"].as_f64().unwrap() - 526.0).abs() < 1e-9);
    assert!((v["normalisers"]["l_max_g"].as_f64().unwrap() - l_max_g).abs() < 1e-9);
    // Files and captions.
    for f in [
        "report.md",
        "fig1c_front.png",
        "fig1c_front.svg",
        "hypervolume.png",
        "hypervolume.svg",
        "fig4_str_vs_cms.png",
        "fig4_str_vs_cms.svg",
        "table2.md",
    ] {
        assert!(dir.path().join(f).exists(), "{f}");
    }
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(md.contains("![Final front](fig1c_front.png)"));
    assert!(md.contains("![Hypervolume](hypervolume.png)"));
    assert!(md.contains("![STR vs C_MS](fig4_str_vs_cms.png)"));
    assert!(md.contains("emulated rig"), "captions say emulated");
    assert!(md.contains("| EV-C |"));
    let svg = std::fs::read_to_string(dir.path().join("fig4_str_vs_cms.svg")).unwrap();
    assert!(svg.contains("transfer (emulated rig)"));
    let svg = std::fs::read_to_string(dir.path().join("fig1c_front.svg")).unwrap();
    assert!(svg.contains("transferred (emulated rig)") && svg.contains("EV-M"));
    store.close().await;
}

/// One STR everywhere: with hand designs in the analysis, and one of them the largest
/// L_S of all, the report's transfers (report.json and the Transfers table), Table II
/// and the `transfer_gap` view give every transfer the same STR, with L_max the
/// largest L_S of every design, hand designs included.
async fn one_str_everywhere(url: &str) {
    let store = Store::open(url).await.unwrap();
    let c = build(&store, 13).await;
    // The paper's hand designs, CD-B made the largest L_S of the whole set (20 g).
    let hand = [
        ("MIN", 1, 50.0, 0.0, 0.0),
        ("CD-A", 2, 250.0, 0.0, -0.5),
        ("CD-B", 3, 250.0, 20.0, 6.4),
    ];
    for (label, b, s_mm, l_s, l_r) in hand {
        let t = store
            .create_transfer(&NewTransfer {
                source: None,
                design_wing: wing_json(label, b, s_mm),
                sim_lift_mean_n: l_s * G0 / 1000.0,
                c_ms: Some(c_ms(b, s_mm)),
                rig: "emulated".into(),
            })
            .await
            .unwrap();
        store
            .record_transfer_result(
                t,
                &TransferResult {
                    lift_mean_n: l_r * G0 / 1000.0,
                    lift_sd_n: 0.1 * G0 / 1000.0,
                    artefact_path: format!("raw/{label}.npz"),
                    artefact_sha256: "cd".repeat(32),
                    emulated: true,
                },
            )
            .await
            .unwrap();
    }
    let dir = tempfile::tempdir().unwrap();
    let out = run_ok(
        flapfarm()
            .args([
                "report",
                "--campaign",
                &c.0.to_string(),
                "--db",
                url,
                "--all-hand-transfers",
                "--out",
            ])
            .arg(dir.path())
            .arg("--json"),
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let l_max_g = 20.0;
    assert!(
        (v["normalisers"]["l_max_g"].as_f64().unwrap() - l_max_g).abs() < 1e-9,
        "{}",
        v["normalisers"]
    );
    // The view's STR of every transfer.
    let q = store
        .query_read_only("SELECT transfer_id, str, l_max_n FROM transfer_gap ORDER BY transfer_id")
        .await
        .unwrap();
    let view: std::collections::HashMap<i64, (f64, f64)> = q
        .rows
        .iter()
        .map(|r| {
            (
                num(&r[0]).unwrap() as i64,
                (num(&r[1]).unwrap(), num(&r[2]).unwrap()),
            )
        })
        .collect();
    assert_eq!(view.len(), 16);
    // Table II's STR by label.
    let csv = std::fs::read_to_string(dir.path().join("table2.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let table2: std::collections::HashMap<String, f64> = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[col("label")].to_string(), f[col("str")].parse().unwrap())
        })
        .collect();
    assert_eq!(table2.len(), 16);
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    // The hand designs beside the paper's values (Table II): CD-B's L_R of 6.4 g is the
    // paper's within 2 sd, CD-A's too; the L_S here is this store's (20 g for CD-B).
    assert!(md.contains("## Hand designs against the paper"), "{md}");
    for row in [
        "| MIN | 0.00 | 0.00 | emulated rig | 0.0 | 0.0 ± 0.1 | yes |",
        "| CD-A | 0.00 | -0.50 | emulated rig | 0.0 | -0.5 ± 0.2 | yes |",
        "| CD-B | 20.00 | 6.40 | emulated rig | 3.8 | 6.4 ± 0.1 | yes |",
    ] {
        assert!(md.contains(row), "no row {row:?} in\n{md}");
    }
    let ts = v["transfers"].as_array().unwrap();
    assert_eq!(ts.len(), 16);
    for t in ts {
        let id = t["transfer_id"].as_i64().unwrap();
        let label = t["label"].as_str().unwrap();
        let report_str = t["str_gap"].as_f64().unwrap();
        let (view_str, view_l_max_n) = view[&id];
        let expect =
            (t["l_r_n"].as_f64().unwrap() - t["l_s_n"].as_f64().unwrap()) / (l_max_g * G0 / 1000.0);
        assert!(
            (report_str - expect).abs() < 1e-9,
            "{label}: report {report_str} vs {expect}"
        );
        assert!(
            (view_str - expect).abs() < 1e-9,
            "{label}: view {view_str} vs {expect}"
        );
        assert!(
            (view_l_max_n - l_max_g * G0 / 1000.0).abs() < 1e-12,
            "{label}: L_max {view_l_max_n}"
        );
        assert!(
            (table2[label] - expect).abs() < 1e-6,
            "{label}: Table II {} vs {expect}",
            table2[label]
        );
        // The Transfers table prints the same number (3 decimals).
        let row = md
            .lines()
            .find(|l| l.starts_with(&format!("| {id} | {label} |")))
            .unwrap_or_else(|| panic!("no Transfers row for {label}"));
        assert!(
            row.contains(&format!("| {expect:.3} |")),
            "{row} vs {expect:.3}"
        );
    }
    store.close().await;
}

async fn too_few_and_no_transfers(url: &str) {
    let store = Store::open(url).await.unwrap();
    // Three transfers: Table II, but no fit, and a note saying so.
    let c = build(&store, 3).await;
    let dir = tempfile::tempdir().unwrap();
    let v = report(url, c, dir.path());
    assert!(v["gap"].is_null());
    let note = v["gap_note"].as_str().unwrap();
    assert!(note.contains("3 measured transfers"), "{note}");
    assert!(dir.path().join("table2.csv").exists());
    assert!(!dir.path().join("fig4_str_vs_cms.png").exists());
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(md.contains("No Fig. 4") && md.contains("too few"), "{md}");
    // No transfers: the report is still written; the selection is marked instead.
    let c = build(&store, 0).await;
    let dir = tempfile::tempdir().unwrap();
    let v = report(url, c, dir.path());
    assert_eq!(v["transfers"], json!([]));
    assert!(
        v["gap_note"]
            .as_str()
            .unwrap()
            .contains("no measured transfers")
    );
    assert!(!dir.path().join("table2.csv").exists());
    let svg = std::fs::read_to_string(dir.path().join("fig1c_front.svg")).unwrap();
    assert!(svg.contains("selected for transfer (k = 13)"));
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(md.contains("none transferred yet"));
    store.close().await;
}

async fn bad_requests(url: &str) {
    let store = Store::open(url).await.unwrap();
    let c = build(&store, 0).await;
    let dir = tempfile::tempdir().unwrap();
    let out = flapfarm()
        .args(["report", "--campaign", "999", "--db", url, "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("campaign 999 not found"), "{err}");
    let out = flapfarm()
        .args([
            "transfer",
            "select",
            "--campaign",
            &c.0.to_string(),
            "-k",
            "0",
            "--db",
            url,
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least 1"));
    // k beyond the front: all of it, with a note.
    let out = run_ok(flapfarm().args([
        "transfer",
        "select",
        "--campaign",
        &c.0.to_string(),
        "-k",
        "40",
        "--db",
        url,
    ]));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("exceeds the front's 17 designs"), "{text}");
    assert_eq!(text.lines().filter(|l| l.starts_with("EV-")).count(), 17);
    // A hand design is simulated with the campaign's settings and listed.
    let out = run_ok(
        flapfarm()
            .args([
                "transfer",
                "select",
                "--campaign",
                &c.0.to_string(),
                "--db",
                url,
            ])
            .arg("--hand")
            .arg(repo().join("examples/wings/min.json"))
            .arg("--json"),
    );
    let sel: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(sel["hand"][0]["label"], "MIN");
    assert_eq!(sel["hand"][0]["blades"], 1);
    assert!((sel["hand"][0]["c_ms"].as_f64().unwrap() - c_ms(1, 50.0)).abs() < 1e-9);
    store.close().await;
}

both_backends!(
    full_report,
    one_str_everywhere,
    too_few_and_no_transfers,
    bad_requests
);
