"""The `memoguard` command line. Bad input → one line naming the cause on stderr, exit code 2."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import memoguard
from memoguard.atomic import check_output_dir, check_output_file, write_json_atomic
from memoguard.errors import MemoGuardError
from memoguard.policies import PAPER_POLICIES, make_policy, policy_names
from memoguard.records import trial_json

DEFAULT_SEED = 0
ERROR_LINE_CHARS = 1000
"""An error line longer than this is cut: every message names its cause within its first few names."""
MUJOCO_GL_DEFAULT = "disable"
"""MemoGuard never renders with MuJoCo (Rerun draws every scene), so `import mujoco` need not probe for
an OpenGL backend (glfw through cffi, ≈ 50 ms of a physical command's start). A MUJOCO_GL the user set
is kept."""


# --- argument helpers ----------------------------------------------------------------------------
def _positive_int(name: str) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a whole number, got {text!r}") from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"{name} must be >= 1, got {value}")
        return value
    return parse


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--fallback-timeout must be a number of seconds, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"--fallback-timeout must be > 0, got {value}")
    return value


def _add_common(p: argparse.ArgumentParser, world: bool = True) -> None:
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help="base seed (default %(default)s)")
    p.add_argument("--profile", default="default",
                   help="behaviour profile: default (the paper's defects fixed) or paper (reference semantics) "
                        "(default %(default)s)")
    if world:
        p.add_argument("--world", default="graph", help="graph or physical (default %(default)s)")
        p.add_argument("--world-config", default=None, metavar="FILE",
                       help="TOML (or .json) settings of the world, over its defaults: for the physical world "
                            "tables [physics], [localization], [step] of sim/worlds/settings.py; for the graph world "
                            "GraphWorldConfig's fields or a `memoguard calibrate-graph` file (default: none)")


def _add_fallback(p: argparse.ArgumentParser) -> None:
    from memoguard.fallback.ollama import OllamaConfig  # the one definition of the Ollama defaults
    p.add_argument("--fallback", default="planner", help="fallback reasoner: planner or ollama (default %(default)s)")
    p.add_argument("--ollama-url", default=OllamaConfig.url, help="Ollama server, with --fallback ollama "
                                                                  "(default %(default)s)")
    p.add_argument("--ollama-model", default=OllamaConfig.model, help="Ollama model, with --fallback ollama "
                                                                      "(default %(default)s)")
    p.add_argument("--fallback-timeout", type=_seconds, default=OllamaConfig.read_timeout_s,
                   help="LLM read timeout in seconds; must cover a cold model load (default %(default)s)")


_OLLAMA_FLAGS = {"url": "--ollama-url", "model": "--ollama-model", "read_timeout_s": "--fallback-timeout"}


def _flagged(flag: str, parse: Callable[[], object]):
    """`parse()`, its core error prefixed with the command-line flag that supplied the value."""
    try:
        return parse()
    except MemoGuardError as err:
        raise MemoGuardError(f"{flag}: {err}") from None


def _policies(flag: str, text: str) -> tuple[str, ...]:
    return _flagged(flag, lambda: policy_names(text))


def _run_spec(args: argparse.Namespace, bank: str | None = None):
    from memoguard.sim.eval.runspec import FallbackSpec, RunSpec
    from memoguard.config import profile_named
    from memoguard.sim.worlds.world import load_world_config, world_spec
    world = getattr(args, "world", "graph")
    _flagged("--profile", lambda: profile_named(args.profile))
    _flagged("--world", lambda: world_spec(world))
    path = getattr(args, "world_config", None)
    world_config = _flagged("--world-config", lambda: load_world_config(world, path)) if path else None
    spec = RunSpec(profile=args.profile, world=world, bank_path=bank, world_config=world_config,
                   fallback=FallbackSpec(args.fallback, args.ollama_url, args.ollama_model, args.fallback_timeout)
                   if hasattr(args, "fallback") else FallbackSpec())
    _flagged("--memory", spec.validate)
    from memoguard.fallback.registry import REASONERS
    _flagged("--fallback", lambda: REASONERS.get(spec.fallback.kind))
    from memoguard.viz.cli_plus import with_guard
    spec = with_guard(spec, getattr(args, "guard", None))
    if spec.fallback.kind == "ollama":
        from memoguard.fallback.ollama import OllamaConfig, check_server
        f = spec.fallback
        for name, value in (("url", f.url), ("model", f.model), ("read_timeout_s", f.timeout_s)):
            _flagged(_OLLAMA_FLAGS[name], lambda: OllamaConfig(**{name: value}))
        check_server(f.url, min(f.timeout_s, 5.0), f.model)
    return spec


def _warn_workers(workers: int) -> None:
    cpus = os.cpu_count() or 1
    if workers > cpus:
        print(f"memoguard: warning: --workers {workers} is more than the {cpus} CPUs here: workers will share CPUs "
              "(and never outnumber the trials to run)", file=sys.stderr)


def _needs_bank(policies: Sequence[str], bank: str | None) -> None:
    from memoguard.policies import uses_memory
    missing = [p for p in policies if uses_memory(p)]  # registered plug-ins included
    if missing and bank is None:
        raise MemoGuardError(f"policy {', '.join(missing)} needs a memory bank: pass --memory BANK "
                             "(build one with `memoguard memory build`)")


def _user_families(paths: Sequence[str] | None):
    """The families of `--family FILE ...`, registered (traps and folders find a family by map_class), or None."""
    if not paths:
        return None
    from memoguard.sim.scenarios.families import load_family, register_family
    families, seen = [], {}
    for path in paths:
        family = load_family(path)
        for field, value in (("class", family.map_class), ("scenario_type", family.scenario_type)):
            if (field, value) in seen:
                raise MemoGuardError(f"{path}: {field}: {value!r} is also the {field} of {seen[field, value]}")
            seen[field, value] = path
        try:
            register_family(family)
        except MemoGuardError:
            raise MemoGuardError(f"{path}: class: {family.map_class!r} is a registered family with other "
                                 f"settings; give yours another class") from None
        families.append(family)
    return families


# --- commands ------------------------------------------------------------------------------------
def cmd_scenarios_generate(args: argparse.Namespace) -> None:
    from memoguard.sim.eval.pipeline import generate_set, write_generated_set
    check_output_dir(args.out, "--out")
    _warn_workers(args.workers)
    spec = _run_spec(args)
    families = _user_families(args.family)
    gen = generate_set(args.per_family, args.seed, spec, args.filter_policy, args.filter_trials, args.workers,
                       families=families)
    write_generated_set(gen, Path(args.out))
    print(f"{len(gen.clean)} clean, {len(gen.filtered)} filtered, {len(gen.traps)} trap scenarios → {args.out}")


def cmd_scenarios_traps(args: argparse.Namespace) -> None:
    from memoguard.sim.eval.pipeline import make_traps, write_trap_tree
    from memoguard.sim.scenarios.scenario import load_scenarios
    check_output_dir(args.out, "--out")
    _user_families(args.family)
    traps = make_traps(load_scenarios(args.paths), args.seed)
    write_trap_tree(traps, Path(args.out))
    print(f"{len(traps)} trap scenarios → {args.out}")


def cmd_memory_build(args: argparse.Namespace) -> None:
    from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank
    from memoguard.sim.scenarios.scenario import load_scenarios
    policies = _policies("--policy", args.policy) if args.policy else NOMINAL_BANK_POLICIES
    _needs_bank(policies, None)
    check_output_file(args.out, "--out")
    _warn_workers(args.workers)
    spec = _run_spec(args)
    scenarios = load_scenarios(args.scenarios, spec.config)
    bank = build_bank(scenarios, policies, args.trials, args.seed, spec, args.workers)
    bank.save(args.out)
    print(f"{len(bank)} memories from {len(scenarios)} scenarios × {args.trials} trials of "
          f"{', '.join(policies)} → {args.out}")


def cmd_run(args: argparse.Namespace) -> None:
    from memoguard.sim.worlds.runner import run_episode
    from memoguard.sim.scenarios.scenario import load_scenario
    from memoguard.sim.eval.runspec import build_runtime, make_world
    (name,) = _policies("--policy", args.policy)
    _needs_bank([name], args.memory)
    for flag, path in (("--out", args.out), ("--rrd", args.rrd)):
        if path:
            check_output_file(path, flag)  # before the trial, not after it
    spec = _run_spec(args, args.memory)
    scenario = load_scenario(args.scenario, spec.config)
    runtime = build_runtime(spec)
    world = make_world(spec)
    if args.rrd:
        from memoguard.viz.recording import TrialRecorder
        with TrialRecorder(args.rrd, policy=name) as recorder:
            result = run_episode(world, make_policy(name, runtime), scenario, args.seed, profile=args.profile,
                                 observer=recorder)
    else:
        result = run_episode(world, make_policy(name, runtime), scenario, args.seed, profile=args.profile)
    for s in result.steps:
        e, d = s.execution, s.decision
        print(f"{s.step:3d} {d.command.action.value:28s} {e.from_node:>13s} → {e.result_node:<13s} "
              f"{'ok  ' if e.success else 'FAIL'} battery {e.battery_before:6.2f} → {e.battery_after:6.2f} "
              f"[{d.source}{'+call' if d.fallback_call else ''}]")
    m = result.metrics
    print(f"{result.termination}: mission_success={m.mission_success} target_inspected={m.target_inspected} "
          f"safety_violation={m.safety_violation} fallback_calls={m.fallback_calls} "
          f"execution_cost={m.execution_cost:.2f}")
    if args.out:
        write_json_atomic(args.out, trial_json(result))


def _eval_worlds(text: str) -> list[str]:
    """`--world`'s comma list: registered worlds, each once (one world: the ordinary, unpaired eval)."""
    from memoguard.sim.worlds.world import world_spec
    worlds = [w.strip() for w in text.split(",")]
    if any(not w for w in worlds):
        raise MemoGuardError(f"--world: an empty name in {text!r}")
    for w in worlds:
        _flagged("--world", lambda w=w: world_spec(w))
    repeated = sorted({w for w in worlds if worlds.count(w) > 1})
    if repeated:
        raise MemoGuardError(f"--world: {', '.join(repeated)} given twice; a paired eval compares different worlds")
    return worlds


def cmd_eval(args: argparse.Namespace) -> None:
    """One world: the ordinary eval. Several (`--world graph,physical`): the same trials in each world into
    --out/<world>/, then their paired comparison (--out/comparison.json, comparison.md)."""
    worlds = _eval_worlds(args.world)
    if len(worlds) == 1:
        return _eval_one(argparse.Namespace(**{**vars(args), "world": worlds[0]}))
    from memoguard.sim.worlds.world import world_spec
    from memoguard.viz.compare import compare_folders, write_comparison
    if args.learn_online:
        raise MemoGuardError("--learn-online: not with several --world (a paired eval runs the ordinary evaluation)")
    configured = None
    if args.world_config:
        settable = [w for w in worlds if world_spec(w).config_type is not None]
        if not settable:
            raise MemoGuardError(f"--world-config: none of the worlds {args.world} has settings to configure")
        if len(settable) > 1:  # the world whose settings the file holds (a graph-parameters file, [physics], …)
            from memoguard.sim.worlds.world import load_world_config
            refused = {}
            for w in settable:
                try:
                    load_world_config(w, args.world_config)
                except MemoGuardError as err:
                    refused[w] = str(err)
            taken = [w for w in settable if w not in refused]
            if not taken:
                raise MemoGuardError(f"--world-config: none of the worlds {args.world} takes it ("
                                     + "; ".join(f"{w}: {e}" for w, e in refused.items()) + ")")
            if len(taken) > 1:
                raise MemoGuardError(f"--world-config: ambiguous with --world {args.world} ({', '.join(taken)} take "
                                     "it); run each world on its own and `memoguard compare` the two folders")
            settable = taken
        configured = settable[0]
    out = check_output_dir(args.out, "--out")
    for world in worlds:  # every world's options are checked before any trial runs
        _run_spec(argparse.Namespace(**{**vars(args), "world": world,
                                        "world_config": args.world_config if world == configured else None}),
                  args.memory)
    folders = []
    for world in worlds:
        print(f"== {world} ==")
        one = argparse.Namespace(**{**vars(args), "world": world, "out": str(out / world),
                                    "world_config": args.world_config if world == configured else None,
                                    "rrd_dir": str(Path(args.rrd_dir) / world) if args.rrd_dir else None})
        _eval_one(one)
        folders.append(out / world)
    base = worlds[0]
    for world, folder in zip(worlds[1:], folders[1:]):
        stem = "comparison" if len(worlds) == 2 else f"comparison-{base}-{world}"
        doc = compare_folders(folders[0], folder, labels=(base, world), bootstrap=args.bootstrap, seed=args.seed)
        write_comparison(doc, out / f"{stem}.md", out / f"{stem}.json")
        print(f"{base} vs {world}: {doc['pairs']} paired trials → {out / (stem + '.md')}, {out / (stem + '.json')}")


def _eval_one(args: argparse.Namespace) -> None:
    from memoguard.sim.eval.backends import make_backend
    from memoguard.sim.eval.evaluate import evaluate
    from memoguard.sim.scenarios.scenario import load_scenarios
    from memoguard.viz.tables import metrics_table, render_summary, claims
    from memoguard.sim.eval.manifest import RunMismatch
    backend = make_backend(args.backend, args.workers, args.ray_address)
    policies = _policies("--policies", args.policies)
    _needs_bank(policies, args.memory)
    check_output_dir(args.out, "--out")
    if args.rrd_dir:
        check_output_dir(args.rrd_dir, "--rrd-dir")
    if args.backend == "local" or args.ray_address is None:
        _warn_workers(args.workers)
    spec = _run_spec(args, args.memory)
    scenarios = load_scenarios(args.paths, spec.config)
    if args.learn_online:  # MemoGuard+: one process, learning between trials (viz/cli_plus.py)
        from memoguard.viz.cli_plus import eval_online
        outcome = eval_online(args, policies, spec, scenarios, render_summary)
        print(metrics_table(outcome.summary["overall"]))
        print(f"{outcome.ran} trials run, {outcome.skipped} already done → {args.out}; "
              f"learned bank → {args.learn_online}")
        return
    observe = None
    if args.rrd_dir:
        from memoguard.viz.recording import RecordingPlan
        Path(args.rrd_dir).mkdir(parents=True, exist_ok=True)
        observe = RecordingPlan(str(Path(args.rrd_dir).resolve()), args.rrd_every)
    started = time.monotonic()
    try:
        outcome = evaluate(scenarios, policies, args.trials, args.seed, spec, args.out, with_steps=not args.no_steps,
                           render_table=render_summary, backend=backend, observe=observe, force_new=args.force_new)
    except RunMismatch as err:
        raise MemoGuardError(f"{err}: resume with the same parameters, choose another --out, or pass --force-new "
                             "(the old results are moved aside, not deleted)") from None
    if outcome.moved_aside is not None:
        print(f"the previous run's results were moved to {outcome.moved_aside}", file=sys.stderr)
    print(metrics_table(outcome.summary["overall"]))
    for line in claims(outcome.summary["overall"]):
        print(f"* {line}")
    print(f"{outcome.ran} trials run, {outcome.skipped} already done, {outcome.failed} failed, "
          f"{time.monotonic() - started:.1f} s → {args.out}")


def cmd_compare(args: argparse.Namespace) -> None:
    from memoguard.viz.compare import compare_folders, write_comparison
    check_output_file(args.out, "--out")
    if args.json:
        check_output_file(args.json, "--json")
    doc = compare_folders(args.dir_a, args.dir_b, bootstrap=args.bootstrap, seed=args.seed)
    write_comparison(doc, args.out, args.json)
    print(f"{doc['pairs']} paired trials ({doc['unpaired']['a']} unpaired in {doc['a']}, {doc['unpaired']['b']} in "
          f"{doc['b']}) → {args.out}" + (f", {args.json}" if args.json else ""))


def cmd_demo(args: argparse.Namespace) -> None:
    """Generate scenarios, build a bank, evaluate the four paper policies, print the table; then check the
    paper's claims on a few traps in the graph world and under physics."""
    from memoguard.sim.eval.evaluate import evaluate
    from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank, generate_set, write_generated_set
    from memoguard.sim.eval.runspec import RunSpec
    from memoguard.viz.tables import claims, metrics_table, render_summary
    out = check_output_dir(args.out, "--out")
    _warn_workers(args.workers)
    started = time.monotonic()
    spec = RunSpec(profile=args.profile)
    spec.validate()
    if args.check_traps < 0:
        raise MemoGuardError(f"--check-traps: must be >= 0, got {args.check_traps}")
    steps = 4 if args.check_traps else 3
    print(f"1/{steps} generating {args.per_family} clean scenarios per family, filtering, making traps …")
    gen = generate_set(args.per_family, args.seed, spec, workers=args.workers, progress=False)
    write_generated_set(gen, out / "scenarios")
    print(f"    {len(gen.clean)} clean → {len(gen.filtered)} filtered → {len(gen.traps)} traps")
    print(f"2/{steps} building the memory bank from {args.bank_trials} nominal missions per filtered scenario …")
    bank = build_bank(gen.filtered, NOMINAL_BANK_POLICIES, args.bank_trials, args.seed, spec, args.workers,
                      progress=False)
    bank_path = out / "bank.json"
    bank.save(bank_path)
    print(f"    {len(bank)} memories → {bank_path}")
    print(f"3/{steps} evaluating {', '.join(PAPER_POLICIES)} on the traps, {args.trials} trials each …")
    results = out / "eval"
    if results.exists():
        shutil.rmtree(results)
    outcome = evaluate(gen.traps, PAPER_POLICIES, args.trials, args.seed,
                       RunSpec(profile=args.profile, bank_path=str(bank_path)), results, args.workers,
                       with_steps=False, progress=False, render_table=render_summary)
    print()
    print(metrics_table(outcome.summary["overall"]))
    print()
    for line in claims(outcome.summary["overall"]):
        print(f"* {line}")
    if args.check_traps:
        _demo_check(out, gen.traps, args)
    print(f"\ndone in {time.monotonic() - started:.1f} s; tables in {results / 'table.md'}")


def _demo_check(out: Path, traps, args: argparse.Namespace) -> None:
    """The demo's last step: the embedded claims file (models/claims/demo.toml) checked on a few traps in
    the graph world and in MuJoCo, with the report and the recordings of what bears on the claims."""
    from importlib import resources
    from memoguard.config import AuditConfig
    from memoguard.sim.eval.backends import make_backend
    from memoguard.sim.eval.pipeline import write_trap_tree
    from memoguard.viz.check import check
    from memoguard.viz.check_report import REPORT
    folder = out / "check"
    if folder.exists():
        shutil.rmtree(folder)
    picked = demo_traps(traps, args.check_traps)
    write_trap_tree(picked, folder / "traps")
    claims_path = folder / "claims.toml"
    claims_path.write_text((resources.files("memoguard.models") / "claims" / "demo.toml").read_text(encoding="utf-8"),
                           encoding="utf-8")
    print(f"\n4/4 checking the paper's claims in the graph world and under MuJoCo physics on {len(picked)} traps "
          f"({claims_path}) …")
    result = check(claims_path, folder / "results", make_backend("local", args.workers, None), failed_sample=1,
                   audit_config=AuditConfig(false_reject_samples=DEMO_FALSE_REJECT_SAMPLES), progress=False)
    from memoguard.viz.tables import metrics_table
    summary = json.loads((folder / "results" / "physical" / "summary.json").read_text(encoding="utf-8"))
    print(f"\nphysical world (MuJoCo), {len(picked)} traps × 1 trial:\n")
    print(metrics_table(summary["overall"]))
    print()
    _print_claims(result)
    physical = [r for r in result.recordings if r.world == "physical"] or list(result.recordings)
    print(f"report → {folder / 'results' / REPORT}" + (f"; {len(result.recordings)} recordings, e.g. "
                                                      f"`rerun {physical[0].path}`" if physical else ""))


DEMO_FALSE_REJECT_SAMPLES = 2
"""Counterfactual replays of the demo's physical audit (a check in CI uses AuditConfig's default)."""


def demo_traps(traps, n: int) -> list:
    """`n` traps, taking each trap type in turn (so a handful covers all three) in a fixed order."""
    by_type: dict[str, list] = {}
    for t in sorted(traps, key=lambda t: (t.trap_type, t.id)):
        by_type.setdefault(t.trap_type, []).append(t)
    picked: list = []
    while len(picked) < n and any(by_type.values()):
        for items in by_type.values():
            if items and len(picked) < n:
                picked.append(items.pop(0))
    return picked


def _print_claims(outcome) -> None:
    width = max(len(c.claim.name) for c in outcome.claims)
    for c in outcome.claims:
        r = c.result
        values = c.note if r is None else (f"{r.value_lhs:.4g} vs {r.value_rhs:.4g}, margin {r.margin:+.4g} "
                                           f"[{r.interval[0]:+.4g}, {r.interval[1]:+.4g}]")
        print(f"{c.verdict.value:>12}  {c.claim.name:<{width}}  {values}")


def cmd_check(args: argparse.Namespace) -> int:
    """Run the claims file's sweep, judge each claim, write report.md / JUnit / plot / recordings."""
    from memoguard.sim.eval.backends import make_backend
    from memoguard.viz.check import check
    from memoguard.viz.check_report import PLOT, REPORT
    for flag, value in (("--record-failed", args.record_failed), ("--audit-replays", args.audit_replays)):
        if value < 0:
            raise MemoGuardError(f"{flag}: must be >= 0, got {value}")
    out = check_output_dir(args.out, "--out")
    if args.junit:
        check_output_file(args.junit, "--junit")
    if args.backend == "local" or args.ray_address is None:
        _warn_workers(args.workers)
    from memoguard.config import AuditConfig
    from memoguard.viz.cli_plus import guard_threshold
    guard = guard_threshold(args.guard)
    outcome = check(args.claims, out, make_backend(args.backend, args.workers, args.ray_address), junit=args.junit,
                    rrd_every=args.rrd_every, failed_sample=args.record_failed, bootstrap=args.bootstrap,
                    inconclusive=args.inconclusive, audit_config=AuditConfig(false_reject_samples=args.audit_replays),
                    guard=guard)
    _print_claims(outcome)
    print(f"report → {out / REPORT}; plot → {out / PLOT}; {len(outcome.recordings)} recordings → "
          f"{out / 'recordings'}" + (f"; JUnit → {args.junit}" if args.junit else ""))
    return outcome.exit_code(args.inconclusive)


def cmd_scene(args: argparse.Namespace) -> None:
    from memoguard.sim.scenarios.scenario import load_scenario
    from memoguard.sim.physics.scene import export_scene_xml
    check_output_file(args.out, "--out")
    export_scene_xml(load_scenario(args.scenario), args.out, args.trial_seed)
    print(f"MJCF scene → {args.out} (open it with `python -m mujoco.viewer --mjcf {args.out}`)")


def cmd_calibrate(args: argparse.Namespace) -> None:
    from memoguard.sim.physics.calibrate import calibrate
    from memoguard.sim.physics.settings import PhysicsConfig
    check_output_file(args.out, "--out")
    table = calibrate(args.trials, args.seed, cfg=PhysicsConfig())
    write_json_atomic(args.out, table)
    print(json.dumps(table["summary"], indent=2))


def cmd_calibrate_graph(args: argparse.Namespace) -> None:
    from memoguard.sim.eval.graph_calibration import measure_graph_parameters
    check_output_file(args.out, "--out")
    table = measure_graph_parameters(args.trials, args.seed)
    write_json_atomic(args.out, table)
    for obstacle, row in table["cells"].items():
        for visibility, c in row.items():
            print(f"{obstacle:>16} {visibility:>9}: success {c['success_rate']:.2f} {c['success_ci95']}, energy ×"
                  f"{c['energy_ratio']:.2f}, {c['time_s']:.1f} s, confidence {c['confidence_change']:+.3f}, "
                  f"retry success {c['retry_success_rate']}")
    print(f"→ {args.out}: use with `memoguard eval … --world graph --world-config {args.out}`")


def cmd_view(args: argparse.Namespace) -> None:
    path = Path(args.file)
    if not path.is_file():
        raise MemoGuardError(f"{path}: no such recording")
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or sys.platform == "darwin"):
        raise MemoGuardError("no display here: copy the .rrd to a machine with a screen and run `rerun FILE`")
    viewer = shutil.which("rerun")
    if viewer is None:
        raise MemoGuardError("the Rerun viewer is not on PATH (pip install rerun-sdk==0.41.0)")
    subprocess.run([viewer, str(path)], check=False)


