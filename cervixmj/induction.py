"""One induction: a parameter set, the scenario it runs in and the model variant it runs on.

Everything that runs inductions takes one (``simulate``, ``simulation.run``/``stepwise`` and
``batch.simulate_many`` a sequence of them), and every Trajectory carries the one that made
it. It is checked when made: the model is a registered variant, the scenario one of
``control.SCENARIOS``, the parameter set was made for that variant (``Params.variant``: a set
made from the quarter model's defaults is refused on the full model, and the other way
round), and the device fits it. Each failure is a ParameterError of one line.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from cervixmj import control, variants
from cervixmj import params as params_mod
from cervixmj.parameter import ParameterError
from cervixmj.params import Params

__all__ = ["Induction"]


@dataclasses.dataclass(frozen=True)
class Induction:
    """``params`` run in ``scenario`` (which springs the tissue law sets) on ``model`` (a
    variant's name; left out, the variant the parameter set was made for: always a name
    once made). Frozen and hashable; equal when all three are."""

    params: Params
    scenario: str = "pin"
    model: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.params, Params):
            raise TypeError(f"Induction(params=...): a Params, not {type(self.params).__name__}")
        if self.model is None:
            object.__setattr__(self, "model", self.params.variant)
        _check_model(self.model)
        if not isinstance(self.scenario, str) or self.scenario not in control.SCENARIOS:
            raise ParameterError(f"scenario {self.scenario!r}: must be one of "
                                 f"{', '.join(control.SCENARIOS)}")
        if self.params.variant != self.model:
            raise ParameterError(
                f"a parameter set made for the {self.params.variant} model cannot run on the "
                f"{self.model} model; make it from that model's defaults "
                f"(params.defaults({self.model!r}) or load_params(model={self.model!r}))")
        self.variant.check(self.params)  # the device fits the model

    @property
    def variant(self) -> variants.Variant:
        return variants.get(self.model)

    @classmethod
    def of(cls, model: str = variants.PAPER_MODEL, scenario: str = "pin",
           assignments: Iterable[str] = (), config: str | Path | Mapping[str, Any] | None = None,
           overrides: Mapping[str, Any] | None = None) -> Induction:
        """The induction of ``model``'s defaults, then ``config`` (a TOML file or a mapping),
        ``assignments`` (``name=value``, as ``--set``) and ``overrides``: a set made by
        ``cervixmj.params.load`` for ``model``."""
        _check_model(model)
        return cls(params_mod.load(config, assignments, overrides, model=model), scenario, model)

    def with_params(self, **changes: Any) -> Induction:
        """The same induction with some parameter values changed (``Params.replace``)."""
        return dataclasses.replace(self, params=self.params.replace(**changes))

    def check_builds(self) -> None:
        """ParameterError if MuJoCo cannot compile its model (``variants.check_builds``)."""
        variants.check_builds(self.params, self.model)


def _check_model(model: object) -> None:
    if not isinstance(model, str) or model not in variants.REGISTRY:
        raise ParameterError(f"model {model!r}: must be one of "
                             f"{', '.join(repr(m) for m in variants.REGISTRY)}")


def common(inductions: Iterable[Induction]) -> tuple[str, str]:
    """(model, scenario) of inductions that one loop steps together: all of one model and
    scenario, else ParameterError."""
    pairs = {(i.model, i.scenario) for i in inductions}
    if len(pairs) != 1:
        shown = ", ".join(f"{m}/{s}" for m, s in sorted(pairs)) or "none"
        raise ParameterError(f"inductions stepped together must be of one model and scenario, "
                             f"not {shown}")
    return pairs.pop()
