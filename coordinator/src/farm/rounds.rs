//! The rig rounds of a transferability-guided campaign (`[transferability]`): between two
//! generations the campaign picks designs, has them built and measured by a bench-agent,
//! refits its surrogate on what the rig said, and only then breeds the next generation.
//!
//! A round is a sequence of stored steps ([`store::GuidedRound`]), each of which a
//! coordinator killed at any point resumes from, without asking the rig twice:
//! 1. **pick** the batch from the population with the previous surrogate
//!    ([`transferability::acquire`]) and store the picks with the round, in one
//!    transaction, with why each was chosen;
//! 2. **submit** each pick as an ordinary bench job by campaign reference; its
//!    `client_key` ([`flapfarm_proto::bench::client_key`]) makes a repeated submission
//!    (a crash between the agent's reply and the store's write) return the job already
//!    made, and the job id is stored;
//! 3. **follow** each job until it is terminal; a reported job's stored transfer is the
//!    result, a failed or cancelled one is recorded as not a result and is never fitted;
//!    one the agent was stopped in the middle of (interrupted) is measured again;
//! 4. **fit** the surrogate on every measured pick of the campaign so far, store it with
//!    its predictions for the population (which closes the round) and install it in
//!    the driver, which re-constrains the population before the next generation.
//!
//! While a round waits for the rig the campaign's workers idle: the next generation is
//! bred from what the round teaches. A cancelled campaign or a stopping coordinator
//! stops waiting; the round goes on where it was when the campaign is resumed.

use std::time::Duration;

use flapfarm_proto::v1;
use flapfarm_proto::v1::bench_service_client::BenchServiceClient;
use flapfarm_rpc::security::{ClientSecurity, TokenInterceptor};
use serde_json::{Value, json};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

use crate::campaign::CampaignDriver;
use crate::campaign::guide::descriptor;
use crate::{Error, Result};
use eval::ProblemConfig;
use eval::guided::TransferabilityConfig;
use store::{CampaignId, FrontMember, GuidedRound, NewGuidedPick, PickStatus, Store};
use transferability::acquire::{Candidate, pick_batch};
use transferability::surrogate::{Descriptor, Observation, Scales, Surrogate};

/// How often a job being measured is polled.
const POLL: Duration = Duration::from_millis(200);
/// Longest wait between retries of an agent that cannot be reached.
const MAX_BACKOFF: Duration = Duration::from_secs(10);

/// Where the campaigns' bench-agent is and how to talk to it.
#[derive(Debug, Clone, Default)]
pub struct BenchLink {
    /// The agent that `agent = "spawn"` means (set by `flapfarm run`, which spawns it).
    pub spawned_url: Option<String>,
    /// TLS and token for the agent.
    pub security: ClientSecurity,
}

type AgentClient = BenchServiceClient<InterceptedService<Channel, TokenInterceptor>>;

/// What stops a round's waiting (a cancelled campaign, a stopping coordinator).
pub trait Interrupt: Send {
    /// Whether to stop now.
    fn interrupted(&mut self) -> bool;
}

/// Run round `round` (after generation `after`) of the guided campaign `driver` to its
/// end: `Ok(true)` when fitted and installed, `Ok(false)` if interrupted.
pub async fn run_round(
    store: &Store,
    driver: &mut CampaignDriver,
    (round, after): (u32, u32),
    link: &BenchLink,
    stop: &mut (dyn Interrupt + Send),
) -> Result<bool> {
    let t = driver
        .config()
        .transferability
        .clone()
        .ok_or_else(|| Error::invalid("transferability", "the campaign is not guided"))?;
    let campaign = driver.campaign();
    let mut this = match find(store, campaign, round).await? {
        Some(r) => r,
        None => pick(store, driver, &t, round, after).await?,
    };
    let mut client = connect(&agent_url(&t, link)?, link).await?;
    if !submit_all(store, driver, &t, &mut client, &mut this, stop).await? {
        return Ok(false);
    }
    if !follow_all(store, &mut client, &mut this, stop).await? {
        return Ok(false);
    }
    fit_and_install(store, driver, &t, round, after).await?;
    Ok(true)
}

