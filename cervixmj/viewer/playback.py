"""What the live viewer plays, without any viewer: an induction's history, growing as the
project's loop steps it (``simulation.stepwise``, the tissue law in it) or read whole from a
saved run, and a player that shows it at a chosen compression (simulated hours per wall
second), paused, or at any earlier time (scrubbing).
"""

from __future__ import annotations

import math
import time

import mujoco
import numpy as np

from cervixmj import kinematics
from cervixmj.drawing import hours_minutes
from cervixmj.engine import Single
from cervixmj.induction import Induction
from cervixmj.parameter import one_line
from cervixmj.params import Params
from cervixmj.simulation import Layout, interpolate_qpos, stepwise
from cervixmj.trajectory import Trajectory

#: Simulated hours per wall second the viewer plays at: the slider's and --compression's range.
COMPRESSION_H_PER_S = (0.01, 10.0)

#: The plotted and read-out columns, as trajectory.csv names them.
COLUMNS = ("dilation_cm", "effacement_cm", "dilation_rate_cm_per_h", "desired_rate_cm_per_h",
           "k1_Nm_per_rad", "k2_N_per_m")


class History:
    """The states so far, in time order: ``time_s``, ``qpos`` and :data:`COLUMNS`.

    Rows are only ever appended (into arrays that grow by doubling), so a view of the
    first ``n`` rows stays valid while the run goes on: the viewer thread reads views
    while the simulation thread appends."""

    def __init__(self, nq: int, capacity: int = 1024):
        self.n = 0
        self._time = np.empty(capacity)
        self._qpos = np.empty((capacity, nq))
        self._values = np.empty((capacity, len(COLUMNS)))

    @classmethod
    def of_run(cls, run: Trajectory) -> History:
        """A saved (or finished) run's samples as a history."""
        if run.qpos is None:
            raise ValueError("a run without joint positions (a reference run) cannot be shown")
        n = len(run["time_s"])
        history = cls(run.qpos.shape[1], n)
        history._time[:] = run["time_s"]
        history._qpos[:] = run.qpos
        history._values[:] = np.column_stack([run[c] for c in COLUMNS])
        history.n = n
        return history

    def append(self, t_s: float, qpos: np.ndarray, values: np.ndarray) -> None:
        """One state; ``values`` in the order of :data:`COLUMNS`."""
        if self.n == len(self._time):  # new arrays: views already handed out keep the old
            self._time = np.concatenate([self._time, np.empty_like(self._time)])
            self._qpos = np.concatenate([self._qpos, np.empty_like(self._qpos)])
            self._values = np.concatenate([self._values, np.empty_like(self._values)])
        k = self.n
        self._time[k], self._qpos[k], self._values[k] = t_s, qpos, values
        self.n = k + 1

    @property
    def end_s(self) -> float:
        return float(self._time[self.n - 1])

    def view(self) -> dict[str, np.ndarray]:
        """``time_s`` and :data:`COLUMNS` up to now (views: valid while the run grows)."""
        n = self.n
        return {"time_s": self._time[:n], **{c: self._values[:n, k] for k, c in enumerate(COLUMNS)}}

    def qpos_at(self, model: mujoco.MjModel, t_s: float) -> np.ndarray:
        n = self.n
        return interpolate_qpos(model, self._time[:n], self._qpos[:n], np.array(t_s))


class Live:
    """One induction stepped on demand through the project's loop (``stepwise`` on the
    ``Single`` engine, so every step is the step ``cervixmj simulate`` takes)."""

    def __init__(self, induction: Induction, shown: mujoco.MjModel):
        """``shown`` is the model the viewer displays (the variant's scene): its joints are
        the simulated model's, so the loop's log rows apply to it."""
        self.induction = induction
        p = self.params = induction.params
        self.layout = layout = Layout(induction.variant, p, shown)
        self._columns, self._offset = _column_map(layout, p)
        self.history = History(shown.nq)
        start = np.zeros(layout.width)
        start[layout.blocks["qpos"]] = shown.qpos0
        self._append(start)
        self.result: Trajectory | Exception | None = None
        self._steps = stepwise([induction], Single)

    def _append(self, row: np.ndarray) -> None:
        b = self.layout.blocks
        values = self._columns @ row + self._offset
        theta = row[b["qpos"]][self.layout.qadr[:, 0]]  # the arms' R1, as simulation.sampled
        values[COLUMNS.index("effacement_cm")] = (100.0 * kinematics.effacement(
            theta[None], self.params.wall_thickness_m)).mean(axis=1)[0]
        self.history.append(float(row[0]), row[b["qpos"]], values)

    def advance(self, until_s: float, budget_s: float) -> None:
        """Step until the run reaches ``until_s``, ends, or ``budget_s`` of wall time is
        spent (the viewer must keep drawing)."""
        deadline = time.perf_counter() + budget_s
        while self.result is None and self.history.end_s < until_s:
            try:
                rows = next(self._steps)
            except StopIteration as end:
                (self.result,) = end.value
                break
            self._append(rows[0])
            if time.perf_counter() > deadline:
                break

    def close(self) -> None:
        """Stop stepping (a restart); MuJoCo's warnings go back to their default."""
        self._steps.close()


