//! Ids and row types of the store: what the coordinator writes and reads back.
//!
//! Ids are newtypes over the database's `BIGINT` keys so a campaign id can never be
//! passed where a worker id is expected. Quantities carry their unit in the field name,
//! the same as the column they are stored in (see `docs/schema.md`). Times read back
//! from either backend are ISO-8601 UTC text (`2026-12-13T03:30:00.123Z`).

use std::fmt;
use std::str::FromStr;

use serde_json::Value;

use super::JsonText;
use crate::error::{Error, Result};

macro_rules! id_type {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub struct $name(pub i64);

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "{}", self.0)
            }
        }
    };
}

id_type!(
    /// A campaign's key (`campaigns.campaign_id`).
    CampaignId
);
id_type!(
    /// A worker's key (`workers.worker_id`), stable across re-registrations by name.
    WorkerId
);
id_type!(
    /// A transfer (bench job) key (`transfers.transfer_id`).
    TransferId
);

/// The key of one evaluation job: an individual of a generation of a campaign. A result
/// is stored at most once per key, which makes result submission idempotent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct JobKey {
    /// The campaign.
    pub campaign: CampaignId,
    /// Generation number, from 0.
    pub generation: u32,
    /// Index of the individual within its generation, from 0.
    pub index: u32,
}

impl From<JobKey> for flapfarm_proto::v1::JobKey {
    fn from(k: JobKey) -> Self {
        flapfarm_proto::v1::JobKey {
            campaign_id: k.campaign.0,
            generation: k.generation,
            index: k.index,
        }
    }
}

impl fmt::Display for JobKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}/{}", self.campaign, self.generation, self.index)
    }
}

macro_rules! text_enum {
    ($(#[$doc:meta])* $name:ident { $($(#[$vdoc:meta])* $variant:ident => $text:literal),+ $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $($(#[$vdoc])* $variant),+
        }

        impl $name {
            /// The text stored in the database.
            pub fn as_str(self) -> &'static str {
                match self {
                    $($name::$variant => $text),+
                }
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.as_str())
            }
        }

        impl FromStr for $name {
            type Err = Error;
            fn from_str(s: &str) -> Result<Self> {
                match s {
                    $($text => Ok($name::$variant),)+
                    other => Err(Error::invalid(
                        stringify!($name),
                        format!("unknown value {other:?}; expected one of {}",
                            [$($text),+].join(", ")),
                    )),
                }
            }
        }
    };
}

text_enum!(
    /// Where a campaign is in its life (`campaigns.status`).
    CampaignStatus {
        /// Created, not started.
        Pending => "pending",
        /// Generations are being evaluated.
        Running => "running",
        /// Stopped by a user; can resume.
        Paused => "paused",
        /// All generations done.
        Completed => "completed",
        /// Stopped by an error.
        Failed => "failed",
        /// Stopped by a user for good.
        Cancelled => "cancelled",
    }
);

text_enum!(
    /// Why a campaign failed (`campaigns.failure_kind`).
    FailureKind {
        /// The database failed it (unreachable past the retry budget, full, a statement
        /// it refused): it may be resumed once the database is well.
        Store => "store",
        /// Its config, engine or evaluator failed it: it would fail again.
        Campaign => "campaign",
    }
);

text_enum!(
    /// Outcome of one evaluation (`evaluations.status`).
    EvalStatus {
        /// Simulated; metrics are present.
        Ok => "ok",
        /// The simulation failed; `error` says why.
        Failed => "failed",
    }
);

text_enum!(
    /// How far an evaluation is trusted (`evaluations.trust`; docs/security.md).
    Trust {
        /// One worker's word.
        Unverified => "unverified",
        /// An independent recomputation gave the same bits.
        Verified => "verified",
        /// Its worker was caught lying: never reused, recomputed by the coordinator.
        Invalidated => "invalidated",
    }
);

text_enum!(
    /// Where a bench job is (`transfers.status`).
    TransferStatus {
        /// Submitted, not yet picked up by a bench-agent.
        Queued => "queued",
        /// The agent waits for the operator to build and mount the wing.
        AwaitingOperator => "awaiting_operator",
        /// The rig is running the stroke.
        Running => "running",
        /// A measured result is stored.
        Measured => "measured",
        /// Aborted (sensor fault, limit, operator); `reason` says why.
        Failed => "failed",
        /// Withdrawn before measurement.
        Cancelled => "cancelled",
    }
);

