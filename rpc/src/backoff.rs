//! Exponential backoff with jitter for reaching the coordinator: the n-th delay is
//! uniform in [d/2, d] with d = min(initial × 2ⁿ, max), so a farm of workers that lost
//! the same coordinator does not knock on its door in lockstep.

use std::time::Duration;

/// Retry delays: exponential, capped, jittered.
#[derive(Debug, Clone)]
pub struct Backoff {
    initial_ms: u64,
    max_ms: u64,
    attempt: u32,
    rng: u64,
}

impl Backoff {
    /// Delays from `initial_ms` doubling up to `max_ms`.
    pub fn new(initial_ms: u64, max_ms: u64) -> Self {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        Backoff {
            initial_ms: initial_ms.max(1),
            max_ms: max_ms.max(initial_ms.max(1)),
            attempt: 0,
            rng: nanos ^ (u64::from(std::process::id()) << 32) | 1,
        }
    }

    /// The next delay; each call doubles the nominal delay up to the cap.
    pub fn next_delay(&mut self) -> Duration {
        let d = self
            .initial_ms
            .saturating_mul(1u64 << self.attempt.min(32))
            .min(self.max_ms);
        self.attempt = self.attempt.saturating_add(1);
        // xorshift64: enough for jitter, no dependency.
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        let frac = (self.rng >> 11) as f64 / (1u64 << 53) as f64;
        Duration::from_secs_f64((d as f64 * (0.5 + 0.5 * frac)) / 1e3)
    }

    /// The delay after `failures` failures so far (≥ 1): what [`next_delay`](Self::next_delay)
    /// gives on its `failures`-th call. For a retry count kept elsewhere (a database
    /// row), so restarting the process does not restart the backoff.
    pub fn delay_after(&mut self, failures: u32) -> Duration {
        self.attempt = failures.saturating_sub(1);
        self.next_delay()
    }

    /// Back to the first delay (after a success).
    pub fn reset(&mut self) {
        self.attempt = 0;
    }

    /// Retries since the last reset.
    pub fn attempts(&self) -> u32 {
        self.attempt
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_grow_are_capped_and_jittered_within_bounds() {
        let mut b = Backoff::new(100, 5000);
        let mut nominal = 100.0;
        for _ in 0..12 {
            let d = b.next_delay().as_secs_f64() * 1e3;
            assert!(
                d >= nominal / 2.0 - 1e-9 && d <= nominal + 1e-9,
                "{d} vs {nominal}"
            );
            nominal = (nominal * 2.0_f64).min(5000.0);
        }
        b.reset();
        assert!(b.next_delay() <= Duration::from_millis(100));
    }

    #[test]
    fn the_delay_after_n_failures_is_the_nth_delay() {
        let mut b = Backoff::new(250, 10_000);
        for (failures, nominal) in [
            (1, 250.0),
            (2, 500.0),
            (3, 1000.0),
            (7, 10_000.0),
            (1000, 10_000.0),
        ] {
            let d = b.delay_after(failures).as_secs_f64() * 1e3;
            assert!(
                d >= nominal / 2.0 - 1e-9 && d <= nominal + 1e-9,
                "{failures}: {d} vs {nominal}"
            );
        }
    }
}
