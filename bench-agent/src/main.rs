//! `flapfarm-bench-agent`: the process beside the force rig (`serve`), and the
//! operator's client of it (`jobs`, `show`, `built`, `mounted`, `start`, `abort`, ...).
//! The work is in the library; see [`bench_agent::cli`].

use clap::Parser;

#[tokio::main]
async fn main() {
    let cli = bench_agent::cli::Cli::parse();
    // An operator command piped into `head` ends quietly (the default SIGPIPE action)
    // instead of panicking in `println!`; the agent itself keeps SIGPIPE ignored.
    if !cli.serves() {
        sigpipe::reset();
    }
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let code = bench_agent::cli::run(cli).await;
    std::process::exit(code);
}
