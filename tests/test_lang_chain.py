"""FuzzyLite's chaining, outputs read by later outputs, function terms and comparisons, against
pyfuzzylite (an oracle we did not write) and across numpy, generated Python, C and CasADi.

Engines are drawn by seeded generators that write each one twice, as `.risk` text and as FLL
text for pyfuzzylite (independently of riskdsl.interop), as tests/test_compile_fuzzy.py does.
"""

from __future__ import annotations

import math
from pathlib import Path

import fuzzylite as fl
import numpy as np
import pytest
from test_compile_fuzzy import DEFUZZ, HEDGES, INPUT_KINDS, SNORMS, TNORMS, _same, _term

import riskdsl
from riskdsl.compile import casadi_expr, codegen
from riskdsl.compile.codegen import build_c_library

MONOTONE = ("ramp", "sigmoid", "sshape", "zshape", "concave", "arc")


def _inputs(rng: np.random.Generator) -> tuple[str, str]:
    """Two inputs on [0, 1] and [-2, 3], three random terms each: (.risk text, FLL text)."""
    risk, fll = [], []
    for k, (lo, hi) in enumerate([(0.0, 1.0), (-2.0, 3.0)]):
        terms = [_term(rng, str(rng.choice(INPUT_KINDS)), lo, hi) for _ in range(3)]
        risk.append(f"  input x{k} [{lo}, {hi}] = s{k} {{\n" + "".join(f"    t{j} = {t[0]}\n" for j, t in enumerate(terms))
                    + "  }\n")
        fll.append(f"InputVariable: x{k}\n  enabled: true\n  range: {lo} {hi}\n  lock-range: true\n"
                   + "".join(f"  term: t{j} {t[1]}\n" for j, t in enumerate(terms)))
    return "".join(risk), "".join(fll)


def _hedges(rng: np.random.Generator, most: int) -> str:
    return "".join(f"{h} " for h in rng.choice(HEDGES, int(rng.integers(0, most + 1))))


def chain_engine(seed: int, kind: str) -> tuple[str, str]:
    """A random engine of ``kind`` (mamdani, tsukamoto) with outputs y and z, whose rules read
    the inputs and y's terms (FuzzyLite's chaining), in a random order: a condition on y may come
    before any rule concludes y, and rules concluding y may follow it. (.risk, FLL)."""
    rng = np.random.default_rng(seed)
    risk_in, fll_in = _inputs(rng)
    kinds = INPUT_KINDS if kind == "mamdani" else MONOTONE
    outs = {o: [_term(rng, str(rng.choice(kinds)), 0.0, 10.0) for _ in range(3)] for o in ("y", "z")}
    and_op, or_op = str(rng.choice(list(TNORMS))), str(rng.choice(list(SNORMS)))
    impl = str(rng.choice(list(TNORMS)))
    agg = str(rng.choice(["max", "sum", "probor", "einstein", "bounded", "normalized", "drastic"]))
    defuzz = str(rng.choice(["centroid", "bisector", "mom", "som", "lom"] if kind == "mamdani" else ["wtaver", "wtsum"]))
    rules_r, rules_f = [], []
    for n in range(int(rng.integers(4, 8))):
        props = []
        for _ in range(int(rng.integers(1, 3))):
            if rng.random() < 0.5:
                props.append(f"x{int(rng.integers(2))} is {_hedges(rng, 1)}t{int(rng.integers(3))}")
            else:
                props.append(f"y is {_hedges(rng, 2)}o{int(rng.integers(3))}")
        ante = f" {rng.choice(['and', 'or'])} ".join(props)
        out = "y" if n < 2 or rng.random() < 0.3 else "z"
        cons = f"{out} is {_hedges(rng, 1)}o{int(rng.integers(3))}"
        weight = float(rng.choice([1.0, 1.0, 0.6]))
        rules_r.append(f"    {ante} => {cons}" + (f" weight {weight}" if weight != 1.0 else ""))
        rules_f.append(f"  rule: if {ante} then {cons}" + (f" with {weight}" if weight != 1.0 else ""))
    default = "nan" if rng.random() < 0.5 else "5.0"
    settings = [f"and = {and_op}", f"or = {or_op}", f"defuzz = {defuzz}"]
    if kind == "mamdani":
        settings += [f"implication = {impl}", f"aggregation = {agg}", "resolution = 101"]
    risk = ('signal s0\nsignal s1\nfis e {\n' + "".join(f"  {s}\n" for s in settings) + risk_in
            + "".join(f"  output {o} [0.0, 10.0] default {default} {{\n"
                      + "".join(f"    o{j} = {t[0]}\n" for j, t in enumerate(ts)) + "  }\n" for o, ts in outs.items())
            + "  rules {\n" + "\n".join(rules_r) + "\n  }\n}\n")
    fl_defuzz = DEFUZZ[defuzz] + (" 101" if kind == "mamdani" else " Tsukamoto")
    fll = ("Engine: e\n" + fll_in
           + "".join(f"OutputVariable: {o}\n  enabled: true\n  range: 0.0 10.0\n  lock-range: true\n"
                     f"  aggregation: {SNORMS[agg] if kind == 'mamdani' else 'none'}\n  defuzzifier: {fl_defuzz}\n"
                     f"  default: {default}\n  lock-previous: false\n"
                     + "".join(f"  term: o{j} {t[1]}\n" for j, t in enumerate(ts)) for o, ts in outs.items())
           + f"RuleBlock: rb\n  enabled: true\n  conjunction: {TNORMS[and_op]}\n  disjunction: {SNORMS[or_op]}\n"
           + f"  implication: {TNORMS[impl] if kind == 'mamdani' else 'none'}\n  activation: General\n"
           + "\n".join(rules_f) + "\n")
    return risk, fll


