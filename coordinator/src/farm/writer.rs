//! Group commit: the farm's one writer of evaluation results.
//!
//! Every `Report` call hands its rows to this task and waits for the commit before it
//! acknowledges anything to the worker, so an acknowledged result is on disk and a
//! result not acknowledged will be reported (or recomputed) again. The task takes every
//! request waiting in its channel (up to [`MAX_ROWS`] rows) and stores them in one
//! transaction: with many workers reporting at once this turns many small commits into
//! a few large ones, which is where SQLite's and PostgreSQL's throughput is.
//!
//! If a combined transaction fails, each request is retried alone, so one bad request
//! cannot fail its neighbours.

use tokio::sync::{mpsc, oneshot};

use crate::store::{EvaluationRow, Store};
use crate::{Error, Result};

/// Most rows stored in one transaction.
pub const MAX_ROWS: usize = 20_000;

struct Request {
    rows: Vec<EvaluationRow>,
    done: oneshot::Sender<Result<()>>,
}

/// A handle to the writer task.
#[derive(Clone)]
pub struct Writer {
    tx: mpsc::Sender<Request>,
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
        let (done, wait) = oneshot::channel();
        self.tx
            .send(Request { rows, done })
            .await
            .map_err(|_| gone())?;
        wait.await.map_err(|_| gone())?
    }
}

fn gone() -> Error {
    Error::Precondition {
        reason: "the coordinator is shutting down; the result was not stored".into(),
    }
}

async fn run(store: Store, mut rx: mpsc::Receiver<Request>) {
    while let Some(first) = rx.recv().await {
        let mut batch = vec![first];
        let mut rows = batch[0].rows.len();
        while rows < MAX_ROWS {
            match rx.try_recv() {
                Ok(r) => {
                    rows += r.rows.len();
                    batch.push(r);
                }
                Err(_) => break,
            }
        }
        if batch.len() == 1 {
            let r = batch.pop().expect("one request");
            let res = store.ingest_evaluations(&r.rows).await.map(|_| ());
            let _ = r.done.send(res);
            continue;
        }
        let all: Vec<EvaluationRow> = batch.iter().flat_map(|r| r.rows.iter().cloned()).collect();
        if store.ingest_evaluations(&all).await.is_ok() {
            for r in batch {
                let _ = r.done.send(Ok(()));
            }
        } else {
            for r in batch {
                let res = store.ingest_evaluations(&r.rows).await.map(|_| ());
                let _ = r.done.send(res);
            }
        }
    }
}
