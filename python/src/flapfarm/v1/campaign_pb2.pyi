from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class CampaignStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    CAMPAIGN_STATUS_UNSPECIFIED: _ClassVar[CampaignStatus]
    CAMPAIGN_STATUS_PENDING: _ClassVar[CampaignStatus]
    CAMPAIGN_STATUS_RUNNING: _ClassVar[CampaignStatus]
    CAMPAIGN_STATUS_FINISHED: _ClassVar[CampaignStatus]
    CAMPAIGN_STATUS_CANCELLED: _ClassVar[CampaignStatus]
    CAMPAIGN_STATUS_FAILED: _ClassVar[CampaignStatus]
CAMPAIGN_STATUS_UNSPECIFIED: CampaignStatus
CAMPAIGN_STATUS_PENDING: CampaignStatus
CAMPAIGN_STATUS_RUNNING: CampaignStatus
CAMPAIGN_STATUS_FINISHED: CampaignStatus
CAMPAIGN_STATUS_CANCELLED: CampaignStatus
CAMPAIGN_STATUS_FAILED: CampaignStatus

class SubmitCampaignRequest(_message.Message):
    __slots__ = ("config_toml",)
    CONFIG_TOML_FIELD_NUMBER: _ClassVar[int]
    config_toml: str
    def __init__(self, config_toml: _Optional[str] = ...) -> None: ...

class Campaign(_message.Message):
    __slots__ = ("campaign_id", "name", "status", "seed", "sim_version", "generations_done", "generations_total", "evaluations", "hypervolume", "config_toml", "error", "created_unix_ms", "parent_campaign_id", "parent_generation", "lineage", "failure_kind")
    CAMPAIGN_ID_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    SIM_VERSION_FIELD_NUMBER: _ClassVar[int]
    GENERATIONS_DONE_FIELD_NUMBER: _ClassVar[int]
    GENERATIONS_TOTAL_FIELD_NUMBER: _ClassVar[int]
    EVALUATIONS_FIELD_NUMBER: _ClassVar[int]
    HYPERVOLUME_FIELD_NUMBER: _ClassVar[int]
    CONFIG_TOML_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    CREATED_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    PARENT_CAMPAIGN_ID_FIELD_NUMBER: _ClassVar[int]
    PARENT_GENERATION_FIELD_NUMBER: _ClassVar[int]
    LINEAGE_FIELD_NUMBER: _ClassVar[int]
    FAILURE_KIND_FIELD_NUMBER: _ClassVar[int]
    campaign_id: int
    name: str
    status: CampaignStatus
    seed: int
    sim_version: str
    generations_done: int
    generations_total: int
    evaluations: int
    hypervolume: float
    config_toml: str
    error: str
    created_unix_ms: int
    parent_campaign_id: int
    parent_generation: int
    lineage: str
    failure_kind: str
    def __init__(self, campaign_id: _Optional[int] = ..., name: _Optional[str] = ..., status: _Optional[_Union[CampaignStatus, str]] = ..., seed: _Optional[int] = ..., sim_version: _Optional[str] = ..., generations_done: _Optional[int] = ..., generations_total: _Optional[int] = ..., evaluations: _Optional[int] = ..., hypervolume: _Optional[float] = ..., config_toml: _Optional[str] = ..., error: _Optional[str] = ..., created_unix_ms: _Optional[int] = ..., parent_campaign_id: _Optional[int] = ..., parent_generation: _Optional[int] = ..., lineage: _Optional[str] = ..., failure_kind: _Optional[str] = ...) -> None: ...

class ListCampaignsRequest(_message.Message):
    __slots__ = ("limit",)
    LIMIT_FIELD_NUMBER: _ClassVar[int]
    limit: int
    def __init__(self, limit: _Optional[int] = ...) -> None: ...

class ListCampaignsResponse(_message.Message):
    __slots__ = ("campaigns",)
    CAMPAIGNS_FIELD_NUMBER: _ClassVar[int]
    campaigns: _containers.RepeatedCompositeFieldContainer[Campaign]
    def __init__(self, campaigns: _Optional[_Iterable[_Union[Campaign, _Mapping]]] = ...) -> None: ...

class GetCampaignRequest(_message.Message):
    __slots__ = ("campaign_id",)
    CAMPAIGN_ID_FIELD_NUMBER: _ClassVar[int]
    campaign_id: int
    def __init__(self, campaign_id: _Optional[int] = ...) -> None: ...

class WatchCampaignRequest(_message.Message):
    __slots__ = ("campaign_id",)
    CAMPAIGN_ID_FIELD_NUMBER: _ClassVar[int]
    campaign_id: int
    def __init__(self, campaign_id: _Optional[int] = ...) -> None: ...

