"""Supervisory policies under the reference's names, in one registry (spec §12).

Every policy maps (state, induced graph, mission) to a `Decision`: the command plus why — which
memories were retrieved with what score, the contract verdict, and whether a fallback ran. All
share the reference's wrapper: below the emergency floor, or once aborting, walk home by planner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from memoguard.actions import Action, Command, allowed_actions
from memoguard.config import Profile, SimConfig
from memoguard.contracts import ContractChecker, ContractVerdict
from memoguard.errors import MemoGuardError, bounded
from memoguard.fallback.base import FallbackRequest, FallbackResult, Reasoner
from memoguard.graph import TopoGraph
from memoguard.episodes import EpisodicMemory, Retrieved, ReuseRecord
from memoguard.navigation import Navigator
from memoguard.registry import Registry
from memoguard.state import Mission, RobotState
from memoguard.vocabulary import DecisionSource

if TYPE_CHECKING:
    from memoguard.retrieval import Retriever  # numpy: loaded by whoever builds one, not by `--help`


@dataclass(frozen=True)
class Candidate:
    """One validated memory: its verdict, the numbers of its rank, and what reusing it would execute."""

    position: int
    """Its place in the retrieval order (0 = most similar)."""
    retrieved: Retrieved
    verdict: ContractVerdict
    reliability: float
    resource_factor: float
    command: Command
    repaired: bool = False
    demoted: bool = False

    @property
    def rank(self) -> float:
        return self.retrieved.score * self.reliability * self.resource_factor

    @property
    def usable(self) -> bool:
        return self.verdict.accepted and not self.demoted

    def to_json(self) -> dict[str, Any]:
        m = self.retrieved.memory
        return {"position": self.position, "memory_id": m.id, "action": m.action.value,
                "to_node": self.command.to_node, "score": self.retrieved.score, "reliability": self.reliability,
                "resource_factor": self.resource_factor, "rank": self.rank, "accepted": self.verdict.accepted,
                "repaired": self.repaired, "demoted": self.demoted,
                "margins": {c.name: _finite(c.signed_margin) for c in self.verdict.checks},
                "failed": list(self.verdict.failed)}


@dataclass(frozen=True)
class Explanation:
    """Which candidate was chosen over which, and why (the step record's `decision.explanation`; MemoGuard+
    writes one, `memoguard.guard_plus`). Here beside `Decision`, which carries it."""

    candidates: tuple[Candidate, ...]
    chosen: int | None
    """Index into `candidates` of the reused one (None: none reused)."""
    reason: str
    guard_threshold: float | None = None

    def to_json(self) -> dict[str, Any]:
        return {"reason": self.reason, "chosen": self.chosen, "guard_threshold": _finite(self.guard_threshold),
                "candidates": [c.to_json() for c in self.candidates]}


def _finite(x: float | None) -> float | str | None:
    return x if x is None or math.isfinite(x) else str(x)


@dataclass(frozen=True)
class Decision:
    command: Command
    policy: str
    source: str
    """memory | fallback | planner | inspection | forced_abort | heuristic"""
    retrieved: tuple[Retrieved, ...] = ()
    verdict: ContractVerdict | None = None
    fallback: FallbackResult | None = None
    chosen: int = 0
    """Index in `retrieved` of the memory a memory-sourced decision reused."""
    explanation: Explanation | None = None
    """MemoGuard+: every candidate validated, with its margins and rank, and why the chosen one won."""

    @property
    def fallback_call(self) -> bool:
        """Counted as a paper 'fallback call' (a charged reasoning step)."""
        return self.command.charged

    @property
    def reused(self) -> EpisodicMemory | None:
        """The bank memory this decision reused (None unless the source is memory)."""
        if self.source != DecisionSource.MEMORY or not self.retrieved:
            return None
        return self.retrieved[self.chosen].memory


@dataclass(frozen=True)
class Runtime:
    """What policies are built from; shared read-only by all trials of a batch."""

    config: SimConfig
    profile: Profile
    reasoner: Reasoner
    retriever: Retriever | None = None
    ledger: "dict[str, ReuseRecord] | None" = None
    """Reuse records learned during this sweep (online learning), over the bank's own; None: the bank's."""


class Policy:
    name = ""
    uses_memory = False

    def __init__(self, runtime: Runtime):
        self.runtime = runtime
        self.config, self.profile = runtime.config, runtime.profile
        if self.uses_memory and runtime.retriever is None:
            raise MemoGuardError(f"policy {self.name} needs a memory bank (retrieval over remembered episodes)")
        if self.uses_memory and not len(runtime.retriever):
            raise MemoGuardError(f"policy {self.name} needs memories, and the memory bank is empty")

    def navigator(self, graph: TopoGraph, mission: Mission) -> Navigator:
        return Navigator(graph, mission, hash_order_ties=self.profile.hash_order_recovery_ties)

    def decide(self, state: RobotState, graph: TopoGraph, mission: Mission) -> Decision:
        nav = self.navigator(graph, mission)
        if state.battery < self.config.emergency_floor or state.aborting:
            return Decision(nav.abort(state), self.name, DecisionSource.FORCED_ABORT)
        return self._decide(state, graph, mission, nav)

    def _decide(self, state: RobotState, graph: TopoGraph, mission: Mission, nav: Navigator) -> Decision:
        raise NotImplementedError

    # --- shared pieces ---------------------------------------------------------------------
    def reason(self, state: RobotState, graph: TopoGraph, mission: Mission, nav: Navigator,
               retrieved: tuple[Retrieved, ...] = (), verdict: ContractVerdict | None = None) -> Decision:
        """One charged fallback call."""
        request = FallbackRequest(state, graph, mission, nav, True, retrieved[0] if retrieved else None, verdict)
        result = self.runtime.reasoner.decide(request)
        command = Command(result.command.action, result.command.to_node, charged=True)
        return Decision(command, self.name, DecisionSource.FALLBACK, retrieved, verdict, result)

    def allowed(self, state: RobotState) -> frozenset[Action]:
        allowed = allowed_actions(state.target_inspected)
        capacity = self.profile.battery_capacity
        if capacity is not None and state.battery >= capacity:
            allowed -= {Action.WAIT_FOR_RECOVERY}  # nothing left to recover: a remembered wait would loop
        return allowed

    def retrieve(self, state: RobotState, graph: TopoGraph, mission: Mission, k: int = 1,
                 min_score: float | None = None) -> tuple[Retrieved, ...]:
        assert self.runtime.retriever is not None
        return tuple(self.runtime.retriever.retrieve(state, graph, mission, self.allowed(state), k, min_score))

    @staticmethod
    def replay(memory: EpisodicMemory, state: RobotState, nav: Navigator) -> Command:
        """Blind one-hop replay of a memory (spec §10.6)."""
        if memory.action is Action.ABORT_MISSION:
            return nav.abort(state)
        here = memory.action in (Action.INSPECT_TARGET, Action.WAIT_FOR_RECOVERY)
        return Command(memory.action, state.node if here else memory.to_node)

    @staticmethod
    def should_inspect_here(state: RobotState, graph: TopoGraph) -> bool:
        return not state.target_inspected and graph.nodes[state.node].inspectable


class AlwaysReasoning(Policy):
    name = "always_reasoning"

    def _decide(self, state, graph, mission, nav):
        return self.reason(state, graph, mission, nav)


class Oracle(Policy):
    """The heuristic without its own call costs (not privileged: it does not know the dice)."""

    name = "oracle"

    def _decide(self, state, graph, mission, nav):
        result = self.runtime.reasoner.decide(FallbackRequest(state, graph, mission, nav, False))
        charged = self.profile.charge_oracle_waits and result.command.action is Action.WAIT_FOR_RECOVERY
        command = Command(result.command.action, result.command.to_node, charged=charged)
        return Decision(command, self.name, DecisionSource.HEURISTIC, fallback=result)


class InspectAlternateViewpoint(Policy):
    name = "inspect_alternate_viewpoint"

    def _decide(self, state, graph, mission, nav):
        if state.target_inspected:
            return Decision(nav.abort(state), self.name, DecisionSource.PLANNER)
        return Decision(nav.inspect_alternate_viewpoint(state), self.name, DecisionSource.PLANNER)


class FollowPlanner(Policy):
    """Nominal planner mission: cheapest route to the target, inspect, go home; no battery logic."""

    name = "follow_planner"

    def _decide(self, state, graph, mission, nav):
        if state.target_inspected:
            return Decision(nav.abort(state), self.name, DecisionSource.PLANNER)
        return Decision(nav.follow_planner(state), self.name, DecisionSource.PLANNER)


class _MemoryPolicy(Policy):
    uses_memory = True

    def _decide(self, state, graph, mission, nav):
        if self.should_inspect_here(state, graph):
            return Decision(nav.inspect_here(state), self.name, DecisionSource.INSPECTION)
        return self._reuse(state, graph, mission, nav)

    def _reuse(self, state, graph, mission, nav) -> Decision:
        raise NotImplementedError

    def planner_default(self, state: RobotState, nav: Navigator, retrieved=()) -> Decision:
        """Top-1's uncounted planner fallback when nothing is retrieved."""
        command = nav.abort(state) if state.target_inspected else nav.follow_planner(state)
        return Decision(command, self.name, DecisionSource.PLANNER, retrieved)