async fn find(store: &Store, campaign: CampaignId, round: u32) -> Result<Option<GuidedRound>> {
    Ok(store
        .guided_rounds(campaign)
        .await?
        .into_iter()
        .find(|r| r.round == round))
}

/// The agent's URL: the config's, or the spawned one for `"spawn"`.
fn agent_url(t: &TransferabilityConfig, link: &BenchLink) -> Result<String> {
    if !t.spawns_agent() {
        return Ok(t.agent.clone());
    }
    link.spawned_url.clone().ok_or_else(|| Error::Precondition {
        reason: "the campaign's [transferability] agent is \"spawn\", which only `flapfarm run` \
                 provides; give a bench-agent's URL (agent = \"http://HOST:PORT\") to run it on \
                 a coordinator"
            .into(),
    })
}

async fn connect(url: &str, link: &BenchLink) -> Result<AgentClient> {
    let endpoint = link
        .security
        .endpoint(url)
        .map_err(|e| Error::invalid("transferability.agent", e.to_string()))?
        .connect_timeout(Duration::from_secs(10));
    let token = link
        .security
        .interceptor()
        .map_err(|e| Error::invalid("transferability.agent", e.to_string()))?;
    // Lazy: an agent that is down now is retried by each call.
    Ok(BenchServiceClient::with_interceptor(
        endpoint.connect_lazy(),
        token,
    ))
}

/// The feature scaling of a campaign's surrogates: the morphospace's B_max and S_max, and
/// the best simulated lift of the population when the first round picks (so every round
/// of the campaign scales alike).
fn scales(driver: &CampaignDriver) -> Result<Scales> {
    if let Some(s) = driver.guide().and_then(|g| g.latest()) {
        return Ok(*s.scales());
    }
    let ProblemConfig::Wing(w) = &driver.config().problem else {
        return Err(Error::invalid(
            "transferability",
            "only wing campaigns are guided",
        ));
    };
    let guide = driver
        .guide()
        .ok_or_else(|| Error::invalid("transferability", "the campaign is not guided"))?;
    // Before any surrogate: from the population of the first round's generation, the
    // same after a resume because the population is.
    let best = driver
        .population_members()
        .iter()
        .map(|(_, _, o)| guide.sim_lift(o))
        .fold(0.0_f64, f64::max);
    Ok(Scales {
        b_max: w.morphospace.b_max,
        span_max_m: w.morphospace.span_max_m,
        lift_scale_n: if best > 0.0 { best } else { 1e-3 },
    })
}

/// Step 1: choose the round's designs and store them with the round.
async fn pick(
    store: &Store,
    driver: &CampaignDriver,
    t: &TransferabilityConfig,
    round: u32,
    after: u32,
) -> Result<GuidedRound> {
    let campaign = driver.campaign();
    let rounds = store.guided_rounds(campaign).await?;
    let surrogate = match driver.guide().and_then(|g| g.latest()) {
        Some(s) => Surrogate::clone(s),
        None => Surrogate::fit(&[], scales(driver)?, t.model).map_err(model_err)?,
    };
    let built: Vec<Descriptor> = rounds
        .iter()
        .flat_map(|r| &r.picks)
        .filter_map(|p| serde_json::from_value(p.new.descriptor.clone()).ok())
        .collect();
    let candidates = candidates(driver, &built);
    let picks = pick_batch(
        &surrogate,
        &candidates,
        &[],
        t.batch_of(round) as usize,
        t.explore,
        &t.build_cost,
    )
    .map_err(model_err)?;
    let new: Vec<NewGuidedPick> = picks
        .iter()
        .enumerate()
        .map(|(i, p)| NewGuidedPick {
            generation: p.key.generation,
            index: p.key.index,
            label: format!("R{}.{}", round + 1, i + 1),
            client_key: flapfarm_proto::bench::client_key(
                campaign.0,
                p.key.generation,
                p.key.index,
            ),
            descriptor: serde_json::to_value(p.descriptor).unwrap_or(Value::Null),
            sim_lift_n: p.descriptor.sim_lift_n,
            predicted_real_lift_n: p.predicted.real_lift_n,
            predicted_sd_n: p.predicted.disparity_sd_n,
            cost_h: p.cost_h,
            score: p.score,
            why: p.why(),
        })
        .collect();
    let profile = profile_id(driver);
    store
        .create_guided_round(campaign, round, after, profile, &new)
        .await?;
    store
        .log_event(
            Some(campaign),
            "coordinator",
            "guided.round_picked",
            &json!({ "round": round, "after_generation": after, "picks": new.len() }),
        )
        .await?;
    find(store, campaign, round)
        .await?
        .ok_or_else(|| Error::internal(format!("round {round} vanished after it was stored")))
}

