"""Driving a coordinator from Python: submit, follow, cancel and read campaigns, and
query the store.

A :class:`Client` wraps the coordinator's ``CampaignService``, ``QueryService`` and
``TransferService``; :meth:`Client.submit` returns a :class:`Campaign`, a handle on one
campaign by id. Results come back as pandas DataFrames, progress as
:class:`Progress` records, failures as :class:`flapfarm.FlapfarmError`.

Example::

    import flapfarm
    client = flapfarm.Client("http://127.0.0.1:50051")
    campaign = client.submit(open("examples/zdt1.toml").read())
    for p in campaign.watch():
        print(p.generation, p.hypervolume)
    print(campaign.front())
"""

from __future__ import annotations

import enum
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, List, Mapping, Optional, TypeVar, Union

import grpc
import pandas as pd

from flapfarm.channel import PathLike, connect, resolve_token
from flapfarm.errors import FlapfarmError
from flapfarm.frames import front_frame, query_frame, transfers_frame
from flapfarm.v1 import (
    campaign_pb2,
    campaign_pb2_grpc,
    query_pb2,
    query_pb2_grpc,
    transfer_pb2,
    transfer_pb2_grpc,
)

__all__ = ["Client", "Campaign", "CampaignInfo", "Progress", "Status"]

T = TypeVar("T")


class Status(enum.Enum):
    """Lifecycle of a campaign (``flapfarm.v1.CampaignStatus``)."""

    UNSPECIFIED = 0
    PENDING = 1
    RUNNING = 2
    FINISHED = 3
    CANCELLED = 4
    FAILED = 5

    @property
    def done(self) -> bool:
        """True when the campaign will not run any further."""
        return self in (Status.FINISHED, Status.CANCELLED, Status.FAILED)


@dataclass(frozen=True)
class CampaignInfo:
    """A campaign as the coordinator stores it."""

    campaign_id: int
    name: str
    status: Status
    seed: int
    sim_version: str
    generations_done: int
    generations_total: int
    evaluations: int
    hypervolume: float
    config_toml: str
    error: str
    created_unix_ms: int
    #: The campaign this one was extended or forked from (``None``: submitted).
    parent_campaign_id: Optional[int] = None
    #: The parent's last generation it was seeded with (``None``: submitted).
    parent_generation: Optional[int] = None
    #: ``"extend"``, ``"fork"``, or ``None`` for a submitted campaign.
    lineage: Optional[str] = None
    #: Why a failed campaign failed: ``"store"`` (the database; :meth:`Campaign.resume`
    #: starts it again) or ``"campaign"``; ``None`` unless it failed.
    failure_kind: Optional[str] = None

    @classmethod
    def from_wire(cls, c: campaign_pb2.Campaign) -> "CampaignInfo":
        return cls(
            campaign_id=c.campaign_id,
            name=c.name,
            status=Status(c.status),
            seed=c.seed,
            sim_version=c.sim_version,
            generations_done=c.generations_done,
            generations_total=c.generations_total,
            evaluations=c.evaluations,
            hypervolume=c.hypervolume,
            config_toml=c.config_toml,
            error=c.error,
            created_unix_ms=c.created_unix_ms,
            parent_campaign_id=c.parent_campaign_id or None,
            parent_generation=c.parent_generation if c.parent_campaign_id else None,
            lineage=c.lineage or None,
            failure_kind=c.failure_kind or None,
        )


@dataclass(frozen=True)
class Progress:
    """Where a campaign stands after one generation (``CampaignProgress``)."""

    campaign_id: int
    #: The generation just completed (0 = the initial population).
    generation: int
    generations_total: int
    #: Evaluations stored so far.
    evaluations: int
    #: Evaluations per second over the last generation.
    evaluations_per_s: float
    #: Hypervolume of this generation's front.
    hypervolume: float
    #: Best mean lift of the generation, N (wing campaigns; 0 otherwise).
    best_lift_n: float
    status: Status

    @classmethod
    def from_wire(cls, p: campaign_pb2.CampaignProgress) -> "Progress":
        return cls(
            campaign_id=p.campaign_id,
            generation=p.generation,
            generations_total=p.generations_total,
            evaluations=p.evaluations,
            evaluations_per_s=p.evaluations_per_s,
            hypervolume=p.hypervolume,
            best_lift_n=p.best_lift_n,
            status=Status(p.status),
        )


