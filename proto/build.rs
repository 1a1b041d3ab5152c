//! Compiles `proto/flapfarm/v1/*.proto` with tonic-prost-build and the vendored
//! `protoc`, so a fresh machine needs no system protoc.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // The vendored protoc is handed to the builder directly (no PROTOC env var).
    let protoc = protoc_bin_vendored::protoc_bin_path()?;
    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    let root = PathBuf::from("proto");
    let mut files = Vec::new();
    for entry in std::fs::read_dir(root.join("flapfarm/v1"))? {
        let path = entry?.path();
        if path.extension().is_some_and(|e| e == "proto") {
            println!("cargo:rerun-if-changed={}", path.display());
            files.push(path);
        }
    }
    files.sort();
    println!("cargo:rerun-if-changed=proto");
    let mut config = tonic_prost_build::Config::new();
    config.protoc_executable(protoc);
    tonic_prost_build::configure()
        .file_descriptor_set_path(out_dir.join("flapfarm_descriptor.bin"))
        .compile_with_config(config, &files, &[root])?;
    Ok(())
}
