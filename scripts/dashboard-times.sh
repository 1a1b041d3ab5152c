#!/usr/bin/env bash
# Time every page's API calls of a running dashboard: p50, p95, max of 40 samples after 3
# warm-ups. Usage: scripts/dashboard-times.sh http://127.0.0.1:8080 [CAMPAIGN] [GENERATION].
# A million-evaluation store: `flapfarm run` of examples/zdt1.toml with population_size and
# generations 1000 (--in-process), then `flapfarm dashboard --db` it.
set -euo pipefail
B=$1; C=${2:-1}; G=${3:-998}
calls=(
 "campaigns|/api/campaigns"
 "campaign|/api/campaigns/$C"
 "campaign|/api/campaigns/$C/hypervolume"
 "campaign|/api/campaigns/$C/hypervolume?after=$((G-1))"
 "campaign|/api/campaigns/$C/front"
 "campaign|/api/campaigns/$C/designs/$G/0"
 "campaign|/api/campaigns/$C/evaluations?after=500:0&limit=200"
 "transfers|/api/transfers?campaign=$C"
 "workers|/api/workers"
 "bench|/api/bench"
)
echo "| page | call | p50 ms | p95 ms | max ms |"
echo "| --- | --- | ---: | ---: | ---: |"
for c in "${calls[@]}"; do
  page=${c%%|*}; path=${c#*|}
  for i in 1 2 3; do curl -s -o /dev/null "$B$path"; done
  for i in $(seq 40); do curl -s -o /dev/null -w '%{time_total}\n' "$B$path"; done | sort -n | awk -v p="$page" -v u="$path" '{a[NR]=$1*1000} END {printf "| %s | `%s` | %.1f | %.1f | %.1f |\n", p, u, a[int(NR*0.5+0.5)], a[int(NR*0.95+0.5)], a[NR]}'
done
