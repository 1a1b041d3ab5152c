//! `[transferability]`: a campaign that measures designs on the rig while it runs and
//! steers by what it learns (the transferability approach of Koos, Mouret and Doncieux
//! 2013, extended to morphology; the loop itself is the coordinator's, the model is the
//! `transferability` crate's). Every key is documented in `docs/campaign.md`.
//!
//! A campaign with this section stops after every `every_generations` generations for a
//! *round*: it picks `batch` designs of its population, submits them to the bench-agent
//! as ordinary jobs, waits for them, refits the surrogate, and continues with the
//! surrogate as a constraint, until `budget` builds are spent.

use serde::{Deserialize, Serialize};
use transferability::acquire::BuildCost;
use transferability::surrogate::Settings;

use crate::config::SPAWN_AGENT;
use crate::{Error, Result};

/// The `[transferability]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransferabilityConfig {
    /// Real builds in all, 1 to 200. Default 16 (the paper built four batches of four).
    #[serde(default = "default_budget")]
    pub budget: u32,
    /// Builds per round, 1 to `budget`. Default 4.
    #[serde(default = "default_batch")]
    pub batch: u32,
    /// A round follows every this many generations (after generation `n·every − 1`);
    /// every round must fall within the run. Default: the generations divided evenly
    /// among the rounds.
    #[serde(default)]
    pub every_generations: Option<u64>,
    /// The bench-agent: `"spawn"` (`flapfarm run` starts one with the emulated rig and
    /// its auto-operator) or `"http://HOST:PORT"` of a running agent that delivers to this
    /// coordinator. Default `"spawn"`.
    #[serde(default = "crate::config::default_transfer_agent")]
    pub agent: String,
    /// Seed of a spawned emulated rig. Default 1.
    #[serde(default = "crate::config::default_rig_seed")]
    pub rig_seed: u64,
    /// Wall-clock seconds per rig second of a spawned emulated rig, 0 to 100. Default 0.
    #[serde(default)]
    pub rig_time_scale: f64,
    /// Cycles measured per build, 1 to 1000. Default: the campaign's `sim.cycles`.
    #[serde(default)]
    pub cycles: Option<u32>,
    /// β of the pick score `(μ_R + β σ_R) / cost`, >= 0. Default 1.
    #[serde(default = "default_explore")]
    pub explore: f64,
    /// Build-cost model (hours). Defaults: 1 h + 0.25 h per blade.
    #[serde(default)]
    pub build_cost: BuildCost,
    /// The surrogate's settings (poor ratio, exclusion sizes, prior). Defaults: see
    /// `docs/transferability.md`.
    #[serde(default)]
    pub model: Settings,
}

fn default_budget() -> u32 {
    16
}
fn default_batch() -> u32 {
    4
}
fn default_explore() -> f64 {
    1.0
}

impl TransferabilityConfig {
    /// Whether `flapfarm run` spawns the agent.
    pub fn spawns_agent(&self) -> bool {
        self.agent == SPAWN_AGENT
    }

    /// Number of rounds: the budget in batches, the last one possibly smaller.
    pub fn rounds(&self) -> u32 {
        self.budget.div_ceil(self.batch.max(1))
    }

    /// Builds of round `round` (0-based).
    pub fn batch_of(&self, round: u32) -> u32 {
        self.batch
            .min(self.budget.saturating_sub(round.saturating_mul(self.batch)))
    }

    /// Generations between rounds for a run of `generations`.
    pub fn every(&self, generations: u64) -> u64 {
        self.every_generations
            .unwrap_or_else(|| (generations / u64::from(self.rounds().max(1))).max(1))
    }

    /// The generation after which round `round` runs, for a run of `generations`.
    pub fn round_after(&self, round: u32, generations: u64) -> u64 {
        (u64::from(round) + 1) * self.every(generations) - 1
    }

    /// The round that runs after generation `g`, if any.
    pub fn round_at(&self, g: u64, generations: u64) -> Option<u32> {
        let every = self.every(generations);
        let r = (g + 1) / every;
        ((g + 1).is_multiple_of(every) && r >= 1 && r <= u64::from(self.rounds()))
            .then(|| u32::try_from(r - 1).ok())
            .flatten()
    }

