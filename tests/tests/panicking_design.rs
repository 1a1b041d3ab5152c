//! A design that panics inside its evaluation is a failed evaluation with the panic's
//! message, on the farm and in process alike, and the campaign goes on: both give the
//! same front, bit for bit, and store the same failures.
//!
//! The panics come from the test problems' fault injection
//! (`inject_panic_below_x0`): every ZDT1 point whose first variable is below the
//! threshold panics inside `eval::evaluate`, in the worker process on the farm and in
//! the coordinator's process with `--in-process`.

use std::time::Duration;

use flapfarm_proto::v1::CampaignStatus;
use flapfarm_tests::campaigns;
use flapfarm_tests::farm::{Farm, run_in_process};
use flapfarm_tests::rpc::{FrontBits, wait_until_done};
use flapfarm_tests::store::query;

const POP: u32 = 24;
const GENS: u32 = 10;

/// A seeded ZDT1 campaign whose points with x[0] < 0.1 panic in their evaluation.
fn config() -> String {
    campaigns::zdt1("e2e-panicking-design", 3, POP, GENS).replace(
        "name = \"zdt1\"\n",
        "name = \"zdt1\"\ninject_panic_below_x0 = 0.1\n",
    )
}

/// The stored failures of campaign `id`: (generation, index, reason), in key order.
fn failures(db: &str, id: i64) -> Vec<(i64, i64, String)> {
    query(
        db,
        &format!(
            "SELECT generation, idx, error FROM evaluations \
             WHERE campaign_id = {id} AND status <> 'ok' ORDER BY generation, idx"
        ),
    )
    .expect("failures")
    .into_iter()
    .map(|r| {
        (
            r["generation"].as_i64().expect("generation"),
            r["idx"].as_i64().expect("idx"),
            r["error"].as_str().unwrap_or_default().to_string(),
        )
    })
    .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_panicking_design_fails_alone_and_both_paths_agree() {
    let text = config();
    assert!(text.contains("inject_panic_below_x0"), "{text}");
    let reference = run_in_process(&text, 2).expect("the in-process run finishes");

    let farm = Farm::start(2, Some(1), None).expect("farm");
    let mut clients = farm.clients().await.expect("connect");
    let id = clients.submit(&text).await.expect("submit").campaign_id;
    let campaign = wait_until_done(&mut clients, id, Duration::from_secs(180))
        .await
        .unwrap_or_else(|e| panic!("{e}\n{}", farm.logs()));
    assert_eq!(
        campaign.status,
        CampaignStatus::Finished as i32,
        "the farm campaign must survive its panicking designs: {campaign:?}\n{}",
        farm.logs()
    );

    let farm_failures = failures(&farm.db, id);
    let local_failures = failures(&reference.db, reference.campaign);
    assert!(
        !farm_failures.is_empty(),
        "no design fell below the threshold; the test proves nothing"
    );
    assert!(
        farm_failures
            .iter()
            .all(|(_, _, why)| why.contains("the simulation panicked: injected fault")),
        "{farm_failures:?}"
    );
    assert_eq!(
        farm_failures, local_failures,
        "farm and in-process runs store different failures"
    );
    let farm_front = FrontBits::from(&clients.front(id).await.expect("GetFront"));
    assert!(!farm_front.is_empty());
    assert_eq!(
        farm_front, reference.front,
        "the farm's front differs from the in-process one"
    );
}