class Top1Reuse(_MemoryPolicy):
    name = "top1_reuse"

    def _reuse(self, state, graph, mission, nav):
        found = self.retrieve(state, graph, mission)
        if not found:
            return self.planner_default(state, nav)
        return Decision(self.replay(found[0].memory, state, nav), self.name, DecisionSource.MEMORY, found)


class ThresholdReuse(_MemoryPolicy):
    name = "threshold_reuse"

    def _reuse(self, state, graph, mission, nav):
        found = self.retrieve(state, graph, mission)
        if not found or found[0].score < self.config.threshold_reuse_min_score:
            return self.reason(state, graph, mission, nav, found)
        return Decision(self.replay(found[0].memory, state, nav), self.name, DecisionSource.MEMORY, found)


class TopkCountReuse(_MemoryPolicy):
    """Among the top k, trust the memory with the most evidence (trials)."""

    name = "topk_count_reuse"

    def _reuse(self, state, graph, mission, nav):
        found = self.retrieve(state, graph, mission, k=self.config.topk_count_k)
        if not found:
            return self.planner_default(state, nav)
        best = max(range(len(found)), key=lambda i: found[i].memory.outcome.trials)  # first max on ties
        return Decision(self.replay(found[best].memory, state, nav), self.name, DecisionSource.MEMORY, found,
                        chosen=best)


