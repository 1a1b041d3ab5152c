//! The per-step recorder both engines feed: it turns a time history into a
//! [`SimResult`] the same way for every engine, so the engines differ only in dynamics.
//!
//! Each step the engine reports one [`Sample`]; warm-up steps only update the
//! "non-finite" check, measured steps accumulate per-cycle lift sums, power and peaks.
//! No allocation per step unless a series is recorded (then capacity is reserved once).

use super::{Diagnostics, EngineKind, SIM_VERSION, Series, SimOptions, SimResult};
use crate::error::{Error, Result};

/// What an engine knows at the end of one step.
#[derive(Debug, Clone, Copy, Default)]
pub struct Sample {
    /// Time at the start of the step, s.
    pub t_s: f64,
    /// Stroke angle, rad.
    pub stroke_rad: f64,
    /// Stroke rate, rad/s.
    pub stroke_rate_rad_per_s: f64,
    /// Tared vertical force on the base, N.
    pub lift_n: f64,
    /// Drive torque about z, N·m.
    pub torque_nm: f64,
    /// Largest |blade pitch relative to the root|, rad.
    pub max_pitch_rad: f64,
    /// Pitch of the tip blade relative to the root, rad.
    pub tip_pitch_rad: f64,
    /// Largest |joint twist|, rad.
    pub max_joint_twist_rad: f64,
    /// Largest |bend|, rad.
    pub max_bend_rad: f64,
    /// |root angle − prescribed angle|, rad.
    pub stroke_error_rad: f64,
}

/// Accumulates [`Sample`]s into a [`SimResult`].
#[derive(Debug)]
pub struct Recorder {
    steps_per_cycle: usize,
    warmup_steps: usize,
    total_steps: usize,
    step: usize,
    cycle_sum: f64,
    cycle_lift: Vec<f64>,
    power_sum: f64,
    signed_power_sum: f64,
    peak_torque: f64,
    peak_pitch: f64,
    peak_joint_twist: f64,
    peak_bend: f64,
    peak_stroke_error: f64,
    dt_s: f64,
    dofs: usize,
    series: Option<Series>,
}

impl Recorder {
    /// The recorder of an evaluation under `opts` (its warm-up and measured cycles, and
    /// whether to keep the series) at `steps_per_cycle` steps of `dt_s`, with `dofs`
    /// elastic DOFs: what both engines start with.
    pub fn for_options(opts: &SimOptions, steps_per_cycle: usize, dt_s: f64, dofs: usize) -> Self {
        Recorder::new(
            steps_per_cycle,
            opts.warmup_cycles,
            opts.cycles,
            dt_s,
            dofs,
            opts.record_series,
        )
    }

    /// A recorder for `warmup` + `cycles` cycles of `steps_per_cycle` steps each.
    pub fn new(
        steps_per_cycle: usize,
        warmup: u32,
        cycles: u32,
        dt_s: f64,
        dofs: usize,
        record_series: bool,
    ) -> Self {
        let measured = steps_per_cycle * cycles as usize;
        let series = record_series.then(|| {
            let v = || Vec::with_capacity(measured);
            Series {
                t_s: v(),
                stroke_rad: v(),
                lift_n: v(),
                torque_nm: v(),
                power_w: v(),
                tip_pitch_rad: v(),
            }
        });
        Recorder {
            steps_per_cycle,
            warmup_steps: steps_per_cycle * warmup as usize,
            total_steps: steps_per_cycle * (warmup + cycles) as usize,
            step: 0,
            cycle_sum: 0.0,
            cycle_lift: Vec::with_capacity(cycles as usize),
            power_sum: 0.0,
            signed_power_sum: 0.0,
            peak_torque: 0.0,
            peak_pitch: 0.0,
            peak_joint_twist: 0.0,
            peak_bend: 0.0,
            peak_stroke_error: 0.0,
            dt_s,
            dofs,
            series,
        }
    }

    /// Number of steps the engine must integrate.
    pub fn total_steps(&self) -> usize {
        self.total_steps
    }

