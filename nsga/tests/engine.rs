//! The engine's contracts: ask/tell in any order, determinism, bit-identical resume,
//! failed evaluations, maximised objectives, integer genes, typed errors.

use nsga::Error;
use nsga::{
    Config, Engine, EngineState, FAILED_VIOLATION, Outcome, Problem, ProblemSpec, Sense,
    TestProblem, Told, VarSpec, run,
};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha12Rng;

fn small_config() -> Config {
    Config {
        population_size: 20,
        generations: 15,
        ..Config::default()
    }
}

/// Drive an engine to the end, telling each generation in an order given by `order`.
fn drive(
    engine: &mut Engine,
    problem: &dyn Problem,
    mut order: impl FnMut(u64, &mut Vec<usize>),
) -> Vec<EngineState> {
    let mut states = Vec::new();
    while let Some(batch) = engine.ask() {
        let mut idx: Vec<usize> = (0..batch.designs.len()).collect();
        order(batch.generation, &mut idx);
        if idx.is_empty() {
            break;
        }
        for i in idx {
            let (key, genes) = &batch.designs[i];
            engine.tell(*key, problem.evaluate(genes)).expect("tell");
        }
        states.push(engine.state().clone());
    }
    states
}

#[test]
fn shuffled_results_give_a_bit_identical_run() {
    let p = TestProblem::Zdt1;
    let mut a = Engine::new(p.spec(), small_config(), 42).unwrap();
    let mut b = Engine::new(p.spec(), small_config(), 42).unwrap();
    let sa = drive(&mut a, &p, |_, _| {});
    let mut rng = ChaCha12Rng::seed_from_u64(99);
    let sb = drive(&mut b, &p, |_, idx| idx.shuffle(&mut rng));
    assert_eq!(sa.len(), 15);
    // Bit-identical: compare the serialised states (f64 printed exactly round-trips).
    for (x, y) in sa.iter().zip(&sb) {
        assert_eq!(
            serde_json::to_string(x).unwrap(),
            serde_json::to_string(y).unwrap()
        );
    }
}

#[test]
fn different_seeds_differ_and_same_seed_repeats() {
    let p = TestProblem::Zdt2;
    let r1 = run(&p, small_config(), 1).unwrap();
    let r1b = run(&p, small_config(), 1).unwrap();
    let r2 = run(&p, small_config(), 2).unwrap();
    assert_eq!(r1, r1b);
    assert_ne!(r1.front, r2.front);
}

#[test]
fn resume_from_serialised_state_is_bit_identical() {
    let p = TestProblem::Dtlz2;
    let mut full = Engine::new(p.spec(), small_config(), 7).unwrap();
    let states = drive(&mut full, &p, |_, _| {});
    // Stop after generation 6, store as JSON, resume, finish.
    let stored = serde_json::to_string(&states[5]).unwrap();
    let restored: EngineState = serde_json::from_str(&stored).unwrap();
    let mut resumed = Engine::from_state(restored).unwrap();
    assert_eq!(resumed.generation(), 6);
    let rest = drive(&mut resumed, &p, |_, _| {});
    assert_eq!(rest.last(), states.last());
    assert_eq!(
        serde_json::to_string(rest.last().unwrap()).unwrap(),
        serde_json::to_string(states.last().unwrap()).unwrap()
    );
}

#[test]
fn resume_mid_generation_re_asks_the_same_designs() {
    let p = TestProblem::Zdt3;
    let mut e = Engine::new(p.spec(), small_config(), 3).unwrap();
    drive(&mut e, &p, |g, idx| {
        if g >= 3 {
            idx.clear();
        }
    });
    // Generation 3 was asked but nothing told: a fresh engine from the state agrees.
    let again = Engine::from_state(e.state().clone()).unwrap();
    assert_eq!(e.ask(), again.ask());
    assert_eq!(e.pending().len(), 20);
}

#[test]
fn counts_evaluations_with_the_initial_population() {
    let r = run(&TestProblem::Zdt6, small_config(), 1).unwrap();
    assert_eq!(r.evaluations, 20 * 15);
    assert_eq!(r.history.len(), 15);
    assert_eq!(r.history[0].evaluations, 20);
    // The front approaches the analytic one over the run.
    let first = r.history[0].igd.unwrap();
    let last = r.history.last().unwrap().igd.unwrap();
    assert!(last < first, "{first} -> {last}");
}

