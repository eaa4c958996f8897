"""Claims files, the expression whitelist, and bootstrap verdicts on synthetic sweep results."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from memoguard.claims import (Arithmetic, Call, Claim, ClaimData, Number, Ref, Verdict, evaluate, load_claims,
                              parse_expression)
from memoguard.errors import MemoGuardError

HEADER = """\
scenarios = ["traps/", "extra.json"]
memory = "bank.json"
policies = ["top1_reuse", "always_reasoning", "memo_guard"]
worlds = ["graph", "physical"]
seed = 3
[trials]
graph = 30
physical = 2
"""

GOOD = HEADER + """
[[claim]]
name = "MemoGuard halves violations vs Top-1, physically"
world = "physical"
expr = "memo_guard.safety_violation <= 0.5 * top1_reuse.safety_violation"
[[claim]]
name = "no false accepts"
world = "physical"
expr = "audit.false_accept_rate <= 0.02"
[[claim]]
name = "graph predicts physics"
expr = "abs(physical.memo_guard.mission_success - graph.memo_guard.mission_success) <= 5"
"""

POLICIES = ("top1_reuse", "always_reasoning", "memo_guard")
WORLDS = ("graph", "physical")


def write(tmp_path, text: str):
    path = tmp_path / "claims.toml"
    path.write_text(textwrap.dedent(text))
    return path


def refused(tmp_path, text: str) -> str:
    path = write(tmp_path, text)
    with pytest.raises(MemoGuardError) as info:
        load_claims(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}: "), message
    return message


def parse(text: str, world: str | None = "physical"):
    return parse_expression(text, policies=POLICIES, worlds=WORLDS, world=world)


def parse_error(text: str, world: str | None = "physical") -> str:
    with pytest.raises(MemoGuardError) as info:
        parse(text, world)
    assert "\n" not in str(info.value)
    return str(info.value)


# ---------------------------------------------------------------- loading


def test_a_good_file_loads_with_every_name_resolved(tmp_path):
    cf = load_claims(write(tmp_path, GOOD))
    assert cf.scenarios == ("traps/", "extra.json") and cf.memory == "bank.json"
    assert cf.policies == POLICIES and cf.worlds == WORLDS and cf.seed == 3
    assert dict(cf.trials) == {"graph": 30, "physical": 2}
    assert [c.name for c in cf.claims] == ["MemoGuard halves violations vs Top-1, physically", "no false accepts",
                                           "graph predicts physics"]
    halves, audit, predicts = cf.claims
    assert halves.world == "physical" and halves.expr.ops == ("<=",)
    assert halves.expr.terms == (Ref("physical", "memo_guard", "safety_violation"),
                                 Arithmetic("*", Number(0.5), Ref("physical", "top1_reuse", "safety_violation")))
    assert audit.expr.refs() == {Ref("physical", "audit", "false_accept_rate")}
    assert predicts.world is None
    assert predicts.expr.terms[0] == Call("abs", (Arithmetic("-", Ref("physical", "memo_guard", "mission_success"),
                                                             Ref("graph", "memo_guard", "mission_success")),))
    assert predicts.expr.text == "abs(physical.memo_guard.mission_success - graph.memo_guard.mission_success) <= 5"


def test_memory_and_seed_are_optional(tmp_path):
    text = GOOD.replace('memory = "bank.json"\n', "").replace("seed = 3\n", "")
    cf = load_claims(write(tmp_path, text))
    assert cf.memory is None and cf.seed == 0


def test_the_example_typo_is_named_with_a_suggestion(tmp_path):
    message = refused(tmp_path, GOOD.replace("audit.false_accept_rate", "audit.flase_accept_rate"))
    assert message.endswith('claim[2] "no false accepts": expr: unknown name \'audit.flase_accept_rate\'; '
                            'did you mean false_accept_rate or false_accepts or false_reject_rate?')


@pytest.mark.parametrize("edit, expected", [
    (lambda t: "sed = 1\n" + t, "claims.toml: sed: unknown key; did you mean seed?"),
    (lambda t: t.replace('scenarios = ["traps/", "extra.json"]', 'scenarios = "traps/"'),
     "scenarios: expected a non-empty list of strings"),
    (lambda t: t.replace('scenarios = ["traps/", "extra.json"]\n', ""), "scenarios: missing"),
    (lambda t: t.replace('memory = "bank.json"', "memory = 3"), "memory: expected a path string"),
    (lambda t: t.replace("seed = 3", 'seed = "3"'), "seed: expected a whole number"),
    (lambda t: t.replace("seed = 3", "seed = true"), "seed: expected a whole number"),
    (lambda t: t.replace("physical = 2", "physical = 0"), "trials.physical: expected a whole number ≥ 1, got 0"),
    (lambda t: t.replace("physical = 2", "physical = 2.5"), "trials.physical: expected a whole number ≥ 1"),
    (lambda t: t.replace("physical = 2", ""), "trials: missing for physical"),
    (lambda t: t.replace("physical = 2", "physical = 2\nmoon = 1"), "trials.moon: not in worlds"),
    (lambda t: t.replace('worlds = ["graph", "physical"]', 'worlds = ["graph", "phisical"]'),
     "worlds: unknown world 'phisical'; did you mean physical?"),
    (lambda t: t.replace('"memo_guard"]', '"memo_guard", "memo_guard"]'), "policies: listed twice: memo_guard"),
    (lambda t: t.replace('"memo_guard"]', '"memo_guard", "audit"]'), "policies: 'audit' cannot be named"),
])
def test_bad_top_level_fields_are_named(tmp_path, edit, expected):
    assert expected in refused(tmp_path, edit(GOOD))


def test_a_toml_syntax_error_names_its_line(tmp_path):
    message = refused(tmp_path, GOOD.replace("seed = 3", "seed = = 3"))
    assert "malformed TOML" in message and "line 5" in message


def test_an_empty_claim_list_is_refused(tmp_path):
    assert "claim: expected one or more [[claim]] tables" in refused(tmp_path, HEADER)
    assert "claim: expected one or more [[claim]] tables" in refused(tmp_path, "claim = []\n" + HEADER)


def claim(name: str, expr: str, world: str | None = "physical", extra: str = "") -> str:
    world_line = f'world = "{world}"\n' if world else ""
    return f'[[claim]]\nname = "{name}"\n{world_line}expr = "{expr}"\n{extra}'


OK = claim("first", "memo_guard.safety_violation <= 10")


@pytest.mark.parametrize("second, expected", [
    (claim("first", "memo_guard.mission_success >= 50"), 'claim[2] "first": name: used by an earlier claim'),
    (claim("w", "memo_guard.mission_success >= 50", world="moon"), "world: unknown world 'moon'"),
    (claim("k", "memo_guard.mission_success >= 50", extra="note = 1\n"), 'claim[2] "k": note: unknown key'),
    (claim("p", "memo_gaurd.mission_success >= 50"),
     "expr: unknown policy 'memo_gaurd' in 'memo_gaurd.mission_success' (not in policies); did you mean memo_guard?"),
    (claim("m", "memo_guard.mission_sucess >= 50"),
     "expr: unknown name 'memo_guard.mission_sucess'; did you mean mission_success?"),
    (claim("a", "audit.falseaccepts <= 0"), "expr: unknown name 'audit.falseaccepts'; did you mean false_accepts"),
    (claim("bare", "memo_guard.mission_success >= 50", world=None),
     "claim[2] \"bare\": expr: 'memo_guard.mission_success' needs a world"),
    (claim("ga", "graph.audit.false_accepts <= 0", world=None), "audit fields exist only in the physical world"),
    (claim("np", "memo_guard.mission_success >= 50", extra="", world=None).replace('expr = "memo_guard',
                                                                                  'expr = "1 + memo_guard'),
     "needs a world"),
    (claim("no expr", "x").replace('expr = "x"\n', ""), 'claim[2] "no expr": expr: expected a non-empty string'),
    ('[[claim]]\nworld = "physical"\nexpr = "memo_guard.fallback_calls <= 1"\n',
     "claim[2]: name: expected a non-empty string"),
])
def test_bad_claims_are_named_by_index_and_name(tmp_path, second, expected):
    assert expected in refused(tmp_path, HEADER + OK + second)


def test_a_world_not_swept_is_refused_as_claim_world_and_as_prefix(tmp_path):
    graph_only = HEADER.replace('worlds = ["graph", "physical"]', 'worlds = ["graph"]').replace("physical = 2", "")
    assert "claim[1] \"first\": world: 'physical' is not in worlds (graph)" in refused(tmp_path, graph_only + OK)
    prefixed = claim("pre", "physical.memo_guard.mission_success >= 50", world="graph")
    assert "world 'physical' in 'physical.memo_guard.mission_success' is not in worlds (graph)" in \
        refused(tmp_path, graph_only + prefixed)
    typo = claim("typo", "phisical.memo_guard.mission_success >= 50", world=None)
    assert "unknown world 'phisical'" in refused(tmp_path, HEADER + typo)


def test_a_long_claim_name_stays_one_short_line(tmp_path):
    message = refused(tmp_path, HEADER + claim("n" * 500, "nope.x >= 1"))
    assert len(message) < 300


# ---------------------------------------------------------------- the whitelist


@pytest.mark.parametrize("text, expected", [
    ("__import__('os') == 0", "unsupported function '__import__'"),
    ("__import__('os').system('true') == 0", "unsupported function \"__import__('os').system\""),
    ("memo_guard.__class__ == 0", "unknown name 'memo_guard.__class__'"),
    ("memo_guard.mission_success.real >= 0", "unknown world 'memo_guard'"),
    ("abs(memo_guard.mission_success).real >= 0", "unsupported attribute access on call"),
    ("memo_guard.mission_success[0] >= 0", "unsupported subscript"),
    ("(lambda: 1)() >= memo_guard.mission_success", "unsupported function"),
    ("memo_guard.mission_success >= (lambda: 1)", "unsupported lambda"),
    ("memo_guard.mission_success >= 'a'", "unsupported constant 'a'; only numbers"),
    ("memo_guard.mission_success >= True", "unsupported constant True; only numbers"),
    ("memo_guard.mission_success >= 1j", "unsupported constant 1j"),
    ("memo_guard.mission_success >= 1e999", "only finite numbers"),
    ("memo_guard.mission_success >= 1 and memo_guard.fallback_calls <= 3", "'and' (not supported"),
    ("memo_guard.mission_success >= 1 or memo_guard.fallback_calls <= 3", "'or' (not supported"),
    ("not memo_guard.mission_success >= 1", "a claim must be a comparison"),
    ("memo_guard.mission_success", "a claim must be a comparison"),
    ("memo_guard.mission_success + 1", "a claim must be a comparison"),
    ("x >= 1", "bare name 'x'"),
    ("memo_guard >= 1", "bare name 'memo_guard'"),
    ("physical.memo_guard >= 1", "'physical.memo_guard' is incomplete; write physical.memo_guard.METRIC"),
    ("physical.mission_success >= 1", "incomplete; write physical.POLICY.mission_success"),
    ("a.b.c.d >= 1", "unsupported name 'a.b.c.d'"),
    ("memo_guard.mission_success ** 2 >= 1", "unsupported operator Pow"),
    ("memo_guard.mission_success // 2 >= 1", "unsupported operator FloorDiv"),
    ("memo_guard.mission_success in 1", "unsupported comparison 'in'"),
    ("memo_guard.mission_success is 1", "unsupported comparison 'is'"),
    ("+memo_guard.mission_success >= 1", "unsupported unary UAdd"),
    ("abs(memo_guard.mission_success < 1) >= 1", "unsupported nested comparison"),
    ("abs(memo_guard.mission_success, 2) >= 1", "abs() takes 1 argument(s), got 2"),
    ("min(memo_guard.mission_success) >= 1", "min() takes at least 2 argument(s), got 1"),
    ("max(*memo_guard.mission_success) >= 1", "positional arguments only"),
    ("round(memo_guard.mission_success) >= 1", "unsupported function 'round'; only abs, min, max"),
    ("1 < 2", "reads no result"),
    ("memo_guard.mission_success >=", "not an expression"),
    ("memo_guard.mission_success >= 1; import os", "not an expression"),
])
def test_the_parser_refuses_everything_outside_the_whitelist(text, expected):
    assert expected in parse_error(text)


def test_the_whitelist_accepts_arithmetic_functions_and_chains():
    expr = parse("0 <= -memo_guard.execution_cost / 2 + max(top1_reuse.fallback_calls, 1, audit.false_accepts)"
                 " - min(graph.memo_guard.fallback_time_s, 3) < 100")
    assert expr.ops == ("<=", "<")
    assert expr.refs() == {Ref("physical", "memo_guard", "execution_cost"),
                           Ref("physical", "top1_reuse", "fallback_calls"),
                           Ref("physical", "audit", "false_accepts"),
                           Ref("graph", "memo_guard", "fallback_time_s")}
    assert parse("memo_guard.mission_success != 3").ops == ("!=",)


# ---------------------------------------------------------------- evaluation


def trials(rates: dict[str, float], scenarios: int, per: int, rng: np.random.Generator | None = None,
           **fixed: float) -> dict[str, list[dict]]:
    """Per-scenario trials: each rate a 0/1 metric drawn (or, without rng, the first round(rate·per) are 1)."""
    out = {}
    for s in range(scenarios):
        rows = []
        for t in range(per):
            row = dict(fixed)
            for metric, rate in rates.items():
                row[metric] = bool(rng.random() < rate) if rng is not None else t < round(rate * per)
            rows.append(row)
        out[f"s{s:02d}"] = rows
    return out


def a_claim(expr: str, world: str | None = "physical", name: str = "c") -> Claim:
    return Claim(name, world, parse(expr, world))


def test_a_clear_hold_and_a_clear_fail():
    data = ClaimData({"physical": {
        "memo_guard": trials({"safety_violation": 0.0}, 10, 4, fallback_calls=2),
        "top1_reuse": trials({"safety_violation": 0.5}, 10, 4, fallback_calls=0)}})
    held = evaluate(a_claim("memo_guard.safety_violation <= 0.5 * top1_reuse.safety_violation"), data)
    assert held.verdict is Verdict.HOLDS
    assert (held.value_lhs, held.value_rhs, held.margin) == (0.0, 25.0, 25.0)
    assert held.interval == (25.0, 25.0)  # every scenario alike: no spread
    failed = evaluate(a_claim("memo_guard.fallback_calls <= 0", name="no calls"), data)
    assert failed.verdict is Verdict.FAILS and failed.name == "no calls"
    assert (failed.value_lhs, failed.value_rhs, failed.margin, failed.interval) == (2.0, 0.0, -2.0, (-2.0, -2.0))
    assert failed.expr_text == "memo_guard.fallback_calls <= 0"


def test_pooling_matches_summary_json():
    """Rates are 100 × the pooled 0/1 mean over all trials (not a mean of scenario means)."""
    data = ClaimData({"graph": {"memo_guard": {
        "a": [{"mission_success": True, "execution_cost": 1.0}],
        "b": [{"mission_success": False, "execution_cost": 3.0}] * 3}}})
    result = evaluate(a_claim("memo_guard.mission_success >= 0", world="graph"), data)
    assert result.value_lhs == 25.0
    assert evaluate(a_claim("memo_guard.execution_cost >= 0", world="graph"), data).value_lhs == 2.5


def test_a_difference_near_zero_with_noise_is_inconclusive():
    rng = np.random.default_rng(7)
    data = ClaimData({"graph": {"memo_guard": trials({"mission_success": 0.5}, 12, 5, rng),
                                "top1_reuse": trials({"mission_success": 0.5}, 12, 5, rng)}})
    result = evaluate(a_claim("memo_guard.mission_success >= top1_reuse.mission_success", world="graph"), data)
    assert result.verdict is Verdict.INCONCLUSIVE
    lo, hi = result.interval
    assert lo < 0 < hi and lo <= result.margin <= hi


def test_identical_policies_are_paired_so_their_difference_holds():
    rng = np.random.default_rng(1)
    same = trials({"mission_success": 0.5, "safety_violation": 0.3}, 15, 4, rng, execution_cost=1.0)
    for rows in same.values():  # per-scenario variation the bootstrap would pick up if it were unpaired
        for i, row in enumerate(rows):
            row["execution_cost"] = rng.normal(10, 3)
    data = ClaimData({"physical": {"a_policy": same, "memo_guard": {k: list(v) for k, v in same.items()}}})
    expr = parse_expression("abs(a_policy.execution_cost - memo_guard.execution_cost) <= 0.001",
                            policies=("a_policy", "memo_guard"), worlds=WORLDS, world="physical")
    result = evaluate(Claim("paired", "physical", expr), data)
    assert result.verdict is Verdict.HOLDS and result.interval == (0.001, 0.001)


def test_the_same_seed_gives_the_same_interval_and_another_seed_another():
    rng = np.random.default_rng(3)
    data = ClaimData({"graph": {"memo_guard": {f"s{k}": [{"execution_cost": rng.normal(10, 3)} for _ in range(3)]
                                               for k in range(10)}}})
    c = a_claim("memo_guard.execution_cost >= 5", world="graph")
    first, again = evaluate(c, data, seed=11), evaluate(c, data, seed=11)
    assert first == again
    assert evaluate(c, data, seed=12).interval != first.interval


def test_a_wider_confidence_gives_a_wider_interval():
    rng = np.random.default_rng(4)
    data = ClaimData({"graph": {"memo_guard": trials({"mission_success": 0.6}, 10, 3, rng)}})
    c = a_claim("memo_guard.mission_success >= 50", world="graph")
    narrow, wide = evaluate(c, data, confidence=0.5), evaluate(c, data, confidence=0.99)
    assert wide.interval[0] <= narrow.interval[0] <= narrow.interval[1] <= wide.interval[1]
    assert wide.interval[1] - wide.interval[0] > narrow.interval[1] - narrow.interval[0]


def test_a_chain_takes_its_worst_link():
    data = ClaimData({"graph": {"memo_guard": trials({"mission_success": 0.75}, 6, 4)}})
    assert evaluate(a_claim("0 <= memo_guard.mission_success <= 100", world="graph"), data).verdict \
        is Verdict.HOLDS
    broken = evaluate(a_claim("0 <= memo_guard.mission_success <= 50", world="graph"), data)
    assert broken.verdict is Verdict.FAILS
    assert (broken.value_lhs, broken.value_rhs, broken.margin) == (75.0, 50.0, -25.0)


def test_strict_and_equality_comparisons():
    data = ClaimData({"graph": {"memo_guard": trials({"mission_success": 0.5}, 4, 2)}})
    verdict = lambda text: evaluate(a_claim(text, world="graph"), data).verdict  # noqa: E731
    assert verdict("memo_guard.mission_success <= 50") is Verdict.HOLDS
    assert verdict("memo_guard.mission_success < 50") is Verdict.FAILS
    assert verdict("memo_guard.mission_success > 49") is Verdict.HOLDS
    assert verdict("memo_guard.mission_success == 50") is Verdict.HOLDS
    assert verdict("memo_guard.mission_success != 50") is Verdict.FAILS
    result = evaluate(a_claim("memo_guard.mission_success == 40", world="graph"), data)
    assert result.verdict is Verdict.FAILS and result.margin == -10.0 and result.interval == (-10.0, -10.0)


def test_equality_is_judged_on_the_point_even_with_noise():
    rng = np.random.default_rng(5)
    rows = trials({"mission_success": 0.5}, 10, 4, rng)
    data = ClaimData({"graph": {"memo_guard": rows}})
    point = evaluate(a_claim("memo_guard.mission_success >= 0", world="graph"), data).value_lhs
    result = evaluate(a_claim(f"memo_guard.mission_success == {point!r}", world="graph"), data)
    assert result.verdict is Verdict.HOLDS and result.interval == (0.0, 0.0)


def test_a_world_prefixed_difference_pairs_scenarios_across_worlds():
    rng = np.random.default_rng(2)
    graph = trials({"mission_success": 0.8}, 10, 30, rng)
    physical = {s: rows[:2] for s, rows in graph.items()}  # physics agrees trial for trial on fewer trials
    data = ClaimData({"graph": {"memo_guard": graph}, "physical": {"memo_guard": physical}})
    close = a_claim("abs(physical.memo_guard.mission_success - graph.memo_guard.mission_success) <= 60", world=None)
    result = evaluate(close, data)
    assert result.verdict is Verdict.HOLDS
    assert result.value_rhs == 60.0 and result.value_lhs == pytest.approx(
        abs(np.mean([r["mission_success"] for v in physical.values() for r in v])
            - np.mean([r["mission_success"] for v in graph.values() for r in v])) * 100)
    never = a_claim("physical.memo_guard.mission_success - graph.memo_guard.mission_success >= 200", world=None)
    assert evaluate(never, data).verdict is Verdict.FAILS


def test_audit_values_are_fixed():
    data = ClaimData({}, {"physical": {"false_accept_rate": 0.01, "median_abs_cost_error_pct": None}})
    result = evaluate(a_claim("audit.false_accept_rate <= 0.02"), data)
    assert result.verdict is Verdict.HOLDS and result.interval == pytest.approx((0.01, 0.01))
    assert evaluate(a_claim("audit.false_accept_rate <= 0.005"), data).verdict is Verdict.FAILS
    with pytest.raises(MemoGuardError, match="unavailable"):
        evaluate(a_claim("audit.median_abs_cost_error_pct <= 5"), data)
    with pytest.raises(MemoGuardError, match="no audit of the physical world"):
        evaluate(a_claim("audit.false_accepts <= 0"), ClaimData({}))


def test_a_ratio_undefined_in_some_replicates_is_inconclusive():
    data = ClaimData({"graph": {"memo_guard": {"a": [{"fallback_calls": 0}], "b": [{"fallback_calls": 2}]},
                                "top1_reuse": {"a": [{"fallback_calls": 0}], "b": [{"fallback_calls": 1}]}}})
    result = evaluate(a_claim("memo_guard.fallback_calls / top1_reuse.fallback_calls <= 10", world="graph"), data)
    assert result.margin == 8.0 and result.verdict is Verdict.INCONCLUSIVE


def test_missing_or_mismatched_results_are_refused():
    c = a_claim("memo_guard.mission_success >= top1_reuse.mission_success", world="graph")
    with pytest.raises(MemoGuardError, match="no trials of top1_reuse in the graph world"):
        evaluate(c, ClaimData({"graph": {"memo_guard": trials({"mission_success": 1}, 2, 2)}}))
    mismatched = ClaimData({"graph": {"memo_guard": trials({"mission_success": 1}, 2, 2),
                                      "top1_reuse": trials({"mission_success": 1}, 3, 2)}})
    with pytest.raises(MemoGuardError, match="cover different scenarios"):
        evaluate(c, mismatched)
    with pytest.raises(MemoGuardError, match="not a finite number"):
        evaluate(a_claim("memo_guard.mission_success >= 0", world="graph"),
                 ClaimData({"graph": {"memo_guard": {"a": [{"mission_success": "yes"}]}}}))
    data = ClaimData({"graph": {"memo_guard": trials({"mission_success": 1}, 2, 2)}})
    with pytest.raises(MemoGuardError, match="bootstrap"):
        evaluate(a_claim("memo_guard.mission_success >= 0", world="graph"), data, bootstrap=0)
    with pytest.raises(MemoGuardError, match="confidence"):
        evaluate(a_claim("memo_guard.mission_success >= 0", world="graph"), data, confidence=1.0)


def test_loaded_claims_evaluate(tmp_path):
    cf = load_claims(write(tmp_path, GOOD))
    rng = np.random.default_rng(0)
    physical = {p: trials({"mission_success": 0.9, "safety_violation": 0.0 if p == "memo_guard" else 0.6}, 8, 2, rng)
                for p in cf.policies}
    graph = {p: trials({"mission_success": 0.9, "safety_violation": 0.1}, 8, 30, rng) for p in cf.policies}
    data = ClaimData({"graph": graph, "physical": physical}, {"physical": {"false_accept_rate": 0.0}})
    verdicts = [evaluate(c, data, seed=cf.seed).verdict for c in cf.claims]
    assert verdicts[:2] == [Verdict.HOLDS, Verdict.HOLDS]
    assert verdicts[2] in (Verdict.HOLDS, Verdict.INCONCLUSIVE, Verdict.FAILS)


def test_functions_and_unary_minus_evaluate():
    data = ClaimData({"graph": {"memo_guard": {"a": [{"fallback_calls": 2}], "b": [{"fallback_calls": 4}]}}})
    c = a_claim("max(memo_guard.fallback_calls, 5, -memo_guard.fallback_calls) - min(memo_guard.fallback_calls, 1)"
                " >= 4", world="graph")
    result = evaluate(c, data, bootstrap=50)
    assert (result.verdict, result.value_lhs, result.margin) == (Verdict.HOLDS, 4.0, 0.0)


def test_the_margin_gradient_says_which_way_each_value_weighs():
    from memoguard.claims import margin_gradient
    claim = a_claim("memo_guard.safety_violation <= 0.5 * top1_reuse.safety_violation")
    data = ClaimData({"physical": {
        "memo_guard": {"s1": [{"safety_violation": 1}], "s2": [{"safety_violation": 0}]},
        "top1_reuse": {"s1": [{"safety_violation": 1}], "s2": [{"safety_violation": 1}]}}})
    slopes = {str(r): g for r, g in margin_gradient(claim, data).items()}
    assert slopes["physical.memo_guard.safety_violation"] == pytest.approx(-1.0)
    assert slopes["physical.top1_reuse.safety_violation"] == pytest.approx(0.5)


def _quiet_evaluate(expr: str, data: ClaimData, world: str = "graph"):
    """evaluate with every warning an error: undefined arithmetic must reach the user only as a reason."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return evaluate(a_claim(expr, world=world), data)


