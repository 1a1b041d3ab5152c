//! One registration ("session") on the coordinator's `Work` stream: credit out, jobs
//! in, results out in batches, acknowledgements in, heartbeats out.
//!
//! # The stream
//!
//! * **Credit.** The worker keeps `capacity + lease_size` jobs leased and not done:
//!   when at most `capacity + lease_size − 1` are (jobs held plus credit the
//!   coordinator has not used), it grants `lease_size` more, sized to
//!   ~`lease_target_ms` of work per thread. Credit is taken from the pool's lease slots
//!   ([`Shared::lease_slots`]) as the unary lease was, so a finished chunk's slots wake
//!   the grant once per `lease_size` jobs, not once per job. The coordinator pushes
//!   jobs as soon as they are queued, never more than the credit.
//! * **Reports** go out as a `results` batch when `report_batch_max` results wait,
//!   when the oldest has waited `report_flush_ms`, at once when every leased job is
//!   done, and at once when the coordinator says its queue has drained (the
//!   generation's last jobs are out). A batch is kept until its acknowledgement, which
//!   the coordinator sends once the results are stored.
//! * **Heartbeats** every `heartbeat_interval_ms`; every other message counts too.
//!
//! # A stream that breaks
//!
//! UNAVAILABLE and the other transient statuses, or the stream simply ending (the
//! coordinator stopping), keep the registration: the worker opens a new stream under
//! the same id with backoff, naming the jobs it still holds (received and not
//! acknowledged), and sends its unacknowledged batches again (a repeat is a no-op
//! by job key). Jobs keep running meanwhile. Credit the coordinator had not used goes
//! back to the lease slots: the new stream grants afresh.
//!
//! NOT_FOUND (the coordinator does not know this id: it restarted or expired us) ends
//! the registration: its queued jobs and unsent results are dropped (the coordinator
//! re-queues those jobs) and the worker registers again. PERMISSION_DENIED or
//! FAILED_PRECONDITION (quarantined, or no campaign this worker can run) ends the
//! worker after it drains. Anything else ends the registration after a best-effort
//! Drain, so its leases return at once.
//!
//! # Leaving
//!
//! On shutdown or a drain request the threads skip jobs not started, the running ones
//! finish, every result is sent and acknowledged, then `drain` returns the leases
//! left; all of it within `drain_timeout_ms`, reconnecting if need be.

use std::collections::{BTreeMap, HashSet};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use flapfarm_proto::v1::{
    self, coordinator_message::Message as In, worker_message::Message as Out,
};
use tokio::sync::mpsc;
use tonic::{Code, Request, Status, Streaming};
use tracing::{debug, error, info, warn};

use crate::Error;
use crate::config::WorkerConfig;
use crate::pool::{self, Done, Shared, Submitter};
use crate::run::{Client, Ending, Worker};
use eval::wire::SimVersionMemo;
use flapfarm_rpc::Backoff;

/// Timeout of opening a stream, and of a unary Drain.
const CALL_TIMEOUT: Duration = Duration::from_secs(30);

/// Messages buffered towards the coordinator before sending waits.
const OUTBOUND_BUFFER: usize = 64;

/// A job key as a tuple (campaign, generation, index).
type Key = (i64, u32, u32);

fn key_of(k: Option<&v1::JobKey>) -> Option<Key> {
    k.map(|k| (k.campaign_id, k.generation, k.index))
}

fn wire_key((campaign_id, generation, index): Key) -> v1::JobKey {
    v1::JobKey {
        campaign_id,
        generation,
        index,
    }
}

/// One registration's state: it outlives the streams that carry it.
pub(crate) struct Session {
    pub worker_id: i64,
    pub epoch: u64,
    pub heartbeat: Duration,
    /// Results collected and not yet sent.
    batch: Vec<v1::JobResult>,
    /// When the oldest result of `batch` was collected.
    oldest: Option<Instant>,
    /// Jobs received and not acknowledged as reported (nor cancelled).
    held: HashSet<Key>,
    /// Batches sent and not acknowledged, by sequence number.
    unacked: BTreeMap<u64, Vec<v1::JobResult>>,
    next_seq: u64,
    /// Leaving: give up at this time.
    leaving: Option<Instant>,
    /// `drain` was sent on the current stream.
    drain_sent: bool,
    /// Why the worker leaves with an error once drained (a job of another simulator
    /// version).
    refusal: Option<Error>,
    versions: SimVersionMemo,
}

