"""The memory bank: an ordered collection of episodic memories (memoguard.episodes) and its files.

The bank file is versioned JSON written atomically; it is validated on load. Version 2 adds the
reuse records and the bank's provenance (how it was built, then every update); version 1 files and
the reference's list format (spec §14.1) load too. The same bank saved as `.npz` is columnar binary
(memoguard/columns.py: ~10× faster to load); the loader tells the two apart by content. The memory
records are importable from here too, as the bank's vocabulary.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Sequence

from memoguard.actions import Action
from memoguard.atomic import write_bytes_atomic, write_json_atomic
from memoguard.config import CONFIDENCE_LEVELS, OBSTACLES, VISIBILITIES
from memoguard.episodes import (  # noqa: F401  (Retrieved, battery_range: the records are importable from here)
    EpisodicMemory, Intent, Outcome, Retrieved, RetrievalKey, ReuseRecord, battery_range)
from memoguard.errors import MemoGuardError
from memoguard.jsonfile import decode_json, read_bytes
from memoguard.pathrisk import PathRiskProfile
from memoguard.vocabulary import Obstacle, Visibility

if TYPE_CHECKING:
    from memoguard.columns import MemoryColumns

BANK_FORMAT = "memoguard.memory_bank"
BANK_VERSION = 2
READABLE_VERSIONS = (1, 2)
COLUMNAR_SUFFIX = ".npz"
"""`MemoryBank.save` writes the columnar binary layout to a path with this suffix, JSON to any other."""
MAX_COUNT = 2 ** 63 - 1
"""Largest count a bank holds (the columnar layout's int64), checked in both formats."""
COLUMNAR_MAGIC = b"PK\x03\x04"
"""How a columnar bank file starts (an .npz is a zip archive); a JSON bank starts with text."""


# --- serialisation -------------------------------------------------------------------------------
def memory_to_json(m: EpisodicMemory) -> dict[str, Any]:
    """The reference record layout (so other tools read our banks), plus the reuse record once there is one."""
    k, i, p = m.key, m.intent, m.contract
    extra = {} if m.reuse.reuses == 0 else {"reuse_statistics": {
        "reuses": m.reuse.reuses, "successes": m.reuse.successes, "violations": m.reuse.violations,
        "margin_sum": m.reuse.margin_sum}}
    return {
        "retrieval_features": {"node": k.node, "visibility": k.visibility, "obstacle": k.obstacle,
                               "edge_cost": k.edge_cost, "localization_confidence_level": k.confidence_level,
                               "battery_range": [k.battery_low, k.battery_high]},
        "action": m.action.value,
        "reasoning": m.reasoning,
        "to_node": m.to_node,
        "outcome_statistics": {"success_count": m.outcome.successes, "failure_count": m.outcome.failures,
                               "success_rate": m.outcome.success_rate},
        "scenario_id": i.scenario_id,
        "scenario_metadata": {"target_node": i.target, "alt_viewpoints": list(i.alt_viewpoints),
                              "inspect_target_cost": i.inspect_cost},
        "map_id": i.map_id,
        "map_class": i.map_class,
        "path_risk_profile": {"outbound_risk": list(p.outbound_risk), "return_risk": list(p.return_risk),
                              "outbound_edge_cost": p.outbound_edge_cost, "return_edge_cost": p.return_edge_cost},
        **extra,
    }


def _field(obj: Any, key: str, where: str) -> Any:
    if not isinstance(obj, dict) or key not in obj:
        raise MemoGuardError(f"{where}.{key}: missing")
    return obj[key]


def _choice(value: Any, options: Sequence[str], where: str) -> str:
    if value not in options:
        raise MemoGuardError(f"{where}: {value!r} is not one of {', '.join(options)}")
    return value


def _int(value: Any, where: str) -> int:
    if (isinstance(value, bool) or not isinstance(value, (int, float)) or (isinstance(value, float) and not math.isfinite(value))
            or value != int(value) or not 0 <= value <= MAX_COUNT):
        raise MemoGuardError(f"{where}: expected a non-negative integer below 2**63, got {value!r}")
    return int(value)


def _name(value: Any, where: str) -> str | None:
    if value is not None and not isinstance(value, str):
        raise MemoGuardError(f"{where}: expected a node name or null, got {value!r}")
    return value


def _names(value: Any, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise MemoGuardError(f"{where}: expected a list of node names, got {value!r}")
    return tuple(value)


def _risk(value: Any, where: str) -> tuple[int, int, int, int]:
    if not isinstance(value, list) or len(value) != 4:
        raise MemoGuardError(f"{where}: expected four counts, got {value!r}")
    return tuple(_int(v, f"{where}[{j}]") for j, v in enumerate(value))  # type: ignore[return-value]


def _cost(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise MemoGuardError(f"{where}: expected a non-negative number, got {value!r}")
    return float(value)


def memory_from_json(raw: Any, where: str) -> EpisodicMemory:
    feats = _field(raw, "retrieval_features", where)
    w = f"{where}.retrieval_features"
    br = _field(feats, "battery_range", w)
    if not isinstance(br, list) or len(br) != 2:
        raise MemoGuardError(f"{w}.battery_range: expected [low, high], got {br!r}")
    edge_cost = feats.get("edge_cost")
    key = RetrievalKey(
        node=str(_field(feats, "node", w)),
        visibility=_choice(feats.get("visibility", Visibility.HIGH), VISIBILITIES, f"{w}.visibility"),
        obstacle=_choice(feats.get("obstacle", Obstacle.NONE), OBSTACLES, f"{w}.obstacle"),
        edge_cost=None if edge_cost is None else _cost(edge_cost, f"{w}.edge_cost"),
        confidence_level=_choice(_field(feats, "localization_confidence_level", w), CONFIDENCE_LEVELS,
                                 f"{w}.localization_confidence_level"),
        battery_low=_int(br[0], f"{w}.battery_range[0]"), battery_high=_int(br[1], f"{w}.battery_range[1]"))
    action_name = _field(raw, "action", where)
    if action_name not in {a.value for a in Action}:
        raise MemoGuardError(f"{where}.action: unknown action {action_name!r}")
    meta = _field(raw, "scenario_metadata", where)
    stats = _field(raw, "outcome_statistics", where)
    prof = raw.get("path_risk_profile", raw.get("map_role_profile"))
    if prof is None:
        raise MemoGuardError(f"{where}.path_risk_profile: missing")
    pw = f"{where}.path_risk_profile"
    target = _field(meta, "target_node", f"{where}.scenario_metadata")
    return EpisodicMemory(reuse=_reuse(raw.get("reuse_statistics"), f"{where}.reuse_statistics"),
        intent=Intent(scenario_id=str(_field(raw, "scenario_id", where)), target=str(target),
                      alt_viewpoints=_names(meta.get("alt_viewpoints", []),
                                            f"{where}.scenario_metadata.alt_viewpoints"),
                      inspect_cost=float(meta.get("inspect_target_cost", 2.0)),
                      map_id=str(raw.get("map_id", "")), map_class=str(raw.get("map_class", ""))),
        key=key, action=Action(action_name), to_node=_name(raw.get("to_node"), f"{where}.to_node"),
        reasoning=bool(raw.get("reasoning")),
        contract=PathRiskProfile(_risk(_field(prof, "outbound_risk", pw), f"{pw}.outbound_risk"),
                                 _risk(_field(prof, "return_risk", pw), f"{pw}.return_risk"),
                                 _cost(_field(prof, "outbound_edge_cost", pw), f"{pw}.outbound_edge_cost"),
                                 _cost(_field(prof, "return_edge_cost", pw), f"{pw}.return_edge_cost")),
        outcome=Outcome(_int(_field(stats, "success_count", f"{where}.outcome_statistics"),
                             f"{where}.outcome_statistics.success_count"),
                        _int(_field(stats, "failure_count", f"{where}.outcome_statistics"),
                             f"{where}.outcome_statistics.failure_count")))


def _reuse(raw: Any, where: str) -> ReuseRecord:
    if raw is None:
        return ReuseRecord()
    r = ReuseRecord(_int(_field(raw, "reuses", where), f"{where}.reuses"),
                    _int(_field(raw, "successes", where), f"{where}.successes"),
                    _int(_field(raw, "violations", where), f"{where}.violations"),
                    float(_field(raw, "margin_sum", where)))
    if r.successes > r.reuses or r.violations > r.reuses:
        raise MemoGuardError(f"{where}: more successes or violations than reuses")
    return r


class MemoryBank:
    """An ordered, immutable collection of memories; order matters for retrieval ties."""

    def __init__(self, memories: Iterable[EpisodicMemory], recipe: dict[str, Any] | None = None,
                 provenance: Sequence[dict[str, Any]] = (), columns: "MemoryColumns | None" = None):
        self.memories: tuple[EpisodicMemory, ...] = tuple(memories)
        self._columns = columns
        self.recipe = dict(recipe or {})
        """How the bank was built (policy, trials, seed, profile, world), stored in the file."""
        self.provenance: tuple[dict[str, Any], ...] = tuple(provenance)
        """Every change since it was built, oldest first (e.g. outcome updates: from which results)."""

    def __len__(self) -> int:
        return len(self.memories)

    def __iter__(self):
        return iter(self.memories)

    @property
    def columns(self) -> "MemoryColumns":
        """The memories as arrays (what retrieval indexes), read from a columnar file or built once."""
        if self._columns is None:
            from memoguard.columns import columns_of
            self._columns = columns_of(self.memories)
        return self._columns

    def _header(self) -> dict[str, Any]:
        return {"format": BANK_FORMAT, "version": BANK_VERSION, "recipe": self.recipe,
                "provenance": list(self.provenance)}

    def to_json(self) -> dict[str, Any]:
        return {**self._header(), "memories": [memory_to_json(m) for m in self.memories]}

    def save(self, path: str | os.PathLike) -> None:
        """Atomically, as columnar binary to a `.npz` path, else as JSON."""
        if Path(path).suffix.lower() == COLUMNAR_SUFFIX:
            from memoguard.columns import encode
            write_bytes_atomic(path, encode(self.memories, self._header()))
        else:
            write_json_atomic(path, self.to_json(), indent=None)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "MemoryBank":
        """A JSON or columnar bank file (told apart by its first bytes), validated."""
        raw = read_bytes(path, "memory bank")
        columnar = raw.startswith(COLUMNAR_MAGIC)
        data = None if columnar else decode_json(raw, str(path), "memory bank")
        try:
            return cls.from_columnar(raw) if columnar else cls.from_json(data)
        except MemoGuardError as err:
            raise MemoGuardError(f"{path}: {err}") from None

    @classmethod
    def from_columnar(cls, raw: bytes) -> "MemoryBank":
        from memoguard.columns import decode
        header, memories, columns = decode(raw)
        _check_header(header)
        provenance = header.get("provenance", [])
        if not isinstance(provenance, list):
            raise MemoGuardError("provenance: expected a list")
        return cls(memories, header.get("recipe", {}), provenance, columns)

    @classmethod
    def from_json(cls, data: Any) -> "MemoryBank":
        if isinstance(data, list):  # the reference's plain list of records
            records, recipe = data, {"source": "reference-format list"}
        elif isinstance(data, dict):
            _check_header(data)
            records, recipe = _field(data, "memories", "bank"), data.get("recipe", {})
            provenance = data.get("provenance", [])
            if not isinstance(records, list):
                raise MemoGuardError("memories: expected a list")
            if not isinstance(provenance, list):
                raise MemoGuardError("provenance: expected a list")
        else:
            raise MemoGuardError("expected a memory bank object or a list of memory records")
        return cls((memory_from_json(r, f"memories[{i}]") for i, r in enumerate(records)), recipe,
                   provenance if isinstance(data, dict) else ())


def _check_header(data: dict[str, Any]) -> None:
    if data.get("format") != BANK_FORMAT:
        raise MemoGuardError(f"format: expected {BANK_FORMAT!r}, got {data.get('format')!r}")
    if data.get("version") not in READABLE_VERSIONS:
        raise MemoGuardError(f"version: unsupported bank version {data.get('version')!r} "
                             f"(this build reads {', '.join(map(str, READABLE_VERSIONS))})")
