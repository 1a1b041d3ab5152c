from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class Spring(_message.Message):
    __slots__ = ("stiffness_nm_per_rad", "damping_nms_per_rad")
    STIFFNESS_NM_PER_RAD_FIELD_NUMBER: _ClassVar[int]
    DAMPING_NMS_PER_RAD_FIELD_NUMBER: _ClassVar[int]
    stiffness_nm_per_rad: float
    damping_nms_per_rad: float
    def __init__(self, stiffness_nm_per_rad: _Optional[float] = ..., damping_nms_per_rad: _Optional[float] = ...) -> None: ...

class JointDof(_message.Message):
    __slots__ = ("spring",)
    SPRING_FIELD_NUMBER: _ClassVar[int]
    spring: Spring
    def __init__(self, spring: _Optional[_Union[Spring, _Mapping]] = ...) -> None: ...

class Blade(_message.Message):
    __slots__ = ("span_m", "chord_m", "mass_kg", "pitch_axis_chords", "twist", "bend")
    SPAN_M_FIELD_NUMBER: _ClassVar[int]
    CHORD_M_FIELD_NUMBER: _ClassVar[int]
    MASS_KG_FIELD_NUMBER: _ClassVar[int]
    PITCH_AXIS_CHORDS_FIELD_NUMBER: _ClassVar[int]
    TWIST_FIELD_NUMBER: _ClassVar[int]
    BEND_FIELD_NUMBER: _ClassVar[int]
    span_m: float
    chord_m: float
    mass_kg: float
    pitch_axis_chords: float
    twist: JointDof
    bend: JointDof
    def __init__(self, span_m: _Optional[float] = ..., chord_m: _Optional[float] = ..., mass_kg: _Optional[float] = ..., pitch_axis_chords: _Optional[float] = ..., twist: _Optional[_Union[JointDof, _Mapping]] = ..., bend: _Optional[_Union[JointDof, _Mapping]] = ...) -> None: ...

class Wing(_message.Message):
    __slots__ = ("label", "root_offset_m", "blades")
    LABEL_FIELD_NUMBER: _ClassVar[int]
    ROOT_OFFSET_M_FIELD_NUMBER: _ClassVar[int]
    BLADES_FIELD_NUMBER: _ClassVar[int]
    label: str
    root_offset_m: float
    blades: _containers.RepeatedCompositeFieldContainer[Blade]
    def __init__(self, label: _Optional[str] = ..., root_offset_m: _Optional[float] = ..., blades: _Optional[_Iterable[_Union[Blade, _Mapping]]] = ...) -> None: ...
