"""Tissue laws: what the cervical tissue does at each arm's sprung joints R1 and P1.

A law is chosen by the parameter ``tissue_law`` and looked up here by name; the loop
(cervixmj/simulation.py) never asks which one it runs. The contract is in
cervixmj/laws/base.py: before a step a law sees an :class:`Observation` of the state and
returns :class:`Passive` stiffness, damping, rest position and bias per arm and joint,
which MuJoCo steps with; after it, the law sees the end state and may ask for the step
again. To add one, write a module with a :class:`TissueLaw` subclass and add one line to
``REGISTRY`` (docs/architecture.md).
"""

from __future__ import annotations

from cervixmj.laws import rate_feedback, schedule
from cervixmj.laws.base import LawRun, Observation, Passive, TissueLaw
from cervixmj.parameter import Param, declared, lookup

__all__ = ["LawRun", "Observation", "Passive", "TissueLaw", "REGISTRY", "get", "parameters"]

REGISTRY: dict[str, TissueLaw] = {
    "rate_feedback": rate_feedback.LAW,
    "schedule": schedule.LAW,
}


def get(name: str) -> TissueLaw:
    return lookup(REGISTRY, "tissue_law", name)


def parameters() -> list[Param]:
    return declared(REGISTRY.values())
