"""How far an accelerated run departs from its clinical twin, in normalised time.

Both runs are put on u = t / (their window: max_time_h), and compared where both still run.
Dilation and effacement: the largest |accelerated - clinical| over u, as a percentage of
the clinical run's largest value. Peak K: the largest K1 (K2) of any arm while the ramps
build up (u below the longer ramp, where Smith 2013's peaks lie, docs/physics.md §6), as a
percentage of the clinical one. ``worst`` is the largest of those; the end time and the
whole run's peak K are reported beside it (docs/phantom.md says why they are not in it).
"""

from __future__ import annotations

import numpy as np

from cervixmj import control
from cervixmj.trajectory import Trajectory

CRITERIA = ("dilation", "effacement", "peak_k")


def _window_s(traj: Trajectory) -> float:
    return traj.params.max_time_h * 3600.0


def spring_columns(traj: Trajectory, spring: str) -> list[np.ndarray]:
    """Every arm's K1 (``spring`` = "k1") or K2 ("k2") column."""
    base = {"k1": "k1_Nm_per_rad", "k2": "k2_N_per_m"}[spring]
    arms = sorted(name for name in traj.columns if name.startswith(base + "_arm"))
    return [traj[name] for name in arms] or [traj[base]]


def ramp_peak(traj: Trajectory, spring: str) -> float:
    """The largest K of any arm while the traction and the desired rate ramp in (every
    sample; exact when the run is sampled at every step)."""
    p = traj.params
    inside = traj["time_s"] <= max(p.traction_ramp_s, p.rate_ramp_s) * (1.0 + 1e-9)
    return float(max(column[inside].max() for column in spring_columns(traj, spring)))


def _pct(a: float, b: float) -> float:
    return 100.0 * abs(a - b) / abs(b) if b != 0.0 else (0.0 if a == 0.0 else float("inf"))


def departure_pct(accelerated: Trajectory, clinical: Trajectory) -> dict[str, float]:
    """The departures (percent) named in the module's docstring, and ``worst``."""
    u_a = accelerated["time_s"] / _window_s(accelerated)
    u_c = clinical["time_s"] / _window_s(clinical)
    overlap = u_c <= min(u_a[-1], u_c[-1])
    out: dict[str, float] = {}
    for name in ("dilation", "effacement"):
        c = clinical[f"{name}_cm"]
        a = np.interp(u_c[overlap], u_a, accelerated[f"{name}_cm"])
        out[name] = float(100.0 * np.abs(a - c[overlap]).max() / np.abs(c).max())
    springs = [s for s, on in zip(("k1", "k2"), control.controlled(clinical.scenario)) if on]
    for s in springs:
        out[f"peak_{s}"] = _pct(ramp_peak(accelerated, s), ramp_peak(clinical, s))
    out["peak_k"] = max(out[f"peak_{s}"] for s in springs)
    out["worst"] = max(out[name] for name in CRITERIA)
    out["end_time"] = _pct(u_a[-1], u_c[-1])
    for s in springs:
        key = f"max_{s}_" + ("Nm_per_rad" if s == "k1" else "N_per_m")
        out[f"peak_{s}_whole_run"] = _pct(accelerated.summary[key], clinical.summary[key])
    return out
