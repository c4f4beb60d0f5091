"""Parameter sweeps: thousands of inductions, batched here or spread over a Dask cluster.

The sweep file names the model, the base parameters and either a ``[grid]`` (lists; their
Cartesian product) or a ``[sample]`` (n points in ``[sample.ranges]``, Latin hypercube or
Sobol', reproducible by seed). Points are cut into chunks; each chunk runs as one batch
(cervixmj.batch) and is written to ``DIR/chunks/`` as soon as it is done, so an interrupted
sweep re-run with the same ``--out`` computes only the missing chunks. The merged table is
``DIR/results.parquet`` and ``DIR/results.csv``: one row per induction with the varied
parameters, every scalar of summary.json, and ``status`` (``ok`` or the error).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cervixmj import params as params_mod
from cervixmj import variants
from cervixmj.control import SCENARIOS
from cervixmj.induction import Induction
from cervixmj.outputs import MARKER, atomic_path, atomic_write, csv_text
from cervixmj.parameter import one_line
from cervixmj.params import ParameterError

CHUNK_SIZE = 64
SAMPLERS = ("lhs", "sobol")


MAX_POINTS = 1_000_000


def table(cfg: Mapping[str, Any], key: str, what: str = "sweep file") -> dict[str, Any]:
    """The TOML table ``[key]`` of a sweep or sensitivity file ({} when absent)."""
    value = cfg.get(key, {})
    if not isinstance(value, dict):
        raise ParameterError(f"{what} key {key!r} = {value!r}: must be a table [{key}] of name = value")
    return value


def _grid_values(name: str, values: Any) -> list:
    """A grid's list for one parameter: non-empty, all numbers or all of one other type."""
    if not isinstance(values, list) or not values:
        raise ParameterError(f"[grid] {name!r}: must be a non-empty list")
    kinds = set()
    for v in values:
        if isinstance(v, bool):
            kinds.add("boolean")
        elif isinstance(v, int | float):
            kinds.add("number")
            if isinstance(v, int) and abs(v) > 1e300:
                raise ParameterError(f"[grid] {name!r}: {str(v)[:8]}... ({len(str(v))} digits) is too "
                                     "large for a number")
        elif isinstance(v, str):
            kinds.add("text")
        else:
            raise ParameterError(f"[grid] {name!r}: {v!r} is a {type(v).__name__}; a grid holds "
                                 "numbers or text")
    if len(kinds) > 1:
        raise ParameterError(f"[grid] {name!r} = {values!r}: mixes {' and '.join(sorted(kinds))}; "
                             "give one kind of value")
    return values


def model_and_scenario(cfg: Mapping[str, Any], what: str, model: str) -> tuple[str, str]:
    """A sweep's or calibration's ``model`` (default ``model``) and ``scenario`` (pin), checked."""
    model = cfg.get("model", model)
    if not isinstance(model, str) or model not in variants.REGISTRY:
        raise ParameterError(f"{what} model = {model!r}: must be one of "
                             f"{', '.join(repr(m) for m in variants.REGISTRY)}")
    scenario = cfg.get("scenario", "pin")
    if not isinstance(scenario, str) or scenario not in SCENARIOS:
        raise ParameterError(f"{what} scenario = {scenario!r}: must be one of {', '.join(SCENARIOS)}")
    return model, scenario


def points_from_config(cfg: Mapping[str, Any]) -> tuple[str, str, dict, list[dict[str, Any]]]:
    """(model, scenario, base parameters, varied parameters per point) from a sweep file."""
    unknown = set(cfg) - {"model", "scenario", "base", "grid", "sample"}
    if unknown:
        raise ParameterError(f"sweep file key {sorted(unknown)[0]!r}: expected model, scenario, "
                             "base, grid or sample")
    model, scenario = model_and_scenario(cfg, "sweep", variants.PAPER_MODEL)
    base = dict(table(cfg, "base"))
    if ("grid" in cfg) == ("sample" in cfg):
        raise ParameterError("sweep file needs exactly one of [grid] or [sample]")
    if "grid" in cfg:
        grid = {k: _grid_values(k, v) for k, v in table(cfg, "grid").items()}
        if not grid:
            raise ParameterError("[grid] is empty: name at least one parameter = [values]")
        for name in grid:
            params_mod.check_name(name)  # unknown names fail the file; bad values fail a row
        n_points = math.prod(len(v) for v in grid.values())
        if n_points > MAX_POINTS:
            raise ParameterError(f"[grid] makes {n_points:.3g} points, more than the "
                                 f"{MAX_POINTS:.0e} a sweep may hold")
        points = [dict(zip(grid, combo)) for combo in itertools.product(*grid.values())]
    else:
        points = _sample_points(table(cfg, "sample"))
    check_base(base, model, points[0])
    return model, scenario, base, points


