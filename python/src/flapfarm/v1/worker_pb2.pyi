from flapfarm.v1 import wing_pb2 as _wing_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class JobKey(_message.Message):
    __slots__ = ("campaign_id", "generation", "index")
    CAMPAIGN_ID_FIELD_NUMBER: _ClassVar[int]
    GENERATION_FIELD_NUMBER: _ClassVar[int]
    INDEX_FIELD_NUMBER: _ClassVar[int]
    campaign_id: int
    generation: int
    index: int
    def __init__(self, campaign_id: _Optional[int] = ..., generation: _Optional[int] = ..., index: _Optional[int] = ...) -> None: ...

class RegisterRequest(_message.Message):
    __slots__ = ("protocol_version", "sim_version", "capacity", "hostname", "name", "problems")
    PROTOCOL_VERSION_FIELD_NUMBER: _ClassVar[int]
    SIM_VERSION_FIELD_NUMBER: _ClassVar[int]
    CAPACITY_FIELD_NUMBER: _ClassVar[int]
    HOSTNAME_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    PROBLEMS_FIELD_NUMBER: _ClassVar[int]
    protocol_version: int
    sim_version: str
    capacity: int
    hostname: str
    name: str
    problems: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, protocol_version: _Optional[int] = ..., sim_version: _Optional[str] = ..., capacity: _Optional[int] = ..., hostname: _Optional[str] = ..., name: _Optional[str] = ..., problems: _Optional[_Iterable[str]] = ...) -> None: ...

class RegisterResponse(_message.Message):
    __slots__ = ("worker_id", "heartbeat_interval_ms", "lease_timeout_ms")
    WORKER_ID_FIELD_NUMBER: _ClassVar[int]
    HEARTBEAT_INTERVAL_MS_FIELD_NUMBER: _ClassVar[int]
    LEASE_TIMEOUT_MS_FIELD_NUMBER: _ClassVar[int]
    worker_id: int
    heartbeat_interval_ms: int
    lease_timeout_ms: int
    def __init__(self, worker_id: _Optional[int] = ..., heartbeat_interval_ms: _Optional[int] = ..., lease_timeout_ms: _Optional[int] = ...) -> None: ...

class LeaseRequest(_message.Message):
    __slots__ = ("worker_id", "max_jobs", "wait_ms")
    WORKER_ID_FIELD_NUMBER: _ClassVar[int]
    MAX_JOBS_FIELD_NUMBER: _ClassVar[int]
    WAIT_MS_FIELD_NUMBER: _ClassVar[int]
    worker_id: int
    max_jobs: int
    wait_ms: int
    def __init__(self, worker_id: _Optional[int] = ..., max_jobs: _Optional[int] = ..., wait_ms: _Optional[int] = ...) -> None: ...

class SimSettings(_message.Message):
    __slots__ = ("engine", "options_json")
    ENGINE_FIELD_NUMBER: _ClassVar[int]
    OPTIONS_JSON_FIELD_NUMBER: _ClassVar[int]
    engine: str
    options_json: str
    def __init__(self, engine: _Optional[str] = ..., options_json: _Optional[str] = ...) -> None: ...

class WingTask(_message.Message):
    __slots__ = ("wing", "settings")
    WING_FIELD_NUMBER: _ClassVar[int]
    SETTINGS_FIELD_NUMBER: _ClassVar[int]
    wing: _wing_pb2.Wing
    settings: SimSettings
    def __init__(self, wing: _Optional[_Union[_wing_pb2.Wing, _Mapping]] = ..., settings: _Optional[_Union[SimSettings, _Mapping]] = ...) -> None: ...

class TestProblemTask(_message.Message):
    __slots__ = ("problem", "x", "panic_below_x0")
    PROBLEM_FIELD_NUMBER: _ClassVar[int]
    X_FIELD_NUMBER: _ClassVar[int]
    PANIC_BELOW_X0_FIELD_NUMBER: _ClassVar[int]
    problem: str
    x: _containers.RepeatedScalarFieldContainer[float]
    panic_below_x0: float
    def __init__(self, problem: _Optional[str] = ..., x: _Optional[_Iterable[float]] = ..., panic_below_x0: _Optional[float] = ...) -> None: ...

