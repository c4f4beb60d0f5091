"""cervixmj: the Smith 2013 cervix model under a balloon dilator, on MuJoCo.

Library entry points: :class:`Induction` (a parameter set, its scenario and its model),
:func:`simulate` (one induction on MuJoCo), :func:`reference_solve` (the reduced ODE that
judges it), :class:`Params`, :func:`load_params` and :func:`load_run` (a saved run back as
the Trajectory that wrote it). Extension points: cervixmj.variants (models),
cervixmj.devices, cervixmj.laws, each a registry (cervixmj/registry.py) that other packages
join through entry points (docs/architecture.md).
"""

import os
import sys

# MuJoCo chooses its OpenGL backend once, when it is first imported. On Linux default to
# EGL, which renders off-screen without a display (Mesa's software EGL needs no GPU);
# an explicit MUJOCO_GL always wins. Import cervixmj before mujoco for this to apply.
if sys.platform.startswith("linux"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from cervixmj.induction import Induction  # noqa: E402
from cervixmj.outputs import load_run  # noqa: E402
from cervixmj.params import ParameterError, Params  # noqa: E402
from cervixmj.params import load as load_params  # noqa: E402
from cervixmj.simulation import simulate  # noqa: E402

__all__ = ["Induction", "ParameterError", "Params", "load_params", "load_run", "reference_solve",
           "simulate"]
__version__ = "0.1.0"


def __getattr__(name: str):
    """``reference_solve`` on first use: scipy's integrate takes 3 s to import here, which
    every render worker and command would pay for nothing."""
    if name == "reference_solve":
        from cervixmj.reference import solve

        return solve
    raise AttributeError(f"module 'cervixmj' has no attribute {name!r}")
