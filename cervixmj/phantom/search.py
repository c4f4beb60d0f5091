"""The fastest faithful duration: the shortest D whose accelerated run departs from its
clinical twin by at most 2 % (``departure_pct["worst"]``), and the departure curve on the way.

The departure grows as D shrinks (the true inertia counts s^2 times more in normalised
time, docs/phantom.md), so the search starts at the shortest D the range allows and doubles
it until a run is faithful (short runs are the cheap ones), then bisects geometrically
between the last unfaithful and the first faithful D to ``rel_tol``. A run that fails counts
as unfaithful. Each clinical twin is simulated once."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from cervixmj.induction import Induction
from cervixmj.outputs import write_table
from cervixmj.parameter import one_line
from cervixmj.phantom import scaling
from cervixmj.phantom.runs import FAITHFUL_PCT, PhantomRun, run_accelerated, simulate_clinical
from cervixmj.trajectory import Trajectory

#: the departures (percent) a row of departure.csv holds, besides the whole run's peak K
COLUMNS = ("dilation", "effacement", "peak_k", "worst", "end_time")


@dataclasses.dataclass
class Search:
    """Every D tried (``tried``: one row each, in the order run), the fastest faithful one and
    its run (None where even ``start_s`` departs too far), and whether that D is only the
    shortest the range allows (``at_range_limit``: the true fastest may be shorter)."""

    tried: list[dict[str, Any]]
    fastest_s: float | None
    run: PhantomRun | None
    at_range_limit: bool
    limit_pct: float

    def write(self, folder: Path) -> None:
        rows = sorted(self.tried, key=lambda r: r["duration_s"])
        write_table(rows, folder / "departure.csv", folder / "departure.md")


def find_fastest(induction: Induction, *, start_s: float = 45.0, limit_pct: float = FAITHFUL_PCT,
                 rel_tol: float = 0.05, control_rate_hz: float = 1000.0, also_s: Sequence[float] = (),
                 progress: Callable[[float, dict[str, Any]], None] | None = None) -> Search:
    """Search D in [the shortest D the range allows, ``start_s``] (see the module docstring)
    for the clinical ``induction``, then run the durations ``also_s`` too (more points of the
    curve). ``progress(D, row)`` is called after each run."""
    p = induction.params
    lo, _ = scaling.duration_range_s(p)
    scaling.check_duration(p, start_s, "--duration-s")
    twins: dict[float, Trajectory] = {}
    runs: dict[float, PhantomRun] = {}
    tried: list[dict[str, Any]] = []

    def worst(d: float) -> float:
        fast = scaling.accelerate(p, d)
        key = scaling.clinical_twin(p, fast).timestep_s
        if key not in twins:
            twins[key] = simulate_clinical(induction, fast)
        try:
            run = run_accelerated(induction, d, control_rate_hz, clinical=twins[key])
        except RuntimeError as exc:  # the run left its bounds: as unfaithful as can be
            dep, status = {}, "failed: " + one_line(exc, 200).replace(",", ";")
        else:
            runs[d] = run
            dep, status = run.departure, "ok"
        row = {"duration_s": d, "time_scale": scaling.time_scale(p, d), "timestep_s": fast.timestep_s,
               **{f"{k}_pct": dep.get(k, math.inf) for k in COLUMNS},
               "peak_k_whole_run_pct": max((v for k, v in dep.items() if k.endswith("whole_run")),
                                           default=math.inf),
               "status": status}
        tried.append(row)
        if progress is not None:
            progress(d, row)
        return row["worst_pct"]

    faithful, unfaithful, d = None, None, lo
    while True:  # up from the shortest D, doubling: the short runs are the cheap ones
        if worst(d) <= limit_pct:
            faithful = d
            break
        unfaithful = d
        if d >= start_s * (1.0 - 1e-9):
            break
        d = min(2.0 * d, start_s)
    if faithful is not None and unfaithful is not None:
        while faithful / unfaithful > 1.0 + rel_tol:
            mid = math.sqrt(faithful * unfaithful)
            if worst(mid) <= limit_pct:
                faithful = mid
            else:
                unfaithful = mid
    for d in also_s:
        if d not in runs and all(row["duration_s"] != d for row in tried):
            worst(d)
    for row in tried:
        row["faithful"] = row["worst_pct"] <= limit_pct
    return Search(tried, faithful, runs.get(faithful) if faithful is not None else None,
                  faithful is not None and unfaithful is None, limit_pct)
