//! Hypervolume against Monte-Carlo estimates and analytic fronts; IGD sanity.

use nsga::indicators::{hypervolume, igd};
use nsga::sort::dominates;
use nsga::{Problem, TestProblem};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha12Rng;

fn monte_carlo(points: &[Vec<f64>], reference: &[f64], samples: usize, seed: u64) -> f64 {
    let mut rng = ChaCha12Rng::seed_from_u64(seed);
    let m = reference.len();
    let lo: Vec<f64> = (0..m)
        .map(|j| points.iter().map(|p| p[j]).fold(f64::INFINITY, f64::min))
        .collect();
    let box_volume: f64 = (0..m).map(|j| reference[j] - lo[j]).product();
    let mut hits = 0usize;
    let mut z = vec![0.0; m];
    for _ in 0..samples {
        for j in 0..m {
            z[j] = lo[j] + rng.random::<f64>() * (reference[j] - lo[j]);
        }
        if points.iter().any(|p| p.iter().zip(&z).all(|(a, b)| a <= b)) {
            hits += 1;
        }
    }
    box_volume * hits as f64 / samples as f64
}

#[test]
fn exact_hypervolume_agrees_with_monte_carlo() {
    let mut rng = ChaCha12Rng::seed_from_u64(1);
    for m in [2usize, 3] {
        for trial in 0..4 {
            let n = 5 + trial * 10;
            let pts: Vec<Vec<f64>> = (0..n)
                .map(|_| (0..m).map(|_| rng.random::<f64>()).collect())
                .collect();
            let reference = vec![1.1; m];
            let exact = hypervolume(&pts, &reference).unwrap();
            let samples = 200_000;
            let mc = monte_carlo(&pts, &reference, samples, trial as u64);
            // Binomial standard error of the estimate, times 5.
            let p = mc / 1.1f64.powi(m as i32);
            let tol = 5.0 * 1.1f64.powi(m as i32) * (p * (1.0 - p) / samples as f64).sqrt();
            assert!(
                (exact - mc).abs() < tol.max(1e-3),
                "m={m} n={n}: {exact} vs {mc}"
            );
        }
    }
}

#[test]
fn hypervolume_ignores_dominated_points_and_is_monotone() {
    let mut rng = ChaCha12Rng::seed_from_u64(2);
    let pts: Vec<Vec<f64>> = (0..60)
        .map(|_| (0..3).map(|_| rng.random::<f64>()).collect())
        .collect();
    let nd: Vec<Vec<f64>> = pts
        .iter()
        .filter(|p| !pts.iter().any(|q| dominates(q, p)))
        .cloned()
        .collect();
    let r = [1.1, 1.1, 1.1];
    let all = hypervolume(&pts, &r).unwrap();
    assert!((all - hypervolume(&nd, &r).unwrap()).abs() < 1e-12);
    let fewer = hypervolume(&pts[..30], &r).unwrap();
    assert!(fewer <= all);
}

#[test]
fn analytic_front_hypervolumes() {
    // ZDT1 front with ref 1.1: 1.21 - ∫(1 - √x) = 1.21 - 1/3, approached by dense samples.
    let f = TestProblem::Zdt1.reference_front().unwrap();
    let hv = hypervolume(&f, &[1.1, 1.1]).unwrap();
    assert!((hv - (1.21 - 1.0 / 3.0)).abs() < 2e-3, "{hv}");
    // ZDT2: 1.21 - 2/3.
    let f = TestProblem::Zdt2.reference_front().unwrap();
    let hv = hypervolume(&f, &[1.1, 1.1]).unwrap();
    assert!((hv - (1.21 - 2.0 / 3.0)).abs() < 2e-3, "{hv}");
    // DTLZ2: the octant of the unit sphere removed from the 1.1 cube: 1.331 - π/6,
    // approached from below by 231 points.
    let f = TestProblem::Dtlz2.reference_front().unwrap();
    let hv = hypervolume(&f, &[1.1, 1.1, 1.1]).unwrap();
    let exact = 1.331 - std::f64::consts::PI / 6.0;
    assert!(hv < exact && hv > exact - 0.08, "{hv}");
}

#[test]
fn hypervolume_rejects_bad_input() {
    assert!(hypervolume(&[vec![0.0; 4]], &[1.0; 4]).is_err());
    assert!(hypervolume(&[vec![0.0]], &[1.0, 1.0]).is_err());
    assert!(hypervolume(&[vec![f64::NAN, 0.0]], &[1.0, 1.0]).is_err());
    assert_eq!(hypervolume(&[], &[1.0, 1.0]).unwrap(), 0.0);
}

#[test]
fn igd_decreases_towards_the_front() {
    let f = TestProblem::Zdt1.reference_front().unwrap();
    let near: Vec<Vec<f64>> = f
        .iter()
        .step_by(10)
        .map(|p| vec![p[0], p[1] + 0.01])
        .collect();
    let far: Vec<Vec<f64>> = f
        .iter()
        .step_by(10)
        .map(|p| vec![p[0], p[1] + 0.5])
        .collect();
    let (a, b) = (igd(&near, &f).unwrap(), igd(&far, &f).unwrap());
    assert!(a < 0.02 && b > 0.3 && a < b, "{a} {b}");
}
