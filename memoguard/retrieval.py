"""Similarity retrieval over a columnar memory bank (spec §15), vectorised with numpy.

S_ret = λ_env·S_env + λ_agent·S_agent. S_env ("one step") compares the current node's visibility
and the current state of the remembered hop's edge (obstacle, cost) with what the memory saw;
S_agent compares battery range and localisation level. Only memories of the same target and the
same current node are eligible, so the bank is grouped by (target, node) once. The environment part
depends only on (graph, node), so it is cached per graph; the agent part per (battery range,
confidence level). A decision then costs a mask and an argmax.
"""

from __future__ import annotations

import random
import weakref
from dataclasses import dataclass

import numpy as np

from memoguard.actions import ALL_ACTIONS, Action
from memoguard.config import SimConfig
from memoguard.graph import TopoGraph
from memoguard.memory import EpisodicMemory, MemoryBank, battery_range
from memoguard.state import Mission, RobotState
from memoguard.vocabulary import ConfidenceLevel, Obstacle, Visibility

VISIBILITY_RANK = {Visibility.NEAR_ZERO: 0, Visibility.LOW: 1, Visibility.HIGH: 2}
OBSTACLE_RANK = {Obstacle.NONE: 0, Obstacle.PARTIAL: 1, Obstacle.BLOCKED: 2}
CONFIDENCE_RANK = {ConfidenceLevel.LOW: 0, ConfidenceLevel.MEDIUM: 1, ConfidenceLevel.HIGH: 2}
ACTION_CODE = {a: i for i, a in enumerate(ALL_ACTIONS)}


@dataclass(frozen=True)
class Retrieved:
    memory: EpisodicMemory
    score: float
    one_step: float
    agent_status: float


class _Group:
    """Columns of the memories eligible at one (target, node), in bank order.

    Similarity depends on a memory only through a few small keys — (visibility, obstacle, edge cost,
    hop destination) for the environment part and (battery range, confidence level) for the agent
    part — so each distinct pair of keys is scored once and gathered back to the memories.
    """

    def __init__(self, indices: list[int], memories: tuple[EpisodicMemory, ...], vocab: dict[str, int]):
        ms = [memories[i] for i in indices]
        self.indices = np.asarray(indices)
        env_rows = np.array([(VISIBILITY_RANK[m.key.visibility], OBSTACLE_RANK[m.key.obstacle],
                              -1.0 if m.key.edge_cost is None else m.key.edge_cost,
                              vocab[m.to_node] if m.to_node is not None else len(vocab)) for m in ms], dtype=float)
        agent_rows = np.array([((m.key.battery_low + m.key.battery_high) / 2, m.key.battery_high,
                                CONFIDENCE_RANK[m.key.confidence_level]) for m in ms], dtype=float)
        env_keys, env_of = np.unique(env_rows, axis=0, return_inverse=True)
        agent_keys, agent_of = np.unique(agent_rows, axis=0, return_inverse=True)
        self.visibility, self.obstacle = env_keys[:, 0], env_keys[:, 1]
        self.edge_cost = np.where(env_keys[:, 2] < 0, np.nan, env_keys[:, 2])
        self.to_code = env_keys[:, 3].astype(int)
        self.battery_mid, self.battery_high, self.confidence = agent_keys.T
        pairs, self.pair_of = np.unique(env_of.ravel() * len(agent_keys) + agent_of.ravel(), return_inverse=True)
        self.pair_env, self.pair_agent = np.divmod(pairs, len(agent_keys))
        self.action = np.array([ACTION_CODE[m.action] for m in ms])
        self.success_rate = np.array([m.outcome.success_rate for m in ms])
        self.successes = np.array([m.outcome.successes for m in ms], dtype=float)


def _unit(x: np.ndarray) -> np.ndarray:
    """Clamp to [0, 1] (np.clip costs several µs on the small arrays of a decision)."""
    return np.minimum(np.maximum(x, 0.0), 1.0)


def _rank_similarity(a: np.ndarray, b: float) -> np.ndarray:
    return 1.0 - np.abs(a - b) / 2.0


