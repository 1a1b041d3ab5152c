//! Roles, the caller's identity, and the method → role tables.
//!
//! A token carries one or more roles; each gRPC method needs exactly one (or none:
//! health and reflection are open). `admin` holds every role. A method missing from a
//! table is refused (deny by default), so a new rpc cannot be served unprotected by
//! accident; `tests/tests/security.rs` checks every rpc of the protos is listed.

use std::fmt;

use serde::Deserialize;

/// What a token may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Simulation workers: register, lease, report, heartbeat, drain; the bench-agent
    /// delivering transfers (`TransferService.RecordTransfer`).
    Worker,
    /// Submit and cancel campaigns; submit and cancel bench jobs.
    Submitter,
    /// The rig's operator steps on the bench-agent (built, mounted, start, abort, remeasure).
    Operator,
    /// Read-only calls: campaigns, fronts, progress streams, SQL queries, transfers, jobs.
    Reader,
    /// Every role (for an administrator's own token; prefer specific roles).
    Admin,
}

impl Role {
    /// Every role, for messages.
    pub const ALL: [Role; 5] = [
        Role::Worker,
        Role::Submitter,
        Role::Operator,
        Role::Reader,
        Role::Admin,
    ];

    /// The name used in token files and messages.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Worker => "worker",
            Role::Submitter => "submitter",
            Role::Operator => "operator",
            Role::Reader => "reader",
            Role::Admin => "admin",
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Who is calling, as the auth layer established it; in every request's extensions.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Caller {
    /// The token's name from the token store, or `anonymous` on a server without tokens.
    pub name: String,
    /// The role the call was allowed under (`None`: an open method, or no tokens).
    pub role: Option<Role>,
}

impl Caller {
    /// The caller on a server without a token store.
    pub fn anonymous() -> Caller {
        Caller {
            name: "anonymous".to_string(),
            role: None,
        }
    }

    /// How the caller is written in the event log: `name` or `name/role`.
    pub fn actor(&self) -> String {
        match self.role {
            Some(r) => format!("{}/{}", self.name, r),
            None => self.name.clone(),
        }
    }
}

/// The caller of a request (set by the auth layer); `anonymous` if the layer is absent.
pub fn caller<T>(request: &tonic::Request<T>) -> Caller {
    request
        .extensions()
        .get::<Caller>()
        .cloned()
        .unwrap_or_else(Caller::anonymous)
}

/// What a method needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Anyone, without a token (health, reflection).
    Open,
    /// A token holding this role (or `admin`).
    Role(Role),
}

/// A server's method table: `(path, access)` where `path` is a full method path
/// (`/pkg.Service/Method`) or a service prefix ending in `/` (`/pkg.Service/`). An
/// exact path wins over its service prefix.
#[derive(Debug)]
pub struct AccessTable(pub &'static [(&'static str, Access)]);

impl AccessTable {
    /// What `path` needs; `None` if the table does not list it (refused).
    pub fn lookup(&self, path: &str) -> Option<Access> {
        if let Some((_, a)) = self.0.iter().find(|(p, _)| *p == path) {
            return Some(*a);
        }
        let service = path.rfind('/').map(|i| &path[..=i])?;
        self.0
            .iter()
            .find(|(p, _)| p.ends_with('/') && *p == service)
            .map(|(_, a)| *a)
    }

    /// The entries, for documentation and tests.
    pub fn entries(&self) -> &'static [(&'static str, Access)] {
        self.0
    }
}

const OPEN: [(&str, Access); 3] = [
    ("/grpc.health.v1.Health/", Access::Open),
    ("/grpc.reflection.v1.ServerReflection/", Access::Open),
    ("/grpc.reflection.v1alpha.ServerReflection/", Access::Open),
];

/// The coordinator's table: WorkerService → worker; SubmitCampaign, CancelCampaign,
/// ExtendCampaign, ForkCampaign and ResumeCampaign (each starts or stops work) → submitter; the rest of CampaignService and QueryService → reader;
/// TransferService.RecordTransfer → worker (the bench-agent delivers with a worker
/// token), ListTransfers → reader.
pub static COORDINATOR_ACCESS: AccessTable = AccessTable(&[
    OPEN[0],
    OPEN[1],
    OPEN[2],
    ("/flapfarm.v1.WorkerService/", Access::Role(Role::Worker)),
    (
        "/flapfarm.v1.CampaignService/SubmitCampaign",
        Access::Role(Role::Submitter),
    ),
    (
        "/flapfarm.v1.CampaignService/CancelCampaign",
        Access::Role(Role::Submitter),
    ),
    (
        "/flapfarm.v1.CampaignService/ExtendCampaign",
        Access::Role(Role::Submitter),
    ),
    (
        "/flapfarm.v1.CampaignService/ForkCampaign",
        Access::Role(Role::Submitter),
    ),
    (
        "/flapfarm.v1.CampaignService/ResumeCampaign",
        Access::Role(Role::Submitter),
    ),
    ("/flapfarm.v1.CampaignService/", Access::Role(Role::Reader)),
    ("/flapfarm.v1.QueryService/", Access::Role(Role::Reader)),
    (
        "/flapfarm.v1.TransferService/RecordTransfer",
        Access::Role(Role::Worker),
    ),
    ("/flapfarm.v1.TransferService/", Access::Role(Role::Reader)),
]);

/// The bench-agent's table: SubmitJob and CancelJob → submitter; OperatorStep →
/// operator; the rest of BenchService → reader.
pub static BENCH_AGENT_ACCESS: AccessTable = AccessTable(&[
    OPEN[0],
    OPEN[1],
    OPEN[2],
    (
        "/flapfarm.v1.BenchService/SubmitJob",
        Access::Role(Role::Submitter),
    ),
    (
        "/flapfarm.v1.BenchService/CancelJob",
        Access::Role(Role::Submitter),
    ),
    (
        "/flapfarm.v1.BenchService/OperatorStep",
        Access::Role(Role::Operator),
    ),
    ("/flapfarm.v1.BenchService/", Access::Role(Role::Reader)),
]);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_paths_win_over_service_prefixes_and_unknown_paths_are_unlisted() {
        let t = &COORDINATOR_ACCESS;
        assert_eq!(
            t.lookup("/flapfarm.v1.CampaignService/SubmitCampaign"),
            Some(Access::Role(Role::Submitter))
        );
        assert_eq!(
            t.lookup("/flapfarm.v1.CampaignService/GetFront"),
            Some(Access::Role(Role::Reader))
        );
        assert_eq!(
            t.lookup("/flapfarm.v1.WorkerService/Lease"),
            Some(Access::Role(Role::Worker))
        );
        assert_eq!(t.lookup("/grpc.health.v1.Health/Check"), Some(Access::Open));
        assert_eq!(t.lookup("/flapfarm.v1.Secret/Thing"), None);
        assert_eq!(t.lookup("no-slash"), None);
        assert_eq!(
            BENCH_AGENT_ACCESS.lookup("/flapfarm.v1.BenchService/OperatorStep"),
            Some(Access::Role(Role::Operator))
        );
    }

    #[test]
    fn actor_names_the_role() {
        let c = Caller {
            name: "alice".into(),
            role: Some(Role::Submitter),
        };
        assert_eq!(c.actor(), "alice/submitter");
        assert_eq!(Caller::anonymous().actor(), "anonymous");
    }
}
