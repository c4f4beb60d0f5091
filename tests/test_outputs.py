"""Every file is written one way (outputs.atomic_path: whole or not at all, nothing left
behind) and every CSV by one writer (outputs.csv_text); a run folder is written without
compiling its model."""

from __future__ import annotations

import json
import os

import mujoco
import numpy as np
import pyarrow as pa
import pytest

from cervixmj import outputs, sweep, variants
from cervixmj.induction import Induction
from cervixmj.params import defaults
from cervixmj.simulation import simulate


@pytest.fixture(scope="module")
def short_run():
    return simulate(Induction(defaults("quarter").replace(max_time_h=1.0), "pin"))


def _table() -> pa.Table:
    return sweep._table([{"induction": 0, "x": 1.5, "status": "ok"}])


def _sweep_csv(path):
    sweep._write_table(_table(), path.with_suffix(".csv"))


def _sweep_parquet(path):
    sweep._write_table(_table(), path.with_suffix(".parquet"))


def _render(path):
    from cervixmj import render

    render.write(np.zeros((2, 16, 16, 3), dtype=np.uint8), path.with_suffix(".mp4"), "mp4", 2)


def _text(path):
    outputs.atomic_write(path.with_suffix(".csv"), "a\n1.0\n")


WRITERS = {"atomic_write": _text, "sweep csv": _sweep_csv, "sweep parquet": _sweep_parquet,
           "render mp4": _render}