class _GuardedPolicy(_MemoryPolicy):
    """A memory policy whose contracts hold its fallback's route: the moves its fallback calls chose this
    episode, by mission phase, so that a memory may not send the robot straight back across them."""

    def __init__(self, runtime: Runtime):
        super().__init__(runtime)
        self.fallback_origins: dict[tuple[bool, str], frozenset[str]] = {}
        """(target inspected, node) → the nodes this episode's fallback calls chose to drive there from."""

    def decide(self, state: RobotState, graph: TopoGraph, mission: Mission) -> Decision:
        if state.step == 0:  # a policy object may be reused for a new episode
            self.fallback_origins.clear()
        return super().decide(state, graph, mission)

    def reason(self, state, graph, mission, nav, retrieved=(), verdict=None) -> Decision:
        decision = super().reason(state, graph, mission, nav, retrieved, verdict)
        to = decision.command.to_node
        if self.profile.guard_holds_fallback_route and to not in (None, state.node):
            key = (state.target_inspected, to)
            self.fallback_origins[key] = self.fallback_origins.get(key, frozenset()) | {state.node}
        return decision

    def held(self, state: RobotState) -> frozenset[str]:
        """The nodes the fallback chose to drive here from in this mission phase: a memory may not
        send the robot back to them (before the inspection the way out, after it the way home)."""
        return self.fallback_origins.get((state.target_inspected, state.node), frozenset())


