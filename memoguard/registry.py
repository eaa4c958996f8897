"""One registration idiom for everything chosen by name: policies, reasoners, worlds, map families.

A `Registry` maps names to entries; `register` adds one (also usable as a class decorator);
`get` fails with one line naming the kind and the choices. Plug-ins outside this package register
through the entry-point group `memoguard.<kind>s` (e.g. `memoguard.policies`), loaded on first
lookup, so a plug-in is found by the same `get` as a built-in and gets the same checks. An entry may
also be registered by reference (`register_lazy`), imported when first looked up, so a module that
builds on the registry's owner (MemoGuard+ on the policies) needs no import from the owner back to it.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable, Generic, Iterator, TypeVar

from memoguard.errors import MemoGuardError, bounded

T = TypeVar("T")


@dataclass(frozen=True)
class _Reference:
    """`module:attribute` of an entry not imported yet."""

    target: str

    def load(self):
        module, _, attr = self.target.partition(":")
        return getattr(importlib.import_module(module), attr)


class Registry(Generic[T]):
    def __init__(self, kind: str, group: str | None = None):
        self.kind = kind
        self.group = group or f"memoguard.{kind}s"
        self._entries: dict[str, T | _Reference] = {}
        self._plugins_loaded = False

    def register(self, name: str, entry: T | None = None, *, replace: bool = False) -> Callable[[T], T] | T:
        """`register(name, entry)`, or `@register(name)` above a class or function. A second entry under
        the same name is refused unless `replace` (a worker re-installing its plug-ins for a new job)."""
        if entry is None:
            return lambda e: self.register(name, e, replace=replace)
        if not replace and name in self._entries and self._entries[name] is not entry:
            raise MemoGuardError(f"{self.kind} {name!r} is registered twice")
        self._entries[name] = entry
        return entry

    def register_lazy(self, name: str, target: str) -> None:
        """Register the entry `target` (`module:attribute`) under `name`, in this place of the order, imported
        at its first lookup."""
        self.register(name, _Reference(target))

    def _resolved(self, name: str) -> T:
        entry = self._entries[name]
        if isinstance(entry, _Reference):
            entry = self._entries[name] = entry.load()
        return entry

    def _load_plugins(self) -> None:
        if self._plugins_loaded:
            return
        self._plugins_loaded = True
        from importlib.metadata import entry_points  # ≈ 20 ms of imports, paid at the first lookup by name
        for ep in entry_points(group=self.group):
            if ep.name not in self._entries:
                try:
                    self.register(ep.name, ep.load())
                except Exception as err:  # a broken plug-in must not break the built-ins
                    raise MemoGuardError(f"{self.kind} plug-in {ep.name!r} ({ep.value}) failed to load: {err}") from None

    def get(self, name: str) -> T:
        self._load_plugins()
        if name not in self._entries:
            raise MemoGuardError(f"unknown {self.kind} {name!r}; choose from {bounded(self)}")
        return self._resolved(name)

    __getitem__ = get
    """`registry[name]` is `registry.get(name)`: the same one-line error for an unknown name."""

    def __contains__(self, name: object) -> bool:
        self._load_plugins()
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        self._load_plugins()
        return iter(list(self._entries))

    def __len__(self) -> int:
        self._load_plugins()
        return len(self._entries)

    def items(self) -> list[tuple[str, T]]:
        self._load_plugins()
        return [(name, self._resolved(name)) for name in list(self._entries)]

    def values(self) -> list[T]:
        self._load_plugins()
        return [self._resolved(name) for name in list(self._entries)]
