//! `flapfarm query "SELECT ..." [--db URL] [--format table|csv|json] [--timeout-s S]`:
//! run one read-only SQL statement against the store and print its result. The
//! statement is stopped after `--timeout-s` (default 60 s).
//!
//! The store is opened with [`Store::open_read_only`] and the statement goes through
//! [`Store::query_read_only`], so a write is refused ("the query path is read-only: ...")
//! and changes nothing. It works while a campaign is running (SQLite WAL readers do not
//! block the writer). The views to query are documented in `docs/schema.md`.

use std::fmt::Write as _;
use std::io::Write as _;
use std::process::ExitCode;

use std::time::Duration;

use store::{Cell, QueryOptions, QueryResult, Store};

/// Output formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Aligned columns with a header line (numbers right-aligned).
    Table,
    /// CSV with a header row.
    Csv,
    /// A JSON array of objects, one per row, keys in column order.
    Json,
}

/// Arguments of `flapfarm query`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// One SQL statement: SELECT, WITH, VALUES, EXPLAIN or TABLE (it may begin with a
    /// `--` comment: it is never taken for a flag).
    #[arg(allow_hyphen_values = true)]
    pub sql: String,
    /// The store: `sqlite://path`, a plain path, or `postgres://...`.
    #[arg(long, env = "FLAPFARM_DB", default_value = store::DEFAULT_URL)]
    pub db: String,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
    /// Statement timeout, seconds, > 0: the database stops a query running longer
    /// (exit 2, naming the timeout).
    #[arg(long, default_value_t = 60.0, value_parser = positive_seconds)]
    pub timeout_s: f64,
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 1e6 => Ok(v),
        _ => Err(format!("{s:?} is not a number of seconds in (0, 1000000]")),
    }
}

/// Run `flapfarm query`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let result = rt
        .block_on(async {
            let store = Store::open_read_only(&args.db).await?;
            let opts = QueryOptions {
                max_rows: None,
                timeout: Some(Duration::from_secs_f64(args.timeout_s)),
            };
            let result = store.query_read_only_with(&args.sql, opts).await;
            store.close().await;
            result
        })?
        .0;
    let text = render(&result, args.format)?;
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

/// Render a result in `format`.
pub fn render(result: &QueryResult, format: Format) -> anyhow::Result<String> {
    Ok(match format {
        Format::Table => render_table(result),
        Format::Csv => render_csv(result)?,
        Format::Json => render_json(result),
    })
}

/// A cell as plain text: NULL is empty in CSV and `NULL` in tables.
fn cell_text(c: &Cell, null: &str) -> String {
    match c {
        Cell::Null => null.to_string(),
        Cell::Int(i) => i.to_string(),
        Cell::Real(x) => real_text(*x),
        Cell::Bool(b) => b.to_string(),
        Cell::Text(s) => s.clone(),
        Cell::Json(v) => v.to_string(),
        Cell::Blob(b) => {
            let mut s = String::from("x'");
            for byte in b {
                let _ = write!(s, "{byte:02x}");
            }
            s.push('\'');
            s
        }
    }
}

/// Reals: shortest round-trip form; non-finite values as the database names them.
fn real_text(x: f64) -> String {
    if x.is_nan() {
        "NaN".into()
    } else if x.is_infinite() {
        if x > 0.0 {
            "Infinity".into()
        } else {
            "-Infinity".into()
        }
    } else {
        format!("{x:?}")
    }
}

fn render_table(r: &QueryResult) -> String {
    let texts: Vec<Vec<String>> = r
        .rows
        .iter()
        .map(|row| row.iter().map(|c| cell_text(c, "NULL")).collect())
        .collect();
    let mut widths: Vec<usize> = r.columns.iter().map(|c| c.chars().count()).collect();
    for row in &texts {
        for (w, t) in widths.iter_mut().zip(row) {
            *w = (*w).max(t.chars().count());
        }
    }
    let numeric: Vec<bool> = (0..r.columns.len())
        .map(|i| {
            r.rows
                .iter()
                .all(|row| matches!(row.get(i), Some(Cell::Int(_) | Cell::Real(_) | Cell::Null)))
        })
        .collect();
    let pad = |s: &str, w: usize, right: bool| {
        let n = w - s.chars().count();
        if right {
            format!("{}{s}", " ".repeat(n))
        } else {
            format!("{s}{}", " ".repeat(n))
        }
    };
    let mut out = String::new();
    let header: Vec<String> = r
        .columns
        .iter()
        .zip(&widths)
        .zip(&numeric)
        .map(|((c, w), n)| pad(c, *w, *n))
        .collect();
    out.push_str(header.join("  ").trim_end());
    out.push('\n');
    let rule: Vec<String> = widths.iter().map(|w| "-".repeat(*w)).collect();
    out.push_str(&rule.join("  "));
    out.push('\n');
    for row in &texts {
        let line: Vec<String> = row
            .iter()
            .zip(&widths)
            .zip(&numeric)
            .map(|((t, w), n)| pad(t, *w, *n))
            .collect();
        out.push_str(line.join("  ").trim_end());
        out.push('\n');
    }
    let n = r.rows.len();
    let _ = writeln!(out, "({n} row{})", if n == 1 { "" } else { "s" });
    out
}

