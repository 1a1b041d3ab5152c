//! `flapfarm dashboard [--db URL] [--listen 127.0.0.1:8080] [--agent URL]...`: the live
//! web dashboard over a store, read-only (SQLite or PostgreSQL), with the bench-agents
//! it is given. Loopback needs nothing; any other address needs TLS and tokens from the
//! config file's `[security]` section, or `--insecure` (see the `dashboard` crate).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use dashboard::{AgentLink, Dashboard, DashboardConfig, DashboardSecurity, config::DEFAULT_LISTEN};
use flapfarm_rpc::security::ClientSecurityArgs;
use store::Store;

/// Arguments of `flapfarm dashboard`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The store: an SQLite path or `postgres://...` (opened read-only). Default
    /// `flapfarm.db`.
    #[arg(long, env = "FLAPFARM_DB", value_name = "URL")]
    pub db: Option<String>,
    /// Address to serve on (default 127.0.0.1:8080; port 0 picks a free one, printed as
    /// `flapfarm dashboard listening on ADDR`).
    #[arg(long, value_name = "ADDR")]
    pub listen: Option<String>,
    /// A bench-agent to show on the Bench page (repeat for several).
    #[arg(long = "agent", value_name = "URL")]
    pub agents: Vec<String>,
    /// Config file (TOML: listen, db, agents, [security] with tls_cert, tls_key,
    /// tokens_file, insecure).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Serve a non-loopback address without TLS or tokens.
    #[arg(long)]
    pub insecure: bool,
    /// How the dashboard calls the bench-agents (their CA, its token file).
    #[command(flatten)]
    pub agent_security: ClientSecurityArgs,
}

/// Run `flapfarm dashboard` until SIGINT/SIGTERM.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut file = match &args.config {
        Some(path) => DashboardConfig::load(path)?,
        None => DashboardConfig::default(),
    };
    file.security.insecure |= args.insecure;
    let listen = args
        .listen
        .clone()
        .or_else(|| file.listen.clone())
        .unwrap_or_else(|| DEFAULT_LISTEN.to_string());
    let db = args
        .db
        .clone()
        .or_else(|| file.db.clone())
        .unwrap_or_else(|| store::DEFAULT_URL.to_string());
    let agents: Vec<AgentLink> = file
        .agents
        .iter()
        .chain(&args.agents)
        .map(|url| AgentLink::new(url.clone(), args.agent_security.clone()))
        .collect();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    rt.block_on(async {
        let listener = tokio::net::TcpListener::bind(&listen)
            .await
            .with_context(|| format!("cannot listen on {listen}"))?;
        let addr: SocketAddr = listener.local_addr().context("cannot read the bound address")?;
        // Before the store is touched: an exposed server without protection never starts.
        let security = DashboardSecurity::load(&file.security, addr)?;
        let store = Store::open_read_only(&db)
            .await
            .with_context(|| format!("cannot open the store {}", store::redact_url(&db)))?;
        let scheme = if security.tls.is_some() { "https" } else { "http" };
        let router = dashboard::router(Dashboard::new(store).with_agents(agents), security.tokens.clone());
        flapfarm_rpc::ready::announce("dashboard", addr);
        eprintln!("flapfarm: dashboard on {scheme}://{addr}/ (store {})", store::redact_url(&db));
        tracing::info!(%addr, tls = security.tls.is_some(), tokens = security.tokens.is_some(), "dashboard serving");
        dashboard::serve(listener, router, security.tls, flapfarm_rpc::terminated()).await?;
        anyhow::Ok(())
    })?;
    Ok(ExitCode::SUCCESS)
}
