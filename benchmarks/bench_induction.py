"""Wall time of one 7-hour induction: MuJoCo loop vs the scipy reference, same process.

    .venv/bin/python benchmarks/bench_induction.py [--repeats 7] [--scenario pin]

Prints the median of several runs of each (the simulation loop alone for MuJoCo, the
solve_ivp call alone for the reference) and their ratio. Absolute times drift on shared
machines; the ratio is the number to compare.
"""

from __future__ import annotations

import argparse
import statistics

from cervixmj import reference, simulate
from cervixmj.params import Params


def median_wall(fn, repeats: int) -> float:
    return statistics.median(fn().summary["wall_time_s"] for _ in range(repeats))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--scenario", default="pin", choices=("pin", "slide", "both"))
    args = ap.parse_args()
    p = Params(max_time_h=7.0)
    simulate(p, args.scenario)  # warm-up: imports, first compile
    engine = median_wall(lambda: simulate(p, args.scenario), args.repeats)
    ref = median_wall(lambda: reference.solve(p, args.scenario), args.repeats)
    print(f"quarter model, scenario {args.scenario}, 7 h induction, timestep {p.timestep_s:g} s, "
          f"median of {args.repeats}")
    print(f"  MuJoCo simulation loop : {engine * 1e3:8.1f} ms")
    print(f"  scipy Radau reference  : {ref * 1e3:8.1f} ms")
    print(f"  ratio MuJoCo/reference : {engine / ref:8.2f}")


if __name__ == "__main__":
    main()