class Retriever:
    """Ranks the eligible memories of a bank for a state; shared read-only across trials."""

    def __init__(self, bank: MemoryBank, config: SimConfig, sample: int | None = None):
        self.config = c = config
        memories = bank.memories
        if sample is not None and len(memories) > sample:
            memories = tuple(random.Random(c.retrieval_sample_seed).sample(list(memories), sample))
        self.memories = memories
        w_env, w_agent = max(0.0, c.weight_one_step), max(0.0, c.weight_agent_status)
        self._w_env, self._w_agent, self._w_sum = w_env, w_agent, w_env + w_agent
        names = sorted({m.to_node for m in memories if m.to_node is not None}
                       | {m.key.node for m in memories})
        self._vocab_names = names
        self._vocab = {n: i for i, n in enumerate(names)}
        by_key: dict[tuple[str, str], list[int]] = {}
        for i, m in enumerate(memories):
            by_key.setdefault((m.intent.target, m.key.node), []).append(i)
        self._groups = {k: _Group(v, memories, self._vocab) for k, v in by_key.items()}
        self._env_cache: "weakref.WeakKeyDictionary[TopoGraph, dict]" = weakref.WeakKeyDictionary()
        self._score_cache: "weakref.WeakKeyDictionary[TopoGraph, dict]" = weakref.WeakKeyDictionary()
        self._result_cache: "weakref.WeakKeyDictionary[TopoGraph, dict]" = weakref.WeakKeyDictionary()
        self._action_masks: dict[frozenset[Action], np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.memories)

    def _environment_similarity(self, graph: TopoGraph, group_key: tuple[str, str], group: _Group) -> np.ndarray:
        per_graph = self._env_cache.setdefault(graph, {})
        cached = per_graph.get(group_key)
        if cached is not None:
            return cached
        node = group_key[1]
        # Current obstacle rank and cost of the edge node -> each vocabulary node; last slot = no hop.
        n = len(self._vocab_names)
        obstacle = np.zeros(n + 1)
        cost = np.full(n + 1, np.nan)
        for other in graph.neighbors(node):
            j = self._vocab.get(other)
            if j is not None:
                edge = graph.edge(node, other)
                obstacle[j] = OBSTACLE_RANK[edge.obstacle]
                cost[j] = edge.battery_cost
        here = graph.nodes.get(node)
        vis_sim = (_rank_similarity(group.visibility, VISIBILITY_RANK[here.visibility]) if here
                   else np.zeros(len(group.visibility)))
        obs_sim = 1.0 - np.abs(group.obstacle - obstacle[group.to_code]) / 2.0
        a, b = group.edge_cost, cost[group.to_code]
        a_none, b_none = np.isnan(a), np.isnan(b)
        numeric = _unit(1.0 - np.abs(a - b) / np.maximum(np.maximum(a, b), 1.0))  # nan where either is None
        edge_sim = np.where(a_none & b_none, 1.0, np.where(a_none | b_none, 0.0, numeric))
        result = per_graph[group_key] = (vis_sim + obs_sim + edge_sim) / 3.0
        return result

    def _scores(self, graph: TopoGraph, group_key: tuple[str, str], group: _Group,
                battery: float, level: ConfidenceLevel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        lo, hi = battery_range(battery)
        key = (group_key, lo, level)
        per_graph = self._score_cache.setdefault(graph, {})
        cached = per_graph.get(key)
        if cached is None:
            env = self._environment_similarity(graph, group_key, group)
            mid = (lo + hi) / 2
            bat = _unit(1.0 - np.abs(group.battery_mid - mid) / np.maximum(np.maximum(group.battery_high, hi), 1.0))
            agent = (bat + _rank_similarity(group.confidence, CONFIDENCE_RANK[level])) / 2.0
            pair_score = (self._w_env * env[group.pair_env] + self._w_agent * agent[group.pair_agent]) / self._w_sum
            cached = per_graph[key] = (pair_score[group.pair_of], env, agent)
        return cached

    def _action_mask(self, allowed: frozenset[Action]) -> np.ndarray:
        lut = self._action_masks.get(allowed)
        if lut is None:
            lut = self._action_masks[allowed] = np.array([a in allowed for a in ALL_ACTIONS])
        return lut

    def retrieve(self, state: RobotState, graph: TopoGraph, mission: Mission,
                 allowed: frozenset[Action], k: int = 1, min_score: float | None = None) -> list[Retrieved]:
        """The k best eligible memories by (score, success rate, success count); ties keep bank order.

        The answer depends on the state only through (node, battery range, confidence level), so it is
        cached per graph: a sweep pays the ranking once per situation, not once per decision.
        """
        level = self.config.confidence_level(state.confidence)
        key = (mission.target, state.node, battery_range(state.battery)[0], level, allowed, k, min_score)
        per_graph = self._result_cache.setdefault(graph, {})
        cached = per_graph.get(key)
        if cached is None:
            cached = per_graph[key] = tuple(self._rank(state, graph, mission, allowed, k, min_score, level))
        return list(cached)

    def _rank(self, state: RobotState, graph: TopoGraph, mission: Mission, allowed: frozenset[Action], k: int,
              min_score: float | None, level: ConfidenceLevel) -> list[Retrieved]:
        group_key = (mission.target, state.node)
        group = self._groups.get(group_key)
        if group is None or k <= 0:
            return []
        score, env, agent = self._scores(graph, group_key, group, state.battery, level)
        mask = self._action_mask(allowed)[group.action]
        if min_score is not None:
            mask &= score >= min_score
        candidates = np.flatnonzero(mask)
        if candidates.size == 0:
            return []
        if k == 1:
            chosen = candidates[score[candidates] == score[candidates].max()]
            for column in (group.success_rate, group.successes):
                if chosen.size > 1:
                    chosen = chosen[column[chosen] == column[chosen].max()]
            order = chosen[:1]
        else:
            if candidates.size > k:  # keep everything tied with the k-th best score, then rank exactly
                kth = np.partition(score[candidates], candidates.size - k)[candidates.size - k]
                candidates = candidates[score[candidates] >= kth]
            order = candidates[np.lexsort((candidates, -group.successes[candidates],
                                           -group.success_rate[candidates], -score[candidates]))][:k]
        pair = group.pair_of[order]
        return [Retrieved(self.memories[group.indices[j]], float(score[j]), float(env[group.pair_env[p]]),
                          float(agent[group.pair_agent[p]])) for j, p in zip(order, pair)]
