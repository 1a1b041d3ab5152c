//! The real `flapfarm-bench-agent serve` with `[security]`: tokens and roles on every
//! BenchService method (no token → UNAUTHENTICATED, wrong role → PERMISSION_DENIED, the
//! token's name recorded as the actor of the job's events), the operator CLI with a
//! token (`$FLAPFARM_TOKEN`) and TLS (`--tls-ca`), an exposed address refused without
//! protection, a plaintext client refused by a TLS agent, and `/metrics` with the rig
//! state gauge. Certificates are made here with rcgen.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use flapfarm_proto::v1;
use flapfarm_proto::v1::bench_service_client::BenchServiceClient;
use flapfarm_rpc::security::tokens::token_sha256_hex;
use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, Issuer, KeyPair};
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};
use tonic::{Code, Request};

const BIN: &str = env!("CARGO_BIN_EXE_flapfarm-bench-agent");
const LISTENING: &str = "flapfarm bench-agent listening on ";

/// The tokens of the tests: (name, role, token).
const TOKENS: &[(&str, &str, &str)] = &[
    ("alice", "submitter", "tok-submitter-0123456789abcdef"),
    ("op", "operator", "tok-operator-0123456789abcdef"),
    ("r", "reader", "tok-reader-0123456789abcdef"),
];

fn token(name: &str) -> &'static str {
    TOKENS
        .iter()
        .find(|t| t.0 == name)
        .map(|t| t.2)
        .expect("a test token")
}

fn write_tokens(dir: &Path) -> PathBuf {
    let mut text = String::new();
    for (name, role, tok) in TOKENS {
        text.push_str(&format!(
            "[[token]]\nname = \"{name}\"\nroles = [\"{role}\"]\nsha256 = \"{}\"\n\n",
            token_sha256_hex(tok)
        ));
    }
    let p = dir.join("tokens.toml");
    std::fs::write(&p, text).expect("write tokens");
    p
}

/// A CA and a server certificate for `localhost` / 127.0.0.1, as PEM files in `dir`:
/// (ca, cert, key).
fn pki(dir: &Path, ca_name: &str) -> (PathBuf, PathBuf, PathBuf) {
    let ca_key = KeyPair::generate().expect("ca key");
    let mut params = CertificateParams::new(Vec::<String>::new()).expect("ca params");
    params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    params.distinguished_name.push(DnType::CommonName, ca_name);
    let ca_pem = params.self_signed(&ca_key).expect("ca cert").pem();
    let issuer = Issuer::new(params, ca_key);
    let key = KeyPair::generate().expect("server key");
    let cert = CertificateParams::new(vec!["localhost".to_string(), "127.0.0.1".to_string()])
        .expect("server params")
        .signed_by(&key, &issuer)
        .expect("server cert");
    let w = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).expect("write pem");
        p
    };
    (
        w("ca.crt", &ca_pem),
        w("server.crt", &cert.pem()),
        w("server.key", &key.serialize_pem()),
    )
}

fn write_config(dir: &Path, extra: &str, security: &str) -> PathBuf {
    let path = dir.join("agent.toml");
    std::fs::write(
        &path,
        format!(
            "agent_id = \"sec-rig\"\n{extra}\n[rig]\nkind = \"emulated\"\nseed = 5\n\
             time_scale = 0.0\n\n[security]\n{security}\n"
        ),
    )
    .expect("write config");
    path
}

fn serve_cmd(config: &Path, listen: &str) -> Command {
    let mut cmd = Command::new(BIN);
    cmd.args(["serve", "--config"])
        .arg(config)
        .args(["--listen", listen])
        .env_remove("FLAPFARM_TOKEN")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    cmd
}

/// A `serve` process, killed when dropped.
struct AgentProc {
    child: Child,
    port: u16,
}

impl AgentProc {
    fn start(config: &Path) -> AgentProc {
        let mut child = serve_cmd(config, "127.0.0.1:0")
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn the agent");
        let stdout = child.stdout.take().expect("stdout piped");
        let mut lines = BufReader::new(stdout).lines();
        // The metrics listener may announce itself first: skip to the agent's line.
        let first = loop {
            let line = lines
                .next()
                .expect("the agent printed a line")
                .expect("utf-8 line");
            if line.starts_with(LISTENING) {
                break line;
            }
        };
        std::thread::spawn(move || for _ in lines {});
        let addr: std::net::SocketAddr = first
            .strip_prefix(LISTENING)
            .unwrap_or_else(|| panic!("first stdout line {first:?}"))
            .trim()
            .parse()
            .expect("an address");
        AgentProc {
            child,
            port: addr.port(),
        }
    }
}

impl Drop for AgentProc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("addr")
        .port()
}

fn http_get(port: u16, path: &str) -> String {
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).expect("metrics port");
    s.write_all(
        format!("GET {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n").as_bytes(),
    )
    .expect("send");
    let mut out = String::new();
    s.read_to_string(&mut out).expect("read");
    out
}

