#!/usr/bin/env python3
"""Run pymoo 0.6.2's NSGA-II and flapfarm's side by side on the built-in test problems.

Same budget for both: population 100, 250 generations (the initial population counted,
so 25,000 evaluations), 11 seeds. For each run the hypervolume of the final population's
non-dominated set is computed with reference point 1.1 in every objective, on raw
(un-normalised) objectives -- the convention of pymoo's `HV(ref_point=...)`, which is why
ZDT3 (whose f2 goes negative) scores above 1.21. Medians are printed as a Markdown table.

flapfarm's figures come from the real binary (`flapfarm optimize --json`), and its front is
re-scored here with pymoo's own HV so both columns use one hypervolume implementation.

Usage:
    pip install -r scripts/requirements-bench.txt
    cargo build --release -p flapfarm-cli
    python3 scripts/pymoo_compare.py [--flapfarm target/release/flapfarm] [--seeds 11]
"""

import argparse
import json
import statistics
import subprocess
import time

import numpy as np
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.indicators.hv import HV
from pymoo.optimize import minimize
from pymoo.problems import get_problem

PROBLEMS = {
    "zdt1": lambda: get_problem("zdt1"),
    "zdt2": lambda: get_problem("zdt2"),
    "zdt3": lambda: get_problem("zdt3"),
    "zdt4": lambda: get_problem("zdt4"),
    "zdt6": lambda: get_problem("zdt6"),
    "dtlz2": lambda: get_problem("dtlz2", n_var=12, n_obj=3),
}


def pymoo_run(name, seed, pop, gens):
    problem = PROBLEMS[name]()
    algorithm = NSGA2(pop_size=pop)
    t0 = time.perf_counter()
    res = minimize(problem, algorithm, ("n_gen", gens), seed=seed, verbose=False)
    dt = time.perf_counter() - t0
    hv = HV(ref_point=np.full(problem.n_obj, 1.1))(res.F)
    return hv, res.algorithm.evaluator.n_eval, dt


def flapfarm_run(binary, name, seed, pop, gens):
    t0 = time.perf_counter()
    out = subprocess.run(
        [binary, "optimize", "--problem", name, "--pop", str(pop),
         "--generations", str(gens), "--seed", str(seed), "--json"],
        check=True, capture_output=True, text=True,
    ).stdout
    dt = time.perf_counter() - t0
    doc = json.loads(out)
    F = np.array([s["objectives"] for s in doc["front"]])
    hv = HV(ref_point=np.full(F.shape[1], 1.1))(F)
    return hv, doc["hypervolume"], doc["evaluations"], dt


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--flapfarm", default="target/release/flapfarm")
    ap.add_argument("--seeds", type=int, default=11)
    ap.add_argument("--pop", type=int, default=100)
    ap.add_argument("--generations", type=int, default=250)
    ap.add_argument("--problems", default=",".join(PROBLEMS))
    ap.add_argument("--skip-pymoo", action="store_true")
    args = ap.parse_args()

    rows = []
    for name in args.problems.split(","):
        p_hv, f_hv, p_t, f_t = [], [], [], []
        for seed in range(1, args.seeds + 1):
            if not args.skip_pymoo:
                hv, n_eval, dt = pymoo_run(name, seed, args.pop, args.generations)
                p_hv.append(hv)
                p_t.append(dt)
            hv, own_hv, n_eval_f, dt = flapfarm_run(
                args.flapfarm, name, seed, args.pop, args.generations)
            assert abs(hv - own_hv) < 1e-9, f"HV mismatch {hv} vs {own_hv}"
            f_hv.append(hv)
            f_t.append(dt)
        med = lambda xs: statistics.median(xs) if xs else float("nan")
        rows.append((name, med(p_hv), med(f_hv), min(f_hv), max(f_hv), med(p_t), med(f_t), n_eval_f))
        print(f"# {name}: pymoo {med(p_hv):.4f} flapfarm {med(f_hv):.4f}", flush=True)

    print()
    print("| problem | pymoo 0.6.2 median HV | flapfarm median HV | flapfarm min / max | "
          "pymoo median s/run | flapfarm median s/run (process) | evaluations |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, p, f, lo, hi, pt, ft, ne in rows:
        print(f"| {name} | {p:.4f} | {f:.4f} | {lo:.4f} / {hi:.4f} | {pt:.2f} | {ft:.3f} | {ne} |")


if __name__ == "__main__":
    main()
