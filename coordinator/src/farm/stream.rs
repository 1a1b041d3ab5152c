//! The `Work` stream: one worker session on one bidirectional gRPC stream.
//!
//! The worker grants credit (jobs it has room for); this side pushes jobs from the
//! lease table up to that credit as soon as they are queued, so no worker waits for a
//! poll and no lease call crosses the network per batch. Results arrive on the same
//! stream and go through the same path as a unary `Report` ([`Farm::report`]): each
//! batch is acknowledged once stored, in the order it came, while jobs keep flowing.
//! Every message from the worker is a heartbeat.
//!
//! A stream that breaks changes nothing by itself: the worker is then silent, and its
//! leases expire as any silent worker's do. A new stream of the same registration
//! names the jobs the worker still holds ([`LeaseTable::open_stream`]): those stay
//! leased to it and its unacknowledged results are sent again (a repeat is a no-op
//! by job key); everything else pushed to it returns to the queue. Only the newest
//! stream of a worker pushes jobs, so a stream this side has not yet seen die cannot
//! strand jobs in a connection nobody reads.
//!
//! [`LeaseTable::open_stream`]: super::LeaseTable::open_stream

use std::collections::HashSet;
use std::time::{Duration, Instant};

use flapfarm_proto::v1::{
    self, coordinator_message::Message as Out, worker_message::Message as In,
};
use futures::stream::{FuturesOrdered, StreamExt};
use tokio::sync::mpsc;
use tonic::Status;

use super::{Farm, lock};
use crate::{Error, Result};
use store::{CampaignId, JobKey, WorkerId};

/// Most credit a worker may hold unused: far above any worker's window
/// (`capacity + 2 × max_lease_jobs`), low enough that a hostile one cannot make a
/// single push walk the whole queue.
pub const MAX_CREDIT: u64 = 1 << 20;

/// How often an idle stream looks again for work it was not woken for: backup leases
/// of stragglers (which become due with time, not with a queued job), a drain request,
/// a session expired by the sweeper.
const RECHECK: Duration = Duration::from_millis(250);

/// Messages buffered towards one worker before its stream pushes back.
pub const OUTBOUND_BUFFER: usize = 16;

/// What went out to the worker on this stream, and what it may still receive.
struct StreamState {
    worker: WorkerId,
    token: u64,
    credit: u64,
    drain_told: bool,
}

type Sent = std::result::Result<(), ()>;

impl Farm {
    /// Serve one `Work` stream: read `inbound` until it ends, answering on `out`. An
    /// error ends the stream with its status.
    pub async fn work<S>(
        &self,
        mut inbound: S,
        out: mpsc::Sender<std::result::Result<v1::CoordinatorMessage, Status>>,
    ) where
        S: futures::Stream<Item = std::result::Result<v1::WorkerMessage, Status>> + Unpin,
    {
        let ended = match self.open(&mut inbound).await {
            Ok(state) => self.serve_stream(state, &mut inbound, &out).await,
            Err(e) => Err(e),
        };
        if let Err(e) = ended {
            let _ = out.send(Err(Status::from(e))).await;
        }
    }

    /// Read the stream's first message, which must open it.
    async fn open<S>(&self, inbound: &mut S) -> Result<StreamState>
    where
        S: futures::Stream<Item = std::result::Result<v1::WorkerMessage, Status>> + Unpin,
    {
        let first = match inbound.next().await {
            Some(Ok(m)) => m,
            Some(Err(s)) => return Err(Error::invalid("stream", s.message().to_string())),
            None => return Err(Error::invalid("stream", "ended before its open message")),
        };
        let Some(In::Open(open)) = first.message else {
            return Err(Error::invalid(
                "message",
                "the first message of a Work stream must be `open`",
            ));
        };
        let worker = WorkerId(open.worker_id);
        let held = held_keys(&open.held);
        let token = {
            let mut q = lock(&self.inner.leases);
            q.refuse_quarantined(worker)?;
            q.open_stream(worker, &held, Instant::now())
        };
        let Some(token) = token else {
            return Err(Self::unknown_worker(worker));
        };
        // Leases given up by the open are pending again.
        self.inner.work.notify_waiters();
        tracing::debug!(%worker, credit = open.credit, held = held.len(), "work stream opened");
        Ok(StreamState {
            worker,
            token,
            credit: u64::from(open.credit),
            drain_told: false,
        })
    }

