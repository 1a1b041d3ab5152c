"""``flapfarm export`` read back with pandas (CSV, JSON lines) and pyarrow (Parquet):
the same rows, columns and values — floats to the bit — as SQL over the store returns."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Iterator, List

import pandas as pd
import pytest

import flapfarm
from conftest import zdt1_config
from farm import Coordinator, Proc, flapfarm_bin, rust_worker

pyarrow = pytest.importorskip("pyarrow", reason="pyarrow is not installed (.ci/run installs it)")
import pyarrow.parquet  # noqa: E402  (after the skip)

GENES = [f"x{i}" for i in range(30)]


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple]:
    db = tmp_path_factory.mktemp("export-store") / "flapfarm.db"
    with Coordinator(db) as c, rust_worker(c.url, "export-1") as _w:
        yield c, db


@pytest.fixture()
def finished(store: tuple) -> tuple:
    coordinator, db = store
    with flapfarm.Client(coordinator.url, timeout_s=30) as client:
        campaign = client.submit(zdt1_config("py-export", population=10, generations=4))
        assert campaign.wait().status is flapfarm.Status.FINISHED
        sql = (
            "SELECT e.generation, e.idx, i.genotype_json, e.objectives_json, e.sim_version, e.status "
            f"FROM evaluations e JOIN individuals i USING (campaign_id, generation, idx) "
            f"WHERE e.campaign_id = {campaign.id} ORDER BY e.generation, e.idx"
        )
        rows = client.query(sql)
    return campaign.id, db, rows


def export(db: Path, campaign_id: int, what: str, fmt: str, out: Path) -> None:
    subprocess.run(
        [flapfarm_bin(), "export", "--campaign", str(campaign_id), "--what", what,
         "--format", fmt, "--out", str(out), "--db", str(db)],
        check=True,
        capture_output=True,
    )


def _floats(v: object) -> List[float]:
    return json.loads(v) if isinstance(v, str) else list(v)  # type: ignore[arg-type]


def test_evaluations_read_back_equal_sql(finished: tuple, tmp_path: Path) -> None:
    campaign_id, db, sql = finished
    expected_columns = [
        "campaign_id", "generation", "index", *GENES, "f1", "f2",
        "sim_version", "status", "error", "worker_id", "attempt", "wall_time_ms",
    ]
    frames = {}
    for fmt in ("csv", "jsonl", "parquet"):
        out = tmp_path / f"evaluations.{fmt}"
        export(db, campaign_id, "evaluations", fmt, out)
        if fmt == "csv":
            frames[fmt] = pd.read_csv(out)
        elif fmt == "jsonl":
            frames[fmt] = pd.read_json(out, lines=True, precise_float=True)
        else:
            frames[fmt] = pyarrow.parquet.read_table(out).to_pandas()
    for fmt, frame in frames.items():
        assert list(frame.columns) == expected_columns, fmt
        assert len(frame) == len(sql) == 10 * 4, fmt
        for (_, got), (_, want) in zip(frame.iterrows(), sql.iterrows()):
            assert (got["generation"], got["index"]) == (want["generation"], want["idx"]), fmt
            assert [got[g] for g in GENES] == _floats(want["genotype_json"]), fmt
            assert [got["f1"], got["f2"]] == _floats(want["objectives_json"]), fmt
            assert (got["sim_version"], got["status"]) == (want["sim_version"], want["status"]), fmt
    schema = pyarrow.parquet.read_schema(tmp_path / "evaluations.parquet")
    assert str(schema.field("x0").type) == "double" and str(schema.field("index").type) == "int64"


def test_front_export_is_the_campaign_front(finished: tuple, store: tuple, tmp_path: Path) -> None:
    campaign_id, db, _ = finished
    coordinator, _ = store
    out = tmp_path / "front.parquet"
    export(db, campaign_id, "front", "parquet", out)
    exported = pyarrow.parquet.read_table(out).to_pandas()
    with flapfarm.Client(coordinator.url, timeout_s=30) as client:
        front = client.campaign(campaign_id).front()
    key = ["generation", "index"]
    exported = exported.sort_values(key).reset_index(drop=True)
    front = front.sort_values(key).reset_index(drop=True)
    assert (exported["front_generation"] == front.attrs["generation"]).all()
    pd.testing.assert_frame_equal(
        exported[[*key, *GENES, "f1", "f2"]], front[[*key, *GENES, "f1", "f2"]], check_exact=True
    )
