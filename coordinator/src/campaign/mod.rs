//! # Campaigns
//!
//! A campaign is a pure function of (config, seed, simulator version): an NSGA-II run
//! over a problem — a wing morphospace with its stroke, engine and objectives, or a
//! built-in test problem — whose every individual, evaluation, generation and front
//! lands in the store.
//!
//! | module | what it is for |
//! | --- | --- |
//! | [`config`] | the TOML config users write (`docs/campaign.md`), parsed strictly and validated |
//! | [`evaluate`] | genotype → outcome: express and simulate a wing, or call a test problem |
//! | [`driver`] | one campaign's generation loop over the store: individuals, resume, cache, fronts |
//! | [`runner`] | the in-process run loop over the store, resumable after a crash |

pub mod config;
pub mod driver;
pub mod evaluate;
pub mod runner;

pub use config::{CampaignConfig, ProblemConfig, WingObjective, WingProblem};
pub use driver::{Driver, Pending, Progress, RunSummary};
pub use evaluate::{Evaluation, Evaluator};
pub use runner::{RunOptions, run_campaign};
