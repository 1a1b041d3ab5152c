//! `deploy/` checked against the real binaries and config types.
//!
//! * every command line in compose, Kubernetes and Slurm parses with the real `flapfarm`
//!   command line (clap), environment variables turned into the flags they bind;
//! * every environment variable set for a flapfarm process is one the binaries read;
//! * every example config deserializes into the real type (`CoordinatorConfig`,
//!   `CampaignConfig`), and a campaign default fits the coordinator's limits;
//! * ports, images, Secrets, mounts and the files a config names agree across the
//!   files; the Dockerfile builds the three binaries and runs as a non-root user;
//! * `deploy/gen-secrets.sh` makes certificates and tokens a real coordinator accepts;
//! * the systemd unit's `Type=notify`/`WatchdogSec` is served: a coordinator started
//!   with `$NOTIFY_SOCKET` sends `READY=1` and watchdog pings.
//!
//! * `deploy/config/agent.toml` and `examples/bench-agent*.toml` deserialize into the
//!   real `bench_agent::config::AgentConfig` (unknown keys refused, fields validated).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Duration;

use clap::{CommandFactory, Parser};
use coordinator::config::CoordinatorConfig;
use eval::CampaignConfig;
use flapfarm_cli::{Cli, Command};
use flapfarm_rpc::security::TokenStore;
use flapfarm_rpc::security::tokens::TOKEN_ENV;
use flapfarm_tests::process::{Coordinator, CoordinatorOptions};
use serde::Deserialize;
use serde_norway::Value;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the workspace root")
        .to_path_buf()
}

fn read(rel: &str) -> String {
    let p = repo().join(rel);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
}

fn yaml_docs(rel: &str) -> Vec<Value> {
    serde_norway::Deserializer::from_str(&read(rel))
        .map(|d| Value::deserialize(d).unwrap_or_else(|e| panic!("{rel} is not YAML: {e}")))
        .filter(|v| !v.is_null())
        .collect()
}

/// `v[k1][k2]...`, panicking with the path when absent.
fn at<'a>(v: &'a Value, path: &[&str]) -> &'a Value {
    let mut cur = v;
    for (i, k) in path.iter().enumerate() {
        cur = cur
            .get(*k)
            .unwrap_or_else(|| panic!("no {} in {v:?}", path[..=i].join(".")));
    }
    cur
}

fn s(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Number(n) => n.to_string(),
        Value::Bool(b) => b.to_string(),
        other => panic!("{other:?} is not a scalar"),
    }
}

fn list(v: &Value) -> Vec<Value> {
    v.as_sequence()
        .unwrap_or_else(|| panic!("{v:?} is not a list"))
        .clone()
}

fn strings(v: &Value) -> Vec<String> {
    list(v).iter().map(s).collect()
}

fn port_of(addr: &str) -> u16 {
    addr.rsplit(':')
        .next()
        .and_then(|p| p.trim_end_matches('/').parse().ok())
        .unwrap_or_else(|| panic!("{addr:?} has no port"))
}

fn host_of(url: &str) -> String {
    let rest = url.split_once("://").map_or(url, |(_, r)| r);
    rest.rsplit_once(':')
        .map(|(h, _)| h.to_string())
        .unwrap_or_else(|| panic!("{url:?} has no host:port"))
}

/// Every clap argument of `cmd` and its subcommands: (env var, long flag, subcommand path).
fn env_bindings(
    cmd: &clap::Command,
    path: &[String],
    out: &mut Vec<(String, String, Vec<String>)>,
) {
    for a in cmd.get_arguments() {
        if let (Some(env), Some(long)) = (a.get_env(), a.get_long()) {
            out.push((
                env.to_string_lossy().into_owned(),
                long.to_string(),
                path.to_vec(),
            ));
        }
    }
    for sub in cmd.get_subcommands() {
        let mut p = path.to_vec();
        p.push(sub.get_name().to_string());
        env_bindings(sub, &p, out);
    }
}

fn bindings() -> Vec<(String, String, Vec<String>)> {
    let mut out = Vec::new();
    env_bindings(&Cli::command(), &[], &mut out);
    out
}

/// Every environment variable a flapfarm binary reads: clap's bindings, the token
/// variable the client reads itself, and the log filter.
fn known_env() -> BTreeSet<String> {
    let mut set: BTreeSet<String> = bindings().into_iter().map(|b| b.0).collect();
    set.insert(TOKEN_ENV.to_string());
    set.insert("RUST_LOG".to_string());
    set
}

