//! `flapfarm optimize` through the real binary.

use std::process::Command;

fn flapfarm(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_flapfarm"))
        .args(args)
        .output()
        .expect("run flapfarm")
}

#[test]
fn json_output_reports_front_hypervolume_and_evaluations() {
    let out = flapfarm(&[
        "optimize",
        "--problem",
        "zdt1",
        "--pop",
        "40",
        "--generations",
        "60",
        "--seed",
        "3",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON document");
    assert_eq!(doc["evaluations"], 40 * 60);
    let front = doc["front"].as_array().expect("front");
    assert!(!front.is_empty() && front.len() <= 40);
    // Recompute the hypervolume from the printed front (2-D staircase) and compare.
    let mut pts: Vec<(f64, f64)> = front
        .iter()
        .map(|p| {
            let o = p["objectives"].as_array().unwrap();
            assert_eq!(p["variables"].as_array().unwrap().len(), 30);
            (o[0].as_f64().unwrap(), o[1].as_f64().unwrap())
        })
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut hv = 0.0;
    let mut top = 1.1;
    for (x, y) in pts {
        if y < top && x < 1.1 {
            hv += (1.1 - x) * (top - y);
            top = y;
        }
    }
    let reported = doc["hypervolume"].as_f64().unwrap();
    assert!((hv - reported).abs() < 1e-12, "{hv} vs {reported}");
    // Random ZDT1 designs have g ~ 5.5, far beyond the reference (HV 0); 2,400
    // evaluations must have made real progress.
    assert!(reported > 0.4, "{reported}");
    // Same seed, same output.
    let again = flapfarm(&[
        "optimize",
        "--problem",
        "zdt1",
        "--pop",
        "40",
        "--generations",
        "60",
        "--seed",
        "3",
        "--json",
    ]);
    assert_eq!(out.stdout, again.stdout);
}

#[test]
fn text_output_for_three_objectives() {
    let out = flapfarm(&[
        "optimize",
        "--problem",
        "dtlz2",
        "--pop",
        "20",
        "--generations",
        "10",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("200 evaluations"), "{text}");
    assert!(text.contains("hypervolume"));
    let rows = text.lines().filter(|l| !l.starts_with('#')).count();
    assert!(rows >= 1);
    assert!(!text.contains("NaN"));
}

#[test]
fn bad_arguments_get_one_clear_sentence() {
    for (args, needle) in [
        (vec!["optimize", "--problem", "zdt5"], "unknown problem"),
        (vec!["optimize", "--problem", "zdt1", "--pop", "3"], "--pop"),
        (
            vec!["optimize", "--problem", "zdt1", "--generations", "0"],
            "--generations",
        ),
    ] {
        let out = flapfarm(&args);
        assert!(!out.status.success(), "{args:?} should fail");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(out.stdout.is_empty());
    }
    // clap catches non-numbers itself.
    let out = flapfarm(&["optimize", "--problem", "zdt1", "--pop", "many"]);
    assert!(!out.status.success());
}
