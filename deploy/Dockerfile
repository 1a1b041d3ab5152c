# flapfarm container image: the three binaries (flapfarm, flapfarm-worker,
# flapfarm-bench-agent) on a slim Debian, run as an unprivileged user.
#
#   docker build -f deploy/Dockerfile -t flapfarm:latest .      # from the repository root
#
# Stage 1 builds with the workspace's pinned toolchain level (rust-version 1.90) and the
# vendored protoc (no system protobuf needed); stage 2 holds only the binaries.

FROM rust:1.90-bookworm AS build
WORKDIR /src
COPY . .
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked \
        --bin flapfarm --bin flapfarm-worker --bin flapfarm-bench-agent \
 && mkdir -p /out \
 && cp target/release/flapfarm target/release/flapfarm-worker \
       target/release/flapfarm-bench-agent /out/

FROM debian:bookworm-slim AS runtime
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates \
 && rm -rf /var/lib/apt/lists/* \
 && groupadd --system --gid 10001 flapfarm \
 && useradd --system --uid 10001 --gid flapfarm --home-dir /var/lib/flapfarm \
        --create-home --shell /usr/sbin/nologin flapfarm
COPY --from=build /out/flapfarm /out/flapfarm-worker /out/flapfarm-bench-agent /usr/local/bin/
# Example configs (mount your own over /etc/flapfarm in production).
COPY deploy/config/ /etc/flapfarm/
COPY examples/ /usr/share/flapfarm/examples/
USER 10001:10001
WORKDIR /var/lib/flapfarm
ENV FLAPFARM_LOG_FORMAT=json RUST_LOG=info
# gRPC (coordinator), coordinator metrics, worker metrics, bench-agent gRPC.
EXPOSE 50051 9100 9101 7070
ENTRYPOINT []
CMD ["flapfarm", "--help"]
