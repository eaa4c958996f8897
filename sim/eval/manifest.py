"""Run identity: which run an `eval` output folder belongs to, so a resume never mixes two runs.

`results.jsonl` keys name scenario × policy × trial × world × profile, not the seed, the bank or the
world's settings. The folder's `manifest.json` records everything else a trial's result depends on,
and the audit's settings where the world is audited (they decide what audit.json holds);
a resume must match it field by field (`RunMismatch` names the fields that differ), and a fresh start
over an old run (`force_new`) moves the old files aside into `replaced-<time>/` rather than delete them.
The manifest holds no time stamp: two folders of the same run have byte-identical summaries.
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Sequence

import memoguard
from memoguard.atomic import write_json_atomic
from memoguard.config import AuditConfig
from memoguard.errors import MemoGuardError, bounded
from memoguard.jsonfile import read_json
from memoguard.sim.eval.runspec import RunSpec

MANIFEST = "manifest.json"
MANIFEST_FORMAT = "memoguard.run"
RUN_FILES = ("results.jsonl", "summary.json", "table.md", "audit.json", MANIFEST)
"""What an eval writes into its folder: what `force_new` moves aside (anything else there is left alone)."""
HASH_CHARS = 16


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:HASH_CHARS]


def bank_hash(path: str | os.PathLike) -> str:
    try:
        return _digest(Path(path).read_bytes())
    except OSError as err:
        raise MemoGuardError(f"{path}: cannot read memory bank ({err.strerror or err})") from None


@dataclass(frozen=True)
class RunIdentity:
    """Everything besides the trial key that a trial's result depends on (the manifest's fields)."""

    seed: int
    profile: str
    world: str
    world_config: str
    """Hash of the world's settings (`RunSpec.world_config`, or the world's registered defaults)."""
    sim_config: str
    """Hash of the paper constants (`RunSpec.config`)."""
    bank: str | None
    """Hash of the memory bank file's bytes (None: no bank)."""
    fallback: str
    policies: tuple[str, ...]
    trials: int
    code_version: str
    audit: str | None = None
    """The audit's settings (`audit_settings`) in a world whose eval writes audit.json; None elsewhere."""

    def to_json(self) -> dict[str, Any]:
        return {"format": MANIFEST_FORMAT, **asdict(self), "policies": list(self.policies)}

    @classmethod
    def from_json(cls, data: Any, where: str) -> "RunIdentity":
        names = [f.name for f in fields(cls) if f.name != "audit"]  # absent from manifests older than it
        if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT or not all(n in data for n in names):
            raise MemoGuardError(f"{where}: not a memoguard run manifest")
        return cls(**{n: tuple(data[n]) if n == "policies" else data[n] for n in names}, audit=data.get("audit"))

    def differences(self, other: "RunIdentity") -> list[str]:
        """`field: old → new` for every field that differs (hashes shortened), in field order."""
        def show(v: Any) -> str:
            text = bounded(v) if isinstance(v, tuple) else str(v)
            return text if len(text) <= 40 else text[:40] + "…"
        return [f"{f.name} {show(getattr(self, f.name))} → {show(getattr(other, f.name))}"
                for f in fields(self) if getattr(self, f.name) != getattr(other, f.name)]


def audit_settings(config: AuditConfig) -> str:
    """The audit's settings as a manifest shows them (a mismatch names them: `--audit-replays`'s value first)."""
    return f"replays {config.false_reject_samples}, seed {config.false_reject_seed}, z {config.interval_z}"


def run_identity(spec: RunSpec, policies: Sequence[str], trials: int, seed: int,
                 audit_config: AuditConfig | None = None) -> RunIdentity:
    world_config = spec.world_spec.default_config() if spec.world_config is None else spec.world_config
    f = spec.fallback
    return RunIdentity(
        seed=seed, profile=spec.profile, world=spec.world, world_config=_digest(repr(world_config).encode()),
        sim_config=_digest(repr(spec.config).encode()),
        bank=None if spec.bank_path is None else bank_hash(spec.bank_path),
        fallback=f.kind if f.kind == "planner" else f"{f.kind}:{f.model}", policies=tuple(policies),
        trials=trials, code_version=memoguard.__version__,
        audit=audit_settings(audit_config or AuditConfig()) if spec.world_spec.measured else None)


class RunMismatch(MemoGuardError):
    """The output folder holds another run's trials; the message names what differs."""


def _move_aside(out: Path) -> Path:
    stamp = time.strftime("%Y%m%dT%H%M%S")
    aside, n = out / f"replaced-{stamp}", 1
    while aside.exists():
        n += 1
        aside = out / f"replaced-{stamp}-{n}"
    aside.mkdir()
    for name in RUN_FILES:
        if (out / name).exists():
            os.replace(out / name, aside / name)
    return aside


def open_run(out: Path, identity: RunIdentity, force_new: bool = False) -> Path | None:
    """Make `out` the folder of this run: new, resumed (same identity) or, with `force_new`, started over
    with the previous run's files moved aside (returns where they went; None when nothing was moved)."""
    out.mkdir(parents=True, exist_ok=True)
    manifest = out / MANIFEST
    results = out / "results.jsonl"
    moved = None
    if manifest.exists():
        previous = RunIdentity.from_json(read_json(manifest, "run manifest"), str(manifest))
        if previous != identity:
            if not force_new:
                raise RunMismatch(f"{out} holds the trials of another run ({'; '.join(previous.differences(identity))})")
            moved = _move_aside(out)
    elif results.exists() and results.stat().st_size > 0:
        if not force_new:
            raise RunMismatch(f"{out} holds trials without a run manifest (written before run manifests, or not "
                              f"an eval folder): which run they belong to is unknown")
        moved = _move_aside(out)
    if moved is not None or not manifest.exists():
        write_json_atomic(manifest, identity.to_json())
    return moved
