"""Redraw the paper-style figure of a finished run from its CSV files.

    .venv/bin/python viz/plot_run.py results/reproduce/pin [--reference results/reproduce/pin_reference]

Reads DIR/trajectory.csv and DIR/summary.json, writes DIR/figure.png.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cervixmj.figures import scenario_figure
from cervixmj.outputs import read_csv


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--reference", type=Path, help="a reference run to overlay (dashed)")
    args = ap.parse_args()
    scenario = json.loads((args.run / "summary.json").read_text())["scenario"]
    ref = read_csv(args.reference / "trajectory.csv") if args.reference else None
    out = scenario_figure(scenario, read_csv(args.run / "trajectory.csv"), ref, args.run / "figure.png")
    print(out)


if __name__ == "__main__":
    main()
