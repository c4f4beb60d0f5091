"""Sweep throughput: full-model inductions per minute, batched vs a plain loop of single runs.

    .venv/bin/python benchmarks/bench_sweep.py [--n 64] [--loop 8] [--repeats 1] [--json]

Each induction: the full model, 30 mL balloon, max 7 h (it ends at expulsion, ~6 h),
traction spread over 4.5-5.3 N so that no two are the same. The batch is
``simulate_many(..., workers=N)``: one mujoco.batch in each of N processes (default: one per
core; a tree without ``workers`` runs one batch on all cores); the loop is cervixmj.simulate
one after another, in this process. With --repeats N both are measured N times (in turns)
and the medians printed; CPU/wall is the batch's CPU time (its processes' and their threads',
the pool's start-up included) over its wall time: 2 on 2 busy cores.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import time

import numpy as np
from turns import like_before, simulate, simulate_many  # either tree's API: --against in make results

from cervixmj.params import defaults


def cpu_s() -> float:
    """CPU time of this process and of its children that have ended (seconds)."""
    me, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + children.ru_utime + children.ru_stime


def measure(params: list, loop: int, workers: int) -> dict[str, float]:
    """Inductions per minute of a plain loop over the first ``loop`` points and of the batch
    of all, the batch's CPU/wall, and how many of its inductions failed."""
    tic = time.perf_counter()
    for p in params[:loop]:
        simulate(p, "pin", "full")
    loop_rate = loop / (time.perf_counter() - tic) * 60.0
    tic, cpu = time.perf_counter(), cpu_s()
    results = simulate_many(params, "pin", "full", workers=workers)
    wall, cpu = time.perf_counter() - tic, cpu_s() - cpu
    return {"loop_per_min": loop_rate, "batch_per_min": len(params) / wall * 60.0,
            "batch_cpu_per_wall": cpu / wall, "failed": sum(isinstance(r, Exception) for r in results)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=64, help="inductions in the batch")
    ap.add_argument("--loop", type=int, default=8, help="inductions in the plain loop")
    ap.add_argument("--repeats", type=int, default=1, help="measure both this many times; medians")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="processes of the batch")
    ap.add_argument("--json", action="store_true", help="print the medians as one JSON line")
    args = ap.parse_args()
    tractions = np.linspace(4.5, 5.3, args.n)
    params = [like_before(defaults("full").replace(max_time_h=7.0, traction_total_N=float(f)))
              for f in tractions]
    simulate(params[0], "pin", "full")  # warm-up
    runs = [measure(params, args.loop, args.workers) for _ in range(args.repeats)]
    m = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    m["ratio"] = statistics.median(r["batch_per_min"] / r["loop_per_min"] for r in runs)
    m.update(n=args.n, loop=args.loop, repeats=args.repeats, workers=args.workers)
    if args.json:
        print(json.dumps(m))
        return
    print(f"full model, 30 mL balloon, 7 h max, median of {args.repeats}: plain loop "
          f"{m['loop_per_min']:6.0f} inductions/min ({args.loop} runs), batched {m['batch_per_min']:6.0f} "
          f"inductions/min ({args.n} runs, {m['failed']:g} failed, CPU/wall {m['batch_cpu_per_wall']:.2f}), "
          f"ratio {m['ratio']:4.1f}x")

if __name__ == "__main__":
    main()