    /// Check the section for a run of `generations`; the error names the field.
    pub fn validate(&self, generations: u64) -> Result<()> {
        let field = |f: &str| format!("transferability.{f}");
        if !(1..=200).contains(&self.budget) {
            return Err(Error::invalid(field("budget"), "must be 1 to 200 builds"));
        }
        if !(1..=self.budget).contains(&self.batch) {
            return Err(Error::invalid(field("batch"), "must be 1 to budget"));
        }
        if self.every_generations == Some(0) {
            return Err(Error::invalid(field("every_generations"), "must be >= 1"));
        }
        let last = self.round_after(self.rounds() - 1, generations);
        if last >= generations {
            return Err(Error::invalid(
                field("every_generations"),
                format!(
                    "{} rounds every {} generations need {} generations; the run has {generations}",
                    self.rounds(),
                    self.every(generations),
                    last + 1
                ),
            ));
        }
        if !(self.agent == SPAWN_AGENT
            || self.agent.starts_with("http://")
            || self.agent.starts_with("https://"))
        {
            return Err(Error::invalid(
                field("agent"),
                format!(
                    "{:?} must be \"spawn\" or a URL like \"http://127.0.0.1:7070\"",
                    self.agent
                ),
            ));
        }
        if !(self.rig_time_scale.is_finite() && (0.0..=100.0).contains(&self.rig_time_scale)) {
            return Err(Error::invalid(field("rig_time_scale"), "must be 0 to 100"));
        }
        if let Some(c) = self.cycles
            && !(1..=1000).contains(&c)
        {
            return Err(Error::invalid(
                field("cycles"),
                format!("{c} must be 1 to 1000"),
            ));
        }
        if !(self.explore.is_finite() && self.explore >= 0.0) {
            return Err(Error::invalid(field("explore"), "must be >= 0"));
        }
        self.build_cost
            .validate()
            .map_err(|e| Error::invalid(field("build_cost"), e.to_string()))?;
        self.model
            .validate()
            .map_err(|e| Error::invalid(field("model"), e.to_string()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> TransferabilityConfig {
        toml::from_str(text).expect("valid section")
    }

    #[test]
    fn the_defaults_are_the_papers_four_batches_of_four() {
        let t = parse("");
        assert_eq!((t.budget, t.batch, t.rounds()), (16, 4, 4));
        t.validate(200).unwrap();
        let after: Vec<u64> = (0..4).map(|r| t.round_after(r, 200)).collect();
        assert_eq!(after, vec![49, 99, 149, 199]);
        assert_eq!(t.round_at(99, 200), Some(1));
        assert_eq!(t.round_at(100, 200), None);
        assert_eq!(t.round_at(249, 200), None, "no fifth round");
    }

    #[test]
    fn an_uneven_budget_makes_a_smaller_last_round() {
        let t = parse("budget = 10\nbatch = 4\nevery_generations = 5");
        assert_eq!(t.rounds(), 3);
        assert_eq!((t.batch_of(0), t.batch_of(2)), (4, 2));
        t.validate(15).unwrap();
        let e = t.validate(14).unwrap_err().to_string();
        assert!(
            e.contains("every_generations") && e.contains("15 generations"),
            "{e}"
        );
    }

    #[test]
    fn bad_keys_are_refused_by_name() {
        for (text, name) in [
            ("budget = 0", "budget"),
            ("batch = 20", "batch"),
            ("every_generations = 0", "every_generations"),
            ("agent = \"ftp://x\"", "agent"),
            ("explore = -1.0", "explore"),
            (
                "[build_cost]\nbase_h = 0.0\nper_blade_h = 0.1",
                "build_cost",
            ),
            (
                "[model]\npoor_ratio = 0.0\nconfidence = 1.0\nexclusion_radius = 0.1\nmin_cms_halfwidth = 0.01\nmax_cms_halfwidth = 0.2\nprior_sd_fraction = 0.5\nnoise_floor_n = 0.0",
                "model",
            ),
        ] {
            let e = parse(text).validate(200).unwrap_err().to_string();
            assert!(e.contains(name), "{text}: {e}");
        }
        assert!(toml::from_str::<TransferabilityConfig>("budgets = 3").is_err());
    }
}
