//! Headless Chromium driven over the DevTools protocol, for the dashboard's browser
//! tests and its screenshot command.
//!
//! The protocol is JSON-RPC over one websocket per page: [`Browser::launch`] starts
//! `chromium --headless --remote-debugging-port=0` (stderr names the port), finds the
//! page target through `/json/list`, and connects to it; [`Browser::call`] sends one
//! command and waits for its answer, skipping the events in between. On top:
//! navigate, evaluate JavaScript (awaiting promises), wait for a condition, click,
//! screenshot.
//!
//! [`chromium_binary`] finds the browser (`$FLAPFARM_CHROMIUM`, else `chromium`,
//! `chromium-browser`, `google-chrome` on `PATH`); tests skip with a message when there
//! is none. `.ci/run` installs Debian's `chromium`, so in CI they run.

use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use base64::Engine as _;
use serde_json::{Value, json};
use tungstenite::{Message, WebSocket};

use crate::process::Proc;
use crate::{Error, Result, http};

/// The Chromium executable to use, if any.
pub fn chromium_binary() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("FLAPFARM_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    [
        "chromium",
        "chromium-browser",
        "google-chrome",
        "google-chrome-stable",
    ]
    .iter()
    .flat_map(|name| std::env::split_paths(&path).map(move |d| d.join(name)))
    .find(|p| p.is_file())
}

/// A headless browser with one page, killed on drop.
pub struct Browser {
    _proc: Proc,
    _profile: tempfile::TempDir,
    ws: WebSocket<TcpStream>,
    next_id: u64,
}

fn cdp_err(what: impl std::fmt::Display) -> Error {
    Error::Process(format!("DevTools: {what}"))
}

impl Browser {
    /// Start `chromium` headless with a `width`×`height` window and connect to its page.
    pub fn launch(chromium: &Path, width: u32, height: u32) -> Result<Browser> {
        let profile = tempfile::tempdir().map_err(|source| Error::Io {
            what: "create a browser profile directory".into(),
            source,
        })?;
        let mut cmd = Command::new(chromium);
        cmd.args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--no-default-browser-check",
            "--hide-scrollbars",
            "--remote-debugging-address=127.0.0.1",
            "--remote-debugging-port=0",
            &format!("--window-size={width},{height}"),
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg("about:blank");
        let proc = Proc::spawn("chromium", cmd)?;
        let port = devtools_port(&proc, Duration::from_secs(30))?;
        let page = page_socket(port, Duration::from_secs(15))?;
        let (ws, _) = tungstenite::client::client(page.as_str(), connect(port)?)
            .map_err(|e| cdp_err(format!("websocket handshake with {page}: {e}")))?;
        let mut b = Browser {
            _proc: proc,
            _profile: profile,
            ws,
            next_id: 0,
        };
        b.call("Page.enable", json!({}))?;
        b.call("Runtime.enable", json!({}))?;
        Ok(b)
    }

    /// Send `method` with `params` and return its result.
    pub fn call(&mut self, method: &str, params: Value) -> Result<Value> {
        self.next_id += 1;
        let id = self.next_id;
        let msg = json!({ "id": id, "method": method, "params": params }).to_string();
        self.ws
            .send(Message::text(msg))
            .map_err(|e| cdp_err(format!("send {method}: {e}")))?;
        loop {
            let m = self
                .ws
                .read()
                .map_err(|e| cdp_err(format!("read the answer to {method}: {e}")))?;
            let Message::Text(text) = m else { continue };
            let v: Value = serde_json::from_str(text.as_str()).map_err(cdp_err)?;
            if v["id"].as_u64() != Some(id) {
                continue; // an event
            }
            if let Some(e) = v.get("error") {
                return Err(cdp_err(format!("{method}: {e}")));
            }
            return Ok(v["result"].clone());
        }
    }

    /// Load `url` and wait until its document is complete.
    pub fn navigate(&mut self, url: &str) -> Result<()> {
        self.call("Page.navigate", json!({ "url": url }))?;
        self.wait_for(
            "document.readyState === 'complete'",
            Duration::from_secs(20),
        )?;
        Ok(())
    }