/// Parse a flapfarm process's command line as the real binary would, with `env` given
/// as the flags it binds (clap reads the process environment, which a test cannot set
/// safely): `flapfarm-worker ARGS` is `flapfarm worker ARGS` (the same `WorkerArgs`).
fn parse(argv: &[String], env: &BTreeMap<String, String>) -> Cli {
    let known = known_env();
    for name in env.keys() {
        assert!(
            known.contains(name),
            "{name} is set for {argv:?} but no flapfarm binary reads it (known: {known:?})"
        );
    }
    let mut args: Vec<String> = match argv.first().map(String::as_str) {
        Some("flapfarm") => argv.to_vec(),
        Some("flapfarm-worker") => ["flapfarm", "worker"]
            .iter()
            .map(|s| s.to_string())
            .chain(argv[1..].iter().cloned())
            .collect(),
        other => panic!("{other:?} is not a flapfarm binary this test can parse"),
    };
    let sub = args.get(1).cloned().unwrap_or_default();
    for (env_name, long, path) in bindings() {
        let applies = path.is_empty() || path.first() == Some(&sub);
        let flag = format!("--{long}");
        if applies
            && let Some(v) = env.get(&env_name)
            && !args.contains(&flag)
        {
            args.push(flag);
            args.push(v.clone());
        }
    }
    Cli::try_parse_from(&args).unwrap_or_else(|e| panic!("{args:?} does not parse: {e}"))
}

fn coordinator_args(cli: &Cli) -> &flapfarm_cli::coordinator::Args {
    match &cli.command {
        Command::Coordinator(a) => a,
        other => panic!("expected `flapfarm coordinator`, got {other:?}"),
    }
}

fn worker_args(cli: &Cli) -> &worker::cli::WorkerArgs {
    match &cli.command {
        Command::Worker(a) => a,
        other => panic!("expected a worker, got {other:?}"),
    }
}

/// The uid the image runs as.
fn image_uid() -> u32 {
    let docker = read("deploy/Dockerfile");
    let user = docker
        .lines()
        .filter_map(|l| l.trim().strip_prefix("USER "))
        .next_back()
        .expect("the Dockerfile sets USER");
    user.split(':')
        .next()
        .unwrap()
        .trim()
        .parse()
        .expect("a numeric USER")
}

#[test]
fn dockerfile_builds_the_three_binaries_and_runs_unprivileged() {
    let docker = read("deploy/Dockerfile");
    let stages: Vec<&str> = docker.lines().filter(|l| l.starts_with("FROM ")).collect();
    assert!(stages.len() >= 2, "multi-stage: {stages:?}");
    // The builder is at least the workspace's rust-version.
    let ws: toml::Value = toml::from_str(&read("Cargo.toml")).unwrap();
    let rust = ws["workspace"]["package"]["rust-version"].as_str().unwrap();
    assert!(
        stages[0].contains(&format!("rust:{rust}")),
        "{} vs {rust}",
        stages[0]
    );
    let uid = image_uid();
    assert_ne!(uid, 0, "the image must not run as root");
    // Each binary is a real [[bin]] of a workspace crate, built and copied.
    let mut bins = BTreeSet::new();
    for krate in ["cli", "worker", "bench-agent"] {
        let t: toml::Value = toml::from_str(&read(&format!("{krate}/Cargo.toml"))).unwrap();
        for b in t
            .get("bin")
            .and_then(|b| b.as_array())
            .into_iter()
            .flatten()
        {
            bins.insert(b["name"].as_str().unwrap().to_string());
        }
    }
    for bin in ["flapfarm", "flapfarm-worker", "flapfarm-bench-agent"] {
        assert!(
            bins.contains(bin),
            "{bin} is not a [[bin]] of the workspace: {bins:?}"
        );
        assert!(
            docker.contains(&format!("--bin {bin}")),
            "{bin} is not built"
        );
        assert!(
            docker.contains(&format!("/out/{bin}")),
            "{bin} is not copied"
        );
    }
    // What it copies exists; it exposes every port the manifests use.
    for l in docker
        .lines()
        .filter(|l| l.starts_with("COPY ") && !l.contains("--from"))
    {
        let src = l.split_whitespace().nth(1).unwrap();
        if src != "." {
            assert!(
                repo().join(src).exists(),
                "COPY {src}: not in the repository"
            );
        }
    }
    let expose: BTreeSet<u16> = docker
        .lines()
        .filter_map(|l| l.strip_prefix("EXPOSE "))
        .flat_map(|l| l.split_whitespace().map(|p| p.parse::<u16>().unwrap()))
        .collect();
    for p in [50051, 9100, 9101, 7070] {
        assert!(expose.contains(&p), "EXPOSE lacks {p}");
    }
}

fn compose() -> Value {
    yaml_docs("deploy/compose.yaml").remove(0)
}

fn env_map(v: Option<&Value>) -> BTreeMap<String, String> {
    match v {
        None => BTreeMap::new(),
        Some(Value::Mapping(m)) => m.iter().map(|(k, v)| (s(k), s(v))).collect(),
        Some(other) => panic!("environment {other:?} should be a mapping"),
    }
}

/// `source:target[:ro]` volumes of a compose service, target → source.
fn compose_mounts(svc: &Value) -> BTreeMap<String, String> {
    svc.get("volumes")
        .map(strings)
        .unwrap_or_default()
        .iter()
        .map(|v| {
            let parts: Vec<&str> = v.split(':').collect();
            (parts[1].to_string(), parts[0].to_string())
        })
        .collect()
}

fn published(svc: &Value) -> BTreeSet<u16> {
    strings(at(svc, &["ports"]))
        .iter()
        .map(|p| port_of(p))
        .collect()
}

