//! The delivery task: sends every measured result in the outbox to the coordinator's
//! `TransferService.RecordTransfer` until it is acknowledged, then marks the job
//! REPORTED (outbox row and state in one transaction).
//!
//! A failed attempt (coordinator down, timeout, a refusal) is recorded on the row
//! (`attempts`, `last_error`) and retried after an exponential backoff with jitter
//! (uniform in [d/2, d], d = `min(retry_initial_ms · 2^(attempts−1), retry_max_ms)`),
//! so agents that lost the same coordinator do not all call again at once. The outbox is
//! in the job database ([`crate::jobdb`]), so results measured while the coordinator is
//! down survive agent restarts too.
//! The coordinator keys transfers by (agent_id, job_id): an acknowledgement lost on the
//! way back makes the next attempt a redelivery, answered with the same transfer id and
//! nothing written — exactly once in the store.

use std::time::Duration;

use flapfarm_proto::v1;

use crate::agent::Agent;
use crate::error::Error;
use crate::jobdb::{JobRow, now_ms};

/// The RecordTransfer request of a measured job.
pub fn request_for(agent_id: &str, job: &JobRow) -> Result<v1::RecordTransferRequest, Error> {
    let r = job.result.as_ref().ok_or_else(|| {
        Error::internal(format!(
            "job {} is in the outbox but has no stored result to deliver",
            job.id
        ))
    })?;
    let stroke = job.stroke()?;
    Ok(v1::RecordTransferRequest {
        agent_id: agent_id.to_string(),
        job_id: job.id,
        campaign: job.design.map(|d| v1::CampaignDesign {
            campaign_id: d.campaign_id,
            generation: d.generation,
            index: d.index,
        }),
        wing_json: job.wing_json.clone(),
        label: job.label.clone(),
        sim_lift_n: job.sim_lift_n,
        stroke: flapfarm_proto::bench::stroke_to_spec(&stroke),
        result: Some(crate::service::result_to_wire(r)),
    })
}

/// Deliver what is due, once. Returns how many were acknowledged.
pub async fn deliver_due(agent: &Agent) -> Result<usize, Error> {
    let Some(coord) = agent.coordinator() else {
        return Ok(0);
    };
    let d = agent.config().delivery.clone();
    let mut acknowledged = 0;
    for id in agent.jobdb().due_deliveries(now_ms()).await? {
        let job = agent.jobdb().get(id).await?;
        let attempt = match request_for(&agent.config().agent_id, &job) {
            Ok(req) => coord.record(req, Duration::from_millis(d.timeout_ms)).await,
            Err(e) => Err(e),
        };
        match attempt {
            Ok(ack) => {
                agent
                    .jobdb()
                    .delivered(id, ack.transfer_id, ack.created)
                    .await?;
                tracing::info!(
                    job = id,
                    transfer = ack.transfer_id,
                    created = ack.created,
                    "result delivered"
                );
                acknowledged += 1;
            }
            Err(e) => {
                let attempts = job.outbox.as_ref().map_or(0, |o| o.attempts) + 1;
                let wait = u64::try_from(
                    flapfarm_rpc::Backoff::new(d.retry_initial_ms, d.retry_max_ms)
                        .delay_after(attempts)
                        .as_millis(),
                )
                .unwrap_or(u64::MAX);
                let msg = e.to_string();
                tracing::warn!(job = id, attempts, retry_in_ms = wait, error = %msg, "delivery failed");
                agent
                    .jobdb()
                    .delivery_failed(id, &msg, now_ms() + i64::try_from(wait).unwrap_or(i64::MAX))
                    .await?;
            }
        }
        agent.notify(id);
    }
    Ok(acknowledged)
}

/// Run the delivery loop until the process ends: deliver what is due, then sleep until
/// the next attempt is due or a new result is stored.
pub async fn run_delivery(agent: Agent) {
    if agent.coordinator().is_none() {
        tracing::info!("no coordinator configured: measured results stay in the outbox");
        return;
    }
    loop {
        if let Err(e) = deliver_due(&agent).await {
            tracing::error!(error = %e, "the outbox could not be read or updated");
        }
        let wait_ms = match agent.jobdb().next_delivery_at().await {
            Ok(Some(at)) => (at - now_ms()).clamp(20, 60_000),
            Ok(None) => 60_000,
            Err(_) => 1_000,
        };
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(u64::try_from(wait_ms).unwrap_or(0))) => {}
            _ = agent.delivery_woken() => {}
        }
    }
}
