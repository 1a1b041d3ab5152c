"""A farm worker in Python: evaluate an external problem's designs with your own code.

A campaign with ``problem.type = "external"`` declares its genes and objectives in its
config; NSGA-II runs on the coordinator, and the designs go to the workers that serve
the problem's name. :class:`Worker` is such a worker: it speaks the same protocol as
``flapfarm worker`` (register, lease, heartbeat, report, drain), so an evaluator
written in Python -- a MuJoCo, PyBullet or CFD wrapper -- gets the farm's leases,
retries, store, evaluation cache and analysis unchanged::

    import flapfarm

    def evaluate(x):                 # the genes, in the declared order
        return [x[0], 1 - x[0] ** 2]  # the objectives, in the declared order

    flapfarm.Worker(problem="my-problem", evaluate=evaluate).run("http://head:50051")

What the worker does:

- **register** with the problem's name (the coordinator leases it only that problem's
  jobs), then **lease** jobs in batches, waiting for work with a long poll;
- **evaluate** each job by calling ``evaluate(x)``; an exception, or a return value that
  is not a sequence of numbers, is reported as a failed evaluation with its message
  (the engine treats the design as infeasible, the store keeps why, the campaign goes
  on), never a crash of the worker;
- **heartbeat** from a background thread at the interval the coordinator asks for, so
  its leases live while a long evaluation runs;
- **report** results as soon as a batch is done (the coordinator stores them and
  acknowledges; a duplicate is a no-op);
- on **SIGTERM** or SIGINT (or :meth:`Worker.stop`, or the coordinator asking it to
  drain) it finishes and reports the jobs it holds, tells the coordinator it is
  leaving, and returns;
- if the coordinator restarts, it registers again; while it is unreachable, it retries
  with backoff.

Evaluations must be deterministic in ``x`` for a campaign to be reproducible: a campaign
is then the same front whoever evaluates it, however many workers, killed or not.
"""

from __future__ import annotations

import logging
import signal
import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from numbers import Real
from typing import Any, Callable, List, Optional, Sequence

import grpc

from flapfarm.channel import PathLike, connect, resolve_token
from flapfarm.errors import FlapfarmError
from flapfarm.v1 import worker_pb2, worker_pb2_grpc

__all__ = ["Worker", "PROTOCOL_VERSION"]

#: The worker protocol version this package speaks (the coordinator's must equal it).
PROTOCOL_VERSION = 2

#: What the worker calls its simulator version (only external problems are served, so
#: the coordinator matches it by problem name, not by this).
SIM_VERSION = "python/flapfarm-0.1.0"

log = logging.getLogger("flapfarm.worker")

Evaluate = Callable[[List[float]], Sequence[float]]


class _Reregister(Exception):
    """The coordinator no longer knows this worker (it restarted): register again."""


