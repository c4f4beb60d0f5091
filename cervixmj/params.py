"""One typed, validated parameter set, with the paper's values as defaults.

Every parameter carries its unit in its name. :func:`load` builds a set from a TOML file
and ``name=value`` overrides; any bad value raises :class:`ParameterError` whose message
names the parameter, the value and the allowed range, so the CLI can print one line.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from cervixmj import smith2013


class ParameterError(ValueError):
    """A parameter value, name or file the model cannot use."""


@dataclasses.dataclass(frozen=True)
class Bounds:
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False  # True: value must be > lo rather than >= lo
    choices: tuple[str, ...] = ()

    def describe(self) -> str:
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        left = "(" if self.lo_open else "["
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"in {left}{lo}, {hi}]"

    def admits(self, value: Any) -> bool:
        if self.choices:
            return value in self.choices
        if self.lo is not None and (value < self.lo or (self.lo_open and value == self.lo)):
            return False
        return self.hi is None or value <= self.hi


def _field(default: Any, doc: str, bounds: Bounds) -> Any:
    return dataclasses.field(default=default, metadata={"doc": doc, "bounds": bounds})


def _paper(name: str, doc: str, bounds: Bounds) -> Any:
    return _field(smith2013.VALUES[name][0], doc, bounds)


POSITIVE = Bounds(0.0, None, lo_open=True)
NON_NEGATIVE = Bounds(0.0, None)


@dataclasses.dataclass(frozen=True)
class Params:
    """Model, controller and run parameters. Defaults: Smith 2013 (see smith2013.py)."""

    wall_thickness_cm: float = _paper(
        "wall_thickness_cm", "cervical wall thickness l: link length R1-R2", Bounds(0.0, 10.0, True))
    initial_opening_cm: float = _paper(
        "initial_opening_cm", "initial canal opening radius s_init", Bounds(0.0, 5.0))
    cervix_mass_kg: float = _paper(
        "cervix_mass_kg", "whole cervix; each quarter arm carries a quarter", Bounds(0.0, 1.0, True))
    pin_damping: float = _paper(
        "pin_damping", "B1 at the pin joint R1, N m s/rad", Bounds(0.0, 1e4, True))
    slide_damping: float = _paper(
        "slide_damping", "B2 at the lateral slide P1, N s/m", Bounds(0.0, 1e6))
    traction_total_N: float = _paper(
        "traction_total_N", "catheter traction on the balloon; a quarter per arm", Bounds(0.0, 100.0))
    gravity_m_per_s2: float = _paper(
        "gravity_m_per_s2", "gravity magnitude, acting along the traction", Bounds(0.0, 20.0))
    traction_ramp_s: float = _paper(
        "traction_ramp_s", "half-cosine ramp of the traction from 0 to full", Bounds(0.0, 36000.0, True))
    rate_ramp_s: float = _paper(
        "rate_ramp_s", "half-cosine ramp of the desired rate from 0 to target", Bounds(0.0, 36000.0, True))
    target_dilation_rate_cm_per_h: float = _paper(
        "target_dilation_rate_cm_per_h", "desired diameter rate; its half, the radius rate, "
        "is what the controller holds", Bounds(0.0, 20.0, True))
    pin_gain: float = _paper(
        "pin_gain", "K1 = pin_gain * radius-rate error [cm/h], N m/rad per cm/h", Bounds(0.0, 1e4))
    slide_gain: float = _paper(
        "slide_gain", "K2 = slide_gain * radius-rate error [cm/h], N/m per cm/h", Bounds(0.0, 1e9))
    max_time_h: float = _paper(
        "max_time_h", "the run stops here unless full dilation comes first", Bounds(0.0, 100.0, True))
    timestep_s: float = _field(
        10.0, "MuJoCo timestep; accuracy vs the reference in docs/numerics.md", Bounds(0.0, 60.0, True))
    armature_time_s: float = _field(
        0.05, "inertia regularisation: joint armature = this x damping; smaller needs a "
        "smaller timestep (models/README.md)", Bounds(0.0, 10.0, True))
    sample_interval_s: float = _field(
        60.0, "spacing of trajectory.csv rows in simulated time", Bounds(0.0, 3600.0, True))
    # The full model (models/cervix_full.xml); the quarter model ignores these.
    balloon_shape: str = _field(
        "sphere", "balloon geometry", Bounds(choices=("sphere", "ellipsoid")))
    balloon_fill_ml: float = _field(
        30.0, "water in the balloon: sets size and mass (30 mL -> 3.86 cm sphere)",
        Bounds(1.0, 200.0))
    balloon_aspect: float = _field(
        1.0, "ellipsoid axial/radial semi-axis ratio (1 = sphere)", Bounds(0.0, 10.0, True))
    balloon_friction: float = _field(
        0.0, "Coulomb friction between balloon and tissue (0 = frictionless; above 0.3 "
        "MuJoCo's convex friction lifts the sliding balloon off the wall, docs/full-model.md)",
        Bounds(0.0, 0.3))
    traction_angle_deg: float = _field(
        0.0, "tilt of the catheter's pull off the canal axis, towards arm 0", Bounds(-45.0, 45.0))
    cervix_length_cm: float = _field(
        2.25, "canal length: the balloon is expelled once its centre passes this depth",
        Bounds(0.0, 10.0, True))
    arm_radius_cm: float = _field(
        0.1, "radius of each arm's contact surface (the canal wall)", Bounds(0.0, 1.0, True))
    traction_mode: str = _field(
        "balloon", "balloon: catheter pulls the balloon; tip: a quarter of the traction on "
        "each arm's P2 (the quarter model's load, for checking)", Bounds(choices=("balloon", "tip")))
    controller: str = _field(
        "per_arm", "per_arm: each arm holds its own radius rate; shared: one law on the mean",
        Bounds(choices=("per_arm", "shared")))

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check(f, getattr(self, f.name))

    # Derived quantities in SI, for the model and the controller.
    @property
    def wall_thickness_m(self) -> float:
        return self.wall_thickness_cm / 100.0

    @property
    def initial_opening_m(self) -> float:
        return self.initial_opening_cm / 100.0

    @property
    def arm_mass_kg(self) -> float:
        return self.cervix_mass_kg / 4.0

    @property
    def arm_traction_N(self) -> float:
        return self.traction_total_N / 4.0

    @property
    def full_dilation_cm(self) -> float:
        """Stop criterion: the opening diameter reaches the cervix width, less 0.01 cm."""
        return 2.0 * (self.wall_thickness_cm + self.initial_opening_cm) - 0.01

    @property
    def balloon_semi_axes_m(self) -> tuple[float, float]:
        """(radial, axial) semi-axes of a balloon holding ``balloon_fill_ml`` of water."""
        aspect = 1.0 if self.balloon_shape == "sphere" else self.balloon_aspect
        radial_cm = (3.0 * self.balloon_fill_ml / (4.0 * math.pi * aspect)) ** (1.0 / 3.0)
        return radial_cm / 100.0, aspect * radial_cm / 100.0

    @property
    def balloon_mass_kg(self) -> float:
        return self.balloon_fill_ml * 1e-3  # water, 1 g/mL

    def replace(self, **changes: Any) -> Params:
        return load(overrides=changes, base=self)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


FIELDS = {f.name: f for f in dataclasses.fields(Params)}


def _check(f: dataclasses.Field, value: Any) -> None:
    bounds: Bounds = f.metadata["bounds"]
    if bounds.choices:
        if not isinstance(value, str) or not bounds.admits(value):
            raise ParameterError(f"parameter {f.name} = {value!r}: must be {bounds.describe()}")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(
            f"parameter {f.name} = {value!r}: must be a number {bounds.describe()}")
    if not math.isfinite(value) or not bounds.admits(value):
        raise ParameterError(f"parameter {f.name} = {value!r}: must be {bounds.describe()}")


def check_name(name: str) -> None:
    """Raise ParameterError for a name that is not a parameter, suggesting close ones."""
    if name not in FIELDS:
        close = [n for n in FIELDS if n.split("_")[0] == name.split("_")[0]]
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise ParameterError(f"unknown parameter {name!r}{hint}; see `cervixmj params`")


def _coerce(name: str, value: Any) -> Any:
    check_name(name)
    if FIELDS[name].metadata["bounds"].choices:
        return value
    if isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def parse_assignment(text: str) -> tuple[str, Any]:
    """``name=value`` with a TOML value (numbers, strings, booleans); bare words are strings."""
    name, sep, raw = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ParameterError(f"--set {text!r}: expected name=value")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if raw.lower() in ("nan", "inf", "+inf", "-inf"):
            value = float(raw)
        else:
            value = raw
    return name, value


def read_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"config file {str(path)!r} not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"config file {str(path)!r} is not valid TOML: {exc}") from None


#: Defaults that differ by model: the full model runs until expulsion, up to 10 h.
MODEL_DEFAULTS: dict[str, dict[str, Any]] = {"quarter": {}, "full": {"max_time_h": 10.0}}


def defaults(model: str = "quarter") -> Params:
    """The default parameter set of a model (``quarter`` or ``full``)."""
    if model not in MODEL_DEFAULTS:
        raise ParameterError(f"model {model!r}: must be one of {', '.join(MODEL_DEFAULTS)}")
    return Params(**MODEL_DEFAULTS[model])


def load(
    config: str | Path | Mapping[str, Any] | None = None,
    assignments: Iterable[str] = (),
    overrides: Mapping[str, Any] | None = None,
    base: Params | None = None,
) -> Params:
    """Defaults (or ``base``), then the TOML file's keys (or a parsed mapping), then
    ``--set`` assignments."""
    values = (base or Params()).as_dict()
    layers: list[Mapping[str, Any]] = []
    if isinstance(config, Mapping):
        layers.append(config)
    elif config is not None:
        layers.append(read_toml(config))
    layers.append(dict(parse_assignment(a) for a in assignments))
    if overrides:
        layers.append(overrides)
    for layer in layers:
        for name, value in layer.items():
            if isinstance(value, dict):
                raise ParameterError(f"config table [{name}] is not a parameter; use top-level keys")
            values[name] = _coerce(name, value)
    return Params(**values)


def describe() -> list[tuple[str, Any, str, str]]:
    """(name, default, allowed range, meaning) for every parameter, for docs and the CLI."""
    return [(f.name, f.default, f.metadata["bounds"].describe(), f.metadata["doc"])
            for f in dataclasses.fields(Params)]
