//! Bring-your-own evaluators: a campaign whose problem (`problem.type = "external"`)
//! flapfarm does not compute itself. The config declares the genes (names, bounds,
//! integer or real) and the objectives (names, senses, optional bounds); NSGA-II runs
//! over them on the coordinator as for any problem, and the points go to the workers
//! that declared the problem's name when they registered (e.g. a Python
//! `flapfarm.Worker` wrapping a user's simulator). What comes back is checked here: the
//! objective count is a property of the report (a wrong one is refused), a non-finite
//! value or one outside its declared bounds is a failed evaluation with the reason (the
//! engine treats the design as infeasible, the store keeps why).
//!
//! The simulator version of such a campaign is `external/<name>/<version>`, with
//! `version` from the config: evaluations are cached by it, so a user who changes what
//! their evaluator computes bumps `version`.

use serde::{Deserialize, Serialize};

use nsga::{ProblemSpec, Sense, VarSpec};

use crate::{Error, Result};

/// `[problem]` with `type = "external"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExternalProblem {
    /// The problem's name, the one workers declare: 1 to 100 of `A-Z a-z 0-9 _ - .`.
    pub name: String,
    /// Version of the evaluator (part of the campaign's simulator version, so cached
    /// evaluations of another version are not reused): 1 to 100 printable characters
    /// without spaces. Default `"1"`.
    #[serde(default = "default_version")]
    pub version: String,
    /// The genes, in genotype order (`[[problem.genes]]`); at least one.
    pub genes: Vec<GeneDecl>,
    /// The objectives, in the order workers report them (`[[problem.objectives]]`);
    /// 1 to 10.
    pub objectives: Vec<ObjectiveDecl>,
    /// Hypervolume reference point, one value per objective in its units and sense.
    /// Default: each objective's worse bound (`max` when minimised, `min` when
    /// maximised) when every objective declares it, else no hypervolume.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hypervolume_reference: Option<Vec<f64>>,
}

/// One declared gene, or `count` genes alike.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeneDecl {
    /// Its name (with `count`, the prefix of `name0`, `name1`, ...).
    pub name: String,
    /// Lower bound, inclusive.
    pub min: f64,
    /// Upper bound, inclusive, >= `min`.
    pub max: f64,
    /// Integer gene: only integers in `[min, max]` are proposed. Default false.
    #[serde(default)]
    pub integer: bool,
    /// Declare this many genes alike, 1 to 10 000. Default: one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count: Option<usize>,
}

/// One declared objective.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectiveDecl {
    /// Its name (the column of the front).
    pub name: String,
    /// `"minimize"` or `"maximize"`.
    pub sense: Sense,
    /// A reported value below this is a failed evaluation. Default: no bound.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min: Option<f64>,
    /// A reported value above this is a failed evaluation. Default: no bound.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
}

fn default_version() -> String {
    "1".to_string()
}

/// Most genes an external problem may declare.
pub const MAX_GENES: usize = 10_000;
/// Most objectives an external problem may declare.
pub const MAX_OBJECTIVES: usize = 10;

/// Is `s` a valid problem, gene or objective name: 1 to 100 of `A-Z a-z 0-9 _ - .`?
pub fn is_name(s: &str) -> bool {
    (1..=100).contains(&s.len())
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
}

impl ExternalProblem {
    /// Check the declaration; the error names the field.
    pub fn validate(&self) -> Result<()> {
        if !is_name(&self.name) {
            return Err(Error::invalid(
                "problem.name",
                format!(
                    "{:?} must be 1 to 100 of A-Z a-z 0-9 _ - . (workers declare it)",
                    self.name
                ),
            ));
        }
        if !(1..=100).contains(&self.version.len())
            || self
                .version
                .chars()
                .any(|c| c.is_whitespace() || c.is_control())
        {
            return Err(Error::invalid(
                "problem.version",
                format!(
                    "{:?} must be 1 to 100 characters without spaces",
                    self.version
                ),
            ));
        }
        self.validate_genes()?;
        self.validate_objectives()?;
        crate::config::check_hypervolume_reference(
            self.hypervolume_reference.as_deref(),
            self.objectives.len(),
        )
    }