class ExternalTask(_message.Message):
    __slots__ = ("problem", "x")
    PROBLEM_FIELD_NUMBER: _ClassVar[int]
    X_FIELD_NUMBER: _ClassVar[int]
    problem: str
    x: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, problem: _Optional[str] = ..., x: _Optional[_Iterable[float]] = ...) -> None: ...

class Job(_message.Message):
    __slots__ = ("key", "attempt", "sim_version", "wing", "test_problem", "external")
    KEY_FIELD_NUMBER: _ClassVar[int]
    ATTEMPT_FIELD_NUMBER: _ClassVar[int]
    SIM_VERSION_FIELD_NUMBER: _ClassVar[int]
    WING_FIELD_NUMBER: _ClassVar[int]
    TEST_PROBLEM_FIELD_NUMBER: _ClassVar[int]
    EXTERNAL_FIELD_NUMBER: _ClassVar[int]
    key: JobKey
    attempt: int
    sim_version: str
    wing: WingTask
    test_problem: TestProblemTask
    external: ExternalTask
    def __init__(self, key: _Optional[_Union[JobKey, _Mapping]] = ..., attempt: _Optional[int] = ..., sim_version: _Optional[str] = ..., wing: _Optional[_Union[WingTask, _Mapping]] = ..., test_problem: _Optional[_Union[TestProblemTask, _Mapping]] = ..., external: _Optional[_Union[ExternalTask, _Mapping]] = ...) -> None: ...

class LeaseResponse(_message.Message):
    __slots__ = ("jobs", "lease_deadline_unix_ms", "cancelled", "queue_drained")
    JOBS_FIELD_NUMBER: _ClassVar[int]
    LEASE_DEADLINE_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    CANCELLED_FIELD_NUMBER: _ClassVar[int]
    QUEUE_DRAINED_FIELD_NUMBER: _ClassVar[int]
    jobs: _containers.RepeatedCompositeFieldContainer[Job]
    lease_deadline_unix_ms: int
    cancelled: _containers.RepeatedCompositeFieldContainer[JobKey]
    queue_drained: bool
    def __init__(self, jobs: _Optional[_Iterable[_Union[Job, _Mapping]]] = ..., lease_deadline_unix_ms: _Optional[int] = ..., cancelled: _Optional[_Iterable[_Union[JobKey, _Mapping]]] = ..., queue_drained: _Optional[bool] = ...) -> None: ...

class WingOutcome(_message.Message):
    __slots__ = ("mean_lift_n", "lift_cycle_sd_n", "mean_power_w", "peak_torque_nm", "peak_twist_rad", "cycle_lift_n", "diagnostics_json")
    MEAN_LIFT_N_FIELD_NUMBER: _ClassVar[int]
    LIFT_CYCLE_SD_N_FIELD_NUMBER: _ClassVar[int]
    MEAN_POWER_W_FIELD_NUMBER: _ClassVar[int]
    PEAK_TORQUE_NM_FIELD_NUMBER: _ClassVar[int]
    PEAK_TWIST_RAD_FIELD_NUMBER: _ClassVar[int]
    CYCLE_LIFT_N_FIELD_NUMBER: _ClassVar[int]
    DIAGNOSTICS_JSON_FIELD_NUMBER: _ClassVar[int]
    mean_lift_n: float
    lift_cycle_sd_n: float
    mean_power_w: float
    peak_torque_nm: float
    peak_twist_rad: float
    cycle_lift_n: _containers.RepeatedScalarFieldContainer[float]
    diagnostics_json: str
    def __init__(self, mean_lift_n: _Optional[float] = ..., lift_cycle_sd_n: _Optional[float] = ..., mean_power_w: _Optional[float] = ..., peak_torque_nm: _Optional[float] = ..., peak_twist_rad: _Optional[float] = ..., cycle_lift_n: _Optional[_Iterable[float]] = ..., diagnostics_json: _Optional[str] = ...) -> None: ...