    /// Record one step. A non-finite quantity is [`Error::Unstable`].
    #[inline]
    pub fn push(&mut self, s: &Sample) -> Result<()> {
        let sum = s.lift_n + s.torque_nm + s.max_pitch_rad + s.max_bend_rad;
        if !sum.is_finite() {
            return Err(Error::Unstable(format!(
                "non-finite state at t = {:.4} s (step {})",
                s.t_s, self.step
            )));
        }
        if self.step >= self.warmup_steps {
            let p = s.torque_nm * s.stroke_rate_rad_per_s;
            self.cycle_sum += s.lift_n;
            self.power_sum += p.max(0.0);
            self.signed_power_sum += p;
            self.peak_torque = self.peak_torque.max(s.torque_nm.abs());
            self.peak_pitch = self.peak_pitch.max(s.max_pitch_rad);
            self.peak_joint_twist = self.peak_joint_twist.max(s.max_joint_twist_rad);
            self.peak_bend = self.peak_bend.max(s.max_bend_rad);
            self.peak_stroke_error = self.peak_stroke_error.max(s.stroke_error_rad);
            if let Some(series) = &mut self.series {
                series.t_s.push(s.t_s);
                series.stroke_rad.push(s.stroke_rad);
                series.lift_n.push(s.lift_n);
                series.torque_nm.push(s.torque_nm);
                series.power_w.push(p);
                series.tip_pitch_rad.push(s.tip_pitch_rad);
            }
            if (self.step + 1 - self.warmup_steps).is_multiple_of(self.steps_per_cycle) {
                self.cycle_lift
                    .push(self.cycle_sum / self.steps_per_cycle as f64);
                self.cycle_sum = 0.0;
            }
        }
        self.step += 1;
        Ok(())
    }

    /// The result, once every step was pushed.
    pub fn finish(self, engine: EngineKind) -> SimResult {
        let n = self.cycle_lift.len().max(1) as f64;
        let mean = self.cycle_lift.iter().sum::<f64>() / n;
        let sd = if self.cycle_lift.len() > 1 {
            (self
                .cycle_lift
                .iter()
                .map(|l| (l - mean) * (l - mean))
                .sum::<f64>()
                / (n - 1.0))
                .sqrt()
        } else {
            0.0
        };
        let measured = (self.total_steps - self.warmup_steps).max(1) as f64;
        SimResult {
            mean_lift_n: mean,
            lift_cycle_sd_n: sd,
            mean_power_w: self.power_sum / measured,
            peak_torque_nm: self.peak_torque,
            peak_twist_rad: self.peak_pitch,
            cycle_lift_n: self.cycle_lift,
            engine,
            sim_version: SIM_VERSION,
            diagnostics: Diagnostics {
                steps: self.step as u64,
                dt_s: self.dt_s,
                mean_signed_power_w: self.signed_power_sum / measured,
                peak_joint_twist_rad: self.peak_joint_twist,
                peak_bend_rad: self.peak_bend,
                peak_stroke_error_rad: self.peak_stroke_error,
                dofs: self.dofs,
            },
            series: self.series,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cycle_means_sd_and_positive_power() {
        let mut r = Recorder::new(4, 1, 2, 0.01, 0, false);
        assert_eq!(r.total_steps(), 12);
        let lifts = [9.0, 9.0, 9.0, 9.0, 1.0, 2.0, 3.0, 2.0, 3.0, 4.0, 5.0, 4.0];
        for (i, l) in lifts.iter().enumerate() {
            let torque = if i % 2 == 0 { 1.0 } else { -3.0 };
            r.push(&Sample {
                lift_n: *l,
                torque_nm: torque,
                stroke_rate_rad_per_s: 1.0,
                ..Sample::default()
            })
            .expect("finite");
        }
        let res = r.finish(EngineKind::Chain);
        assert_eq!(res.cycle_lift_n, vec![2.0, 4.0]);
        assert_eq!(res.mean_lift_n, 3.0);
        assert!((res.lift_cycle_sd_n - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(res.mean_power_w, 0.5);
        assert_eq!(res.diagnostics.mean_signed_power_w, -1.0);
        assert_eq!(res.peak_torque_nm, 3.0);
    }

    #[test]
    fn non_finite_is_unstable() {
        let mut r = Recorder::new(4, 0, 1, 0.01, 0, false);
        let e = r.push(&Sample {
            lift_n: f64::NAN,
            ..Sample::default()
        });
        assert!(matches!(e, Err(Error::Unstable(_))));
    }
}