class MemoGuard(_GuardedPolicy):
    """Reuse the most similar memory only if its topology, outcome and resource contracts hold."""

    name = "memo_guard"

    def __init__(self, runtime: Runtime):
        super().__init__(runtime)
        self.checker = ContractChecker(runtime.config, runtime.profile)

    def _reuse(self, state, graph, mission, nav):
        c = self.config
        found = self.retrieve(state, graph, mission, k=c.guard_top_k, min_score=c.guard_min_score)
        if not found:
            return self.reason(state, graph, mission, nav)
        ranked = found
        if len(found) > 1:  # the reference's rerank; a no-op at its top-k of 1
            topology = {id(r): self.checker.topology(r.memory, state, graph, mission).score for r in found}
            ranked = tuple(sorted(found, key=lambda r: (topology[id(r)], r.memory.outcome.success_rate,
                                                        r.memory.outcome.successes), reverse=True)[:c.guard_top_k])
        verdict = self.checker.validate(ranked, state, graph, mission, nav, self.held(state))
        if verdict.accepted:
            return Decision(self.replay(ranked[0].memory, state, nav), self.name, DecisionSource.MEMORY, ranked, verdict)
        return self.reason(state, graph, mission, nav, ranked, verdict)


POLICIES: Registry[type[Policy]] = Registry("policy")
"""Policy classes by name; plug-ins register under the entry-point group `memoguard.policies`."""


def register_policy(cls: type[Policy]) -> type[Policy]:
    """Class decorator: register a `Policy` subclass under its `name` (its `uses_memory` gets the bank check)."""
    if not cls.name:
        raise MemoGuardError(f"policy class {cls.__qualname__} has no name")
    return POLICIES.register(cls.name, cls)


for _cls in (Top1Reuse, ThresholdReuse, TopkCountReuse, AlwaysReasoning, MemoGuard, Oracle,
             InspectAlternateViewpoint, FollowPlanner):
    register_policy(_cls)
POLICIES.register_lazy("memo_guard_plus", "memoguard.guard_plus:MemoGuardPlus")
"""MemoGuard+ builds on this module, so it is registered by reference and imported at its first lookup."""

PAPER_POLICIES = ("top1_reuse", "threshold_reuse", "always_reasoning", "memo_guard")


def uses_memory(name: str) -> bool:
    """Whether the registered policy `name` retrieves memories (and so needs a bank)."""
    return bool(getattr(POLICIES.get(name), "uses_memory", False))


def memory_policies() -> frozenset[str]:
    """Names of the registered policies that need a memory bank, plug-ins included, as of now."""
    return frozenset(name for name in POLICIES if uses_memory(name))


def __getattr__(name: str):
    if name == "MEMORY_POLICIES":  # computed on access, so a policy registered later is included
        return memory_policies()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def policy_names(spec: str) -> tuple[str, ...]:
    """Parse a comma-separated policy list; `paper` expands to the four paper policies."""
    names: list[str] = []
    for part in (p.strip() for p in spec.split(",") if p.strip()):
        expanded = PAPER_POLICIES if part == "paper" else (part,)
        for name in expanded:
            if name not in POLICIES:
                raise MemoGuardError(f"unknown policy {name!r}; choose from {bounded(POLICIES)} or 'paper'")
            if name not in names:
                names.append(name)
    if not names:
        raise MemoGuardError("policy list: no policy given")
    return tuple(names)


def make_policy(name: str, runtime: Runtime) -> Policy:
    return POLICIES.get(name)(runtime)

