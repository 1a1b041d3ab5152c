//! `flapfarm export --campaign N --what evaluations|front|transfers --format
//! csv|jsonl|parquet [--out FILE] [--db URL]`: a campaign's rows as a flat table for
//! pandas, R or a spreadsheet, one column per gene and per figure.
//!
//! The columns, in order (those that do not apply to the problem are left out):
//!
//! * the key: `campaign_id`, `generation`, `index` (a front adds `front_generation`,
//!   the generation whose front it is; transfers start with `transfer_id`, `label`);
//! * one column per gene, named as the problem names them
//!   ([`eval::Evaluator::gene_names`]: a wing's genotype names, an external problem's
//!   declared genes, `x0`, `x1`, ... for a test problem);
//! * one column per objective, by its name (`mean_lift_n`, `f1`, ...), then the wing
//!   figures that are not objectives already (`lift_mean_n`, `lift_cycle_sd_n`,
//!   `power_mean_w`, `peak_torque_nm`, `peak_twist_rad`);
//! * for wings `blades` (B), `span_m` (S) and `c_ms` (C_MS);
//! * `sim_version`, and per kind: an evaluation's `status`, `error`, `worker_id`,
//!   `attempt`, `wall_time_ms`; a transfer's `rig`, `status`, `emulated`, `l_s_n`,
//!   `l_r_n`, `l_r_sd_n`, `l_max_n`, `str`, `measured_at` (as the `transfer_gap` view).
//!
//! The rows come from the store through its read-only SQL path
//! ([`store::Store::query_read_only_with`]), with the genotype and objective JSON
//! spread into columns; nothing else is computed. `flapfarm run` writes its
//! `front.csv` with [`front_table`] too, so both have the same columns.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context as _, bail};
use serde_json::Value as Json;

use eval::{CampaignConfig, Evaluator};
use store::{CampaignId, Cell, QueryOptions, Store};

/// What to export.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum What {
    /// Every evaluation of the campaign, one row per design evaluated.
    Evaluations,
    /// The campaign's latest front.
    Front,
    /// The campaign's transfers to the rig.
    Transfers,
}

/// The file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Comma-separated values with a header row.
    Csv,
    /// One JSON object per line.
    Jsonl,
    /// Apache Parquet (uncompressed), typed columns.
    Parquet,
}

/// Arguments of `flapfarm export`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The campaign's id (`campaigns.campaign_id`).
    #[arg(long)]
    pub campaign: i64,
    /// What to export.
    #[arg(long, value_enum)]
    pub what: What,
    /// The file format.
    #[arg(long, value_enum, default_value = "csv")]
    pub format: Format,
    /// Write here instead of stdout (Parquet needs a file).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// The store: `sqlite://path`, a plain path, or `postgres://...`.
    #[arg(long, env = "FLAPFARM_DB", default_value = store::DEFAULT_URL)]
    pub db: String,
}

/// Run `flapfarm export`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if args.format == Format::Parquet && args.out.is_none() {
        bail!("--format parquet needs --out FILE (Parquet is not written to a terminal)");
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let table = rt.block_on(async {
        let store = Store::open_read_only(&args.db).await?;
        let table = read(&store, CampaignId(args.campaign), args.what).await;
        store.close().await;
        table
    })?;
    match &args.out {
        Some(path) => {
            let file = std::fs::File::create(path)
                .with_context(|| format!("cannot create {}", path.display()))?;
            table
                .write(file, args.format)
                .with_context(|| format!("cannot write {}", path.display()))?;
            eprintln!("{} rows written to {}", table.rows.len(), path.display());
        }
        None => table.write(std::io::BufWriter::new(std::io::stdout()), args.format)?,
    }
    Ok(ExitCode::SUCCESS)
}

/// The table `what` of campaign `id`.
pub async fn read(store: &Store, id: CampaignId, what: What) -> anyhow::Result<Table> {
    match what {
        What::Evaluations => evaluations_table(store, id).await,
        What::Front => front_table(store, id).await,
        What::Transfers => transfers_table(store, id).await,
    }
}

/// A column's type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// 64-bit integer.
    Int,
    /// 64-bit float.
    Real,
    /// UTF-8 text.
    Text,
    /// Boolean.
    Bool,
}