async fn channel(url: &str, tls: Option<ClientTlsConfig>) -> Result<Channel, String> {
    let mut e = Endpoint::from_shared(url.to_string())
        .expect("url")
        .connect_timeout(Duration::from_secs(5))
        .timeout(Duration::from_secs(20));
    if let Some(t) = tls {
        e = e.tls_config(t).map_err(|e| format!("{e:?}"))?;
    }
    e.connect().await.map_err(|e| format!("{e:?}"))
}

fn with_token<T>(msg: T, tok: Option<&str>) -> Request<T> {
    let mut r = Request::new(msg);
    if let Some(t) = tok {
        r.metadata_mut().insert(
            "authorization",
            format!("Bearer {t}").parse().expect("header"),
        );
    }
    r
}

fn wing_json(name: &str) -> String {
    let path = format!(
        "{}/../examples/wings/{name}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    std::fs::read_to_string(path).expect("example wing")
}

fn submit_req(key: &str) -> v1::SubmitJobRequest {
    v1::SubmitJobRequest {
        design: Some(v1::submit_job_request::Design::WingJson(wing_json("cd-a"))),
        sim_lift_n: Some(0.02),
        label: String::new(),
        stroke: None,
        cycles: 0,
        client_key: key.into(),
    }
}

fn built(id: i64) -> v1::OperatorStepRequest {
    v1::OperatorStepRequest {
        job_id: id,
        action: v1::OperatorAction::Built.into(),
        note: String::new(),
    }
}

/// The operator CLI against `url` with `env` set (and `$FLAPFARM_TOKEN` cleared first).
fn cli(url: &str, args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(BIN);
    cmd.env_remove("FLAPFARM_TOKEN")
        .env_remove("FLAPFARM_TOKEN_FILE")
        .env_remove("FLAPFARM_TLS_CA")
        .args(["--agent", url])
        .args(args);
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("run the CLI")
}

/// Poll `/metrics` until `line` is in it (bounded, so a hang fails the test).
fn wait_for_metric(port: u16, line: &str) -> String {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let text = http_get(port, "/metrics");
        if text.lines().any(|l| l == line) {
            return text;
        }
        assert!(Instant::now() < deadline, "never saw {line:?} in\n{text}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tokens_and_roles_guard_every_method_and_the_actor_is_the_token_name() {
    let dir = tempfile::tempdir().expect("tempdir");
    let tokens = write_tokens(dir.path());
    let metrics_port = free_port();
    let config = write_config(
        dir.path(),
        &format!("metrics_listen = \"127.0.0.1:{metrics_port}\""),
        &format!("tokens_file = {:?}", tokens),
    );
    let agent = AgentProc::start(&config);
    let url = format!("http://127.0.0.1:{}", agent.port);
    let mut c = BenchServiceClient::new(channel(&url, None).await.expect("connect"));

    let e = c
        .get_rig_status(with_token(v1::GetRigStatusRequest {}, None))
        .await
        .expect_err("no token");
    assert_eq!(e.code(), Code::Unauthenticated, "{e:?}");
    let e = c
        .submit_job(with_token(submit_req("k1"), Some("not-a-token")))
        .await
        .expect_err("unknown token");
    assert_eq!(e.code(), Code::Unauthenticated, "{e:?}");
    let e = c
        .submit_job(with_token(submit_req("k1"), Some(token("r"))))
        .await
        .expect_err("a reader cannot submit");
    assert_eq!(e.code(), Code::PermissionDenied, "{e:?}");
    let e = c
        .submit_job(with_token(submit_req("k1"), Some(token("op"))))
        .await
        .expect_err("an operator cannot submit");
    assert_eq!(e.code(), Code::PermissionDenied, "{e:?}");

    let job = c
        .submit_job(with_token(submit_req("k1"), Some(token("alice"))))
        .await
        .expect("a submitter submits")
        .into_inner();
    assert_eq!(job.state, i32::from(v1::JobState::AwaitingBuild), "{job:?}");
    wait_for_metric(
        metrics_port,
        "flapfarm_agent_rig_state{state=\"awaiting_build\"} 1",
    );

    for who in ["r", "alice"] {
        let e = c
            .operator_step(with_token(built(job.job_id), Some(token(who))))
            .await
            .expect_err("only an operator steps the rig");
        assert_eq!(e.code(), Code::PermissionDenied, "{who}: {e:?}");
    }
    let stepped = c
        .operator_step(with_token(built(job.job_id), Some(token("op"))))
        .await
        .expect("the operator steps")
        .into_inner();
    assert_eq!(
        stepped.state,
        i32::from(v1::JobState::AwaitingMount),
        "{stepped:?}"
    );
    let shown = c
        .get_job(with_token(
            v1::GetJobRequest { job_id: job.job_id },
            Some(token("r")),
        ))
        .await
        .expect("a reader reads")
        .into_inner();
    let actors: Vec<&str> = shown.events.iter().map(|e| e.actor.as_str()).collect();
    assert!(actors.contains(&"alice/submitter"), "{actors:?}");
    assert!(actors.contains(&"op/operator"), "{actors:?}");

    let text = wait_for_metric(
        metrics_port,
        "flapfarm_agent_rig_state{state=\"awaiting_mount\"} 1",
    );
    assert!(
        text.lines()
            .any(|l| l == "flapfarm_agent_rig_state{state=\"idle\"} 0"),
        "{text}"
    );
    assert!(
        text.lines()
            .any(|l| l == "flapfarm_agent_jobs{state=\"awaiting_mount\"} 1"),
        "{text}"
    );
    assert!(text.contains("flapfarm_agent_outbox_pending 0"), "{text}");
    assert!(
        text.contains("flapfarm_agent_delivery_failures_total 0"),
        "{text}"
    );
    assert!(http_get(metrics_port, "/ready").starts_with("HTTP/1.1 200"));

    // The operator CLI: the token from $FLAPFARM_TOKEN; none → a clear refusal.
    let out = cli(&url, &["jobs"], &[]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.starts_with("error: ") && err.contains("token"), "{err}");
    let out = cli(
        &url,
        &["mounted", &job.job_id.to_string()],
        &[("FLAPFARM_TOKEN", token("r"))],
    );
    assert_eq!(out.status.code(), Some(1), "a reader cannot mount");
    let out = cli(
        &url,
        &["mounted", &job.job_id.to_string()],
        &[("FLAPFARM_TOKEN", token("op"))],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let tok_file = dir.path().join("reader.token");
    std::fs::write(&tok_file, format!("{}\n", token("r"))).expect("write token file");
    let out = cli(
        &url,
        &["--token-file", tok_file.to_str().expect("utf-8"), "jobs"],
        &[],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("awaiting_mount"));
}

#[test]
fn an_exposed_listen_without_protection_is_refused_unless_insecure() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("bench-agent.db");
    let config = write_config(dir.path(), "", "");
    let out = serve_cmd(&config, "0.0.0.0:0").output().expect("run serve");
    assert!(!out.status.success(), "must refuse to start");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("refusing to serve") && err.contains("insecure = true"),
        "{err}"
    );
    assert!(!db.exists(), "refused before the state file was created");

    // Tokens alone are not enough on an exposed address: TLS is missing.
    let tokens = write_tokens(dir.path());
    let config = write_config(dir.path(), "", &format!("tokens_file = {:?}", tokens));
    let out = serve_cmd(&config, "0.0.0.0:0").output().expect("run serve");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("without TLS"));

    // insecure = true: the operator accepted the risk; it serves.
    let config = write_config(dir.path(), "", "insecure = true");
    let mut child = serve_cmd(&config, "0.0.0.0:0")
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    let mut first = String::new();
    BufReader::new(child.stdout.take().expect("stdout"))
        .read_line(&mut first)
        .expect("a line");
    let _ = child.kill();
    let _ = child.wait();
    assert!(
        first.starts_with(&format!("{LISTENING}0.0.0.0:")),
        "{first:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tls_agent_refuses_plaintext_and_serves_the_cli_with_its_ca() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (ca, cert, key) = pki(dir.path(), "flapfarm test CA");
    let tokens = write_tokens(dir.path());
    let config = write_config(
        dir.path(),
        "",
        &format!("tls_cert = {cert:?}\ntls_key = {key:?}\ntokens_file = {tokens:?}"),
    );
    let agent = AgentProc::start(&config);

    // Plain HTTP/2 to the TLS port: no call gets through.
    let plain = format!("http://127.0.0.1:{}", agent.port);
    if let Ok(ch) = channel(&plain, None).await {
        let r = BenchServiceClient::new(ch)
            .submit_job(with_token(submit_req("plain"), Some(token("alice"))))
            .await;
        assert!(r.is_err(), "a plaintext call must fail");
    }
    // A client trusting another CA: refused.
    let other_dir = tempfile::tempdir().expect("tempdir");
    let (other_ca, _, _) = pki(other_dir.path(), "someone else's CA");
    let https = format!("https://localhost:{}", agent.port);
    let tls_with = |ca: &Path| {
        ClientTlsConfig::new()
            .ca_certificate(Certificate::from_pem(std::fs::read(ca).expect("ca")))
            .domain_name("localhost")
    };
    assert!(
        channel(&https, Some(tls_with(&other_ca))).await.is_err(),
        "a client that does not trust the agent's CA must not connect"
    );
    // The proper client: TLS and a token.
    let ch = channel(&https, Some(tls_with(&ca)))
        .await
        .expect("TLS connects");
    let status = BenchServiceClient::new(ch)
        .get_rig_status(with_token(v1::GetRigStatusRequest {}, Some(token("r"))))
        .await
        .expect("a reader over TLS")
        .into_inner();
    assert_eq!(status.agent_id, "sec-rig");
    assert_eq!(status.queued_jobs, 0, "the plaintext submit stored nothing");

    // The operator CLI over https:// with --tls-ca and the token from the environment.
    let ca_s = ca.to_str().expect("utf-8");
    let out = cli(
        &https,
        &["--tls-ca", ca_s, "status"],
        &[("FLAPFARM_TOKEN", token("r"))],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("EMULATED"));
    // https:// without a CA: one sentence, exit 1.
    let out = cli(&https, &["status"], &[("FLAPFARM_TOKEN", token("r"))]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).starts_with("error: "));
}
