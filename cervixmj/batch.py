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

from collections.abc import Callable, Sequence

from cervixmj.engine import Batched
from cervixmj.induction import Induction, common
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
                  progress: Callable[[int], None] | None = None) -> list[Trajectory | Exception]:
    """Run inductions of one model and scenario together (ParameterError otherwise); one
    Trajectory per induction, or the exception it failed with. ``progress`` is called with
    the number of inductions finished so far."""
    if not inductions:
        return []
    common(inductions)
    out: list[Trajectory | Exception | None] = [None] * len(inductions)
    params = [induction.params for induction in inductions]
    groups: dict[tuple, list[int]] = {}
    for i, induction in enumerate(inductions):
        groups.setdefault(structure_key(induction.params, induction.model), []).append(i)
    finished = 0
    for idx in (part for group in groups.values() for part in _by_log_size(group, params)):
        def report(k: int, offset: int = finished) -> None:
            if progress is not None:
                progress(offset + k)

        try:
            results = run([inductions[i] for i in idx], Batched, nthread=nthread,
                          on_finished=report)
        except Exception as exc:  # a failure of the batch itself fails its members alike
            results = [exc] * len(idx)
        for i, result in zip(idx, results):
            out[i] = result
        finished += len(idx)
    return out  # type: ignore[return-value]