def _column_map(layout: Layout, p: Params) -> tuple[np.ndarray, np.ndarray]:
    """:data:`COLUMNS` of a loop log row as ``matrix @ row + offset``: each is a mean over
    the arms, scaled as ``simulation.finish`` writes trajectory.csv (dilation: twice the
    opening radius in cm; rates: of the diameter); all but the effacement, l sin(theta),
    which ``Live._append`` computes."""
    b, n = layout.blocks, layout.n_arms
    qpos0 = b["qpos"].start
    matrix = np.zeros((len(COLUMNS), layout.width))
    offset = np.zeros(len(COLUMNS))
    for k, name in enumerate(COLUMNS):
        if name == "dilation_cm":
            matrix[k, qpos0 + layout.qadr[:, 1]] = 200.0 / n
            offset[k] = 200.0 * p.initial_opening_m
        elif name == "effacement_cm":  # l sin(theta), not linear in the row: Live._append
            continue
        else:
            block, scale = {"dilation_rate_cm_per_h": ("rate", 2.0 / n),
                            "desired_rate_cm_per_h": ("desired", 2.0),
                            "k1_Nm_per_rad": ("k1", 1.0 / n), "k2_N_per_m": ("k2", 1.0 / n)}[name]
            matrix[k, b[block]] = scale
    return matrix, offset


class Saved:
    """A saved run (``cervixmj.load_run``): its whole history at once, nothing to step."""

    def __init__(self, run: Trajectory):
        self.params = run.params
        self.history = History.of_run(run)
        self.result: Trajectory | Exception | None = run

    def advance(self, until_s: float, budget_s: float) -> None:
        """Nothing to step: the run is all there."""

    def close(self) -> None:
        """Nothing to stop."""


class Player:
    """The shown time of a run: advances at ``compression_h_per_s`` while playing, never
    past what has been simulated; pauses at the end; ``seek`` shows any earlier time."""

    def __init__(self, source: Live | Saved, compression_h_per_s: float):
        self.source = source
        self.compression_h_per_s = compression_h_per_s
        self.shown_s = 0.0
        self.playing = False

    @property
    def history(self) -> History:
        return self.source.history

    @property
    def finished(self) -> bool:
        """The run has ended and the whole of it is in the history."""
        return self.source.result is not None

    def tick(self, wall_s: float, budget_s: float) -> None:
        """``wall_s`` of wall time passed: move on (stepping the run as far as needed)."""
        if not self.playing:
            return
        target = self.shown_s + self.compression_h_per_s * 3600.0 * wall_s
        self.source.advance(target, budget_s)
        self.shown_s = min(target, self.history.end_s)
        if self.finished and self.shown_s >= self.history.end_s:
            self.playing = False

    def play(self, playing: bool) -> None:
        """Play (from the start again if at the end of a finished run) or pause."""
        if playing and self.finished and self.shown_s >= self.history.end_s:
            self.shown_s = 0.0
        self.playing = playing

    def seek(self, t_s: float) -> None:
        """Pause and show time ``t_s`` (within what has been simulated)."""
        self.playing = False
        self.shown_s = min(max(t_s, 0.0), self.history.end_s)

    def status(self) -> str:
        """One line: how the run stands."""
        result, end = self.source.result, self.history.end_s
        if isinstance(result, Exception):
            return f"run failed: {one_line(result, 200)}"
        if result is None:
            return f"simulated to {hours_minutes(end)} h:mm" + ("" if self.playing else ", paused")
        s = result.summary
        line = f"ended at {hours_minutes(s['end_time_h'] * 3600.0)} h:mm ({s['end_reason']})"
        dilation = s.get("dilation_at_expulsion_cm")
        if dilation is not None and math.isfinite(dilation):
            line += f", lumen {dilation:.2f} cm"
        return line
