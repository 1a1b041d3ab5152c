//! The campaign config: what a user writes in `CAMPAIGN.toml` (documented field by field
//! in `docs/campaign.md`), parsed with unknown keys refused and validated as a whole
//! before anything runs, so a bad config is an error naming its field, never a failed run.

use serde::{Deserialize, Serialize};
use wing::morphospace::Morphospace;
use wing::sim::{EngineKind, SimOptions};

use nsga::{Sense, TestProblem};

use crate::external::ExternalProblem;
use crate::{Error, Result};

/// A whole campaign.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignConfig {
    /// Human name of the campaign; non-empty, at most 200 characters.
    pub name: String,
    /// Seed of every random stream of the run. Default 0.
    #[serde(default)]
    pub seed: u64,
    /// What is optimised.
    pub problem: ProblemConfig,
    /// NSGA-II settings (population, generations, operators). Defaults: pymoo's.
    #[serde(default)]
    pub nsga: nsga::Config,
    /// Run limits. Defaults: see [`Limits`].
    #[serde(default)]
    pub limits: Limits,
    /// Transfers to the emulated rig after the campaign (`flapfarm run` only); absent =
    /// none. See [`TransfersConfig`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transfers: Option<TransfersConfig>,
    /// Rig rounds while the campaign runs, steering the search by what they teach
    /// (wing campaigns); absent = an open-loop campaign. See
    /// [`crate::guided::TransferabilityConfig`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transferability: Option<crate::guided::TransferabilityConfig>,
}

/// `[transfers]`: after the campaign, `flapfarm run` takes `k` designs of the final
/// front (spread over C_MS and lift, `analysis::select`) and the hand designs
/// to a bench-agent — one it spawns with the emulated rig and its auto-operator
/// (`agent = "spawn"`), or a running one (`agent = "http://HOST:PORT"`) — follows every
/// job until it is reported or failed, and writes the campaign report
/// (`report.md`) into the run's output directory. See `docs/campaign.md`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransfersConfig {
    /// Evolved designs to pick from the final front, 1 to 200. Default 13 (the paper's).
    #[serde(default = "default_transfer_k")]
    pub k: usize,
    /// The bench-agent: `"spawn"` starts `flapfarm-bench-agent` (found next to the
    /// `flapfarm` binary) with the emulated rig, its state under the run's output
    /// directory; `"http://HOST:PORT"` submits to an agent already running (which must
    /// deliver its results to a coordinator on this run's store). Default `"spawn"`.
    #[serde(default = "default_transfer_agent")]
    pub agent: String,
    /// Seed of the spawned emulated rig's random draws (sensor bias, noise, build
    /// scatter). Default 1. Only with `agent = "spawn"`.
    #[serde(default = "default_rig_seed")]
    pub rig_seed: u64,
    /// Wall-clock seconds per rig second of the spawned emulated rig, 0 to 100: 0 = as
    /// fast as possible, 1 = real time. Default 0. Only with `agent = "spawn"`.
    #[serde(default)]
    pub rig_time_scale: f64,
    /// Cycles measured per design, 1 to 1000 (the rig's default `max_cycles`).
    /// Default: the campaign's `sim.cycles`.
    #[serde(default)]
    pub cycles: Option<u32>,
    /// Hand-made designs to transfer too: wing JSON paths, relative to the config
    /// file (e.g. `"wings/min.json"` beside `examples/paper.toml`). Default none.
    #[serde(default)]
    pub hand: Vec<String>,
    /// Give up waiting for the results after this many seconds, > 0. Default 600.
    #[serde(default = "default_transfer_timeout_s")]
    pub timeout_s: f64,
}

/// The `agent` value that makes `flapfarm run` spawn its own emulated bench-agent.
pub const SPAWN_AGENT: &str = "spawn";

