from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class StrokeKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    STROKE_KIND_UNSPECIFIED: _ClassVar[StrokeKind]
    STROKE_KIND_SINUSOID: _ClassVar[StrokeKind]
    STROKE_KIND_TRIANGLE: _ClassVar[StrokeKind]

class JobState(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    JOB_STATE_UNSPECIFIED: _ClassVar[JobState]
    JOB_STATE_QUEUED: _ClassVar[JobState]
    JOB_STATE_AWAITING_BUILD: _ClassVar[JobState]
    JOB_STATE_AWAITING_MOUNT: _ClassVar[JobState]
    JOB_STATE_RUNNING: _ClassVar[JobState]
    JOB_STATE_MEASURED: _ClassVar[JobState]
    JOB_STATE_REPORTED: _ClassVar[JobState]
    JOB_STATE_FAILED: _ClassVar[JobState]
    JOB_STATE_CANCELLED: _ClassVar[JobState]
    JOB_STATE_INTERRUPTED: _ClassVar[JobState]

class OperatorAction(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    OPERATOR_ACTION_UNSPECIFIED: _ClassVar[OperatorAction]
    OPERATOR_ACTION_BUILT: _ClassVar[OperatorAction]
    OPERATOR_ACTION_MOUNTED: _ClassVar[OperatorAction]
    OPERATOR_ACTION_START: _ClassVar[OperatorAction]
    OPERATOR_ACTION_ABORT: _ClassVar[OperatorAction]
    OPERATOR_ACTION_REMEASURE: _ClassVar[OperatorAction]
STROKE_KIND_UNSPECIFIED: StrokeKind
STROKE_KIND_SINUSOID: StrokeKind
STROKE_KIND_TRIANGLE: StrokeKind
JOB_STATE_UNSPECIFIED: JobState
JOB_STATE_QUEUED: JobState
JOB_STATE_AWAITING_BUILD: JobState
JOB_STATE_AWAITING_MOUNT: JobState
JOB_STATE_RUNNING: JobState
JOB_STATE_MEASURED: JobState
JOB_STATE_REPORTED: JobState
JOB_STATE_FAILED: JobState
JOB_STATE_CANCELLED: JobState
JOB_STATE_INTERRUPTED: JobState
OPERATOR_ACTION_UNSPECIFIED: OperatorAction
OPERATOR_ACTION_BUILT: OperatorAction
OPERATOR_ACTION_MOUNTED: OperatorAction
OPERATOR_ACTION_START: OperatorAction
OPERATOR_ACTION_ABORT: OperatorAction
OPERATOR_ACTION_REMEASURE: OperatorAction

class CampaignDesign(_message.Message):
    __slots__ = ("campaign_id", "generation", "index")
    CAMPAIGN_ID_FIELD_NUMBER: _ClassVar[int]
    GENERATION_FIELD_NUMBER: _ClassVar[int]
    INDEX_FIELD_NUMBER: _ClassVar[int]
    campaign_id: int
    generation: int
    index: int
    def __init__(self, campaign_id: _Optional[int] = ..., generation: _Optional[int] = ..., index: _Optional[int] = ...) -> None: ...

class StrokeSpec(_message.Message):
    __slots__ = ("kind", "frequency_hz", "amplitude_deg")
    KIND_FIELD_NUMBER: _ClassVar[int]
    FREQUENCY_HZ_FIELD_NUMBER: _ClassVar[int]
    AMPLITUDE_DEG_FIELD_NUMBER: _ClassVar[int]
    kind: StrokeKind
    frequency_hz: float
    amplitude_deg: float
    def __init__(self, kind: _Optional[_Union[StrokeKind, str]] = ..., frequency_hz: _Optional[float] = ..., amplitude_deg: _Optional[float] = ...) -> None: ...

class SubmitJobRequest(_message.Message):
    __slots__ = ("campaign", "wing_json", "sim_lift_n", "label", "stroke", "cycles", "client_key")
    CAMPAIGN_FIELD_NUMBER: _ClassVar[int]
    WING_JSON_FIELD_NUMBER: _ClassVar[int]
    SIM_LIFT_N_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    STROKE_FIELD_NUMBER: _ClassVar[int]
    CYCLES_FIELD_NUMBER: _ClassVar[int]
    CLIENT_KEY_FIELD_NUMBER: _ClassVar[int]
    campaign: CampaignDesign
    wing_json: str
    sim_lift_n: float
    label: str
    stroke: StrokeSpec
    cycles: int
    client_key: str
    def __init__(self, campaign: _Optional[_Union[CampaignDesign, _Mapping]] = ..., wing_json: _Optional[str] = ..., sim_lift_n: _Optional[float] = ..., label: _Optional[str] = ..., stroke: _Optional[_Union[StrokeSpec, _Mapping]] = ..., cycles: _Optional[int] = ..., client_key: _Optional[str] = ...) -> None: ...

class RunProgress(_message.Message):
    __slots__ = ("phase", "cycles_done", "cycles_total")
    PHASE_FIELD_NUMBER: _ClassVar[int]
    CYCLES_DONE_FIELD_NUMBER: _ClassVar[int]
    CYCLES_TOTAL_FIELD_NUMBER: _ClassVar[int]
    phase: str
    cycles_done: int
    cycles_total: int
    def __init__(self, phase: _Optional[str] = ..., cycles_done: _Optional[int] = ..., cycles_total: _Optional[int] = ...) -> None: ...

class BenchResult(_message.Message):
    __slots__ = ("lift_mean_n", "lift_sd_n", "per_cycle_lift_n", "drive_power_mean_w", "cycles", "artefact_path", "artefact_sha256", "emulated", "rig", "measured_unix_ms", "bias_ft", "mechanisms")
    LIFT_MEAN_N_FIELD_NUMBER: _ClassVar[int]
    LIFT_SD_N_FIELD_NUMBER: _ClassVar[int]
    PER_CYCLE_LIFT_N_FIELD_NUMBER: _ClassVar[int]
    DRIVE_POWER_MEAN_W_FIELD_NUMBER: _ClassVar[int]
    CYCLES_FIELD_NUMBER: _ClassVar[int]
    ARTEFACT_PATH_FIELD_NUMBER: _ClassVar[int]
    ARTEFACT_SHA256_FIELD_NUMBER: _ClassVar[int]
    EMULATED_FIELD_NUMBER: _ClassVar[int]
    RIG_FIELD_NUMBER: _ClassVar[int]
    MEASURED_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    BIAS_FT_FIELD_NUMBER: _ClassVar[int]
    MECHANISMS_FIELD_NUMBER: _ClassVar[int]
    lift_mean_n: float
    lift_sd_n: float
    per_cycle_lift_n: _containers.RepeatedScalarFieldContainer[float]
    drive_power_mean_w: float
    cycles: int
    artefact_path: str
    artefact_sha256: str
    emulated: bool
    rig: str
    measured_unix_ms: int
    bias_ft: _containers.RepeatedScalarFieldContainer[float]
    mechanisms: EmulatedMechanisms
    def __init__(self, lift_mean_n: _Optional[float] = ..., lift_sd_n: _Optional[float] = ..., per_cycle_lift_n: _Optional[_Iterable[float]] = ..., drive_power_mean_w: _Optional[float] = ..., cycles: _Optional[int] = ..., artefact_path: _Optional[str] = ..., artefact_sha256: _Optional[str] = ..., emulated: _Optional[bool] = ..., rig: _Optional[str] = ..., measured_unix_ms: _Optional[int] = ..., bias_ft: _Optional[_Iterable[float]] = ..., mechanisms: _Optional[_Union[EmulatedMechanisms, _Mapping]] = ...) -> None: ...

class EmulatedMechanisms(_message.Message):
    __slots__ = ("all_n", "no_wake_memory_n", "no_camber_n", "no_friction_n", "no_actuator_n", "no_span_correction_n", "no_induced_inflow_n", "commanded_amplitude_rad", "achieved_amplitude_rad", "saturation_fraction")
    ALL_N_FIELD_NUMBER: _ClassVar[int]
    NO_WAKE_MEMORY_N_FIELD_NUMBER: _ClassVar[int]
    NO_CAMBER_N_FIELD_NUMBER: _ClassVar[int]
    NO_FRICTION_N_FIELD_NUMBER: _ClassVar[int]
    NO_ACTUATOR_N_FIELD_NUMBER: _ClassVar[int]
    NO_SPAN_CORRECTION_N_FIELD_NUMBER: _ClassVar[int]
    NO_INDUCED_INFLOW_N_FIELD_NUMBER: _ClassVar[int]
    COMMANDED_AMPLITUDE_RAD_FIELD_NUMBER: _ClassVar[int]
    ACHIEVED_AMPLITUDE_RAD_FIELD_NUMBER: _ClassVar[int]
    SATURATION_FRACTION_FIELD_NUMBER: _ClassVar[int]
    all_n: float
    no_wake_memory_n: float
    no_camber_n: float
    no_friction_n: float
    no_actuator_n: float
    no_span_correction_n: float
    no_induced_inflow_n: float
    commanded_amplitude_rad: float
    achieved_amplitude_rad: float
    saturation_fraction: float
    def __init__(self, all_n: _Optional[float] = ..., no_wake_memory_n: _Optional[float] = ..., no_camber_n: _Optional[float] = ..., no_friction_n: _Optional[float] = ..., no_actuator_n: _Optional[float] = ..., no_span_correction_n: _Optional[float] = ..., no_induced_inflow_n: _Optional[float] = ..., commanded_amplitude_rad: _Optional[float] = ..., achieved_amplitude_rad: _Optional[float] = ..., saturation_fraction: _Optional[float] = ...) -> None: ...

class JobEvent(_message.Message):
    __slots__ = ("at_unix_ms", "state", "kind", "actor", "detail")
    AT_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    ACTOR_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    at_unix_ms: int
    state: JobState
    kind: str
    actor: str
    detail: str
    def __init__(self, at_unix_ms: _Optional[int] = ..., state: _Optional[_Union[JobState, str]] = ..., kind: _Optional[str] = ..., actor: _Optional[str] = ..., detail: _Optional[str] = ...) -> None: ...

class BenchJob(_message.Message):
    __slots__ = ("job_id", "agent_id", "state", "reason", "campaign", "wing_json", "label", "stroke", "cycles", "sim_lift_n", "sim_lift_source", "c_ms", "client_key", "mounted", "progress", "result", "transfer_id", "delivery_attempts", "last_delivery_error", "created_unix_ms", "updated_unix_ms", "events")
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    AGENT_ID_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    CAMPAIGN_FIELD_NUMBER: _ClassVar[int]
    WING_JSON_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    STROKE_FIELD_NUMBER: _ClassVar[int]
    CYCLES_FIELD_NUMBER: _ClassVar[int]
    SIM_LIFT_N_FIELD_NUMBER: _ClassVar[int]
    SIM_LIFT_SOURCE_FIELD_NUMBER: _ClassVar[int]
    C_MS_FIELD_NUMBER: _ClassVar[int]
    CLIENT_KEY_FIELD_NUMBER: _ClassVar[int]
    MOUNTED_FIELD_NUMBER: _ClassVar[int]
    PROGRESS_FIELD_NUMBER: _ClassVar[int]
    RESULT_FIELD_NUMBER: _ClassVar[int]
    TRANSFER_ID_FIELD_NUMBER: _ClassVar[int]
    DELIVERY_ATTEMPTS_FIELD_NUMBER: _ClassVar[int]
    LAST_DELIVERY_ERROR_FIELD_NUMBER: _ClassVar[int]
    CREATED_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    UPDATED_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    EVENTS_FIELD_NUMBER: _ClassVar[int]
    job_id: int
    agent_id: str
    state: JobState
    reason: str
    campaign: CampaignDesign
    wing_json: str
    label: str
    stroke: StrokeSpec
    cycles: int
    sim_lift_n: float
    sim_lift_source: str
    c_ms: float
    client_key: str
    mounted: bool
    progress: RunProgress
    result: BenchResult
    transfer_id: int
    delivery_attempts: int
    last_delivery_error: str
    created_unix_ms: int
    updated_unix_ms: int
    events: _containers.RepeatedCompositeFieldContainer[JobEvent]
    def __init__(self, job_id: _Optional[int] = ..., agent_id: _Optional[str] = ..., state: _Optional[_Union[JobState, str]] = ..., reason: _Optional[str] = ..., campaign: _Optional[_Union[CampaignDesign, _Mapping]] = ..., wing_json: _Optional[str] = ..., label: _Optional[str] = ..., stroke: _Optional[_Union[StrokeSpec, _Mapping]] = ..., cycles: _Optional[int] = ..., sim_lift_n: _Optional[float] = ..., sim_lift_source: _Optional[str] = ..., c_ms: _Optional[float] = ..., client_key: _Optional[str] = ..., mounted: _Optional[bool] = ..., progress: _Optional[_Union[RunProgress, _Mapping]] = ..., result: _Optional[_Union[BenchResult, _Mapping]] = ..., transfer_id: _Optional[int] = ..., delivery_attempts: _Optional[int] = ..., last_delivery_error: _Optional[str] = ..., created_unix_ms: _Optional[int] = ..., updated_unix_ms: _Optional[int] = ..., events: _Optional[_Iterable[_Union[JobEvent, _Mapping]]] = ...) -> None: ...

class GetJobRequest(_message.Message):
    __slots__ = ("job_id",)
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    job_id: int
    def __init__(self, job_id: _Optional[int] = ...) -> None: ...

class ListJobsRequest(_message.Message):
    __slots__ = ("states", "limit")
    STATES_FIELD_NUMBER: _ClassVar[int]
    LIMIT_FIELD_NUMBER: _ClassVar[int]
    states: _containers.RepeatedScalarFieldContainer[JobState]
    limit: int
    def __init__(self, states: _Optional[_Iterable[_Union[JobState, str]]] = ..., limit: _Optional[int] = ...) -> None: ...

class ListJobsResponse(_message.Message):
    __slots__ = ("jobs",)
    JOBS_FIELD_NUMBER: _ClassVar[int]
    jobs: _containers.RepeatedCompositeFieldContainer[BenchJob]
    def __init__(self, jobs: _Optional[_Iterable[_Union[BenchJob, _Mapping]]] = ...) -> None: ...

class WatchJobRequest(_message.Message):
    __slots__ = ("job_id",)
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    job_id: int
    def __init__(self, job_id: _Optional[int] = ...) -> None: ...

class CancelJobRequest(_message.Message):
    __slots__ = ("job_id", "reason")
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    job_id: int
    reason: str
    def __init__(self, job_id: _Optional[int] = ..., reason: _Optional[str] = ...) -> None: ...

class OperatorStepRequest(_message.Message):
    __slots__ = ("job_id", "action", "note")
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    ACTION_FIELD_NUMBER: _ClassVar[int]
    NOTE_FIELD_NUMBER: _ClassVar[int]
    job_id: int
    action: OperatorAction
    note: str
    def __init__(self, job_id: _Optional[int] = ..., action: _Optional[_Union[OperatorAction, str]] = ..., note: _Optional[str] = ...) -> None: ...

class GetBuildSheetRequest(_message.Message):
    __slots__ = ("job_id",)
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    job_id: int
    def __init__(self, job_id: _Optional[int] = ...) -> None: ...

class RibWire(_message.Message):
    __slots__ = ("diameter_m", "spring_length_m", "stiffness_nm_per_rad", "design_stiffness_nm_per_rad")
    DIAMETER_M_FIELD_NUMBER: _ClassVar[int]
    SPRING_LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    STIFFNESS_NM_PER_RAD_FIELD_NUMBER: _ClassVar[int]
    DESIGN_STIFFNESS_NM_PER_RAD_FIELD_NUMBER: _ClassVar[int]
    diameter_m: float
    spring_length_m: float
    stiffness_nm_per_rad: float
    design_stiffness_nm_per_rad: float
    def __init__(self, diameter_m: _Optional[float] = ..., spring_length_m: _Optional[float] = ..., stiffness_nm_per_rad: _Optional[float] = ..., design_stiffness_nm_per_rad: _Optional[float] = ...) -> None: ...

class Rib(_message.Message):
    __slots__ = ("blade", "position_m", "length_m", "wire", "stiffener_length_m", "ballast_kg", "blade_start_m", "blade_end_m")
    BLADE_FIELD_NUMBER: _ClassVar[int]
    POSITION_M_FIELD_NUMBER: _ClassVar[int]
    LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    WIRE_FIELD_NUMBER: _ClassVar[int]
    STIFFENER_LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    BALLAST_KG_FIELD_NUMBER: _ClassVar[int]
    BLADE_START_M_FIELD_NUMBER: _ClassVar[int]
    BLADE_END_M_FIELD_NUMBER: _ClassVar[int]
    blade: int
    position_m: float
    length_m: float
    wire: RibWire
    stiffener_length_m: float
    ballast_kg: float
    blade_start_m: float
    blade_end_m: float
    def __init__(self, blade: _Optional[int] = ..., position_m: _Optional[float] = ..., length_m: _Optional[float] = ..., wire: _Optional[_Union[RibWire, _Mapping]] = ..., stiffener_length_m: _Optional[float] = ..., ballast_kg: _Optional[float] = ..., blade_start_m: _Optional[float] = ..., blade_end_m: _Optional[float] = ...) -> None: ...

class BuildSheet(_message.Message):
    __slots__ = ("job_id", "label", "spar_length_m", "spar_diameter_m", "ribs", "estimated_mass_kg", "design_mass_kg", "notes", "markdown", "svg", "root_offset_m")
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    SPAR_LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    SPAR_DIAMETER_M_FIELD_NUMBER: _ClassVar[int]
    RIBS_FIELD_NUMBER: _ClassVar[int]
    ESTIMATED_MASS_KG_FIELD_NUMBER: _ClassVar[int]
    DESIGN_MASS_KG_FIELD_NUMBER: _ClassVar[int]
    NOTES_FIELD_NUMBER: _ClassVar[int]
    MARKDOWN_FIELD_NUMBER: _ClassVar[int]
    SVG_FIELD_NUMBER: _ClassVar[int]
    ROOT_OFFSET_M_FIELD_NUMBER: _ClassVar[int]
    job_id: int
    label: str
    spar_length_m: float
    spar_diameter_m: float
    ribs: _containers.RepeatedCompositeFieldContainer[Rib]
    estimated_mass_kg: float
    design_mass_kg: float
    notes: _containers.RepeatedScalarFieldContainer[str]
    markdown: str
    svg: str
    root_offset_m: float
    def __init__(self, job_id: _Optional[int] = ..., label: _Optional[str] = ..., spar_length_m: _Optional[float] = ..., spar_diameter_m: _Optional[float] = ..., ribs: _Optional[_Iterable[_Union[Rib, _Mapping]]] = ..., estimated_mass_kg: _Optional[float] = ..., design_mass_kg: _Optional[float] = ..., notes: _Optional[_Iterable[str]] = ..., markdown: _Optional[str] = ..., svg: _Optional[str] = ..., root_offset_m: _Optional[float] = ...) -> None: ...

class GetRigStatusRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class RigLimitsInfo(_message.Message):
    __slots__ = ("max_amplitude_deg", "max_frequency_hz", "max_span_m", "max_force_n", "max_cycles")
    MAX_AMPLITUDE_DEG_FIELD_NUMBER: _ClassVar[int]
    MAX_FREQUENCY_HZ_FIELD_NUMBER: _ClassVar[int]
    MAX_SPAN_M_FIELD_NUMBER: _ClassVar[int]
    MAX_FORCE_N_FIELD_NUMBER: _ClassVar[int]
    MAX_CYCLES_FIELD_NUMBER: _ClassVar[int]
    max_amplitude_deg: float
    max_frequency_hz: float
    max_span_m: float
    max_force_n: float
    max_cycles: int
    def __init__(self, max_amplitude_deg: _Optional[float] = ..., max_frequency_hz: _Optional[float] = ..., max_span_m: _Optional[float] = ..., max_force_n: _Optional[float] = ..., max_cycles: _Optional[int] = ...) -> None: ...

class RigStatus(_message.Message):
    __slots__ = ("agent_id", "rig", "emulated", "sample_rate_hz", "limits", "active_job_id", "running", "progress", "auto_operator", "queued_jobs", "outbox_pending", "last_delivery_error", "coordinator")
    AGENT_ID_FIELD_NUMBER: _ClassVar[int]
    RIG_FIELD_NUMBER: _ClassVar[int]
    EMULATED_FIELD_NUMBER: _ClassVar[int]
    SAMPLE_RATE_HZ_FIELD_NUMBER: _ClassVar[int]
    LIMITS_FIELD_NUMBER: _ClassVar[int]
    ACTIVE_JOB_ID_FIELD_NUMBER: _ClassVar[int]
    RUNNING_FIELD_NUMBER: _ClassVar[int]
    PROGRESS_FIELD_NUMBER: _ClassVar[int]
    AUTO_OPERATOR_FIELD_NUMBER: _ClassVar[int]
    QUEUED_JOBS_FIELD_NUMBER: _ClassVar[int]
    OUTBOX_PENDING_FIELD_NUMBER: _ClassVar[int]
    LAST_DELIVERY_ERROR_FIELD_NUMBER: _ClassVar[int]
    COORDINATOR_FIELD_NUMBER: _ClassVar[int]
    agent_id: str
    rig: str
    emulated: bool
    sample_rate_hz: float
    limits: RigLimitsInfo
    active_job_id: int
    running: bool
    progress: RunProgress
    auto_operator: bool
    queued_jobs: int
    outbox_pending: int
    last_delivery_error: str
    coordinator: str
    def __init__(self, agent_id: _Optional[str] = ..., rig: _Optional[str] = ..., emulated: _Optional[bool] = ..., sample_rate_hz: _Optional[float] = ..., limits: _Optional[_Union[RigLimitsInfo, _Mapping]] = ..., active_job_id: _Optional[int] = ..., running: _Optional[bool] = ..., progress: _Optional[_Union[RunProgress, _Mapping]] = ..., auto_operator: _Optional[bool] = ..., queued_jobs: _Optional[int] = ..., outbox_pending: _Optional[int] = ..., last_delivery_error: _Optional[str] = ..., coordinator: _Optional[str] = ...) -> None: ...
