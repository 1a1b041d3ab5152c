//! Polynomial fit and order selection on synthetic data with known polynomials, checked
//! against an independent solver (normal equations by Gaussian elimination, here).

use analysis::fit::{fit, loo_mse, select_order};

/// Deterministic noise in [-amp, amp] (a 64-bit LCG), so the test is reproducible.
fn noise(n: usize, amp: f64, seed: u64) -> Vec<f64> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            amp * (2.0 * ((s >> 11) as f64 / (1u64 << 53) as f64) - 1.0)
        })
        .collect()
}

/// Independent least squares: normal equations AᵀA c = Aᵀy by Gaussian elimination
/// with partial pivoting. Indexed loops read like the textbook algorithm.
#[allow(clippy::needless_range_loop)]
fn normal_equations(x: &[f64], y: &[f64], order: usize) -> Vec<f64> {
    let p = order + 1;
    let mut m = vec![vec![0.0; p + 1]; p];
    for (xi, yi) in x.iter().zip(y) {
        for r in 0..p {
            for c in 0..p {
                m[r][c] += xi.powi((r + c) as i32);
            }
            m[r][p] += yi * xi.powi(r as i32);
        }
    }
    for k in 0..p {
        let piv = (k..p)
            .max_by(|a, b| m[*a][k].abs().total_cmp(&m[*b][k].abs()))
            .unwrap();
        m.swap(k, piv);
        for r in k + 1..p {
            let f = m[r][k] / m[k][k];
            for c in k..=p {
                m[r][c] -= f * m[k][c];
            }
        }
    }
    let mut c = vec![0.0; p];
    for k in (0..p).rev() {
        let s: f64 = (k + 1..p).map(|j| m[k][j] * c[j]).sum();
        c[k] = (m[k][p] - s) / m[k][k];
    }
    c
}

#[test]
fn exact_cubic_is_recovered() {
    let x: Vec<f64> = (0..12).map(|i| 0.1 + 0.07 * i as f64).collect();
    let truth = [0.4, -1.5, 2.0, -0.8];
    let y: Vec<f64> = x
        .iter()
        .map(|x| {
            truth
                .iter()
                .enumerate()
                .map(|(i, c)| c * x.powi(i as i32))
                .sum()
        })
        .collect();
    let f = fit(&x, &y, 3).unwrap();
    for (a, b) in f.coeffs.iter().zip(truth) {
        assert!((a - b).abs() < 1e-9, "{:?}", f.coeffs);
    }
    assert!(f.rss < 1e-20);
    assert!((f.r2 - 1.0).abs() < 1e-12);
}

#[test]
fn noisy_quadratic_matches_normal_equations_and_is_selected() {
    let n = 24;
    let x: Vec<f64> = (0..n)
        .map(|i| 0.1 + 0.8 * i as f64 / (n - 1) as f64)
        .collect();
    let e = noise(n, 0.03, 7);
    let y: Vec<f64> = x
        .iter()
        .zip(&e)
        .map(|(x, e)| -0.2 + 2.2 * x - 3.2 * x * x + e)
        .collect();
    for order in 1..=4 {
        let f = fit(&x, &y, order).unwrap();
        let c = normal_equations(&x, &y, order);
        for (a, b) in f.coeffs.iter().zip(&c) {
            assert!(
                (a - b).abs() < 1e-6 * (1.0 + b.abs()),
                "order {order}: {a} vs {b}"
            );
        }
    }
    let sel = select_order(&x, &y, 4).unwrap();
    assert_eq!(sel.chosen_order, 2, "{sel:?}");
    let f = sel.chosen();
    assert!((f.coeffs[0] + 0.2).abs() < 0.05);
    assert!((f.coeffs[1] - 2.2).abs() < 0.25);
    assert!((f.coeffs[2] + 3.2).abs() < 0.25);
    let (vx, _, is_max) = f.vertex().unwrap();
    assert!(is_max);
    assert!((vx - 2.2 / 6.4).abs() < 0.03, "vertex {vx}");
    // Slope is the derivative.
    let h = 1e-6;
    assert!((f.slope(0.7) - (f.eval(0.7 + h) - f.eval(0.7 - h)) / (2.0 * h)).abs() < 1e-6);
}

#[test]
fn noisy_line_selects_order_one() {
    let n = 20;
    let x: Vec<f64> = (0..n).map(|i| i as f64 / n as f64).collect();
    let e = noise(n, 0.05, 11);
    let y: Vec<f64> = x.iter().zip(&e).map(|(x, e)| 1.0 - 2.0 * x + e).collect();
    let sel = select_order(&x, &y, 4).unwrap();
    assert_eq!(sel.chosen_order, 1, "{sel:?}");
    assert!(sel.chosen().vertex().is_none());
}

#[test]
fn loo_of_exact_line_is_zero_and_too_few_points_error() {
    let x = [0.0, 1.0, 2.0, 3.0, 4.0];
    let y = [1.0, 3.0, 5.0, 7.0, 9.0];
    assert!(loo_mse(&x, &y, 1).unwrap() < 1e-20);
    assert!(fit(&x[..2], &y[..2], 2).is_err());
    // All x equal: no line can be fitted.
    assert!(fit(&[0.5; 6], &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0], 1).is_err());
    let err = select_order(&x[..4], &y[..4], 4).unwrap_err().to_string();
    assert!(err.contains("too few"), "{err}");
    assert!(fit(&[0.0, f64::NAN, 1.0], &[0.0, 1.0, 2.0], 1).is_err());
}
