//! The real rig: the serial rig controller ([`super::serial`]) driving the actuator and
//! streaming the stroke position, plus a force/torque sensor: an ATI Net F/T over UDP
//! ([`super::netft`]) or a DAQ voltage stream with the ATI calibration matrix
//! ([`super::daq`]).

use serde::{Deserialize, Serialize};

use super::safety::GuardConfig;
use super::serial::SerialConfig;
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
#[derive(Debug)]
pub struct HardwareRig {
    cfg: HardwareConfig,
    limits: RigLimits,
}

impl HardwareRig {
    /// Open the controller link and the sensor.
    pub fn open(cfg: &HardwareConfig, limits: RigLimits) -> Result<Self> {
        cfg.guard.validate()?;
        Err(Error::config(
            "rig.kind",
            format!(
                "hardware rig drivers are not built yet (controller {}); use kind = \"emulated\"",
                cfg.controller.port
            ),
        ))
        .map(|()| HardwareRig {
            cfg: cfg.clone(),
            limits,
        })
    }
}

impl Rig for HardwareRig {
    fn info(&self) -> RigInfo {
        RigInfo {
            name: format!("controller {}", self.cfg.controller.port),
            emulated: false,
            sample_rate_hz: 0.0,
            limits: self.limits,
        }
    }

    fn measure(
        &mut self,
        _wing: &Wing,
        _plan: &MeasurePlan,
        _abort: &AbortFlag,
        _progress: &mut dyn FnMut(RigEvent),
    ) -> Result<Recording> {
        Err(Error::Controller("not connected".into()))
    }

    fn stop_actuator(&mut self) -> Result<()> {
        Ok(())
    }
}