/// `problem.hypervolume_reference`, if given, has one finite value per objective.
pub(crate) fn check_hypervolume_reference(
    reference: Option<&[f64]>,
    objectives: usize,
) -> Result<()> {
    match reference {
        Some(r) if r.len() != objectives || r.iter().any(|v| !v.is_finite()) => {
            Err(Error::invalid(
                "problem.hypervolume_reference",
                format!("needs {objectives} finite values, one per objective"),
            ))
        }
        _ => Ok(()),
    }
}

fn default_transfer_k() -> usize {
    13
}

pub(crate) fn default_transfer_agent() -> String {
    SPAWN_AGENT.to_string()
}

pub(crate) fn default_rig_seed() -> u64 {
    1
}

fn default_transfer_timeout_s() -> f64 {
    600.0
}

impl TransfersConfig {
    /// Whether `flapfarm run` spawns the agent (`agent = "spawn"`).
    pub fn spawns_agent(&self) -> bool {
        self.agent == SPAWN_AGENT
    }

    /// Check the section; the error names the field.
    pub fn validate(&self) -> Result<()> {
        if !(1..=200).contains(&self.k) {
            return Err(Error::invalid(
                "transfers.k",
                format!("{} must be 1 to 200", self.k),
            ));
        }
        if !(self.spawns_agent()
            || self.agent.starts_with("http://")
            || self.agent.starts_with("https://"))
        {
            return Err(Error::invalid(
                "transfers.agent",
                format!(
                    "{:?} must be \"spawn\" (an emulated bench-agent started by `flapfarm run`) \
                     or a URL like \"http://127.0.0.1:7070\"",
                    self.agent
                ),
            ));
        }
        if !(self.rig_time_scale.is_finite() && (0.0..=100.0).contains(&self.rig_time_scale)) {
            return Err(Error::invalid(
                "transfers.rig_time_scale",
                format!("{} must be 0 to 100", self.rig_time_scale),
            ));
        }
        if let Some(c) = self.cycles
            && !(1..=1000).contains(&c)
        {
            return Err(Error::invalid(
                "transfers.cycles",
                format!("{c} must be 1 to 1000"),
            ));
        }
        if !(self.timeout_s.is_finite() && self.timeout_s > 0.0) {
            return Err(Error::invalid(
                "transfers.timeout_s",
                format!("{} must be a positive number of seconds", self.timeout_s),
            ));
        }
        if let Some(h) = self.hand.iter().find(|h| h.trim().is_empty()) {
            return Err(Error::invalid(
                "transfers.hand",
                format!("{h:?} is not a wing JSON path"),
            ));
        }
        Ok(())
    }
}

/// The problem a campaign optimises.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
#[allow(clippy::large_enum_variant)] // one value per campaign: boxing buys nothing
pub enum ProblemConfig {
    /// Evolve wings: genotype → wing → simulation → objectives.
    Wing(WingProblem),
    /// A built-in test problem (ZDT1–4, ZDT6, DTLZ2), to measure the machinery without
    /// physics.
    Test {
        /// Problem name: `zdt1`, `zdt2`, `zdt3`, `zdt4`, `zdt6` or `dtlz2`.
        name: String,
        /// Fault injection, for testing the farm itself: a point whose first variable is
        /// below this value panics inside its evaluation, as a simulator bug would, and
        /// is stored as a failed evaluation. Absent (the default) in real campaigns.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        inject_panic_below_x0: Option<f64>,
    },
    /// A problem evaluated by the workers that declare its name (bring-your-own
    /// evaluator, e.g. a Python `flapfarm.Worker`): genes and objectives declared here.
    External(ExternalProblem),
}

/// One objective of a wing campaign.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WingObjective {
    /// Maximise the mean lift per cycle, N.
    Lift,
    /// Minimise the mean drive power, W.
    Power,
    /// Minimise the peak drive torque, N·m.
    PeakTorque,
}

impl WingObjective {
    /// Whether larger or smaller is better.
    pub fn sense(self) -> Sense {
        match self {
            WingObjective::Lift => Sense::Maximize,
            WingObjective::Power | WingObjective::PeakTorque => Sense::Minimize,
        }
    }

