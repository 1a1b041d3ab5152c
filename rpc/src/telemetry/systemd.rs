//! The systemd notification protocol (`sd_notify(3)`), without libsystemd: a datagram
//! to the socket named by `$NOTIFY_SOCKET` (a path, or `@name` in the abstract
//! namespace). A unit with `Type=notify` waits for `READY=1`; with `WatchdogSec=` it
//! expects `WATCHDOG=1` at least every `$WATCHDOG_USEC` µs and restarts the service
//! otherwise. Outside systemd (no `$NOTIFY_SOCKET`) every call is a no-op.

use std::os::unix::net::UnixDatagram;
use std::time::Duration;

/// Send `state` (e.g. `READY=1`, `STOPPING=1`) to systemd. `Ok(false)`: not started
/// by systemd with a notify socket, nothing sent.
pub fn notify(state: &str) -> std::io::Result<bool> {
    let Some(path) = std::env::var_os("NOTIFY_SOCKET") else {
        return Ok(false);
    };
    let socket = UnixDatagram::unbound()?;
    let bytes = path.as_encoded_bytes();
    if let Some(name) = bytes.strip_prefix(b"@") {
        send_abstract(&socket, name, state)?;
    } else {
        socket.send_to(state.as_bytes(), &path)?;
    }
    Ok(true)
}

#[cfg(target_os = "linux")]
fn send_abstract(socket: &UnixDatagram, name: &[u8], state: &str) -> std::io::Result<()> {
    use std::os::linux::net::SocketAddrExt;
    let addr = std::os::unix::net::SocketAddr::from_abstract_name(name)?;
    socket.send_to_addr(state.as_bytes(), &addr)?;
    Ok(())
}

#[cfg(not(target_os = "linux"))]
fn send_abstract(_socket: &UnixDatagram, _name: &[u8], _state: &str) -> std::io::Result<()> {
    Err(std::io::Error::new(
        std::io::ErrorKind::Unsupported,
        "abstract NOTIFY_SOCKET addresses exist on Linux only",
    ))
}

/// `READY=1`: the service is up. A failure is logged, not returned (the process works
/// without systemd).
pub fn notify_ready() {
    if let Err(e) = notify("READY=1") {
        tracing::warn!(error = %e, "cannot notify systemd (READY=1)");
    }
}

/// `STOPPING=1`: the service is shutting down.
pub fn notify_stopping() {
    if let Err(e) = notify("STOPPING=1") {
        tracing::warn!(error = %e, "cannot notify systemd (STOPPING=1)");
    }
}

/// The watchdog interval systemd asks for (`$WATCHDOG_USEC`, for this process if
/// `$WATCHDOG_PID` is set), or `None`.
pub fn watchdog_interval() -> Option<Duration> {
    if let Some(pid) = std::env::var_os("WATCHDOG_PID")
        && pid.to_str().and_then(|p| p.parse::<u32>().ok()) != Some(std::process::id())
    {
        return None;
    }
    let usec: u64 = std::env::var("WATCHDOG_USEC").ok()?.parse().ok()?;
    (usec > 0).then(|| Duration::from_micros(usec))
}

/// If systemd runs a watchdog for this process, ping it (`WATCHDOG=1`) at half its
/// interval from a task on the current tokio runtime, for as long as the runtime runs:
/// a stuck runtime stops the pings and systemd restarts the service.
pub fn spawn_watchdog() {
    let Some(interval) = watchdog_interval() else {
        return;
    };
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(interval / 2);
        loop {
            tick.tick().await;
            if let Err(e) = notify("WATCHDOG=1") {
                tracing::warn!(error = %e, "cannot ping the systemd watchdog");
            }
        }
    });
}
