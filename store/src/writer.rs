//! Group commit and ordered writes: the one task that writes a running campaign's rows.
//!
//! Every `Report` call hands its evaluation rows to this task and waits for the commit
//! before it acknowledges anything to the worker, so an acknowledged result is on disk
//! and a result not acknowledged will be reported (or recomputed) again. The task takes
//! every request waiting in its channel (up to [`MAX_ROWS`] rows) and stores them in one
//! transaction: with many workers reporting at once this turns many small commits into
//! a few large ones, which is where SQLite's and PostgreSQL's throughput is. If a
//! combined transaction fails, each request is retried alone, so one bad request cannot
//! fail its neighbours.
//!
//! A transient database fault (a dropped connection, a restarting server) is retried
//! inside the store ([`crate::retry`]) with the same rows: the insert is idempotent by
//! job key, so a repeat after a commit whose acknowledgement was lost stores nothing
//! twice, and no worker hears "stored" before the commit. Only when the retry budget is
//! spent does every waiting request get [`Error::Unavailable`] (its worker reports again
//! later; the rows were not stored).
//!
//! A campaign driver also sends its generation bookkeeping here — a generation's
//! individuals ([`Writer::individuals`]) and the completed generation's engine state
//! and front ([`Writer::complete_generation`]) — without waiting for them: requests are
//! carried out strictly in the order they were sent, so the individuals of a generation
//! are stored before any evaluation of it that was reported after they were sent (the
//! evaluations' foreign key), and the store never holds a generation summary ahead of
//! its evaluations. This takes the store's latency off the generation barrier: the
//! next generation's jobs go out while its individuals are being written. What a
//! deferred request returns is an [`Ack`] the caller awaits later (a failure there is
//! the campaign's failure).

use std::future::Future;
use std::pin::Pin;
use std::task::{Context, Poll};

use tokio::sync::{mpsc, oneshot};

use super::{CampaignId, EvaluationRow, GenerationSummary, IndividualRow, Store};
use crate::{Error, Result};

/// Most rows stored in one transaction.
pub const MAX_ROWS: usize = 20_000;

/// What the writer is asked to store.
enum Op {
    /// Evaluation rows (merged with neighbouring requests into one transaction).
    Evaluations(Vec<EvaluationRow>),
    /// A generation's individuals, finished (if at all) on a blocking thread first.
    Individuals {
        campaign: CampaignId,
        generation: u32,
        rows: Vec<IndividualRow>,
        finish: Option<Finish>,
    },
    /// A completed generation's summary.
    Complete {
        campaign: CampaignId,
        generation: u32,
        summary: Box<GenerationSummary>,
    },
}

/// Work left on a generation's individual rows (their wings' JSON), done by the writer
/// just before it stores them, off the generation barrier.
pub type Finish = Box<dyn FnOnce(&mut [IndividualRow]) + Send>;

struct Request {
    op: Op,
    done: oneshot::Sender<Result<()>>,
}

/// A handle to the writer task.
#[derive(Clone)]
pub struct Writer {
    tx: mpsc::Sender<Request>,
}

/// The outcome of a request sent to the writer: await it for `Ok` once it is committed.
#[must_use = "an unawaited Ack hides a failed write"]
pub struct Ack {
    what: &'static str,
    rx: oneshot::Receiver<Result<()>>,
}

impl Future for Ack {
    type Output = Result<()>;

    fn poll(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Result<()>> {
        let what = self.what;
        Pin::new(&mut self.rx)
            .poll(cx)
            .map(|r| r.unwrap_or_else(|_| Err(gone(what))))
    }
}

impl Writer {
    /// Start the writer task over `store`.
    pub fn spawn(store: Store) -> Writer {
        let (tx, rx) = mpsc::channel::<Request>(1024);
        tokio::spawn(run(store, rx));
        Writer { tx }
    }

    /// Store `rows` (one transaction, possibly shared with other requests; a row whose
    /// key is already stored is a no-op); returns once they are committed.
    pub async fn write(&self, rows: Vec<EvaluationRow>) -> Result<()> {
        if rows.is_empty() {
            return Ok(());
        }
        self.send("the evaluations", Op::Evaluations(rows))
            .await?
            .await
    }

