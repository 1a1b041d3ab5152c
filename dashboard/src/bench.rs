//! The bench page: each bench-agent's rig state and its jobs by state with their
//! history, read over gRPC (`BenchService`); the operator's steps (built, mounted,
//! start, abort, remeasure) forwarded to the agent; and "submit to bench" from a
//! design card, for a caller with the operator role.
//!
//! The dashboard calls each agent with its own credentials (the TLS CA and token file
//! of its `--agent-*` options, through flapfarm-rpc's [`ClientSecurity`]); the browser's
//! caller is checked here (role `operator`, see [`crate::access`]) and logged; a step
//! also carries it in its note, so the agent's job history says who pressed the button.
//!
//! A design is submitted as `flapfarm transfer submit` submits it: by campaign reference
//! (the agent reads wing, C_MS and L_S from the coordinator's store), on the campaign's
//! simulated stroke and cycles, under the design's client key
//! ([`flapfarm_proto::bench::campaign_job`]), so a double click, a second operator or a
//! later `flapfarm transfer submit` of the same design gets the job already created.

use std::time::Duration;

use axum::extract::rejection::JsonRejection;
use axum::extract::{Path, State};
use axum::{Extension, Json};
use flapfarm_proto::v1::bench_service_client::BenchServiceClient;
use flapfarm_proto::v1::{self, BenchJob};
use flapfarm_rpc::security::{Caller, ClientSecurity, ClientSecurityArgs, TokenInterceptor};
use serde::Deserialize;
use serde_json::{Value, json};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

use crate::AppState;
use crate::error::{Error, Result};
use store::CampaignId;

/// Jobs listed per agent (newest first).
pub const JOBS_PER_AGENT: u32 = 200;

/// A bench-agent the dashboard shows.
#[derive(Debug, Clone)]
pub struct AgentLink {
    /// Its gRPC address, `http://HOST:PORT` (or `https://` with a CA).
    pub url: String,
    /// The TLS and token settings the dashboard calls it with.
    pub security: ClientSecurityArgs,
}

type AgentClient = BenchServiceClient<InterceptedService<Channel, TokenInterceptor>>;

impl AgentLink {
    /// An agent at `url` called with `security`.
    pub fn new(url: impl Into<String>, security: ClientSecurityArgs) -> AgentLink {
        AgentLink {
            url: url.into(),
            security,
        }
    }

    async fn connect(&self) -> Result<AgentClient> {
        let unreachable = |message: String| Error::Agent {
            agent: self.url.clone(),
            message,
            status: http::StatusCode::BAD_GATEWAY,
        };
        let security = ClientSecurity::load(&self.security, &self.url)
            .map_err(|e| unreachable(e.to_string()))?;
        let endpoint = security
            .endpoint(&self.url)
            .map_err(|e| unreachable(e.to_string()))?
            .connect_timeout(Duration::from_secs(3))
            .timeout(Duration::from_secs(10));
        let token = security
            .interceptor()
            .map_err(|e| unreachable(e.to_string()))?;
        let channel = endpoint
            .connect()
            .await
            .map_err(|e| unreachable(format!("cannot be reached: {e}")))?;
        Ok(BenchServiceClient::with_interceptor(channel, token))
    }
}

/// `GET /api/bench`: every agent's rig status and jobs (an unreachable agent is listed
/// with its error, the others still show).
pub async fn overview(State(d): State<AppState>) -> Result<Json<Value>> {
    let mut agents = Vec::with_capacity(d.agents.len());
    for (i, a) in d.agents.iter().enumerate() {
        agents.push(match agent_view(a).await {
            Ok(v) => json!({ "index": i, "url": a.url, "status": v.0, "jobs": v.1 }),
            Err(e) => json!({ "index": i, "url": a.url, "error": e.to_string() }),
        });
    }
    Ok(Json(json!({ "agents": agents })))
}

