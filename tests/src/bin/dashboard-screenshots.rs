//! `dashboard-screenshots URL OUT_DIR [TOKEN_FILE]`: open every page of a running
//! dashboard in headless Chromium and write `campaigns.png`, `campaign.png` (the newest
//! campaign, its first front point's card open), `transfers.png` (the newest campaign
//! with transfers of evolved designs, else the newest), `workers.png` and `bench.png` into `OUT_DIR`, to
//! look at before calling a change to the pages done.
//!
//! `cargo run -p flapfarm-tests --bin dashboard-screenshots -- http://127.0.0.1:8080 shots`

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use flapfarm_tests::browser::{Browser, chromium_binary};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(url), Some(out)) = (args.first(), args.get(1)) else {
        eprintln!("usage: dashboard-screenshots URL OUT_DIR [TOKEN_FILE]");
        return ExitCode::from(2);
    };
    match shoot(url.trim_end_matches('/'), &PathBuf::from(out), args.get(2)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dashboard-screenshots: {e}");
            ExitCode::FAILURE
        }
    }
}

/// In the page: the id of the newest campaign with a transfer of an evolved design (the
/// first 50 listed; hand designs are listed with every campaign), or null.
const WITH_TRANSFERS: &str = "(async () => { \
    const h = { authorization: 'Bearer ' + (sessionStorage.getItem('flapfarm-token') || '') }; \
    const list = await (await fetch('/api/campaigns?limit=50', { headers: h })).json(); \
    for (const c of list.campaigns || []) { \
      const t = await (await fetch('/api/transfers?campaign=' + c.id, { headers: h })).json(); \
      if ((t.transfers || []).some(r => r.origin !== 'hand')) return c.id; } \
    return null; })()";

fn shoot(url: &str, out: &std::path::Path, token_file: Option<&String>) -> Result<(), String> {
    let chromium = chromium_binary()
        .ok_or("no Chromium binary: install Debian's `chromium` or set FLAPFARM_CHROMIUM")?;
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let mut b = Browser::launch(&chromium, 1360, 1000).map_err(|e| e.to_string())?;
    let e = |e: flapfarm_tests::Error| e.to_string();
    b.navigate(&format!("{url}/")).map_err(e)?;
    if let Some(f) = token_file {
        let token = std::fs::read_to_string(f).map_err(|err| format!("{f}: {err}"))?;
        let token = serde_json::to_string(token.trim()).map_err(|err| err.to_string())?;
        b.eval(&format!(
            "sessionStorage.setItem('flapfarm-token', {token}); location.reload(); true"
        ))
        .map_err(e)?;
        std::thread::sleep(Duration::from_millis(500));
    }
    let settle = Duration::from_millis(1500);
    std::thread::sleep(settle);
    b.screenshot(&out.join("campaigns.png")).map_err(e)?;
    let newest = b
        .eval("document.querySelector('#campaigns tr.link')?.dataset.id || ''")
        .map_err(e)?;
    if let Some(id) = newest.as_str().filter(|s| !s.is_empty()) {
        b.eval(&format!("location.hash = '#/campaign/{id}'; true"))
            .map_err(e)?;
        if b.wait_for(
            "document.querySelector('#front circle.pt')",
            Duration::from_secs(20),
        )
        .is_ok()
        {
            b.click("#front circle.pt").map_err(e)?;
        }
        std::thread::sleep(settle);
        b.screenshot(&out.join("campaign.png")).map_err(e)?;
    }
    let with_transfers = b.eval(WITH_TRANSFERS).map_err(e)?;
    let transfers = match with_transfers.as_i64() {
        Some(id) => format!("transfers/{id}"),
        None => "transfers".to_string(),
    };
    for page in [transfers.as_str(), "workers", "bench"] {
        let name = page.split('/').next().unwrap_or(page);
        b.eval(&format!("location.hash = '#/{page}'; true"))
            .map_err(e)?;
        std::thread::sleep(settle);
        b.screenshot(&out.join(format!("{name}.png"))).map_err(e)?;
    }
    println!("screenshots in {}", out.display());
    Ok(())
}