/// A path a process reads from a compose secret: `/run/secrets/NAME`, with NAME listed
/// for the service and defined with a file under `./secrets/` that gen-secrets.sh makes.
fn check_compose_secret(doc: &Value, svc: &Value, path: &Path, made: &BTreeSet<String>) {
    let name = path
        .strip_prefix("/run/secrets")
        .unwrap_or_else(|_| panic!("{} is not a compose secret", path.display()))
        .to_str()
        .unwrap()
        .to_string();
    assert!(
        strings(at(svc, &["secrets"])).contains(&name),
        "secret {name} not given to the service"
    );
    let file = s(at(doc, &["secrets", &name, "file"]));
    let file = file
        .strip_prefix("./secrets/")
        .expect("secrets come from ./secrets/");
    assert!(made.contains(file), "gen-secrets.sh does not make {file}");
}

/// What `deploy/gen-secrets.sh` writes, run into a temporary directory.
fn generated_secrets() -> (tempfile::TempDir, BTreeSet<String>) {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new("bash")
        .arg(repo().join("deploy/gen-secrets.sh"))
        .arg(dir.path().join("s"))
        .output()
        .expect("run bash");
    assert!(
        out.status.success(),
        "gen-secrets.sh failed (it needs openssl): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let made = std::fs::read_dir(dir.path().join("s"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    (dir, made)
}

#[test]
fn compose_services_use_the_real_commands_configs_ports_and_secrets() {
    let doc = compose();
    let (_dir, made) = generated_secrets();
    let services = at(&doc, &["services"]);
    for name in ["postgres", "coordinator", "worker", "bench-agent"] {
        assert!(services.get(name).is_some(), "no {name} service");
    }
    let coord = at(services, &["coordinator"]);
    let dockerfile = s(at(coord, &["build", "dockerfile"]));
    assert_eq!(s(at(coord, &["build", "context"])), "..");
    assert!(repo().join(&dockerfile).exists(), "{dockerfile}");
    for name in ["coordinator", "worker", "bench-agent"] {
        assert_eq!(
            s(at(services, &[name, "image"])),
            "flapfarm:latest",
            "{name}"
        );
    }

    // The coordinator: command, config file mounted from deploy/config, ports, secrets.
    let env = env_map(coord.get("environment"));
    let cli = parse(&strings(at(coord, &["command"])), &env);
    let args = coordinator_args(&cli);
    let config_path = args.config.clone().expect("--config");
    let mounts = compose_mounts(coord);
    let source = mounts
        .get(config_path.to_str().unwrap())
        .expect("the config file is mounted");
    let config = CoordinatorConfig::load(&repo().join("deploy").join(source))
        .expect("deploy/config/coordinator.toml is a coordinator config");
    let grpc_port = port_of(config.listen.as_deref().expect("listen"));
    let metrics_port = port_of(config.metrics_listen.as_deref().expect("metrics_listen"));
    assert_eq!(
        published(coord),
        BTreeSet::from([grpc_port, metrics_port]),
        "published ports"
    );
    let sec = &config.security;
    for p in [&sec.tls_cert, &sec.tls_key, &sec.tokens_file] {
        check_compose_secret(&doc, coord, p.as_deref().expect("TLS and tokens"), &made);
    }
    // The store is the postgres service, with its user and database.
    let db = args.db.clone().expect("FLAPFARM_DB");
    let pg = env_map(at(services, &["postgres"]).get("environment"));
    let user = &pg["POSTGRES_USER"];
    let database = &pg["POSTGRES_DB"];
    assert!(db.starts_with(&format!("postgres://{user}:")), "{db}");
    assert!(db.ends_with(&format!("@postgres:5432/{database}")), "{db}");
    // User SQL runs as the reader role db-setup makes before the coordinator starts.
    let setup = at(services, &["db-setup"]);
    let setup_cli = parse(
        &strings(at(setup, &["command"])),
        &env_map(setup.get("environment")),
    );
    let reader = match &setup_cli.command {
        Command::Db(flapfarm_cli::db::Command::CreateReaderRole(r)) => r,
        other => panic!("db-setup runs {other:?}"),
    };
    assert_eq!(reader.db, db, "db-setup works on the coordinator's store");
    assert!(
        reader.password.is_some(),
        "db-setup sets the reader's password"
    );
    let query_db = args.query_db.clone().expect("FLAPFARM_QUERY_DB");
    assert!(
        query_db.starts_with(&format!("postgres://{}:", reader.role)),
        "{query_db}"
    );
    assert!(
        query_db.ends_with(&format!("@postgres:5432/{database}")),
        "{query_db}"
    );
    assert_eq!(
        s(at(coord, &["depends_on", "db-setup", "condition"])),
        "service_completed_successfully"
    );

    // Workers dial the coordinator service over TLS with files from secrets.
    let worker = at(services, &["worker"]);
    let cli = parse(
        &strings(at(worker, &["command"])),
        &env_map(worker.get("environment")),
    );
    let w = worker_args(&cli);
    assert!(w.coordinator.starts_with("https://"), "{}", w.coordinator);
    assert_eq!(host_of(&w.coordinator), "coordinator");
    assert_eq!(port_of(&w.coordinator), grpc_port);
    for p in [&w.security.tls_ca, &w.security.token_file] {
        check_compose_secret(&doc, worker, p.as_deref().expect("CA and token"), &made);
    }
    assert!(w.metrics_listen.is_some());

    // The bench-agent: the command its docs give, its config mounted there.
    let agent = at(services, &["bench-agent"]);
    assert_eq!(
        strings(at(agent, &["command"])),
        [
            "flapfarm-bench-agent",
            "serve",
            "--config",
            "/etc/flapfarm/agent.toml"
        ]
    );
    let agent_env = env_map(agent.get("environment"));
    let known = known_env();
    for (k, v) in &agent_env {
        assert!(known.contains(k), "{k} is read by no flapfarm binary");
        if v.starts_with("/run/secrets/") {
            check_compose_secret(&doc, agent, Path::new(v), &made);
        }
    }
    let source = compose_mounts(agent)["/etc/flapfarm/agent.toml"].clone();
    let agent_toml: toml::Table = toml::from_str(&read(&format!("deploy/{source}"))).unwrap();
    let listen = agent_toml["listen"].as_str().unwrap();
    assert!(published(agent).contains(&port_of(listen)));
    let url = agent_toml["coordinator"].as_str().unwrap();
    assert_eq!(host_of(url), "coordinator");
    assert_eq!(port_of(url), grpc_port);
    assert_eq!(agent_toml["rig"]["kind"].as_str(), Some("emulated"));
}

/// The Kubernetes objects, by (kind, name).
fn k8s() -> BTreeMap<(String, String), Value> {
    let kust = yaml_docs("deploy/k8s/kustomization.yaml").remove(0);
    let mut out = BTreeMap::new();
    let resources = strings(at(&kust, &["resources"]));
    let on_disk: BTreeSet<String> = std::fs::read_dir(repo().join("deploy/k8s"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".yaml") && n != "kustomization.yaml")
        .collect();
    assert_eq!(
        resources.iter().cloned().collect::<BTreeSet<_>>(),
        on_disk,
        "kustomization lists every manifest"
    );
    for r in resources {
        for d in yaml_docs(&format!("deploy/k8s/{r}")) {
            let key = (s(at(&d, &["kind"])), s(at(&d, &["metadata", "name"])));
            out.insert(key, d);
        }
    }
    // The image the kustomization retags is the one the containers use.
    let image = s(at(&list(at(&kust, &["images"]))[0], &["name"]));
    for d in out.values().filter(|d| s(at(d, &["kind"])) == "Deployment") {
        for c in list(at(d, &["spec", "template", "spec", "containers"])) {
            let img = s(at(&c, &["image"]));
            assert_eq!(img.split(':').next(), Some(image.as_str()), "{img}");
        }
    }
    out
}

fn get<'a>(objs: &'a BTreeMap<(String, String), Value>, kind: &str, name: &str) -> &'a Value {
    objs.get(&(kind.to_string(), name.to_string()))
        .unwrap_or_else(|| panic!("no {kind}/{name}"))
}

