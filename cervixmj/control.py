"""The inputs every induction shares: the half-cosine ramps and the scenario's springs.

The traction and the desired dilation rate ramp in over the first half hour (Fig. 3); the
scenario (pin, slide, both) says which springs a tissue law may set, the other stays at
zero. Tissue laws (cervixmj/laws/) and the simulation loop read these; the reference solver
(reference.py) writes its own, so that it can judge them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from types import SimpleNamespace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from cervixmj.params import Params

SCENARIOS = ("pin", "slide", "both")
M_PER_S_TO_CM_PER_H = 100.0 * 3600.0


def stacked(params: Sequence[Params], *names: str) -> SimpleNamespace:
    """The named parameters as arrays across inductions, read by the functions below in
    place of one Params: a batch evaluates its ramps in one call."""
    return SimpleNamespace(**{n: np.array([getattr(p, n) for p in params]) for n in names})


def ramp(t_s: float | np.ndarray, duration_s: float | np.ndarray) -> float | np.ndarray:
    """Half-cosine ramp 0 -> 1 over ``duration_s``: smooth (C1) at both ends, as in Fig. 3.
    Floats in, a float out, by the same arithmetic (numpy's cos is libm's to the bit here,
    tests/test_laws.py): one induction's law reads it every step."""
    if isinstance(t_s, float) and isinstance(duration_s, float) and duration_s > 0.0:
        x = min(max(t_s / duration_s, 0.0), 1.0)
        return 0.5 * (1.0 - math.cos(math.pi * x))
    x = np.minimum(np.maximum(np.divide(t_s, duration_s), 0.0), 1.0)
    return 0.5 * (1.0 - np.cos(math.pi * x))


def desired_radius_rate_cm_per_h(p: Params, t_s: float | np.ndarray) -> float | np.ndarray:
    """Half the desired diameter rate (endnote b), ramped in. ``p`` needs only
    ``target_dilation_rate_cm_per_h`` and ``rate_ramp_s``: a batch passes them as arrays."""
    return 0.5 * p.target_dilation_rate_cm_per_h * ramp(t_s, p.rate_ramp_s)


def traction_N(p: Params, t_s: float | np.ndarray) -> float | np.ndarray:
    """The whole catheter traction, ramped in (``p`` may hold arrays, as above)."""
    return p.traction_total_N * ramp(t_s, p.traction_ramp_s)


def controlled(scenario: str) -> tuple[bool, bool]:
    """(K1 controlled, K2 controlled) in a scenario."""
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario {scenario!r}: must be one of {', '.join(SCENARIOS)}")
    return scenario in ("pin", "both"), scenario in ("slide", "both")
