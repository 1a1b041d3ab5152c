use super::*;
use eval::Evaluation;

const SIM: &str = "wing-sim/1.1.0";

fn key(i: u32) -> JobKey {
    JobKey {
        campaign: CampaignId(1),
        generation: 0,
        index: i,
    }
}

fn job(i: u32) -> v1::Job {
    v1::Job {
        key: Some(v1::JobKey {
            campaign_id: 1,
            generation: 0,
            index: i,
        }),
        attempt: 0,
        sim_version: "test-problem/zdt1".into(),
        task: None,
    }
}

fn queue(n: u32, lease_ms: u64) -> (LeaseTable, Instant) {
    let mut q = LeaseTable::new(LeaseConfig {
        lease_timeout: Duration::from_millis(lease_ms),
        max_attempts: 3,
        max_lease_batch: 100,
        backup_leases: false,
    });
    q.open_generation(CampaignId(1), "test-problem/zdt1", 0);
    q.enqueue((0..n).map(|i| (key(i), job(i))));
    let now = Instant::now();
    q.register(WorkerId(1), LeaseTable::session(SIM, 1, "a"), now);
    q.register(WorkerId(2), LeaseTable::session(SIM, 1, "b"), now);
    (q, now)
}

#[test]
fn leases_in_order_and_attempts_count() {
    let (mut q, now) = queue(5, 1000);
    let a = q.lease(WorkerId(1), 3, now).unwrap().unwrap();
    assert_eq!(
        a.iter().map(|j| j.key.unwrap().index).collect::<Vec<_>>(),
        [0, 1, 2]
    );
    assert!(a.iter().all(|j| j.attempt == 1));
    // Two pending, two workers: a fair share is one each.
    let b = q.lease(WorkerId(2), 10, now).unwrap().unwrap();
    assert_eq!(b.len(), 1);
    let c = q.lease(WorkerId(2), 10, now).unwrap().unwrap();
    assert_eq!(c.len(), 1);
    assert_eq!(q.pending_len(), 0);
    assert_eq!(q.leased_len(), 5);
    assert!(q.lease(WorkerId(9), 1, now).unwrap().is_none());
}

#[test]
fn only_the_leaseholder_with_its_attempt_may_report() {
    let (mut q, now) = queue(2, 1000);
    q.lease(WorkerId(1), 1, now).unwrap();
    assert!(matches!(
        q.begin_report(WorkerId(2), key(0), 1),
        Verdict::Reject(_)
    ));
    assert!(matches!(
        q.begin_report(WorkerId(1), key(0), 2),
        Verdict::Reject(_)
    ));
    assert!(matches!(
        q.begin_report(WorkerId(1), key(1), 1),
        Verdict::Reject(_)
    ));
    assert_eq!(q.begin_report(WorkerId(1), key(0), 1), Verdict::Accept);
    assert!(q.commit(key(0)));
    assert_eq!(q.begin_report(WorkerId(1), key(0), 1), Verdict::Duplicate);
    assert!(matches!(
        q.begin_report(
            WorkerId(1),
            JobKey {
                campaign: CampaignId(7),
                generation: 0,
                index: 0
            },
            1
        ),
        Verdict::Reject(_)
    ));
}

#[test]
fn silent_worker_loses_its_leases_and_heartbeats_keep_them() {
    let (mut q, now) = queue(4, 100);
    assert_eq!(q.lease(WorkerId(1), 2, now).unwrap().unwrap().len(), 2);
    assert_eq!(q.lease(WorkerId(2), 2, now).unwrap().unwrap().len(), 1);
    assert_eq!(q.lease(WorkerId(2), 2, now).unwrap().unwrap().len(), 1);
    let later = now + Duration::from_millis(80);
    assert_eq!(q.heartbeat(WorkerId(2), later), Some(false));
    let (gone, exhausted) = q.expire(now + Duration::from_millis(150));
    assert_eq!(gone, vec![WorkerId(1)]);
    assert!(exhausted.is_empty());
    assert_eq!(q.pending_len(), 2);
    // The returned jobs go first, with a new attempt.
    let again = q
        .lease(WorkerId(2), 10, now + Duration::from_millis(150))
        .unwrap()
        .unwrap();
    assert_eq!(again.len(), 2);
    assert!(again.iter().all(|j| j.attempt == 2));
    // Worker 1's late result is refused.
    assert!(matches!(
        q.begin_report(WorkerId(1), key(0), 1),
        Verdict::Reject(_)
    ));
}