    /// The stream's loop: push jobs while there is credit, take the worker's messages,
    /// acknowledge stored batches.
    async fn serve_stream<S>(
        &self,
        mut state: StreamState,
        inbound: &mut S,
        out: &mpsc::Sender<std::result::Result<v1::CoordinatorMessage, Status>>,
    ) -> Result<()>
    where
        S: futures::Stream<Item = std::result::Result<v1::WorkerMessage, Status>> + Unpin,
    {
        let worker = state.worker;
        let mut reports = FuturesOrdered::new();
        let mut stopping = self.inner.stopping.subscribe();
        let mut recheck = tokio::time::interval(RECHECK);
        recheck.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            let notified = self.inner.work.notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            let Some(pushed) = self.push(&mut state, out).await? else {
                // Superseded by a newer stream of the same worker, or the receiver is gone.
                return self.finish_reports(&mut reports, out).await;
            };
            if *stopping.borrow() {
                // The coordinator is stopping: what is being stored is acknowledged, then
                // the stream ends and the worker reconnects to whoever serves next.
                return self.finish_reports(&mut reports, out).await;
            }
            if pushed && state.credit > 0 {
                // Let other streams take their share before this one pushes again.
                tokio::task::yield_now().await;
                continue;
            }
            tokio::select! {
                msg = inbound.next() => match msg {
                    // The worker went away or its connection broke: its leases stay until
                    // they expire or a new stream resumes them.
                    None | Some(Err(_)) => return self.finish_reports(&mut reports, out).await,
                    Some(Ok(m)) => {
                        match self.take_message(&mut state, m)? {
                            Taken::Nothing => {}
                            Taken::Results(seq, results) => {
                                let req = v1::ReportRequest { worker_id: worker.0, results };
                                reports.push_back(async move { (seq, self.report(&req).await) });
                            }
                            Taken::Drain => {
                                self.finish_reports(&mut reports, out).await?;
                                let drained = self.drain(&v1::DrainRequest { worker_id: worker.0 })?;
                                let _ = send(out, Out::Drained(drained)).await;
                                return Ok(());
                            }
                        }
                    }
                },
                Some((seq, report)) = reports.next(), if !reports.is_empty() => {
                    if acknowledge(out, seq, report?).await.is_err() {
                        return self.finish_reports(&mut reports, out).await;
                    }
                }
                _ = notified.as_mut(), if state.credit > 0 => {}
                _ = recheck.tick() => {}
                _ = stopping.changed() => {}
            }
        }
    }

    /// Push what the worker may have now: cancellations, a drain request, jobs up to its
    /// credit, the news that the queue has drained. `Some(jobs were pushed)`, or `None`
    /// when this stream is superseded or its receiver gone.
    async fn push(
        &self,
        state: &mut StreamState,
        out: &mpsc::Sender<std::result::Result<v1::CoordinatorMessage, Status>>,
    ) -> Result<Option<bool>> {
        let worker = state.worker;
        let (jobs, cancelled, drained, drain) = {
            let mut q = lock(&self.inner.leases);
            q.refuse_quarantined(worker)?;
            if !q.is_current_stream(worker, state.token) {
                if q.is_registered(worker) {
                    return Ok(None);
                }
                return Err(Self::unknown_worker(worker));
            }
            let jobs = if state.credit > 0 {
                let max = usize::try_from(state.credit).unwrap_or(usize::MAX);
                q.push(worker, max, Instant::now())?.unwrap_or_default()
            } else {
                Vec::new()
            };
            let drained = q.note_drained(worker);
            let drain = q.drain_requested(worker).unwrap_or(false);
            (jobs, q.take_cancelled(worker), drained, drain)
        };
        let pushed = !jobs.is_empty();
        if push_news(
            state,
            out,
            jobs,
            cancelled,
            drained.news,
            drain,
            self.lease_deadline_unix_ms(),
        )
        .await
        .is_err()
        {
            return Ok(None);
        }
        Ok(Some(pushed))
    }

    /// Wait for the batches being stored and acknowledge them (a stream ending early
    /// loses no stored result: the worker resends what it saw unacknowledged).
    async fn finish_reports<F>(
        &self,
        reports: &mut FuturesOrdered<F>,
        out: &mpsc::Sender<std::result::Result<v1::CoordinatorMessage, Status>>,
    ) -> Result<()>
    where
        F: std::future::Future<Output = (u64, Result<v1::ReportResponse>)>,
    {
        while let Some((seq, report)) = reports.next().await {
            let _ = acknowledge(out, seq, report?).await;
        }
        Ok(())
    }

    /// One message from the worker: every one is a heartbeat.
    fn take_message(&self, state: &mut StreamState, m: v1::WorkerMessage) -> Result<Taken> {
        let worker = state.worker;
        {
            let mut q = lock(&self.inner.leases);
            q.refuse_quarantined(worker)?;
            if q.heartbeat(worker, Instant::now()).is_none() {
                return Err(Self::unknown_worker(worker));
            }
        }
        match m.message {
            Some(In::Credit(n)) => {
                state.credit = state.credit.saturating_add(u64::from(n));
                if state.credit > MAX_CREDIT {
                    return Err(Error::invalid(
                        "credit",
                        format!(
                            "{} unused jobs of credit, at most {MAX_CREDIT}",
                            state.credit
                        ),
                    ));
                }
                Ok(Taken::Nothing)
            }
            Some(In::Results(b)) => Ok(Taken::Results(b.seq, b.results)),
            Some(In::Heartbeat(_)) => Ok(Taken::Nothing),
            Some(In::Drain(_)) => Ok(Taken::Drain),
            Some(In::Open(_)) => Err(Error::invalid("open", "sent twice on one stream")),
            None => Err(Error::invalid("message", "is empty")),
        }
    }
}

