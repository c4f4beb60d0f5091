"""The paper's law: K1 = pin_gain e, K2 = slide_gain e, e = max(measured - desired, 0).

e is the radius dilation-rate error in cm/h (docs/physics.md §3), clamped at zero because a
softening spring cannot push. It is evaluated *implicitly*, with the rate at the end of the
step (docs/physics.md §4, docs/numerics.md): :class:`ImplicitLaw` solves for the consistent
e of every induction at once. With ``controller = "shared"`` one e acts on all arms, on
their mean rate; with ``per_arm`` (default) each arm has its own.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from cervixmj import control
from cervixmj.laws.base import LawRun, Probe, TissueLaw
from cervixmj.parameter import Bounds, param

if TYPE_CHECKING:
    from cervixmj.params import Params


def _shut(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Where a finite bracket [lo, hi] has closed to rounding."""
    finite = np.isfinite(lo) & np.isfinite(hi)
    return finite & (np.where(finite, hi - lo, np.inf) <= 1e-12 * (1.0 + np.abs(np.where(finite, hi, 0.0))))


def _newton_step(jac: np.ndarray, e: np.ndarray, g: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """The next e of each induction (rows) from Newton on its free arms: the clamped arms
    (``fixed``) get identity rows and no step; e stays >= 0."""
    jac, rhs = jac.copy(), -g
    if fixed.any():
        jac[fixed] = 0.0
        jac.transpose(0, 2, 1)[fixed] = 0.0
        jac[fixed, np.nonzero(fixed)[1]] = 1.0
        rhs[fixed] = 0.0
    return np.maximum(e + np.linalg.solve(jac, rhs[..., None])[..., 0], 0.0)


def _broyden(jac: np.ndarray, de: np.ndarray, dg: np.ndarray, dede: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Broyden's rank-one update of each induction's Jacobian, and whether to keep it (while
    it says g decreases in each e)."""
    upd = jac + np.einsum("si,sj->sij", dg - np.einsum("sij,sj->si", jac, de), de) / dede[:, None, None]
    return upd, (np.diagonal(upd, axis1=1, axis2=2) < 0.0).all(axis=1)


class ImplicitLaw:
    """Evaluates the law at the *end* of each step: e = max(r(e) - r_d, 0) with r(e) the rates
    the step produces when the springs are set from e; one e per controlled arm, for each of
    ``nsim`` inductions stepped together.

    Why: the cervix is so overdamped that the opening speed follows the spring torque within
    one step, so K = G e with e measured at the start of the step is a discrete loop with a
    gain in the thousands per step and never settles (docs/physics.md §4;
    tests/test_controller.py shows it). Solving for the consistent e is a root of
    g(e) = r(e) - r_d - e, a decreasing map; ``probe(e, ids)`` re-runs the step of the
    inductions ``ids`` from their saved state and returns every induction's rates. Arms
    pushed by one balloon are coupled, so this is Newton's method with a Broyden-updated
    Jacobian (the secant method for one arm), carried over from step to step and re-measured
    by finite differences every ``refresh_after`` iterations. The first guess extrapolates
    the last two solutions. Arms whose spring would go negative are clamped at zero (the
    active set), exactly as the paper's law. Every induction iterates on its own data alone,
    so a batch gives each the same numbers as a batch of one.

    ``tol_cm_per_h`` bounds |g| of the accepted step: the rate then obeys the law to within
    that, so K is off by at most gain x tol (1e-6 cm/h: 2e-5 N m/rad for the pin gain).
    """

    #: one induction alone: one e in plain floats, coupled arms without the batch's masks
    #: (the same iteration, bit for bit; benchmarks/bench_law.py)
    scalar_path = True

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
        if self.scalar_path and self.nsim == 1 and self.n == 1:
            return self._solve_one(probe, float(np.asarray(desired_cm_per_h).ravel()[0]))
        if self.scalar_path and self.nsim == 1 and (ids is None or ids.all()):
            return self._solve_arms(probe, np.asarray(desired_cm_per_h, dtype=float).reshape(-1, 1))
        ids = np.ones(self.nsim, dtype=bool) if ids is None else ids.copy()
        desired = np.asarray(desired_cm_per_h, dtype=float).reshape(-1, 1)  # broadcasts over arms
        lo = np.full((self.nsim, self.n), -np.inf)  # largest e seen with g > 0
        hi = np.full((self.nsim, self.n), np.inf)  # smallest e seen with g < 0
        one = self.n == 1  # one e per induction: secant steps and a valid bracket

        def bracket(e: np.ndarray, g: np.ndarray, rows: np.ndarray) -> None:
            if not one:
                return
            lo[rows] = np.where(g[rows] > 0.0, np.maximum(lo[rows], e[rows]), lo[rows])
            hi[rows] = np.where(g[rows] < 0.0, np.minimum(hi[rows], e[rows]), hi[rows])

        e = np.maximum(2.0 * self.e - self.e_before, 0.0)
        g = self._residual(probe, e, ids, desired)
        bracket(e, g, ids)
        active = ids
        for it in range(self.max_iter):
            clamped = (e == 0.0) & (g < 0.0)
            small = np.abs(g) <= self.tol
            if one:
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
            e_new = e.copy()
            if one:  # the secant step, written as the scalar path writes it
                step = np.maximum(e[active] - g[active] / self.jac[active][:, :, 0], 0.0)
                a_lo, a_hi = lo[active], hi[active]
                both = np.isfinite(a_lo) & np.isfinite(a_hi)
                outside = both & ~((step > a_lo) & (step < a_hi))
                middle = 0.5 * (np.where(both, a_lo, 0.0) + np.where(both, a_hi, 0.0))
                step = np.where(_shut(a_lo, a_hi), a_hi, np.where(outside, middle, step))
            else:
                step = _newton_step(self.jac[active], e[active], g[active], clamped[active])
            e_new[active] = step
            g_new = g.copy()
            g_new[active] = self._residual(probe, e_new, active, desired)[active]
            bracket(e_new, g_new, active)
            de, dg = (e_new - e)[active], (g_new - g)[active]
            rows = np.nonzero(active)[0]
            if one:  # the secant slope, kept while it says g decreases
                moved = de[:, 0] != 0.0
                slope = dg[moved, 0] / de[moved, 0]
                keep = slope < 0.0
                self.jac[rows[moved][keep], 0, 0] = slope[keep]
            else:  # Broyden's rank-one update
                dede = np.einsum("si,si->s", de, de)
                moved = dede > 1e-30
                if moved.any():
                    upd, keep = _broyden(self.jac[active][moved], de[moved], dg[moved], dede[moved])
                    self.jac[rows[moved][keep]] = upd[keep]
            e, g = e_new, g_new
        done = ids & ~active
        self.e_before[done], self.e[done] = self.e[done], e[done]
        return e, active

    def _solve_arms(self, probe, desired: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The coupled arms' Newton-Broyden for one induction, as :meth:`solve` runs it when
        every mask is one True: the same operations on the same (1, n) arrays, in the same
        order (so the same numbers to the bit), without the masks' bookkeeping, which was
        most of a full-model step's law time."""
        ids = np.ones(1, dtype=bool)
        e = np.maximum(2.0 * self.e - self.e_before, 0.0)
        g = self._residual(probe, e, ids, desired)
        for it in range(self.max_iter):
            clamped = (e == 0.0) & (g < 0.0)
            if ((np.abs(g) <= self.tol) | clamped).all():
                self.e_before[...], self.e[...] = self.e, e
                return e, np.zeros(1, dtype=bool)
            if not self.have_jac[0] or (it and it % self.refresh_after == 0):
                self._measure_jacobian(probe, e, g, ids, desired)
                g = self._residual(probe, e, ids, desired)
            e_new = _newton_step(self.jac, e, g, clamped)
            g_new = self._residual(probe, e_new, ids, desired)
            de, dg = e_new - e, g_new - g
            dede = np.einsum("si,si->s", de, de)
            if dede[0] > 1e-30:
                upd, keep = _broyden(self.jac, de, dg, dede)
                if keep[0]:
                    self.jac = upd
            e, g = e_new, g_new
        return e, np.ones(1, dtype=bool)

    def _solve_one(self, probe, desired: float) -> tuple[np.ndarray, np.ndarray]:
        """The same iteration for one e of one induction in plain floats (the quarter model
        and shared controllers run alone): the secant method, safeguarded by the same
        bracket and re-measured as often; benchmarks/bench_law.py measures what it saves."""
        ids = np.ones(1, dtype=bool)
        slope = float(self.jac[0, 0, 0])
        lo, hi = -math.inf, math.inf

        def residual(e: float) -> tuple[np.ndarray, float]:
            self.probes += 1
            arg = np.array([[e]])
            return arg, float(probe(arg, ids)[0, 0]) - desired - e

        e = max(2.0 * float(self.e[0, 0]) - float(self.e_before[0, 0]), 0.0)
        arg, g = residual(e)
        for it in range(self.max_iter):
            if g > 0.0:
                lo = max(lo, e)
            elif g < 0.0:
                hi = min(hi, e)
            shut = math.isfinite(lo) and math.isfinite(hi) and hi - lo <= 1e-12 * (1.0 + abs(hi))
            closed = shut and e == hi
            if abs(g) <= self.tol or (e == 0.0 and g < 0.0) or closed:
                self.discontinuities[0] += abs(g) > self.tol and closed
                self.jac[0, 0, 0] = slope
                self.e_before, self.e = self.e, arg
                return arg, np.zeros(1, dtype=bool)
            if it and it % self.refresh_after == 0:
                de = 1e-6 + 1e-4 * e
                _, gj = residual(e + de)
                slope = (gj - g) / de
                arg, g = residual(e)
            e_new = max(e - g / slope, 0.0)
            if math.isfinite(lo) and math.isfinite(hi):
                if shut:
                    e_new = hi
                elif not lo < e_new < hi:
                    e_new = 0.5 * (lo + hi)
            arg, g_new = residual(e_new)
            if e_new != e and (g_new - g) / (e_new - e) < 0.0:
                slope = (g_new - g) / (e_new - e)
            e, g = e_new, g_new
        return arg, np.ones(1, dtype=bool)


class _Run(LawRun):
    def __init__(self, params: Sequence[Params], scenario: str, n_arms: int):
        super().__init__(len(params))
        c1, c2 = control.controlled(scenario)
        self.gains = np.array([[p.pin_gain if c1 else 0.0, p.slide_gain if c2 else 0.0]
                               for p in params])
        self._gains = self.gains[:, None, :]
        self.n_arms = n_arms
        self.shared = params[0].controller == "shared"
        self.solver = ImplicitLaw(1 if self.shared or n_arms == 1 else n_arms, nsim=self.nsim)
        self.discontinuities = self.solver.discontinuities
        self.set_points = control.stacked(params, "target_dilation_rate_cm_per_h", "rate_ramp_s")

    def desired_cm_per_h(self, t_s: np.ndarray) -> np.ndarray:
        return control.desired_radius_rate_cm_per_h(self.set_points, t_s)

    _MEMORY = ("e", "e_before", "jac", "have_jac", "discontinuities")

    def snapshot(self) -> object:
        return [getattr(self.solver, name).copy() for name in self._MEMORY]

    def restore(self, snapshot: object, ids: np.ndarray) -> None:
        for name, saved in zip(self._MEMORY, snapshot):  # type: ignore[call-overload]
            getattr(self.solver, name)[ids] = saved[ids]

    def retry(self, snapshot: object, ids: np.ndarray) -> None:
        """The history as before the step, but the first guess (2 e - e_before) is the e the
        coarser try found, and its Jacobian is kept: each finer try then needs a few probes
        instead of a whole solve (a probe of a split step costs all its substeps)."""
        found = self.solver.e.copy()
        for name, saved in zip(self._MEMORY, snapshot):  # type: ignore[call-overload]
            if name not in ("jac", "have_jac"):
                getattr(self.solver, name)[ids] = saved[ids]
        self.solver.e_before[ids] = 2.0 * self.solver.e[ids] - found[ids]

    def springs_from(self, e: np.ndarray) -> np.ndarray:
        """K (nsim x n_arms x 2) from the law's e (nsim x 1 for a shared law)."""
        k = e[:, :, None] * self._gains
        return k if e.shape[1] == self.n_arms else np.repeat(k, self.n_arms, axis=1)

    def springs(self, t_s: np.ndarray, desired: np.ndarray, probe: Probe, ids: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        def rates(e: np.ndarray, rows: np.ndarray) -> np.ndarray:
            r = probe(self.springs_from(e), rows)
            return r.mean(axis=1, keepdims=True) if self.shared else r

        e, failed = self.solver.solve(rates, desired, ids)
        if failed.any() and self.solver.n > 1:
            e, failed = self._shared_fallback(probe, desired, e, failed)
        return self.springs_from(e), failed

    def _shared_fallback(self, probe: Probe, desired: np.ndarray, e: np.ndarray, failed: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
        """Where coupled arms found no consistent e (a contact starting or ending inside the
        step makes their rates jump, and Newton-Broyden has no bracket), solve this one step
        with one e shared by the arms on their mean rate: the bracketed 1-D law, which takes
        the stiff side of a jump. Counted in ``discontinuities``."""
        shared = ImplicitLaw(1, nsim=self.nsim)
        shared.e[:, 0] = self.solver.e.mean(axis=1)
        shared.e_before[:, 0] = self.solver.e_before.mean(axis=1)
        def mean_rate(x: np.ndarray, rows: np.ndarray) -> np.ndarray:
            return probe(self.springs_from(x), rows).mean(axis=1, keepdims=True)

        e1, still = shared.solve(mean_rate, desired, failed)
        solved = failed & ~still
        e = e.copy()
        e[solved] = e1[solved]
        self.solver.e_before[solved] = self.solver.e[solved]
        self.solver.e[solved] = e1[solved]
        self.discontinuities[solved] += 1
        return e, still


class RateFeedback(TissueLaw):
    name = "rate_feedback"
    compressible = True
    parameters = (
        param("controller", "per_arm", "", "rate_feedback: per_arm, each arm holds its own "
              "radius rate; shared, one law on the mean of the arms' rates",
              Bounds(choices=("per_arm", "shared")), owner="rate_feedback"),
    )

    def structure(self, p: Params) -> tuple:
        return (p.controller,)

    def start(self, params: Sequence[Params], scenario: str, n_arms: int) -> LawRun:
        return _Run(params, scenario, n_arms)


LAW = RateFeedback()
