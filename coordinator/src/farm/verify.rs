//! Verification by recomputation, the farm's side: checked jobs are settled, workers
//! caught lying are quarantined, and their results are recomputed.
//!
//! Which jobs are checked, and how their opinions decide, is the lease table's
//! ([`super::leases::checks`]). Here:
//! - a reported result of a checked job is an opinion. While one opinion is in, the job
//!   goes back to the queue for another worker; if no other connected worker can run
//!   it, the coordinator computes it itself (built-in problems). Two disagreeing
//!   opinions are decided by the coordinator's own computation, or for an external
//!   problem (which only workers can run) by a third worker.
//! - the agreed result is stored as the job's evaluation, marked verified (and so is the
//!   cached evaluation the job was checking, if any), and told to the campaign.
//! - a worker whose opinion differs is quarantined: its session ends and every later
//!   call is PERMISSION_DENIED; the store records it and invalidates every result of it
//!   not verified (the cache never reuses those); a `worker.quarantined` event names
//!   the job and the count. Running campaigns recompute their invalidated results at
//!   their next generation boundary ([`CampaignDriver::revise_invalidated`]); completed
//!   campaigns of the store are revised by a task started here.
//!
//! Cost: a share `sample` of jobs is computed twice, and so is each cached result a
//! worker computed, at its first reuse. A worker that lies on a share `p` of its jobs
//! is caught after about `1 / (p · sample)` of its jobs.

use serde_json::json;

use super::leases::{Decision, Opinion, Source};
use super::{Farm, lock};
use crate::campaign::CampaignDriver;
use crate::{Error, Result};
use eval::Evaluator;
use nsga::Outcome;
use store::{CampaignStatus, EvaluationRow, JobKey, WorkerId};

/// Which results are checked by recomputation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerifyConfig {
    /// The share of jobs computed by a second worker and compared, in [0, 1].
    pub sample: f64,
    /// Reuse a cached result computed by a worker only after a second computation gave
    /// the same bits.
    pub cache: bool,
}

impl Default for VerifyConfig {
    /// Off: every worker is trusted (`flapfarm run`'s own local workers).
    fn default() -> Self {
        VerifyConfig {
            sample: 0.0,
            cache: false,
        }
    }
}

impl VerifyConfig {
    /// A coordinator's default: 2 % of jobs, and every cached result's first reuse.
    pub const COORDINATOR: VerifyConfig = VerifyConfig {
        sample: 0.02,
        cache: true,
    };

    /// Refuse a share outside [0, 1].
    pub fn validate(&self) -> Result<()> {
        if !(0.0..=1.0).contains(&self.sample) {
            return Err(Error::invalid(
                "verification.sample",
                format!(
                    "{} is outside [0, 1]: the share of jobs computed twice",
                    self.sample
                ),
            ));
        }
        Ok(())
    }
}

/// A settled checked job: its row, what its campaign is told, and the stored
/// evaluations its agreement verified.
type Settled = (EvaluationRow, Outcome, Vec<JobKey>);

impl Farm {
    /// Settle the opinions a Report brought on checked jobs: store, mark verified and
    /// tell those now agreed; queue the others for another opinion.
    pub(super) async fn settle_opinions(&self, opinions: Vec<(JobKey, Opinion)>) -> Result<()> {
        let mut rows = Vec::new();
        let mut told = Vec::new();
        let mut verified = Vec::new();
        for (key, opinion) in opinions {
            if let Some((row, outcome, also)) = self.settle(key, opinion).await? {
                verified.push(key);
                verified.extend(also);
                rows.push(row);
                told.push((key, outcome));
            }
        }
        if rows.is_empty() {
            return Ok(());
        }
        if let Err(e) = self.inner.writer.write(rows).await {
            let mut q = lock(&self.inner.leases);
            for (key, _) in &told {
                q.requeue_for_opinion(*key);
            }
            return Err(e.into());
        }
        self.inner.store.mark_verified(&verified).await?;
        self.inner
            .evaluations_stored
            .fetch_add(told.len() as u64, std::sync::atomic::Ordering::Relaxed);
        self.deliver(told);
        Ok(())
    }

