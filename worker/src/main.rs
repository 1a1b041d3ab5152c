//! `flapfarm-worker`: the simulation worker process (the farm issue builds it: register,
//! lease, simulate, report, heartbeat, reconnect). Today it only reports its versions.

use clap::Parser;

/// flapfarm simulation worker.
#[derive(Debug, Parser)]
#[command(name = "flapfarm-worker", version, about)]
struct Cli {}

fn main() {
    let _cli = Cli::parse();
    println!(
        "flapfarm-worker {} (protocol v{}); the farm is not built yet",
        env!("CARGO_PKG_VERSION"),
        flapfarm_proto::PROTOCOL_VERSION
    );
}
