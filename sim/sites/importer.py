"""A real site (a map_server map and a Nav2 route graph) imported as an ordinary MemoGuard family file.

The importer reads the map and the graph, checks every waypoint and lane against the grid, prices every
corridor with the shipped energy model (a clear crossing, as the physical world predicts it), chooses
the mission's roles (Base, Safe_WP, targets, alternate viewpoints) where the user did not, derives the
battery choices that make the missions feasible but tight, the trap corridors that leave a detour and
the lanes wide enough for a partial blockage, and writes the family (TOML, written here by hand so its
layout is fixed: the same inputs give the same bytes). Every choice is returned with its reason, every
quirk of the inputs as a warning line; on any error nothing is written.
"""

from __future__ import annotations

import json
import math
import os
import re
import shlex
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any, Iterable, Mapping, Sequence

import networkx as nx

from memoguard.atomic import check_output_file, write_text_atomic
from memoguard.config import BASE_NODE, SAFE_WAYPOINT, SimConfig
from memoguard.errors import MemoGuardError, bounded, quoted
from memoguard.sim.geometry.derive_config import DERIVE_FLAGS, DeriveConfig
from memoguard.sim.geometry.site_config import SiteConfig
from memoguard.sim.geometry.site_layout import site_lanes_layout, site_layout
from memoguard.sim.physics.settings import CALIBRATION_SEED, CALIBRATION_TRIALS, PhysicsConfig
from memoguard.sim.scenarios.families import family_from_table
from memoguard.sim.scenarios.map_server import read_map
from memoguard.sim.scenarios.occupancy import OccupancyGrid
from memoguard.sim.sites.lanes import Lane, site_lanes, tight_turns
from memoguard.sim.sites.derive import derive_route_graph, graph_text
from memoguard.sim.sites.route_graph import RouteGraph, read_route_graph, route_graph_from_doc

ROLES = ("base", "charger", "target", "alternate")
"""The values of a node's `metadata.memoguard_role`."""
NAME_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
"""A family name: it becomes the map class and, lower-cased, the scenario folders' name."""


@dataclass(frozen=True)
class SiteFamilyConfig:
    """What a site family draws from beyond its geometry, each with its reason."""

    confidence_choices: tuple[float, ...] = (0.8, 0.85, 0.9)
    """A mapped building localizes well: the paper families' upper range."""
    inspect_cost: float = 2.0
    """The paper families' inspection cost."""
    visibility_probs: tuple[tuple[str, float], ...] = (("high", 0.6), ("low", 0.3), ("near_zero", 0.1))
    obstacle_probs: tuple[tuple[str, float], ...] = (("none", 0.7), ("partial_blockage", 0.3), ("blocked", 0.0))
    """No corridor of a real site is drawn blocked: a blocked corridor is the trap generator's."""
    level_probs: tuple[tuple[str, float], ...] = (("smooth", 0.6), ("rough", 0.3), ("rubble", 0.1))
    levels: tuple[tuple[str, tuple[float, ...]], ...] = (("smooth", (0.0,)), ("rough", (0.5, 1.0)),
                                                         ("rubble", (1.5, 2.0)))
    """Extra terrain in battery units on top of a corridor's clear-crossing cost."""
    battery_reserve: float = 25.0
    battery_factors: tuple[float, ...] = (1.1, 1.25, 1.45)
    """battery choices = reserve + the longest mission x each factor: feasible, and tight."""
    battery_step: float = 5.0
    """Choices are rounded up to a multiple of this."""
    full_battery: float = 100.0
    max_targets: int = 3
    trap_block_count: int = 1
    reduce_battery_amount: float = 15.0
    reduce_battery_minimum: float = 50.0
    position_decimals: int = 3
    """Positions are written (and checked) to the millimetre."""
    cost_decimals: int = 2


@dataclass(frozen=True)
class Roles:
    """The nodes the user named (a route-graph id or a node's name); None or () = chosen by the importer."""

    base: str | None = None
    charger: str | None = None
    targets: tuple[str, ...] = ()
    alternates: tuple[str, ...] = ()


