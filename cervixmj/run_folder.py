"""What a run folder read back must be before anything shows it: the run the model could
have written (``outputs.load_run`` reads the files, this module judges them).

A saved run is data on disk that anything may have edited or cut short, and render, record
and view trust it: a NaN in a column, a time that goes back, a summary that says the
balloon was expelled when the trajectory never took it past the os, or parameters edited
after the run would give a video of a run that never happened, a traceback, or a viewer
that never starts. Every check is one a genuine run passes by construction, with a margin
that rounding cannot cross:

* the columns are the model's own (their names from ``simulation.sampled``), all finite
  (``desired_rate_cm_per_h`` may be NaN throughout: a law with no set point), time starts
  at 0 and increases row by row;
* the joint positions start at the model's initial pose and give the kinematic columns
  (dilation, effacement, angles, loop closure) with the summary's parameters, as the loop
  computed them; every arm inside the mechanism's bounds (``simulation.physical_bounds``'
  1 % of l);
* the summary ends where the trajectory ends (or where the device's end event left it),
  for its own reason: ``max_time`` at ``max_time_h``, ``full_dilation`` at the full
  dilation, a device's event where the device's own check says it happened (and nowhere
  before); its final dilation and effacement are the columns' there, and the device's
  summary fields are set or empty as the device writes them for that end.

Each refusal is a ParameterError of one line naming the file and the row or key.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from cervixmj import devices, variants
from cervixmj import params as params_mod
from cervixmj.induction import Induction
from cervixmj.parameter import ParameterError, one_line, saved_run
from cervixmj.simulation import Layout, sampled
from cervixmj.trajectory import Trajectory

#: The columns every solver writes (simulation.sampled, reference.solve).
CORE_COLUMNS = ("time_s", "dilation_cm", "effacement_cm", "dilation_rate_cm_per_h",
                "desired_rate_cm_per_h", "k1_Nm_per_rad", "k2_N_per_m", "traction_N")
#: NaN throughout where the tissue law has no set point (laws/base.py)
MAY_BE_NAN = "desired_rate_cm_per_h"
#: The summary's fields every run has (trajectory.summarize), and their JSON types.
SUMMARY_TYPES = {"model": str, "scenario": str, "device": str, "tissue_law": str,
                 "end_reason": str, "end_time_h": float, "final_dilation_cm": float,
                 "final_effacement_cm": float, "params": dict}
#: The mechanism's bounds: the share of l that simulation.physical_bounds allows beyond them.
BOUND_SHARE = 0.01
#: How far a kinematic column may be from what the joint positions give, as a share of
#: the cervix width l + s_init (a resampled run interpolates both; rounding is 1e-16).
KINEMATIC_SHARE = 1e-6
MAX_TIME, FULL_DILATION = "max_time", "full_dilation"
#: How far past a device's event the state that must show it is taken, as a share of the
#: joint positions' last stretch into it: the event row itself lies on the event's threshold.
PAST_END = 1e-3


def _shown(value: Any) -> str:
    return one_line(repr(value), 40)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def non_finite(value: Any, key: str = "") -> Iterator[str]:
    """The keys (dotted) of the NaN or infinite numbers in a parsed summary: a run writes
    null where it has no number."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield from non_finite(v, f"{key}.{k}" if key else str(k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from non_finite(v, f"{key}[{i}]")
    elif isinstance(value, float) and not math.isfinite(value):
        yield key


def induction_of(summary: Any, where: str) -> Induction:
    """The Induction a parsed summary.json describes: its fields present and typed, its
    parameters valid for its model, its scenario one of the scenarios, its device and
    tissue law those of its parameters."""
    if not isinstance(summary, dict):
        raise ParameterError(f"{where}: summary.json holds {type(summary).__name__}, not a run's summary")
    bad = next(non_finite(summary), None)
    if bad is not None:
        raise ParameterError(f"{where}: summary.json {bad} is not a finite number (a run writes "
                             "null where it has none)")
    for key, kind in SUMMARY_TYPES.items():
        value = summary.get(key)
        if not (_is_number(value) if kind is float else isinstance(value, kind)):
            what = "missing" if key not in summary else f"= {_shown(value)}"
            raise ParameterError(f"{where}: summary.json {key} {what}: must be "
                                 f"{'a number' if kind is float else 'a ' + kind.__name__}")
    model = summary["model"]
    if model not in variants.REGISTRY:
        raise ParameterError(f"{where}: summary.json model = {_shown(model)}: must be one of "
                             f"{', '.join(variants.REGISTRY)}")
    try:
        with saved_run():  # a schedule file it names need not exist any more
            p = params_mod.load(overrides=summary["params"], model=model)
    except ParameterError as exc:
        raise ParameterError(f"{where}: summary.json params: {exc}") from None
    try:
        induction = Induction(p, summary["scenario"], model)
    except ParameterError as exc:
        raise ParameterError(f"{where}: summary.json: {exc}") from None
    for key in ("device", "tissue_law"):
        if summary[key] != getattr(p, key):
            raise ParameterError(f"{where}: summary.json {key} = {_shown(summary[key])}, but its "
                                 f"params say {key} = {getattr(p, key)!r}")
    return induction


