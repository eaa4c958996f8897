"""How trials are set up: the `RunSpec` a sweep ships to its workers and the runtime a worker builds once."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from memoguard.config import SimConfig, profile_named
from memoguard.errors import MemoGuardError
from memoguard.fallback.base import Reasoner
from memoguard.fallback import registry
from memoguard.fallback.ollama import OllamaConfig
from memoguard.memory import MemoryBank
from memoguard.policies import Runtime
from memoguard.retrieval import Retriever
from memoguard.sim.worlds import world as worlds


@dataclass(frozen=True)
class FallbackSpec:
    kind: str = "planner"
    url: str = OllamaConfig.url
    model: str = OllamaConfig.model
    timeout_s: float = OllamaConfig.read_timeout_s


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs to rebuild the runtime (picklable, cheap to ship)."""

    profile: str = "default"
    world: str = "graph"
    bank_path: str | None = None
    fallback: FallbackSpec = field(default_factory=FallbackSpec)
    config: SimConfig = field(default_factory=SimConfig)
    world_config: Any = None
    """The world's own settings (`sim.worlds.settings`); None: its registered defaults."""

    def validate(self) -> None:
        profile_named(self.profile)
        worlds.world_spec(self.world)
        if self.bank_path is not None and not Path(self.bank_path).is_file():
            raise MemoGuardError(f"no such memory bank file {self.bank_path!r}")

    @property
    def world_spec(self) -> worlds.WorldSpec:
        return worlds.world_spec(self.world)


def make_reasoner(spec: FallbackSpec, config: SimConfig) -> Reasoner:
    return registry.make_reasoner(spec.kind, url=spec.url, model=spec.model, timeout_s=spec.timeout_s, config=config)


def build_runtime(spec: RunSpec, bank: MemoryBank | None = None) -> Runtime:
    profile = profile_named(spec.profile)
    if bank is None and spec.bank_path is not None:
        bank = MemoryBank.load(spec.bank_path)
    retriever = Retriever(bank, spec.config, profile.retrieval_sample) if bank is not None else None
    return Runtime(spec.config, profile, make_reasoner(spec.fallback, spec.config), retriever)


def make_world(spec: RunSpec) -> worlds.World:
    return worlds.make_world(spec.world, spec.config, profile_named(spec.profile), spec.world_config)
