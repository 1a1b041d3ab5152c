//! DAQ gauge voltages with the ATI calibration matrix.

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// A DAQ voltage stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaqConfig {
    /// `host:port` of the DAQ bridge streaming the six gauge voltages.
    pub addr: String,
    /// The sensor's ATI `.cal` file.
    pub calibration_path: PathBuf,
}
