"""Seeded fuzzing of the files people write by hand: claims files (`memoguard check`) and family files
(`memoguard scenarios generate --family`), mutated in keys, types, values and encodings, through the real
command line in-process. Whatever the input: no traceback, exit 0 or 2 (check's verdicts 1 and 3 too, on
a file that parses), and nothing written on exit 2.
"""

from __future__ import annotations

import copy
import json
import math
import random
import shutil
import tomllib
import traceback
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest

from memoguard.sim.scenarios.families import FAMILIES_DIR
from memoguard.viz.cli import main

from conftest import fixture_path

FAST_CASES = 200
FULL_CASES = 2000
VERDICT_EXITS = {"check": {0, 1, 2, 3}, "family": {0, 2}}
"""Exit codes a well-behaved command may give: check also reports failing (1) and inconclusive (3) claims."""

CLAIMS = {
    "scenarios": [str(fixture_path("golden_linear_corridor.json"))],
    "policies": ["always_reasoning", "oracle"],
    "worlds": ["graph"],
    "seed": 0,
    "trials": {"graph": 1},
    "claim": [{"name": "the oracle succeeds at least as often",
               "expr": "oracle.mission_success >= always_reasoning.mission_success"}],
}
FAMILY = tomllib.loads((FAMILIES_DIR / "linear_corridor.toml").read_text(encoding="utf-8"))

ODD_VALUES = (None, True, 0, -1, 1, 2 ** 70, 0.5, -0.0, 1e308, math.nan, math.inf, "", "x", "Base", "Safe_WP",
              "\u00e9\u2603", "a" * 5000, [], [None], ["Base"], ["Base", "Base"], [[1, 2]], {}, {"x": 1},
              {"high": 1.0}, "graph", "physical", "oracle.mission_success >= 0", "1 +", "__import__('os')")
ENCODINGS = ("utf-16", "latin-1", "utf-8-sig", "cp1252")


@dataclass(frozen=True)
class Outcome:
    kind: str
    case: int
    code: int | None
    crash: str | None
    source: bytes

    def cause(self) -> str:
        """The exception line and the innermost frame of the package: one per distinct crash."""
        lines = self.crash.strip().splitlines()
        frames = [line.strip() for line in lines if line.strip().startswith("File ") and "/tests/" not in line]
        return f"{lines[-1]} at {frames[-1] if frames else '?'}"


def _paths(doc, prefix=()):
    """Every (container, key) inside `doc`, so a mutation can reach any depth."""
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for key, value in items:
        yield doc, key, prefix + (key,)
        yield from _paths(value, prefix + (key,))


def _mutate(base: dict, rng: random.Random) -> dict:
    doc = copy.deepcopy(base)
    for _ in range(rng.choice((1, 1, 1, 2, 3))):
        places = list(_paths(doc))
        container, key, _ = rng.choice(places)
        action = rng.choice(("tweak", "tweak", "tweak", "delete", "replace", "replace", "rename", "add", "wrap"))
        if action == "tweak":
            container[key] = _tweak(container[key], rng)
        elif action == "delete":
            del container[key]
        elif action == "replace":
            container[key] = rng.choice(ODD_VALUES)
        elif action == "rename" and isinstance(container, dict):
            container[rng.choice(("colour", str(key).upper(), str(key) + "_", ""))] = container.pop(key)
        elif action == "add":
            target = rng.choice([c for c, _, _ in places if isinstance(c, (dict, list))] or [doc])
            if isinstance(target, dict):
                target[rng.choice(("extra", "nodes", "claim", "id", "trials"))] = rng.choice(ODD_VALUES)
            else:
                target.append(rng.choice(ODD_VALUES))
        else:
            container[key] = [container[key]]
    return doc


def _strings(doc) -> list[str]:
    if isinstance(doc, str):
        return [doc]
    values = doc.values() if isinstance(doc, dict) else doc if isinstance(doc, list) else ()
    return [s for v in values for s in _strings(v)]


NAMES = sorted(set(_strings(CLAIMS) + _strings(FAMILY)))
"""Strings of the seed files, so a tweak can put one name where another was (a plausible mistake)."""


