"""Time compression: the parameter set that plays a clinical induction in D seconds.

With t = s tau (s = T_clinical / D, T_clinical = the clinical run's max_time_h), every
force, length, mass and stiffness stays as it is, and what carries time is rescaled:
dampings and gains divided by s, the desired rate multiplied by s, ramps and run times
divided by s. The quasi-static balance is then unchanged at every normalised time; the
one thing that is not is inertia, which the clinical run has regularised away and the
accelerated run keeps true (armature_time_s = 0). Derivation: docs/phantom.md.
"""

from __future__ import annotations

import math

from cervixmj import devices, laws
from cervixmj.parameter import ParameterError
from cervixmj.params import MAX_SAMPLES, MAX_STEPS, PARAMS, Params

#: dampings (force per speed) and gains (stiffness per rate): divided by s; with them, the
#: dampings every device declares (``Device.dampings``)
DIVIDED = ("pin_damping", "slide_damping", "pin_gain", "slide_gain",
           *dict.fromkeys(name for d in devices.REGISTRY.values() for name in d.dampings))
#: durations: divided by s
DURATIONS = ("traction_ramp_s", "rate_ramp_s")
#: rates: multiplied by s
RATES = ("target_dilation_rate_cm_per_h",)
#: the largest step of an accelerated run: resolves the true inertia's response (convergence
#: measured by halving it, docs/phantom.md)
MAX_TIMESTEP_S = 1e-3
#: The twin is derived (docs/phantom.md) for the devices and laws whose every time-carrying
#: value is one of the parameters above: those that say so (``compressible``). Not the
#: deformable balloon (its node dampings are constants of its module) nor a schedule (its
#: times are in its file); a new entry joins once it is checked.
REGISTRIES = {"device": devices, "tissue_law": laws}


def clinical_duration_s(p: Params) -> float:
    """T_clinical: the clinical run's whole window, ``max_time_h``. Its end events (full
    dilation, expulsion) then fall at the same fraction of the window in both runs."""
    return p.max_time_h * 3600.0


def duration_range_s(p: Params) -> tuple[float, float]:
    """The D an accelerated twin of ``p`` may take: at least the D whose step (the clinical
    one, compressed) reaches the smallest ``timestep_s``; at most the D whose steps of 1 ms,
    every one of them kept (peaks, motor efforts), a run may hold; never the clinical run's."""
    t_c = clinical_duration_s(p)
    lo = t_c * PARAMS["timestep_s"].bounds.lo / p.timestep_s
    hi = min(min(MAX_STEPS, MAX_SAMPLES) * MAX_TIMESTEP_S, t_c)
    return lo, hi


def check_duration(p: Params, duration_s: float, what: str = "duration_s") -> None:
    """ParameterError naming ``what``, the value and the range, for a D that cannot be played."""
    lo, hi = duration_range_s(p)
    ok = isinstance(duration_s, int | float) and not isinstance(duration_s, bool)
    if not ok or not math.isfinite(duration_s) or not lo <= duration_s <= hi:
        shown = f"{duration_s:g}" if ok else repr(duration_s)
        raise ParameterError(
            f"{what} = {shown}: must be in [{lo:.3g}, {hi:.4g}] s for a clinical run of "
            f"{clinical_duration_s(p):g} s at timestep_s = {p.timestep_s:g} (shorter needs a step "
            f"under {PARAMS['timestep_s'].bounds.lo:g} s, longer more than "
            f"{min(MAX_STEPS, MAX_SAMPLES):.0e} steps of {MAX_TIMESTEP_S:g} s)")
    for name, registry in REGISTRIES.items():
        if not registry.get(getattr(p, name)).compressible:
            allowed = registry.REGISTRY.names(lambda entry: entry.compressible)
            raise ParameterError(f"parameter {name} = {getattr(p, name)!r}: an accelerated run takes "
                                 f"{' or '.join(map(repr, allowed))} (the others keep times that "
                                 "are not parameters, docs/phantom.md)")
    if p.armature_time_s == 0.0:
        raise ParameterError("parameter armature_time_s = 0: the clinical run must be the "
                             "regularised one; accelerate() removes the regularisation itself")


def time_scale(p: Params, duration_s: float) -> float:
    """s = T_clinical / D."""
    return clinical_duration_s(p) / duration_s


def accelerate(p: Params, duration_s: float, what: str = "duration_s",
               timestep_s: float | None = None) -> Params:
    """The clinical set ``p`` compressed into ``duration_s`` seconds, with the true inertia.

    Besides the scaled values: ``max_time_h`` = D, ``armature_time_s`` = 0 (true inertia),
    ``timestep_s`` = the clinical step compressed, at most 1 ms (or ``timestep_s``, to check
    convergence); ``sample_interval_s`` and ``min_substep_s`` compressed, held to their
    smallest allowed values."""
    check_duration(p, duration_s, what)
    s = time_scale(p, duration_s)
    changes: dict[str, float] = {name: getattr(p, name) / s for name in DIVIDED + DURATIONS}
    changes.update({name: getattr(p, name) * s for name in RATES})
    for name, value in changes.items():  # refused as given, not as compressed
        try:
            PARAMS[name].check(value)
        except ParameterError:
            raise ParameterError(
                f"parameter {name} = {getattr(p, name):g}: compressed {s:.4g}x into {what} = "
                f"{duration_s:g} s it would be {value:g}, outside its range "
                f"{PARAMS[name].bounds.describe()[3:]}; use a longer {what}") from None
    changes.update(
        max_time_h=duration_s / 3600.0,
        armature_time_s=0.0,
        timestep_s=min(MAX_TIMESTEP_S, p.timestep_s / s) if timestep_s is None else timestep_s,
        sample_interval_s=max(PARAMS["sample_interval_s"].bounds.lo, p.sample_interval_s / s),
        min_substep_s=max(PARAMS["min_substep_s"].bounds.lo, p.min_substep_s / s),
    )
    return p.replace(**changes)


def clinical_twin(p: Params, accelerated: Params) -> Params:
    """The clinical run the accelerated one is judged against: ``p`` at the accelerated
    run's step stretched back to clinical time (never coarser than ``p``'s own), so that
    both are discretised alike and what differs is the compression alone."""
    s = clinical_duration_s(p) / clinical_duration_s(accelerated)
    step = accelerated.timestep_s * s
    return p if step >= p.timestep_s * (1.0 - 1e-9) else p.replace(timestep_s=step)