/// One value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// Missing.
    Null,
    /// An integer.
    Int(i64),
    /// A float.
    Real(f64),
    /// Text.
    Text(String),
    /// A boolean.
    Bool(bool),
}

/// A typed table: named columns, rows of values in column order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    /// Column names and types.
    pub columns: Vec<(String, Kind)>,
    /// Rows.
    pub rows: Vec<Vec<Value>>,
}

impl Table {
    /// Write the table in `format`.
    pub fn write<W: Write + Send>(&self, out: W, format: Format) -> anyhow::Result<()> {
        match format {
            Format::Csv => self.write_csv(out),
            Format::Jsonl => self.write_jsonl(out),
            Format::Parquet => self.write_parquet(out),
        }
    }

    /// CSV with a header row; floats in their shortest exact form, NULL as empty.
    pub fn write_csv<W: Write>(&self, out: W) -> anyhow::Result<()> {
        let mut w = csv::Writer::from_writer(out);
        w.write_record(self.columns.iter().map(|(n, _)| n))?;
        for row in &self.rows {
            w.write_record(row.iter().map(text_of))?;
        }
        w.flush()?;
        Ok(())
    }

    /// One JSON object per row, keys in column order; NULL and non-finite floats as null.
    pub fn write_jsonl<W: Write>(&self, mut out: W) -> anyhow::Result<()> {
        let keys: Vec<String> = self
            .columns
            .iter()
            .map(|(n, _)| serde_json::to_string(n))
            .collect::<Result<_, _>>()?;
        for row in &self.rows {
            let mut line = String::from("{");
            for (i, (k, v)) in keys.iter().zip(row).enumerate() {
                if i > 0 {
                    line.push(',');
                }
                line.push_str(k);
                line.push(':');
                line.push_str(&serde_json::to_string(&json_of(v))?);
            }
            line.push_str("}\n");
            out.write_all(line.as_bytes())?;
        }
        out.flush()?;
        Ok(())
    }

    /// One row group of typed columns, uncompressed.
    pub fn write_parquet<W: Write + Send>(&self, out: W) -> anyhow::Result<()> {
        use arrow_array::{ArrayRef, BooleanArray, Float64Array, Int64Array, StringArray};
        use arrow_schema::{DataType, Field, Schema};
        let fields: Vec<Field> = self
            .columns
            .iter()
            .map(|(n, k)| {
                let t = match k {
                    Kind::Int => DataType::Int64,
                    Kind::Real => DataType::Float64,
                    Kind::Text => DataType::Utf8,
                    Kind::Bool => DataType::Boolean,
                };
                Field::new(n, t, true)
            })
            .collect();
        let schema = Arc::new(Schema::new(fields));
        let arrays: Vec<ArrayRef> = self
            .columns
            .iter()
            .enumerate()
            .map(|(c, (_, k))| {
                let cells = self.rows.iter().map(move |r| &r[c]);
                let a: ArrayRef = match k {
                    Kind::Int => Arc::new(
                        cells
                            .map(|v| match v {
                                Value::Int(i) => Some(*i),
                                _ => None,
                            })
                            .collect::<Int64Array>(),
                    ),
                    Kind::Real => Arc::new(
                        cells
                            .map(|v| match v {
                                Value::Real(x) => Some(*x),
                                _ => None,
                            })
                            .collect::<Float64Array>(),
                    ),
                    Kind::Text => Arc::new(
                        cells
                            .map(|v| match v {
                                Value::Text(t) => Some(t.as_str()),
                                _ => None,
                            })
                            .collect::<StringArray>(),
                    ),
                    Kind::Bool => Arc::new(
                        cells
                            .map(|v| match v {
                                Value::Bool(b) => Some(*b),
                                _ => None,
                            })
                            .collect::<BooleanArray>(),
                    ),
                };
                a
            })
            .collect();
        let batch = arrow_array::RecordBatch::try_new(schema.clone(), arrays)?;
        let mut w = parquet::arrow::ArrowWriter::try_new(out, schema, None)?;
        w.write(&batch)?;
        w.close()?;
        Ok(())
    }
}

fn text_of(v: &Value) -> String {
    match v {
        Value::Null => String::new(),
        Value::Int(i) => i.to_string(),
        Value::Real(x) => x.to_string(),
        Value::Text(t) => t.clone(),
        Value::Bool(b) => b.to_string(),
    }
}