class Client:
    """A connection to one coordinator.

    Args:
        url: ``http://HOST:PORT`` (clear text, e.g. loopback) or ``https://HOST:PORT``.
        token: a bearer token (submitter role to submit and cancel, reader to read);
            default: the contents of ``token_file``, else ``$FLAPFARM_TOKEN``.
        token_file: a file holding the token (as written by ``deploy/gen-secrets.sh``).
        tls_ca: the CA certificate (PEM file) to trust for an ``https`` URL; default:
            the system's roots.
        timeout_s: deadline of each unary call, seconds (watching has none).

    Raises:
        ValueError: for a malformed URL or an empty token file.
    """

    def __init__(
        self,
        url: str,
        *,
        token: Optional[str] = None,
        token_file: Optional[PathLike] = None,
        tls_ca: Optional[PathLike] = None,
        timeout_s: float = 60.0,
    ) -> None:
        self.url = url
        self.timeout_s = timeout_s
        self._channel, self._metadata = connect(
            url, token=resolve_token(token, token_file), tls_ca=tls_ca
        )
        self._campaigns = campaign_pb2_grpc.CampaignServiceStub(self._channel)
        self._query = query_pb2_grpc.QueryServiceStub(self._channel)
        self._transfers = transfer_pb2_grpc.TransferServiceStub(self._channel)

    def close(self) -> None:
        """Close the connection."""
        self._channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _call(self, name: str, method: Callable[..., T], request: Any) -> T:
        try:
            return method(request, timeout=self.timeout_s, metadata=self._metadata)
        except grpc.RpcError as err:
            raise FlapfarmError.from_rpc(err, name) from None

    def submit(self, config: Union[str, "os.PathLike[str]"]) -> "Campaign":
        """Submit a campaign.

        Args:
            config: the campaign config as TOML text, or the path of a TOML file
                (a ``pathlib.Path``; see docs/campaign.md for its keys).

        Returns:
            A handle on the stored campaign.

        Raises:
            FlapfarmError: ``INVALID_ARGUMENT`` naming the offending field for a bad
                config, ``PERMISSION_DENIED`` without the submitter role.
        """
        text = Path(config).read_text() if isinstance(config, os.PathLike) else config
        c = self._call(
            "SubmitCampaign",
            self._campaigns.SubmitCampaign,
            campaign_pb2.SubmitCampaignRequest(config_toml=text),
        )
        return Campaign(self, c.campaign_id)

    def campaign(self, campaign_id: int) -> "Campaign":
        """A handle on campaign ``campaign_id`` (not checked until used)."""
        return Campaign(self, campaign_id)

    def campaigns(self, limit: int = 100) -> List[CampaignInfo]:
        """The stored campaigns, newest first (at most ``limit``, at most 1000)."""
        r = self._call(
            "ListCampaigns",
            self._campaigns.ListCampaigns,
            campaign_pb2.ListCampaignsRequest(limit=limit),
        )
        return [CampaignInfo.from_wire(c) for c in r.campaigns]

    def query(self, sql: str, max_rows: int = 0) -> pd.DataFrame:
        """Run one read-only SQL statement on the store (see docs/schema.md).

        Args:
            sql: one ``SELECT``, ``WITH ... SELECT`` or ``EXPLAIN`` statement.
            max_rows: at most this many rows (0: the coordinator's default, 10000);
                ``df.attrs["truncated"]`` tells whether the result was cut.

        Raises:
            FlapfarmError: ``INVALID_ARGUMENT`` with the database's message for bad SQL,
                ``PERMISSION_DENIED`` for a write.
        """
        r = self._call(
            "Query", self._query.Query, query_pb2.QueryRequest(sql=sql, max_rows=max_rows)
        )
        return query_frame(r)

    def transfers(self, campaign_id: Optional[int] = None, limit: int = 0) -> pd.DataFrame:
        """Stored transfers (bench measurements beside their simulation), of one
        campaign or all, as a DataFrame (see :func:`flapfarm.frames.transfers_frame`)."""
        request = transfer_pb2.ListTransfersRequest(limit=limit)
        if campaign_id is not None:
            request.campaign_id = campaign_id
        r = self._call("ListTransfers", self._transfers.ListTransfers, request)
        return transfers_frame(r)


