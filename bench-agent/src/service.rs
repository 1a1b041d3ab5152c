//! `flapfarm.v1.BenchService`: thin tonic handlers over [`Agent`], the wire form of
//! jobs and build sheets, and the one mapping from the crate's [`Error`] to gRPC
//! statuses (every status carries the error's sentence).

use std::pin::Pin;

use flapfarm_proto::v1;
use flapfarm_proto::v1::bench_service_server::BenchService;
use tokio_stream::Stream;
use tonic::{Code, Request, Response, Status};

use crate::agent::{ACTOR_CLIENT, ACTOR_OPERATOR, Agent};
use crate::error::Error;
use crate::jobdb::{EventRow, JobRow, ResultRow};
use crate::jobs::{Action, JobState};

/// Default and largest page of ListJobs.
const DEFAULT_LIMIT: u32 = 100;
const MAX_LIMIT: u32 = 10_000;

/// The gRPC code of an error (the message is always the error's sentence).
///
/// The variant is chosen where the error is made, and says whose fault it is: the
/// request's (INVALID_ARGUMENT, NOT_FOUND), the job's or the rig's state
/// (FAILED_PRECONDITION), a dependency that can come back (UNAVAILABLE), or the agent
/// itself (INTERNAL).
pub fn code_of(e: &Error) -> Code {
    match e {
        Error::Invalid { .. } | Error::Wing(_) => Code::InvalidArgument,
        Error::NotFound { .. } => Code::NotFound,
        Error::Limit { .. } | Error::State { .. } => Code::FailedPrecondition,
        Error::Unavailable { .. } => Code::Unavailable,
        Error::Rpc { status, .. } => match status.code() {
            Code::NotFound => Code::NotFound,
            Code::InvalidArgument => Code::InvalidArgument,
            Code::PermissionDenied | Code::Unauthenticated => Code::FailedPrecondition,
            _ => Code::Unavailable,
        },
        Error::Database { cause, .. } => database_code(cause),
        // A request never carries configuration: a bad field here is the agent's own
        // config, which the caller cannot fix.
        Error::Config { .. } => Code::Internal,
        // The rig's and the run's failures end a job (its state and reason say so); if
        // one reaches a handler, the agent failed to turn it into that.
        Error::Aborted
        | Error::SensorLost { .. }
        | Error::SensorSaturated { .. }
        | Error::SensorGarbage { .. }
        | Error::ForceLimit { .. }
        | Error::Controller(_)
        | Error::ControllerTimeout(_)
        | Error::Signal(_)
        | Error::Calibration { .. }
        | Error::Archive { .. }
        | Error::Io { .. } => Code::Internal,
        Error::StateDb { .. } | Error::Migrate(_) | Error::Internal { .. } => Code::Internal,
    }
}

/// SQLite's primary result codes for a database that is there but cannot be used right
/// now: BUSY, LOCKED (another connection or process holds it), IOERR, CANTOPEN.
const SQLITE_UNREACHABLE: [i64; 4] = [5, 6, 10, 14];

/// UNAVAILABLE when the job database could not be reached (pool closed or exhausted,
/// the file locked or unreadable), since a retry can succeed; INTERNAL for everything
/// else (a violated constraint, a statement or a row the agent got wrong), since the
/// agent wrote the statement and a retry will fail the same way.
fn database_code(cause: &sqlx::Error) -> Code {
    match cause {
        sqlx::Error::PoolTimedOut | sqlx::Error::PoolClosed | sqlx::Error::Io(_) => {
            Code::Unavailable
        }
        sqlx::Error::Database(db) => {
            let primary = db
                .code()
                .and_then(|c| c.parse::<i64>().ok())
                .map(|c| c & 0xff);
            if primary.is_some_and(|c| SQLITE_UNREACHABLE.contains(&c)) {
                Code::Unavailable
            } else {
                Code::Internal
            }
        }
        _ => Code::Internal,
    }
}

impl From<Error> for Status {
    fn from(e: Error) -> Self {
        Status::new(code_of(&e), e.to_string())
    }
}

/// A stored result on the wire.
pub fn result_to_wire(r: &ResultRow) -> v1::BenchResult {
    v1::BenchResult {
        lift_mean_n: r.lift_mean_n,
        lift_sd_n: r.lift_sd_n,
        per_cycle_lift_n: r.per_cycle_lift_n.clone(),
        drive_power_mean_w: r.drive_power_mean_w,
        cycles: r.cycles,
        artefact_path: r.artefact_path.clone(),
        artefact_sha256: r.artefact_sha256.clone(),
        emulated: r.emulated,
        rig: r.rig.clone(),
        measured_unix_ms: r.measured_unix_ms,
        bias_ft: r.bias_ft.to_vec(),
        mechanisms: r.mechanisms.as_ref().map(mechanisms_to_wire),
    }
}