#[test]
fn a_job_that_keeps_losing_its_worker_is_exhausted() {
    let (mut q, mut now) = queue(1, 10);
    for round in 1..=3 {
        q.register(WorkerId(1), LeaseTable::session(SIM, 1, "a"), now);
        let got = q.lease(WorkerId(1), 1, now).unwrap().unwrap();
        assert_eq!(got.len(), 1);
        now += Duration::from_millis(50);
        let (_, exhausted) = q.expire(now);
        if round < 3 {
            assert!(exhausted.is_empty());
        } else {
            assert_eq!(
                exhausted,
                vec![Exhausted {
                    key: key(0),
                    lost: 3
                }]
            );
        }
    }
    assert_eq!(q.pending_len(), 0);
    assert!(q.commit(key(0)));
}

#[test]
fn a_lease_is_at_most_a_fair_share_of_the_pending_jobs() {
    let (mut q, now) = queue(100, 1000);
    q.register(WorkerId(3), LeaseTable::session(SIM, 1, "c"), now);
    q.register(WorkerId(4), LeaseTable::session(SIM, 1, "d"), now);
    assert_eq!(q.lease(WorkerId(1), 1000, now).unwrap().unwrap().len(), 25);
    assert_eq!(q.lease(WorkerId(2), 1000, now).unwrap().unwrap().len(), 19);
    assert_eq!(q.lease(WorkerId(3), 5, now).unwrap().unwrap().len(), 5);
}

#[test]
fn drain_returns_leases_without_counting_them_lost() {
    let (mut q, now) = queue(3, 1000);
    q.drop_session(WorkerId(2));
    q.lease(WorkerId(1), 3, now).unwrap();
    assert_eq!(q.drop_session(WorkerId(1)), 3);
    q.register(WorkerId(2), LeaseTable::session(SIM, 1, "b"), now);
    let got = q.lease(WorkerId(2), 3, now).unwrap().unwrap();
    assert_eq!(got.len(), 3);
}

fn with_backups(n: u32, lease_ms: u64) -> (LeaseTable, Instant) {
    let (mut q, now) = queue(n, lease_ms);
    q.config.backup_leases = true;
    // Jobs take 1 ms: a job held longer than 16 ms is a straggler's.
    q.observe_job_ms(WorkerId(9), 1.0);
    (q, now)
}

/// Long enough after a lease for its running job to count as a straggler's.
const STRAGGLING: Duration = Duration::from_millis(20);

#[test]
fn a_running_job_is_backed_up_only_once_it_straggles() {
    let (mut q, now) = with_backups(1, 1000);
    assert_eq!(q.lease(WorkerId(1), 1, now).unwrap().unwrap().len(), 1);
    // Worker 1 holds one job and runs one at a time: it is running it.
    let soon = now + Duration::from_millis(12);
    assert!(q.lease(WorkerId(2), 1, soon).unwrap().unwrap().is_empty());
    assert_eq!(q.backups(), 0);
    let b = q.lease(WorkerId(2), 1, now + STRAGGLING).unwrap().unwrap();
    assert_eq!(indices(&b), [0]);
    assert_eq!(q.backups(), 1);
    // Without any job time observed there is no straggler.
    let (mut q, now) = queue(1, 1000);
    q.config.backup_leases = true;
    q.lease(WorkerId(1), 1, now).unwrap();
    let late = now + Duration::from_secs(60);
    assert!(q.lease(WorkerId(2), 1, late).unwrap().unwrap().is_empty());
    // Bad wall times are ignored.
    q.observe_job_ms(WorkerId(9), f64::NAN);
    q.observe_job_ms(WorkerId(9), -1.0);
    assert!(q.lease(WorkerId(2), 1, late).unwrap().unwrap().is_empty());
}

