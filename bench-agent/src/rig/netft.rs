//! ATI Net F/T over UDP (RDT protocol).

use serde::{Deserialize, Serialize};

/// The Net F/T box.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetFtConfig {
    /// `host:port` of the box (RDT port 49152).
    pub addr: String,
    /// Counts per N (`cfgcpf` in the box's `netftapi2.xml`).
    pub counts_per_force: f64,
    /// Counts per N·m (`cfgcpt`; the XML gives counts per N·mm or N·m per its torque unit).
    pub counts_per_torque: f64,
}
