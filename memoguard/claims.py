"""Claims about sweep results, checked with confidence intervals: the core of `memoguard check`.

A claims file (TOML) names the sweep to run (scenarios, memory bank, policies, worlds, trials, seed)
and the claims its results must bear out, each a comparison in a small expression language:

    memo_guard.safety_violation <= 0.5 * top1_reuse.safety_violation
    abs(physical.memo_guard.mission_success - graph.memo_guard.mission_success) <= 5

The language is parsed by `ast` and only a whitelist is accepted (it is never eval'd): comparisons
(chains allowed) at the top, + - * / and unary - between numbers, numeric literals, abs/min/max with
positional arguments, and dotted names `policy.metric`, `world.policy.metric`, `audit.field` and
`world.audit.field` (bare forms refer to the claim's `world`, by default the sweep's only world). `and`/`or`/`not` are refused: each
condition is its own claim, so a report names exactly which one failed.

A claim's verdict is *holds*, *fails* or *inconclusive*: its margin (positive = holds) has a
percentile bootstrap interval over scenarios, and only an interval wholly on one side decides. Small
sweeps are thus not mistaken for evidence. A margin the data leave undefined (a division by a value
that is 0 at the point or in a replicate) decides nothing: inconclusive, with the reason naming it.
"""

from __future__ import annotations

import ast
import json
import math
import os
from dataclasses import dataclass, field
from enum import StrEnum
from types import MappingProxyType
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from memoguard.errors import QUOTED_CHARS, MemoGuardError, bounded, quoted
from memoguard.jsonfile import read_table
from memoguard.overrides import suggest
from memoguard.stats import BOOTSTRAP, CONFIDENCE, percentile_interval, pooled_means, resample_counts

WORLDS = ("graph", "physical")
"""The worlds a sweep can run in."""

AUDIT_WORLDS = ("physical",)
"""The worlds whose eval writes audit.json (the graph world has no realised cost to audit)."""

PERCENT_METRICS = ("mission_success", "target_inspected", "battery_depletion", "safety_violation")
"""summary.json's per-policy rates: 100 × the mean of the 0/1 trial values."""

MEAN_METRICS = ("fallback_calls", "execution_cost", "fallback_time_s", "fallback_energy_j")
"""summary.json's per-policy per-trial means."""

METRICS = PERCENT_METRICS + MEAN_METRICS

AUDIT_FIELDS = ("median_abs_cost_error_pct", "p90_abs_cost_error_pct", "accepted_reuses", "false_accepts",
                "false_accept_rate", "topology_violation_rate", "outcome_violation_rate", "outcome_success_gap",
                "resource_violation_rate", "false_reject_rate")
"""audit.json's top-level numbers."""

AUDIT = "audit"
"""The name that makes `audit.field` an audit value rather than a policy's metric."""

FUNCTIONS = {"abs": (1, 1), "min": (2, None), "max": (2, None)}
"""The callable functions and their (least, most) argument counts."""

COMPARISONS = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
ARITHMETIC = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}

TOP_LEVEL_KEYS = ("scenarios", "memory", "policies", "worlds", "seed", "trials", "claim")
CLAIM_KEYS = ("name", "world", "expr")


# ---------------------------------------------------------------- expressions


@dataclass(frozen=True)
class Number:
    value: float


@dataclass(frozen=True)
class Ref:
    """A value from the results: `metric` of `subject` (a policy, or "audit") in `world`."""

    world: str
    subject: str
    metric: str

    def __str__(self) -> str:
        return f"{self.world}.{self.subject}.{self.metric}"


@dataclass(frozen=True)
class Negate:
    operand: Term


@dataclass(frozen=True)
class Arithmetic:
    op: str
    left: Term
    right: Term


@dataclass(frozen=True)
class Call:
    func: str
    args: tuple[Term, ...]


Term = Number | Ref | Negate | Arithmetic | Call


@dataclass(frozen=True)
class Expression:
    """A parsed claim: `terms[0] ops[0] terms[1] ops[1] …`, every name resolved to a world-qualified Ref."""

    text: str
    terms: tuple[Term, ...]
    ops: tuple[str, ...]

    def refs(self) -> frozenset[Ref]:
        """Every result value the claim reads: what the sweep must produce."""
        return frozenset(r for t in self.terms for r in _refs(t))


