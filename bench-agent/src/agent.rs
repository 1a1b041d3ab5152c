//! The agent's core: the job database, the rig, the scheduler and the runs, behind the gRPC
//! handlers in [`crate::service`].
//!
//! * **One rig, one job.** At most one job holds the rig (AWAITING_BUILD,
//!   AWAITING_MOUNT, RUNNING). After every change [`Agent::advance`] promotes the oldest
//!   QUEUED job when the rig is free and, with `auto_operator`, confirms BUILT, MOUNTED
//!   and START itself. Every mutation runs under one async lock, so two operators'
//!   STARTs cannot both win.
//! * **A run** ([`Agent::spawn_run`]): `Rig::measure` in `spawn_blocking` with an
//!   [`AbortFlag`] that ABORT and CancelJob set, then `signal::reduce` and
//!   `archive::write`, then the MEASURED state, the result and its outbox row in one
//!   transaction ([`JobDb::record_measured`]). A rig error (sensor lost, saturated,
//!   garbage, force limit) fails the job with the rig's own sentence.
//! * **Start-up**: a job found RUNNING is marked INTERRUPTED and the actuator is told to
//!   stop (an `actuator_stop` event records the rig's answer).

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use flapfarm_proto::v1;
use tokio::sync::{Notify, broadcast};

use crate::config::AgentConfig;
use crate::coordinator::Coordinator;
use crate::error::Error;
use crate::jobdb::{DesignRef, JobDb, JobRow, NewJob, ResultRow, Transition, now_ms};
use crate::jobs::{self, Action, Effect, JobState};
use crate::rig::{AbortFlag, MeasurePlan, Rig, RigEvent, RigInfo, RigLimits, loads};
use crate::signal::ReduceConfig;

/// Longest accepted label / client key, bytes.
const MAX_TEXT_BYTES: usize = 200;

/// Who made a change (the `actor` of its event).
pub const ACTOR_CLIENT: &str = "client";
/// The operator (gRPC OperatorStep or the CLI).
pub const ACTOR_OPERATOR: &str = "operator";
/// The agent confirming steps itself (emulated rig only).
pub const ACTOR_AUTO: &str = "auto-operator";

/// The running measurement.
#[derive(Debug, Clone)]
struct RunHandle {
    job_id: i64,
    abort: AbortFlag,
    /// How the job ends if the run is aborted: set by CancelJob (CANCELLED) and by a
    /// shutdown (INTERRUPTED); `None` = the operator's ABORT (FAILED).
    end: Option<(JobState, String)>,
}

/// Progress of the running job, for GetJob/WatchJob/GetRigStatus.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Progress {
    /// Phase name.
    pub phase: &'static str,
    /// Cycles measured.
    pub done: u32,
    /// Cycles planned.
    pub total: u32,
}

struct Inner {
    cfg: AgentConfig,
    jobdb: JobDb,
    rig: Arc<Mutex<Box<dyn Rig>>>,
    info: RigInfo,
    limits: RigLimits,
    coordinator: Option<Coordinator>,
    sched: tokio::sync::Mutex<()>,
    run: Mutex<Option<RunHandle>>,
    progress: Mutex<HashMap<i64, Progress>>,
    changes: broadcast::Sender<i64>,
    delivery_wake: Notify,
    reduce: ReduceConfig,
}