def check_base(base: dict, model: str, first: dict) -> None:
    """The base must be valid: alone, or with the first point's values where it leaves a
    choice to the points (e.g. ``tissue_law = "schedule"`` with the files in the grid)."""
    try:
        params_mod.load(base, base=params_mod.defaults(model))
    except ParameterError as alone:
        try:
            params_mod.load(base, overrides=first, base=params_mod.defaults(model))
        except ParameterError:
            raise alone from None


def _sample_points(sample: Mapping[str, Any]) -> list[dict[str, Any]]:
    from scipy.stats import qmc

    unknown = set(sample) - {"n", "seed", "method", "ranges"}
    if unknown:
        raise ParameterError(f"[sample] key {sorted(unknown)[0]!r}: expected n, seed, method, ranges")
    n, seed, method = sample.get("n"), sample.get("seed", 0), sample.get("method", "lhs")
    if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= 1_000_000:
        raise ParameterError(f"[sample] n = {n!r}: must be an integer in [1, 1000000]")
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2**63:
        raise ParameterError(f"[sample] seed = {seed!r}: must be an integer in [0, 2^63)")
    if method not in SAMPLERS:
        raise ParameterError(f"[sample] method = {method!r}: must be one of {', '.join(SAMPLERS)}")
    ranges = parse_ranges(table(sample, "ranges", "[sample]"), "[sample.ranges]", minimum=1)
    d = len(ranges)
    sampler = qmc.LatinHypercube(d=d, seed=seed) if method == "lhs" else qmc.Sobol(d=d, seed=seed)
    unit = sampler.random(n)
    lows = np.array([r[0] for r in ranges.values()], dtype=float)
    highs = np.array([r[1] for r in ranges.values()], dtype=float)
    values = qmc.scale(unit, lows, highs)
    return [{name: float(v) for name, v in zip(ranges, row)} for row in values]


def parse_ranges(table: Mapping[str, Any], section: str, minimum: int) -> dict[str, list[float]]:
    """``{parameter: [low, high]}`` with known names, numbers and low < high."""
    ranges = dict(table)
    if len(ranges) < minimum:
        raise ParameterError(f"{section} must name at least {minimum} parameter(s) = [low, high]")
    for name, r in ranges.items():
        params_mod.check_name(name)
        spec = params_mod.PARAMS[name]
        if spec.bounds.choices or spec.bounds.text:
            raise ParameterError(f"{section} {name}: not a number; a range needs a numeric parameter")
        if spec.bounds.integer:
            raise ParameterError(f"{section} {name}: a whole number (a count), which a sample's "
                                 "range cannot vary; give its values in [grid]")
        if (not isinstance(r, list) or len(r) != 2
                or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in r)
                or not r[0] < r[1]):
            raise ParameterError(f"{section} {name} = {r!r}: must be [low, high] with low < high")
        for end in r:  # both ends inside the parameter's own range
            spec.check(float(end))
    return {name: [float(r[0]), float(r[1])] for name, r in ranges.items()}


def _plan_id(model: str, scenario: str, base: dict, points: list[dict]) -> str:
    """What the sweep computes: its settings, and the contents of every file they name (a
    schedule edited between two runs of a sweep makes it a different sweep)."""
    digest = hashlib.sha256(json.dumps({"model": model, "scenario": scenario, "base": base,
                                        "points": points}, sort_keys=True, default=str).encode())
    paths = {name for name, spec in params_mod.PARAMS.items() if spec.bounds.text}
    files = {v for d in (base, *points) for k, v in d.items() if k in paths and isinstance(v, str)}
    for name in sorted(files):
        path = Path(name)
        digest.update(path.read_bytes() if path.is_file() else b"(missing)")
    return digest.hexdigest()[:16]


def result_row(index: int, varied: dict[str, Any], outcome: Any) -> dict[str, Any]:
    """One table row: the point's index and varied parameters, the summary scalars, status."""
    row: dict[str, Any] = {"induction": index, **varied}
    if isinstance(outcome, Exception):
        row["status"] = one_line(f"{type(outcome).__name__}: {outcome}")
        return row
    row["status"] = "ok"
    for key, value in outcome.summary.items():
        if key != "params" and (value is None or isinstance(value, int | float | str | bool)):
            row[key] = value
    return row


def check(cfg: Mapping[str, Any], out_dir: str | Path | None = None) -> tuple[int, list[str]]:
    """(number of points, one line per point whose parameters are bad) of a sweep file; with
    ``out_dir``, also whether that folder can take it (new, or this very sweep to resume)."""
    model, scenario, base, points = points_from_config(cfg)
    if out_dir is not None:
        Sweep(model, scenario, base, points, out_dir).check_plan()
    bad = []
    for index, varied in enumerate(points):
        try:
            _induction(model, scenario, base, varied)
        except ParameterError as exc:
            bad.append(f"induction {index}: {exc}")
    return len(points), bad