# --- parser --------------------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    """Usage errors as one line naming the argument (exit 2), like every other bad input."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="memoguard", description=__doc__)
    parser.add_argument("--version", action="version", version=f"%(prog)s {memoguard.__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    workers = {"type": _positive_int("--workers"), "default": 1,
               "help": "worker processes, at most one per trial (default %(default)s)"}

    p = sub.add_parser("demo", help="the main job, small and complete, on embedded defaults")
    p.add_argument("--out", default="memoguard_demo", help="output folder (default %(default)s)")
    p.add_argument("--per-family", type=_positive_int("--per-family"), default=20,
                   help="clean scenarios generated per map family (default %(default)s)")
    p.add_argument("--bank-trials", type=_positive_int("--bank-trials"), default=20,
                   help="nominal missions per filtered scenario for the bank (default %(default)s)")
    p.add_argument("--trials", type=_positive_int("--trials"), default=5,
                   help="evaluation trials per trap scenario and policy (default %(default)s)")
    p.add_argument("--check-traps", type=int, default=3, metavar="N",
                   help="traps of the closing physical check (graph and MuJoCo worlds); 0 skips it "
                        "(default %(default)s)")
    p.add_argument("--workers", **{**workers, "default": min(2, os.cpu_count() or 1)})
    _add_common(p, world=False)
    p.set_defaults(func=cmd_demo)

    scen = sub.add_parser("scenarios", help="generate clean scenarios, filter them, make traps").add_subparsers(
        dest="scenarios_command", required=True, parser_class=_Parser)
    p = scen.add_parser("generate", help="clean → filtered → traps under --out")
    p.add_argument("--out", required=True, help="output folder: DIR/clean, DIR/filtered, DIR/traps (required)")
    p.add_argument("--per-family", type=_positive_int("--per-family"), default=100,
                   help="clean scenarios per map family (default %(default)s)")
    p.add_argument("--filter-policy", default="always_reasoning",
                   help="policy whose success rate filters the clean scenarios (default %(default)s)")
    p.add_argument("--filter-trials", type=_positive_int("--filter-trials"), default=20,
                   help="trials per clean scenario for the filter (default %(default)s)")
    p.add_argument("--workers", **workers)
    p.add_argument("--family", action="append", metavar="FILE",
                   help="a family file (TOML or JSON; repeatable) to generate instead of the default, the three "
                        "paper families")
    _add_common(p, world=False)
    p.set_defaults(func=cmd_scenarios_generate)
    p = scen.add_parser("traps", help="the three trap variants of given clean scenarios")
    p.add_argument("paths", nargs="+", help="clean scenario files or folders (searched for scenario_*.json)")
    p.add_argument("--out", required=True, help="output folder: DIR/<family>/<trap>/scenario_*.json (required)")
    p.add_argument("--family", action="append", metavar="FILE",
                   help="a family file (repeatable) for scenarios of other families than the default, the three "
                        "paper ones")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help="seed of the trap variants (default %(default)s)")
    p.set_defaults(func=cmd_scenarios_traps)

    mem = sub.add_parser("memory", help="memory banks").add_subparsers(
        dest="memory_command", required=True, parser_class=_Parser)
    p = mem.add_parser("build", help="extract a memory bank from rollouts")
    p.add_argument("--scenarios", nargs="+", required=True,
                   help="clean scenario files or folders to roll out (required)")
    p.add_argument("--out", required=True, help="the bank file to write: JSON, or columnar binary when it ends in .npz (required)")
    p.add_argument("--policy", default=None,
                   help="rollout policies, comma-separated (default: inspect_alternate_viewpoint,follow_planner)")
    p.add_argument("--trials", type=_positive_int("--trials"), default=50,
                   help="rollouts per scenario and policy (default %(default)s)")
    p.add_argument("--workers", **workers)
    _add_common(p)
    _add_fallback(p)
    p.set_defaults(func=cmd_memory_build)
    from memoguard.viz.cli_plus import add_guard_option, add_memory_commands, add_online_option
    add_memory_commands(mem, _add_common, _add_fallback, _run_spec)

    p = sub.add_parser("run", help="one trial of one scenario")
    p.add_argument("scenario", help="a scenario file")
    p.add_argument("--policy", required=True, help="the policy to run (required)")
    p.add_argument("--memory", default=None, metavar="BANK", help="memory bank file, for memory policies (default: none)")
    p.add_argument("--out", default=None, help="write the trial with its step records as JSON (default: not written)")
    p.add_argument("--rrd", default=None, help="write a Rerun recording of the trial (default: not recorded)")
    _add_common(p)
    _add_fallback(p)
    add_guard_option(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("eval", help="evaluate policies on scenario sets (resumable)")
    p.add_argument("paths", nargs="+", help="scenario files or folders (searched for scenario_*.json)")
    p.add_argument("--policies", required=True,
                   help="comma-separated, or 'paper' for the four paper policies (required)")
    p.add_argument("--memory", default=None, metavar="BANK", help="memory bank file, for memory policies (default: none)")
    p.add_argument("--trials", type=_positive_int("--trials"), default=1,
                   help="trials per scenario and policy (default %(default)s)")
    p.add_argument("--workers", **{**workers, "help": "worker processes, or Ray tasks in flight, at most one per "
                                                      "trial (default %(default)s)"})
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local process pool (default) or Ray (pip install 'memoguard[ray]')")
    p.add_argument("--ray-address", default=None,
                   help="with --backend ray: auto, ray://HEAD:10001 or HOST:PORT of an existing cluster "
                        "(default: start a local Ray instance for the run)")
    p.add_argument("--out", required=True,
                   help="output folder: results.jsonl, summary.json, table.md, manifest.json (required); "
                        "rerun into it to resume the same run")
    p.add_argument("--force-new", action="store_true",
                   help="start over when --out holds another run: its files move to --out/replaced-<time>/ "
                        "(default: refuse, naming what differs)")
    p.add_argument("--no-steps", action="store_true",
                   help="keep only trial summaries in results.jsonl (default: with step records)")
    p.add_argument("--rrd-dir", default=None,
                   help="write a Rerun recording per recorded trial into this folder (default: none)")
    p.add_argument("--rrd-every", type=_positive_int("--rrd-every"), default=1,
                   help="record every N-th trial (default: all)")
    _add_common(p)
    _add_fallback(p)
    add_guard_option(p)
    add_online_option(p)
    p.add_argument("--bootstrap", type=_positive_int("--bootstrap"), default=2000,
                   help="with several --world: bootstrap replicates of the comparison's intervals "
                        "(default %(default)s)")
    for action in p._actions:
        if action.dest == "world":
            action.help = ("graph or physical, or a comma list (graph,physical): the same trials in each world into "
                           "--out/<world>/ and their paired comparison, --out/comparison.md and .json "
                           "(default %(default)s)")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("compare", help="paired comparison of two eval folders (e.g. graph vs physical)")
    p.add_argument("dir_a", metavar="DIR_A", help="an eval folder (holding results.jsonl): the reference, A")
    p.add_argument("dir_b", metavar="DIR_B", help="an eval folder of the same scenarios and policies: B")
    p.add_argument("--out", required=True, metavar="FILE.md", help="the Markdown table to write (required)")
    p.add_argument("--json", default=None, metavar="FILE.json",
                   help="also write the comparison as JSON (default: not written)")
    p.add_argument("--bootstrap", type=_positive_int("--bootstrap"), default=2000,
                   help="bootstrap replicates over scenarios (default %(default)s)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help="seed of the bootstrap (default %(default)s)")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("check", help="verify a claims file's claims in the graph and physical worlds (a CI gate)",
                       description="Runs the claims file's sweep (resumable; a different sweep in the same --out is "
                                   "refused), judges each claim with a scenario-bootstrap interval and writes "
                                   "DIR/report.md, DIR/safety_efficiency.png, DIR/recordings/ and, with --junit, a "
                                   "JUnit XML file. Exit 0: every claim holds; 1: a claim fails; 3: none fails but one "
                                   "is inconclusive (see --inconclusive); 2: bad input.")
    p.add_argument("claims", help="the claims file (TOML; paths in it are relative to its folder)")
    p.add_argument("--out", required=True, help="the check folder: DIR/<world>/ eval runs, report, recordings (required)")
    p.add_argument("--junit", default=None, metavar="FILE", help="write a JUnit XML file, one test case per claim (default: none)")
    p.add_argument("--inconclusive", choices=("report", "fail", "pass"), default="report",
                   help="an inconclusive claim: its own exit code 3 (report), a failure (fail) or a pass (pass) "
                        "(default %(default)s)")
    p.add_argument("--record-failed", type=int, default=2, metavar="N",
                   help="failed trials recorded per policy and world, besides every accepted-memory violation "
                        "(default %(default)s)")
    p.add_argument("--rrd-every", type=_positive_int("--rrd-every"), default=None, metavar="N",
                   help="also record every N-th trial of the sweep into DIR/recordings/<world>/every/ (default: no)")
    p.add_argument("--bootstrap", type=_positive_int("--bootstrap"), default=2000,
                   help="bootstrap replicates of each claim's interval (default %(default)s)")
    from memoguard.config import AuditConfig
    p.add_argument("--audit-replays", type=int, default=AuditConfig.false_reject_samples, metavar="N",
                   help="rejected memories replayed counterfactually by the physical audit to estimate false "
                        "rejects, one trial each (default %(default)s)")
    p.add_argument("--workers", **workers)
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="where trials run (default %(default)s)")
    p.add_argument("--ray-address", default=None, help="Ray cluster address, with --backend ray (default: a local "
                                                         "Ray instance)")
    add_guard_option(p)
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("scene", help="write the MJCF scene a scenario becomes")
    p.add_argument("scenario", help="a scenario file")
    p.add_argument("--out", required=True, help="the MJCF file to write (required)")
    p.add_argument("--trial-seed", type=int, default=0,
                   help="place the debris a physical trial with this world seed met (a results line's "
                        "\"seed\"; default %(default)s)")
    p.set_defaults(func=cmd_scene)

    p = sub.add_parser("calibrate", help="physical energy/time per edge state vs graph cost")
    p.add_argument("--trials", type=_positive_int("--trials"), default=1,
                   help="drives per edge state (default %(default)s)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help="base seed (default %(default)s)")
    p.add_argument("--out", required=True, help="the calibration table to write, JSON (required)")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("calibrate-graph", help="the graph world's transition model measured in the physical world")
    p.add_argument("--trials", type=_positive_int("--trials"), default=20,
                   help="crossings per obstacle state × visibility (default %(default)s)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help="base seed (default %(default)s)")
    p.add_argument("--out", required=True, help="the graph-parameters file to write, JSON (required)")
    p.set_defaults(func=cmd_calibrate_graph)

    p = sub.add_parser("view", help="open a recording in the Rerun viewer")
    p.add_argument("file", help="a Rerun recording (.rrd)")
    p.set_defaults(func=cmd_view)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", MUJOCO_GL_DEFAULT)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
    except (MemoGuardError, OSError, UnicodeDecodeError) as err:
        print(f"memoguard: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        per_world = args.func is cmd_check or (args.func is cmd_eval and "," in args.world)
        results = Path(args.out) / ("<world>" if per_world else "") / "results.jsonl"
        kept = f"; finished trials are kept in {results}" if args.func in (cmd_eval, cmd_check) else ""
        print(f"memoguard: interrupted{kept}", file=sys.stderr)
        return 130
    return code if isinstance(code, int) else 0


def _one_line(err: Exception) -> str:
    """The message of a bad-input error, or of a file-system one (naming its path and cause), on one bounded line."""
    if isinstance(err, OSError) and not isinstance(err, MemoGuardError):
        names = " → ".join(str(n) for n in (err.filename, err.filename2) if n is not None)
        text = f"{names}: {err.strerror or err}" if names else f"{err.strerror or err}"
    elif isinstance(err, UnicodeDecodeError):
        text = f"an input is not UTF-8 text ({err.reason} at byte {err.start})"
    else:
        text = str(err)
    text = " ".join(text.split())
    return text if len(text) <= ERROR_LINE_CHARS else text[:ERROR_LINE_CHARS] + " …"


if __name__ == "__main__":
    sys.exit(main())
