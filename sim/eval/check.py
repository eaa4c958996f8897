"""The `memoguard check` sweep and its judging: run a claims file's sweep in every world it names, judge
each claim, and choose and record the trials that bear on the claims (`viz.check` adds the reports).

The sweep is ordinary `eval` runs, one folder per world under `--out` (`DIR/<world>/results.jsonl`,
resumable: a rerun does no trial twice). `DIR/sweep.json` records what the sweep is (scenario files
and their contents, the bank, policies, worlds, trials, seed, profile, guard); a rerun that asks for
another sweep in the same folder is refused before any trial runs, so results are never silently
pooled. It also records the sweep's settings (`SweepSettings`: what it writes around its trials), so
a rerun that gives none resumes exactly and one that asks for others is refused, naming them. The
claims themselves may change between reruns: judging them is cheap and re-done every time.

After the sweep, the trials that bear on the claims are run again with a recorder (a trial is a
function of its seed; the re-run's metrics are checked against the sweep's): every trial in which a
memory a contract-validating policy accepted ended in a safety violation, and a seeded sample of
failed trials per policy and world. They land in `DIR/recordings/<world>/`. What writes a recording
is the caller's (`Recorders`), so the sweep needs no viewer.
"""

from __future__ import annotations

import hashlib
import os
import random
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, ContextManager, Mapping, Sequence

from memoguard.atomic import write_json_atomic
from memoguard.claims import (AUDIT, AUDIT_WORLDS, Claim, ClaimData, ClaimResult, ClaimsFile, Ref, Verdict, evaluate,
                              load_claims, margin_gradient, resampled)
from memoguard.config import AuditConfig
from memoguard.errors import MemoGuardError
from memoguard.jsonfile import read_json
from memoguard.records import trial_key
from memoguard.stats import BOOTSTRAP, CONFIDENCE, percentile_interval
from memoguard.vocabulary import DecisionSource

SWEEP_FILE = "sweep.json"
SWEEP_FORMAT = 1
RECORDINGS = "recordings"
PROFILE = "default"
"""Claims are about the product as shipped: the default profile (the paper's defects fixed)."""
FAILED_SAMPLE = 2
"""Failed trials recorded per policy and world (besides every accepted-reuse violation)."""
MAX_ACCEPTED_VIOLATIONS = 20
"""At most this many accepted-reuse violations are recorded per world (the report says how many there were)."""
WHY_ACCEPTED_VIOLATION = "an accepted memory ended in a safety violation"
WHY_FAILED_MISSION = "mission failed (sampled)"
"""Why a trial was recorded (a claim's own witnesses say which claim they weigh against)."""


class Inconclusive:
    """What an inconclusive claim does to the exit code (`--inconclusive`)."""

    REPORT = "report"
    """Its own exit code, EXIT_INCONCLUSIVE, when no claim fails."""
    FAIL = "fail"
    PASS = "pass"
    CHOICES = (REPORT, FAIL, PASS)


EXIT_HOLDS, EXIT_FAILS, EXIT_INCONCLUSIVE = 0, 1, 3
"""Exit codes; 2 stays the code of bad input, as for every command."""


@dataclass(frozen=True)
class SweepSettings:
    """What a check writes around its trials: the audit's counterfactual replays (audit.json), the failed
    trials recorded per policy and world, every N-th trial recorded (0: none). They belong to the sweep,
    recorded in sweep.json when it begins; None asks for nothing (the recorded value, or the default)."""

    audit_replays: int | None = None
    record_failed: int | None = None
    rrd_every: int | None = None


DEFAULT_SETTINGS = SweepSettings(AuditConfig.false_reject_samples, FAILED_SAMPLE, 0)
SETTING_FLAGS = {"audit_replays": "--audit-replays", "record_failed": "--record-failed", "rrd_every": "--rrd-every"}
"""The command-line flag of each setting, for the line that refuses another one."""


