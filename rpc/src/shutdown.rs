//! Graceful shutdown on a signal: every process stops on SIGTERM (what Kubernetes,
//! systemd and Slurm send) or SIGINT (a terminal's Ctrl-C), and drains before it exits.

/// The signal that asked a process to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopSignal {
    /// SIGTERM (`kill`, Kubernetes, systemd, Slurm).
    Term,
    /// SIGINT (Ctrl-C).
    Int,
}

impl StopSignal {
    /// The signal's number on Linux (15 or 2), e.g. for the `128 + n` exit code of a
    /// process that stopped because of it.
    pub fn number(self) -> u8 {
        match self {
            StopSignal::Term => 15,
            StopSignal::Int => 2,
        }
    }

    /// `"SIGTERM"` or `"SIGINT"`.
    pub fn name(self) -> &'static str {
        match self {
            StopSignal::Term => "SIGTERM",
            StopSignal::Int => "SIGINT",
        }
    }
}

/// Resolves on SIGTERM or SIGINT (SIGINT only off Unix, or when the SIGTERM handler
/// cannot be installed; that is logged, since such a process ignores `kill`).
pub async fn terminated() {
    stop_signal().await;
}

/// Like [`terminated`], and says which signal it was.
pub async fn stop_signal() -> StopSignal {
    #[cfg(unix)]
    let signal = match stop_signals() {
        Ok(first) => first.await,
        Err(e) => {
            tracing::error!("cannot listen for SIGTERM ({e}); only SIGINT will stop this process");
            let _ = tokio::signal::ctrl_c().await;
            StopSignal::Int
        }
    };
    #[cfg(not(unix))]
    let signal = {
        let _ = tokio::signal::ctrl_c().await;
        StopSignal::Int
    };
    tracing::info!(signal = signal.name(), "shutting down");
    signal
}

/// Catch SIGTERM and SIGINT from now on (they no longer end the process at once), and
/// the future that resolves on the first one to arrive. A process that must clean up
/// after something it starts (its worker processes) calls this before it starts it,
/// so no signal can slip in between. Call it inside a tokio runtime.
#[cfg(unix)]
pub fn stop_signals() -> std::io::Result<impl Future<Output = StopSignal>> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    Ok(async move {
        tokio::select! {
            _ = term.recv() => StopSignal::Term,
            _ = int.recv() => StopSignal::Int,
        }
    })
}

/// Ask the kernel to send this process `signal` when its parent ends (Linux; elsewhere a
/// no-op), then check that the parent is still `parent`: if it ended before the request,
/// the request never fires. `flapfarm run` passes its own id to the processes it starts
/// (workers with SIGKILL: the coordinator they report to lived in the parent, so there
/// is nothing to drain to; its bench-agent with SIGTERM, so the actuator stops first),
/// so none outlives the run that started it, however the run ends (even SIGKILL).
pub fn exit_with_parent(parent: u32, signal: ParentDeathSignal) -> Result<(), String> {
    #[cfg(target_os = "linux")]
    {
        use rustix::process::{Signal, getppid, set_parent_process_death_signal};
        let sig = match signal {
            ParentDeathSignal::Kill => Signal::KILL,
            ParentDeathSignal::Term => Signal::TERM,
        };
        set_parent_process_death_signal(Some(sig))
            .map_err(|e| format!("cannot ask to exit with the parent process: {e}"))?;
        let now = getppid().map_or(0, |p| p.as_raw_nonzero().get());
        if u32::try_from(now).ok() != Some(parent) {
            return Err(format!(
                "the parent process {parent} that started this process has already exited"
            ));
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (parent, signal);
    Ok(())
}

/// The signal [`exit_with_parent`] asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParentDeathSignal {
    /// SIGKILL: nothing to clean up.
    Kill,
    /// SIGTERM: stop gracefully (the process's own SIGTERM handling).
    Term,
}