#[test]
fn jobs_finished_since_the_holders_last_report_are_not_backed_up() {
    let (mut q, now) = with_backups(6, 1000);
    // Worker 1's own jobs take 10 ms (the farm's average is still ~1 ms).
    q.observe_job_ms(WorkerId(1), 10.0);
    let job_ms = q.workers[&WorkerId(1)].job_ms.unwrap();
    assert_eq!(job_ms, 10.0);
    // Worker 1 holds all six (it asks twice: a fair share is half the pending).
    assert_eq!(q.lease(WorkerId(1), 6, now).unwrap().unwrap().len(), 3);
    assert_eq!(q.lease(WorkerId(1), 6, now).unwrap().unwrap().len(), 2);
    assert_eq!(q.lease(WorkerId(1), 6, now).unwrap().unwrap().len(), 1);
    q.note_report(WorkerId(1), now);
    // 2.5 job times later it has finished two (unreported) and runs the third:
    // three are behind it, the newest first; then nothing.
    let later = now + Duration::from_secs_f64(2.5 * job_ms / 1e3);
    let mut got = Vec::new();
    for _ in 0..5 {
        for i in indices(&q.lease(WorkerId(2), 1, later).unwrap().unwrap()) {
            // Idle again at once (a backup copy finishes in no time here).
            assert_eq!(q.begin_report(WorkerId(2), key(i), 2), Verdict::Accept);
            assert!(q.commit(key(i)));
            got.push(i);
        }
    }
    assert_eq!(got, [5, 4, 3]);
}

#[test]
fn a_queued_job_straggles_only_after_the_jobs_ahead_of_it_had_their_time() {
    let (mut q, now) = with_backups(3, 1000);
    // Jobs take 1 ms; worker 1 holds jobs 0, 1, 2 (0, 1 and 2 jobs ahead of them).
    for _ in 0..3 {
        q.lease(WorkerId(1), 1, now).unwrap();
    }
    // 16.5 ms later job 0 has been held 16 job times past its start; job 1 was
    // queued behind one job and job 2 behind two, so they are not straggling yet.
    let b = q
        .lease(WorkerId(2), 1, now + Duration::from_micros(16_500))
        .unwrap();
    assert_eq!(indices(&b.unwrap()), [0]);
    let b = q
        .lease(WorkerId(2), 1, now + Duration::from_micros(16_500))
        .unwrap();
    assert!(
        b.unwrap().is_empty(),
        "a worker holding a backup is not idle"
    );
}

fn notice(drained: bool, news: bool) -> DrainNotice {
    DrainNotice { drained, news }
}

fn indices(jobs: &[v1::Job]) -> Vec<u32> {
    jobs.iter().map(|j| j.key.unwrap().index).collect()
}

#[test]
fn a_busy_worker_hears_once_that_the_queue_drained() {
    let (mut q, now) = queue(3, 1000);
    assert_eq!(q.note_drained(WorkerId(2)), notice(false, false));
    assert_eq!(q.lease(WorkerId(1), 2, now).unwrap().unwrap().len(), 2);
    assert_eq!(q.note_drained(WorkerId(1)), notice(false, false));
    // Worker 2 takes the last job: drained, news to each holder once.
    assert_eq!(q.lease(WorkerId(2), 2, now).unwrap().unwrap().len(), 1);
    assert_eq!(q.note_drained(WorkerId(2)), notice(true, true));
    assert_eq!(q.note_drained(WorkerId(1)), notice(true, true));
    assert_eq!(q.note_drained(WorkerId(1)), notice(true, false));
    // Holding nothing: never news (it keeps waiting for work).
    q.register(WorkerId(3), LeaseTable::session(SIM, 1, "c"), now);
    assert_eq!(q.note_drained(WorkerId(3)), notice(true, false));
    // New work, then drained again: news again.
    q.enqueue([(
        JobKey {
            campaign: CampaignId(1),
            generation: 0,
            index: 9,
        },
        job(9),
    )]);
    assert_eq!(q.note_drained(WorkerId(1)), notice(false, false));
    assert_eq!(q.lease(WorkerId(1), 1, now).unwrap().unwrap().len(), 1);
    assert_eq!(q.note_drained(WorkerId(1)), notice(true, true));
    assert_eq!(q.note_drained(WorkerId(99)), notice(true, false));
}

