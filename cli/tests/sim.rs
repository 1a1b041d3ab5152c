//! `flapfarm sim` end to end: the real binary on good and bad inputs.

use std::path::Path;
use std::process::{Command, Output};

fn flapfarm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_flapfarm"))
        .args(args)
        .output()
        .expect("the flapfarm binary runs")
}

/// A CD-B-like elastic 3-blade 250 mm wing, its twist on catalogue gauges.
fn wing_json(label: &str) -> String {
    let blade = |chord: f64| {
        format!(
            r#"{{"span_m":0.08333,"chord_m":{chord},"mass_kg":0.00035,"twist":{{"stiffness_nm_per_rad":0.0065,"damping_nms_per_rad":2e-5}},"bend":{{"stiffness_nm_per_rad":0.5,"damping_nms_per_rad":1e-4}}}}"#
        )
    };
    format!(
        r#"{{"label":"{label}","blades":[{},{},{}]}}"#,
        blade(0.08),
        blade(0.07),
        blade(0.05)
    )
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write input");
    p.to_string_lossy().into_owned()
}

fn json_lines(out: &Output) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("each stdout line is JSON"))
        .collect()
}

#[test]
fn one_wing_json_and_summary() {
    let dir = tempfile::tempdir().expect("tempdir");
    let wing = write(dir.path(), "w.json", &wing_json("B"));
    let out = flapfarm(&["sim", &wing, "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = &json_lines(&out)[0];
    let lift = v["mean_lift_n"].as_f64().expect("mean_lift_n");
    assert!(lift > 0.0 && lift.is_finite());
    for key in [
        "lift_cycle_sd_n",
        "mean_power_w",
        "peak_torque_nm",
        "peak_twist_rad",
    ] {
        assert!(v[key].as_f64().is_some_and(f64::is_finite), "{key}");
    }
    assert_eq!(v["engine"], "chain");
    assert_eq!(v["label"], "B");
    assert_eq!(v["snapped"], true);
    assert!(v["sim_version"].as_str().is_some());

    let csv = dir.path().join("s.csv");
    let csv_s = csv.to_string_lossy().into_owned();
    let out = flapfarm(&["sim", &wing, "--series", &csv_s, "--cycles", "2"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("mean lift") && text.contains(" g)"), "{text}");
    let series = std::fs::read_to_string(csv).expect("series written");
    assert!(series.starts_with("t_s,stroke_rad,lift_n"));
    assert_eq!(
        series.lines().count(),
        1 + 2 * 200,
        "two cycles of 200 steps"
    );
}

#[test]
fn jsonl_batch_keeps_order_and_reports_bad_lines() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut lines = Vec::new();
    for i in 0..6 {
        lines.push(wing_json(&format!("w{i}")));
    }
    lines[3] = r#"{"blades":[{"span_m":0.1,"chord_m":-0.05,"mass_kg":0.001}]}"#.into();
    lines[4] = "{not json".into();
    let batch = write(dir.path(), "b.jsonl", &(lines.join("\n") + "\n"));
    let out = flapfarm(&["sim", &batch, "--json"]);
    assert_eq!(out.status.code(), Some(1), "bad lines make a non-zero exit");
    let rows = json_lines(&out);
    assert_eq!(rows.len(), 6, "one line per input line");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r["line"], i as u64 + 1, "input order");
    }
    assert_eq!(rows[5]["label"], "w5");
    assert!(
        rows[3]["error"]
            .as_str()
            .expect("error")
            .contains("chord_m")
    );
    assert!(rows[4]["error"].as_str().is_some());
    // The same wing gives bit-identical results wherever it sits in the batch.
    assert_eq!(rows[0]["mean_lift_n"], rows[5]["mean_lift_n"]);
}

#[test]
fn bad_inputs_fail_with_one_sentence() {
    let dir = tempfile::tempdir().expect("tempdir");
    let wing = write(dir.path(), "w.json", &wing_json("B"));
    let missing = dir.path().join("nope.json").to_string_lossy().into_owned();
    let nan = write(
        dir.path(),
        "nan.json",
        r#"{"blades":[{"span_m":0.1,"chord_m":0.05,"mass_kg":NaN}]}"#,
    );
    let zero = write(dir.path(), "zero.json", r#"{"blades":[]}"#);
    for args in [
        vec!["sim", missing.as_str()],
        vec!["sim", nan.as_str()],
        vec!["sim", zero.as_str()],
        vec!["sim", wing.as_str(), "--engine", "bullet"],
        vec!["sim", wing.as_str(), "--stroke", "square:5hz"],
        vec!["sim", wing.as_str(), "--dt-ms", "-1"],
        vec!["sim", wing.as_str(), "--cycles", "0"],
    ] {
        let out = flapfarm(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} should fail");
        assert!(err.contains("error"), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(!String::from_utf8_lossy(&out.stdout).contains("NaN"));
    }
}
