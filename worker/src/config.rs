//! The worker's settings: where the coordinator is, how many evaluations run at once,
//! how leases are sized, how results are batched and how reconnection backs off.
//! Every field documents its unit and ends with its default.

use std::time::Duration;

use crate::{Error, Result};

/// Settings of one worker process.
#[derive(Debug, Clone, PartialEq)]
pub struct WorkerConfig {
    /// The coordinator's URL, `http://HOST:PORT`. Default `http://127.0.0.1:50051`.
    pub coordinator_url: String,
    /// Evaluations run at once (evaluation threads), ≥ 1. Default: the available cores.
    pub capacity: usize,
    /// Free-form worker name sent at registration (e.g. the pod name). Default empty.
    pub name: String,
    /// Host name sent at registration, for the operator's eyes. Default: `/etc/hostname`,
    /// else `$HOSTNAME`, else `"unknown"`.
    pub hostname: String,
    /// Long-poll wait of a Lease call, ms, in [0, 30000]. Default 1000.
    pub lease_wait_ms: u32,
    /// Work per lease per evaluation thread to aim for, ms: a lease asks for
    /// `clamp(capacity × lease_target_ms / mean_job_ms, capacity, max_lease_jobs)` jobs
    /// (`capacity × 4` before any job was timed). Default 10: small enough that the end of a generation is spread over every worker, large enough that a lease round trip (~0.3 ms on a LAN) is a few per cent of it.
    pub lease_target_ms: f64,
    /// Upper bound on jobs per lease, ≥ 1. Default 2000.
    pub max_lease_jobs: u32,
    /// A Report is sent as soon as this many results are waiting, ≥ 1. Default 2000.
    pub report_batch_max: usize,
    /// Results wait at most this long for a Report, ms (a Report is also sent at once
    /// whenever every leased job is done). Default 100: a generation's
    /// end is reported at once anyway, and each Report costs both sides an RPC and the
    /// store a commit.
    pub report_flush_ms: u64,
    /// First delay before retrying an unreachable coordinator, ms. Default 100.
    pub backoff_initial_ms: u64,
    /// Largest delay between retries, ms, ≥ `backoff_initial_ms`. Default 5000.
    pub backoff_max_ms: u64,
    /// On leaving (shutdown or drain), how long to keep trying to report and Drain
    /// against an unreachable coordinator before exiting anyway, ms. Default 10000.
    pub drain_timeout_ms: u64,
    /// TLS files and token file for the coordinator connection. Default: none (plain
    /// `http://`, token from `$FLAPFARM_TOKEN` if set).
    pub security: flapfarm_rpc::security::ClientSecurityArgs,
    /// Serve Prometheus metrics on `http://ADDR/metrics`. Default: none.
    pub metrics_listen: Option<String>,
}

impl Default for WorkerConfig {
    fn default() -> Self {
        WorkerConfig {
            coordinator_url: "http://127.0.0.1:50051".to_string(),
            capacity: default_capacity(),
            name: String::new(),
            hostname: local_hostname(),
            lease_wait_ms: 1000,
            lease_target_ms: 10.0,
            max_lease_jobs: 2000,
            report_batch_max: 2000,
            report_flush_ms: 100,
            backoff_initial_ms: 100,
            backoff_max_ms: 5000,
            drain_timeout_ms: 10_000,
            security: flapfarm_rpc::security::ClientSecurityArgs::default(),
            metrics_listen: None,
        }
    }
}

impl WorkerConfig {
    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let url = &self.coordinator_url;
        if !(url.starts_with("http://") || url.starts_with("https://")) {
            return Err(Error::invalid(
                "coordinator",
                format!("{url:?} is not a URL like http://127.0.0.1:50051"),
            ));
        }
        tonic::transport::Endpoint::from_shared(url.clone())
            .map_err(|e| Error::invalid("coordinator", format!("{url:?}: {e}")))?;
        if self.capacity == 0 || self.capacity > 4096 {
            return Err(Error::invalid(
                "capacity",
                format!("{} is outside [1, 4096]", self.capacity),
            ));
        }
        if self.lease_wait_ms > 30_000 {
            return Err(Error::invalid(
                "lease_wait_ms",
                format!("{} is above 30000", self.lease_wait_ms),
            ));
        }
        if !(self.lease_target_ms.is_finite() && self.lease_target_ms > 0.0) {
            return Err(Error::invalid(
                "lease_target_ms",
                "must be a positive number of ms",
            ));
        }
        if self.max_lease_jobs == 0 {
            return Err(Error::invalid("max_lease_jobs", "must be at least 1"));
        }
        if self.report_batch_max == 0 {
            return Err(Error::invalid("report_batch_max", "must be at least 1"));
        }
        if self.backoff_initial_ms == 0 || self.backoff_max_ms < self.backoff_initial_ms {
            return Err(Error::invalid(
                "backoff_max_ms",
                "backoff bounds must satisfy 0 < initial <= max",
            ));
        }
        Ok(())
    }

    pub(crate) fn flush_interval(&self) -> Duration {
        Duration::from_millis(self.report_flush_ms)
    }

    pub(crate) fn drain_timeout(&self) -> Duration {
        Duration::from_millis(self.drain_timeout_ms)
    }
}

/// The number of cores this process may use (1 if unknown).
pub fn default_capacity() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// This machine's host name: `/etc/hostname`, else `$HOSTNAME`, else `"unknown"`.
pub fn local_hostname() -> String {
    std::fs::read_to_string("/etc/hostname")
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok().filter(|s| !s.is_empty()))
        .unwrap_or_else(|| "unknown".to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_bad_fields_are_named() {
        let c = WorkerConfig::default();
        c.validate().expect("default valid");
        assert!(c.capacity >= 1);
        let bad = WorkerConfig {
            coordinator_url: "127.0.0.1:5".into(),
            ..c.clone()
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("coordinator")
        );
        let bad = WorkerConfig {
            capacity: 0,
            ..c.clone()
        };
        assert!(bad.validate().unwrap_err().to_string().contains("capacity"));
        let bad = WorkerConfig {
            backoff_max_ms: 1,
            ..c
        };
        assert!(bad.validate().is_err());
    }
}