def _induction(model: str, scenario: str, base: dict, varied: dict[str, Any]) -> Induction:
    """One point's induction: the model's defaults, the base, the point's values."""
    return Induction(params_mod.load(base, overrides=varied, base=params_mod.defaults(model)),
                     scenario, model)


def run_chunk(model: str, scenario: str, base: dict, indexed_points: list[tuple[int, dict]],
              nthread: int = 0) -> list[dict[str, Any]]:
    """Run one chunk as one batch; invalid parameter sets become error rows, not exceptions.

    Module-level and picklable, so a Dask worker can run it as a task."""
    from cervixmj.batch import simulate_many

    rows: dict[int, dict] = {}
    valid: list[tuple[int, dict, Induction]] = []
    for index, varied in indexed_points:
        try:
            valid.append((index, varied, _induction(model, scenario, base, varied)))
        except ParameterError as exc:
            rows[index] = result_row(index, varied, exc)
    outcomes = simulate_many([induction for _, _, induction in valid], nthread=nthread)
    for (index, varied, _), outcome in zip(valid, outcomes):
        rows[index] = result_row(index, varied, outcome)
    return [rows[i] for i, _ in indexed_points]


def _table(rows: Sequence[dict[str, Any]]) -> pa.Table:
    """Rows to an Arrow table with one type per column (numbers as float64, None as null)."""
    names = list(dict.fromkeys(k for r in rows for k in r))
    columns = {}
    for name in names:
        values = [r.get(name) for r in rows]
        kinds = {type(v) for v in values if v is not None}
        if kinds <= {int, float} and kinds and name != "induction":
            columns[name] = pa.array([None if v is None else float(v) for v in values], pa.float64())
        elif kinds <= {bool}:
            columns[name] = pa.array(values, pa.bool_())
        elif name == "induction":
            columns[name] = pa.array(values, pa.int64())
        else:
            columns[name] = pa.array([None if v is None else str(v) for v in values], pa.string())
    return pa.table(columns)


def _write_table(table: pa.Table, path: Path) -> None:
    """A results table as parquet or, by its suffix, CSV (the package's one CSV writer),
    whole or not at all."""
    if path.suffix == ".parquet":
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
    else:
        atomic_write(path, csv_text(table.to_pydict()))


class Sweep:
    """A planned sweep in a folder: which chunks exist, which are left, the merged table."""

    def __init__(self, model: str, scenario: str, base: dict, points: list[dict[str, Any]],
                 out_dir: str | Path, chunk_size: int = CHUNK_SIZE):
        self.model, self.scenario, self.base, self.points = model, scenario, base, points
        self.out = Path(out_dir)
        self.chunk_size = chunk_size
        self.plan_id = _plan_id(self.model, self.scenario, self.base, self.points)
        indexed = list(enumerate(self.points))
        self.chunks = [indexed[i:i + chunk_size] for i in range(0, len(indexed), chunk_size)]

    def chunk_path(self, k: int) -> Path:
        return self.out / "chunks" / f"chunk_{k:05d}.parquet"

    def prepare(self) -> list[int]:
        """Create or check the folder; the chunks still to run."""
        plan = self.out / "plan.json"
        if self.check_plan():
            for k in range(len(self.chunks)):  # a damaged chunk is run again
                path = self.chunk_path(k)
                if path.exists():
                    try:
                        meta = pq.read_metadata(path)
                    except Exception:
                        path.unlink()
                        continue
                    self.check_chunk(k, meta)
        else:
            atomic_write(plan, json.dumps({"plan_id": self.plan_id, "chunk_size": self.chunk_size,
                                            "model": self.model, "scenario": self.scenario,
                                            "base": self.base, "n_inductions": len(self.points)},
                                           indent=2) + "\n")
        (self.out / "chunks").mkdir(parents=True, exist_ok=True)
        return [k for k in range(len(self.chunks)) if not self.chunk_path(k).exists()]

    def check_plan(self) -> bool:
        """Whether the folder already holds this sweep; ParameterError if another one."""
        plan = self.out / "plan.json"
        if not plan.exists():
            if self.out.is_dir() and any(e.name != MARKER for e in self.out.iterdir()):
                raise ParameterError(f"--out {str(self.out)!r}: holds files but no sweep; use a new or "
                                     "empty folder")
            return False
        try:
            old = json.loads(plan.read_text())
            old_id, old_chunk = old.get("plan_id"), old.get("chunk_size")
        except (OSError, ValueError, AttributeError):
            raise ParameterError(f"--out {str(self.out)!r}: holds a damaged sweep (plan.json "
                                 "unreadable); use another --out or delete it") from None
        if old_id != self.plan_id:
            raise ParameterError(f"--out {str(self.out)!r}: holds a different sweep (its settings or "
                                 "the files they name changed); use another --out or delete it")
        if old_chunk != self.chunk_size:
            raise ParameterError(f"--out {str(self.out)!r}: holds this sweep in chunks of {old_chunk}; "
                                 f"run it again with --chunk-size {old_chunk}")
        return True

    def chunk_stamp(self, k: int) -> dict[bytes, bytes]:
        """What chunk k's file carries of its sweep: the plan and the inductions it holds."""
        return {b"cervixmj_plan_id": self.plan_id.encode(), b"cervixmj_chunk": str(k).encode(),
                b"cervixmj_inductions": json.dumps([i for i, _ in self.chunks[k]]).encode()}

    def check_chunk(self, k: int, meta: pq.FileMetaData) -> None:
        """ParameterError for a chunk file that is not this sweep's chunk k: one copied in
        from another sweep was merged without a check (8 rows for a 3-point sweep)."""
        stamp = self.chunk_stamp(k)
        found = meta.metadata or {}
        foreign = any(found.get(key) != value for key, value in stamp.items())
        if foreign or meta.num_rows != len(self.chunks[k]):
            raise ParameterError(f"--out {str(self.out)!r}: {self.chunk_path(k).name} is not this "
                                 "sweep's (another sweep's chunk, or edited); delete it to run it again")

    def save_chunk(self, k: int, rows: list[dict[str, Any]]) -> None:
        table = _table(rows)
        _write_table(table.replace_schema_metadata({**(table.schema.metadata or {}), **self.chunk_stamp(k)}),
                     self.chunk_path(k))

    def merge(self) -> pa.Table:
        rows = []
        for k in range(len(self.chunks)):
            rows += pq.read_table(self.chunk_path(k)).to_pylist()
        table = _table(rows)
        _write_table(table, self.out / "results.parquet")
        _write_table(table, self.out / "results.csv")
        return table


