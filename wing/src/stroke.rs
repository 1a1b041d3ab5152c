//! Stroke waveforms: the prescribed root angle φ(t) about the vertical (z) axis.
//!
//! Every waveform gives the angle, rate and acceleration as analytic functions of time,
//! so an engine can prescribe the root exactly (position control is exact in the chain
//! engine and its drive torque comes from inverse dynamics).
//!
//! * [`Stroke::Sinusoid`] — φ = A sin(2πft + φ₀), the paper's stroke (default 5 Hz, ±40°).
//! * [`Stroke::Triangle`] — a triangle wave of amplitude A whose corners are rounded so
//!   the velocity is continuous: the rate is a trapezoid wave, ±V on the plateaus and a
//!   constant-acceleration reversal lasting `smoothing` × half a period, centred on each
//!   extreme. The angle is linear on the plateaus and parabolic in the reversals; with
//!   reversal time τ = s·T/2, V = 4A/(T − τ) makes the extremes exactly ±A. `smoothing = 1`
//!   gives a triangular rate (piecewise-parabolic angle); the acceleration jumps between
//!   0 and ±2V/τ (a triangle with continuous acceleration would need a higher-order blend,
//!   which the rig cannot follow anyway).
//! * [`Stroke::Revolve`] — constant rate, for validation against the steady revolving-wing
//!   result; its "period" is one revolution.
//!
//! In JSON the waveform is tagged by `kind`: `{"kind":"sinusoid","frequency_hz":5}`;
//! missing fields take the defaults documented on each field.

use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

use crate::error::{Error, Result};

/// Default stroke frequency, Hz (the paper's rig: 5 Hz).
pub const DEFAULT_FREQUENCY_HZ: f64 = 5.0;
/// Default stroke amplitude, rad (±40° = 0.6981 rad).
pub const DEFAULT_AMPLITUDE_RAD: f64 = 40.0 * PI / 180.0;
/// Default triangle smoothing: the reversal takes 20 % of each half period.
pub const DEFAULT_SMOOTHING: f64 = 0.2;

fn default_frequency_hz() -> f64 {
    DEFAULT_FREQUENCY_HZ
}
fn default_amplitude_rad() -> f64 {
    DEFAULT_AMPLITUDE_RAD
}
fn default_smoothing() -> f64 {
    DEFAULT_SMOOTHING
}

/// A prescribed stroke φ(t) of the wing root about z.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Stroke {
    /// φ = A sin(2πft + φ₀).
    Sinusoid {
        /// Frequency f in Hz, in (0, 1000]. Default 5.
        #[serde(default = "default_frequency_hz")]
        frequency_hz: f64,
        /// Amplitude A in rad, |A| in (0, π]; a negative amplitude mirrors the stroke.
        /// Default 0.6981 (40°).
        #[serde(default = "default_amplitude_rad")]
        amplitude_rad: f64,
        /// Phase φ₀ in rad, finite. Default 0.
        #[serde(default)]
        phase_rad: f64,
    },
    /// A triangle wave with rounded reversals (continuous velocity).
    Triangle {
        /// Frequency f in Hz, in (0, 1000]. Default 5.
        #[serde(default = "default_frequency_hz")]
        frequency_hz: f64,
        /// Amplitude A in rad, |A| in (0, π]. Default 0.6981 (40°).
        #[serde(default = "default_amplitude_rad")]
        amplitude_rad: f64,
        /// Phase in rad (2π = one period), finite. Default 0: φ(0) = 0, rising.
        #[serde(default)]
        phase_rad: f64,
        /// Fraction of each half period spent reversing, in (0, 1]. Default 0.2.
        #[serde(default = "default_smoothing")]
        smoothing: f64,
    },
    /// Constant rate φ = Ωt.
    Revolve {
        /// Rate Ω in rad/s, non-zero, |Ω| ≤ 10⁴.
        rate_rad_per_s: f64,
    },
}

impl Default for Stroke {
    fn default() -> Self {
        Stroke::Sinusoid {
            frequency_hz: DEFAULT_FREQUENCY_HZ,
            amplitude_rad: DEFAULT_AMPLITUDE_RAD,
            phase_rad: 0.0,
        }
    }
}

/// Angle (rad), rate (rad/s) and acceleration (rad/s²) at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrokeState {
    /// φ in rad.
    pub angle_rad: f64,
    /// φ̇ in rad/s.
    pub rate_rad_per_s: f64,
    /// φ̈ in rad/s².
    pub accel_rad_per_s2: f64,
}