#[test]
fn an_idle_worker_backs_up_the_newest_lease_and_the_first_result_wins() {
    let (mut q, now) = with_backups(4, 1000);
    assert_eq!(
        indices(&q.lease(WorkerId(1), 2, now).unwrap().unwrap()),
        [0, 1]
    );
    assert_eq!(
        indices(&q.lease(WorkerId(2), 2, now).unwrap().unwrap()),
        [2]
    );
    assert_eq!(
        indices(&q.lease(WorkerId(1), 2, now).unwrap().unwrap()),
        [3]
    );
    // Worker 2 is not idle yet: nothing.
    assert!(q.lease(WorkerId(2), 5, now).unwrap().unwrap().is_empty());
    assert_eq!(q.begin_report(WorkerId(2), key(2), 1), Verdict::Accept);
    assert!(q.commit(key(2)));
    // Idle now: a backup of worker 1's newest job, one per evaluation thread.
    let b = q.lease(WorkerId(2), 5, now).unwrap().unwrap();
    assert_eq!(indices(&b), [3]);
    assert_eq!(b[0].attempt, 2);
    assert_eq!(q.backups(), 1);
    // Already backed up, and worker 1 is not idle: nothing more for either.
    assert!(q.lease(WorkerId(1), 5, now).unwrap().unwrap().is_empty());
    assert!(q.lease(WorkerId(2), 5, now).unwrap().unwrap().is_empty());
    // The backup reports first: stored; worker 1 is told to skip the job, and its
    // own result is a duplicate while the copy is written and after.
    assert_eq!(q.begin_report(WorkerId(2), key(3), 2), Verdict::Accept);
    assert_eq!(q.take_cancelled(WorkerId(1)), vec![key(3)]);
    assert!(q.take_cancelled(WorkerId(1)).is_empty());
    assert_eq!(q.begin_report(WorkerId(1), key(3), 1), Verdict::Duplicate);
    assert!(q.commit(key(3)));
    assert_eq!(q.begin_report(WorkerId(1), key(3), 1), Verdict::Duplicate);
    assert_eq!(q.leased_len(), 2);
    // A late copy after the campaign completed is a duplicate too; after a cancel,
    // a result is refused.
    q.remove_campaign(CampaignId(1), true);
    assert_eq!(q.begin_report(WorkerId(1), key(3), 1), Verdict::Duplicate);
    let (mut q, now) = with_backups(1, 1000);
    q.lease(WorkerId(1), 1, now).unwrap();
    q.remove_campaign(CampaignId(1), false);
    assert!(matches!(
        q.begin_report(WorkerId(1), key(0), 1),
        Verdict::Reject(_)
    ));
}

#[test]
fn the_primary_may_win_and_the_backup_is_cancelled() {
    let (mut q, now) = with_backups(1, 1000);
    assert_eq!(q.lease(WorkerId(1), 1, now).unwrap().unwrap().len(), 1);
    assert_eq!(
        q.lease(WorkerId(2), 1, now + STRAGGLING).unwrap().unwrap()[0].attempt,
        2
    );
    assert_eq!(q.begin_report(WorkerId(1), key(0), 1), Verdict::Accept);
    assert_eq!(q.take_cancelled(WorkerId(2)), vec![key(0)]);
    assert_eq!(q.begin_report(WorkerId(2), key(0), 2), Verdict::Duplicate);
    // The write fails: the job is the reporter's again, under its attempt.
    q.abort_report(key(0), now);
    assert!(matches!(
        q.begin_report(WorkerId(2), key(0), 2),
        Verdict::Reject(_)
    ));
    assert_eq!(q.begin_report(WorkerId(1), key(0), 1), Verdict::Accept);
    assert!(q.commit(key(0)));
    // Both sessions are idle again.
    assert!(q.workers()[&WorkerId(1)].leases.is_empty());
    assert!(q.workers()[&WorkerId(2)].leases.is_empty());
}