impl Session {
    pub fn new(worker_id: i64, epoch: u64, heartbeat: Duration) -> Session {
        Session {
            worker_id,
            epoch,
            heartbeat,
            batch: Vec::new(),
            oldest: None,
            held: HashSet::new(),
            unacked: BTreeMap::new(),
            next_seq: 1,
            leaving: None,
            drain_sent: false,
            refusal: None,
            versions: SimVersionMemo::default(),
        }
    }
}

/// One open stream.
struct Link {
    tx: mpsc::Sender<v1::WorkerMessage>,
    rx: Streaming<v1::CoordinatorMessage>,
    /// Credit granted on this stream and not yet used by pushed jobs; its lease slots
    /// are taken.
    unused: usize,
}

/// How one stream ended.
enum StreamEnd {
    /// Open another under the same registration.
    Broken(String),
    /// The registration (or the worker) is done.
    Done(Ending),
}

impl Worker<'_> {
    /// Run one registration over as many streams as it takes, until it ends.
    pub(crate) async fn session(&mut self, mut s: Session) -> Ending {
        let mut backoff = Backoff::new(self.config.backoff_initial_ms, self.config.backoff_max_ms);
        let submitter = self.pool.submitter();
        let ending = loop {
            let end = match self.open(&s).await {
                Ok(mut link) => {
                    backoff.reset();
                    let end = self.stream(&mut s, &mut link, &submitter).await;
                    self.pool.shared.lease_slots.add_permits(link.unused);
                    end
                }
                Err(status) => classify(&status, "Work"),
            };
            match end {
                StreamEnd::Done(ending) => break ending,
                StreamEnd::Broken(why) => {
                    if s.leaving.is_some_and(|t| Instant::now() >= t) {
                        self.give_up(&mut s);
                        break Ending::Leave(Ok(()));
                    }
                    let delay = backoff.next_delay();
                    if backoff.attempts() == 1 || backoff.attempts().is_multiple_of(10) {
                        warn!(
                            attempt = backoff.attempts(),
                            "work stream lost ({why}); reopening in {delay:?}"
                        );
                    } else {
                        debug!("work stream lost ({why}); reopening in {delay:?}");
                    }
                    tokio::select! {
                        () = tokio::time::sleep(delay) => {}
                        () = self.wait_leave(), if s.leaving.is_none() => self.start_leaving(&mut s),
                    }
                }
            }
        };
        match ending {
            Ending::Leave(Ok(())) => Ending::Leave(s.refusal.take().map_or(Ok(()), Err)),
            Ending::Leave(Err(e)) => {
                // Refused on a stream that is gone: return the leases by the unary call.
                self.drain_unary(&s, Instant::now() + self.config.drain_timeout())
                    .await;
                Ending::Leave(Err(e))
            }
            Ending::Lost(why) => {
                self.abandon(&mut s);
                Ending::Lost(why)
            }
            Ending::Reset(why) => {
                self.abandon(&mut s);
                self.drain_unary(&s, Instant::now() + Duration::from_secs(2))
                    .await;
                Ending::Reset(why)
            }
        }
    }

    /// Open a stream: `open` with the jobs held, then the unacknowledged batches again.
    async fn open(&self, s: &Session) -> Result<Link, Status> {
        let (tx, rx) = mpsc::channel(OUTBOUND_BUFFER);
        let open = v1::WorkOpen {
            worker_id: s.worker_id,
            credit: 0,
            held: s.held.iter().copied().map(wire_key).collect(),
        };
        // The buffer holds the open message whatever the coordinator does.
        let _ = tx.try_send(message(Out::Open(open)));
        let mut client: Client = self.client.clone();
        let request = Request::new(tokio_stream::wrappers::ReceiverStream::new(rx));
        let answer = tokio::time::timeout(CALL_TIMEOUT, client.work(request))
            .await
            .map_err(|_| Status::deadline_exceeded("opening the work stream timed out"))??;
        let link = Link {
            tx,
            rx: answer.into_inner(),
            unused: 0,
        };
        for (seq, results) in &s.unacked {
            let batch = v1::ResultBatch {
                seq: *seq,
                results: results.clone(),
            };
            link.tx
                .send(message(Out::Results(batch)))
                .await
                .map_err(|_| Status::unavailable("the work stream closed while resending"))?;
        }
        Ok(link)
    }

    /// Serve one stream until it ends.
    async fn stream(
        &mut self,
        s: &mut Session,
        link: &mut Link,
        submitter: &Submitter,
    ) -> StreamEnd {
        let shared = self.pool.shared.clone();
        s.drain_sent = false;
        let mut heart = tokio::time::interval(s.heartbeat);
        heart.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        heart.tick().await;
        loop {
            if let Some(end) = self.maybe_drain(s, link).await {
                return end;
            }
            let grant = lease_size(self.config, &shared);
            let flush_at = s.oldest.map(|t| t + self.config.flush_interval());
            let leaving = s.leaving;
            tokio::select! {
                biased;
                () = self.wait_leave(), if leaving.is_none() => self.start_leaving(s),
                () = sleep_until_opt(leaving) => {
                    self.give_up(s);
                    return StreamEnd::Done(Ending::Leave(Ok(())));
                }
                m = link.rx.message() => {
                    let m = match m {
                        Ok(Some(m)) => m,
                        Ok(None) => return StreamEnd::Broken("the coordinator ended the stream".into()),
                        Err(status) => return classify(&status, "Work"),
                    };
                    if let Some(end) = self.take(s, link, m, submitter).await {
                        return end;
                    }
                }
                () = shared.results_ready.notified() => {
                    self.collect(s, false);
                    if s.batch.is_empty() {
                        // Nothing of this registration's (stale chunks only): the next
                        // result must wake us again.
                        self.collect(s, true);
                    }
                    let idle = shared.in_flight.load(Ordering::Acquire) == 0;
                    let due = s.batch.len() >= self.config.report_batch_max
                        || (idle && !s.batch.is_empty());
                    if due && let Err(end) = self.flush(s, link).await {
                        return end;
                    }
                }
                room = wait_for_lease_room(self.config, &shared, grant, link.unused), if leaving.is_none() => {
                    let Some(room) = room else {
                        return StreamEnd::Done(Ending::Leave(Ok(())));
                    };
                    room.hold(grant);
                    link.unused += grant;
                    let credit = u32::try_from(grant).unwrap_or(u32::MAX);
                    if send(link, Out::Credit(credit)).await.is_err() {
                        return StreamEnd::Broken("the work stream closed".into());
                    }
                }
                () = sleep_until_opt(flush_at) => {
                    if let Err(end) = self.flush(s, link).await {
                        return end;
                    }
                }
                _ = heart.tick() => {
                    if send(link, Out::Heartbeat(true)).await.is_err() {
                        return StreamEnd::Broken("the work stream closed".into());
                    }
                }
            }
        }
    }

    /// One message from the coordinator.
    async fn take(
        &self,
        s: &mut Session,
        link: &mut Link,
        m: v1::CoordinatorMessage,
        submitter: &Submitter,
    ) -> Option<StreamEnd> {
        let shared = &self.pool.shared;
        match m.message? {
            In::Jobs(batch) => return self.queue_jobs(s, link, batch.jobs, submitter),
            In::Ack(ack) => self.acknowledged(s, ack),
            In::Cancelled(c) => {
                shared.cancel(&c.keys);
                for k in &c.keys {
                    if let Some(k) = key_of(Some(k)) {
                        s.held.remove(&k);
                    }
                }
            }
            // The generation's last jobs are out: what is held now is stored while
            // they run, not after them.
            In::QueueDrained(_) => {
                if let Err(end) = self.flush(s, link).await {
                    return Some(end);
                }
            }
            In::DrainRequested(_) => {
                info!("the coordinator asked this worker to drain");
                self.start_leaving(s);
            }
            In::Drained(d) => {
                info!(
                    worker_id = s.worker_id,
                    returned_leases = d.returned_leases,
                    "drained"
                );
                return Some(StreamEnd::Done(Ending::Leave(Ok(()))));
            }
        }
        None
    }

    /// Queue pushed jobs on the threads, after checking their simulator version.
    fn queue_jobs(
        &self,
        s: &mut Session,
        link: &mut Link,
        jobs: Vec<v1::Job>,
        submitter: &Submitter,
    ) -> Option<StreamEnd> {
        let shared = &self.pool.shared;
        for job in &jobs {
            // A task that cannot be decoded fails as a result; a decodable one of another
            // version is not run at all.
            if let Ok(mine) = s.versions.expected(job)
                && mine != job.sim_version
            {
                error!(key = ?job.key, "received a job of sim_version {:?}, this worker runs {mine:?}: not running it; leaving", job.sim_version);
                s.refusal = Some(Error::SimVersionMismatch {
                    job: job.sim_version.clone(),
                    worker: mine,
                });
                self.start_leaving(s);
                // Its slots were granted: the unrun jobs return them.
                link.unused = link.unused.saturating_sub(jobs.len());
                self.pool.shared.lease_slots.add_permits(jobs.len());
                return None;
            }
        }
        let n = jobs.len();
        if n > link.unused {
            warn!(
                jobs = n,
                credit = link.unused,
                "the coordinator pushed more jobs than its credit"
            );
            if let Ok(p) = shared
                .lease_slots
                .try_acquire_many(u32::try_from(n - link.unused).unwrap_or(u32::MAX))
            {
                p.forget();
            }
        }
        link.unused = link.unused.saturating_sub(n);
        s.held
            .extend(jobs.iter().filter_map(|j| key_of(j.key.as_ref())));
        shared.lease_calls.fetch_add(1, Ordering::Relaxed);
        shared.jobs_leased.fetch_add(n as u64, Ordering::Relaxed);
        shared.in_flight.fetch_add(n, Ordering::AcqRel);
        submitter.submit(s.epoch, jobs);
        None
    }

    /// A batch is stored: forget it and the jobs it carried.
    fn acknowledged(&self, s: &mut Session, ack: v1::ResultAck) {
        let shared = &self.pool.shared;
        let Some(results) = s.unacked.remove(&ack.seq) else {
            // A batch resent on a new stream and acknowledged on both.
            return;
        };
        for r in &results {
            if let Some(k) = key_of(r.key.as_ref()) {
                s.held.remove(&k);
            }
        }
        shared.report_calls.fetch_add(1, Ordering::Relaxed);
        shared.reported.fetch_add(
            u64::from(ack.accepted) + u64::from(ack.duplicates),
            Ordering::Relaxed,
        );
        shared
            .rejected
            .fetch_add(ack.rejected.len() as u64, Ordering::Relaxed);
        for why in &ack.rejected {
            warn!(worker_id = s.worker_id, "result rejected: {why}");
        }
        debug!(
            results = results.len(),
            accepted = ack.accepted,
            duplicates = ack.duplicates,
            "reported"
        );
    }

    /// Leaving, once every job has finished and every result is acknowledged: send
    /// `drain` (once per stream).
    async fn maybe_drain(&self, s: &mut Session, link: &mut Link) -> Option<StreamEnd> {
        s.leaving?;
        if s.drain_sent || self.pool.shared.in_flight.load(Ordering::Acquire) != 0 {
            return None;
        }
        self.collect(s, false);
        if !s.batch.is_empty() {
            if let Err(end) = self.flush(s, link).await {
                return Some(end);
            }
            return None;
        }
        if !s.unacked.is_empty() {
            return None;
        }
        s.drain_sent = true;
        send(link, Out::Drain(true))
            .await
            .err()
            .map(|()| StreamEnd::Broken("the work stream closed".into()))
    }

    /// Stop taking work: skip jobs not started, finish the rest, report, drain.
    fn start_leaving(&self, s: &mut Session) {
        if s.leaving.is_none() {
            info!("leaving: finishing running jobs, then draining");
            s.leaving = Some(Instant::now() + self.config.drain_timeout());
            self.pool.shared.stopping.store(true, Ordering::Relaxed);
            // Wake the loop even if no job is running.
            self.pool.shared.results_ready.notify_one();
        }
    }

    /// The drain timeout passed while leaving: what was not acknowledged is dropped
    /// (its leases expire).
    fn give_up(&self, s: &mut Session) {
        self.collect(s, false);
        let n = s.batch.len() + s.unacked.values().map(Vec::len).sum::<usize>();
        if n > 0 {
            warn!(
                results = n,
                "coordinator unreachable while leaving; results dropped (their leases expire)"
            );
        }
        self.pool
            .shared
            .dropped
            .fetch_add(n as u64, Ordering::Relaxed);
    }

    /// Take the finished chunks from the pool's done list (`reporting`: all of them are
    /// about to be sent).
    fn collect(&self, s: &mut Session, reporting: bool) {
        for d in self.pool.shared.take_done(reporting) {
            self.accept(s, d);
        }
    }

    /// Keep a finished chunk's results if they belong to this registration.
    fn accept(&self, s: &mut Session, d: Done) {
        let shared = &self.pool.shared;
        if d.epoch == s.epoch {
            if s.oldest.is_none() && !d.results.is_empty() {
                s.oldest = Some(Instant::now());
            }
            s.batch.extend(d.results);
        } else {
            shared
                .dropped
                .fetch_add(d.results.len() as u64, Ordering::Relaxed);
        }
    }

    /// Send the waiting results as one batch, kept until acknowledged.
    async fn flush(&self, s: &mut Session, link: &mut Link) -> Result<(), StreamEnd> {
        self.collect(s, true);
        s.oldest = None;
        if s.batch.is_empty() {
            return Ok(());
        }
        let results = std::mem::take(&mut s.batch);
        let seq = s.next_seq;
        s.next_seq += 1;
        s.unacked.insert(seq, results.clone());
        send(link, Out::Results(v1::ResultBatch { seq, results }))
            .await
            .map_err(|()| StreamEnd::Broken("the work stream closed".into()))
    }

    /// Drop this registration's queued jobs and unsent results.
    fn abandon(&self, s: &mut Session) {
        let shared = &self.pool.shared;
        // Chunks still queued under this epoch are discarded by the threads.
        shared.epoch.fetch_add(1, Ordering::Relaxed);
        let unsent = s.batch.len() + s.unacked.values().map(Vec::len).sum::<usize>();
        shared.dropped.fetch_add(unsent as u64, Ordering::Relaxed);
        s.batch.clear();
        s.unacked.clear();
        s.held.clear();
        s.oldest = None;
    }

    /// Call the unary Drain, retrying transient failures until `deadline`, so that a
    /// registration ending on an unexpected status returns its leases at once.
    async fn drain_unary(&self, s: &Session, deadline: Instant) {
        let mut backoff = Backoff::new(self.config.backoff_initial_ms, self.config.backoff_max_ms);
        loop {
            let mut req = Request::new(v1::DrainRequest {
                worker_id: s.worker_id,
            });
            req.set_timeout(
                CALL_TIMEOUT
                    .min(deadline.saturating_duration_since(Instant::now()))
                    .max(Duration::from_millis(10)),
            );
            let mut client = self.client.clone();
            match client.drain(req).await {
                Ok(r) => {
                    info!(
                        worker_id = s.worker_id,
                        returned_leases = r.into_inner().returned_leases,
                        "drained"
                    );
                    return;
                }
                Err(st) if is_transient(st.code()) => {
                    let delay = backoff.next_delay();
                    if Instant::now() + delay > deadline {
                        warn!(
                            "could not drain ({}); the coordinator will expire this worker's leases",
                            st.message()
                        );
                        return;
                    }
                    tokio::time::sleep(delay).await;
                }
                Err(st) => {
                    warn!(code = ?st.code(), "drain refused: {}", st.message());
                    return;
                }
            }
        }
    }
}