def _formula(rng: np.random.Generator, name: str) -> tuple[str, str]:
    """A random membership-like formula of the output ``name`` (FLL's x) with comparisons."""
    c, m, w = (round(float(v), 3) for v in (rng.uniform(1, 9), rng.uniform(0, 10), rng.uniform(0.5, 3)))
    pieces = [
        ("lt({v}, {c}) * ({v} / {c}) + ge({v}, {c}) * ((10 - {v}) / (10 - {c}))", None),
        ("exp(0 - ((({v} - {m}) / {w}) ^ 2))", None),  # FuzzyLite has no unary -
        ("gt({v}, {m}) + eq({v}, {m}) * 0.5", None),
        ("le({v}, {c}) * abs(sin({v} / {w}))", "le({v}, {c}) * fabs(sin({v} / {w}))"),
        ("neq({v}, {m}) * (1 / (1 + ({v} - {m}) ^ 2))", None),
        # pyfuzzylite's min and max take numbers only (Python's max), not the grid's array
        ("ge({w}, abs({v} - {m})) * (1 - abs({v} - {m}) / {w})", "ge({w}, fabs({v} - {m})) * (1 - fabs({v} - {m}) / {w})"),
    ]
    r, f = pieces[int(rng.integers(len(pieces)))]
    return r.format(v=name, c=c, m=m, w=w), (f or r).format(v="x", c=c, m=m, w=w)


