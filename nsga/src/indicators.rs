//! Quality indicators of an objective-vector set (minimised objectives).
//!
//! - [`hypervolume`]: the Lebesgue measure of the region dominated by the set and
//!   bounded by a reference point, exact for 1, 2 and 3 objectives. Points not strictly
//!   better than the reference in every objective contribute nothing (the convention of
//!   pymoo's `HV`). Objectives are *not* normalised: with reference 1.1 the ZDT3 front,
//!   whose f2 goes down to −0.77, scores above 1.21.
//!   - 2-D: sort by f1 and sum the rectangles of the staircase, O(n log n).
//!   - 3-D: sweep in f3; the 2-D staircase of the points seen so far is kept sorted and
//!     its area updated on each insertion, O(n²) worst case, fine for populations.
//! - [`igd`]: inverted generational distance, the mean over a reference front of the
//!   Euclidean distance to the nearest point of the set.

use crate::{Error, Result};

/// Exact hypervolume of `points` (each of length `reference.len()`) with respect to
/// `reference`. Supports 1 to 3 objectives; more is an [`Error::Invalid`].
pub fn hypervolume(points: &[Vec<f64>], reference: &[f64]) -> Result<f64> {
    let m = reference.len();
    if !(1..=3).contains(&m) {
        return Err(Error::invalid(
            "reference",
            format!("exact hypervolume supports 1 to 3 objectives, got {m}"),
        ));
    }
    if let Some(p) = points.iter().find(|p| p.len() != m) {
        return Err(Error::invalid(
            "points",
            format!("every point needs {m} objectives, one has {}", p.len()),
        ));
    }
    if points
        .iter()
        .flatten()
        .chain(reference)
        .any(|v| !v.is_finite())
    {
        return Err(Error::invalid("points", "objective values must be finite"));
    }
    let inside: Vec<&Vec<f64>> = points
        .iter()
        .filter(|p| p.iter().zip(reference).all(|(v, r)| v < r))
        .collect();
    Ok(match m {
        1 => inside
            .iter()
            .map(|p| reference[0] - p[0])
            .fold(0.0, f64::max),
        2 => {
            let mut pts: Vec<(f64, f64)> = inside.iter().map(|p| (p[0], p[1])).collect();
            hv2(&mut pts, reference[0], reference[1])
        }
        _ => hv3(&inside, reference),
    })
}

/// 2-D hypervolume of points all strictly inside the reference box.
fn hv2(pts: &mut [(f64, f64)], r1: f64, r2: f64) -> f64 {
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let mut area = 0.0;
    let mut best_f2 = r2;
    for &(f1, f2) in pts.iter() {
        if f2 < best_f2 {
            // The horizontal slab [f2, best_f2) is dominated from f1 to r1: every point
            // reaching below best_f2 has f1 at least this one's.
            area += (r1 - f1) * (best_f2 - f2);
            best_f2 = f2;
        }
    }
    area
}

/// 3-D hypervolume of points all strictly inside the reference box.
fn hv3(inside: &[&Vec<f64>], r: &[f64]) -> f64 {
    let mut pts: Vec<[f64; 3]> = inside.iter().map(|p| [p[0], p[1], p[2]]).collect();
    pts.sort_by(|a, b| a[2].total_cmp(&b[2]));
    // stair: mutually non-dominated (f1, f2), f1 ascending, f2 descending.
    let mut stair: Vec<(f64, f64)> = Vec::new();
    let mut area = 0.0;
    let mut volume = 0.0;
    for (i, p) in pts.iter().enumerate() {
        let (x, y) = (p[0], p[1]);
        let pos = stair.partition_point(|e| e.0 <= x);
        let dominated = pos > 0 && stair[pos - 1].1 <= y;
        if !dominated {
            // Remove the points the new one dominates (f1 >= x, f2 >= y), a run from pos.
            let end = pos + stair[pos..].iter().take_while(|e| e.1 >= y).count();
            stair.splice(pos..end, std::iter::once((x, y)));
            area = stair_area(&stair, r[0], r[1]);
        }
        let next_z = pts.get(i + 1).map_or(r[2], |q| q[2]);
        volume += area * (next_z - p[2]);
    }
    volume
}

/// Area dominated by a staircase already sorted by f1 (f2 descending).
fn stair_area(stair: &[(f64, f64)], r1: f64, r2: f64) -> f64 {
    let mut area = 0.0;
    let mut top = r2;
    for &(f1, f2) in stair {
        area += (r1 - f1) * (top - f2);
        top = f2;
    }
    area
}

/// Inverted generational distance of `points` against `reference_front`: the mean
/// Euclidean distance from each reference point to its nearest point of the set.
pub fn igd(points: &[Vec<f64>], reference_front: &[Vec<f64>]) -> Result<f64> {
    if points.is_empty() || reference_front.is_empty() {
        return Err(Error::invalid(
            "points",
            "IGD needs a non-empty set and a non-empty reference front",
        ));
    }
    let m = reference_front[0].len();
    if points.iter().chain(reference_front).any(|p| p.len() != m) {
        return Err(Error::invalid(
            "points",
            format!("every point needs {m} objectives"),
        ));
    }
    let total: f64 = reference_front
        .iter()
        .map(|r| {
            points
                .iter()
                .map(|p| p.iter().zip(r).map(|(a, b)| (a - b) * (a - b)).sum::<f64>())
                .fold(f64::INFINITY, f64::min)
                .sqrt()
        })
        .sum();
    Ok(total / reference_front.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_2d() {
        // Staircase (1,3) (2,2) (3,1) with ref (4,4): 3 + 2*... = 1*3 + 1*2 + 1*1 = 6.
        let pts = vec![
            vec![3.0, 1.0],
            vec![1.0, 3.0],
            vec![2.0, 2.0],
            vec![2.5, 2.5],
        ];
        assert!((hypervolume(&pts, &[4.0, 4.0]).unwrap() - 6.0).abs() < 1e-12);
        // A point on the reference boundary adds nothing.
        let pts = vec![vec![4.0, 0.0], vec![1.0, 3.0]];
        assert!((hypervolume(&pts, &[4.0, 4.0]).unwrap() - 3.0).abs() < 1e-12);
    }

    #[test]
    fn hand_computed_3d() {
        // One point: a box. Two points (0,0,1) and (1,1,0), ref (2,2,2):
        // box A = 2*2*1 = 4, box B = 1*1*2 = 2, overlap = 1*1*1 = 1 -> 5.
        let one = vec![vec![0.5, 0.5, 0.5]];
        assert!((hypervolume(&one, &[1.0, 2.0, 3.0]).unwrap() - 0.5 * 1.5 * 2.5).abs() < 1e-12);
        let two = vec![vec![0.0, 0.0, 1.0], vec![1.0, 1.0, 0.0]];
        assert!((hypervolume(&two, &[2.0, 2.0, 2.0]).unwrap() - 5.0).abs() < 1e-12);
    }

    #[test]
    fn igd_of_the_front_itself_is_zero() {
        let front = vec![vec![0.0, 1.0], vec![1.0, 0.0]];
        assert_eq!(igd(&front, &front).unwrap(), 0.0);
        let shifted = vec![vec![0.0, 2.0], vec![1.0, 1.0]];
        assert!((igd(&shifted, &front).unwrap() - 1.0).abs() < 1e-12);
    }
}
