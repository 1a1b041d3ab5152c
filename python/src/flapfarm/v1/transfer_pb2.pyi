from flapfarm.v1 import bench_pb2 as _bench_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class RecordTransferRequest(_message.Message):
    __slots__ = ("agent_id", "job_id", "campaign", "wing_json", "label", "sim_lift_n", "stroke", "result")
    AGENT_ID_FIELD_NUMBER: _ClassVar[int]
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    CAMPAIGN_FIELD_NUMBER: _ClassVar[int]
    WING_JSON_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    SIM_LIFT_N_FIELD_NUMBER: _ClassVar[int]
    STROKE_FIELD_NUMBER: _ClassVar[int]
    RESULT_FIELD_NUMBER: _ClassVar[int]
    agent_id: str
    job_id: int
    campaign: _bench_pb2.CampaignDesign
    wing_json: str
    label: str
    sim_lift_n: float
    stroke: _bench_pb2.StrokeSpec
    result: _bench_pb2.BenchResult
    def __init__(self, agent_id: _Optional[str] = ..., job_id: _Optional[int] = ..., campaign: _Optional[_Union[_bench_pb2.CampaignDesign, _Mapping]] = ..., wing_json: _Optional[str] = ..., label: _Optional[str] = ..., sim_lift_n: _Optional[float] = ..., stroke: _Optional[_Union[_bench_pb2.StrokeSpec, _Mapping]] = ..., result: _Optional[_Union[_bench_pb2.BenchResult, _Mapping]] = ...) -> None: ...

class RecordTransferResponse(_message.Message):
    __slots__ = ("transfer_id", "created")
    TRANSFER_ID_FIELD_NUMBER: _ClassVar[int]
    CREATED_FIELD_NUMBER: _ClassVar[int]
    transfer_id: int
    created: bool
    def __init__(self, transfer_id: _Optional[int] = ..., created: _Optional[bool] = ...) -> None: ...

class ListTransfersRequest(_message.Message):
    __slots__ = ("campaign_id", "limit")
    CAMPAIGN_ID_FIELD_NUMBER: _ClassVar[int]
    LIMIT_FIELD_NUMBER: _ClassVar[int]
    campaign_id: int
    limit: int
    def __init__(self, campaign_id: _Optional[int] = ..., limit: _Optional[int] = ...) -> None: ...

class Transfer(_message.Message):
    __slots__ = ("transfer_id", "agent_id", "job_id", "campaign", "rig", "status", "emulated", "sim_lift_n", "lift_mean_n", "lift_sd_n", "c_ms", "str", "artefact_path", "artefact_sha256", "label", "measured_at")
    TRANSFER_ID_FIELD_NUMBER: _ClassVar[int]
    AGENT_ID_FIELD_NUMBER: _ClassVar[int]
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    CAMPAIGN_FIELD_NUMBER: _ClassVar[int]
    RIG_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    EMULATED_FIELD_NUMBER: _ClassVar[int]
    SIM_LIFT_N_FIELD_NUMBER: _ClassVar[int]
    LIFT_MEAN_N_FIELD_NUMBER: _ClassVar[int]
    LIFT_SD_N_FIELD_NUMBER: _ClassVar[int]
    C_MS_FIELD_NUMBER: _ClassVar[int]
    STR_FIELD_NUMBER: _ClassVar[int]
    ARTEFACT_PATH_FIELD_NUMBER: _ClassVar[int]
    ARTEFACT_SHA256_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    MEASURED_AT_FIELD_NUMBER: _ClassVar[int]
    transfer_id: int
    agent_id: str
    job_id: int
    campaign: _bench_pb2.CampaignDesign
    rig: str
    status: str
    emulated: bool
    sim_lift_n: float
    lift_mean_n: float
    lift_sd_n: float
    c_ms: float
    str: float
    artefact_path: str
    artefact_sha256: str
    label: str
    measured_at: str
    def __init__(self, transfer_id: _Optional[int] = ..., agent_id: _Optional[str] = ..., job_id: _Optional[int] = ..., campaign: _Optional[_Union[_bench_pb2.CampaignDesign, _Mapping]] = ..., rig: _Optional[str] = ..., status: _Optional[str] = ..., emulated: _Optional[bool] = ..., sim_lift_n: _Optional[float] = ..., lift_mean_n: _Optional[float] = ..., lift_sd_n: _Optional[float] = ..., c_ms: _Optional[float] = ..., str: _Optional[float] = ..., artefact_path: _Optional[str] = ..., artefact_sha256: _Optional[str] = ..., label: _Optional[str] = ..., measured_at: _Optional[str] = ...) -> None: ...

class ListTransfersResponse(_message.Message):
    __slots__ = ("transfers",)
    TRANSFERS_FIELD_NUMBER: _ClassVar[int]
    transfers: _containers.RepeatedCompositeFieldContainer[Transfer]
    def __init__(self, transfers: _Optional[_Iterable[_Union[Transfer, _Mapping]]] = ...) -> None: ...