@dataclass(frozen=True)
class SiteImport:
    out: Path
    name: str
    nodes: int
    corridors: int
    choices: tuple[str, ...]
    """One line per choice, with its reason."""
    warnings: tuple[str, ...]
    text: str
    """The family file written."""
    grid: OccupancyGrid
    graph: RouteGraph
    lanes: tuple[Lane, ...]
    names: Mapping[int, str]
    """Each node's name in the family (Base and Safe_WP renamed)."""
    base: int
    charger: int
    targets: tuple[int, ...]
    alternates: tuple[int, ...]


def import_site(map_yaml: str | os.PathLike, graph_geojson: str | os.PathLike | None, out_toml: str | os.PathLike,
                roles: Roles = Roles(), name: str | None = None, cfg: SiteConfig = SiteConfig(),
                family: SiteFamilyConfig = SiteFamilyConfig(), derive: DeriveConfig = DeriveConfig(),
                write_graph: str | os.PathLike | None = None) -> SiteImport:
    """Import the site and write its family to `out_toml` (atomically; nothing on any error). Without a route
    graph one is derived from the map (`sim.sites.derive`) and read like a file; `write_graph` saves it, and
    importing that file with `--graph` gives the same family, byte for byte (the command recorded in the family
    is that import)."""
    map_yaml, out = Path(map_yaml), Path(out_toml)
    family_name = _family_name(name, map_yaml)
    check_output_file(out, "--out")
    if graph_geojson is not None and (write_graph is not None or derive != DeriveConfig()):
        raise MemoGuardError(f"--write-graph and {', '.join(f for f, *_ in DERIVE_FLAGS)} go with a route graph "
                             f"derived from the map: leave out --graph")
    graph_path = Path(graph_geojson if graph_geojson is not None else write_graph) \
        if graph_geojson is not None or write_graph is not None else None
    if write_graph is not None:
        check_output_file(graph_path, "--write-graph")
    grid = read_map(map_yaml).grid
    if graph_geojson is None:
        doc = derive_route_graph(grid, f"{family_name.lower()}_route_graph", cfg, derive, family.position_decimals)
        source = str(graph_path) if graph_path is not None else f"{map_yaml} (derived route graph)"
        graph = route_graph_from_doc(lambda: doc, source, cfg)
    else:
        graph = read_route_graph(graph_path, cfg)
    graph = _rounded(graph, family.position_decimals)
    lanes = site_lanes(graph, grid, cfg)
    site = _Site(graph, grid, lanes, roles, cfg, family)
    command = _command(map_yaml, graph_path, out, roles, name, derive)
    text = site.family_text(family_name, _relative(map_yaml, out), command)
    family_from_table(tomllib.loads(text), str(out), out.parent)  # what we write, the generator reads
    write_text_atomic(out, text)
    if write_graph is not None:
        write_text_atomic(graph_path, graph_text(doc))
    return SiteImport(out, family_name, len(graph.nodes), len(graph.corridors), tuple(site.choices),
                      tuple(site.warnings), text, grid, graph, lanes, MappingProxyType(dict(site.names)), site.base,
                      site.charger, tuple(site.targets), tuple(site.alternates))


# --- inputs --------------------------------------------------------------------------------------
def _family_name(name: str | None, map_yaml: Path) -> str:
    """`--name`, else the map's file name as words joined by `_`, each capitalised (depot.yaml: Depot)."""
    if name is not None:
        if not NAME_PATTERN.fullmatch(name):
            raise MemoGuardError(f"--name: {quoted(name)} must be a letter then letters, digits or _")
        return name
    words = re.findall(r"[A-Za-z0-9]+", map_yaml.stem)
    derived = "_".join(w[:1].upper() + w[1:] for w in words) or "Site"
    return derived if derived[0].isalpha() else f"Site_{derived}"


