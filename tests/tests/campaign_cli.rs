//! `flapfarm campaign` against a real coordinator and workers on loopback: submit,
//! watch, list, show, front, cancel, and the two derived campaigns — `extend` (N more
//! generations of a finished campaign) and `fork` (a new campaign from one of
//! another's generations) — with the fronts they must end with:
//!
//! * a 10-generation ZDT1 campaign extended by 10 ends with the front of the same
//!   campaign asked for 20 generations from the start, bit for bit (and of the
//!   in-process run of that config);
//! * a fork with its parent's config unchanged ends with its parent's front, from a
//!   generation whose engine state is stored and from one that must be replayed;
//! * a fork with a setting changed (the seed) runs another future — its copied
//!   generations are its parent's, its front is not — and a fork of that fork with its
//!   config unchanged ends with that fork's front (the replay runs under the settings
//!   each generation was made with).

use std::process::{Command, Output};

use flapfarm_tests::campaigns::{self, expected_evaluations};
use flapfarm_tests::farm::{Farm, run_in_process, write_config};
use flapfarm_tests::store;
use flapfarm_tests::{binary, rpc::FrontBits};
use serde_json::Value;

const POP: u32 = 24;
const SEED: u64 = 11;

/// `flapfarm campaign ARGS --coordinator URL`, its output.
fn campaign(farm: &Farm, args: &[&str]) -> Output {
    Command::new(binary("flapfarm"))
        .arg("campaign")
        .args(args)
        .args(["--coordinator", &farm.coordinator.url()])
        .env_remove("FLAPFARM_TOKEN")
        .output()
        .expect("run flapfarm campaign")
}

/// Run `flapfarm campaign ARGS` expecting success; its stdout.
fn ok(farm: &Farm, args: &[&str]) -> String {
    let out = campaign(farm, args);
    assert!(
        out.status.success(),
        "flapfarm campaign {args:?} failed ({}): {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr),
        farm.logs()
    );
    String::from_utf8(out.stdout).expect("UTF-8 output")
}

