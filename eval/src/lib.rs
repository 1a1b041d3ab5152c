//! # eval — what a campaign evaluates, and the one way it is evaluated
//!
//! Every evaluation in flapfarm, on a farm worker or in the coordinator's own process,
//! goes through [`evaluate`]: a [`Task`] in, an [`Outcome`] out, panics caught. That is
//! what makes "the farm and `--in-process` give the same front, bit for bit" true, for
//! designs that crash the simulator too.
//!
//! # Layout
//! | module | what it is for |
//! | --- | --- |
//! | [`bounds`] | what a result may be before it is believed: a design's physical bounds, a problem's declared ranges |
//! | [`config`] | the campaign config a user writes (`CAMPAIGN.toml`): problem, NSGA-II settings, limits, transfers |
//! | [`guided`] | `[transferability]`: rig rounds during a campaign, the surrogate's settings |
//! | [`external`] | bring-your-own evaluators: a problem whose genes and objectives the config declares, evaluated by the workers that serve it |
//! | [`task`] | [`Task`], [`Outcome`], [`WingFigures`] and the panic-guarded [`evaluate`] |
//! | [`evaluator`] | a campaign's view: genotype → task, outcome → [`Evaluation`] (objectives and stored figures) |
//! | [`wire`] | the worker's boundary: a leased job → task, an outcome → the job's result |
//! | [`json_text`] | JSON kept as text from where it is made to the column it is stored in |
//! | [`overrides`] | `key=value` overrides of a config's TOML (`flapfarm campaign fork --set`) |

pub mod bounds;
pub mod config;
mod error;
pub mod evaluator;
pub mod external;
pub mod guided;
pub mod json_text;
pub mod overrides;
pub mod task;
mod toml_error;
pub mod wire;

pub use config::{CampaignConfig, ProblemConfig, WingObjective, WingProblem};
pub use error::{Error, Result};
pub use evaluator::{Evaluation, Evaluator, Expressed};
pub use external::ExternalProblem;
pub use json_text::JsonText;
pub use task::{Outcome, Task, WingFigures, evaluate};