    /// Queue a generation's individuals (after everything sent before). `finish`, if
    /// any, completes the rows on a blocking thread right before they are stored: the
    /// caller hands over what is not needed before its jobs go out.
    pub async fn individuals(
        &self,
        campaign: CampaignId,
        generation: u32,
        rows: Vec<IndividualRow>,
        finish: Option<Finish>,
    ) -> Result<Ack> {
        self.send(
            "the generation's individuals",
            Op::Individuals {
                campaign,
                generation,
                rows,
                finish,
            },
        )
        .await
    }

    /// Queue a completed generation's summary (after everything sent before).
    pub async fn complete_generation(
        &self,
        campaign: CampaignId,
        generation: u32,
        summary: GenerationSummary,
    ) -> Result<Ack> {
        self.send(
            "the generation's summary",
            Op::Complete {
                campaign,
                generation,
                summary: Box::new(summary),
            },
        )
        .await
    }

    async fn send(&self, what: &'static str, op: Op) -> Result<Ack> {
        let (done, rx) = oneshot::channel();
        self.tx
            .send(Request { op, done })
            .await
            .map_err(|_| gone(what))?;
        Ok(Ack { what, rx })
    }
}

fn gone(what: &str) -> Error {
    Error::Precondition {
        reason: format!("the coordinator is shutting down; {what} were not stored"),
    }
}

async fn run(store: Store, mut rx: mpsc::Receiver<Request>) {
    // A request taken from the channel that must wait for the batch before it.
    let mut next: Option<Request> = None;
    loop {
        let first = match next.take() {
            Some(r) => r,
            None => match rx.recv().await {
                Some(r) => r,
                None => return,
            },
        };
        let (rows, done) = match first {
            Request {
                op: Op::Evaluations(rows),
                done,
            } => (rows, done),
            Request {
                op:
                    Op::Individuals {
                        campaign,
                        generation,
                        mut rows,
                        finish,
                    },
                done,
            } => {
                if let Some(finish) = finish {
                    rows = match tokio::task::spawn_blocking(move || {
                        finish(&mut rows);
                        rows
                    })
                    .await
                    {
                        Ok(rows) => rows,
                        Err(e) => {
                            let _ = done.send(Err(Error::Precondition {
                                reason: format!("finishing a generation's individuals failed: {e}"),
                            }));
                            continue;
                        }
                    };
                }
                let res = store
                    .insert_generation_individuals(campaign, generation, &rows)
                    .await;
                let _ = done.send(res.map(|_| ()));
                continue;
            }
            Request {
                op:
                    Op::Complete {
                        campaign,
                        generation,
                        summary,
                    },
                done,
            } => {
                let res = store
                    .complete_generation(campaign, generation, &summary)
                    .await;
                let _ = done.send(res);
                continue;
            }
        };
        // Merge the evaluation requests waiting right behind this one.
        let mut batch = vec![(rows, done)];
        let mut count = batch[0].0.len();
        while count < MAX_ROWS {
            match rx.try_recv() {
                Ok(Request {
                    op: Op::Evaluations(rows),
                    done,
                }) => {
                    count += rows.len();
                    batch.push((rows, done));
                }
                Ok(other) => {
                    next = Some(other);
                    break;
                }
                Err(_) => break,
            }
        }
        if batch.len() == 1 {
            let (rows, done) = batch.pop().expect("one request");
            let _ = done.send(store.ingest_evaluations(&rows).await.map(|_| ()));
            continue;
        }
        let all: Vec<EvaluationRow> = batch.iter().flat_map(|(r, _)| r.iter().cloned()).collect();
        match store.ingest_evaluations(&all).await {
            Ok(_) => {
                for (_, done) in batch {
                    let _ = done.send(Ok(()));
                }
            }
            // The database, not a request, is at fault, and it was retried for the whole
            // budget already: every request fails alike, none is tried again alone.
            Err(e @ Error::Unavailable { .. }) => {
                for (_, done) in batch {
                    let _ = done.send(Err(e.duplicate()));
                }
            }
            Err(_) => {
                for (rows, done) in batch {
                    let _ = done.send(store.ingest_evaluations(&rows).await.map(|_| ()));
                }
            }
        }
    }
}
