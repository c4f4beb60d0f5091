"""Command line: ``cervixmj simulate | reproduce | params``.

Bad input (parameters, files, names) ends with one line on stderr and exit code 2, before
anything is written.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from tqdm import tqdm

from cervixmj import params as params_mod
from cervixmj.control import SCENARIOS
from cervixmj.params import ParameterError


def _add_param_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="TOML file of parameter values")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[], dest="assign",
                   help="override one parameter (repeatable); see `cervixmj params`")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="cervixmj", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    sim = sub.add_parser("simulate", help="run one induction, write trajectory.csv + summary.json")
    sim.add_argument("--model", choices=("quarter", "full"), default="quarter",
                     help="quarter: the paper's model; full: four arms and a balloon")
    sim.add_argument("--scenario", choices=SCENARIOS, default="pin",
                     help="which springs the controller softens (paper: pin, slide, both)")
    sim.add_argument("--out", required=True, metavar="DIR")
    _add_param_args(sim)

    rep = sub.add_parser("reproduce", help="the paper's three scenarios vs its reported values")
    rep.add_argument("--out", required=True, metavar="DIR")
    _add_param_args(rep)

    bal = sub.add_parser("balloons", help="compare balloon geometries and tractions (full model)")
    bal.add_argument("--out", required=True, metavar="DIR")
    bal.add_argument("--scenario", choices=SCENARIOS, default="pin")
    _add_param_args(bal)

    sub.add_parser("params", help="list every parameter, its default and allowed range")
    return ap


def _progress_hours(total_h: float, label: str) -> tqdm:
    return tqdm(total=round(total_h, 3), unit="h sim", desc=label, leave=False,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} h simulated")


def _simulate(args: argparse.Namespace, p: params_mod.Params) -> None:
    from cervixmj.outputs import write_run
    from cervixmj.simulation import simulate

    with _progress_hours(p.max_time_h, f"{args.model}/{args.scenario}") as bar:
        def update(t_s: float) -> None:
            bar.update(round(t_s / 3600.0 - bar.n, 3))

        traj = simulate(p, args.scenario, args.model, progress=update)
    out = write_run(traj, args.out)
    s = traj.summary
    if args.model == "full" and s["expulsion_time_h"] is not None:
        print(f"balloon expelled at {s['expulsion_time_h']:.3f} h, "
              f"dilation {s['dilation_at_expulsion_cm']:.3f} cm")
    print(f"{args.model}/{args.scenario}: ended at {s['end_time_h']:.3f} h ({s['end_reason']}), "
          f"dilation {s['final_dilation_cm']:.3f} cm, effacement {s['final_effacement_cm']:.3f} cm, "
          f"max K1 {s['max_k1_Nm_per_rad']:.4g} N m/rad, max K2 {s['max_k2_N_per_m']:.4g} N/m "
          f"-> {out}")


def _reproduce(args: argparse.Namespace, p: params_mod.Params) -> None:
    from cervixmj.reproduce import reproduce

    with tqdm(total=len(SCENARIOS), desc="scenarios", unit="scenario", leave=False) as bar:
        def step(scenario: str) -> None:
            bar.set_postfix_str(scenario)
            if bar.n < bar.total and scenario != SCENARIOS[0]:
                bar.update()

        md, _ = reproduce(p, args.out, progress=step)
        bar.update(bar.total - bar.n)
    print(f"Quarter model vs Smith 2013 (MuJoCo timestep {p.timestep_s:g} s)\n")
    print(md)
    print(f"figures, tables and runs in {Path(args.out)}/")


def _balloons(args: argparse.Namespace, raw_config: dict) -> None:
    from cervixmj import balloons

    geometries, traction_kg = balloons.plan(raw_config)
    raw_config = {k: v for k, v in raw_config.items() if k != "balloons"}
    p = params_mod.load(raw_config, args.assign, base=params_mod.defaults("full"))
    with tqdm(total=len(geometries) * len(traction_kg), desc="balloons", unit="run",
              leave=False) as bar:
        def step(name: str) -> None:
            if bar.n or name != balloons.label(geometries[0]) + f", {traction_kg[0]:g} kg":
                bar.update()
            bar.set_postfix_str(name)

        md = balloons.run_all(p, geometries, traction_kg, args.out, args.scenario, progress=step)
        bar.update(bar.total - bar.n)
    print(f"Full cervix, balloon geometries and tractions (scenario {args.scenario})\n")
    print(md)
    print(f"table, plot and runs in {Path(args.out)}/")


def _params() -> None:
    for name, default, allowed, doc in params_mod.describe():
        print(f"{name:32s} {default!s:>10}  {allowed:18s} {doc}")


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "params":
            _params()
            return 0
        if args.command == "balloons":
            _balloons(args, params_mod.read_toml(args.config) if args.config else {})
            return 0
        model = getattr(args, "model", "quarter")
        p = params_mod.load(args.config, args.assign, base=params_mod.defaults(model))
        if args.command == "simulate":
            _simulate(args, p)
        elif args.command == "reproduce":
            _reproduce(args, p)
    except ParameterError as exc:
        print(f"cervixmj: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # a run that failed numerically: say why, write nothing more
        print(f"cervixmj: run failed: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
