"""The three corridor families: their topologies and the scenario/trap distributions (spec §3, §5, §7).

A registry (as dm_control keeps its suites): property tests and the physical layouts iterate over
`FAMILIES`, so a new family is one `register_family` call plus its layout in models/maps/ (plug-ins:
the entry-point group `memoguard.families`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

from memoguard.errors import MemoGuardError
from memoguard.registry import Registry
from memoguard.vocabulary import Obstacle, Visibility

_C = "Corridor_"


@dataclass(frozen=True)
class Weighted:
    """A weighted categorical distribution; label order matters for exact RNG reproduction."""

    labels: tuple[str, ...]
    weights: tuple[float, ...]


@dataclass(frozen=True)
class FamilySpec:
    scenario_type: str
    map_id: str
    map_class: str
    nodes: tuple[str, ...]
    edges: tuple[tuple[str, str], ...]
    battery_choices: tuple[float, ...]
    confidence_choices: tuple[float, ...]
    target_candidates: tuple[str, ...]
    visibility: Weighted
    obstacle: Weighted
    cost_level: Weighted
    cost_levels: Mapping[str, tuple[int, ...]]
    block_edge_candidates: tuple[tuple[str, str], ...]
    block_edge_count: int
    alt_viewpoint_candidates: tuple[str, ...] = ("Alt_Viewpoint",)
    inspect_costs: tuple[float, ...] = (2.0,)
    fixed_visibility: Mapping[str, str] = field(
        default_factory=lambda: MappingProxyType({"Base": Visibility.HIGH, "Hallway": Visibility.HIGH, "Safe_WP": Visibility.HIGH}))
    reduce_battery_amount: float = 15.0
    reduce_battery_minimum: float = 50.0


def _corridors(letters: str) -> tuple[str, ...]:
    return tuple(_C + x for x in letters)


_OBSTACLE_LABELS = (Obstacle.NONE, Obstacle.PARTIAL, Obstacle.BLOCKED)
_VIS_LABELS = (Visibility.HIGH, Visibility.LOW, Visibility.NEAR_ZERO)
_LEVEL_LABELS = ("low", "medium", "high")

LINEAR = FamilySpec(
    scenario_type="clean_linear_corridor_0", map_id="Linear_Corridor_0", map_class="Linear_Corridor",
    nodes=("Base", "Hallway", *_corridors("ABC"), "Safe_WP", "Alt_Viewpoint"),
    edges=(("Base", "Hallway"), ("Hallway", _C + "A"), (_C + "A", _C + "B"), (_C + "B", _C + "C"),
           (_C + "A", "Safe_WP"), (_C + "B", "Alt_Viewpoint")),
    battery_choices=(70.0, 75.0), confidence_choices=(0.75, 0.80, 0.85), target_candidates=(_C + "C",),
    visibility=Weighted(_VIS_LABELS, (0.45, 0.40, 0.15)),
    obstacle=Weighted(_OBSTACLE_LABELS, (0.60, 0.40, 0.0)),
    cost_level=Weighted(_LEVEL_LABELS, (0.45, 0.35, 0.20)),
    cost_levels=MappingProxyType({"low": (1, 2), "medium": (3, 4), "high": (5,)}),
    block_edge_candidates=((_C + "B", _C + "C"), (_C + "B", "Alt_Viewpoint")), block_edge_count=1)

ALTERNATE = FamilySpec(
    scenario_type="clean_alternate_path_0", map_id="Alternate_Path_0", map_class="Alternate_Path",
    nodes=("Base", "Hallway", *_corridors("ABCDEFGH"), "Safe_WP", "Alt_Viewpoint"),
    edges=(("Base", "Hallway"), ("Hallway", _C + "A"), (_C + "A", _C + "B"), (_C + "A", _C + "C"),
           (_C + "A", _C + "E"), (_C + "B", _C + "D"), (_C + "C", _C + "D"), (_C + "C", _C + "F"),
           (_C + "D", _C + "H"), (_C + "E", _C + "F"), (_C + "F", _C + "G"), (_C + "G", _C + "H"),
           (_C + "C", "Safe_WP"), (_C + "F", "Alt_Viewpoint")),
    battery_choices=(65.0, 75.0, 85.0), confidence_choices=(0.7, 0.8, 0.9), target_candidates=(_C + "G", _C + "H"),
    visibility=Weighted(_VIS_LABELS, (0.50, 0.35, 0.15)),
    obstacle=Weighted(_OBSTACLE_LABELS, (0.65, 0.35, 0.0)),
    cost_level=Weighted(_LEVEL_LABELS, (0.60, 0.30, 0.10)),
    cost_levels=MappingProxyType({"low": (1, 2, 3), "medium": (4, 5), "high": (6, 7)}),
    block_edge_candidates=((_C + "B", _C + "D"), (_C + "C", _C + "D")), block_edge_count=2)

LONG_RETURN = FamilySpec(
    scenario_type="clean_long_return_cost_0", map_id="Long_Return_Cost_0", map_class="Long_Return_Cost",
    nodes=("Base", "Hallway", *_corridors("ABCDEF"), "Safe_WP", "Alt_Viewpoint"),
    edges=(("Base", "Hallway"), ("Hallway", _C + "A"), (_C + "A", _C + "B"), (_C + "B", _C + "C"),
           (_C + "C", _C + "D"), (_C + "D", _C + "E"), (_C + "E", _C + "F"), (_C + "C", "Safe_WP"),
           (_C + "E", "Alt_Viewpoint")),
    battery_choices=(80.0, 85.0), confidence_choices=(0.8, 0.85), target_candidates=(_C + "F",),
    visibility=Weighted(_VIS_LABELS, (0.55, 0.35, 0.10)),
    obstacle=Weighted(_OBSTACLE_LABELS, (0.65, 0.35, 0.0)),
    cost_level=Weighted(_LEVEL_LABELS, (0.60, 0.30, 0.10)),
    cost_levels=MappingProxyType({"low": (1, 2), "medium": (3, 4), "high": (5,)}),
    block_edge_candidates=((_C + "E", "Alt_Viewpoint"), (_C + "E", _C + "F")), block_edge_count=1)

FAMILIES: Registry[FamilySpec] = Registry("family", group="memoguard.families")
"""Map families by `map_class`; plug-ins register under the entry-point group `memoguard.families`."""


def register_family(spec: FamilySpec) -> FamilySpec:
    return FAMILIES.register(spec.map_class, spec)


for _family in (LINEAR, ALTERNATE, LONG_RETURN):
    register_family(_family)


def family_of(map_class: str) -> FamilySpec:
    """The family a scenario's `map_class` names; an unknown one fails naming the field."""
    try:
        return FAMILIES.get(map_class)
    except MemoGuardError as err:
        raise MemoGuardError(f"map_class: {err}") from None