/// The emulated rig's breakdown on the wire.
fn mechanisms_to_wire(m: &crate::rig::emulated::MechanismBreakdown) -> v1::EmulatedMechanisms {
    v1::EmulatedMechanisms {
        all_n: m.all_n,
        no_wake_memory_n: m.no_wake_memory_n,
        no_camber_n: m.no_camber_n,
        no_friction_n: m.no_friction_n,
        no_actuator_n: m.no_actuator_n,
        no_span_correction_n: m.no_span_correction_n,
        no_induced_inflow_n: m.no_induced_inflow_n,
        commanded_amplitude_rad: m.commanded_amplitude_rad,
        achieved_amplitude_rad: m.achieved_amplitude_rad,
        saturation_fraction: m.saturation_fraction,
    }
}

/// A job on the wire (with `events` when given).
pub fn job_to_wire(agent: &Agent, j: &JobRow, events: &[EventRow]) -> v1::BenchJob {
    let stroke = j
        .stroke()
        .ok()
        .and_then(|s| flapfarm_proto::bench::stroke_to_spec(&s));
    let progress = if j.state == JobState::Running {
        agent.progress(j.id).map(|p| v1::RunProgress {
            phase: p.phase.to_string(),
            cycles_done: p.done,
            cycles_total: p.total,
        })
    } else {
        None
    };
    v1::BenchJob {
        job_id: j.id,
        agent_id: agent.config().agent_id.clone(),
        state: j.state.to_wire().into(),
        reason: j.reason.clone().unwrap_or_default(),
        campaign: j.design.map(|d| v1::CampaignDesign {
            campaign_id: d.campaign_id,
            generation: d.generation,
            index: d.index,
        }),
        wing_json: j.wing_json.clone(),
        label: j.label.clone(),
        stroke,
        cycles: j.cycles,
        sim_lift_n: j.sim_lift_n,
        sim_lift_source: j.sim_lift_source.clone(),
        c_ms: j.c_ms,
        client_key: j.client_key.clone().unwrap_or_default(),
        mounted: j.mounted,
        progress,
        result: j.result.as_ref().map(result_to_wire),
        transfer_id: j.outbox.as_ref().and_then(|o| o.transfer_id).unwrap_or(0),
        delivery_attempts: j.outbox.as_ref().map_or(0, |o| o.attempts),
        last_delivery_error: j
            .outbox
            .as_ref()
            .and_then(|o| o.last_error.clone())
            .unwrap_or_default(),
        created_unix_ms: j.created_unix_ms,
        updated_unix_ms: j.updated_unix_ms,
        events: events
            .iter()
            .map(|e| v1::JobEvent {
                at_unix_ms: e.at_unix_ms,
                state: e.state.to_wire().into(),
                kind: e.kind.clone(),
                actor: e.actor.clone(),
                detail: e.detail.clone(),
            })
            .collect(),
    }
}

/// The file name `sheet` (the operator CLI) writes a job's 1:1 template under.
pub fn template_file_name(job_id: i64) -> String {
    format!("job-{job_id}-template.svg")
}

/// The build sheet of a job's wing on the wire, titled with the job's label when the
/// wing itself has none (a campaign design), and naming the template file as the
/// operator CLI writes it.
pub fn sheet_to_wire(job_id: i64, label: &str, wing: &wing::Wing) -> Result<v1::BuildSheet, Error> {
    let mut s = wing::fabrication::build_sheet(wing).map_err(|e| Error::State {
        reason: format!("the wing cannot be built from the catalogue: {e}"),
    })?;
    if s.label.is_empty() {
        s.label = label.to_string();
    }
    Ok(v1::BuildSheet {
        job_id,
        label: s.label.clone(),
        spar_length_m: s.spar_length_m,
        spar_diameter_m: s.spar_diameter_m,
        ribs: s
            .ribs
            .iter()
            .map(|r| v1::Rib {
                blade: u32::try_from(r.blade).unwrap_or(u32::MAX),
                position_m: r.position_m,
                length_m: r.length_m,
                wire: r.wire.map(|w| v1::RibWire {
                    diameter_m: w.diameter_m,
                    spring_length_m: w.spring_length_m,
                    stiffness_nm_per_rad: w.stiffness_nm_per_rad,
                    design_stiffness_nm_per_rad: w.design_stiffness_nm_per_rad,
                }),
                stiffener_length_m: r.stiffener_length_m,
                ballast_kg: r.ballast_kg,
                blade_start_m: r.blade_start_m,
                blade_end_m: r.blade_end_m,
            })
            .collect(),
        estimated_mass_kg: s.estimated_mass_kg,
        design_mass_kg: s.design_mass_kg,
        notes: s.notes.clone(),
        markdown: s.to_markdown_naming(&template_file_name(job_id)),
        svg: s.to_svg(),
        root_offset_m: s.root_offset_m,
    })
}

