//! Graceful shutdown on a signal: every process stops on SIGTERM (what Kubernetes,
//! systemd and Slurm send) or SIGINT (a terminal's Ctrl-C), and drains before it exits.

/// Resolves on SIGTERM or SIGINT (SIGINT only off Unix, or when the SIGTERM handler
/// cannot be installed; that is logged, since such a process ignores `kill`).
pub async fn terminated() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = term.recv() => {}
                    _ = tokio::signal::ctrl_c() => {}
                }
            }
            Err(e) => {
                tracing::error!(
                    "cannot listen for SIGTERM ({e}); only SIGINT will stop this process"
                );
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
    tracing::info!("shutting down");
}
