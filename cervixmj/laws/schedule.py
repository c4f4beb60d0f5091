"""K1(t) and K2(t) given as data: the paper's "any arbitrary trajectory of compliance values
versus time", read from a CSV file and interpolated linearly in time (held at the first and
last values outside it). No feedback: a stiffness per step, never a step taken again.

The file has ``time_s, k1_Nm_per_rad, k2_N_per_m``; a previous run's trajectory.csv has
these columns too, so a run's springs can be replayed. Where the file has per-arm columns
(``k1_Nm_per_rad_arm0`` ...) for as many arms as the model, each arm gets its own; otherwise
every arm gets the plain columns. The scenario still decides which springs are set: the
other stays at zero. docs/laws.md says how far a replay tracks the run it came from.
"""

from __future__ import annotations

import csv
import functools
import io
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cervixmj import control
from cervixmj.laws.base import MAX_STIFFNESS, LawRun, Observation, Passive, TissueLaw
from cervixmj.laws.paper_tissue import PAPER_TISSUE_CSV
from cervixmj.parameter import Bounds, ParameterError, files_checked, one_line, param, read_input

if TYPE_CHECKING:
    from cervixmj.params import Params

COLUMNS = ("time_s", "k1_Nm_per_rad", "k2_N_per_m")


@functools.lru_cache(maxsize=32)
def _read(path: str, mtime_ns: int) -> dict[str, np.ndarray]:
    where = f"parameter schedule_file = {path!r}"
    data = read_input(path, where + ":")
    try:  # quoted fields, a BOM, CRLF
        text = data.decode("utf-8-sig")
        rows = [r for r in csv.reader(io.StringIO(text, newline="")) if any(cell.strip() for cell in r)]
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ParameterError(f"{where}: not a readable CSV ({one_line(exc)})") from None
    if not rows:
        raise ParameterError(f"{where}: not a readable CSV (empty file)")
    if len(rows) < 2:
        raise ParameterError(f"{where}: a header line and no row of values")
    names = [cell.strip() for cell in rows[0]]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:  # which copy would be meant? (the last one won, silently)
        raise ParameterError(f"{where}: the column {one_line(twice[0], 60)!r} appears twice in the header")
    missing = [c for c in COLUMNS if c not in names]
    if missing:
        raise ParameterError(f"{where}: needs the columns {', '.join(COLUMNS)} (missing "
                             f"{', '.join(missing)})")
    values = np.empty((len(rows) - 1, len(names)))
    for line, row in enumerate(rows[1:], start=2):
        if [cell.strip() for cell in row] == names:
            raise ParameterError(f"{where}: the header appears again on line {line}")
        if len(row) != len(names):
            raise ParameterError(f"{where}: line {line} has {len(row)} values for {len(names)} columns")
        for j, cell in enumerate(row):
            try:
                values[line - 2, j] = float(cell)
            except ValueError:
                raise ParameterError(f"{where}: line {line}, column {names[j]}: "
                                     f"{one_line(cell, 40)!r} is not a number") from None
    table = {n: values[:, j] for j, n in enumerate(names)}
    checked = [n for n in names if n == "time_s" or n.startswith(("k1_", "k2_"))]
    for name in checked:
        bad = ~np.isfinite(table[name])
        if bad.any():
            raise ParameterError(f"{where}: line {int(np.argmax(bad)) + 2}, column {name}: "
                                 f"{table[name][bad][0]} is not a finite number")
    t = table["time_s"]
    if (np.diff(t) <= 0).any():
        raise ParameterError(f"{where}: time_s must increase row by row (line "
                             f"{int(np.argmax(np.diff(t) <= 0)) + 3} does not)")
    for name in checked[1:]:
        limit = MAX_STIFFNESS[0 if name.startswith("k1_") else 1]
        bad = ~((table[name] >= 0.0) & (table[name] <= limit))
        if bad.any():
            value = table[name][bad][0]
            why = ("is negative (a spring cannot push)" if value < 0
                   else f"is above {limit:g} (no tissue is stiffer)")
            raise ParameterError(f"{where}: line {int(np.argmax(bad)) + 2}, column {name}: {value:g} {why}; "
                                 f"must be in [0, {limit:g}]")
    return table