class JobResult(_message.Message):
    __slots__ = ("key", "attempt", "wall_time_ms", "objectives", "wing", "failure")
    KEY_FIELD_NUMBER: _ClassVar[int]
    ATTEMPT_FIELD_NUMBER: _ClassVar[int]
    WALL_TIME_MS_FIELD_NUMBER: _ClassVar[int]
    OBJECTIVES_FIELD_NUMBER: _ClassVar[int]
    WING_FIELD_NUMBER: _ClassVar[int]
    FAILURE_FIELD_NUMBER: _ClassVar[int]
    key: JobKey
    attempt: int
    wall_time_ms: float
    objectives: Objectives
    wing: WingOutcome
    failure: str
    def __init__(self, key: _Optional[_Union[JobKey, _Mapping]] = ..., attempt: _Optional[int] = ..., wall_time_ms: _Optional[float] = ..., objectives: _Optional[_Union[Objectives, _Mapping]] = ..., wing: _Optional[_Union[WingOutcome, _Mapping]] = ..., failure: _Optional[str] = ...) -> None: ...

class Objectives(_message.Message):
    __slots__ = ("values",)
    VALUES_FIELD_NUMBER: _ClassVar[int]
    values: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, values: _Optional[_Iterable[float]] = ...) -> None: ...

class ReportRequest(_message.Message):
    __slots__ = ("worker_id", "results")
    WORKER_ID_FIELD_NUMBER: _ClassVar[int]
    RESULTS_FIELD_NUMBER: _ClassVar[int]
    worker_id: int
    results: _containers.RepeatedCompositeFieldContainer[JobResult]
    def __init__(self, worker_id: _Optional[int] = ..., results: _Optional[_Iterable[_Union[JobResult, _Mapping]]] = ...) -> None: ...

class ReportResponse(_message.Message):
    __slots__ = ("accepted", "duplicates", "rejected", "cancelled")
    ACCEPTED_FIELD_NUMBER: _ClassVar[int]
    DUPLICATES_FIELD_NUMBER: _ClassVar[int]
    REJECTED_FIELD_NUMBER: _ClassVar[int]
    CANCELLED_FIELD_NUMBER: _ClassVar[int]
    accepted: int
    duplicates: int
    rejected: _containers.RepeatedScalarFieldContainer[str]
    cancelled: _containers.RepeatedCompositeFieldContainer[JobKey]
    def __init__(self, accepted: _Optional[int] = ..., duplicates: _Optional[int] = ..., rejected: _Optional[_Iterable[str]] = ..., cancelled: _Optional[_Iterable[_Union[JobKey, _Mapping]]] = ...) -> None: ...

class HeartbeatRequest(_message.Message):
    __slots__ = ("worker_id",)
    WORKER_ID_FIELD_NUMBER: _ClassVar[int]
    worker_id: int
    def __init__(self, worker_id: _Optional[int] = ...) -> None: ...

class HeartbeatResponse(_message.Message):
    __slots__ = ("drain",)
    DRAIN_FIELD_NUMBER: _ClassVar[int]
    drain: bool
    def __init__(self, drain: _Optional[bool] = ...) -> None: ...

class DrainRequest(_message.Message):
    __slots__ = ("worker_id",)
    WORKER_ID_FIELD_NUMBER: _ClassVar[int]
    worker_id: int
    def __init__(self, worker_id: _Optional[int] = ...) -> None: ...

class DrainResponse(_message.Message):
    __slots__ = ("returned_leases",)
    RETURNED_LEASES_FIELD_NUMBER: _ClassVar[int]
    returned_leases: int
    def __init__(self, returned_leases: _Optional[int] = ...) -> None: ...

class WorkerMessage(_message.Message):
    __slots__ = ("open", "credit", "results", "heartbeat", "drain")
    OPEN_FIELD_NUMBER: _ClassVar[int]
    CREDIT_FIELD_NUMBER: _ClassVar[int]
    RESULTS_FIELD_NUMBER: _ClassVar[int]
    HEARTBEAT_FIELD_NUMBER: _ClassVar[int]
    DRAIN_FIELD_NUMBER: _ClassVar[int]
    open: WorkOpen
    credit: int
    results: ResultBatch
    heartbeat: bool
    drain: bool
    def __init__(self, open: _Optional[_Union[WorkOpen, _Mapping]] = ..., credit: _Optional[int] = ..., results: _Optional[_Union[ResultBatch, _Mapping]] = ..., heartbeat: _Optional[bool] = ..., drain: _Optional[bool] = ...) -> None: ...

