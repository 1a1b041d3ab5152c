//! The per-sample safety guard every rig runs inside [`super::Rig::measure`].
//!
//! Each force/torque sample (or its absence) goes through [`Guard`], which decides, in
//! this order:
//!
//! 1. **garbage** — a sample with a non-finite value, or a packet the driver could not
//!    parse, is rejected and counted ([`Guard::garbage`]); the run is aborted with
//!    [`Error::SensorGarbage`] after `max_consecutive_garbage` bad samples in a row or
//!    `max_garbage` in the run;
//! 2. **saturation** — the sensor says it saturated (Net F/T status word, the emulated
//!    sensor's flag) or a channel reached its calibrated range → [`Error::SensorSaturated`];
//! 3. **force limit** — |Fx|, |Fy| or |Fz| beyond `max_force_n` → [`Error::ForceLimit`];
//! 4. **timeout** — no valid sample for `timeout_s` of rig time → [`Error::SensorLost`]
//!    ([`Guard::check_timeout`]).
//!
//! The guard only decides; the rig stops the actuator before returning the error.

use serde::{Deserialize, Serialize};

use super::FT_CHANNELS;
use crate::error::{Error, Result};

/// Calibrated ranges of an ATI Nano17 SI-12-0.12: Fx, Fy ±12 N, Fz ±17 N, Tx..Tz ±0.12 N·m.
pub const NANO17_RANGE: [f64; 6] = [12.0, 12.0, 17.0, 0.12, 0.12, 0.12];

/// Guard settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuardConfig {
    /// A sensor silent (no valid sample) this long is lost, s, in [0.001, 10]. Default 0.1.
    pub timeout_s: f64,
    /// Calibrated range per channel (N, N·m); a reading with |value| ≥ range is
    /// saturation. Default [`NANO17_RANGE`].
    pub range: [f64; 6],
    /// Bad samples in a row that abort the run. Default 20.
    pub max_consecutive_garbage: u64,
    /// Bad samples in one run that abort it. Default 200.
    pub max_garbage: u64,
}

impl Default for GuardConfig {
    fn default() -> Self {
        GuardConfig {
            timeout_s: 0.1,
            range: NANO17_RANGE,
            max_consecutive_garbage: 20,
            max_garbage: 200,
        }
    }
}

impl GuardConfig {
    /// Check the documented ranges.
    pub fn validate(&self) -> Result<()> {
        if !(self.timeout_s.is_finite() && (0.001..=10.0).contains(&self.timeout_s)) {
            return Err(Error::config(
                "guard.timeout_s",
                format!("{} s is outside [0.001, 10]", self.timeout_s),
            ));
        }
        if self.range.iter().any(|r| !(r.is_finite() && *r > 0.0)) {
            return Err(Error::config(
                "guard.range",
                "every channel range must be finite and > 0",
            ));
        }
        if self.max_consecutive_garbage == 0 || self.max_garbage == 0 {
            return Err(Error::config(
                "guard.max_garbage",
                "garbage limits must be >= 1",
            ));
        }
        Ok(())
    }
}

/// The guard's state for one run.
#[derive(Debug, Clone)]
pub struct Guard {
    cfg: GuardConfig,
    max_force_n: f64,
    last_valid_s: f64,
    garbage: u64,
    consecutive: u64,
}

impl Guard {
    /// A guard for a run starting at rig time `t0_s`.
    pub fn new(cfg: GuardConfig, max_force_n: f64, t0_s: f64) -> Self {
        Guard {
            cfg,
            max_force_n,
            last_valid_s: t0_s,
            garbage: 0,
            consecutive: 0,
        }
    }

    /// Bad samples counted so far in this run.
    pub fn garbage_count(&self) -> u64 {
        self.garbage
    }

    /// Record one unusable sample or packet (`detail` says why). Errors once the
    /// garbage limits are reached.
    pub fn garbage(&mut self, detail: impl Into<String>) -> Result<()> {
        self.garbage += 1;
        self.consecutive += 1;
        if self.consecutive >= self.cfg.max_consecutive_garbage
            || self.garbage >= self.cfg.max_garbage
        {
            return Err(Error::SensorGarbage {
                detail: detail.into(),
                count: self.garbage,
            });
        }
        Ok(())
    }

