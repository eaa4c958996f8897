"""The World interface and the registry of worlds.

A world executes supervisory commands: `reset(scenario, seed)` starts a trial and returns the robot's
state, `graph()` is the induced topological graph the supervisor decides on, and
`step(command, charge)` executes one command (with the fallback call that produced it, if any) and
returns a `StepOutcome`. The world owns its state; it reports what happened and lets
`memoguard.step.conclude` do the graph-level accounting, so every world means the same by a step.
Worlds never see policies. Worlds are registered with a `WorldSpec` (as Gymnasium's `EnvSpec`):
name, entry point (imported on first use, so MuJoCo loads only where needed), default config and
step limit; plug-ins register through the entry-point group `memoguard.worlds`.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Protocol

from memoguard.actions import Command
from memoguard.config import Profile, SimConfig
from memoguard.errors import MemoGuardError
from memoguard.graph import TopoGraph
from memoguard.jsonfile import read_table
from memoguard.overrides import with_overrides
from memoguard.registry import Registry
from memoguard.state import RobotState
from memoguard.step import FallbackCharge, StepOutcome
from memoguard.sim.scenarios.scenario import Scenario
from memoguard.sim.worlds.settings import GraphWorldConfig, PhysicalWorldConfig


class World(Protocol):
    name: str
    max_steps: int

    def reset(self, scenario: Scenario, seed: int) -> RobotState: ...

    def graph(self) -> TopoGraph: ...

    def step(self, command: Command, charge: FallbackCharge | None) -> StepOutcome: ...


@dataclass(frozen=True)
class WorldSpec:
    name: str
    entry_point: str
    """`module:Class`, called as Class(sim_config, profile, world_config, max_steps)."""
    config_type: Callable[[], Any] | None = None
    """The world's own config dataclass (None: the world has no settings beyond SimConfig)."""
    max_steps: int | None = None
    """Step limit of a trial; None: the paper's `SimConfig.max_steps`."""
    measured: bool = False
    """Realized costs are measured, not the model's own prediction: sweeps write the contract audit."""
    costly_setup: bool = False
    """Building the world is expensive (e.g. calibration): the driver builds one before workers start."""
    description: str = ""
    config_loader: str | None = None
    """`module:function(table, where)` turning a settings file's table into the world's config, imported on
    use (None: the table's values over the defaults, `memoguard.overrides.with_overrides`)."""

    implicit_defaults: bool = False
    """The world's defaults are the run's `SimConfig` (the graph world: the paper's constants): default_config()
    is None and the world derives its settings from the SimConfig it is built with, so a run without
    settings keeps its identity (the manifest's world_config hash); `config_type()` is what a settings file
    applies over."""

    def default_config(self) -> Any:
        return None if self.config_type is None or self.implicit_defaults else self.config_type()


WORLDS: Registry[WorldSpec] = Registry("world")


def register_world(spec: WorldSpec) -> WorldSpec:
    return WORLDS.register(spec.name, spec)


register_world(WorldSpec("graph", "memoguard.sim.worlds.graph_world:GraphWorld", GraphWorldConfig,
                         config_loader="memoguard.sim.worlds.graph_params:load_graph_world_config",
                         implicit_defaults=True,
                         description="the paper's stochastic topological world"))
register_world(WorldSpec("physical", "memoguard.sim.worlds.physical_world:PhysicalWorld", PhysicalWorldConfig,
                         measured=True, costly_setup=True,
                         description="MuJoCo: differential-drive robot, motor-energy battery, EKF"))


def world_spec(name: str) -> WorldSpec:
    return WORLDS.get(name)


def make_world(name: str, config: SimConfig, profile: Profile, world_config: Any = None) -> World:
    spec = world_spec(name)
    module, _, attr = spec.entry_point.partition(":")
    cls = getattr(importlib.import_module(module), attr)
    settings = spec.default_config() if world_config is None else world_config
    return cls(config, profile, settings, spec.max_steps if spec.max_steps is not None else config.max_steps)


def load_world_config(name: str, path: str | Path) -> Any:
    """A world's config with the settings of a `.toml` (or JSON) file applied over its defaults."""
    spec = world_spec(name)
    if spec.config_type is None:
        raise MemoGuardError(f"world {name!r} has no settings to configure")
    table = read_table(path, "world config")
    if spec.config_loader is not None:
        module, _, attr = spec.config_loader.partition(":")
        return getattr(importlib.import_module(module), attr)(table, Path(path).name)
    return with_overrides(spec.config_type(), table, Path(path).name)