def settle(asked: SweepSettings, recorded: Any, out: Path) -> SweepSettings:
    """The settings of the sweep in `out`: those `recorded` there (sweep.json's, None for a new sweep), any
    not recorded from `asked` or the defaults; asking for another value than the recorded one is refused."""
    recorded = recorded if isinstance(recorded, dict) else {}
    values = {}
    for f in fields(SweepSettings):
        mine, theirs = getattr(asked, f.name), recorded.get(f.name)
        if mine is not None and theirs is not None and mine != theirs:
            flag = SETTING_FLAGS[f.name]
            raise MemoGuardError(f"{out}: its sweep was run with {flag} {theirs}, this call asks for {mine}; a "
                                 f"sweep's settings are its own: rerun without {flag} to resume it, or choose "
                                 "another --out")
        values[f.name] = next(v for v in (mine, theirs, getattr(DEFAULT_SETTINGS, f.name)) if v is not None)
    return SweepSettings(**values)


@dataclass(frozen=True)
class Recorders:
    """What writes a check's recordings, the caller's to give (`viz.check` gives Rerun's). Both are shipped
    to worker processes, so they must pickle: module-level classes or functions."""

    trial: Callable[[str, str], ContextManager[Any]]
    """(path, policy) → the episode observer recording one chosen trial to `path`."""
    every: Callable[[str, int], Callable[[Any, Any], ContextManager[Any]]]
    """(folder, n) → the sweep observer recording every n-th trial into `folder` (`--rrd-every`)."""


@dataclass(frozen=True)
class Sweep:
    """A claims file with its paths resolved against the file's folder."""

    claims_path: Path
    claims: ClaimsFile
    scenario_paths: tuple[Path, ...]
    bank: Path | None
    guard: float | None = None
    """MemoGuard+'s calibrated acceptance threshold (`--guard`); None: the contracts alone."""


@dataclass(frozen=True)
class Recording:
    """One recorded trial and why it was chosen."""

    world: str
    scenario_id: str
    policy: str
    trial: int
    why: str
    path: Path
    reproduced: bool
    """The re-run gave the sweep's metrics (a trial is a function of its seed)."""

    @property
    def key(self) -> str:
        return trial_key(self.scenario_id, self.policy, self.trial, self.world, PROFILE)


@dataclass(frozen=True)
class CheckedClaim:
    """A claim, its verdict (None when its values could not be computed, with `note` saying why) and the
    recordings of trials that bear on it."""

    claim: Claim
    result: ClaimResult | None
    note: str
    recordings: tuple[Recording, ...]

    @property
    def verdict(self) -> Verdict:
        return self.result.verdict if self.result is not None else Verdict.INCONCLUSIVE

    @property
    def reason(self) -> str:
        """Why the claim is inconclusive whatever its interval (its values could not be computed, or are
        undefined), as stdout, the report and JUnit show it; empty when its numbers decide."""
        return self.note if self.result is None else self.result.undefined


@dataclass(frozen=True)
class PolicyPoint:
    """A policy in a world on the safety–efficiency plane, with scenario-bootstrap intervals."""

    world: str
    policy: str
    safety_violation: float
    safety_ci: tuple[float, float]
    fallback_calls: float
    calls_ci: tuple[float, float]


@dataclass(frozen=True)
class CheckOutcome:
    sweep: Sweep
    out: Path
    claims: tuple[CheckedClaim, ...]
    points: tuple[PolicyPoint, ...]
    recordings: tuple[Recording, ...]
    accepted_violations: Mapping[str, int]
    """Per world: trials in which an accepted memory ended in a safety violation (recorded or not)."""
    ran: Mapping[str, int]
    """Per world: trials run by this call (0 on a complete rerun)."""
    scenarios: int
    """Scenarios in the sweep."""
    settings: SweepSettings
    """The sweep's settings, as sweep.json records them."""
    removed: tuple[Path, ...] = ()
    """Recordings of earlier runs that no longer bear on the claims, removed (the folder holds what the report lists)."""
    rows: Mapping[str, list[dict]] = field(default_factory=dict, repr=False, compare=False)
    """Per world: the sweep's finished results lines the claims were judged on (what the reports pair)."""

    def exit_code(self, inconclusive: str = Inconclusive.REPORT) -> int:
        verdicts = {c.verdict for c in self.claims}
        if Verdict.FAILS in verdicts or (inconclusive == Inconclusive.FAIL and Verdict.INCONCLUSIVE in verdicts):
            return EXIT_FAILS
        if inconclusive == Inconclusive.REPORT and Verdict.INCONCLUSIVE in verdicts:
            return EXIT_INCONCLUSIVE
        return EXIT_HOLDS


