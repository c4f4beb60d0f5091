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

from cervixmj import control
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
    law = control.ImplicitLaw(len(sim.arms))
    h = p.timestep_s
    n_max = int(np.ceil(p.max_time_h * 3600.0 / h - 1e-9))
    log = np.zeros((n_max + 1, 7))  # t, dilation, effacement, rate, desired, k1, k2
    log[0, 1:3] = sim.dilation_cm()[0], sim.effacement_cm()[0]
    stop_cm = p.full_dilation_cm
    end_reason, n = "max_time", 0
    tic = time.perf_counter()
    for n in range(1, n_max + 1):
        t_next = n * h
        sim.set_inputs(t_next)
        desired = control.desired_radius_rate_cm_per_h(p, t_next)
        sim.save()
        e = law.solve(sim.probe, desired)
        dil = sim.dilation_cm()[0]
        log[n] = (t_next, dil, sim.effacement_cm()[0], sim.radius_rates_cm_per_h()[0],
                  desired, sim.g1 * e[0], sim.g2 * e[0])
        if progress is not None and n % 500 == 0:
            progress(t_next)
        if not np.isfinite(dil):
            raise RuntimeError(f"simulation diverged at t = {t_next:.0f} s")
        if dil >= stop_cm:
            end_reason = "full_dilation"
            break
    wall = time.perf_counter() - tic
    log = log[: n + 1]
    end_s = float(log[-1, 0])
    if end_reason == "full_dilation":
        # Stop exactly at the threshold, interpolating within the last step.
        (t0, d0), (t1, d1) = log[-2, :2], log[-1, :2]
        end_s = float(t0 + (stop_cm - d0) / (d1 - d0) * (t1 - t0))
    t = sample_times(end_s, p.sample_interval_s)
    columns = {"time_s": t}
    names = ("dilation_cm", "effacement_cm", "dilation_rate_cm_per_h", "desired_rate_cm_per_h",
             "k1_Nm_per_rad", "k2_N_per_m")
    for i, name in enumerate(names, start=1):
        columns[name] = np.interp(t, log[:, 0], log[:, i])
    columns["dilation_rate_cm_per_h"] *= 2.0
    columns["desired_rate_cm_per_h"] *= 2.0
    columns["traction_N"] = control.arm_traction_N(p, t)
    summary = summarize(columns, model=model, scenario=scenario, params=p, end_time_s=end_s,
                        end_reason=end_reason, max_k1=log[:, 5].max(), max_k2=log[:, 6].max(),
                        wall_time_s=wall, solver="mujoco")
    summary["controller_probes_per_step"] = law.probes / max(n, 1)
    return Trajectory(columns, summary)
