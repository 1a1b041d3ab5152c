//! The calibration loop with the real binary and the emulated rig's own physics:
//! `flapfarm run` measures a small campaign's picks and the hand designs, `flapfarm
//! calibrate` fits and stores a profile from those transfers (stroke amplitudes read from
//! the archived recordings) and prints it with the leave-one-out table, `flapfarm sim
//! --profile` simulates under it, and a campaign with `[problem.sim] profile = ID` runs on
//! it with its own simulator version. An unknown profile is refused with one sentence.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn flapfarm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_flapfarm"))
        .args(args)
        .output()
        .expect("run flapfarm")
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "flapfarm failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// examples/paper.toml with 8 wings × 2 generations, 3 picks plus the hand designs,
/// 2 measured cycles, written into `dir` with the hand-design paths made absolute.
fn paper_config(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(repo().join("examples/paper.toml")).expect("paper.toml");
    let body = text.split("\n[transfers]").next().expect("body");
    let body = body
        .replace("population_size = 100", "population_size = 8")
        .replace("generations = 200", "generations = 2");
    let wings = repo().join("examples/wings");
    let hand = ["min", "cd-a", "cd-b"]
        .map(|n| {
            format!(
                "{:?}",
                wings.join(format!("{n}.json")).display().to_string()
            )
        })
        .join(", ");
    let path = dir.join("paper.toml");
    std::fs::write(
        &path,
        format!("{body}\n[transfers]\nk = 3\ncycles = 2\nhand = [{hand}]\n"),
    )
    .expect("write config");
    path
}

fn query(db: &str, sql: &str) -> Value {
    let out = flapfarm(&["query", "--format", "json", "--db", db, sql]);
    serde_json::from_str(&ok(&out)).expect("JSON rows")
}

#[test]
fn calibrate_stores_a_profile_that_sim_and_campaigns_use() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("store.db").display().to_string();
    let cfg = paper_config(dir.path());
    let out_dir = dir.path().join("out").display().to_string();
    let run = ok(&flapfarm(&[
        "run",
        cfg.to_str().expect("path"),
        "--workers",
        "1",
        "--db",
        &db,
        "--out",
        &out_dir,
        "--json",
    ]));
    let summary: Value = serde_json::from_str(run.lines().last().expect("a line")).expect("JSON");
    let campaign = summary["campaign_id"]
        .as_i64()
        .expect("campaign id")
        .to_string();
    let measured = query(
        &db,
        "SELECT COUNT(*) AS n FROM transfers WHERE status = 'measured'",
    );
    let n = measured[0]["n"].as_i64().expect("count");
    assert!(n >= 5, "picks and hand designs measured: {n}");

    // calibrate: a stored profile with finite uncertainty and one LOO row per transfer.
    let cal: Value = serde_json::from_str(&ok(&flapfarm(&[
        "calibrate",
        "--campaign",
        &campaign,
        "--name",
        "emulated",
        "--db",
        &db,
        "--json",
    ])))
    .expect("calibrate JSON");
    let id = cal["profile_id"].as_i64().expect("stored");
    assert_eq!(cal["version"], 1);
    let c = &cal["calibration"];
    assert_eq!(c["transfers"].as_array().expect("ids").len() as i64, n);
    assert_eq!(c["loo"].as_array().expect("loo").len() as i64, n);
    assert_eq!(
        c["with_amplitude"].as_i64(),
        Some(n),
        "every recording is on this host: {cal}"
    );
    for e in c["estimates"].as_array().expect("estimates") {
        let (v, sd) = (
            e["value"].as_f64().expect("v"),
            e["sd"].as_f64().expect("sd"),
        );
        assert!(v > 0.0 && sd.is_finite() && sd >= 0.0, "{e}");
    }
    // The recordings pin the stroke gain: a tight estimate near the command.
    let gain = c["estimates"][0]["value"].as_f64().expect("gain");
    let gain_sd = c["estimates"][0]["sd"].as_f64().expect("sd");
    assert!(
        (0.8..1.2).contains(&gain) && gain_sd < 0.05,
        "stroke gain {gain} ± {gain_sd}"
    );
    let rows = query(
        &db,
        &format!("SELECT name, version, stroke_gain FROM sim_profiles WHERE profile_id = {id}"),
    );
    assert_eq!(rows[0]["name"], "emulated");
    assert_eq!(rows[0]["stroke_gain"].as_f64(), Some(gain));

    // The readable output: parameters ± sd and the leave-one-out table; version 2.
    let text = ok(&flapfarm(&[
        "calibrate",
        "--campaign",
        &campaign,
        "--name",
        "emulated",
        "--db",
        &db,
        "--no-loo",
    ]));
    eprintln!("{text}");
    assert!(text.contains("(emulated v2)"), "{text}");
    assert!(text.contains("| stroke_gain | "), "{text}");

    // sim --profile: the profile's factors, and a different lift than without.
    let wing = repo().join("examples/wings/cd-b.json");
    let wing = wing.to_str().expect("path");
    let plain: Value =
        serde_json::from_str(&ok(&flapfarm(&["sim", wing, "--json"]))).expect("sim JSON");
    let profiled: Value = serde_json::from_str(&ok(&flapfarm(&[
        "sim",
        wing,
        "--json",
        "--profile",
        &id.to_string(),
        "--db",
        &db,
    ])))
    .expect("sim JSON");
    assert_eq!(profiled["profile"]["id"].as_i64(), Some(id));
    assert_ne!(plain["mean_lift_n"], profiled["mean_lift_n"]);
    assert_ne!(plain["config_hash"], profiled["config_hash"]);
    let by_name: Value = serde_json::from_str(&ok(&flapfarm(&[
        "sim",
        wing,
        "--json",
        "--profile",
        "emulated",
        "--db",
        &db,
    ])))
    .expect("sim JSON");
    assert_ne!(
        by_name["profile"]["id"].as_i64(),
        Some(id),
        "the latest version"
    );

    // A campaign on the profile: its sim version names it, its stored config holds the
    // numbers.
    let profiled_cfg = dir.path().join("profiled.toml");
    std::fs::write(
        &profiled_cfg,
        format!(
            "name = \"on-profile\"\nseed = 3\n[problem]\ntype = \"wing\"\n[problem.sim]\n\
             dt_s = 0.002\nwarmup_cycles = 2\ncycles = 2\nprofile = {id}\n[nsga]\n\
             population_size = 4\ngenerations = 1\n"
        ),
    )
    .expect("write");
    let p = profiled_cfg.to_str().expect("path");
    ok(&flapfarm(&[
        "run",
        p,
        "--in-process",
        "--db",
        &db,
        "--out",
        &out_dir,
        "--json",
    ]));
    let rows = query(
        &db,
        "SELECT sim_version, config_toml FROM campaigns WHERE name = 'on-profile'",
    );
    let version = rows[0]["sim_version"].as_str().expect("version");
    assert!(version.ends_with(&format!("+profile-{id}")), "{version}");
    assert!(
        rows[0]["config_toml"]
            .as_str()
            .expect("toml")
            .contains("stroke_gain"),
        "{rows}"
    );

    // An unknown profile: one sentence, a failing exit, nothing run.
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        std::fs::read_to_string(&profiled_cfg)
            .expect("read")
            .replace(&format!("profile = {id}"), "profile = 999")
            .replace("on-profile", "bad-profile"),
    )
    .expect("write");
    let out = flapfarm(&[
        "run",
        bad.to_str().expect("path"),
        "--in-process",
        "--db",
        &db,
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no simulator profile 999"), "{err}");
}