def function_engine(seed: int) -> tuple[str, str]:
    """A random Mamdani engine whose output's terms are function terms and membership terms."""
    rng = np.random.default_rng(seed)
    risk_in, fll_in = _inputs(rng)
    terms = []
    for _ in range(3):
        if rng.random() < 0.7:
            r, f = _formula(rng, "y")
            terms.append((f"fn({r})", f"Function {f}"))
        else:
            terms.append(_term(rng, str(rng.choice(INPUT_KINDS)), 0.0, 10.0))
    defuzz = str(rng.choice(["centroid", "bisector", "mom", "som", "lom"]))
    rules_r, rules_f = [], []
    for _ in range(int(rng.integers(2, 5))):
        ante = f"x{int(rng.integers(2))} is {_hedges(rng, 1)}t{int(rng.integers(3))}"
        cons = f"y is o{int(rng.integers(3))}"
        rules_r.append(f"    {ante} => {cons}")
        rules_f.append(f"  rule: if {ante} then {cons}")
    risk = ("signal s0\nsignal s1\nfis e {\n  and = min\n  or = max\n  resolution = 201\n  defuzz = " + defuzz + "\n"
            + risk_in + "  output y [0.0, 10.0] default nan unclipped {\n"
            + "".join(f"    o{j} = {t[0]}\n" for j, t in enumerate(terms)) + "  }\n"
            + "  rules {\n" + "\n".join(rules_r) + "\n  }\n}\n")
    fll = ("Engine: e\n" + fll_in + "OutputVariable: y\n  enabled: true\n  range: 0.0 10.0\n  lock-range: false\n"
           f"  aggregation: Maximum\n  defuzzifier: {DEFUZZ[defuzz]} 201\n  default: nan\n  lock-previous: false\n"
           + "".join(f"  term: o{j} {t[1]}\n" for j, t in enumerate(terms))
           + "RuleBlock: rb\n  enabled: true\n  conjunction: Minimum\n  disjunction: Maximum\n"
           + "  implication: Minimum\n  activation: General\n" + "\n".join(rules_f) + "\n")
    return risk, fll


def reading_engine(seed: int) -> tuple[str, str]:
    """A random Takagi-Sugeno engine whose outputs b and c read the outputs declared before them."""
    rng = np.random.default_rng(seed)
    risk_in, fll_in = _inputs(rng)
    k1, k2 = (round(float(v), 3) for v in rng.uniform(-1, 1, 2))
    pm = "+" if k2 >= 0 else "-"  # FuzzyLite's formulas have no unary minus
    outs = [  # name, range, terms as (.risk value, FLL term)
        ("a", (-1.0, 1.0), [("0.5", "Constant 0.5"), ("-0.25", "Constant -0.25"), (f"{k1} * x0", f"Linear {k1} 0 0")]),
        ("b", (-5.0, 5.0), [(f"a * x1 {pm} {abs(k2)}", f"Function a * x1 {pm} {abs(k2)}"), ("sin(x1) / (1 + a ^ 2)",
                                                                           "Function sin(x1) / (1 + a ^ 2)")]),
        ("c", (0.0, 5.0), [("abs(a - b)", "Function fabs(a - b)"), ("gt(b, a) * (b - a)", "Function gt(b, a) * (b - a)")]),
    ]
    rules_r, rules_f = [], []
    for name, _, terms in outs:
        for _ in range(int(rng.integers(1, 4))):
            ante = f"x{int(rng.integers(2))} is {_hedges(rng, 1)}t{int(rng.integers(3))}"
            if rng.random() < 0.25:
                ante = "x0 is any"
            cons = f"{name} is v{int(rng.integers(len(terms)))}"
            rules_r.append(f"    {ante} => {cons}")
            rules_f.append(f"  rule: if {ante} then {cons}")
    defuzz = str(rng.choice(["wtaver", "wtsum"]))
    risk = ("signal s0\nsignal s1\nfis e {\n  and = min\n  or = max\n  defuzz = " + defuzz + "\n" + risk_in
            + "".join(f"  output {n} [{lo}, {hi}] default nan {{\n" + "".join(f"    v{j} = {t[0]}\n" for j, t in enumerate(ts))
                      + "  }\n" for n, (lo, hi), ts in outs)
            + "  rules {\n" + "\n".join(rules_r) + "\n  }\n}\n")
    fll = ("Engine: e\n" + fll_in
           + "".join(f"OutputVariable: {n}\n  enabled: true\n  range: {lo} {hi}\n  lock-range: true\n"
                     f"  aggregation: none\n  defuzzifier: {DEFUZZ[defuzz]} TakagiSugeno\n  default: nan\n"
                     "  lock-previous: false\n" + "".join(f"  term: v{j} {t[1]}\n" for j, t in enumerate(ts))
                     for n, (lo, hi), ts in outs)
           + "RuleBlock: rb\n  enabled: true\n  conjunction: Minimum\n  disjunction: Maximum\n"
           + "  implication: none\n  activation: General\n" + "\n".join(rules_f) + "\n")
    return risk, fll


