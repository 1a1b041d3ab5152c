//! Raw recording → lift: tare, zero-phase low-pass, cycle segmentation from the measured
//! stroke, per-cycle mean lift, mean ± sd over the measured cycles, drive power.
//!
//! # The reduction ([`reduce`])
//!
//! 1. **Checks** — equal lengths, strictly increasing times, every value finite, a tare
//!    window, enough samples: otherwise [`Error::Signal`] naming what is wrong.
//! 2. **Tare** — the bias of each channel is its mean over the no-load window before the
//!    run (`tare_samples`). When the recording also has a no-load window after the run
//!    (`post_tare_samples`) and [`ReduceConfig::drift_correction`] is on, the bias is
//!    interpolated linearly in time between the two windows' means (their mid-times),
//!    which removes a slow linear drift of the sensor.
//! 3. **Lift channel** — lift is the `+z` force the wing exerts on the base (the wing
//!    crate's convention). The sensor frame maps to it by
//!    `lift = lift_sign × (ft[lift_channel] − bias)`: the default (`Fz`, `+1`) is a sensor
//!    mounted with its z axis up under the stroke axis, as on the emulated rig; a sensor
//!    mounted upside down is `lift_sign = −1`.
//! 4. **Low-pass** — the tared lift and the measured stroke are filtered with a
//!    zero-phase Butterworth ([`filter`]): order 4, cutoff 60 Hz by default, which keeps
//!    the lift's harmonics up to 12 f at the paper's 5 Hz (2f is the dominant one) and
//!    removes sensor noise and the rig's structural resonances. The filter has unit gain
//!    at DC, so it cannot bias the mean.
//! 5. **Segmentation** ([`segment`]) — cycles from the filtered *measured* stroke,
//!    searched after the settle part (`tare_samples + settle_samples`) and before the
//!    post-tare window; the first `rec.cycles` complete cycles are measured. Every cycle
//!    must last within ±`period_tolerance` of the stroke's period, or the position signal
//!    is not following the stroke and the reduction fails.
//! 6. **Lift** — each measured cycle's mean of the filtered lift; the result is the mean
//!    of those and their sample standard deviation (n − 1; 0 for one cycle), as the wing
//!    crate's simulator reports.
//! 7. **Drive power** — when the recording carries drive voltage and current, the mean of
//!    V·I over the measured cycles (electrical input power, W; it includes the coil's
//!    resistive loss, unlike the simulator's mechanical power).

pub mod filter;
pub mod segment;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::rig::{FT_CHANNELS, Recording};
use filter::Butterworth;
use segment::Cycle;
use wing::stroke::Stroke;

/// How a recording is reduced.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReduceConfig {
    /// Low-pass cutoff, Hz, in (0, 0.45 × sample rate). Default 60 (12 × the paper's 5 Hz).
    pub lowpass_cutoff_hz: f64,
    /// Butterworth order of one pass, in [1, 12]. Default 4 (forward-backward: 8).
    pub order: usize,
    /// Which force channel carries lift: 0 = Fx, 1 = Fy, 2 = Fz. Default 2.
    pub lift_channel: usize,
    /// +1 or −1: the sign that makes `lift_channel` the `+z` force on the base. Default +1.
    pub lift_sign: f64,
    /// Interpolate the bias between the pre- and post-run no-load windows (when the
    /// recording has both). Default true.
    pub drift_correction: bool,
    /// Allowed relative deviation of a segmented cycle's duration from the stroke's
    /// period, in (0, 1). Default 0.3.
    pub period_tolerance: f64,
}

impl Default for ReduceConfig {
    fn default() -> Self {
        ReduceConfig {
            lowpass_cutoff_hz: 60.0,
            order: 4,
            lift_channel: 2,
            lift_sign: 1.0,
            drift_correction: true,
            period_tolerance: 0.3,
        }
    }
}