    /// Column-style name with unit.
    pub fn name(self) -> &'static str {
        match self {
            WingObjective::Lift => "mean_lift_n",
            WingObjective::Power => "mean_power_w",
            WingObjective::PeakTorque => "peak_torque_nm",
        }
    }

    /// The objective's value in a simulation result.
    pub fn value(self, r: &wing::sim::SimResult) -> f64 {
        self.of(&crate::WingFigures::from(r))
    }

    /// Its value from a simulation's figures (in-process or reported by a worker).
    pub fn of(self, f: &crate::WingFigures) -> f64 {
        match self {
            WingObjective::Lift => f.mean_lift_n,
            WingObjective::Power => f.mean_power_w,
            WingObjective::PeakTorque => f.peak_torque_nm,
        }
    }

    /// Default hypervolume reference value: 0 N of lift (only lifting designs count),
    /// 20 W of power, 1 N·m of peak torque (beyond the default morphospace's designs at
    /// 5 Hz, ±40°, whose fronts reach ≈ 10 W).
    pub fn default_reference(self) -> f64 {
        match self {
            WingObjective::Lift => 0.0,
            WingObjective::Power => 20.0,
            WingObjective::PeakTorque => 1.0,
        }
    }
}

fn default_objectives() -> Vec<WingObjective> {
    vec![WingObjective::Lift, WingObjective::Power]
}

/// A wing campaign.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WingProblem {
    /// Bounds of the genotype. Default: [`Morphospace::default`].
    #[serde(default)]
    pub morphospace: Morphospace,
    /// Simulation engine: `"chain"` (fast, default) or `"rapier"` (reference).
    #[serde(default)]
    pub engine: EngineKind,
    /// Simulation options: stroke (default 5 Hz sinusoid, ±40°), time step, warm-up and
    /// measured cycles. Default: [`SimOptions::default`].
    #[serde(default)]
    pub sim: SimOptions,
    /// Objectives, 2 or 3 of `lift`, `power`, `peak_torque`, no repeats.
    /// Default `["lift", "power"]`.
    #[serde(default = "default_objectives")]
    pub objectives: Vec<WingObjective>,
    /// Hypervolume reference point, one value per objective in the objectives' units
    /// and senses. Default: each objective's [`WingObjective::default_reference`].
    #[serde(default)]
    pub hypervolume_reference: Option<Vec<f64>>,
}

/// Limits of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Largest population accepted, >= 4. Default 10 000.
    pub max_population: usize,
    /// Largest number of generations accepted. Default 100 000.
    pub max_generations: u64,
    /// Largest total evaluations (population × generations). Default 10 000 000.
    pub max_evaluations: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_population: 10_000,
            max_generations: 100_000,
            max_evaluations: 10_000_000,
        }
    }
}

impl CampaignConfig {
    /// Parse a TOML config and validate it.
    pub fn from_toml(text: &str) -> Result<Self> {
        let config: CampaignConfig = toml::from_str(text).map_err(|e| {
            Error::invalid("campaign config", crate::toml_error::describe(text, &e))
        })?;
        config.validate()?;
        Ok(config)
    }

