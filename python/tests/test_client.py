"""The Python client against a real coordinator and a real Rust worker: submit, watch,
front, query, transfers, cancel, and failures as :class:`flapfarm.FlapfarmError`."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Iterator

import grpc
import pandas as pd
import pytest

import flapfarm
from conftest import zdt1_config
from farm import REPO, Coordinator, Proc, rust_worker
from flapfarm.v1 import bench_pb2, transfer_pb2, transfer_pb2_grpc


@pytest.fixture(scope="module")
def worker(coordinator: Coordinator) -> Iterator[Proc]:
    with rust_worker(coordinator.url, "rust-1") as w:
        yield w


def zdt1(x: list) -> tuple:
    """ZDT1 (Zitzler, Deb and Thiele, 2000) with the engine's operations in its order."""
    tail = 0.0
    for v in x[1:]:
        tail += v
    g = 1.0 + 9.0 / (len(x) - 1.0) * tail
    return x[0], g * (1.0 - math.sqrt(x[0] / g))


def test_submit_watch_and_front(client: flapfarm.Client, worker: Proc) -> None:
    campaign = client.submit(zdt1_config("py-submit", population=12, generations=6))
    progress = list(campaign.watch())
    generations = [p.generation for p in progress]
    assert generations == sorted(set(generations)), f"one message per generation, in order: {generations}"
    assert generations[-1] == 5 and progress[-1].status is flapfarm.Status.FINISHED
    assert all(p.generations_total == 6 for p in progress)
    info = campaign.info()
    assert info.status is flapfarm.Status.FINISHED and info.generations_done == 6
    assert info.evaluations == 12 * 6

    front = campaign.front()
    assert list(front.columns) == ["generation", "index", *[f"x{i}" for i in range(30)], "f1", "f2"]
    assert len(front) >= 1 and front.attrs["generation"] == 5
    for _, row in front.iterrows():
        f1, f2 = zdt1([row[f"x{i}"] for i in range(30)])
        assert (row["f1"], row["f2"]) == (f1, f2), "the built-in ZDT1, recomputed to the bit"


def test_front_equals_what_sql_returns(client: flapfarm.Client, worker: Proc) -> None:
    campaign = client.submit(zdt1_config("py-front-sql", population=10, generations=3))
    campaign.wait()
    front = campaign.front().sort_values(["generation", "index"]).reset_index(drop=True)
    rows = client.query(
        "SELECT f.member_generation AS generation, f.member_idx AS idx, e.objectives_json "
        "FROM fronts f JOIN evaluations e ON e.campaign_id = f.campaign_id "
        "AND e.generation = f.member_generation AND e.idx = f.member_idx "
        f"WHERE f.campaign_id = {campaign.id} AND f.generation = 2 ORDER BY 1, 2"
    )
    assert list(rows["generation"]) == list(front["generation"])
    assert list(rows["idx"]) == list(front["index"])
    stored = [json.loads(o) for o in rows["objectives_json"]]
    assert [s[0] for s in stored] == list(front["f1"]), "objectives equal to the bit"
    assert [s[1] for s in stored] == list(front["f2"])


def test_earlier_generation_front_and_missing_one(client: flapfarm.Client, worker: Proc) -> None:
    campaign = client.submit(zdt1_config("py-front-gen", population=10, generations=2))
    campaign.wait()
    assert campaign.front(generation=0)["generation"].eq(0).all()
    with pytest.raises(flapfarm.FlapfarmError) as err:
        campaign.front(generation=7)
    assert err.value.code is grpc.StatusCode.NOT_FOUND and "7" in err.value.message


def test_query_returns_typed_columns(client: flapfarm.Client, worker: Proc) -> None:
    client.submit(zdt1_config("py-query", population=10, generations=2)).wait()
    df = client.query(
        "SELECT campaign_id, campaign_name, generation, hypervolume, igd FROM hypervolume_by_generation "
        "WHERE campaign_name = 'py-query' ORDER BY generation"
    )
    assert list(df.columns) == ["campaign_id", "campaign_name", "generation", "hypervolume", "igd"]
    assert list(df["generation"]) == [0, 1]
    assert pd.api.types.is_integer_dtype(df["generation"])
    assert pd.api.types.is_float_dtype(df["hypervolume"])
    assert df.attrs["truncated"] is False
    cut = client.query("SELECT generation FROM hypervolume_by_generation", max_rows=1)
    assert len(cut) == 1 and cut.attrs["truncated"] is True


def test_query_errors_carry_status_and_message(client: flapfarm.Client) -> None:
    with pytest.raises(flapfarm.FlapfarmError) as err:
        client.query("SELECT * FROM no_such_table")
    assert err.value.code is grpc.StatusCode.INVALID_ARGUMENT and err.value.call == "Query"
    with pytest.raises(flapfarm.FlapfarmError) as err:
        client.query("DELETE FROM campaigns")
    assert err.value.code is grpc.StatusCode.PERMISSION_DENIED
    assert "PERMISSION_DENIED" in str(err.value)


def test_bad_config_names_the_field(client: flapfarm.Client) -> None:
    with pytest.raises(flapfarm.FlapfarmError) as err:
        client.submit(zdt1_config("py-bad").replace("population_size", "populaton_size"))
    assert err.value.code is grpc.StatusCode.INVALID_ARGUMENT
    assert "populaton_size" in err.value.message