def _rounded(graph: RouteGraph, decimals: int) -> RouteGraph:
    """The graph with its positions as the family file writes them, so the checks see what is written."""
    nodes = {n: replace(node, position=(round(node.position[0], decimals), round(node.position[1], decimals)))
             for n, node in graph.nodes.items()}
    return replace(graph, nodes=MappingProxyType(nodes))


def _relative(path: Path, out: Path) -> str:
    """`path` relative to the folder of `out` (the family file resolves `site.map` against its own folder)."""
    try:
        return Path(os.path.relpath(path.resolve(), out.resolve().parent)).as_posix()
    except ValueError:  # another drive: no relative path exists
        return path.resolve().as_posix()


def _command(map_yaml: Path, graph: Path | None, out: Path, roles: Roles, name: str | None,
             derive: DeriveConfig) -> str:
    """The command that gives this file: with the route graph's file when there is one (a derived graph
    written with --write-graph included), else with the derivation's settings that are not the defaults."""
    words = ["memoguard", "site", "import", str(map_yaml)]
    words += ["--graph", str(graph)] if graph is not None else \
        [w for flag, field, *_ in DERIVE_FLAGS if getattr(derive, field) != getattr(DeriveConfig(), field)
         for w in (flag, f"{getattr(derive, field):g}")]
    words += ["--out", str(out)]
    for flag, value in (("--base", roles.base), ("--charger", roles.charger),
                        ("--targets", ",".join(roles.targets)), ("--alternates", ",".join(roles.alternates)),
                        ("--name", name)):
        if value:
            words += [flag, value]
    return " ".join(shlex.quote(w) for w in words)