/// A campaign as submitted, for [`Store::create_campaign`](super::Store::create_campaign).
#[derive(Debug, Clone, PartialEq)]
pub struct NewCampaign {
    /// Human name.
    pub name: String,
    /// The configuration exactly as submitted (TOML text).
    pub config_toml: String,
    /// The same configuration parsed, as JSON.
    pub config_json: Value,
    /// Seed of every RNG stream; at most `i64::MAX` (stored as `BIGINT`).
    pub seed: u64,
    /// Simulator version/config hash the campaign evaluates with.
    pub sim_version: String,
}

/// A campaign read back.
#[derive(Debug, Clone, PartialEq)]
pub struct CampaignRow {
    /// Its key.
    pub id: CampaignId,
    /// Human name.
    pub name: String,
    /// Configuration as submitted (TOML text).
    pub config_toml: String,
    /// Configuration as JSON.
    pub config_json: Value,
    /// Seed.
    pub seed: u64,
    /// Simulator version.
    pub sim_version: String,
    /// Status.
    pub status: CampaignStatus,
    /// Creation time, ISO-8601 UTC.
    pub created_at: String,
    /// Last status change, ISO-8601 UTC.
    pub updated_at: String,
    /// When it reached completed/failed/cancelled, ISO-8601 UTC.
    pub finished_at: Option<String>,
    /// Why it failed (status `failed` only).
    pub failure_kind: Option<FailureKind>,
}

/// One individual of a generation, for
/// [`Store::insert_generation_individuals`](super::Store::insert_generation_individuals).
#[derive(Debug, Clone, PartialEq)]
pub struct IndividualRow {
    /// Index within the generation.
    pub index: u32,
    /// The genotype (JSON).
    pub genotype: Value,
    /// Stable hash of the genotype, the evaluation cache's key with the sim version.
    pub genotype_hash: String,
    /// The expressed wing (phenotype) as JSON, if expression succeeded.
    pub wing: Option<Value>,
    /// B, the expressed wing's number of blades.
    pub blades: Option<u32>,
    /// S, the expressed wing's total span, m.
    pub span_m: Option<f64>,
    /// C_MS = ½(B/B_max + S/S_max), dimensionless in [0, 1].
    pub c_ms: Option<f64>,
}

/// One evaluation result, for [`Store::ingest_evaluations`](super::Store::ingest_evaluations).
/// With `status == Ok`, `objectives` is required (the wing figures are absent for test problems) and `error` must be
/// `None`; with `Failed`, `error` is required. Every number must be finite.
#[derive(Debug, Clone, PartialEq)]
pub struct EvaluationRow {
    /// Which job.
    pub key: JobKey,
    /// Outcome.
    pub status: EvalStatus,
    /// Why it failed (failed only).
    pub error: Option<String>,
    /// Objective values in the campaign's objective order.
    pub objectives: Option<Vec<f64>>,
    /// Mean lift over the measured cycles, N.
    pub lift_mean_n: Option<f64>,
    /// Standard deviation of per-cycle mean lift, N.
    pub lift_cycle_sd_n: Option<f64>,
    /// Mean drive power, W.
    pub power_mean_w: Option<f64>,
    /// Peak drive torque, N·m.
    pub peak_torque_nm: Option<f64>,
    /// Peak twist of the wing, rad.
    pub peak_twist_rad: Option<f64>,
    /// Free-form simulator diagnostics (JSON text, stored as is).
    pub diagnostics: Option<JsonText>,
    /// Worker that produced it, if known.
    pub worker: Option<WorkerId>,
    /// Attempt number, from 1.
    pub attempt: u32,
    /// Wall time of the simulation, ms.
    pub wall_time_ms: f64,
    /// Simulator version that produced it.
    pub sim_version: String,
}

/// An evaluation read back: the row plus its time.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredEvaluation {
    /// The stored values.
    pub row: EvaluationRow,
    /// How far it is trusted.
    pub trust: Trust,
    /// When it was stored, ISO-8601 UTC.
    pub evaluated_at: String,
}

impl StoredEvaluation {
    /// May it be reused without a recomputation: verified, or made by the coordinator
    /// itself (no worker: computed in process, or copied from a trusted row)?
    pub fn is_trusted(&self) -> bool {
        self.trust == Trust::Verified
            || (self.trust == Trust::Unverified && self.row.worker.is_none())
    }
}

/// What [`Store::ingest_evaluations`](super::Store::ingest_evaluations) did with a batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct IngestReport {
    /// Rows newly stored.
    pub inserted: u64,
    /// Rows whose job key was already stored (or repeated in the batch): left alone.
    pub duplicates: u64,
}

/// A member of a non-dominated front: an individual by generation and index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct FrontMember {
    /// Generation the individual was born in (≤ the front's generation).
    pub generation: u32,
    /// Its index in that generation.
    pub index: u32,
}