def check(run: Trajectory, where: str, joints: dict[str, np.ndarray] | None = None) -> None:
    """Refuse (ParameterError, one line) a run that its model could not have written;
    ``joints``: joint_positions.csv's columns, for a run with joint positions (its qpos)."""
    cols = run.columns
    layout = _layout(run, where) if run.qpos is not None else None
    _check_names(cols, _expected_columns(layout, run), where)
    _check_finite(cols, "trajectory.csv", where, MAY_BE_NAN)
    _check_time(cols["time_s"], where)
    if layout is not None:
        _check_rows(cols["time_s"], joints["time_s"], where)
        _check_finite(joints, "joint_positions.csv", where)
        _check_joints(run, layout, list(joints)[1:], where)
    _check_bounds(run, where)
    _check_end(run, layout, where)


def _layout(run: Trajectory, where: str) -> Layout:
    """The compiled model of the run's parameters, as the loop laid it out."""
    p = run.params
    try:
        model = run.induction.variant.build(p)
    except ParameterError as exc:
        raise ParameterError(f"{where}: summary.json: {exc}") from None
    except Exception as exc:
        raise ParameterError(f"{where}: summary.json params: the {run.model} model cannot be built "
                             f"from them ({one_line(exc, 200)})") from None
    return Layout(run.induction.variant, p, model)


def _fake_log(layout: Layout, t: np.ndarray, qpos: np.ndarray, fill: float) -> np.ndarray:
    """A per-step log of the rows ``t`` with these joint positions and ``fill`` elsewhere."""
    log = np.full((len(t), layout.width), fill)
    log[:, 0] = t
    log[:, layout.blocks["qpos"]] = qpos
    return log


def _expected_columns(layout: Layout | None, run: Trajectory) -> list[str]:
    """The columns the loop writes for this model and device (those of every solver for a
    run without joint positions: a reference run)."""
    if layout is None:
        return list(CORE_COLUMNS)
    t = np.array([0.0, 1.0])
    return list(sampled(layout, run.params, _fake_log(layout, t, layout.model.qpos0[None].repeat(2, 0),
                                                      0.0), t)[0])


