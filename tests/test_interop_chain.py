"""Issue 12's last five examples, the constructs they needed (interop side): FuzzyLite's chaining
(a condition on the degrees the earlier rules gave an output's terms), Takagi-Sugeno values
reading the outputs defuzzified before theirs, Function terms of Mamdani outputs, and the
comparison functions of FuzzyLite's formulas (lt le gt ge eq neq, and !, and, or). pyfuzzylite 8
is the oracle: random engines of these constructs agree with it, import -> export -> import is a
fixed point, pyfuzzylite runs the exported engines to riskdsl's values; what does not map is an
error at its line and column (docs/interop.md)."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
from interop_oracle import fl, points, random_chain_fll, run
from test_interop_features import agrees_and_round_trips
from test_interop_fuzzylite import assert_close, evaluate, load_text

from riskdsl.interop import ImportError_
from riskdsl.interop.fis import export_fis
from riskdsl.interop.fll import export_fll, import_fll_text

KINDS = ("mamdani", "tsukamoto", "tsk")
SEEDS = range(8)


def chain_text(kind: str, seed: int) -> tuple[str, np.random.Generator]:
    rng = np.random.default_rng(5000 + 100 * seed + len(kind))
    return random_chain_fll(rng, seed, kind), rng


@pytest.mark.parametrize(("kind", "seed"), [(k, s) for k in KINDS for s in SEEDS], ids=lambda v: str(v))
def test_random_chained_engine_agrees(kind: str, seed: int, tmp_path: pathlib.Path) -> None:
    text, rng = chain_text(kind, seed)
    imported = import_fll_text(text, f"chain_{kind}{seed}.fll")
    model = load_text(imported.text, tmp_path)
    values = points(fl.FllImporter().from_string(text), 300, rng)
    assert_close(evaluate(model, values), run(fl.FllImporter().from_string(text), values))
    exported = export_fll(model.ir).text
    assert import_fll_text(exported, "exported.fll").text == imported.text
    wide = points(fl.FllImporter().from_string(exported), 300, rng, outside=0.5)
    assert_close(evaluate(model, wide), run(fl.FllImporter().from_string(exported), wide))


def test_the_random_chained_engines_cover_the_constructs() -> None:
    texts = {k: [chain_text(k, s)[0] for s in SEEDS] for k in KINDS}
    rules = {k: [ln for t in ts for ln in t.split("\n") if ln.startswith("  rule:")] for k, ts in texts.items()}
    for kind in ("mamdani", "tsukamoto"):
        conditions = [r.split(" then ")[0] for r in rules[kind]]
        assert any(" out0 is " in c or " out1 is " in c for c in conditions), kind
        assert any(f"out{k} is {h} " in c for c in conditions for k in range(3) for h in ("very", "not", "somewhat"))
        assert any(" with " in r for r in rules[kind])
    # a term read before any rule concluded it (or never concluded): 0 in both
    read_early = 0
    for t in texts["mamdani"]:
        seen: set[str] = set()
        for r in (ln for ln in t.split("\n") if ln.startswith("  rule:")):
            cond, cons = r.split(" then ")
            words = cond.split()
            read = {f"{words[i]} {words[j]}" for i in range(len(words) - 2) if words[i].startswith("out")
                    and words[i + 1] == "is" for j in range(i + 2, len(words)) if words[j].startswith("o")
                    and not words[j].startswith("out")}
            read_early += bool(read - seen)
            c = cons.split()
            seen |= {f"{c[i]} {c[j]}" for i in range(len(c)) if c[i].startswith("out") for j in (i + 2, i + 3)
                     if j < len(c) and c[j].startswith("o") and not c[j].startswith("out")}
    assert read_early >= 5, read_early
    aggregations = {ln.split()[-1] for t in texts["mamdani"] for ln in t.split("\n") if "aggregation:" in ln}
    assert len(aggregations) >= 4, aggregations
    functions = " ".join(ln for t in texts["mamdani"] for ln in t.split("\n") if " Function " in ln)
    for word in ("lt(", "le(", "gt(", "ge(", "eq(", "neq(", "!", " and ", " or ", "exp(", "floor("):
        assert word in functions, word
    values = [ln for t in texts["tsk"] for ln in t.split("\n") if " Function " in ln]
    assert sum(any(f"out{m}" in v for m in range(3)) for v in values) >= 10  # reading earlier outputs
    assert any("lock-range: true" in t for t in texts["tsk"])


# --------------------------------------------------------------------------- hand-written engines


DIMMER = """\
Engine: dimmer
InputVariable: ambient
  range: 0 1
  lock-range: false
  term: dark Triangle 0 0.25 0.5
  term: bright Triangle 0.5 0.75 1
