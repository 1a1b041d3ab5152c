//! A fake coordinator for the worker's tests: a small in-memory `WorkerService` served
//! on 127.0.0.1, with switches for the refusals the worker must handle and a log of
//! every call, so tests can check what the worker did (not how fast).

#![allow(dead_code)]

use std::collections::{HashMap, HashSet, VecDeque};
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use flapfarm_proto::v1::worker_service_server::{WorkerService, WorkerServiceServer};
use flapfarm_proto::v1::{self, Job, JobKey, JobResult};
use flapfarm_proto::v1::{coordinator_message::Message as Out, worker_message::Message as In};
use tokio::net::TcpListener;
use tokio::sync::{Notify, mpsc, oneshot};
use tokio::task::JoinHandle;
use tokio_stream::wrappers::{ReceiverStream, TcpListenerStream};
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status, Streaming};

/// A job key as a tuple.
pub type Key = (i64, u32, u32);

/// The key of a job.
pub fn key_of(k: Option<JobKey>) -> Key {
    let k = k.expect("job key");
    (k.campaign_id, k.generation, k.index)
}

/// Everything the fake saw, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    Register(i64),
    Lease { worker: i64, jobs: usize },
    Report { worker: i64, results: usize },
    Drain { worker: i64, returned: usize },
}

/// The fake's state.
#[derive(Debug, Default)]
pub struct State {
    pub next_worker_id: i64,
    pub workers: HashSet<i64>,
    pub registrations: Vec<v1::RegisterRequest>,
    pub queue: VecDeque<Job>,
    pub leased: HashMap<Key, (i64, Job)>,
    pub results: HashMap<Key, JobResult>,
    pub rejected: usize,
    pub duplicates: usize,
    pub events: Vec<Event>,
    pub heartbeats: usize,
    /// Refuse Register with FAILED_PRECONDITION and this message.
    pub refuse_register: Option<String>,
    /// Refuse Lease with FAILED_PRECONDITION and this message.
    pub refuse_lease: Option<String>,
    /// Answer heartbeats with drain = true.
    pub ask_drain: bool,
}

impl State {
    pub fn report_calls(&self) -> usize {
        self.events
            .iter()
            .filter(|e| matches!(e, Event::Report { .. }))
            .count()
    }
    pub fn drains(&self) -> Vec<(i64, usize)> {
        self.events
            .iter()
            .filter_map(|e| match e {
                Event::Drain { worker, returned } => Some((*worker, *returned)),
                _ => None,
            })
            .collect()
    }
    pub fn leased_total(&self) -> usize {
        self.events
            .iter()
            .map(|e| match e {
                Event::Lease { jobs, .. } => *jobs,
                _ => 0,
            })
            .sum()
    }
}

/// The fake coordinator (cheap to clone; clones share state).
#[derive(Clone, Default)]
pub struct Fake {
    pub state: Arc<Mutex<State>>,
    pub changed: Arc<Notify>,
    /// Set when the server shuts down: its streams end (a graceful shutdown waits for
    /// them), as a stopping coordinator's do.
    pub closing: Arc<std::sync::atomic::AtomicBool>,
}

impl Fake {
    /// A fake whose worker ids start at `first_id`, holding `jobs`.
    pub fn new(first_id: i64, jobs: Vec<Job>) -> Self {
        let f = Fake::default();
        {
            let mut s = f.lock();
            s.next_worker_id = first_id;
            s.queue = jobs.into();
        }
        f
    }

    pub fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().expect("fake state lock")
    }

    /// Wait (up to a generous bound, so a broken worker fails the test instead of
    /// hanging it) until `cond` holds.
    pub async fn wait_until(&self, what: &str, cond: impl Fn(&State) -> bool) {
        let waited = tokio::time::timeout(Duration::from_secs(120), async {
            loop {
                let notified = self.changed.notified();
                if cond(&self.lock()) {
                    return;
                }
                // Re-check at least every 10 ms in case a change raced the notify.
                let _ = tokio::time::timeout(Duration::from_millis(10), notified).await;
            }
        })
        .await;
        assert!(waited.is_ok(), "timed out waiting for: {what}");
    }

    fn known(s: &State, id: i64) -> Result<(), Status> {
        if s.workers.contains(&id) {
            Ok(())
        } else {
            Err(Status::not_found(format!("unknown worker {id}")))
        }
    }
}

#[tonic::async_trait]
impl WorkerService for Fake {
    async fn register(
        &self,
        request: Request<v1::RegisterRequest>,
    ) -> Result<Response<v1::RegisterResponse>, Status> {
        let r = request.into_inner();
        let mut s = self.lock();
        if let Some(m) = &s.refuse_register {
            return Err(Status::failed_precondition(m.clone()));
        }
        if r.protocol_version != flapfarm_proto::PROTOCOL_VERSION {
            return Err(Status::failed_precondition("protocol version"));
        }
        let id = s.next_worker_id;
        s.next_worker_id += 1;
        s.workers.insert(id);
        s.registrations.push(r);
        s.events.push(Event::Register(id));
        drop(s);
        self.changed.notify_waiters();
        Ok(Response::new(v1::RegisterResponse {
            worker_id: id,
            heartbeat_interval_ms: 50,
            lease_timeout_ms: 5000,
        }))
    }

