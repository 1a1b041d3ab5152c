//! A minimal HTTP/1.1 client over a plain socket, for the dashboard's tests and its
//! benchmark: one request per connection (`Connection: close`), the body read to the
//! end (chunked bodies decoded), and a reader for server-sent events. Enough to talk to
//! a real server on 127.0.0.1 without pulling an HTTP client stack into the tests.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use crate::{Error, Result};

/// An HTTP answer.
#[derive(Debug, Clone)]
pub struct Response {
    /// Status code.
    pub status: u16,
    /// Header lines, lower-cased names.
    pub headers: Vec<(String, String)>,
    /// The body.
    pub body: String,
}

impl Response {
    /// The body as JSON (panics with the body if it is not).
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_str(&self.body).unwrap_or_else(|e| panic!("not JSON ({e}): {}", self.body))
    }

    /// A header's value.
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }
}

fn io(what: &str) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        what: what.to_string(),
        source,
    }
}

fn send(
    addr: SocketAddr,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: Option<&str>,
) -> Result<TcpStream> {
    let mut s = TcpStream::connect(addr).map_err(io("connect to the dashboard"))?;
    s.set_read_timeout(Some(Duration::from_secs(60)))
        .map_err(io("set a read timeout"))?;
    let mut req = format!("{method} {path} HTTP/1.1\r\nhost: {addr}\r\nconnection: close\r\n");
    if let Some(t) = token {
        req.push_str(&format!("authorization: Bearer {t}\r\n"));
    }
    if let Some(b) = body {
        req.push_str(&format!(
            "content-type: application/json\r\ncontent-length: {}\r\n",
            b.len()
        ));
    }
    req.push_str("\r\n");
    if let Some(b) = body {
        req.push_str(b);
    }
    s.write_all(req.as_bytes()).map_err(io("send a request"))?;
    Ok(s)
}

fn read_head(r: &mut impl BufRead) -> Result<(u16, Vec<(String, String)>)> {
    let mut line = String::new();
    r.read_line(&mut line).map_err(io("read the status line"))?;
    let status = line
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .ok_or_else(|| Error::Process(format!("not an HTTP status line: {line:?}")))?;
    let mut headers = Vec::new();
    loop {
        line.clear();
        r.read_line(&mut line).map_err(io("read a header"))?;
        let l = line.trim_end();
        if l.is_empty() {
            break;
        }
        if let Some((k, v)) = l.split_once(':') {
            headers.push((k.trim().to_ascii_lowercase(), v.trim().to_string()));
        }
    }
    Ok((status, headers))
}

fn dechunk(raw: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut rest = raw;
    while let Some(pos) = rest.windows(2).position(|w| w == b"\r\n") {
        let size =
            usize::from_str_radix(String::from_utf8_lossy(&rest[..pos]).trim(), 16).unwrap_or(0);
        if size == 0 {
            break;
        }
        let start = pos + 2;
        let end = (start + size).min(rest.len());
        out.extend_from_slice(&rest[start..end]);
        rest = &rest[(end + 2).min(rest.len())..];
    }
    out
}

/// `method path` with an optional bearer token and JSON body.
pub fn request(
    addr: SocketAddr,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: Option<&str>,
) -> Result<Response> {
    let s = send(addr, method, path, token, body)?;
    let mut r = BufReader::new(s);
    let (status, headers) = read_head(&mut r)?;
    let length = headers
        .iter()
        .find(|(k, _)| k == "content-length")
        .and_then(|(_, v)| v.parse::<usize>().ok());
    let mut raw = Vec::new();
    match length {
        // Some servers (Chromium's DevTools) keep the connection open after the body.
        Some(n) => {
            raw.resize(n, 0);
            r.read_exact(&mut raw).map_err(io("read a body"))?;
        }
        None => {
            r.read_to_end(&mut raw).map_err(io("read a body"))?;
        }
    }
    let chunked = headers
        .iter()
        .any(|(k, v)| k == "transfer-encoding" && v.contains("chunked"));
    let bytes = if chunked { dechunk(&raw) } else { raw };
    Ok(Response {
        status,
        headers,
        body: String::from_utf8_lossy(&bytes).into_owned(),
    })
}

/// `GET path`.
pub fn get(addr: SocketAddr, path: &str, token: Option<&str>) -> Result<Response> {
    request(addr, "GET", path, token, None)
}

/// Open the event stream at `path` and return the data of the first event named
/// `event` that `accept` takes, within `timeout`.
pub fn first_event(
    addr: SocketAddr,
    path: &str,
    token: Option<&str>,
    event: &str,
    timeout: Duration,
    accept: impl Fn(&serde_json::Value) -> bool,
) -> Result<serde_json::Value> {
    let s = send(addr, "GET", path, token, None)?;
    s.set_read_timeout(Some(Duration::from_millis(500)))
        .map_err(io("set a read timeout"))?;
    let mut r = BufReader::new(s);
    let (status, _) = read_head(&mut r)?;
    if status != 200 {
        return Err(Error::Process(format!("{path}: HTTP {status}")));
    }
    let deadline = Instant::now() + timeout;
    let (mut name, mut line) = (String::new(), String::new());
    while Instant::now() < deadline {
        line.clear();
        match r.read_line(&mut line) {
            Ok(0) => break,
            Ok(_) => {}
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue;
            }
            Err(e) => return Err(io("read an event")(e)),
        }
        // Chunk-size lines of the chunked encoding are neither `event:` nor `data:`.
        let l = line.trim();
        if let Some(n) = l.strip_prefix("event:") {
            name = n.trim().to_string();
        } else if let Some(d) = l.strip_prefix("data:")
            && name == event
            && let Ok(v) = serde_json::from_str::<serde_json::Value>(d.trim())
            && accept(&v)
        {
            return Ok(v);
        }
    }
    Err(Error::Process(format!(
        "no {event:?} event accepted on {path} within {timeout:?}"
    )))
}
