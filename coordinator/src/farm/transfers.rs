//! `flapfarm.v1.TransferService`: measured bench results delivered by bench-agents into
//! the store (`transfers`), exactly once per (agent_id, job_id).
//!
//! The agent's outbox calls [`TransferService::record_transfer`] until it is
//! acknowledged; the store's unique index on (agent_id, agent_job_id) makes a redelivery
//! return the existing transfer id (with `created = false`) and write nothing. C_MS is
//! the source individual's stored value for a campaign design, else computed from the
//! wing with the paper's normalisers ([`wing::metrics::wing_c_ms`], B_max = 6,
//! S_max = 0.526 m). Every request is validated before anything is written: a missing
//! or non-finite field or an invalid wing is `INVALID_ARGUMENT` naming it, a campaign
//! design not in the store `NOT_FOUND`, a key reused for a different measurement
//! `FAILED_PRECONDITION`. Each stored transfer appends a `transfer.recorded` event.

use flapfarm_proto::v1;
use flapfarm_proto::v1::transfer_service_server::TransferService;
use tonic::{Request, Response, Status};

use crate::{Error, Result};
use store::{CampaignId, DeliveredTransfer, JobKey, Store, TransferResult};

/// Default and largest row counts of `ListTransfers`.
const DEFAULT_LIMIT: u32 = 1000;
const MAX_LIMIT: u32 = 100_000;

/// `flapfarm.v1.TransferService` over the coordinator's store.
#[derive(Clone)]
pub struct TransferSvc(pub Store);

/// The emulated rig's mechanism breakdown as stored (`transfers.mechanisms_json`, the
/// wire's field names): every lift finite, amplitudes ≥ 0, the saturated share in [0, 1].
fn mechanisms_from_wire(m: &v1::EmulatedMechanisms) -> Result<serde_json::Value> {
    let lifts = [
        ("all_n", m.all_n),
        ("no_wake_memory_n", m.no_wake_memory_n),
        ("no_camber_n", m.no_camber_n),
        ("no_friction_n", m.no_friction_n),
        ("no_actuator_n", m.no_actuator_n),
        ("no_span_correction_n", m.no_span_correction_n),
        ("no_induced_inflow_n", m.no_induced_inflow_n),
    ];
    let mut out = serde_json::Map::new();
    for (name, v) in lifts {
        if !v.is_finite() {
            return Err(Error::invalid(
                format!("result.mechanisms.{name}"),
                format!("{v} is not a finite lift in N"),
            ));
        }
        out.insert(name.into(), v.into());
    }
    for (name, v) in [
        ("commanded_amplitude_rad", m.commanded_amplitude_rad),
        ("achieved_amplitude_rad", m.achieved_amplitude_rad),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::invalid(
                format!("result.mechanisms.{name}"),
                format!("{v} is not an amplitude (finite, >= 0 rad)"),
            ));
        }
        out.insert(name.into(), v.into());
    }
    if !(0.0..=1.0).contains(&m.saturation_fraction) {
        return Err(Error::invalid(
            "result.mechanisms.saturation_fraction",
            format!("{} is outside [0, 1]", m.saturation_fraction),
        ));
    }
    out.insert("saturation_fraction".into(), m.saturation_fraction.into());
    Ok(serde_json::Value::Object(out))
}

