//! The transfer job's state machine: states, operator actions, and which action is
//! allowed from which state. Pure (no I/O): the job database applies the transitions this
//! module allows, each in one transaction with a `job_events` row.
//!
//! ```text
//! QUEUED ─(rig free)→ AWAITING_BUILD ─BUILT→ AWAITING_MOUNT ─MOUNTED, START→ RUNNING
//! RUNNING ─(measured)→ MEASURED ─(coordinator ack)→ REPORTED
//! RUNNING ─(sensor fault, ABORT)→ FAILED        any unfinished ─CancelJob→ CANCELLED
//! RUNNING ─(agent died)→ INTERRUPTED            FAILED/INTERRUPTED ─REMEASURE→ QUEUED
//! ```

use std::fmt;
use std::str::FromStr;

use flapfarm_proto::v1;

use crate::error::Error;

/// Where a job is (the `jobs.state` column; `JobState` on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum JobState {
    /// Accepted, waiting for the rig.
    Queued,
    /// The rig's current job: the operator builds the wing.
    AwaitingBuild,
    /// Built: the operator mounts it and starts the run.
    AwaitingMount,
    /// The rig is measuring.
    Running,
    /// Measured and stored here; not yet acknowledged by the coordinator.
    Measured,
    /// Acknowledged by the coordinator.
    Reported,
    /// Refused at start or aborted mid-run.
    Failed,
    /// Withdrawn.
    Cancelled,
    /// The agent stopped while the job ran.
    Interrupted,
}

impl JobState {
    /// Every state, in lifecycle order.
    pub const ALL: [JobState; 9] = [
        JobState::Queued,
        JobState::AwaitingBuild,
        JobState::AwaitingMount,
        JobState::Running,
        JobState::Measured,
        JobState::Reported,
        JobState::Failed,
        JobState::Cancelled,
        JobState::Interrupted,
    ];

    /// The column text.
    pub fn as_str(self) -> &'static str {
        match self {
            JobState::Queued => "queued",
            JobState::AwaitingBuild => "awaiting_build",
            JobState::AwaitingMount => "awaiting_mount",
            JobState::Running => "running",
            JobState::Measured => "measured",
            JobState::Reported => "reported",
            JobState::Failed => "failed",
            JobState::Cancelled => "cancelled",
            JobState::Interrupted => "interrupted",
        }
    }

    /// No further change happens by itself (REMEASURE can reopen FAILED/INTERRUPTED).
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            JobState::Reported | JobState::Failed | JobState::Cancelled | JobState::Interrupted
        )
    }

    /// The job holds the rig (at most one job at a time).
    pub fn is_active(self) -> bool {
        matches!(
            self,
            JobState::AwaitingBuild | JobState::AwaitingMount | JobState::Running
        )
    }

    /// The wire enum.
    pub fn to_wire(self) -> v1::JobState {
        match self {
            JobState::Queued => v1::JobState::Queued,
            JobState::AwaitingBuild => v1::JobState::AwaitingBuild,
            JobState::AwaitingMount => v1::JobState::AwaitingMount,
            JobState::Running => v1::JobState::Running,
            JobState::Measured => v1::JobState::Measured,
            JobState::Reported => v1::JobState::Reported,
            JobState::Failed => v1::JobState::Failed,
            JobState::Cancelled => v1::JobState::Cancelled,
            JobState::Interrupted => v1::JobState::Interrupted,
        }
    }

    /// From the wire enum's number; `None` for UNSPECIFIED or an unknown number.
    pub fn from_wire(n: i32) -> Option<JobState> {
        match v1::JobState::try_from(n).ok()? {
            v1::JobState::Unspecified => None,
            v1::JobState::Queued => Some(JobState::Queued),
            v1::JobState::AwaitingBuild => Some(JobState::AwaitingBuild),
            v1::JobState::AwaitingMount => Some(JobState::AwaitingMount),
            v1::JobState::Running => Some(JobState::Running),
            v1::JobState::Measured => Some(JobState::Measured),
            v1::JobState::Reported => Some(JobState::Reported),
            v1::JobState::Failed => Some(JobState::Failed),
            v1::JobState::Cancelled => Some(JobState::Cancelled),
            v1::JobState::Interrupted => Some(JobState::Interrupted),
        }
    }
}

impl fmt::Display for JobState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.as_str().to_uppercase())
    }
}

impl FromStr for JobState {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self, Error> {
        JobState::ALL
            .into_iter()
            .find(|st| st.as_str() == s)
            .ok_or_else(|| Error::Invalid {
                field: "jobs.state".into(),
                reason: format!("{s:?} is not a job state"),
            })
    }
}

/// An operator's step (`OperatorAction` on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// The wing is built.
    Built,
    /// The wing is on the rig.
    Mounted,
    /// Run the measurement.
    Start,
    /// Stop the running measurement.
    Abort,
    /// Measure a failed or interrupted job again.
    Remeasure,
}

impl Action {
    /// From the wire enum's number; INVALID_ARGUMENT for UNSPECIFIED or unknown.
    pub fn from_wire(n: i32) -> Result<Action, Error> {
        match v1::OperatorAction::try_from(n) {
            Ok(v1::OperatorAction::Built) => Ok(Action::Built),
            Ok(v1::OperatorAction::Mounted) => Ok(Action::Mounted),
            Ok(v1::OperatorAction::Start) => Ok(Action::Start),
            Ok(v1::OperatorAction::Abort) => Ok(Action::Abort),
            Ok(v1::OperatorAction::Remeasure) => Ok(Action::Remeasure),
            _ => Err(Error::Invalid {
                field: "action".into(),
                reason: format!(
                    "{n} is not an operator action (1 BUILT, 2 MOUNTED, 3 START, 4 ABORT, 5 REMEASURE)"
                ),
            }),
        }
    }

