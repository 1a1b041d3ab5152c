//! Results of a quarantined worker, recomputed: the campaign's invalidated evaluations
//! are simulated again in this process, stored in place of the worker's claims, and the
//! population is re-ranked with them, so no front keeps a result of the liar.
//!
//! A campaign is revised between generations (or, finished, once): its latest
//! completed generation's front, hypervolume and engine state are stored again from the
//! revised population. The generations before were run with the liar's results, so a
//! resume of such a campaign replays them with the recomputed ones and may take another
//! course; an honest farm's campaigns are never revised.

use std::collections::HashMap;
use std::sync::Arc;

use serde_json::json;

use super::{CampaignDriver, design_hash, evaluation_row, guide, to_u32};
use crate::{Error, Result};
use eval::{Evaluation, Evaluator};
use nsga::Outcome;
use store::{FrontMember, GenerationSummary, InvalidatedEvaluation};

impl CampaignDriver {
    /// Recompute this campaign's invalidated evaluations (a worker was quarantined),
    /// store them in place of the invalidated rows, and revise the population with
    /// them. Returns how many members of the population changed. A campaign of an
    /// external problem cannot be recomputed here: its invalidated rows stay
    /// invalidated (never reused) and are reported.
    pub async fn revise_invalidated(&mut self) -> Result<usize> {
        self.store.invalidate_quarantined_results().await?;
        let invalid = self.store.invalidated_evaluations(self.campaign).await?;
        if invalid.is_empty() {
            return Ok(0);
        }
        if matches!(*self.evaluator, Evaluator::External { .. }) {
            tracing::warn!(
                campaign = %self.campaign,
                invalidated = invalid.len(),
                "results of a quarantined worker cannot be recomputed by the coordinator \
                 (an external problem); they stay invalidated"
            );
            return Ok(0);
        }
        // Anything of the last generation still queued is stored before it is revised.
        self.save_summary().await?;
        for ack in self.take_acks() {
            ack.await?;
        }
        let recomputed = recompute(Arc::clone(&self.evaluator), &invalid).await?;
        for inv in &invalid {
            let ev = &recomputed[&inv.genotype_hash];
            let k = inv.row.key;
            let row = evaluation_row(
                k.campaign,
                k.generation,
                k.index,
                ev,
                &self.sim_version,
                None,
                inv.row.attempt,
            )?;
            self.store.revise_evaluation(&inv.row, &row).await?;
        }
        let changed = self.revise_population(&recomputed)?;
        if changed > 0 {
            self.store_revised_summary().await?;
        }
        tracing::warn!(
            campaign = %self.campaign,
            recomputed = invalid.len(),
            population_changed = changed,
            "recomputed the results of a quarantined worker"
        );
        self.store
            .log_event(
                Some(self.campaign),
                "coordinator",
                "campaign.revised",
                &json!({
                    "recomputed": invalid.len(),
                    "population_changed": changed,
                    "generation": self.engine.generation(),
                }),
            )
            .await?;
        Ok(changed)
    }

    /// Replace the results of the population's members whose design was recomputed.
    fn revise_population(&mut self, recomputed: &HashMap<String, Evaluation>) -> Result<usize> {
        let problem_hash = self.problem_hash;
        let generation = self.engine.generation();
        let guide = self.guide.as_ref();
        let evaluator = &self.evaluator;
        Ok(self.engine.revise(|ind| {
            let ev = recomputed.get(&design_hash(problem_hash, &ind.genes))?;
            Some(match (guide, ev.outcome.clone()) {
                (
                    Some(gd),
                    Outcome::Evaluated {
                        objectives,
                        mut violations,
                    },
                ) => {
                    violations.push(guide::violation(
                        gd.surrogate_for(generation),
                        evaluator,
                        &ind.genes,
                        gd.sim_lift(&objectives),
                    ));
                    Outcome::Evaluated {
                        objectives,
                        violations,
                    }
                }
                (_, outcome) => outcome,
            })
        })?)
    }

    /// Store the latest completed generation's front, hypervolume and engine state again,
    /// from the revised population.
    async fn store_revised_summary(&mut self) -> Result<()> {
        let Some(last) = self.engine.generation().checked_sub(1) else {
            return Ok(());
        };
        let last = to_u32(last)?;
        self.hypervolume = self.front_hypervolume()?;
        let members: Vec<Vec<f64>> = self
            .engine
            .front()
            .iter()
            .map(|ind| ind.genes.clone())
            .collect();
        let hashes: Vec<String> = members
            .iter()
            .map(|g| design_hash(self.problem_hash, g))
            .collect();
        let found = self.store.individual_keys(self.campaign, &hashes).await?;
        let front: Vec<FrontMember> = hashes
            .iter()
            .filter_map(|h| found.get(h).copied())
            .collect();
        let state = serde_json::to_value(self.engine.state())
            .map_err(|e| Error::invalid("engine state", format!("cannot be serialised: {e}")))?;
        self.store
            .complete_generation(
                self.campaign,
                last,
                &GenerationSummary {
                    engine_state: Some(state),
                    hypervolume: Some(self.hypervolume),
                    igd: None,
                    front,
                },
            )
            .await?;
        Ok(())
    }
}

/// Each invalidated design simulated once, in this process, on a blocking thread: its
/// result by genotype hash.
async fn recompute(
    evaluator: Arc<Evaluator>,
    invalid: &[InvalidatedEvaluation],
) -> Result<HashMap<String, Evaluation>> {
    let mut designs: HashMap<String, Vec<f64>> = HashMap::new();
    for inv in invalid {
        designs
            .entry(inv.genotype_hash.clone())
            .or_insert_with(|| inv.genes.clone());
    }
    tokio::task::spawn_blocking(move || {
        designs
            .into_iter()
            .map(|(hash, genes)| (hash, evaluator.evaluate(&genes)))
            .collect()
    })
    .await
    .map_err(|e| Error::internal(format!("recomputing invalidated results: {e}")))
}