OutputVariable: power
  range: 0 1
  lock-range: false
  aggregation: Maximum
  defuzzifier: Centroid 200
  default: nan
  term: low Triangle 0 0.25 0.5
  term: high Triangle 0.5 0.75 1
  term: bump Function 0.5 * (gt(x, 0.2) and lt(x, 0.8)) + 0.4 * eq(x, 0.5)
OutputVariable: inverse
  range: 0 1
  lock-range: false
  aggregation: Maximum
  defuzzifier: Centroid 200
  default: nan
  term: low Cosine 0.2 0.5
  term: high Cosine 0.8 0.5
RuleBlock: rules
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  activation: General
  rule: if inverse is very low then power is bump
  rule: if ambient is dark then power is high
  rule: if ambient is bright then power is low with 0.7
  rule: if power is low or power is somewhat bump then inverse is high
  rule: if power is not very high then inverse is low
"""


def test_chaining_and_function_terms_map_as_documented(tmp_path: pathlib.Path) -> None:
    text = agrees_and_round_trips(DIMMER, tmp_path, 400)
    for line in ("bump = fn(0.5 * (neq(gt(power, 0.2), 0) * neq(lt(power, 0.8), 0)) + 0.4 * eq(power, 0.5))",
                 "inverse is very low => power is bump",  # read before any rule concluded it: 0
                 "power is low or power is somewhat bump => inverse is high",
                 "power is not very high => inverse is low"):
        assert line in text, line
    exported = export_fll(load_text(text, tmp_path).ir).text
    assert ("term: bump Function ( ( 0.5 * ( neq( gt( x , 0.2 ) , 0.0 ) * neq( lt( x , 0.8 ) , 0.0 ) ) ) + ( 0.4 * "
            "eq( x , 0.5 ) ) )") in exported
    assert "rule: if power is not very high then inverse is low" in exported


APPROX = """\
Engine: approx
InputVariable: u
  range: 0 4
  lock-range: false
  term: lo Ramp 3 0
  term: hi Ramp 1 4
OutputVariable: a
  range: 0 1
  lock-range: true
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: 0.5
  term: c Constant 0.25
  term: g Linear 0.5 0
OutputVariable: b
  range: -5 5
  lock-range: false
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  term: d Function a * 2 - u
  term: e Function lt(u, 2) * a + ge(u, 3) * (! le(a, 0.9)) + ((u - 1) or 0)
RuleBlock: r
  conjunction: Minimum
  disjunction: Maximum
  activation: General
  rule: if u is lo then a is c and b is d
  rule: if u is hi then a is g and b is e with 0.5
