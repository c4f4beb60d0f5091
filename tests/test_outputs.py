"""Every file is written one way (outputs.atomic_path: whole or not at all, nothing left
behind) and every CSV by one writer (outputs.csv_text); a run folder is written without
compiling its model."""

from __future__ import annotations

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
