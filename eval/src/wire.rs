//! The evaluation at the worker's wire boundary: a leased [`v1::Job`] decoded into a
//! [`Task`], evaluated by the one [`crate::evaluate`], and its [`Outcome`] encoded as a
//! [`v1::JobResult`].
//!
//! Decoding never panics on bad input: a malformed wing, unparsable options JSON, an
//! unknown engine or problem become a failed result naming the field. The job's
//! `sim_version` is not checked here (see [`expected_sim_version`]); the worker loop
//! does that before evaluating.

use std::time::Instant;

use flapfarm_proto::v1::{self, Job, JobResult, job, job_result};
use nsga::TestProblem;
use wing::sim::{self, EngineKind, SimOptions};

use crate::task::{TestTask, WingTask};
use crate::{Error, Outcome, Result, Task, WingFigures, evaluate};

/// Evaluate one leased job. Never panics; every failure is `outcome = failure(reason)`.
/// `wall_time_ms` is the evaluation's wall time, decoding included.
pub fn evaluate_job(job: &Job) -> JobResult {
    let start = Instant::now();
    let outcome = match decode_task(job) {
        Ok(task) => evaluate(&task),
        Err(e) => Outcome::Failed(e.to_string()),
    };
    JobResult {
        key: job.key,
        attempt: job.attempt,
        wall_time_ms: start.elapsed().as_secs_f64() * 1e3,
        outcome: Some(encode_outcome(outcome)),
    }
}

/// The domain task of a leased job.
pub fn decode_task(job: &Job) -> Result<Task> {
    match &job.task {
        Some(job::Task::Wing(t)) => Ok(Task::Wing(decode_wing_task(t)?)),
        Some(job::Task::TestProblem(t)) => Ok(Task::Test(TestTask {
            problem: t.problem.parse()?,
            x: t.x.clone(),
            panic_below_x0: t.panic_below_x0,
        })),
        Some(job::Task::External(t)) => Err(not_served(t)),
        None => Err(Error::invalid("task", "missing")),
    }
}

/// The wing a leased job is for, as the coordinator made it: what a reported result is
/// checked against ([`crate::Evaluator::from_result`]). `None` for a test-problem job.
pub fn job_design(job: &Job) -> Option<wing::Wing> {
    match &job.task {
        Some(job::Task::Wing(t)) => t.wing.clone().and_then(|w| wing::Wing::try_from(w).ok()),
        _ => None,
    }
}

/// Decode a wire wing task: the wing through `flapfarm-proto`'s `TryFrom`, the engine
/// by name, the options from JSON (unknown keys refused, as `SimOptions` denies them).
pub fn decode_wing_task(task: &v1::WingTask) -> Result<WingTask> {
    let wire = task
        .wing
        .clone()
        .ok_or_else(|| Error::invalid("wing", "missing"))?;
    let wing = wing::Wing::try_from(wire)?;
    let (engine, options) = decode_settings(task)?;
    Ok(WingTask {
        engine,
        wing,
        options,
    })
}

/// The engine and options of a wire wing task (all its simulator version depends on).
fn decode_settings(task: &v1::WingTask) -> Result<(EngineKind, SimOptions)> {
    let settings = task
        .settings
        .as_ref()
        .ok_or_else(|| Error::invalid("settings", "missing"))?;
    let engine: EngineKind = settings.engine.parse()?;
    let options: SimOptions = serde_json::from_str(&settings.options_json)
        .map_err(|e| Error::invalid("settings.options_json", e.to_string()))?;
    Ok((engine, options))
}

/// The wire form of an outcome.
pub fn encode_outcome(outcome: Outcome) -> job_result::Outcome {
    match outcome {
        Outcome::Wing(f) => job_result::Outcome::Wing(encode_figures(f)),
        Outcome::Objectives(values) => job_result::Outcome::Objectives(v1::Objectives { values }),
        Outcome::Failed(reason) => job_result::Outcome::Failure(reason),
    }
}

/// The wire form of a simulation's figures.
pub fn encode_figures(f: WingFigures) -> v1::WingOutcome {
    v1::WingOutcome {
        mean_lift_n: f.mean_lift_n,
        lift_cycle_sd_n: f.lift_cycle_sd_n,
        mean_power_w: f.mean_power_w,
        peak_torque_nm: f.peak_torque_nm,
        peak_twist_rad: f.peak_twist_rad,
        cycle_lift_n: f.cycle_lift_n,
        diagnostics_json: f
            .diagnostics
            .map_or_else(String::new, |d| d.as_str().to_string()),
    }
}

