//! # Campaigns
//!
//! A campaign is a pure function of (config, seed, simulator version): an NSGA-II run
//! over a problem — a wing morphospace with its stroke, engine and objectives, or a
//! built-in test problem — whose every individual, evaluation, generation and front
//! lands in the store. The config and the evaluation itself live in the `eval` crate,
//! shared with the worker.
//!
//! | module | what it is for |
//! | --- | --- |
//! | [`driver`] | one campaign's generation loop over the store: individuals, resume, cache, fronts |
//! | [`guide`] | a guided campaign's constraint: the surrogates of its rig rounds, applied live and on replay |
//! | [`lineage`] | extensions and forks: new campaigns continuing from a stored generation of another |
//! | [`profile`] | a campaign's simulator profile, looked up in the store by id |
//! | [`runner`] | the in-process run loop over the store, resumable after a crash |

pub mod driver;
pub mod guide;
pub mod lineage;
pub mod profile;
pub mod runner;

pub use driver::{CachedResult, CampaignDriver, Pending, Progress, RunSummary};
pub use runner::{RunOptions, run_campaign};
