"""cervixmj: the Smith 2013 cervix model under a balloon dilator, on MuJoCo.

Library entry points: :func:`simulate` (MuJoCo), :func:`reference_solve` (the reduced ODE
that judges it), :class:`Params` and :func:`load_params`.
"""

from cervixmj.params import ParameterError, Params
from cervixmj.params import load as load_params
from cervixmj.reference import solve as reference_solve
from cervixmj.simulation import simulate

__all__ = ["ParameterError", "Params", "load_params", "reference_solve", "simulate"]
__version__ = "0.1.0"
