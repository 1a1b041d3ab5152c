//! `flapfarm export`: a wing campaign's evaluations, front and transfers, exported as
//! CSV, JSON lines and Parquet, read back equal — value for value, floats bit for bit —
//! to what SQL over the store returns (`flapfarm query`), on both backends; and the
//! `front.csv` that `flapfarm run` writes is the front export.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use serde_json::{Value, json};

use eval::{CampaignConfig, Evaluator};
use flapfarm_tests::binary;
use flapfarm_tests::campaigns::paper_shrunk;
use store::{CampaignId, JobKey, NewTransfer, Store, TransferResult};

/// A wing campaign small enough to run in seconds, without the transfers step.
fn wing_config() -> String {
    let text = paper_shrunk("export-wing", 8, 3).expect("examples/paper.toml");
    match text.find("[transfers]") {
        Some(i) => text[..i].to_string(),
        None => text,
    }
}

/// One value as compared: numbers by their bits.
#[derive(Debug, Clone, PartialEq)]
enum V {
    Null,
    Num(u64),
    Text(String),
    Bool(bool),
}

type Row = BTreeMap<String, V>;

fn num(x: f64) -> V {
    V::Num(x.to_bits())
}

/// A JSON value of `flapfarm query --format json` as compared.
fn of_json(v: &Value) -> V {
    match v {
        Value::Null => V::Null,
        Value::Bool(b) => V::Bool(*b),
        Value::Number(n) => num(n.as_f64().expect("a number")),
        Value::String(s) => V::Text(s.clone()),
        other => V::Text(other.to_string()),
    }
}

/// A JSON array column (embedded JSON, or its text).
fn array(v: &Value) -> Vec<f64> {
    let parsed;
    let v = match v {
        Value::String(s) => {
            parsed = serde_json::from_str::<Value>(s).expect("JSON text");
            &parsed
        }
        v => v,
    };
    v.as_array()
        .map(|a| a.iter().map(|x| x.as_f64().expect("number")).collect())
        .unwrap_or_default()
}

struct Expect {
    /// Column names in export order.
    columns: Vec<String>,
    /// Rows as SQL returns them.
    rows: Vec<Row>,
}

/// The expected table: SQL `sql`'s rows with `genotype_json` and `objectives_json`
/// spread into the named columns; every other column as it comes.
fn expected(
    db: &str,
    sql: &str,
    columns: Vec<String>,
    genes: &[String],
    objectives: &[String],
) -> Expect {
    let rows = flapfarm_tests::store::query(db, sql).expect("flapfarm query");
    let rows = rows
        .iter()
        .map(|r| {
            let mut row = Row::new();
            let obj = r.as_object().expect("a row object");
            for (k, v) in obj {
                match k.as_str() {
                    "genotype_json" => {
                        let g = array(v);
                        assert_eq!(g.len(), genes.len());
                        for (n, x) in genes.iter().zip(g) {
                            row.insert(n.clone(), num(x));
                        }
                    }
                    "objectives_json" => {
                        let o = array(v);
                        for (i, n) in objectives.iter().enumerate() {
                            row.insert(n.clone(), o.get(i).map_or(V::Null, |x| num(*x)));
                        }
                    }
                    // SQLite has no booleans: the export says what `emulated` is.
                    "emulated" => {
                        let b = match v {
                            Value::Number(n) => V::Bool(n.as_i64() == Some(1)),
                            other => of_json(other),
                        };
                        row.insert(k.clone(), b);
                    }
                    _ => {
                        row.insert(k.clone(), of_json(v));
                    }
                }
            }
            row
        })
        .collect();
    Expect { columns, rows }
}