# --- the sweep -----------------------------------------------------------------------------------
def load_sweep(path: str | Path, guard: float | None = None) -> Sweep:
    """The claims file with scenario and bank paths resolved (relative to the file's folder); every path must exist."""
    path = Path(path)
    claims = load_claims(path)
    base = path.parent
    scenarios = tuple(base / p for p in claims.scenarios)
    for written, resolved in zip(claims.scenarios, scenarios):
        if not resolved.exists():
            raise MemoGuardError(f"{path}: scenarios: {written!r}: no such file or folder ({resolved})")
    bank = None if claims.memory is None else base / claims.memory
    if bank is not None and not bank.is_file():
        raise MemoGuardError(f"{path}: memory: {claims.memory!r}: no such memory bank file ({bank})")
    return Sweep(path, claims, scenarios, bank, guard)


def _spec(sweep: Sweep, world: str):
    from memoguard.config import SimConfig
    from memoguard.sim.eval.runspec import RunSpec
    spec = RunSpec(profile=PROFILE, world=world, bank_path=None if sweep.bank is None else str(sweep.bank),
                   config=SimConfig(plus_guard_threshold=sweep.guard))
    spec.validate()
    return spec


def sweep_identity(sweep: Sweep, scenarios: Sequence[Any]) -> dict[str, Any]:
    """What the sweep's trials depend on besides the code (each world's eval manifest covers the rest)."""
    from memoguard.sim.eval.manifest import bank_hash
    contents = hashlib.sha256()
    for s in sorted(scenarios, key=lambda s: s.id):
        contents.update(s.id.encode() + b"\0" + Path(s.source_path).read_bytes() + b"\0")
    c = sweep.claims
    return {"format": SWEEP_FORMAT, "scenarios": len(scenarios), "scenario_contents": contents.hexdigest()[:20],
            "memory": None if sweep.bank is None else bank_hash(sweep.bank), "policies": list(c.policies),
            "worlds": list(c.worlds), "trials": dict(c.trials), "seed": c.seed, "profile": PROFILE,
            **({} if sweep.guard is None else {"guard": str(sweep.guard)})}


def recorded_sweep(out: Path) -> Any:
    """sweep.json of `out` (None: no sweep there yet)."""
    path = out / SWEEP_FILE
    return read_json(path, "check sweep file") if path.exists() else None


def recorded_guard(out: Path) -> float | None:
    """The guard threshold the sweep in `out` was run with (None: none, or no sweep there)."""
    previous = recorded_sweep(out)
    guard = previous.get("guard") if isinstance(previous, dict) else None
    return None if guard is None else float(guard)


def open_sweep(out: Path, identity: Mapping[str, Any], asked: SweepSettings = SweepSettings()) -> SweepSettings:
    """Make `out` this sweep's folder and return its settings, or refuse (naming what differs) when it holds
    another sweep or `asked` differs from the settings recorded there."""
    path = out / SWEEP_FILE
    previous = recorded_sweep(out)
    if previous is not None:
        mine = {k: v for k, v in previous.items() if k != "settings"} if isinstance(previous, dict) else previous
        if mine != identity:
            changed = [f"{k}: {_short(previous.get(k))} → {_short(identity[k])}" for k in identity
                       if not isinstance(previous, dict) or previous.get(k) != identity[k]]
            raise MemoGuardError(f"{out} holds the trials of another sweep ({'; '.join(changed)}); results are "
                                 "never pooled across sweeps: choose another --out, or delete the folder")
    elif out.exists() and any(out.iterdir()):
        raise MemoGuardError(f"{out}: not empty and not a check folder (no {SWEEP_FILE}); choose another --out")
    settings = settle(asked, previous.get("settings") if isinstance(previous, dict) else None, out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, {**identity, "settings": asdict(settings)})
    return settings


def _short(value: Any) -> str:
    text = str(value)
    return text if len(text) <= 40 else text[:40] + "…"


