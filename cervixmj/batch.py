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
from cervixmj.params import Params
from cervixmj.simulation import run, structure_key
from cervixmj.trajectory import Trajectory
from cervixmj.variants import PAPER_MODEL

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


def simulate_many(params: Sequence[Params], scenario: str = "pin", model: str = PAPER_MODEL,
                  nthread: int = 0, progress: Callable[[int], None] | None = None
                  ) -> list[Trajectory | Exception]:
    """Run inductions together; one Trajectory per parameter set, or the exception it failed
    with. ``progress`` is called with the number of inductions finished so far."""
    out: list[Trajectory | Exception | None] = [None] * len(params)
    groups: dict[tuple, list[int]] = {}
    for i, p in enumerate(params):
        groups.setdefault(structure_key(p, model), []).append(i)
    finished = 0
    for idx in (part for group in groups.values() for part in _by_log_size(group, params)):
        def report(k: int, offset: int = finished) -> None:
            if progress is not None:
                progress(offset + k)

        try:
            results = run([params[i] for i in idx], scenario, model, Batched, nthread=nthread,
                          on_finished=report)
        except Exception as exc:  # a failure of the batch itself fails its members alike
            results = [exc] * len(idx)
        for i, result in zip(idx, results):
            out[i] = result
        finished += len(idx)
    return out  # type: ignore[return-value]
