"""Many inductions stepped together with ``mujoco.batch``, the controller vectorised across them.

Every induction gets its own compiled model (``Batch.set_models``: the same MjSpec builder as
a single run, so any parameter may differ), and the batch steps them on MuJoCo's own thread
pool with the GIL released; the implicit law (cervixmj.control.ImplicitLaw) solves all
of them at once in numpy and re-steps only those that have not converged. Each induction
iterates on its own data alone, so its result is bit-identical to a batch of one
(tests/test_batch.py), and it agrees with :func:`cervixmj.simulate` within the law's tolerance.

An induction that fails (controller not converging, tunnelling, NaN) stops alone and comes
back as its exception; the others run on.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from types import SimpleNamespace

import numpy as np
from mujoco import batch as mjbatch

from cervixmj import control
from cervixmj.model import build
from cervixmj.params import Params
from cervixmj.simulation import (
    Layout,
    balloon_state,
    end_levels,
    end_state,
    finish,
    log_widths,
    new_log,
    no_convergence,
)
from cervixmj.trajectory import Trajectory


def structure_key(p: Params, model: str) -> tuple:
    """Inductions with equal keys have models of one structure and can share a batch."""
    return (model, p.traction_mode if model == "full" else "", p.controller if model == "full" else "")


class BatchInduction:
    """Inductions of one structure (see :func:`structure_key`) and their controlled joints."""

    def __init__(self, params: Sequence[Params], scenario: str, model: str, nthread: int = 0):
        keys = {structure_key(p, model) for p in params}
        if len(keys) != 1:
            raise ValueError(f"one batch needs one model structure, got {sorted(keys)}")
        self.params = list(params)
        self.nsim = len(self.params)
        self.models = [build(p, model) for p in self.params]
        self.members = [Layout(p, scenario, model, m) for p, m in zip(self.params, self.models)]
        first = self.members[0]
        self.n_arms, self.shared, self.n_law = first.n_arms, first.shared, first.n_law
        self.batch = mjbatch.Batch(self.models[0], self.nsim, nthread=nthread)
        self.batch.set_models(self.models)
        self.batch.reset()
        self.qpos, self.qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
        self.ctrl = self.batch.bind("ctrl")
        self.ctrl[:] = 0.0
        # One structure: the first induction's addresses hold for all of them.
        self.traction_ids, self.share = first.traction_ids, first.traction_share
        if first.balloon >= 0:
            self.contacts, self.balloon_qpos = first.contact_data, first.balloon_qpos
            self.sensordata = self.batch.bind("sensordata")
        self.gains = np.array([[mb.g1, mb.g2] for mb in self.members])
        self.traction_N = np.array([p.traction_total_N for p in self.params])
        self.traction_ramp_s = np.array([p.traction_ramp_s for p in self.params])
        self._saved = self.batch.state.copy()
        self.probes = np.zeros(self.nsim)  # steps taken per induction, probes included
        # Springs are joint stiffness in each induction's own model: K1 then K2 per arm.
        self._stiffness = [m.jnt_stiffness for m in self.models]
        self._spring_joints = np.concatenate([first.jnt_r1, first.jnt_p1])

    def set_inputs(self, t_s: np.ndarray, ids: np.ndarray) -> None:
        total = self.traction_N * control.ramp(t_s, self.traction_ramp_s)
        self.ctrl[np.ix_(ids, self.traction_ids)] = (self.share * total[ids])[:, None]

    def save(self, ids: np.ndarray) -> None:
        self._saved[ids] = self.batch.state[ids]

    def arm_rates_cm_per_h(self) -> np.ndarray:
        return self.qvel[:, self.members[0].dof_p1] * control.M_PER_S_TO_CM_PER_H

    def probe(self, e: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """Restore the inductions ``ids``, step them once with springs from ``e`` (nsim x n),
        and return every induction's rates (nsim x n; rows outside ``ids`` are stale)."""
        state = self.batch.state
        state[ids] = self._saved[ids]
        e_arms = np.broadcast_to(e, (self.nsim, self.n_arms))
        springs = np.concatenate([self.gains[:, :1] * e_arms, self.gains[:, 1:] * e_arms], axis=1)
        joints = self._spring_joints
        for i in np.nonzero(ids)[0]:
            self._stiffness[i][joints] = springs[i]
        self.batch.step(ids)
        self.probes[ids] += 1
        rates = self.arm_rates_cm_per_h()
        return rates.mean(axis=1, keepdims=True) if self.shared else rates

    def balloon_states(self) -> np.ndarray:
        a = self.balloon_qpos
        return balloon_state(self.qpos[:, a:a + 3], self.sensordata[:, self.contacts])


