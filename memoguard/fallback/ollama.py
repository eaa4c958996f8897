"""Local LLM fallback through Ollama: one constrained action per call, validated, its cost accounted.

A small local model (the paper's `llama3.2:3b`) is trusted only to *pick* among the actions that are
allowed in the mission phase and executable from the robot's node; the `format` JSON schema enforces
that while decoding, and the reply is checked again here because servers and models still deviate.
The chosen action is realised into a one-hop command by the planner, as for every policy. Any fault
(unreachable server, HTTP error, timeout, truncated or invalid reply, disallowed action) falls back
to the planner heuristic with the reason in `FallbackResult.note`, so a trial never crashes here.
"""

from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from memoguard.actions import ALL_ACTIONS, Action, Command, allowed_actions
from memoguard.config import SAFE_WAYPOINT, SimConfig
from memoguard.errors import MemoGuardError
from memoguard.fallback.base import FallbackRequest, FallbackResult
from memoguard.fallback.planner import PlannerReasoner
from memoguard.vocabulary import Visibility

if TYPE_CHECKING:  # requests (≈ 60 ms of imports) loads with the first reasoner or server check, not with --help
    import requests

Details = dict[str, float | str | int | None]

TIMING_FIELDS = ("total_duration", "load_duration", "prompt_eval_count", "prompt_eval_duration",
                 "eval_count", "eval_duration")
"""Ollama's own accounting of a call, copied verbatim into the details (durations in nanoseconds)."""