fn json_of(v: &Value) -> Json {
    match v {
        Value::Null => Json::Null,
        Value::Int(i) => Json::from(*i),
        Value::Real(x) => serde_json::Number::from_f64(*x).map_or(Json::Null, Json::Number),
        Value::Text(t) => Json::from(t.as_str()),
        Value::Bool(b) => Json::from(*b),
    }
}

/// What a campaign's config says about its columns.
pub struct Layout {
    /// Gene names in genotype order.
    pub genes: Vec<String>,
    /// Objective names in order.
    pub objectives: Vec<String>,
    /// The wing figures that are not objectives (wing campaigns; empty otherwise).
    pub figures: Vec<&'static str>,
    /// Whether designs have B, S and C_MS (wing campaigns).
    pub wing: bool,
}

/// The figures every wing evaluation stores (`evaluations` columns).
const WING_FIGURES: [&str; 5] = [
    "lift_mean_n",
    "lift_cycle_sd_n",
    "power_mean_w",
    "peak_torque_nm",
    "peak_twist_rad",
];

impl Layout {
    /// The layout of a campaign config.
    pub fn of(config_toml: &str) -> anyhow::Result<Layout> {
        let config = CampaignConfig::from_toml(config_toml)
            .context("the campaign's stored config cannot be read by this flapfarm")?;
        let evaluator = Evaluator::new(&config)?;
        let objectives = evaluator.objective_names();
        let wing = matches!(evaluator, Evaluator::Wing { .. });
        let figures = if wing {
            WING_FIGURES
                .into_iter()
                .filter(|f| !objectives.iter().any(|o| o == f))
                .collect()
        } else {
            Vec::new()
        };
        Ok(Layout {
            genes: evaluator.gene_names(),
            objectives,
            figures,
            wing,
        })
    }

    /// The design columns: genes, objectives, figures, B, S, C_MS.
    fn columns(&self) -> Vec<(String, Kind)> {
        let mut c: Vec<(String, Kind)> = Vec::new();
        c.extend(self.genes.iter().map(|g| (g.clone(), Kind::Real)));
        c.extend(self.objectives.iter().map(|o| (o.clone(), Kind::Real)));
        c.extend(self.figures.iter().map(|f| (f.to_string(), Kind::Real)));
        if self.wing {
            c.push(("blades".into(), Kind::Int));
            c.push(("span_m".into(), Kind::Real));
            c.push(("c_ms".into(), Kind::Real));
        }
        c
    }

    /// The design values of one SQL row (`row[name]` looks a column up by name).
    fn values(&self, row: &Row<'_>) -> anyhow::Result<Vec<Value>> {
        let genes = numbers(row.get("genotype_json")?, "genotype_json")?;
        if genes.len() != self.genes.len() {
            bail!(
                "a stored genotype has {} genes, the campaign's problem {}",
                genes.len(),
                self.genes.len()
            );
        }
        let mut v: Vec<Value> = genes.into_iter().map(real).collect();
        let objectives = match row.get("objectives_json")? {
            Cell::Null => vec![None; self.objectives.len()],
            c => numbers(c, "objectives_json")?
                .into_iter()
                .map(Some)
                .collect(),
        };
        for i in 0..self.objectives.len() {
            v.push(
                objectives
                    .get(i)
                    .copied()
                    .flatten()
                    .map_or(Value::Null, real),
            );
        }
        for f in &self.figures {
            v.push(coerce(row.get(f)?, Kind::Real));
        }
        if self.wing {
            v.push(coerce(row.get("blades")?, Kind::Int));
            v.push(coerce(row.get("span_m")?, Kind::Real));
            v.push(coerce(row.get("c_ms")?, Kind::Real));
        }
        Ok(v)
    }
}

fn real(x: f64) -> Value {
    Value::Real(x)
}

/// One SQL row with its column names.
struct Row<'a> {
    columns: &'a [String],
    cells: &'a [Cell],
}

impl Row<'_> {
    fn get(&self, name: &str) -> anyhow::Result<&Cell> {
        self.columns
            .iter()
            .position(|c| c == name)
            .and_then(|i| self.cells.get(i))
            .with_context(|| format!("the export query has no column {name}"))
    }
}