def _refs(term: Term) -> list[Ref]:
    if isinstance(term, Ref):
        return [term]
    if isinstance(term, Negate):
        return _refs(term.operand)
    if isinstance(term, Arithmetic):
        return _refs(term.left) + _refs(term.right)
    if isinstance(term, Call):
        return [r for a in term.args for r in _refs(a)]
    return []


def parse_expression(text: str, *, policies: Sequence[str], worlds: Sequence[str],
                     world: str | None = None) -> Expression:
    """`text` as an Expression over `policies` in `worlds`, bare names in `world`; else a MemoGuardError."""
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as err:
        raise MemoGuardError(f"not an expression ({err.msg} at column {err.offset})") from None
    except (ValueError, RecursionError):  # a NUL byte; nesting too deep
        raise MemoGuardError("not an expression") from None
    body = tree.body
    if not isinstance(body, ast.Compare):
        raise MemoGuardError(f"a claim must be a comparison (<, <=, >, >=, ==, !=), got {_describe(body)}")
    parser = _Parser(tuple(policies), tuple(worlds), world)
    ops = []
    for op in body.ops:
        if type(op) not in COMPARISONS:
            raise MemoGuardError(f"unsupported comparison {_describe_op(op)}; use <, <=, >, >=, == or !=")
        ops.append(COMPARISONS[type(op)])
    terms = tuple(parser.term(node) for node in [body.left, *body.comparators])
    expr = Expression(text, terms, tuple(ops))
    if not expr.refs():
        raise MemoGuardError("the comparison reads no result (only numbers)")
    return expr


@dataclass(frozen=True)
class _Parser:
    policies: tuple[str, ...]
    worlds: tuple[str, ...]
    world: str | None

    def term(self, node: ast.AST) -> Term:
        if isinstance(node, ast.Constant):
            value = node.value
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise MemoGuardError(f"unsupported constant {quoted(value)}; only numbers")
            if not math.isfinite(value):
                raise MemoGuardError(f"unsupported constant {quoted(value)}; only finite numbers")
            return Number(float(value))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return Negate(self.term(node.operand))
        if isinstance(node, ast.BinOp) and type(node.op) in ARITHMETIC:
            return Arithmetic(ARITHMETIC[type(node.op)], self.term(node.left), self.term(node.right))
        if isinstance(node, ast.Call):
            return self.call(node)
        if isinstance(node, ast.Attribute):
            return self.ref(node)
        if isinstance(node, ast.Name):
            raise MemoGuardError(f"bare name {node.id!r}; a value is policy.metric, world.policy.metric, "
                                 f"audit.field or world.audit.field")
        raise MemoGuardError(f"unsupported {_describe(node)}")

    def call(self, node: ast.Call) -> Call:
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            shown = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
            raise MemoGuardError(f"unsupported function {quoted(shown)}; only {bounded(FUNCTIONS)}")
        name = node.func.id
        if node.keywords or any(isinstance(a, ast.Starred) for a in node.args):
            raise MemoGuardError(f"{name}() takes positional arguments only")
        least, most = FUNCTIONS[name]
        if len(node.args) < least or (most is not None and len(node.args) > most):
            wanted = f"{least}" if least == most else f"at least {least}"
            raise MemoGuardError(f"{name}() takes {wanted} argument(s), got {len(node.args)}")
        return Call(name, tuple(self.term(a) for a in node.args))

    def ref(self, node: ast.Attribute) -> Ref:
        parts = [node.attr]
        inner: ast.AST = node.value
        while isinstance(inner, ast.Attribute):
            parts.append(inner.attr)
            inner = inner.value
        if not isinstance(inner, ast.Name):
            raise MemoGuardError(f"unsupported attribute access on {_describe(inner)}")
        parts.append(inner.id)
        parts.reverse()
        text = ".".join(parts)
        if len(parts) == 3:
            world, subject, metric = parts
            self._check_world(world, text)
        elif len(parts) == 2:
            subject, metric = parts
            if subject in WORLDS:
                missing = f"{text}.METRIC" if metric in self.policies else f"{subject}.POLICY.{metric}"
                raise MemoGuardError(f"'{text}' is incomplete; write {missing}")
            if self.world is None:
                raise MemoGuardError(f"'{text}' needs a world: set the claim's world or write "
                                     f"{self.worlds[0]}.{text}")
            world = self.world
        else:
            raise MemoGuardError(f"unsupported name '{text}'; a value is policy.metric, world.policy.metric, "
                                 f"audit.field or world.audit.field")
        if subject == AUDIT:
            if metric not in AUDIT_FIELDS:
                raise MemoGuardError(f"unknown name '{text}'; {suggest(metric, AUDIT_FIELDS)}")
            if world not in AUDIT_WORLDS:
                raise MemoGuardError(f"'{text}': audit fields exist only in the {bounded(AUDIT_WORLDS)} world")
        else:
            if subject not in self.policies:
                raise MemoGuardError(f"unknown policy {subject!r} in '{text}' (not in policies); "
                                     f"{suggest(subject, self.policies)}")
            if metric not in METRICS:
                raise MemoGuardError(f"unknown name '{text}'; {suggest(metric, METRICS)}")
        return Ref(world, subject, metric)

    def _check_world(self, world: str, text: str) -> None:
        if world not in WORLDS:
            raise MemoGuardError(f"unknown world {world!r} in '{text}'; {suggest(world, WORLDS)}")
        if world not in self.worlds:
            raise MemoGuardError(f"world {world!r} in '{text}' is not in worlds ({bounded(self.worlds)})")


