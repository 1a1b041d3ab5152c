//! The dashboard in a real browser (headless Chromium over the DevTools protocol)
//! against a live `flapfarm run`, a `flapfarm dashboard` with reader and operator
//! tokens, and an emulated bench-agent whose operator steps are manual:
//!
//! - the campaign page's evaluation count rises while the campaign runs (pushed by the
//!   live stream, not by reloading);
//! - clicking a point of the front opens its design card, with its planform;
//! - a reader's click on "built" is refused and the job stays where it was; an
//!   operator's click moves it from awaiting_build to awaiting_mount;
//! - a reader's "Submit to bench" on a design card is refused, the card says why, and
//!   the agent gets no job;
//! - once the run is over, with a coordinator serving its store (so an agent can read
//!   campaign designs) and a second dashboard with that agent: an operator's "Submit to
//!   bench", clicked twice, makes one job of the design, under its client key, which the
//!   Bench page lists;
//! - every page is screenshotted into `$FLAPFARM_SCREENSHOTS` (or a temporary
//!   directory) on the way.
//!
//! Skips, saying so, only when no Chromium binary exists (CI installs one).

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use flapfarm_proto::v1::bench_service_client::BenchServiceClient;
use flapfarm_proto::v1::{self, submit_job_request::Design};
use flapfarm_tests::browser::{Browser, chromium_binary};
use flapfarm_tests::pki::{TestToken, write_tokens};
use flapfarm_tests::process::{Coordinator, CoordinatorOptions, Proc};
use flapfarm_tests::{binary, campaigns, store};

const READER: TestToken = TestToken {
    name: "rita",
    roles: &["reader"],
    token: "reader-token-for-the-browser-test",
};
const OPERATOR: TestToken = TestToken {
    name: "otto",
    roles: &["reader", "operator"],
    token: "operator-token-for-the-browser-test",
};

/// Start `cmd` and read its ready line for `role`.
fn announcing(name: &str, role: &str, mut cmd: Command) -> (Proc, SocketAddr) {
    cmd.stdout(Stdio::piped());
    let mut p = Proc::spawn(name, cmd).expect("spawn");
    let out = p.child_mut().stdout.take().expect("stdout");
    let mut lines = BufReader::new(out).lines();
    let first = lines
        .next()
        .and_then(|l| l.ok())
        .unwrap_or_else(|| panic!("{name} printed nothing; stderr:\n{}", p.stderr_tail()));
    std::thread::spawn(move || for _ in lines {});
    let addr = flapfarm_rpc::ready::parse(role, &first)
        .unwrap_or_else(|| panic!("{name}'s first line {first:?}"));
    (p, addr)
}

/// A wing campaign (the paper's, shrunk, without the transfers step) that runs for a
/// few seconds.
fn campaign_config(dir: &Path) -> PathBuf {
    let text = campaigns::paper_slow("browser", 12, 25, 4).expect("config");
    let text = text
        .split("[transfers]")
        .next()
        .unwrap_or_default()
        .to_string();
    let path = dir.join("campaign.toml");
    std::fs::write(&path, text).expect("write the config");
    path
}

/// An emulated bench-agent with manual operator steps, state under `dir`, reading
/// campaign designs from `coordinator` if given.
fn agent(dir: &Path, coordinator: Option<&str>) -> (Proc, SocketAddr) {
    std::fs::create_dir_all(dir).expect("the agent's directory");
    let config = format!(
        "agent_id = \"browser-rig\"\nstate_db = \"{}\"\narchive_dir = \"{}\"\nauto_operator = false\n\
         {}[rig]\nkind = \"emulated\"\nseed = 1\ntime_scale = 0.0\n",
        dir.join("agent.db").display(),
        dir.join("archive").display(),
        coordinator.map_or(String::new(), |c| format!("coordinator = \"{c}\"\n")),
    );
    let path = dir.join("agent.toml");
    std::fs::write(&path, config).expect("write the agent config");
    let mut cmd = Command::new(binary("flapfarm"));
    cmd.args([
        "bench-agent",
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--config",
    ])
    .arg(&path);
    announcing("bench-agent", "bench-agent", cmd)
}

