"""One registry type shared by every plugin family: readers, detectors, signatures, backends.

A registry maps names to entries of one type: a sequence reader, a detector factory, a
signature class, a community backend function. Built-in entries are registered explicitly,
in one place (:func:`topomap.plugins.register_builtins`), the first time any registry is
looked up; third-party plugins register through the entry-point group ``topomap.<family>``
of their package (``[project.entry-points."topomap.signatures"] my-sig = "pkg.mod:MySig"``)
or by calling :meth:`Registry.add`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator
from importlib.metadata import entry_points
from typing import Generic, TypeVar

from topomap.errors import InputError

T = TypeVar("T")

__all__ = ["Registry"]

# the module whose register_builtins() registers every built-in plugin
_BUILTINS_MODULE = "topomap.plugins"
_builtins_loaded = [False]


def _load_builtins() -> None:
    if _builtins_loaded[0]:
        return
    _builtins_loaded[0] = True  # first: the registrations below call back into registries
    importlib.import_module(_BUILTINS_MODULE).register_builtins()


class Registry(Generic[T]):
    """Named entries of one plugin family.

    Parameters
    ----------
    family : str
        Plural name of the family (``"signatures"``); also the entry-point group suffix.

    Examples
    --------
    >>> r: Registry[int] = Registry("demo")
    >>> r.add("one", 1)
    1
    >>> r.get("one"), "one" in r, r.names()
    (1, True, ['one'])
    >>> try:
    ...     r.get("two")
    ... except InputError as e:
    ...     print(e)
    unknown demo 'two' (choices: one)
    """

    def __init__(self, family: str) -> None:
        self.family = family
        self._entries: dict[str, T] = {}
        self._entry_points_loaded = False

    def add(self, name: str, entry: T) -> T:
        """Register ``entry`` under ``name`` (names are unique within a family); returns it."""
        if not name or name != name.strip():
            raise ValueError(f"bad {self.family} name {name!r}")
        if name in self._entries and self._entries[name] is not entry:
            raise ValueError(f"{self.family} {name!r} is already registered")
        self._entries[name] = entry
        return entry

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator form of :meth:`add` (for plugins defined outside topomap)."""

        def decorate(entry: T) -> T:
            return self.add(name, entry)

        return decorate

    def _load(self) -> None:
        _load_builtins()
        if self._entry_points_loaded:
            return
        self._entry_points_loaded = True
        for ep in entry_points(group=f"topomap.{self.family}"):
            if ep.name not in self._entries:
                self._entries[ep.name] = ep.load()

    def get(self, name: str) -> T:
        """The entry registered as ``name``; a clear error listing the choices otherwise."""
        self._load()
        try:
            return self._entries[name]
        except KeyError:
            choices = ", ".join(sorted(self._entries)) or "none"
            raise InputError(None, f"unknown {self.family} {name!r} (choices: {choices})") from None

    def names(self) -> list[str]:
        """Registered names, sorted."""
        self._load()
        return sorted(self._entries)

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __contains__(self, name: object) -> bool:
        self._load()
        return name in self._entries
