"""Tissue laws: what sets the spring constants K1 (at R1) and K2 (at P1) every step.

A law is chosen by the parameter ``tissue_law`` and looked up here by name; the loop
(cervixmj/simulation.py) never asks which one it runs. To add one, write a module with a
:class:`TissueLaw` subclass and add one line to ``REGISTRY`` (docs/architecture.md).
"""

from __future__ import annotations

from cervixmj.laws import rate_feedback, schedule
from cervixmj.laws.base import LawRun, Probe, TissueLaw
from cervixmj.parameter import Param, declared, lookup

__all__ = ["REGISTRY", "LawRun", "Probe", "TissueLaw", "get", "parameters"]

REGISTRY: dict[str, TissueLaw] = {
    "rate_feedback": rate_feedback.LAW,
    "schedule": schedule.LAW,
}


def get(name: str) -> TissueLaw:
    return lookup(REGISTRY, "tissue_law", name)


def parameters() -> list[Param]:
    return declared(REGISTRY.values())