class CampaignProgress(_message.Message):
    __slots__ = ("campaign_id", "generation", "generations_total", "evaluations", "evaluations_per_s", "hypervolume", "best_lift_n", "status")
    CAMPAIGN_ID_FIELD_NUMBER: _ClassVar[int]
    GENERATION_FIELD_NUMBER: _ClassVar[int]
    GENERATIONS_TOTAL_FIELD_NUMBER: _ClassVar[int]
    EVALUATIONS_FIELD_NUMBER: _ClassVar[int]
    EVALUATIONS_PER_S_FIELD_NUMBER: _ClassVar[int]
    HYPERVOLUME_FIELD_NUMBER: _ClassVar[int]
    BEST_LIFT_N_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    campaign_id: int
    generation: int
    generations_total: int
    evaluations: int
    evaluations_per_s: float
    hypervolume: float
    best_lift_n: float
    status: CampaignStatus
    def __init__(self, campaign_id: _Optional[int] = ..., generation: _Optional[int] = ..., generations_total: _Optional[int] = ..., evaluations: _Optional[int] = ..., evaluations_per_s: _Optional[float] = ..., hypervolume: _Optional[float] = ..., best_lift_n: _Optional[float] = ..., status: _Optional[_Union[CampaignStatus, str]] = ...) -> None: ...

class CancelCampaignRequest(_message.Message):
    __slots__ = ("campaign_id",)
    CAMPAIGN_ID_FIELD_NUMBER: _ClassVar[int]
    campaign_id: int
    def __init__(self, campaign_id: _Optional[int] = ...) -> None: ...

class ResumeCampaignRequest(_message.Message):
    __slots__ = ("campaign_id",)
    CAMPAIGN_ID_FIELD_NUMBER: _ClassVar[int]
    campaign_id: int
    def __init__(self, campaign_id: _Optional[int] = ...) -> None: ...

class GetFrontRequest(_message.Message):
    __slots__ = ("campaign_id", "generation")
    CAMPAIGN_ID_FIELD_NUMBER: _ClassVar[int]
    GENERATION_FIELD_NUMBER: _ClassVar[int]
    campaign_id: int
    generation: int
    def __init__(self, campaign_id: _Optional[int] = ..., generation: _Optional[int] = ...) -> None: ...

class FrontMember(_message.Message):
    __slots__ = ("generation", "index", "genes", "objectives", "blades", "span_m", "c_ms", "wing_json")
    GENERATION_FIELD_NUMBER: _ClassVar[int]
    INDEX_FIELD_NUMBER: _ClassVar[int]
    GENES_FIELD_NUMBER: _ClassVar[int]
    OBJECTIVES_FIELD_NUMBER: _ClassVar[int]
    BLADES_FIELD_NUMBER: _ClassVar[int]
    SPAN_M_FIELD_NUMBER: _ClassVar[int]
    C_MS_FIELD_NUMBER: _ClassVar[int]
    WING_JSON_FIELD_NUMBER: _ClassVar[int]
    generation: int
    index: int
    genes: _containers.RepeatedScalarFieldContainer[float]
    objectives: _containers.RepeatedScalarFieldContainer[float]
    blades: int
    span_m: float
    c_ms: float
    wing_json: str
    def __init__(self, generation: _Optional[int] = ..., index: _Optional[int] = ..., genes: _Optional[_Iterable[float]] = ..., objectives: _Optional[_Iterable[float]] = ..., blades: _Optional[int] = ..., span_m: _Optional[float] = ..., c_ms: _Optional[float] = ..., wing_json: _Optional[str] = ...) -> None: ...

class Front(_message.Message):
    __slots__ = ("campaign_id", "generation", "objective_names", "members", "hypervolume", "gene_names")
    CAMPAIGN_ID_FIELD_NUMBER: _ClassVar[int]
    GENERATION_FIELD_NUMBER: _ClassVar[int]
    OBJECTIVE_NAMES_FIELD_NUMBER: _ClassVar[int]
    MEMBERS_FIELD_NUMBER: _ClassVar[int]
    HYPERVOLUME_FIELD_NUMBER: _ClassVar[int]
    GENE_NAMES_FIELD_NUMBER: _ClassVar[int]
    campaign_id: int
    generation: int
    objective_names: _containers.RepeatedScalarFieldContainer[str]
    members: _containers.RepeatedCompositeFieldContainer[FrontMember]
    hypervolume: float
    gene_names: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, campaign_id: _Optional[int] = ..., generation: _Optional[int] = ..., objective_names: _Optional[_Iterable[str]] = ..., members: _Optional[_Iterable[_Union[FrontMember, _Mapping]]] = ..., hypervolume: _Optional[float] = ..., gene_names: _Optional[_Iterable[str]] = ...) -> None: ...

class ExtendCampaignRequest(_message.Message):
    __slots__ = ("campaign_id", "generations")
    CAMPAIGN_ID_FIELD_NUMBER: _ClassVar[int]
    GENERATIONS_FIELD_NUMBER: _ClassVar[int]
    campaign_id: int
    generations: int
    def __init__(self, campaign_id: _Optional[int] = ..., generations: _Optional[int] = ...) -> None: ...

class ForkCampaignRequest(_message.Message):
    __slots__ = ("campaign_id", "from_generation", "config_toml", "set")
    CAMPAIGN_ID_FIELD_NUMBER: _ClassVar[int]
    FROM_GENERATION_FIELD_NUMBER: _ClassVar[int]
    CONFIG_TOML_FIELD_NUMBER: _ClassVar[int]
    SET_FIELD_NUMBER: _ClassVar[int]
    campaign_id: int
    from_generation: int
    config_toml: str
    set: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, campaign_id: _Optional[int] = ..., from_generation: _Optional[int] = ..., config_toml: _Optional[str] = ..., set: _Optional[_Iterable[str]] = ...) -> None: ...
