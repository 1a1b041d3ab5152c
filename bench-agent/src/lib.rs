//! # bench-agent — the process beside the force rig
//!
//! The agent accepts transfer jobs, walks the operator through building and mounting each
//! wing, drives the rig, turns raw force data into lift and reports it to the coordinator.
//! The hardware side (rig, signal, archive) and the process (job database, service,
//! delivery, CLI)
//! are both in this library; the binary only parses the command line.
//!
//! | module | what it is for |
//! | --- | --- |
//! | [`error`] | the crate's one error type |
//! | [`rig`] | the [`rig::Rig`] trait, limits, configs, drivers (serial controller, Net F/T, DAQ) and the emulated rig |
//! | [`signal`] | raw recording → lift: tare, zero-phase low-pass, cycle segmentation, per-cycle mean lift, drive power |
//! | [`archive`] | raw recordings on disk: compressed, with a SHA-256 checksum verified on read |
//! | [`config`] | the agent's TOML config file |
//! | [`jobs`] | the transfer job's state machine (pure) |
//! | [`jobdb`] | the job database: jobs, events, results and the outbox (each result's delivery record), the agent's own SQLite file |
//! | [`agent`] | one rig, one job: scheduling, runs, recovery after a crash |
//! | [`coordinator`] | the coordinator as a client: design lookup, result delivery |
//! | [`delivery`] | the delivery task: sends the outbox to the coordinator, with exponential backoff |
//! | [`service`] | `BenchService` gRPC handlers and the error → status mapping |
//! | [`server`] | the one tonic server of the process (TLS and tokens from `[security]`) |
//! | [`metrics`] | Prometheus metrics: rig state, jobs by state, outbox, delivery failures |
//! | [`cli`] | `flapfarm-bench-agent serve` and the operator subcommands |
//!
//! ## Units and frames
//!
//! SI throughout with the unit in every name. Lift is the `+z` force the wing exerts on
//! its base (the wing crate's convention); the force sensor's frame and how it maps to
//! that is in [`signal::ReduceConfig`] and `docs/rig.md`.

pub mod archive;
pub mod error;
pub mod rig;
pub mod signal;

// The agent process (service, job database, delivery, operator CLI); see docs/bench-agent.md.
pub mod agent;
pub mod cli;
pub mod config;
pub mod coordinator;
pub mod delivery;
pub mod jobdb;
pub mod jobs;
pub mod metrics;
pub mod server;
pub mod service;

pub use error::{Error, Result};