async fn submit_job(agent: SocketAddr) -> i64 {
    let wing = std::fs::read_to_string(campaigns::examples_dir().join("wings/cd-b.json"))
        .expect("read a hand design");
    let mut c = BenchServiceClient::connect(format!("http://{agent}"))
        .await
        .expect("connect to the agent");
    let job = c
        .submit_job(v1::SubmitJobRequest {
            design: Some(Design::WingJson(wing)),
            label: "CD-B".into(),
            client_key: "browser-test".into(),
            sim_lift_n: Some(0.05),
            ..Default::default()
        })
        .await
        .expect("submit a job")
        .into_inner();
    job.job_id
}

fn wait_for_store(db: &str) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while store::scalar(db, "SELECT COUNT(*) FROM evaluations").unwrap_or(0) == 0 {
        assert!(
            Instant::now() < deadline,
            "the campaign stored no evaluation in 60 s"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn shots_dir() -> (PathBuf, Option<tempfile::TempDir>) {
    match std::env::var_os("FLAPFARM_SCREENSHOTS") {
        Some(d) => {
            std::fs::create_dir_all(&d).expect("create the screenshot directory");
            (PathBuf::from(d), None)
        }
        None => {
            let t = tempfile::tempdir().expect("a temporary directory");
            (t.path().to_path_buf(), Some(t))
        }
    }
}

fn use_token(b: &mut Browser, token: &str) {
    b.eval(&format!(
        "sessionStorage.setItem('flapfarm-token', '{token}'); location.reload(); true"
    ))
    .expect("set the token");
    std::thread::sleep(Duration::from_millis(300));
    b.wait_for(
        "document.readyState === 'complete'",
        Duration::from_secs(10),
    )
    .expect("reloaded");
}

/// A `flapfarm dashboard` over `db` with the test's tokens (`config`) and `agent`.
fn dashboard(db: &str, config: &Path, agent: SocketAddr) -> (Proc, SocketAddr) {
    let mut cmd = Command::new(binary("flapfarm"));
    cmd.args([
        "dashboard",
        "--listen",
        "127.0.0.1:0",
        "--db",
        db,
        "--config",
    ])
    .arg(config)
    .arg("--agent")
    .arg(format!("http://{agent}"));
    announcing("dashboard", "dashboard", cmd)
}

/// Open campaign 1's page and the card of the front member with the least simulated
/// lift (the lightest loads: an emulated rig takes it); its (generation, index).
fn open_lightest_card(b: &mut Browser) -> (u32, u32) {
    b.eval("location.hash = '#/campaign/1'; true").unwrap();
    b.wait_for(
        "document.querySelector('#front circle.pt')",
        Duration::from_secs(60),
    )
    .expect("a front is drawn");
    let key = b
        .wait_for(
            "(async () => { const r = await fetch('/api/campaigns/1/front', \
             { headers: { authorization: 'Bearer ' + sessionStorage.getItem('flapfarm-token') } }); \
             const f = await r.json(); const m = f.members.filter(m => m.objectives) \
             .sort((a, b) => Math.abs(a.objectives[0]) - Math.abs(b.objectives[0]))[0]; \
             return m.generation + ':' + m.index; })()",
            Duration::from_secs(20),
        )
        .expect("the front's members");
    let key = key.as_str().expect("a key").to_string();
    b.click(&format!("#front circle.pt[data-key='{key}']"))
        .unwrap();
    b.wait_for(
        "document.querySelector('#bench-go')",
        Duration::from_secs(20),
    )
    .expect("the card offers submit to bench");
    let (g, i) = key.split_once(':').expect("G:I");
    (g.parse().unwrap(), i.parse().unwrap())
}

async fn jobs_of(agent: SocketAddr) -> Vec<v1::BenchJob> {
    let mut c = BenchServiceClient::connect(format!("http://{agent}"))
        .await
        .expect("connect to the agent");
    c.list_jobs(v1::ListJobsRequest {
        states: Vec::new(),
        limit: 100,
    })
    .await
    .expect("list the agent's jobs")
    .into_inner()
    .jobs
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_follows_a_run_opens_cards_and_lets_only_operators_act_on_the_bench() {
    let Some(chromium) = chromium_binary() else {
        eprintln!(
            "SKIPPED: no Chromium binary (install Debian's `chromium`, or set FLAPFARM_CHROMIUM)"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let db = store::db_arg(&dir.path().join("run.db"));
    let (shots, _keep) = shots_dir();

    let mut run = Command::new(binary("flapfarm"));
    run.arg("run")
        .arg(campaign_config(dir.path()))
        .args(["--workers", "1", "--db", &db, "--out"])
        .arg(dir.path().join("out"))
        .stdout(Stdio::null());
    let mut run = Proc::spawn("flapfarm run", run).expect("spawn flapfarm run");
    wait_for_store(&db);

    let (_agent, agent_addr) = agent(&dir.path().join("agent"), None);
    let job = submit_job(agent_addr).await;

    let tokens = write_tokens(dir.path(), &[READER, OPERATOR], &[]);
    let config = dir.path().join("dashboard.toml");
    std::fs::write(
        &config,
        format!("[security]\ntokens_file = \"{}\"\n", tokens.display()),
    )
    .unwrap();
    let (_dash, addr) = dashboard(&db, &config, agent_addr);
    let base = format!("http://{addr}/");

    let mut b = tokio::task::block_in_place(|| Browser::launch(&chromium, 1360, 1000))
        .expect("launch chromium");
    tokio::task::block_in_place(|| {
        b.navigate(&base).unwrap();
        use_token(&mut b, READER.token);
        b.wait_for(
            "document.querySelector('#campaigns tr.link')",
            Duration::from_secs(20),
        )
        .expect("the campaigns list shows the run");
        b.screenshot(&shots.join("campaigns.png")).unwrap();

        // The campaign page: its evaluation count rises while the run goes on.
        b.eval("location.hash = '#/campaign/1'; true").unwrap();
        let count = "parseInt((document.querySelector('#stat-evaluations') || {}).textContent \
                     ?.replace(/[^0-9]/g, '') || '0')";
        let first = b
            .wait_for(&format!("{count} > 0 && {count}"), Duration::from_secs(20))
            .expect("the campaign page shows evaluations")
            .as_i64()
            .unwrap();
        b.wait_for(&format!("{count} > {first}"), Duration::from_secs(60))
            .expect("the count rises while the campaign runs, without a reload");

        // Clicking a point of the front opens its card, planform drawn.
        b.wait_for(
            "document.querySelector('#front circle.pt')",
            Duration::from_secs(60),
        )
        .expect("a front is drawn");
        b.click("#front circle.pt").unwrap();
        let title = b
            .wait_for(
                "document.querySelector('#card-title')?.textContent",
                Duration::from_secs(20),
            )
            .unwrap();
        assert!(title.as_str().unwrap().starts_with("Design ("), "{title}");
        b.wait_for(
            "document.querySelector('#planform img')",
            Duration::from_secs(20),
        )
        .expect("the card draws the planform");
        b.click("#series-go").unwrap();
        b.wait_for(
            "document.querySelector('#series-lift')",
            Duration::from_secs(60),
        )
        .expect("the lift series is simulated on demand");
        b.screenshot(&shots.join("campaign.png")).unwrap();

        // A reader's "Submit to bench" is refused, and the card says why.
        b.wait_for(
            "document.querySelector('#bench-go')",
            Duration::from_secs(20),
        )
        .expect("with an agent, the card offers submit to bench");
        b.click("#bench-go").unwrap();
        let refusal = b
            .wait_for(
                "document.querySelector('#bench-result.error')?.textContent",
                Duration::from_secs(20),
            )
            .expect("the card shows the refusal");
        let refusal = refusal.as_str().unwrap();
        assert!(
            refusal.contains("submission to the bench") && refusal.contains("operator"),
            "{refusal}"
        );

        for page in ["transfers", "workers"] {
            b.eval(&format!("location.hash = '#/{page}'; true"))
                .unwrap();
            b.wait_for(
                "document.querySelector('main h1')?.textContent",
                Duration::from_secs(10),
            )
            .unwrap();
            std::thread::sleep(Duration::from_millis(800));
            b.screenshot(&shots.join(format!("{page}.png"))).unwrap();
        }

        // The bench: a reader's step is refused, the job stays awaiting_build.
        b.eval("location.hash = '#/bench'; true").unwrap();
        let built = format!("button[data-action='built'][data-job='{job}']");
        b.wait_for(
            &format!("document.querySelector(\"{built}\")"),
            Duration::from_secs(20),
        )
        .expect("the awaiting_build job offers `built`");
        b.click(&built).unwrap();
        let flash = b
            .wait_for(
                "!document.querySelector('#flash').hidden && document.querySelector('#flash').textContent",
                Duration::from_secs(10),
            )
            .unwrap();
        assert!(flash.as_str().unwrap().contains("operator"), "{flash}");
        std::thread::sleep(Duration::from_millis(2500));
        let state = format!("document.querySelector(\"tr[data-job='{job}']\")?.dataset.state");
        assert_eq!(b.eval(&state).unwrap(), "awaiting_build");

        // An operator's click moves it on.
        use_token(&mut b, OPERATOR.token);
        b.wait_for(
            &format!("document.querySelector(\"{built}\")"),
            Duration::from_secs(20),
        )
        .unwrap();
        b.click(&built).unwrap();
        b.wait_for(
            &format!("{state} === 'awaiting_mount'"),
            Duration::from_secs(20),
        )
        .expect("the operator's step moved the job");
        b.screenshot(&shots.join("bench.png")).unwrap();
    });
    let jobs = jobs_of(agent_addr).await;
    assert_eq!(
        jobs.len(),
        1,
        "the reader's submission made no job: {jobs:?}"
    );

    // The run is over; a coordinator now serves its store, so an agent can read the
    // campaign's designs, and a second dashboard shows that agent.
    let status = tokio::task::block_in_place(|| run.wait_timeout(Duration::from_secs(600)))
        .expect("the run ends");
    assert!(
        status.success(),
        "flapfarm run failed: {}",
        run.stderr_tail()
    );
    let coordinator =
        Coordinator::start(CoordinatorOptions::new(db.clone())).expect("start a coordinator");
    let (_reader_agent, agent2) = agent(&dir.path().join("agent2"), Some(&coordinator.url()));
    let (_dash2, addr2) = dashboard(&db, &config, agent2);
    tokio::task::block_in_place(|| {
        b.navigate(&format!("http://{addr2}/")).unwrap();
        use_token(&mut b, OPERATOR.token);
        let (g, i) = open_lightest_card(&mut b);
        let mut submit = || {
            b.eval("document.querySelector('#bench-result').textContent = ''; true")
                .unwrap();
            b.click("#bench-go").unwrap();
            let job = b
                .wait_for(
                    "document.querySelector('#bench-job')?.dataset.job",
                    Duration::from_secs(60),
                )
                .unwrap_or_else(|e| {
                    let shown = b.eval("document.querySelector('#bench-result')?.textContent");
                    panic!("no job shown ({e}); the card says {shown:?}")
                });
            job.as_str().unwrap().to_string()
        };
        // Submitting again (a double click, a second operator) gets the same job: the
        // design's client key.
        let job = submit();
        assert_eq!(submit(), job, "a second submission made another job");
        b.screenshot(&shots.join("campaign-submitted.png")).unwrap();
        b.eval("location.hash = '#/bench'; true").unwrap();
        let row = b
            .wait_for(
                &format!("document.querySelector(\"tr[data-job='{job}']\")?.textContent"),
                Duration::from_secs(20),
            )
            .expect("the Bench page lists the submitted job");
        assert!(
            row.as_str().unwrap().contains(&format!("1: ({g}, {i})")),
            "{row}"
        );
        b.screenshot(&shots.join("bench-submitted.png")).unwrap();
    });
    let jobs = jobs_of(agent2).await;
    assert_eq!(jobs.len(), 1, "two submissions, one job: {jobs:?}");
    let j = &jobs[0];
    let design = j.campaign.as_ref().expect("a campaign design");
    assert_eq!(
        j.client_key,
        flapfarm_proto::bench::client_key(1, design.generation, design.index)
    );
    eprintln!("screenshots in {}", shots.display());
}