/// A JSON array of numbers (text on SQLite, JSON on PostgreSQL).
fn numbers(cell: &Cell, what: &str) -> anyhow::Result<Vec<f64>> {
    let parsed;
    let json = match cell {
        Cell::Json(j) => j,
        Cell::Text(t) => {
            parsed = serde_json::from_str::<Json>(t)
                .with_context(|| format!("a stored {what} is not JSON"))?;
            &parsed
        }
        other => bail!("a stored {what} is {other:?}, not a JSON array"),
    };
    json.as_array()
        .and_then(|a| a.iter().map(Json::as_f64).collect::<Option<Vec<f64>>>())
        .with_context(|| format!("a stored {what} is not an array of numbers"))
}

/// A cell as a value of `kind` (SQLite has no booleans, PostgreSQL's come as such).
fn coerce(cell: &Cell, kind: Kind) -> Value {
    match (cell, kind) {
        (Cell::Null, _) => Value::Null,
        (Cell::Int(i), Kind::Int) => Value::Int(*i),
        (Cell::Int(i), Kind::Real) => Value::Real(*i as f64),
        (Cell::Real(x), Kind::Real) => Value::Real(*x),
        (Cell::Int(i), Kind::Bool) => Value::Bool(*i != 0),
        (Cell::Bool(b), Kind::Bool) => Value::Bool(*b),
        (Cell::Bool(b), Kind::Int) => Value::Int(i64::from(*b)),
        (Cell::Text(t), Kind::Text) => Value::Text(t.clone()),
        (Cell::Json(j), Kind::Text) => Value::Text(j.to_string()),
        (Cell::Int(i), Kind::Text) => Value::Text(i.to_string()),
        (Cell::Real(x), Kind::Text) => Value::Text(x.to_string()),
        (Cell::Real(x), Kind::Int) if x.fract() == 0.0 => Value::Int(*x as i64),
        _ => Value::Null,
    }
}

/// Run one export query over the whole table (no row limit, no timeout: the caller
/// owns the store).
async fn rows(store: &Store, sql: &str) -> anyhow::Result<store::QueryResult> {
    let opts = QueryOptions {
        max_rows: None,
        timeout: None,
    };
    Ok(store.query_read_only_with(sql, opts).await?.0)
}

/// A table of `key` columns (name, kind, SQL column), the design columns, then `tail`
/// columns, one row per row of `sql`.
async fn design_table(
    store: &Store,
    layout: &Layout,
    sql: &str,
    key: &[(&str, Kind, &str)],
    tail: &[(&str, Kind, &str)],
) -> anyhow::Result<Table> {
    let result = rows(store, sql).await?;
    let mut columns: Vec<(String, Kind)> =
        key.iter().map(|(n, k, _)| (n.to_string(), *k)).collect();
    columns.extend(layout.columns());
    columns.extend(tail.iter().map(|(n, k, _)| (n.to_string(), *k)));
    let mut out = Vec::with_capacity(result.rows.len());
    for cells in &result.rows {
        let row = Row {
            columns: &result.columns,
            cells,
        };
        let mut v = Vec::with_capacity(columns.len());
        for (_, k, col) in key {
            v.push(coerce(row.get(col)?, *k));
        }
        v.extend(layout.values(&row)?);
        for (_, k, col) in tail {
            v.push(coerce(row.get(col)?, *k));
        }
        out.push(v);
    }
    Ok(Table { columns, rows: out })
}

async fn layout_of(store: &Store, id: CampaignId) -> anyhow::Result<Layout> {
    let row = store.get_campaign(id).await?;
    Layout::of(&row.config_toml)
}

const FIGURE_SQL: &str = "e.lift_mean_n, e.lift_cycle_sd_n, e.power_mean_w, e.peak_torque_nm, \
                          e.peak_twist_rad";

/// Every evaluation of campaign `id`, by generation and index.
pub async fn evaluations_table(store: &Store, id: CampaignId) -> anyhow::Result<Table> {
    let layout = layout_of(store, id).await?;
    let sql = format!(
        "SELECT e.campaign_id, e.generation, e.idx, i.genotype_json, e.objectives_json, \
         {FIGURE_SQL}, i.blades, i.span_m, i.c_ms, e.sim_version, e.status, e.error, \
         e.worker_id, e.attempt, e.wall_time_ms \
         FROM evaluations e JOIN individuals i ON i.campaign_id = e.campaign_id \
         AND i.generation = e.generation AND i.idx = e.idx \
         WHERE e.campaign_id = {} ORDER BY e.generation, e.idx",
        id.0
    );
    design_table(
        store,
        &layout,
        &sql,
        &[
            ("campaign_id", Kind::Int, "campaign_id"),
            ("generation", Kind::Int, "generation"),
            ("index", Kind::Int, "idx"),
        ],
        &[
            ("sim_version", Kind::Text, "sim_version"),
            ("status", Kind::Text, "status"),
            ("error", Kind::Text, "error"),
            ("worker_id", Kind::Int, "worker_id"),
            ("attempt", Kind::Int, "attempt"),
            ("wall_time_ms", Kind::Real, "wall_time_ms"),
        ],
    )
    .await
}