def _check_names(cols: dict[str, np.ndarray], expected: list[str], where: str) -> None:
    missing = [name for name in expected if name not in cols]
    if missing:
        raise ParameterError(f"{where}: trajectory.csv lacks the column {missing[0]!r}"
                             + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
    if len(cols["time_s"]) < 2:
        raise ParameterError(f"{where}: trajectory.csv holds no run (fewer than two rows)")
    if len(expected) > len(CORE_COLUMNS):  # (a run without joint positions: the core ones)
        extra = [name for name in cols if name not in expected]
        if extra:
            raise ParameterError(f"{where}: trajectory.csv has a column {extra[0]!r}, which no run "
                                 "of this model and device writes")


def _check_finite(cols: dict[str, np.ndarray], file: str, where: str, may_be_nan: str = "") -> None:
    time_s = cols["time_s"]
    for name, values in cols.items():
        if name == may_be_nan and np.isnan(values).all():
            continue
        bad = ~np.isfinite(values)
        if bad.any():
            i = int(np.argmax(bad))
            at = f" (t = {time_s[i]:.6g} s)" if name != "time_s" and np.isfinite(time_s[i]) else ""
            also = " (or NaN throughout)" if name == may_be_nan else ""
            raise ParameterError(f"{where}: {file} row {i + 1}{at}: {name} = {values[i]}; a run "
                                 f"writes finite numbers{also}")


def _check_time(time_s: np.ndarray, where: str) -> None:
    if time_s[0] != 0.0:
        raise ParameterError(f"{where}: trajectory.csv row 1: time_s = {time_s[0]:.6g}; a run starts at 0")
    back = np.diff(time_s) <= 0.0
    if back.any():
        i = int(np.argmax(back)) + 1
        raise ParameterError(f"{where}: trajectory.csv row {i + 1}: time_s = {time_s[i]:.6g} after "
                             f"{time_s[i - 1]:.6g}; time must increase row by row")


def _check_rows(time_s: np.ndarray, joint_time: np.ndarray, where: str) -> None:
    """joint_positions.csv on trajectory.csv's rows, time for time."""
    if len(joint_time) != len(time_s):
        raise ParameterError(f"{where}: joint_positions.csv has {len(joint_time)} rows, trajectory.csv "
                             f"{len(time_s)}: they are written on the same rows")
    off = joint_time != time_s
    if off.any():
        i = int(np.argmax(off))
        raise ParameterError(f"{where}: joint_positions.csv row {i + 1}: time_s = {joint_time[i]:.6g}, "
                             f"but trajectory.csv's row {i + 1} is at {time_s[i]:.6g}")


def _check_joints(run: Trajectory, layout: Layout, names: list[str], where: str) -> None:
    """The joint positions: from the model's initial pose, and giving the
    trajectory's kinematic columns with the run's parameters."""
    start = layout.model.qpos0
    off = np.abs(run.qpos[0] - start) > 1e-12 * np.maximum(1.0, np.abs(start))
    if off.any():
        k = int(np.argmax(off))
        raise ParameterError(f"{where}: joint_positions.csv row 1: {names[k]} = {run.qpos[0, k]:.6g}, "
                             f"but the model of these parameters starts at "
                             f"{start[k]:.6g} (a run starts from its model's pose)")
    t, p = run["time_s"], run.params
    ours = sampled(layout, p, _fake_log(layout, t, run.qpos, 0.0), t)[0]
    other = sampled(layout, p, _fake_log(layout, t, run.qpos, 1.0), t)[0]
    tol = KINEMATIC_SHARE * (p.wall_thickness_cm + p.initial_opening_cm)
    for name, given in ours.items():
        if name == "time_s" or not np.array_equal(given, other[name]):
            continue  # (not of the joint positions alone)
        saved = run[name]
        off = ~(np.abs(saved - given) <= tol + 1e-9 * np.abs(given))
        if off.any():
            i = int(np.argmax(off))
            raise ParameterError(
                f"{where}: trajectory.csv row {i + 1} (t = {t[i]:.6g} s): {name} = {saved[i]:.6g}, but "
                f"joint_positions.csv gives {given[i]:.6g} with the summary's parameters "
                f"(wall_thickness_cm = {p.wall_thickness_cm:g}, initial_opening_cm = "
                f"{p.initial_opening_cm:g})")


def _bounds(p: params_mod.Params) -> dict[str, tuple[float, float]]:
    """Each kinematic column's range on the mechanism (Eq. 4), with physical_bounds'
    tolerance: dilation is twice the opening radius s_init + P1, P1 and P2 in [0, l]."""
    l, s0 = p.wall_thickness_cm, p.initial_opening_cm
    tol = BOUND_SHARE * l
    return {"dilation_cm": (2.0 * (s0 - tol), 2.0 * (s0 + l + tol)),
            "effacement_cm": (-tol, l + tol),
            "closure_error_cm": (0.0, tol)}


def _check_bounds(run: Trajectory, where: str) -> None:
    p = run.params
    for name, values in run.columns.items():
        base = name.rsplit("_arm", 1)[0]
        if base not in _bounds(p):
            continue
        lo, hi = _bounds(p)[base]
        out = ~((values >= lo) & (values <= hi))
        if out.any():
            i = int(np.argmax(out))
            raise ParameterError(
                f"{where}: trajectory.csv row {i + 1} (t = {run['time_s'][i]:.6g} s): {name} = "
                f"{values[i]:.6g} is outside the mechanism's [{lo:.4g}, {hi:.4g}] for "
                f"wall_thickness_cm = {p.wall_thickness_cm:g}, initial_opening_cm = {p.initial_opening_cm:g}")


def _check_end(run: Trajectory, layout: Layout | None, where: str) -> None:
    """The summary's end: where the trajectory ends (or its device's event), for a reason
    the rows bear out, with the final values of the columns there."""
    s, p, t = run.summary, run.params, run["time_s"]
    reason, end_s = s["end_reason"], s["end_time_h"] * 3600.0
    events = devices.get(p.device).events
    reasons = (MAX_TIME, *run.induction.variant.end_conditions, *events)
    if reason not in reasons:
        raise ParameterError(f"{where}: summary.json end_reason = {_shown(reason)}: a run of this "
                             f"model ends with {', '.join(repr(r) for r in reasons)}")
    tol_s = 1e-9 * max(1.0, t[-1])
    if not t[0] < end_s <= t[-1] + tol_s:
        raise ParameterError(f"{where}: summary.json end_time_h = {s['end_time_h']:.6g}, but "
                             f"trajectory.csv runs from 0 to {t[-1] / 3600:.6g} h")
    after = t > end_s + tol_s
    if after.any() and not (reason in events and layout is not None and layout.binding.releases):
        raise ParameterError(f"{where}: summary.json end_time_h = {s['end_time_h']:.6g} "
                             f"({reason}), but trajectory.csv runs on to {t[-1] / 3600:.6g} h")
    held = ~after
    _check_reason(run, reason, end_s, held, where)
    ends = np.flatnonzero(np.abs(t - end_s) <= tol_s)
    end = int(ends[-1]) if len(ends) else None  # (a resampled run, phantom/runs.py, may
    if end is not None:                          # have no row at a device's event)
        _check_final(run, end, where)
    if layout is not None:
        states = _device_states(layout, run.qpos)
        if layout.binding.checks:
            _check_device(run, layout, states, reason, end_s, held, where)
        _check_device_summary(run, layout, states, reason, end_s, held, end, where)


def _check_final(run: Trajectory, end: int, where: str) -> None:
    """The summary's final dilation and effacement: the columns' at the end row."""
    p = run.params
    tol = KINEMATIC_SHARE * (p.wall_thickness_cm + p.initial_opening_cm)
    for key, column in (("final_dilation_cm", "dilation_cm"), ("final_effacement_cm", "effacement_cm")):
        saved, at_end = run.summary[key], float(run[column][end])
        if not abs(saved - at_end) <= tol + 1e-9 * abs(at_end):
            raise ParameterError(f"{where}: summary.json {key} = {saved:.6g}, but trajectory.csv's "
                                 f"{column} is {at_end:.6g} at the end (row {end + 1})")


def _check_reason(run: Trajectory, reason: str, end_s: float, held: np.ndarray, where: str) -> None:
    """max_time at max_time_h (within a step); full dilation reached at the end and nowhere
    before (the loop stops there)."""
    p, t, dilation = run.params, run["time_s"], run["dilation_cm"]
    max_s, step_s = p.max_time_h * 3600.0, p.timestep_s
    if reason == MAX_TIME and not max_s * (1.0 - 1e-9) <= end_s:
        raise ParameterError(f"{where}: summary.json end_reason = {reason!r} at end_time_h = "
                             f"{end_s / 3600:.6g}, before max_time_h = {p.max_time_h:g}")
    if end_s > max_s + step_s * (1.0 + 1e-9):
        raise ParameterError(f"{where}: summary.json end_time_h = {end_s / 3600:.6g} is past "
                             f"max_time_h = {p.max_time_h:g} (and a timestep)")
    if FULL_DILATION not in run.induction.variant.end_conditions:
        return
    full = p.full_dilation_cm
    tol = 1e-6 * (p.wall_thickness_cm + p.initial_opening_cm)
    if reason == FULL_DILATION:
        at_end = float(np.interp(end_s, t, dilation))
        if not abs(at_end - full) <= tol:
            raise ParameterError(f"{where}: summary.json end_reason = {reason!r}, but trajectory.csv's "
                                 f"dilation_cm is {at_end:.6g} at the end, not {full:.6g}")
    before = held & (t < end_s * (1.0 - 1e-12)) if reason != MAX_TIME else held
    over = before & ~(dilation < full + tol)
    if over.any():
        i = int(np.argmax(over))
        raise ParameterError(f"{where}: trajectory.csv row {i + 1} (t = {t[i]:.6g} s): dilation_cm = "
                             f"{dilation[i]:.6g} reached full dilation ({full:.6g}), but summary.json "
                             f"end_reason = {reason!r}")


def _device_states(layout: Layout, qpos: np.ndarray) -> np.ndarray:
    """The device's state at each row, as far as the joint positions give it (sensor
    readings, e.g. contact forces, are not saved: zero)."""
    return layout.binding.state(qpos, np.zeros((len(qpos), layout.model.nsensordata)))


def _event(layout: Layout, state: np.ndarray, t_s: float, p: params_mod.Params) -> str | None:
    """The device's end event at a state, or None (a failure it reports is no event)."""
    said = layout.binding.check(state, t_s, p)
    return said if isinstance(said, str) else None


def _check_device(run: Trajectory, layout: Layout, states: np.ndarray, reason: str, end_s: float,
                  held: np.ndarray, where: str) -> None:
    """The device's end event where the summary says, and nowhere before: its own check on
    the rows before the end, and on the state just past it."""
    p, t, qpos = run.params, run["time_s"], run.qpos
    event = reason in layout.device.events
    before = held & (t < end_s * (1.0 - 1e-12)) if event else held
    for i in np.flatnonzero(before & layout.binding.may_end(states)):
        said = _event(layout, states[i], float(t[i]), p)
        if said is not None:
            raise ParameterError(f"{where}: trajectory.csv row {i + 1} (t = {t[i]:.6g} s): the device "
                                 f"is {said} there, but summary.json end_reason = {reason!r} at "
                                 f"{end_s / 3600:.6g} h")
    if event:
        past = _state_past_end(layout, t, qpos, states, end_s, held, p.timestep_s)
        if _event(layout, past, end_s, p) != reason:
            raise ParameterError(f"{where}: summary.json end_reason = {reason!r} at {end_s / 3600:.6g} h, "
                                 "but the joint positions do not take the device there")


def _state_past_end(layout: Layout, t: np.ndarray, qpos: np.ndarray, states: np.ndarray,
                    end_s: float, held: np.ndarray, step_s: float) -> np.ndarray:
    """The device's state just after the end: at the first row after it where the run
    went on without the device, else a little (PAST_END of the last stretch, which is at
    least half a step: more than rounding) along the joint positions' way into the end."""
    after = np.flatnonzero(~held)
    if len(after):
        return states[after[0]]
    last = int(np.flatnonzero(held)[-1])
    prev = int(np.flatnonzero(t <= end_s - 0.5 * min(step_s, end_s))[-1])
    ahead = qpos[last] + PAST_END * (qpos[last] - qpos[prev])
    return _device_states(layout, ahead[None])[0]


def _check_device_summary(run: Trajectory, layout: Layout, states: np.ndarray, reason: str,
                          end_s: float, held: np.ndarray, end: int | None, where: str) -> None:
    """The device's summary fields as it writes them for this end: present; a number or
    null where it writes one or none (no expulsion time for a run that reached max_time);
    and, at an end row, the value itself where it follows from the columns, parameters
    and end alone (not from its per-step state, which a run folder does not keep: the
    fields that stay the same when every state value is moved by 1)."""
    rows = np.flatnonzero(held)
    cols = {k: v[rows] for k, v in run.columns.items()}
    steps = slice(0, len(rows) - 1 if reason in layout.device.events else len(rows))
    ours = layout.binding.summary(states[rows], steps, cols, reason, end_s, run.params)
    moved = layout.binding.summary(states[rows] + 1.0, steps, cols, reason, end_s, run.params)
    s, tol = run.summary, KINEMATIC_SHARE * (run.params.wall_thickness_cm + run.params.initial_opening_cm)
    for key, value in ours.items():
        if key not in s:
            raise ParameterError(f"{where}: summary.json lacks {key!r} (end_reason {reason!r})")
        empty = value is None or (isinstance(value, float) and math.isnan(value))
        if empty != (s[key] is None) or (not empty and _is_number(value) and not _is_number(s[key])):
            raise ParameterError(f"{where}: summary.json {key} = {_shown(s[key])}, but a run that "
                                 f"ended with {reason!r} has {'none' if empty else 'a number'} there")
        if (end is not None and not empty and _is_number(value) and moved[key] == value
                and not abs(s[key] - value) <= tol + 1e-9 * abs(value)):
            raise ParameterError(f"{where}: summary.json {key} = {_shown(s[key])}, but the run's "
                                 f"columns and parameters give {value:.6g}")
