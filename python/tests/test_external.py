"""Bring-your-own evaluators: an external problem farmed to Python workers.

The coordinator leases an external campaign's jobs only to workers that declared its
problem; a Python worker evaluating ZDT1 in Python produces the same front as the
built-in ZDT1 on the Rust worker, objectives and genes equal to the bit, even with one
of two Python workers SIGKILLed mid-campaign.
"""

from __future__ import annotations

import importlib.util
import json
import threading
from typing import Iterator, List

import grpc
import pytest

import flapfarm
from conftest import zdt1_config
from farm import REPO, Coordinator, python_worker, rust_worker, wait_until
from flapfarm.v1 import worker_pb2, worker_pb2_grpc
from flapfarm.worker import PROTOCOL_VERSION

WORKER_SCRIPT = REPO / "python" / "examples" / "zdt1_worker.py"
POP, GENERATIONS, SEED = 16, 10, 7


def _example_worker():
    spec = importlib.util.spec_from_file_location("zdt1_worker", WORKER_SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


zdt1 = _example_worker().zdt1


def external_config(name: str, problem: str = "zdt1-py", population: int = POP,
                    generations: int = GENERATIONS, seed: int = SEED) -> str:
    """``examples/external-zdt1.toml`` with a small population."""
    text = (REPO / "examples" / "external-zdt1.toml").read_text()
    text = text.replace('name = "external-zdt1"', f'name = "{name}"').replace("seed = 1", f"seed = {seed}")
    text = text.replace('name = "zdt1-py"', f'name = "{problem}"')
    return text.replace("population_size = 100", f"population_size = {population}").replace(
        "generations = 250", f"generations = {generations}"
    )


@pytest.fixture(scope="module")
def coordinator(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Coordinator]:
    # A short lease timeout: a killed worker's leases come back within a second.
    db = tmp_path_factory.mktemp("store") / "flapfarm.db"
    with Coordinator(db, ["--lease-timeout-ms", "1000"]) as c:
        yield c


def bits(front) -> List[List[str]]:  # noqa: ANN001 (a DataFrame)
    """Every member's index, genes and objectives as exact hex floats, in order."""
    rows = front.sort_values(["generation", "index"])
    return [[str(int(r.iloc[0])), str(int(r.iloc[1]))] + [float(v).hex() for v in r.iloc[2:]]
            for _, r in rows.iterrows()]


def evaluators_of(client: flapfarm.Client, campaign: flapfarm.Campaign) -> set:
    rows = client.query(
        "SELECT DISTINCT w.name FROM evaluations e JOIN workers w ON w.worker_id = e.worker_id "
        f"WHERE e.campaign_id = {campaign.id}"
    )
    return set(rows["name"])


def test_python_workers_give_the_builtin_front_to_the_bit(
    client: flapfarm.Client, coordinator: Coordinator
) -> None:
    with rust_worker(coordinator.url, "rust-ref"):
        builtin = client.submit(zdt1_config("builtin-zdt1", POP, GENERATIONS, SEED))
        builtin.wait()
        # The Rust worker is connected while the external campaign runs, and gets none of it.
        with python_worker(WORKER_SCRIPT, coordinator.url, "py-a") as a, \
                python_worker(WORKER_SCRIPT, coordinator.url, "py-b") as b:
            external = client.submit(external_config("external-zdt1-killed"))
            for p in external.watch():
                if p.generation >= 2 and b.popen.poll() is None:
                    b.kill()  # SIGKILL mid-campaign: its leases expire and go to py-a
            assert external.info().status is flapfarm.Status.FINISHED, a.tail()
    reference, farmed = builtin.front(), external.front()
    assert list(farmed.columns[2:32]) == [f"x{i}" for i in range(30)], "genes named as declared"
    assert len(reference) >= 2
    assert bits(farmed) == bits(reference), "the same front, genes and objectives equal to the bit"
    assert evaluators_of(client, builtin) == {"rust-ref"}
    assert evaluators_of(client, external) <= {"py-a", "py-b"} and "py-a" in evaluators_of(client, external)
    hv = client.query(
        "SELECT campaign_id, hypervolume FROM hypervolume_by_generation "
        f"WHERE campaign_id IN ({builtin.id}, {external.id}) AND generation = {GENERATIONS - 1}"
    )
    assert hv["hypervolume"].nunique() == 1 and hv["hypervolume"].notna().all()


def _run_in_thread(worker: flapfarm.Worker, url: str) -> threading.Thread:
    t = threading.Thread(target=worker.run, args=(url,), daemon=True)
    t.start()
    return t


def test_evaluator_failures_are_stored_failed_evaluations(
    client: flapfarm.Client, coordinator: Coordinator
) -> None:
    def evaluate(x: List[float]) -> List[float]:
        if x[0] < 0.2:
            raise RuntimeError("solver diverged")
        if x[0] > 0.9:
            return [x[0], 99.0]  # outside f2's declared [0, 10]
        if 0.5 < x[0] < 0.55:
            return ["not", "numbers"]  # type: ignore[list-item]
        return zdt1(x)

    worker = flapfarm.Worker(problem="flaky", evaluate=evaluate, name="py-flaky", capacity=2)
    thread = _run_in_thread(worker, coordinator.url)
    try:
        campaign = client.submit(external_config("external-flaky", problem="flaky", generations=3))
        assert campaign.wait().status is flapfarm.Status.FINISHED
    finally:
        worker.stop()
        thread.join(30)
    assert not thread.is_alive(), "the worker leaves when stopped"
    rows = client.query(
        "SELECT i.genotype_json, e.status, e.error, e.objectives_json FROM evaluations e "
        "JOIN individuals i ON i.campaign_id = e.campaign_id AND i.generation = e.generation AND i.idx = e.idx "
        f"WHERE e.campaign_id = {campaign.id}"
    )
    assert len(rows) == POP * 3
    for _, r in rows.iterrows():
        x = json.loads(r["genotype_json"])
        if r["status"] == "ok":
            assert json.loads(r["objectives_json"]) == zdt1(x), "stored as reported, to the bit"
            continue
        assert ("evaluate raised RuntimeError: solver diverged" in r["error"]
                or "outside its declared bounds [0, 10]" in r["error"]
                or "not a sequence of numbers" in r["error"]), (x[0], r["error"])
    errors = " ".join(rows["error"].dropna())
    assert "solver diverged" in errors and "declared bounds" in errors


def test_registration_declares_checked_problem_names(coordinator: Coordinator) -> None:
    stub = worker_pb2_grpc.WorkerServiceStub(grpc.insecure_channel(coordinator.addr))
    with pytest.raises(grpc.RpcError) as err:
        stub.Register(worker_pb2.RegisterRequest(
            protocol_version=PROTOCOL_VERSION, sim_version="python/test", capacity=1, problems=["not a name"]))
    assert err.value.code() is grpc.StatusCode.INVALID_ARGUMENT and "not a name" in err.value.details()


def test_another_protocol_version_is_refused_not_retried(coordinator: Coordinator) -> None:
    import flapfarm.worker as w

    worker = flapfarm.Worker(problem="zdt1-py", evaluate=zdt1)
    old, w.PROTOCOL_VERSION = w.PROTOCOL_VERSION, 99
    try:
        with pytest.raises(flapfarm.FlapfarmError) as err:
            worker.run(coordinator.url)
    finally:
        w.PROTOCOL_VERSION = old
    assert err.value.code is grpc.StatusCode.FAILED_PRECONDITION and "protocol" in err.value.message


def test_sigterm_drains_and_exits_cleanly(coordinator: Coordinator, client: flapfarm.Client) -> None:
    with python_worker(WORKER_SCRIPT, coordinator.url, "py-term") as p:
        wait_until(lambda: any("registered as worker" in line for line in p.stderr), 30, "registration")
        assert p.terminate() == 0, p.tail()
        assert any("drained" in line for line in p.stderr), p.tail()


def test_bad_external_declarations_name_the_field(client: flapfarm.Client) -> None:
    with pytest.raises(flapfarm.FlapfarmError) as err:
        client.submit(external_config("bad-ext").replace("count = 30", "count = 0"))
    assert err.value.code is grpc.StatusCode.INVALID_ARGUMENT and "problem.genes[0].count" in err.value.message


def test_flapfarm_run_refuses_an_external_problem(tmp_path) -> None:  # noqa: ANN001
    import subprocess

    from farm import flapfarm_bin

    run = subprocess.run(
        [flapfarm_bin(), "run", str(REPO / "examples" / "external-zdt1.toml"), "--db", str(tmp_path / "x.db")],
        cwd=tmp_path, capture_output=True, text=True, timeout=60,
    )
    assert run.returncode != 0
    assert "external problem (zdt1-py)" in run.stderr and "flapfarm coordinator" in run.stderr, run.stderr
    assert not (tmp_path / "x.db").exists(), "refused before a store is made"