impl Stroke {
    /// Check every field against its documented range.
    pub fn validate(&self) -> Result<()> {
        let freq = |f: f64| {
            if f.is_finite() && f > 0.0 && f <= 1000.0 {
                Ok(())
            } else {
                Err(Error::invalid(
                    "stroke.frequency_hz",
                    format!("{f} is outside (0, 1000]"),
                ))
            }
        };
        let amp = |a: f64| {
            if a.is_finite() && a != 0.0 && a.abs() <= PI {
                Ok(())
            } else {
                Err(Error::invalid(
                    "stroke.amplitude_rad",
                    format!("{a} must be non-zero with |A| <= pi"),
                ))
            }
        };
        let phase = |p: f64| {
            if p.is_finite() {
                Ok(())
            } else {
                Err(Error::invalid("stroke.phase_rad", "must be finite"))
            }
        };
        match *self {
            Stroke::Sinusoid {
                frequency_hz,
                amplitude_rad,
                phase_rad,
            } => {
                freq(frequency_hz)?;
                amp(amplitude_rad)?;
                phase(phase_rad)
            }
            Stroke::Triangle {
                frequency_hz,
                amplitude_rad,
                phase_rad,
                smoothing,
            } => {
                freq(frequency_hz)?;
                amp(amplitude_rad)?;
                phase(phase_rad)?;
                if smoothing.is_finite() && smoothing > 0.0 && smoothing <= 1.0 {
                    Ok(())
                } else {
                    Err(Error::invalid(
                        "stroke.smoothing",
                        format!("{smoothing} is outside (0, 1]"),
                    ))
                }
            }
            Stroke::Revolve { rate_rad_per_s } => {
                if rate_rad_per_s.is_finite()
                    && rate_rad_per_s != 0.0
                    && rate_rad_per_s.abs() <= 1e4
                {
                    Ok(())
                } else {
                    Err(Error::invalid(
                        "stroke.rate_rad_per_s",
                        format!("{rate_rad_per_s} must be non-zero with |rate| <= 1e4"),
                    ))
                }
            }
        }
    }

    /// Period in seconds: 1/f, or one revolution (2π/|Ω|) for [`Stroke::Revolve`].
    pub fn period_s(&self) -> f64 {
        match *self {
            Stroke::Sinusoid { frequency_hz, .. } | Stroke::Triangle { frequency_hz, .. } => {
                1.0 / frequency_hz
            }
            Stroke::Revolve { rate_rad_per_s } => TAU / rate_rad_per_s.abs(),
        }
    }

    /// The same stroke mirrored (φ → −φ): amplitude (or rate) sign flipped.
    pub fn mirrored(&self) -> Stroke {
        let mut s = *self;
        match &mut s {
            Stroke::Sinusoid { amplitude_rad, .. } | Stroke::Triangle { amplitude_rad, .. } => {
                *amplitude_rad = -*amplitude_rad
            }
            Stroke::Revolve { rate_rad_per_s } => *rate_rad_per_s = -*rate_rad_per_s,
        }
        s
    }

    /// Angle, rate and acceleration at time `t_s`.
    pub fn state(&self, t_s: f64) -> StrokeState {
        match *self {
            Stroke::Sinusoid {
                frequency_hz,
                amplitude_rad,
                phase_rad,
            } => {
                let w = TAU * frequency_hz;
                let (s, c) = (w * t_s + phase_rad).sin_cos();
                StrokeState {
                    angle_rad: amplitude_rad * s,
                    rate_rad_per_s: amplitude_rad * w * c,
                    accel_rad_per_s2: -amplitude_rad * w * w * s,
                }
            }
            Stroke::Triangle {
                frequency_hz,
                amplitude_rad,
                phase_rad,
                smoothing,
            } => triangle(frequency_hz, amplitude_rad, phase_rad, smoothing, t_s),
            Stroke::Revolve { rate_rad_per_s } => StrokeState {
                angle_rad: rate_rad_per_s * t_s,
                rate_rad_per_s,
                accel_rad_per_s2: 0.0,
            },
        }
    }

    /// Stroke angle at `t_s` (rad).
    pub fn angle_rad(&self, t_s: f64) -> f64 {
        self.state(t_s).angle_rad
    }
    /// Stroke rate at `t_s` (rad/s).
    pub fn rate_rad_per_s(&self, t_s: f64) -> f64 {
        self.state(t_s).rate_rad_per_s
    }
    /// Stroke acceleration at `t_s` (rad/s²).
    pub fn accel_rad_per_s2(&self, t_s: f64) -> f64 {
        self.state(t_s).accel_rad_per_s2
    }
}

