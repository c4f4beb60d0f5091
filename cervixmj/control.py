"""The paper's feedback law and its two input ramps, shared by the engine and the reference.

K1 = pin_gain * e, K2 = slide_gain * e, with e the radius dilation-rate error in cm/h
(measured minus desired, PHYSICS-NOTES §3), clamped at zero because a softening spring
cannot push. The scenario picks which springs are controlled; the other stays at zero.
"""

from __future__ import annotations

import math

import numpy as np

from cervixmj.params import Params

SCENARIOS = ("pin", "slide", "both")
M_PER_S_TO_CM_PER_H = 100.0 * 3600.0


def ramp(t_s: float | np.ndarray, duration_s: float) -> float | np.ndarray:
    """Half-cosine ramp 0 -> 1 over ``duration_s``: smooth (C1) at both ends, as in Fig. 3."""
    if isinstance(t_s, float | int):  # the simulation loop's scalar path, without numpy
        x = min(max(t_s / duration_s, 0.0), 1.0)
        return 0.5 * (1.0 - math.cos(math.pi * x))
    x = np.clip(np.asarray(t_s, dtype=float) / duration_s, 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(math.pi * x))


def desired_radius_rate_cm_per_h(p: Params, t_s: float | np.ndarray) -> float | np.ndarray:
    """Half the desired diameter rate (endnote b), ramped in."""
    return 0.5 * p.target_dilation_rate_cm_per_h * ramp(t_s, p.rate_ramp_s)


def arm_traction_N(p: Params, t_s: float | np.ndarray) -> float | np.ndarray:
    """Traction carried by one quarter arm, ramped in."""
    return p.arm_traction_N * ramp(t_s, p.traction_ramp_s)


def gains(p: Params, scenario: str) -> tuple[float, float]:
    """(pin gain, slide gain) for a scenario; the uncontrolled spring's gain is zero."""
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario {scenario!r}: must be one of {', '.join(SCENARIOS)}")
    return (p.pin_gain if scenario in ("pin", "both") else 0.0,
            p.slide_gain if scenario in ("slide", "both") else 0.0)


def spring_constants(g1: float, g2: float, rate_error_cm_per_h: float) -> tuple[float, float]:
    """(K1 [N m/rad], K2 [N/m]) for a radius-rate error in cm/h."""
    e = max(rate_error_cm_per_h, 0.0)
    return g1 * e, g2 * e


class ImplicitLaw:
    """Evaluates the law at the *end* of each step: e = max(r(e) - r_d, 0) with r(e) the rates
    the step produces when the springs are set from e.

    Why: the cervix is so overdamped that the opening speed follows the spring torque within
    one step, so K = G e with e measured at the start of the step is a discrete loop with a
    gain in the thousands per step and diverges (PHYSICS-NOTES §4; tests/test_controller.py
    shows it). Solving for the consistent e is a root per arm of g(e) = r(e) - r_d - e,
    decreasing in e; ``probe(e)`` re-runs the step from the saved state. The first guess
    extrapolates the last two solutions; then a secant iteration (diagonal across arms), with
    the slope carried over from the previous step, converges in one or two probes.

    ``tol_cm_per_h`` bounds |g| of the accepted step: the rate then obeys the law to within
    that, so K is off by at most gain x tol (1e-6 cm/h: 2e-5 N m/rad for the pin gain).
    """

    def __init__(self, n: int, tol_cm_per_h: float = 1e-6, max_iter: int = 30):
        self.e = np.zeros(n)  # last solution
        self.e_before = np.zeros(n)  # the one before, for the extrapolated guess
        self.slope = np.full(n, -1.0)  # dg/de from the last secant, per arm (always < 0)
        self.tol = tol_cm_per_h
        self.max_iter = max_iter
        self.probes = 0

    def solve(self, probe, desired_cm_per_h: float | np.ndarray) -> np.ndarray:
        """Find e for this step; on return the last ``probe`` call was made with it."""
        e = np.maximum(2.0 * self.e - self.e_before, 0.0)
        g = probe(e) - desired_cm_per_h - e
        self.probes += 1
        for _ in range(self.max_iter):
            if ((np.abs(g) <= self.tol) | ((e == 0.0) & (g < 0.0))).all():
                self.e_before, self.e = self.e, e
                return e
            e_new = np.maximum(e - g / self.slope, 0.0)
            g_new = probe(e_new) - desired_cm_per_h - e_new
            self.probes += 1
            de = e_new - e
            with np.errstate(divide="ignore", invalid="ignore"):
                secant = (g_new - g) / de
            # Keep the old slope where the secant is undefined or has the wrong sign.
            self.slope = np.where((np.abs(de) > 1e-12 * (1.0 + e)) & (secant < 0.0),
                                  secant, self.slope)
            e, g = e_new, g_new
        raise RuntimeError(
            f"controller did not converge: rate error residual {np.abs(g).max():.3g} cm/h")