    async fn lease(
        &self,
        request: Request<v1::LeaseRequest>,
    ) -> Result<Response<v1::LeaseResponse>, Status> {
        let r = request.into_inner();
        // Long-poll, but briefly: the tests want quick answers.
        let polls = r.wait_ms.min(200) / 5 + 1;
        for _ in 0..polls {
            let jobs = {
                let mut s = self.lock();
                Fake::known(&s, r.worker_id)?;
                if let Some(m) = &s.refuse_lease {
                    return Err(Status::failed_precondition(m.clone()));
                }
                s.lease(r.worker_id, r.max_jobs as usize)
            };
            if !jobs.is_empty() {
                self.changed.notify_waiters();
                return Ok(Response::new(v1::LeaseResponse {
                    jobs,
                    lease_deadline_unix_ms: 0,
                    ..Default::default()
                }));
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        Ok(Response::new(v1::LeaseResponse::default()))
    }

    async fn report(
        &self,
        request: Request<v1::ReportRequest>,
    ) -> Result<Response<v1::ReportResponse>, Status> {
        let r = request.into_inner();
        let resp = self.lock().report(r.worker_id, r.results)?;
        self.changed.notify_waiters();
        Ok(Response::new(resp))
    }

    async fn heartbeat(
        &self,
        request: Request<v1::HeartbeatRequest>,
    ) -> Result<Response<v1::HeartbeatResponse>, Status> {
        let r = request.into_inner();
        let mut s = self.lock();
        Fake::known(&s, r.worker_id)?;
        s.heartbeats += 1;
        Ok(Response::new(v1::HeartbeatResponse { drain: s.ask_drain }))
    }

    async fn drain(
        &self,
        request: Request<v1::DrainRequest>,
    ) -> Result<Response<v1::DrainResponse>, Status> {
        let r = request.into_inner();
        let returned = self.lock().drain(r.worker_id)?;
        self.changed.notify_waiters();
        Ok(Response::new(v1::DrainResponse {
            returned_leases: returned as u32,
        }))
    }

    type WorkStream = Pin<Box<dyn Stream<Item = Result<v1::CoordinatorMessage, Status>> + Send>>;

    async fn work(
        &self,
        request: Request<Streaming<v1::WorkerMessage>>,
    ) -> Result<Response<Self::WorkStream>, Status> {
        let inbound = request.into_inner();
        let (tx, rx) = mpsc::channel(16);
        let fake = self.clone();
        tokio::spawn(async move {
            if let Err(status) = fake.serve_stream(inbound, &tx).await {
                let _ = tx.send(Err(status)).await;
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }
}

type Outbound = mpsc::Sender<Result<v1::CoordinatorMessage, Status>>;

fn out(m: Out) -> Result<v1::CoordinatorMessage, Status> {
    Ok(v1::CoordinatorMessage { message: Some(m) })
}

impl Fake {
    /// A `Work` stream, the fake's way: push queued jobs up to the credit every 5 ms,
    /// store results as Report does, honour the switches.
    async fn serve_stream(
        &self,
        mut inbound: Streaming<v1::WorkerMessage>,
        tx: &Outbound,
    ) -> Result<(), Status> {
        let Some(Ok(v1::WorkerMessage {
            message: Some(In::Open(open)),
        })) = inbound.next().await
        else {
            return Err(Status::invalid_argument("the first message must be open"));
        };
        let worker = open.worker_id;
        let mut credit = open.credit as usize;
        Fake::known(&self.lock(), worker)?;
        let mut tick = tokio::time::interval(Duration::from_millis(5));
        let mut drain_told = false;
        loop {
            tokio::select! {
                m = inbound.next() => {
                    let Some(Ok(m)) = m else { return Ok(()) };
                    match m.message {
                        Some(In::Credit(n)) => credit += n as usize,
                        Some(In::Results(b)) => {
                            let r = self.lock().report(worker, b.results)?;
                            self.changed.notify_waiters();
                            let ack = v1::ResultAck {
                                seq: b.seq,
                                accepted: r.accepted,
                                duplicates: r.duplicates,
                                rejected: r.rejected,
                            };
                            let _ = tx.send(out(Out::Ack(ack))).await;
                        }
                        Some(In::Heartbeat(_)) => self.lock().heartbeats += 1,
                        Some(In::Drain(_)) => {
                            let returned = self.lock().drain(worker)?;
                            self.changed.notify_waiters();
                            let d = v1::DrainResponse { returned_leases: returned as u32 };
                            let _ = tx.send(out(Out::Drained(d))).await;
                            return Ok(());
                        }
                        _ => return Err(Status::invalid_argument("unexpected message")),
                    }
                }
                _ = tick.tick() => {}
            }
            if self.closing.load(std::sync::atomic::Ordering::Relaxed) {
                return Ok(());
            }
            let (jobs, drain) = {
                let mut s = self.lock();
                Fake::known(&s, worker)?;
                if let Some(m) = &s.refuse_lease {
                    return Err(Status::failed_precondition(m.clone()));
                }
                (s.lease(worker, credit), s.ask_drain)
            };
            if drain && !drain_told {
                drain_told = true;
                let _ = tx.send(out(Out::DrainRequested(true))).await;
            }
            if !jobs.is_empty() {
                credit -= jobs.len();
                self.changed.notify_waiters();
                let batch = v1::JobBatch {
                    jobs,
                    lease_deadline_unix_ms: 0,
                };
                if tx.send(out(Out::Jobs(batch))).await.is_err() {
                    return Ok(());
                }
            }
        }
    }
}

impl State {
    /// Lease up to `max` queued jobs to `worker`, as one Lease event.
    fn lease(&mut self, worker: i64, max: usize) -> Vec<Job> {
        let n = max.min(self.queue.len());
        if n == 0 {
            return Vec::new();
        }
        let jobs: Vec<Job> = self.queue.drain(..n).collect();
        for j in &jobs {
            self.leased.insert(key_of(j.key), (worker, j.clone()));
        }
        self.events.push(Event::Lease { worker, jobs: n });
        jobs
    }

    /// Store results: accepted if leased to `worker`, duplicates if stored, else
    /// rejected.
    fn report(
        &mut self,
        worker: i64,
        results: Vec<JobResult>,
    ) -> Result<v1::ReportResponse, Status> {
        Fake::known(self, worker)?;
        let mut resp = v1::ReportResponse::default();
        let n = results.len();
        for res in results {
            let k = key_of(res.key);
            if self.results.contains_key(&k) {
                resp.duplicates += 1;
                self.duplicates += 1;
            } else if self.leased.get(&k).is_some_and(|(w, _)| *w == worker) {
                self.leased.remove(&k);
                self.results.insert(k, res);
                resp.accepted += 1;
            } else {
                resp.rejected.push(format!("{k:?} not leased to {worker}"));
                self.rejected += 1;
            }
        }
        self.events.push(Event::Report { worker, results: n });
        Ok(resp)
    }

    /// The worker leaves: its leases go back to the queue. Returns how many.
    fn drain(&mut self, worker: i64) -> Result<usize, Status> {
        Fake::known(self, worker)?;
        let mine: Vec<Key> = self
            .leased
            .iter()
            .filter(|(_, (w, _))| *w == worker)
            .map(|(k, _)| *k)
            .collect();
        for k in &mine {
            if let Some((_, job)) = self.leased.remove(k) {
                self.queue.push_back(job);
            }
        }
        self.workers.remove(&worker);
        self.events.push(Event::Drain {
            worker,
            returned: mine.len(),
        });
        Ok(mine.len())
    }
}

/// A running fake server; dropping `stop` (or sending on it) shuts it down.
pub struct Served {
    pub addr: SocketAddr,
    closing: Arc<std::sync::atomic::AtomicBool>,
    pub stop: oneshot::Sender<()>,
    pub task: JoinHandle<()>,
}

impl Served {
    /// The URL a worker dials.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Stop serving and wait until the listener is closed.
    pub async fn shut_down(self) {
        self.closing
            .store(true, std::sync::atomic::Ordering::Relaxed);
        let _ = self.stop.send(());
        let _ = self.task.await;
    }
}

/// Serve `fake` on `addr` (use port 0 for a fresh port).
pub async fn serve(fake: Fake, addr: &str) -> Served {
    let listener = TcpListener::bind(addr).await.expect("bind");
    let addr = listener.local_addr().expect("local addr");
    let (stop, rx) = oneshot::channel::<()>();
    let closing = fake.closing.clone();
    let task = tokio::spawn(async move {
        tonic::transport::Server::builder()
            .add_service(WorkerServiceServer::new(fake))
            .serve_with_incoming_shutdown(TcpListenerStream::new(listener), async {
                let _ = rx.await;
            })
            .await
            .expect("fake coordinator serves");
    });
    Served {
        addr,
        closing,
        stop,
        task,
    }
}

/// ZDT1 jobs of `campaign`, indices `0..n`, with variables from a fixed LCG in [0, 1).
pub fn zdt1_jobs(campaign: i64, n: u32) -> Vec<Job> {
    let mut state: u64 = 0x2545_f491_4f6c_dd1d ^ campaign as u64;
    let mut next = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|i| Job {
            key: Some(JobKey {
                campaign_id: campaign,
                generation: 0,
                index: i,
            }),
            attempt: 1,
            sim_version: "test-problem/zdt1".into(),
            task: Some(v1::job::Task::TestProblem(v1::TestProblemTask {
                problem: "zdt1".into(),
                x: (0..30).map(|_| next()).collect(),
                panic_below_x0: None,
            })),
        })
        .collect()
}
