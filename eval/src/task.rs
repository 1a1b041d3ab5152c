//! The one evaluation path: a [`Task`] in, an [`Outcome`] out, whoever runs it.
//!
//! A worker process decodes a leased job into a [`Task`] ([`crate::wire`]); an
//! in-process run builds the same [`Task`] from a genotype ([`crate::Evaluator`]). Both
//! call [`evaluate`], so a design gives the same figures, bit for bit, on the farm and in
//! process, and fails the same way.
//!
//! Nothing here panics on a bad design: a simulator error, and even a panic inside the
//! simulator (caught with [`std::panic::catch_unwind`]), becomes
//! [`Outcome::Failed`] with its message. The engine then treats the design as
//! infeasible, the store keeps the reason, and the campaign goes on.

use std::panic::{AssertUnwindSafe, catch_unwind};

use nsga::TestProblem;
use wing::sim::{self, EngineKind, SimOptions, SimResult};

use crate::JsonText;

/// What to compute for one design.
#[derive(Debug, Clone)]
pub enum Task {
    /// Simulate a wing.
    Wing(WingTask),
    /// Evaluate a built-in test problem at `x`.
    Test(TestTask),
}

/// A wing to simulate, with the engine and options that fix its simulator version.
#[derive(Debug, Clone)]
pub struct WingTask {
    /// The engine.
    pub engine: EngineKind,
    /// The wing (fabrication-snapped), as the simulator gets it.
    pub wing: wing::Wing,
    /// The simulation options.
    pub options: SimOptions,
}

/// A test-problem point.
#[derive(Debug, Clone, PartialEq)]
pub struct TestTask {
    /// The problem.
    pub problem: TestProblem,
    /// The decision variables.
    pub x: Vec<f64>,
    /// Fault injection for testing the farm itself: when set, a point whose `x[0]` is
    /// below it panics inside the evaluation, as a simulator bug would. `None` in every
    /// real campaign.
    pub panic_below_x0: Option<f64>,
}

/// What evaluating a [`Task`] produced.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// A simulated wing's figures.
    Wing(WingFigures),
    /// A test problem's objective values (all minimised).
    Objectives(Vec<f64>),
    /// The design could not be evaluated; why (a panic's message included).
    Failed(String),
}

/// The figures of one wing simulation, whether it ran here ([`SimResult`]) or on a
/// worker (the wire's `WingOutcome`): what objectives and the store are made of.
#[derive(Debug, Clone, PartialEq)]
pub struct WingFigures {
    /// Mean lift over the measured cycles, N.
    pub mean_lift_n: f64,
    /// Cycle-to-cycle sd of lift, N.
    pub lift_cycle_sd_n: f64,
    /// Mean drive power, W.
    pub mean_power_w: f64,
    /// Peak absolute drive torque, N·m.
    pub peak_torque_nm: f64,
    /// Peak absolute twist, rad.
    pub peak_twist_rad: f64,
    /// Mean lift of each measured cycle, N.
    pub cycle_lift_n: Vec<f64>,
    /// The engine's diagnostics (JSON text in canonical form).
    pub diagnostics: Option<JsonText>,
}

impl WingFigures {
    /// Whether every figure is a finite number (a report with a NaN or an infinity is
    /// a failed simulation, not a design).
    pub fn is_finite(&self) -> bool {
        [
            self.mean_lift_n,
            self.lift_cycle_sd_n,
            self.mean_power_w,
            self.peak_torque_nm,
            self.peak_twist_rad,
        ]
        .iter()
        .chain(&self.cycle_lift_n)
        .all(|v| v.is_finite())
    }
}

impl From<&SimResult> for WingFigures {
    fn from(r: &SimResult) -> Self {
        WingFigures {
            mean_lift_n: r.mean_lift_n,
            lift_cycle_sd_n: r.lift_cycle_sd_n,
            mean_power_w: r.mean_power_w,
            peak_torque_nm: r.peak_torque_nm,
            peak_twist_rad: r.peak_twist_rad,
            cycle_lift_n: r.cycle_lift_n.clone(),
            diagnostics: serde_json::to_value(&r.diagnostics)
                .ok()
                .map(JsonText::from),
        }
    }
}

/// Evaluate one task. Never panics: every failure, a panic included, is
/// [`Outcome::Failed`] with its reason.
pub fn evaluate(task: &Task) -> Outcome {
    catch_unwind(AssertUnwindSafe(|| evaluate_unguarded(task)))
        .unwrap_or_else(|p| Outcome::Failed(panic_reason(p.as_ref())))
}

fn evaluate_unguarded(task: &Task) -> Outcome {
    match task {
        Task::Wing(t) => match sim::simulate(t.engine, &t.wing, &t.options) {
            Ok(r) => Outcome::Wing(WingFigures::from(&r)),
            Err(e) => Outcome::Failed(e.to_string()),
        },
        Task::Test(t) => {
            if let (Some(limit), Some(&x0)) = (t.panic_below_x0, t.x.first())
                && x0 < limit
            {
                panic!("injected fault: x[0] = {x0} is below {limit}");
            }
            match t.problem.try_objectives(&t.x) {
                Ok(values) => Outcome::Objectives(values),
                Err(e) => Outcome::Failed(e.to_string()),
            }
        }
    }
}

/// The reason a failed evaluation records for a panic: its message.
fn panic_reason(p: &(dyn std::any::Any + Send)) -> String {
    let message = if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "non-string panic payload".to_string()
    };
    format!("the simulation panicked: {message}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zdt1(x0: f64, panic_below_x0: Option<f64>) -> Task {
        let mut x = vec![0.0; 30];
        x[0] = x0;
        Task::Test(TestTask {
            problem: TestProblem::Zdt1,
            x,
            panic_below_x0,
        })
    }

    #[test]
    fn a_panic_becomes_a_failure_with_its_message() {
        assert_eq!(
            evaluate(&zdt1(0.01, Some(0.05))),
            Outcome::Failed(
                "the simulation panicked: injected fault: x[0] = 0.01 is below 0.05".into()
            )
        );
        assert_eq!(
            evaluate(&zdt1(0.25, Some(0.05))),
            Outcome::Objectives(vec![0.25, 0.5])
        );
        assert_eq!(
            panic_reason(&7_u8),
            "the simulation panicked: non-string panic payload"
        );
    }

    #[test]
    fn a_bad_point_is_a_failure_not_a_panic() {
        let t = Task::Test(TestTask {
            problem: TestProblem::Zdt1,
            x: vec![0.5; 3],
            panic_below_x0: None,
        });
        assert!(matches!(evaluate(&t), Outcome::Failed(r) if r.contains("30 variables")));
    }
}