async fn agent_view(a: &AgentLink) -> Result<(Value, Vec<Value>)> {
    let mut c = a.connect().await?;
    let status = c
        .get_rig_status(v1::GetRigStatusRequest {})
        .await
        .map_err(|s| Error::agent(&a.url, &s))?
        .into_inner();
    let jobs = c
        .list_jobs(v1::ListJobsRequest {
            states: Vec::new(),
            limit: JOBS_PER_AGENT,
        })
        .await
        .map_err(|s| Error::agent(&a.url, &s))?
        .into_inner()
        .jobs;
    let mut views = Vec::with_capacity(jobs.len());
    for j in jobs {
        // ListJobs leaves the history out; the active and recent jobs get theirs.
        let full = if is_open(j.state) {
            c.get_job(v1::GetJobRequest { job_id: j.job_id })
                .await
                .map(|r| r.into_inner())
                .unwrap_or(j)
        } else {
            j
        };
        views.push(job_json(&full));
    }
    Ok((rig_json(&status), views))
}

fn is_open(state: i32) -> bool {
    matches!(
        v1::JobState::try_from(state),
        Ok(v1::JobState::Queued
            | v1::JobState::AwaitingBuild
            | v1::JobState::AwaitingMount
            | v1::JobState::Running
            | v1::JobState::Measured)
    )
}

/// `queued`, `awaiting_build`, ... for a job state.
pub fn state_name(state: i32) -> String {
    v1::JobState::try_from(state)
        .map(|s| {
            s.as_str_name()
                .trim_start_matches("JOB_STATE_")
                .to_ascii_lowercase()
        })
        .unwrap_or_else(|_| format!("state-{state}"))
}

fn rig_json(s: &v1::RigStatus) -> Value {
    json!({
        "agent_id": s.agent_id,
        "rig": s.rig,
        "emulated": s.emulated,
        "active_job_id": (s.active_job_id > 0).then_some(s.active_job_id),
        "running": s.running,
        "phase": s.progress.as_ref().map(|p| p.phase.clone()),
        "auto_operator": s.auto_operator,
        "queued_jobs": s.queued_jobs,
        "outbox_pending": s.outbox_pending,
        "last_delivery_error": s.last_delivery_error,
        "coordinator": s.coordinator,
    })
}

fn job_json(j: &BenchJob) -> Value {
    json!({
        "job_id": j.job_id,
        "state": state_name(j.state),
        "reason": j.reason,
        "label": j.label,
        "campaign": j.campaign.as_ref().map(|c| json!({
            "campaign_id": c.campaign_id, "generation": c.generation, "index": c.index,
        })),
        "sim_lift_n": j.sim_lift_n,
        "c_ms": j.c_ms,
        "mounted": j.mounted,
        "cycles": j.cycles,
        "lift_mean_n": j.result.as_ref().map(|r| r.lift_mean_n),
        "lift_sd_n": j.result.as_ref().map(|r| r.lift_sd_n),
        "transfer_id": (j.transfer_id > 0).then_some(j.transfer_id),
        "created_unix_ms": j.created_unix_ms,
        "updated_unix_ms": j.updated_unix_ms,
        "events": j.events.iter().map(|e| json!({
            "at_unix_ms": e.at_unix_ms,
            "state": state_name(e.state),
            "kind": e.kind,
            "actor": e.actor,
            "detail": e.detail,
        })).collect::<Vec<_>>(),
    })
}

/// The body of an operator step.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepRequest {
    /// `built`, `mounted`, `start`, `abort` or `remeasure`.
    pub action: String,
    /// A note stored with the step.
    #[serde(default)]
    pub note: String,
}

/// The wire action of a step's name.
pub fn parse_action(action: &str) -> Result<v1::OperatorAction> {
    Ok(match action {
        "built" => v1::OperatorAction::Built,
        "mounted" => v1::OperatorAction::Mounted,
        "start" => v1::OperatorAction::Start,
        "abort" => v1::OperatorAction::Abort,
        "remeasure" => v1::OperatorAction::Remeasure,
        other => {
            return Err(Error::bad(
                "action",
                format!("{other:?} is not one of built, mounted, start, abort, remeasure"),
            ));
        }
    })
}

