//! # transferability — learning the reality gap while the search runs
//!
//! The paper this project implements measured the sim-to-real gap once, after evolution,
//! and named the transferability approach (Koos, Mouret and Doncieux 2013) as the way to
//! close the loop: measure a few designs during the search, learn where simulation can
//! be trusted, and steer away from where it cannot. This crate is that model, with no
//! I/O: the coordinator's guided campaigns call it each round and store what it returns
//! (`docs/transferability.md` has the whole loop).
//!
//! # Layout
//!
//! | module | what it is for |
//! | --- | --- |
//! | [`gp`] | Gaussian-process regression: grid-fitted hyperparameters, closed-form leave-one-out |
//! | [`surrogate`] | the disparity `L_R − L_S` over design descriptors; exclusion regions sized along C_MS; snapshots |
//! | [`acquire`] | which designs to build next: upper confidence bound per build hour, batches by kriging believer |

pub mod acquire;
mod error;
pub mod gp;
pub mod surrogate;

pub use error::{Error, Result};