/// The smoothed triangle; see the module docs. Time origin: the lowest point (−A) sits
/// at a quarter period before t = 0, so φ(0) = 0 rising, as for the sinusoid.
fn triangle(f: f64, a: f64, phase: f64, s: f64, t: f64) -> StrokeState {
    let period = 1.0 / f;
    let tau = s * period / 2.0;
    let v = 4.0 * a / (period - tau);
    let acc = 2.0 * v / tau;
    let u = (t * f + 0.25 + phase / TAU).rem_euclid(1.0) * period;
    let half = period / 2.0;
    let (angle, rate, accel);
    if u < tau / 2.0 {
        angle = -a + acc * u * u / 2.0;
        rate = acc * u;
        accel = acc;
    } else if u < half - tau / 2.0 {
        angle = -a + v * tau / 4.0 + v * (u - tau / 2.0);
        rate = v;
        accel = 0.0;
    } else if u < half + tau / 2.0 {
        let d = u - half;
        angle = a - acc * d * d / 2.0;
        rate = -acc * d;
        accel = -acc;
    } else if u < period - tau / 2.0 {
        angle = a - v * tau / 4.0 - v * (u - half - tau / 2.0);
        rate = -v;
        accel = 0.0;
    } else {
        let d = u - period;
        angle = -a + acc * d * d / 2.0;
        rate = acc * d;
        accel = acc;
    }
    StrokeState {
        angle_rad: angle,
        rate_rad_per_s: rate,
        accel_rad_per_s2: accel,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn num_derivative(f: impl Fn(f64) -> f64, t: f64) -> f64 {
        let h = 1e-6;
        (f(t + h) - f(t - h)) / (2.0 * h)
    }

    #[test]
    fn defaults_are_documented_values() {
        let s: Stroke = serde_json::from_str(r#"{"kind":"sinusoid"}"#).expect("parse");
        assert_eq!(s, Stroke::default());
        match s {
            Stroke::Sinusoid {
                frequency_hz,
                amplitude_rad,
                phase_rad,
            } => {
                assert_eq!(frequency_hz, 5.0);
                assert!((amplitude_rad - 0.6981).abs() < 1e-4);
                assert_eq!(phase_rad, 0.0);
            }
            _ => unreachable!("default is a sinusoid"),
        }
        let t: Stroke = serde_json::from_str(r#"{"kind":"triangle"}"#).expect("parse");
        assert!(matches!(t, Stroke::Triangle { smoothing, .. } if smoothing == 0.2));
        assert!(serde_json::from_str::<Stroke>(r#"{"kind":"square"}"#).is_err());
    }

    #[test]
    fn rate_and_acceleration_are_derivatives() {
        let strokes = [
            Stroke::default(),
            Stroke::Triangle {
                frequency_hz: 5.0,
                amplitude_rad: 0.7,
                phase_rad: 0.3,
                smoothing: 0.3,
            },
            Stroke::Revolve {
                rate_rad_per_s: 3.0,
            },
        ];
        for s in strokes {
            for i in 0..200 {
                let t = 0.00137 * i as f64;
                let d = num_derivative(|t| s.angle_rad(t), t);
                assert!(
                    (d - s.rate_rad_per_s(t)).abs() < 1e-4 * (1.0 + d.abs()),
                    "{s:?} {t}"
                );
            }
        }
        let s = Stroke::default();
        for i in 0..50 {
            let t = 0.0031 * i as f64;
            let d = num_derivative(|t| s.rate_rad_per_s(t), t);
            assert!((d - s.accel_rad_per_s2(t)).abs() < 1e-3 * (1.0 + d.abs()));
        }
    }

    #[test]
    fn triangle_reaches_amplitude_with_continuous_velocity() {
        let s = Stroke::Triangle {
            frequency_hz: 5.0,
            amplitude_rad: 0.6,
            phase_rad: 0.0,
            smoothing: 0.25,
        };
        assert!(s.angle_rad(0.0).abs() < 1e-12);
        assert!((s.angle_rad(0.05) - 0.6).abs() < 1e-12, "peak at T/4");
        assert!((s.angle_rad(0.15) + 0.6).abs() < 1e-12, "trough at 3T/4");
        let mut last = s.rate_rad_per_s(0.0);
        let n = 20_000;
        for i in 1..=n {
            let r = s.rate_rad_per_s(0.2 * i as f64 / n as f64);
            assert!((r - last).abs() < 0.05, "velocity jump at step {i}");
            last = r;
        }
        assert!(s.validate().is_ok());
        let bad = Stroke::Triangle {
            frequency_hz: 5.0,
            amplitude_rad: 0.6,
            phase_rad: 0.0,
            smoothing: 0.0,
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn mirrored_negates_angle_and_validation_rejects_nonsense() {
        let s = Stroke::default();
        let m = s.mirrored();
        assert!((s.angle_rad(0.013) + m.angle_rad(0.013)).abs() < 1e-15);
        assert!((s.period_s() - 0.2).abs() < 1e-15);
        for bad in [
            Stroke::Sinusoid {
                frequency_hz: f64::NAN,
                amplitude_rad: 0.5,
                phase_rad: 0.0,
            },
            Stroke::Sinusoid {
                frequency_hz: 5.0,
                amplitude_rad: 0.0,
                phase_rad: 0.0,
            },
            Stroke::Revolve {
                rate_rad_per_s: 0.0,
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }
}