def _pyfuzzylite(fll: str, s0: np.ndarray, s1: np.ndarray, outputs: list[str]) -> dict[str, np.ndarray]:
    e = fl.FllImporter().from_string(fll)
    e.input_variable("x0").value = s0
    e.input_variable("x1").value = s1
    e.process()
    return {o: np.broadcast_to(np.asarray(e.output_variable(o).value, dtype=float), s0.shape) for o in outputs}


def _load(tmp_path: Path, name: str, text: str) -> riskdsl.Model:
    path = tmp_path / f"{name}.risk"
    path.write_text(text)
    return riskdsl.load(path)


ENGINES = {
    "chain_mamdani": (lambda s: chain_engine(s, "mamdani"), ["y", "z"], 16),
    "chain_tsukamoto": (lambda s: chain_engine(s, "tsukamoto"), ["y", "z"], 10),
    "function": (function_engine, ["y"], 10),
    "reading": (reading_engine, ["a", "b", "c"], 10),
}


@pytest.mark.parametrize("family", list(ENGINES))
def test_random_engines_agree_with_pyfuzzylite(family: str, tmp_path: Path) -> None:
    make, outputs, count = ENGINES[family]
    checked = 0
    for seed in range(count):
        risk, fll = make(100 * seed + 7)
        model = _load(tmp_path, f"e{seed}", risk)
        rng = np.random.default_rng(seed)
        s0, s1 = rng.uniform(0, 1, 150), rng.uniform(-2, 3, 150)
        ours = model.evaluator({"s0": s0, "s1": s1})
        theirs = _pyfuzzylite(fll, s0, s1, outputs)
        for o in outputs:
            ok, diff = _same(ours[f"e.{o}"], theirs[o], 1e-9)
            assert ok, f"seed {seed}, output {o}: max diff {diff}\n{risk}\n{fll}\nours {ours[f'e.{o}']}\ntheirs {theirs[o]}"
        checked += 1
    assert checked == count


@pytest.mark.parametrize("family", list(ENGINES))
def test_random_engines_agree_across_backends(family: str, tmp_path: Path) -> None:
    """numpy, the generated Python module, C (-Wall -Wextra -Werror) and CasADi, NaN inputs
    and points beyond the ranges included (1e-12 of the range)."""
    make, outputs, _ = ENGINES[family]
    for seed in range(2):
        risk, _fll = make(100 * seed + 7)
        model = _load(tmp_path, f"e{seed}", risk)
        rng = np.random.default_rng(seed)
        s0, s1 = rng.uniform(-0.2, 1.2, 40), rng.uniform(-2.5, 3.5, 40)
        s0[0], s1[1] = math.nan, math.nan
        signals = {"s0": s0, "s1": s1}
        ours = model.evaluator(signals)
        keys = [f"e.{o}" for o in outputs]
        scope: dict[str, object] = {}
        exec(compile(codegen.generate_python(model.ir, "m"), "m.py", "exec"), scope)  # noqa: S102 - our module
        lib = build_c_library(model.ir, tmp_path / f"c{seed}", f"e{seed}", flags=("-O2", "-Wall", "-Wextra", "-Werror"))
        f = casadi_expr.batch_function(model.ir, len(s0), outputs=keys)
        ca = f(s0=s0.reshape(1, -1), s1=s1.reshape(1, -1))
        got = {"python": scope["evaluate"](signals), "C": lib(signals),  # type: ignore[operator]
               "CasADi": {k: np.asarray(ca[k]).ravel() for k in keys}}
        for backend, values in got.items():
            for k in keys:
                ok, diff = _same(ours[k], values[k], 1e-11)
                assert ok, f"{backend}, seed {seed}, {k}: {diff}\n{risk}"


