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
    the step produces when the springs are set from e (one e per controlled arm).

    Why: the cervix is so overdamped that the opening speed follows the spring torque within
    one step, so K = G e with e measured at the start of the step is a discrete loop with a
    gain in the thousands per step and never settles (PHYSICS-NOTES §4;
    tests/test_controller.py shows it). Solving for the consistent e is a root of
    g(e) = r(e) - r_d - e, a decreasing map; ``probe(e)`` re-runs the step from the saved
    state. Arms pushed by one balloon are coupled, so this is Newton's method with a
    Broyden-updated Jacobian (the secant method for one arm), carried over from step to step
    and re-measured by finite differences only when it stops converging. The first guess
    extrapolates the last two solutions. Arms whose spring would go negative are clamped at
    zero (the active set), exactly as the paper's law.

    ``tol_cm_per_h`` bounds |g| of the accepted step: the rate then obeys the law to within
    that, so K is off by at most gain x tol (1e-6 cm/h: 2e-5 N m/rad for the pin gain).
    """

    def __init__(self, n: int, tol_cm_per_h: float = 1e-6, max_iter: int = 40,
                 refresh_after: int = 4):
        self.n = n
        self.e = np.zeros(n)  # last solution
        self.e_before = np.zeros(n)  # the one before, for the extrapolated guess
        self.jac = -np.eye(n) if n == 1 else None  # dg/de; None: measure it
        self.tol = tol_cm_per_h
        self.max_iter = max_iter
        self.refresh_after = refresh_after
        self.probes = 0

    def _residual(self, probe, e: np.ndarray, desired) -> np.ndarray:
        self.probes += 1
        return probe(e) - desired - e

    def _measure_jacobian(self, probe, e: np.ndarray, g: np.ndarray, desired) -> np.ndarray:
        jac = np.empty((self.n, self.n))
        for j in range(self.n):
            de = np.zeros(self.n)
            de[j] = 1e-6 + 1e-4 * e[j]
            jac[:, j] = (self._residual(probe, e + de, desired) - g) / de[j]
        return jac

    def solve(self, probe, desired_cm_per_h: float | np.ndarray) -> np.ndarray:
        """Find e for this step; on return the last ``probe`` call was made with it."""
        if self.n == 1:
            return self._solve_one(probe, desired_cm_per_h)
        e = np.maximum(2.0 * self.e - self.e_before, 0.0)
        g = self._residual(probe, e, desired_cm_per_h)
        for it in range(self.max_iter):
            clamped = (e == 0.0) & (g < 0.0)
            if ((np.abs(g) <= self.tol) | clamped).all():
                self.e_before, self.e = self.e, e
                return e
            if self.jac is None or (it and it % self.refresh_after == 0):
                self.jac = self._measure_jacobian(probe, e, g, desired_cm_per_h)
                self._residual(probe, e, desired_cm_per_h)  # the data must end on a real step
            free = ~clamped
            step = np.zeros(self.n)
            if self.n == 1:
                step[free] = -g[free] / self.jac[0, 0]
            else:
                step[free] = np.linalg.solve(self.jac[np.ix_(free, free)], -g[free])
            e_new = np.maximum(e + step, 0.0)
            g_new = self._residual(probe, e_new, desired_cm_per_h)
            de, dg = e_new - e, g_new - g
            if de @ de > 1e-30:  # Broyden's rank-one update (the secant for one arm)
                jac = self.jac + np.outer(dg - self.jac @ de, de) / (de @ de)
                if np.all(np.diag(jac) < 0.0):  # g decreases in each e: keep it so
                    self.jac = jac
            e, g = e_new, g_new
        raise RuntimeError(
            f"controller did not converge: rate error residual {np.abs(g).max():.3g} cm/h")

    def _solve_one(self, probe, desired: float) -> np.ndarray:
        """The same iteration for a single arm in plain floats: Broyden in 1-D is the secant
        method, and without numpy's per-call overhead the quarter model runs 25 % faster."""
        slope = self.jac[0, 0]
        e = max(2.0 * self.e[0] - self.e_before[0], 0.0)
        arg = np.array([e])
        g = probe(arg)[0] - desired - e
        self.probes += 1
        for _ in range(self.max_iter):
            if abs(g) <= self.tol or (e == 0.0 and g < 0.0):
                self.jac[0, 0] = slope
                self.e_before, self.e = self.e, arg
                return arg
            e_new = max(e - g / slope, 0.0)
            arg = np.array([e_new])
            g_new = probe(arg)[0] - desired - e_new
            self.probes += 1
            if e_new != e and (g_new - g) / (e_new - e) < 0.0:
                slope = (g_new - g) / (e_new - e)
            e, g = e_new, g_new
        raise RuntimeError(f"controller did not converge: rate error residual {abs(g):.3g} cm/h")