impl ReduceConfig {
    /// Check the fields (the cutoff against the sample rate is checked by [`reduce`]).
    pub fn validate(&self) -> Result<()> {
        if self.lift_channel > 2 {
            return Err(Error::config(
                "reduce.lift_channel",
                format!(
                    "{} is not a force channel (0 = Fx, 1 = Fy, 2 = Fz)",
                    self.lift_channel
                ),
            ));
        }
        if self.lift_sign != 1.0 && self.lift_sign != -1.0 {
            return Err(Error::config(
                "reduce.lift_sign",
                format!("{} must be +1 or -1", self.lift_sign),
            ));
        }
        if !(self.period_tolerance > 0.0 && self.period_tolerance < 1.0) {
            return Err(Error::config(
                "reduce.period_tolerance",
                format!("{} is outside (0, 1)", self.period_tolerance),
            ));
        }
        if !(1..=12).contains(&self.order) {
            return Err(Error::config(
                "reduce.order",
                format!("{} is outside [1, 12]", self.order),
            ));
        }
        Ok(())
    }
}

/// The reduced result of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// Mean over the measured cycles of each cycle's mean lift, N.
    pub lift_mean_n: f64,
    /// Sample standard deviation of the per-cycle mean lift, N (0 for one cycle).
    pub lift_sd_n: f64,
    /// Each measured cycle's mean lift, N.
    pub per_cycle_lift_n: Vec<f64>,
    /// Mean electrical drive power V·I over the measured cycles, W, when measured.
    pub drive_power_mean_w: Option<f64>,
    /// Cycles measured (complete cycles found, at most the recording's `cycles`).
    pub cycles: u32,
    /// Bias subtracted from each channel (the pre-run no-load mean), N and N·m.
    pub bias_ft: [f64; 6],
    /// Bias drift per channel between the two no-load windows, per second (0 when not
    /// corrected).
    pub bias_drift_per_s: [f64; 6],
    /// Measured stroke amplitude over the measured cycles, (max − min)/2, rad.
    pub stroke_amplitude_rad: f64,
    /// Measured stroke frequency, 1 / mean cycle duration, Hz.
    pub frequency_hz: f64,
    /// Copied from the recording: true when an emulated rig produced it.
    pub emulated: bool,
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

fn check_finite(name: &str, x: &[f64]) -> Result<()> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(Error::Signal(format!(
            "{name}[{i}] = {} is not finite",
            x[i]
        ))),
        None => Ok(()),
    }
}

/// Check that every channel of the recording has one value per sample and the sample
/// rate is usable (the shape only; [`check_recording`] also checks the values).
pub fn check_lengths(rec: &Recording) -> Result<()> {
    let n = rec.t_s.len();
    if !(rec.sample_rate_hz.is_finite() && rec.sample_rate_hz > 0.0) {
        return Err(Error::Signal(format!(
            "sample rate {} Hz must be finite and > 0",
            rec.sample_rate_hz
        )));
    }
    if rec.stroke_rad.len() != n || rec.ft.len() != n {
        return Err(Error::Signal(format!(
            "channel lengths differ: {n} times, {} stroke, {} force/torque samples",
            rec.stroke_rad.len(),
            rec.ft.len()
        )));
    }
    for (name, ch) in [
        ("drive_current_a", &rec.drive_current_a),
        ("drive_voltage_v", &rec.drive_voltage_v),
    ] {
        if let Some(v) = ch
            && v.len() != n
        {
            return Err(Error::Signal(format!(
                "{name} has {} samples, the recording {n}",
                v.len()
            )));
        }
    }
    Ok(())
}

