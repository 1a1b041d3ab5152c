//! Cycle segmentation from the *measured* stroke position (not from the commanded
//! clock: the actuator lags, the controller's clock drifts and a rig may stretch a cycle).
//!
//! For an oscillating stroke a cycle starts at each upward crossing of the stroke's
//! centre line, `c = (max + min)/2` over the segmented span. A crossing counts only after
//! the signal has been below `c − h` since the last one (hysteresis `h` = half the
//! amplitude), so noise near the centre cannot make extra crossings. The crossing time is
//! interpolated linearly between the two samples around it. For a revolving stroke a
//! cycle starts each time the angle has advanced a further 2π from the first sample.
//!
//! The input should already be low-pass filtered (zero-phase, so no lag is added).

use std::f64::consts::TAU;

use crate::error::{Error, Result};

/// One complete cycle: `[start_s, end_s)` and the sample indices it covers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cycle {
    /// Interpolated start time, s.
    pub start_s: f64,
    /// Interpolated end time (the next cycle's start), s.
    pub end_s: f64,
    /// First sample index with `t ≥ start_s`.
    pub first: usize,
    /// One past the last sample index with `t < end_s`.
    pub end: usize,
}

impl Cycle {
    /// Duration, s.
    pub fn period_s(&self) -> f64 {
        self.end_s - self.start_s
    }
}

/// Smallest stroke amplitude (rad) that is treated as motion: 1 mrad.
pub const MIN_AMPLITUDE_RAD: f64 = 1e-3;

/// Complete cycles of an oscillating stroke `x` sampled at `t` (same length, finite).
/// Errors if the stroke does not move (amplitude below [`MIN_AMPLITUDE_RAD`]).
pub fn oscillating(t: &[f64], x: &[f64]) -> Result<Vec<Cycle>> {
    let (lo, hi) = x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    let amp = (hi - lo) / 2.0;
    if !(amp.is_finite() && amp >= MIN_AMPLITUDE_RAD) {
        return Err(Error::Signal(format!(
            "the measured stroke does not move (amplitude {amp:.2e} rad < {MIN_AMPLITUDE_RAD} rad): no cycles"
        )));
    }
    let c = (hi + lo) / 2.0;
    let h = 0.5 * amp;
    let mut armed = false;
    let mut starts = Vec::new();
    for i in 0..x.len() {
        let y = x[i] - c;
        if y < -h {
            armed = true;
        }
        if armed && i > 0 && x[i - 1] - c < 0.0 && y >= 0.0 {
            let y0 = x[i - 1] - c;
            let frac = -y0 / (y - y0);
            starts.push((t[i - 1] + (t[i] - t[i - 1]) * frac, i));
            armed = false;
        }
    }
    Ok(cycles_from_starts(t, &starts))
}

/// Complete cycles of a revolving stroke: one per further 2π of angle.
pub fn revolving(t: &[f64], x: &[f64]) -> Result<Vec<Cycle>> {
    let Some(&x0) = x.first() else {
        return Err(Error::Signal("no samples to segment".into()));
    };
    let sign = if x.last().copied().unwrap_or(x0) >= x0 {
        1.0
    } else {
        -1.0
    };
    let mut starts = vec![(t[0], 0)];
    let mut k = 1.0;
    for i in 1..x.len() {
        let level = x0 + sign * k * TAU;
        let (a, b) = (sign * (x[i - 1] - level), sign * (x[i] - level));
        if a < 0.0 && b >= 0.0 {
            let frac = -a / (b - a);
            starts.push((t[i - 1] + (t[i] - t[i - 1]) * frac, i));
            k += 1.0;
        }
    }
    Ok(cycles_from_starts(t, &starts))
}

fn cycles_from_starts(t: &[f64], starts: &[(f64, usize)]) -> Vec<Cycle> {
    starts
        .windows(2)
        .map(|w| {
            let (start_s, first) = w[0];
            let (end_s, end) = w[1];
            // `first` is the sample just after the crossing, so t[first] >= start_s.
            debug_assert!(first == 0 || t[first] >= start_s);
            Cycle {
                start_s,
                end_s,
                first,
                end,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sinusoid_has_one_cycle_per_period() {
        let fs = 1000.0;
        let t: Vec<f64> = (0..1000).map(|i| i as f64 / fs).collect();
        let x: Vec<f64> = t.iter().map(|t| 0.5 * (TAU * 5.0 * t + 0.3).sin()).collect();
        let c = oscillating(&t, &x).unwrap();
        assert_eq!(c.len(), 4, "5 periods in 1 s give 5 crossings, 4 complete cycles");
        for cy in &c {
            assert!((cy.period_s() - 0.2).abs() < 1e-5);
        }
        let flat = vec![0.1; 1000];
        assert!(oscillating(&t, &flat).is_err());
        let rev: Vec<f64> = t.iter().map(|t| 2.0 * TAU * t + 0.1).collect();
        let c = revolving(&t, &rev).unwrap();
        assert_eq!(c.len(), 1);
        assert!((c[0].period_s() - 0.5).abs() < 1e-9);
    }
}
