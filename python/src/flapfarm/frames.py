"""Wire messages to pandas DataFrames: a query result, a front, a list of transfers.

Columns are flat and typed, one per gene and per objective, so a front goes straight
into pandas, pymoo or a plot without unpacking strings.
"""

from __future__ import annotations

from typing import Any, List, Optional, Sequence

import pandas as pd

from flapfarm.v1 import campaign_pb2, query_pb2, transfer_pb2

__all__ = ["query_frame", "front_frame", "transfers_frame"]


def _cell(value: query_pb2.Value) -> Any:
    kind = value.WhichOneof("kind")
    if kind is None or kind == "null":
        return None
    return getattr(value, kind)


def query_frame(response: query_pb2.QueryResponse) -> pd.DataFrame:
    """The rows of a ``QueryResponse``, one column per SQL column (NULL is ``None``,
    or NaN in a numeric column). ``df.attrs["truncated"]`` says whether ``max_rows``
    cut the result."""
    rows = [[_cell(v) for v in row.values] for row in response.rows]
    frame = pd.DataFrame.from_records(rows, columns=list(response.columns))
    frame.attrs["truncated"] = response.truncated
    return frame


def front_frame(front: campaign_pb2.Front, gene_names: Optional[Sequence[str]] = None) -> pd.DataFrame:
    """The members of a ``Front``: ``generation``, ``index``, one column per gene
    (named as the problem names them — the coordinator's ``Front.gene_names``: a wing's
    genotype names, an external problem's declared genes, ``x0``, ``x1``, ... for a
    test problem — else ``gene_names``, else ``gene_0``, ``gene_1``, ...), one per
    objective (its name, the value as reported, not negated) and, for wing campaigns,
    ``blades``, ``span_m``, ``c_ms`` and ``wing_json``. ``df.attrs`` holds the
    campaign, generation and hypervolume."""
    n_genes = max((len(m.genes) for m in front.members), default=len(front.gene_names))
    names = list(front.gene_names) or list(gene_names or ())
    genes = names if len(names) == n_genes else [f"gene_{i}" for i in range(n_genes)]
    objectives = list(front.objective_names)
    wing = any(m.wing_json for m in front.members)
    records: List[List[Any]] = []
    for m in front.members:
        row: List[Any] = [m.generation, m.index, *m.genes, *m.objectives]
        if wing:
            row += [m.blades, m.span_m, m.c_ms, m.wing_json]
        records.append(row)
    columns = ["generation", "index", *genes, *objectives]
    if wing:
        columns += ["blades", "span_m", "c_ms", "wing_json"]
    frame = pd.DataFrame.from_records(records, columns=columns)
    frame.attrs.update(
        campaign_id=front.campaign_id,
        generation=front.generation,
        hypervolume=front.hypervolume,
    )
    return frame


_TRANSFER_OPTIONAL = ("lift_mean_n", "lift_sd_n", "c_ms", "str")


def transfers_frame(response: transfer_pb2.ListTransfersResponse) -> pd.DataFrame:
    """Stored transfers, one row each, with the columns of the ``transfer_gap`` view:
    ``transfer_id``, ``campaign_id``, ``generation``, ``index`` (the design, if any),
    ``rig``, ``status``, ``emulated``, ``sim_lift_n`` (L_S), ``lift_mean_n`` (L_R),
    ``lift_sd_n``, ``c_ms``, ``str`` (NaN when not measured), ``label``,
    ``measured_at``, ``agent_id``, ``job_id``, ``artefact_path``, ``artefact_sha256``."""
    records = []
    for t in response.transfers:
        design = t.campaign if t.HasField("campaign") else None
        row = {
            "transfer_id": t.transfer_id,
            "campaign_id": design.campaign_id if design else None,
            "generation": design.generation if design else None,
            "index": design.index if design else None,
            "rig": t.rig,
            "status": t.status,
            "emulated": t.emulated,
            "sim_lift_n": t.sim_lift_n,
        }
        for name in _TRANSFER_OPTIONAL:
            row[name] = getattr(t, name) if t.HasField(name) else float("nan")
        row.update(
            label=t.label,
            measured_at=t.measured_at,
            agent_id=t.agent_id,
            job_id=t.job_id,
            artefact_path=t.artefact_path,
            artefact_sha256=t.artefact_sha256,
        )
        records.append(row)
    columns = [
        "transfer_id", "campaign_id", "generation", "index", "rig", "status", "emulated",
        "sim_lift_n", *_TRANSFER_OPTIONAL, "label", "measured_at", "agent_id", "job_id",
        "artefact_path", "artefact_sha256",
    ]
    return pd.DataFrame.from_records(records, columns=columns)
