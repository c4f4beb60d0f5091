"""A registry of plug-ins by name: the model variants, the devices, the tissue laws.

Each holds the package's own entries, then those that other packages declare as
``importlib.metadata`` entry points (``[project.entry-points."cervixmj.devices"]``, or
``"cervixmj.tissue_laws"``: ``name = "module:OBJECT"``, the object an instance of the
contract whose ``name`` is the entry point's), loaded once, when the registry is first used,
and then whatever :meth:`Registry.register` adds in the running process. The rest of the
package asks an entry what it can do (its attributes, docs/architecture.md), never its name.

A plug-in that cannot load, raises, is not an instance of the contract, names itself
otherwise or takes a name (or a parameter) already taken is left out, and remembered: asking
for it, or :meth:`Registry.check` (which the CLI calls before any command), raises a
:class:`PluginError` that names the entry point and the cause, so the CLI prints one line
and exits 2.

Entries bring parameters (``parameters``). The parameter set (cervixmj/params.py) is built
once from every registry, when cervixmj is imported, so an entry registered in-process after
that may declare none; one with parameters is an entry point. An in-process entry exists in
that process only: spawned workers (render workers, Dask workers) see the entry points alone.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterable, Iterator, Mapping
from importlib import metadata
from typing import Any, TypeVar

from cervixmj.parameter import Param, ParameterError, one_line

T = TypeVar("T")


class PluginError(ParameterError):
    """A plug-in that cannot be loaded or registered: bad input, like a bad parameter."""


class Registry(Mapping[str, T]):
    """Entries by name (a read-only mapping). ``kind`` is what the CLI and the messages call
    one (the parameter that chooses it: ``device``, ``tissue_law``; or ``model``), ``base``
    the contract every entry is an instance of, ``group`` the entry-point group (None: no
    entry points)."""

    def __init__(self, kind: str, base: type, builtin: Callable[[], Iterable[T]],
                 group: str | None = None):
        self.kind, self.base, self.group = kind, base, group
        self._builtin = builtin
        self._entries: dict[str, T] | None = None
        self._origin: dict[str, str] = {}  # name -> where it came from, for the messages
        self._failed: dict[str, str] = {}  # name (or entry point) -> why it was left out
        self._sealed = False  # the parameter set is built: no new parameters

    # -- the mapping -----------------------------------------------------------------------
    def _loaded(self) -> dict[str, T]:
        if self._entries is None:
            self._entries = {}
            for entry in self._builtin():
                self._add(entry, "cervixmj")
            if self.group is not None:
                self._load_entry_points()
        return self._entries

    def __getitem__(self, name: str) -> T:
        return self._loaded()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._loaded())

    def __len__(self) -> int:
        return len(self._loaded())

    def __contains__(self, name: object) -> bool:
        return name in self._loaded()

    __hash__ = object.__hash__  # a Param's Bounds may hold the registry as its choices

    def __eq__(self, other: object) -> bool:
        return self is other

    def __repr__(self) -> str:
        return f"Registry({self.kind}: {', '.join(self._loaded())})"

    # -- lookups ---------------------------------------------------------------------------
    def entry(self, name: str) -> T:
        """The entry ``name``; a ParameterError listing the choices (or saying why a
        plug-in of that name was left out) if there is none."""
        entries = self._loaded()
        if name in entries:
            return entries[name]
        if name in self._failed:
            raise PluginError(self._failed[name])
        raise ParameterError(f"{self.kind} {name!r}: must be one of {', '.join(entries)}")

    def names(self, where: Callable[[T], bool]) -> tuple[str, ...]:
        """The names of the entries for which ``where`` holds, in registry order."""
        return tuple(name for name, entry in self._loaded().items() if where(entry))

    def check(self) -> None:
        """Raise the first plug-in problem as a PluginError (the CLI: one line, exit 2)."""
        self._loaded()
        if self._failed:
            raise PluginError(next(iter(self._failed.values())))

    def parameters(self, taken: Mapping[str, Param]) -> list[Param]:
        """Every parameter the entries declare, in registry order, for the parameter set;
        a plug-in that declares one of ``taken`` (or of an entry before it) is left out.
        After this, entries that declare parameters cannot be registered any more."""
        seen = dict(taken)
        out: list[Param] = []
        for name, entry in list(self._loaded().items()):
            own = list(getattr(entry, "parameters", ()))
            clash = next((s.name for s in own if s.name in seen), None)
            if clash is not None:
                if self._origin[name] == "cervixmj":
                    raise RuntimeError(f"{self.kind} {name!r}: parameter {clash!r} is declared twice")
                self._reject(name, f"{self._origin[name]}: its parameter {clash!r} is already one "
                                   f"of cervixmj's (owner {seen[clash].owner!r})")
                continue
            seen.update((s.name, s) for s in own)
            out += own
        self._sealed = True
        return out

    # -- adding ----------------------------------------------------------------------------
    def register(self, entry: T) -> T:
        """Add ``entry`` in this process (e.g. from a test or a script); a PluginError if it
        is not an instance of the contract, its name is taken, or it declares parameters
        after the parameter set was built."""
        self._loaded()
        where = f"{self.kind} {getattr(entry, 'name', entry)!r} (register)"
        problem = self._problem(entry, None)
        if problem is None and self._sealed and getattr(entry, "parameters", ()):
            problem = (f"declares parameters ({', '.join(s.name for s in entry.parameters)}), "
                       "but cervixmj's parameter set is built when cervixmj is imported: "
                       f"declare it as an entry point (group {self.group}), which loads first")
        if problem is not None:
            raise PluginError(f"{where}: {problem}")
        self._add(entry, "register()")
        return entry

    def unregister(self, name: str) -> None:
        """Remove an entry that :meth:`register` added (a test's, when it is done)."""
        if self._origin.get(name) != "register()":
            raise PluginError(f"{self.kind} {name!r}: not one that register() added")
        del self._loaded()[name]
        del self._origin[name]

    @contextlib.contextmanager
    def swapped(self, entry: T) -> Iterator[T]:
        """``entry`` in place of the entry of its name while the block runs (a test's
        variant of an entry); the old one is put back after."""
        entries, name = self._loaded(), entry.name  # type: ignore[attr-defined]
        old = entries[name]
        entries[name] = entry
        try:
            yield entry
        finally:
            entries[name] = old

    def _problem(self, entry: Any, name: str | None) -> str | None:
        """Why ``entry`` (from the entry point ``name``, if any) cannot be registered, or None."""
        if not isinstance(entry, self.base):
            return f"is a {type(entry).__name__}, not a {self.base.__name__} instance"
        own = getattr(entry, "name", None)
        if not isinstance(own, str) or not own.isidentifier():
            return f"its name {own!r} is not a plain name (letters, digits, _)"
        if name is not None and own != name:
            return f"the object names itself {own!r}, not {name!r}"
        if own in self._loaded():
            return f"the name {own!r} is taken (by the {self.kind} from {self._origin[own]})"
        return None

    def _add(self, entry: T, origin: str) -> None:
        assert self._entries is not None
        name = entry.name  # type: ignore[attr-defined]
        if name in self._entries:
            raise RuntimeError(f"{self.kind} {name!r} registered twice")
        self._entries[name] = entry
        self._origin[name] = origin

    def _reject(self, name: str, why: str) -> None:
        assert self._entries is not None
        self._entries.pop(name, None)
        self._failed[name] = why

    def _load_entry_points(self) -> None:
        for point in metadata.entry_points(group=self.group):
            dist = getattr(point, "dist", None)
            where = (f"plug-in entry point {point.name} = {point.value} (group {self.group}"
                     + (f", distribution {dist.name}" if dist is not None else "") + ")")
            try:
                entry = point.load()
            except Exception as exc:  # a plug-in's own bug: said in one line, not raised
                self._failed[point.name] = (f"{where} cannot be loaded: {type(exc).__name__}: "
                                            f"{one_line(exc, 300)}")
                continue
            problem = self._problem(entry, point.name)
            if problem is not None:
                self._failed.setdefault(point.name, f"{where}: {problem}")
                continue
            self._add(entry, where)


def check_all(*registries: Registry) -> None:
    """Raise the first plug-in problem of any of ``registries``."""
    for registry in registries:
        registry.check()
