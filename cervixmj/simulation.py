"""The simulation loop: one induction on a MuJoCo model, controller in the loop.

Each step: set the ramped traction, then let :class:`cervixmj.control.ImplicitLaw` choose
the spring constants consistent with the rate at the end of the step, re-stepping from the
saved integration state. Every step is logged (the peaks of K come in the first minutes);
the trajectory is then sampled on the output grid. A run stops at full dilation, when the
balloon is expelled (full model), or at ``max_time_h``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import mujoco
import numpy as np

from cervixmj import control, kinematics
from cervixmj.model import Arm, arm_suffixes, build
from cervixmj.params import Params
from cervixmj.trajectory import Trajectory, sample_times, summarize

MODELS = ("quarter", "full")
#: A contact this deep means the balloon went through a wall within a step (tunnelling).
TUNNEL_DEPTH_M = 0.0025


class Layout:
    """Where one induction's controlled joints, traction and balloon sit in its compiled
    model, and its gains: what the loop, the batch and the post-processing (finish) read."""

    def __init__(self, p: Params, scenario: str, model_name: str, model: mujoco.MjModel):
        if model_name not in MODELS:
            raise ValueError(f"model {model_name!r}: must be one of {', '.join(MODELS)}")
        self.p, self.model_name, self.model = p, model_name, model
        self.g1, self.g2 = control.gains(p, scenario)
        m = model
        suffixes = [""] if model_name == "quarter" else arm_suffixes()
        arms = [Arm.find(m, s) for s in suffixes]
        self.n_arms = len(arms)
        self.jnt_r1 = np.array([a.jnt_r1 for a in arms])
        self.jnt_p1 = np.array([a.jnt_p1 for a in arms])
        self.dof_p1 = np.array([a.p1 for a in arms])
        # qpos addresses per arm: R1, P1, P2, R2 (all hinge/slide: qpos = dof address)
        self.qadr = np.array([[a.r1, a.p1, a.p2, a.r2] for a in arms])
        has_balloon = model_name == "full" and p.traction_mode == "balloon"
        self.balloon = m.body("balloon").id if has_balloon else -1
        if has_balloon:
            self.balloon_qpos = int(m.jnt_qposadr[m.joint("balloon").id])
            sensor = m.sensor("balloon_contacts")
            self.contact_data = slice(int(sensor.adr[0]), int(sensor.adr[0] + sensor.dim[0]))
            self.traction_ids = np.array([m.actuator("traction").id])
            self.traction_share = 1.0  # the catheter pulls the whole balloon
        else:
            names = ["traction"] if model_name == "quarter" else [f"tip_traction{s}" for s in suffixes]
            self.traction_ids = np.array([m.actuator(n).id for n in names])
            self.traction_share = 0.25  # each arm carries a quarter
        self.shared = model_name == "full" and p.controller == "shared"
        self.n_law = 1 if self.shared or self.n_arms == 1 else self.n_arms


class Induction(Layout):
    """One induction: its compiled model and data, the inputs the controller drives."""

    def __init__(self, p: Params, scenario: str, model: str = "quarter"):
        super().__init__(p, scenario, model, build(p, model))
        self.data = mujoco.MjData(self.model)
        self._spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self._saved = np.empty(mujoco.mj_stateSize(self.model, self._spec))

    def set_inputs(self, t_s: float) -> None:
        total = self.p.traction_total_N * control.ramp(t_s, self.p.traction_ramp_s)
        self.data.ctrl[self.traction_ids] = self.traction_share * total

    def set_springs(self, e: np.ndarray) -> None:
        """Springs from the law's e (one per controlled arm, or one shared by all)."""
        self.model.jnt_stiffness[self.jnt_r1] = self.g1 * e
        self.model.jnt_stiffness[self.jnt_p1] = self.g2 * e

    def arm_rates_cm_per_h(self) -> np.ndarray:
        return self.data.qvel[self.dof_p1] * control.M_PER_S_TO_CM_PER_H

    def radius_rates_cm_per_h(self) -> np.ndarray:
        """The rates the law acts on: per arm, or their mean for a shared controller."""
        rates = self.arm_rates_cm_per_h()
        return rates.mean(keepdims=True) if self.shared else rates

    def save(self) -> None:
        mujoco.mj_getState(self.model, self.data, self._saved, self._spec)

    def probe(self, e: np.ndarray, ids: np.ndarray | None = None) -> np.ndarray:
        """Restore the saved state, step once with springs from ``e`` (1 x n, the law's
        batch of one), return the rates (1 x n)."""
        mujoco.mj_setState(self.model, self.data, self._saved, self._spec)
        self.set_springs(e[0])
        mujoco.mj_step(self.model, self.data)
        return self.radius_rates_cm_per_h()[None, :]

    def balloon_state(self) -> np.ndarray:
        """Balloon centre (x, y, z in m) after the step; total normal contact force (N) and
        deepest penetration (m) of the contacts the step was solved with."""
        return balloon_state(self.data.qpos[self.balloon_qpos: self.balloon_qpos + 3],
                             self.data.sensordata[self.contact_data])


