//! The real rig: the serial rig controller ([`super::serial`]) driving the actuator and
//! streaming the stroke position, plus a force/torque sensor: an ATI Net F/T over UDP
//! ([`super::netft`]) or a DAQ voltage stream with the ATI calibration matrix
//! ([`super::daq`]).
//!
//! # A run ([`HardwareRig::measure`])
//!
//! STOP, SET_WAVEFORM, ARM (the firmware's watchdog starts), sensor START; then the
//! loop, paced by the sensor's samples: every iteration polls the controller (which
//! heartbeats and collects position frames and faults), reads one sensor sample
//! (waiting a few ms at most) and passes it through the safety [`Guard`]. After
//! `tare_s` of samples it sends START (for settle + measured + 2 cycles, so the firmware
//! ends the motion on its own even if STOP were lost); after the stroke part STOP; then
//! `tare_s` more of no-load samples. Any error, abort or controller fault stops the
//! actuator (STOP, and failing that the firmware watchdog, which starves once the loop
//! is gone) and the sensor stream before returning.
//!
//! # Time
//!
//! Sample `i` of the recording is at `i / fs` on the sensor's clock, placed by its
//! sequence index; a lost sample (a gap in the index) is bridged by linear interpolation
//! and counted ([`HardwareRig::last_run_lost_samples`]), a gap longer than the guard's
//! timeout aborts the run. The stroke position comes on the controller's clock; both
//! clocks are mapped to the host's by their smallest observed transport delay
//! (`host_receive − device_time`, minimised over the run), and the position is
//! interpolated linearly at each force sample's host time.

use serde::{Deserialize, Serialize};
use std::time::Duration;

use super::daq::Daq;
use super::netft::NetFt;
use super::safety::{Guard, GuardConfig};
use super::sensor::{ForceSensor, SensorRead};
use super::serial::message::Waveform;
use super::serial::{Controller, ControllerEvent, SerialConfig};
use super::{AbortFlag, MeasurePlan, Recording, Rig, RigEvent, RigInfo, RigLimits};
use crate::error::{Error, Result};
use wing::Wing;

/// Which force/torque sensor the real rig reads. Tagged by `kind`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SensorConfig {
    /// ATI Net F/T box, RDT over UDP.
    NetFt(super::netft::NetFtConfig),
    /// Gauge voltages from a DAQ bridge, calibrated with the ATI `.cal` matrix.
    Daq(super::daq::DaqConfig),
}

/// Configuration of the real rig (`kind = "hardware"` in the agent's config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HardwareConfig {
    /// The rig controller's serial link.
    pub controller: SerialConfig,
    /// The force/torque sensor.
    pub sensor: SensorConfig,
    /// The safety guard (timeout, ranges, garbage limits).
    #[serde(default)]
    pub guard: GuardConfig,
}

/// The real rig.
pub struct HardwareRig {
    cfg: HardwareConfig,
    limits: RigLimits,
    controller: Controller,
    sensor: Box<dyn ForceSensor>,
    lost: u64,
}

impl std::fmt::Debug for HardwareRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HardwareRig")
            .field("controller", &self.controller.port())
            .field("sensor", &self.sensor.describe())
            .finish_non_exhaustive()
    }
}

/// Linear interpolation of `a` and `b` at fraction `f`.
fn lerp6(a: &[f64; 6], b: &[f64; 6], f: f64) -> [f64; 6] {
    std::array::from_fn(|c| a[c] + f * (b[c] - a[c]))
}

impl HardwareRig {
    /// Open the controller link (checking the firmware answers) and the sensor, and stop
    /// the actuator.
    pub fn open(cfg: &HardwareConfig, limits: RigLimits) -> Result<Self> {
        cfg.guard.validate()?;
        limits.validate()?;
        let sensor: Box<dyn ForceSensor> = match &cfg.sensor {
            SensorConfig::NetFt(c) => Box::new(NetFt::open(c)?),
            SensorConfig::Daq(c) => Box::new(Daq::open(c)?),
        };
        let mut controller = Controller::open(&cfg.controller)?;
        controller.stop()?;
        Ok(HardwareRig {
            cfg: cfg.clone(),
            limits,
            controller,
            sensor,
            lost: 0,
        })
    }

