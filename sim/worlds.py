"""How trials are set up: the world registry and the runtime a worker builds once."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from memoguard.config import Profile, SimConfig, profile_named
from memoguard.errors import MemoGuardError
from memoguard.fallback.base import Reasoner
from memoguard.fallback import registry
from memoguard.memory import MemoryBank
from memoguard.policies import Runtime
from memoguard.retrieval import Retriever
from memoguard.sim.graph_world import GraphWorld


def _physical_world(config: SimConfig, profile: Profile):
    from memoguard.sim.physical_world import PhysicalWorld  # imported lazily: mujoco only where needed
    return PhysicalWorld(config, profile)


WORLDS: dict[str, Callable[[SimConfig, Profile], object]] = {"graph": GraphWorld, "physical": _physical_world}


@dataclass(frozen=True)
class FallbackSpec:
    kind: str = "planner"
    url: str = "http://127.0.0.1:11434"
    model: str = "llama3.2:3b"
    timeout_s: float = 30.0


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs to rebuild the runtime (picklable, cheap to ship)."""

    profile: str = "default"
    world: str = "graph"
    bank_path: str | None = None
    fallback: FallbackSpec = field(default_factory=FallbackSpec)
    config: SimConfig = field(default_factory=SimConfig)

    def validate(self) -> None:
        profile_named(self.profile)
        if self.world not in WORLDS:
            raise MemoGuardError(f"--world: unknown world {self.world!r}; choose {', '.join(WORLDS)}")
        if self.bank_path is not None and not Path(self.bank_path).is_file():
            raise MemoGuardError(f"--memory: no such memory bank file {self.bank_path!r}")


def make_reasoner(spec: FallbackSpec, config: SimConfig) -> Reasoner:
    return registry.make_reasoner(spec.kind, url=spec.url, model=spec.model, timeout_s=spec.timeout_s, config=config)


def build_runtime(spec: RunSpec, bank: MemoryBank | None = None) -> Runtime:
    profile = profile_named(spec.profile)
    if bank is None and spec.bank_path is not None:
        bank = MemoryBank.load(spec.bank_path)
    retriever = Retriever(bank, spec.config, profile.retrieval_sample) if bank is not None else None
    return Runtime(spec.config, profile, make_reasoner(spec.fallback, spec.config), retriever)


def make_world(spec: RunSpec):
    return WORLDS[spec.world](spec.config, profile_named(spec.profile))
