//! Running a campaign to the end, in-process, with every result in the store.
//!
//! The loop is the NSGA-II engine's ask/tell: each generation's genotypes are recorded as
//! individuals (with their expressed wing), evaluated in chunks on a pool of threads, each
//! chunk ingested in one transaction as soon as it is done, then told to the engine; when
//! the generation completes, the engine state (enough to resume), the front and its
//! hypervolume are stored in one transaction.
//!
//! # Resuming
//!
//! A campaign is identified by its name and its exact config text. Running the same
//! config against the same store again resumes an unfinished campaign: the engine is
//! rebuilt from the newest stored state, the evaluations already stored for the generation
//! in progress are told from the store instead of being recomputed, and the run carries
//! on; a campaign that already completed is not run again, its summary is read back.
//! Because the engine's random streams depend only on (seed, generation), a resumed
//! run ends with exactly the front an uninterrupted one would have, and the store holds
//! exactly one evaluation per job key.

use std::collections::HashMap;
use std::time::Instant;

use serde_json::Value;

use super::config::{CampaignConfig, ProblemConfig};
use super::evaluate::{Evaluation, Evaluator};
use crate::nsga::indicators::hypervolume;
use crate::nsga::{Engine, EngineState, Individual, Key, Outcome, Sense};
use crate::store::{
    CampaignId, CampaignStatus, EvalStatus, EvaluationRow, FrontMember, GenerationSummary,
    IndividualRow, JobKey, NewCampaign, Store,
};
use crate::{Error, Result};

/// How to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Evaluation threads, >= 1.
    pub threads: usize,
    /// Evaluations per stored chunk (at most this much work is redone after a crash).
    pub chunk: usize,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            chunk: 64,
        }
    }
}

/// Progress after one generation, for a progress bar.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    /// The generation just completed.
    pub generation: u64,
    /// Generations in the run.
    pub generations_total: u64,
    /// Evaluations computed in this process so far (not those read back on a resume).
    pub evaluations_computed: u64,
    /// Evaluations per second over the last generation.
    pub evaluations_per_s: f64,
    /// Hypervolume of the front.
    pub hypervolume: f64,
    /// Best objective 0 on the front (the mean lift, N, for wing campaigns).
    pub best_first_objective: Option<f64>,
}

/// A member of the final front, with its key.
#[derive(Debug, Clone, PartialEq)]
pub struct FrontEntry {
    /// Generation and index of the individual.
    pub member: FrontMember,
    /// The individual.
    pub individual: Individual,
}

/// The end of a run.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// The campaign's id in the store.
    pub campaign: CampaignId,
    /// True if this run resumed a stored campaign.
    pub resumed: bool,
    /// Objective names in order.
    pub objective_names: Vec<String>,
    /// The final non-dominated front.
    pub front: Vec<FrontEntry>,
    /// Its hypervolume.
    pub hypervolume: f64,
    /// Evaluations in the campaign (the initial population counted).
    pub evaluations: u64,
    /// Evaluations computed by this process.
    pub evaluations_computed: u64,
}

