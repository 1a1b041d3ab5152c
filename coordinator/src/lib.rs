//! # coordinator — the flapfarm coordinator process
//!
//! Runs campaigns: drives NSGA-II generation by generation, leases each generation's
//! jobs to the worker farm over gRPC (or evaluates them in process), stores every
//! result, and serves campaigns, queries and transfers to clients. It talks to workers
//! and bench-agents only over gRPC; what it shares with them lives in `flapfarm-proto`,
//! `flapfarm-rpc` and `eval`.
//!
//! | module | what it is for |
//! | --- | --- |
//! | [`campaign`] | the campaign driver over the store and the resumable in-process run loop |
//! | [`farm`] | job leasing, workers, campaign tasks, the gRPC services and server |
//! | [`config`] | the coordinator's config file: listen, limits, `[security]` |
//! | [`error`] | the crate's one error type |

pub mod campaign;
pub mod config;
pub mod error;
pub mod farm;

pub use error::{Error, Result};
