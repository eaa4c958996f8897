"""One registration idiom for everything chosen by name: policies, reasoners, worlds, map families.

A `Registry` maps names to entries; `register` adds one (also usable as a class decorator);
`get` fails with one line naming the kind and the choices. Plug-ins outside this package register
through the entry-point group `memoguard.<kind>s` (e.g. `memoguard.policies`), loaded on first
lookup, so a plug-in is found by the same `get` as a built-in and gets the same checks.
"""

from __future__ import annotations

from typing import Callable, Generic, Iterator, TypeVar

from memoguard.errors import MemoGuardError, bounded

T = TypeVar("T")


class Registry(Generic[T]):
    def __init__(self, kind: str, group: str | None = None):
        self.kind = kind
        self.group = group or f"memoguard.{kind}s"
        self._entries: dict[str, T] = {}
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
        try:
            return self._entries[name]
        except KeyError:
            raise MemoGuardError(f"unknown {self.kind} {name!r}; choose from {bounded(self)}") from None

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
        return list(self._entries.items())

    def values(self) -> list[T]:
        self._load_plugins()
        return list(self._entries.values())