/// The env of a container: plain values as given, `valueFrom` ones as a stand-in.
fn k8s_env(c: &Value) -> BTreeMap<String, String> {
    c.get("env")
        .map(list)
        .unwrap_or_default()
        .iter()
        .map(|e| {
            let v = match e.get("value") {
                Some(v) => s(v),
                None => format!("from-{}", s(at(e, &["name"])).to_lowercase()),
            };
            (s(at(e, &["name"])), v)
        })
        .collect()
}

/// Secrets the README tells the operator to create: name → keys.
fn readme_secrets() -> BTreeMap<String, BTreeSet<String>> {
    let readme = read("deploy/README.md");
    let mut out = BTreeMap::new();
    for l in readme.lines().filter(|l| l.contains(" create secret ")) {
        let words: Vec<&str> = l.split_whitespace().collect();
        let i = words.iter().position(|w| *w == "secret").unwrap();
        let (kind, name) = (words[i + 1], words[i + 2]);
        let keys: BTreeSet<String> = if kind == "tls" {
            ["tls.crt".to_string(), "tls.key".to_string()].into()
        } else {
            words
                .iter()
                .filter_map(|w| {
                    w.strip_prefix("--from-literal=")
                        .or_else(|| w.strip_prefix("--from-file="))
                })
                .map(|kv| kv.split('=').next().unwrap().to_string())
                .collect()
        };
        out.insert(name.to_string(), keys);
    }
    out
}

