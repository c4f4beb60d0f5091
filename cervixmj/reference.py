"""Independent reference: the quarter model reduced to one degree of freedom, solved by scipy.

With theta = theta_R1 the only coordinate (kinematics.py), virtual work of Eq. 6's loads gives

    I theta'' = (F_t + m g / 2) l cos(theta) - K1 theta - B1 theta'
                - (K2 (s_P1 - s_init) + B2 s_P1') l sin(theta),    I = J_zz + m (l/2)^2,

with the controller evaluated on the state itself (no algebraic loop: the rate is l sin(theta)
theta'). The system is stiff (I/B1 ~ 1e-7 s), hence Radau. This module shares only the
induction (parameter set and scenario) with the MuJoCo path: it writes the paper's ramps,
feedback law and geometry itself (nothing from control.py, kinematics.py or the laws), so
that a wrong ramp or law in the engine cannot pass the agreement tests by being wrong in
both.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.integrate import solve_ivp

from cervixmj.induction import Induction
from cervixmj.parameter import ParameterError
from cervixmj.params import Params
from cervixmj.trajectory import Trajectory, sample_times, summarize
from cervixmj.variants import PAPER_MODEL

CM_PER_H_PER_M_PER_S = 3.6e5


def half_cosine(t_s, duration_s):
    """Fig. 3's smooth ramp from 0 to 1 over ``duration_s``: (1 - cos(pi t / T)) / 2."""
    if isinstance(t_s, float | int):  # the solver's right-hand side: plain floats are faster
        return 0.5 - 0.5 * math.cos(math.pi * min(max(t_s / duration_s, 0.0), 1.0))
    x = np.clip(np.asarray(t_s, dtype=float) / duration_s, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def gains(p: Params, scenario: str) -> tuple[float, float]:
    """(pin gain, slide gain) of a scenario (Results): the other spring stays at zero."""
    return ({"pin": p.pin_gain, "both": p.pin_gain}.get(scenario, 0.0),
            {"slide": p.slide_gain, "both": p.slide_gain}.get(scenario, 0.0))


class ReducedQuarter:
    """Right-hand side of the reduced equation for one parameter set and scenario."""

    def __init__(self, p: Params, scenario: str):
        self.p = p
        if scenario not in ("pin", "slide", "both"):
            raise ValueError(f"scenario {scenario!r}: must be pin, slide or both")
        self.g1, self.g2 = gains(p, scenario)
        self.l = p.wall_thickness_m
        self.s0 = p.initial_opening_m
        m = p.arm_mass_kg
        self.inertia = m * self.l**2 / 12.0 + m * (self.l / 2.0) ** 2
        self.gravity_force = m * p.gravity_m_per_s2 / 2.0  # weight at the link's mid-point

    def desired(self, t):
        """Desired radius rate, cm/h: half the diameter rate (endnote b), ramped in."""
        return 0.5 * self.p.target_dilation_rate_cm_per_h * half_cosine(t, self.p.rate_ramp_s)

    def traction(self, t):
        """One quarter's share of the catheter traction, ramped in (N)."""
        return self.p.traction_total_N / 4.0 * half_cosine(t, self.p.traction_ramp_s)

    def rate_error(self, t: float, theta: float, omega: float) -> float:
        rate = self.l * np.sin(theta) * omega * CM_PER_H_PER_M_PER_S
        return rate - self.desired(t)

    def springs(self, t: float, theta: float, omega: float) -> tuple[float, float]:
        """The paper's law K = G max(e, 0)."""
        e = max(self.rate_error(t, theta, omega), 0.0)
        return self.g1 * e, self.g2 * e

    def rhs(self, t: float, y: np.ndarray, springs_on: bool) -> np.ndarray:
        """One smooth branch of the clamped law: springs off (K = 0) or on (K = G e, unclamped)."""
        theta, omega = y
        p, l = self.p, self.l
        e = self.rate_error(t, theta, omega) if springs_on else 0.0
        k1, k2 = self.g1 * e, self.g2 * e
        s, c = np.sin(theta), np.cos(theta)
        drive = (self.traction(t) + self.gravity_force) * l * c
        slide = (k2 * l * (1.0 - c) + p.slide_damping * l * s * omega) * l * s
        torque = drive - k1 * theta - p.pin_damping * omega - slide
        return np.array([omega, torque / self.inertia])


def solve(induction: Induction, rtol: float = 1e-8) -> Trajectory:
    """Run one induction of the paper's model with the reduced model; same outputs as
    :func:`cervixmj.simulate`. An induction of another model is refused (ParameterError)."""
    if induction.model != PAPER_MODEL:
        raise ParameterError(f"the reference solves the {PAPER_MODEL} model, not the "
                             f"{induction.model} model")
    p, scenario = induction.params, induction.scenario
    m = ReducedQuarter(p, scenario)
    t_end = p.max_time_h * 3600.0
    # Full dilation: the opening radius reaches the stop diameter's half.
    stop_radius = p.full_dilation_cm / 200.0

    def full(t: float, y: np.ndarray) -> float:
        return m.s0 + m.l * (1.0 - np.cos(y[0])) - stop_radius  # Eq. 4: s_P1

    full.terminal = True
    full.direction = 1.0
    tic = time.perf_counter()
    sol = _integrate_piecewise(m, t_end, full, rtol)
    wall = time.perf_counter() - tic
    end_reason = "full_dilation" if sol.status == 1 else "max_time"
    end_s = float(sol.t[-1])

    t = sample_times(end_s, p.sample_interval_s)
    theta, omega = sol.sol(t)
    k_steps = np.array([m.springs(ti, *yi) for ti, yi in zip(sol.t, sol.y.T)])
    k_samples = np.array([m.springs(ti, th, om) for ti, th, om in zip(t, theta, omega)])
    radius_rate = m.l * np.sin(theta) * omega * CM_PER_H_PER_M_PER_S
    columns = {
        "time_s": t,
        "dilation_cm": 200.0 * (m.s0 + m.l * (1.0 - np.cos(theta))),  # Eq. 4: 2 s_P1
        "effacement_cm": 100.0 * m.l * np.sin(theta),  # Eq. 4: s_P2
        "dilation_rate_cm_per_h": 2.0 * radius_rate,
        "desired_rate_cm_per_h": 2.0 * m.desired(t),
        "k1_Nm_per_rad": k_samples[:, 0],
        "k2_N_per_m": k_samples[:, 1],
        "traction_N": 4.0 * m.traction(t),  # the whole catheter pull, as the engine reports it
    }
    summary = summarize(columns, model=PAPER_MODEL, scenario=scenario, params=p, end_time_s=end_s,
                        end_reason=end_reason, max_k1=max(k_steps[:, 0].max(), k_samples[:, 0].max()),
                        max_k2=max(k_steps[:, 1].max(), k_samples[:, 1].max()),
                        wall_time_s=wall, solver="reference-radau")
    return Trajectory(columns, summary, induction)


class _Piecewise:
    """Concatenated ``solve_ivp`` segments: ``t``, ``y`` (all steps) and dense ``sol(t)``."""

    def __init__(self, segments: list):
        self.segments = segments
        self.t = np.concatenate([s.t for s in segments])
        self.y = np.concatenate([s.y for s in segments], axis=1)
        self.status = segments[-1].status
        self.breaks = np.array([s.t[-1] for s in segments])

    def sol(self, t: np.ndarray) -> np.ndarray:
        idx = np.minimum(np.searchsorted(self.breaks, t), len(self.segments) - 1)
        out = np.empty((2, len(t)))
        for i, seg in enumerate(self.segments):
            sel = idx == i
            if sel.any():
                out[:, sel] = seg.sol(t[sel])
        return out


def _integrate_piecewise(m: ReducedQuarter, t_end: float, full, rtol: float) -> _Piecewise:
    """Radau on one smooth branch of the clamp K = G max(e, 0) at a time, switching at e = 0.

    The clamp makes the right-hand side non-smooth exactly where the rate error changes
    sign. A stiff solver stepping over that kink fails its error test before any event is
    seen (observed near full dilation, where traction can no longer keep up with the desired
    rate), so each segment integrates one branch, extended smoothly past the kink, and an
    event at e = 0 hands over to the other branch.
    """
    def crossing(t: float, y: np.ndarray) -> float:
        return m.rate_error(t, y[0], y[1])

    crossing.terminal = True
    t0, y0, segments = 0.0, np.zeros(2), []
    springs_on = False  # at rest the measured rate is not above the desired one
    while True:
        crossing.direction = -1.0 if springs_on else 1.0
        seg = solve_ivp(lambda t, y, on=springs_on: m.rhs(t, y, on), (t0, t_end), y0,
                        method="Radau", rtol=rtol, atol=[1e-12, 1e-12],
                        events=(full, crossing), dense_output=True)
        if seg.status < 0:
            raise RuntimeError(f"reference solver failed at t = {seg.t[-1]:.1f} s: {seg.message}")
        segments.append(seg)
        if seg.status == 0 or len(seg.t_events[0]):
            return _Piecewise(segments)
        t0, y0 = seg.t_events[1][0], seg.y_events[1][0]
        springs_on = not springs_on
        if len(segments) > 1000:
            raise RuntimeError("reference solver: the rate error chatters around zero")