#[test]
fn a_backed_up_job_stays_with_the_holder_that_is_left() {
    let (mut q, now) = with_backups(2, 100);
    assert_eq!(
        indices(&q.lease(WorkerId(1), 2, now).unwrap().unwrap()),
        [0]
    );
    assert_eq!(
        indices(&q.lease(WorkerId(1), 2, now).unwrap().unwrap()),
        [1]
    );
    assert_eq!(
        indices(&q.lease(WorkerId(2), 1, now).unwrap().unwrap()),
        [1]
    );
    // Worker 1 falls silent: job 1 stays with its backup, job 0 is re-queued.
    let later = now + Duration::from_millis(80);
    q.heartbeat(WorkerId(2), later);
    let (gone, exhausted) = q.expire(now + Duration::from_millis(150));
    assert_eq!(gone, vec![WorkerId(1)]);
    assert!(exhausted.is_empty());
    assert_eq!(q.pending_len(), 1);
    assert_eq!(q.begin_report(WorkerId(2), key(1), 2), Verdict::Accept);
    // A drained backup holder leaves the job with its primary.
    let (mut q, now) = with_backups(1, 1000);
    q.lease(WorkerId(1), 1, now).unwrap();
    q.lease(WorkerId(2), 1, now + STRAGGLING).unwrap();
    assert_eq!(q.drop_session(WorkerId(2)), 0);
    assert_eq!(q.begin_report(WorkerId(1), key(0), 1), Verdict::Accept);
    // A drained primary hands it to the backup holder.
    let (mut q, now) = with_backups(1, 1000);
    q.lease(WorkerId(1), 1, now).unwrap();
    q.lease(WorkerId(2), 1, now + STRAGGLING).unwrap();
    assert_eq!(q.drop_session(WorkerId(1)), 1);
    assert_eq!(q.pending_len(), 0);
    assert_eq!(q.begin_report(WorkerId(2), key(0), 2), Verdict::Accept);
}

#[test]
fn incompatible_workers_get_nothing_and_a_reason() {
    let mut q = LeaseTable::new(LeaseConfig::default());
    q.open_generation(CampaignId(1), "wing-sim/2.0.0+abc", 0);
    let mut j = job(0);
    j.sim_version = "wing-sim/2.0.0+abc".into();
    q.enqueue([(key(0), j)]);
    let now = Instant::now();
    q.register(
        WorkerId(1),
        LeaseTable::session("wing-sim/1.1.0", 1, "old"),
        now,
    );
    assert!(q.lease(WorkerId(1), 1, now).is_err());
    q.register(
        WorkerId(2),
        LeaseTable::session("wing-sim/2.0.0", 1, "new"),
        now,
    );
    assert_eq!(q.lease(WorkerId(2), 1, now).unwrap().unwrap().len(), 1);
    assert!(compatible("wing-sim/2.0.0", "test-problem/zdt1"));
    assert!(!compatible("wing-sim/2.0", "wing-sim/2.0.0+abc"));
}

fn objectives(values: &[f64]) -> Evaluation {
    Evaluation {
        outcome: nsga::Outcome::Evaluated {
            objectives: values.to_vec(),
            violations: Vec::new(),
        },
        lift_mean_n: None,
        lift_cycle_sd_n: None,
        power_mean_w: None,
        peak_torque_nm: None,
        peak_twist_rad: None,
        diagnostics: None,
        wall_time_ms: 1.0,
    }
}

fn opinion(worker: u64, values: &[f64], attempt: u32) -> Opinion {
    Opinion {
        source: Source::Worker(WorkerId(worker as i64)),
        evaluation: objectives(values),
        attempt,
    }
}

#[test]
fn a_checked_job_goes_to_a_second_worker_and_agreement_settles_it() {
    let (mut q, now) = queue(1, 1000);
    q.require_check(key(0), Check::sampled());
    let a = q.lease(WorkerId(1), 1, now).unwrap().unwrap();
    assert_eq!(
        q.begin_report(WorkerId(1), key(0), a[0].attempt),
        Verdict::Accept
    );
    let d = q.add_opinion(key(0), opinion(1, &[0.5, 0.25], a[0].attempt));
    assert!(
        matches!(d, Some(Decision::Another { disputed: false })),
        "{d:?}"
    );
    q.requeue_for_opinion(key(0));
    // Not to the worker that computed it...
    assert!(q.lease(WorkerId(1), 1, now).unwrap().unwrap().is_empty());
    assert!(q.another_worker_for(key(0)));
    // ...to the other, under a new attempt.
    let b = q.lease(WorkerId(2), 1, now).unwrap().unwrap();
    assert_eq!(b.len(), 1);
    assert!(b[0].attempt > a[0].attempt);
    assert_eq!(
        q.begin_report(WorkerId(2), key(0), b[0].attempt),
        Verdict::Accept
    );
    let Some(Decision::Agreed {
        agreed,
        liars,
        verifies,
    }) = q.add_opinion(key(0), opinion(2, &[0.5, 0.25], b[0].attempt))
    else {
        panic!("two equal opinions agree");
    };
    assert!(liars.is_empty());
    assert!(verifies.is_none());
    assert_eq!(agreed.source, Source::Worker(WorkerId(1)));
    assert!(q.commit(key(0)));
}

