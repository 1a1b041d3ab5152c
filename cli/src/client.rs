//! Dialling a flapfarm server (coordinator or bench-agent) from a client command: TLS
//! for `https://` and the bearer token from [`ClientSecurityArgs`], the one way every
//! `flapfarm` client subcommand connects.

use std::time::Duration;

use anyhow::Context as _;
use flapfarm_rpc::security::{ClientSecurity, ClientSecurityArgs, TokenInterceptor};
use tonic::transport::Channel;

/// How long a client waits for the connection itself.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

/// A channel to the `what` (e.g. "coordinator") at `url` (`http://HOST:PORT`, or
/// `https://` with `security.tls_ca`), and the interceptor sending the token `security`
/// names (else `$FLAPFARM_TOKEN`).
pub async fn dial(
    url: &str,
    security: &ClientSecurityArgs,
    what: &str,
) -> anyhow::Result<(Channel, TokenInterceptor)> {
    let security = ClientSecurity::load(security, url)
        .with_context(|| format!("the TLS/token settings for the {what} at {url}"))?;
    let endpoint = security
        .endpoint(url)
        .with_context(|| format!("{url} is not a gRPC address (expected http://HOST:PORT)"))?
        .connect_timeout(CONNECT_TIMEOUT);
    let token = security.interceptor().context("the bearer token")?;
    let channel = endpoint
        .connect()
        .await
        .with_context(|| format!("cannot reach the {what} at {url}"))?;
    Ok((channel, token))
}