fn render_csv(r: &QueryResult) -> anyhow::Result<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(&r.columns)?;
    for row in &r.rows {
        w.write_record(row.iter().map(|c| cell_text(c, "")))?;
    }
    Ok(String::from_utf8(w.into_inner()?)?)
}

fn cell_json(c: &Cell) -> Value {
    match c {
        Cell::Null => Value::Null,
        Cell::Int(i) => Value::from(*i),
        // Non-finite reals have no JSON form: null, never a bare NaN.
        Cell::Real(x) => serde_json::Number::from_f64(*x).map_or(Value::Null, Value::Number),
        Cell::Bool(b) => Value::Bool(*b),
        Cell::Text(s) => Value::String(s.clone()),
        Cell::Json(v) => v.clone(),
        Cell::Blob(_) => Value::String(cell_text(c, "")),
    }
}

use serde_json::Value;

fn render_json(r: &QueryResult) -> String {
    // Written by hand to keep keys in column order.
    let mut out = String::from("[");
    for (i, row) in r.rows.iter().enumerate() {
        out.push_str(if i == 0 { "\n  {" } else { ",\n  {" });
        for (j, (col, cell)) in r.columns.iter().zip(row).enumerate() {
            if j > 0 {
                out.push_str(", ");
            }
            out.push_str(&Value::String(col.clone()).to_string());
            out.push_str(": ");
            out.push_str(&cell_json(cell).to_string());
        }
        out.push('}');
    }
    out.push_str(if r.rows.is_empty() { "]\n" } else { "\n]\n" });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> QueryResult {
        QueryResult {
            columns: vec!["id".into(), "name".into(), "lift_n".into(), "d_json".into()],
            rows: vec![
                vec![
                    Cell::Int(1),
                    Cell::Text("a, \"b\"".into()),
                    Cell::Real(0.25),
                    Cell::Json(serde_json::json!({"k": [1, 2]})),
                ],
                vec![Cell::Int(22), Cell::Null, Cell::Real(f64::NAN), Cell::Null],
            ],
        }
    }

    #[test]
    fn csv_has_header_and_quotes() {
        let csv = render_csv(&sample()).expect("csv renders");
        let mut rd = csv::Reader::from_reader(csv.as_bytes());
        let header: Vec<String> = rd
            .headers()
            .expect("header")
            .iter()
            .map(String::from)
            .collect();
        assert_eq!(header, ["id", "name", "lift_n", "d_json"]);
        let rows: Vec<csv::StringRecord> = rd.records().map(|r| r.expect("record")).collect();
        assert_eq!(&rows[0][1], "a, \"b\"");
        assert_eq!(&rows[1][1], "");
    }

    #[test]
    fn json_is_array_of_objects_without_nan() {
        let text = render_json(&sample());
        let v: Value = serde_json::from_str(&text).expect("valid JSON");
        let rows = v.as_array().expect("array");
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0]["d_json"]["k"][1], 2);
        assert_eq!(rows[0]["lift_n"], 0.25);
        assert!(rows[1]["lift_n"].is_null());
        // key order follows the columns
        assert!(text.find("\"id\"") < text.find("\"name\""));
        assert_eq!(render_json(&QueryResult::default()), "[]\n");
    }

    #[test]
    fn table_is_aligned() {
        let t = render_table(&sample());
        let lines: Vec<&str> = t.lines().collect();
        // header, rule, 2 rows, count
        assert_eq!(lines.len(), 5);
        assert_eq!(lines[4], "(2 rows)");
        // the id column is right-aligned to width 2
        assert!(lines[2].starts_with(" 1  "));
        assert!(lines[3].starts_with("22  "));
        // every row's second column starts at the same offset
        let col2 = lines[1].find("  -").expect("rule has two columns") + 2;
        assert_eq!(&lines[2][col2..col2 + 1], "a");
        assert_eq!(&lines[3][col2..col2 + 4], "NULL");
    }
}
