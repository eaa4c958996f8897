"""The Ollama fallback against a real HTTP server on 127.0.0.1 that speaks the subset of the API we use.

Every fault must yield the planner's command, reasoner "planner", a recorded reason and no exception.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from dataclasses import dataclass, replace
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Callable

import pytest

from memoguard.actions import Action
from memoguard.config import SimConfig
from memoguard.contracts import CheckResult, ContractVerdict
from memoguard.errors import MemoGuardError
from memoguard.fallback.base import FallbackRequest
from memoguard.fallback.ollama import OllamaConfig, OllamaReasoner, check_server, executable_actions
from memoguard.fallback.planner import PlannerReasoner
from memoguard.fallback.registry import make_reasoner
from memoguard.graph import Edge, Node, TopoGraph
from memoguard.memory import EpisodicMemory, Intent, Outcome, RetrievalKey
from memoguard.navigation import Navigator
from memoguard.pathrisk import path_risk_profile
from memoguard.retrieval import Retrieved
from memoguard.state import Mission, RobotState

TIMINGS = {"total_duration": 812_000_000, "load_duration": 35_000_000, "prompt_eval_count": 410,
           "prompt_eval_duration": 420_000_000, "eval_count": 12, "eval_duration": 310_000_000}


@dataclass(frozen=True)
class Reply:
    status: int = 200
    body: bytes = b""
    delay_s: float = 0.0


def chat(content: str, done_reason: str = "stop") -> Reply:
    payload = {"model": "llama3.2:3b", "created_at": "2025-01-01T00:00:00Z",
               "message": {"role": "assistant", "content": content},
               "done": True, "done_reason": done_reason, **TIMINGS}
    return Reply(body=json.dumps(payload).encode())


class FakeOllama:
    """/api/chat answers with `self.reply`; /api/version and /api/tags as a server with llama3.2:3b pulled."""

    def __init__(self) -> None:
        self.reply: Callable[[dict], Reply] = lambda _: chat('{"action": "follow_planner"}')
        self.requests: list[dict] = []
        self.release = threading.Event()
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:
                pass

            def _send(self, reply: Reply) -> None:
                if reply.delay_s:
                    fake.release.wait(reply.delay_s)
                try:
                    self.send_response(reply.status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(reply.body)))
                    self.end_headers()
                    self.wfile.write(reply.body)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (timeout test)

            def do_GET(self) -> None:
                if self.path == "/api/version":
                    self._send(Reply(body=b'{"version": "0.12.6"}'))
                elif self.path == "/api/tags":
                    self._send(Reply(body=b'{"models": [{"name": "llama3.2:3b", "model": "llama3.2:3b"}]}'))
                else:
                    self._send(Reply(404, b'{"error": "not found"}'))

            def do_POST(self) -> None:
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                fake.requests.append(body)
                self._send(fake.reply(body) if self.path == "/api/chat" else Reply(404, b'{"error": "nf"}'))

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        self.thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)

    def __enter__(self) -> "FakeOllama":
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.release.set()
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def ollama():
    with FakeOllama() as server:
        yield server


def closed_port_url() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}"


# --- the situation: the reference's Linear_Corridor_0 map, robot in smoke at Corridor_B ---------------

def corridor_graph() -> TopoGraph:
    nodes = [Node("Base", "high"), Node("Hallway", "high"), Node("Corridor_A", "low"), Node("Corridor_B", "low"),
             Node("Corridor_C", "low", has_target=True), Node("Safe_WP", "high"),
             Node("Alt_Viewpoint", "low", has_alt_viewpoint=True)]
    edges = [Edge("Base", "Hallway", 4.0, "none"), Edge("Hallway", "Corridor_A", 2.0, "none"),
             Edge("Corridor_A", "Corridor_B", 1.0, "none"),
             Edge("Corridor_B", "Corridor_C", 2.0, "partial_blockage"),
             Edge("Corridor_A", "Safe_WP", 3.0, "none"),
             Edge("Corridor_B", "Alt_Viewpoint", 5.0, "partial_blockage")]
    return TopoGraph(nodes, edges, SimConfig())


MISSION = Mission(target="Corridor_C", alt_viewpoints=("Alt_Viewpoint",), inspect_cost=2.0,
                  map_id="Linear_Corridor_0", map_class="Linear_Corridor")
STATE = RobotState(node="Corridor_B", battery=60.0, confidence=0.75, step=3)


def rejected_memory() -> Retrieved:
    """A remembered follow_planner at Corridor_B (4 of 5 missions succeeded) that retrieval ranked first."""
    graph = corridor_graph()
    memory = EpisodicMemory(
        intent=Intent("clean_linear_corridor_0_10", "Corridor_C", ("Alt_Viewpoint",), 2.0, "Linear_Corridor_0",
                      "Linear_Corridor"),
        key=RetrievalKey("Corridor_B", "low", "none", 2.0, "medium", 55, 60),
        action=Action.FOLLOW_PLANNER, to_node="Corridor_C", reasoning=False,
        contract=path_risk_profile(graph, "Corridor_B", MISSION), outcome=Outcome(4, 1))
    return Retrieved(memory, score=0.91, one_step=0.95, agent_status=0.8)


REJECTED = rejected_memory()
VERDICT = ContractVerdict((CheckResult("topology", 0.45, 0.6, False, "the route to Corridor_C is now partially blocked"),
                           CheckResult("resource", 0.7, 0.3, True, "")))


def make_request(state: RobotState = STATE, mission: Mission = MISSION, graph: TopoGraph | None = None,
                 **kw) -> FallbackRequest:
    graph = graph or corridor_graph()
    return FallbackRequest(state, graph, mission, Navigator(graph, mission), **kw)


def reasoner(url: str, **kw) -> OllamaReasoner:
    return OllamaReasoner(OllamaConfig(url=url, connect_timeout_s=0.3, read_timeout_s=0.3, **kw), SimConfig())


def planner_command(request: FallbackRequest):
    return PlannerReasoner(SimConfig()).decide(request).command


# --- valid replies ------------------------------------------------------------------------------------

def test_valid_reply_decides_by_llm_and_records_timings(ollama):
    ollama.reply = lambda _: chat('{"action": "inspect_alternate_viewpoint"}')
    request = make_request(rejected=REJECTED, verdict=VERDICT)
    result = reasoner(ollama.url).decide(request)

    assert result.reasoner == "ollama" and result.note == ""
    assert result.decision == "inspect_alternate_viewpoint"
    assert result.command == request.navigator.command_for(Action.INSPECT_ALTERNATE_VIEWPOINT, STATE)
    assert result.command.to_node == "Alt_Viewpoint"
    assert (result.latency_s, result.energy_j) == (0.922, 9.288)  # paper constants by default
    assert {k: result.details[k] for k in TIMINGS} == TIMINGS
    assert result.details["done_reason"] == "stop" and result.details["wall_latency_s"] > 0


def test_request_constrains_the_model_and_states_the_situation(ollama):
    reasoner(ollama.url, seed=7).decide(make_request(rejected=REJECTED, verdict=VERDICT))
    (sent,) = ollama.requests
    executable = ["follow_planner", "return_to_safe_waypoint", "inspect_alternate_viewpoint", "wait_for_recovery"]
    assert sent["stream"] is False and sent["model"] == "llama3.2:3b" and sent["keep_alive"] == "1h"
    assert sent["format"]["properties"]["action"]["enum"] == executable
    assert sent["format"]["required"] == ["action"]
    assert sent["options"] == {"temperature": 0.0, "seed": 7, "num_predict": 128}
    system, user = (m["content"] for m in sent["messages"])
    assert "JSON" in system
    for fact in (json.dumps(sent["format"]), "Battery 60.0 of 100; safe floor 25", "confidence 0.75 (medium)",
                 "target at Corridor_C", "alternate viewpoint: Alt_Viewpoint", "at Corridor_B (visibility low)",
                 "- Corridor_C: edge cost 2, obstacle partial_blockage, visibility low, target",
                 "- Corridor_A: edge cost 1, obstacle none", "Planner heuristic suggests: follow_planner to Corridor_C",
                 "Rejected memory: follow_planner to Corridor_C, remembered at Corridor_B, past success rate 0.80",
                 "contract topology: score 0.45, threshold 0.60, FAILED (the route to Corridor_C is now partially",
                 "Failed contracts: topology.", "- inspect_alternate_viewpoint:", "here it moves to Alt_Viewpoint",
                 "it budgets battery 57.4 for the round trip", "reaching and inspecting Corridor_C costs about 7.6",
                 "here it waits at Corridor_B; each wait costs 1 battery"):
        assert fact in user, fact
    assert "- abort_mission" not in user and "- inspect_target" not in user


def test_prompt_without_rejected_memory(ollama):
    reasoner(ollama.url).decide(make_request())
    assert "No remembered action was available." in ollama.requests[0]["messages"][1]["content"]


def test_measured_cost_uses_latency_times_power(ollama):
    result = reasoner(ollama.url, compute_power_w=10.0).decide(make_request())
    assert result.reasoner == "ollama"
    assert result.latency_s == result.details["wall_latency_s"]
    assert result.energy_j == pytest.approx(10.0 * result.latency_s)


# --- faults: each yields the planner's command, a reason, no exception --------------------------------

FAULTS = {
    "phase-disallowed action": (lambda _: chat('{"action": "abort_mission"}'),
                                "ollama: action 'abort_mission' is not allowed here"),
    "action not executable here": (lambda _: chat('{"action": "inspect_target"}'),
                                   "ollama: action 'inspect_target' is not allowed here"),
    "unknown action": (lambda _: chat('{"action": "fly"}'), "ollama: action 'fly' is not allowed here"),
    "invalid JSON": (lambda _: chat("I would follow the planner."), "ollama: reply is not valid JSON"),
    "JSON without action": (lambda _: chat('{"choice": "follow_planner"}'), "ollama: reply names no action"),
    "truncated reply": (lambda _: chat('{"action": "follow_', done_reason="length"),
                        "ollama: reply truncated (done_reason length"),
    "HTTP 500": (lambda _: Reply(500, b'{"error": "llama runner process has terminated"}'),
                 "ollama: HTTP 500: llama runner process has terminated"),
    "HTTP 404 without JSON": (lambda _: Reply(404, b"404 page not found"), "ollama: HTTP 404: 404 page not found"),
    "envelope not JSON": (lambda _: Reply(200, b"<html>proxy</html>"), "ollama: response body is not JSON"),
    "slow reply past the read timeout": (lambda _: Reply(body=chat('{"action": "follow_planner"}').body,
                                                         delay_s=2.0), "ollama: read timeout after 0.3 s"),
}


@pytest.mark.parametrize("fault", FAULTS)
def test_fault_falls_back_to_planner(ollama, fault):
    ollama.reply, reason = FAULTS[fault]
    request = make_request(rejected=REJECTED, verdict=VERDICT)
    start = time.perf_counter()
    result = reasoner(ollama.url).decide(request)

    assert time.perf_counter() - start < 1.5
    assert result.reasoner == "planner"
    assert result.note.startswith(reason), result.note
    assert result.command == planner_command(request)
    assert result.command.to_node is not None
    assert (result.latency_s, result.energy_j) == (0.922, 9.288)
    assert result.details["planner_action"] == result.command.action.value


def test_fault_keeps_ollama_timings_when_a_reply_arrived(ollama):
    ollama.reply = lambda _: chat('{"action": "follow_', done_reason="length")
    result = reasoner(ollama.url).decide(make_request())
    assert result.details["eval_count"] == TIMINGS["eval_count"] and result.details["done_reason"] == "length"


def test_no_server_at_all_falls_back_to_planner():
    url = closed_port_url()
    request = make_request()
    result = reasoner(url).decide(request)
    assert result.reasoner == "planner"
    assert result.note.startswith(f"ollama: cannot connect to {url}: "), result.note
    assert "refused" in result.note.lower()
    assert result.command == planner_command(request)


def test_no_executable_action_skips_the_call(ollama):
    graph = TopoGraph([Node("Base", "high"), Node("T", "high", has_target=True)], [Edge("Base", "T", 1.0, "blocked")], SimConfig())
    mission = Mission("T", (), 2.0, "m", "c")
    request = make_request(RobotState("Base", 80.0, 0.9), mission, graph)
    result = reasoner(ollama.url).decide(request)
    assert ollama.requests == []
    assert result.reasoner == "planner" and result.note == "ollama: no executable action at Base"


# --- the executable-action mask -----------------------------------------------------------------------

@pytest.mark.parametrize("state, mission, expected", [
    (STATE, MISSION, ["follow_planner", "return_to_safe_waypoint", "inspect_alternate_viewpoint",
                      "wait_for_recovery"]),
    (replace(STATE, node="Corridor_C"), MISSION,
     ["follow_planner", "inspect_target", "return_to_safe_waypoint", "inspect_alternate_viewpoint",
      "wait_for_recovery"]),
    (replace(STATE, node="Hallway"), replace(MISSION, alt_viewpoints=()),
     ["follow_planner", "return_to_safe_waypoint"]),
    (replace(STATE, node="Safe_WP"), MISSION, ["follow_planner", "inspect_alternate_viewpoint", "wait_for_recovery"]),
    (replace(STATE, target_inspected=True), MISSION, ["return_to_safe_waypoint", "wait_for_recovery", "abort_mission"]),
    (replace(STATE, node="Hallway", target_inspected=True), MISSION, ["return_to_safe_waypoint", "abort_mission"]),
])
def test_executable_actions(state, mission, expected):
    assert [a.value for a in executable_actions(make_request(state, mission))] == expected


def test_after_inspection_the_schema_offers_only_homeward_actions(ollama):
    ollama.reply = lambda _: chat('{"action": "abort_mission"}')
    request = make_request(replace(STATE, target_inspected=True))
    result = reasoner(ollama.url).decide(request)
    assert ollama.requests[0]["format"]["properties"]["action"]["enum"] == [
        "return_to_safe_waypoint", "wait_for_recovery", "abort_mission"]
    assert result.reasoner == "ollama" and result.command == request.navigator.abort(request.state)


# --- factory and fail-fast check ----------------------------------------------------------------------

def test_make_reasoner():
    assert isinstance(make_reasoner("planner", config=SimConfig()), PlannerReasoner)
    llm = make_reasoner("ollama", url="http://127.0.0.1:9", model="m:1", timeout_s=0.5,
                        config=SimConfig(safe_floor=30.0), compute_power_w=12.0)
    assert isinstance(llm, OllamaReasoner) and llm.name == "ollama"
    assert (llm.config.url, llm.config.model, llm.config.read_timeout_s, llm.config.connect_timeout_s,
            llm.config.compute_power_w, llm.sim_config.safe_floor) == ("http://127.0.0.1:9", "m:1", 0.5, 0.5, 12.0, 30.0)
    assert make_reasoner("ollama", config=SimConfig(), timeout_s=30).config.connect_timeout_s == 2.0


@pytest.mark.parametrize("kwargs, message", [
    ({"kind": "gpt"}, "unknown reasoner 'gpt'; choose from planner, ollama"),
    ({"kind": "ollama", "timeout_s": 0}, "read_timeout_s"),
    ({"kind": "ollama", "timeout_s": float("nan")}, "read_timeout_s"),
    ({"kind": "ollama", "url": "127.0.0.1:11434"}, "ollama url"),
    ({"kind": "ollama", "model": " "}, "ollama model"),
])
def test_make_reasoner_rejects_bad_input(kwargs, message):
    with pytest.raises(MemoGuardError, match=message.replace("(", r"\(").replace(")", r"\)")):
        make_reasoner(**kwargs, config=SimConfig())


def test_check_server(ollama):
    check_server(ollama.url, 0.5)
    check_server(ollama.url + "/", 0.5, model="llama3.2:3b")
    with pytest.raises(MemoGuardError, match=r"has no model 'qwen2.5:7b'; run `ollama pull qwen2.5:7b`"):
        check_server(ollama.url, 0.5, model="qwen2.5:7b")


def test_check_server_unreachable():
    url = closed_port_url()
    with pytest.raises(MemoGuardError, match=f"cannot reach Ollama at {url}: "):
        check_server(url, 0.3)


# --- whole trials in the graph world (always_reasoning calls the fallback at every step) --------------

def run_trial(reasoner):
    from memoguard.config import DEFAULT
    from memoguard.policies import Runtime, make_policy
    from memoguard.sim.worlds.graph_world import GraphWorld
    from memoguard.sim.worlds.runner import run_episode
    from memoguard.sim.scenarios.scenario import Scenario

    graph = corridor_graph()
    scenario = Scenario("corridor", "Inspect Corridor_C.", "Base", 70.0, 0.75, "Corridor_C", ("Corridor_A",),
                        ("Alt_Viewpoint",), 2.0, "Linear_Corridor_0", "Linear_Corridor",
                        tuple(graph.nodes.values()), graph.edges)
    policy = make_policy("always_reasoning", Runtime(SimConfig(), DEFAULT, reasoner))
    return run_episode(GraphWorld(SimConfig(), DEFAULT), policy, scenario, seed=1)


def commands(trial) -> list:
    return [s.decision.command for s in trial.steps]


def fallbacks(trial) -> list:
    return [s.decision.fallback for s in trial.steps if s.decision.fallback is not None]


def first_allowed(body: dict) -> Reply:
    """A server that always picks the first offered action: head for the target, then home."""
    return chat(json.dumps({"action": body["format"]["properties"]["action"]["enum"][0]}))


def test_trial_decides_by_llm_and_records_timings(ollama):
    ollama.reply = first_allowed
    trial = run_trial(reasoner(ollama.url))
    assert trial.termination == "mission_completed"
    assert fallbacks(trial) and all(f.reasoner == "ollama" and f.details["eval_count"] == 12
                                    for f in fallbacks(trial))
    assert len(ollama.requests) == len(fallbacks(trial))


@pytest.mark.parametrize("fault", ["HTTP 500", "truncated reply", "slow reply past the read timeout"])
def test_trial_under_faults_is_the_planner_trial(ollama, fault):
    ollama.reply, reason = FAULTS[fault]
    slow = fault.startswith("slow")  # only that case needs a tight read timeout; the rest must not hit one
    read_timeout = 0.05 if slow else 5.0
    trial = run_trial(OllamaReasoner(OllamaConfig(url=ollama.url, connect_timeout_s=0.3, read_timeout_s=read_timeout), SimConfig()))
    planner_trial = run_trial(PlannerReasoner(SimConfig()))
    expected = reason.replace("0.3", "0.05") if slow else reason
    assert all(f.reasoner == "planner" and f.note.startswith(expected) for f in fallbacks(trial))
    assert (commands(trial), trial.termination) == (commands(planner_trial), planner_trial.termination)
    assert trial.metrics == planner_trial.metrics


def test_trial_without_server_is_the_planner_trial():
    trial = run_trial(reasoner(closed_port_url()))
    planner_trial = run_trial(PlannerReasoner(SimConfig()))
    assert fallbacks(trial) and all(f.reasoner == "planner" for f in fallbacks(trial))
    assert (commands(trial), trial.termination) == (commands(planner_trial), planner_trial.termination)


def test_check_server_not_ollama(ollama):
    with pytest.raises(MemoGuardError, match="cannot reach Ollama at .*/elsewhere: HTTP 404"):
        check_server(ollama.url + "/elsewhere", 0.5)