#[test]
fn a_disagreement_is_decided_by_a_third_opinion_and_names_the_liar() {
    let (mut q, now) = queue(1, 1000);
    q.require_check(key(0), Check::sampled());
    let a = q.lease(WorkerId(1), 1, now).unwrap().unwrap();
    q.begin_report(WorkerId(1), key(0), a[0].attempt);
    q.add_opinion(key(0), opinion(1, &[0.5, 0.2], a[0].attempt));
    q.requeue_for_opinion(key(0));
    let b = q.lease(WorkerId(2), 1, now).unwrap().unwrap();
    q.begin_report(WorkerId(2), key(0), b[0].attempt);
    let d = q.add_opinion(key(0), opinion(2, &[0.5, 0.25], b[0].attempt));
    assert!(
        matches!(d, Some(Decision::Another { disputed: true })),
        "{d:?}"
    );
    // Only two workers, both heard: no worker can decide, the coordinator must.
    assert!(!q.another_worker_for(key(0)));
    let Some(Decision::Agreed { agreed, liars, .. }) = q.add_opinion(
        key(0),
        Opinion {
            source: Source::Coordinator,
            evaluation: objectives(&[0.5, 0.25]),
            attempt: 1,
        },
    ) else {
        panic!("the coordinator's opinion decides");
    };
    assert_eq!(liars, vec![WorkerId(1)]);
    assert_eq!(agreed.source, Source::Worker(WorkerId(2)));
    // Bits, not values: -0.0 is not 0.0.
    assert!(!objectives(&[0.0]).same_result(&objectives(&[-0.0])));
}

#[test]
fn a_quarantined_worker_is_refused_and_its_opinions_forgotten() {
    let (mut q, now) = queue(2, 1000);
    q.require_check(key(0), Check::sampled());
    let a = q.lease(WorkerId(1), 2, now).unwrap().unwrap();
    assert_eq!(a.len(), 1, "a fair share of two jobs for two workers");
    q.begin_report(WorkerId(1), key(0), a[0].attempt);
    q.add_opinion(key(0), opinion(1, &[0.5, 0.2], a[0].attempt));
    q.requeue_for_opinion(key(0));
    q.quarantine(WorkerId(1));
    assert!(q.is_quarantined(WorkerId(1)));
    assert!(matches!(
        q.refuse_quarantined(WorkerId(1)),
        Err(crate::Error::Quarantined { .. })
    ));
    assert!(q.refuse_quarantined(WorkerId(2)).is_ok());
    assert!(!q.is_registered(WorkerId(1)));
    // Its opinion is gone: the honest worker's is the first, and another is needed.
    let b = q.lease(WorkerId(2), 2, now).unwrap().unwrap();
    assert!(b.iter().any(|j| j.key.unwrap().index == 0));
    q.begin_report(WorkerId(2), key(0), b[0].attempt);
    let d = q.add_opinion(key(0), opinion(2, &[0.5, 0.25], b[0].attempt));
    assert!(
        matches!(d, Some(Decision::Another { disputed: false })),
        "{d:?}"
    );
}

#[test]
fn a_cached_result_is_verified_only_by_another_worker_agreeing() {
    let (mut q, now) = queue(1, 1000);
    let from = JobKey {
        campaign: CampaignId(7),
        generation: 3,
        index: 4,
    };
    q.require_check(
        key(0),
        Check::of_cached(from, WorkerId(1), objectives(&[0.1, 0.9])),
    );
    // Its author may not verify it.
    assert!(q.lease(WorkerId(1), 1, now).unwrap().unwrap().is_empty());
    let b = q.lease(WorkerId(2), 1, now).unwrap().unwrap();
    q.begin_report(WorkerId(2), key(0), b[0].attempt);
    let Some(Decision::Agreed {
        verifies, liars, ..
    }) = q.add_opinion(key(0), opinion(2, &[0.1, 0.9], b[0].attempt))
    else {
        panic!("agreement");
    };
    assert_eq!(verifies, Some(from));
    assert!(liars.is_empty());
}