def _describe(node: ast.AST) -> str:
    """The offending construct, named for an error line."""
    if isinstance(node, ast.BoolOp):
        word = "and" if isinstance(node.op, ast.And) else "or"
        return f"'{word}' (not supported: write each condition as its own claim)"
    if isinstance(node, ast.UnaryOp):
        return f"unary {type(node.op).__name__} in {quoted(ast.unparse(node))}"
    if isinstance(node, ast.BinOp):
        return f"operator {type(node.op).__name__} in {quoted(ast.unparse(node))}"
    if isinstance(node, ast.Compare):
        return f"nested comparison {quoted(ast.unparse(node))}"
    return f"{type(node).__name__.lower()} {quoted(ast.unparse(node))}"


def _describe_op(op: ast.cmpop) -> str:
    return {ast.In: "'in'", ast.NotIn: "'not in'", ast.Is: "'is'", ast.IsNot: "'is not'"}.get(type(op), "")


# ---------------------------------------------------------------- the claims file


@dataclass(frozen=True)
class Claim:
    """One named comparison; `world` is what bare names mean (the claim's, or a single-world sweep's only world;
    None when every name in `expr` has its world)."""

    name: str
    world: str | None
    expr: Expression


@dataclass(frozen=True)
class ClaimsFile:
    """The sweep to run and the claims to check. Scenario and memory paths are as written (relative to
    the claims file's folder is the CLI's choice); policy names are checked against the registry by
    the sweep, not here, so this module needs no policy plug-ins."""

    scenarios: tuple[str, ...]
    memory: str | None
    policies: tuple[str, ...]
    worlds: tuple[str, ...]
    seed: int
    trials: Mapping[str, int]
    claims: tuple[Claim, ...]