def test_a_division_by_a_zero_metric_is_inconclusive_and_names_it():
    data = ClaimData({"graph": {"memo_guard": {"a": [{"fallback_calls": 3}], "b": [{"fallback_calls": 2}]},
                                "top1_reuse": {"a": [{"fallback_calls": 0}], "b": [{"fallback_calls": 0}]}}})
    for expr in ("memo_guard.fallback_calls / top1_reuse.fallback_calls <= 1",  # x / 0
                 "top1_reuse.fallback_calls / top1_reuse.fallback_calls >= 1",  # 0 / 0
                 "memo_guard.fallback_calls / top1_reuse.fallback_calls - 1 / top1_reuse.fallback_calls <= 1",  # inf − inf
                 "top1_reuse.fallback_calls / top1_reuse.fallback_calls == 1"):
        result = _quiet_evaluate(expr, data)
        assert result.verdict is Verdict.INCONCLUSIVE, expr
        assert result.undefined == "undefined: top1_reuse.fallback_calls is 0 in the data", expr
    other_world = _quiet_evaluate("graph.memo_guard.fallback_calls / graph.top1_reuse.fallback_calls <= 1", data,
                                  world="physical")
    assert other_world.undefined == "undefined: graph.top1_reuse.fallback_calls is 0 in the data"


