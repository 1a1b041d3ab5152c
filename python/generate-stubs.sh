#!/usr/bin/env bash
# Regenerates the gRPC stubs in python/src/flapfarm/v1 from proto/ (needs grpcio-tools:
# `pip install grpcio-tools`). tests/test_stubs.py checks they match proto/.
set -euo pipefail
cd "$(dirname "$0")/.."
python=${PYTHON:-python3}
rm -f python/src/flapfarm/v1/*_pb2*.py python/src/flapfarm/v1/*_pb2*.pyi
"$python" -m grpc_tools.protoc -I proto/proto \
    --python_out=python/src --pyi_out=python/src --grpc_python_out=python/src \
    proto/proto/flapfarm/v1/*.proto