class Campaign:
    """A handle on one campaign of a :class:`Client`'s coordinator."""

    def __init__(self, client: Client, campaign_id: int) -> None:
        self.client = client
        self.id = campaign_id

    def __repr__(self) -> str:
        return f"Campaign({self.id}, {self.client.url!r})"

    def info(self) -> CampaignInfo:
        """The campaign as stored now. ``FlapfarmError`` (``NOT_FOUND``) if unknown."""
        c = self.client._call(
            "GetCampaign",
            self.client._campaigns.GetCampaign,
            campaign_pb2.GetCampaignRequest(campaign_id=self.id),
        )
        return CampaignInfo.from_wire(c)

    def watch(self) -> Iterator[Progress]:
        """Progress as the campaign runs: one :class:`Progress` per completed generation
        (first where it stands now), ending when it finishes, fails or is cancelled. A
        campaign not running on the coordinator yields one record and ends."""
        try:
            stream = self.client._campaigns.WatchCampaign(
                campaign_pb2.WatchCampaignRequest(campaign_id=self.id),
                metadata=self.client._metadata,
            )
            for p in stream:
                yield Progress.from_wire(p)
        except grpc.RpcError as err:
            raise FlapfarmError.from_rpc(err, "WatchCampaign") from None

    def wait(self) -> CampaignInfo:
        """Follow the campaign until it stops; its final state."""
        for _ in self.watch():
            pass
        return self.info()

    def cancel(self) -> CampaignInfo:
        """Cancel the campaign (its stored results stay); its state after."""
        c = self.client._call(
            "CancelCampaign",
            self.client._campaigns.CancelCampaign,
            campaign_pb2.CancelCampaignRequest(campaign_id=self.id),
        )
        return CampaignInfo.from_wire(c)

    def resume(self) -> CampaignInfo:
        """Start the campaign again after the database failed it (or after it was left
        unfinished with no coordinator running it); its state after."""
        c = self.client._call(
            "ResumeCampaign",
            self.client._campaigns.ResumeCampaign,
            campaign_pb2.ResumeCampaignRequest(campaign_id=self.id),
        )
        return CampaignInfo.from_wire(c)

    def extend(self, generations: int) -> "Campaign":
        """Run ``generations`` more generations of this finished campaign, continuing
        from its stored engine state: a new campaign whose config is this one's with
        ``nsga.generations`` raised, seeded with this one's stored generations, so it
        ends with the front of a campaign asked for the raised count from the start.

        Returns:
            A handle on the extension (started on the coordinator).

        Raises:
            FlapfarmError: ``FAILED_PRECONDITION`` unless this campaign is finished.
        """
        c = self.client._call(
            "ExtendCampaign",
            self.client._campaigns.ExtendCampaign,
            campaign_pb2.ExtendCampaignRequest(campaign_id=self.id, generations=generations),
        )
        return Campaign(self.client, c.campaign_id)

    def fork(
        self,
        from_generation: int,
        config: Optional[str] = None,
        overrides: Optional[Mapping[str, Any]] = None,
    ) -> "Campaign":
        """A new campaign seeded from generation ``from_generation`` of this one's
        population, continuing at the next generation.

        Args:
            from_generation: a completed generation of this campaign.
            config: a whole config (TOML text) for the fork; default: this one's.
            overrides: config keys to change (as ``flapfarm campaign fork --set``), e.g. ``{"nsga.mutation_eta": 30, "seed": 7}``
                (values as TOML: Python numbers, booleans and strings are written so).

        Returns:
            A handle on the fork (started on the coordinator). With the config
            unchanged it ends with this campaign's front.

        Raises:
            FlapfarmError: ``INVALID_ARGUMENT`` if the fork changes the problem, the
                simulator or the population size; ``FAILED_PRECONDITION`` if the
                generation is not completed.
        """
        request = campaign_pb2.ForkCampaignRequest(
            campaign_id=self.id,
            from_generation=from_generation,
            config_toml=config or "",
            set=[f"{k}={_toml_value(v)}" for k, v in (overrides or {}).items()],
        )
        c = self.client._call("ForkCampaign", self.client._campaigns.ForkCampaign, request)
        return Campaign(self.client, c.campaign_id)

    def front(self, generation: Optional[int] = None) -> pd.DataFrame:
        """The non-dominated front of ``generation`` (default: the latest completed),
        one row per member (see :func:`flapfarm.frames.front_frame`).

        Raises:
            FlapfarmError: ``NOT_FOUND`` if that generation is not complete.
        """
        request = campaign_pb2.GetFrontRequest(campaign_id=self.id)
        if generation is not None:
            request.generation = generation
        f = self.client._call("GetFront", self.client._campaigns.GetFront, request)
        return front_frame(f)

    def transfers(self) -> pd.DataFrame:
        """This campaign's transfers, as :meth:`Client.transfers`."""
        return self.client.transfers(campaign_id=self.id)


def _toml_value(v: Any) -> str:
    """A Python value as a TOML value (for :meth:`Campaign.fork`'s ``overrides``)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'