    fn validate_genes(&self) -> Result<()> {
        if self.genes.is_empty() {
            return Err(Error::invalid(
                "problem.genes",
                "declare at least one gene ([[problem.genes]] with name, min, max)",
            ));
        }
        let mut total = 0usize;
        for (i, g) in self.genes.iter().enumerate() {
            let field = format!("problem.genes[{i}]");
            if !is_name(&g.name) {
                return Err(Error::invalid(
                    format!("{field}.name"),
                    format!("{:?} must be 1 to 100 of A-Z a-z 0-9 _ - .", g.name),
                ));
            }
            if !(g.min.is_finite() && g.max.is_finite() && g.min <= g.max) {
                return Err(Error::invalid(
                    field,
                    format!(
                        "min {} and max {} must be finite with min <= max",
                        g.min, g.max
                    ),
                ));
            }
            if g.integer && g.min.ceil() > g.max.floor() {
                return Err(Error::invalid(
                    field,
                    format!("an integer gene needs an integer in [{}, {}]", g.min, g.max),
                ));
            }
            let n = g.count.unwrap_or(1);
            if !(1..=MAX_GENES).contains(&n) {
                return Err(Error::invalid(
                    format!("{field}.count"),
                    format!("{n} must be 1 to {MAX_GENES}"),
                ));
            }
            total += n;
        }
        if total > MAX_GENES {
            return Err(Error::invalid(
                "problem.genes",
                format!("{total} genes declared, at most {MAX_GENES}"),
            ));
        }
        let names = self.gene_names();
        for (i, n) in names.iter().enumerate() {
            if names[..i].contains(n) {
                return Err(Error::invalid(
                    "problem.genes",
                    format!("the gene name {n} is declared twice"),
                ));
            }
        }
        Ok(())
    }

    fn validate_objectives(&self) -> Result<()> {
        if !(1..=MAX_OBJECTIVES).contains(&self.objectives.len()) {
            return Err(Error::invalid(
                "problem.objectives",
                format!(
                    "declare 1 to {MAX_OBJECTIVES} objectives ([[problem.objectives]] with name and sense), got {}",
                    self.objectives.len()
                ),
            ));
        }
        for (i, o) in self.objectives.iter().enumerate() {
            let field = format!("problem.objectives[{i}]");
            if !is_name(&o.name) {
                return Err(Error::invalid(
                    format!("{field}.name"),
                    format!("{:?} must be 1 to 100 of A-Z a-z 0-9 _ - .", o.name),
                ));
            }
            if self.objectives[..i].iter().any(|p| p.name == o.name) {
                return Err(Error::invalid(
                    field,
                    format!("{} is declared twice", o.name),
                ));
            }
            let finite = |b: Option<f64>| b.is_none_or(f64::is_finite);
            if !(finite(o.min) && finite(o.max))
                || matches!((o.min, o.max), (Some(lo), Some(hi)) if lo > hi)
            {
                return Err(Error::invalid(
                    field,
                    "min and max must be finite, with min <= max",
                ));
            }
        }
        Ok(())
    }

    /// Every gene's name in genotype order (`count` expanded: `x0`, `x1`, ...).
    pub fn gene_names(&self) -> Vec<String> {
        self.genes
            .iter()
            .flat_map(|g| match g.count {
                None => vec![g.name.clone()],
                Some(n) => (0..n).map(|i| format!("{}{i}", g.name)).collect(),
            })
            .collect()
    }

    /// The engine's view: one variable per gene, the objectives' senses.
    pub fn spec(&self) -> ProblemSpec {
        ProblemSpec {
            vars: self
                .genes
                .iter()
                .flat_map(|g| {
                    let v = VarSpec {
                        lo: g.min,
                        hi: g.max,
                        integer: g.integer,
                    };
                    std::iter::repeat_n(v, g.count.unwrap_or(1))
                })
                .collect(),
            objectives: self.objectives.iter().map(|o| o.sense).collect(),
            constraints: 0,
        }
    }

    /// The campaign's simulator version: `external/<name>/<version>`.
    pub fn sim_version(&self) -> String {
        format!("{EXTERNAL_PREFIX}{}/{}", self.name, self.version)
    }

    /// The hypervolume reference point (empty: no hypervolume is computed).
    pub fn reference_point(&self) -> Vec<f64> {
        if let Some(r) = &self.hypervolume_reference {
            return r.clone();
        }
        self.objectives
            .iter()
            .map(|o| match o.sense {
                Sense::Minimize => o.max,
                Sense::Maximize => o.min,
            })
            .collect::<Option<Vec<f64>>>()
            .unwrap_or_default()
    }

    /// Why reported `values` are not an evaluation of this problem: `Err(Refused)` for
    /// the wrong count (the report itself is wrong), `Ok(Some(reason))` for a value that
    /// is not finite or lies outside its declared bounds (a failed evaluation),
    /// `Ok(None)` when they are fine.
    pub fn check(&self, values: &[f64]) -> std::result::Result<Option<String>, String> {
        if values.len() != self.objectives.len() {
            return Err(format!(
                "{} objective values reported, the problem {} declares {}",
                values.len(),
                self.name,
                self.objectives.len()
            ));
        }
        for (v, o) in values.iter().zip(&self.objectives) {
            if !v.is_finite() {
                return Ok(Some(format!("objective {} is not finite ({v})", o.name)));
            }
            let below = o.min.is_some_and(|lo| *v < lo);
            let above = o.max.is_some_and(|hi| *v > hi);
            if below || above {
                let bound =
                    |b: Option<f64>, inf: &str| b.map_or(inf.to_string(), |b| b.to_string());
                return Ok(Some(format!(
                    "objective {} = {v} is outside its declared bounds [{}, {}]",
                    o.name,
                    bound(o.min, "-inf"),
                    bound(o.max, "inf")
                )));
            }
        }
        Ok(None)
    }
}