def load_claims(path: str | os.PathLike) -> ClaimsFile:
    """The claims file at `path`; any bad entry is a one-line MemoGuardError naming the file and field."""
    where = str(path)
    doc = read_table(path, "claims file")
    if not isinstance(doc, dict):
        raise MemoGuardError(f"{where}: expected a table, got {type(doc).__name__}")
    for key in doc:
        if key not in TOP_LEVEL_KEYS:
            raise MemoGuardError(f"{where}: {key}: unknown key; {suggest(key, TOP_LEVEL_KEYS)}")
    scenarios = _strings(doc, "scenarios", where)
    memory = doc.get("memory")
    if memory is not None and (not isinstance(memory, str) or not memory):
        raise MemoGuardError(f"{where}: memory: expected a path string, got {quoted(memory)}")
    policies = _strings(doc, "policies", where)
    for policy in policies:
        if not policy.isidentifier() or policy == AUDIT or policy in WORLDS:
            raise MemoGuardError(f"{where}: policies: {policy!r} cannot be named in a claim (not an identifier, "
                                 f"or the reserved {AUDIT!r} or a world name)")
    worlds = _strings(doc, "worlds", where)
    for world in worlds:
        if world not in WORLDS:
            raise MemoGuardError(f"{where}: worlds: unknown world {world!r}; {suggest(world, WORLDS)}")
    seed = doc.get("seed", 0)
    if not _is_int(seed) or seed < 0:
        raise MemoGuardError(f"{where}: seed: expected a whole number >= 0 (it seeds the bootstrap), got {quoted(seed)}")
    trials = _trials(doc, worlds, where)
    claims = _claims(doc, policies, worlds, where)
    return ClaimsFile(scenarios, memory, policies, worlds, seed, trials, claims)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _strings(doc: dict, key: str, where: str) -> tuple[str, ...]:
    """A required non-empty list of distinct non-empty strings."""
    if key not in doc:
        raise MemoGuardError(f"{where}: {key}: missing (a list of strings)")
    value = doc[key]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        raise MemoGuardError(f"{where}: {key}: expected a non-empty list of strings, got {quoted(value)}")
    repeated = sorted({v for v in value if value.count(v) > 1})
    if repeated:
        raise MemoGuardError(f"{where}: {key}: listed twice: {bounded(repeated)}")
    return tuple(value)


def _quote_name(name: str) -> str:
    """"name" as an error line shows a claim: double quotes, escapes (a newline stays one line), cut short."""
    text = json.dumps(name, ensure_ascii=False)
    return text if len(text) <= QUOTED_CHARS else text[:QUOTED_CHARS] + '…"'


def _trials(doc: dict, worlds: tuple[str, ...], where: str) -> Mapping[str, int]:
    table = doc.get("trials")
    if not isinstance(table, dict):
        raise MemoGuardError(f"{where}: trials: expected a table of trials per world, got {quoted(table)}")
    for world, count in table.items():
        if world not in worlds:
            raise MemoGuardError(f"{where}: trials.{world}: not in worlds ({bounded(worlds)})")
        if not _is_int(count) or count < 1:
            raise MemoGuardError(f"{where}: trials.{world}: expected a whole number ≥ 1, got {quoted(count)}")
    missing = [w for w in worlds if w not in table]
    if missing:
        raise MemoGuardError(f"{where}: trials: missing for {bounded(missing)}")
    return MappingProxyType(dict(table))


def _claims(doc: dict, policies: tuple[str, ...], worlds: tuple[str, ...], where: str) -> tuple[Claim, ...]:
    tables = doc.get("claim")
    if not isinstance(tables, list) or not tables:
        raise MemoGuardError(f"{where}: claim: expected one or more [[claim]] tables")
    claims: list[Claim] = []
    for index, table in enumerate(tables, 1):
        label = f"{where}: claim[{index}]"
        if not isinstance(table, dict):
            raise MemoGuardError(f"{label}: expected a table, got {quoted(table)}")
        name = table.get("name")
        if not isinstance(name, str) or not name.strip():
            raise MemoGuardError(f"{label}: name: expected a non-empty string, got {quoted(name)}")
        label = f"{label} {_quote_name(name)}"
        for key in table:
            if key not in CLAIM_KEYS:
                raise MemoGuardError(f"{label}: {key}: unknown key; {suggest(key, CLAIM_KEYS)}")
        if any(c.name == name for c in claims):
            raise MemoGuardError(f"{label}: name: used by an earlier claim")
        world = table.get("world")
        if world is not None:
            if not isinstance(world, str):
                raise MemoGuardError(f"{label}: world: expected a string, got {quoted(world)}")
            if world not in WORLDS:
                raise MemoGuardError(f"{label}: world: unknown world {world!r}; {suggest(world, WORLDS)}")
            if world not in worlds:
                raise MemoGuardError(f"{label}: world: {world!r} is not in worlds ({bounded(worlds)})")
        elif len(worlds) == 1:
            world = worlds[0]  # a single-world sweep: bare names can mean nothing else
        text = table.get("expr")
        if not isinstance(text, str) or not text.strip():
            raise MemoGuardError(f"{label}: expr: expected a non-empty string, got {quoted(text)}")
        try:
            expr = parse_expression(text, policies=policies, worlds=worlds, world=world)
        except MemoGuardError as err:
            raise MemoGuardError(f"{label}: expr: {err}") from None
        claims.append(Claim(name, world, expr))
    return tuple(claims)