"""


def test_values_reading_earlier_outputs_map_as_documented(tmp_path: pathlib.Path) -> None:
    text = agrees_and_round_trips(APPROX, tmp_path, 400)  # a is clipped to [0, 1] before b reads it
    for line in ("d = a * 2 - u", "e = lt(u, 2) * a + ge(u, 3) * eq(le(a, 0.9), 0) + neq(abs(u - 1) + abs(0), 0)"):
        assert line in text, line


NAN_READ = APPROX.replace("default: 0.5", "default: nan").replace("default: nan\n  term: d", "default: 0.75\n  term: d")


def test_a_nan_value_gives_nan_where_fuzzylite_gives_the_default(tmp_path: pathlib.Path) -> None:
    """docs/interop.md, Known differences: where b's rule fires but a is NaN (no rule of a fires
    and its default is NaN), b's value reads NaN: FuzzyLite replaces any NaN result by the default
    (0.75 here), riskdsl gives NaN; and FuzzyLite's eq(NaN, NaN) is 1, its lt, gt of NaN 0, riskdsl's
    NaN."""
    engine = NAN_READ.replace("term: lo Ramp 3 0", "term: lo Ramp 3 0\n  term: never Rectangle 9 9").replace(
        "rule: if u is lo then a is c and b is d", "rule: if u is never then a is c\n  rule: if u is lo then b is d")
    model = load_text(import_fll_text(engine, "e.fll").text, tmp_path)
    values = {"u": np.array([0.5, 3.5])}
    got, want = evaluate(model, values), run(fl.FllImporter().from_string(engine), values)
    assert np.isnan(got["a"][0]) and np.isnan(want["a"][0]) and got["a"][1] == want["a"][1] == 1.0  # clipped
    assert np.isnan(got["b"][0]) and want["b"][0] == 0.75 and got["b"][1] == want["b"][1] == 2.0
    # comparisons of NaN: FuzzyLite's eq(NaN, NaN) is 1 and lt(NaN, 2) is 0; riskdsl's are NaN
    compare = engine.replace("default: 0.75", "default: nan").replace("term: d Function a * 2 - u",
                                                                      "term: d Function eq(a, a) + lt(a, 2)").replace(
        "term: e Function lt(u, 2) * a + ge(u, 3) * (! le(a, 0.9)) + ((u - 1) or 0)", "term: e Constant 2")
    model = load_text(import_fll_text(compare, "e.fll").text, tmp_path, "compare.risk")
    got, want = evaluate(model, values), run(fl.FllImporter().from_string(compare), values)
    assert np.isnan(got["b"][0]) and want["b"][0] == 1.0 and got["b"][1] == want["b"][1] == 2.0


@pytest.mark.parametrize(("old", "new", "message", "where"), [
    # chaining
    ("defuzzifier: Centroid 200\n  default: nan\n  term: low Cosine", "defuzzifier: Bisector 200\n  default: nan\n  "
     "term: low Cosine", "the condition reads output 'power', which lands in another riskdsl block than this rule "
     "('power' is a mamdani output with centroid 200, aggregation max; this block's outputs are mamdani with bisector",
     (32, 12)),
    ("activation: General", "activation: Highest 3", "the condition reads output 'inverse' (the degrees the rules "
     "before it gave its terms) in a rule block whose activation is highest", (29, 12)),
    ("  rule: if power is low or", "RuleBlock: second\n  conjunction: Minimum\n  disjunction: Maximum\n  implication: "
     "Minimum\n  activation: General\n  rule: if power is low or", "the condition reads output 'power', which lands in "
     "another riskdsl block than this rule ('power' is concluded in another rule block, which concludes no output of "
     "this one", (37, 12)),
    ("rule: if inverse is very low then", "rule: if inverse is very lower then", "unknown term 'lower' of output "
     "variable 'inverse'", (29, 28)),
    # Function terms of a Mamdani output
    ("term: bump Function 0.5", "term: bump Function ambient * 0.5", "it reads the input variable 'ambient', and a "
     "function term of a Mamdani output reads x (the point of its range; riskdsl tabulates fn(power)", (15, 14)),
    ("term: bump Function 0.5", "term: bump Function inverse * 0.5", "it reads the output variable 'inverse'", (15, 14)),
    ("term: bump Function 0.5", "term: bump Linear 0.5", "a Linear term in the Mamdani output 'power' (term 'bump') "
     "is not mapped", (15, 14)),
    ("term: bump Function 0.5 *", "term: bump Function round(x) *", "the function 'round' has no riskdsl equivalent",
     (15, 14)),
    ("term: bump Function 0.5 *", "term: bump Function x % 2 *", "the operator '%' (numpy's remainder, the divisor's "
     "sign) has no riskdsl equivalent", (15, 14)),
    ("term: bump Function 0.5 * (gt(x, 0.2) and lt(x, 0.8))", "term: bump Function eq(x, 0.2) + le(x, 0.8)",
     "it adds two numpy booleans, which numpy does as a logical or", (15, 14)),
    ("term: bump Function 0.5 * (gt(x, 0.2) and lt(x, 0.8))", "term: bump Function eq(x, 0.2) - ge(x, 0.8)",
     "it subtracts two numpy booleans (FuzzyLite fails on it)", (15, 14)),
    ("term: bump Function 0.5 * (gt(x, 0.2) and lt(x, 0.8))", "term: bump Function 1 + ~ neq(x, 0.2)",
     "it negates a numpy boolean (FuzzyLite fails on it)", (15, 14)),
    ("term: bump Function 0.5 * (gt(x, 0.2) and lt(x, 0.8))", "term: bump Function sqrt(x and 1)",
     "it passes a numpy boolean to sqrt, which numpy computes in half precision (float16)", (15, 14)),
    ("term: bump Function 0.5 *", "term: bump Function min(x, 1) *", "the function 'min' has no riskdsl equivalent",
     (15, 14)),
    ("InputVariable: ambient", "InputVariable: x", "the engine has a variable named 'x', which FuzzyLite's Function "
     "terms reserve (it fails on them)", (15, 14)),
])
def test_what_does_not_map_is_a_located_error(old: str, new: str, message: str, where: tuple[int, int]) -> None:
    assert old in DIMMER
    text = DIMMER.replace(old, new, 1)
    with pytest.raises(ImportError_) as info:
        import_fll_text(text, "e.fll")
    first = next((d for d in info.value.diagnostics if message in d.message), None)
    assert first is not None, str(info.value)
    assert first.span is not None and (first.span.line, first.span.col) == where, first.render()


@pytest.mark.parametrize(("old", "new", "message", "where"), [
    ("term: d Function a * 2 - u", "term: d Function b * 2 - u", "it reads the output variable 'b', which is not "
     "defuzzified before this one (FuzzyLite would read its value of the previous evaluation, or NaN)", (21, 11)),
    ("OutputVariable: b", "OutputVariable: z\n  range: 0 1\n  defuzzifier: WeightedAverage TakagiSugeno\n  term: k "
     "Function b + 1\nOutputVariable: b", "it reads the output variable 'b', which is not defuzzified before this one",
     (18, 11)),
    ("defuzzifier: WeightedAverage TakagiSugeno\n  default: nan", "defuzzifier: WeightedSum TakagiSugeno\n  default: nan",
     "term 'd' of output 'b' reads output 'a', which lands in another riskdsl block ('a' is a tsk output with wtaver; "
     "this block's outputs are tsk with wtsum)", (21, 9)),
    ("rule: if u is lo then a is c and b is d", "rule: if a is c then a is c and b is d", "the condition reads the "
     "Takagi-Sugeno output variable 'a'", (27, 12)),
    ("term: d Function a * 2 - u", "term: d Function a * x", "it reads x, which a Takagi-Sugeno Function sees as the "
     "rule's activation degree", (21, 11)),
])
def test_what_values_cannot_read_is_a_located_error(old: str, new: str, message: str, where: tuple[int, int]) -> None:
    assert old in APPROX
    with pytest.raises(ImportError_) as info:
        import_fll_text(APPROX.replace(old, new, 1), "e.fll")
    first = next((d for d in info.value.diagnostics if message in d.message), None)
    assert first is not None, str(info.value)
    assert first.span is not None and (first.span.line, first.span.col) == where, first.render()


# --------------------------------------------------------------------------- export


RISK = """\
signal s
fis b {
  and = min  or = max  defuzz = centroid  resolution = 300
  input s [0, 1] = s { lo = ramp(1, 0)  hi = ramp(0, 1) }
  output y [0, 1] default nan {
    a = fn(0.2 + 0.5 * (eq(y, 0.5) + ge(y, 0.3)) + 0.1 * exp(le(y, 0.7)) - lt(y, 0.1)) height 0.8
    c = tri(0, 0.5, 1)
  }
  output z [0, 1] default nan { p = ramp(0, 1)  q = ramp(1, 0) }
  rules {
    s is lo => y is a, z is very p
    s is hi => y is c
    y is a or y is somewhat c => z is q weight 0.6
  }
}
"""


def test_riskdsl_chaining_and_fn_terms_export_as_fuzzylite_evaluates_them(tmp_path: pathlib.Path) -> None:
    """riskdsl's own text: eq(...) + ge(...) and exp(le(...)) are 1 and 0 in riskdsl; FuzzyLite's
    numpy booleans would add as a logical or and pass to exp in half precision, so the export
    multiplies them by 1 first; a height multiplies the Function (FuzzyLite's has none)."""
    model = load_text(RISK, tmp_path)
    exported = export_fll(model.ir).text
    assert ("term: a Function 0.8 * ( ( ( ( 0.2 + ( 0.5 * ( eq( x , 0.5 ) + ( ge( x , 0.3 ) * 1.0 ) ) ) ) + ( 0.1 * "
            "exp( ( le( x , 0.7 ) * 1.0 ) ) ) ) - lt( x , 0.1 ) ) )") in exported, exported
    assert "rule: if ( y is a or y is somewhat c ) then z is q with 0.6" in exported or \
        "rule: if y is a or y is somewhat c then z is q with 0.6" in exported, exported
    engine = fl.FllImporter().from_string(exported)
    values = points(engine, 400, np.random.default_rng(5), outside=0.3)
    assert_close(evaluate(model, values), run(engine, values))
    again = import_fll_text(exported, "again.fll").text
    assert import_fll_text(export_fll(load_text(again, tmp_path, "again.risk").ir).text, "third.fll").text == again
    with pytest.raises(ImportError_, match=r"is a function term \(fn, FuzzyLite's Function\): \.fis"):
        export_fis(model.ir)
    chained = load_text(RISK.replace("a = fn(", "a = tri(0, 0.2, 0.4)  old = fn(").replace(") height 0.8", ")"),
                        tmp_path, "chained.risk")
    with pytest.raises(ImportError_, match=r"the condition reads output 'y' \(the degrees the rules before it gave "
                                           r"its terms, FuzzyLite's chaining\): a \.fis rule reads the inputs only"):
        export_fis(chained.ir)


def test_a_rule_split_by_its_hedges_cannot_read_what_it_concludes(tmp_path: pathlib.Path) -> None:
    """FuzzyLite carries a rule's conclusion hedges to its later conclusions: riskdsl's `y is a,
    z is somewhat p` is written as two FuzzyLite rules, and the second would read the first's
    conclusion of the term the condition reads."""
    text = RISK.replace("s is lo => y is a, z is very p", "s is lo or y is c => y is very c, z is somewhat p")
    with pytest.raises(ImportError_, match="its condition reads a term that one of them concludes"):
        export_fll(load_text(text, tmp_path).ir)
