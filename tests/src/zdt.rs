//! ZDT1 (Zitzler, Deb & Thiele 2000, "Comparison of multiobjective evolutionary
//! algorithms: empirical results", Evol. Comput. 8(2)), computed here for simulated
//! workers, independently of the coordinator's own implementation:
//! f1 = x1, g = 1 + 9/(n−1)·Σ_{i≥2} x_i, f2 = g·(1 − √(f1/g)), x ∈ [0, 1]ⁿ.
//!
//! The operations are in the same order as the coordinator's
//! (`nsga/src/test_problems.rs`), so the values agree bit for bit.

/// ZDT1's two objectives (both minimised) of `x`; `None` if `x` is empty.
pub fn zdt1(x: &[f64]) -> Option<[f64; 2]> {
    let (&f1, tail) = x.split_first()?;
    let n = x.len() as f64;
    let g = 1.0 + 9.0 / (n - 1.0) * tail.iter().sum::<f64>();
    let r = f1 / g;
    Some([f1, g * (1.0 - r.sqrt())])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        // On the Pareto front (tail all zero) g = 1 and f2 = 1 − √f1.
        let mut x = vec![0.0; 30];
        x[0] = 0.25;
        assert_eq!(zdt1(&x), Some([0.25, 0.5]));
        // All ones: g = 10, f2 = 10 (1 − √0.1).
        let y = vec![1.0; 30];
        let [f1, f2] = zdt1(&y).unwrap_or([f64::NAN; 2]);
        assert_eq!(f1, 1.0);
        assert!((f2 - 10.0 * (1.0 - 0.1f64.sqrt())).abs() < 1e-12);
        assert_eq!(zdt1(&[]), None);
    }
}