def test_chained_degree_is_what_earlier_rules_gave(tmp_path: Path) -> None:
    """By hand: `y is hi` reads the rules written before it only, joined by the aggregation."""
    model = _load(tmp_path, "c", """signal s
fis f {
  defuzz = centroid  aggregation = sum  resolution = 100
  input x [0, 1] = s { lo = ramp(1, 0)  hi = ramp(0, 1) }
  output y [0, 1] default nan { lo = ramp(1, 0)  hi = ramp(0, 1) }
  output z [0, 1] default nan { lo = ramp(1, 0)  hi = ramp(0, 1) }
  rules {
    y is hi => z is lo
    x is hi => y is hi weight 0.5
    x is very hi => y is hi
    y is hi => z is hi
    y is somewhat lo => z is lo
  }
}
""")
    xs = np.array([0.0, 0.3, 0.8, 1.0])
    env = model.evaluator.environment({"s": xs})
    np.testing.assert_array_equal(env["f#1"], 0.0)  # no rule concluded y is hi before it
    np.testing.assert_allclose(env["f#4"], 0.5 * xs + xs ** 2, rtol=0, atol=1e-15)  # sum of rules 2 and 3
    np.testing.assert_array_equal(env["f#5"], 0.0)  # y is lo: concluded by no rule


COMPARISONS = {"lt": np.less, "le": np.less_equal, "gt": np.greater, "ge": np.greater_equal, "eq": np.equal,
               "neq": np.not_equal}


def test_comparisons_in_every_backend(tmp_path: Path) -> None:
    """lt ... neq: 1 or 0, NaN where a side is NaN (not IEEE's 0 or 1), at every pair of special
    values, in numpy, the generated module, C and CasADi."""
    special = np.array([-math.inf, -1.0, -0.0, 0.0, 1e-300, 0.5, 1.0, math.inf, math.nan])
    a, b = (v.ravel() for v in np.meshgrid(special, special))
    lets = "".join(f"let {fn} = {fn}(p, q)\n" for fn in COMPARISONS)
    model = _load(tmp_path, "cmp", "signal p\nsignal q\n" + lets
                  + "fis f {\n  input x [0, 1] = lt(p, q) + 2 * eq(p, q) { all = rect(0, 1) }\n"
                  "  output y [0, 10] unclipped { v = x }\n  rules { x is all => y is v } }\n")
    signals = {"p": a, "q": b}
    with np.errstate(invalid="ignore"):
        want = {fn: np.where(np.isnan(a) | np.isnan(b), math.nan, op(a, b).astype(float)) for fn, op in COMPARISONS.items()}
    ours = model.evaluator.environment(signals)
    for fn in COMPARISONS:
        ok, diff = _same(np.broadcast_to(ours[fn], a.shape), want[fn], 0.0)
        assert ok, (fn, diff)
    # In the other backends through an output (lets are not outputs): lt + 2 eq, clamped to [0, 1].
    lt_eq = np.clip(want["lt"] + 2 * want["eq"], 0, 1)
    scope: dict[str, object] = {}
    exec(compile(codegen.generate_python(model.ir, "m"), "m.py", "exec"), scope)  # noqa: S102 - our module
    lib = build_c_library(model.ir, tmp_path / "c", "cmp", flags=("-O2", "-Wall", "-Wextra", "-Werror"))
    f = casadi_expr.batch_function(model.ir, len(a), outputs=["f.y"])
    for backend, y in (("numpy", model.evaluator(signals)["f.y"]), ("python", scope["evaluate"](signals)["f.y"]),  # type: ignore[operator]
                       ("C", lib(signals)["f.y"]), ("CasADi", np.asarray(f(p=a.reshape(1, -1), q=b.reshape(1, -1))["f.y"]).ravel())):
        ok, diff = _same(np.asarray(y, dtype=float), lt_eq, 0.0)
        assert ok, (backend, diff)