/// Check the recording's shape and values (step 1 of [`reduce`]).
pub fn check_recording(rec: &Recording) -> Result<()> {
    check_lengths(rec)?;
    let n = rec.t_s.len();
    for (name, ch) in [
        ("drive_current_a", &rec.drive_current_a),
        ("drive_voltage_v", &rec.drive_voltage_v),
    ] {
        if let Some(v) = ch {
            check_finite(name, v)?;
        }
    }
    if rec.tare_samples == 0 {
        return Err(Error::Signal(
            "no tare window: the bias cannot be known (tare_samples = 0)".into(),
        ));
    }
    let used = rec.tare_samples + rec.settle_samples + rec.post_tare_samples;
    if used + 16 > n {
        return Err(Error::Signal(format!(
            "recording too short: {n} samples, of which {} tare, {} settle and {} post-tare leave fewer than 16 to measure",
            rec.tare_samples, rec.settle_samples, rec.post_tare_samples
        )));
    }
    check_finite("t_s", &rec.t_s)?;
    check_finite("stroke_rad", &rec.stroke_rad)?;
    for (i, s) in rec.ft.iter().enumerate() {
        if let Some(c) = s.iter().position(|v| !v.is_finite()) {
            return Err(Error::Signal(format!(
                "ft[{i}].{} = {} is not finite",
                FT_CHANNELS[c], s[c]
            )));
        }
    }
    if let Some(i) = rec.t_s.windows(2).position(|w| w[1] <= w[0]) {
        return Err(Error::Signal(format!(
            "time does not increase at sample {}: {} then {}",
            i + 1,
            rec.t_s[i],
            rec.t_s[i + 1]
        )));
    }
    Ok(())
}

/// Reduce a raw recording of `stroke` to the measured lift (see the module docs).
pub fn reduce(rec: &Recording, stroke: &Stroke, cfg: &ReduceConfig) -> Result<Measurement> {
    cfg.validate()?;
    stroke.validate()?;
    check_recording(rec)?;
    let lp = Butterworth::lowpass(cfg.order, cfg.lowpass_cutoff_hz, rec.sample_rate_hz)?;
    let tare = tare(rec, cfg.drift_correction);
    let lift = lp.filtfilt(&tared_lift(rec, &tare, cfg))?;
    let stroke_f = lp.filtfilt(&rec.stroke_rad)?;
    let cycles = measured_cycles(rec, stroke, &stroke_f, cfg)?;
    let per_cycle: Vec<f64> = cycles.iter().map(|c| mean(&lift[c.first..c.end])).collect();
    let (m, sd) = mean_and_sd(&per_cycle);
    let (first, end) = (cycles[0].first, cycles[cycles.len() - 1].end);
    let (lo, hi) = stroke_f[first..end]
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    let mean_period = cycles.iter().map(Cycle::period_s).sum::<f64>() / cycles.len() as f64;
    let drive_power_mean_w = drive_power(rec, first..end);
    Ok(Measurement {
        lift_mean_n: m,
        lift_sd_n: sd,
        per_cycle_lift_n: per_cycle,
        drive_power_mean_w,
        cycles: cycles.len() as u32,
        bias_ft: tare.bias,
        bias_drift_per_s: tare.drift_per_s,
        stroke_amplitude_rad: (hi - lo) / 2.0,
        frequency_hz: 1.0 / mean_period,
        emulated: rec.emulated,
    })
}

/// The bias of each channel (step 2 of [`reduce`]): its mean over the pre-run no-load
/// window, and with `drift_correction` a linear drift to the post-run window's mean.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Tare {
    /// Mean of the pre-run window, per channel.
    bias: [f64; 6],
    /// Linear drift per second from the pre-run to the post-run window, per channel.
    drift_per_s: [f64; 6],
    /// Mid-time of the pre-run window, s: where the drift is zero.
    t_pre_s: f64,
}

fn tare(rec: &Recording, drift_correction: bool) -> Tare {
    let n = rec.len();
    let window_mean = |range: std::ops::Range<usize>| {
        let mut m = [0.0; 6];
        for s in &rec.ft[range.clone()] {
            for c in 0..6 {
                m[c] += s[c];
            }
        }
        let k = range.len() as f64;
        m.map(|v| v / k)
    };
    let bias = window_mean(0..rec.tare_samples);
    let t_pre_s = mean(&rec.t_s[..rec.tare_samples]);
    let mut drift_per_s = [0.0; 6];
    if drift_correction && rec.post_tare_samples > 0 {
        let post = window_mean(n - rec.post_tare_samples..n);
        let t_post = mean(&rec.t_s[n - rec.post_tare_samples..]);
        if t_post > t_pre_s {
            for c in 0..6 {
                drift_per_s[c] = (post[c] - bias[c]) / (t_post - t_pre_s);
            }
        }
    }
    Tare {
        bias,
        drift_per_s,
        t_pre_s,
    }
}