/// The population's distinct evaluated designs not built before, with positive lift.
fn candidates(driver: &CampaignDriver, built: &[Descriptor]) -> Vec<Candidate<FrontMember>> {
    let guide = driver.guide();
    let mut out: Vec<Candidate<FrontMember>> = Vec::new();
    for (key, genes, objectives) in driver.population_members() {
        let lift = guide.map_or(0.0, |g| g.sim_lift(&objectives));
        let Some(d) = descriptor(driver.evaluator(), &genes, lift) else {
            continue;
        };
        if lift <= 0.0 || built.contains(&d) || out.iter().any(|c| c.descriptor == d) {
            continue;
        }
        out.push(Candidate { key, descriptor: d });
    }
    out
}

fn profile_id(driver: &CampaignDriver) -> Option<i64> {
    match &driver.config().problem {
        ProblemConfig::Wing(w) => w
            .sim
            .profile
            .as_ref()
            .map(|p| p.id())
            .filter(|id| *id > 0)
            .and_then(|id| i64::try_from(id).ok()),
        _ => None,
    }
}

/// Step 2: submit every pick that has no job yet.
async fn submit_all(
    store: &Store,
    driver: &CampaignDriver,
    t: &TransferabilityConfig,
    client: &mut AgentClient,
    this: &mut GuidedRound,
    stop: &mut (dyn Interrupt + Send),
) -> Result<bool> {
    let ProblemConfig::Wing(w) = &driver.config().problem else {
        return Err(Error::invalid(
            "transferability",
            "only wing campaigns are guided",
        ));
    };
    let stroke = flapfarm_proto::bench::stroke_to_spec(&w.sim.stroke).ok_or_else(|| {
        Error::invalid(
            "problem.sim.stroke",
            "a revolving stroke cannot be driven by a flapping rig",
        )
    })?;
    let cycles = t.cycles.unwrap_or(w.sim.cycles);
    for p in this
        .picks
        .iter_mut()
        .filter(|p| p.status == PickStatus::Picked)
    {
        let req = v1::SubmitJobRequest {
            design: Some(v1::submit_job_request::Design::Campaign(
                v1::CampaignDesign {
                    campaign_id: this.campaign.0,
                    generation: p.new.generation,
                    index: p.new.index,
                },
            )),
            sim_lift_n: None,
            label: p.new.label.clone(),
            stroke: Some(stroke),
            cycles,
            client_key: p.new.client_key.clone(),
        };
        let Some(answer) = retrying(stop, || {
            let mut c = client.clone();
            let req = req.clone();
            async move { c.submit_job(req).await.map(tonic::Response::into_inner) }
        })
        .await?
        else {
            return Ok(false);
        };
        match answer {
            Ok(job) => {
                store
                    .set_guided_pick_job(
                        this.campaign,
                        this.round,
                        p.pick,
                        Some((&job.agent_id, job.job_id)),
                        None,
                    )
                    .await?;
                p.status = PickStatus::Submitted;
                p.job = Some((job.agent_id, job.job_id));
            }
            Err(refusal) => {
                store
                    .set_guided_pick_job(this.campaign, this.round, p.pick, None, Some(&refusal))
                    .await?;
                p.status = PickStatus::Refused;
            }
        }
    }
    Ok(true)
}

