//! Running a campaign to the end, in-process, with every result in the store.
//!
//! The [`CampaignDriver`] does the generation bookkeeping (individuals, resume, cache, fronts);
//! this loop evaluates what it hands back in chunks on a pool of threads, ingests each
//! chunk in one transaction as soon as it is done, then tells it. It is the baseline the
//! farm ([`crate::farm`]) is measured against, and `flapfarm run --in-process`.
//!
//! Resuming is the driver's: running the same config against the same store again
//! resumes an unfinished campaign, and a completed one is read back, not run again.

use super::driver::{CampaignDriver, Pending};
pub use super::driver::{FrontEntry, Progress, RunSummary};
use crate::{Error, Result};
use eval::{Evaluation, Evaluator};
use store::{EvaluationRow, Store};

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

/// Run (or resume) the campaign described by `config_toml` to the end, in-process.
pub async fn run_campaign(
    store: &Store,
    config_toml: &str,
    options: &RunOptions,
    mut on_progress: impl FnMut(&Progress),
) -> Result<RunSummary> {
    let mut driver = CampaignDriver::open(store, config_toml).await?;
    let threads = options.threads.max(1);
    let chunk = options.chunk.max(1);
    store
        .set_campaign_status(driver.campaign(), store::CampaignStatus::Running)
        .await?;
    while let Some(todo) = driver.begin_generation().await? {
        for part in todo.chunks(chunk) {
            let results = evaluate_parallel(driver.evaluator(), part, threads).await?;
            let rows: Vec<EvaluationRow> = part
                .iter()
                .zip(&results)
                .map(|(p, ev)| driver.evaluation_row(p.key, ev, None, 1))
                .collect::<Result<_>>()?;
            store.ingest_evaluations(&rows).await?;
            for (p, ev) in part.iter().zip(results) {
                driver.tell(p.key, ev.outcome)?;
            }
        }
        let progress = driver.end_generation().await?;
        on_progress(&progress);
    }
    driver.finish().await
}

/// Evaluate `part` on `threads` threads, results in input order.
async fn evaluate_parallel(
    evaluator: &std::sync::Arc<Evaluator>,
    part: &[Pending],
    threads: usize,
) -> Result<Vec<Evaluation>> {
    let evaluator = evaluator.clone();
    let genes: Vec<Vec<f64>> = part.iter().map(|p| p.genes.clone()).collect();
    tokio::task::spawn_blocking(move || {
        let per = genes.len().div_ceil(threads).max(1);
        std::thread::scope(|s| {
            let handles: Vec<_> = genes
                .chunks(per)
                .map(|c| {
                    let ev = &*evaluator;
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
    .map_err(|e| Error::Internal {
        reason: format!("an evaluation thread failed: {e}"),
    })
    .and_then(|v: Vec<Evaluation>| {
        if v.len() == part.len() {
            Ok(v)
        } else {
            Err(Error::Internal {
                reason: "an evaluation thread panicked".into(),
            })
        }
    })
}
