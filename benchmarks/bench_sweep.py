"""Sweep throughput: full-model inductions per minute, batched vs a plain loop of single runs.

    .venv/bin/python benchmarks/bench_sweep.py [--n 64] [--loop 8]

Each induction: the full model, 30 mL balloon, max 7 h (it ends at expulsion, ~6 h),
traction spread over 4.5-5.3 N so that no two are the same. The batch is one
mujoco.batch on all cores; the loop is cervixmj.simulate one after another, in this process.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cervixmj import simulate
from cervixmj.batch import simulate_many
from cervixmj.induction import Induction
from cervixmj.params import defaults


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=64, help="inductions in the batch")
    ap.add_argument("--loop", type=int, default=8, help="inductions in the plain loop")
    args = ap.parse_args()
    tractions = np.linspace(4.5, 5.3, args.n)
    params = [defaults("full").replace(max_time_h=7.0, traction_total_N=float(f)) for f in tractions]
    simulate(Induction(params[0], "pin", "full"))  # warm-up
    tic = time.perf_counter()
    for p in params[: args.loop]:
        simulate(Induction(p, "pin", "full"))
    loop_rate = args.loop / (time.perf_counter() - tic) * 60.0
    tic = time.perf_counter()
    results = simulate_many([Induction(p, "pin", "full") for p in params])
    batch_rate = args.n / (time.perf_counter() - tic) * 60.0
    failed = sum(isinstance(r, Exception) for r in results)
    print(f"full model, 30 mL balloon, 7 h max: plain loop {loop_rate:6.0f} inductions/min "
          f"({args.loop} runs), batched {batch_rate:6.0f} inductions/min ({args.n} runs, "
          f"{failed} failed), ratio {batch_rate / loop_rate:4.1f}x")


if __name__ == "__main__":
    main()
