"""Similarity retrieval over a columnar memory bank (spec §15), vectorised with numpy.

S_ret = λ_env·S_env + λ_agent·S_agent. S_env ("one step") compares the current node's visibility
and the current state of the remembered hop's edge (obstacle, cost) with what the memory saw;
S_agent compares battery range and localisation level. Only memories of the same target and the
same current node are eligible, so the bank is grouped by (target, node) once, from its columns.

Inside a group a memory's score depends only on its environment key (visibility, obstacle, edge
cost, hop) and agent key (battery range, confidence level), and its place among equal scores only
on its action, success rate, successes and bank order. Memories sharing both keys and the action
form a *cell* whose best member is known in advance, and cells are stored best member first. A
first query on a new graph therefore scores the group's few distinct environment keys (the
graph's part: the node's visibility, each remembered hop's edge), adds the agent part (cached
per battery range and level, it does not depend on the graph), and takes the first best allowed
cell: work in the number of distinct situations, not of memories. Answers are cached per graph.
"""

from __future__ import annotations

import random
import weakref

import numpy as np

from memoguard.actions import ALL_ACTIONS, Action
from memoguard.columns import NO_STRING, MemoryColumns
from memoguard.config import SimConfig
from memoguard.graph import TopoGraph
from memoguard.memory import MemoryBank, Retrieved, battery_range
from memoguard.state import Mission, RobotState
from memoguard.vocabulary import ConfidenceLevel, Obstacle, Visibility

VISIBILITY_RANK = {Visibility.NEAR_ZERO: 0, Visibility.LOW: 1, Visibility.HIGH: 2}
OBSTACLE_RANK = {Obstacle.NONE: 0, Obstacle.PARTIAL: 1, Obstacle.BLOCKED: 2}
CONFIDENCE_RANK = {ConfidenceLevel.LOW: 0, ConfidenceLevel.MEDIUM: 1, ConfidenceLevel.HIGH: 2}
ACTION_CODE = {a: i for i, a in enumerate(ALL_ACTIONS)}
NO_COST = -1.0
"""Edge cost of a memory or hop without an edge. With it the cost similarity's formula itself gives 1
when neither side has an edge and 0 when one side has (costs are >= 0), so no case split is needed."""


def _unit(x: np.ndarray) -> np.ndarray:
    """Clamp to [0, 1] (np.clip costs several µs on the small arrays of a decision)."""
    return np.minimum(np.maximum(x, 0.0), 1.0)


def _rank_similarity(a: np.ndarray, b: float) -> np.ndarray:
    return 1.0 - np.abs(a - b) / 2.0


def _lut(strings: tuple[str, ...], table: dict) -> np.ndarray:
    """Per string code, its value in `table` (by string), -1 elsewhere."""
    by_value = {str(k.value if isinstance(k, Action) else k): v for k, v in table.items()}
    return np.array([by_value.get(s, -1) for s in strings], dtype=float)