/// The prefix of every external campaign's simulator version.
pub const EXTERNAL_PREFIX: &str = "external/";

/// The problem name of an external campaign's simulator version
/// (`external/<name>/<version>`), or `None` for a built-in one.
pub fn problem_of_sim_version(sim_version: &str) -> Option<&str> {
    let rest = sim_version.strip_prefix(EXTERNAL_PREFIX)?;
    Some(rest.split_once('/').map_or(rest, |(name, _)| name))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::CampaignConfig;

    const ZDT1: &str = r#"
name = "ext"
[problem]
type = "external"
name = "zdt1-py"
[[problem.genes]]
name = "x"
count = 30
min = 0.0
max = 1.0
[[problem.objectives]]
name = "f1"
sense = "minimize"
[[problem.objectives]]
name = "f2"
sense = "minimize"
min = 0.0
max = 10.0
"#;

    fn problem(text: &str) -> Result<ExternalProblem> {
        match CampaignConfig::from_toml(text)?.problem {
            crate::ProblemConfig::External(p) => Ok(p),
            other => panic!("external expected, got {other:?}"),
        }
    }

    #[test]
    fn a_declaration_gives_the_engine_its_spec() {
        let p = problem(ZDT1).expect("valid");
        let names = p.gene_names();
        assert_eq!(
            (names.len(), names[0].as_str(), names[29].as_str()),
            (30, "x0", "x29")
        );
        let spec = p.spec();
        assert_eq!(spec.vars.len(), 30);
        assert!(
            spec.vars
                .iter()
                .all(|v| v.lo == 0.0 && v.hi == 1.0 && !v.integer)
        );
        assert_eq!(spec.objectives, vec![Sense::Minimize, Sense::Minimize]);
        assert_eq!(p.sim_version(), "external/zdt1-py/1");
        assert_eq!(problem_of_sim_version(&p.sim_version()), Some("zdt1-py"));
        assert_eq!(problem_of_sim_version("test-problem/zdt1"), None);
        // f1 declares no worse bound: no default reference point.
        assert!(p.reference_point().is_empty());
    }

    #[test]
    fn reported_values_are_checked_against_the_declaration() {
        let p = problem(ZDT1).expect("valid");
        assert_eq!(p.check(&[0.5, 1.0]), Ok(None));
        assert!(p.check(&[0.5]).expect_err("count").contains("declares 2"));
        let nan = p.check(&[f64::NAN, 1.0]).expect("a failure");
        assert!(nan.is_some_and(|r| r.contains("f1 is not finite")));
        let high = p.check(&[0.5, 11.0]).expect("a failure");
        assert_eq!(
            high.as_deref(),
            Some("objective f2 = 11 is outside its declared bounds [0, 10]")
        );
    }

    #[test]
    fn bad_declarations_name_the_field() {
        for (from, to, field) in [
            ("name = \"zdt1-py\"", "name = \"zdt1 py\"", "problem.name"),
            ("count = 30", "count = 0", "problem.genes[0].count"),
            ("max = 1.0", "max = -1.0", "problem.genes[0]"),
            ("name = \"f2\"", "name = \"f1\"", "problem.objectives[1]"),
            (
                "min = 0.0\nmax = 10.0",
                "min = 3.0\nmax = 1.0",
                "problem.objectives[1]",
            ),
            (
                "sense = \"minimize\"\nmin",
                "sense = \"lower\"\nmin",
                "expected `minimize` or `maximize`",
            ),
            ("count = 30", "count = 30\ncolour = 1", "colour"),
        ] {
            assert!(ZDT1.contains(from), "{from}");
            let e = problem(&ZDT1.replacen(from, to, 1))
                .expect_err(to)
                .to_string();
            assert!(e.contains(field), "{to}: {e}");
        }
        let integer = ZDT1.replace("max = 1.0", "max = 0.5\ninteger = true");
        let e = problem(&integer.replace("min = 0.0\nmax = 0.5", "min = 0.2\nmax = 0.5"))
            .expect_err("no integer")
            .to_string();
        assert!(e.contains("integer"), "{e}");
    }
}
