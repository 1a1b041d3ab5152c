#!/usr/bin/env bash
# flapfarm on a Slurm allocation: the coordinator on the first node, one single-threaded
# worker on every allocated core (srun), and optionally one campaign run to its end.
#
#   sbatch --nodes=4 --ntasks-per-node=32 deploy/slurm/flapfarm.sbatch
#   CAMPAIGN=examples/paper-torque.toml sbatch --nodes=4 --ntasks-per-node=32 deploy/slurm/flapfarm.sbatch
#
# Needs, on a filesystem every node sees, FLAPFARM_SECRETS (default
# $HOME/.flapfarm/secrets, made by `deploy/gen-secrets.sh DIR $(hostname -s) ...` with
# the compute nodes' names): ca.crt, server.crt, server.key, tokens.toml, worker.token
# (and campaign.token to submit and follow CAMPAIGN with `flapfarm campaign`).
# The store: FLAPFARM_DB (a postgres:// URL, or a SQLite path on local disk of the
# first node). Without CAMPAIGN the farm serves until the time limit or scancel; submit
# from the login node as deploy/README.md shows. Every process stops gracefully on
# SIGTERM (Slurm sends it at the time limit with --signal, or on scancel).
#SBATCH --job-name=flapfarm
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=1
#SBATCH --time=04:00:00
#SBATCH --signal=B:TERM@120
#SBATCH --output=flapfarm-%j.out
set -euo pipefail

PORT="${FLAPFARM_PORT:-50051}"
METRICS_PORT="${FLAPFARM_METRICS_PORT:-9100}"
SECRETS="${FLAPFARM_SECRETS:-$HOME/.flapfarm/secrets}"
export FLAPFARM_DB="${FLAPFARM_DB:-$SLURM_SUBMIT_DIR/flapfarm.db}"
export FLAPFARM_LOG_FORMAT="${FLAPFARM_LOG_FORMAT:-json}"
RUN_DIR="$SLURM_SUBMIT_DIR/flapfarm-$SLURM_JOB_ID"
mkdir -p "$RUN_DIR"

HEAD="$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)"
URL="https://$HEAD:$PORT"

# The coordinator's config: TLS and tokens from the shared secrets directory.
cat > "$RUN_DIR/coordinator.toml" <<TOML
listen = "0.0.0.0:$PORT"
metrics_listen = "0.0.0.0:$METRICS_PORT"

[security]
tls_cert = "$SECRETS/server.crt"
tls_key = "$SECRETS/server.key"
tokens_file = "$SECRETS/tokens.toml"
TOML

pids=()
stop() {
  trap - TERM INT EXIT
  [ ${#pids[@]} -gt 0 ] && kill -TERM "${pids[@]}" 2>/dev/null || true
  wait || true
}
trap stop TERM INT EXIT

# 1. The coordinator, on the first node (it shares a core with a worker: it is mostly
#    idle, the workers are not).
srun --nodes=1 --ntasks=1 --nodelist="$HEAD" --overlap \
  flapfarm coordinator --config "$RUN_DIR/coordinator.toml" \
  > "$RUN_DIR/coordinator.out" 2> "$RUN_DIR/coordinator.log" &
pids+=($!)
for _ in $(seq 600); do
  grep -q "flapfarm coordinator listening on" "$RUN_DIR/coordinator.out" 2>/dev/null && break
  kill -0 "${pids[0]}" 2>/dev/null || { cat "$RUN_DIR/coordinator.log" >&2; exit 1; }
  sleep 0.1
done
grep -q "flapfarm coordinator listening on" "$RUN_DIR/coordinator.out"
echo "coordinator at $URL (metrics http://$HEAD:$METRICS_PORT/metrics)"

# 2. One worker per allocated core: $SLURM_NTASKS tasks, one CPU each.
srun --ntasks="$SLURM_NTASKS" --cpus-per-task=1 --overlap --kill-on-bad-exit=0 \
  flapfarm-worker --coordinator "$URL" --capacity 1 \
  --tls-ca "$SECRETS/ca.crt" --token-file "$SECRETS/worker.token" \
  2> "$RUN_DIR/workers.log" &
pids+=($!)

# 3. A campaign, if asked: submit it and follow it to its end with `flapfarm campaign
#    submit --watch` (its id first, then one line per generation), write its front,
#    then stop the farm. The token comes from a file, never argv: campaign.token holds
#    the submitter and reader roles (submit, then watch and read).
if [ -n "${CAMPAIGN:-}" ]; then
  flapfarm campaign submit "$CAMPAIGN" --watch --coordinator "$URL" \
    --tls-ca "$SECRETS/ca.crt" --token-file "$SECRETS/campaign.token" \
    | tee "$RUN_DIR/campaign.log"
  id="$(head -n 1 "$RUN_DIR/campaign.log")"
  flapfarm campaign front "$id" --format csv --coordinator "$URL" \
    --tls-ca "$SECRETS/ca.crt" --token-file "$SECRETS/campaign.token" \
    > "$RUN_DIR/front.csv"
  echo "campaign $id finished; its front is in $RUN_DIR/front.csv; all of it:" \
    "flapfarm export --campaign $id --what evaluations --format parquet --out evaluations.parquet --db \$FLAPFARM_DB"
  exit 0
fi
wait "${pids[0]}"
