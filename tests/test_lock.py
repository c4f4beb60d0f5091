"""requirements.lock pins every package the project installs, and nothing else, at versions
pyproject.toml allows; pyproject.toml keeps lower bounds only (docs/dependencies.md).

Under `make test-latest` (CERVIXMJ_UNLOCKED=1) the installed versions are the newest, not the
lock's, so the checks that read the installed packages are skipped there.
"""

from __future__ import annotations

import importlib.metadata
import os
import re
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parent.parent
LOCK = ROOT / "requirements.lock"
UNLOCKED = os.environ.get("CERVIXMJ_UNLOCKED") == "1"
#: the one upper bound, documented in pyproject.toml (mediapy's -vsync and ffmpeg 9)
UPPER_BOUNDS = {"imageio-ffmpeg"}


def pins(text: str) -> list[tuple[str, str]]:
    """(name, version) of each pin, in the file's order; refuses anything but name==version."""
    out = []
    for line in text.splitlines():
        if line.startswith("#") or not line.strip():
            continue
        m = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)==([^=\s;]+)", line)
        assert m, f"requirements.lock: {line!r} is not name==version"
        out.append((m.group(1), m.group(2)))
    return out


def project_requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return [Requirement(r) for r in project["dependencies"] + project["optional-dependencies"]["dev"]]


def locked() -> dict[str, str]:
    return {canonicalize_name(n): v for n, v in pins(LOCK.read_text())}


def test_the_lock_is_sorted_pinned_and_says_how_it_was_made():
    text = LOCK.read_text()
    names = [n for n, _ in pins(text)]
    assert names == sorted(names, key=str.lower), "requirements.lock: not sorted by name"
    assert len({canonicalize_name(n) for n in names}) == len(names), "a package pinned twice"
    assert "make lock" in text and "pip freeze --exclude-editable" in text


def test_pyproject_has_lower_bounds_and_the_lock_satisfies_them():
    pinned = locked()
    for req in project_requirements():
        ops = {s.operator for s in req.specifier}
        assert ">=" in ops, f"{req}: needs a lower bound"
        assert ops <= {">=", "<"} and ("<" not in ops or req.name in UPPER_BOUNDS), \
            f"{req}: lower bounds only (the lock pins)"
        name = canonicalize_name(req.name)
        assert name in pinned, f"{req.name} is not in requirements.lock: run make lock"
        assert req.specifier.contains(pinned[name], prereleases=True), \
            f"requirements.lock pins {req.name}=={pinned[name]}, outside {req}"


def closure() -> set[str]:
    """Every distribution that the project's requirements pull in (extras and markers as pip
    evaluates them), read from the installed packages' metadata."""
    seen: set[tuple[str, frozenset[str]]] = set()
    todo = [(canonicalize_name(r.name), frozenset(r.extras)) for r in project_requirements()
            if r.marker is None or r.marker.evaluate()]
    while todo:
        name, extras = todo.pop()
        if (name, extras) in seen:
            continue
        seen.add((name, extras))
        for text in importlib.metadata.requires(name) or []:
            req = Requirement(text)
            if req.marker is None or any(req.marker.evaluate({"extra": e}) for e in extras | {""}):
                todo.append((canonicalize_name(req.name), frozenset(req.extras)))
    return {name for name, _ in seen}


@pytest.mark.skipif(UNLOCKED, reason="make test-latest: the newest versions, not the lock's")
def test_the_lock_holds_every_installed_dependency_and_nothing_else():
    needed, pinned = closure(), set(locked())
    assert needed - pinned == set(), "not in requirements.lock (run make lock)"
    assert pinned - needed == set(), "in requirements.lock, but nothing requires them (run make lock)"


@pytest.mark.skipif(UNLOCKED, reason="make test-latest: the newest versions, not the lock's")
def test_the_installed_versions_are_the_locks():
    wrong = {name: (importlib.metadata.version(name), version) for name, version in locked().items()
             if importlib.metadata.version(name) != version}
    assert wrong == {}, "installed (left) is not the lock (right): make .venv/.installed"


def test_the_checks_can_fail():
    with pytest.raises(AssertionError):
        pins("numpy>=2.0\n")
    assert pins("# a comment\nnumpy==2.4.6\n") == [("numpy", "2.4.6")]
