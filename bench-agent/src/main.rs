//! `flapfarm-bench-agent`: the rig-host process (the bench-agent issue builds it).
//! Today it only reports its version.

use clap::Parser;

/// flapfarm bench-agent for the force rig.
#[derive(Debug, Parser)]
#[command(name = "flapfarm-bench-agent", version, about)]
struct Cli {}

fn main() {
    let _cli = Cli::parse();
    println!(
        "flapfarm-bench-agent {} (protocol v{}); the agent is not built yet",
        env!("CARGO_PKG_VERSION"),
        flapfarm_proto::PROTOCOL_VERSION
    );
}
