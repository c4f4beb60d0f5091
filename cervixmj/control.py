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
    """Half the desired diameter rate (endnote b), ramped in. ``p`` needs only
    ``target_dilation_rate_cm_per_h`` and ``rate_ramp_s``: a batch passes them as arrays."""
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


def _shut(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Where a finite bracket [lo, hi] has closed to rounding."""
    finite = np.isfinite(lo) & np.isfinite(hi)
    return finite & (np.where(finite, hi - lo, np.inf) <= 1e-12 * (1.0 + np.abs(np.where(finite, hi, 0.0))))


class ImplicitLaw:
    """Evaluates the law at the *end* of each step: e = max(r(e) - r_d, 0) with r(e) the rates
    the step produces when the springs are set from e; one e per controlled arm, for each of
    ``nsim`` inductions stepped together.

    Why: the cervix is so overdamped that the opening speed follows the spring torque within
    one step, so K = G e with e measured at the start of the step is a discrete loop with a
    gain in the thousands per step and never settles (PHYSICS-NOTES §4;
    tests/test_controller.py shows it). Solving for the consistent e is a root of
    g(e) = r(e) - r_d - e, a decreasing map; ``probe(e, ids)`` re-runs the step of the
    inductions ``ids`` from their saved state and returns every induction's rates. Arms
    pushed by one balloon are coupled, so this is Newton's method with a Broyden-updated
    Jacobian (the secant method for one arm), carried over from step to step and re-measured
    by finite differences only when it stops converging. The first guess extrapolates the
    last two solutions. Arms whose spring would go negative are clamped at zero (the active
    set), exactly as the paper's law. Every induction iterates on its own data alone, so a
    batch gives each the same numbers as a batch of one.

    ``tol_cm_per_h`` bounds |g| of the accepted step: the rate then obeys the law to within
    that, so K is off by at most gain x tol (1e-6 cm/h: 2e-5 N m/rad for the pin gain).
    """

    def __init__(self, n: int, nsim: int = 1, tol_cm_per_h: float = 1e-6, max_iter: int = 100,
                 refresh_after: int = 4):
        self.n, self.nsim = n, nsim
        self.e = np.zeros((nsim, n))  # last solutions
        self.e_before = np.zeros((nsim, n))  # the ones before, for the extrapolated guess
        self.jac = np.tile(-np.eye(n), (nsim, 1, 1))  # dg/de per induction
        self.have_jac = np.full(nsim, n == 1)  # one arm: start the secant from slope -1
        self.tol = tol_cm_per_h
        self.max_iter = max_iter
        self.refresh_after = refresh_after
        self.probes = 0
        self.discontinuities = np.zeros(nsim, dtype=int)  # steps accepted at a jump of g

    def _residual(self, probe, e: np.ndarray, ids: np.ndarray, desired) -> np.ndarray:
        self.probes += 1
        return probe(e, ids) - desired - e

    def _measure_jacobian(self, probe, e, g, ids, desired) -> None:
        for j in range(self.n):
            de = np.zeros_like(e)
            de[:, j] = 1e-6 + 1e-4 * e[:, j]
            gj = self._residual(probe, e + de, ids, desired)
            self.jac[ids, :, j] = (gj[ids] - g[ids]) / de[ids, j, None]
        self.have_jac[ids] = True

    def solve(self, probe, desired_cm_per_h, ids: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """(e, failed) for the inductions ``ids`` (default: all); on return the last probe of
        each of them was made with its e. ``failed`` marks those that did not converge.

        With one e per induction, g is decreasing in it, so every evaluation also brackets
        the root: a step that would leave the bracket bisects it instead. When the mechanics
        jump within the step (a contact starting or ending), g jumps across zero and has no
        root; the bracket then closes on the jump, and the stiffer side (g < 0: the rate does
        not exceed the law's) is taken and counted in ``discontinuities``. With several
        coupled arms a per-arm bracket is not valid (each arm's root moves with the others'
        springs), so those steps are plain Newton-Broyden.
        """
        ids = np.ones(self.nsim, dtype=bool) if ids is None else ids.copy()
        desired = np.broadcast_to(np.asarray(desired_cm_per_h, dtype=float).reshape(-1, 1),
                                  (self.nsim, self.n)) if np.ndim(desired_cm_per_h) else desired_cm_per_h
        if self.nsim == 1 and self.n == 1:
            return self._solve_one(probe, float(np.asarray(desired).ravel()[0]))
        lo = np.full((self.nsim, self.n), -np.inf)  # largest e seen with g > 0
        hi = np.full((self.nsim, self.n), np.inf)  # smallest e seen with g < 0

        use_bracket = self.n == 1

        def bracket(e: np.ndarray, g: np.ndarray, rows: np.ndarray) -> None:
            if not use_bracket:
                return
            lo[rows] = np.where(g[rows] > 0.0, np.maximum(lo[rows], e[rows]), lo[rows])
            hi[rows] = np.where(g[rows] < 0.0, np.minimum(hi[rows], e[rows]), hi[rows])
            stale = lo > hi  # coupled arms moved the other components' roots: start afresh
            lo[stale], hi[stale] = -np.inf, np.inf

        e = np.maximum(2.0 * self.e - self.e_before, 0.0)
        g = self._residual(probe, e, ids, desired)
        bracket(e, g, ids)
        active = ids
        for it in range(self.max_iter):
            clamped = (e == 0.0) & (g < 0.0)
            small = np.abs(g) <= self.tol
            if use_bracket:
                closed = _shut(lo, hi) & (e == hi)
                finished = active & (small | clamped | closed).all(axis=1)
                self.discontinuities[finished & (closed & ~small).any(axis=1)] += 1
            else:
                finished = active & (small | clamped).all(axis=1)
            active = active & ~finished
            if not active.any():
                break
            refresh = active & (~self.have_jac | bool(it and it % self.refresh_after == 0))
            if refresh.any():
                self._measure_jacobian(probe, e, g, refresh, desired)
                # the state must end on a real step at e for the inductions just probed
                g[refresh] = self._residual(probe, e, refresh, desired)[refresh]
            # Newton step on the free arms: clamped arms get identity rows and no step.
            jac = self.jac[active].copy()
            rhs = -g[active]
            fixed = clamped[active]
            jac[fixed] = 0.0
            jac.transpose(0, 2, 1)[fixed] = 0.0
            jac[fixed, np.nonzero(fixed)[1]] = 1.0
            rhs[fixed] = 0.0
            e_new = e.copy()
            step = np.maximum(e[active] + np.linalg.solve(jac, rhs[..., None])[..., 0], 0.0)
            if use_bracket:  # keep the step inside the bracket; on a closed one, take its top
                a_lo, a_hi = lo[active], hi[active]
                both = np.isfinite(a_lo) & np.isfinite(a_hi)
                outside = both & ~((step > a_lo) & (step < a_hi))
                middle = 0.5 * (np.where(both, a_lo, 0.0) + np.where(both, a_hi, 0.0))
                step = np.where(_shut(a_lo, a_hi) & ~fixed, a_hi, np.where(outside, middle, step))
            e_new[active] = step
            g_new = g.copy()
            g_new[active] = self._residual(probe, e_new, active, desired)[active]
            bracket(e_new, g_new, active)
            de, dg = (e_new - e)[active], (g_new - g)[active]
            dede = np.einsum("si,si->s", de, de)
            moved = dede > 1e-30
            if moved.any():  # Broyden's rank-one update (the secant for one arm)
                old = self.jac[active][moved]
                upd = old + np.einsum("si,sj->sij", dg[moved] - np.einsum("sij,sj->si", old, de[moved]),
                                      de[moved]) / dede[moved, None, None]
                keep = (np.diagonal(upd, axis1=1, axis2=2) < 0.0).all(axis=1)  # g decreases in e
                rows = np.nonzero(active)[0][moved][keep]
                self.jac[rows] = upd[keep]
            e, g = e_new, g_new
        done = ids & ~active
        self.e_before[done], self.e[done] = self.e[done], e[done]
        return e, active

    def _solve_one(self, probe, desired: float) -> tuple[np.ndarray, np.ndarray]:
        """The same iteration for a single arm of a single induction in plain floats: Broyden
        in 1-D is the secant method, safeguarded by the same bracket; without numpy's
        per-call overhead the quarter model runs 25 % faster."""
        ids = np.ones(1, dtype=bool)
        slope = self.jac[0, 0, 0]
        lo, hi = -math.inf, math.inf
        e = max(2.0 * self.e[0, 0] - self.e_before[0, 0], 0.0)
        arg = np.array([[e]])
        g = probe(arg, ids)[0, 0] - desired - e
        self.probes += 1
        for _ in range(self.max_iter):
            if g > 0.0:
                lo = max(lo, e)
            elif g < 0.0:
                hi = min(hi, e)
            closed = hi - lo <= 1e-12 * (1.0 + abs(hi)) and e == hi
            if abs(g) <= self.tol or (e == 0.0 and g < 0.0) or closed:
                self.discontinuities[0] += abs(g) > self.tol and closed
                self.jac[0, 0, 0] = slope
                self.e_before, self.e = self.e, arg
                return arg, np.zeros(1, dtype=bool)
            e_new = max(e - g / slope, 0.0)
            if math.isfinite(lo) and math.isfinite(hi):
                if hi - lo <= 1e-12 * (1.0 + abs(hi)):
                    e_new = hi
                elif not lo < e_new < hi:
                    e_new = 0.5 * (lo + hi)
            arg = np.array([[e_new]])
            g_new = probe(arg, ids)[0, 0] - desired - e_new
            self.probes += 1
            if e_new != e and (g_new - g) / (e_new - e) < 0.0:
                slope = (g_new - g) / (e_new - e)
            e, g = e_new, g_new
        return arg, np.ones(1, dtype=bool)