def test_unknown_campaign_is_not_found(client: flapfarm.Client) -> None:
    with pytest.raises(flapfarm.FlapfarmError) as err:
        client.campaign(987654).info()
    assert err.value.code is grpc.StatusCode.NOT_FOUND
    with pytest.raises(flapfarm.FlapfarmError) as err:
        list(client.campaign(987654).watch())
    assert err.value.code is grpc.StatusCode.NOT_FOUND and err.value.call == "WatchCampaign"


def test_submit_a_file_list_and_cancel(client: flapfarm.Client, tmp_path: Path) -> None:
    # Far more generations than the test waits for; the worker is shared, so the
    # campaign may be running when it is cancelled.
    path = tmp_path / "long.toml"
    path.write_text(zdt1_config("py-cancel", population=10, generations=5000))
    campaign = client.submit(path)
    assert campaign.id in [c.campaign_id for c in client.campaigns()]
    assert campaign.cancel().status is flapfarm.Status.CANCELLED
    assert campaign.info().status is flapfarm.Status.CANCELLED
    assert campaign.info().generations_done < 5000


def test_transfers_as_a_frame_equal_the_transfer_gap_view(
    client: flapfarm.Client, coordinator: Coordinator
) -> None:
    wing = (REPO / "examples" / "wings" / "cd-b.json").read_text()
    stub = transfer_pb2_grpc.TransferServiceStub(client._channel)
    stub.RecordTransfer(
        transfer_pb2.RecordTransferRequest(
            agent_id="py-test-agent",
            job_id=1,
            wing_json=wing,
            label="CD-B",
            sim_lift_n=0.25,
            result=bench_pb2.BenchResult(
                lift_mean_n=0.2, lift_sd_n=0.01, per_cycle_lift_n=[0.19, 0.21], cycles=2,
                emulated=True, rig="emulated", measured_unix_ms=1_700_000_000_000,
                artefact_path="/var/lib/rig/raw/1.tar.zst", artefact_sha256="ab" * 32,
            ),
        )
    )
    df = client.transfers()
    row = df[df["agent_id"] == "py-test-agent"].iloc[0]
    assert row["emulated"] and row["label"] == "CD-B" and row["status"] == "measured"
    assert row["sim_lift_n"] == 0.25 and row["lift_mean_n"] == 0.2
    sql = client.query(f"SELECT l_s_n, l_r_n, str FROM transfer_gap WHERE transfer_id = {row['transfer_id']}")
    assert sql["l_s_n"][0] == row["sim_lift_n"] and sql["l_r_n"][0] == row["lift_mean_n"]
    assert sql["str"][0] == row["str"]
    assert row["artefact_sha256"] == "ab" * 32


def test_a_coordinator_that_is_not_there_is_unavailable() -> None:
    with flapfarm.Client("http://127.0.0.1:9", timeout_s=2) as c:
        with pytest.raises(flapfarm.FlapfarmError) as err:
            c.campaigns()
    assert err.value.code in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED)


def test_bad_urls_are_refused() -> None:
    with pytest.raises(ValueError, match="scheme"):
        flapfarm.Client("ftp://host:1")
    with pytest.raises(ValueError, match="port"):
        flapfarm.Client("http://host")
    with pytest.raises(ValueError, match="https"):
        flapfarm.Client("http://127.0.0.1:1", tls_ca="ca.crt")


def _bits(front: pd.DataFrame) -> list:
    """A front as comparable rows: key, genes and objectives (floats compared exactly)."""
    return sorted(map(tuple, front.itertuples(index=False)))


def test_extend_and_fork_end_with_the_fronts_of_the_equivalent_campaigns(
    client: flapfarm.Client, worker: Proc
) -> None:
    long = client.submit(zdt1_config("py-lineage", population=10, generations=8))
    assert long.wait().status is flapfarm.Status.FINISHED
    short = client.submit(zdt1_config("py-lineage", population=10, generations=4))
    short.wait()

    extended = short.extend(4)
    info = extended.wait()
    assert info.status is flapfarm.Status.FINISHED and info.generations_total == 8
    assert (info.lineage, info.parent_campaign_id, info.parent_generation) == ("extend", short.id, 3)
    assert _bits(extended.front()) == _bits(long.front()), "extend by 4 of 4 generations vs 8"

    fork = long.fork(5)
    assert fork.wait().status is flapfarm.Status.FINISHED
    assert _bits(fork.front()) == _bits(long.front()), "an unchanged fork ends with its parent's front"

    reseeded = long.fork(5, overrides={"seed": 99, "name": "py-reseeded"})
    info = reseeded.wait()
    assert (info.seed, info.name, info.lineage) == (99, "py-reseeded", "fork")

    with pytest.raises(flapfarm.FlapfarmError) as err:
        long.fork(2, overrides={"nsga.population_size": 12})
    assert err.value.code is grpc.StatusCode.INVALID_ARGUMENT and "population_size" in str(err.value)
    running = client.submit(zdt1_config("py-lineage-running", population=10, generations=100000))
    with pytest.raises(flapfarm.FlapfarmError) as err:
        running.extend(1)
    assert err.value.code is grpc.StatusCode.FAILED_PRECONDITION
    running.cancel()