    /// The event kind recorded for it.
    pub fn kind(self) -> &'static str {
        match self {
            Action::Built => "built",
            Action::Mounted => "mounted",
            Action::Start => "start",
            Action::Abort => "abort",
            Action::Remeasure => "remeasure",
        }
    }
}

/// What applying an action to a job in `state` (with `mounted` set or not) does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Effect {
    /// Move to this state.
    To(JobState),
    /// Stay, but record that the wing is mounted.
    Mount,
    /// Signal the running measurement to abort (it ends FAILED).
    AbortRun,
}

/// The effect of `action` on a job in `state`, or FAILED_PRECONDITION saying what the
/// job is waiting for instead.
pub fn apply(state: JobState, mounted: bool, action: Action) -> Result<Effect, Error> {
    use JobState as S;
    let refuse = |hint: &str| {
        Err(Error::State {
            reason: format!(
                "{} is not possible while the job is {state}: {hint}",
                action.kind().to_uppercase()
            ),
        })
    };
    match (action, state) {
        (Action::Built, S::AwaitingBuild) => Ok(Effect::To(S::AwaitingMount)),
        (Action::Built, S::Queued) => refuse("it waits for the rig to be free"),
        (Action::Built, _) => refuse("BUILT confirms a job in AWAITING_BUILD"),
        (Action::Mounted, S::AwaitingMount) if mounted => {
            refuse("the wing is already marked mounted; START the run")
        }
        (Action::Mounted, S::AwaitingMount) => Ok(Effect::Mount),
        (Action::Mounted, S::AwaitingBuild) => refuse("confirm BUILT first"),
        (Action::Mounted, _) => refuse("MOUNTED confirms a job in AWAITING_MOUNT"),
        (Action::Start, S::AwaitingMount) if mounted => Ok(Effect::To(S::Running)),
        (Action::Start, S::AwaitingMount) => refuse("confirm MOUNTED first"),
        (Action::Start, S::AwaitingBuild) => refuse("confirm BUILT and MOUNTED first"),
        (Action::Start, _) => refuse("START runs a job in AWAITING_MOUNT"),
        (Action::Abort, S::Running) => Ok(Effect::AbortRun),
        (Action::Abort, _) => refuse("ABORT stops a RUNNING job; use CancelJob to withdraw it"),
        (Action::Remeasure, S::Failed | S::Interrupted) => Ok(Effect::To(S::Queued)),
        (Action::Remeasure, S::Measured | S::Reported) => refuse(
            "a measured result is final; submit a new job (a new client_key) to measure the wing again",
        ),
        (Action::Remeasure, _) => refuse("REMEASURE reopens a FAILED or INTERRUPTED job"),
    }
}

/// Can a client cancel a job in `state`? `Ok(true)` if it must first abort a run.
pub fn cancel(state: JobState) -> Result<bool, Error> {
    match state {
        JobState::Queued | JobState::AwaitingBuild | JobState::AwaitingMount => Ok(false),
        JobState::Running => Ok(true),
        other => Err(Error::State {
            reason: format!("the job is {other}; only a job not yet measured can be cancelled"),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_round_trip_through_text_and_wire() {
        for s in JobState::ALL {
            assert_eq!(s.as_str().parse::<JobState>().expect("parse"), s);
            assert_eq!(JobState::from_wire(s.to_wire() as i32), Some(s));
        }
        assert!("running ".parse::<JobState>().is_err());
        assert_eq!(JobState::from_wire(0), None);
        assert_eq!(JobState::from_wire(99), None);
    }

    #[test]
    fn the_happy_path_is_allowed_in_order_only() {
        use JobState as S;
        assert_eq!(
            apply(S::AwaitingBuild, false, Action::Built).expect("built"),
            Effect::To(S::AwaitingMount)
        );
        assert_eq!(
            apply(S::AwaitingMount, false, Action::Mounted).expect("mounted"),
            Effect::Mount
        );
        assert_eq!(
            apply(S::AwaitingMount, true, Action::Start).expect("start"),
            Effect::To(S::Running)
        );
        assert_eq!(
            apply(S::Running, true, Action::Abort).expect("abort"),
            Effect::AbortRun
        );
        let e = apply(S::AwaitingMount, false, Action::Start).expect_err("not mounted");
        assert!(e.to_string().contains("MOUNTED first"), "{e}");
        let e = apply(S::Queued, false, Action::Built).expect_err("queued");
        assert!(e.to_string().contains("QUEUED"), "{e}");
        assert!(apply(S::Reported, true, Action::Remeasure).is_err());
        assert_eq!(
            apply(S::Interrupted, true, Action::Remeasure).expect("remeasure"),
            Effect::To(S::Queued)
        );
    }

    #[test]
    fn only_unmeasured_jobs_cancel() {
        assert!(!cancel(JobState::Queued).expect("queued"));
        assert!(cancel(JobState::Running).expect("running"));
        for s in [
            JobState::Measured,
            JobState::Reported,
            JobState::Failed,
            JobState::Cancelled,
            JobState::Interrupted,
        ] {
            assert!(cancel(s).is_err(), "{s}");
        }
    }

    #[test]
    fn unknown_actions_are_invalid_arguments() {
        assert!(matches!(Action::from_wire(0), Err(Error::Invalid { .. })));
        assert!(matches!(Action::from_wire(42), Err(Error::Invalid { .. })));
        assert_eq!(Action::from_wire(3).expect("start"), Action::Start);
    }
}