def balloon_state(xyz: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """(x, y, z, force, depth) from the balloon's position and its contact sensor's slots;
    rows of a batch work too (leading axes are kept)."""
    slots = contacts.reshape(*contacts.shape[:-1], -1, 5)
    found = slots[..., 0] > 0
    force = np.where(found, slots[..., 1], 0.0).sum(axis=-1)
    depth = np.maximum(np.where(found, -slots[..., 4], 0.0).max(axis=-1), 0.0)
    return np.concatenate([xyz, force[..., None], depth[..., None]], axis=-1)


class _Log:
    """Preallocated per-step record with named column blocks. ``rows`` may be a view into a
    batch's shared array (cervixmj.batch fills all inductions' row n at once)."""

    def __init__(self, n_rows: int, widths: dict[str, int], rows: np.ndarray | None = None):
        self.slices, start = {}, 0
        for name, width in widths.items():
            self.slices[name] = slice(start, start + width)
            start += width
        self.rows = np.zeros((n_rows, start)) if rows is None else rows
        self.n = 0

    def add(self, **values) -> None:
        row = self.rows[self.n]
        for name, value in values.items():
            row[self.slices[name]] = value  # a shared law's single e fills every arm
        self.n += 1

    def __getitem__(self, name: str) -> np.ndarray:
        return self.rows[: self.n, self.slices[name]]


def log_widths(sim) -> dict[str, int]:
    """Column blocks of the per-step record (``sim``: an Induction or a batch member)."""
    widths = {"t": 1, "qpos": sim.model.nq, "rate": sim.n_arms, "desired": 1, "e": sim.n_arms}
    if sim.balloon >= 0:
        widths["balloon"] = 5
    return widths


def new_log(sim, n_rows: int, rows: np.ndarray | None = None) -> _Log:
    return _Log(n_rows, log_widths(sim), rows)


def end_levels(p: Params) -> tuple[float, float]:
    """(mean qpos[P1] at full dilation, balloon z at expulsion) in metres."""
    return p.full_dilation_cm / 200.0 - p.initial_opening_m, -p.cervix_length_cm / 100.0


def simulate(p: Params, scenario: str = "pin", model: str = "quarter",
             progress: Callable[[float], None] | None = None) -> Trajectory:
    """Run one induction; returns sampled columns and the summary (see trajectory.py).

    ``progress``, if given, is called with the simulated time in seconds now and then.
    """
    sim = Induction(p, scenario, model)
    d, n_arms = sim.data, sim.n_arms
    law = control.ImplicitLaw(sim.n_law)
    h = p.timestep_s
    n_max = int(np.ceil(p.max_time_h * 3600.0 / h - 1e-9))
    log = new_log(sim, n_max + 1)
    stop_p1, expelled_z = end_levels(p)

    def record(t: float, desired: float, e: np.ndarray) -> None:
        log.add(t=t, qpos=d.qpos, rate=sim.arm_rates_cm_per_h(), desired=desired, e=e)
        if sim.balloon >= 0:
            log.rows[log.n - 1, log.slices["balloon"]] = sim.balloon_state()

    record(0.0, 0.0, np.zeros(sim.n_law))
    end_reason = "max_time"
    tic = time.perf_counter()
    for n in range(1, n_max + 1):
        t_next = n * h
        sim.set_inputs(t_next)
        sim.save()
        desired = control.desired_radius_rate_cm_per_h(p, t_next)
        e, failed = law.solve(sim.probe, desired)
        if failed[0]:
            raise no_convergence(t_next, h)
        record(t_next, desired, e[0])
        if progress is not None and n % 500 == 0:
            progress(t_next)
        state = end_state(d.qpos[sim.dof_p1].sum() / n_arms,
                          log["balloon"][-1] if sim.balloon >= 0 else None,
                          t_next, h, stop_p1, expelled_z)
        if isinstance(state, Exception):
            raise state
        if state is not None:
            end_reason = state
            break
    wall = time.perf_counter() - tic
    return finish(sim, log, scenario, end_reason, wall, law.probes / max(log.n - 1, 1),
                  int(law.discontinuities[0]))


def no_convergence(t_s: float, h: float) -> RuntimeError:
    return RuntimeError(f"controller did not converge at t = {t_s:.0f} s (timestep_s = {h:g}); "
                        "use a smaller timestep")


def end_state(opening_m: float, balloon: np.ndarray | None, t_s: float, h: float,
              stop_p1: float, expelled_z: float) -> str | RuntimeError | None:
    """After a step: "expelled", "full_dilation", the error of a failed run, or None (go on).

    ``opening_m`` is the arms' mean qpos[P1]; ``balloon`` the (x, y, z, force, depth) row."""
    if not np.isfinite(opening_m):
        return RuntimeError(f"simulation diverged at t = {t_s:.0f} s")
    if balloon is not None:
        if balloon[4] > TUNNEL_DEPTH_M:
            return RuntimeError(
                f"balloon went {100 * balloon[4]:.2f} cm into the cervix wall at t = {t_s:.0f} s: "
                f"the contact did not hold at timestep_s = {h:g}; use a smaller timestep")
        if balloon[2] < expelled_z:
            return "expelled"
    return "full_dilation" if opening_m >= stop_p1 else None


def finish(sim, log: _Log, scenario: str, end_reason: str, wall_s: float,
           probes_per_step: float, discontinuities: int = 0) -> Trajectory:
    """From one induction's per-step log to its Trajectory (columns, summary, qpos)."""
    p, model = sim.p, sim.model_name
    stop_p1, expelled_z = end_levels(p)
    t_log = log["t"][:, 0]
    end_s = float(t_log[-1])
    if end_reason == "full_dilation":
        end_s = _crossing_time(t_log, log["qpos"][:, sim.dof_p1].mean(axis=1), stop_p1)
    elif end_reason == "expelled":
        end_s = _crossing_time(t_log, -log["balloon"][:, 2], -expelled_z)
    t = sample_times(end_s, p.sample_interval_s)
    qpos = interpolate_qpos(sim.model, t_log, log["qpos"], t)
    columns = _columns(sim, log, t, qpos)
    # Peaks while the balloon is held: the step in which it passes the os is an event
    # shorter than a step, whose forces depend on the step size (docs/full-model.md).
    held = slice(0, log.n - 1 if end_reason == "expelled" else log.n)
    e_all = log["e"][held]
    summary = summarize(columns, model=model, scenario=scenario, params=p, end_time_s=end_s,
                        end_reason=end_reason, max_k1=sim.g1 * e_all.max(),
                        max_k2=sim.g2 * e_all.max(), wall_time_s=wall_s, solver="mujoco")
    summary["max_closure_error_cm"] = float(columns["closure_error_cm"].max())
    summary["controller_probes_per_step"] = probes_per_step
    # Steps where the law had no exact solution because the mechanics jumped (control.py).
    summary["controller_discontinuities"] = discontinuities
    if model == "full":
        summary.update(_full_summary(sim, log, held, columns, end_reason, end_s))
    return Trajectory(columns, summary, qpos=qpos)


def interpolate_qpos(model: mujoco.MjModel, times: np.ndarray, qpos: np.ndarray,
                     t: np.ndarray) -> np.ndarray:
    """Joint positions at times ``t`` from recorded ones: linear in time, free joints'
    quaternions renormalised (the balloon turns little between records)."""
    out = np.stack([np.interp(t, times, qpos[:, j]) for j in range(model.nq)], axis=-1)
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            a = model.jnt_qposadr[j] + 3
            out[..., a:a + 4] /= np.linalg.norm(out[..., a:a + 4], axis=-1, keepdims=True)
    return out


def _crossing_time(t: np.ndarray, x: np.ndarray, level: float) -> float:
    """When ``x`` reached ``level`` within the last step (linear interpolation)."""
    (t0, t1), (x0, x1) = t[-2:], x[-2:]
    return float(t0 + (level - x0) / (x1 - x0) * (t1 - t0)) if x1 != x0 else float(t1)


def _columns(sim: Induction, log: _Log, t: np.ndarray, qpos: np.ndarray) -> dict[str, np.ndarray]:
    """Output columns on the grid ``t`` (``qpos``: joint positions already sampled on it);
    per-arm columns for the full model."""
    p, t_log = sim.p, log["t"][:, 0]

    def at(block: str) -> np.ndarray:
        values = log[block]
        return np.stack([np.interp(t, t_log, values[:, j]) for j in range(values.shape[1])], axis=1)

    q = qpos[:, sim.qadr]  # samples x arms x (R1, P1, P2, R2)
    theta, p1, p2, theta2 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    e, rate = at("e"), at("rate")
    residual = kinematics.eq4_residual(theta, theta2, p.initial_opening_m + p1, p2,
                                       p.wall_thickness_m, p.initial_opening_m)
    dilation = 200.0 * (p.initial_opening_m + p1)
    traction = p.traction_total_N * control.ramp(t, p.traction_ramp_s)
    columns = {
        "time_s": t,
        "dilation_cm": dilation.mean(axis=1),
        "effacement_cm": 100.0 * p2.mean(axis=1),
        "dilation_rate_cm_per_h": 2.0 * rate.mean(axis=1),
        "desired_rate_cm_per_h": 2.0 * at("desired")[:, 0],
        "k1_Nm_per_rad": sim.g1 * e.mean(axis=1),
        "k2_N_per_m": sim.g2 * e.mean(axis=1),
        # Per quarter for the quarter model (as Table 1), in total for the full model.
        "traction_N": traction / 4.0 if sim.model_name == "quarter" else traction,
        "theta_R1_rad": theta.mean(axis=1),
        # Eq. 4 rows 1-2 (lengths): how far the worst arm's loop is from closed.
        "closure_error_cm": 100.0 * np.hypot(residual[0], residual[1]).max(axis=1),
    }
    if sim.model_name == "full":
        for k in range(sim.n_arms):
            columns[f"dilation_cm_arm{k}"] = dilation[:, k]
            columns[f"effacement_cm_arm{k}"] = 100.0 * p2[:, k]
            columns[f"theta_R1_rad_arm{k}"] = theta[:, k]
            columns[f"k1_Nm_per_rad_arm{k}"] = sim.g1 * e[:, k]
            columns[f"k2_N_per_m_arm{k}"] = sim.g2 * e[:, k]
        if sim.balloon >= 0:
            b = at("balloon")
            columns.update({"balloon_x_cm": 100 * b[:, 0], "balloon_y_cm": 100 * b[:, 1],
                            "balloon_z_cm": 100 * b[:, 2], "contact_force_N": b[:, 3],
                            "penetration_cm": 100 * b[:, 4]})
    return columns


def _full_summary(sim: Induction, log: _Log, held: slice, columns: dict[str, np.ndarray],
                  end_reason: str, end_s: float) -> dict[str, float | None]:
    e = log["e"][held]
    out: dict[str, float | None] = {}
    for k in range(sim.n_arms):
        out[f"max_k1_Nm_per_rad_arm{k}"] = float(sim.g1 * e[:, k].max())
        out[f"max_k2_N_per_m_arm{k}"] = float(sim.g2 * e[:, k].max())
    expelled = end_reason == "expelled"
    out["expulsion_time_h"] = end_s / 3600.0 if expelled else None
    out["dilation_at_expulsion_cm"] = float(columns["dilation_cm"][-1]) if expelled else None
    if sim.balloon >= 0:
        b = log["balloon"]
        out["peak_contact_force_N"] = float(b[held, 3].max())
        out["max_penetration_cm"] = float(100 * b[:, 4].max())  # at any time, passage included
        out["final_balloon_z_cm"] = float(100 * b[-1, 2])
    return out