class _Group:
    """The memories eligible at one (target, node), as environment keys, agent keys and ranked cells."""

    def __init__(self, node: str, rows: np.ndarray, c: MemoryColumns, strings: tuple[str, ...],
                 luts: dict[str, np.ndarray]):
        self.node, self.indices = node, rows
        to = c.to_node[rows]
        env_rows = np.column_stack((luts["visibility"][c.visibility[rows]], luts["obstacle"][c.obstacle[rows]],
                                    np.where(np.isnan(c.edge_cost[rows]), NO_COST, c.edge_cost[rows]), to))
        battery = c.battery[rows]
        agent_rows = np.column_stack(((battery[:, 0] + battery[:, 1]) / 2, battery[:, 1],
                                      luts["confidence"][c.confidence[rows]]))
        env_keys, env_of = np.unique(env_rows, axis=0, return_inverse=True)
        agent_keys, agent_of = np.unique(agent_rows, axis=0, return_inverse=True)
        action = luts["action"][c.action[rows]].astype(np.int64)
        successes, trials = c.outcome[rows, 0], c.outcome[rows].sum(axis=1)
        self.successes = successes.astype(float)
        self.success_rate = np.where(trials > 0, successes / np.maximum(trials, 1), 0.0)
        # Cells, each represented by its best member; cells ordered by that member, best first.
        cell = (env_of.ravel() * len(agent_keys) + agent_of.ravel()) * len(ALL_ACTIONS) + action
        best_first = np.lexsort((np.arange(len(rows)), -self.successes, -self.success_rate))
        codes, first = np.unique(cell[best_first], return_index=True)
        ranked = np.argsort(first)
        self.cell_rep = best_first[first[ranked]]
        relabel = np.empty(len(codes), dtype=np.int64)
        relabel[ranked] = np.arange(len(codes))
        self.cell_of = relabel[np.searchsorted(codes, cell)]
        pair, self.cell_action = np.divmod(codes[ranked], len(ALL_ACTIONS))
        self.cell_env, self.cell_agent = np.divmod(pair, len(agent_keys))
        # Environment keys: the graph-independent parts of their similarity, precomputed.
        vis, obs, self.edge_cost = env_keys[:, 0], env_keys[:, 1], env_keys[:, 2]
        self.cost_floor = np.maximum(self.edge_cost, 1.0)
        hops, self.env_hop = np.unique(env_keys[:, 3].astype(np.int64), return_inverse=True)
        self.env_hop = self.env_hop.ravel()
        self.hops = tuple(None if h == NO_STRING else strings[h] for h in hops.tolist())
        self.vis_table = np.stack([_rank_similarity(vis, r) for r in range(3)] + [np.zeros(len(vis))])
        self.obs_table = np.stack([1.0 - np.abs(obs - r) / 2.0 for r in range(3)])
        self.key_index = np.arange(len(env_keys))
        self._vis_obs: dict[tuple[str | None, ...], np.ndarray] = {}
        self.battery_mid, self.battery_high, self.confidence = agent_keys.T
        self.agent: dict[tuple[int, ConfidenceLevel], tuple[np.ndarray, np.ndarray]] = {}
        self.allowed: dict[tuple[int, ConfidenceLevel, frozenset[Action]], tuple[np.ndarray, ...]] = {}

    def environment(self, graph: TopoGraph) -> np.ndarray:
        """S_env of every environment key on `graph`: the node's visibility, each hop's current edge."""
        here = graph.nodes.get(self.node)
        edges = [graph.edge(self.node, h) for h in self.hops]  # no hop (None): no edge either
        situation = (here.visibility if here else None, *[e.obstacle if e else None for e in edges])
        vis_obs = self._vis_obs.get(situation)  # categorical: a handful of values per group
        if vis_obs is None:
            obstacles = np.array([OBSTACLE_RANK[e.obstacle] if e else 0 for e in edges])
            vis_obs = self._vis_obs[situation] = (self.vis_table[VISIBILITY_RANK[here.visibility] if here else 3]
                                                  + self.obs_table[obstacles[self.env_hop], self.key_index])
        costs = [e.battery_cost if e else NO_COST for e in edges]
        cost = costs[0] if len(costs) == 1 else np.array(costs)[self.env_hop]  # one hop: a scalar, same floats
        # 1 − (≥ 0) is ≤ 1 already: only the lower clamp of _unit can act (the same floats, one ufunc fewer)
        edge_sim = np.maximum(1.0 - np.abs(self.edge_cost - cost) / np.maximum(self.cost_floor, cost), 0.0)
        return (vis_obs + edge_sim) / 3.0

    def agent_part(self, lo: int, hi: int, level: ConfidenceLevel, w_agent: float) -> tuple[np.ndarray, np.ndarray]:
        """(S_agent per agent key, λ_agent·S_agent per cell) for a battery range and level (graph-independent)."""
        key = (lo, level)
        cached = self.agent.get(key)
        if cached is None:
            mid = (lo + hi) / 2
            bat = _unit(1.0 - np.abs(self.battery_mid - mid) / np.maximum(np.maximum(self.battery_high, hi), 1.0))
            agent = (bat + _rank_similarity(self.confidence, CONFIDENCE_RANK[level])) / 2.0
            cached = self.agent[key] = (agent, (w_agent * agent)[self.cell_agent])
        return cached

    def allowed_cells(self, battery: tuple[int, int], level: ConfidenceLevel, allowed: frozenset[Action],
                      mask: np.ndarray, w_agent: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(cells whose action is allowed, best first; their environment keys; their λ_agent·S_agent)."""
        key = (battery[0], level, allowed)
        cached = self.allowed.get(key)
        if cached is None:
            cells = np.flatnonzero(mask[self.cell_action])
            cached = self.allowed[key] = (cells, self.cell_env[cells],
                                          self.agent_part(*battery, level, w_agent)[1][cells])
        return cached


class _PerGraph:
    """What one graph's queries share: (S_env, λ_env·S_env) per group, and the answers."""

    __slots__ = ("env", "results")

    def __init__(self) -> None:
        self.env: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
        self.results: dict[tuple, tuple[Retrieved, ...]] = {}


class Retriever:
    """Ranks the eligible memories of a bank for a state; shared read-only across trials."""

    def __init__(self, bank: MemoryBank, config: SimConfig, sample: int | None = None):
        self.config = c = config
        columns, memories = bank.columns, bank.memories
        if sample is not None and len(memories) > sample:
            rows = random.Random(c.retrieval_sample_seed).sample(range(len(memories)), sample)
            memories = tuple(memories[i] for i in rows)  # the same draw as sampling the memories themselves
            columns = columns.take(np.array(rows, dtype=np.int64))
        self.memories = memories
        w_env, w_agent = max(0.0, c.weight_one_step), max(0.0, c.weight_agent_status)
        self._w_env, self._w_agent, self._w_sum = w_env, w_agent, w_env + w_agent
        strings = columns.strings
        luts = {"visibility": _lut(strings, VISIBILITY_RANK), "obstacle": _lut(strings, OBSTACLE_RANK),
                "confidence": _lut(strings, CONFIDENCE_RANK), "action": _lut(strings, ACTION_CODE)}
        group_code = columns.target.astype(np.int64) * max(len(strings), 1) + columns.node
        order = np.argsort(group_code, kind="stable")  # bank order inside each group
        bounds = np.flatnonzero(np.diff(group_code[order])) + 1
        self._groups: dict[tuple[str, str], _Group] = {}
        for members in np.split(order, bounds) if len(order) else []:
            key = (strings[columns.target[members[0]]], strings[columns.node[members[0]]])
            self._groups[key] = _Group(key[1], members, columns, strings, luts)
        self._per_graph: "weakref.WeakKeyDictionary[TopoGraph, _PerGraph]" = weakref.WeakKeyDictionary()
        self._action_masks: dict[frozenset[Action], np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.memories)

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
        battery = battery_range(state.battery)
        key = (mission.target, state.node, battery[0], level, allowed, k, min_score)
        cache = self._per_graph.get(graph)
        if cache is None:
            cache = self._per_graph[graph] = _PerGraph()
        cached = cache.results.get(key)
        if cached is None:
            cached = cache.results[key] = tuple(self._rank(cache, graph, (mission.target, state.node), battery,
                                                           level, allowed, k, min_score))
        return list(cached)

    def _rank(self, cache: _PerGraph, graph: TopoGraph, group_key: tuple[str, str], battery: tuple[int, int],
              level: ConfidenceLevel, allowed: frozenset[Action], k: int, min_score: float | None) -> list[Retrieved]:
        group = self._groups.get(group_key)
        if group is None or k <= 0:
            return []
        cached = cache.env.get(group_key)
        if cached is None:
            one_step = group.environment(graph)
            cached = cache.env[group_key] = (one_step, self._w_env * one_step)
        env, weighted_env = cached
        if k == 1:  # cells are stored best member first: the first best allowed cell holds the answer
            cells, cell_env, cell_agent = group.allowed_cells(battery, level, allowed, self._action_mask(allowed),
                                                              self._w_agent)
            if cells.size == 0:
                return []
            scores = (weighted_env[cell_env] + cell_agent) / self._w_sum
            best = int(scores.argmax())
            if min_score is not None and scores[best] < min_score:
                return []
            c = int(cells[best])
            agent = group.agent_part(*battery, level, self._w_agent)[0]
            return [Retrieved(self.memories[group.indices[group.cell_rep[c]]], float(scores[best]),
                              float(env[cell_env[best]]), float(agent[group.cell_agent[c]]))]
        agent, weighted_agent = group.agent_part(*battery, level, self._w_agent)
        score = (weighted_env[group.cell_env] + weighted_agent) / self._w_sum  # per cell
        member_score = score[group.cell_of]
        mask = self._action_mask(allowed)[group.cell_action][group.cell_of]
        if min_score is not None:
            mask &= member_score >= min_score
        candidates = np.flatnonzero(mask)
        if candidates.size == 0:
            return []
        if candidates.size > k:  # keep everything tied with the k-th best score, then rank exactly
            kth = np.partition(member_score[candidates], candidates.size - k)[candidates.size - k]
            candidates = candidates[member_score[candidates] >= kth]
        order = candidates[np.lexsort((candidates, -group.successes[candidates],
                                       -group.success_rate[candidates], -member_score[candidates]))][:k]
        cell = group.cell_of[order]
        return [Retrieved(self.memories[group.indices[j]], float(score[c]), float(env[group.cell_env[c]]),
                          float(agent[group.cell_agent[c]])) for j, c in zip(order.tolist(), cell.tolist())]