/// Call `f` until it answers: `Ok(Some(Ok(v)))`, or the agent's refusal of the design
/// (`FAILED_PRECONDITION`, `INVALID_ARGUMENT`) as `Ok(Some(Err(message)))`; an agent
/// that cannot be reached is retried with backoff; `Ok(None)` if interrupted.
async fn retrying<T, F, Fut>(
    stop: &mut (dyn Interrupt + Send),
    mut f: F,
) -> Result<Option<std::result::Result<T, String>>>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = std::result::Result<T, tonic::Status>>,
{
    let mut wait = Duration::from_millis(100);
    loop {
        if stop.interrupted() {
            return Ok(None);
        }
        match f().await {
            Ok(v) => return Ok(Some(Ok(v))),
            Err(s)
                if matches!(
                    s.code(),
                    tonic::Code::FailedPrecondition | tonic::Code::InvalidArgument
                ) =>
            {
                return Ok(Some(Err(s.message().to_string())));
            }
            Err(s)
                if matches!(
                    s.code(),
                    tonic::Code::Unavailable | tonic::Code::DeadlineExceeded | tonic::Code::Unknown
                ) =>
            {
                tracing::warn!(status = %s.message(), "the bench-agent is not reachable; retrying");
                tokio::time::sleep(wait).await;
                wait = (wait * 2).min(MAX_BACKOFF);
            }
            Err(s) => {
                return Err(Error::Precondition {
                    reason: format!("the bench-agent refused the round's call: {}", s.message()),
                });
            }
        }
    }
}

/// Step 3: follow every submitted pick until its job is terminal, recording each outcome.
async fn follow_all(
    store: &Store,
    client: &mut AgentClient,
    this: &mut GuidedRound,
    stop: &mut (dyn Interrupt + Send),
) -> Result<bool> {
    // Jobs this process asked to measure again after an interruption: once each.
    let mut remeasured: Vec<i64> = Vec::new();
    loop {
        let mut open = 0;
        for p in this
            .picks
            .iter_mut()
            .filter(|p| p.status == PickStatus::Submitted)
        {
            let Some((_, job_id)) = p.job.clone() else {
                continue;
            };
            let Some(answer) = retrying(stop, || {
                let mut c = client.clone();
                async move {
                    c.get_job(v1::GetJobRequest { job_id })
                        .await
                        .map(tonic::Response::into_inner)
                }
            })
            .await?
            else {
                return Ok(false);
            };
            let job = answer.map_err(|m| Error::Precondition {
                reason: format!("the bench-agent lost job {job_id}: {m}"),
            })?;
            match next_step(store, this.campaign, &job, remeasured.contains(&job_id)).await? {
                Next::Final((status, measured, reason)) => {
                    store
                        .set_guided_pick_outcome(
                            this.campaign,
                            this.round,
                            p.pick,
                            status,
                            measured,
                            reason.as_deref(),
                        )
                        .await?;
                    p.status = status;
                    p.real_lift_n = measured.map(|m| m.1);
                }
                Next::Wait => open += 1,
                Next::Remeasure => {
                    let step = v1::OperatorStepRequest {
                        job_id,
                        action: v1::OperatorAction::Remeasure.into(),
                        note: "the campaign's round measures its interrupted build again".into(),
                    };
                    let Some(answer) = retrying(stop, || {
                        let mut c = client.clone();
                        let step = step.clone();
                        async move { c.operator_step(step).await.map(tonic::Response::into_inner) }
                    })
                    .await?
                    else {
                        return Ok(false);
                    };
                    if let Err(m) = answer {
                        tracing::warn!(job_id, reason = %m, "the agent would not measure an interrupted build again");
                    }
                    remeasured.push(job_id);
                    open += 1;
                }
            }
        }
        if open == 0 {
            return Ok(true);
        }
        if stop.interrupted() {
            return Ok(false);
        }
        tokio::time::sleep(POLL).await;
    }
}

type Outcome = (PickStatus, Option<(i64, f64)>, Option<String>);

/// What to do about a followed job.
enum Next {
    /// It ended: the pick's outcome.
    Final(Outcome),
    /// Not terminal yet (or reported, its transfer not yet stored).
    Wait,
    /// The agent stopped while measuring it: the wing exists, so measure it again.
    Remeasure,
}