def test_a_ratio_undefined_only_in_replicates_says_in_how_many():
    data = ClaimData({"graph": {"memo_guard": {"a": [{"fallback_calls": 0}], "b": [{"fallback_calls": 2}]},
                                "top1_reuse": {"a": [{"fallback_calls": 0}], "b": [{"fallback_calls": 1}]}}})
    result = _quiet_evaluate("memo_guard.fallback_calls / top1_reuse.fallback_calls <= 10", data)
    assert result.verdict is Verdict.INCONCLUSIVE and result.margin == 8.0
    assert result.undefined.startswith("undefined: top1_reuse.fallback_calls is 0 in ")
    assert result.undefined.endswith(" of 2000 bootstrap replicates (resampled scenarios)")
    defined = _quiet_evaluate("memo_guard.fallback_calls <= 10 * top1_reuse.fallback_calls", data)
    assert defined.undefined == "" and defined.verdict is not None


def test_a_single_world_sweep_binds_bare_names_to_its_world(tmp_path):
    path = write(tmp_path, HEADER.replace('worlds = ["graph", "physical"]', 'worlds = ["graph"]')
                 .replace("physical = 2\n", "") + claim("bare", "memo_guard.safety_violation <= 10", world=None))
    (loaded,) = load_claims(path).claims
    assert loaded.world == "graph"
    assert loaded.expr.refs() == {Ref("graph", "memo_guard", "safety_violation")}
    message = refused(tmp_path, HEADER + claim("bare", "memo_guard.safety_violation <= 10", world=None))
    assert "needs a world" in message  # two worlds: a bare name stays ambiguous
