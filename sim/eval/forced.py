"""The policy of a counterfactual replay: the task's own policy, except that at one step it reuses the
memory its contracts rejected there (`sim.eval.counterfactual` asks for such trials, any backend runs them)."""

from __future__ import annotations

from memoguard.policies import Decision, Policy
from memoguard.vocabulary import DecisionSource


class ForcedReuse(Policy):
    """`inner`, except at step `step`: there it reuses the retrieved memory the contracts rejected.

    The inner policy still decides that step (so a stateful policy sees the same calls); only when its
    decision names the recorded memory and rejects it does the command become the memory's blind replay
    (otherwise the replay is not the recorded trial, and `counterfactual.judge` says so)."""

    def __init__(self, inner: Policy, step: int, memory_id: str):
        super().__init__(inner.runtime)
        self.inner, self.step, self.memory_id = inner, step, memory_id
        self.name = inner.name
        self.forced: Decision | None = None

    def decide(self, state, graph, mission) -> Decision:
        decision = self.inner.decide(state, graph, mission)
        if state.step != self.step:
            return decision
        if (not decision.retrieved or decision.retrieved[0].memory.id != self.memory_id
                or decision.verdict is None or decision.verdict.accepted):
            return decision
        memory = decision.retrieved[0].memory
        self.forced = Decision(self.replay(memory, state, self.navigator(graph, mission)), self.name,
                               DecisionSource.MEMORY, decision.retrieved[:1], decision.verdict)
        return self.forced
