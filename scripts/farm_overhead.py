#!/usr/bin/env python3
"""Worker utilisation and coordinator overhead of a local farm run, measured from outside.

Usage: python3 scripts/farm_overhead.py [--runs N] [--workers W] [--bin PATH]... CFG.toml

Runs `flapfarm run CFG.toml --workers W` N times (each on a fresh SQLite store in a
temporary directory; with several --bin, the binaries take turns, run by run) and prints
for each run and as medians:

* util: worker utilisation within the generations, Σ simulation wall time ÷ (W × Σ
  generation time), from the coordinator's "generation done" debug lines and the stored
  evaluations' wall_time_ms (what scripts/generation_phases.py prints);
* coord/sim: the coordinator process's CPU time (every thread of `flapfarm run`: gRPC
  serving, the driver, the store's SQLite thread) ÷ the simulation threads' CPU time
  (the workers' `flapfarm-eval-*` threads), both from /proc, sampled every 10 ms;
* io/sim: the workers' other threads (leasing, reporting, gRPC client) ÷ the same;
* sqlite/sim: the part of coord/sim spent on the store's SQLite connection thread
  (sqlx's `sqlx-sqlite-worker-*` threads), the rest being the runtime, gRPC and driver;
* wall: the command's wall time, s.

Linux only (/proc). The sampler itself takes a little CPU; compare binaries within one
invocation, not across hosts."""
import argparse
import os
import re
import sqlite3
import statistics as st
import subprocess
import sys
import tempfile
import time

TCK = os.sysconf("SC_CLK_TCK")


def thread_times(pid):
    """{(pid, tid): (name, utime+stime ticks)} of a process's threads (empty if gone)."""
    out = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for t in tids:
        try:
            s = open(f"/proc/{pid}/task/{t}/stat").read()
        except OSError:
            continue
        name = s[s.index("(") + 1 : s.rindex(")")]
        f = s[s.rindex(")") + 2 :].split()
        out[(pid, t)] = (name, int(f[11]) + int(f[12]))
    return out


def children(pid):
    try:
        return open(f"/proc/{pid}/task/{pid}/children").read().split()
    except OSError:
        return []


def phases(log_text, db_path, workers):
    rows = {}
    for m in re.finditer(
        r"generation=(\d+) begin_ms=([\d.e-]+) enqueue_ms=([\d.e-]+) evaluate_ms=([\d.e-]+) end_ms=([\d.e-]+)",
        re.sub(r"\x1b\[[0-9;]*m", "", log_text),
    ):
        rows[int(m.group(1))] = sum(map(float, m.groups()[1:]))
    db = sqlite3.connect(db_path)
    busy = 0.0
    for g in rows:
        (b,) = db.execute(
            "select coalesce(sum(wall_time_ms),0) from evaluations where generation=? and worker_id is not null",
            (g,),
        ).fetchone()
        busy += b
    span = sum(rows.values())
    return (busy / (workers * span)) if span > 0 and busy > 0 else float("nan")


def run_once(binary, cfg, workers):
    with tempfile.TemporaryDirectory() as tmp:
        db = os.path.join(tmp, "farm.db")
        env = dict(os.environ, RUST_LOG="info,coordinator=debug")
        log_path = os.path.join(tmp, "run.log")
        t0 = time.monotonic()
        with open(log_path, "w") as log:
            p = subprocess.Popen(
                [binary, "run", cfg, "--workers", str(workers), "--db", db, "--out", os.path.join(tmp, "out")],
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=log,
            )
            coord, kids = {}, {}
            while p.poll() is None:
                coord.update(thread_times(p.pid))
                for c in children(p.pid):
                    kids.update(thread_times(int(c)))
                time.sleep(0.01)
        wall = time.monotonic() - t0
        if p.returncode != 0:
            sys.exit(f"{binary} run exited with {p.returncode}; see its log:\n{open(log_path).read()[-2000:]}")
        sim = sum(v for n, v in kids.values() if n.startswith("flapfarm-eval"))
        io = sum(v for n, v in kids.values() if not n.startswith("flapfarm-eval"))
        co = sum(v for _, v in coord.values())
        lite = sum(v for n, v in coord.values() if n.startswith("sqlx-sqlite"))
        util = phases(open(log_path).read(), db, workers)
        return {
            "util": 100 * util,
            "coord/sim": 100 * co / sim if sim else float("nan"),
            "io/sim": 100 * io / sim if sim else float("nan"),
            "sqlite/sim": 100 * lite / sim if sim else float("nan"),
            "sim_s": sim / TCK,
            "wall": wall,
        }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--bin", action="append", help="flapfarm binary (repeat to compare; default target/release/flapfarm)")
    a = ap.parse_args()
    bins = a.bin or [os.path.join(os.path.dirname(__file__), "..", "target", "release", "flapfarm")]
    results = {b: [] for b in bins}
    for i in range(a.runs):
        for b in bins:
            r = run_once(b, a.config, a.workers)
            results[b].append(r)
            print(
                f"run {i + 1} {b}: util {r['util']:.1f} %, coord/sim {r['coord/sim']:.1f} %, "
                f"io/sim {r['io/sim']:.1f} %, sqlite/sim {r['sqlite/sim']:.1f} %, simulation CPU {r['sim_s']:.2f} s, wall {r['wall']:.2f} s",
                flush=True,
            )
    for b in bins:
        rs = results[b]
        med = {k: st.median(r[k] for r in rs) for k in rs[0]}
        lo = {k: min(r[k] for r in rs) for k in rs[0]}
        hi = {k: max(r[k] for r in rs) for k in rs[0]}
        print(
            f"median of {len(rs)} {b}: util {med['util']:.1f} % ({lo['util']:.1f}-{hi['util']:.1f}), "
            f"coord/sim {med['coord/sim']:.1f} % ({lo['coord/sim']:.1f}-{hi['coord/sim']:.1f}), "
            f"io/sim {med['io/sim']:.1f} %, sqlite/sim {med['sqlite/sim']:.1f} %, wall {med['wall']:.2f} s"
        )


if __name__ == "__main__":
    main()
