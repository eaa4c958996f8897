"""The layout of a paired evaluation: the same trials in several worlds, each into out/<world>/, then each
later world compared with the first. Decided before any trial runs, including which world a --world-config
file configures."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from memoguard.errors import MemoGuardError
from memoguard.sim.eval.run_options import flagged


@dataclass(frozen=True)
class WorldRun:
    """One world's evaluation: its output folder, settings file and recordings folder (None: none)."""

    world: str
    out: str
    world_config: str | None = None
    rrd_dir: str | None = None


@dataclass(frozen=True)
class Comparison:
    """The paired comparison of two worlds' runs, written to `<stem>.md` and `<stem>.json`."""

    a: WorldRun
    b: WorldRun
    stem: str


def eval_worlds(text: str) -> tuple[str, ...]:
    """`--world`'s comma list: registered worlds, each once (one world: the ordinary, unpaired eval)."""
    from memoguard.sim.worlds.world import world_spec
    worlds = [w.strip() for w in text.split(",")]
    if any(not w for w in worlds):
        raise MemoGuardError(f"--world: an empty name in {text!r}")
    for w in worlds:
        flagged("--world", lambda w=w: world_spec(w))
    repeated = sorted({w for w in worlds if worlds.count(w) > 1})
    if repeated:
        raise MemoGuardError(f"--world: {', '.join(repeated)} given twice; a paired eval compares different worlds")
    return tuple(worlds)


def configured_world(worlds: Sequence[str], listed: str, world_config: str | None) -> str | None:
    """The one world of `worlds` (`listed` as --world gave them) whose settings the file holds (a
    graph-parameters file, [physics], …); None without a file."""
    if not world_config:
        return None
    from memoguard.sim.worlds.world import load_world_config, world_spec
    settable = [w for w in worlds if world_spec(w).config_type is not None]
    if not settable:
        raise MemoGuardError(f"--world-config: none of the worlds {listed} has settings to configure")
    if len(settable) == 1:
        return settable[0]
    refused = {}
    for w in settable:
        try:
            load_world_config(w, world_config)
        except MemoGuardError as err:
            refused[w] = str(err)
    taken = [w for w in settable if w not in refused]
    if not taken:
        raise MemoGuardError(f"--world-config: none of the worlds {listed} takes it ("
                             + "; ".join(f"{w}: {e}" for w, e in refused.items()) + ")")
    if len(taken) > 1:
        raise MemoGuardError(f"--world-config: ambiguous with --world {listed} ({', '.join(taken)} take "
                             "it); run each world on its own and `memoguard compare` the two folders")
    return taken[0]


def world_runs(worlds: Sequence[str], configured: str | None, world_config: str | None, out: Path,
               rrd_dir: str | None) -> tuple[WorldRun, ...]:
    """Each world into out/<world>/ (recordings into rrd_dir/<world>/), the settings file to `configured` only."""
    return tuple(WorldRun(w, str(out / w), world_config if w == configured else None,
                          str(Path(rrd_dir) / w) if rrd_dir else None) for w in worlds)


def comparisons(runs: Sequence[WorldRun]) -> tuple[Comparison, ...]:
    """Every later world against the first: `comparison`, or `comparison-<a>-<b>` beside more than one."""
    base = runs[0]
    return tuple(Comparison(base, r, "comparison" if len(runs) == 2 else f"comparison-{base.world}-{r.world}")
                 for r in runs[1:])