fn read_csv(path: &Path, expect: &Expect) -> (Vec<String>, Vec<Row>) {
    let mut r = csv::Reader::from_path(path).expect("CSV");
    let header: Vec<String> = r
        .headers()
        .expect("header")
        .iter()
        .map(String::from)
        .collect();
    let mut rows = Vec::new();
    for (i, rec) in r.records().enumerate() {
        let rec = rec.expect("record");
        let mut row = Row::new();
        for (name, text) in header.iter().zip(rec.iter()) {
            // Typed by what SQL says the value is (CSV has no types).
            let want = expect.rows.get(i).and_then(|r| r.get(name));
            let v = match (text, want) {
                ("", _) => V::Null,
                (t, Some(V::Num(_))) => num(t.parse().unwrap_or_else(|_| panic!("{name}: {t:?}"))),
                (t, Some(V::Bool(_))) => V::Bool(t == "true"),
                (t, _) => V::Text(t.to_string()),
            };
            row.insert(name.clone(), v);
        }
        rows.push(row);
    }
    (header, rows)
}

fn read_jsonl(path: &Path) -> (Vec<String>, Vec<Row>) {
    let text = std::fs::read_to_string(path).expect("JSONL");
    let mut header = Vec::new();
    let rows = text
        .lines()
        .map(|l| {
            // Keys in column order: read them off the text, not a map.
            let v: serde_json::Map<String, Value> = serde_json::from_str(l).expect("a JSON line");
            if header.is_empty() {
                header = column_order(l);
            }
            v.iter().map(|(k, v)| (k.clone(), of_json(v))).collect()
        })
        .collect();
    (header, rows)
}

/// The keys of a flat JSON object, in the order written.
fn column_order(line: &str) -> Vec<String> {
    let mut keys = Vec::new();
    let mut de = serde_json::Deserializer::from_str(line);
    struct Keys<'a>(&'a mut Vec<String>);
    impl<'de> serde::de::Visitor<'de> for Keys<'_> {
        type Value = ();
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("an object")
        }
        fn visit_map<A: serde::de::MapAccess<'de>>(self, mut m: A) -> Result<(), A::Error> {
            while let Some(k) = m.next_key::<String>()? {
                self.0.push(k);
                m.next_value::<serde::de::IgnoredAny>()?;
            }
            Ok(())
        }
    }
    serde::Deserializer::deserialize_map(&mut de, Keys(&mut keys)).expect("an object");
    keys
}

fn read_parquet(path: &Path) -> (Vec<String>, Vec<Row>) {
    use arrow_array::{Array, BooleanArray, Float64Array, Int64Array, StringArray};
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    let file = std::fs::File::open(path).expect("Parquet file");
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .expect("Parquet")
        .build()
        .expect("reader");
    let mut header = Vec::new();
    let mut rows = Vec::new();
    for batch in reader {
        let batch = batch.expect("batch");
        let schema = batch.schema();
        header = schema.fields().iter().map(|f| f.name().clone()).collect();
        for r in 0..batch.num_rows() {
            let mut row = Row::new();
            for (c, name) in header.iter().enumerate() {
                let col = batch.column(c);
                let v = if col.is_null(r) {
                    V::Null
                } else if let Some(a) = col.as_any().downcast_ref::<Float64Array>() {
                    num(a.value(r))
                } else if let Some(a) = col.as_any().downcast_ref::<Int64Array>() {
                    num(a.value(r) as f64)
                } else if let Some(a) = col.as_any().downcast_ref::<StringArray>() {
                    V::Text(a.value(r).to_string())
                } else if let Some(a) = col.as_any().downcast_ref::<BooleanArray>() {
                    V::Bool(a.value(r))
                } else {
                    panic!("unexpected column type of {name}: {:?}", col.data_type())
                };
                row.insert(name.clone(), v);
            }
            rows.push(row);
        }
    }
    (header, rows)
}

