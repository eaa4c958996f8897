"""The options several commands share, defined once (seed, profile, world, the fallback and Ollama flags,
workers, bootstrap, --audit-replays, --guard, --learn-online), their value parsers, and the checks commands
make of them.
Only light modules load here: `memoguard --help` must not pay for numpy or the physical stack."""

from __future__ import annotations

import argparse
import os
import sys
from typing import TYPE_CHECKING, Callable, Sequence

from memoguard.config import BOOTSTRAP, AuditConfig
from memoguard.errors import MemoGuardError

if TYPE_CHECKING:
    from memoguard.sim.eval.paired import WorldRun
    from memoguard.sim.eval.runspec import RunSpec

DEFAULT_SEED = 0
WORKERS_HELP = "worker processes, at most one per trial (default %(default)s)"
WORLD_HELP = "graph or physical (default %(default)s)"


# --- value parsers -------------------------------------------------------------------------------
def whole_number(name: str, least: int) -> Callable[[str], int]:
    """A whole number ≥ `least`."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a whole number, got {text!r}") from None
        if value < least:
            raise argparse.ArgumentTypeError(f"{name} must be >= {least}, got {value}")
        return value
    return parse


def positive_int(name: str) -> Callable[[str], int]:
    return whole_number(name, 1)


def count(name: str) -> Callable[[str], int]:
    """A whole number ≥ 0 (0: none)."""
    return whole_number(name, 0)


def seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--fallback-timeout must be a number of seconds, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"--fallback-timeout must be > 0, got {value}")
    return value


def rate(name: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not 0 < value < 1:
            raise argparse.ArgumentTypeError(f"{name} must lie in (0, 1), got {value}")
        return value
    return parse


# --- shared options ------------------------------------------------------------------------------
def add_seed(p: argparse.ArgumentParser, help: str = "base seed (default %(default)s)") -> None:
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help=help)


def add_common(p: argparse.ArgumentParser, world: bool = True, world_help: str = WORLD_HELP) -> None:
    add_seed(p)
    p.add_argument("--profile", default="default",
                   help="behaviour profile: default (the paper's defects fixed) or paper (reference semantics) "
                        "(default %(default)s)")
    if world:
        p.add_argument("--world", default="graph", help=world_help)
        p.add_argument("--world-config", default=None, metavar="FILE",
                       help="TOML (or .json) settings of the world, over its defaults: for the physical world "
                            "tables [physics], [localization], [step] of sim/worlds/settings.py; for the graph world "
                            "GraphWorldConfig's fields or a `memoguard calibrate-graph` file (default: none)")


def add_fallback(p: argparse.ArgumentParser) -> None:
    from memoguard.fallback.ollama import OllamaConfig  # the one definition of the Ollama defaults
    p.add_argument("--fallback", default="planner", help="fallback reasoner: planner or ollama (default %(default)s)")
    p.add_argument("--ollama-url", default=OllamaConfig.url, help="Ollama server, with --fallback ollama "
                                                                  "(default %(default)s)")
    p.add_argument("--ollama-model", default=OllamaConfig.model, help="Ollama model, with --fallback ollama "
                                                                      "(default %(default)s)")
    p.add_argument("--fallback-timeout", type=seconds, default=OllamaConfig.read_timeout_s,
                   help="LLM read timeout in seconds; must cover a cold model load (default %(default)s)")


def add_workers(p: argparse.ArgumentParser, default: int = 1, help: str = WORKERS_HELP) -> None:
    p.add_argument("--workers", type=positive_int("--workers"), default=default, help=help)


def add_bootstrap(p: argparse.ArgumentParser, help: str) -> None:
    p.add_argument("--bootstrap", type=positive_int("--bootstrap"), default=BOOTSTRAP, help=help)


def add_family(p: argparse.ArgumentParser, help: str) -> None:
    p.add_argument("--family", action="append", metavar="FILE", help=help)


def add_audit_replays(p: argparse.ArgumentParser, sweep_setting: bool = False) -> None:
    """`--audit-replays N`; as a `sweep_setting` (check) it defaults to what the sweep recorded."""
    default = AuditConfig.false_reject_samples
    p.add_argument("--audit-replays", type=count("--audit-replays"), default=None if sweep_setting else default,
                   metavar="N", help="rejected memories the physical audit replays counterfactually to estimate false "
                                     "rejects, one trial each; 0 for none (default "
                                     + (f"the sweep's, {default} for a new one)" if sweep_setting else "%(default)s)"))


def add_guard_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--guard", default=None, metavar="GUARD.json",
                   help="MemoGuard+'s calibrated acceptance threshold (`memoguard memory calibrate-guard`) "
                        "(default: none, the contracts alone)")


def add_online_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--learn-online", default=None, metavar="BANK_OUT",
                   help="learn reuse outcomes trial by trial (one memory policy, in trial-key order, one "
                        "process) and write the learned bank here (default: no online learning)")


# --- checks --------------------------------------------------------------------------------------
def run_spec(args: argparse.Namespace, bank: str | None = None, run: WorldRun | None = None) -> RunSpec:
    """The checked RunSpec of a command's options; `run` (one world of a paired eval) names the world and
    its settings file instead of --world and --world-config."""
    from memoguard.sim.eval.run_options import RunOptions, run_spec as checked
    from memoguard.sim.eval.runspec import FallbackSpec
    fallback = (FallbackSpec(args.fallback, args.ollama_url, args.ollama_model, args.fallback_timeout)
                if hasattr(args, "fallback") else FallbackSpec())
    world = run.world if run else getattr(args, "world", "graph")
    world_config = run.world_config if run else getattr(args, "world_config", None)
    return checked(RunOptions(profile=args.profile, world=world, world_config=world_config, bank=bank,
                              fallback=fallback, guard=getattr(args, "guard", None)))


def policies(flag: str, text: str) -> tuple[str, ...]:
    from memoguard.policies import policy_names
    from memoguard.sim.eval.run_options import flagged
    return flagged(flag, lambda: policy_names(text))


def warn_workers(workers: int) -> None:
    cpus = os.cpu_count() or 1
    if workers > cpus:
        print(f"memoguard: warning: --workers {workers} is more than the {cpus} CPUs here: workers will share CPUs "
              "(and never outnumber the trials to run)", file=sys.stderr)


def warn_local_workers(args: argparse.Namespace) -> None:
    """Warn about --workers where they are processes here (not tasks on a Ray cluster)."""
    if args.backend == "local" or args.ray_address is None:
        warn_workers(args.workers)


def needs_bank(names: Sequence[str], bank: str | None) -> None:
    from memoguard.policies import uses_memory
    missing = [p for p in names if uses_memory(p)]  # registered plug-ins included
    if missing and bank is None:
        raise MemoGuardError(f"policy {', '.join(missing)} needs a memory bank: pass --memory BANK "
                             "(build one with `memoguard memory build`)")


def non_negative(flag: str, value: int) -> None:
    if value < 0:
        raise MemoGuardError(f"{flag}: must be >= 0, got {value}")
