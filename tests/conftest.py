"""Shared fixtures: runs that several tests read are computed once per session."""

from __future__ import annotations

import pytest

from cervixmj import reference, simulate
from cervixmj.control import SCENARIOS
from cervixmj.induction import Induction
from cervixmj.params import defaults


@pytest.fixture(scope="session")
def default_runs():
    """{scenario: (mujoco Trajectory, reference Trajectory)} on the paper's defaults."""
    p = defaults("quarter")
    return {s: (simulate(Induction(p, s)), reference.solve(Induction(p, s))) for s in SCENARIOS}