    /// Check every part; the error names the field.
    pub fn validate(&self) -> Result<()> {
        if self.name.trim().is_empty() || self.name.len() > 200 {
            return Err(Error::invalid("name", "must be 1 to 200 characters"));
        }
        if self.seed > i64::MAX as u64 {
            return Err(Error::invalid(
                "seed",
                format!("must be at most {}", i64::MAX),
            ));
        }
        self.nsga.validate()?;
        let l = &self.limits;
        if self.nsga.population_size > l.max_population {
            return Err(Error::invalid(
                "nsga.population_size",
                format!(
                    "{} exceeds limits.max_population {}",
                    self.nsga.population_size, l.max_population
                ),
            ));
        }
        if self.nsga.generations > l.max_generations {
            return Err(Error::invalid(
                "nsga.generations",
                format!(
                    "{} exceeds limits.max_generations {}",
                    self.nsga.generations, l.max_generations
                ),
            ));
        }
        let evals = (self.nsga.population_size as u64).saturating_mul(self.nsga.generations);
        if evals > l.max_evaluations {
            return Err(Error::invalid(
                "nsga",
                format!(
                    "population × generations = {evals} exceeds limits.max_evaluations {}",
                    l.max_evaluations
                ),
            ));
        }
        match &self.problem {
            ProblemConfig::Test {
                name,
                inject_panic_below_x0,
            } => {
                name.parse::<TestProblem>()
                    .map_err(|e| Error::invalid("problem.name", e.to_string()))?;
                if inject_panic_below_x0.is_some_and(|v| !v.is_finite()) {
                    return Err(Error::invalid(
                        "problem.inject_panic_below_x0",
                        "must be a finite number",
                    ));
                }
            }
            ProblemConfig::Wing(w) => w.validate()?,
            ProblemConfig::External(p) => p.validate()?,
        }
        if let Some(t) = &self.transfers {
            if !matches!(self.problem, ProblemConfig::Wing(_)) {
                return Err(Error::invalid(
                    "transfers",
                    "only a wing campaign has wings to transfer",
                ));
            }
            t.validate()?;
        }
        if let Some(t) = &self.transferability {
            if !matches!(self.problem, ProblemConfig::Wing(_)) {
                return Err(Error::invalid(
                    "transferability",
                    "only a wing campaign has designs to build and measure",
                ));
            }
            t.validate(self.nsga.generations)?;
        }
        Ok(())
    }
}

impl WingProblem {
    /// Check the morphospace, the simulation options and the objectives.
    pub fn validate(&self) -> Result<()> {
        self.morphospace
            .validate()
            .map_err(|e| Error::invalid("problem.morphospace", e.to_string()))?;
        self.sim
            .validate()
            .map_err(|e| Error::invalid("problem.sim", e.to_string()))?;
        // The morphospace must build wings the simulator accepts: its corners and its
        // centre are expressed (and snapped to purchasable wire) here, so a campaign
        // whose every design would fail is refused at submission, not after a day.
        let genes = self.morphospace.genes();
        for (what, t) in [
            ("lower corner", 0.0),
            ("centre", 0.5),
            ("upper corner", 1.0),
        ] {
            let g: Vec<f64> = genes
                .iter()
                .map(|s| {
                    let v = s.lo + t * (s.hi - s.lo);
                    if s.integer {
                        v.round().clamp(s.lo, s.hi)
                    } else {
                        v
                    }
                })
                .collect();
            self.morphospace.express(&g).map_err(|e| {
                Error::invalid(
                    "problem.morphospace",
                    format!("the simulator cannot build its {what} design: {e}"),
                )
            })?;
        }
        if !(2..=3).contains(&self.objectives.len()) {
            return Err(Error::invalid(
                "problem.objectives",
                format!("needs 2 or 3 objectives, got {}", self.objectives.len()),
            ));
        }
        for (i, o) in self.objectives.iter().enumerate() {
            if self.objectives[..i].contains(o) {
                return Err(Error::invalid(
                    "problem.objectives",
                    format!("{} is listed twice", o.name()),
                ));
            }
        }
        check_hypervolume_reference(self.hypervolume_reference.as_deref(), self.objectives.len())
    }

