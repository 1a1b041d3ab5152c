//! # flapfarm-proto — the wire types
//!
//! The `flapfarm.v1` protobuf package compiled by tonic/prost (see `build.rs`), the
//! protocol version checked at registration, and the wire ↔ domain conversions, written
//! once here beside the wire types (`From` for domain → wire, `TryFrom` for wire →
//! domain, whose failures are typed [`ConvertError`]s that servers map to
//! `INVALID_ARGUMENT`).
//!
//! Nothing else lives here: what processes share at the transport (security, the
//! server builder, backoff, telemetry) is `flapfarm-rpc`.

pub mod bench;
pub mod convert;

/// The generated `flapfarm.v1` package.
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod v1 {
    tonic::include_proto!("flapfarm.v1");
}

/// Encoded file descriptor set of every `flapfarm.v1` file, for gRPC reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("flapfarm_descriptor");

/// Version of the worker/coordinator protocol; a mismatch at registration is refused
/// with `FAILED_PRECONDITION`.
pub const PROTOCOL_VERSION: u32 = 2;

pub use convert::ConvertError;
