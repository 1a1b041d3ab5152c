//! # coordinator — flapfarm's coordinator library
//!
//! | module | what it is for |
//! | --- | --- |
//! | [`analysis`] | the sim2real gap of a set of transfers: STR vs C_MS fit, region, figures, Table II |
//! | [`campaign`] | campaign configs, genotype evaluation, the resumable in-process run loop |
//! | [`farm`] | the gRPC coordinator: job queue, leases, workers, campaign tasks, services, server |
//! | [`nsga`] | the NSGA-II engine (ask/tell by generation), quality indicators, test problems; no I/O |
//! | [`store`] | the results store over SQLite and PostgreSQL (sqlx), one API for both |
//! | [`cli`] | the `flapfarm` command line, one module per subcommand |
//! | [`config`] | the coordinator's config file: listen, limits, `[security]` |
//! | [`error`] | the crate's one error type |

pub mod analysis;
pub mod campaign;
pub mod cli;
pub mod config;
pub mod error;
pub mod farm;
pub mod nsga;
pub mod store;

pub use error::{Error, Result};
