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


def simulate_many(params: Sequence[Params], scenario: str = "pin", model: str = "quarter",
                  nthread: int = 0, progress: Callable[[int], None] | None = None
                  ) -> list[Trajectory | Exception]:
    """Run inductions together; one Trajectory per parameter set, or the exception it failed
    with. ``progress`` is called with the number of inductions finished so far."""
    out: list[Trajectory | Exception | None] = [None] * len(params)
    groups: dict[tuple, list[int]] = {}
    for i, p in enumerate(params):
        groups.setdefault(structure_key(p, model), []).append(i)
    finished = 0
    for idx in groups.values():
        def report(k: int, offset: int = finished) -> None:
            if progress is not None:
                progress(offset + k)

        try:
            results = run([params[i] for i in idx], scenario, model, Batched, nthread=nthread,
                          on_finished=report)
        except Exception as exc:  # a model that cannot be built fails every member alike
            results = [exc] * len(idx)
        for i, result in zip(idx, results):
            out[i] = result
        finished += len(idx)
    return out  # type: ignore[return-value]
