//! Helpers for the end-to-end tests in `tests/tests/`: locating the workspace's built
//! binaries and running them.

use std::path::PathBuf;

/// Path of a workspace binary built by `cargo test` (target/<profile>/<name>).
///
/// Cargo builds every workspace binary before running integration tests of a package
/// that depends on them only when asked; `.ci/run` builds them first with
/// `cargo build --workspace --bins`.
pub fn binary(name: &str) -> PathBuf {
    let mut dir = std::env::current_exe().expect("test executable path");
    dir.pop(); // deps/
    if dir.ends_with("deps") {
        dir.pop();
    }
    dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX))
}