@pytest.mark.parametrize("writer", WRITERS)
def test_a_failed_write_leaves_the_old_file_and_nothing_else(tmp_path, monkeypatch, writer):
    """The disk fills up as the finished file is renamed into place (the last thing a write
    does): the old file stays as it was, and no temporary file is left (sweep.py left its
    ``.tmp`` behind before)."""
    path = tmp_path / "out"
    WRITERS[writer](path)  # a previous good write
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def full(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(Exception, match="space"):
        WRITERS[writer](path)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_a_writer_that_fails_half_way_leaves_nothing(tmp_path, monkeypatch):
    """pyarrow raises after writing half a parquet file: no file, no temporary one."""
    def half(table, where):
        with open(where, "wb") as fh:
            fh.write(b"PAR1 half")
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(sweep.pq, "write_table", half)
    with pytest.raises(OSError):
        _sweep_parquet(tmp_path / "results")
    assert list(tmp_path.iterdir()) == []


def test_a_failed_recording_leaves_nothing(tmp_path, monkeypatch, short_run):
    from cervixmj import recording

    def broken(rec, run):
        raise RuntimeError("logging failed")

    monkeypatch.setattr(recording, "_log_all", broken)
    with pytest.raises(RuntimeError, match="logging failed"):
        recording.record(short_run, tmp_path / "r.rrd")
    assert list(tmp_path.iterdir()) == []


def test_the_csv_writer_round_trips_numbers_and_quotes_text(tmp_path):
    x = np.array([0.1, 1 / 3, 1e-300, np.nan, -2.0])
    text = outputs.csv_text({"time_s": np.arange(5), "x": x}, comments=["made by a test"])
    assert text.splitlines()[:3] == ["# made by a test", "time_s,x", "0.0,0.1"]
    outputs.atomic_write(tmp_path / "t.csv", text.split("\n", 1)[1])
    back = outputs.read_csv(tmp_path / "t.csv")
    np.testing.assert_array_equal(back["x"], x)  # to the bit, NaN included
    cells = outputs.csv_text({"status": ["ok", "failed: a, b", None], "flag": [True, False, None],
                              "n": [1, 2, 3], "v": [1.5, None, 2.0]})
    assert cells.splitlines() == ["status,flag,n,v", "ok,true,1,1.5", '"failed: a, b",false,2,',
                                  ",,3,2.0"]
    assert "induction,x,status\n0,1.5,ok\n" == outputs.csv_text(_table().to_pydict())


def test_the_files_get_the_usual_mode(tmp_path):
    for writer in WRITERS.values():
        writer(tmp_path / "f")
    mode = 0o666 & ~outputs._UMASK
    assert sorted((p.name, p.stat().st_mode & 0o777) for p in tmp_path.iterdir()) == sorted(
        (p.name, mode) for p in tmp_path.iterdir())


def _compiled_names(model: mujoco.MjModel) -> list[str]:
    names = []
    for j in range(model.njnt):
        name, kind = model.joint(j).name, model.jnt_type[j]
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            names += [f"{name}_{a}_m" for a in "xyz"] + [f"{name}_q{a}" for a in "wxyz"]
        elif kind == mujoco.mjtJoint.mjJNT_BALL:
            names += [f"{name}_q{a}" for a in "wxyz"]
        else:
            names.append(f"{name}_rad" if kind == mujoco.mjtJoint.mjJNT_HINGE else f"{name}_m")
    return names


@pytest.mark.parametrize("model", list(variants.REGISTRY))
def test_joint_columns_are_named_from_the_spec_as_the_compiled_model_orders_them(model):
    variant = variants.get(model)
    for device in variant.devices:
        p = defaults(model).replace(device=device)
        names = outputs.joint_names(variant.spec(p))
        compiled = variant.build(p)
        assert names == _compiled_names(compiled) and len(names) == compiled.nq, device


def test_write_run_compiles_no_model(tmp_path, monkeypatch, short_run):
    def refused(*args, **kwargs):
        raise AssertionError("write_run compiled a model")

    monkeypatch.setattr(mujoco.MjSpec, "compile", refused)
    monkeypatch.setattr(variants, "compile_spec", refused)
    out = outputs.write_run(short_run, tmp_path / "run")
    back = outputs.read_csv(out / "joint_positions.csv")
    np.testing.assert_array_equal(np.column_stack(list(back.values())[1:]), short_run.qpos)


# --- a run folder read back: refused unless its model could have written it (run_folder.py)
@pytest.fixture(scope="module")
def saved_runs(tmp_path_factory):
    """Run folders: a short full run (0.2 h, max_time) and one to the balloon's expulsion."""
    base = tmp_path_factory.mktemp("saved")
    short = defaults("full").replace(max_time_h=0.2)
    expelled = defaults("full").replace(post_expulsion_h=0.1)
    return {name: outputs.write_run(simulate(Induction(p, "pin", "full")), base / name)
            for name, p in (("short", short), ("expelled", expelled))}


def _copy(src, dst):
    dst.mkdir()
    for f in src.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
    return dst


def _cells(name, *rows_values):
    """A damage: set column ``name`` at each (row, value) of a CSV."""
    def damage(cols):
        for row, value in rows_values:
            cols[name][row] = value
    return damage


def _csv(file, change):
    def damage(folder):
        cols = outputs.read_csv(folder / file)
        change(cols)
        (folder / file).write_text(outputs.csv_text(cols))
    return damage


def _both(change):
    """The same change to trajectory.csv and joint_positions.csv (e.g. their time)."""
    def damage(folder):
        _csv("trajectory.csv", change)(folder)
        _csv("joint_positions.csv", change)(folder)
    return damage


def _summary(change):
    def damage(folder):
        summary = json.loads((folder / "summary.json").read_text())
        change(summary)
        (folder / "summary.json").write_text(json.dumps(summary))
    return damage


def _drop(file, name):
    return _csv(file, lambda cols: cols.pop(name))


def _cut(rows):
    return _both(lambda cols: [cols.__setitem__(k, v[:rows]) for k, v in list(cols.items())])


def _beyond_the_mechanism(folder):
    """A run without joint positions whose dilation is wider than the cervix can open."""
    (folder / "joint_positions.csv").unlink()
    for name in ("dilation_cm", *(f"dilation_cm_arm{k}" for k in range(4))):
        _csv("trajectory.csv", _cells(name, (3, 2 * 2.25 + 0.5)))(folder)


TAMPERED = {  # (run, damage, what the one line must say)
    "NaN in trajectory.csv": ("short", _csv("trajectory.csv", _cells("dilation_cm", (2, np.nan))),
                              "trajectory.csv row 3 (t = 120 s): dilation_cm = nan"),
    "inf in joint_positions.csv": ("short", _csv("joint_positions.csv", _cells("P1_0_m", (2, np.inf))),
                                   "joint_positions.csv row 3 (t = 120 s): P1_0_m = inf"),
    "time going back": ("short", _both(_cells("time_s", (3, 100.0))),
                        "trajectory.csv row 4: time_s = 100 after 120; time must increase"),
    "time repeated": ("short", _both(_cells("time_s", (3, 120.0))), "time_s = 120 after 120"),
    "negative dilation": ("short", _csv("trajectory.csv", _cells("dilation_cm", (2, -5.0))),
                          "dilation_cm = -5, but joint_positions.csv gives"),
    "dilation beyond the mechanism": ("short", _beyond_the_mechanism,
                                      "dilation_cm = 5 is outside the model's [-0.045, 4.545]"),
    "expelled, says the summary": ("short", _summary(lambda s: s.update(
        end_reason="expelled", expulsion_time_h=0.2, dilation_at_expulsion_cm=0.04)),
        "end_reason = 'expelled' at 0.2 h, but the joint positions do not take the device there"),
    "full dilation, says the summary": ("short", _summary(lambda s: s.update(end_reason="full_dilation")),
                                        "end_reason = 'full_dilation', but trajectory.csv's dilation_cm"),
    "not expelled, says the summary": ("expelled", _summary(lambda s: s.update(end_reason="max_time")),
                                       "but trajectory.csv runs on to"),
    "an earlier expulsion time": ("expelled", _summary(lambda s: s.update(expulsion_time_h=0.5)),
                                  "expulsion_time_h = 0.5, but the run's columns and parameters give"),
    "one arm's spring edited": ("short", _csv("trajectory.csv", _cells("k1_Nm_per_rad_arm2", (5, 7.0))),
                                "k1_Nm_per_rad = 0.0996718, but the mean of its arms' columns is 1.82475"),
    "a negative spring": ("short", _csv("trajectory.csv", lambda c: [c[k].__setitem__(5, -1.0) for k in c
                                                                     if k.startswith("k2_N_per_m")]),
                          "k2_N_per_m = -1 is outside the model's [0, inf]"),
    "the balloon moved in joint_positions.csv": (
        "short", _csv("joint_positions.csv", _cells("balloon_y_m", (4, 0.17))),
        "row 5 (t = 240 s): balloon_y_cm = -1.74845e-15, but joint_positions.csv gives 17"),
    "a recoil that was not": ("short", _summary(lambda s: s.update(dilation_after_expulsion_cm=1.0)),
                              "dilation_after_expulsion_cm = 1.0, but trajectory.csv ends at the end time"),
    "another recoil": ("expelled", _summary(lambda s: s.update(dilation_after_expulsion_cm=1.0)),
                       "dilation_after_expulsion_cm = 1.0, but trajectory.csv's last row gives"),
    "no end_reason": ("short", _summary(lambda s: s.pop("end_reason")), "summary.json end_reason missing"),
    "no end_time_h": ("short", _summary(lambda s: s.pop("end_time_h")), "summary.json end_time_h missing"),
    "NaN dilation at expulsion": ("expelled", _summary(lambda s: s.update(
        dilation_at_expulsion_cm=float("nan"))), "dilation_at_expulsion_cm is not a finite number"),
    "a wrong final dilation": ("short", _summary(lambda s: s.update(final_dilation_cm=1.0)),
                               "final_dilation_cm = 1, but trajectory.csv's dilation_cm is"),
    "an unknown scenario": ("short", _summary(lambda s: s.update(scenario="sideways")),
                            "scenario 'sideways': must be one of"),
    "an unknown parameter": ("short", _summary(lambda s: s["params"].update(params_wall5=5)),
                             "summary.json params: unknown parameter 'params_wall5'"),
    "the wall thickness edited": ("short", _summary(lambda s: s["params"].update(wall_thickness_cm=5.0)),
                                  "effacement_cm = 0.0246166, but joint_positions.csv gives"),
    "the initial opening edited": ("short", _summary(lambda s: s["params"].update(initial_opening_cm=1.0)),
                                   "trajectory.csv row 1 (t = 0 s): dilation_cm = 0, but joint_positions.csv "
                                   "gives 2"),
    "the fill edited": ("short", _summary(lambda s: s["params"].update(balloon_fill_ml=60.0)),
                        "joint_positions.csv row 1: balloon_z_m = 0.0192657, but the model of these "
                        "parameters starts at 0.0242759"),
    "no dilation_cm column": ("short", _drop("trajectory.csv", "dilation_cm"),
                              "trajectory.csv lacks the column 'dilation_cm'"),
    "no balloon columns": ("short", _csv("trajectory.csv", lambda c: [c.pop(k) for k in list(c)
                                                                       if k.startswith("balloon_")]),
                           "trajectory.csv lacks the column 'balloon_x_cm' (and 2 more)"),
    "cut short": ("short", _cut(8), "end_time_h = 0.2, but trajectory.csv runs from 0 to 0.116667 h"),
}


@pytest.mark.parametrize("case", TAMPERED)
def test_a_tampered_run_folder_is_refused_in_one_line_by_render_and_record(saved_runs, tmp_path, capsys,
                                                                          case):
    """Each was rendered or recorded without complaint, or failed with an internal error
    (a KeyError for a missing column or summary key): now one line naming the file and the
    row or key, exit 2, nothing written."""
    from cervixmj.cli import main

    run, damage, fragment = TAMPERED[case]
    folder = _copy(saved_runs[run], tmp_path / "run")
    damage(folder)
    for argv in (["record", "--run", str(folder), "--out", str(tmp_path / "x.rrd")],
                 ["render", "--run", str(folder), "--out", str(tmp_path / "x.gif"), "--gif"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"cervixmj: error: --run {str(folder)!r}: "), err
        assert fragment in err[0], err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_genuine_run_folders_load_as_they_were_written(saved_runs, tmp_path):
    """An expelled run that went on without the balloon, a reference run (no joint
    positions), a run sampled off its steps (7 s samples of 3 s steps)."""
    from cervixmj.reference import solve

    back = outputs.load_run(saved_runs["expelled"])
    assert back.summary["end_reason"] == "expelled" and back.summary["post_expulsion_h"] > 0.09
    reference = solve(Induction(defaults("quarter").replace(max_time_h=1.0), "pin"))
    assert outputs.load_run(outputs.write_run(reference, tmp_path / "ref")).qpos is None
    odd = simulate(Induction(defaults("quarter").replace(max_time_h=0.5, timestep_s=3.0,
                                                         sample_interval_s=7.0), "slide"))
    back = outputs.load_run(outputs.write_run(odd, tmp_path / "odd"))
    np.testing.assert_array_equal(back.qpos, odd.qpos)


def test_view_of_a_run_with_nan_refuses_in_one_line(saved_runs, tmp_path):
    """`view --run` of such a folder once never started and never failed."""
    import subprocess
    import sys

    folder = _copy(saved_runs["short"], tmp_path / "run")
    _csv("trajectory.csv", _cells("effacement_cm", (4, np.nan)))(folder)
    done = subprocess.run([sys.executable, "-m", "cervixmj.cli", "view", "--run", str(folder)],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [
        f"cervixmj: error: --run {str(folder)!r}: trajectory.csv row 5 (t = 240 s): effacement_cm = nan; "
        "a run writes finite numbers"]