/// Validate a wire request into the store's row (nothing is written here).
pub fn delivered_from_wire(r: &v1::RecordTransferRequest) -> Result<DeliveredTransfer> {
    if r.agent_id.is_empty() || r.agent_id.len() > 200 {
        return Err(Error::invalid("agent_id", "must be 1 to 200 bytes long"));
    }
    if r.job_id <= 0 {
        return Err(Error::invalid(
            "job_id",
            format!("{} is not a job id (> 0)", r.job_id),
        ));
    }
    if r.wing_json.is_empty() {
        return Err(Error::invalid("wing_json", "the wing as built is required"));
    }
    let wing = wing::Wing::from_json(&r.wing_json).map_err(|e| match e {
        wing::Error::Invalid { field, reason } => {
            Error::invalid(format!("wing_json.{field}"), reason)
        }
        other => Error::invalid("wing_json", other.to_string()),
    })?;
    let result = r
        .result
        .as_ref()
        .ok_or_else(|| Error::invalid("result", "a transfer carries its measured result"))?;
    let stroke = flapfarm_proto::bench::stroke_from_spec(r.stroke.as_ref())
        .map_err(|e| Error::invalid("stroke", e.to_string()))?;
    let c_ms = wing::metrics::wing_c_ms(
        &wing,
        wing::metrics::PAPER_B_MAX,
        wing::metrics::PAPER_S_MAX_M,
    )?;
    if result.per_cycle_lift_n.len() != result.cycles as usize {
        return Err(Error::invalid(
            "result.per_cycle_lift_n",
            format!(
                "{} values for {} cycles",
                result.per_cycle_lift_n.len(),
                result.cycles
            ),
        ));
    }
    if result.rig.is_empty() {
        return Err(Error::invalid("result.rig", "the rig's name is required"));
    }
    Ok(DeliveredTransfer {
        agent_id: r.agent_id.clone(),
        agent_job_id: r.job_id,
        source: r.campaign.as_ref().map(|c| JobKey {
            campaign: CampaignId(c.campaign_id),
            generation: c.generation,
            index: c.index,
        }),
        design_wing: serde_json::to_value(&wing)
            .map_err(|e| Error::invalid("wing_json", e.to_string()))?,
        label: r.label.clone(),
        sim_lift_mean_n: r.sim_lift_n,
        c_ms: Some(c_ms),
        rig: result.rig.clone(),
        stroke: serde_json::to_value(stroke)
            .map_err(|e| Error::invalid("stroke", e.to_string()))?,
        cycles: result.cycles,
        per_cycle_lift_n: result.per_cycle_lift_n.clone(),
        drive_power_mean_w: result.drive_power_mean_w,
        mechanisms: result
            .mechanisms
            .as_ref()
            .map(mechanisms_from_wire)
            .transpose()?,
        result: TransferResult {
            lift_mean_n: result.lift_mean_n,
            lift_sd_n: result.lift_sd_n,
            artefact_path: result.artefact_path.clone(),
            artefact_sha256: result.artefact_sha256.clone(),
            emulated: result.emulated,
        },
    })
}

#[tonic::async_trait]
impl TransferService for TransferSvc {
    #[tracing::instrument(skip_all, err, fields(agent = %req.get_ref().agent_id, job = req.get_ref().job_id))]
    async fn record_transfer(
        &self,
        req: Request<v1::RecordTransferRequest>,
    ) -> Result<Response<v1::RecordTransferResponse>, Status> {
        let t = delivered_from_wire(req.get_ref())?;
        let (id, created) = self.0.record_delivered_transfer(&t).await?;
        if created {
            let detail = serde_json::json!({
                "transfer_id": id.0,
                "agent_id": t.agent_id,
                "job_id": t.agent_job_id,
                "emulated": t.result.emulated,
                "lift_mean_n": t.result.lift_mean_n,
            });
            // The transfer is stored; a failed log line must not make the agent retry.
            if let Err(e) = self
                .0
                .log_event(
                    t.source.map(|k| k.campaign),
                    &format!("bench-agent:{}", t.agent_id),
                    "transfer.recorded",
                    &detail,
                )
                .await
            {
                tracing::warn!(error = %e, "transfer stored but its event was not logged");
            }
        }
        Ok(Response::new(v1::RecordTransferResponse {
            transfer_id: id.0,
            created,
        }))
    }

    async fn list_transfers(
        &self,
        req: Request<v1::ListTransfersRequest>,
    ) -> Result<Response<v1::ListTransfersResponse>, Status> {
        let r = req.get_ref();
        let limit = match r.limit {
            0 => DEFAULT_LIMIT,
            n if n > MAX_LIMIT => {
                return Err(Error::invalid("limit", format!("{n} exceeds {MAX_LIMIT}")).into());
            }
            n => n,
        };
        let rows = self
            .0
            .list_transfers(r.campaign_id.map(CampaignId), limit)
            .await?;
        let transfers = rows
            .into_iter()
            .map(|t| v1::Transfer {
                transfer_id: t.id.0,
                agent_id: t.agent_id.unwrap_or_default(),
                job_id: t.agent_job_id.unwrap_or(0),
                campaign: t.source.map(|k| v1::CampaignDesign {
                    campaign_id: k.campaign.0,
                    generation: k.generation,
                    index: k.index,
                }),
                rig: t.rig,
                status: t.status.as_str().to_string(),
                emulated: t.emulated.unwrap_or(false),
                sim_lift_n: t.sim_lift_mean_n,
                lift_mean_n: t.lift_mean_n,
                lift_sd_n: t.lift_sd_n,
                c_ms: t.c_ms,
                str: t.str_gap,
                artefact_path: t.artefact_path.unwrap_or_default(),
                artefact_sha256: t.artefact_sha256.unwrap_or_default(),
                label: t.label.unwrap_or_default(),
                measured_at: t.measured_at.unwrap_or_default(),
            })
            .collect();
        Ok(Response::new(v1::ListTransfersResponse { transfers }))
    }
}
