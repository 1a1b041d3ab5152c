#!/usr/bin/env python3
"""A Python worker for the external problem "zdt1-py" (examples/external-zdt1.toml).

    python python/examples/zdt1_worker.py http://127.0.0.1:50051 [--capacity 2]

ZDT1 (Zitzler, Deb and Thiele, 2000) is computed here in plain Python with the same
floating-point operations, in the same order, as flapfarm's built-in ZDT1, so a campaign
farmed to these workers ends with the front of `examples/zdt1.toml`, objectives equal to
the bit. Replace `zdt1` with a call into your own simulator to farm it.
"""

from __future__ import annotations

import argparse
import logging
import math
from typing import List

import flapfarm


def zdt1(x: List[float]) -> List[float]:
    """f1 = x0, f2 = g (1 - sqrt(f1 / g)), g = 1 + 9 / (n - 1) * (x1 + ... + x_{n-1}).

    The sum is accumulated left to right (Python's ``sum`` of floats compensates
    rounding since 3.12, and would differ in the last bits from the engine's own)."""
    tail = 0.0
    for v in x[1:]:
        tail += v
    g = 1.0 + 9.0 / (len(x) - 1.0) * tail
    return [x[0], g * (1.0 - math.sqrt(x[0] / g))]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("coordinator", help="e.g. http://127.0.0.1:50051 or https://head:50051")
    p.add_argument("--name", help="worker name in the store (default: host/py-PID)")
    p.add_argument("--capacity", type=int, default=1, help="evaluations at once (default 1)")
    p.add_argument("--token-file", help="worker token (default: $FLAPFARM_TOKEN)")
    p.add_argument("--tls-ca", help="CA certificate for an https coordinator")
    args = p.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    worker = flapfarm.Worker(problem="zdt1-py", evaluate=zdt1, capacity=args.capacity, name=args.name)
    worker.run(args.coordinator, token_file=args.token_file, tls_ca=args.tls_ca)


if __name__ == "__main__":
    main()
