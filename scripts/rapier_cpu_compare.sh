#!/bin/sh
# Interleaved before/after CPU time per 2 s rapier evaluation, for a shared machine.
#
# Usage: scripts/rapier_cpu_compare.sh BEFORE AFTER ROUNDS WING...
#   BEFORE, AFTER: two builds of `wing/examples/rapier_check.rs`
#     (cargo build --release -p wing --example rapier_check; copy target/release/examples/
#     rapier_check aside between the two builds);
#   WING: B1 ... B10 (bench wings, every joint elastic) or T5 (twist only).
# For every round and wing it runs BEFORE then AFTER (`rapier_check cpu WING`: median of 3
# batches of >= 0.3 s, on-CPU time from /proc/thread-self/schedstat), then prints per
# wing and build the median and the minimum over the rounds, ms of CPU per evaluation.
set -eu
before=$1
after=$2
rounds=$3
shift 3
out=$(mktemp)
r=1
while [ "$r" -le "$rounds" ]; do
    for w in "$@"; do
        "$before" cpu "$w" | awk -v b=before '{print b, $1, $2}' >>"$out"
        "$after" cpu "$w" | awk -v b=after '{print b, $1, $2}' >>"$out"
    done
    r=$((r + 1))
done
echo "wing build median_ms min_ms (of $rounds rounds; load $(cut -d' ' -f1-3 /proc/loadavg))"
for w in "$@"; do
    for b in before after; do
        awk -v b="$b" -v w="$w" '$1 == b && $2 == w {print $3}' "$out" | sort -g |
            awk -v b="$b" -v w="$w" '{x[NR] = $1} END {
                m = (NR % 2) ? x[(NR + 1) / 2] : (x[NR / 2] + x[NR / 2 + 1]) / 2;
                printf "%s %s %.2f %.2f\n", w, b, m, x[1]}'
    done
done
rm -f "$out"
