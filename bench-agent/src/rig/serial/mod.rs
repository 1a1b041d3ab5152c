//! The serial rig controller (an Arduino Due driving the solenoid closed-loop on the
//! laser position sensor): framing ([`frame`]: COBS + CRC-16), messages ([`message`]),
//! the host driver ([`driver`]), tty and pty handling ([`port`]) and a firmware
//! emulator ([`emulator`]) on a pseudo-terminal for tests. The wire protocol is specified
//! byte by byte in `docs/rig-protocol.md`.

pub mod driver;
pub mod emulator;
pub mod frame;
pub mod message;
pub mod port;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
pub use driver::{Controller, ControllerEvent, ControllerStatus};

/// The controller's serial link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SerialConfig {
    /// Device path, e.g. `/dev/ttyACM0` (the Due's native USB port ignores the baud rate).
    pub port: String,
    /// Baud rate for a UART link. Default 115200.
    #[serde(default = "default_baud")]
    pub baud: u32,
    /// Host heartbeat period, ms, in [10, 1000]. Default 50.
    #[serde(default = "default_heartbeat_ms")]
    pub heartbeat_ms: u32,
    /// A reply or sample not seen for this long means the controller is lost, ms, in
    /// [50, 10000]. Default 500.
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: u32,
    /// The firmware watchdog period sent with ARM, ms, in [20, 2000] and at least twice
    /// `heartbeat_ms`: the firmware stops the actuator if no valid frame arrives for this
    /// long. Default 250.
    #[serde(default = "default_watchdog_ms")]
    pub watchdog_ms: u32,
}

fn default_baud() -> u32 {
    115_200
}
fn default_heartbeat_ms() -> u32 {
    50
}
fn default_timeout_ms() -> u32 {
    500
}
fn default_watchdog_ms() -> u32 {
    250
}

impl SerialConfig {
    /// A config for `port` with the defaults.
    pub fn new(port: impl Into<String>) -> Self {
        SerialConfig {
            port: port.into(),
            baud: default_baud(),
            heartbeat_ms: default_heartbeat_ms(),
            timeout_ms: default_timeout_ms(),
            watchdog_ms: default_watchdog_ms(),
        }
    }

    /// Check the documented ranges.
    pub fn validate(&self) -> Result<()> {
        if self.port.is_empty() {
            return Err(Error::config("rig.controller.port", "must name a device"));
        }
        if self.baud == 0 {
            return Err(Error::config("rig.controller.baud", "must be > 0"));
        }
        if !(10..=1000).contains(&self.heartbeat_ms) {
            return Err(Error::config(
                "rig.controller.heartbeat_ms",
                format!("{} is outside [10, 1000]", self.heartbeat_ms),
            ));
        }
        if !(50..=10_000).contains(&self.timeout_ms) {
            return Err(Error::config(
                "rig.controller.timeout_ms",
                format!("{} is outside [50, 10000]", self.timeout_ms),
            ));
        }
        if !(20..=2000).contains(&self.watchdog_ms) || self.watchdog_ms < 2 * self.heartbeat_ms {
            return Err(Error::config(
                "rig.controller.watchdog_ms",
                format!(
                    "{} must be in [20, 2000] and at least twice heartbeat_ms ({})",
                    self.watchdog_ms, self.heartbeat_ms
                ),
            ));
        }
        Ok(())
    }
}