    /// Check one sample taken at rig time `t_s`. `Ok(true)`: valid, record it;
    /// `Ok(false)`: garbage, counted, drop it; `Err`: abort the run.
    pub fn sample(&mut self, t_s: f64, ft: &[f64; 6], saturated: bool) -> Result<bool> {
        if let Some(i) = ft.iter().position(|v| !v.is_finite()) {
            self.garbage(format!(
                "non-finite {} = {} at t = {t_s:.4} s",
                FT_CHANNELS[i], ft[i]
            ))?;
            return Ok(false);
        }
        if saturated {
            // Name the channel closest to its range: most likely the saturated one.
            let i = (0..6)
                .max_by(|&a, &b| {
                    (ft[a].abs() / self.cfg.range[a]).total_cmp(&(ft[b].abs() / self.cfg.range[b]))
                })
                .unwrap_or(2);
            return Err(Error::SensorSaturated {
                channel: format!("status (largest {})", FT_CHANNELS[i]),
                value: ft[i],
                range: self.cfg.range[i],
                at_s: t_s,
            });
        }
        for (i, v) in ft.iter().enumerate() {
            if v.abs() >= self.cfg.range[i] {
                return Err(Error::SensorSaturated {
                    channel: FT_CHANNELS[i].into(),
                    value: *v,
                    range: self.cfg.range[i],
                    at_s: t_s,
                });
            }
        }
        for (i, v) in ft.iter().take(3).enumerate() {
            if v.abs() > self.max_force_n {
                return Err(Error::ForceLimit {
                    channel: FT_CHANNELS[i].into(),
                    force_n: *v,
                    max_n: self.max_force_n,
                    at_s: t_s,
                });
            }
        }
        self.consecutive = 0;
        self.last_valid_s = t_s;
        Ok(true)
    }

    /// At rig time `now_s`: error if the last valid sample is older than the timeout.
    pub fn check_timeout(&self, now_s: f64) -> Result<()> {
        let silent_s = now_s - self.last_valid_s;
        if silent_s > self.cfg.timeout_s {
            return Err(Error::SensorLost {
                silent_s,
                timeout_s: self.cfg.timeout_s,
                at_s: now_s,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decides_in_documented_order() {
        let mut g = Guard::new(GuardConfig::default(), 5.0, 0.0);
        assert!(g.sample(0.001, &[0.0, 0.0, 1.0, 0.0, 0.0, 0.0], false).unwrap());
        assert!(!g.sample(0.002, &[f64::NAN; 6], false).unwrap());
        assert_eq!(g.garbage_count(), 1);
        let e = g
            .sample(0.003, &[0.0, 0.0, 6.0, 0.0, 0.0, 0.0], false)
            .unwrap_err();
        assert!(matches!(e, Error::ForceLimit { .. }), "{e}");
        let e = g
            .sample(0.003, &[0.0, 0.0, 17.0, 0.0, 0.0, 0.0], false)
            .unwrap_err();
        assert!(matches!(e, Error::SensorSaturated { .. }), "{e}");
        let e = g.sample(0.003, &[0.0; 6], true).unwrap_err();
        assert!(e.to_string().contains("status"), "{e}");
        assert!(g.check_timeout(0.05).is_ok());
        let e = g.check_timeout(0.2).unwrap_err();
        assert!(matches!(e, Error::SensorLost { .. }), "{e}");
    }

    #[test]
    fn garbage_aborts_after_a_run_of_bad_samples() {
        let cfg = GuardConfig {
            max_consecutive_garbage: 3,
            ..GuardConfig::default()
        };
        let mut g = Guard::new(cfg, 5.0, 0.0);
        assert!(g.garbage("x").is_ok());
        assert!(g.garbage("x").is_ok());
        assert!(g.sample(0.0, &[0.0; 6], false).unwrap(), "resets the run");
        assert!(g.garbage("x").is_ok());
        assert!(g.garbage("x").is_ok());
        let e = g.garbage("bad crc").unwrap_err();
        assert!(e.to_string().contains("bad crc") && e.to_string().contains("4 bad"));
    }
}