/// What [`Store::complete_generation`](super::Store::complete_generation) records.
#[derive(Debug, Clone, PartialEq)]
pub struct GenerationSummary {
    /// The NSGA-II engine state after this generation, enough to resume; `None` keeps
    /// what is stored (the driver stores it only every few generations, see
    /// the coordinator's campaign driver).
    pub engine_state: Option<Value>,
    /// Hypervolume of the front, in objective units, if computed.
    pub hypervolume: Option<f64>,
    /// Inverted generational distance to a reference front, if one is known.
    pub igd: Option<f64>,
    /// The non-dominated front after this generation's selection.
    pub front: Vec<FrontMember>,
}

/// A worker's registration, for [`Store::upsert_worker`](super::Store::upsert_worker).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WorkerRegistration {
    /// Unique, stable name (e.g. `host:pid` or a pod name).
    pub name: String,
    /// Host it runs on.
    pub host: String,
    /// Its simulator version.
    pub sim_version: String,
    /// Its wire protocol version.
    pub protocol_version: u32,
    /// Simulation threads it offers (≥ 1).
    pub threads: u32,
}

/// A worker read back.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WorkerRow {
    /// Its key.
    pub id: WorkerId,
    /// The latest registration.
    pub registration: WorkerRegistration,
    /// First registration, ISO-8601 UTC.
    pub registered_at: String,
    /// Last heartbeat (or registration), ISO-8601 UTC.
    pub last_heartbeat_at: String,
}

/// A bench job, for [`Store::create_transfer`](super::Store::create_transfer).
#[derive(Debug, Clone, PartialEq)]
pub struct NewTransfer {
    /// The individual it was picked from, if any.
    pub source: Option<JobKey>,
    /// The wing to build (JSON).
    pub design_wing: Value,
    /// L_S: the simulated mean lift of this design, N.
    pub sim_lift_mean_n: f64,
    /// C_MS of the design, if known.
    pub c_ms: Option<f64>,
    /// Name of the rig it is for.
    pub rig: String,
}

/// A measured bench result, for
/// [`Store::record_transfer_result`](super::Store::record_transfer_result).
#[derive(Debug, Clone, PartialEq)]
pub struct TransferResult {
    /// L_R: measured mean lift, N.
    pub lift_mean_n: f64,
    /// Standard deviation of per-cycle measured lift, N.
    pub lift_sd_n: f64,
    /// Path of the raw-data artefact.
    pub artefact_path: String,
    /// SHA-256 of the artefact, hex.
    pub artefact_sha256: String,
    /// True when the rig was the emulator: never labelled as real.
    pub emulated: bool,
}

/// A measured transfer delivered by a bench-agent, for
/// [`Store::record_delivered_transfer`](super::Store::record_delivered_transfer).
/// Idempotent on (`agent_id`, `agent_job_id`).
#[derive(Debug, Clone, PartialEq)]
pub struct DeliveredTransfer {
    /// The agent's id (its config's `agent_id`).
    pub agent_id: String,
    /// The job's id on that agent.
    pub agent_job_id: i64,
    /// The campaign design it came from, if any (must be in the store).
    pub source: Option<JobKey>,
    /// The wing as built (JSON).
    pub design_wing: Value,
    /// Label shown to the operator.
    pub label: String,
    /// L_S: the simulated mean lift, N.
    pub sim_lift_mean_n: f64,
    /// C_MS of the design when it has no campaign source (a campaign design's stored
    /// C_MS is used instead).
    pub c_ms: Option<f64>,
    /// The rig's name.
    pub rig: String,
    /// The stroke it was measured with (JSON, the wing crate's `Stroke`).
    pub stroke: Value,
    /// Cycles measured.
    pub cycles: u32,
    /// Each measured cycle's mean lift, N.
    pub per_cycle_lift_n: Vec<f64>,
    /// Mean electrical drive power, W, if measured.
    pub drive_power_mean_w: Option<f64>,
    /// The emulated rig's per-mechanism breakdown (JSON, `transfers.mechanisms_json`),
    /// if the rig gave one.
    pub mechanisms: Option<Value>,
    /// The measured result (L_R ± sd, artefact, emulated).
    pub result: TransferResult,
}