class Worker:
    """A worker of one external problem.

    Args:
        problem: the problem's name, as campaigns declare it (``problem.name``).
        evaluate: called with the genes of one design (a list of floats, in the declared
            order; an integer gene holds an integral float); returns the objective
            values in the declared order and senses (as measured, not negated).
        capacity: evaluations run at once (threads calling ``evaluate``); default 1.
        name: the worker's name in the store (default: host name and process id).
        wait_ms: how long one lease call waits for work, milliseconds.
    """

    def __init__(
        self,
        problem: str,
        evaluate: Evaluate,
        *,
        capacity: int = 1,
        name: Optional[str] = None,
        wait_ms: int = 2000,
    ) -> None:
        if not problem:
            raise ValueError("problem must name the external problem this worker serves")
        if capacity < 1:
            raise ValueError("capacity must be at least 1")
        self.problem = problem
        self.evaluate = evaluate
        self.capacity = capacity
        self.name = name or f"{socket.gethostname()}/py-{threading.get_native_id()}"
        self.wait_ms = wait_ms
        self._stop = threading.Event()
        #: Results stored by the coordinator (accepted), for the operator's eyes.
        self.accepted = 0

    def stop(self) -> None:
        """Ask the worker to finish the jobs it holds, report them and leave."""
        self._stop.set()

    def run(
        self,
        url: str,
        *,
        token: Optional[str] = None,
        token_file: Optional[PathLike] = None,
        tls_ca: Optional[PathLike] = None,
    ) -> None:
        """Serve the coordinator at ``url`` until stopped (SIGTERM, SIGINT,
        :meth:`stop`, or the coordinator asking it to drain).

        ``token``/``token_file``/``$FLAPFARM_TOKEN`` and ``tls_ca`` as for
        :class:`flapfarm.Client` (the token needs the worker role).

        Raises:
            FlapfarmError: a refusal that retrying cannot fix (e.g.
                ``FAILED_PRECONDITION`` for another protocol version,
                ``PERMISSION_DENIED`` for a token without the worker role).
        """
        channel, metadata = connect(url, token=resolve_token(token, token_file), tls_ca=tls_ca)
        stub = worker_pb2_grpc.WorkerServiceStub(channel)
        restore = self._handle_signals()
        try:
            with ThreadPoolExecutor(max_workers=self.capacity) as pool:
                _Session(self, stub, metadata, pool).serve()
        finally:
            restore()
            channel.close()

    def _handle_signals(self) -> Callable[[], None]:
        """SIGTERM and SIGINT stop the worker (only possible from the main thread)."""
        if threading.current_thread() is not threading.main_thread():
            return lambda: None
        previous = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
        for s in previous:
            signal.signal(s, lambda *_: self.stop())

        def restore() -> None:
            for s, h in previous.items():
                signal.signal(s, h)

        return restore


