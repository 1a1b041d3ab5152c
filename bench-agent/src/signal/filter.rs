//! Zero-phase Butterworth low-pass: the digital filter design and forward-backward
//! filtering (`filtfilt`).
//!
//! * **Design** — the analog Butterworth prototype of order N (poles on the left unit
//!   half-circle), cutoff pre-warped `Ωc = 2 fs tan(π fc / fs)`, mapped by the bilinear
//!   transform `z = (2fs + s)/(2fs − s)`, all zeros at `z = −1`. It is kept as a cascade
//!   of second-order sections (one first-order section for odd N), each normalised to unit
//!   gain at DC: far better conditioned than one high-order polynomial when fc ≪ fs
//!   (60 Hz at 10 kHz).
//! * **Forward-backward** — the signal is filtered forward, reversed, filtered again and
//!   reversed: the phase cancels exactly (zero lag) and the magnitude is squared, so the
//!   response at fc is |H|² = ½ (−6 dB), not −3 dB. Each section starts from its
//!   steady state for the first sample (like `scipy.signal.sosfilt_zi`), and the signal
//!   is extended at both ends by an odd reflection of `padlen = min(n − 1, ⌈3 fs / fc⌉)`
//!   samples (three time constants of the slowest pole, roughly), so the ends neither jump
//!   nor droop.

use std::f64::consts::PI;

use crate::error::{Error, Result};

/// One second-order section `(b0 + b1 z⁻¹ + b2 z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Section {
    /// Numerator b0, b1, b2.
    pub b: [f64; 3],
    /// Denominator a1, a2 (a0 = 1).
    pub a: [f64; 2],
}

impl Section {
    /// Gain at DC (z = 1).
    pub fn dc_gain(&self) -> f64 {
        (self.b[0] + self.b[1] + self.b[2]) / (1.0 + self.a[0] + self.a[1])
    }

    /// Transposed direct form II states for a constant input `x0` held forever.
    fn steady_state(&self, x0: f64) -> [f64; 2] {
        let y = self.dc_gain() * x0;
        let z2 = self.b[2] * x0 - self.a[1] * y;
        let z1 = self.b[1] * x0 - self.a[0] * y + z2;
        [z1, z2]
    }
}

/// A digital Butterworth low-pass as second-order sections.
#[derive(Debug, Clone, PartialEq)]
pub struct Butterworth {
    /// The cascade.
    pub sections: Vec<Section>,
    /// Cutoff, Hz.
    pub cutoff_hz: f64,
    /// Sample rate, Hz.
    pub sample_rate_hz: f64,
}

#[derive(Clone, Copy)]
struct C(f64, f64);

impl C {
    fn add(self, o: C) -> C {
        C(self.0 + o.0, self.1 + o.1)
    }
    fn sub(self, o: C) -> C {
        C(self.0 - o.0, self.1 - o.1)
    }
    fn div(self, o: C) -> C {
        let d = o.0 * o.0 + o.1 * o.1;
        C(
            (self.0 * o.0 + self.1 * o.1) / d,
            (self.1 * o.0 - self.0 * o.1) / d,
        )
    }
}

impl Butterworth {
    /// Design an order-`order` low-pass with cutoff `cutoff_hz` at `sample_rate_hz`.
    /// `order` in [1, 12]; `cutoff_hz` in (0, 0.45 fs).
    pub fn lowpass(order: usize, cutoff_hz: f64, sample_rate_hz: f64) -> Result<Self> {
        if !(1..=12).contains(&order) {
            return Err(Error::config(
                "reduce.order",
                format!("{order} is outside [1, 12]"),
            ));
        }
        if !(sample_rate_hz.is_finite() && sample_rate_hz > 0.0) {
            return Err(Error::Signal(format!(
                "sample rate {sample_rate_hz} Hz must be finite and > 0"
            )));
        }
        if !(cutoff_hz.is_finite() && cutoff_hz > 0.0 && cutoff_hz < 0.45 * sample_rate_hz) {
            return Err(Error::config(
                "reduce.lowpass_cutoff_hz",
                format!(
                    "{cutoff_hz} Hz must be in (0, {:.1}) Hz (0.45 × the {sample_rate_hz} Hz sample rate)",
                    0.45 * sample_rate_hz
                ),
            ));
        }
        let fs2 = 2.0 * sample_rate_hz;
        let wc = fs2 * (PI * cutoff_hz / sample_rate_hz).tan();
        let bilinear = |s: C| C(fs2, 0.0).add(s).div(C(fs2, 0.0).sub(s));
        let mut sections = Vec::new();
        // Poles k = 0..N/2 in the upper half plane pair with their conjugates.
        for k in 0..order / 2 {
            let theta = PI * (2 * k + order + 1) as f64 / (2 * order) as f64;
            let s = C(wc * theta.cos(), wc * theta.sin());
            let z = bilinear(s);
            let a1 = -2.0 * z.0;
            let a2 = z.0 * z.0 + z.1 * z.1;
            let g = (1.0 + a1 + a2) / 4.0;
            sections.push(Section {
                b: [g, 2.0 * g, g],
                a: [a1, a2],
            });
        }
        if order % 2 == 1 {
            let z = bilinear(C(-wc, 0.0));
            let a1 = -z.0;
            let g = (1.0 + a1) / 2.0;
            sections.push(Section {
                b: [g, g, 0.0],
                a: [a1, 0.0],
            });
        }
        Ok(Butterworth {
            sections,
            cutoff_hz,
            sample_rate_hz,
        })
    }

