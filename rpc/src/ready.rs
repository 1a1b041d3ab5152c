//! The ready line: a server process that was asked to bind a port (often port 0) prints
//! exactly one line, `flapfarm <role> listening on HOST:PORT`, on stdout once it
//! accepts connections. A parent process (`flapfarm run`, the end-to-end tests, a
//! script) reads the address from it, so nobody has to pick a free port in advance and
//! race another process for it.

use std::net::SocketAddr;

/// The text between the role and the address.
const LISTENING: &str = " listening on ";

/// The ready line of `role` (e.g. `"coordinator"`, `"bench-agent"`) at `addr`, without
/// the newline.
pub fn line(role: &str, addr: SocketAddr) -> String {
    format!("flapfarm {role}{LISTENING}{addr}")
}

/// Print the ready line of `role` on stdout and flush it (stdout is a pipe when a
/// parent reads it, and a pipe is block-buffered).
pub fn announce(role: &str, addr: SocketAddr) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    // A closed stdout (the parent went away) is not this process's error.
    let _ = writeln!(out, "{}", line(role, addr));
    let _ = out.flush();
}

/// The address in a ready line of `role`, or `None` if `text` is not one.
pub fn parse(role: &str, text: &str) -> Option<SocketAddr> {
    let prefix = format!("flapfarm {role}{LISTENING}");
    text.trim().strip_prefix(&prefix)?.trim().parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_parses_back_to_its_address() {
        let addr: SocketAddr = "127.0.0.1:4711".parse().unwrap();
        assert_eq!(
            line("bench-agent", addr),
            "flapfarm bench-agent listening on 127.0.0.1:4711"
        );
        assert_eq!(
            parse("bench-agent", &format!("{}\n", line("bench-agent", addr))),
            Some(addr)
        );
        assert_eq!(parse("coordinator", &line("bench-agent", addr)), None);
        assert_eq!(
            parse("bench-agent", "flapfarm bench-agent listening on "),
            None
        );
        assert_eq!(parse("bench-agent", "hello"), None);
    }
}