# ---------------------------------------------------------------- evaluation


class Verdict(StrEnum):
    HOLDS = "holds"
    FAILS = "fails"
    INCONCLUSIVE = "inconclusive"


_SEVERITY = {Verdict.HOLDS: 0, Verdict.INCONCLUSIVE: 1, Verdict.FAILS: 2}


@dataclass(frozen=True)
class ClaimData:
    """A sweep's results as claims read them.

    `trials[world][policy][scenario_id]` lists that scenario's per-trial metrics (a mapping with the
    METRICS keys, booleans allowed; `dataclasses.asdict(TrialMetrics)` fits), so intervals can
    resample scenarios. `audit[world]` is that world's audit.json: audit values are taken as fixed
    (they pool steps across all trials and a sweep keeps no per-scenario breakdown to resample).
    """

    trials: Mapping[str, Mapping[str, Mapping[str, Sequence[Mapping[str, Any]]]]]
    audit: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)


@dataclass(frozen=True)
class ClaimResult:
    """A claim's verdict with the comparison that decided it (the worst link of a chain): the point
    values of its two sides, its margin (positive = holds) and the margin's bootstrap interval."""

    name: str
    verdict: Verdict
    value_lhs: float
    value_rhs: float
    margin: float
    interval: tuple[float, float]
    expr_text: str
    undefined: str = ""
    """Why the margin is undefined (e.g. "undefined: top1_reuse.fallback_calls is 0 in the data"), which makes
    the verdict inconclusive whatever the numbers; empty when it is defined."""


def evaluate(claim: Claim, samples: ClaimData, *, bootstrap: int = BOOTSTRAP, seed: int = 0,
             confidence: float = CONFIDENCE) -> ClaimResult:
    """The claim's verdict on `samples`.

    Point values pool trials as summary.json does (rates: 100 × the mean of 0/1 values; others: the
    mean). The interval is the percentile bootstrap of the margin over `bootstrap` replicates, each
    drawing the scenarios with replacement once for every policy and world, so paired comparisons keep
    their pairing. For <, <=, >, >= the verdict holds (fails) when the interval lies wholly on the
    holding (failing) side, else it is inconclusive; the margin of `a <= b` is b - a. == and != are
    judged on the point values alone (the interval of a continuous statistic almost never sits on one
    point), their margin is -|a - b| resp. |a - b| and their interval the point (margin, margin). A
    margin that is not a finite number at the point, or (for <, <=, >, >=) in a replicate, is undefined:
    inconclusive, `undefined` naming the cause. One scenario gives a point interval:
    scenario-to-scenario variation cannot be estimated from one.
    """
    if not _is_int(bootstrap) or bootstrap < 1:
        raise MemoGuardError(f"bootstrap: expected a whole number ≥ 1, got {quoted(bootstrap)}")
    if not 0.0 < confidence < 1.0:
        raise MemoGuardError(f"confidence: expected a number between 0 and 1, got {quoted(confidence)}")
    expr = claim.expr
    values = resampled(claim.expr.refs(), samples, bootstrap, seed, claim.name)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # undefined values are named below
        sides = [_evaluate_term(t, values) for t in expr.terms]
        margins = [_margin(op, lhs, rhs) for op, lhs, rhs in zip(expr.ops, sides, sides[1:])]
    links = []
    for op, lhs, rhs, m in zip(expr.ops, sides, sides[1:], margins):
        point = float(m[0])
        undefined = _undefined(op, m, expr, values, claim.world)
        if undefined:
            nan = float("nan")
            return ClaimResult(claim.name, Verdict.INCONCLUSIVE, float(lhs[0]), float(rhs[0]), point, (nan, nan),
                               expr.text, undefined)
        if op in ("==", "!="):
            interval = (point, point)
            verdict = Verdict.HOLDS if (point == 0 if op == "==" else point > 0) else Verdict.FAILS
        else:
            lo, hi = percentile_interval(m[1:], confidence)
            interval = (lo, hi)
            verdict = _verdict(op, lo, hi)
        links.append((verdict, point, float(lhs[0]), float(rhs[0]), interval))
    verdict, margin, lhs, rhs, interval = max(links, key=lambda link: (_SEVERITY[link[0]], -link[1]))
    return ClaimResult(claim.name, verdict, lhs, rhs, margin, interval, expr.text)


