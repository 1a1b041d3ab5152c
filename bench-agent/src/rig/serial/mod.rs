//! The serial rig controller (an Arduino Due driving the solenoid closed-loop on the
//! laser position sensor): framing, messages, driver and a firmware emulator. The wire
//! protocol is specified in `docs/rig-protocol.md`.

use serde::{Deserialize, Serialize};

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
    /// A reply or sample not seen for this long means the controller is lost, ms. Default 500.
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: u32,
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