class WorkOpen(_message.Message):
    __slots__ = ("worker_id", "credit", "held")
    WORKER_ID_FIELD_NUMBER: _ClassVar[int]
    CREDIT_FIELD_NUMBER: _ClassVar[int]
    HELD_FIELD_NUMBER: _ClassVar[int]
    worker_id: int
    credit: int
    held: _containers.RepeatedCompositeFieldContainer[JobKey]
    def __init__(self, worker_id: _Optional[int] = ..., credit: _Optional[int] = ..., held: _Optional[_Iterable[_Union[JobKey, _Mapping]]] = ...) -> None: ...

class ResultBatch(_message.Message):
    __slots__ = ("seq", "results")
    SEQ_FIELD_NUMBER: _ClassVar[int]
    RESULTS_FIELD_NUMBER: _ClassVar[int]
    seq: int
    results: _containers.RepeatedCompositeFieldContainer[JobResult]
    def __init__(self, seq: _Optional[int] = ..., results: _Optional[_Iterable[_Union[JobResult, _Mapping]]] = ...) -> None: ...

class CoordinatorMessage(_message.Message):
    __slots__ = ("jobs", "ack", "cancelled", "queue_drained", "drain_requested", "drained")
    JOBS_FIELD_NUMBER: _ClassVar[int]
    ACK_FIELD_NUMBER: _ClassVar[int]
    CANCELLED_FIELD_NUMBER: _ClassVar[int]
    QUEUE_DRAINED_FIELD_NUMBER: _ClassVar[int]
    DRAIN_REQUESTED_FIELD_NUMBER: _ClassVar[int]
    DRAINED_FIELD_NUMBER: _ClassVar[int]
    jobs: JobBatch
    ack: ResultAck
    cancelled: CancelledJobs
    queue_drained: bool
    drain_requested: bool
    drained: DrainResponse
    def __init__(self, jobs: _Optional[_Union[JobBatch, _Mapping]] = ..., ack: _Optional[_Union[ResultAck, _Mapping]] = ..., cancelled: _Optional[_Union[CancelledJobs, _Mapping]] = ..., queue_drained: _Optional[bool] = ..., drain_requested: _Optional[bool] = ..., drained: _Optional[_Union[DrainResponse, _Mapping]] = ...) -> None: ...

class JobBatch(_message.Message):
    __slots__ = ("jobs", "lease_deadline_unix_ms")
    JOBS_FIELD_NUMBER: _ClassVar[int]
    LEASE_DEADLINE_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    jobs: _containers.RepeatedCompositeFieldContainer[Job]
    lease_deadline_unix_ms: int
    def __init__(self, jobs: _Optional[_Iterable[_Union[Job, _Mapping]]] = ..., lease_deadline_unix_ms: _Optional[int] = ...) -> None: ...

class ResultAck(_message.Message):
    __slots__ = ("seq", "accepted", "duplicates", "rejected")
    SEQ_FIELD_NUMBER: _ClassVar[int]
    ACCEPTED_FIELD_NUMBER: _ClassVar[int]
    DUPLICATES_FIELD_NUMBER: _ClassVar[int]
    REJECTED_FIELD_NUMBER: _ClassVar[int]
    seq: int
    accepted: int
    duplicates: int
    rejected: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, seq: _Optional[int] = ..., accepted: _Optional[int] = ..., duplicates: _Optional[int] = ..., rejected: _Optional[_Iterable[str]] = ...) -> None: ...

class CancelledJobs(_message.Message):
    __slots__ = ("keys",)
    KEYS_FIELD_NUMBER: _ClassVar[int]
    keys: _containers.RepeatedCompositeFieldContainer[JobKey]
    def __init__(self, keys: _Optional[_Iterable[_Union[JobKey, _Mapping]]] = ...) -> None: ...