def _undefined(op: str, margin: np.ndarray, expr: Expression, values: Mapping[Ref, np.ndarray],
               world: str | None) -> str:
    """Why a link's margin is undefined at the point or, for an interval-judged link, in a replicate
    (empty when it is defined everywhere it is judged): the values that are 0 below a division, or
    undefined themselves."""
    judged = margin[:1] if op in ("==", "!=") else margin
    rows = ~np.isfinite(judged)
    if not rows.any():
        return ""
    if rows[0]:
        rows, where = np.arange(len(judged)) == 0, "in the data"
    else:
        where = f"in {int(rows.sum())} of {len(judged) - 1} bootstrap replicates (resampled scenarios)"
    causes = []
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for term in (d for t in expr.terms for d in _divisors(t)):
            if (_evaluate_term(term, values)[: len(rows)][rows] == 0).any():
                causes.append(f"{_text(term, world)} is 0")
    causes += [f"{_text(r, world)} has no trials" for r in sorted(expr.refs(), key=str)
               if np.isnan(values[r][: len(rows)][rows]).any()]
    causes = list(dict.fromkeys(causes)) or ["the margin is not a finite number"]
    return f"undefined: {', '.join(causes)} {where}"


def _divisors(term: Term) -> list[Term]:
    """Every term something is divided by, outermost first."""
    if isinstance(term, Negate):
        return _divisors(term.operand)
    if isinstance(term, Arithmetic):
        return ([term.right] if term.op == "/" else []) + _divisors(term.left) + _divisors(term.right)
    if isinstance(term, Call):
        return [d for a in term.args for d in _divisors(a)]
    return []


def _text(term: Term, world: str | None) -> str:
    """A term as a claim would write it (names in the claim's own world without their world)."""
    if isinstance(term, Number):
        return f"{term.value:g}"
    if isinstance(term, Ref):
        return f"{term.subject}.{term.metric}" if term.world == world else str(term)
    if isinstance(term, Negate):
        inner = _text(term.operand, world)
        return f"-({inner})" if isinstance(term.operand, Arithmetic) else f"-{inner}"
    if isinstance(term, Arithmetic):
        left, right = (f"({_text(t, world)})" if isinstance(t, Arithmetic) else _text(t, world)
                       for t in (term.left, term.right))
        return f"{left} {term.op} {right}"
    return f"{term.func}({', '.join(_text(a, world) for a in term.args)})"


def _verdict(op: str, lo: float, hi: float) -> Verdict:
    strict = op in ("<", ">")
    if lo > 0 or (not strict and lo >= 0):
        return Verdict.HOLDS
    if hi < 0 or (strict and hi <= 0):
        return Verdict.FAILS
    return Verdict.INCONCLUSIVE