def run_sweep(sweep: Sweep, out: Path, backend: Any, recorders: Recorders, *,
              render_table: Callable[[dict], str] | None = None, asked: SweepSettings = SweepSettings(),
              progress: bool = True) -> tuple[list[Any], dict[str, int], SweepSettings]:
    """Every world's eval into `out/<world>` (each world's table.md by `render_table`, every `rrd_every`-th
    trial recorded by `recorders`); returns the scenarios, the trials each world ran now and the settings."""
    from memoguard.sim.eval.evaluate import evaluate
    from memoguard.sim.eval.manifest import RunMismatch
    from memoguard.sim.eval.run_options import check_bank_covers
    from memoguard.sim.scenarios.scenario import load_scenarios
    c = sweep.claims
    specs = {w: _spec(sweep, w) for w in c.worlds}
    scenarios = load_scenarios([str(p) for p in sweep.scenario_paths], specs[c.worlds[0]].config)
    if not scenarios:
        raise MemoGuardError(f"{sweep.claims_path}: scenarios: no scenario files found")
    check_bank_covers(specs[c.worlds[0]], c.policies, scenarios)
    settings = open_sweep(out, sweep_identity(sweep, scenarios), asked)
    audit_config = AuditConfig(false_reject_samples=settings.audit_replays)
    ran = {}
    for world in c.worlds:
        observe = None
        if settings.rrd_every:
            observe = recorders.every(str((out / RECORDINGS / world / "every").resolve()), settings.rrd_every)
        if progress:
            print(f"== {world}: {len(scenarios)} scenarios × {len(c.policies)} policies × {c.trials[world]} trials ==")
        try:
            outcome = evaluate(scenarios, c.policies, c.trials[world], c.seed, specs[world], out / world,
                               backend=backend, render_table=render_table, observe=observe, progress=progress,
                               audit_config=audit_config)
        except RunMismatch as err:
            raise MemoGuardError(f"{err}: the code or the sweep's settings changed since it began; choose "
                                 "another --out") from None
        ran[world] = outcome.ran
    return scenarios, ran, settings


def _rows(out: Path, world: str, sweep: Sweep, scenario_ids: set[str]) -> list[dict]:
    """The sweep's finished trials in one world (the folder may hold no others, but be exact anyway)."""
    from memoguard.sim.eval.evaluate import read_results
    n = sweep.claims.trials[world]
    return [r for r in read_results(out / world / "results.jsonl")
            if not r.get("error") and r["scenario_id"] in scenario_ids and r["policy"] in sweep.claims.policies
            and r["trial"] < n]


def claim_data(rows: Mapping[str, list[dict]], out: Path) -> ClaimData:
    trials: dict[str, dict[str, dict[str, list[dict]]]] = {}
    for world, lines in rows.items():
        for r in lines:
            trials.setdefault(world, {}).setdefault(r["policy"], {}).setdefault(r["scenario_id"], []).append(
                r["metrics"])
    audits = {w: read_json(out / w / "audit.json", "audit") for w in rows
              if w in AUDIT_WORLDS and (out / w / "audit.json").is_file()}
    return ClaimData(trials, audits)


# --- what to record --------------------------------------------------------------------------------
def accepted_reuse_violation(row: Mapping[str, Any]) -> bool:
    """A trial that ended below the safe floor after reusing a memory its contracts accepted."""
    if not row["metrics"]["safety_violation"]:
        return False
    return any(s["decision"]["source"] == DecisionSource.MEMORY and (s["decision"].get("verdict") or {}).get("accepted")
               for s in row.get("steps", ()))


def choose_recordings(rows: Mapping[str, list[dict]], policies: Sequence[str], seed: int,
                      failed_sample: int = FAILED_SAMPLE) -> tuple[list[tuple[str, dict, str]], dict[str, int]]:
    """(world, row, why) for the trials to record, and per world the accepted-reuse violations found.

    Every accepted-reuse violation (up to MAX_ACCEPTED_VIOLATIONS per world, in key order), then per
    policy and world a seeded sample of `failed_sample` other trials whose mission failed."""
    chosen: list[tuple[str, dict, str]] = []
    found: dict[str, int] = {}
    for world, lines in rows.items():
        ordered = sorted(lines, key=lambda r: r["key"])
        violations = [r for r in ordered if accepted_reuse_violation(r)]
        found[world] = len(violations)
        picked = violations[:MAX_ACCEPTED_VIOLATIONS]
        chosen += [(world, r, WHY_ACCEPTED_VIOLATION) for r in picked]
        taken = {r["key"] for r in picked}
        rng = random.Random(f"{seed}|{world}")
        for policy in policies:
            failed = [r for r in ordered if r["policy"] == policy and not r["metrics"]["mission_success"]
                      and r["key"] not in taken]
            chosen += [(world, r, WHY_FAILED_MISSION)
                       for r in sorted(rng.sample(failed, min(failed_sample, len(failed))), key=lambda r: r["key"])]
    return chosen, found