#[test]
fn tell_errors_are_typed_and_harmless() {
    let p = TestProblem::Zdt1;
    let mut e = Engine::new(p.spec(), small_config(), 1).unwrap();
    let batch = e.ask().unwrap();
    let (key, genes) = batch.designs[0].clone();
    let outcome = p.evaluate(&genes);
    assert!(matches!(
        e.tell(nsga::Key::new(5, 0), outcome.clone()),
        Err(Error::WrongGeneration {
            got: 5,
            expected: 0
        })
    ));
    assert!(matches!(
        e.tell(nsga::Key::new(0, 20), outcome.clone()),
        Err(Error::UnknownKey { .. })
    ));
    let wrong_len = Outcome::Evaluated {
        objectives: vec![1.0],
        violations: vec![],
    };
    assert!(matches!(e.tell(key, wrong_len), Err(Error::Invalid { .. })));
    assert_eq!(
        e.tell(key, outcome.clone()).unwrap(),
        Told::Pending { remaining: 19 }
    );
    assert!(matches!(
        e.tell(key, outcome),
        Err(Error::DuplicateResult { .. })
    ));
}

/// Minimise (x - 0.3)² and (x - 0.7)²... but designs with x > 0.9 crash the "simulator",
/// and the constraint x <= 0.8 is reported.
struct Crashy;

impl Problem for Crashy {
    fn spec(&self) -> ProblemSpec {
        ProblemSpec {
            vars: vec![VarSpec {
                lo: 0.0,
                hi: 1.0,
                integer: false,
            }],
            objectives: vec![Sense::Minimize, Sense::Minimize],
            constraints: 1,
        }
    }
    fn evaluate(&self, x: &[f64]) -> Outcome {
        if x[0] > 0.9 {
            return Outcome::Failed {
                reason: "crashed".into(),
            };
        }
        Outcome::Evaluated {
            objectives: vec![(x[0] - 0.3).powi(2), (x[0] - 0.7).powi(2)],
            violations: vec![x[0] - 0.8],
        }
    }
}

#[test]
fn failed_and_infeasible_designs_never_survive_over_feasible_ones() {
    let config = Config {
        generations: 40,
        ..small_config()
    };
    let mut e = Engine::new(Crashy.spec(), config, 11).unwrap();
    let states = drive(&mut e, &Crashy, |_, _| {});
    let g0 = &states[0].population;
    assert!(
        g0.iter()
            .any(|i| i.violation == FAILED_VIOLATION && i.objectives.is_none()),
        "the initial sample should contain a crash"
    );
    let last = &states.last().unwrap().population;
    assert!(
        last.iter().all(|i| i.is_feasible()),
        "plenty of feasible designs exist"
    );
    for ind in e.front() {
        assert!(
            ind.genes[0] > 0.29 && ind.genes[0] < 0.71,
            "{:?}",
            ind.genes
        );
    }
}

/// Maximise the blade count times a continuous gene, minimise the blade count: the
/// front is every blade count 1..=5 with the continuous gene at 1.
struct Blades;

impl Problem for Blades {
    fn spec(&self) -> ProblemSpec {
        ProblemSpec {
            vars: vec![
                VarSpec {
                    lo: 1.0,
                    hi: 5.0,
                    integer: true,
                },
                VarSpec {
                    lo: 0.0,
                    hi: 1.0,
                    integer: false,
                },
            ],
            objectives: vec![Sense::Maximize, Sense::Minimize],
            constraints: 0,
        }
    }
    fn evaluate(&self, x: &[f64]) -> Outcome {
        Outcome::Evaluated {
            objectives: vec![x[0] * x[1], x[0]],
            violations: vec![],
        }
    }
}

#[test]
fn integer_gene_and_maximised_objective() {
    let config = Config {
        population_size: 12,
        generations: 40,
        ..Config::default()
    };
    let r = run(&Blades, config, 5).unwrap();
    let mut blades: Vec<i64> = r.front.iter().map(|i| i.genes[0] as i64).collect();
    assert!(r.front.iter().all(|i| i.genes[0].fract() == 0.0));
    blades.sort_unstable();
    blades.dedup();
    assert_eq!(blades, vec![1, 2, 3, 4, 5]);
    // Maximising lift: the continuous gene is driven to its upper bound.
    assert!(r.front.iter().all(|i| i.genes[1] > 0.95), "{:?}", r.front);
}

