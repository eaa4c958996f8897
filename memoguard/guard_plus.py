"""MemoGuard+: validate the top k memories, repair instead of reject, learn outcomes, calibrated acceptance.

The paper's MemoGuard checks the single most similar memory and calls the fallback whenever it fails.
MemoGuard+ (policy `memo_guard_plus`; `memo_guard` is untouched):

1. **Top-k.** The k best retrieved memories (`SimConfig.plus_top_k`) are each run through MemoGuard's
   three contracts; the passing one with the best *rank* is reused. The rank is

       rank = S_ret · ρ̂ · R / (1 + R)

   with S_ret the retrieval similarity, ρ̂ the Beta-posterior mean success rate of the memory (the
   bank's mission outcomes, prior `plus_prior_*`), and R the
   resource contract's battery margin in safe floors (R / (1 + R) grows with the margin and saturates:
   R = 0.3 → 0.23, 1 → 0.5, 3 → 0.75). A remembered recharge (wait / retreat) passes its contract
   *below* the affordability line, so its resource factor is the neutral 1/2.
2. **Repair.** When no candidate passes and one fails only on its hop — the resource contract, or the
   topology contract's `blocked_to_node` — the same remembered intent (its action: reach the target,
   the alternate viewpoint, or the charger) is re-routed along the planner's cheapest executable route
   and validated again by all three contracts.
3. **Learned outcomes.** The reuse record (`memoguard.learning`: did each reused step keep its
   promise) demotes a memory once it is evidence that the memory's step keeps failing (not eligible);
   it does not re-rank the others, so learning changes nothing until a memory is demoted.
4. **Retained recharge.** A fallback decision to recharge (wait at the charger, retreat to it before
   inspecting) is kept for the episode and re-validated every step by the recharge-purpose contract,
   so the fallback is asked once per recharge instead of once per wait (`plus_retain_recharge`).
   While it holds it comes first: a recharge is finished (the mission affordable with the contract's
   margin) before a memory may send the robot on — otherwise retreat and reuse alternate near the
   affordability line and the ping-pong burns the battery (seen in the physical world).
5. **Calibrated guard.** With `plus_guard_threshold` λ (from `memoguard memory calibrate-guard`) a
   passing candidate is reused only if rank ≥ λ; λ = +inf means no reuse at all (always reason).

Like MemoGuard (default profile), its contracts hold the fallback's route: a candidate hopping straight
back across a corridor the fallback drove the other way this mission phase fails topology.

Every decision carries an `Explanation`: each candidate's checks with signed margins, its rank, and why
the chosen one won.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, replace

from memoguard.actions import Action, Command
from memoguard.contracts import RECHARGE_NEEDED, RESOURCE, TOPOLOGY, ContractChecker, ContractVerdict
from memoguard.graph import TopoGraph
from memoguard.learning import is_demoted
from memoguard.episodes import EpisodicMemory, Retrieved, ReuseRecord
from memoguard.navigation import Navigator
from memoguard.policies import Candidate, Decision, Explanation, Runtime, _GuardedPolicy
from memoguard.state import Mission, RobotState
from memoguard.vocabulary import DecisionSource

_RECHARGE_FACTOR = 0.5
"""A recharge memory has no margin to rank by: it ranks as a one-safe-floor margin would (R/(1+R) at R = 1)."""
_REPAIRABLE = frozenset({Action.FOLLOW_PLANNER, Action.INSPECT_ALTERNATE_VIEWPOINT, Action.RETURN_TO_SAFE_WAYPOINT})


@dataclass(frozen=True)
class _Intent:
    """A bare (action, hop) to price with the contracts, e.g. a retained fallback decision."""

    action: Action
    to_node: str | None


class _CachedChecker(ContractChecker):
    """MemoGuard's checks, memoised on what they depend on: k candidates per decision would otherwise
    cost k path-risk similarities and k route plans. For one memory, topology and outcome depend on
    the state only through its node (one lookup gives both), the round-trip price through node and
    confidence *level* (the planner's own key); only the battery margin, and a recharge memory's
    contract, which reads the battery throughout, are computed per decision."""

    def __init__(self, config, profile):
        super().__init__(config, profile)
        self._checks: "weakref.WeakKeyDictionary[TopoGraph, dict]" = weakref.WeakKeyDictionary()
        self._cost: "weakref.WeakKeyDictionary[TopoGraph, dict]" = weakref.WeakKeyDictionary()

    def validate(self, candidates, state, graph, mission, navigator, held=frozenset()) -> ContractVerdict:
        if len(candidates) != 1 or not self.profile.guard_round_trip:
            return super().validate(candidates, state, graph, mission, navigator, held)
        m = candidates[0].memory
        key = (mission, state.node, m.action, m.to_node, m.intent.map_class, m.contract, m.outcome)
        per_graph = self._checks.setdefault(graph, {})
        found = per_graph.get(key)
        if found is None:
            found = per_graph[key] = (self.topology(m, state, graph, mission), self.outcome(candidates))
        topology = self.undoes_route(m, held) or found[0]
        return ContractVerdict((topology, found[1], self.resource(m, state, graph, mission, navigator)))

    def round_trip_cost(self, m, state, graph, mission, nav) -> float:
        key = (mission, state.node, self.config.confidence_level(state.confidence), m.action, m.to_node)
        per_graph = self._cost.setdefault(graph, {})
        found = per_graph.get(key)
        if found is None:
            found = per_graph[key] = super().round_trip_cost(m, state, graph, mission, nav)
        return found


class MemoGuardPlus(_GuardedPolicy):
    """Top-k validation with repair, learned outcomes, retained recharges and a calibrated guard."""

    name = "memo_guard_plus"

    def __init__(self, runtime: Runtime):
        super().__init__(runtime)
        self.checker = _checker(runtime)
        self.ledger = runtime.ledger
        self.retained: Action | None = None
        """The recharge intent of this episode's last fallback call, while its contract holds."""

    def decide(self, state: RobotState, graph, mission: Mission) -> Decision:
        if state.step == 0:  # a policy object may be reused for a new episode
            self.retained = None
        return super().decide(state, graph, mission)

    # --- candidates ------------------------------------------------------------------------
    def reuse_record(self, m: EpisodicMemory) -> ReuseRecord:
        if self.ledger is not None:
            return self.ledger.get(m.id, m.reuse)
        return m.reuse

    def learned(self, m: EpisodicMemory) -> EpisodicMemory:
        """The memory with its learned reuse record (which may demote it; its outcome counts stay the bank's)."""
        r = self.reuse_record(m)
        return m if r is m.reuse else replace(m, reuse=r)

    def assess(self, position: int, found: Retrieved, memory: EpisodicMemory, command: Command,
               state: RobotState, graph, mission: Mission, nav: Navigator, repaired: bool = False) -> Candidate:
        c = self.config
        view = Retrieved(memory, found.score, found.one_step, found.agent_status)
        verdict = self.checker.validate([view], state, graph, mission, nav, self.held(state))
        o = memory.outcome
        reliability = (o.successes + c.plus_prior_successes) / (o.trials + c.plus_prior_successes
                                                                + c.plus_prior_failures)
        resource = verdict.check(RESOURCE)
        if resource.passed and resource.reason == RECHARGE_NEEDED:
            factor = _RECHARGE_FACTOR
        else:
            r = max(resource.score, 0.0) if math.isfinite(resource.score) else 0.0
            factor = r / (1.0 + r)
        demoted = is_demoted(memory.reuse, c)
        return Candidate(position, view, verdict, reliability, factor, command, repaired, demoted)

    def repair(self, cand: Candidate, state: RobotState, graph, mission: Mission, nav: Navigator) -> Candidate | None:
        """The same intent along the planner's cheapest executable route, if only the hop failed."""
        m = cand.retrieved.memory
        topology = cand.verdict.check(TOPOLOGY)
        hop_only = all(name == RESOURCE or (name == TOPOLOGY and topology.reason == "blocked_to_node")
                       for name in cand.verdict.failed)
        if cand.demoted or not hop_only or m.action not in _REPAIRABLE:
            return None
        if m.action is Action.FOLLOW_PLANNER:
            command = nav.follow_planner(state)
        elif m.action is Action.INSPECT_ALTERNATE_VIEWPOINT:
            command = nav.inspect_alternate_viewpoint(state)
        else:
            command = nav.return_to_safe_waypoint(state)
        if command.action is not m.action or command.to_node in (None, state.node, m.to_node):
            return None  # no other executable route to the same goal
        rerouted = replace(m, to_node=command.to_node)
        fixed = self.assess(cand.position, cand.retrieved, rerouted, command, state, graph, mission, nav, True)
        return fixed if fixed.usable else None

    # --- the decision ----------------------------------------------------------------------
    def _reuse(self, state, graph, mission, nav):
        c = self.config
        guard = c.plus_guard_threshold
        retained = self._retained(state, graph, mission, nav, guard)
        if retained is not None:  # a recharge under way is finished before any memory sends the robot on
            return retained
        found = self.retrieve(state, graph, mission, k=c.plus_top_k, min_score=c.plus_min_score)
        cands = [self.assess(i, r, self.learned(r.memory), self.replay(r.memory, state, nav), state, graph,
                             mission, nav) for i, r in enumerate(found)]
        pool = [x for x in cands if x.usable]
        reason = "best-ranked candidate passing all contracts"
        if not pool and c.plus_repair:
            pool = [fixed for x in cands if (fixed := self.repair(x, state, graph, mission, nav)) is not None]
            reason = "repaired: the remembered intent along a cheaper executable route"
            cands += pool
        best = max(pool, key=lambda x: x.rank, default=None)  # max keeps the first (most similar) on ties
        if best is not None and guard is not None and best.rank < guard:
            reason, best = f"best rank {best.rank:.3f} below the calibrated guard threshold {guard:.3f}", None
        if best is not None:
            chosen = cands.index(best)
            retrieved = (best.retrieved,) + tuple(x.retrieved for x in cands if x is not best)
            return Decision(best.command, self.name, DecisionSource.MEMORY, retrieved, best.verdict,
                            explanation=Explanation(tuple(cands), chosen, reason, guard))
        if not cands:
            reason = "no memory retrieved"
        elif not pool:
            reason = "no candidate passes, none repairable"
        top = cands[0] if cands else None
        decision = self.reason(state, graph, mission, nav, tuple(x.retrieved for x in cands),
                               top.verdict if top else None)
        if c.plus_retain_recharge and decision.command.action in (Action.WAIT_FOR_RECOVERY,
                                                                  Action.RETURN_TO_SAFE_WAYPOINT):
            self.retained = decision.command.action
        return replace(decision, explanation=Explanation(tuple(cands), None, reason, guard))

    def _retained(self, state, graph, mission, nav, guard) -> Decision | None:
        """The kept recharge intent, if the recharge-purpose contract still holds for it."""
        if self.retained is None or (guard is not None and math.isinf(guard)):
            return None
        command = nav.wait(state) if self.retained is Action.WAIT_FOR_RECOVERY else nav.return_to_safe_waypoint(state)
        if command.action not in (Action.WAIT_FOR_RECOVERY, Action.RETURN_TO_SAFE_WAYPOINT):
            self.retained = None  # the charger is out of reach: the planner turned the retreat into an abort
            return None
        check = self.checker.recharge(_Intent(self.retained, command.to_node), state, graph, nav)
        if not check.passed or (self.retained is Action.RETURN_TO_SAFE_WAYPOINT and state.target_inspected):
            self.retained = None
            return None
        verdict = ContractVerdict((check,))
        return Decision(command, self.name, DecisionSource.RETAINED, verdict=verdict,
                        explanation=Explanation((), None, f"retained {self.retained.value}: {check.reason}", guard))


_CHECKERS: dict[int, tuple[Runtime, _CachedChecker]] = {}
"""By runtime identity (a Runtime is not hashable); it holds the runtime, so the id stays its own."""


def _checker(runtime: Runtime) -> _CachedChecker:
    """One memoising checker per runtime, shared by the per-trial policy objects of a sweep."""
    found = _CHECKERS.get(id(runtime))
    if found is None or found[0] is not runtime:
        found = _CHECKERS[id(runtime)] = (runtime, _CachedChecker(runtime.config, runtime.profile))
    return found[1]