/// Check that `path` is a file of a Secret mounted in pod `spec` (volume of a Secret
/// the README creates, with that key).
fn check_secret_file(spec: &Value, container: &Value, path: &Path) {
    let secrets = readme_secrets();
    let mounts = list(at(container, &["volumeMounts"]));
    let m = mounts
        .iter()
        .find(|m| path.starts_with(s(at(m, &["mountPath"]))))
        .unwrap_or_else(|| panic!("{} is not under a mounted volume", path.display()));
    let key = path
        .strip_prefix(s(at(m, &["mountPath"])))
        .unwrap()
        .to_str()
        .unwrap()
        .to_string();
    let volume = list(at(spec, &["volumes"]))
        .into_iter()
        .find(|v| s(at(v, &["name"])) == s(at(m, &["name"])))
        .expect("the mount's volume");
    let secret = s(at(&volume, &["secret", "secretName"]));
    let keys = secrets
        .get(&secret)
        .unwrap_or_else(|| panic!("deploy/README.md does not create Secret {secret}"));
    assert!(
        keys.contains(&key),
        "Secret {secret} has no key {key} ({keys:?})"
    );
}

fn container_port(c: &Value, name: &str) -> u16 {
    list(at(c, &["ports"]))
        .iter()
        .find(|p| s(at(p, &["name"])) == name)
        .map(|p| s(at(p, &["containerPort"])).parse().unwrap())
        .unwrap_or_else(|| panic!("no container port {name}"))
}

#[test]
fn kubernetes_manifests_use_the_real_commands_configs_ports_and_secrets() {
    let objs = k8s();
    let uid = image_uid();

    // The coordinator Deployment.
    let dep = get(&objs, "Deployment", "flapfarm-coordinator");
    assert_eq!(s(at(dep, &["spec", "replicas"])), "1", "one coordinator");
    let spec = at(dep, &["spec", "template", "spec"]);
    assert_eq!(
        s(at(spec, &["securityContext", "runAsUser"])),
        uid.to_string()
    );
    assert_eq!(s(at(spec, &["securityContext", "runAsNonRoot"])), "true");
    let c = &list(at(spec, &["containers"]))[0];
    let env = k8s_env(c);
    let db_ref = list(at(c, &["env"]))
        .into_iter()
        .find(|e| s(at(e, &["name"])) == "FLAPFARM_DB")
        .expect("FLAPFARM_DB");
    let db_secret = s(at(&db_ref, &["valueFrom", "secretKeyRef", "name"]));
    let db_key = s(at(&db_ref, &["valueFrom", "secretKeyRef", "key"]));
    assert!(
        readme_secrets()
            .get(&db_secret)
            .is_some_and(|k| k.contains(&db_key)),
        "Secret {db_secret}/{db_key} is not created in deploy/README.md"
    );
    let cli = parse(&strings(at(c, &["args"])), &env);
    let args = coordinator_args(&cli);
    let config_path = args.config.clone().expect("--config");
    let mount = list(at(c, &["volumeMounts"]))
        .into_iter()
        .find(|m| Path::new(&s(at(m, &["mountPath"]))) == config_path)
        .expect("the config file is mounted");
    let key = s(at(&mount, &["subPath"]));
    let cm = get(&objs, "ConfigMap", "flapfarm-config");
    let config = CoordinatorConfig::from_toml(&s(at(cm, &["data", &key])))
        .expect("the ConfigMap's coordinator.toml is a coordinator config");
    let grpc = port_of(config.listen.as_deref().unwrap());
    let metrics = port_of(config.metrics_listen.as_deref().unwrap());
    assert_eq!(container_port(c, "grpc"), grpc);
    assert_eq!(container_port(c, "metrics"), metrics);
    assert_eq!(s(at(c, &["readinessProbe", "httpGet", "path"])), "/ready");
    assert_eq!(s(at(c, &["readinessProbe", "httpGet", "port"])), "metrics");
    for p in [
        &config.security.tls_cert,
        &config.security.tls_key,
        &config.security.tokens_file,
    ] {
        check_secret_file(spec, c, p.as_deref().expect("TLS and tokens configured"));
    }

    // Its Service selects it and targets its named ports.
    let svc = get(&objs, "Service", "flapfarm-coordinator");
    let labels = at(dep, &["spec", "template", "metadata", "labels"]);
    if let Value::Mapping(sel) = at(svc, &["spec", "selector"]) {
        for (k, v) in sel {
            assert_eq!(labels.get(s(k)).map(s), Some(s(v)), "selector {k:?}");
        }
    }
    let mut service_grpc = 0;
    for p in list(at(svc, &["spec", "ports"])) {
        let target = s(at(&p, &["targetPort"]));
        assert_eq!(
            s(at(&p, &["port"])),
            container_port(c, &target).to_string(),
            "{target}"
        );
        if target == "grpc" {
            service_grpc = container_port(c, &target);
        }
    }

    // Workers dial the Service over TLS with the CA and token from Secrets.
    let dep = get(&objs, "Deployment", "flapfarm-worker");
    let spec = at(dep, &["spec", "template", "spec"]);
    assert_eq!(
        s(at(spec, &["securityContext", "runAsUser"])),
        uid.to_string()
    );
    let c = &list(at(spec, &["containers"]))[0];
    let cli = parse(&strings(at(c, &["args"])), &k8s_env(c));
    let w = worker_args(&cli);
    assert!(w.coordinator.starts_with("https://"));
    assert_eq!(host_of(&w.coordinator), s(at(svc, &["metadata", "name"])));
    assert_eq!(port_of(&w.coordinator), service_grpc);
    check_secret_file(spec, c, w.security.tls_ca.as_deref().expect("--tls-ca"));
    check_secret_file(
        spec,
        c,
        w.security.token_file.as_deref().expect("token file"),
    );
    assert_eq!(
        port_of(w.metrics_listen.as_deref().expect("metrics")),
        container_port(c, "metrics")
    );
    // One evaluation per requested core.
    assert_eq!(
        w.capacity.map(|n| n.to_string()),
        Some(s(at(c, &["resources", "requests", "cpu"])))
    );

    // Campaign defaults are real campaigns within the coordinator's limits.
    let campaigns = get(&objs, "ConfigMap", "flapfarm-campaigns");
    let Value::Mapping(data) = at(campaigns, &["data"]) else {
        panic!("no data")
    };
    assert!(!data.is_empty());
    for (name, text) in data {
        let c = CampaignConfig::from_toml(&s(text))
            .unwrap_or_else(|e| panic!("{name:?} is not a campaign: {e}"));
        config
            .limits
            .check_campaign(c.nsga.population_size as u64, c.nsga.generations)
            .unwrap_or_else(|e| panic!("{name:?}: {e}"));
    }
}