def _margin(op: str, lhs: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """The margin (positive = holds) at the point (index 0) and in every replicate (the rest)."""
    if op in ("<", "<="):
        return rhs - lhs
    if op in (">", ">="):
        return lhs - rhs
    return -np.abs(lhs - rhs) if op == "==" else np.abs(lhs - rhs)


def _evaluate_term(term: Term, values: Mapping[Ref, np.ndarray]) -> np.ndarray:
    if isinstance(term, Number):
        return np.full(len(next(iter(values.values()))), term.value)
    if isinstance(term, Ref):
        return values[term]
    if isinstance(term, Negate):
        return -_evaluate_term(term.operand, values)
    if isinstance(term, Arithmetic):
        left, right = _evaluate_term(term.left, values), _evaluate_term(term.right, values)
        return {"+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide}[term.op](left, right)
    args = [_evaluate_term(a, values) for a in term.args]
    if term.func == "abs":
        return np.abs(args[0])
    return (np.minimum if term.func == "min" else np.maximum).reduce(args)


def resampled(refs: Iterable[Ref], samples: ClaimData, bootstrap: int, seed: int,
              name: str = "") -> dict[Ref, np.ndarray]:
    """Each Ref's value at the point (index 0) and in each of the `bootstrap` replicates, all replicates
    drawing the same scenarios (`name` names the claim in errors)."""
    refs = sorted(refs, key=str)
    series = {r: _series(name, r, samples) for r in refs if r.subject != AUDIT}
    scenario_ids = {tuple(sorted(s)) for s in series.values()}
    if len(scenario_ids) > 1:
        shown = "; ".join(f"{r}: {bounded(sorted(s))}" for r, s in series.items())
        raise MemoGuardError(f"claim {name!r}: the results it compares cover different scenarios ({shown})")
    scenarios = next(iter(scenario_ids), ())
    # counts[b, k]: how often replicate b drew scenario k; row 0 is the sample itself.
    k = len(scenarios)
    counts = np.vstack([np.ones((1, k)), resample_counts(k, bootstrap, seed)]) if k else None
    out: dict[Ref, np.ndarray] = {}
    for ref in refs:
        if ref.subject == AUDIT:
            out[ref] = np.full(bootstrap + 1, _audit_value(name, ref, samples))
            continue
        per_scenario = series[ref]
        sums = np.array([sum(_trial_value(name, ref, t) for t in per_scenario[s]) for s in scenarios])
        sizes = np.array([len(per_scenario[s]) for s in scenarios], dtype=float)
        # NaN in a replicate that drew only trial-less scenarios
        out[ref] = pooled_means(counts, sums, sizes, 100.0 if ref.metric in PERCENT_METRICS else 1.0)
    return out


def _series(name: str, ref: Ref, samples: ClaimData) -> Mapping[str, Sequence[Mapping[str, Any]]]:
    per_scenario = samples.trials.get(ref.world, {}).get(ref.subject)
    if not per_scenario or not any(per_scenario.values()):
        raise MemoGuardError(f"claim {name!r}: no trials of {ref.subject} in the {ref.world} world")
    return per_scenario


def _trial_value(name: str, ref: Ref, trial: Mapping[str, Any]) -> float:
    value = trial.get(ref.metric)
    if isinstance(value, (bool, int, float)) and math.isfinite(value):
        return float(value)
    raise MemoGuardError(f"claim {name!r}: {ref}: a trial has {quoted(value)}, not a finite number")


def _audit_value(name: str, ref: Ref, samples: ClaimData) -> float:
    audit = samples.audit.get(ref.world)
    if audit is None:
        raise MemoGuardError(f"claim {name!r}: no audit of the {ref.world} world")
    value = audit.get(ref.metric)
    if value is None:
        raise MemoGuardError(f"claim {name!r}: {ref} is unavailable (the audit measured no steps)")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MemoGuardError(f"claim {name!r}: {ref} is {quoted(value)}, not a finite number")
    return float(value)


def margin_gradient(claim: Claim, samples: ClaimData) -> dict[Ref, float]:
    """d margin / d value of each policy metric the claim reads, at the point values (of the link that
    decides the claim, as `evaluate` picks it). Negative: a larger value of that metric weighs against
    the claim — so the trial with the largest value is the one to look at when it fails. A metric whose
    slope is undefined there (the claim divides by 0) is left out."""
    refs = sorted((r for r in claim.expr.refs() if r.subject != AUDIT), key=str)
    point = {r: v[:1] for r, v in resampled(claim.expr.refs(), samples, 1, 0, claim.name).items()}
    expr = claim.expr

    def margins(values: Mapping[Ref, np.ndarray]) -> list[float]:
        with np.errstate(divide="ignore", invalid="ignore"):
            sides = [_evaluate_term(t, values) for t in expr.terms]
            return [float(_margin(op, a, b)[0]) for op, a, b in zip(expr.ops, sides, sides[1:])]

    base = margins(point)
    link = min(range(len(base)), key=lambda i: base[i])  # the tightest link
    out = {}
    for ref in refs:
        step = max(1e-6, 1e-6 * abs(float(point[ref][0])))
        nudged = margins({**point, ref: point[ref] + step})
        slope = (nudged[link] - base[link]) / step
        if math.isfinite(slope):
            out[ref] = slope
    return out