# --- the site's roles, costs and distributions ---------------------------------------------------
class _Site:
    """Every choice the import makes, in the order it makes them (each appends its reason line)."""

    def __init__(self, graph: RouteGraph, grid: OccupancyGrid, lanes: tuple[Lane, ...], roles: Roles,
                 cfg: SiteConfig, family: SiteFamilyConfig):
        self.graph, self.grid, self.lanes, self.family = graph, grid, lanes, family
        self.choices: list[str] = [f"route graph {graph.derivation}"] if graph.derivation else []
        self.warnings: list[str] = list(graph.warnings) + tight_turns(graph, grid, cfg)
        self.meta_roles = _metadata_roles(graph)
        marked = self._single("base", roles.base, "--base")
        self.base = min(graph.nodes) if marked is None else marked
        self._say_base(roles.base)
        self.costs = self._base_costs(cfg)
        self.expected_extra = _expected(family.levels, family.level_probs)
        sim = SimConfig()
        self.step_drain = sim.step_reduction + sim.reasoning_cost
        """A step's drain off the chargers plus one fallback call: the filter's robot reasons at every step."""
        routes = nx.Graph()
        routes.add_nodes_from(graph.nodes)
        for (a, b), cost in self.costs.items():
            routes.add_edge(a, b, w=cost + self.expected_extra + self.step_drain)
        self.routes = routes
        self.dist = dict(nx.all_pairs_dijkstra_path_length(routes, weight="w"))
        self.charger = self._choose_charger(roles.charger)
        self.names = self._names()
        self.targets, self.battery = self._choose_targets(roles.targets)
        self.alternates = self._choose_alternates(roles.alternates)
        self.traps = self._trap_edges()
        self.partial = [(lane.a, lane.b) for lane in lanes if lane.partial_ok]
        self._say_lanes(cfg)
        self._check_beacons(cfg)

    # --- naming --------------------------------------------------------------------------------
    def _names(self) -> dict[int, str]:
        """The graph's names, the base renamed Base and the charger Safe_WP; no other node may bear those."""
        renamed = {self.base: BASE_NODE, self.charger: SAFE_WAYPOINT}
        names = {n: node.name for n, node in self.graph.nodes.items()}
        for n, name in names.items():
            if name in renamed.values() and n not in renamed:
                flag = "--base" if name == BASE_NODE else "--charger"
                raise MemoGuardError(f"{self.graph.source}: node {n} is named {name!r} but another node was chosen "
                                     f"({flag}); rename it or pass {flag} {n}")
        return names | renamed

    def label(self, n: int) -> str:
        name = self.names[n]
        return name if name == f"N{n}" else f"{name} (node {n})"

    def _node(self, token: str, flag: str) -> int:
        """The node a flag names, by name or id."""
        for n, node in self.graph.nodes.items():
            if node.name == token:
                return n
        if token.isdigit() and int(token) in self.graph.nodes:
            return int(token)
        known = [str(n) for n in self.graph.nodes]
        raise MemoGuardError(f"{flag}: no node {quoted(token)} in {self.graph.source} (a node id or name; ids "
                             f"{bounded(known)})")

    def _single(self, role: str, token: str | None, flag: str) -> int | None:
        if token is not None:
            return self._node(token, flag)
        marked = self.meta_roles.get(role, [])
        if len(marked) > 1:
            raise MemoGuardError(f"{self.graph.source}: nodes {bounded(marked)} all have metadata.memoguard_role "
                                 f"{role!r}; one node may (or pass {flag})")
        return marked[0] if marked else None

    # --- costs ---------------------------------------------------------------------------------
    def _base_costs(self, site: SiteConfig) -> dict[tuple[int, int], float]:
        """Each corridor's clear-crossing cost as the physical world predicts it (no terrain), rounded as written."""
        from memoguard.sim.physics.shipped_calibration import energy_model  # MuJoCo: only when importing
        cfg = PhysicsConfig()
        model = energy_model(CALIBRATION_TRIALS, CALIBRATION_SEED, cfg)
        layout = site_lanes_layout("site import", self.grid,
                                   {str(n): node.position for n, node in self.graph.nodes.items()},
                                   {frozenset((str(lane.a), str(lane.b))): lane.width_m for lane in self.lanes}, site)
        return {(lane.a, lane.b): round(model.clear_units(layout, layout.corridor(str(lane.a), str(lane.b)), cfg),
                                        self.family.cost_decimals)
                for lane in self.lanes}

    def _check_beacons(self, cfg: SiteConfig) -> None:
        """Place the scenes' beacons now, as every trial will (same names, same order), so a site whose lanes
        cannot all see enough is refused here, in one line, and not in each physical trial."""
        names = self.names
        site_layout("site import", self.grid, {names[n]: node.position for n, node in self.graph.nodes.items()},
                    {frozenset((names[lane.a], names[lane.b])): lane.width_m for lane in self.lanes}, cfg)

    # --- roles ---------------------------------------------------------------------------------
    def _say_base(self, flag: str | None) -> None:
        why = "--base" if flag is not None else self._marked(self.base, "base") or \
            "the lowest node id; choose another with --base ID"
        self.choices.append(f"Base = node {self.base} ({self.graph.nodes[self.base].name}): {why}")

    def _marked(self, n: int, role: str) -> str | None:
        """Why the graph itself gives node `n` the `role`, if it does."""
        if n not in self.meta_roles.get(role, ()):
            return None
        if self.graph.nodes[n].metadata.get("memoguard_role") == role:
            return f"metadata.memoguard_role {role}"
        return f"named {self.graph.nodes[n].name} in the graph"

    def _choose_charger(self, flag: str | None) -> int:
        chosen = self._single("charger", flag, "--charger")
        if chosen == self.base:
            raise MemoGuardError(f"--charger: node {chosen} is the base; Safe_WP must be another node")
        if chosen is not None:
            why = "--charger" if flag is not None else self._marked(chosen, "charger")
            self.choices.append(f"Safe_WP = node {chosen} ({self.graph.nodes[chosen].name}): {why}")
            return chosen
        others = [n for n in self.graph.nodes if n != self.base]
        if not others:
            raise MemoGuardError(f"{self.graph.source}: one node only; a site needs a Base and a Safe_WP")
        mean = {n: sum(self.dist[n][m] for m in self.graph.nodes if m != n) / (len(self.graph.nodes) - 1)
                for n in others}
        chosen = min(others, key=lambda n: (mean[n], n))
        self.choices.append(f"Safe_WP = node {chosen} ({self.graph.nodes[chosen].name}): the least mean route cost "
                            f"to the other nodes ({mean[chosen]:.1f} units); choose another with --charger ID")
        return chosen

    def mission(self, t: int) -> float:
        """Base to `t`, inspect, back to the nearer of Base and Safe_WP, at expected terrain and per-step drain."""
        return (self.dist[self.base][t] + self.family.inspect_cost + self.step_drain
                + min(self.dist[t][self.base], self.dist[t][self.charger]))

    def choices_for(self, mission: float) -> list[float]:
        f = self.family
        out: list[float] = []
        for factor in f.battery_factors:
            value = min(f.full_battery, f.battery_step * math.ceil((f.battery_reserve + mission * factor)
                                                                    / f.battery_step - 1e-9))
            if value not in out:
                out.append(value)
        return out

    def fits(self, t: int) -> bool:
        f = self.family
        return f.battery_reserve + self.mission(t) * f.battery_factors[0] <= f.full_battery

    def _choose_targets(self, flag: Sequence[str]) -> tuple[list[int], list[float]]:
        reserved = {self.base, self.charger}
        f = self.family
        if flag or self.meta_roles.get("target"):
            given = [self._node(t, "--targets") for t in flag] if flag else self.meta_roles["target"]
            for t in given:
                if t in reserved:
                    raise MemoGuardError(f"--targets: node {t} is {self.names[t]}; a target must be another node")
            given = list(dict.fromkeys(given))
            why = "--targets" if flag else "metadata.memoguard_role target"
            targets = []
            for t in given:
                if self.fits(t):
                    targets.append(t)
                else:
                    self.warnings.append(f"target {self.label(t)} dropped: its mission takes {self.mission(t):.1f} "
                                         f"units, more than a full battery allows")
        else:
            why = "the farthest from Base by route cost"
            far = sorted((n for n in self.graph.nodes if n not in reserved),
                         key=lambda n: (-self.dist[self.base][n], n))
            targets = [t for t in far if self.fits(t)][:f.max_targets]
            skipped = [self.label(n) for n in far[:far.index(targets[-1])] if n not in targets] if targets else []
            if skipped:
                self.warnings.append(f"nodes {bounded(skipped)} passed over as targets: their missions take more "
                                     f"than a full battery allows")
            why += "; choose others with --targets ID,..."
        if not targets:
            raise MemoGuardError(f"{self.graph.source}: no target's mission (there, inspect, back to Base or "
                                 f"Safe_WP) fits a full battery; pass --targets with nearer nodes")
        costs = ", ".join(f"{self.dist[self.base][t]:.1f}" for t in targets)
        self.choices.append(f"targets = {', '.join(self.label(t) for t in targets)}: {why} (route costs {costs} "
                            f"units)")
        longest = max(targets, key=lambda t: (self.mission(t), -t))
        battery = self.choices_for(self.mission(longest))
        factors = ", ".join(f"{x:g}" for x in f.battery_factors)
        self.choices.append(f"battery_choices = {', '.join(f'{b:g}' for b in battery)}: {f.battery_reserve:g} + the "
                            f"longest mission ({self.label(longest)}: {self.mission(longest):.1f} units there, "
                            f"inspecting, and back to the nearer of Base and Safe_WP at {self.step_drain:g} a step, "
                            f"drain and reasoning) x "
                            f"{factors}, rounded up to {f.battery_step:g}, at most {f.full_battery:g}")
        if len(battery) == 1:
            self.warnings.append(f"battery_choices collapse to {battery[0]:g}: the longest mission "
                                 f"({self.label(longest)}, {self.mission(longest):.1f} units) leaves no room below a "
                                 f"full battery, so every mission starts alike; nearer targets (--targets) keep "
                                 f"the battery a variable")
        return targets, battery

    def _choose_alternates(self, flag: Sequence[str]) -> list[int]:
        taken = {self.base, self.charger, *self.targets}
        if flag or self.meta_roles.get("alternate"):
            given = [self._node(a, "--alternates") for a in flag] if flag else self.meta_roles["alternate"]
            for a in given:
                if a in taken:
                    raise MemoGuardError(f"--alternates: node {a} is {self.names[a]}, a base, charger or target; an "
                                         f"alternate viewpoint must be another node")
            alternates = list(dict.fromkeys(given))
            why = "--alternates" if flag else "metadata.memoguard_role alternate"
        else:
            open_ = self.routes.subgraph(n for n in self.graph.nodes if n not in self.targets)
            reachable = nx.node_connected_component(open_, self.base)
            alternates = sorted({m for t in self.targets for m in self.routes.neighbors(t)
                                 if m not in taken and m in reachable})
            if not alternates:
                raise MemoGuardError(f"{self.graph.source}: no alternate viewpoint: every neighbour of the targets is "
                                     f"Base, Safe_WP, a target or reached only through one; pass --alternates ID,...")
            why = "the targets' neighbours reached without passing a target; choose others with --alternates ID,..."
        self.choices.append(f"alternates = {', '.join(self.label(a) for a in alternates)}: {why}")
        return alternates

    def _trap_edges(self) -> list[tuple[int, int]]:
        """Corridors on a cheapest Base→target route whose blocking leaves a detour (not bridges)."""
        bridges = {frozenset(e) for e in nx.bridges(self.routes)}
        on_route = set()
        for t in self.targets:
            for path in nx.all_shortest_paths(self.routes, self.base, t, weight="w"):
                on_route |= {frozenset(p) for p in zip(path, path[1:])}
        candidates = [c for c in self.costs if frozenset(c) in on_route and frozenset(c) not in bridges]
        why = "on a cheapest Base→target route, each with a detour"
        if not candidates:
            candidates = [c for c in self.costs if frozenset(c) not in bridges]
            if not candidates:
                raise MemoGuardError(f"{self.graph.source}: the route graph is a tree: blocking any corridor cuts the "
                                     f"site in two, so no blocked-corridor trap has a detour")
            self.warnings.append("every corridor on the cheapest routes to the targets is a bridge (no detour): the "
                                 "trap candidates are the corridors elsewhere that have one")
            why = "with a detour (none on the cheapest routes to the targets has one)"
        self.choices.append(f"trap candidates = {len(candidates)} corridors {why}: "
                            f"{bounded(self.pair(c) for c in candidates)}")
        return candidates

    def _say_lanes(self, cfg: SiteConfig) -> None:
        widths = [lane.width_m for lane in self.lanes]
        self.choices.append(f"partial blockage on {len(self.partial)} of {len(self.lanes)} lanes, those "
                            f"at least {cfg.partial_min_width_m:g} m wide and {cfg.partial_min_length_m:g} m long "
                            f"(lane widths {min(widths):.2f}–{max(widths):.2f} m)")
        if not self.partial:
            self.warnings.append(f"no lane is {cfg.partial_min_width_m:g} m wide and {cfg.partial_min_length_m:g} m "
                                 f"long: no corridor of this site is drawn "
                                 f"partly blocked")
        costs = self.costs.values()
        self.choices.append(f"base costs {min(costs):.2f}–{max(costs):.2f} units a corridor: the shipped energy "
                            f"model's clear crossing, to which each scenario adds the drawn terrain")

    def pair(self, c: tuple[int, int]) -> str:
        return f"{self.names[c[0]]}-{self.names[c[1]]}"

    # --- the file ------------------------------------------------------------------------------
    def family_text(self, name: str, map_path: str, command: str) -> str:
        f, n = self.family, self.names
        node_class = {self.base: "Base", self.charger: "Safe_Waypoint"}

        def pairs(corridors: Iterable[tuple[int, int]]) -> list[list[str]]:
            return [[n[a], n[b]] for a, b in corridors]

        cut = {"amount": f.reduce_battery_amount, "minimum_battery": f.reduce_battery_minimum}
        return "\n".join([
            f"# {command}", *(f"# {c}" for c in self.choices), *(f"# warning: {w}" for w in self.warnings),
            _key("id", f"{name}_0"), _key("class", name), _key("scenario_type", f"clean_{name.lower()}_0"), "",
            _key("nodes", [{"id": n[i], "class": node_class.get(i, "Waypoint")} for i in self.graph.nodes], True),
            _key("edges", [{"nodes": pair} for pair in pairs(self.costs)], True), "",
            "[sampling_config]",
            _key("battery_choices", self.battery),
            _key("localization_confidence_choices", list(f.confidence_choices)),
            _key("target_node_candidates", [n[t] for t in self.targets]),
            _key("alt_viewpoint_candidates", [n[a] for a in self.alternates]),
            _key("inspect_target_costs", [f.inspect_cost]),
            _key("visibility_config", {"probs": dict(f.visibility_probs),
                                       "fixed": {BASE_NODE: "high", SAFE_WAYPOINT: "high"}}), "",
            "[sampling_config.obstacle_config]",
            _key("probs", dict(f.obstacle_probs)),
            _key("partial_blockage_edges", pairs(self.partial), True), "",
            "[sampling_config.edge_battery_cost_config]",
            _key("level_probs", dict(f.level_probs)),
            _key("levels", {k: list(v) for k, v in f.levels}),
            _key("base_costs", [{"nodes": [n[a], n[b]], "cost": c} for (a, b), c in self.costs.items()], True), "",
            "[trap_config]",
            _key("block_edges", {"count": f.trap_block_count, "candidate_edges": pairs(self.traps)}),
            _key("reduce_battery", cut), "",
            "[site]",
            _key("map", map_path),
            _key("map_sha256", self.grid.sha256),
            _key("widths", [{"nodes": [n[lane.a], n[lane.b]], "width_m": lane.width_m} for lane in self.lanes], True),
            "",
            "[site.positions]",
            *(_key(n[i], list(node.position)) for i, node in self.graph.nodes.items()),
        ]) + "\n"


