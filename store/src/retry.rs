//! Database faults are weather: a transient error (a dropped connection, a restarting
//! PostgreSQL, a serialisation failure, a busy SQLite file; [`Error::is_transient`]) is
//! retried with bounded exponential backoff, each retry logged at WARN, until the
//! store's retry budget ([`crate::OpenOptions::retry_budget_s`], 60 s by default) is
//! spent; then the caller gets [`Error::Unavailable`].
//!
//! Only operations that are safe to repeat go through [`Store::retrying`]: one
//! transaction (rolled back whole when its connection dies) or one statement whose
//! repetition changes nothing (evaluations are idempotent by their job key, statuses and
//! heartbeats are plain updates, individuals skip the keys already stored). A commit
//! whose acknowledgement was lost is repeated as a no-op. Creating a campaign is not
//! retried: a repeat after a lost acknowledgement would create it twice.

use std::future::Future;
use std::time::{Duration, Instant};

use crate::{Error, Result, Store};

/// The first wait after a transient error; doubled after each retry.
const FIRST_DELAY: Duration = Duration::from_millis(50);

/// The longest wait between two attempts.
const MAX_DELAY: Duration = Duration::from_secs(5);

/// Default retry budget, s: longer than a PostgreSQL restart or fail-over.
pub const DEFAULT_RETRY_BUDGET_S: f64 = 60.0;

/// The delays between attempts: doubling from [`FIRST_DELAY`] up to [`MAX_DELAY`], as
/// long as the time waited stays within `budget`.
#[derive(Debug)]
struct Backoff {
    budget: Duration,
    started: Instant,
    next: Duration,
}

impl Backoff {
    fn new(budget: Duration) -> Backoff {
        Backoff {
            budget,
            started: Instant::now(),
            next: FIRST_DELAY,
        }
    }

    /// The wait before the next attempt, or `None` once it would overrun the budget.
    fn next_delay(&mut self) -> Option<Duration> {
        let delay = self.next;
        if self.started.elapsed() + delay > self.budget {
            return None;
        }
        self.next = (delay * 2).min(MAX_DELAY);
        Some(delay)
    }
}

impl Store {
    /// Run `attempt` until it succeeds, fails for good, or transient failures have lasted
    /// the retry budget (see the module docs). `op` names the operation in the log and in
    /// [`Error::Unavailable`].
    pub(crate) async fn retrying<T, F, Fut>(&self, op: &str, mut attempt: F) -> Result<T>
    where
        F: FnMut() -> Fut,
        Fut: Future<Output = Result<T>>,
    {
        let mut backoff = Backoff::new(self.retry_budget);
        let mut attempts = 0u32;
        loop {
            attempts += 1;
            let e = match attempt().await {
                Err(e) if e.is_transient() => e,
                other => return other,
            };
            let Some(delay) = backoff.next_delay() else {
                return Err(Error::Unavailable {
                    op: op.to_string(),
                    attempts,
                    waited_s: backoff.started.elapsed().as_secs_f64(),
                    cause: e.to_string(),
                });
            };
            tracing::warn!(
                op,
                attempt = attempts,
                retry_in_ms = delay.as_millis() as u64,
                error = %e,
                "transient store error; retrying"
            );
            tokio::time::sleep(delay).await;
        }
    }

    /// How long transient faults are retried before an operation gives up.
    pub fn retry_budget(&self) -> Duration {
        self.retry_budget
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_backoff_doubles_up_to_its_cap_and_a_zero_budget_never_waits() {
        let mut b = Backoff::new(Duration::from_secs(3600));
        let delays: Vec<u128> = (0..9)
            .map(|_| b.next_delay().unwrap().as_millis())
            .collect();
        assert_eq!(delays, [50, 100, 200, 400, 800, 1600, 3200, 5000, 5000]);
        assert_eq!(Backoff::new(Duration::ZERO).next_delay(), None);
    }
}