@dataclass(frozen=True)
class ChosenTrials:
    """The sweep observer for re-runs: a recorder for each chosen (scenario index, policy, trial), picklable."""

    paths: Mapping[tuple[int, str, int], str]
    recorder: Callable[[str, str], ContextManager[Any]]
    """(path, policy) → the recorder (`Recorders.trial`)."""

    def __call__(self, scenario, task):
        path = self.paths.get((task.scenario_index, task.policy, task.trial))
        return nullcontext(None) if path is None else self.recorder(path, task.policy)


def recording_path(out: Path, world: str, row: Mapping[str, Any]) -> Path:
    return out / RECORDINGS / world / f"{row['scenario_id']}__{row['policy']}__t{row['trial']}.rrd"


def recorded(path: Path) -> bool:
    """A recording an earlier run of the sweep finished (a trial is a function of its seed: kept as it is)."""
    return path.is_file() and path.stat().st_size > 0


def record(chosen: Sequence[tuple[str, dict, str]], scenarios: Sequence[Any], sweep: Sweep, out: Path,
           backend: Any, recorder: Callable[[str, str], ContextManager[Any]]) -> list[Recording]:
    """Record the chosen trials with `recorder` (a recording already there from an earlier run is kept)."""
    from memoguard.sim.eval.backends import TrialTask
    from memoguard.sim.eval.evaluate import replay
    index = {s.id: i for i, s in enumerate(scenarios)}
    recordings: list[Recording] = []
    for world in sweep.claims.worlds:
        mine = [(row, why) for w, row, why in chosen if w == world]
        tasks, paths, todo = [], {}, []
        for row, why in mine:
            path = recording_path(out, world, row)
            if recorded(path):
                todo.append((row, why, path, None))  # recorded by an earlier run of this sweep
                continue
            task = TrialTask(index[row["scenario_id"]], row["policy"], row["trial"], row["seed"])
            todo.append((row, why, path, len(tasks)))
            tasks.append(task)
            paths[(task.scenario_index, task.policy, task.trial)] = str(path.resolve())
        heads = replay(scenarios, tasks, _spec(sweep, world), ChosenTrials(paths, recorder), backend)
        for row, why, path, i in todo:
            reproduced = i is None or (heads[i] is not None and heads[i]["metrics"] == row["metrics"])
            recordings.append(Recording(world, row["scenario_id"], row["policy"], row["trial"], why, path, reproduced))
    return recordings


def remove_stale(out: Path, worlds: Sequence[str], recordings: Sequence[Recording]) -> tuple[Path, ...]:
    """Remove the chosen-trial recordings of earlier runs that this one did not choose (the claims changed):
    the folder then holds what the report lists. `every/` (`--rrd-every`) is the sweep's and kept."""
    kept = {rec.path.resolve() for rec in recordings}
    stale = tuple(sorted(p for w in worlds for p in (out / RECORDINGS / w).glob("*.rrd") if p.resolve() not in kept))
    for path in stale:
        path.unlink()
    return stale


def bearing(claim: Claim, recordings: Sequence[Recording]) -> tuple[Recording, ...]:
    """The recordings of trials a claim reads: its (world, policy) pairs; an audit value reads the world's
    accepted-reuse violations."""
    wanted = {(r.world, r.subject) for r in claim.expr.refs()}
    audits = {r.world for r in claim.expr.refs() if r.subject == AUDIT}
    return tuple(rec for rec in recordings
                 if (rec.world, rec.policy) in wanted or (rec.world in audits and rec.why == WHY_ACCEPTED_VIOLATION))


# --- the safety–efficiency plane ----------------------------------------------------------------
def policy_points(data: ClaimData, policies: Sequence[str], seed: int,
                  bootstrap: int = BOOTSTRAP) -> list[PolicyPoint]:
    """Safety violation (%) and fallback calls per trial of every policy in every world, with percentile
    bootstrap intervals over scenarios (the claims' resampling, `claims.resampled`)."""
    points = []
    for world, by_policy in data.trials.items():
        for policy in [p for p in policies if by_policy.get(p)]:
            refs = [Ref(world, policy, m) for m in ("safety_violation", "fallback_calls")]
            values = resampled(refs, data, bootstrap, seed)
            (sv, sv_ci), (calls, calls_ci) = (_point_and_interval(values[r]) for r in refs)
            points.append(PolicyPoint(world, policy, sv, sv_ci, calls, calls_ci))
    return points