def test_nan_degree_from_numbers_counts_as_zero_but_a_nan_input_stays_nan(tmp_path: Path) -> None:
    """Under `or = sum` a degree exceeds 1 and `seldom` of it is NaN from numbers alone: FuzzyLite's
    activated degree counts it as 0 (pyfuzzylite's value); a NaN input still gives NaN."""
    risk = """signal s
fis f {
  or = sum  defuzz = centroid  resolution = 50
  input x [0, 1] = s { lo = ramp(1, 0)  all = rect(0, 1) }
  output y [0, 1] default nan unclipped { a = tri(0, 0.2, 0.4)  b = tri(0.5, 0.8, 1) }
  rules { x is lo or x is all => y is seldom a
    always => y is b weight 0.5 }
}
"""
    fll = ("Engine: f\nInputVariable: x\n  range: 0 1\n  lock-range: true\n  term: lo Ramp 1 0\n  term: all Rectangle 0 1\n"
           "OutputVariable: y\n  range: 0 1\n  lock-range: false\n  aggregation: Maximum\n  defuzzifier: Centroid 50\n"
           "  default: nan\n  term: a Triangle 0 0.2 0.4\n  term: b Triangle 0.5 0.8 1\nRuleBlock:\n  conjunction: none\n"
           "  disjunction: UnboundedSum\n  implication: Minimum\n  activation: General\n"
           "  rule: if x is lo or x is all then y is seldom a\n  rule: if x is any then y is b with 0.5\n")
    model = _load(tmp_path, "f", risk)
    xs = np.array([0.0, 0.2, 0.9, 1.0, math.nan])
    e = fl.FllImporter().from_string(fll)
    e.input_variable("x").value = xs[:-1]
    e.process()
    theirs = np.asarray(e.output_variable("y").value, dtype=float)
    ours = model.evaluator({"s": xs})["f.y"]
    np.testing.assert_allclose(ours[:-1], theirs, rtol=0, atol=1e-12)
    assert math.isnan(ours[-1])
    assert not np.isnan(ours[:-1]).any()  # at x = 0, seldom(2) is NaN: only b's cut is left


def test_a_rule_of_constant_degree_0_in_every_backend(tmp_path: Path) -> None:
    """A Tsukamoto rule whose degree is the constant 0 (`not always`, or a chained term no earlier
    rule concluded): its inverse is folded at compile time (the printed 1.0 / 0.0 raised
    ZeroDivisionError in the numpy evaluator); the default where nothing else fires."""
    model = _load(tmp_path, "z", """signal x
fis t {
  input x [0, 1] = x { lo = tri(0, 0.2, 0.4) }
  output y [0, 1] default 0.5 { a = sigmoid(10, 0.5)  b = ramp(0, 1) }
  output z [0, 1] default 0.25 { a = ramp(1, 0) }
  rules {
    not always => y is a
    x is lo => y is b
    y is a => z is a
  }
}
""")
    xs = np.array([0.1, 0.3, 0.6, math.nan])
    want = {"t.y": [0.5, 0.5, 0.5, math.nan], "t.z": [0.25, 0.25, 0.25, 0.25]}
    lib = build_c_library(model.ir, tmp_path / "c", "z", flags=("-O2", "-Wall", "-Wextra", "-Werror"))
    f = casadi_expr.batch_function(model.ir, len(xs), outputs=list(want))
    ca = f(x=xs.reshape(1, -1))
    for backend, got in (("numpy", model.evaluator({"x": xs})), ("C", lib({"x": xs})),
                         ("CasADi", {k: np.asarray(ca[k]).ravel() for k in want})):
        for k, w in want.items():
            ok, diff = _same(np.asarray(got[k], dtype=float), np.array(w), 1e-12)
            assert ok, (backend, k, got[k])


