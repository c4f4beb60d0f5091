"""The simulation loop: one induction on a MuJoCo model, controller in the loop.

Each step: set the ramped traction, then let :class:`cervixmj.control.ImplicitLaw` choose
the spring constants consistent with the rate at the end of the step, re-stepping from the
saved integration state. Every step is recorded (peaks of K happen in the first minutes);
the trajectory is then sampled on the output grid. The run stops at full dilation or at
``max_time_h``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import mujoco
import numpy as np

from cervixmj import control, kinematics
from cervixmj.model import Arm, build_quarter
from cervixmj.params import Params
from cervixmj.trajectory import Trajectory, sample_times, summarize

MODELS = ("quarter",)


class QuarterInduction:
    """The quarter model's state and its controlled joints."""

    def __init__(self, p: Params, scenario: str):
        self.p = p
        self.g1, self.g2 = control.gains(p, scenario)
        self.model = build_quarter(p)
        self.data = mujoco.MjData(self.model)
        self.arms = [Arm.find(self.model)]
        self.jnt_r1 = np.array([a.jnt_r1 for a in self.arms])
        self.jnt_p1 = np.array([a.jnt_p1 for a in self.arms])
        self.dof_p1 = np.array([a.p1 for a in self.arms])
        self.dof_p2 = np.array([a.p2 for a in self.arms])
        self.traction = self.model.actuator("traction").id
        self._spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self._saved = np.empty(mujoco.mj_stateSize(self.model, self._spec))

    def set_inputs(self, t_s: float) -> None:
        self.data.ctrl[self.traction] = control.arm_traction_N(self.p, t_s)

    def set_springs(self, e: np.ndarray) -> None:
        self.model.jnt_stiffness[self.jnt_r1] = self.g1 * e
        self.model.jnt_stiffness[self.jnt_p1] = self.g2 * e

    def radius_rates_cm_per_h(self) -> np.ndarray:
        return self.data.qvel[self.dof_p1] * control.M_PER_S_TO_CM_PER_H

    def save(self) -> None:
        mujoco.mj_getState(self.model, self.data, self._saved, self._spec)

    def probe(self, e: np.ndarray) -> np.ndarray:
        """Restore the saved state, step once with springs from ``e``, return the rates."""
        mujoco.mj_setState(self.model, self.data, self._saved, self._spec)
        self.set_springs(e)
        mujoco.mj_step(self.model, self.data)
        return self.radius_rates_cm_per_h()

    def dilation_cm(self) -> np.ndarray:
        return 200.0 * (self.p.initial_opening_m + self.data.qpos[self.dof_p1])

    def effacement_cm(self) -> np.ndarray:
        return 100.0 * self.data.qpos[self.dof_p2]


def simulate(p: Params, scenario: str = "pin", model: str = "quarter",
             progress: Callable[[float], None] | None = None) -> Trajectory:
    """Run one induction; returns sampled columns and the summary (see trajectory.py).

    ``progress``, if given, is called with the simulated time in seconds now and then.
    """
    if model not in MODELS:
        raise ValueError(f"model {model!r}: must be one of {', '.join(MODELS)}")
    sim = QuarterInduction(p, scenario)
    arm = sim.arms[0]
    qadr = [arm.r1, arm.p1, arm.p2, arm.r2]
    law = control.ImplicitLaw(len(sim.arms))
    h = p.timestep_s
    n_max = int(np.ceil(p.max_time_h * 3600.0 / h - 1e-9))
    # Every step: t, the four joint positions, radius rate, desired radius rate, e.
    log = np.zeros((n_max + 1, 8))
    log[0, 1:5] = sim.data.qpos[qadr]
    stop_m = p.full_dilation_cm / 200.0 - p.initial_opening_m  # on qpos[P1]
    end_reason, n = "max_time", 0
    tic = time.perf_counter()
    for n in range(1, n_max + 1):
        t_next = n * h
        sim.set_inputs(t_next)
        desired = control.desired_radius_rate_cm_per_h(p, t_next)
        sim.save()
        e = law.solve(sim.probe, desired)
        q = sim.data.qpos[qadr]
        log[n] = (t_next, *q, sim.radius_rates_cm_per_h()[0], desired, e[0])
        if progress is not None and n % 500 == 0:
            progress(t_next)
        if not np.isfinite(q).all():
            raise RuntimeError(f"simulation diverged at t = {t_next:.0f} s")
        if q[1] >= stop_m:
            end_reason = "full_dilation"
            break
    wall = time.perf_counter() - tic
    log = log[: n + 1]
    end_s = float(log[-1, 0])
    if end_reason == "full_dilation":
        # Stop exactly at the threshold, interpolating within the last step.
        (t0, s0), (t1, s1) = log[-2, [0, 2]], log[-1, [0, 2]]
        end_s = float(t0 + (stop_m - s0) / (s1 - s0) * (t1 - t0))
    columns = quarter_columns(p, sim.g1, sim.g2, log, sample_times(end_s, p.sample_interval_s))
    summary = summarize(columns, model=model, scenario=scenario, params=p, end_time_s=end_s,
                        end_reason=end_reason, max_k1=sim.g1 * log[:, 7].max(),
                        max_k2=sim.g2 * log[:, 7].max(), wall_time_s=wall, solver="mujoco")
    summary["max_closure_error_cm"] = float(columns["closure_error_cm"].max())
    summary["controller_probes_per_step"] = law.probes / max(n, 1)
    return Trajectory(columns, summary)


def quarter_columns(p: Params, g1: float, g2: float, log: np.ndarray,
                    t: np.ndarray) -> dict[str, np.ndarray]:
    """Output columns on the grid ``t`` from the per-step log of one arm."""
    def at(i: int) -> np.ndarray:
        return np.interp(t, log[:, 0], log[:, i])

    theta, p1, p2, theta2 = at(1), at(2), at(3), at(4)
    e = at(7)
    residual = kinematics.eq4_residual(theta, theta2, p.initial_opening_m + p1, p2,
                                       p.wall_thickness_m, p.initial_opening_m)
    return {
        "time_s": t,
        "dilation_cm": 200.0 * (p.initial_opening_m + p1),
        "effacement_cm": 100.0 * p2,
        "dilation_rate_cm_per_h": 2.0 * at(5),
        "desired_rate_cm_per_h": 2.0 * at(6),
        "k1_Nm_per_rad": g1 * e,
        "k2_N_per_m": g2 * e,
        "traction_N": control.arm_traction_N(p, t),
        "theta_R1_rad": theta,
        # Eq. 4 rows 1-2 (lengths): how far the loop is from closed.
        "closure_error_cm": 100.0 * np.hypot(residual[0], residual[1]),
    }