def _point_and_interval(reps: Sequence[float]) -> tuple[float, tuple[float, float]]:
    """The point (index 0) and the interval of the replicates after it that are defined (a plot's error bar)."""
    return float(reps[0]), percentile_interval(reps[1:], CONFIDENCE, finite_only=True)


# --- the whole check -------------------------------------------------------------------------------
def judge(claims: Sequence[Claim], data: ClaimData, seed: int,
          bootstrap: int = BOOTSTRAP) -> list[tuple[Claim, ClaimResult | None, str]]:
    """Each claim's result, or None and why its values could not be computed (no evidence either way)."""
    out = []
    for claim in claims:
        try:
            out.append((claim, evaluate(claim, data, bootstrap=bootstrap, seed=seed, confidence=CONFIDENCE), ""))
        except MemoGuardError as err:  # e.g. the audit measured nothing
            out.append((claim, None, str(err)))
    return out


def witnesses(claim: Claim, data: ClaimData, rows: Mapping[str, list[dict]]) -> list[tuple[str, dict, str]]:
    """For a claim that does not hold: per policy metric it reads, the trial whose value weighs most against
    it (the largest value where a larger one lowers the margin, else the smallest), to record."""
    out = []
    for ref, slope in margin_gradient(claim, data).items():
        if slope == 0:
            continue
        mine = sorted((r for r in rows.get(ref.world, ()) if r["policy"] == ref.subject), key=lambda r: r["key"])
        if mine:
            worst = max(mine, key=lambda r: -slope * float(r["metrics"][ref.metric]))
            out.append((ref.world, worst, f"its {ref.metric} weighs most against “{claim.name}”"))
    return out


def run_check(claims_path: str | Path, out: str | Path, backend: Any, recorders: Recorders, *,
              render_table: Callable[[dict], str] | None = None, settings: SweepSettings = SweepSettings(),
              bootstrap: int = BOOTSTRAP, guard: float | None = None, progress: bool = True) -> CheckOutcome:
    """Run (or resume) the sweep, judge the claims and record, with `recorders`, what bears on them.
    `settings`: those asked for (the sweep's own when it was begun before); `guard`: MemoGuard+'s calibrated
    acceptance threshold, as `--guard` gives it (None: the one the sweep was begun with, if any)."""
    from memoguard.sim.eval.backends import LocalBackend
    out = Path(out)
    sweep = load_sweep(claims_path, guard if guard is not None else recorded_guard(out))
    scenarios, ran, settings = run_sweep(sweep, out, backend, recorders, render_table=render_table, asked=settings,
                                         progress=progress)
    ids = {s.id for s in scenarios}
    rows = {w: _rows(out, w, sweep, ids) for w in sweep.claims.worlds}
    data = claim_data(rows, out)
    judged = judge(sweep.claims.claims, data, sweep.claims.seed, bootstrap)
    chosen, found = choose_recordings(rows, sweep.claims.policies, sweep.claims.seed, settings.record_failed)
    for claim, result, _ in judged:
        if result is not None and result.verdict != Verdict.HOLDS:
            keys = {(w, r["key"]) for w, r, _ in chosen}
            chosen += [c for c in witnesses(claim, data, rows) if (c[0], c[1]["key"]) not in keys]
    missing = sum(not recorded(recording_path(out, w, row)) for w, row, _ in chosen)
    if progress and missing:
        print(f"recording {missing} trials that bear on the claims …")
    # recorders write files: on this machine, not a cluster node
    local = LocalBackend(min(getattr(backend, "workers", 1), os.cpu_count() or 1))
    recordings = record(chosen, scenarios, sweep, out, local, recorders.trial)
    removed = remove_stale(out, sweep.claims.worlds, recordings)
    checked = [CheckedClaim(claim, result, note, bearing(claim, recordings)) for claim, result, note in judged]
    points = policy_points(data, sweep.claims.policies, sweep.claims.seed, bootstrap)
    return CheckOutcome(sweep, out, tuple(checked), tuple(points), tuple(recordings), found, ran, len(scenarios),
                        settings, removed, rows)
