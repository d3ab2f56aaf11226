"""Ordered registries of named extension points: tester stages (``robot.tester.stages.STAGES``) and
experiment methods (``robot.experiment.methods.METHODS``).

A kind that grows is a class plus one registration: ``STAGES.register(MyStage())``. The order of a registry
is data (the tester runs its stages in that order; the report's columns follow the methods'), and a
registration can be undone, ``with STAGES.registered(MyStage()): ...`` for tests.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Generic, Protocol, TypeVar

from robot.errors import RegistryError


class Named(Protocol):
    name: str


T = TypeVar("T", bound=Named)


class Registry(Generic[T]):
    """Entries of one kind, each under its unique ``name``, in registration order (or where ``before`` puts
    them). ``validate(entry)`` raises :class:`RegistryError` for an entry that does not declare what its kind
    needs; iterating yields the entries in order."""

    def __init__(self, kind: str, validate: Callable[[T], None] | None = None):
        self.kind = kind
        self._validate = validate
        self._entries: list[T] = []

    def register(self, entry: T, *, before: str | None = None) -> T:
        """Add ``entry`` at the end, or just before the entry named ``before``; returns it.

        Raises:
            RegistryError: its name is not a non-empty string or is taken, ``before`` is not registered, or
                ``validate`` refuses it.
        """
        if self._validate is not None:
            self._validate(entry)
        name = getattr(entry, "name", None)
        if not isinstance(name, str) or not name:
            raise RegistryError(f"a {self.kind} needs a non-empty string name, {entry!r} has {name!r}")
        if name in self.names():
            raise RegistryError(f"{self.kind} {name!r} is already registered ({self.names()})")
        index = len(self._entries) if before is None else self.names().index(self.get(before).name)
        self._entries.insert(index, entry)
        return entry

    def unregister(self, name: str) -> T:
        """Remove and return the entry called ``name`` (RegistryError if there is none)."""
        entry = self.get(name)
        self._entries.remove(entry)
        return entry

    @contextmanager
    def registered(self, entry: T, *, before: str | None = None) -> Iterator[T]:
        """``register(entry, before=before)`` for the ``with`` block only."""
        self.register(entry, before=before)
        try:
            yield entry
        finally:
            self.unregister(entry.name)

    def get(self, name: str) -> T:
        """The entry called ``name``.

        Raises:
            RegistryError: no entry has that name (the message lists those that do).
        """
        for entry in self._entries:
            if entry.name == name:
                return entry
        raise RegistryError(f"{self.kind} {name!r} is not registered (registered: {self.names()})")

    def names(self) -> tuple[str, ...]:
        """The entries' names, in order."""
        return tuple(entry.name for entry in self._entries)

    def __iter__(self) -> Iterator[T]:
        return iter(tuple(self._entries))

    def __len__(self) -> int:
        return len(self._entries)
