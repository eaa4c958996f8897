"""A run's options as a command states them (`RunOptions`), checked and turned into the `RunSpec` a sweep
ships to its workers. Each error names the flag that supplied the value, since that is what the user typed."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable, Sequence, TypeVar

from memoguard.errors import MemoGuardError, bounded
from memoguard.sim.eval.runspec import FallbackSpec, RunSpec

if TYPE_CHECKING:
    from memoguard.memory import MemoryBank
    from memoguard.sim.scenarios.scenario import Scenario

T = TypeVar("T")

OLLAMA_FLAGS = {"url": "--ollama-url", "model": "--ollama-model", "read_timeout_s": "--fallback-timeout"}
"""The flag of each OllamaConfig field."""

OLLAMA_PROBE_TIMEOUT_S = 5.0
"""The reachability probe of the Ollama server waits at most this long (or the read timeout, if shorter)."""


def flagged(flag: str, parse: Callable[[], T]) -> T:
    """`parse()`, its core error prefixed with the command-line flag that supplied the value."""
    try:
        return parse()
    except MemoGuardError as err:
        raise MemoGuardError(f"{flag}: {err}") from None


@dataclass(frozen=True)
class RunOptions:
    """What a command's flags say about its runs; `world_config` and `guard` are file paths."""

    profile: str = "default"
    world: str = "graph"
    world_config: str | None = None
    bank: str | None = None
    fallback: FallbackSpec = field(default_factory=FallbackSpec)
    guard: str | None = None


def guard_threshold(path: str | None) -> float | None:
    """The threshold a `--guard` file sets (None without --guard)."""
    if path is None:
        return None
    from memoguard.sim.eval.guard_calibration import load_guard_threshold
    try:
        return load_guard_threshold(json.loads(Path(path).read_text()))
    except OSError as err:
        raise MemoGuardError(f"--guard: {path}: cannot read ({err.strerror})") from None
    except (ValueError, TypeError, AttributeError) as err:
        raise MemoGuardError(f"--guard: {path}: not a guard file ({err})") from None


def with_guard(spec: RunSpec, path: str | None) -> RunSpec:
    """`spec` with the guard file's threshold in its config (unchanged without --guard)."""
    threshold = guard_threshold(path)
    return spec if threshold is None else replace(spec, config=replace(spec.config, plus_guard_threshold=threshold))


def run_spec(o: RunOptions) -> RunSpec:
    """The checked RunSpec of `o`: profile, world and its settings file, bank, fallback, guard; with Ollama,
    the server is probed now rather than at the first trial."""
    from memoguard.config import profile_named
    from memoguard.fallback.registry import REASONERS
    from memoguard.sim.worlds.world import load_world_config, world_spec
    flagged("--profile", lambda: profile_named(o.profile))
    flagged("--world", lambda: world_spec(o.world))
    world_config = flagged("--world-config", lambda: load_world_config(o.world, o.world_config)) \
        if o.world_config else None
    spec = RunSpec(profile=o.profile, world=o.world, bank_path=o.bank, world_config=world_config, fallback=o.fallback)
    flagged("--memory", spec.validate)
    flagged("--fallback", lambda: REASONERS.get(spec.fallback.kind))
    spec = with_guard(spec, o.guard)
    if spec.fallback.kind == "ollama":
        from memoguard.fallback.ollama import OllamaConfig, check_server
        f = spec.fallback
        for name, value in (("url", f.url), ("model", f.model), ("read_timeout_s", f.timeout_s)):
            flagged(OLLAMA_FLAGS[name], lambda: OllamaConfig(**{name: value}))
        check_server(f.url, min(f.timeout_s, OLLAMA_PROBE_TIMEOUT_S), f.model)
    return spec


# --- does the bank speak of these scenarios? ------------------------------------------------------------
@dataclass(frozen=True)
class BankCoverage:
    """Which map classes a bank remembers, which the scenarios are of, and how many scenarios it covers."""

    bank_classes: tuple[str, ...]
    scenario_classes: tuple[str, ...]
    covered: int
    scenarios: int

    @property
    def missing(self) -> tuple[str, ...]:
        return tuple(c for c in self.scenario_classes if c not in self.bank_classes)


def bank_coverage(bank_classes: Iterable[str], scenarios: Sequence[Scenario]) -> BankCoverage:
    remembered = tuple(sorted(set(bank_classes)))
    return BankCoverage(remembered, tuple(sorted({s.map_class for s in scenarios})),
                        sum(s.map_class in remembered for s in scenarios), len(scenarios))


def check_bank_covers(spec: RunSpec, policies: Sequence[str], scenarios: Sequence[Scenario],
                      warn: Callable[[str], None] = lambda line: print(line, file=sys.stderr)) -> MemoryBank | None:
    """Before any trial of a memory policy: a bank with no memory of the scenarios' map classes is refused
    (its policies would never find an eligible memory and quietly fall back every step, a table that looks like
    a result); one that covers some of them gets one warning line with the share it covers. Returns the bank
    it read (None when no memory policy needs one), so a caller in this process need not read it again."""
    from memoguard.memory import MemoryBank
    from memoguard.policies import uses_memory
    if spec.bank_path is None or not any(uses_memory(p) for p in policies):
        return None
    bank = MemoryBank.load(spec.bank_path)
    if len(bank) == 0:
        return bank  # an empty bank is refused as such where the runtime is built
    c = bank_coverage((m.intent.map_class for m in bank), scenarios)
    sides = (f"the bank remembers map classes {bounded(c.bank_classes) or 'none'}; the scenarios are of "
             f"{bounded(c.scenario_classes)}")
    if c.covered == 0:
        raise MemoGuardError(f"--memory: {spec.bank_path}: no memory of the scenarios' map classes ({sides}): "
                             "build a bank on clean scenarios of these families (`memoguard memory build`)")
    if c.covered < c.scenarios:
        warn(f"memoguard: warning: --memory {spec.bank_path} covers {c.covered} of {c.scenarios} scenarios "
             f"({c.covered / c.scenarios:.0%}): no memory of {bounded(c.missing)} ({sides})")
    return bank
