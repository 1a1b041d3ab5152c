//! Unit tests of the variation operators: bounds, η behaviour (measured), integer genes,
//! and the binary tournament's rules.

use nsga::VarSpec;
use nsga::operators::{
    Contender, PmParams, SbxParams, TournamentKind, polynomial_mutation, repair, sample, sbx,
    tournament_a_wins,
};
use rand::SeedableRng;
use rand_chacha::ChaCha12Rng;

fn vars(n: usize) -> Vec<VarSpec> {
    (0..n)
        .map(|_| VarSpec {
            lo: -1.0,
            hi: 2.0,
            integer: false,
        })
        .collect()
}

fn sbx_params(eta: f64) -> SbxParams {
    SbxParams {
        probability: 1.0,
        eta,
        var_probability: 1.0,
        swap_probability: 0.5,
    }
}

fn pm_params(eta: f64) -> PmParams {
    PmParams {
        probability: 1.0,
        eta,
        var_probability: 1.0,
    }
}

#[test]
fn sbx_children_stay_in_bounds_even_at_the_bounds() {
    let v = vars(4);
    let mut rng = ChaCha12Rng::seed_from_u64(1);
    let p1 = [-1.0, 2.0, -0.99, 1.5];
    let p2 = [2.0, -1.0, 1.99, 1.6];
    for eta in [0.5, 2.0, 15.0, 100.0] {
        for _ in 0..2000 {
            let (c1, c2) = sbx(&p1, &p2, &v, &sbx_params(eta), &mut rng);
            for x in c1.iter().chain(&c2) {
                assert!((-1.0..=2.0).contains(x), "child {x} out of bounds");
            }
        }
    }
}

/// Mean distance from a child to its nearer parent, over many trials.
fn sbx_spread(eta: f64) -> f64 {
    let v = vars(1);
    let mut rng = ChaCha12Rng::seed_from_u64(2);
    let (p1, p2) = ([0.2], [0.8]);
    let mut total = 0.0;
    let trials = 5000;
    for _ in 0..trials {
        let (c1, c2) = sbx(&p1, &p2, &v, &sbx_params(eta), &mut rng);
        for c in [c1[0], c2[0]] {
            total += (c - 0.2).abs().min((c - 0.8).abs());
        }
    }
    total / (2 * trials) as f64
}

#[test]
fn larger_sbx_eta_gives_children_closer_to_parents() {
    let (wide, mid, narrow) = (sbx_spread(1.0), sbx_spread(15.0), sbx_spread(100.0));
    assert!(
        wide > 1.5 * mid && mid > 1.5 * narrow,
        "{wide} {mid} {narrow}"
    );
    // SBX's spread factor for eta = 15 has E|beta - 1| ~ 1/(eta+2): with parents 0.6
    // apart a child is on average ~0.6 * 0.5 * E|beta - 1| from its parent, well under 0.05.
    assert!(mid < 0.05, "{mid}");
}

#[test]
fn sbx_preserves_the_parents_mean_away_from_bounds() {
    // Unbounded-like case: the two children are symmetric about the parents' mean.
    let v = vec![VarSpec {
        lo: -100.0,
        hi: 100.0,
        integer: false,
    }];
    let mut rng = ChaCha12Rng::seed_from_u64(3);
    for _ in 0..200 {
        let (c1, c2) = sbx(&[0.3], &[0.5], &v, &sbx_params(15.0), &mut rng);
        assert!(((c1[0] + c2[0]) / 2.0 - 0.4).abs() < 1e-9);
    }
}

fn pm_spread(eta: f64) -> f64 {
    let v = vars(1);
    let mut rng = ChaCha12Rng::seed_from_u64(4);
    let trials = 5000;
    let mut total = 0.0;
    for _ in 0..trials {
        let mut x = [0.5];
        polynomial_mutation(&mut x, &v, &pm_params(eta), &mut rng);
        assert!((-1.0..=2.0).contains(&x[0]));
        total += (x[0] - 0.5).abs();
    }
    total / trials as f64
}

#[test]
fn larger_pm_eta_gives_smaller_steps_and_bounds_hold() {
    let (wide, mid, narrow) = (pm_spread(1.0), pm_spread(20.0), pm_spread(200.0));
    assert!(
        wide > 2.0 * mid && mid > 2.0 * narrow,
        "{wide} {mid} {narrow}"
    );
    // Near a bound too.
    let v = vars(2);
    let mut rng = ChaCha12Rng::seed_from_u64(5);
    for _ in 0..5000 {
        let mut x = [-1.0, 2.0];
        polynomial_mutation(&mut x, &v, &pm_params(0.5), &mut rng);
        assert!(x.iter().all(|g| (-1.0..=2.0).contains(g)));
    }
}