    /// The hypervolume reference point in the objectives' senses.
    pub fn reference_point(&self) -> Vec<f64> {
        self.hypervolume_reference.clone().unwrap_or_else(|| {
            self.objectives
                .iter()
                .map(|o| o.default_reference())
                .collect()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
name = "t"
seed = 3
[problem]
type = "wing"
objectives = ["lift", "peak_torque"]
[nsga]
population_size = 8
generations = 2
"#;

    #[test]
    fn parses_minimal_and_defaults() {
        let c = CampaignConfig::from_toml(MINIMAL).expect("valid");
        let ProblemConfig::Wing(w) = &c.problem else {
            panic!("wing problem expected")
        };
        assert_eq!(
            w.objectives,
            vec![WingObjective::Lift, WingObjective::PeakTorque]
        );
        assert_eq!(w.engine, EngineKind::Chain);
        assert_eq!(w.reference_point(), vec![0.0, 1.0]);
    }

    #[test]
    fn transfers_section() {
        let c = CampaignConfig::from_toml(MINIMAL).expect("valid");
        assert_eq!(c.transfers, None);
        let c = CampaignConfig::from_toml(&format!("{MINIMAL}[transfers]\n")).expect("valid");
        let t = c.transfers.expect("a section");
        assert_eq!((t.k, t.agent.as_str(), t.cycles), (13, "spawn", None));
        assert!(t.spawns_agent());
        let with =
            |extra: &str| CampaignConfig::from_toml(&format!("{MINIMAL}[transfers]\n{extra}\n"));
        let c = with("k = 5\ncycles = 3\nhand = [\"wings/min.json\"]").expect("valid");
        let t = c.transfers.expect("a section");
        assert_eq!((t.k, t.cycles, t.hand.len()), (5, Some(3), 1));
        for (extra, field) in [
            ("k = 0", "transfers.k"),
            ("agent = \"bench-1\"", "transfers.agent"),
            ("rig_time_scale = -1.0", "transfers.rig_time_scale"),
            ("cycles = 1001", "transfers.cycles"),
            ("cycles = 0", "transfers.cycles"),
            ("timeout_s = -1.0", "transfers.timeout_s"),
            ("colour = 1", "colour"),
        ] {
            let e = with(extra).expect_err(extra).to_string();
            assert!(e.contains(field), "{extra}: {e}");
        }
        let e = CampaignConfig::from_toml(
            "name = \"x\"\n[problem]\ntype = \"test\"\nname = \"zdt1\"\n[transfers]\n",
        )
        .expect_err("test problem")
        .to_string();
        assert!(e.contains("transfers"), "{e}");
    }

    #[test]
    fn unknown_keys_and_bad_values_name_the_field() {
        let e = CampaignConfig::from_toml(&MINIMAL.replace("seed = 3", "seed = 3\ncolour = 1"))
            .expect_err("unknown key")
            .to_string();
        assert!(e.contains("colour"), "{e}");
        let e = CampaignConfig::from_toml(&MINIMAL.replace("\"peak_torque\"", "\"lift\""))
            .expect_err("repeat")
            .to_string();
        assert!(e.contains("problem.objectives"), "{e}");
        let e =
            CampaignConfig::from_toml("name = \"x\"\n[problem]\ntype = \"test\"\nname = \"zdt9\"")
                .expect_err("unknown problem")
                .to_string();
        assert!(e.contains("problem.name"), "{e}");
        let e = CampaignConfig::from_toml(
            &MINIMAL.replace("population_size = 8", "population_size = 20000"),
        )
        .expect_err("limit")
        .to_string();
        assert!(e.contains("population_size"), "{e}");
    }
}

#[cfg(test)]
mod example_tests {
    use super::*;

    /// Every campaign config shipped in `examples/` parses and validates (the
    /// `bench-agent*.toml` there are the bench-agent's configs, checked by its own tests).
    #[test]
    fn shipped_examples_parse() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples");
        let mut n = 0;
        for entry in std::fs::read_dir(dir).expect("examples/") {
            let path = entry.expect("entry").path();
            let agent_config = path
                .file_name()
                .and_then(|f| f.to_str())
                .is_some_and(|f| f.starts_with("bench-agent"));
            if path.extension().is_some_and(|e| e == "toml") && !agent_config {
                let text = std::fs::read_to_string(&path).expect("read");
                CampaignConfig::from_toml(&text)
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                n += 1;
            }
        }
        assert!(n >= 3, "expected the shipped example campaigns, found {n}");
    }
}