/// A stored transfer as listed (the `transfers` row joined with `transfer_gap`).
#[derive(Debug, Clone, PartialEq)]
pub struct TransferListRow {
    /// Its key.
    pub id: TransferId,
    /// The agent that delivered it, if any.
    pub agent_id: Option<String>,
    /// The job id on that agent, if any.
    pub agent_job_id: Option<i64>,
    /// The campaign design, if any.
    pub source: Option<JobKey>,
    /// The campaign, if any (also set without a design key).
    pub campaign: Option<CampaignId>,
    /// Rig name.
    pub rig: String,
    /// Status.
    pub status: TransferStatus,
    /// Emulated rig (once measured).
    pub emulated: Option<bool>,
    /// L_S, N.
    pub sim_lift_mean_n: f64,
    /// L_R, N.
    pub lift_mean_n: Option<f64>,
    /// Per-cycle sd of L_R, N.
    pub lift_sd_n: Option<f64>,
    /// C_MS.
    pub c_ms: Option<f64>,
    /// STR as the `transfer_gap` view computes it.
    pub str_gap: Option<f64>,
    /// Archive path.
    pub artefact_path: Option<String>,
    /// Archive SHA-256, hex.
    pub artefact_sha256: Option<String>,
    /// Label.
    pub label: Option<String>,
    /// Measurement time, ISO-8601 UTC.
    pub measured_at: Option<String>,
}

/// A transfer read back.
#[derive(Debug, Clone, PartialEq)]
pub struct TransferRow {
    /// Its key.
    pub id: TransferId,
    /// As submitted.
    pub job: NewTransfer,
    /// Status.
    pub status: TransferStatus,
    /// Operator steps so far (JSON array).
    pub steps: Value,
    /// The measured result, once measured.
    pub result: Option<TransferResult>,
    /// Why it failed or was cancelled.
    pub reason: Option<String>,
    /// Submission time, ISO-8601 UTC.
    pub created_at: String,
    /// Last change, ISO-8601 UTC.
    pub updated_at: String,
    /// Measurement time, ISO-8601 UTC.
    pub measured_at: Option<String>,
}

/// An event of the append-only log, read back.
#[derive(Debug, Clone, PartialEq)]
pub struct EventRow {
    /// Its key (increasing).
    pub id: i64,
    /// When, ISO-8601 UTC.
    pub at: String,
    /// The campaign it concerns, if any.
    pub campaign: Option<CampaignId>,
    /// Who: `coordinator`, `worker:<name>`, `operator`, ...
    pub actor: String,
    /// What kind of event, e.g. `campaign.created`.
    pub kind: String,
    /// Details (JSON).
    pub detail: Value,
}

/// Check a float is finite, naming the field otherwise.
pub(crate) fn finite(field: &str, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Error::invalid(
            field,
            format!("must be a finite number, got {v}"),
        ))
    }
}

/// Check an optional float is finite.
pub(crate) fn finite_opt(field: &str, v: Option<f64>) -> Result<Option<f64>> {
    v.map(|x| finite(field, x)).transpose()
}

impl EvaluationRow {
    /// Check the row's invariants (status vs fields, finite numbers).
    pub fn validate(&self) -> Result<()> {
        let k = self.key;
        let field = |name: &str| format!("evaluation {k} {name}");
        match self.status {
            EvalStatus::Ok => {
                if self.error.is_some() {
                    return Err(Error::invalid(
                        field("error"),
                        "must be empty when status is ok",
                    ));
                }
                if self.objectives.is_none() {
                    return Err(Error::invalid(
                        field("objectives"),
                        "required when status is ok",
                    ));
                }
            }
            EvalStatus::Failed => {
                if self.error.is_none() {
                    return Err(Error::invalid(
                        field("error"),
                        "required when status is failed",
                    ));
                }
            }
        }
        for (name, v) in [
            ("lift_mean_n", self.lift_mean_n),
            ("lift_cycle_sd_n", self.lift_cycle_sd_n),
            ("power_mean_w", self.power_mean_w),
            ("peak_torque_nm", self.peak_torque_nm),
            ("peak_twist_rad", self.peak_twist_rad),
        ] {
            // The field's name is formatted only for an error: this runs for every
            // field of every ingested row.
            if v.is_some_and(|x| !x.is_finite()) {
                finite_opt(&field(name), v)?;
            }
        }
        for v in self.objectives.iter().flatten() {
            if !v.is_finite() {
                finite(&field("objectives"), *v)?;
            }
        }
        if !(self.wall_time_ms.is_finite() && self.wall_time_ms >= 0.0) {
            return Err(Error::invalid(
                field("wall_time_ms"),
                format!("must be finite and ≥ 0, got {}", self.wall_time_ms),
            ));
        }
        if self.attempt == 0 {
            return Err(Error::invalid(field("attempt"), "counts from 1"));
        }
        Ok(())
    }
}
