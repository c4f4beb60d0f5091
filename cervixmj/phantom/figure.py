"""The departure curve: how far an accelerated run departs from its clinical twin against
the duration D it is played in, one line per model, the 2 % limit and each fastest
faithful duration marked (docs/images/phantom_departure.png)."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cervixmj.outputs import read_csv


def plot(curves: Mapping[str, Sequence[Mapping[str, Any]]], fastest: Mapping[str, float | None],
         path: Path, limit_pct: float = 2.0) -> Path:
    """``curves[label]``: departure.csv rows (duration_s, worst_pct, dilation_pct, ...);
    ``fastest[label]``: that curve's fastest faithful D (None: none found)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=130)
    for (label, rows), color in zip(curves.items(), ("tab:blue", "tab:red", "tab:green")):
        rows = sorted((r for r in rows if math.isfinite(float(r["worst_pct"]))),
                      key=lambda r: float(r["duration_s"]))
        d = [float(r["duration_s"]) for r in rows]
        ax.plot(d, [max(float(r["worst_pct"]), 1e-4) for r in rows], "o-", color=color,
                label=f"{label}: worst of dilation, effacement, peak K")
        for key, style, what in (("dilation_pct", ":", "dilation"), ("peak_k_pct", "--", "peak K")):
            ax.plot(d, [max(float(r[key]), 1e-4) for r in rows], style, color=color, lw=1,
                    label=f"{label}: {what}")
        best = fastest.get(label)
        if best is not None:
            ax.axvline(best, color=color, lw=0.8, alpha=0.6)
            ax.annotate(f"{best:.2g} s", (best, limit_pct), textcoords="offset points",
                        xytext=(4, 6), color=color, fontsize=8)
    ax.axhline(limit_pct, color="k", lw=0.8, ls="-.", label=f"{limit_pct:g} % limit")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("accelerated duration D [s] (the clinical run's window played in D)")
    ax.set_ylabel("departure from the clinical run [%]")
    ax.set_title("Time-compressed inductions with the true inertia")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def rows_of_run(folder: Path) -> tuple[str, dict[str, Any]]:
    """(model, a departure.csv row) from a phantom run folder's summary.json."""
    s = json.loads((folder / "summary.json").read_text())
    dep = s["departure_pct"]
    return s["model"], {"duration_s": s["accelerated_duration_s"], "worst_pct": dep["worst"],
                        "dilation_pct": dep["dilation"], "peak_k_pct": dep["peak_k"]}


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m cervixmj.phantom.figure OUT.png FOLDER...``: the departure curves of
    ``cervixmj phantom --find-fastest`` folders (their departure.csv and fastest duration),
    with the points of plain phantom run folders (e.g. --duration-s 45, 60) added."""
    out, *folders = sys.argv[1:] if argv is None else argv
    curves: dict[str, list[dict[str, Any]]] = {}
    fastest: dict[str, float | None] = {}
    for folder in map(Path, folders):
        if (folder / "departure.csv").is_file():
            s = json.loads((folder / "summary.json").read_text())
            table = read_csv(folder / "departure.csv")
            rows = [dict(zip(table, values)) for values in zip(*table.values())]
            curves.setdefault(s["model"], []).extend(rows)
            fastest[s["model"]] = s.get("fastest_faithful_duration_s")
        else:
            model, row = rows_of_run(folder)
            curves.setdefault(model, []).append(row)
    print(f"-> {plot(curves, fastest, Path(out))}")


if __name__ == "__main__":
    main()
