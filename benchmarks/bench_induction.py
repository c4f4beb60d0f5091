"""Wall time of inductions, simulation loop only, medians of several runs in one process.

    .venv/bin/python benchmarks/bench_induction.py [--repeats 7]

1. Quarter model, 7 h: MuJoCo vs the scipy reference on the same parameters, and their ratio.
2. Full model (four arms, 30 mL balloon, defaults) until the balloon is expelled (~6 h), and
   an 80 mL balloon that is never expelled (runs to full dilation, ~6.7 h).
Absolute times drift on shared machines; ratios within one run are the numbers to compare.
"""

from __future__ import annotations

import argparse
import statistics

from cervixmj import reference, simulate
from cervixmj.params import Params, defaults


def median_wall(fn, repeats: int) -> tuple[float, dict]:
    runs = [fn() for _ in range(repeats)]
    return statistics.median(r.summary["wall_time_s"] for r in runs), runs[-1].summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    n = args.repeats
    p = Params(max_time_h=7.0)
    simulate(p, "pin")  # warm-up: imports, first compile
    print(f"quarter model, 7 h induction, timestep {p.timestep_s:g} s, median of {n}")
    for scenario in ("pin", "slide", "both"):
        engine, _ = median_wall(lambda s=scenario: simulate(p, s), n)
        ref, _ = median_wall(lambda s=scenario: reference.solve(p, s), n)
        print(f"  {scenario:5s}  MuJoCo {engine * 1e3:7.1f} ms   scipy reference {ref * 1e3:7.1f} ms"
              f"   ratio {engine / ref:5.2f}")
    print(f"full model (4 arms + balloon), timestep {defaults('full').timestep_s:g} s, median of {n}")
    for fill in (30.0, 80.0):
        q = defaults("full").replace(balloon_fill_ml=fill)
        wall, s = median_wall(lambda q=q: simulate(q, "pin", "full"), n)
        print(f"  {fill:g} mL sphere: {wall * 1e3:7.1f} ms for {s['end_time_h']:.2f} h simulated "
              f"({s['end_reason']})")


if __name__ == "__main__":
    main()