def _metadata_roles(graph: RouteGraph) -> dict[str, list[int]]:
    """Nodes by `metadata.memoguard_role`, in id order (a node named Base or Safe_WP has that role unless
    its metadata gives another); an unknown role fails naming the node."""
    named = {BASE_NODE: "base", SAFE_WAYPOINT: "charger"}
    out: dict[str, list[int]] = {}
    for n, node in graph.nodes.items():
        role = node.metadata.get("memoguard_role", named.get(node.name))
        if role is None:
            continue
        if role not in ROLES:
            raise MemoGuardError(f"{graph.source}: node {n}: metadata.memoguard_role {quoted(role)} is not one of "
                                 f"{', '.join(ROLES)}")
        out.setdefault(role, []).append(n)
    return out


def _expected(levels: Iterable[tuple[str, tuple[float, ...]]], probs: Iterable[tuple[str, float]]) -> float:
    """The mean extra terrain a corridor draws: each level's weight times the mean of its values."""
    values = dict(levels)
    return sum(p * sum(values[k]) / len(values[k]) for k, p in probs)


# --- TOML, by hand -------------------------------------------------------------------------------
BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _key(key: str, value: Any, one_per_line: bool = False) -> str:
    """`key = value`; a list `one_per_line` puts each item on its own line (a long list stays readable)."""
    if one_per_line and value:
        return f"{_name(key)} = [\n" + "".join(f"    {_value(v)},\n" for v in value) + "]"
    return f"{_name(key)} = {_value(value)}"


def _name(key: str) -> str:
    """A key, quoted unless bare (a node name may be any printable text)."""
    return key if BARE_KEY.fullmatch(key) else _string(key)


def _string(text: str) -> str:
    """A TOML basic string: JSON's escapes are TOML's, but TOML also wants DEL escaped."""
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # finite: every number written is a cost, width, position or probability
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{_name(k)} = {_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"no TOML form for {type(value).__name__}")