/// What a worker's message asks of the stream.
enum Taken {
    Nothing,
    Results(u64, Vec<v1::JobResult>),
    Drain,
}

/// The keys of an `open` message.
fn held_keys(keys: &[v1::JobKey]) -> HashSet<JobKey> {
    keys.iter()
        .map(|k| JobKey {
            campaign: CampaignId(k.campaign_id),
            generation: k.generation,
            index: k.index,
        })
        .collect()
}

/// Send what the lease table had for the worker; jobs use up credit.
async fn push_news(
    state: &mut StreamState,
    out: &mpsc::Sender<std::result::Result<v1::CoordinatorMessage, Status>>,
    jobs: Vec<v1::Job>,
    cancelled: Vec<JobKey>,
    queue_drained: bool,
    drain: bool,
    lease_deadline_unix_ms: i64,
) -> Sent {
    if !cancelled.is_empty() {
        let keys = cancelled.into_iter().map(v1::JobKey::from).collect();
        send(out, Out::Cancelled(v1::CancelledJobs { keys })).await?;
    }
    if drain && !state.drain_told {
        state.drain_told = true;
        send(out, Out::DrainRequested(true)).await?;
    }
    if !jobs.is_empty() {
        state.credit = state.credit.saturating_sub(jobs.len() as u64);
        send(
            out,
            Out::Jobs(v1::JobBatch {
                jobs,
                lease_deadline_unix_ms,
            }),
        )
        .await?;
    }
    if queue_drained {
        send(out, Out::QueueDrained(true)).await?;
    }
    Ok(())
}

/// Acknowledge a stored batch, with the cancellations its report collected.
async fn acknowledge(
    out: &mpsc::Sender<std::result::Result<v1::CoordinatorMessage, Status>>,
    seq: u64,
    r: v1::ReportResponse,
) -> Sent {
    send(
        out,
        Out::Ack(v1::ResultAck {
            seq,
            accepted: r.accepted,
            duplicates: r.duplicates,
            rejected: r.rejected,
        }),
    )
    .await?;
    if !r.cancelled.is_empty() {
        send(out, Out::Cancelled(v1::CancelledJobs { keys: r.cancelled })).await?;
    }
    Ok(())
}

async fn send(
    out: &mpsc::Sender<std::result::Result<v1::CoordinatorMessage, Status>>,
    m: Out,
) -> Sent {
    out.send(Ok(v1::CoordinatorMessage { message: Some(m) }))
        .await
        .map_err(|_| ())
}