/// `flapfarm.v1.BenchService` over an [`Agent`].
#[derive(Clone)]
pub struct BenchSvc(pub Agent);

impl BenchSvc {
    async fn full_job(&self, id: i64) -> Result<v1::BenchJob, Error> {
        let j = self.0.jobdb().get(id).await?;
        let ev = self.0.jobdb().events(id).await?;
        Ok(job_to_wire(&self.0, &j, &ev))
    }
}

/// Who made a request, for the event log: the token's `name/role` when the server
/// checks tokens, else `fallback` (`client`, `operator`).
fn actor_of<T>(req: &Request<T>, fallback: &str) -> String {
    let c = flapfarm_rpc::security::caller(req);
    match c.role {
        Some(_) => c.actor(),
        None => fallback.to_string(),
    }
}

fn job_id(id: i64) -> Result<i64, Status> {
    if id <= 0 {
        return Err(Error::Invalid {
            field: "job_id".into(),
            reason: format!("{id} is not a job id (> 0)"),
        }
        .into());
    }
    Ok(id)
}

#[tonic::async_trait]
impl BenchService for BenchSvc {
    #[tracing::instrument(skip_all, err)]
    async fn submit_job(
        &self,
        req: Request<v1::SubmitJobRequest>,
    ) -> Result<Response<v1::BenchJob>, Status> {
        let job = self
            .0
            .submit(req.get_ref(), &actor_of(&req, ACTOR_CLIENT))
            .await?;
        Ok(Response::new(self.full_job(job.id).await?))
    }

    async fn get_job(
        &self,
        req: Request<v1::GetJobRequest>,
    ) -> Result<Response<v1::BenchJob>, Status> {
        let id = job_id(req.get_ref().job_id)?;
        Ok(Response::new(self.full_job(id).await?))
    }

    async fn list_jobs(
        &self,
        req: Request<v1::ListJobsRequest>,
    ) -> Result<Response<v1::ListJobsResponse>, Status> {
        let r = req.get_ref();
        let limit = match r.limit {
            0 => DEFAULT_LIMIT,
            n if n > MAX_LIMIT => {
                return Err(Error::Invalid {
                    field: "limit".into(),
                    reason: format!("{n} exceeds {MAX_LIMIT}"),
                }
                .into());
            }
            n => n,
        };
        let mut states = Vec::with_capacity(r.states.len());
        for &s in &r.states {
            states.push(JobState::from_wire(s).ok_or_else(|| {
                Status::from(Error::Invalid {
                    field: "states".into(),
                    reason: format!("{s} is not a job state (1..9)"),
                })
            })?);
        }
        let jobs = self.0.jobdb().list(&states, limit).await?;
        Ok(Response::new(v1::ListJobsResponse {
            jobs: jobs.iter().map(|j| job_to_wire(&self.0, j, &[])).collect(),
        }))
    }

    type WatchJobStream = Pin<Box<dyn Stream<Item = Result<v1::BenchJob, Status>> + Send>>;

