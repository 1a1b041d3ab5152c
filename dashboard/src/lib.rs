//! # dashboard — flapfarm's live web view
//!
//! One HTTP server, served by `flapfarm dashboard` over any store (read-only) or by the
//! coordinator on its metrics port, with five pages: campaigns, a campaign (live
//! progress, hypervolume per generation, the front coloured by C_MS, design cards),
//! transfers (Table II, STR against C_MS with the fit and its band), workers, and the
//! bench (agents, jobs, operator steps).
//!
//! # Layout
//!
//! | module | what it is for |
//! | --- | --- |
//! | [`access`] | roles and tokens (reader for reads, operator for steps), through flapfarm-rpc |
//! | [`config`] | the config file: listen, db, agents, `[security]` |
//! | [`campaigns`] | campaigns, progress, hypervolume, fronts, the evaluation feed |
//! | [`design`] | a design's card, its time series computed on demand, its build sheet |
//! | [`transfers`] | transfers, Table II, the gap fit and its band |
//! | [`farm`] | workers and what they are doing; their leases, from the coordinator |
//! | [`bench`] | bench-agents over gRPC: rig state, jobs, operator steps, submitting a design |
//! | [`live`] | server-sent events: a campaign's progress, the campaigns list |
//! | [`assets`] | the page, its script and style, embedded in the binary |
//! | [`serve`](mod@serve) | binding, TLS, the exposure rule, graceful shutdown |
//!
//! # Why it stays fast on millions of evaluations
//!
//! No call reads a whole table: progress comes from per-generation tallies
//! ([`store::Store::campaign_overview`]), fronts and curves are per campaign and small,
//! evaluations are keyset-paged ("after (generation, index)"), and the live stream sends
//! a campaign's progress only when it changed; the page then fetches only what is new
//! (hypervolume rows after the last generation it has, the new front).

pub mod access;
pub mod assets;
pub mod bench;
pub mod campaigns;
pub mod config;
pub mod design;
mod error;
pub mod farm;
pub mod live;
pub mod serve;
pub mod transfers;

use std::sync::Arc;
use std::time::Duration;

use axum::routing::{get, post};
use flapfarm_rpc::security::TokenStore;

/// The router type [`router`] returns (axum's), for servers that merge it.
pub use axum::Router;
pub use bench::AgentLink;
pub use config::DashboardConfig;
pub use error::{Error, Result};
pub use farm::{LeaseSource, LiveFarm, LiveLease, LiveWorker};
pub use serve::{DashboardSecurity, serve};

/// What a dashboard serves from.
#[derive(Clone)]
pub struct Dashboard {
    /// The store, opened read-only.
    pub store: store::Store,
    /// The bench-agents it shows (and forwards operator steps to).
    pub agents: Vec<AgentLink>,
    /// How often the live streams look for changes. Default 1 s.
    pub live_interval: Duration,
    /// The coordinator's leases, when it serves this dashboard (`None`: a store alone).
    pub leases: Option<farm::SharedLeaseSource>,
}

impl Dashboard {
    /// A dashboard over `store` with no bench-agents.
    pub fn new(store: store::Store) -> Dashboard {
        Dashboard {
            store,
            agents: Vec::new(),
            live_interval: Duration::from_secs(1),
            leases: None,
        }
    }

    /// With these bench-agents.
    pub fn with_agents(mut self, agents: Vec<AgentLink>) -> Dashboard {
        self.agents = agents;
        self
    }

    /// With the live leases of `source` on the Workers page.
    pub fn with_leases(mut self, source: impl LeaseSource) -> Dashboard {
        self.leases = Some(Arc::new(source));
        self
    }
}

/// The shared state of the handlers.
pub type AppState = Arc<Dashboard>;

/// Every route of the dashboard, checked against `tokens` (`None`: open, as on
/// loopback). Merge it into another server's router to serve it there.
pub fn router(dashboard: Dashboard, tokens: Option<Arc<TokenStore>>) -> Router {
    let api = Router::new()
        .route("/api/campaigns", get(campaigns::list))
        .route("/api/campaigns/{id}", get(campaigns::one))
        .route(
            "/api/campaigns/{id}/hypervolume",
            get(campaigns::hypervolume),
        )
        .route("/api/campaigns/{id}/front", get(campaigns::front))
        .route(
            "/api/campaigns/{id}/evaluations",
            get(campaigns::evaluations),
        )
        .route("/api/campaigns/{id}/designs/{g}/{i}", get(design::card))
        .route(
            "/api/campaigns/{id}/designs/{g}/{i}/series",
            get(design::series),
        )
        .route(
            "/api/campaigns/{id}/designs/{g}/{i}/planform.svg",
            get(design::planform_svg),
        )
        .route("/api/live/campaigns", get(live::campaigns))
        .route("/api/live/campaigns/{id}", get(live::campaign))
        .route("/api/transfers", get(transfers::list))
        .route("/api/workers", get(farm::workers))
        .route("/api/bench", get(bench::overview))
        .route("/api/bench/{agent}/jobs", post(bench::submit))
        .route("/api/bench/{agent}/jobs/{job}/step", post(bench::step))
        .fallback(api_not_found)
        .with_state(Arc::new(dashboard));
    assets::routes()
        .merge(api)
        .layer(axum::middleware::from_fn_with_state(tokens, access::check))
}

async fn api_not_found(uri: http::Uri) -> Error {
    Error::NotFound(uri.path().to_string())
}