def simulate_many(params: Sequence[Params], scenario: str = "pin", model: str = "quarter",
                  nthread: int = 0, progress: Callable[[int], None] | None = None
                  ) -> list[Trajectory | Exception]:
    """Run inductions together; one Trajectory per parameter set, or the exception it failed with.

    Parameter sets of different model structures (traction mode, controller) are grouped into
    separate batches. ``progress`` is called with the number of inductions finished so far.
    """
    out: list[Trajectory | Exception | None] = [None] * len(params)
    groups: dict[tuple, list[int]] = {}
    for i, p in enumerate(params):
        groups.setdefault(structure_key(p, model), []).append(i)
    finished = 0
    for idx in groups.values():
        def report(k: int, offset: int = finished) -> None:
            if progress is not None:
                progress(offset + k)

        for i, result in zip(idx, _run_batch([params[i] for i in idx], scenario, model, nthread, report)):
            out[i] = result
        finished += len(idx)
    return out  # type: ignore[return-value]


def _run_batch(params: list[Params], scenario: str, model: str, nthread: int,
               progress: Callable[[int], None]) -> list[Trajectory | Exception]:
    try:
        sim = BatchInduction(params, scenario, model, nthread)
    except Exception as exc:  # a model that cannot be built fails every member alike
        return [exc] * len(params)
    nsim, members = sim.nsim, sim.members
    law = control.ImplicitLaw(sim.n_law, nsim=nsim)
    h = np.array([p.timestep_s for p in params])
    n_max = np.array([int(np.ceil(p.max_time_h * 3600.0 / p.timestep_s - 1e-9)) for p in params])
    # One array for all logs: every running induction writes its row n at once.
    widths = log_widths(members[0])
    rows = np.zeros((nsim, int(n_max.max()) + 1, sum(widths.values())))
    logs = [new_log(mb, n + 1, rows[i, : n + 1]) for i, (mb, n) in enumerate(zip(members, n_max))]
    cols = logs[0].slices
    stop_p1, expelled_z = np.array([end_levels(p) for p in params]).T
    # The law's set points, as arrays across inductions (control reads them like Params).
    set_points = SimpleNamespace(
        target_dilation_rate_cm_per_h=np.array([p.target_dilation_rate_cm_per_h for p in params]),
        rate_ramp_s=np.array([p.rate_ramp_s for p in params]))
    results: list[Trajectory | Exception | None] = [None] * nsim
    end_reason = ["max_time"] * nsim
    running = np.ones(nsim, dtype=bool)

    def record(n: int, t: np.ndarray, desired: np.ndarray, e: np.ndarray, ids: np.ndarray,
               balloon: np.ndarray | None) -> None:
        row = rows[ids, n]
        row[:, cols["t"]] = t[ids, None]
        row[:, cols["qpos"]] = sim.qpos[ids]
        row[:, cols["rate"]] = sim.arm_rates_cm_per_h()[ids]
        row[:, cols["desired"]] = desired[ids, None]
        row[:, cols["e"]] = np.broadcast_to(e, (nsim, sim.n_arms))[ids]
        if balloon is not None:
            row[:, cols["balloon"]] = balloon[ids]
        rows[ids, n] = row
        for i in np.nonzero(ids)[0]:
            logs[i].n = n + 1

    def stop(i: int, error: Exception | None = None) -> None:
        running[i] = False
        results[i] = error if error is not None else finish(
            members[i], logs[i], scenario, end_reason[i], wall, sim.probes[i] / max(logs[i].n - 1, 1),
            int(law.discontinuities[i]))
        progress(sum(r is not None for r in results))

    has_balloon = members[0].balloon >= 0
    record(0, np.zeros(nsim), np.zeros(nsim), np.zeros((nsim, sim.n_law)), running,
           sim.balloon_states() if has_balloon else None)
    tic, wall = time.perf_counter(), 0.0
    n = 0
    while running.any():
        n += 1
        ids = running.copy()
        t_next = n * h
        sim.set_inputs(t_next, ids)
        sim.save(ids)
        desired = control.desired_radius_rate_cm_per_h(set_points, t_next)
        e, failed = law.solve(sim.probe, desired, ids)
        balloon = sim.balloon_states() if has_balloon else None
        record(n, t_next, desired, e, ids & ~failed, balloon)
        wall = time.perf_counter() - tic
        opening = sim.qpos[:, members[0].dof_p1].mean(axis=1)
        for i in np.nonzero(ids)[0]:
            if failed[i]:
                stop(i, no_convergence(t_next[i], h[i]))
                continue
            state = end_state(opening[i], None if balloon is None else balloon[i], t_next[i], h[i],
                              stop_p1[i], expelled_z[i])
            if isinstance(state, Exception):
                stop(i, state)
            elif state is not None:
                end_reason[i] = state
                stop(i)
            elif n >= n_max[i]:
                stop(i)
    return results  # type: ignore[return-value]