#[test]
fn sampling_takes_about_the_share_asked_and_none_at_zero() {
    let q = LeaseTable::new(LeaseConfig::default()).with_sample(0.1);
    let keys = (0..20_000).map(|i| JobKey {
        campaign: CampaignId(1),
        generation: i / 100,
        index: i % 100,
    });
    let n = keys.clone().filter(|k| q.sampled(*k)).count();
    // Binomial(20000, 0.1): sd ≈ 42; 6 sd either side.
    assert!((1750..=2250).contains(&n), "{n} of 20000 sampled at 0.1");
    let none = LeaseTable::new(LeaseConfig::default());
    assert!(keys.clone().all(|k| !none.sampled(k)));
    let all = LeaseTable::new(LeaseConfig::default()).with_sample(1.0);
    assert!(keys.clone().all(|k| all.sampled(k)));
}

#[test]
fn a_checked_job_never_returns_to_a_worker_that_held_it() {
    let (mut q, now) = queue(1, 1000);
    q.require_check(key(0), Check::sampled());
    let a = q.lease(WorkerId(1), 1, now).unwrap().unwrap();
    assert_eq!(a.len(), 1);
    // Worker 2 would skip it after being told it was done by worker 1: it held it as a
    // backup, so it may not take it back; and worker 1 computed it. Nobody can: the
    // coordinator must.
    q.jobs
        .get_mut(&key(0))
        .unwrap()
        .check
        .as_mut()
        .unwrap()
        .leased_to(WorkerId(2));
    q.begin_report(WorkerId(1), key(0), a[0].attempt);
    q.add_opinion(key(0), opinion(1, &[0.5, 0.25], a[0].attempt));
    q.requeue_for_opinion(key(0));
    assert!(q.lease(WorkerId(2), 1, now).unwrap().unwrap().is_empty());
    assert!(!q.another_worker_for(key(0)));
    assert_eq!(q.stranded_checks(), vec![key(0)]);
    // A new worker may.
    q.register(WorkerId(3), LeaseTable::session(SIM, 1, "c"), now);
    assert!(q.another_worker_for(key(0)));
    assert!(q.stranded_checks().is_empty());
}

#[test]
fn a_push_is_no_sign_of_life_and_goes_only_to_a_worker_heard_from_lately() {
    let (mut q, now) = queue(6, 900);
    // Heard from at registration: pushed to.
    assert_eq!(q.push(WorkerId(1), 2, now).unwrap().unwrap().len(), 2);
    // Silent past two heartbeat intervals (600 ms of 900): pushed nothing, and the
    // pushes did not keep its session alive.
    let later = now + Duration::from_millis(700);
    assert!(q.push(WorkerId(1), 2, later).unwrap().unwrap().is_empty());
    // A heartbeat makes a worker fresh again.
    q.heartbeat(WorkerId(2), later);
    assert_eq!(q.push(WorkerId(2), 2, later).unwrap().unwrap().len(), 2);
    let (gone, _) = q.expire(now + Duration::from_millis(1000));
    assert_eq!(gone, [WorkerId(1)]);
}

#[test]
fn a_new_stream_keeps_the_jobs_it_holds_and_returns_the_rest() {
    let (mut q, now) = queue(6, 1000);
    let token = q.open_stream(WorkerId(1), &HashSet::new(), now).unwrap();
    assert!(q.is_current_stream(WorkerId(1), token));
    // Six pending, two workers: a fair share of three.
    let got = q.push(WorkerId(1), 4, now).unwrap().unwrap();
    assert_eq!(got.len(), 3);
    assert_eq!(q.pending_len(), 3);
    let held: HashSet<JobKey> = [key(0), key(1)].into();
    let newer = q.open_stream(WorkerId(1), &held, now).unwrap();
    assert!(!q.is_current_stream(WorkerId(1), token));
    assert!(q.is_current_stream(WorkerId(1), newer));
    assert_eq!((q.leased_len(), q.pending_len()), (2, 4));
    // The returned job is at the front of the queue, leased next as attempt 2.
    let again = q.push(WorkerId(2), 10, now).unwrap().unwrap();
    assert_eq!(again[0].key.unwrap().index, 2, "{again:?}");
    assert_eq!(again[0].attempt, 2, "{again:?}");
    assert!(q.open_stream(WorkerId(9), &HashSet::new(), now).is_none());
}
