"""The committed gRPC stubs in ``flapfarm/v1`` describe exactly the ``.proto`` files in
the repository's ``proto/``: each stub's embedded file descriptor equals the one protoc
compiles from the ``.proto`` now. Regenerate with ``python/generate-stubs.sh``."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest
from google.protobuf import descriptor_pb2

from farm import REPO

PROTO_ROOT = REPO / "proto" / "proto"


def _compiled(tmp_path: Path) -> descriptor_pb2.FileDescriptorSet:
    pytest.importorskip("grpc_tools", reason="grpcio-tools compiles the .proto files")
    files = sorted(str(p.relative_to(PROTO_ROOT)) for p in (PROTO_ROOT / "flapfarm" / "v1").glob("*.proto"))
    out = tmp_path / "set.pb"
    subprocess.run(
        [sys.executable, "-m", "grpc_tools.protoc", f"-I{PROTO_ROOT}", f"--descriptor_set_out={out}", *files],
        check=True,
    )
    compiled = descriptor_pb2.FileDescriptorSet.FromString(out.read_bytes())
    for f in compiled.file:
        _drop_json_names(f.message_type)
    return compiled


def _drop_json_names(messages) -> None:  # noqa: ANN001 (repeated DescriptorProto)
    """protoc fills ``json_name`` in a descriptor set but not in the stubs it writes."""
    for m in messages:
        for field in m.field:
            field.ClearField("json_name")
        _drop_json_names(m.nested_type)


def test_every_proto_has_a_stub_equal_to_it(tmp_path: Path) -> None:
    compiled = _compiled(tmp_path)
    assert len(compiled.file) >= 6, "the protocol has at least six files"
    for fresh in compiled.file:
        module = importlib.import_module(fresh.name.replace("/", ".").removesuffix(".proto") + "_pb2")
        committed = descriptor_pb2.FileDescriptorProto.FromString(module.DESCRIPTOR.serialized_pb)
        assert committed == fresh, (
            f"flapfarm/{fresh.name} changed since its stub was generated: run python/generate-stubs.sh"
        )


def test_a_changed_proto_is_noticed(tmp_path: Path) -> None:
    """The check above can fail: a stub compared with a descriptor one field off differs."""
    fresh = next(f for f in _compiled(tmp_path).file if f.name.endswith("campaign.proto"))
    fresh.message_type[0].field.add(name="added_later", number=99, type=9, label=1)
    module = importlib.import_module("flapfarm.v1.campaign_pb2")
    committed = descriptor_pb2.FileDescriptorProto.FromString(module.DESCRIPTOR.serialized_pb)
    assert committed != fresh
