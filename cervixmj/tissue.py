"""``cervixmj tissue``: the paper's own tissue as a schedule, written again from the model.

K1(t) and K2(t) of the paper's model in the pin scenario on the defaults (Table 1), sampled at
every step. That run is the rate-feedback law under the paper's load at the os (the traction
on one quarter), so it is the tissue of the paper: it stiffens over the traction's ramp and,
after its peak, only softens. Replayed open loop (the schedule law, whose default file this
is: cervixmj/laws/paper_tissue.py) every device meets the same tissue, and a stronger pull or
a wider balloon opens it at its own pace (docs/laws.md). A schedule taken from a full-model
balloon run is not a tissue property: there the feedback stiffens the arms again to hold the
wedged balloon.

It runs the simulator, so it lives outside laws/, which the simulator imports.
"""

from __future__ import annotations

from pathlib import Path

from cervixmj.induction import Induction
from cervixmj.laws.schedule import COLUMNS
from cervixmj.outputs import atomic_write, csv_text
from cervixmj.params import defaults
from cervixmj.simulation import simulate
from cervixmj.variants import PAPER_MODEL


def table() -> str:
    """The schedule's CSV text, from a fresh run of the paper's model (pin, defaults, every
    step)."""
    p = defaults(PAPER_MODEL)
    run = simulate(Induction(p.replace(sample_interval_s=p.timestep_s), "pin", PAPER_MODEL))
    return csv_text({c: run.columns[c] for c in COLUMNS})


def write(path: str | Path) -> Path:
    """Write the schedule to ``path`` whole."""
    out = Path(path)
    atomic_write(out, table())
    return out