    /// Add one opinion to checked job `key`, and more of the coordinator's own while
    /// that is what the job needs: the settled job, or `None` while it waits for a
    /// worker's opinion (or is gone).
    async fn settle(&self, key: JobKey, opinion: Opinion) -> Result<Option<Settled>> {
        let mut next = opinion;
        loop {
            let Some(decision) = lock(&self.inner.leases).add_opinion(key, next) else {
                return Ok(None);
            };
            match decision {
                Decision::Agreed {
                    agreed,
                    liars,
                    verifies,
                } => {
                    for liar in liars {
                        self.quarantine(liar, key).await?;
                    }
                    let Some(sim_version) = self.sim_version_of(key) else {
                        return Ok(None);
                    };
                    let worker = match agreed.source {
                        Source::Worker(w) => Some(w),
                        Source::Coordinator => None,
                    };
                    let row = crate::campaign::driver::evaluation_row(
                        key.campaign,
                        key.generation,
                        key.index,
                        &agreed.evaluation,
                        &sim_version,
                        worker,
                        agreed.attempt.max(1),
                    )?;
                    return Ok(Some((
                        row,
                        agreed.evaluation.outcome,
                        verifies.into_iter().collect(),
                    )));
                }
                Decision::Another { disputed } => {
                    let another = lock(&self.inner.leases).another_worker_for(key);
                    let local = (disputed || !another) && self.computes_locally(key);
                    if !local {
                        lock(&self.inner.leases).requeue_for_opinion(key);
                        self.inner.work.notify_waiters();
                        return Ok(None);
                    }
                    let Some(mine) = self.local_opinion(key).await? else {
                        return Ok(None);
                    };
                    next = mine;
                }
            }
        }
    }

    /// The simulator version of a running campaign's evaluations.
    fn sim_version_of(&self, key: JobKey) -> Option<String> {
        lock(&self.inner.campaigns)
            .get(&key.campaign)
            .map(|a| a.sim_version.clone())
    }

    /// Can the coordinator compute this job itself (a built-in problem)?
    fn computes_locally(&self, key: JobKey) -> bool {
        lock(&self.inner.campaigns)
            .get(&key.campaign)
            .is_some_and(|a| !matches!(*a.evaluator, Evaluator::External { .. }))
    }

    /// The coordinator's own result for job `key`, computed on a blocking thread by the
    /// same code a worker runs; `None` if the job or its campaign is gone.
    async fn local_opinion(&self, key: JobKey) -> Result<Option<Opinion>> {
        let Some(job) = lock(&self.inner.leases).job(key).cloned() else {
            return Ok(None);
        };
        let Some(evaluator) = lock(&self.inner.campaigns)
            .get(&key.campaign)
            .map(|a| a.evaluator.clone())
        else {
            return Ok(None);
        };
        let evaluation = tokio::task::spawn_blocking(move || {
            let result = eval::wire::evaluate_job(&job);
            let design = eval::wire::job_design(&job);
            evaluator.from_result(&result, design.as_ref())
        })
        .await
        .map_err(|e| Error::internal(format!("computing job {key} for a check: {e}")))?
        .map_err(|why| Error::internal(format!("computing job {key} for a check: {why}")))?;
        Ok(Some(Opinion {
            source: Source::Coordinator,
            evaluation,
            attempt: 1,
        }))
    }

    /// Checked jobs no connected worker may give an opinion on are computed here (a
    /// farm of one worker, or the other workers gone); called by the sweeper.
    pub(super) async fn settle_stranded(&self) -> Result<()> {
        let stranded = lock(&self.inner.leases).stranded_checks();
        for key in stranded {
            if !self.computes_locally(key) {
                continue;
            }
            if let Some(mine) = self.local_opinion(key).await? {
                self.settle_opinions(vec![(key, mine)]).await?;
            }
        }
        Ok(())
    }

    /// Quarantine `liar`, caught by its result for `job`: see the module docs.
    async fn quarantine(&self, liar: WorkerId, job: JobKey) -> Result<()> {
        lock(&self.inner.leases).quarantine(liar);
        self.inner.work.notify_waiters();
        let reason = format!("its result for job {job} differed from an independent recomputation");
        let Some(invalidated) = self
            .inner
            .store
            .quarantine_worker(liar, job, &reason)
            .await?
        else {
            return Ok(());
        };
        tracing::warn!(
            worker = %liar,
            %job,
            invalidated,
            "a worker reported a result that a recomputation did not reproduce; it is quarantined"
        );
        self.inner
            .store
            .log_event(
                Some(job.campaign),
                "coordinator",
                "worker.quarantined",
                &json!({
                    "worker_id": liar.0,
                    "job": job.to_string(),
                    "invalidated": invalidated,
                    "reason": reason,
                }),
            )
            .await?;
        self.inner.quarantines.send_modify(|n| *n += 1);
        let farm = self.clone();
        tokio::spawn(async move {
            if let Err(e) = farm.revise_completed().await {
                tracing::error!(error = %e, "cannot revise the completed campaigns a quarantined worker worked for");
            }
        });
        Ok(())
    }

    /// Revise every completed campaign of the store that holds invalidated results
    /// (running ones revise themselves).
    async fn revise_completed(&self) -> Result<()> {
        let store = &self.inner.store;
        for id in store.campaigns_with_invalidated().await? {
            if lock(&self.inner.campaigns).contains_key(&id) {
                continue;
            }
            let row = store.get_campaign(id).await?;
            if row.status != CampaignStatus::Completed {
                continue;
            }
            let mut driver = CampaignDriver::resume(store, &row).await?;
            driver.revise_invalidated().await?;
        }
        Ok(())
    }
}
