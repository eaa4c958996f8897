"""What one supervisory step means at graph level — the same for every world.

A world executes a command and reports only what happened (`Effect`: where the robot ended, whether
the action did what it asked, the battery units it drew or put back, what it sensed). This module
turns that into the step's accounting: battery after (station keeping, charging, capacity cap),
depletion, the graph's predicted cost next to the realized one, the next `RobotState` and whether the
trial ended. Because both worlds go through `conclude`, a difference between them is a physical
effect, never an accounting one. The cost formula itself is `SimConfig.edge_cost` and
`SimConfig.inspection_cost`, shared with the planner.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from memoguard.actions import Action, Command
from memoguard.config import RECOVERY_NODES, Profile, SimConfig
from memoguard.records import Execution, PhysicsTrace
from memoguard.state import Mission, RobotState
from memoguard.vocabulary import REFUSED_REASONS, FailureReason, Obstacle, Termination

# --- graph-level accounting ----------------------------------------------------------------------
def station_keeping(config: SimConfig, node: str) -> float:
    """The per-step drain of a step that ends away from Base/Safe_WP (spec §8.2)."""
    return 0.0 if node in RECOVERY_NODES else config.step_reduction


def affordable(battery: float, action_cost: float, reasoning_cost: float) -> bool:
    """Whether the battery pays for an action and its fallback call; if not, the step depletes it."""
    return battery - (action_cost + reasoning_cost) > 0


class StepKind(Enum):
    """What a command asks of a world, decided the same way for every world (spec §8.2)."""

    WAIT = "wait"
    MOVE = "move"
    INSPECT = "inspect"
    STAY = "stay"
    """Already at the command's destination: nothing to do."""
    NO_DESTINATION = FailureReason.NO_DESTINATION
    NOTHING_TO_INSPECT = FailureReason.NOTHING_TO_INSPECT
    INVALID_TRANSITION = FailureReason.INVALID_TRANSITION

    @property
    def refused(self) -> FailureReason | None:
        """The failure reason of a command no world can execute (None for executable ones)."""
        return self.value if isinstance(self.value, FailureReason) else None


def classify(command: Command, node: str, graph) -> StepKind:
    there = command.to_node
    if command.action is Action.WAIT_FOR_RECOVERY:
        return StepKind.WAIT
    if there is None:
        return StepKind.NO_DESTINATION
    if there == node:
        if command.action is not Action.INSPECT_TARGET:
            return StepKind.STAY
        return StepKind.INSPECT if graph.nodes[node].inspectable else StepKind.NOTHING_TO_INSPECT
    return StepKind.MOVE if graph.edge(node, there) is not None else StepKind.INVALID_TRANSITION


def predicted_action_cost(graph, mission: Mission, node: str, command: Command, kind: StepKind,
                          config: SimConfig) -> float:
    """What the induced graph predicts the command's action (of `kind`, from `classify`) will cost."""
    here = graph.nodes[node]
    if kind is StepKind.INSPECT:
        return config.inspection_cost(mission.inspect_cost, here.visibility)
    if kind is StepKind.MOVE:
        edge = graph.edge(node, command.to_node)
        return config.edge_cost(edge.battery_cost, here.visibility, edge.obstacle)
    return 0.0


# --- what a world reports, and what it means ------------------------------------------------------
@dataclass(frozen=True)
class FallbackCharge:
    """What one fallback call cost the robot's computer; each world turns it into battery units."""

    latency_s: float
    energy_j: float


@dataclass(frozen=True)
class Effect:
    """What a world says happened when it executed one command — its physics, no accounting."""

    result_node: str
    """Where the robot is after the step (the source after a failed move)."""
    success: bool
    confidence_after: float
    action_cost: float = 0.0
    """Battery units the action itself drew (driving, scanning, idling off the charger)."""
    recharge: float = 0.0
    """Battery units the step put back (waiting on the charger)."""
    reasoning_cost: float = 0.0
    """Battery units the fallback call drew (the graph world's flat cost; physically idle + compute)."""
    to_node: str | None = None
    inspected: bool = False
    """The step saw the target."""
    success_probability: float | None = None
    failure_reason: FailureReason | None = None
    attempted_to_node: str | None = None
    obstacle: Obstacle | None = None
    physics: PhysicsTrace | None = None


@dataclass(frozen=True)
class StepOutcome:
    """A world step: the new state, the step's record, and whether the trial ended or ran out of steps."""

    state: RobotState
    execution: Execution
    termination: Termination | None
    truncated: bool

    @property
    def done(self) -> bool:
        return self.termination is not None or self.truncated


def termination(state: RobotState) -> Termination | None:
    if state.battery <= 0:
        return Termination.BATTERY_DEPLETED
    if state.node in RECOVERY_NODES:
        if state.target_inspected:
            return Termination.MISSION_COMPLETED
        if state.aborting:
            return Termination.MISSION_ABORTED
    return None


def battery_after(config: SimConfig, profile: Profile, state: RobotState, effect: Effect) -> float:
    """Before − action − fallback, + recharge, − station keeping; never below 0 nor above capacity."""
    battery = state.battery - effect.action_cost - effect.reasoning_cost
    if effect.recharge:
        battery += effect.recharge
    battery -= station_keeping(config, effect.result_node)
    battery = max(0.0, battery)
    cap = profile.battery_capacity
    return battery if cap is None else min(cap, battery)


def conclude(state: RobotState, command: Command, kind: StepKind, effect: Effect, graph, mission: Mission,
             config: SimConfig, profile: Profile, max_steps: int) -> StepOutcome:
    """The step's accounting from a world's `Effect`; `graph` is the induced graph the command was decided
    on and `kind` what `classify` made of the command there (worlds classify once, to dispatch)."""
    reason = effect.failure_reason
    if reason in REFUSED_REASONS and not profile.keep_invalid_transition:
        reason = None
    success, after = effect.success, battery_after(config, profile, state, effect)
    if not affordable(state.battery, effect.action_cost, effect.reasoning_cost):
        success, after, reason = False, 0.0, FailureReason.INSUFFICIENT_BATTERY
    drain = station_keeping(config, effect.result_node)
    inspected = state.target_inspected or effect.inspected
    execution = Execution(
        from_node=state.node, to_node=effect.to_node, result_node=effect.result_node, success=success,
        battery_before=state.battery, action_cost=effect.action_cost, reasoning_cost=effect.reasoning_cost,
        battery_after=after, confidence_before=state.confidence, confidence_after=effect.confidence_after,
        target_inspected=inspected,
        predicted_cost=predicted_action_cost(graph, mission, state.node, command, kind, config) + drain,
        realized_cost=effect.action_cost + drain, success_probability=effect.success_probability,
        failure_reason=reason, attempted_to_node=effect.attempted_to_node, obstacle=effect.obstacle,
        physics=effect.physics)
    action = command.action
    new = RobotState(node=effect.result_node, battery=after, confidence=effect.confidence_after,
                     target_inspected=inspected, step=state.step + 1,
                     aborting=state.aborting or action is Action.ABORT_MISSION,
                     has_waited=state.has_waited or action is Action.WAIT_FOR_RECOVERY)
    ended = termination(new)
    return StepOutcome(new, execution, ended, ended is None and new.step >= max_steps)
