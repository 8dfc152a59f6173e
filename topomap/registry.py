"""One registry type shared by every plugin family (signatures, detectors, community backends).

Third-party plugins register through the entry-point group ``topomap.<family>``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from importlib.metadata import entry_points
from typing import Generic, TypeVar

from topomap.errors import InputError

T = TypeVar("T")


class Registry(Generic[T]):
    """Named factories of one plugin family.

    Examples
    --------
    >>> r: Registry[int] = Registry("demo")
    >>> r.register("one")(lambda: 1)  # doctest: +ELLIPSIS
    <function <lambda> at ...>
    >>> r.create("one")
    1
    >>> sorted(r)
    ['one']
    """

    def __init__(self, family: str) -> None:
        self.family = family
        self._factories: dict[str, Callable[..., T]] = {}
        self._entry_points_loaded = False

    def register(self, name: str) -> Callable[[Callable[..., T]], Callable[..., T]]:
        """Decorator: register ``factory`` under ``name`` (names are unique)."""

        def decorate(factory: Callable[..., T]) -> Callable[..., T]:
            if name in self._factories and self._factories[name] is not factory:
                raise ValueError(f"{self.family} {name!r} is already registered")
            self._factories[name] = factory
            return factory

        return decorate

    def _load_entry_points(self) -> None:
        if self._entry_points_loaded:
            return
        self._entry_points_loaded = True
        for ep in entry_points(group=f"topomap.{self.family}"):
            if ep.name not in self._factories:
                self._factories[ep.name] = ep.load()

    def get(self, name: str) -> Callable[..., T]:
        """The factory registered as ``name``; a clear error listing the choices otherwise.

        Examples
        --------
        >>> r: Registry[int] = Registry("demo")
        >>> _ = r.register("one")(lambda: 1)
        >>> r.get("one")()
        1
        >>> r.get("two")
        Traceback (most recent call last):
        ...
        topomap.errors.InputError: unknown demo 'two' (choices: one)
        """
        self._load_entry_points()
        try:
            return self._factories[name]
        except KeyError:
            choices = ", ".join(sorted(self._factories)) or "none"
            raise InputError(None, f"unknown {self.family} {name!r} (choices: {choices})") from None

    def create(self, name: str, **params: object) -> T:
        """Instantiate the plugin ``name`` with ``params``."""
        return self.get(name)(**params)

    def __iter__(self) -> Iterator[str]:
        self._load_entry_points()
        return iter(sorted(self._factories))

    def __contains__(self, name: object) -> bool:
        self._load_entry_points()
        return name in self._factories