    /// Filter `x` forward once (causal), each section starting from its steady state
    /// for `x[0]`.
    pub fn filter(&self, x: &[f64]) -> Vec<f64> {
        let mut y = x.to_vec();
        let Some(&first) = x.first() else {
            return y;
        };
        let mut level = first;
        for s in &self.sections {
            let [mut z1, mut z2] = s.steady_state(level);
            for v in y.iter_mut() {
                let xin = *v;
                let out = s.b[0] * xin + z1;
                z1 = s.b[1] * xin - s.a[0] * out + z2;
                z2 = s.b[2] * xin - s.a[1] * out;
                *v = out;
            }
            level *= s.dc_gain();
        }
        y
    }

    /// Zero-phase forward-backward filtering with odd-reflection padding (see the
    /// module docs). Needs at least 2 samples.
    pub fn filtfilt(&self, x: &[f64]) -> Result<Vec<f64>> {
        let n = x.len();
        if n < 2 {
            return Err(Error::Signal(format!(
                "cannot filter {n} sample(s); need at least 2"
            )));
        }
        let pad = ((3.0 * self.sample_rate_hz / self.cutoff_hz).ceil() as usize).min(n - 1);
        let mut ext = Vec::with_capacity(n + 2 * pad);
        for i in (1..=pad).rev() {
            ext.push(2.0 * x[0] - x[i]);
        }
        ext.extend_from_slice(x);
        for i in 1..=pad {
            ext.push(2.0 * x[n - 1] - x[n - 1 - i]);
        }
        let mut y = self.filter(&ext);
        y.reverse();
        let mut y = self.filter(&y);
        y.reverse();
        Ok(y[pad..pad + n].to_vec())
    }

    /// |H(f)|² of the forward-backward filter at `f_hz` (the magnitude of one pass,
    /// squared).
    pub fn zero_phase_gain(&self, f_hz: f64) -> f64 {
        let w = 2.0 * PI * f_hz / self.sample_rate_hz;
        let (c1, s1) = (w.cos(), -w.sin());
        let (c2, s2) = ((2.0 * w).cos(), -(2.0 * w).sin());
        let mut mag2 = 1.0;
        for s in &self.sections {
            let nr = s.b[0] + s.b[1] * c1 + s.b[2] * c2;
            let ni = s.b[1] * s1 + s.b[2] * s2;
            let dr = 1.0 + s.a[0] * c1 + s.a[1] * c2;
            let di = s.a[0] * s1 + s.a[1] * s2;
            mag2 *= (nr * nr + ni * ni) / (dr * dr + di * di);
        }
        mag2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_gain_is_butterworth() {
        for order in 1..=6 {
            let f = Butterworth::lowpass(order, 60.0, 10_000.0).unwrap();
            assert!((f.zero_phase_gain(0.0) - 1.0).abs() < 1e-12);
            assert!((f.zero_phase_gain(60.0) - 0.5).abs() < 1e-9, "order {order}");
            assert!(f.zero_phase_gain(600.0) < 1e-2f64.powi(order as i32) * 1.2);
        }
        assert!(Butterworth::lowpass(0, 60.0, 1e4).is_err());
        assert!(Butterworth::lowpass(4, 6000.0, 1e4).is_err());
    }
}
