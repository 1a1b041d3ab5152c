//! # worker — the flapfarm simulation worker
//!
//! A stateless process that dials the coordinator, evaluates the jobs it leases on
//! every core and reports the results. It keeps nothing on disk: everything it holds
//! is either re-leased by the coordinator or recomputed.
//!
//! # Layout
//!
//! * jobs are evaluated by `eval::wire::evaluate_job`, the same panic-guarded path the
//!   coordinator's in-process runs take, so farm and in-process results are
//!   bit-identical;
//! * [`run`](mod@run) — the process loop ([`run()`], [`WorkerStats`]); `session` one
//!   registration on the `Work` stream; [`config`] its
//!   settings; [`cli`] the command line shared with `flapfarm worker`;
//! * `pool` — the evaluation threads; `metrics` — the
//!   Prometheus counters (`--metrics-listen`).
//!
//! # Security
//!
//! An `https://` coordinator URL turns TLS on (`--tls-ca`, and `--tls-cert`/`--tls-key`
//! for mutual TLS); the bearer token (role `worker`) comes from `--token-file` or
//! `FLAPFARM_TOKEN` and is sent on every call (see `flapfarm_rpc::security`).
//! UNAUTHENTICATED or PERMISSION_DENIED at Register ends the worker (exit code 1): no
//! retry fixes a wrong token.
//!
//! # The loop
//!
//! 1. **Register** (protocol version, `wing::sim::SIM_VERSION`, capacity, host name),
//!    dialling with exponential backoff and jitter (100 ms → 5 s) until the coordinator
//!    answers. FAILED_PRECONDITION (or another status retrying cannot cure, e.g.
//!    INVALID_ARGUMENT) ends the worker with an error (exit code 1).
//! 2. **Open the `Work` stream** and grant credit: `capacity` evaluation threads; the
//!    worker keeps `capacity + n` jobs leased and not done, granting
//!    `n = clamp(capacity × lease_target_ms / mean_job_ms, capacity, 2000)` more as
//!    they finish (`lease_target_ms` 10 by default; `capacity × 4` before the first job
//!    is timed). The coordinator pushes jobs up to the credit as soon as they are
//!    queued. Cheap jobs (ZDT1, ~1 µs) thus come ~2000 at a time and are evaluated in
//!    chunks, not one channel hand-off each.
//! 3. **Report** in batches on the same stream: when 2000 results wait, when the oldest
//!    has waited 100 ms, or at once when every leased job is done. Each batch is kept
//!    until the coordinator acknowledges it as stored. Rejected results are logged at
//!    warn.
//! 4. **Heartbeat** every `heartbeat_interval_ms` (from the registration) on the
//!    stream; a `drain_requested` from the coordinator makes the worker leave as on
//!    SIGTERM.
//!
//! # Failure behaviour
//!
//! * A bad task (malformed wing, bad `options_json`, unknown engine or problem, wrong
//!   variable count), a simulator error or a simulator **panic** is a `failure` result,
//!   never a crash.
//! * **Sim version.** Before queueing a job, the worker computes the version it would
//!   produce (`SIM_VERSION+config_hash(engine, options)` for a wing task,
//!   `test-problem/<name>` for a test problem). A job whose `sim_version` differs is
//!   never run and never reported (a result of another simulator version must not land
//!   in the campaign): the worker logs it and leaves — it finishes and reports what
//!   runs, drains (which returns the
//!   mismatched lease at once, rather than holding it under heartbeats), and `run`
//!   returns [`Error::SimVersionMismatch`] (exit code 1). The coordinator checks
//!   versions at lease time, so this only fires on a coordinator bug.
//! * **Transient errors** (UNAVAILABLE, DEADLINE_EXCEEDED, transport errors) or the
//!   stream ending: the worker opens a new stream under the same worker id with
//!   backoff, naming the jobs it still holds, and resends the batches not yet
//!   acknowledged; running jobs go on meanwhile. A network blip loses nothing.
//! * **NOT_FOUND** on the stream means the coordinator does not know
//!   this worker id (it restarted, or expired us): the queued jobs and unsent results
//!   of that registration are dropped (the coordinator re-queues those jobs) and the
//!   worker registers again with a new id. It never exits because the coordinator went
//!   away.
//! * **FAILED_PRECONDITION or PERMISSION_DENIED on the stream**: the coordinator holds
//!   no campaign this worker's simulator can run, or has quarantined it. The worker
//!   logs the message, drains and returns [`Error::Refused`] (exit code 1).
//! * Any other unexpected status ends the registration after a best-effort Drain, and
//!   the worker registers again.
//! * **Shutdown** (SIGTERM/SIGINT, or the future given to [`run()`] resolving, or a
//!   drain request): stop granting credit, skip queued jobs not yet started, finish the
//!   running ones, report them, drain (the coordinator returns the other leases to the
//!   queue at once), and return the [`WorkerStats`] (exit code 0). If the coordinator
//!   is unreachable then, the worker tries for `drain_timeout_ms` (10 s) and exits
//!   anyway; the coordinator expires its leases.

pub mod cli;
pub mod config;
pub mod error;
mod metrics;
mod pool;
pub mod run;
mod session;

pub use config::WorkerConfig;
pub use error::{Error, Result};
pub use run::{WorkerStats, run};