#[test]
fn pm_probabilities_are_honoured() {
    let v = vars(100);
    let mut rng = ChaCha12Rng::seed_from_u64(6);
    let params = PmParams {
        probability: 1.0,
        eta: 20.0,
        var_probability: 0.1,
    };
    let mut changed = 0;
    for _ in 0..100 {
        let mut x = vec![0.5; 100];
        polynomial_mutation(&mut x, &v, &params, &mut rng);
        changed += x.iter().filter(|g| **g != 0.5).count();
    }
    // 10,000 Bernoulli(0.1) trials: mean 1000, sd 30.
    assert!((850..1150).contains(&changed), "{changed}");
    let never = PmParams {
        probability: 0.0,
        ..params
    };
    let mut x = vec![0.5; 100];
    polynomial_mutation(&mut x, &v, &never, &mut rng);
    assert!(x.iter().all(|g| *g == 0.5));
}

#[test]
fn integer_genes_take_every_value_and_only_integers() {
    let v = vec![VarSpec {
        lo: 2.0,
        hi: 6.0,
        integer: true,
    }];
    let mut rng = ChaCha12Rng::seed_from_u64(7);
    let mut seen_sample = [0usize; 7];
    let mut seen_var = [0usize; 7];
    for _ in 0..4000 {
        let s = sample(&v, &mut rng);
        seen_sample[s[0] as usize] += 1;
        let (mut c1, _) = sbx(&[2.0], &[6.0], &v, &sbx_params(2.0), &mut rng);
        polynomial_mutation(&mut c1, &v, &pm_params(2.0), &mut rng);
        assert_eq!(c1[0].fract(), 0.0);
        seen_var[c1[0] as usize] += 1;
    }
    for k in 2..=6 {
        assert!(
            seen_sample[k] > 0 && seen_var[k] > 0,
            "value {k} never produced"
        );
    }
    assert_eq!(
        seen_sample[0] + seen_sample[1] + seen_var[0] + seen_var[1],
        0
    );
}

#[test]
fn repair_clamps_and_rounds() {
    let v = vec![
        VarSpec {
            lo: 0.0,
            hi: 1.0,
            integer: false,
        },
        VarSpec {
            lo: 1.5,
            hi: 4.5,
            integer: true,
        },
    ];
    let mut x = [1.7, 4.6];
    repair(&mut x, &v);
    assert_eq!(x, [1.0, 4.0]);
    let mut x = [-0.2, 1.5];
    repair(&mut x, &v);
    assert_eq!(x, [0.0, 2.0]);
}

#[test]
fn tournament_rules() {
    use TournamentKind::{Dominance, Rank};
    let mut rng = ChaCha12Rng::seed_from_u64(8);
    let c = |o: &'static [f64], violation: f64, crowding: f64, rank: u32| Contender {
        objectives: o,
        violation,
        crowding,
        rank,
    };
    for kind in [Rank, Dominance] {
        // Feasible beats infeasible even with worse objectives.
        let (a, b) = (c(&[9.0, 9.0], 0.0, 0.0, 3), c(&[0.0, 0.0], 0.1, 9.0, 0));
        assert!(tournament_a_wins(&a, &b, kind, &mut rng));
        // Of two infeasible, the smaller violation wins.
        let (a, b) = (c(&[0.0, 0.0], 0.5, 9.0, 1), c(&[9.0, 9.0], 0.2, 0.0, 2));
        assert!(!tournament_a_wins(&a, &b, kind, &mut rng));
        // Dominance (and the rank it implies) beats crowding.
        let (a, b) = (c(&[0.0, 0.0], 0.0, 0.0, 0), c(&[1.0, 1.0], 0.0, 9.0, 1));
        assert!(tournament_a_wins(&a, &b, kind, &mut rng));
        // Same rank, incomparable: larger crowding wins.
        let (a, b) = (c(&[0.0, 1.0], 0.0, 0.1, 0), c(&[1.0, 0.0], 0.0, 0.2, 0));
        assert!(!tournament_a_wins(&a, &b, kind, &mut rng));
        // Full tie: both outcomes happen.
        let (a, b) = (c(&[0.0, 1.0], 0.0, 1.0, 0), c(&[1.0, 0.0], 0.0, 1.0, 0));
        let wins = (0..200)
            .filter(|_| tournament_a_wins(&a, &b, kind, &mut rng))
            .count();
        assert!((50..150).contains(&wins), "{wins}");
    }
    // Incomparable but in different fronts: rank decides under Rank, crowding under
    // Dominance.
    let (a, b) = (c(&[0.0, 5.0], 0.0, 0.0, 0), c(&[5.0, 0.0], 0.0, 9.0, 1));
    assert!(tournament_a_wins(&a, &b, Rank, &mut rng));
    assert!(!tournament_a_wins(&a, &b, Dominance, &mut rng));
}