class _Session:
    """One run of a worker against one coordinator: registrations, leases, reports."""

    #: Backoff between reconnection attempts, seconds.
    BACKOFF_S = (0.1, 0.2, 0.5, 1.0, 2.0)

    def __init__(self, worker: Worker, stub: Any, metadata: Any, pool: ThreadPoolExecutor) -> None:
        self.w = worker
        self.stub = stub
        self.metadata = metadata
        self.pool = pool
        self.worker_id: Optional[int] = None
        self.heartbeat_s = 1.0
        self.cancelled: set = set()

    def _call(self, name: str, request: Any, timeout_s: float = 30.0) -> Any:
        try:
            return getattr(self.stub, name)(request, timeout=timeout_s, metadata=self.metadata)
        except grpc.RpcError as err:
            error = FlapfarmError.from_rpc(err, name)
            if error.code is grpc.StatusCode.NOT_FOUND and name != "Register":
                raise _Reregister() from None
            raise error from None

    def serve(self) -> None:
        """Register, then lease-evaluate-report until stopped; drain at the end."""
        attempt = 0
        while not self.w._stop.is_set():
            try:
                self._register()
                attempt = 0
                self._work()
            except _Reregister:
                log.warning("the coordinator forgot this worker (restarted?): registering again")
                continue
            except FlapfarmError as err:
                if not _transient(err):
                    raise
                delay = self.BACKOFF_S[min(attempt, len(self.BACKOFF_S) - 1)]
                attempt += 1
                log.warning("%s; retrying in %.1f s", err, delay)
                self.w._stop.wait(delay)
        self._drain()

    def _register(self) -> None:
        r = self._call(
            "Register",
            worker_pb2.RegisterRequest(
                protocol_version=PROTOCOL_VERSION,
                sim_version=SIM_VERSION,
                capacity=self.w.capacity,
                hostname=socket.gethostname(),
                name=self.w.name,
                problems=[self.w.problem],
            ),
        )
        self.worker_id = r.worker_id
        self.heartbeat_s = max(r.heartbeat_interval_ms, 50) / 1000.0
        log.info("registered as worker %d for problem %s", self.worker_id, self.w.problem)

    def _work(self) -> None:
        """Lease, evaluate, report, with a heartbeat thread alive meanwhile."""
        beating = threading.Event()
        beat = threading.Thread(target=self._heartbeat, args=(beating,), daemon=True)
        beat.start()
        try:
            while not self.w._stop.is_set():
                lease = self._call(
                    "Lease",
                    worker_pb2.LeaseRequest(
                        worker_id=self.worker_id, max_jobs=self.w.capacity, wait_ms=self.w.wait_ms
                    ),
                    timeout_s=self.w.wait_ms / 1000.0 + 30.0,
                )
                self._note_cancelled(lease.cancelled)
                jobs = [j for j in lease.jobs if _key(j.key) not in self.cancelled]
                if jobs:
                    self._report(list(self.pool.map(self._evaluate, jobs)))
        finally:
            beating.set()
            beat.join()

    def _heartbeat(self, done: threading.Event) -> None:
        while not done.wait(self.heartbeat_s):
            try:
                r = self._call("Heartbeat", worker_pb2.HeartbeatRequest(worker_id=self.worker_id), 10.0)
                if r.drain:
                    log.info("the coordinator asks this worker to drain")
                    self.w.stop()
            except (FlapfarmError, _Reregister) as err:
                # The lease loop sees the same failure on its next call and handles it.
                log.debug("heartbeat failed: %s", err)

    def _evaluate(self, job: Any) -> Any:
        start = time.perf_counter()
        result = worker_pb2.JobResult(key=job.key, attempt=job.attempt)
        failure = self._outcome(job, result)
        if failure is not None:
            result.failure = failure
        result.wall_time_ms = (time.perf_counter() - start) * 1000.0
        return result

    def _outcome(self, job: Any, result: Any) -> Optional[str]:
        """Fill ``result.objectives``, or return why the job failed."""
        if job.WhichOneof("task") != "external" or job.external.problem != self.w.problem:
            return f"this worker serves the external problem {self.w.problem} only"
        try:
            values = self.w.evaluate(list(job.external.x))
        except Exception as err:  # noqa: BLE001 (a user's evaluator may raise anything)
            return f"evaluate raised {type(err).__name__}: {err}"
        try:
            numbers = [float(v) for v in values]
            if not all(isinstance(v, Real) for v in values):
                raise TypeError
        except (TypeError, ValueError):
            return f"evaluate returned {values!r}, not a sequence of numbers"
        result.objectives.values.extend(numbers)
        return None

    def _report(self, results: List[Any]) -> None:
        r = self._call("Report", worker_pb2.ReportRequest(worker_id=self.worker_id, results=results))
        self.w.accepted += r.accepted
        for why in r.rejected:
            log.warning("the coordinator rejected a result: %s", why)
        self._note_cancelled(r.cancelled)

    def _note_cancelled(self, keys: Any) -> None:
        # Only jobs leased to this worker are ever cancelled for it, and it skips each
        # once: a bounded set is enough.
        if len(self.cancelled) > 10_000:
            self.cancelled.clear()
        self.cancelled.update(_key(k) for k in keys)

    def _drain(self) -> None:
        if self.worker_id is None:
            return
        try:
            r = self._call("Drain", worker_pb2.DrainRequest(worker_id=self.worker_id), 10.0)
            log.info("drained: %d leases returned", r.returned_leases)
        except (FlapfarmError, _Reregister) as err:
            log.warning("could not drain: %s", err)


def _transient(err: FlapfarmError) -> bool:
    """Is a refusal worth waiting out? An unreachable coordinator is; so is one whose
    running campaigns are all of other problems (``FAILED_PRECONDITION``, until a
    campaign of this problem is submitted), but not another protocol version."""
    if err.code in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED):
        return True
    return err.code is grpc.StatusCode.FAILED_PRECONDITION and "protocol" not in err.message


def _key(k: Any) -> tuple:
    return (k.campaign_id, k.generation, k.index)
