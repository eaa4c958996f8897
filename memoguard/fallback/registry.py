"""Reasoners by name, so the CLI's `--fallback planner|ollama` flags map onto one constructor call."""

from __future__ import annotations

from memoguard.config import SimConfig
from memoguard.errors import MemoGuardError
from memoguard.fallback.base import Reasoner
from memoguard.fallback.ollama import OllamaConfig, OllamaReasoner
from memoguard.fallback.planner import PlannerReasoner

REASONER_KINDS = ("planner", "ollama")


def make_reasoner(kind: str, *, url: str = OllamaConfig.url, model: str = OllamaConfig.model,
                  timeout_s: float = OllamaConfig.read_timeout_s, config: SimConfig | None = None,
                  compute_power_w: float | None = OllamaConfig.compute_power_w) -> Reasoner:
    """`timeout_s` is the read timeout (it must cover a cold model load); connecting gets at most as long.

    `compute_power_w` None charges the paper's per-call constants; a wattage charges measured latency × W.
    """
    if kind == "planner":
        return PlannerReasoner(config)
    if kind == "ollama":
        connect = min(OllamaConfig.connect_timeout_s, timeout_s)
        return OllamaReasoner(OllamaConfig(url=url, model=model, connect_timeout_s=connect,
                                           read_timeout_s=timeout_s, compute_power_w=compute_power_w), config)
    raise MemoGuardError(f"unknown fallback {kind!r}; choose one of {', '.join(REASONER_KINDS)}")
