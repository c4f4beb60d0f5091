"""Accelerated runs: simulate the compressed twin of a clinical induction with the true
inertia, judge it against the clinical run, and write its folder.

An accelerated run goes through the ordinary loop (``simulation.simulate``) and the
ordinary run folder (``outputs.write_run``), which gets motor_commands.csv/.parquet and
motor_sizing.csv beside trajectory.csv and summary.json.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cervixmj.induction import Induction
from cervixmj.outputs import RUN_FILES, check_out_dir, tmp_prefix, write_run, write_table
from cervixmj.parameter import ParameterError
from cervixmj.params import Params
from cervixmj.phantom import motors, scaling, sizing
from cervixmj.phantom.departure import departure_pct
from cervixmj.simulation import interpolate_qpos, simulate
from cervixmj.trajectory import Trajectory, sample_times

#: what a phantom run folder holds besides an ordinary run's files
PHANTOM_FILES = ("motor_commands.csv", "motor_commands.parquet", "motor_sizing.csv", "motor_sizing.md")
#: the departure (percent, ``worst``) within which an accelerated run is faithful
FAITHFUL_PCT = 2.0


@dataclasses.dataclass
class PhantomRun:
    """An accelerated run: ``trajectory`` as trajectory.csv holds it (the accelerated
    parameters, their sample interval, the summary with ``departure_pct``), ``steps`` the
    same run at every step, ``clinical`` its clinical twin at every step."""

    trajectory: Trajectory
    steps: Trajectory
    clinical: Trajectory
    departure: dict[str, float]
    time_scale: float
    control_rate_hz: float
    _series: motors.MotorSeries | None = dataclasses.field(default=None, repr=False)

    @property
    def params(self) -> Params:
        return self.trajectory.params

    def describe(self) -> str:
        s = self.trajectory.summary
        return (f"{s['model']} model, scenario {s['scenario']}, {s['accelerated_duration_s']:g} s "
                f"= {s['clinical_duration_s']:g} s of clinical time / {self.time_scale:.6g}")

    def series(self) -> motors.MotorSeries:
        if self._series is None:
            self._series = motors.series(self.steps)
        return self._series

    def commands(self) -> dict[str, np.ndarray]:
        return motors.commands(self.series(), self.control_rate_hz)

    def sizing(self) -> list[dict[str, Any]]:
        return sizing.table(self.series(), self.params, self.time_scale, self.control_rate_hz)


def every_step(p: Params) -> Params:
    """``p`` sampled at every step (peaks and motor efforts need each step)."""
    return p.replace(sample_interval_s=p.timestep_s)


def simulate_clinical(induction: Induction, accelerated: Params) -> Trajectory:
    """The clinical twin of an accelerated set (scaling.clinical_twin) of the clinical
    ``induction``, at every step."""
    twin = every_step(scaling.clinical_twin(induction.params, accelerated))
    return simulate(dataclasses.replace(induction, params=twin))


def resample(steps: Trajectory, p: Params) -> Trajectory:
    """A run sampled at every step, on the grid of ``p.sample_interval_s`` (what the loop
    would have written: it samples its per-step log the same way), with ``p`` as its
    parameters."""
    t = sample_times(float(steps["time_s"][-1]), p.sample_interval_s)
    columns = {name: np.interp(t, steps["time_s"], v) for name, v in steps.columns.items()}
    columns["time_s"] = t
    induction = dataclasses.replace(steps.induction, params=p)
    qpos = interpolate_qpos(induction.variant.build(p), steps["time_s"], steps.qpos, t)
    return Trajectory(columns, {**steps.summary, "params": p.as_dict()}, induction, qpos=qpos)


def check_control_rate(rate_hz: float, what: str = "control_rate_hz") -> None:
    if not (isinstance(rate_hz, int | float) and math.isfinite(rate_hz) and 1.0 <= rate_hz <= 1e6):
        raise ParameterError(f"{what} = {rate_hz!r}: must be in [1, 1e+06] Hz")


Simulator = Callable[[Induction], Trajectory]


def run_accelerated(induction: Induction, duration_s: float, control_rate_hz: float = 1000.0,
                    clinical: Trajectory | None = None, what: str = "duration_s",
                    simulator: Simulator = simulate, timestep_s: float | None = None) -> PhantomRun:
    """The twin of the clinical ``induction`` played in ``duration_s`` seconds, simulated
    with the true inertia and judged against the clinical run (``clinical``, if given, must
    be :func:`simulate_clinical`'s for this D; ``timestep_s``: scaling.accelerate's).
    ``simulator(induction)`` steps the accelerated run (default: ``simulation.simulate``; a
    paced one plays it in real time).
    Bad input raises ParameterError; a failed run its RuntimeError."""
    p = induction.params
    check_control_rate(control_rate_hz)
    fast = scaling.accelerate(p, duration_s, what, timestep_s)
    s = scaling.time_scale(p, duration_s)
    if clinical is None:
        clinical = simulate_clinical(induction, fast)
    steps = simulator(dataclasses.replace(induction, params=every_step(fast)))
    departure = departure_pct(steps, clinical)
    traj = resample(steps, fast)
    traj.summary.update({
        "time_scale": s,
        "accelerated_duration_s": duration_s,
        "clinical_duration_s": scaling.clinical_duration_s(p),
        "clinical_timestep_s": clinical.params.timestep_s,
        "clinical_end_time_h": clinical.summary["end_time_h"],
        "end_time_s": traj.summary["end_time_h"] * 3600.0,
        "control_rate_hz": control_rate_hz,
        "departure_pct": departure,
        "faithful": departure["worst"] <= FAITHFUL_PCT,
    })
    return PhantomRun(traj, steps, clinical, departure, s, control_rate_hz)


def check_phantom_dir(path: str | Path, what: str = "--out") -> Path:
    """A phantom run folder: new, empty, or holding a previous (phantom) run."""
    out = check_out_dir(path, what)
    if out.is_dir():
        allowed = (*RUN_FILES, *PHANTOM_FILES, "departure.csv", "departure.md", "departure.png")
        other = sorted(e.name for e in out.iterdir() if e.name not in allowed)
        if other:
            raise ParameterError(f"{what} {str(path)!r}: holds {other[0]!r}, which is not part of "
                                 "a phantom run; use a new or empty folder (a previous run is replaced)")
    return out


def write(run: PhantomRun, out_dir: str | Path, extra: Callable[[Path], None] | None = None) -> Path:
    """The run folder: trajectory.csv, summary.json, joint_positions.csv (outputs.write_run),
    motor_commands.csv/.parquet, motor_sizing.csv/.md, and what ``extra(folder)`` adds;
    written whole beside the old one and swapped in."""
    out = check_phantom_dir(out_dir).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(dir=out.parent, prefix=tmp_prefix()))
    try:
        new = write_run(run.trajectory, work / "run")  # a new folder, the usual permissions
        lines = motors.header(run.series(), f"{out.name}/trajectory.csv ({run.describe()}; its "
                              "summary.json holds the parameters)", run.control_rate_hz)
        motors.write(run.commands(), lines, new)
        write_table(run.sizing(), new / "motor_sizing.csv", new / "motor_sizing.md")
        if extra is not None:
            extra(new)
        if out.exists():  # swap: the old run is kept aside whole until the new one is in place
            os.rename(out, work / "old")
        os.rename(new, out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out
