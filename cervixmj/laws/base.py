"""The tissue-law contract, apart from the registry (cervixmj/laws/__init__.py) so that a law
module imports it without importing the registry that imports the law.

Contract, vectorised over the ``nsim`` inductions a loop steps together:
``start(params, scenario, n_arms)`` returns a :class:`LawRun`, which the loop first tells
every step's time (``plan``); each step the loop has set
the inputs and saved the state, and calls ``springs(t, desired, probe, ids)`` with the
set point ``desired_cm_per_h(t)`` gave. ``probe(k, ids)``
restores the saved state of the inductions ``ids``, sets their springs from ``k``
(nsim x n_arms x 2: K1 [N m/rad], K2 [N/m]), steps them once and returns every
induction's per-arm radius rates in cm/h (nsim x n_arms). ``springs`` returns the
constants of the step it accepted and which inductions failed; on return the engine must
hold, for every induction in ``ids``, the step taken with the returned ``k``. When the
loop must take a step again in n substeps, it calls ``retry(snapshot(), ids)`` with the
snapshot taken before the step, and then ``springs`` for each substep, a step of
timestep / n ending at its own time (``t``, and ``desired`` there).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from cervixmj.parameter import Param

if TYPE_CHECKING:
    from cervixmj.params import Params

Probe = Callable[[np.ndarray, np.ndarray], np.ndarray]


class LawRun(ABC):
    """A law stepping ``nsim`` inductions of one structure."""

    def __init__(self, nsim: int):
        self.nsim = nsim
        self.discontinuities = np.zeros(nsim, dtype=int)  # steps with no exact solution

    def snapshot(self) -> object:
        """The law's per-induction state before a step (a law without memory has none)."""
        return None

    def restore(self, snapshot: object, ids: np.ndarray) -> None:
        """Put back the inductions ``ids`` as :meth:`snapshot` saw them."""
        return None

    def retry(self, snapshot: object, ids: np.ndarray) -> None:
        """Before solving a step again in more substeps: :meth:`restore`, though a law may
        start from what the last try found."""
        self.restore(snapshot, ids)

    def plan(self, t_steps: np.ndarray) -> None:
        """The time of every step (steps x nsim: row n is step n), known before the first;
        a law whose inputs are functions of time alone may tabulate them here."""
        return None  # nothing by default

    @abstractmethod
    def desired_cm_per_h(self, t_s: np.ndarray) -> np.ndarray:
        """The desired radius rate per induction (NaN where the law has no set point)."""

    @abstractmethod
    def springs(self, t_s: np.ndarray, desired: np.ndarray, probe: Probe, ids: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """(k: nsim x n_arms x 2, failed: nsim) for the step ending at ``t_s``."""


class TissueLaw(ABC):
    name: str = ""
    parameters: tuple[Param, ...] = ()
    #: whether an accelerated (time-compressed) run may take it (phantom/scaling.py): every
    #: time it carries is a core parameter that scaling rescales (gains, ramps, the rate)
    compressible: bool = False

    def check(self, p: Params) -> None:
        """Raise ParameterError for values this law cannot use (called on every Params)."""
        return None  # nothing by default

    def structure(self, p: Params) -> tuple:
        """Values that must be equal for inductions to share one batch."""
        return ()

    @abstractmethod
    def start(self, params: Sequence[Params], scenario: str, n_arms: int) -> LawRun:
        """A run of this law over inductions of one structure."""
