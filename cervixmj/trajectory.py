"""The result of one induction, the same shape whichever solver produced it, and carrying
what made it: its Induction (parameters, scenario, model), hence its device and tissue law.

Columns are 1-D numpy arrays sampled on a common time grid, named with their units.
Peak spring constants are taken over every solver step, not just the samples, because
the paper's maxima occur in the first minutes, between samples.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from cervixmj.induction import Induction
    from cervixmj.params import Params


@dataclasses.dataclass
class Trajectory:
    columns: dict[str, np.ndarray]
    summary: dict[str, Any]
    induction: Induction  # what was run
    #: MuJoCo joint positions on the same grid (engine runs only), to render or record
    qpos: np.ndarray | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def params(self) -> Params:
        return self.induction.params

    @property
    def model(self) -> str:
        return self.induction.model

    @property
    def scenario(self) -> str:
        return self.induction.scenario

    @property
    def device(self) -> str:
        return self.summary["device"]

    @property
    def law(self) -> str:
        return self.summary["tissue_law"]


def plateau_rate_cm_per_h(time_s: np.ndarray, dilation_cm: np.ndarray,
                          start_s: float, end_s: float) -> float:
    """Mean diameter rate over [start_s, end_s], from a least-squares line through the samples."""
    sel = (time_s >= start_s) & (time_s <= end_s)
    if sel.sum() < 2:
        return float("nan")
    slope = np.polyfit(time_s[sel] / 3600.0, dilation_cm[sel], 1)[0]
    return float(slope)


def plateau_window_s(ramp_end_s: float, end_time_s: float) -> tuple[float, float]:
    """The middle of the run: after both ramps plus 0.5 h, until 1 h before the end.

    The end is excluded because the traction moment F l cos(theta) vanishes as the arm
    reaches 90 degrees, so the last ~0.2 h are slower than any controller can hold.
    """
    return ramp_end_s + 1800.0, end_time_s - 3600.0


def summarize(columns: dict[str, np.ndarray], *, model: str, scenario: str, params: Any,
              end_time_s: float, end_reason: str, max_k1: float, max_k2: float,
              wall_time_s: float, solver: str) -> dict[str, Any]:
    """The scalars of summary.json (parameters included), common to every solver."""
    ramp_end = max(params.traction_ramp_s, params.rate_ramp_s)
    lo, hi = plateau_window_s(ramp_end, end_time_s)
    return {
        "model": model,
        "scenario": scenario,
        "device": params.device,
        "tissue_law": params.tissue_law,
        "solver": solver,
        "end_time_h": end_time_s / 3600.0,
        "end_reason": end_reason,
        "final_dilation_cm": float(columns["dilation_cm"][-1]),
        "final_effacement_cm": float(columns["effacement_cm"][-1]),
        "plateau_rate_cm_per_h": plateau_rate_cm_per_h(
            columns["time_s"], columns["dilation_cm"], lo, hi),
        "max_k1_Nm_per_rad": float(max_k1),
        "max_k2_N_per_m": float(max_k2),
        "wall_time_s": float(wall_time_s),
        "params": params.as_dict(),
    }


def sample_times(end_time_s: float, interval_s: float) -> np.ndarray:
    """The output grid: every ``interval_s`` from 0, and the end time itself."""
    t = np.arange(0.0, end_time_s, interval_s)
    return np.append(t, end_time_s)


def crossing_time(t: np.ndarray, x: np.ndarray, level: float) -> float:
    """When ``x`` reached ``level`` within the last step (linear interpolation), never
    outside it: where the last step does not bracket the level (a quantity that is the
    larger of two, as a balloon in rings' release), its end. An extrapolated time fell in
    the recoil after release, and the trajectory's row there contradicted the summary."""
    (t0, t1), (x0, x1) = t[-2:], x[-2:]
    if x1 == x0:
        return float(t1)
    return float(min(max(t0 + (level - x0) / (x1 - x0) * (t1 - t0), t0), t1))


def first_crossing_time(t: np.ndarray, x: np.ndarray, level: float) -> float:
    """When ``x`` first reached ``level`` (linear between samples), or NaN if it never did."""
    above = np.nonzero(x >= level)[0]
    if not len(above):
        return float("nan")
    i = int(above[0])
    return float(t[0]) if i == 0 else float(np.interp(level, x[i - 1:i + 1], t[i - 1:i + 1]))