def run(cfg: Mapping[str, Any], out_dir: str | Path, *, chunk_size: int = CHUNK_SIZE,
        **kwargs: Any) -> pa.Table:
    """Run (or finish) the sweep of a sweep file; see :func:`run_sweep`."""
    return run_sweep(Sweep(*points_from_config(cfg), out_dir, chunk_size), **kwargs)


def check_scheduler(address: str) -> None:
    """A Dask scheduler address, checked before any work: ``tcp://host:port`` or ``host:port``."""
    match = re.fullmatch(r"((tcp|tls|ucx|ws|wss)://)?\[?[A-Za-z0-9_.:-]+\]?:([0-9]{1,5})", address or "")
    if not match:
        raise ParameterError(f"--scheduler {one_line(repr(address), 120)}: expected an address like "
                             "tcp://host:8786")
    if not 1 <= int(match.group(3)) <= 65535:
        raise ParameterError(f"--scheduler {address!r}: port {int(match.group(3))} must be in [1, 65535]")


def run_sweep(sweep: Sweep, *, scheduler: str | None = None, dask_local: int | None = None,
              progress: Callable[[int, int], None] | None = None) -> pa.Table:
    """Run the chunks not yet done; returns the merged table. ``progress(done, total)``
    counts inductions. With ``scheduler`` (an address) or ``dask_local`` (workers of a local
    cluster) the chunks are Dask tasks; otherwise they run here, one batch at a time."""
    if scheduler is not None:
        check_scheduler(scheduler)
    todo = sweep.prepare()
    total = len(sweep.points)
    done = total - sum(len(sweep.chunks[k]) for k in todo)
    if progress is not None:
        progress(done, total)
    args = (sweep.model, sweep.scenario, sweep.base)
    if scheduler is None and dask_local is None:
        for k in todo:
            sweep.save_chunk(k, run_chunk(*args, sweep.chunks[k]))
            done += len(sweep.chunks[k])
            if progress is not None:
                progress(done, total)
        return sweep.merge()
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = LocalCluster(n_workers=dask_local, threads_per_worker=1, processes=True,
                           dashboard_address=None) if dask_local else None
    try:
        try:
            client = Client(cluster if cluster is not None else scheduler, timeout="30s")
        except OSError as exc:  # nothing listens there, or it did not answer in time
            raise RuntimeError(f"cannot reach the Dask scheduler at {scheduler}: "
                               f"{one_line(exc)}") from None
        with client:
            futures = {client.submit(run_chunk, *args, sweep.chunks[k], 1, pure=False): k for k in todo}
            for future in as_completed(futures):
                k = futures[future]
                sweep.save_chunk(k, future.result())
                done += len(sweep.chunks[k])
                if progress is not None:
                    progress(done, total)
    finally:
        if cluster is not None:
            cluster.close()
    return sweep.merge()
