# A whole flapfarm on one Docker host: PostgreSQL, the coordinator (TLS + role tokens),
# simulation workers (scale with --scale worker=N) and an emulated bench-agent.
#
#   deploy/gen-secrets.sh                          # CA, server cert, tokens, .env (0600)
#   sudo chown 10001:10001 deploy/secrets/{server.key,tokens.toml,worker.token,bench-agent.token}
#   docker compose -f deploy/compose.yaml up --build -d --scale worker=4
#
# Host ports are bound to 127.0.0.1 only; see deploy/README.md.
name: flapfarm

services:
  postgres:
    image: postgres:16-bookworm
    environment:
      POSTGRES_USER: flapfarm
      POSTGRES_DB: flapfarm
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?run deploy/gen-secrets.sh first}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U flapfarm -d flapfarm"]
      interval: 2s
      timeout: 5s
      retries: 30
    restart: unless-stopped

  # The least-privilege role the coordinator's Query service runs user SQL as (SELECT on
  # the documented tables and views only); the image's POSTGRES_USER is a superuser,
  # which the coordinator refuses to serve Query as. Idempotent: runs at every `up`.
  db-setup:
    image: flapfarm:latest
    command: ["flapfarm", "db", "create-reader-role", "--role", "flapfarm_reader"]
    environment:
      FLAPFARM_DB: postgres://flapfarm:${POSTGRES_PASSWORD:?run deploy/gen-secrets.sh first}@postgres:5432/flapfarm
      FLAPFARM_READER_PASSWORD: ${READER_DB_PASSWORD:?run deploy/gen-secrets.sh first}
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  coordinator:
    image: flapfarm:latest
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command: ["flapfarm", "coordinator", "--config", "/etc/flapfarm/coordinator.toml"]
    environment:
      FLAPFARM_DB: postgres://flapfarm:${POSTGRES_PASSWORD:?run deploy/gen-secrets.sh first}@postgres:5432/flapfarm
      FLAPFARM_QUERY_DB: postgres://flapfarm_reader:${READER_DB_PASSWORD:?run deploy/gen-secrets.sh first}@postgres:5432/flapfarm
      FLAPFARM_LOG_FORMAT: json
      RUST_LOG: info
    volumes:
      - ./config/coordinator.toml:/etc/flapfarm/coordinator.toml:ro
    secrets:
      - server.crt
      - server.key
      - tokens.toml
    ports:
      - "127.0.0.1:50051:50051"
      - "127.0.0.1:9100:9100"
    depends_on:
      postgres:
        condition: service_healthy
      db-setup:
        condition: service_completed_successfully
    restart: unless-stopped

  worker:
    image: flapfarm:latest
    command:
      - flapfarm-worker
      - --coordinator
      - https://coordinator:50051
      - --tls-ca
      - /run/secrets/ca.crt
      - --token-file
      - /run/secrets/worker.token
      - --metrics-listen
      - 0.0.0.0:9101
    environment:
      FLAPFARM_LOG_FORMAT: json
      RUST_LOG: info
    secrets:
      - ca.crt
      - worker.token
    depends_on:
      - coordinator
    restart: unless-stopped
    deploy:
      replicas: 2

  bench-agent:
    image: flapfarm:latest
    command: ["flapfarm-bench-agent", "serve", "--config", "/etc/flapfarm/agent.toml"]
    environment:
      FLAPFARM_LOG_FORMAT: json
      # worker + reader: it delivers results and reads campaign designs.
      FLAPFARM_TOKEN_FILE: /run/secrets/bench-agent.token
      FLAPFARM_TLS_CA: /run/secrets/ca.crt
      RUST_LOG: info
    volumes:
      - ./config/agent.toml:/etc/flapfarm/agent.toml:ro
      - agent-state:/var/lib/flapfarm
    secrets:
      - ca.crt
      - bench-agent.token
      - server.crt
      - server.key
      - tokens.toml
    ports:
      - "127.0.0.1:7070:7070"
    depends_on:
      - coordinator
    restart: unless-stopped

secrets:
  ca.crt:
    file: ./secrets/ca.crt
  server.crt:
    file: ./secrets/server.crt
  server.key:
    file: ./secrets/server.key
  tokens.toml:
    file: ./secrets/tokens.toml
  worker.token:
    file: ./secrets/worker.token
  bench-agent.token:
    file: ./secrets/bench-agent.token

volumes:
  pgdata:
  agent-state:
