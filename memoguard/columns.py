"""The memory bank as columns: the arrays retrieval indexes, and the bank's binary file layout.

`MemoryColumns` holds, one row per memory in bank order, the fields retrieval ranks on, strings as
codes into one table; retrieval builds its index from these arrays without per-memory Python work.

The columnar bank file is a numpy `.npz` (no pickles): a `header` member with the bank's JSON header
and the string table, three tables of the distinct intents, retrieval keys and contracts, and one
row per memory indexing them. It loads 12 k memories in tens of milliseconds where the JSON bank takes
~0.4 s, and is validated as strictly: the first bad value is named by its JSON path
(`memories[17].outcome_statistics.success_count: ...`).
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass, fields
from typing import Any, Sequence

import numpy as np

from memoguard.actions import Action
from memoguard.config import CONFIDENCE_LEVELS, OBSTACLES, VISIBILITIES
from memoguard.errors import MemoGuardError
from memoguard.episodes import EpisodicMemory, Intent, Outcome, ReuseRecord, RetrievalKey
from memoguard.pathrisk import PathRiskProfile

HEADER_MEMBER = "header"
NO_STRING = -1
"""Code of an absent optional string (`to_node` None)."""
ACTION_NAMES = tuple(a.value for a in Action)


@dataclass(frozen=True)
class MemoryColumns:
    """Retrieval's fields of every memory, in bank order. Codes index `strings`; `edge_cost` is NaN for None."""

    strings: tuple[str, ...]
    target: np.ndarray
    node: np.ndarray
    to_node: np.ndarray
    """`NO_STRING` for None."""
    visibility: np.ndarray
    obstacle: np.ndarray
    edge_cost: np.ndarray
    confidence: np.ndarray
    battery: np.ndarray
    """(n, 2): low, high."""
    action: np.ndarray
    outcome: np.ndarray
    """(n, 2): successes, failures."""

    def __len__(self) -> int:
        return len(self.action)

    def take(self, rows: np.ndarray) -> "MemoryColumns":
        """The columns of the memories at `rows`, in that order."""
        return MemoryColumns(self.strings, *(getattr(self, f.name)[rows] for f in fields(self)[1:]))


# --- the file's members: (name, dtype, trailing shape, JSON path of the field in a memory record) ---------
_INTENT = (("intent_scenario", np.int32, (), "scenario_id"),
           ("intent_target", np.int32, (), "scenario_metadata.target_node"),
           ("intent_map_id", np.int32, (), "map_id"), ("intent_map_class", np.int32, (), "map_class"),
           ("intent_inspect_cost", np.float64, (), "scenario_metadata.inspect_target_cost"))
_KEY = (("key_node", np.int32, (), "retrieval_features.node"),
        ("key_visibility", np.int32, (), "retrieval_features.visibility"),
        ("key_obstacle", np.int32, (), "retrieval_features.obstacle"),
        ("key_edge_cost", np.float64, (), "retrieval_features.edge_cost"),
        ("key_confidence", np.int32, (), "retrieval_features.localization_confidence_level"),
        ("key_battery", np.int64, (2,), "retrieval_features.battery_range"))
_CONTRACT = (("contract_outbound_risk", np.int64, (4,), "path_risk_profile.outbound_risk"),
             ("contract_return_risk", np.int64, (4,), "path_risk_profile.return_risk"),
             ("contract_outbound_cost", np.float64, (), "path_risk_profile.outbound_edge_cost"),
             ("contract_return_cost", np.float64, (), "path_risk_profile.return_edge_cost"))
_MEMORY = (("intent", np.int32, (), "scenario_id"), ("key", np.int32, (), "retrieval_features"),
           ("contract", np.int32, (), "path_risk_profile"), ("action", np.int32, (), "action"),
           ("to_node", np.int32, (), "to_node"), ("reasoning", np.bool_, (), "reasoning"),
           ("outcome", np.int64, (2,), "outcome_statistics"), ("reuse", np.int64, (3,), "reuse_statistics"),
           ("reuse_margin", np.float64, (), "reuse_statistics.margin_sum"))
_ALT = "scenario_metadata.alt_viewpoints"
_KINDS = {np.int32: "iu", np.int64: "iu", np.float64: "fiu", np.bool_: "b"}


def columns_of(memories: Sequence[EpisodicMemory]) -> MemoryColumns:
    """Retrieval's columns of in-memory memories (one Python pass)."""
    table: dict[str, int] = {}
    rows = []
    for m in memories:
        k = m.key
        rows.append((_code(table, m.intent.target), _code(table, k.node),
                     NO_STRING if m.to_node is None else _code(table, m.to_node), _code(table, k.visibility),
                     _code(table, k.obstacle), _code(table, k.confidence_level), _code(table, m.action.value)))
    codes = np.array(rows, dtype=np.int32).reshape(-1, 7)
    keys = [m.key for m in memories]
    try:
        battery = np.array([(k.battery_low, k.battery_high) for k in keys], dtype=np.int64).reshape(-1, 2)
        outcome = np.array([(m.outcome.successes, m.outcome.failures) for m in memories], dtype=np.int64)
    except OverflowError:
        raise MemoGuardError("memories: a count does not fit in 64 bits") from None
    return MemoryColumns(
        tuple(table), *codes.T[:3], *codes.T[3:5],
        edge_cost=np.array([np.nan if k.edge_cost is None else k.edge_cost for k in keys], dtype=np.float64),
        confidence=codes[:, 5], battery=battery, action=codes[:, 6], outcome=outcome.reshape(-1, 2))


def _code(table: dict[str, int], s: Any) -> int:
    if not isinstance(s, str):
        raise MemoGuardError(f"expected a string field, got {s!r}")
    return table.setdefault(s, len(table))


def encode(memories: Sequence[EpisodicMemory], header: dict[str, Any]) -> bytes:
    """The .npz bytes of a bank: `header` (JSON, the string table added), the tables, one row per memory."""
    table: dict[str, int] = {}
    intents: dict[Intent, int] = {}
    keys: dict[RetrievalKey, int] = {}
    contracts: dict[PathRiskProfile, int] = {}
    rows = []
    for m in memories:
        r = m.reuse
        rows.append((intents.setdefault(m.intent, len(intents)), keys.setdefault(m.key, len(keys)),
                     contracts.setdefault(m.contract, len(contracts)), _code(table, m.action.value),
                     NO_STRING if m.to_node is None else _code(table, m.to_node), bool(m.reasoning),
                     (m.outcome.successes, m.outcome.failures), (r.reuses, r.successes, r.violations),
                     r.margin_sum))
    alt = [_code(table, v) for i in intents for v in i.alt_viewpoints]
    columns = {
        **_table(_INTENT, [(_code(table, i.scenario_id), _code(table, i.target), _code(table, i.map_id),
                            _code(table, i.map_class), i.inspect_cost) for i in intents]),
        "intent_alt_start": np.cumsum([0] + [len(i.alt_viewpoints) for i in intents], dtype=np.int64),
        "intent_alt": np.array(alt, dtype=np.int32),
        **_table(_KEY, [(_code(table, k.node), _code(table, k.visibility), _code(table, k.obstacle),
                         np.nan if k.edge_cost is None else k.edge_cost, _code(table, k.confidence_level),
                         (k.battery_low, k.battery_high)) for k in keys]),
        **_table(_CONTRACT, [(c.outbound_risk, c.return_risk, c.outbound_edge_cost, c.return_edge_cost)
                             for c in contracts]),
        **_table(_MEMORY, rows)}
    head = json.dumps({**header, "strings": list(table)}).encode("utf-8")
    buf = io.BytesIO()
    np.savez(buf, **{HEADER_MEMBER: np.frombuffer(head, dtype=np.uint8)}, **columns)
    return buf.getvalue()


def _table(layout, rows: list[tuple]) -> dict[str, np.ndarray]:
    out = {}
    for j, (name, dtype, tail, _) in enumerate(layout):
        try:
            out[name] = np.array([r[j] for r in rows], dtype=dtype).reshape(-1, *tail)
        except OverflowError:
            raise MemoGuardError(f"memories: a value of {name} does not fit in 64 bits") from None
    return out