HAMACHER = """signal s
signal t
fis f {
  defuzz = centroid
  or = hamacher
  input x [0, 1] = s { lo = lshoulder(0.2, 0.8) }
  input y [0, 2] = t { mid = tri(0, 1, 2) }
  output p [0, 1] default nan { low = tri(0, 0.25, 0.5)  high = tri(0.5, 0.75, 1) }
  rules {
    x is lo or y is very mid => p is seldom high
    x is lo => p is low weight 0.5
  }
}
"""
HAMACHER_FLL = """Engine: f
InputVariable: x
  range: 0 1
  lock-range: true
  term: lo Triangle -inf 0.2 0.8
InputVariable: y
  range: 0 2
  lock-range: true
  term: mid Triangle 0 1 2
OutputVariable: p
  range: 0 1
  lock-range: true
  aggregation: Maximum
  defuzzifier: Centroid 1000
  default: nan
  term: low Triangle 0 0.25 0.5
  term: high Triangle 0.5 0.75 1
RuleBlock: f
  conjunction: AlgebraicProduct
  disjunction: HamacherSum
  implication: Minimum
  activation: General
  rule: if x is lo or y is very mid then p is seldom high
  rule: if x is lo then p is low with 0.5
"""


def test_hamacher_rounding_above_1_counts_as_fuzzylite_does(tmp_path: Path) -> None:
    """hamacher(1, 0.49) = 1 + 2^-52 and seldom of it is NaN from numbers alone (the reviewer's
    case: riskdsl gave NaN at s = 0, t = 0.7, pyfuzzylite 0.25): `or = hamacher` blocks take
    FuzzyLite's activated degree too."""
    model = _load(tmp_path, "h", HAMACHER)
    s = np.concatenate([[0.0, 0.0], np.linspace(0, 1, 41)])
    t = np.concatenate([[0.7, 0.3], np.linspace(0, 2, 41)])
    e = fl.FllImporter().from_string(HAMACHER_FLL)
    e.input_variable("x").value, e.input_variable("y").value = s, t
    e.process()
    theirs = np.asarray(e.output_variable("p").value, dtype=float)
    ok, diff = _same(model.evaluator({"s": s, "t": t})["f.p"], theirs, 1e-12)
    assert ok, diff


def test_a_nan_input_leaves_outputs_that_do_not_read_it(tmp_path: Path) -> None:
    """In a block whose degrees can leave [0, 1], the NaN kept for NaN inputs is that of the
    inputs each rule reads (semantics 2.8), not of every input of the block."""
    model = _load(tmp_path, "n", """signal s
signal t
fis f {
  or = sum
  input x [0, 1] = s { hi = rshoulder(0.2, 0.8) }
  input y [0, 1] = t { lo = lshoulder(0.2, 0.8) }
  output o [0, 1] default 0.5 { a = 0.25  b = 0.75 }
  output q [0, 1] { a = 0.25 }
  rules { x is hi or x is hi => o is seldom a
          x is hi => o is b weight 0.5
          y is lo => q is a }
}
""")
    out = model.evaluator({"s": np.array([1.0, math.nan]), "t": np.array([math.nan, 0.5])})
    assert out["f.o"][0] == 0.75 and math.isnan(out["f.o"][1])  # seldom(2) is NaN: rule 1 counts as 0
    assert math.isnan(out["f.q"][0]) and out["f.q"][1] == 0.25


