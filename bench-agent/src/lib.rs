//! # bench-agent — the process beside the force rig
//!
//! The agent accepts transfer jobs, walks the operator through building and mounting each
//! wing, drives the rig, turns raw force data into lift and reports it to the coordinator.
//! This library holds the hardware side; the binary adds the service, queue and outbox.
//!
//! | module | what it is for |
//! | --- | --- |
//! | [`error`] | the crate's one error type |
//! | [`rig`] | the [`rig::Rig`] trait, limits, configs, drivers (serial controller, Net F/T, DAQ) and the emulated rig |
//! | [`signal`] | raw recording → lift: tare, zero-phase low-pass, cycle segmentation, per-cycle mean lift, drive power |
//! | [`archive`] | raw recordings on disk: compressed, with a SHA-256 checksum verified on read |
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

pub use error::{Error, Result};
