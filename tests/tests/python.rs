//! The Python package's pytest suite (`python/tests`), run against the real `flapfarm`
//! binary built from this source.
//!
//! The suite starts its own coordinators on 127.0.0.1:0 and its own workers (the Rust
//! `flapfarm worker` and Python workers); this test only finds a Python environment
//! with the package installed, points the suite at the binary (`FLAPFARM_BIN`) and
//! fails with pytest's report when any Python test fails.
//!
//! The environment is `$FLAPFARM_PYTHON` (a virtual environment's `python`), else
//! `target/pyvenv/bin/python` (what `.ci/run` makes: the distribution's `python3 -m
//! venv`, then `pip install ./python pytest grpcio-tools pyarrow`). Without one the test is
//! skipped with a message saying how to make it, except in CI (`CI` set), where a
//! missing environment is a failure: the suite must run there.

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the workspace root")
        .to_path_buf()
}

/// The cargo target directory this test runs from (`<target>/<profile>/deps/<exe>`).
fn target_dir() -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let profile = exe.parent()?.parent()?;
    Some(profile.parent()?.to_path_buf())
}

/// The Python interpreter of the environment to test with, if there is one.
fn python() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("FLAPFARM_PYTHON") {
        return Some(PathBuf::from(p));
    }
    let venv = target_dir()?.join("pyvenv/bin/python");
    venv.exists().then_some(venv)
}

/// Why `python` cannot run the suite (the package, pandas or pytest missing), if so.
fn unusable(python: &Path) -> Option<String> {
    let probe = Command::new(python)
        .args(["-c", "import flapfarm, pandas, pytest, grpc_tools"])
        .output();
    match probe {
        Err(e) => Some(format!("{} cannot be run: {e}", python.display())),
        Ok(o) if !o.status.success() => Some(format!(
            "{} lacks the package or its test dependencies: {}",
            python.display(),
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Ok(_) => None,
    }
}

/// No environment outside CI: say how to make one and skip; in CI: fail.
fn skip_or_fail(why: &str) {
    let how = "make one with `python3 -m venv target/pyvenv && target/pyvenv/bin/pip install \
               ./python pytest grpcio-tools pyarrow` (or set FLAPFARM_PYTHON)";
    if std::env::var_os("CI").is_some() {
        panic!("the Python suite must run in CI: {why}; {how}");
    }
    eprintln!("SKIPPED the Python suite: {why}; {how}");
}

#[test]
fn python_package_suite_passes_against_the_real_binaries() {
    let Some(python) = python() else {
        skip_or_fail("no Python environment");
        return;
    };
    if let Some(why) = unusable(&python) {
        skip_or_fail(&why);
        return;
    }
    let flapfarm = flapfarm_tests::binary("flapfarm");
    let out = Command::new(&python)
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "python/tests",
        ])
        .current_dir(repo())
        .env("FLAPFARM_BIN", &flapfarm)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .output()
        .expect("pytest starts");
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{report}");
    assert!(
        out.status.success(),
        "the Python suite failed ({}):\n{report}",
        out.status
    );
    assert!(report.contains(" passed"), "pytest ran no test:\n{report}");
}