/// What a status on the stream means for the registration.
fn classify(status: &Status, call: &'static str) -> StreamEnd {
    match status.code() {
        Code::NotFound => StreamEnd::Done(Ending::Lost(format!("{call}: {}", status.message()))),
        Code::FailedPrecondition | Code::PermissionDenied => {
            error!(code = ?status.code(), "the coordinator refused this worker: {}", status.message());
            StreamEnd::Done(Ending::Leave(Err(Error::Refused {
                call,
                message: status.message().to_string(),
            })))
        }
        c if is_transient(c) => StreamEnd::Broken(format!("{c:?}: {}", status.message())),
        c => {
            error!(code = ?c, "work stream refused: {}", status.message());
            StreamEnd::Done(Ending::Reset(format!("{call}: {status}")))
        }
    }
}

fn message(m: Out) -> v1::WorkerMessage {
    v1::WorkerMessage { message: Some(m) }
}

async fn send(link: &Link, m: Out) -> Result<(), ()> {
    link.tx.send(message(m)).await.map_err(|_| ())
}

/// Jobs to grant in the next credit: ~`lease_target_ms` of work per thread.
fn lease_size(config: &WorkerConfig, shared: &Shared) -> usize {
    let cap = config.capacity;
    let max = config.max_lease_jobs as usize;
    let n = match shared.mean_job_ms() {
        Some(ms) => (cap as f64 * config.lease_target_ms / ms).round() as usize,
        None => cap * 4,
    };
    n.clamp(cap.min(max), max)
}