/// The script's lines with `\` continuations joined.
fn logical_lines(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    for l in text.lines() {
        if let Some(head) = l.strip_suffix('\\') {
            cur.push_str(head);
            cur.push(' ');
        } else {
            cur.push_str(l);
            out.push(std::mem::take(&mut cur));
        }
    }
    out
}

/// Shell words of `line` (double quotes removed), `$VAR` / `${VAR}` replaced from
/// `vars`, up to the first redirection or `&`.
fn words(line: &str, vars: &BTreeMap<&str, &str>) -> Vec<String> {
    let mut out = Vec::new();
    for w in line.split_whitespace() {
        if w.starts_with('>') || w.starts_with("2>") || w == "&" || w == "|" {
            break;
        }
        let mut w = w.replace('"', "");
        for (k, v) in vars {
            w = w
                .replace(&format!("${{{k}}}"), v)
                .replace(&format!("${k}"), v);
        }
        assert!(!w.contains('$'), "unknown variable in {w:?}");
        out.push(w);
    }
    out
}

#[test]
fn slurm_script_is_valid_shell_and_runs_the_real_commands() {
    let rel = "deploy/slurm/flapfarm.sbatch";
    let status = std::process::Command::new("bash")
        .arg("-n")
        .arg(repo().join(rel))
        .status()
        .expect("bash");
    assert!(status.success(), "bash -n {rel}");
    let text = read(rel);
    assert!(text.lines().any(|l| l.starts_with("#SBATCH ")));
    let vars = BTreeMap::from([
        ("URL", "https://node1:50051"),
        ("SECRETS", "/shared/secrets"),
        ("RUN_DIR", "/shared/run"),
        ("HEAD", "node1"),
        ("PORT", "50051"),
        ("METRICS_PORT", "9100"),
        ("SLURM_NTASKS", "64"),
        ("CAMPAIGN", "examples/zdt1.toml"),
        ("id", "7"),
    ]);
    let mut seen = BTreeSet::new();
    for line in logical_lines(&text) {
        let line = line.trim();
        if line.starts_with("flapfarm campaign ") {
            // The campaign is submitted and followed with the real CLI, TLS and a token
            // file (submitter + reader).
            let cli = parse(&words(line, &vars), &BTreeMap::new());
            let conn = match &cli.command {
                Command::Campaign(flapfarm_cli::campaign::Command::Submit {
                    config,
                    watch,
                    conn,
                    ..
                }) => {
                    assert_eq!(config, Path::new("examples/zdt1.toml"));
                    assert!(watch, "the job follows its campaign to the end");
                    seen.insert("submit");
                    conn
                }
                Command::Campaign(flapfarm_cli::campaign::Command::Front { id, conn, .. }) => {
                    assert_eq!(*id, 7);
                    seen.insert("front");
                    conn
                }
                other => panic!("unexpected {other:?}"),
            };
            assert_eq!(conn.coordinator, vars["URL"]);
            assert_eq!(
                conn.security.token_file.as_deref(),
                Some(Path::new("/shared/secrets/campaign.token"))
            );
            assert!(conn.security.tls_ca.is_some());
            continue;
        }
        if !line.starts_with("srun ") {
            continue;
        }
        let w = words(line, &vars);
        let start = w
            .iter()
            .position(|x| x == "flapfarm" || x == "flapfarm-worker")
            .unwrap_or_else(|| panic!("srun of what? {line}"));
        let cli = parse(&w[start..], &BTreeMap::new());
        match &cli.command {
            Command::Coordinator(a) => {
                assert_eq!(
                    a.config.as_deref(),
                    Some(Path::new("/shared/run/coordinator.toml"))
                );
                seen.insert("coordinator");
            }
            Command::Worker(a) => {
                assert_eq!(a.coordinator, vars["URL"]);
                assert_eq!(a.capacity, Some(1), "one worker per core");
                assert!(
                    w.iter().any(|x| x == "--ntasks=64"),
                    "one task per core: {w:?}"
                );
                assert!(a.security.tls_ca.is_some() && a.security.token_file.is_some());
                seen.insert("worker");
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    assert_eq!(
        seen,
        BTreeSet::from(["coordinator", "worker", "submit", "front"])
    );
    // The coordinator config it writes (heredoc) is a real one, with TLS and tokens.
    let body = text
        .split("<<TOML\n")
        .nth(1)
        .and_then(|r| r.split("\nTOML\n").next())
        .expect("a coordinator.toml heredoc");
    let mut body = body.to_string();
    for (k, v) in &vars {
        body = body.replace(&format!("${k}"), v);
    }
    let config = CoordinatorConfig::from_toml(&body).expect("the heredoc is a coordinator config");
    assert_eq!(config.listen.as_deref(), Some("0.0.0.0:50051"));
    assert!(config.security.tls_cert.is_some() && config.security.tokens_file.is_some());
}

/// `[Section]` → key → values (a key may repeat, e.g. `Environment=`).
fn unit(text: &str) -> BTreeMap<String, BTreeMap<String, Vec<String>>> {
    let mut out: BTreeMap<String, BTreeMap<String, Vec<String>>> = BTreeMap::new();
    let mut section = String::new();
    for l in text.lines().map(str::trim) {
        if l.is_empty() || l.starts_with('#') || l.starts_with(';') {
            continue;
        }
        if let Some(name) = l.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
            section = name.to_string();
            continue;
        }
        let (k, v) = l
            .split_once('=')
            .unwrap_or_else(|| panic!("not key=value: {l}"));
        out.entry(section.clone())
            .or_default()
            .entry(k.to_string())
            .or_default()
            .push(v.to_string());
    }
    out
}

#[test]
fn systemd_unit_runs_the_agent_with_a_watchdog_and_restart() {
    let u = unit(&read("deploy/systemd/flapfarm-bench-agent.service"));
    for section in ["Unit", "Service", "Install"] {
        assert!(u.contains_key(section), "no [{section}]");
    }
    let svc = &u["Service"];
    let one = |k: &str| {
        svc.get(k)
            .and_then(|v| v.last())
            .cloned()
            .unwrap_or_default()
    };
    assert_eq!(
        one("ExecStart"),
        "/usr/local/bin/flapfarm-bench-agent serve --config /etc/flapfarm/agent.toml"
    );
    assert_eq!(one("Type"), "notify");
    assert!(one("WatchdogSec").parse::<u32>().unwrap() > 0);
    assert!(["on-failure", "always"].contains(&one("Restart").as_str()));
    assert!(!one("User").is_empty() && one("User") != "root");
    let known = known_env();
    for e in svc.get("Environment").into_iter().flatten() {
        let name = e.split('=').next().unwrap();
        assert!(known.contains(name), "{name} is read by no flapfarm binary");
    }
    // The state directory is where agent.toml keeps its files.
    let agent: toml::Table = toml::from_str(&read("deploy/config/agent.toml")).unwrap();
    let state = format!("/var/lib/{}", one("StateDirectory"));
    for key in ["state_db", "archive_dir"] {
        assert!(agent[key].as_str().unwrap().starts_with(&state), "{key}");
    }
}

#[test]
fn generated_secrets_are_readable_by_their_owner_only() {
    use std::os::unix::fs::PermissionsExt;
    let (dir, made) = generated_secrets();
    let s = dir.path().join("s");
    let mode = |name: &str| {
        std::fs::metadata(s.join(name))
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .permissions()
            .mode()
            & 0o777
    };
    assert_eq!(mode(""), 0o700, "the directory");
    for name in &made {
        let private = name.ends_with(".key") || name.ends_with(".token") || name == "tokens.toml";
        if private {
            assert_eq!(mode(name), 0o600, "{name}");
        } else if name.ends_with(".crt") {
            assert_eq!(mode(name), 0o644, "{name}");
        } else {
            assert_eq!(mode(name) & 0o077, 0, "{name} is readable by others");
        }
    }
    for name in [
        "ca.key",
        "server.key",
        "client.key",
        "admin.token",
        "tokens.toml",
    ] {
        assert!(made.contains(name), "gen-secrets.sh does not make {name}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn generated_secrets_are_accepted_by_a_real_coordinator() {
    use flapfarm_proto::v1;
    use flapfarm_proto::v1::campaign_service_client::CampaignServiceClient;
    use flapfarm_rpc::security::{ClientSecurity, ClientSecurityArgs, Role};
    let (dir, _) = generated_secrets();
    let s = dir.path().join("s");
    // The token file holds one token per role (worker, submitter, reader, operator,
    // admin), each the SHA-256 of its <role>.token, a campaign client's (submitter +
    // reader) and the bench-agent's (worker + reader: it delivers and reads designs).
    let store = TokenStore::load(&s.join("tokens.toml")).expect("tokens.toml loads");
    assert_eq!(store.len(), 7);
    let tok = std::fs::read_to_string(s.join("campaign.token")).unwrap();
    let e = store
        .verify(&tok, std::time::SystemTime::now())
        .expect("the campaign token is in the file");
    assert_eq!(
        (e.name.as_str(), e.roles.as_slice()),
        ("campaign", &[Role::Submitter, Role::Reader][..])
    );
    let tok = std::fs::read_to_string(s.join("bench-agent.token")).unwrap();
    let e = store
        .verify(&tok, std::time::SystemTime::now())
        .expect("the bench-agent token is in the file");
    assert_eq!(
        (e.name.as_str(), e.roles.as_slice()),
        ("bench-agent", &[Role::Worker, Role::Reader][..])
    );
    for (name, role) in [
        ("worker", Role::Worker),
        ("submitter", Role::Submitter),
        ("reader", Role::Reader),
        ("operator", Role::Operator),
        ("admin", Role::Admin),
    ] {
        let tok = std::fs::read_to_string(s.join(format!("{name}.token"))).unwrap();
        let e = store
            .verify(&tok, std::time::SystemTime::now())
            .expect("the token is in the file");
        assert_eq!((e.name.as_str(), e.roles.as_slice()), (name, &[role][..]));
    }
    // A coordinator with the generated certificate (mutual TLS with the generated CA).
    let config = dir.path().join("c.toml");
    std::fs::write(
        &config,
        format!(
            "[security]\ntls_cert = {:?}\ntls_key = {:?}\ntls_client_ca = {:?}\ntokens_file = {:?}\n",
            s.join("server.crt"),
            s.join("server.key"),
            s.join("ca.crt"),
            s.join("tokens.toml")
        ),
    )
    .unwrap();
    let mut options = CoordinatorOptions::new(dir.path().join("db.sqlite").display().to_string());
    options.extra_args = vec!["--config".into(), config.display().to_string()];
    let coord = Coordinator::start(options).expect("coordinator with generated secrets");
    let url = format!("https://localhost:{}", coord.addr.port());
    let security = ClientSecurity::load(
        &ClientSecurityArgs {
            tls_ca: Some(s.join("ca.crt")),
            tls_cert: Some(s.join("client.crt")),
            tls_key: Some(s.join("client.key")),
            tls_domain: None,
            token_file: Some(s.join("reader.token")),
        },
        &url,
    )
    .expect("client security from the generated files");
    let ch = security
        .endpoint(&url)
        .unwrap()
        .connect()
        .await
        .expect("TLS");
    let mut c = CampaignServiceClient::with_interceptor(ch, security.interceptor().unwrap());
    c.list_campaigns(v1::ListCampaignsRequest { limit: 1 })
        .await
        .expect("the reader token lists campaigns");
}

#[test]
fn the_coordinator_speaks_the_systemd_notify_protocol() {
    use std::os::unix::net::UnixDatagram;
    let dir = tempfile::tempdir().unwrap();
    let sock_path = dir.path().join("notify.sock");
    let sock = UnixDatagram::bind(&sock_path).unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(60)))
        .unwrap();
    let mut options = CoordinatorOptions::new(dir.path().join("db.sqlite").display().to_string());
    options.env = vec![
        ("NOTIFY_SOCKET".into(), sock_path.display().to_string()),
        ("WATCHDOG_USEC".into(), "200000".into()),
    ];
    let _coord = Coordinator::start(options).expect("coordinator");
    let mut got = Vec::new();
    let mut buf = [0u8; 256];
    while !(got.iter().any(|m| m == "READY=1") && got.iter().any(|m| m == "WATCHDOG=1")) {
        let n = sock
            .recv(&mut buf)
            .unwrap_or_else(|e| panic!("no notification ({e}); got {got:?}"));
        got.push(String::from_utf8_lossy(&buf[..n]).into_owned());
    }
    assert_eq!(got[0], "READY=1", "READY=1 comes first: {got:?}");
}

#[test]
fn every_bench_agent_config_deserializes_into_the_agent_config() {
    use bench_agent::config::AgentConfig;
    let mut files = vec!["deploy/config/agent.toml".to_string()];
    for e in std::fs::read_dir(repo().join("examples")).unwrap() {
        let name = e.unwrap().file_name().into_string().unwrap();
        if name.starts_with("bench-agent") && name.ends_with(".toml") {
            files.push(format!("examples/{name}"));
        }
    }
    assert!(files.len() >= 3, "{files:?}");
    for rel in &files {
        let path = repo().join(rel);
        let cfg = AgentConfig::load(&path).unwrap_or_else(|e| panic!("{rel}: {e}"));
        assert!(!cfg.agent_id.is_empty(), "{rel}");
    }
    // The deployed agent listens on every interface: it must carry TLS and tokens.
    let deployed = AgentConfig::load(&repo().join("deploy/config/agent.toml")).unwrap();
    assert!(!deployed.listen.starts_with("127."));
    let sec = &deployed.security;
    assert!(
        !sec.insecure,
        "the deployed agent must not opt out of security"
    );
    assert!(sec.tls_cert.is_some() && sec.tls_key.is_some() && sec.tokens_file.is_some());
    assert!(deployed.metrics_listen.is_some());
}