/// `POST /api/bench/{agent}/jobs/{job}/step` with `{"action": "built", "note": ""}`:
/// the job after the step.
pub async fn step(
    State(d): State<AppState>,
    Path((agent, job)): Path<(usize, i64)>,
    Extension(caller): Extension<Caller>,
    body: std::result::Result<Json<StepRequest>, JsonRejection>,
) -> Result<Json<Value>> {
    let body = json_body(body)?;
    let action = parse_action(&body.action)?;
    let link = agent_link(&d, agent)?;
    let actor = caller.actor();
    let note = if body.note.is_empty() {
        format!("via the dashboard by {actor}")
    } else {
        format!("{} (via the dashboard by {actor})", body.note)
    };
    tracing::info!(%actor, agent = %link.url, job, action = %body.action, "operator step");
    let mut c = link.connect().await?;
    let j = c
        .operator_step(v1::OperatorStepRequest {
            job_id: job,
            action: action as i32,
            note,
        })
        .await
        .map_err(|s| Error::agent(&link.url, &s))?
        .into_inner();
    Ok(Json(job_json(&j)))
}

/// A request body, or a 400 saying what is wrong with it (in the page's one-sentence
/// form, not the framework's plain text).
fn json_body<T>(body: std::result::Result<Json<T>, JsonRejection>) -> Result<T> {
    body.map(|Json(b)| b)
        .map_err(|e| Error::bad("body", e.body_text()))
}

fn agent_link(d: &AppState, agent: usize) -> Result<&AgentLink> {
    d.agents.get(agent).ok_or_else(|| {
        Error::NotFound(format!(
            "bench-agent {agent} (this dashboard has {})",
            d.agents.len()
        ))
    })
}

/// The body of a submission to the bench: one design of a campaign.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubmitRequest {
    /// The campaign.
    pub campaign: i64,
    /// The generation the design was born in.
    pub generation: u32,
    /// Its index in that generation.
    pub index: u32,
}

/// `POST /api/bench/{agent}/jobs` with `{"campaign": 1, "generation": 3, "index": 4}`:
/// the design submitted to the agent as a bench job; the job (the one already created
/// when the design was submitted before, by anyone).
pub async fn submit(
    State(d): State<AppState>,
    Path(agent): Path<usize>,
    Extension(caller): Extension<Caller>,
    body: std::result::Result<Json<SubmitRequest>, JsonRejection>,
) -> Result<Json<Value>> {
    let body = json_body(body)?;
    let link = agent_link(&d, agent)?;
    let req = job_request(&d, &body).await?;
    let actor = caller.actor();
    tracing::info!(
        %actor,
        agent = %link.url,
        campaign = body.campaign,
        generation = body.generation,
        index = body.index,
        client_key = %req.client_key,
        "submit to bench"
    );
    let mut c = link.connect().await?;
    let j = c
        .submit_job(req)
        .await
        .map_err(|s| Error::agent(&link.url, &s))?
        .into_inner();
    Ok(Json(
        json!({ "agent": agent, "url": link.url, "job": job_json(&j) }),
    ))
}

/// The agent's request for a stored, evaluated wing design, measured on its campaign's
/// stroke and cycles.
async fn job_request(d: &AppState, b: &SubmitRequest) -> Result<v1::SubmitJobRequest> {
    let id = CampaignId(b.campaign);
    let design = d.store.design(id, b.generation, b.index).await?;
    if design.status.as_deref() != Some("ok") {
        return Err(Error::bad(
            "design",
            format!(
                "design ({}, {}) has no successful evaluation, so there is no simulated lift                  to compare a measurement with",
                b.generation, b.index
            ),
        ));
    }
    let sim = crate::design::wing_problem(d, id).await?.sim;
    let plan = flapfarm_proto::bench::measure_plan(&sim, None)
        .map_err(|e| Error::bad("campaign", e.to_string()))?;
    Ok(flapfarm_proto::bench::campaign_job(
        b.campaign,
        b.generation,
        b.index,
        "",
        plan,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_parse_and_unknown_ones_are_named() {
        assert_eq!(parse_action("built").unwrap(), v1::OperatorAction::Built);
        assert_eq!(
            parse_action("remeasure").unwrap(),
            v1::OperatorAction::Remeasure
        );
        let e = parse_action("explode").unwrap_err().to_string();
        assert!(e.contains("explode") && e.contains("built"), "{e}");
        assert_eq!(
            state_name(v1::JobState::AwaitingBuild as i32),
            "awaiting_build"
        );
    }
}