fn export(db: &str, id: CampaignId, what: &str, format: &str, out: &Path) {
    let o = Command::new(binary("flapfarm"))
        .args([
            "export",
            "--campaign",
            &id.0.to_string(),
            "--what",
            what,
            "--format",
            format,
        ])
        .arg("--out")
        .arg(out)
        .args(["--db", db])
        .output()
        .expect("run flapfarm export");
    assert!(
        o.status.success(),
        "flapfarm export --what {what} --format {format}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Two transfers of front members, the first measured on the (emulated) rig.
async fn add_transfers(url: &str, id: CampaignId) {
    let store = Store::open(url).await.expect("store");
    let front = store.front(id, 2).await.expect("front");
    assert!(!front.is_empty());
    for (i, m) in front.iter().take(2).enumerate() {
        let t = store
            .create_transfer(&NewTransfer {
                source: Some(JobKey {
                    campaign: id,
                    generation: m.generation,
                    index: m.index,
                }),
                design_wing: json!({"export": i}),
                sim_lift_mean_n: 0.01 * (i as f64 + 1.0),
                c_ms: Some(0.3),
                rig: "rig-e".into(),
            })
            .await
            .expect("transfer");
        if i == 0 {
            store
                .record_transfer_result(
                    t,
                    &TransferResult {
                        lift_mean_n: 0.009,
                        lift_sd_n: 0.001,
                        artefact_path: "raw/0.csv".into(),
                        artefact_sha256: "cd".repeat(32),
                        emulated: true,
                    },
                )
                .await
                .expect("result");
        }
    }
    store.close().await;
}

async fn exports_read_back_equal_sql(url: &str) {
    let dir = tempfile::tempdir().expect("temp dir");
    let config = wing_config();
    let config_path = dir.path().join("wing.toml");
    std::fs::write(&config_path, &config).expect("config");
    let run = Command::new(binary("flapfarm"))
        .arg("run")
        .arg(&config_path)
        .args(["--in-process", "--workers", "2", "--json", "--db", url])
        .arg("--out")
        .arg(dir.path().join("out"))
        .output()
        .expect("flapfarm run");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let summary: Value = serde_json::from_slice(&run.stdout).expect("run --json");
    let id = CampaignId(summary["campaign_id"].as_i64().expect("campaign id"));
    add_transfers(url, id).await;

    let evaluator =
        Evaluator::new(&CampaignConfig::from_toml(&config).expect("config")).expect("evaluator");
    let genes = evaluator.gene_names();
    let objectives = evaluator.objective_names();
    assert_eq!(objectives, ["mean_lift_n", "mean_power_w"]);
    assert!(
        genes.len() > 10 && !genes.iter().any(|g| g == "x0"),
        "{genes:?}"
    );
    let figures: Vec<String> = [
        "lift_mean_n",
        "lift_cycle_sd_n",
        "power_mean_w",
        "peak_torque_nm",
        "peak_twist_rad",
    ]
    .map(String::from)
    .to_vec();
    let design = |key: &[&str], tail: &[&str]| -> Vec<String> {
        let mut c: Vec<String> = key.iter().map(|s| s.to_string()).collect();
        c.extend(genes.iter().cloned());
        c.extend(objectives.iter().cloned());
        c.extend(figures.iter().cloned());
        c.extend(["blades", "span_m", "c_ms"].map(String::from));
        c.extend(tail.iter().map(|s| s.to_string()));
        c
    };
    let figure_sql =
        "e.lift_mean_n, e.lift_cycle_sd_n, e.power_mean_w, e.peak_torque_nm, e.peak_twist_rad";
    let c = id.0;
    let cases = [
        (
            "evaluations",
            expected(
                url,
                &format!(
                    "SELECT e.campaign_id, e.generation, e.idx AS \"index\", i.genotype_json, \
                     e.objectives_json, {figure_sql}, i.blades, i.span_m, i.c_ms, e.sim_version, \
                     e.status, e.error, e.worker_id, e.attempt, e.wall_time_ms \
                     FROM evaluations e JOIN individuals i USING (campaign_id, generation, idx) \
                     WHERE e.campaign_id = {c} ORDER BY e.generation, e.idx"
                ),
                design(
                    &["campaign_id", "generation", "index"],
                    &[
                        "sim_version",
                        "status",
                        "error",
                        "worker_id",
                        "attempt",
                        "wall_time_ms",
                    ],
                ),
                &genes,
                &objectives,
            ),
        ),
        (
            "front",
            expected(
                url,
                &format!(
                    "SELECT f.campaign_id, f.generation AS front_generation, \
                     f.member_generation AS generation, f.member_idx AS \"index\", \
                     i.genotype_json, e.objectives_json, {figure_sql}, i.blades, i.span_m, \
                     i.c_ms, e.sim_version FROM latest_front f \
                     JOIN individuals i ON i.campaign_id = f.campaign_id \
                     AND i.generation = f.member_generation AND i.idx = f.member_idx \
                     JOIN evaluations e ON e.campaign_id = f.campaign_id \
                     AND e.generation = f.member_generation AND e.idx = f.member_idx \
                     WHERE f.campaign_id = {c} ORDER BY f.member_generation, f.member_idx"
                ),
                design(
                    &["campaign_id", "front_generation", "generation", "index"],
                    &["sim_version"],
                ),
                &genes,
                &objectives,
            ),
        ),
        (
            "transfers",
            expected(
                url,
                &format!(
                    "SELECT g.transfer_id, t.label, g.campaign_id, g.generation, g.idx AS \"index\", \
                     i.genotype_json, e.objectives_json, {figure_sql}, i.blades, i.span_m, \
                     i.c_ms, e.sim_version, g.rig, g.status, g.emulated, g.l_s_n, g.l_r_n, \
                     g.l_r_sd_n, g.l_max_n, g.str, t.measured_at \
                     FROM transfer_gap g JOIN transfers t ON t.transfer_id = g.transfer_id \
                     JOIN individuals i ON i.campaign_id = g.campaign_id \
                     AND i.generation = g.generation AND i.idx = g.idx \
                     JOIN evaluations e ON e.campaign_id = g.campaign_id \
                     AND e.generation = g.generation AND e.idx = g.idx \
                     WHERE g.campaign_id = {c} ORDER BY g.transfer_id"
                ),
                design(
                    &["transfer_id", "label", "campaign_id", "generation", "index"],
                    &[
                        "sim_version",
                        "rig",
                        "status",
                        "emulated",
                        "l_s_n",
                        "l_r_n",
                        "l_r_sd_n",
                        "l_max_n",
                        "str",
                        "measured_at",
                    ],
                ),
                &genes,
                &objectives,
            ),
        ),
    ];
    for (what, expect) in &cases {
        assert!(!expect.rows.is_empty(), "{what}: SQL returned no rows");
        for format in ["csv", "jsonl", "parquet"] {
            let out = dir.path().join(format!("{what}.{format}"));
            export(url, id, what, format, &out);
            let (header, rows) = match format {
                "csv" => read_csv(&out, expect),
                "jsonl" => read_jsonl(&out),
                _ => read_parquet(&out),
            };
            assert_eq!(header, expect.columns, "{what} as {format}: columns");
            assert_eq!(rows.len(), expect.rows.len(), "{what} as {format}: rows");
            for (i, (got, want)) in rows.iter().zip(&expect.rows).enumerate() {
                for col in &expect.columns {
                    // `measured_at` differs in form between the view and the export on
                    // PostgreSQL (timestamptz vs ISO text): only its presence is compared.
                    if col == "measured_at" {
                        assert_eq!(
                            got[col] == V::Null,
                            want[col] == V::Null,
                            "{what} {format} row {i}"
                        );
                        continue;
                    }
                    assert_eq!(
                        got.get(col),
                        want.get(col),
                        "{what} as {format}, row {i}, column {col}"
                    );
                }
            }
        }
    }

    // `flapfarm run`'s front.csv is the front export.
    let run_csv =
        std::fs::read_to_string(dir.path().join("out").join("front.csv")).expect("front.csv");
    let export_csv = std::fs::read_to_string(dir.path().join("front.csv")).expect("front export");
    assert_eq!(
        run_csv, export_csv,
        "front.csv vs flapfarm export --what front"
    );

    // Bad input: one sentence, non-zero.
    let o = Command::new(binary("flapfarm"))
        .args([
            "export",
            "--campaign",
            "999",
            "--what",
            "front",
            "--db",
            url,
        ])
        .output()
        .expect("run flapfarm export");
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("campaign 999 not found"), "{err}");
    let o = Command::new(binary("flapfarm"))
        .args([
            "export",
            "--campaign",
            &c.to_string(),
            "--what",
            "front",
            "--format",
            "parquet",
            "--db",
            url,
        ])
        .output()
        .expect("run flapfarm export");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("needs --out"));
}

flapfarm_tests::both_backends!(exports_read_back_equal_sql);