/// The latest completed generation's front of campaign `id`, by member key (what
/// `latest_front` holds, with the genes).
pub async fn front_table(store: &Store, id: CampaignId) -> anyhow::Result<Table> {
    let layout = layout_of(store, id).await?;
    let sql = format!(
        "SELECT f.campaign_id, f.generation AS front_generation, f.member_generation, \
         f.member_idx, i.genotype_json, e.objectives_json, {FIGURE_SQL}, i.blades, i.span_m, \
         i.c_ms, e.sim_version \
         FROM fronts f JOIN individuals i ON i.campaign_id = f.campaign_id \
         AND i.generation = f.member_generation AND i.idx = f.member_idx \
         LEFT JOIN evaluations e ON e.campaign_id = f.campaign_id \
         AND e.generation = f.member_generation AND e.idx = f.member_idx \
         WHERE f.campaign_id = {id} AND f.generation = (SELECT MAX(g.generation) \
         FROM generations g WHERE g.campaign_id = {id} AND g.completed_at IS NOT NULL) \
         ORDER BY f.member_generation, f.member_idx",
        id = id.0
    );
    design_table(
        store,
        &layout,
        &sql,
        &[
            ("campaign_id", Kind::Int, "campaign_id"),
            ("front_generation", Kind::Int, "front_generation"),
            ("generation", Kind::Int, "member_generation"),
            ("index", Kind::Int, "member_idx"),
        ],
        &[("sim_version", Kind::Text, "sim_version")],
    )
    .await
}

/// The transfers of campaign `id`'s designs, by transfer id, with the `transfer_gap`
/// view's figures.
pub async fn transfers_table(store: &Store, id: CampaignId) -> anyhow::Result<Table> {
    let layout = layout_of(store, id).await?;
    let measured_at = store.backend().ts_sql("t.measured_at");
    let sql = format!(
        "SELECT t.transfer_id, t.label, t.campaign_id, t.generation, t.idx, i.genotype_json, \
         e.objectives_json, {FIGURE_SQL}, i.blades, i.span_m, i.c_ms, e.sim_version, t.rig, \
         t.status, t.emulated, g.l_s_n, g.l_r_n, g.l_r_sd_n, g.l_max_n, g.str, \
         {measured_at} AS measured_at \
         FROM transfers t JOIN transfer_gap g ON g.transfer_id = t.transfer_id \
         JOIN individuals i ON i.campaign_id = t.campaign_id AND i.generation = t.generation \
         AND i.idx = t.idx \
         LEFT JOIN evaluations e ON e.campaign_id = t.campaign_id \
         AND e.generation = t.generation AND e.idx = t.idx \
         WHERE t.campaign_id = {} ORDER BY t.transfer_id",
        id.0
    );
    design_table(
        store,
        &layout,
        &sql,
        &[
            ("transfer_id", Kind::Int, "transfer_id"),
            ("label", Kind::Text, "label"),
            ("campaign_id", Kind::Int, "campaign_id"),
            ("generation", Kind::Int, "generation"),
            ("index", Kind::Int, "idx"),
        ],
        &[
            ("sim_version", Kind::Text, "sim_version"),
            ("rig", Kind::Text, "rig"),
            ("status", Kind::Text, "status"),
            ("emulated", Kind::Bool, "emulated"),
            ("l_s_n", Kind::Real, "l_s_n"),
            ("l_r_n", Kind::Real, "l_r_n"),
            ("l_r_sd_n", Kind::Real, "l_r_sd_n"),
            ("l_max_n", Kind::Real, "l_max_n"),
            ("str", Kind::Real, "str"),
            ("measured_at", Kind::Text, "measured_at"),
        ],
    )
    .await
}
