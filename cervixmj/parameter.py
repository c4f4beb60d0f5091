"""How one parameter is declared: default, unit, meaning, allowed values.

Core parameters (params.py), devices (cervixmj/devices/) and tissue laws (cervixmj/laws/)
declare theirs with :func:`param`; :class:`cervixmj.params.Params` gathers them all into
one flat, validated set, so that a new device or law brings its own parameters without
editing params.py, and sweeps vary any of them by name.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import math
import stat
from collections.abc import Collection
from pathlib import Path
from typing import Any


class ParameterError(ValueError):
    """A parameter value, name or file the model cannot use."""


#: the most an input file (a config, a schedule) may hold: far above any real one, and a
#: bound on what /dev/zero or a runaway file can make cervixmj read
MAX_INPUT_BYTES = 64 * 2**20


def read_input(path: str | Path, what: str) -> bytes:
    """The bytes of an input file, or ParameterError naming ``what`` (e.g. "config file
    'x.toml'"): missing, a folder, not a regular file (a FIFO blocked --check forever), not
    readable, or larger than MAX_INPUT_BYTES (/dev/zero ended in MemoryError)."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise ParameterError(f"{what} not found") from None
    except OSError as exc:
        raise ParameterError(f"{what} cannot be read ({one_line(exc.strerror or exc, 80)})") from None
    if stat.S_ISDIR(mode):
        raise ParameterError(f"{what} is a folder, not a file")
    if not stat.S_ISREG(mode):
        raise ParameterError(f"{what} is not a regular file (a pipe, device or socket)")
    try:
        with path.open("rb") as fh:
            data = fh.read(MAX_INPUT_BYTES + 1)
    except PermissionError:
        raise ParameterError(f"{what} cannot be read (permission denied)") from None
    except OSError as exc:
        raise ParameterError(f"{what} cannot be read ({one_line(exc.strerror or exc, 80)})") from None
    if len(data) > MAX_INPUT_BYTES:
        raise ParameterError(f"{what} is larger than {MAX_INPUT_BYTES // 2**20} MiB")
    return data


def one_line(message: object, limit: int | None = None) -> str:
    """A message (or an exception's) as one line, whatever text it quotes; cut at ``limit``."""
    text = " ".join(str(message).split())
    return text if limit is None or len(text) <= limit else text[: limit - 3] + "..."


@dataclasses.dataclass(frozen=True)
class Bounds:
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False  # True: value must be > lo rather than >= lo
    choices: Collection[str] = ()  # a tuple, or a registry (its names as they are now)
    text: bool = False  # any string (a file path); checked by its owner
    integer: bool = False  # a count: whole numbers only (no fit or sample varies it)

    def describe(self) -> str:
        if self.text:
            return "a file path"
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        left = "(" if self.lo_open else "["
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return ("a whole number " if self.integer else "") + f"in {left}{lo}, {hi}]"

    def admits(self, value: Any) -> bool:
        if self.choices:
            return value in self.choices
        if self.integer and value != int(value):
            return False
        if self.lo is not None and (value < self.lo or (self.lo_open and value == self.lo)):
            return False
        return self.hi is None or value <= self.hi


@dataclasses.dataclass(frozen=True)
class Param:
    """One parameter: its name carries the unit where it has one; ``unit`` says it again
    for the listing (`cervixmj params`), ``owner`` says who reads it."""

    name: str
    default: Any
    unit: str
    doc: str
    bounds: Bounds
    owner: str = "core"

    def check(self, value: Any) -> None:
        b = self.bounds
        if b.text:
            if not isinstance(value, str):
                raise ParameterError(f"parameter {self.name} = {value!r}: must be {b.describe()}")
            return
        if b.choices:
            if not isinstance(value, str) or not b.admits(value):
                raise ParameterError(f"parameter {self.name} = {value!r}: must be {b.describe()}")
            return
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"parameter {self.name} = {value!r}: must be a number {b.describe()}")
        if not math.isfinite(value) or not b.admits(value):
            raise ParameterError(f"parameter {self.name} = {value!r}: must be {b.describe()}")


@dataclasses.dataclass(frozen=True)
class Slider:
    """A parameter the live viewer's panel sets (a change restarts the run): its label, the
    slider's range (the parameter's own bounds still apply) and format. A parameter with
    choices is a drop-down instead."""

    name: str
    label: str
    lo: float = 0.0
    hi: float = 0.0
    fmt: str = ""


def param(name: str, default: Any, unit: str, doc: str, bounds: Bounds, owner: str = "core") -> Param:
    return Param(name, default, unit, doc, bounds, owner)


POSITIVE = Bounds(0.0, None, lo_open=True)
NON_NEGATIVE = Bounds(0.0, None)


#: Whether files that parameters name (a schedule) must exist and read: not for a saved
#: run read back to be rendered or recorded, which needs no new simulation.
_FILES_CHECKED = contextvars.ContextVar("files_checked", default=True)


def files_checked() -> bool:
    return _FILES_CHECKED.get()


@contextlib.contextmanager
def saved_run():
    """Read parameters of a finished run: files they name need not exist any more."""
    token = _FILES_CHECKED.set(False)
    try:
        yield
    finally:
        _FILES_CHECKED.reset(token)