/// Run `flapfarm campaign ARGS` expecting a refusal; its stderr (one sentence).
fn refused(farm: &Farm, args: &[&str]) -> String {
    let out = campaign(farm, args);
    assert!(
        !out.status.success(),
        "flapfarm campaign {args:?} should fail: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    let err = String::from_utf8(out.stderr).expect("UTF-8 output");
    assert!(
        err.starts_with("flapfarm: error: "),
        "a refusal is one sentence on stderr: {err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    err
}

/// The campaign id a creating command printed on its first line.
fn id_of(stdout: &str) -> i64 {
    stdout
        .lines()
        .next()
        .and_then(|l| l.trim().parse().ok())
        .unwrap_or_else(|| panic!("expected a campaign id first, got {stdout:?}"))
}

/// Submit `config` with `--watch`; its id once it finished.
fn submit_and_watch(farm: &Farm, dir: &std::path::Path, name: &str, config: &str) -> i64 {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, config).expect("write config");
    let path = path.display().to_string();
    let out = ok(farm, &["submit", &path, "--watch"]);
    assert!(
        out.lines().last().is_some_and(|l| l.contains("finished")),
        "{out}"
    );
    id_of(&out)
}

fn zdt1(name: &str, generations: u32) -> String {
    campaigns::zdt1(name, SEED, POP, generations)
}

/// Check campaign `id` holds exactly one ok evaluation per key of `generations`.
fn check_complete(farm: &Farm, id: i64, generations: u32) {
    let counts = farm.counts(id).expect("counts");
    assert!(
        counts.exactly_once(expected_evaluations(POP, generations)),
        "campaign {id}: {counts:?}"
    );
    assert_eq!(
        counts.generations_done,
        i64::from(generations),
        "{counts:?}"
    );
}

/// The campaign's JSON as `show --json` prints it.
fn show(farm: &Farm, id: i64) -> Value {
    serde_json::from_str(&ok(farm, &["show", &id.to_string(), "--json"])).expect("JSON")
}

#[test]
fn extend_and_fork_end_with_the_fronts_of_the_equivalent_campaigns() {
    let farm = Farm::start(2, Some(2), None).expect("farm");
    let dir = tempfile::tempdir().expect("temp dir");

    // The reference: 20 generations from the start, on the farm and in-process.
    let long = submit_and_watch(&farm, dir.path(), "long", &zdt1("zdt1-ext", 20));
    check_complete(&farm, long, 20);
    let long_front = farm.stored_front(long).expect("front");
    assert!(!long_front.is_empty());
    let in_process = run_in_process(&zdt1("zdt1-ext", 20), 2).expect("in-process run");
    assert_eq!(in_process.front, long_front, "farm vs in-process");

    // 10 generations, extended by 10.
    let short = submit_and_watch(&farm, dir.path(), "short", &zdt1("zdt1-ext", 10));
    let short_front = farm.stored_front(short).expect("front");
    assert_ne!(
        short_front, long_front,
        "10 generations must not be 20 already"
    );
    let out = ok(
        &farm,
        &[
            "extend",
            &short.to_string(),
            "--generations",
            "10",
            "--watch",
        ],
    );
    let extended = id_of(&out);
    assert_ne!(extended, short, "an extension is a new campaign");
    check_complete(&farm, extended, 20);
    assert_eq!(
        farm.stored_front(extended).expect("front"),
        long_front,
        "extend by 10 of a 10-generation campaign vs 20 generations from the start"
    );
    let info = show(&farm, extended);
    assert_eq!(info["lineage"], "extend");
    assert_eq!(info["parent_campaign_id"], short);
    assert_eq!(info["parent_generation"], 9);
    assert_eq!(info["generations_total"], 20);
    assert_eq!(info["status"], "finished");
    // The parent is left as it was.
    assert_eq!(farm.stored_front(short).expect("front"), short_front);
    assert_eq!(show(&farm, short)["generations_total"], 10);

    // Forks with the parent's config: from a generation whose engine state is stored
    // (10) and from one that is replayed from the state of generation 10 (14).
    for g in ["10", "14"] {
        let out = ok(
            &farm,
            &["fork", &long.to_string(), "--from-generation", g, "--watch"],
        );
        let fork = id_of(&out);
        check_complete(&farm, fork, 20);
        assert_eq!(
            farm.stored_front(fork).expect("front"),
            long_front,
            "an unchanged fork from generation {g} ends with its parent's front"
        );
        assert_eq!(show(&farm, fork)["lineage"], "fork");
    }

    // A fork with another seed: its history up to 12 is the parent's, its future not.
    let out = ok(
        &farm,
        &[
            "fork",
            &long.to_string(),
            "--from-generation",
            "12",
            "--set",
            "seed=99",
            "--set",
            "name=zdt1-reseeded",
            "--watch",
        ],
    );
    let reseeded = id_of(&out);
    check_complete(&farm, reseeded, 20);
    let reseeded_front = farm.stored_front(reseeded).expect("front");
    assert_ne!(reseeded_front, long_front, "another seed, another future");
    let hv = |id: i64| {
        store::query(
            &farm.db,
            &format!(
                "SELECT generation, hypervolume FROM generations WHERE campaign_id = {id} \
                 AND generation <= 12 ORDER BY generation"
            ),
        )
        .expect("query")
    };
    assert_eq!(
        hv(reseeded),
        hv(long),
        "the copied generations are the parent's"
    );
    let info = show(&farm, reseeded);
    assert_eq!(info["seed"], 99);
    assert_eq!(info["name"], "zdt1-reseeded");

    // A fork of the reseeded fork, unchanged, from a generation after the copy that is
    // replayed under the new seed: the reseeded fork's front.
    let out = ok(
        &farm,
        &[
            "fork",
            &reseeded.to_string(),
            "--from-generation",
            "16",
            "--watch",
        ],
    );
    let again = id_of(&out);
    assert_eq!(
        farm.stored_front(again).expect("front"),
        reseeded_front,
        "a fork of a fork replays under the settings its generations were made with"
    );

    // Lines for every campaign, newest first.
    let list = ok(&farm, &["list"]);
    let ids: Vec<i64> = list
        .lines()
        .skip(1)
        .filter_map(|l| l.split_whitespace().next()?.parse().ok())
        .collect();
    let mut sorted = ids.clone();
    sorted.sort_by(|a, b| b.cmp(a));
    assert_eq!(ids, sorted, "{list}");
    assert!(ids.contains(&long) && ids.contains(&again), "{list}");
    assert!(
        list.contains(&format!("(extend of {short} at generation 9)")),
        "{list}"
    );
}

#[test]
fn watch_front_and_refusals_speak_json_csv_and_one_sentence() {
    let farm = Farm::start(2, Some(2), None).expect("farm");
    let dir = tempfile::tempdir().expect("temp dir");
    let config = write_config(dir.path(), &zdt1("zdt1-cli", 6)).expect("config");
    let config = config.display().to_string();

    // submit --watch --json: the campaign, then one progress object per generation.
    let out = ok(&farm, &["submit", &config, "--watch", "--json"]);
    let lines: Vec<Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l:?}: {e}")))
        .collect();
    let id = lines[0]["campaign_id"].as_i64().expect("campaign id");
    let progress = &lines[1..];
    assert!(!progress.is_empty(), "{out}");
    let last = progress.last().expect("progress");
    assert_eq!(last["generation"], 5, "{out}");
    assert_eq!(last["generations_total"], 6);
    assert_eq!(last["status"], "finished");
    assert_eq!(last["evaluations"], 6 * u64::from(POP), "{out}");
    assert!(last["hypervolume"].as_f64().is_some(), "{out}");

    // watch of a finished campaign: where it stands, then success.
    let out = ok(&farm, &["watch", &id.to_string(), "--json"]);
    let p: Value = serde_json::from_str(out.lines().next().expect("a line")).expect("JSON");
    assert_eq!(p["status"], "finished");

    // front as CSV: one column per gene and objective, the members of GetFront.
    let csv = ok(&farm, &["front", &id.to_string(), "--format", "csv"]);
    let mut rows = csv.lines();
    let header: Vec<&str> = rows.next().expect("header").split(',').collect();
    let mut expected: Vec<String> = vec!["generation".into(), "index".into()];
    expected.extend((0..30).map(|i| format!("x{i}")));
    expected.extend(["f1".into(), "f2".into()]);
    assert_eq!(header, expected);
    let stored = farm.stored_front(id).expect("front");
    let from_csv = FrontBits::new(rows.map(|r| {
        let v: Vec<&str> = r.split(',').collect();
        let num = |s: &str| s.parse::<f64>().expect("number");
        (
            v[0].parse().expect("generation"),
            v[1].parse().expect("index"),
            v[2..32].iter().map(|s| num(s)).collect(),
            v[32..].iter().map(|s| num(s)).collect(),
        )
    }));
    assert_eq!(
        from_csv, stored,
        "front --format csv vs the store, bit for bit"
    );
    let table = ok(&farm, &["front", &id.to_string()]);
    assert!(table.contains("hypervolume"), "{table}");
    assert_eq!(table.lines().count(), stored.len() + 2, "{table}");

    // Refusals: one sentence with the coordinator's message, non-zero exit.
    let err = refused(&farm, &["show", "999"]);
    assert!(err.contains("campaign 999 not found"), "{err}");
    let err = refused(&farm, &["cancel", &id.to_string()]);
    assert!(err.contains("already completed"), "{err}");
    let err = refused(&farm, &["resume", &id.to_string()]);
    assert!(err.contains("cannot resume campaign"), "{err}");
    assert!(
        err.contains("is completed; there is nothing to resume"),
        "{err}"
    );
    let err = refused(&farm, &["extend", &id.to_string(), "--generations", "0"]);
    assert!(err.contains("generations"), "{err}");
    let err = refused(
        &farm,
        &[
            "fork",
            &id.to_string(),
            "--from-generation",
            "2",
            "--set",
            "nsga.population_size=30",
        ],
    );
    assert!(err.contains("population_size"), "{err}");
    let err = refused(&farm, &["fork", &id.to_string(), "--from-generation", "9"]);
    assert!(err.contains("has not completed generation 9"), "{err}");
    let err = refused(
        &farm,
        &[
            "fork",
            &id.to_string(),
            "--from-generation",
            "2",
            "--set",
            "problem.name=zdt2",
        ],
    );
    assert!(err.contains("problem"), "{err}");
    let err = refused(
        &farm,
        &[
            "fork",
            &id.to_string(),
            "--from-generation",
            "2",
            "--set",
            "seed",
        ],
    );
    assert!(err.contains("key=value"), "{err}");
    let missing = dir.path().join("missing.toml").display().to_string();
    let err = refused(&farm, &["submit", &missing]);
    assert!(err.contains("cannot read"), "{err}");

    // A running campaign cannot be extended; cancel stops it, and watch says so.
    let slow = write_config(dir.path(), &zdt1("zdt1-cancel", 100_000)).expect("config");
    let out = ok(&farm, &["submit", &slow.display().to_string()]);
    let running = id_of(&out);
    let err = refused(
        &farm,
        &["extend", &running.to_string(), "--generations", "1"],
    );
    assert!(err.contains("only a finished campaign"), "{err}");
    let line = ok(&farm, &["cancel", &running.to_string()]);
    assert!(line.contains("cancelled"), "{line}");
    let err = refused(&farm, &["watch", &running.to_string()]);
    assert!(err.contains("cancelled"), "{err}");
}