/// Lease slots taken from [`Shared::lease_slots`] for one grant: the slots granted stay
/// taken (pushed jobs hold them and the evaluation threads return them as the jobs
/// finish), the rest go back when this is dropped.
struct LeaseRoom<'a> {
    shared: &'a Shared,
    taken: usize,
    held: usize,
}

impl LeaseRoom<'_> {
    /// `n` of the taken slots are granted.
    fn hold(mut self, n: usize) {
        self.held = n.min(self.taken);
    }
}

impl Drop for LeaseRoom<'_> {
    fn drop(&mut self) {
        self.shared.lease_slots.add_permits(self.taken - self.held);
    }
}

/// Wait until at most `capacity + grant − 1` jobs are held or granted (`unused` of
/// them credit), then take the slots for the next grant. `None` if the semaphore was
/// closed.
async fn wait_for_lease_room<'a>(
    config: &WorkerConfig,
    shared: &'a Shared,
    grant: usize,
    unused: usize,
) -> Option<LeaseRoom<'a>> {
    if unused >= grant {
        // The coordinator has not used the last grant: nothing to add.
        return std::future::pending().await;
    }
    let window = pool::lease_window(config.capacity, config.max_lease_jobs as usize);
    // Free slots ≥ window − (capacity + grant − 1) ⇔ held ≤ capacity + grant − 1.
    let need = window
        .saturating_sub(config.capacity + grant - 1)
        .max(grant);
    let permits = shared
        .lease_slots
        .acquire_many(u32::try_from(need).unwrap_or(u32::MAX))
        .await
        .ok()?;
    permits.forget();
    Some(LeaseRoom {
        shared,
        taken: need,
        held: 0,
    })
}

async fn sleep_until_opt(t: Option<Instant>) {
    match t {
        Some(t) => tokio::time::sleep_until(t.into()).await,
        None => std::future::pending().await,
    }
}

/// Statuses worth retrying under the same worker id.
pub(crate) fn is_transient(c: Code) -> bool {
    matches!(
        c,
        Code::Unavailable
            | Code::DeadlineExceeded
            | Code::Cancelled
            | Code::ResourceExhausted
            | Code::Aborted
            | Code::Unknown
    )
}