def _tweak(value, rng: random.Random):
    """A same-type change: a near number, another of the seed files' names, a list one shorter or longer."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + rng.choice((-2, -1, 1, 10))
    if isinstance(value, float):
        return value * rng.choice((0.0, 0.5, 1.1, 2.0, -1.0))
    if isinstance(value, str):
        return rng.choice(NAMES)
    if isinstance(value, list) and value:
        return value[:-1] if rng.random() < 0.5 else value + [copy.deepcopy(rng.choice(value))]
    return value


def _encode(doc: dict, rng: random.Random) -> tuple[str, bytes]:
    """The document as JSON (any other suffix) or re-encoded, truncated or bit-flipped bytes."""
    text = json.dumps(doc, ensure_ascii=False)  # NaN and Infinity too: JSON readers must refuse them
    how = rng.choice(("json",) * 6 + ("encoding", "truncate", "flip"))
    if how == "encoding":
        return ".json", text.encode(rng.choice(ENCODINGS), errors="replace")
    raw = text.encode("utf-8")
    if how == "truncate":
        return ".json", raw[:rng.randrange(len(raw))]
    if how == "flip":
        data = bytearray(raw)
        for _ in range(rng.randint(1, 4)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        return ".json", bytes(data)
    return ".json", raw


def _run(argv: list[str], capsys) -> tuple[int | None, str | None]:
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse's own usage errors
        code = exit_.code if isinstance(exit_.code, int) else 2
    except BaseException:  # noqa: BLE001 - a traceback is what the test looks for
        capsys.readouterr()
        return None, traceback.format_exc()
    capsys.readouterr()
    return code, None


def _case(kind: str, case: int, root: Path, capsys) -> Outcome:
    rng = random.Random(f"{kind}-{case}")
    base = CLAIMS if kind == "check" else FAMILY
    suffix, raw = _encode(_mutate(base, rng), rng)
    folder = root / f"{kind}_{case}"
    folder.mkdir()
    source = folder / f"input{suffix}"
    source.write_bytes(raw)
    out = folder / "out"
    if kind == "check":
        argv = ["check", str(source), "--out", str(out), "--record-failed", "0", "--audit-replays", "0",
                "--bootstrap", "50"]
    else:
        argv = ["scenarios", "generate", "--family", str(source), "--out", str(out), "--per-family", "2",
                "--filter-trials", "1"]
    code, crash = _run(argv, capsys)
    if crash is None and code == 2:
        assert not out.exists(), (kind, case, raw[:300], sorted(p.name for p in out.rglob("*")))
    shutil.rmtree(folder)
    return Outcome(kind, case, code, crash, raw)


def _fuzz(cases: int, tmp_path: Path, capsys) -> None:
    outcomes = [_case(kind, i, tmp_path, capsys) for i in range(cases // 2) for kind in ("check", "family")]
    counts = Counter((o.kind, "crash" if o.crash else o.code) for o in outcomes)
    with capsys.disabled():
        print(f"\nfuzzed {len(outcomes)} inputs: " + ", ".join(f"{k} exit {c}: {n}" for (k, c), n in sorted(
            counts.items(), key=str)))
    crashes: dict[str, Outcome] = {}
    for o in outcomes:
        if o.crash:
            crashes.setdefault(o.cause(), o)
    assert not crashes, "\n".join(f"{o.kind} case {o.case}: {cause}\n    input: {o.source[:400]!r}"
                                   for cause, o in crashes.items())
    bad = [o for o in outcomes if o.crash is None and o.code not in VERDICT_EXITS[o.kind]]
    assert not bad, bad[:5]
    assert counts[("family", 2)] and counts[("check", 2)]



def test_mutated_claims_and_family_files_never_crash(tmp_path, capsys):
    _fuzz(FAST_CASES, tmp_path, capsys)


@pytest.mark.slow
def test_two_thousand_mutated_claims_and_family_files_never_crash(tmp_path, capsys):
    _fuzz(FULL_CASES, tmp_path, capsys)
