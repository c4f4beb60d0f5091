"""Wall time of inductions, simulation loop only, medians of several runs in one process.

    .venv/bin/python benchmarks/bench_induction.py [--repeats 7]
    .venv/bin/python benchmarks/bench_induction.py --against REV [--rounds 3]

1. Quarter model, 7 h: MuJoCo vs the scipy reference on the same parameters, and their ratio.
2. Full model (four arms, 30 mL balloon, defaults) until the balloon is expelled (~6 h), and
   an 80 mL balloon that is never expelled (10 h).
3. Where the tree has them: the 30 mL balloon in the paper's tissue (the schedule law's
   default), and the deformable 30, 60 and 80 mL balloons (rate feedback, until expelled).
Absolute times drift on shared machines; ratios within one run are the numbers to compare.

``--against REV`` measures a git revision (checked out in a temporary worktree) and this
working tree in turns, ``--rounds`` times each, so both see the same machine; it prints
each case's median loop time for both and their ratio (this tree / REV).
"""

from __future__ import annotations

import argparse
import json
import statistics

from turns import THIS_TREE, in_turns, like_before, simulate, solve_reference


def cases() -> dict:
    """name -> (callable giving a run) for every case; the same calls work on older trees."""
    from cervixmj.params import defaults

    q = defaults("quarter").replace(max_time_h=7.0)
    out = {}
    for scenario in ("pin", "slide", "both"):
        out[f"quarter {scenario} MuJoCo"] = lambda s=scenario: simulate(q, s)
        out[f"quarter {scenario} reference"] = lambda s=scenario: solve_reference(q, s)
    for fill in (30.0, 80.0):
        f = like_before(defaults("full").replace(balloon_fill_ml=fill))
        out[f"full {fill:g} mL"] = lambda f=f: simulate(f, "pin", "full")
    from cervixmj import devices
    from cervixmj.laws import schedule

    if hasattr(schedule, "schedule_path"):  # the paper's tissue ships with the tree
        t = like_before(defaults("full").replace(tissue_law="schedule"))
        out["full 30 mL paper's tissue"] = lambda: simulate(t, "pin", "full")
    if "deformable_balloon" in devices.REGISTRY:
        for fill in (30.0, 60.0, 80.0):
            d = like_before(defaults("full").replace(device="deformable_balloon", balloon_fill_ml=fill))
            out[f"full {fill:g} mL deformable"] = lambda d=d: simulate(d, "pin", "full")
    return out


def measure(repeats: int) -> dict[str, dict]:
    """Median loop wall time (s), the last summary's end and its mj_step calls per step (None
    for the scipy reference), per case."""
    runs = cases()
    next(iter(runs.values()))()  # warm-up: imports, first compile
    out = {}
    for name, fn in runs.items():
        results = [fn() for _ in range(repeats)]
        s = results[-1].summary
        out[name] = {"wall_s": statistics.median(r.summary["wall_time_s"] for r in results),
                     "end_time_h": s["end_time_h"], "end_reason": s["end_reason"],
                     "mj_steps_per_step": s.get("controller_probes_per_step")}
    return out


def print_table(m: dict[str, dict], repeats: int) -> None:
    print(f"median of {repeats} runs, simulation loop only")
    for scenario in ("pin", "slide", "both"):
        e, r = m[f"quarter {scenario} MuJoCo"]["wall_s"], m[f"quarter {scenario} reference"]["wall_s"]
        print(f"  quarter {scenario:5s} 7 h  MuJoCo {e * 1e3:7.1f} ms   scipy reference {r * 1e3:7.1f} ms"
              f"   ratio {e / r:5.2f}")
    for name in [n for n in m if n.startswith("full")]:
        c = m[name]
        print(f"  {name}: {c['wall_s'] * 1e3:7.1f} ms for {c['end_time_h']:.2f} h "
              f"simulated ({c['end_reason']})")


def against(rev: str, rounds: int, repeats: int) -> None:
    got = in_turns(rev, __file__, lambda ours: ["--json", "--repeats", str(repeats)], rounds)
    print(f"simulation loop, median over {rounds} rounds x {repeats} runs, taken in turns")
    print(f"| case | {rev} [ms] | this tree [ms] | ratio |")
    print("|---|---|---|---|")
    for name in got[THIS_TREE][0]:
        if name not in got[rev][0]:
            after = statistics.median(r[name]["wall_s"] for r in got[THIS_TREE])
            print(f"| {name} | | {after * 1e3:.1f} | |")
            continue
        before = statistics.median(r[name]["wall_s"] for r in got[rev])
        after = statistics.median(r[name]["wall_s"] for r in got[THIS_TREE])
        print(f"| {name} | {before * 1e3:.1f} | {after * 1e3:.1f} | {after / before:.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--against", metavar="REV", help="also measure this git revision, in turns")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.against:
        against(args.against, args.rounds, args.repeats)
    elif args.json:
        print(json.dumps(measure(args.repeats)))
    else:
        print_table(measure(args.repeats), args.repeats)


if __name__ == "__main__":
    main()