    async fn watch_job(
        &self,
        req: Request<v1::WatchJobRequest>,
    ) -> Result<Response<Self::WatchJobStream>, Status> {
        let id = job_id(req.get_ref().job_id)?;
        // Subscribe before the first read, so no change between them is missed.
        let mut changes = self.0.subscribe();
        let first = self.full_job(id).await?;
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        let svc = self.clone();
        tokio::spawn(async move {
            let mut last = first;
            let done = JobState::from_wire(last.state).is_none_or(|s| s.is_terminal());
            if tx.send(Ok(last.clone())).await.is_err() || done {
                return;
            }
            loop {
                match changes.recv().await {
                    Ok(changed) if changed != id => continue,
                    Ok(_) | Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {}
                    Err(tokio::sync::broadcast::error::RecvError::Closed) => return,
                }
                let now = match svc.full_job(id).await {
                    Ok(j) => j,
                    Err(e) => {
                        let _ = tx.send(Err(e.into())).await;
                        return;
                    }
                };
                if now == last {
                    continue;
                }
                let done = JobState::from_wire(now.state).is_none_or(|s| s.is_terminal());
                if tx.send(Ok(now.clone())).await.is_err() || done {
                    return;
                }
                last = now;
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }

    #[tracing::instrument(skip_all, err, fields(job = req.get_ref().job_id))]
    async fn cancel_job(
        &self,
        req: Request<v1::CancelJobRequest>,
    ) -> Result<Response<v1::BenchJob>, Status> {
        let id = job_id(req.get_ref().job_id)?;
        self.0
            .cancel(id, &req.get_ref().reason, &actor_of(&req, ACTOR_CLIENT))
            .await?;
        Ok(Response::new(self.full_job(id).await?))
    }

    #[tracing::instrument(skip_all, err, fields(job = req.get_ref().job_id, action = req.get_ref().action))]
    async fn operator_step(
        &self,
        req: Request<v1::OperatorStepRequest>,
    ) -> Result<Response<v1::BenchJob>, Status> {
        let r = req.get_ref();
        let id = job_id(r.job_id)?;
        let action = Action::from_wire(r.action)?;
        self.0
            .step(id, action, &r.note, &actor_of(&req, ACTOR_OPERATOR))
            .await?;
        Ok(Response::new(self.full_job(id).await?))
    }

    async fn get_build_sheet(
        &self,
        req: Request<v1::GetBuildSheetRequest>,
    ) -> Result<Response<v1::BuildSheet>, Status> {
        let id = job_id(req.get_ref().job_id)?;
        let job = self.0.jobdb().get(id).await?;
        let wing = job.wing()?;
        Ok(Response::new(sheet_to_wire(id, &job.label, &wing)?))
    }

    async fn get_rig_status(
        &self,
        _req: Request<v1::GetRigStatusRequest>,
    ) -> Result<Response<v1::RigStatus>, Status> {
        let a = &self.0;
        let info = a.rig_info();
        let l = a.limits();
        let active = a.jobdb().active().await?;
        let running = a.running_job();
        let (pending, last_error) = a.jobdb().outbox_summary().await?;
        Ok(Response::new(v1::RigStatus {
            agent_id: a.config().agent_id.clone(),
            rig: info.name.clone(),
            emulated: info.emulated,
            sample_rate_hz: info.sample_rate_hz,
            limits: Some(v1::RigLimitsInfo {
                max_amplitude_deg: l.max_amplitude_rad.to_degrees(),
                max_frequency_hz: l.max_frequency_hz,
                max_span_m: l.max_span_m,
                max_force_n: l.max_force_n,
                max_cycles: l.max_cycles,
            }),
            active_job_id: active.map_or(0, |j| j.id),
            running: running.is_some(),
            progress: running
                .and_then(|id| a.progress(id))
                .map(|p| v1::RunProgress {
                    phase: p.phase.to_string(),
                    cycles_done: p.done,
                    cycles_total: p.total,
                }),
            auto_operator: a.config().auto_operator,
            queued_jobs: a.jobdb().count(JobState::Queued).await?,
            outbox_pending: pending,
            last_delivery_error: last_error.unwrap_or_default(),
            coordinator: a
                .coordinator()
                .map(|c| c.url().to_string())
                .unwrap_or_default(),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn database(cause: sqlx::Error) -> Error {
        Error::Database {
            op: "testing",
            cause,
        }
    }

    #[test]
    fn the_callers_faults_and_the_agents_own_get_different_codes() {
        let invalid = Error::Invalid {
            field: "label".into(),
            reason: "too long".into(),
        };
        assert_eq!(code_of(&invalid), Code::InvalidArgument);
        let state = Error::State {
            reason: "job 1 is QUEUED".into(),
        };
        assert_eq!(code_of(&state), Code::FailedPrecondition);
        assert_eq!(
            code_of(&Error::internal("the measurement task panicked")),
            Code::Internal
        );
        assert_eq!(
            code_of(&Error::config("measure.tare_s", "out of range")),
            Code::Internal
        );
        assert_eq!(
            code_of(&database(sqlx::Error::PoolClosed)),
            Code::Unavailable
        );
        assert_eq!(
            code_of(&database(sqlx::Error::PoolTimedOut)),
            Code::Unavailable
        );
        assert_eq!(code_of(&database(sqlx::Error::RowNotFound)), Code::Internal);
    }

    #[tokio::test]
    async fn a_violated_constraint_is_internal() {
        let pool = sqlx::SqlitePool::connect("sqlite::memory:")
            .await
            .expect("in-memory sqlite");
        sqlx::query("CREATE TABLE t (k TEXT UNIQUE)")
            .execute(&pool)
            .await
            .expect("create");
        sqlx::query("INSERT INTO t VALUES ('a')")
            .execute(&pool)
            .await
            .expect("first insert");
        let cause = sqlx::query("INSERT INTO t VALUES ('a')")
            .execute(&pool)
            .await
            .expect_err("a duplicate key");
        assert_eq!(code_of(&database(cause)), Code::Internal);
    }
}