    /// Evaluate `expression` in the page (awaiting a promise) and return its value.
    pub fn eval(&mut self, expression: &str) -> Result<Value> {
        let r = self.call(
            "Runtime.evaluate",
            json!({ "expression": expression, "returnByValue": true, "awaitPromise": true }),
        )?;
        if let Some(e) = r.get("exceptionDetails") {
            return Err(cdp_err(format!("{expression}: {e}")));
        }
        Ok(r["result"]["value"].clone())
    }

    /// Evaluate `expression` every 100 ms until it is truthy; its value.
    pub fn wait_for(&mut self, expression: &str, timeout: Duration) -> Result<Value> {
        let deadline = Instant::now() + timeout;
        loop {
            let v = self.eval(expression)?;
            let truthy =
                !matches!(&v, Value::Null | Value::Bool(false)) && v != json!(0) && v != json!("");
            if truthy {
                return Ok(v);
            }
            if Instant::now() > deadline {
                return Err(cdp_err(format!(
                    "`{expression}` was still {v} after {timeout:?}"
                )));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Click the first element matching `selector` (a DOM click event).
    pub fn click(&mut self, selector: &str) -> Result<()> {
        let sel = serde_json::to_string(selector).map_err(cdp_err)?;
        let found = self.eval(&format!(
            "(() => {{ const e = document.querySelector({sel}); if (!e) return false; \
             e.dispatchEvent(new MouseEvent('click', {{ bubbles: true }})); return true; }})()"
        ))?;
        if found != json!(true) {
            return Err(cdp_err(format!("no element matches {selector}")));
        }
        Ok(())
    }

    /// Write a PNG of the whole page to `path`.
    pub fn screenshot(&mut self, path: &Path) -> Result<()> {
        let r = self.call(
            "Page.captureScreenshot",
            json!({ "format": "png", "captureBeyondViewport": true }),
        )?;
        let data = r["data"]
            .as_str()
            .ok_or_else(|| cdp_err("no screenshot data"))?;
        let png = base64::engine::general_purpose::STANDARD
            .decode(data)
            .map_err(cdp_err)?;
        std::fs::write(path, png).map_err(|source| Error::Io {
            what: format!("write {}", path.display()),
            source,
        })
    }
}

fn connect(port: u16) -> Result<TcpStream> {
    TcpStream::connect(("127.0.0.1", port)).map_err(|source| Error::Io {
        what: format!("connect to DevTools on port {port}"),
        source,
    })
}

/// The port of `DevTools listening on ws://127.0.0.1:PORT/...` on Chromium's stderr.
fn devtools_port(proc: &Proc, timeout: Duration) -> Result<u16> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        let err = proc.stderr_all();
        if let Some(rest) = err.split("DevTools listening on ws://").nth(1) {
            let port = rest
                .split('/')
                .next()
                .and_then(|hp| hp.rsplit(':').next())
                .and_then(|p| p.parse().ok());
            if let Some(p) = port {
                return Ok(p);
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Err(Error::Process(format!(
        "chromium announced no DevTools port within {timeout:?}; stderr:\n{}",
        proc.stderr_tail()
    )))
}

/// The websocket URL of the browser's page target.
fn page_socket(port: u16, timeout: Duration) -> Result<String> {
    let addr = SocketAddr::from(([127, 0, 0, 1], port));
    let deadline = Instant::now() + timeout;
    loop {
        if let Ok(r) = http::get(addr, "/json/list", None)
            && let Ok(Value::Array(targets)) = serde_json::from_str::<Value>(&r.body)
            && let Some(url) = targets
                .iter()
                .find(|t| t["type"] == "page")
                .and_then(|t| t["webSocketDebuggerUrl"].as_str())
        {
            return Ok(url.to_string());
        }
        if Instant::now() > deadline {
            return Err(cdp_err("no page target"));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}