def read_schedule(path: str) -> dict[str, np.ndarray]:
    """The schedule's columns, checked: ParameterError naming the file otherwise."""
    p = Path(path)
    try:
        mtime_ns = p.stat().st_mtime_ns
    except OSError:
        raise ParameterError(f"parameter schedule_file = {path!r}: no such file") from None
    return _read(str(p), mtime_ns)


def schedule_path(p: Params) -> str:
    """The file the schedule law reads: ``schedule_file``, or the paper's tissue if unset."""
    return p.schedule_file or str(PAPER_TISSUE_CSV)


def arm_columns(table: dict[str, np.ndarray], n_arms: int) -> np.ndarray:
    """K per sample, arm and spring (samples x n_arms x 2)."""
    def spring(name: str) -> np.ndarray:
        per_arm = [f"{name}_arm{k}" for k in range(n_arms)]
        if n_arms > 1 and all(c in table for c in per_arm):  # each spring on its own
            return np.stack([table[c] for c in per_arm], axis=1)
        return np.repeat(table[name][:, None], n_arms, axis=1)

    return np.stack([spring("k1_Nm_per_rad"), spring("k2_N_per_m")], axis=-1)


class _Run(LawRun):
    def __init__(self, params: Sequence[Params], scenario: str, n_arms: int):
        super().__init__(len(params), n_arms)
        mask = np.array(control.controlled(scenario), dtype=float)
        self.tables = []
        for p in params:
            table = read_schedule(schedule_path(p))
            self.tables.append((table["time_s"], arm_columns(table, n_arms) * mask))
        self.shape = (n_arms, 2)
        self.table: np.ndarray | None = None  # K at every step (steps x nsim x n_arms x 2)
        self.k = np.zeros((self.nsim, *self.shape))  # of the step being taken

    def plan(self, t_steps: np.ndarray) -> None:
        """K at every step time, interpolated once per spring rather than once a step."""
        self.table = np.zeros((*t_steps.shape, *self.shape))
        for i, (times, values) in enumerate(self.tables):
            flat = values.reshape(len(times), -1)
            self.table[:, i] = np.stack([np.interp(t_steps[:, i], times, flat[:, j])
                                         for j in range(flat.shape[1])], axis=-1).reshape(-1, *self.shape)
        self.step_s = t_steps[1]

    def desired_cm_per_h(self, t_s: np.ndarray) -> np.ndarray:
        return np.full(np.shape(t_s), np.nan)  # no set point: the springs are given

    def springs(self, obs: Observation) -> np.ndarray:
        # step n is at n x timestep (weight 0 on the next row: row n exactly); a substep's
        # time falls between two rows
        x = np.asarray(obs.t_s) / self.step_s
        n = np.clip(np.floor(x + 1e-9).astype(int), 0, len(self.table) - 2)
        w = np.clip(x - n, 0.0, 1.0)[:, None, None]
        rows = np.arange(self.nsim)
        return (1.0 - w) * self.table[n, rows] + w * self.table[n + 1, rows]

    def passive(self, obs: Observation, ids: np.ndarray) -> Passive:
        self.k = np.where(ids[:, None, None], self.springs(obs), 0.0)
        return Passive(self.k, None, None, None)  # a stiffness alone

    def settle(self, after: Observation, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.k, np.zeros(self.nsim, dtype=bool)


class Schedule(TissueLaw):
    name = "schedule"
    parameters = (
        param("schedule_file", "", "", "schedule: CSV of time_s, k1_Nm_per_rad, k2_N_per_m "
              "(a previous run's trajectory.csv works); '' = the paper's tissue, K1(t) of the "
              "quarter model's pin run (cervixmj/data/paper_tissue.csv)", Bounds(text=True),
              owner="schedule"),
    )

    def check(self, p: Params) -> None:
        if p.tissue_law == self.name and files_checked():
            read_schedule(schedule_path(p))

    def start(self, params: Sequence[Params], scenario: str, n_arms: int) -> LawRun:
        return _Run(params, scenario, n_arms)


LAW = Schedule()