/// The next step for a pick whose job is `job`. A reported job's stored transfer is the
/// result; a failed or cancelled one is not; an interrupted one is measured again once
/// (then it is not a result either).
async fn next_step(
    store: &Store,
    campaign: CampaignId,
    job: &v1::BenchJob,
    remeasured: bool,
) -> Result<Next> {
    let reason = (!job.reason.is_empty()).then(|| job.reason.clone());
    Ok(match v1::JobState::try_from(job.state) {
        Ok(v1::JobState::Reported) if job.transfer_id > 0 => {
            // One row by key: this runs for every reported pick on every poll.
            match store.get_transfer(store::TransferId(job.transfer_id)).await {
                Ok(t) if t.job.source.map(|k| k.campaign) == Some(campaign) => {
                    t.result.map_or(Next::Wait, |r| {
                        Next::Final((
                            PickStatus::Measured,
                            Some((job.transfer_id, r.lift_mean_n)),
                            None,
                        ))
                    })
                }
                Ok(_) | Err(store::Error::NotFound { .. }) => Next::Wait,
                Err(e) => return Err(e.into()),
            }
        }
        Ok(v1::JobState::Failed) => Next::Final((PickStatus::Failed, None, reason)),
        Ok(v1::JobState::Cancelled) => Next::Final((PickStatus::Cancelled, None, reason)),
        Ok(v1::JobState::Interrupted) if !remeasured => Next::Remeasure,
        Ok(v1::JobState::Interrupted) => Next::Final((PickStatus::Cancelled, None, reason)),
        _ => Next::Wait,
    })
}

/// Step 4: fit the surrogate on every measured pick so far, store it, install it.
async fn fit_and_install(
    store: &Store,
    driver: &mut CampaignDriver,
    t: &TransferabilityConfig,
    round: u32,
    after: u32,
) -> Result<()> {
    let campaign = driver.campaign();
    let rounds = store.guided_rounds(campaign).await?;
    let observations: Vec<Observation> = rounds
        .iter()
        .flat_map(|r| &r.picks)
        .filter(|p| p.status == PickStatus::Measured)
        .filter_map(|p| {
            Some(Observation {
                descriptor: serde_json::from_value(p.new.descriptor.clone()).ok()?,
                real_lift_n: p.real_lift_n?,
            })
        })
        .collect();
    let s = Surrogate::fit(&observations, scales(driver)?, t.model).map_err(model_err)?;
    let loo = s.leave_one_out();
    let loo_rmse = (!loo.is_empty()).then(|| {
        (loo.iter()
            .zip(&observations)
            .map(|((m, _), o)| (m - o.real_lift_n).powi(2))
            .sum::<f64>()
            / loo.len() as f64)
            .sqrt()
    });
    let predictions = predictions(driver, &s);
    let snapshot = serde_json::to_value(s.snapshot())
        .map_err(|e| Error::internal(format!("the surrogate cannot be serialised: {e}")))?;
    store
        .set_guided_round_fitted(campaign, round, &snapshot, &predictions, loo_rmse)
        .await?;
    store
        .log_event(
            Some(campaign),
            "coordinator",
            "guided.round_fitted",
            &json!({
                "round": round,
                "observations": observations.len(),
                "exclusion_regions": s.regions().len(),
                "loo_rmse_n": loo_rmse,
            }),
        )
        .await?;
    driver.install_surrogate(after, round, s)
}

/// The surrogate's view of the population: each distinct design's prediction and
/// whether it is now excluded.
fn predictions(driver: &CampaignDriver, s: &Surrogate) -> Value {
    let rows: Vec<Value> = candidates(driver, &[])
        .iter()
        .map(|c| {
            let p = s.predict(&c.descriptor);
            json!({
                "generation": c.key.generation,
                "index": c.key.index,
                "sim_lift_n": c.descriptor.sim_lift_n,
                "c_ms": c.descriptor.c_ms,
                "predicted_real_lift_n": p.real_lift_n,
                "predicted_sd_n": p.disparity_sd_n,
                "violation": s.violation(&c.descriptor),
            })
        })
        .collect();
    Value::Array(rows)
}

fn model_err(e: transferability::Error) -> Error {
    Error::invalid("transferability", e.to_string())
}