/// The agent. Cheap to clone.
#[derive(Clone)]
pub struct Agent {
    inner: Arc<Inner>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Agent {
    /// Open the job database and the rig, recover from a previous crash (RUNNING →
    /// INTERRUPTED, actuator stopped), and promote the next job.
    pub async fn start(cfg: AgentConfig) -> Result<Agent, Error> {
        // auto_operator only with the emulated rig, limits, paths: all in one place.
        cfg.validate()?;
        let jobdb = JobDb::open(&cfg.state_db).await?;
        let rig_cfg = cfg.rig.clone();
        let limits = cfg.limits;
        let rig =
            tokio::task::spawn_blocking(move || crate::rig::open_with_limits(&rig_cfg, limits))
                .await
                .map_err(|e| Error::internal(format!("opening the rig panicked: {e}")))??;
        let info = rig.info();
        std::fs::create_dir_all(&cfg.archive_dir).map_err(|source| {
            Error::io(
                format!("create the archive directory {}", cfg.archive_dir.display()),
                source,
            )
        })?;
        let coordinator = cfg
            .coordinator
            .as_deref()
            .map(|url| Coordinator::new(url, &cfg.coordinator_client.args()))
            .transpose()?;
        let (changes, _) = broadcast::channel(256);
        let agent = Agent {
            inner: Arc::new(Inner {
                cfg,
                jobdb,
                rig: Arc::new(Mutex::new(rig)),
                info,
                limits,
                coordinator,
                sched: tokio::sync::Mutex::new(()),
                run: Mutex::new(None),
                progress: Mutex::new(HashMap::new()),
                changes,
                delivery_wake: Notify::new(),
                reduce: ReduceConfig::default(),
            }),
        };
        agent.recover().await?;
        agent.advance().await?;
        Ok(agent)
    }

    async fn recover(&self) -> Result<(), Error> {
        let ids = self
            .inner
            .jobdb
            .interrupt_running(
                "the agent stopped while this job was running (crash, kill or power loss); \
                 no result was stored",
            )
            .await?;
        // Stop the actuator whatever the job database says: the previous process may have died
        // with the rig moving. Idempotent on every driver.
        let rig = self.inner.rig.clone();
        let stopped = tokio::task::spawn_blocking(move || lock(&rig).stop_actuator())
            .await
            .map_err(|e| Error::internal(format!("stopping the actuator panicked: {e}")))?;
        let detail = match &stopped {
            Ok(()) => "actuator stop issued at agent start: ok".to_string(),
            Err(e) => format!("actuator stop issued at agent start: FAILED: {e}"),
        };
        for id in &ids {
            self.inner
                .jobdb
                .note(*id, "actuator_stop", "agent", &detail)
                .await?;
            tracing::warn!(
                job = id,
                "job was running when the agent stopped: INTERRUPTED; {detail}"
            );
        }
        if let Err(e) = stopped {
            tracing::error!(error = %e, "could not stop the actuator at start");
        }
        Ok(())
    }

    /// The config.
    pub fn config(&self) -> &AgentConfig {
        &self.inner.cfg
    }

    /// The job database.
    pub fn jobdb(&self) -> &JobDb {
        &self.inner.jobdb
    }

    /// The coordinator client, if configured.
    pub fn coordinator(&self) -> Option<&Coordinator> {
        self.inner.coordinator.as_ref()
    }

    /// What the rig is.
    pub fn rig_info(&self) -> &RigInfo {
        &self.inner.info
    }

    /// Subscribe to job changes (the id of each changed job).
    pub fn subscribe(&self) -> broadcast::Receiver<i64> {
        self.inner.changes.subscribe()
    }

    /// Tell watchers job `id` changed.
    pub fn notify(&self, id: i64) {
        let _ = self.inner.changes.send(id);
    }

    /// Wake the delivery task (a result was stored).
    pub fn wake_delivery(&self) {
        self.inner.delivery_wake.notify_one();
    }

    /// Wait until woken by [`Agent::wake_delivery`].
    pub async fn delivery_woken(&self) {
        self.inner.delivery_wake.notified().await;
    }

    /// Progress of a running job.
    pub fn progress(&self, id: i64) -> Option<Progress> {
        lock(&self.inner.progress).get(&id).cloned()
    }

    /// The running job's id, if any.
    pub fn running_job(&self) -> Option<i64> {
        lock(&self.inner.run).as_ref().map(|r| r.job_id)
    }

    fn plan(&self, job: &JobRow) -> Result<MeasurePlan, Error> {
        Ok(MeasurePlan {
            stroke: job.stroke()?,
            cycles: job.cycles,
            settle_cycles: self.inner.cfg.measure.settle_cycles,
            tare_s: self.inner.cfg.measure.tare_s,
            build_seed: u64::try_from(job.id).unwrap_or(0),
        })
    }

    /// Validate, resolve and queue a job for `actor` (who submits: the caller's
    /// `name/role`, or [`ACTOR_CLIENT`]); the stored job (an existing one for a
    /// repeated `client_key`).
    pub async fn submit(&self, req: &v1::SubmitJobRequest, actor: &str) -> Result<JobRow, Error> {
        let client_key = client_key_of(req)?;
        if let Some(key) = &client_key
            && let Some(existing) = self.inner.jobdb.by_client_key(key).await?
        {
            return Ok(existing);
        }
        check_text("label", &req.label)?;
        let stroke = flapfarm_proto::bench::stroke_from_spec(req.stroke.as_ref()).map_err(|e| {
            Error::Invalid {
                field: "stroke".into(),
                reason: e.to_string(),
            }
        })?;
        let cycles = if req.cycles == 0 { 5 } else { req.cycles };
        let design = self.resolve_design(req, stroke, cycles).await?;
        self.check_measurable(&design.wing, stroke, cycles)?;
        let label = job_label(req, &design);
        let warnings = self
            .check_loads(&label, &design.wing, stroke, cycles)
            .await?;
        let new = new_job(client_key, label, design, stroke, cycles, warnings)?;
        self.insert_and_advance(&new, actor).await
    }

    /// Refuse a design whose predicted peak loads exceed the sensor's ranges or the
    /// force limit (and, if configured, the actuator's capacity): it would be built for
    /// nothing. Returns the warnings to keep with the job.
    async fn check_loads(
        &self,
        label: &str,
        wing: &wing::Wing,
        stroke: wing::stroke::Stroke,
        cycles: u32,
    ) -> Result<Vec<String>, Error> {
        let info = &self.inner.info;
        let limits = loads::LoadLimits {
            sensor_range: info.sensor_range,
            max_force_n: self.inner.limits.max_force_n,
            actuator_torque_nm: info.actuator_torque_nm,
            refuse_actuator_overload: self.inner.limits.refuse_actuator_overload,
        };
        let wing = wing.clone();
        let peaks = tokio::task::spawn_blocking(move || loads::predict(&wing, stroke, cycles))
            .await
            .map_err(|e| Error::internal(format!("the load prediction panicked: {e}")))??;
        loads::check(label, &peaks, &limits)
    }

    /// The wing and its L_S, from the coordinator's store or from the request.
    async fn resolve_design(
        &self,
        req: &v1::SubmitJobRequest,
        stroke: wing::stroke::Stroke,
        cycles: u32,
    ) -> Result<SubmittedDesign, Error> {
        match &req.design {
            None => Err(Error::Invalid {
                field: "design".into(),
                reason: "give either campaign (campaign_id, generation, index) or wing_json".into(),
            }),
            Some(v1::submit_job_request::Design::Campaign(c)) => self.campaign_design(c).await,
            Some(v1::submit_job_request::Design::WingJson(text)) => {
                explicit_design(text, req.sim_lift_n, stroke, cycles).await
            }
        }
    }

    /// A campaign design: its wing, C_MS and L_S as the coordinator stored them.
    async fn campaign_design(&self, c: &v1::CampaignDesign) -> Result<SubmittedDesign, Error> {
        if c.campaign_id <= 0 {
            return Err(Error::Invalid {
                field: "campaign.campaign_id".into(),
                reason: format!("{} is not a campaign id (> 0)", c.campaign_id),
            });
        }
        let d = DesignRef {
            campaign_id: c.campaign_id,
            generation: c.generation,
            index: c.index,
        };
        let coord = self
            .inner
            .coordinator
            .as_ref()
            .ok_or_else(|| Error::Unavailable {
                reason: "this agent has no coordinator configured, so it cannot read campaign \
                     designs; submit the wing as wing_json, or set `coordinator` in its config"
                    .into(),
            })?;
        let r = coord.resolve(d).await?;
        let c_ms = match r.c_ms {
            Some(x) => x,
            None => paper_c_ms(&r.wing)?,
        };
        Ok(SubmittedDesign {
            design: Some(d),
            wing: r.wing,
            sim_lift_n: r.sim_lift_n,
            sim_lift_source: "campaign",
            c_ms,
        })
    }

    /// Refuse, before anything is stored, a wing the operator cannot build (the build
    /// sheet is what they work from) or the rig cannot measure.
    fn check_measurable(
        &self,
        wing: &wing::Wing,
        stroke: wing::stroke::Stroke,
        cycles: u32,
    ) -> Result<(), Error> {
        wing::fabrication::build_sheet(wing).map_err(|e| Error::State {
            reason: format!("the wing cannot be built from the catalogue: {e}"),
        })?;
        let plan = MeasurePlan {
            stroke,
            cycles,
            settle_cycles: self.inner.cfg.measure.settle_cycles,
            tare_s: self.inner.cfg.measure.tare_s,
            build_seed: 0,
        };
        plan.validate()?;
        self.inner.limits.check(wing, &plan)
    }

    /// Store `new` (under the scheduler's lock) and, if it is new, let the scheduler
    /// give it the rig; the stored job as it is then.
    async fn insert_and_advance(&self, new: &NewJob, actor: &str) -> Result<JobRow, Error> {
        let (job, created) = {
            let _g = self.inner.sched.lock().await;
            self.inner.jobdb.insert(new, actor).await?
        };
        if created {
            self.notify(job.id);
            self.advance().await?;
            return self.inner.jobdb.get(job.id).await;
        }
        Ok(job)
    }

    /// Promote the next job when the rig is free, and with `auto_operator` confirm the
    /// active job's steps, until nothing changes.
    pub async fn advance(&self) -> Result<(), Error> {
        let _g = self.inner.sched.lock().await;
        self.advance_locked().await
    }

    async fn advance_locked(&self) -> Result<(), Error> {
        loop {
            let active = self.inner.jobdb.active().await?;
            let job = match active {
                Some(j) => j,
                None => match self.inner.jobdb.next_queued().await? {
                    None => return Ok(()),
                    Some(j) => {
                        let j = self
                            .inner
                            .jobdb
                            .transition(
                                j.id,
                                &Transition {
                                    from: &[JobState::Queued],
                                    to: JobState::AwaitingBuild,
                                    kind: "rig_assigned",
                                    actor: "agent",
                                    detail: "the rig is free: build the wing (see its build sheet)",
                                    reason: None,
                                    mounted: Some(false),
                                },
                            )
                            .await?;
                        self.notify(j.id);
                        j
                    }
                },
            };
            if !self.inner.cfg.auto_operator {
                return Ok(());
            }
            let action = match job.state {
                JobState::AwaitingBuild => Action::Built,
                JobState::AwaitingMount if !job.mounted => Action::Mounted,
                JobState::AwaitingMount => Action::Start,
                _ => return Ok(()),
            };
            self.step_locked(&job, action, "", ACTOR_AUTO).await?;
        }
    }

    /// Apply an operator's step.
    pub async fn step(
        &self,
        id: i64,
        action: Action,
        note: &str,
        actor: &str,
    ) -> Result<JobRow, Error> {
        if note.len() > 2000 {
            return Err(Error::Invalid {
                field: "note".into(),
                reason: "at most 2000 bytes".into(),
            });
        }
        {
            let _g = self.inner.sched.lock().await;
            let job = self.inner.jobdb.get(id).await?;
            self.step_locked(&job, action, note, actor).await?;
            self.advance_locked().await?;
        }
        self.inner.jobdb.get(id).await
    }

    async fn step_locked(
        &self,
        job: &JobRow,
        action: Action,
        note: &str,
        actor: &str,
    ) -> Result<(), Error> {
        let effect = jobs::apply(job.state, job.mounted, action)?;
        let id = job.id;
        match effect {
            Effect::Mount => {
                self.inner
                    .jobdb
                    .transition(
                        id,
                        &Transition {
                            from: &[JobState::AwaitingMount],
                            to: JobState::AwaitingMount,
                            kind: action.kind(),
                            actor,
                            detail: note,
                            reason: None,
                            mounted: Some(true),
                        },
                    )
                    .await?;
            }
            Effect::AbortRun => {
                let run = lock(&self.inner.run).clone();
                match run {
                    Some(r) if r.job_id == id => {
                        r.abort.abort();
                        self.inner
                            .jobdb
                            .note(
                                id,
                                action.kind(),
                                actor,
                                "abort requested; stopping the actuator",
                            )
                            .await?;
                    }
                    _ => {
                        return Err(Error::internal(format!(
                            "job {id} is RUNNING in the job database but no run is active"
                        )));
                    }
                }
            }
            Effect::To(JobState::Running) => {
                let plan = self.plan(job)?;
                let wing = job.wing()?;
                if let Err(e) = self.inner.limits.check(&wing, &plan) {
                    let reason = format!("refused at START: {e}");
                    self.inner
                        .jobdb
                        .transition(
                            id,
                            &Transition {
                                from: &[JobState::AwaitingMount],
                                to: JobState::Failed,
                                kind: "refused",
                                actor: "agent",
                                detail: &reason,
                                reason: Some(&reason),
                                mounted: None,
                            },
                        )
                        .await?;
                    self.notify(id);
                    return Err(Error::State {
                        reason: format!("{reason}; job {id} is FAILED"),
                    });
                }
                self.inner
                    .jobdb
                    .transition(
                        id,
                        &Transition {
                            from: &[JobState::AwaitingMount],
                            to: JobState::Running,
                            kind: action.kind(),
                            actor,
                            detail: note,
                            reason: None,
                            mounted: None,
                        },
                    )
                    .await?;
                self.spawn_run(id, wing, plan);
            }
            Effect::To(to) => {
                let from: &[JobState] = match action {
                    Action::Remeasure => &[JobState::Failed, JobState::Interrupted],
                    _ => &[job.state],
                };
                self.inner
                    .jobdb
                    .transition(
                        id,
                        &Transition {
                            from,
                            to,
                            kind: action.kind(),
                            actor,
                            detail: note,
                            reason: None,
                            mounted: Some(false),
                        },
                    )
                    .await?;
            }
        }
        self.notify(id);
        Ok(())
    }

    /// Cancel a job for `actor` (aborting its run if it is RUNNING).
    pub async fn cancel(&self, id: i64, reason: &str, actor: &str) -> Result<JobRow, Error> {
        let reason = if reason.is_empty() {
            "cancelled by a client"
        } else {
            reason
        };
        if reason.len() > 2000 {
            return Err(Error::Invalid {
                field: "reason".into(),
                reason: "at most 2000 bytes".into(),
            });
        }
        {
            let _g = self.inner.sched.lock().await;
            let job = self.inner.jobdb.get(id).await?;
            if jobs::cancel(job.state)? {
                let mut run = lock(&self.inner.run);
                match run.as_mut() {
                    Some(r) if r.job_id == id => {
                        r.end = Some((
                            JobState::Cancelled,
                            format!("{reason} (while running; actuator stopped)"),
                        ));
                        r.abort.abort();
                    }
                    _ => {
                        return Err(Error::internal(format!(
                            "job {id} is RUNNING in the job database but no run is active"
                        )));
                    }
                }
            } else {
                self.inner
                    .jobdb
                    .transition(
                        id,
                        &Transition {
                            from: &[
                                JobState::Queued,
                                JobState::AwaitingBuild,
                                JobState::AwaitingMount,
                            ],
                            to: JobState::Cancelled,
                            kind: "cancelled",
                            actor,
                            detail: reason,
                            reason: Some(reason),
                            mounted: None,
                        },
                    )
                    .await?;
                self.notify(id);
                self.advance_locked().await?;
            }
        }
        self.inner.jobdb.get(id).await
    }

    fn spawn_run(&self, id: i64, wing: wing::Wing, plan: MeasurePlan) {
        let abort = AbortFlag::new();
        *lock(&self.inner.run) = Some(RunHandle {
            job_id: id,
            abort: abort.clone(),
            end: None,
        });
        lock(&self.inner.progress).insert(
            id,
            Progress {
                phase: "starting",
                done: 0,
                total: plan.cycles,
            },
        );
        let agent = self.clone();
        tokio::spawn(async move {
            let outcome = agent.run(id, wing, plan, abort).await;
            if let Err(e) = agent.finish(id, outcome).await {
                tracing::error!(job = id, error = %e, "could not record the end of a run");
            }
        });
    }

    /// Measure, reduce, archive; the result row (nothing is stored here).
    async fn run(
        &self,
        id: i64,
        wing: wing::Wing,
        plan: MeasurePlan,
        abort: AbortFlag,
    ) -> Result<ResultRow, Error> {
        let rig = self.inner.rig.clone();
        let agent = self.clone();
        let (rec, plan, mechanisms) = tokio::task::spawn_blocking(move || {
            let mut progress = |ev: RigEvent| {
                let p = match ev {
                    RigEvent::Taring => Progress {
                        phase: "taring",
                        done: 0,
                        total: plan.cycles,
                    },
                    RigEvent::Settling => Progress {
                        phase: "settling",
                        done: 0,
                        total: plan.cycles,
                    },
                    RigEvent::Cycle { done, of } => Progress {
                        phase: "measuring",
                        done,
                        total: of,
                    },
                    RigEvent::Stopped => Progress {
                        phase: "stopped",
                        done: plan.cycles,
                        total: plan.cycles,
                    },
                };
                lock(&agent.inner.progress).insert(id, p);
                agent.notify(id);
            };
            let rec = lock(&rig).measure(&wing, &plan, &abort, &mut progress)?;
            let mechanisms = lock(&rig).mechanisms(&wing, &plan).unwrap_or_else(|e| {
                // The measurement stands without its breakdown.
                tracing::warn!(job = id, error = %e, "the mechanism breakdown failed");
                None
            });
            Ok::<_, Error>((rec, plan, mechanisms))
        })
        .await
        .map_err(|e| Error::internal(format!("the measurement task panicked: {e}")))??;
        lock(&self.inner.progress).insert(
            id,
            Progress {
                phase: "reducing",
                done: plan.cycles,
                total: plan.cycles,
            },
        );
        self.notify(id);
        let reduce = self.inner.reduce;
        let dir: PathBuf = self.inner.cfg.archive_dir.clone();
        let rig_name = self.inner.info.name.clone();
        tokio::task::spawn_blocking(move || {
            let m = crate::signal::reduce(&rec, &plan.stroke, &reduce)?;
            let name = format!("job-{id}-{}", now_ms());
            let a = crate::archive::write(&dir, &name, &rec)?;
            Ok(ResultRow {
                lift_mean_n: m.lift_mean_n,
                lift_sd_n: m.lift_sd_n,
                per_cycle_lift_n: m.per_cycle_lift_n,
                drive_power_mean_w: m.drive_power_mean_w,
                cycles: m.cycles,
                bias_ft: m.bias_ft,
                artefact_path: a.path.display().to_string(),
                artefact_sha256: a.sha256_hex,
                artefact_bytes: a.bytes,
                emulated: rec.emulated,
                rig: rig_name,
                measured_unix_ms: now_ms(),
                mechanisms,
            })
        })
        .await
        .map_err(|e| Error::internal(format!("the reduction task panicked: {e}")))?
    }

    /// Store the outcome of a run: MEASURED + result + outbox, or FAILED / CANCELLED.
    async fn finish(&self, id: i64, outcome: Result<ResultRow, Error>) -> Result<(), Error> {
        let _g = self.inner.sched.lock().await;
        let handle = lock(&self.inner.run).take();
        lock(&self.inner.progress).remove(&id);
        let end = handle.and_then(|h| h.end);
        let stored = match outcome {
            Ok(r) => {
                let job = self.inner.jobdb.record_measured(id, &r).await;
                if job.is_ok() {
                    self.wake_delivery();
                }
                job.map(|_| ())
            }
            Err(e) => {
                let (to, kind, reason) = match (&e, end) {
                    (Error::Aborted, Some((JobState::Cancelled, why))) => {
                        (JobState::Cancelled, "cancelled", why)
                    }
                    (Error::Aborted, Some((to, why))) => (to, "aborted", why),
                    (Error::Aborted, None) => (
                        JobState::Failed,
                        "aborted",
                        "aborted by the operator; actuator stopped".to_string(),
                    ),
                    (other, _) => (JobState::Failed, "run_failed", other.to_string()),
                };
                tracing::warn!(job = id, %reason, "run ended without a result");
                self.inner
                    .jobdb
                    .transition(
                        id,
                        &Transition {
                            from: &[JobState::Running],
                            to,
                            kind,
                            actor: "rig",
                            detail: &reason,
                            reason: Some(&reason),
                            mounted: None,
                        },
                    )
                    .await
                    .map(|_| ())
            }
        };
        self.notify(id);
        let advanced = self.advance_locked().await;
        stored.and(advanced)
    }

    /// Stop: abort a running measurement (the job ends FAILED, the actuator stops) and
    /// wait up to `grace` for the run to record its end.
    pub async fn shutdown(&self, grace: std::time::Duration) {
        let running = {
            let mut run = lock(&self.inner.run);
            match run.as_mut() {
                Some(r) => {
                    // INTERRUPTED, as a job running when the agent died is at its
                    // next start: the wing is not at fault, and REMEASURE runs it again.
                    r.end = Some((
                        JobState::Interrupted,
                        "the agent was shut down during the run; actuator stopped".into(),
                    ));
                    r.abort.abort();
                    true
                }
                None => false,
            }
        };
        if !running {
            return;
        }
        let deadline = tokio::time::Instant::now() + grace;
        while self.running_job().is_some() && tokio::time::Instant::now() < deadline {
            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        }
    }

    /// The limits jobs are checked against.
    pub fn limits(&self) -> &RigLimits {
        &self.inner.limits
    }
}

/// A submitted job's design, resolved: where the wing and its L_S come from.
#[derive(Debug, Clone)]
struct SubmittedDesign {
    /// The campaign design, for a campaign job.
    design: Option<DesignRef>,
    /// The wing to build and measure.
    wing: wing::Wing,
    /// L_S, N.
    sim_lift_n: f64,
    /// `campaign`, `given` or `simulated`.
    sim_lift_source: &'static str,
    /// C_MS.
    c_ms: f64,
}

/// A request's idempotency key (`None` when empty), at most [`MAX_TEXT_BYTES`].
fn client_key_of(req: &v1::SubmitJobRequest) -> Result<Option<String>, Error> {
    check_text("client_key", &req.client_key)?;
    Ok(Some(req.client_key.clone()).filter(|k| !k.is_empty()))
}

/// INVALID_ARGUMENT naming `field` if `text` is longer than [`MAX_TEXT_BYTES`].
fn check_text(field: &str, text: &str) -> Result<(), Error> {
    if text.len() > MAX_TEXT_BYTES {
        return Err(Error::Invalid {
            field: field.into(),
            reason: format!("{} bytes is longer than {MAX_TEXT_BYTES}", text.len()),
        });
    }
    Ok(())
}

/// An explicit wing: validated, with the L_S the request gives or, without one, the
/// simulator's on this stroke.
async fn explicit_design(
    text: &str,
    sim_lift_n: Option<f64>,
    stroke: wing::stroke::Stroke,
    cycles: u32,
) -> Result<SubmittedDesign, Error> {
    let wing = wing::Wing::from_json(text).map_err(|e| match e {
        wing::Error::Invalid { field, reason } => Error::Invalid {
            field: format!("wing_json.{field}"),
            reason,
        },
        other => Error::Invalid {
            field: "wing_json".into(),
            reason: other.to_string(),
        },
    })?;
    let c_ms = paper_c_ms(&wing)?;
    let (sim_lift_n, sim_lift_source) = match sim_lift_n {
        Some(l) if l.is_finite() => (l, "given"),
        Some(l) => {
            return Err(Error::Invalid {
                field: "sim_lift_n".into(),
                reason: format!("{l} is not a finite lift in N"),
            });
        }
        None => (simulate_lift(&wing, stroke, cycles).await?, "simulated"),
    };
    Ok(SubmittedDesign {
        design: None,
        wing,
        sim_lift_n,
        sim_lift_source,
        c_ms,
    })
}

/// The operator's name for a job: the request's label, else the wing's, else the
/// campaign design's `campaign/generation/index`.
fn job_label(req: &v1::SubmitJobRequest, d: &SubmittedDesign) -> String {
    if !req.label.is_empty() {
        req.label.clone()
    } else if !d.wing.label.is_empty() {
        d.wing.label.clone()
    } else if let Some(c) = d.design {
        format!("{}/{}/{}", c.campaign_id, c.generation, c.index)
    } else {
        "wing".into()
    }
}

/// The row to insert for a checked request.
fn new_job(
    client_key: Option<String>,
    label: String,
    d: SubmittedDesign,
    stroke: wing::stroke::Stroke,
    cycles: u32,
    warnings: Vec<String>,
) -> Result<NewJob, Error> {
    Ok(NewJob {
        client_key,
        design: d.design,
        label,
        wing_json: serde_json::to_string(&d.wing)
            .map_err(|e| Error::internal(format!("encoding the wing: {e}")))?,
        stroke_json: serde_json::to_string(&stroke)
            .map_err(|e| Error::internal(format!("encoding the stroke: {e}")))?,
        cycles,
        sim_lift_n: d.sim_lift_n,
        sim_lift_source: d.sim_lift_source,
        c_ms: d.c_ms,
        warnings,
    })
}

/// C_MS with the paper's normalisers (B_max = 6, S_max = 0.526 m).
pub fn paper_c_ms(wing: &wing::Wing) -> Result<f64, Error> {
    Ok(wing::metrics::wing_c_ms(
        wing,
        wing::metrics::PAPER_B_MAX,
        wing::metrics::PAPER_S_MAX_M,
    )?)
}

/// L_S of an explicit wing: the wing crate's default engine on this stroke, the
/// default warm-up and `cycles` measured cycles.
async fn simulate_lift(
    wing: &wing::Wing,
    stroke: wing::stroke::Stroke,
    cycles: u32,
) -> Result<f64, Error> {
    let wing = wing.clone();
    let opts = wing::sim::SimOptions {
        stroke,
        cycles,
        ..wing::sim::SimOptions::default()
    };
    let r = tokio::task::spawn_blocking(move || {
        wing::sim::simulate(wing::sim::EngineKind::default(), &wing, &opts)
    })
    .await
    .map_err(|e| Error::internal(format!("the simulation task panicked: {e}")))?
    .map_err(|e| Error::State {
        reason: format!("simulating the wing for its L_S failed: {e}"),
    })?;
    Ok(r.mean_lift_n)
}