def decode(raw: bytes) -> tuple[dict[str, Any], list[EpisodicMemory], MemoryColumns]:
    """(header, memories, retrieval columns) of .npz bytes, every member checked; a fault names the field."""
    try:
        npz = np.load(io.BytesIO(raw), allow_pickle=False)
        arrays = {name: npz[name] for name in npz.files}
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, OSError, EOFError, KeyError) as err:
        raise MemoGuardError(f"not a readable columnar memory bank ({type(err).__name__}: {err})") from None
    head = arrays.get(HEADER_MEMBER)
    if head is None or head.dtype != np.uint8 or head.ndim != 1:
        raise MemoGuardError(f"{HEADER_MEMBER}: missing (a columnar bank holds its JSON header there)")
    try:
        header = json.loads(head.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as err:
        raise MemoGuardError(f"{HEADER_MEMBER}: not JSON ({err})") from None
    if not isinstance(header, dict):
        raise MemoGuardError(f"{HEADER_MEMBER}: expected an object")
    strings = header.pop("strings", None)
    if not isinstance(strings, list) or not all(isinstance(v, str) for v in strings):
        raise MemoGuardError(f"{HEADER_MEMBER}.strings: expected a list of strings")
    a = _Checked(tuple(strings), arrays)
    return header, a.memories(), a.columns()


class _Checked:
    """The file's members, each checked for presence, dtype, shape and values before any is used."""

    def __init__(self, strings: tuple[str, ...], arrays: dict[str, np.ndarray]):
        self.strings, self.arrays = strings, arrays
        self.fields = {name: path for layout in (_INTENT, _KEY, _CONTRACT, _MEMORY) for name, _, _, path in layout}
        self.c: dict[str, np.ndarray] = {}
        for layout in (_INTENT, _KEY, _CONTRACT, _MEMORY):
            rows = None  # set by the table's first member; the others must match it
            for name, dtype, tail, _ in layout:
                self.c[name] = self._member(name, dtype, tail, rows)
                rows = len(self.c[name])
        start, alt = self._member("intent_alt_start", np.int64, ()), self._member("intent_alt", np.int32, ())
        if (start.shape != (len(self.c["intent_scenario"]) + 1,) or start[0] != 0 or start[-1] != len(alt)
                or np.any(np.diff(start) < 0)):
            raise MemoGuardError(f"memories.{_ALT}: members 'intent_alt_start' and 'intent_alt' disagree")
        self.alt_start, self.alt = start, alt
        self._values()

    def _member(self, name: str, dtype, tail: tuple[int, ...], rows: int | None = None) -> np.ndarray:
        where = f"memories.{self.fields.get(name, _ALT)}"
        a = self.arrays.get(name)
        if a is None:
            raise MemoGuardError(f"{where}: member {name!r} missing")
        if a.dtype.kind not in _KINDS[dtype] or a.ndim != 1 + len(tail) or a.shape[1:] != tail:
            raise MemoGuardError(f"{where}: member {name!r} has dtype {a.dtype} and shape {a.shape}, "
                                 f"expected {np.dtype(dtype)} rows of shape {tail}")
        if rows is not None and len(a) != rows:
            raise MemoGuardError(f"{where}: member {name!r} has {len(a)} rows, expected {rows}")
        return a.astype(dtype, copy=False)

    def _fail(self, name: str, rows: np.ndarray, what: str) -> None:
        """Raise naming the first memory (in bank order) whose value of `name` is flagged in `rows`."""
        flagged = rows.any(axis=tuple(range(1, rows.ndim))) if rows.ndim > 1 else rows
        if not flagged.any():
            return
        table = name.split("_", 1)[0]
        index = {"intent": "intent", "key": "key", "contract": "contract"}.get(table)
        if index is not None and name != index:  # a table row: report the first memory that uses it
            users = np.flatnonzero(flagged[self.c[index]]) if len(self.c[index]) else np.array([], int)
            row = int(np.flatnonzero(flagged)[0])
            at = f"memories[{int(users[0])}]" if users.size else f"memories (unused {table} row {row})"
            value = self.c[name][row].tolist()
        else:
            row = int(np.flatnonzero(flagged)[0])
            at, value = f"memories[{row}]", self.c[name][row].tolist()
        raise MemoGuardError(f"{at}.{self.fields[name]}: {what}, got {value!r}")

    def _values(self) -> None:
        c, count = self.c, len(self.strings)
        for name, first in (("intent", _INTENT[0][0]), ("key", _KEY[0][0]), ("contract", _CONTRACT[0][0])):
            size = len(c[first])
            self._fail(name, (c[name] < 0) | (c[name] >= size), f"row outside the {name} table of {size}")
        for name in ("intent_scenario", "intent_target", "intent_map_id", "intent_map_class", "key_node",
                     "key_visibility", "key_obstacle", "key_confidence", "action"):
            self._fail(name, (c[name] < 0) | (c[name] >= count), f"string code outside the table of {count}")
        self._fail("to_node", (c["to_node"] < NO_STRING) | (c["to_node"] >= count),
                   f"string code outside the table of {count}")
        if np.any((self.alt < 0) | (self.alt >= count)):
            raise MemoGuardError(f"memories.{_ALT}: string code outside the table of {count}")
        for name, options in (("key_visibility", VISIBILITIES), ("key_obstacle", OBSTACLES),
                              ("key_confidence", CONFIDENCE_LEVELS), ("action", ACTION_NAMES)):
            valid = np.array([v in options for v in self.strings], dtype=bool)
            self._fail(name, ~valid[c[name]], f"not one of {', '.join(options)}")
        for name in ("key_battery", "contract_outbound_risk", "contract_return_risk", "outcome", "reuse"):
            self._fail(name, c[name] < 0, "expected non-negative integers")
        for name in ("contract_outbound_cost", "contract_return_cost"):
            self._fail(name, ~(np.isfinite(c[name]) & (c[name] >= 0)), "expected a non-negative number")
        edge = c["key_edge_cost"]
        self._fail("key_edge_cost", ~np.isnan(edge) & ~(np.isfinite(edge) & (edge >= 0)),
                   "expected a non-negative number or null")
        for name in ("intent_inspect_cost", "reuse_margin"):
            self._fail(name, ~np.isfinite(c[name]), "expected a finite number")
        reuse = c["reuse"]
        self._fail("reuse", (reuse[:, 1] > reuse[:, 0]) | (reuse[:, 2] > reuse[:, 0]),
                   "more successes or violations than reuses")

    def memories(self) -> list[EpisodicMemory]:
        """Equal intents, keys, contracts and outcomes are one shared object each, as the tables store them."""
        c, s = self.c, self.strings
        alt, start = self.alt.tolist(), self.alt_start.tolist()
        intents = [Intent(s[sc], s[tg], tuple(s[j] for j in alt[a0:a1]), ic, s[mi], s[mc])
                   for sc, tg, mi, mc, ic, a0, a1 in zip(*self._lists(_INTENT), start[:-1], start[1:])]
        keys = [RetrievalKey(s[nd], s[vi], s[ob], None if ec != ec else ec, s[cf], bl, bh)  # NaN: no edge
                for nd, vi, ob, ec, cf, (bl, bh) in zip(*self._lists(_KEY))]
        contracts = [PathRiskProfile(tuple(o), tuple(r), oc, rc) for o, r, oc, rc in zip(*self._lists(_CONTRACT))]
        actions = {code: Action(name) for code, name in enumerate(s) if name in ACTION_NAMES}
        outcomes: dict[tuple[int, int], Outcome] = {}
        none = ReuseRecord()
        out = []
        for ii, ki, ci, ac, to, rs, (sc, fc), (ru, rsu, rv), rm in zip(*self._lists(_MEMORY)):
            outcome = outcomes.get((sc, fc))
            if outcome is None:
                outcome = outcomes[sc, fc] = Outcome(sc, fc)
            out.append(EpisodicMemory(intents[ii], keys[ki], actions[ac], None if to < 0 else s[to], rs, contracts[ci],
                                      outcome, none if ru == 0 and rm == 0.0 else ReuseRecord(ru, rsu, rv, rm)))
        return out

    def _lists(self, layout) -> list[list]:
        return [self.c[name].tolist() for name, *_ in layout]

    def columns(self) -> MemoryColumns:
        c = self.c
        key, intent = c["key"], c["intent"]
        return MemoryColumns(self.strings, c["intent_target"][intent], c["key_node"][key], c["to_node"],
                             c["key_visibility"][key], c["key_obstacle"][key], c["key_edge_cost"][key],
                             c["key_confidence"][key], c["key_battery"][key], c["action"], c["outcome"])
