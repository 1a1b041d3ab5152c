//! The result bounds are loose enough for every real design and tight enough to matter:
//! random designs of the shipped paper campaign, simulated, sit well inside their
//! bounds, and the same figures inflated past a bound become a failed evaluation
//! naming it.

use eval::bounds::{FORCE_MARGIN, WingBounds};
use eval::{CampaignConfig, Evaluator, Outcome, Task};
use nsga::Outcome as EngineOutcome;
use rand::{RngExt, SeedableRng};

fn evaluator() -> Evaluator {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/paper.toml"
    ))
    .expect("examples/paper.toml");
    Evaluator::new(&CampaignConfig::from_toml(&text).expect("a valid config")).expect("evaluator")
}

/// The largest share of each bound the simulated designs use, over `n` random designs.
#[derive(Debug, Default)]
struct Use {
    lift: f64,
    torque: f64,
    power: f64,
    simulated: usize,
}

fn simulate_random_designs(ev: &Evaluator, n: usize) -> Use {
    let spec = ev.spec();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut used = Use::default();
    for _ in 0..n {
        let genes: Vec<f64> = spec
            .vars
            .iter()
            .map(|v| {
                let x = v.lo + rng.random::<f64>() * (v.hi - v.lo);
                if v.integer { x.round() } else { x }
            })
            .collect();
        let Ok(Task::Wing(task)) = ev.domain_task(&genes, None) else {
            continue;
        };
        let Outcome::Wing(f) = eval::evaluate(&Task::Wing(task.clone())) else {
            continue;
        };
        let b = WingBounds::of(&task.wing, &task.options);
        assert_eq!(
            b.check(&f),
            Ok(()),
            "a simulated design is within its bounds"
        );
        used.lift = used.lift.max(f.mean_lift_n.abs() / b.lift_abs_max_n);
        used.torque = used.torque.max(f.peak_torque_nm / b.torque_max_nm);
        used.power = used
            .power
            .max(f.mean_power_w / (f.peak_torque_nm * b.rate_max_rad_per_s));
        used.simulated += 1;
    }
    used
}

#[test]
fn simulated_designs_sit_well_inside_their_bounds() {
    let ev = evaluator();
    let used = simulate_random_designs(&ev, 40);
    eprintln!("largest share of each bound used: {used:?}");
    assert!(used.simulated >= 30, "{used:?}");
    // The margin is FORCE_MARGIN; real designs stay within a tenth of it of the
    // rigid-wing estimate (so a factor 100 below the bound would be suspicious too).
    assert!(used.lift < 1.0 / FORCE_MARGIN, "{used:?}");
    assert!(used.torque < 1.0 / FORCE_MARGIN, "{used:?}");
    assert!(used.power <= 1.0, "{used:?}");
    assert!(
        used.lift > 1e-4 && used.torque > 1e-3,
        "bounds far too loose: {used:?}"
    );
}

#[test]
fn figures_past_a_bound_are_a_failed_evaluation_naming_it() {
    let ev = evaluator();
    let genes: Vec<f64> = ev.spec().vars.iter().map(|v| (v.lo + v.hi) / 2.0).collect();
    let Ok(Task::Wing(task)) = ev.domain_task(&genes, None) else {
        panic!("the centre of the morphospace is a wing");
    };
    let Outcome::Wing(mut f) = eval::evaluate(&Task::Wing(task.clone())) else {
        panic!("the centre of the morphospace simulates");
    };
    let honest = ev.from_outcome(&Outcome::Wing(f.clone()), Some(&task.wing));
    assert!(matches!(honest, Ok(e) if matches!(e.outcome, EngineOutcome::Evaluated { .. })));
    f.mean_power_w = -5.0;
    f.mean_lift_n = 1e300;
    let lie = ev
        .from_outcome(&Outcome::Wing(f.clone()), Some(&task.wing))
        .expect("judged");
    let EngineOutcome::Failed { reason } = lie.outcome else {
        panic!("a lie is not a design: {lie:?}");
    };
    assert!(
        reason.starts_with(
            "result out of bounds: |mean_lift_n| = 1e300 N exceeds this design's bound"
        ),
        "{reason}"
    );
    assert!(
        ev.from_outcome(&Outcome::Wing(f), None).is_err(),
        "wing figures cannot be judged without their design"
    );
}
