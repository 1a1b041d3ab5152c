//! `flapfarm optimize`: run NSGA-II on a built-in test problem in-process and print the
//! final non-dominated set, its hypervolume (reference point 1.1 in every objective) and
//! the evaluation count. A quick check of the engine with no wing and no farm involved.

use std::io::Write;
use std::process::ExitCode;

use serde::Serialize;

use nsga::{self, Config, RunOptions, TestProblem};

/// Arguments of `flapfarm optimize`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Test problem: zdt1, zdt2, zdt3, zdt4, zdt6 or dtlz2.
    #[arg(long)]
    pub problem: String,
    /// Population size (at least 4).
    #[arg(long, default_value_t = 100)]
    pub pop: usize,
    /// Generations, the initial population counted (at least 1).
    #[arg(long, default_value_t = 250)]
    pub generations: u64,
    /// Seed; the run is a pure function of the settings and the seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print one JSON document instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also report hypervolume and IGD after every generation (in `--json`, `history`).
    #[arg(long)]
    pub history: bool,
}

#[derive(Serialize)]
struct Point<'a> {
    objectives: &'a [f64],
    variables: &'a [f64],
}

#[derive(Serialize)]
struct Report<'a> {
    problem: &'a str,
    population: usize,
    generations: u64,
    seed: u64,
    evaluations: u64,
    reference_point: f64,
    hypervolume: f64,
    igd: Option<f64>,
    front: Vec<Point<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    history: Option<&'a [nsga::GenerationStats]>,
}

/// Run `flapfarm optimize`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let problem: TestProblem = args.problem.parse()?;
    let config = Config {
        population_size: args.pop,
        generations: args.generations,
        ..Config::default()
    };
    config.validate().map_err(|e| match e {
        nsga::Error::Invalid { field, reason } => {
            let flag = match field.as_str() {
                "population_size" => "--pop",
                "generations" => "--generations",
                other => {
                    return nsga::Error::Invalid {
                        field: other.to_owned(),
                        reason,
                    };
                }
            };
            nsga::Error::Invalid {
                field: flag.to_owned(),
                reason,
            }
        }
        other => other,
    })?;
    let options = RunOptions {
        reference_point: None,
        per_generation: args.history,
    };
    let result = nsga::run_with(&problem, config, args.seed, &options)?;
    match print(&args, problem, &result) {
        Ok(()) => Ok(ExitCode::SUCCESS),
        // A closed pipe (`| head`) is the reader's choice, not an error.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(ExitCode::SUCCESS),
        Err(e) => Err(e.into()),
    }
}

fn print(args: &Args, problem: TestProblem, result: &nsga::RunResult) -> std::io::Result<()> {
    let hv = result.hypervolume.unwrap_or(0.0);
    let mut front: Vec<Point> = result
        .front
        .iter()
        .filter_map(|i| {
            i.objectives.as_deref().map(|o| Point {
                objectives: o,
                variables: &i.genes,
            })
        })
        .collect();
    front.sort_by(|a, b| a.objectives[0].total_cmp(&b.objectives[0]));
    let mut out = std::io::stdout().lock();
    if args.json {
        let report = Report {
            problem: problem.name(),
            population: args.pop,
            generations: args.generations,
            seed: args.seed,
            evaluations: result.evaluations,
            reference_point: 1.1,
            hypervolume: hv,
            igd: result.igd,
            front,
            history: args.history.then_some(result.history.as_slice()),
        };
        serde_json::to_writer(&mut out, &report).map_err(std::io::Error::from)?;
        writeln!(out)?;
    } else {
        writeln!(
            out,
            "# {} pop {} generations {} seed {}: {} evaluations, {} non-dominated",
            problem.name(),
            args.pop,
            args.generations,
            args.seed,
            result.evaluations,
            front.len()
        )?;
        writeln!(
            out,
            "# hypervolume (reference 1.1 in every objective): {hv:.6}"
        )?;
        if let Some(d) = result.igd {
            writeln!(out, "# IGD against the analytic front: {d:.6}")?;
        }
        if args.history {
            for h in &result.history {
                writeln!(
                    out,
                    "# generation {:>5} evaluations {:>8} hv {:.6} igd {}",
                    h.generation,
                    h.evaluations,
                    h.hypervolume.unwrap_or(0.0),
                    h.igd.map_or("-".to_owned(), |d| format!("{d:.6}"))
                )?;
            }
        }
        writeln!(out, "# objectives | variables")?;
        for p in &front {
            let fmt = |v: &[f64]| {
                v.iter()
                    .map(|x| format!("{x:.6}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            writeln!(out, "{} | {}", fmt(p.objectives), fmt(p.variables))?;
        }
    }
    out.flush()
}
