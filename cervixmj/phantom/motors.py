"""What each motor does in a run (efforts, speeds), and the impedance stream that commands
it: ``time_s`` and, per motor, ``stiffness``, ``damping``, ``q_ref`` at the controller's
rate, written as motor_commands.csv (with a commented header) and motor_commands.parquet;
and what a bench's drives can do (:func:`drive_limits`), which bounds every command and
state on the wire.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np

from cervixmj import variants
from cervixmj.outputs import atomic_write, csv_text
from cervixmj.phantom.controller import Motor, motors
from cervixmj.phantom.protocol import DriveLimits
from cervixmj.trajectory import Trajectory


@dataclasses.dataclass
class MotorSeries:
    """Per step of a run sampled at every step (``sample_interval_s = timestep_s``), per motor
    (columns in :func:`motors` order): position, speed, K, B and the effort
    tau = -K (q - q_ref) - B qdot that the motor exerts in place of the spring and damper."""

    time_s: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    q_ref: np.ndarray
    motors: tuple[Motor, ...]

    @property
    def effort(self) -> np.ndarray:
        return -self.stiffness * (self.q - self.q_ref) - self.damping * self.qdot


def _arm_column(traj: Trajectory, base: str, arm: int) -> np.ndarray:
    name = f"{base}_arm{arm}"
    return traj[name] if name in traj.columns else traj[base]


def series(traj: Trajectory) -> MotorSeries:
    """The motors' series of an engine run sampled at every step. Speeds are the position
    differences over each step: under ``discrete`` a step moves q by timestep x its end
    velocity, so they are the velocities the law read (a step split into substeps gives
    their mean)."""
    if traj.qpos is None:
        raise ValueError("motor series need an engine run's joint positions")
    model, ms = variants.get(traj.model).build(traj.params), motors(traj.model)
    t = traj["time_s"]
    q = np.column_stack([traj.qpos[:, model.jnt_qposadr[model.joint(m.name).id]] for m in ms])
    qdot = np.vstack([np.zeros(len(ms)), np.diff(q, axis=0) / np.diff(t)[:, None]])
    k = np.column_stack([_arm_column(traj, "k1_Nm_per_rad" if m.joint == "R1" else "k2_N_per_m", m.arm)
                         for m in ms])
    p = traj.params
    b = np.array([p.pin_damping if m.joint == "R1" else p.slide_damping for m in ms])
    return MotorSeries(t, q, qdot, k, np.broadcast_to(b, k.shape), np.zeros_like(k), ms)


def commands(s: MotorSeries, control_rate_hz: float) -> dict[str, np.ndarray]:
    """The impedance stream at ``control_rate_hz``: each control time gets the K of the
    step it falls in (a step's K holds from the step before it to its end)."""
    period = 1.0 / control_rate_hz
    n = int(np.floor(s.time_s[-1] / period + 1e-9)) + 1
    t = np.arange(n) * period
    h = np.diff(s.time_s).min()
    step = np.minimum(np.searchsorted(s.time_s, t - 1e-9 * h, side="left"), len(s.time_s) - 1)
    out = {"time_s": t}
    for j, m in enumerate(s.motors):
        out[f"{m.name}_stiffness_{_unit(m.stiffness_unit)}"] = s.stiffness[step, j]
        out[f"{m.name}_damping_{_unit(m.damping_unit)}"] = np.full(n, s.damping[0, j])
        out[f"{m.name}_q_ref_{_unit(m.position_unit)}"] = np.full(n, s.q_ref[0, j])
    return out


def _unit(unit: str) -> str:
    """A unit as a column-name suffix: N m/rad -> Nm_per_rad, N m s/rad -> Nm_s_per_rad."""
    return unit.replace("N m", "Nm").replace("/", "_per_").replace(" ", "_")


def header(s: MotorSeries, source: str, control_rate_hz: float) -> list[str]:
    """The lines that say what the stream is: the law, the source run, each motor's joint
    and units."""
    lines = [f"cervixmj motor commands at {control_rate_hz:g} Hz: each motor exerts "
             "tau = -stiffness (q - q_ref) - damping qdot (SI units)",
             f"source run: {source}"]
    for m in s.motors:
        kind = "pin at the anchor, angle" if m.joint == "R1" else "lateral slide, opening radius - s_init"
        lines.append(f"motor {m.name}: arm {m.arm}, joint {m.joint} ({kind}); q [{m.position_unit}], "
                     f"effort [{m.effort_unit}], stiffness [{m.stiffness_unit}], "
                     f"damping [{m.damping_unit}], q_ref [{m.position_unit}]")
    return lines


def write(stream: dict[str, np.ndarray], lines: list[str], folder: Path) -> list[Path]:
    """motor_commands.csv (the header as ``#`` lines, then the columns) and
    motor_commands.parquet (the header in the schema's metadata, key ``cervixmj``)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    csv_path, parquet_path = folder / "motor_commands.csv", folder / "motor_commands.parquet"
    atomic_write(csv_path, csv_text(stream, lines))
    table = pa.table(stream).replace_schema_metadata({"cervixmj": json.dumps({"header": lines})})
    pq.write_table(table, parquet_path)
    return [csv_path, parquet_path]


def drive_limits(model: mujoco.MjModel, actuators: Sequence[int], names: Sequence[str],
                 period_s: float, link_m: float) -> DriveLimits:
    """The limits of a bench's drives (``actuators``: its motors, torque sources on joints),
    from its model, with ``period_s`` the drives' cycle h and ``link_m`` the arm's length l:

    * effort: the motor's torque limit (``forcerange``) through its gear;
    * stiffness K <= J / (4 h^2) and damping B <= J / h, J the rotor's inertia reflected
      through the gear (the joint's armature): the drive's PD acts one cycle late on a rate
      that is a one-cycle difference, and that loop is stable only while c = B h / J < 1
      and K h^2 / J < c (1 - c), at most 1/4 (c = 1/2): no stiffer spring and no stronger
      damper is stable at all (the box's corners are not all stable: it is the outer bound);
    * position: the linkage's travel, half a turn on a pin (R1) and 2 l on the lateral
      slide (P1 = l (1 - cos theta), the os at its farthest);
    * speed: the whole travel in one cycle; faster, an encoder reading cannot be told from
      one that moved the other way.
    """
    joints = model.actuator_trnid[actuators, 0]
    inertia = model.dof_armature[model.jnt_dofadr[joints]]
    gear = model.actuator_gear[actuators, 0]
    hinge = model.jnt_type[joints] == mujoco.mjtJoint.mjJNT_HINGE
    position = np.where(hinge, math.pi, 2.0 * link_m)
    effort = model.actuator_forcerange[actuators, 1] * gear
    return DriveLimits(tuple(names), position, position / period_s, effort,
                       inertia / (4.0 * period_s**2), inertia / period_s)