/// The tared lift channel, unfiltered (step 3 of [`reduce`]).
fn tared_lift(rec: &Recording, tare: &Tare, cfg: &ReduceConfig) -> Vec<f64> {
    let ch = cfg.lift_channel;
    rec.ft
        .iter()
        .zip(&rec.t_s)
        .map(|(s, &t)| {
            cfg.lift_sign * (s[ch] - tare.bias[ch] - tare.drift_per_s[ch] * (t - tare.t_pre_s))
        })
        .collect()
}

/// The measured cycles (step 5 of [`reduce`]): segmented from the filtered stroke
/// after the settle part and before the post-tare window, the first `rec.cycles` of
/// them, each within `period_tolerance` of the stroke's period. Never empty.
fn measured_cycles(
    rec: &Recording,
    stroke: &Stroke,
    stroke_f: &[f64],
    cfg: &ReduceConfig,
) -> Result<Vec<Cycle>> {
    let n = rec.len();
    let a = rec.tare_samples + rec.settle_samples;
    let b = n - rec.post_tare_samples;
    let (ts, xs) = (&rec.t_s[a..b], &stroke_f[a..b]);
    let found = match stroke {
        Stroke::Revolve { .. } => segment::revolving(ts, xs)?,
        _ => segment::oscillating(ts, xs)?,
    };
    let want = if rec.cycles == 0 {
        found.len()
    } else {
        (rec.cycles as usize).min(found.len())
    };
    let cycles: Vec<Cycle> = found
        .into_iter()
        .take(want)
        .map(|c| Cycle {
            first: c.first + a,
            end: c.end + a,
            ..c
        })
        .collect();
    if cycles.is_empty() {
        return Err(Error::Signal(
            "no complete stroke cycle in the measured part of the recording".into(),
        ));
    }
    let period = stroke.period_s();
    for (k, c) in cycles.iter().enumerate() {
        let rel = (c.period_s() - period).abs() / period;
        if rel > cfg.period_tolerance {
            return Err(Error::Signal(format!(
                "measured cycle {k} lasted {:.4} s but the stroke's period is {period:.4} s (off by {:.0} % > {:.0} %): the position signal does not follow the stroke",
                c.period_s(),
                100.0 * rel,
                100.0 * cfg.period_tolerance
            )));
        }
        if c.end <= c.first {
            return Err(Error::Signal(format!(
                "measured cycle {k} holds no samples: the sample rate is too low for the stroke"
            )));
        }
    }
    Ok(cycles)
}

/// Mean and sample standard deviation (n − 1; 0 for one value) of the per-cycle lift
/// (step 6 of [`reduce`]).
fn mean_and_sd(per_cycle: &[f64]) -> (f64, f64) {
    let m = mean(per_cycle);
    let sd = if per_cycle.len() > 1 {
        (per_cycle.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (per_cycle.len() - 1) as f64)
            .sqrt()
    } else {
        0.0
    };
    (m, sd)
}

/// Mean V·I over `samples` when the recording has drive voltage and current (step 7
/// of [`reduce`]).
fn drive_power(rec: &Recording, samples: std::ops::Range<usize>) -> Option<f64> {
    match (&rec.drive_voltage_v, &rec.drive_current_a) {
        (Some(v), Some(i)) => {
            let p: Vec<f64> = v[samples.clone()]
                .iter()
                .zip(&i[samples])
                .map(|(v, i)| v * i)
                .collect();
            Some(mean(&p))
        }
        _ => None,
    }
}
