"""Files a run leaves behind: trajectory.csv, summary.json, comparison tables.

Writes are all-or-nothing: each file goes to a temporary name in the same folder and is
renamed into place, so an interrupted or failed run never leaves a half-written file.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cervixmj.trajectory import Trajectory


def atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def csv_text(columns: dict[str, np.ndarray]) -> str:
    names = list(columns)
    rows = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    lines = [",".join(names)]
    lines += [",".join(repr(v) for v in row.tolist()) for row in rows]  # exact round trip
    return "\n".join(lines) + "\n"


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.atleast_1d(data[name]) for name in data.dtype.names}


def write_run(traj: Trajectory, out_dir: str | Path) -> Path:
    """``out_dir/trajectory.csv`` and ``out_dir/summary.json``."""
    out = Path(out_dir)
    atomic_write(out / "trajectory.csv", csv_text(traj.columns))
    atomic_write(out / "summary.json", json.dumps(_jsonable(traj.summary), indent=2) + "\n")
    return out


def write_table(rows: Sequence[dict[str, Any]], csv_path: Path, md_path: Path) -> str:
    """A list of same-keyed dicts as CSV and as a Markdown table; returns the Markdown."""
    keys = list(rows[0])

    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return "" if not math.isfinite(v) else f"{v:.4g}"
        return str(v)

    csv_lines = [",".join(keys)] + [",".join(fmt(r[k]) for k in keys) for r in rows]
    md_lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    md_lines += ["| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in rows]
    md = "\n".join(md_lines) + "\n"
    atomic_write(csv_path, "\n".join(csv_lines) + "\n")
    atomic_write(md_path, md)
    return md
