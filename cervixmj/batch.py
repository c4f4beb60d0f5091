"""Many inductions stepped together with ``mujoco.batch``, the tissue law vectorised across them.

Every induction gets its own compiled model (the same MjSpec builder as a single run, so
any parameter may differ); inductions are grouped by model structure
(:func:`cervixmj.simulation.structure_key`) and each group runs through the one
simulation loop on the :class:`cervixmj.engine.Batched` engine. Each induction iterates on
its own data alone, so its result is bit-identical to running it alone
(tests/test_sweep.py). An induction that fails (controller not converging, tunnelling,
NaN) comes back as its exception; the others run on.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed

from cervixmj.engine import Batched
from cervixmj.induction import Induction, common
from cervixmj.parameter import ParameterError
from cervixmj.params import Params
from cervixmj.simulation import run, structure_key
from cervixmj.trajectory import Trajectory

#: A batch logs every step of every member (members x the longest run's steps); split so
#: that no batch's log exceeds this many steps (4e6 steps of the full model: ~1.3 GB).
MAX_BATCH_STEPS = 4_000_000


def _by_log_size(idx: list[int], params: Sequence[Params]) -> list[list[int]]:
    """Consecutive parts of ``idx`` whose batch log stays within MAX_BATCH_STEPS."""
    parts: list[list[int]] = [[]]
    longest = 0
    for i in idx:
        steps = params[i].max_time_h * 3600.0 / params[i].timestep_s + 1
        if parts[-1] and (len(parts[-1]) + 1) * max(longest, steps) > MAX_BATCH_STEPS:
            parts.append([])
            longest = 0
        parts[-1].append(i)
        longest = max(longest, steps)
    return parts


def simulate_many(inductions: Sequence[Induction], nthread: int = 0,
                  progress: Callable[[int], None] | None = None, workers: int = 1
                  ) -> list[Trajectory | Exception]:
    """Run inductions of one model and scenario together (ParameterError otherwise); one
    Trajectory per induction, or the exception it failed with. ``progress`` is called with
    the number of inductions finished so far.

    ``workers`` > 1 splits every batch into that many, each run in its own process (one
    MuJoCo thread each): the loop's Python between MuJoCo's steps holds the interpreter's
    lock, so one process keeps about one core busy however many threads MuJoCo has."""
    if not inductions:
        return []
    if not (isinstance(workers, int) and 1 <= workers <= 64):
        raise ParameterError(f"workers = {workers!r}: must be an integer in [1, 64]")
    common(inductions)
    out: list[Trajectory | Exception | None] = [None] * len(inductions)
    params = [induction.params for induction in inductions]
    groups: dict[tuple, list[int]] = {}
    for i, induction in enumerate(inductions):
        groups.setdefault(structure_key(induction.params, induction.model), []).append(i)
    parts = [part for group in groups.values() for part in _by_log_size(group, params)]
    if workers > 1:  # each batch dealt out in turn, so that every process gets long and short runs
        parts = [part[j::workers] for part in parts for j in range(min(workers, len(part)))]
        return _in_processes(inductions, parts, workers, progress, out)
    finished = 0
    for idx in parts:
        def report(k: int, offset: int = finished) -> None:
            if progress is not None:
                progress(offset + k)

        for i, result in zip(idx, _run_part([inductions[i] for i in idx], nthread, report)):
            out[i] = result
        finished += len(idx)
    return out  # type: ignore[return-value]


def _run_part(inductions: list[Induction], nthread: int,
              report: Callable[[int], None] | None = None) -> list[Trajectory | Exception]:
    """One batch; a failure of the batch itself fails its members alike."""
    try:
        return run(inductions, Batched, nthread=nthread, on_finished=report)
    except Exception as exc:
        return [exc] * len(inductions)


def _in_processes(inductions: Sequence[Induction], parts: list[list[int]], workers: int,
                  progress: Callable[[int], None] | None, out: list) -> list:
    """The batches ``parts`` on a pool of ``workers`` fresh processes ("spawn": a fork of a
    process with MuJoCo's thread pool running is not safe), reported as each one ends."""
    context = multiprocessing.get_context("spawn")
    finished = 0
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        jobs = {pool.submit(_run_part, [inductions[i] for i in idx], 1): idx for idx in parts}
        for job in as_completed(jobs):
            idx = jobs[job]
            for i, result in zip(idx, job.result()):
                out[i] = result
            finished += len(idx)
            if progress is not None:
                progress(finished)
    return out