@pytest.mark.parametrize(("settings", "fn_risk", "fn_fll", "fl_settings"), [
    ("aggregation = sum", "p - 0.5", "x - 0.5", ("UnboundedSum", "Minimum")),  # below 0: min(0, t) is t
    ("implication = bounded", "2 * p", "2 * x", ("Maximum", "BoundedDifference")),  # above 1: bounded(0, t) > 0
])
def test_function_terms_beyond_0_and_1_in_every_backend(settings: str, fn_risk: str, fn_fll: str,
                                                        fl_settings: tuple[str, str], tmp_path: Path) -> None:
    """A function term is used as it is (FuzzyLite's own terms/function dips below 0): a cut at
    degree 0 is then not empty, and C must not skip the rule (the reviewer's case: C gave 0.6
    where numpy, CasADi and pyfuzzylite gave 0.909524)."""
    model = _load(tmp_path, "f", f"""signal s
fis f {{
  defuzz = centroid
  {settings}
  input u [0, 1] = s {{ lo = lshoulder(0.2, 0.8)  hi = rshoulder(0.2, 0.8) }}
  output p [0, 1] default nan {{ a = fn({fn_risk})  b = tri(0.3, 0.6, 0.9) }}
  rules {{ u is lo => p is a   u is hi => p is b }}
}}
""")
    fll = ("Engine: f\nInputVariable: u\n  range: 0 1\n  lock-range: true\n  term: lo Triangle -inf 0.2 0.8\n"
           "  term: hi Triangle 0.2 0.8 inf\nOutputVariable: p\n  range: 0 1\n  lock-range: true\n"
           f"  aggregation: {fl_settings[0]}\n  defuzzifier: Centroid 1000\n  default: nan\n  term: a Function {fn_fll}\n"
           "  term: b Triangle 0.3 0.6 0.9\nRuleBlock: f\n  conjunction: AlgebraicProduct\n  disjunction: AlgebraicSum\n"
           f"  implication: {fl_settings[1]}\n  activation: General\n  rule: if u is lo then p is a\n"
           "  rule: if u is hi then p is b\n")
    xs = np.linspace(0, 1, 21)
    e = fl.FllImporter().from_string(fll)
    e.input_variable("u").value = xs
    e.process()
    theirs = np.asarray(e.output_variable("p").value, dtype=float)
    lib = build_c_library(model.ir, tmp_path / "c", "f", flags=("-O2", "-Wall", "-Wextra", "-Werror"))
    f = casadi_expr.batch_function(model.ir, len(xs), outputs=["f.p"])
    for backend, got in (("numpy", model.evaluator({"s": xs})["f.p"]), ("C", lib({"s": xs})["f.p"]),
                         ("CasADi", np.asarray(f(s=xs.reshape(1, -1))["f.p"]).ravel())):
        ok, diff = _same(np.asarray(got, dtype=float), theirs, 1e-9)
        assert ok, (backend, diff, got, theirs)


def test_a_mamdani_output_of_constant_degrees_in_every_backend(tmp_path: Path) -> None:
    """Degrees known when compiling (an input bound to 0 / 0): the output is computed then, so
    CasADi's unrolled set cannot drop the NaN (it gave 0 where the others give NaN; predates
    this session, found by the reviewer); the other block is evaluated as usual."""
    model = _load(tmp_path, "b", """signal s
fis m {
  defuzz = bisector
  input x [0, 1] = 0 / 0 { lo = lshoulder(0.2, 0.8) }
  output p [0, 1] { a = tri(0, 0.5, 1) }
  rules { x is lo => p is a }
}
fis n {
  defuzz = bisector
  input x [0, 1] = s { lo = lshoulder(0.2, 0.8) }
  output p [0, 1] { a = tri(0, 0.5, 1) }
  rules { x is lo => p is a }
}
""")
    s = np.array([0.1, math.nan])
    want = {"m.p": np.array([math.nan, math.nan]), "n.p": np.array([0.4995, math.nan])}
    f = casadi_expr.batch_function(model.ir, len(s), outputs=list(want))
    ca = f(s=s.reshape(1, -1))
    lib = build_c_library(model.ir, tmp_path / "c", "b", flags=("-O2", "-Wall", "-Wextra", "-Werror"))
    for backend, got in (("numpy", model.evaluator({"s": s})), ("C", lib({"s": s})),
                         ("CasADi", {k: np.asarray(ca[k]).ravel() for k in want})):
        for k, w in want.items():
            ok, diff = _same(np.asarray(got[k], dtype=float), w, 1e-12)
            assert ok, (backend, k, got[k])