#[test]
fn config_validation_names_the_field_and_defaults_are_pymoo() {
    let d = Config::default();
    assert_eq!(
        (
            d.population_size,
            d.crossover_probability,
            d.crossover_eta,
            d.mutation_eta
        ),
        (100, 0.9, 15.0, 20.0)
    );
    assert_eq!(d.pm(30).var_probability, 1.0 / 30.0);
    assert_eq!(d.sbx().var_probability, 0.5);
    let bad = Config {
        population_size: 3,
        ..d.clone()
    };
    assert!(
        matches!(bad.validate(), Err(Error::Invalid { field, .. }) if field == "population_size")
    );
    let bad = Config {
        crossover_eta: -1.0,
        ..d.clone()
    };
    assert!(
        matches!(bad.validate(), Err(Error::Invalid { field, .. }) if field == "crossover_eta")
    );
    let bad = Config {
        mutation_var_probability: Some(1.5),
        ..d.clone()
    };
    assert!(Engine::new(TestProblem::Zdt1.spec(), bad, 0).is_err());
    // Unknown fields are refused; missing ones default.
    assert!(serde_json::from_str::<Config>(r#"{"pop": 10}"#).is_err());
    let c: Config = serde_json::from_str(r#"{"population_size": 10}"#).unwrap();
    assert_eq!(
        c,
        Config {
            population_size: 10,
            ..Config::default()
        }
    );
}

#[test]
fn tampered_state_is_refused() {
    let p = TestProblem::Zdt1;
    let mut e = Engine::new(p.spec(), small_config(), 1).unwrap();
    drive(&mut e, &p, |g, idx| {
        if g >= 2 {
            idx.clear()
        }
    });
    let mut s = e.state().clone();
    s.population.pop();
    assert!(matches!(Engine::from_state(s), Err(Error::Invalid { .. })));
}

#[test]
fn a_changed_constraint_steers_the_next_generation_and_resumes_identically() {
    let p = TestProblem::Zdt1;
    let mut e = Engine::new(p.spec(), small_config(), 5).unwrap();
    drive(&mut e, &p, |g, idx| {
        if g >= 4 {
            idx.clear();
        }
    });
    let before = e.ask().unwrap();
    // Forbid the left half of the front (x0 < 0.5) from now on.
    let forbid = |ind: &nsga::Individual| if ind.genes[0] < 0.5 { 1.0 } else { 0.0 };
    let mut resumed = Engine::from_state(e.state().clone()).unwrap();
    e.reconstrain(forbid).unwrap();
    resumed.reconstrain(forbid).unwrap();
    let after = e.ask().unwrap();
    assert_ne!(
        before, after,
        "the offspring are bred from the re-ranked population"
    );
    assert_eq!(
        after,
        resumed.ask().unwrap(),
        "deterministic from the state"
    );
    let feasible: Vec<bool> = e.population().iter().map(|i| i.is_feasible()).collect();
    assert!(feasible.iter().any(|f| !f) && feasible.iter().any(|f| *f));
    for ind in e.front() {
        assert!(ind.genes[0] >= 0.5, "the front keeps only allowed designs");
    }
    // Once a result of the new generation is told, the constraint cannot change.
    let (key, genes) = &after.designs[0];
    e.tell(*key, p.evaluate(genes)).unwrap();
    assert!(e.reconstrain(forbid).is_err());
}

#[test]
fn a_revised_lie_leaves_the_front_and_a_revision_with_the_truth_changes_nothing_else() {
    let p = TestProblem::Zdt1;
    let mut honest = Engine::new(p.spec(), small_config(), 9).unwrap();
    drive(&mut honest, &p, |g, idx| {
        if g >= 3 {
            idx.clear();
        }
    });
    // The same run, but one result of generation 2 is a lie that dominates everything.
    let mut lied = Engine::new(p.spec(), small_config(), 9).unwrap();
    let mut liar_genes = None;
    while lied.generation() <= 3 {
        let batch = lied.ask().unwrap();
        for (key, genes) in &batch.designs {
            let outcome = if key.generation == 2 && key.index == 0 {
                liar_genes = Some(genes.clone());
                nsga::Outcome::Evaluated {
                    objectives: vec![-1e300, -1e300],
                    violations: Vec::new(),
                }
            } else {
                p.evaluate(genes)
            };
            lied.tell(*key, outcome).unwrap();
        }
    }
    let liar_genes = liar_genes.unwrap();
    assert_eq!(
        lied.front().len(),
        1,
        "the lie dominates the whole population"
    );
    let n = lied
        .revise(|ind| (ind.genes == liar_genes).then(|| p.evaluate(&ind.genes)))
        .unwrap();
    assert!(
        n >= 1,
        "the lied-about design (and any clone of it) is revised"
    );
    for ind in lied.front() {
        let truth = p.evaluate(&ind.genes);
        let nsga::Outcome::Evaluated { objectives, .. } = truth else {
            panic!("ZDT1 does not fail");
        };
        assert_eq!(ind.objectives.as_deref(), Some(&objectives[..]));
    }
    assert!(
        lied.front().len() > 1,
        "the front is re-ranked without the lie"
    );
    // Revising with the true values of honest results changes nothing.
    let before = honest.ask().unwrap();
    let n = honest.revise(|ind| Some(p.evaluate(&ind.genes))).unwrap();
    assert_eq!(n, honest.population().len());
    assert_eq!(honest.ask().unwrap(), before, "the same offspring are bred");
    // Not once a result of the next generation is told.
    let (key, genes) = &before.designs[0];
    honest.tell(*key, p.evaluate(genes)).unwrap();
    assert!(honest.revise(|_| None).is_err());
}