/// Longest failure text of a reported result that is stored, bytes; a longer one is
/// cut there and says so.
pub const MAX_FAILURE_BYTES: usize = 4096;

/// A worker's failure text as stored: at most [`MAX_FAILURE_BYTES`] (cut at a
/// character boundary, with a note of the reported length), never empty.
pub fn bounded_failure(reason: &str) -> String {
    if reason.is_empty() {
        return "the worker reported a failure without a reason".into();
    }
    if reason.len() <= MAX_FAILURE_BYTES {
        return reason.to_string();
    }
    let mut end = MAX_FAILURE_BYTES;
    while !reason.is_char_boundary(end) {
        end -= 1;
    }
    format!(
        "{}… (truncated: the worker reported {} bytes, the first {end} are kept)",
        &reason[..end],
        reason.len()
    )
}

/// The outcome a worker reported, decoded: `Err` names what is wrong with the report
/// itself (it is then refused, not stored).
pub fn decode_outcome(
    outcome: Option<&job_result::Outcome>,
) -> std::result::Result<Outcome, String> {
    Ok(match outcome {
        None => return Err("the result has no outcome".into()),
        Some(job_result::Outcome::Failure(reason)) => Outcome::Failed(bounded_failure(reason)),
        Some(job_result::Outcome::Objectives(o)) => Outcome::Objectives(o.values.clone()),
        Some(job_result::Outcome::Wing(w)) => Outcome::Wing(WingFigures {
            mean_lift_n: w.mean_lift_n,
            lift_cycle_sd_n: w.lift_cycle_sd_n,
            mean_power_w: w.mean_power_w,
            peak_torque_nm: w.peak_torque_nm,
            peak_twist_rad: w.peak_twist_rad,
            cycle_lift_n: w.cycle_lift_n.clone(),
            diagnostics: if w.diagnostics_json.is_empty() {
                None
            } else {
                Some(
                    crate::JsonText::parse(&w.diagnostics_json)
                        .map_err(|e| format!("diagnostics_json is not JSON: {e}"))?,
                )
            },
        }),
    })
}

/// The `sim_version` a job must carry for this worker to run it: for a wing task
/// [`wing::sim::sim_version`] of its engine and options (what the coordinator's
/// campaign records), for a test problem [`TestProblem::sim_version`]. Task settings
/// that cannot be decoded are an error (the job then fails as malformed, whatever its
/// version); the wing itself is not looked at.
pub fn expected_sim_version(job: &Job) -> Result<String> {
    match &job.task {
        Some(job::Task::Wing(t)) => {
            // The version depends on the settings only: the wing is decoded (and a bad
            // one fails as a result) when the job runs.
            let (engine, options) = decode_settings(t)?;
            Ok(sim::sim_version(engine, &options))
        }
        Some(job::Task::TestProblem(t)) => Ok(t.problem.parse::<TestProblem>()?.sim_version()),
        Some(job::Task::External(t)) => Err(not_served(t)),
        None => Err(Error::invalid("task", "missing")),
    }
}

/// A flapfarm worker serves the built-in problems only: an external problem's job
/// (leased to it only by a coordinator that ignores registrations) fails naming it.
fn not_served(t: &v1::ExternalTask) -> Error {
    Error::invalid(
        "task",
        format!(
            "the external problem {} is not served by this worker (it evaluates wings and \
             test problems)",
            t.problem
        ),
    )
}

/// [`expected_sim_version`] with the last wing settings remembered: every job of a
/// campaign carries the same engine and options, so the leaser decodes and hashes them
/// once per campaign instead of once per job.
#[derive(Debug, Default)]
pub struct SimVersionMemo {
    last: Option<MemoEntry>,
}

/// The settings of the last wing task seen, and their version.
#[derive(Debug)]
struct MemoEntry {
    engine: String,
    options_json: String,
    version: String,
}

impl SimVersionMemo {
    /// The version `job` must carry for this worker to run it (see
    /// [`expected_sim_version`]).
    pub fn expected(&mut self, job: &Job) -> Result<String> {
        let Some(job::Task::Wing(v1::WingTask {
            settings: Some(s), ..
        })) = &job.task
        else {
            return expected_sim_version(job);
        };
        if let Some(m) = &self.last
            && m.engine == s.engine
            && m.options_json == s.options_json
        {
            return Ok(m.version.clone());
        }
        let version = expected_sim_version(job)?;
        self.last = Some(MemoEntry {
            engine: s.engine.clone(),
            options_json: s.options_json.clone(),
            version: version.clone(),
        });
        Ok(version)
    }
}
