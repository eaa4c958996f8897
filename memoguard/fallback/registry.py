"""Reasoners by name, so `--fallback planner|ollama` (or a plug-in's name) maps onto one constructor call.

A reasoner factory takes the simulator config and keyword options (`url`, `model`, `timeout_s`,
`compute_power_w`; a factory ignores the ones it does not use) and returns a `Reasoner`. Plug-ins
register under the entry-point group `memoguard.reasoners`.
"""

from __future__ import annotations

from typing import Any, Callable

from memoguard.config import SimConfig
from memoguard.fallback.base import Reasoner
from memoguard.fallback.ollama import OllamaConfig, OllamaReasoner
from memoguard.fallback.planner import PlannerReasoner
from memoguard.registry import Registry

ReasonerFactory = Callable[..., Reasoner]
"""`factory(config: SimConfig, **options) -> Reasoner`."""

REASONERS: Registry[ReasonerFactory] = Registry("reasoner")


def register_reasoner(name: str) -> Callable[[ReasonerFactory], ReasonerFactory]:
    """Decorator: register a reasoner factory under `name`."""
    return REASONERS.register(name)


@register_reasoner("planner")
def _planner(config: SimConfig, **_options: Any) -> Reasoner:
    return PlannerReasoner(config)


@register_reasoner("ollama")
def _ollama(config: SimConfig, *, url: str = OllamaConfig.url, model: str = OllamaConfig.model,
            timeout_s: float = OllamaConfig.read_timeout_s,
            compute_power_w: float | None = OllamaConfig.compute_power_w, **_options: Any) -> Reasoner:
    connect = min(OllamaConfig.connect_timeout_s, timeout_s)
    return OllamaReasoner(OllamaConfig(url=url, model=model, connect_timeout_s=connect, read_timeout_s=timeout_s,
                                       compute_power_w=compute_power_w), config)


def make_reasoner(kind: str, *, config: SimConfig, **options: Any) -> Reasoner:
    """The registered reasoner `kind`, built for `config`.

    For `ollama`: `timeout_s` is the read timeout (it must cover a cold model load; connecting gets at
    most as long); `compute_power_w` None charges the paper's per-call constants, a wattage charges
    measured latency × W.
    """
    return REASONERS.get(kind)(config, **options)