/// Run (or resume) the campaign described by `config_toml` to the end.
pub async fn run_campaign(
    store: &Store,
    config_toml: &str,
    options: &RunOptions,
    mut on_progress: impl FnMut(&Progress),
) -> Result<RunSummary> {
    let config = CampaignConfig::from_toml(config_toml)?;
    let evaluator = Evaluator::new(&config)?;
    let spec = evaluator.spec();
    let senses = spec.objectives.clone();
    let reference = reference_point(&config, &evaluator);
    let sim_version = evaluator.sim_version();
    let threads = options.threads.max(1);
    let chunk = options.chunk.max(1);

    let (campaign, resumed) = find_or_create(store, &config, config_toml, &sim_version).await?;
    let mut engine = match store.latest_engine_state(campaign).await? {
        Some((_, state)) => {
            let state: EngineState = serde_json::from_value(state).map_err(|e| {
                Error::invalid("stored engine state", format!("cannot be read back: {e}"))
            })?;
            Engine::from_state(state)?
        }
        None => Engine::new(spec, config.nsga.clone(), config.seed)?,
    };
    store
        .set_campaign_status(campaign, CampaignStatus::Running)
        .await?;

    // Genotype bits → key of the individual, for naming front members.
    let mut keys: HashMap<Vec<u64>, FrontMember> = HashMap::new();
    for g in 0..engine.generation() {
        for ind in store
            .individuals_for_generation(campaign, to_u32(g)?)
            .await?
        {
            if let Some(genes) = genes_of(&ind.genotype) {
                keys.entry(bits(&genes)).or_insert(FrontMember {
                    generation: to_u32(g)?,
                    index: ind.index,
                });
            }
        }
    }

    let mut computed = 0u64;
    let mut hv = front_hypervolume(&engine, &senses, &reference)?;
    while let Some(batch) = engine.ask() {
        let started = Instant::now();
        let generation = to_u32(batch.generation)?;
        let rows: Vec<IndividualRow> = batch
            .designs
            .iter()
            .map(|(key, genes)| individual_row(&evaluator, key.index, genes))
            .collect();
        store
            .insert_generation_individuals(campaign, generation, &rows)
            .await?;
        for (key, genes) in &batch.designs {
            keys.entry(bits(genes)).or_insert(FrontMember {
                generation,
                index: key.index,
            });
        }

        // Results already stored (a resume mid-generation) are told, not recomputed.
        let mut done = vec![false; batch.designs.len()];
        for stored in store
            .evaluations_for_generation(campaign, generation)
            .await?
        {
            let idx = stored.row.key.index as usize;
            if idx < done.len() && !done[idx] {
                done[idx] = true;
                engine.tell(
                    Key::new(batch.generation, stored.row.key.index),
                    stored_outcome(&stored.row),
                )?;
            }
        }
        let todo: Vec<(Key, Vec<f64>)> = batch
            .designs
            .into_iter()
            .filter(|(k, _)| !done[k.index as usize])
            .collect();
        let computed_before = computed;
        for part in todo.chunks(chunk) {
            let results = evaluate_parallel(&evaluator, part, threads).await?;
            let rows: Vec<EvaluationRow> = part
                .iter()
                .zip(&results)
                .map(|((key, _), ev)| {
                    evaluation_row(campaign, generation, key.index, ev, &sim_version)
                })
                .collect();
            store.ingest_evaluations(&rows).await?;
            computed += part.len() as u64;
            for ((key, _), ev) in part.iter().zip(results) {
                engine.tell(*key, ev.outcome)?;
            }
        }

        hv = front_hypervolume(&engine, &senses, &reference)?;
        let front: Vec<FrontMember> = engine
            .front()
            .iter()
            .filter_map(|ind| keys.get(&bits(&ind.genes)).copied())
            .collect();
        let state = serde_json::to_value(engine.state())
            .map_err(|e| Error::invalid("engine state", format!("cannot be serialised: {e}")))?;
        store
            .complete_generation(
                campaign,
                generation,
                &GenerationSummary {
                    engine_state: state,
                    hypervolume: Some(hv),
                    igd: None,
                    front,
                },
            )
            .await?;
        let secs = started.elapsed().as_secs_f64();
        on_progress(&Progress {
            generation: batch.generation,
            generations_total: config.nsga.generations,
            evaluations_computed: computed,
            evaluations_per_s: if secs > 0.0 {
                (computed - computed_before) as f64 / secs
            } else {
                0.0
            },
            hypervolume: hv,
            best_first_objective: best_first(&engine, &senses),
        });
    }
    store
        .set_campaign_status(campaign, CampaignStatus::Completed)
        .await?;

    let front = engine
        .front()
        .into_iter()
        .filter_map(|ind| {
            keys.get(&bits(&ind.genes)).map(|m| FrontEntry {
                member: *m,
                individual: ind.clone(),
            })
        })
        .collect();
    Ok(RunSummary {
        campaign,
        resumed,
        objective_names: evaluator.objective_names(),
        front,
        hypervolume: hv,
        evaluations: engine.evaluations(),
        evaluations_computed: computed,
    })
}

async fn find_or_create(
    store: &Store,
    config: &CampaignConfig,
    config_toml: &str,
    sim_version: &str,
) -> Result<(CampaignId, bool)> {
    for c in store.list_campaigns().await? {
        if c.name == config.name && c.config_toml == config_toml && c.sim_version == sim_version {
            match c.status {
                // A completed campaign "resumes" to its stored end: nothing is recomputed
                // and the summary is rebuilt from the store.
                CampaignStatus::Pending
                | CampaignStatus::Running
                | CampaignStatus::Paused
                | CampaignStatus::Completed => {
                    return Ok((c.id, true));
                }
                CampaignStatus::Failed | CampaignStatus::Cancelled => {}
            }
        }
    }
    let config_json = serde_json::to_value(config)
        .map_err(|e| Error::invalid("campaign config", format!("cannot be serialised: {e}")))?;
    let id = store
        .create_campaign(&NewCampaign {
            name: config.name.clone(),
            config_toml: config_toml.to_string(),
            config_json,
            seed: config.seed,
            sim_version: sim_version.to_string(),
        })
        .await?;
    Ok((id, false))
}

/// Evaluate `part` on `threads` threads, results in input order.
async fn evaluate_parallel(
    evaluator: &Evaluator,
    part: &[(Key, Vec<f64>)],
    threads: usize,
) -> Result<Vec<Evaluation>> {
    let evaluator = evaluator.clone();
    let genes: Vec<Vec<f64>> = part.iter().map(|(_, g)| g.clone()).collect();
    tokio::task::spawn_blocking(move || {
        let per = genes.len().div_ceil(threads).max(1);
        std::thread::scope(|s| {
            let handles: Vec<_> = genes
                .chunks(per)
                .map(|c| {
                    let ev = &evaluator;
                    s.spawn(move || c.iter().map(|g| ev.evaluate(g)).collect::<Vec<_>>())
                })
                .collect();
            handles
                .into_iter()
                .flat_map(|h| h.join().unwrap_or_default())
                .collect::<Vec<_>>()
        })
    })
    .await
    .map_err(|e| Error::invalid("evaluation", format!("an evaluation thread failed: {e}")))
    .and_then(|v: Vec<Evaluation>| {
        if v.len() == part.len() {
            Ok(v)
        } else {
            Err(Error::invalid(
                "evaluation",
                "an evaluation thread panicked",
            ))
        }
    })
}