@dataclass(frozen=True)
class OllamaConfig:
    """Every tunable of the Ollama fallback, with the one definition of its defaults (the CLI reads them
    from here); validated on construction so bad input fails early, naming the field."""

    url: str = "http://127.0.0.1:11434"
    model: str = "llama3.2:3b"
    connect_timeout_s: float = 2.0
    """A local server accepts at once when it runs; waiting longer only delays the planner fallback."""
    read_timeout_s: float = 30.0
    """Covers a cold model load plus generation (the server sends nothing until it is done)."""
    temperature: float = 0.0
    seed: int = 42
    num_predict: int = 128
    """The reply is ~15 tokens; the headroom absorbs whitespace the grammar allows, the cap bounds it."""
    keep_alive: str = "1h"
    """Keeps the model resident between fallback calls so only the first call of a run pays the load."""
    compute_power_w: float | None = None
    """None: charge the paper's per-call constants (deterministic); else measured latency × this power."""

    def __post_init__(self) -> None:
        if not re.match(r"^https?://[^/\s]+", self.url):
            raise MemoGuardError(f"ollama url: {self.url!r} is not an http(s):// URL")
        if not self.model.strip():
            raise MemoGuardError("ollama model: must not be empty")
        for name in ("read_timeout_s", "connect_timeout_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise MemoGuardError(f"ollama {name}: must be > 0 seconds, got {value!r}")
        if self.num_predict <= 0:
            raise MemoGuardError(f"ollama num_predict: must be > 0, got {self.num_predict!r}")
        if self.compute_power_w is not None and not (math.isfinite(self.compute_power_w)
                                                     and self.compute_power_w >= 0):
            raise MemoGuardError(f"ollama compute_power_w: must be >= 0 watts, got {self.compute_power_w!r}")

    def endpoint(self, path: str) -> str:
        return self.url.rstrip("/") + path


def executable_actions(request: FallbackRequest) -> tuple[Action, ...]:
    """Phase-allowed actions that do what their name says from the robot's node (canonical order).

    Without this filter the planner would silently turn a meaningless choice into another action
    (an unreachable alternate viewpoint into follow_planner, an unreachable target into an abort).
    """
    state, graph, mission, nav = request.state, request.graph, request.mission, request.navigator
    here = graph.nodes[state.node]

    def executable(action: Action) -> bool:
        if action is Action.FOLLOW_PLANNER:
            return nav.plan_with_inspection(state, mission.target).reachable
        if action is Action.INSPECT_TARGET:
            return here.inspectable
        if action is Action.RETURN_TO_SAFE_WAYPOINT:
            return (state.node != SAFE_WAYPOINT and SAFE_WAYPOINT in graph.nodes
                    and graph.plan(state.node, SAFE_WAYPOINT, state.confidence).reachable)
        if action is Action.INSPECT_ALTERNATE_VIEWPOINT:
            alt = mission.alt_viewpoint
            return alt is not None and alt in graph.nodes and nav.plan_with_inspection(state, alt).reachable
        if action is Action.WAIT_FOR_RECOVERY:
            # Waiting recharges only at Safe_WP; elsewhere it only helps where visibility can recover.
            return state.node == SAFE_WAYPOINT or here.visibility != Visibility.HIGH
        return True  # abort_mission: once the phase permits it, heading home is always meaningful

    allowed = allowed_actions(state.target_inspected)
    return tuple(a for a in ALL_ACTIONS if a in allowed and executable(a))


def action_schema(actions: tuple[Action, ...]) -> dict:
    """The structured-output schema: exactly one field, an enum of the executable actions."""
    return {"type": "object",
            "properties": {"action": {"type": "string", "enum": [a.value for a in actions]}},
            "required": ["action"], "additionalProperties": False}


SYSTEM_PROMPT = (
    "You are the onboard fallback supervisor of an inspection robot that has no link to its operators. "
    "The robot's episodic memory proposed an action whose execution contract failed, so you choose the "
    "next supervisory action instead. The mission is to inspect the target (or inspect it from the "
    "alternate viewpoint) and then return to Base or Safe_WP. Never let the battery fall below the safe "
    "floor, counting the way back to a recovery node; blocked corridors cannot be crossed and partially "
    "blocked ones may fail. Choose exactly one action from the allowed list. Answer with one JSON object "
    "and nothing else, matching the JSON schema given at the end.")
"""Constant across calls so Ollama can reuse its cached prompt prefix."""

ACTION_MEANINGS = {
    Action.FOLLOW_PLANNER: "head for the target along the cheapest expected-cost route",
    Action.INSPECT_TARGET: "inspect the target from the current node",
    Action.RETURN_TO_SAFE_WAYPOINT: "head for Safe_WP to recharge",
    Action.INSPECT_ALTERNATE_VIEWPOINT: "head for the alternate viewpoint and inspect the target from there",
    Action.WAIT_FOR_RECOVERY: "stay here one step (recharges at Safe_WP, lets visibility recover elsewhere)",
    Action.ABORT_MISSION: "head for the nearest recovery node and end the mission",
}


def _num(value: object) -> str:
    return f"{value:.2f}" if isinstance(value, (int, float)) else "n/a"


def _option_line(action: Action, command: Command, request: FallbackRequest, sim: SimConfig) -> str:
    """One allowed action: what it means, the command it becomes here, and what it costs in battery."""
    state, graph, mission, nav = request.state, request.graph, request.mission, request.navigator
    if action is Action.FOLLOW_PLANNER:
        cost = (f"reaching and inspecting {mission.target} costs about "
                f"{nav.plan_with_inspection(state, mission.target).expected_cost:.1f}")
    elif action is Action.INSPECT_ALTERNATE_VIEWPOINT:
        cost = (f"reaching {mission.alt_viewpoint} and inspecting from there costs about "
                f"{nav.plan_with_inspection(state, mission.alt_viewpoint).expected_cost:.1f}")
    elif action is Action.INSPECT_TARGET:
        level = graph.config.confidence_level(state.confidence)
        cost = f"inspecting costs about {graph.inspection_expected_cost(state.node, mission.inspect_cost, level):.1f}"
    elif action is Action.RETURN_TO_SAFE_WAYPOINT:
        cost = f"reaching Safe_WP costs about {graph.plan(state.node, SAFE_WAYPOINT, state.confidence).expected_cost:.1f}"
    elif action is Action.ABORT_MISSION:
        home, plan = nav.nearest_recovery(state.node, state.confidence)
        cost = f"reaching {home} costs about {plan.expected_cost:.1f}"
    elif state.node == SAFE_WAYPOINT:
        cost = f"each wait gains {sim.recovery_amount:g} battery"
    else:
        cost = f"each wait costs {sim.step_reduction:g} battery"
    if command.action is Action.WAIT_FOR_RECOVERY:
        effect = f"waits at {state.node}"
    elif command.action is Action.INSPECT_TARGET and command.to_node == state.node:
        effect = f"inspects at {state.node}"
    else:
        effect = f"moves to {command.to_node}"
    return f"- {action.value}: {ACTION_MEANINGS[action]}; here it {effect}; {cost}"


def _rejection_lines(request: FallbackRequest) -> list[str]:
    """The rejected memory and its contract verdict, each optional (reasoning may run without them)."""
    lines = []
    if request.rejected is not None:
        r, m = request.rejected, request.rejected.memory
        lines.append(f"Rejected memory: {m.action.value} to {m.to_node}, remembered at {m.key.node}, "
                     f"past success rate {_num(m.outcome.success_rate)}, retrieval score {_num(r.score)}.")
    if request.verdict is not None:
        for check in request.verdict.checks:
            status = "passed" if check.passed else "FAILED"
            reason = f" ({check.reason})" if check.reason else ""
            lines.append(f"- contract {check.name}: score {_num(check.score)}, threshold "
                         f"{_num(check.threshold)}, {status}{reason}")
        if request.verdict.failed:
            lines.append(f"Failed contracts: {', '.join(request.verdict.failed)}.")
    return lines or ["No remembered action was available."]


def build_prompt(request: FallbackRequest, options: dict[Action, Command], planner: FallbackResult,
                 schema: dict, sim: SimConfig) -> str:
    """The user message: mission, robot, neighbourhood, rejected memory, planner advice, choices."""
    state, graph, mission = request.state, request.graph, request.mission
    here = graph.nodes[state.node]
    level = graph.config.confidence_level(state.confidence)
    lines = [
        f"Mission: inspect the target at {mission.target} (alternate viewpoint: "
        f"{mission.alt_viewpoint or 'none'}), then return to Base or Safe_WP. "
        f"Target inspected: {'yes' if state.target_inspected else 'no'}. Step {state.step}.",
        f"Robot: at {state.node} (visibility {here.visibility}). Battery {state.battery:.1f} of 100; "
        f"safe floor {sim.safe_floor:g}, emergency floor {sim.emergency_floor:g}. "
        f"Localization confidence {state.confidence:.2f} ({level}).",
        f"Neighbours of {state.node}:",
    ]
    for nxt in graph.neighbors(state.node):
        edge, node = graph.edge(state.node, nxt), graph.nodes[nxt]
        flags = "".join([", target" if node.has_target else "",
                         ", alternate viewpoint" if node.has_alt_viewpoint else "",
                         ", recovery node" if nxt in graph.recovery_nodes else ""])
        lines.append(f"- {nxt}: edge cost {edge.battery_cost:g}, obstacle {edge.obstacle}, "
                     f"visibility {node.visibility}{flags}")
    lines += _rejection_lines(request)
    budget = planner.details.get("required_battery")
    budget_text = f"; it budgets battery {budget:.1f} for the round trip plus the safe floor" if isinstance(
        budget, (int, float)) else ""
    suggested = planner.command
    where = "at" if suggested.to_node == state.node else "to"
    lines.append(f"Planner heuristic suggests: {suggested.action.value} {where} {suggested.to_node} "
                 f"(decision {planner.decision}{budget_text}).")
    lines.append("Allowed actions:")
    lines += [_option_line(a, c, request, sim) for a, c in options.items()]
    lines.append(f"Reply with JSON matching this schema: {json.dumps(schema)}")
    return "\n".join(lines)


class _Fault(Exception):
    """A failed or unusable call; its message is the recorded reason for the planner fallback."""


def _errno_reason(exc: Exception) -> str:
    """The OS-level cause of a connection error (e.g. "[Errno 111] Connection refused"), not the stack."""
    match = re.search(r"\[Errno -?\d+\][^'\")]*", str(exc))
    return match.group(0).strip() if match else type(exc).__name__


def _error_text(response: requests.Response) -> str:
    try:
        body = response.json()
    except ValueError:
        body = None
    if isinstance(body, dict) and isinstance(body.get("error"), str):
        return body["error"]
    return response.text.strip()[:200] or response.reason or "no body"


def _parse_action(body: dict, options: dict[Action, Command], num_predict: int) -> Action:
    if body.get("done_reason") == "length":
        raise _Fault(f"ollama: reply truncated (done_reason length after {body.get('eval_count')} tokens, "
                     f"num_predict {num_predict})")
    message = body.get("message")
    content = message.get("content") if isinstance(message, dict) else None
    if not isinstance(content, str):
        raise _Fault("ollama: response has no message content")
    try:
        reply = json.loads(content)
    except ValueError:
        raise _Fault(f"ollama: reply is not valid JSON: {content[:80]!r}") from None
    name = reply.get("action") if isinstance(reply, dict) else None
    if not isinstance(name, str):
        raise _Fault(f"ollama: reply names no action: {content[:80]!r}")
    by_name = {a.value: a for a in options}
    if name not in by_name:
        raise _Fault(f"ollama: action {name!r} is not allowed here (allowed: {', '.join(by_name)})")
    return by_name[name]


class OllamaReasoner:
    """The paper's local-LLM fallback; the planner heuristic both advises it and replaces it on faults."""

    name = "ollama"

    def __init__(self, config: OllamaConfig, sim_config: SimConfig):
        self.config, self.sim_config = config, sim_config
        self.planner = PlannerReasoner(self.sim_config)
        import requests
        self._session = requests.Session()

    def decide(self, request: FallbackRequest) -> FallbackResult:
        planner = self.planner.decide(request)
        options = {a: request.navigator.command_for(a, request.state) for a in executable_actions(request)}
        details: Details = {"model": self.config.model, "allowed_actions": ",".join(a.value for a in options),
                            "planner_action": planner.command.action.value}
        if not options:
            return self._fallback(planner, f"ollama: no executable action at {request.state.node}", details, 0.0)
        schema = action_schema(tuple(options))
        payload = {
            "model": self.config.model,
            "messages": [{"role": "system", "content": SYSTEM_PROMPT},
                         {"role": "user", "content": build_prompt(request, options, planner, schema,
                                                                  self.sim_config)}],
            "stream": False,
            "format": schema,
            "options": {"temperature": self.config.temperature, "seed": self.config.seed,
                        "num_predict": self.config.num_predict},
            "keep_alive": self.config.keep_alive,
        }
        start = time.perf_counter()
        try:
            body = self._post(payload)
            details.update({k: body.get(k) if isinstance(body.get(k), (int, float)) else None
                            for k in TIMING_FIELDS})
            details["done_reason"] = body.get("done_reason") if isinstance(body.get("done_reason"), str) else None
            action = _parse_action(body, options, self.config.num_predict)
        except _Fault as fault:
            return self._fallback(planner, str(fault), details, time.perf_counter() - start)
        latency = time.perf_counter() - start
        details.update(wall_latency_s=latency, llm_action=action.value)
        charged_latency, energy = self._cost(latency)
        return FallbackResult(options[action], self.name, action.value, charged_latency, energy, details=details)

    def _post(self, payload: dict) -> dict:
        import requests
        c, url = self.config, self.config.endpoint("/api/chat")
        try:
            response = self._session.post(url, json=payload, timeout=(c.connect_timeout_s, c.read_timeout_s))
        except requests.ConnectTimeout:
            raise _Fault(f"ollama: connect timeout after {c.connect_timeout_s} s") from None
        except requests.ReadTimeout:
            raise _Fault(f"ollama: read timeout after {c.read_timeout_s} s") from None
        except requests.ConnectionError as exc:
            raise _Fault(f"ollama: cannot connect to {c.url}: {_errno_reason(exc)}") from None
        except requests.RequestException as exc:
            raise _Fault(f"ollama: request failed: {type(exc).__name__}") from None
        if response.status_code != 200:
            raise _Fault(f"ollama: HTTP {response.status_code}: {_error_text(response)}")
        try:
            body = response.json()
        except ValueError:
            raise _Fault("ollama: response body is not JSON") from None
        if not isinstance(body, dict):
            raise _Fault("ollama: response body is not a JSON object")
        return body

    def _cost(self, latency_s: float) -> tuple[float, float]:
        """(latency, energy) a world charges for this call: the paper's constants or measured × power."""
        if self.config.compute_power_w is None:
            return self.sim_config.llm_call_latency_s, self.sim_config.llm_call_energy_j
        return latency_s, latency_s * self.config.compute_power_w

    def _fallback(self, planner: FallbackResult, reason: str, details: Details, latency_s: float) -> FallbackResult:
        """The planner's decision, charged for the attempted call, with the reason it had to step in."""
        latency, energy = self._cost(latency_s)
        return replace(planner, latency_s=latency, energy_j=energy, note=reason,
                       details={**planner.details, **details, "wall_latency_s": latency_s})


def check_server(url: str, timeout: float, model: str | None = None) -> None:
    """Fail fast before a run: the server answers, and (when given) the model has been pulled.

    A missing server or model would otherwise turn every fallback call of a run into a planner fallback.
    """
    import requests
    base = url.rstrip("/")
    try:
        response = requests.get(f"{base}/api/version", timeout=timeout)
        response.raise_for_status()
        if model is None:
            return
        tags = requests.get(f"{base}/api/tags", timeout=timeout)
        tags.raise_for_status()
        names = {entry.get(k) for entry in tags.json()["models"] for k in ("name", "model")}
    except requests.Timeout:
        raise MemoGuardError(f"cannot reach Ollama at {url}: no answer within {timeout} s") from None
    except requests.ConnectionError as exc:
        raise MemoGuardError(f"cannot reach Ollama at {url}: {_errno_reason(exc)}") from None
    except requests.HTTPError as exc:
        raise MemoGuardError(f"cannot reach Ollama at {url}: HTTP {exc.response.status_code}") from None
    except (requests.RequestException, ValueError, KeyError, TypeError, AttributeError):
        raise MemoGuardError(f"cannot reach Ollama at {url}: not an Ollama server") from None
    wanted = model if ":" in model else f"{model}:latest"
    if wanted not in names:
        raise MemoGuardError(f"Ollama at {url} has no model {model!r}; run `ollama pull {model}`")