    /// Force samples lost (bridged by interpolation) in the last run.
    pub fn last_run_lost_samples(&self) -> u64 {
        self.lost
    }

    /// The controller link (its malformed-frame counts, status).
    pub fn controller(&mut self) -> &mut Controller {
        &mut self.controller
    }

    fn run(
        &mut self,
        wing: &Wing,
        plan: &MeasurePlan,
        abort: &AbortFlag,
        progress: &mut dyn FnMut(RigEvent),
    ) -> Result<Recording> {
        self.limits.check(wing, plan)?;
        let waveform = Waveform::from_stroke(&plan.stroke).ok_or_else(|| Error::Limit {
            limit: "max_amplitude_rad",
            reason: "the actuator only oscillates".into(),
        })?;
        self.lost = 0;
        let ctrl = &mut self.controller;
        ctrl.stop()?;
        ctrl.set_waveform(waveform)?;
        ctrl.arm(self.cfg.controller.watchdog_ms as u16)?;
        let _ = ctrl.poll()?; // discard positions from before the run
        self.sensor.start()?;

        let fs = self.sensor.sample_rate_hz();
        let period = plan.stroke.period_s();
        let tare_n = ((plan.tare_s * fs).round() as usize).max(1);
        let settle_n = (f64::from(plan.settle_cycles) * period * fs).round() as usize;
        let stroke_n = ((plan.stroke_duration_s() * fs).round() as usize).max(1);
        let total = tare_n + stroke_n + tare_n;
        let cycles_cmd = plan.settle_cycles + plan.cycles + 2;
        let poll = Duration::from_secs_f64((self.cfg.guard.timeout_s / 4.0).clamp(0.000_5, 0.005));

        let mut ft: Vec<[f64; 6]> = Vec::with_capacity(total);
        let mut positions: Vec<(f64, f64)> = Vec::new();
        let mut pos_offset = f64::INFINITY;
        let mut sensor_offset = f64::INFINITY;
        let mut first_index: Option<u64> = None;
        let mut guard = Guard::new(self.cfg.guard, self.limits.max_force_n, ctrl.host_time_s());
        let (mut started, mut stopped) = (false, false);
        let mut cycles_done = 0u32;
        let period_n = period * fs;
        progress(RigEvent::Taring);
        while ft.len() < total {
            if abort.is_aborted() {
                return Err(Error::Aborted);
            }
            for e in ctrl.poll()? {
                match e {
                    ControllerEvent::Position {
                        t0_s,
                        dt_s,
                        angles_rad,
                        received_s,
                    } => {
                        let n = angles_rad.len();
                        for (k, a) in angles_rad.into_iter().enumerate() {
                            positions.push((t0_s + k as f64 * dt_s, a));
                        }
                        let last = t0_s + (n.saturating_sub(1)) as f64 * dt_s;
                        pos_offset = pos_offset.min(received_s - last);
                    }
                    ControllerEvent::Fault(code) => {
                        return Err(Error::Controller(format!(
                            "the controller stopped the actuator: {}",
                            code.describe()
                        )));
                    }
                    ControllerEvent::Status(s) => {
                        if s.state == super::serial::message::ControllerState::Fault {
                            return Err(Error::Controller(format!(
                                "the controller is in fault: {}",
                                s.fault.describe()
                            )));
                        }
                    }
                }
            }
            let read = self.sensor.next(poll)?;
            let now = ctrl.host_time_s();
            match read {
                SensorRead::Sample(s) => {
                    let first = *first_index.get_or_insert(s.index);
                    if s.index < first + ft.len() as u64 {
                        guard.garbage(format!(
                            "sample index {} repeats or goes back (expected {})",
                            s.index,
                            first + ft.len() as u64
                        ))?;
                        guard.check_timeout(now)?;
                        continue;
                    }
                    if !guard.sample(now, &s.ft, s.saturated).map_err(|e| match e {
                        Error::SensorSaturated {
                            value, range, at_s, ..
                        } if s.status != 0 => Error::SensorSaturated {
                            channel: format!("status word 0x{:08x}", s.status),
                            value,
                            range,
                            at_s,
                        },
                        other => other,
                    })? {
                        guard.check_timeout(now)?;
                        continue;
                    }
                    let rel = (s.index - first) as usize;
                    let missing = rel.saturating_sub(ft.len());
                    let gap_s = missing as f64 / fs;
                    if gap_s > self.cfg.guard.timeout_s {
                        // A jump in the sensor's sequence: the samples in between are
                        // gone, however promptly the next one arrived.
                        return Err(Error::SensorLost {
                            silent_s: gap_s,
                            timeout_s: self.cfg.guard.timeout_s,
                            at_s: now,
                        });
                    }
                    if missing > 0 {
                        self.lost += missing as u64;
                        let prev = ft.last().copied().unwrap_or(s.ft);
                        for m in 1..=missing {
                            if ft.len() >= total {
                                break;
                            }
                            ft.push(lerp6(&prev, &s.ft, m as f64 / (missing + 1) as f64));
                        }
                    }
                    if ft.len() < total {
                        ft.push(s.ft);
                    }
                    sensor_offset = sensor_offset.min(now - rel as f64 / fs);
                }
                SensorRead::Garbage(d) => {
                    guard.garbage(d)?;
                    guard.check_timeout(now)?;
                }
                SensorRead::Nothing => guard.check_timeout(now)?,
            }
            if !started && ft.len() >= tare_n {
                ctrl.start(cycles_cmd)?;
                started = true;
                progress(RigEvent::Settling);
            }
            if started && !stopped {
                let into = ft.len().saturating_sub(tare_n + settle_n) as f64;
                let done = (into / period_n).floor() as u32;
                if done > cycles_done && cycles_done < plan.cycles {
                    cycles_done = done.min(plan.cycles);
                    progress(RigEvent::Cycle {
                        done: cycles_done,
                        of: plan.cycles,
                    });
                }
                if ft.len() >= tare_n + stroke_n {
                    ctrl.stop()?;
                    stopped = true;
                    progress(RigEvent::Stopped);
                }
            }
        }
        self.sensor.stop()?;
        if positions.is_empty() || !pos_offset.is_finite() {
            return Err(Error::Controller(
                "the controller streamed no stroke position during the run".into(),
            ));
        }
        // The stroke position at each force sample's host time.
        let mut stroke_rad = Vec::with_capacity(total);
        let mut j = 0usize;
        for i in 0..total {
            let c = sensor_offset + i as f64 / fs - pos_offset;
            while j + 1 < positions.len() && positions[j + 1].0 <= c {
                j += 1;
            }
            let (t0, a0) = positions[j];
            let a = match positions.get(j + 1) {
                Some(&(t1, a1)) if c > t0 && t1 > t0 => {
                    a0 + (a1 - a0) * ((c - t0) / (t1 - t0)).min(1.0)
                }
                _ => a0,
            };
            stroke_rad.push(a);
        }
        Ok(Recording {
            sample_rate_hz: fs,
            t_s: (0..total).map(|i| i as f64 / fs).collect(),
            stroke_rad,
            ft,
            tare_samples: tare_n,
            settle_samples: settle_n,
            post_tare_samples: tare_n,
            cycles: plan.cycles,
            emulated: false,
            drive_current_a: None,
            drive_voltage_v: None,
        })
    }
}

impl Rig for HardwareRig {
    fn info(&self) -> RigInfo {
        RigInfo {
            name: format!(
                "controller {} + {}",
                self.controller.port(),
                self.sensor.describe()
            ),
            emulated: false,
            sample_rate_hz: self.sensor.sample_rate_hz(),
            limits: self.limits,
            sensor_range: self.cfg.guard.range,
            actuator_torque_nm: None,
        }
    }

    fn measure(
        &mut self,
        wing: &Wing,
        plan: &MeasurePlan,
        abort: &AbortFlag,
        progress: &mut dyn FnMut(RigEvent),
    ) -> Result<Recording> {
        let out = self.run(wing, plan, abort, progress);
        if out.is_err() {
            // Best effort on both; if STOP cannot get through, the firmware's watchdog
            // stops the actuator once heartbeats cease (no loop polls any more).
            let _ = self.controller.stop();
            let _ = self.sensor.stop();
        }
        out
    }

    fn stop_actuator(&mut self) -> Result<()> {
        self.controller.stop()
    }
}