fn reference_point(config: &CampaignConfig, evaluator: &Evaluator) -> Vec<f64> {
    match (&config.problem, evaluator) {
        (ProblemConfig::Wing(w), _) => w.reference_point(),
        (ProblemConfig::Test { .. }, Evaluator::Test(p)) => {
            use crate::nsga::Problem;
            p.reference_point()
                .unwrap_or_else(|| vec![1.1; p.spec().objectives.len()])
        }
        (ProblemConfig::Test { .. }, _) => Vec::new(),
    }
}

fn minimised(v: &[f64], senses: &[Sense]) -> Vec<f64> {
    v.iter()
        .zip(senses)
        .map(|(x, s)| if *s == Sense::Maximize { -x } else { *x })
        .collect()
}

fn front_hypervolume(engine: &Engine, senses: &[Sense], reference: &[f64]) -> Result<f64> {
    let pts: Vec<Vec<f64>> = engine
        .front()
        .iter()
        .filter_map(|i| i.objectives.as_ref().map(|o| minimised(o, senses)))
        .collect();
    if pts.is_empty() || reference.is_empty() {
        return Ok(0.0);
    }
    hypervolume(&pts, &minimised(reference, senses))
}

fn best_first(engine: &Engine, senses: &[Sense]) -> Option<f64> {
    let vals = engine
        .front()
        .into_iter()
        .filter_map(|i| i.objectives.as_ref().and_then(|o| o.first().copied()));
    match senses.first() {
        Some(Sense::Maximize) => vals.reduce(f64::max),
        _ => vals.reduce(f64::min),
    }
}

fn individual_row(evaluator: &Evaluator, index: u32, genes: &[f64]) -> IndividualRow {
    let expressed = evaluator.express(genes);
    IndividualRow {
        index,
        genotype: Value::from(genes.to_vec()),
        genotype_hash: genotype_hash(genes),
        wing: expressed.as_ref().map(|e| e.wing.clone()),
        blades: expressed
            .as_ref()
            .and_then(|e| u32::try_from(e.blades).ok()),
        span_m: expressed.as_ref().map(|e| e.span_m),
        c_ms: expressed.as_ref().map(|e| e.c_ms),
    }
}

fn evaluation_row(
    campaign: CampaignId,
    generation: u32,
    index: u32,
    ev: &Evaluation,
    sim_version: &str,
) -> EvaluationRow {
    let (status, error, objectives) = match &ev.outcome {
        Outcome::Evaluated { objectives, .. } => (EvalStatus::Ok, None, Some(objectives.clone())),
        Outcome::Failed { reason } => (EvalStatus::Failed, Some(reason.clone()), None),
    };
    EvaluationRow {
        key: JobKey {
            campaign,
            generation,
            index,
        },
        status,
        error,
        objectives,
        lift_mean_n: ev.lift_mean_n,
        lift_cycle_sd_n: ev.lift_cycle_sd_n,
        power_mean_w: ev.power_mean_w,
        peak_torque_nm: ev.peak_torque_nm,
        peak_twist_rad: ev.peak_twist_rad,
        diagnostics: ev.diagnostics.clone(),
        worker: None,
        attempt: 1,
        wall_time_ms: ev.wall_time_ms,
        sim_version: sim_version.to_string(),
    }
}

fn stored_outcome(row: &EvaluationRow) -> Outcome {
    match (&row.status, &row.objectives) {
        (EvalStatus::Ok, Some(o)) => Outcome::Evaluated {
            objectives: o.clone(),
            violations: Vec::new(),
        },
        _ => Outcome::Failed {
            reason: row.error.clone().unwrap_or_else(|| "failed".into()),
        },
    }
}

fn genes_of(v: &Value) -> Option<Vec<f64>> {
    v.as_array()?.iter().map(Value::as_f64).collect()
}

fn bits(genes: &[f64]) -> Vec<u64> {
    genes.iter().map(|g| g.to_bits()).collect()
}

/// Stable hash of a genotype (FNV-1a 64 over the genes' bit patterns), hex: the
/// evaluation cache's key together with the simulator version.
pub fn genotype_hash(genes: &[f64]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for g in genes {
        for b in g.to_bits().to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    format!("{h:016x}")
}

fn to_u32(g: u64) -> Result<u32> {
    u32::try_from(g).map_err(|_| Error::invalid("generation", format!("{g} exceeds u32")))
}
