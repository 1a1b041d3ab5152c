//! A minimal in-test bench-agent: `BenchService` on 127.0.0.1:0 that records every
//! SubmitJob request and keeps one job per `client_key` (bench.proto's idempotency);
//! WatchJob shows a job running, then reported with transfer id 1000 + job id. The rpcs
//! `flapfarm transfer` does not call answer UNIMPLEMENTED.

use std::collections::HashMap;
use std::pin::Pin;
use std::sync::{Arc, Mutex};

use flapfarm_proto::v1;
use flapfarm_proto::v1::bench_service_server::{BenchService, BenchServiceServer};
use tonic::{Request, Response, Status};

/// A bench-agent that records requests and keeps one job per client key; WatchJob
/// shows each job running, then reported (transfer id 1000 + job id), or failed when
/// its label is in [`FakeAgent::failing`].
#[derive(Default, Clone)]
pub struct FakeAgent {
    /// Every SubmitJob request, in arrival order.
    pub requests: Arc<Mutex<Vec<v1::SubmitJobRequest>>>,
    /// The jobs by client key.
    pub jobs: Arc<Mutex<HashMap<String, v1::BenchJob>>>,
    /// Labels of designs whose jobs end FAILED (as a saturated sensor would fail them).
    pub failing: Arc<Mutex<Vec<String>>>,
    /// Labels of designs refused at submit with FAILED_PRECONDITION [`FAKE_REFUSAL`] (as
    /// a design over the sensor's range would be); no job is created for them.
    pub refusing: Arc<Mutex<Vec<String>>>,
}

/// The sentence a refused submit of the fake agent gives.
pub const FAKE_REFUSAL: &str =
    "predicted peak Ty 0.153 N·m exceeds the sensor's Ty range 0.120 N·m";

/// The reason a failing job of the fake agent gives.
pub const FAKE_FAILURE: &str = "force sensor saturated on Ty";

type JobStream = Pin<Box<dyn tokio_stream::Stream<Item = Result<v1::BenchJob, Status>> + Send>>;

#[tonic::async_trait]
impl BenchService for FakeAgent {
    async fn submit_job(
        &self,
        req: Request<v1::SubmitJobRequest>,
    ) -> Result<Response<v1::BenchJob>, Status> {
        let r = req.into_inner();
        self.requests.lock().unwrap().push(r.clone());
        if self.refusing.lock().unwrap().contains(&r.label) {
            return Err(Status::failed_precondition(format!(
                "refused by the rig's limit sensor_range: design {:?}: {FAKE_REFUSAL}",
                r.label
            )));
        }
        let mut jobs = self.jobs.lock().unwrap();
        let n = jobs.len() as i64;
        let job = jobs
            .entry(r.client_key.clone())
            .or_insert_with(|| v1::BenchJob {
                job_id: n + 1,
                agent_id: "fake".into(),
                state: v1::JobState::Queued.into(),
                label: r.label.clone(),
                client_key: r.client_key.clone(),
                cycles: r.cycles,
                stroke: r.stroke,
                ..Default::default()
            });
        Ok(Response::new(job.clone()))
    }

    async fn get_job(
        &self,
        _: Request<v1::GetJobRequest>,
    ) -> Result<Response<v1::BenchJob>, Status> {
        Err(Status::unimplemented("not used by flapfarm transfer"))
    }

    async fn list_jobs(
        &self,
        _: Request<v1::ListJobsRequest>,
    ) -> Result<Response<v1::ListJobsResponse>, Status> {
        Err(Status::unimplemented("not used by flapfarm transfer"))
    }

    type WatchJobStream = JobStream;

    async fn watch_job(
        &self,
        req: Request<v1::WatchJobRequest>,
    ) -> Result<Response<Self::WatchJobStream>, Status> {
        let id = req.into_inner().job_id;
        let job = self
            .jobs
            .lock()
            .unwrap()
            .values()
            .find(|j| j.job_id == id)
            .cloned()
            .ok_or_else(|| Status::not_found(format!("job {id}")))?;
        let running = v1::BenchJob {
            state: v1::JobState::Running.into(),
            ..job.clone()
        };
        let fails = self.failing.lock().unwrap().contains(&job.label);
        let reported = if fails {
            v1::BenchJob {
                state: v1::JobState::Failed.into(),
                reason: FAKE_FAILURE.into(),
                ..job
            }
        } else {
            v1::BenchJob {
                state: v1::JobState::Reported.into(),
                transfer_id: 1000 + id,
                ..job
            }
        };
        Ok(Response::new(Box::pin(tokio_stream::iter([
            Ok(running),
            Ok(reported),
        ]))))
    }

    async fn cancel_job(
        &self,
        _: Request<v1::CancelJobRequest>,
    ) -> Result<Response<v1::BenchJob>, Status> {
        Err(Status::unimplemented("not used by flapfarm transfer"))
    }

    async fn operator_step(
        &self,
        _: Request<v1::OperatorStepRequest>,
    ) -> Result<Response<v1::BenchJob>, Status> {
        Err(Status::unimplemented("not used by flapfarm transfer"))
    }

    async fn get_build_sheet(
        &self,
        _: Request<v1::GetBuildSheetRequest>,
    ) -> Result<Response<v1::BuildSheet>, Status> {
        Err(Status::unimplemented("not used by flapfarm transfer"))
    }

    async fn get_rig_status(
        &self,
        _: Request<v1::GetRigStatusRequest>,
    ) -> Result<Response<v1::RigStatus>, Status> {
        Err(Status::unimplemented("not used by flapfarm transfer"))
    }
}

/// Serve a fresh fake agent; returns it and its URL.
pub async fn start_fake() -> (FakeAgent, String) {
    let fake = FakeAgent::default();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let svc = BenchServiceServer::new(fake.clone());
    tokio::spawn(async move {
        tonic::transport::Server::builder()
            .add_service(svc)
            .serve_with_incoming(tokio_stream::wrappers::TcpListenerStream::new(listener))
            .await
            .unwrap();
    });
    (fake, format!("http://{addr}"))
}
