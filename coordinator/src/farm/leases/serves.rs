//! Which jobs a worker may run: problem-aware leasing.
//!
//! A worker registers with its simulator version and the external problems it declares
//! ([`v1::RegisterRequest::problems`](flapfarm_proto::v1::RegisterRequest)). A built-in
//! campaign (wings, test problems) is run by workers that declare none, as every
//! flapfarm worker does, when their simulator version fits it ([`compatible`]); an
//! external campaign (simulator version `external/<name>/<version>`) only by workers
//! that declared `<name>`. So a Python worker wrapping a user's simulator never gets a
//! wing, and a Rust worker never gets a point of a problem it cannot compute.

use eval::external::{is_name, problem_of_sim_version};

use super::compatible;
use crate::{Error, Result};

/// Most external problems one worker may declare.
pub const MAX_PROBLEMS: usize = 100;

/// Longest name, host name or simulator version a worker may register with, bytes:
/// each is stored and shown to operators.
pub const MAX_WORKER_TEXT_BYTES: usize = 200;

/// Largest capacity (evaluations at once) a worker may declare: far above any one
/// machine's cores, far below what would make lease sizes meaningless.
pub const MAX_WORKER_CAPACITY: u32 = 4096;

/// The external problems of a registration, checked (names as campaigns give them,
/// at most [`MAX_PROBLEMS`]) and without repeats.
pub fn declared_problems(problems: &[String]) -> Result<Vec<String>> {
    if problems.len() > MAX_PROBLEMS {
        return Err(Error::invalid(
            "problems",
            format!(
                "{} problems declared, at most {MAX_PROBLEMS}",
                problems.len()
            ),
        ));
    }
    let mut out: Vec<String> = Vec::with_capacity(problems.len());
    for p in problems {
        if !is_name(p) {
            return Err(Error::invalid(
                "problems",
                format!("{p:?} is not a problem name (1 to 100 of A-Z a-z 0-9 _ - .)"),
            ));
        }
        if !out.contains(p) {
            out.push(p.clone());
        }
    }
    Ok(out)
}

/// What one worker can run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Serves {
    /// Its simulator version (`wing::sim::SIM_VERSION` of its build, or what a
    /// non-flapfarm worker names itself).
    pub sim_version: String,
    /// The external problems it declared; empty: the built-in ones.
    pub problems: Vec<String>,
}

impl Serves {
    /// A worker of the built-in problems.
    pub fn builtin(sim_version: &str) -> Serves {
        Serves {
            sim_version: sim_version.to_string(),
            problems: Vec::new(),
        }
    }

    /// Can it run jobs of a campaign whose evaluations carry `campaign_sim_version`?
    pub fn runs(&self, campaign_sim_version: &str) -> bool {
        match problem_of_sim_version(campaign_sim_version) {
            Some(problem) => self.problems.iter().any(|p| p == problem),
            None => self.problems.is_empty() && compatible(&self.sim_version, campaign_sim_version),
        }
    }

    /// How to name it in an error: its version, and its problems if it declared any.
    pub fn describe(&self) -> String {
        if self.problems.is_empty() {
            format!("worker simulator version {}", self.sim_version)
        } else {
            format!("a worker of the problems {}", self.problems.join(", "))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn declared_problems_are_checked() {
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert_eq!(
            declared_problems(&names(&["a", "b.c", "a"])).expect("valid"),
            names(&["a", "b.c"])
        );
        let e = declared_problems(&names(&["ok", "not ok"])).expect_err("a space");
        assert!(e.to_string().contains("\"not ok\""), "{e}");
        let many: Vec<String> = (0..=MAX_PROBLEMS).map(|i| format!("p{i}")).collect();
        assert!(declared_problems(&many).is_err());
    }

    #[test]
    fn builtin_workers_run_builtin_campaigns_only() {
        let rust = Serves::builtin("wing-sim/2.0.0");
        assert!(rust.runs("test-problem/zdt1"));
        assert!(rust.runs("wing-sim/2.0.0+abc"));
        assert!(!rust.runs("external/zdt1-py/1"));
    }

    #[test]
    fn external_workers_run_the_problems_they_declared_only() {
        let py = Serves {
            sim_version: "python/flapfarm-0.1.0".into(),
            problems: vec!["zdt1-py".into(), "cfd".into()],
        };
        assert!(py.runs("external/zdt1-py/1"));
        assert!(py.runs("external/cfd/2024.1"));
        assert!(!py.runs("external/mujoco/1"));
        assert!(!py.runs("test-problem/zdt1"));
        assert!(!py.runs("wing-sim/2.0.0+abc"));
        assert!(py.describe().contains("zdt1-py, cfd"));
    }
}
