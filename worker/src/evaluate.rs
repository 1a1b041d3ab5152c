//! The pure evaluation API: one leased [`Job`] in, one [`JobResult`] out.
//!
//! The worker process calls [`evaluate_task`] for every job; the coordinator's
//! in-process evaluator calls [`wing_outcome`] / [`TestProblem::try_objectives`], the
//! very same code, so a farm evaluation and an in-process one are bit-identical (the
//! options travel as JSON written with round-trip floats, see `worker.proto`).
//!
//! Nothing here panics on bad input: a malformed wing, unparsable options JSON, an
//! unknown engine or problem, a wrong variable count, a simulator error — and even a
//! panic inside the simulator, caught with [`std::panic::catch_unwind`] — become a
//! `failure("reason")` outcome. The job's `sim_version` is *not* checked here (see
//! [`expected_sim_version`]); the worker loop does that before evaluating.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::Instant;

use flapfarm_proto::v1::{self, Job, JobResult, job, job_result};
use wing::sim::{self, EngineKind, SimOptions, SimResult};

use crate::problems::TestProblem;
use crate::{Error, Result};

/// A wing task decoded into domain values, ready to simulate.
#[derive(Debug, Clone)]
pub struct WingJob {
    /// The engine named by `SimSettings.engine`.
    pub engine: EngineKind,
    /// The wing.
    pub wing: wing::Wing,
    /// The options parsed from `SimSettings.options_json`.
    pub options: SimOptions,
}

/// Decode a wire wing task: the wing through `flapfarm-proto`'s `TryFrom`, the engine
/// by name, the options from JSON (unknown keys refused, as `SimOptions` denies them).
pub fn decode_wing_task(task: &v1::WingTask) -> Result<WingJob> {
    let wire = task
        .wing
        .clone()
        .ok_or_else(|| Error::invalid("wing", "missing"))?;
    let wing = wing::Wing::try_from(wire)?;
    let (engine, options) = decode_settings(task)?;
    Ok(WingJob {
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

/// The figures the farm reports for a simulation result.
pub fn outcome_of(r: &SimResult) -> v1::WingOutcome {
    v1::WingOutcome {
        mean_lift_n: r.mean_lift_n,
        lift_cycle_sd_n: r.lift_cycle_sd_n,
        mean_power_w: r.mean_power_w,
        peak_torque_nm: r.peak_torque_nm,
        peak_twist_rad: r.peak_twist_rad,
        cycle_lift_n: r.cycle_lift_n.clone(),
        // Diagnostics hold plain numbers only; serialising them cannot fail, but an
        // empty string ("may be empty") is the honest answer if it ever did.
        diagnostics_json: serde_json::to_string(&r.diagnostics).unwrap_or_default(),
    }
}

/// Simulate `wing` with `engine` under `options` and return the farm's figures. A panic
/// inside the simulator is caught and returned as [`Error::Panicked`].
pub fn wing_outcome(
    engine: EngineKind,
    wing: &wing::Wing,
    options: &SimOptions,
) -> Result<v1::WingOutcome> {
    let r = catching(|| Ok(sim::simulate(engine, wing, options)?))?;
    Ok(outcome_of(&r))
}

/// The `sim_version` a job must carry for this worker to run it: for a wing task
/// [`wing::sim::sim_version`] of its engine and options (what the coordinator's
/// campaign records), for a test problem `test-problem/<name>`. Task settings that
/// cannot be decoded are an error (the job then fails as malformed, whatever its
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
        None => Err(Error::invalid("task", "missing")),
    }
}

/// [`expected_sim_version`] with the last wing settings remembered: every job of a
/// campaign carries the same engine and options, so the leaser decodes and hashes them
/// once per campaign instead of once per job.
#[derive(Debug, Default)]
pub struct SimVersionMemo {
    /// (engine, options_json) of the last wing task, and its version.
    last: Option<(String, String, String)>,
}

impl SimVersionMemo {
    /// The version `job` must carry for this worker to run it (see
    /// [`expected_sim_version`]).
    pub fn expected(&mut self, job: &Job) -> Result<String> {
        if let Some(job::Task::Wing(t)) = &job.task
            && let Some(s) = &t.settings
        {
            if let Some((engine, options, version)) = &self.last
                && *engine == s.engine
                && *options == s.options_json
            {
                return Ok(version.clone());
            }
            let version = expected_sim_version(job)?;
            self.last = Some((s.engine.clone(), s.options_json.clone(), version.clone()));
            return Ok(version);
        }
        expected_sim_version(job)
    }
}

/// Evaluate one job. Never panics; every failure is `outcome = failure(reason)`.
/// `wall_time_ms` is the evaluation's wall time (decoding included).
pub fn evaluate_task(job: &Job) -> JobResult {
    let start = Instant::now();
    let outcome = catching(|| evaluate_inner(job))
        .unwrap_or_else(|e| job_result::Outcome::Failure(e.to_string()));
    JobResult {
        key: job.key,
        attempt: job.attempt,
        wall_time_ms: start.elapsed().as_secs_f64() * 1e3,
        outcome: Some(outcome),
    }
}

fn evaluate_inner(job: &Job) -> Result<job_result::Outcome> {
    match &job.task {
        Some(job::Task::Wing(t)) => {
            let w = decode_wing_task(t)?;
            let o = wing_outcome(w.engine, &w.wing, &w.options)?;
            Ok(job_result::Outcome::Wing(o))
        }
        Some(job::Task::TestProblem(t)) => {
            let p: TestProblem = t.problem.parse()?;
            let values = p.try_objectives(&t.x)?;
            Ok(job_result::Outcome::Objectives(v1::Objectives { values }))
        }
        None => Err(Error::invalid("task", "missing")),
    }
}

/// Run `f`, turning a panic into [`Error::Panicked`].
fn catching<T>(f: impl FnOnce() -> Result<T>) -> Result<T> {
    catch_unwind(AssertUnwindSafe(f))
        .unwrap_or_else(|p| Err(Error::Panicked(panic_message(p.as_ref()))))
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "non-string panic payload".to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_becomes_an_error_with_its_message() {
        let e = catching::<()>(|| panic!("blade {} exploded", 3)).unwrap_err();
        assert_eq!(e.to_string(), "the simulation panicked: blade 3 exploded");
        let e = catching::<()>(|| std::panic::panic_any(7_u8)).unwrap_err();
        assert!(matches!(e, Error::Panicked(_)));
        assert_eq!(catching(|| Ok(5)).unwrap(), 5);
    }
}
