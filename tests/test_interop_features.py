"""Issue 12 items 5 and 6: hand-written FLL engines for every construct the importer maps, against
pyfuzzylite 8 (each construct's riskdsl text is checked, and the values agree to 1e-9); every
construct it does not map is an error at its line and column; exports of fis, factor and matrix
blocks, run by pyfuzzylite, agree with riskdsl; riskdsl and FuzzyLite read back each other's
text (fixed points)."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
from interop_oracle import fl, points, run, run_rows
from test_interop_fuzzylite import assert_close, evaluate, load_text

import riskdsl
from riskdsl.interop import ImportError_, export_model
from riskdsl.interop.fll import export_fll, import_fll_text
from riskdsl.lang.ir import FisStep

ROOT = pathlib.Path(__file__).resolve().parent.parent


def oracle(text: str, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """pyfuzzylite's values (point by point unless every rule block's activation is General)."""
    engine = fl.FllImporter().from_string(text)
    if all(isinstance(b.activation, fl.General) for b in engine.rule_blocks if b.enabled):
        return run(engine, values)
    return run_rows(engine, values)


def agrees_and_round_trips(text: str, tmp: pathlib.Path, n: int = 2000, seed: int = 7) -> str:
    """Imports ``text``; riskdsl agrees with pyfuzzylite on it inside the ranges and on the
    exported engine beyond them; import -> export -> import is a fixed point. The .risk text."""
    imported = import_fll_text(text, "e.fll")
    model = load_text(imported.text, tmp)
    values = points(fl.FllImporter().from_string(text), n, np.random.default_rng(seed))
    assert_close(evaluate(model, values), oracle(text, values))
    exported = export_fll(model.ir).text
    wide = points(fl.FllImporter().from_string(exported), n, np.random.default_rng(seed + 1), outside=0.4)
    assert_close(evaluate(model, wide), oracle(exported, wide))
    assert import_fll_text(exported, "again.fll").text == imported.text
    return imported.text


# Every term kind and every way to write it: infinite shoulders, vertical edges, a negative Bell
# width and standard deviation, Rectangle (as a trapezoid and as a singleton), the not and any
# hedges, nesting, weights, a disabled input variable, an input without terms read by a Linear
# term, a Linear term without its constant, two rule blocks with the same operators.
ALL_FEATURES = """\
# every supported construct
Engine: features
  description: not kept (docs/interop.md)
InputVariable: a
  description: the first input
  enabled: true
  range: 0 10
  lock-range: false
  term: tri Triangle 0 2.5 5
  term: tri_edge Triangle 5 5 7.5
  term: low Triangle -inf 1 3
  term: high Trapezoid 6 8 inf inf
  term: trap Trapezoid 2 3 4 6
  term: trap_left Trapezoid -inf 0 2 4
  term: up Ramp 3 7
  term: down Ramp 7 3
  term: bell Bell 5 -2 1.5
  term: gauss Gaussian 4 -1.25
  term: sig Sigmoid 5 -1.5
  term: rect Rectangle 2 6
  term: spot Rectangle 5 5 1.0
InputVariable: b
  enabled: true
  range: -1 1
  lock-range: true
  term: neg Ramp 0 -1
  term: pos Ramp 0 1
  term: mid Gaussian 0 0.3
InputVariable: off
  enabled: false
  range: 0 1
  term: any_t Triangle 0 0.5 1
InputVariable: gain
  range: 0 2
OutputVariable: y
  enabled: true
  range: 0 1
  lock-range: false
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: 0.25
  lock-previous: false
  term: lo Constant 0.1
  term: hi Constant 0.9
  term: lin Linear 0.05 -0.2 0 0.3 0.2
  term: lin0 Linear 0.01 0.1 0 0.1
OutputVariable: z
  range: -2 2
  lock-range: true
  defuzzifier: WeightedAverage
  default: nan
  term: one Constant 1
  term: far Constant 1.5
  term: slope Linear 0 1 0 0
RuleBlock: first
  conjunction: AlgebraicProduct
  disjunction: AlgebraicSum
  activation: General
  rule: if a is tri and b is neg then y is lo and z is one
  rule: if a is tri_edge or a is low then y is hi with 0.5
  rule: if (a is high or a is trap) and not_a_hedge_free is x then y is lo
  rule: if a is not up and ( b is pos or b is not mid ) then y is lin with 0.75
  rule: if a is down or a is bell and b is mid then z is far
  rule: if a is gauss then y is lin0 and z is slope
  rule: if a is any then z is one with 0.1
  rule: if a is not any then y is hi
  rule: if off is any_t or a is sig then y is hi with 0.3
  rule: if a is not not rect and b is not pos then y is lo
RuleBlock: second
  enabled: true
  conjunction: AlgebraicProduct
  disjunction: AlgebraicSum
  activation: General
  rule: if a is spot then y is hi
  rule: if a is trap_left and (b is mid or (b is neg and a is up)) then z is slope
RuleBlock: off
  enabled: false
  conjunction: EinsteinProduct
  rule: if a is tri and b is pos then y is hi
"""


def features_text() -> str:
    # The third rule above names an unknown variable on purpose for another test; fix it here.
    return ALL_FEATURES.replace("and not_a_hedge_free is x ", "")


def test_every_feature_agrees_with_pyfuzzylite(tmp_path: pathlib.Path) -> None:
    agrees_and_round_trips(features_text(), tmp_path, 3000)


def test_every_feature_maps_as_documented() -> None:
    imported = import_fll_text(features_text(), "features.fll")
    text = imported.text
    for line in ("tri = tri(0, 2.5, 5)", "tri_edge = tri(5, 5, 7.5)", "low = lshoulder(1, 3)",
                 "high = rshoulder(6, 8)", "trap_left = lshoulder(2, 4)", "up = ramp(3, 7)",
                 "down = ramp(7, 3)", "bell = gbell(2, 1.5, 5)", "gauss = gauss(4, 1.25)",
                 "sig = sigmoid(-1.5, 5)", "rect = rect(2, 6)", "spot = rect(5, 5)",
                 'signal a "the first input"', "_all = rect(0, 2)",
                 "lin = 0.05 * a - 0.2 * b + 0.3 * gain + 0.2", "lin0 = 0.01 * a + 0.1 * b + 0.1 * gain",
                 "a is not up and (b is pos or b is not mid) => y is lin weight 0.75",
                 "not always or a is sig => y is hi weight 0.3",  # a disabled variable's propositions are 0
                 "always => z is one weight 0.1", "not always => y is hi", "a is not not rect and b is not pos => y is lo",
                 "a is down or a is bell and b is mid => z is far",
                 "a is trap_left and (b is mid or b is neg and a is up) => z is slope",
                 "output y [0, 1] default 0.25 unclipped {", "output z [-2, 2] default nan {"):
        assert line in text, line
    assert "EinsteinProduct" not in text and "description" not in text
    assert [w.message for w in imported.warnings] == ["rule block 'off' is disabled (enabled: false): not imported"]


def test_a_locked_output_keeps_its_constants_in_range() -> None:
    # z above is locked to [-2, 2]: riskdsl needs its constants in range (FuzzyLite averages a
    # constant beyond the range before it clips).
    with pytest.raises(ImportError_, match=r"the constant 5 of term 'five' lies outside the locked range \[-2, 2\] of "
                                           r"output 'z': riskdsl needs constants inside"):
        import_fll_text(features_text().replace("term: far Constant 1.5", "term: far Constant 1.5\n  term: five Constant 5"),
                        "x.fll")


# Mamdani: every term kind on inputs and outputs, heights, a negative Spike width and Gaussian
# deviation, a SemiEllipse and a Binary written backwards, every hedge before a term, any, the
# hedges of a rule's earlier conclusions carried to its later ones (FuzzyLite's Consequent.modify
# hedges one running degree), Einstein and normalized norms, Bisector at 500 points.
MAMDANI = """\
Engine: mam
InputVariable: a
  range: 0 10
  lock-range: false
  term: tri Triangle 0 2.5 5 0.8
  term: rect Rectangle 6 2
  term: rmp Ramp 7 3
  term: ss SShape 1 4
  term: zs ZShape 6 9 0.7
  term: pis PiShape 1 3 5 7
  term: cosn Cosine 5 4
  term: spk Spike 5 -3
  term: cc Concave 3 5
  term: g2 GaussianProduct 3 1 6 1.5
  term: sd SigmoidDifference 2 3 3 7
  term: sp SigmoidProduct 2 3 -3 7
  term: arc Arc 4 8
  term: se SemiEllipse 8 2
  term: bin Binary 5 -inf
  term: dis Discrete 0 0 5 1 10 0.2
InputVariable: b
  range: -1 1
  lock-range: true
  term: neg Ramp 0 -1
  term: pos Ramp 0 1
  term: mid Bell 0 0.4 2 0.9
OutputVariable: y
  range: 0 1
  lock-range: true
  aggregation: AlgebraicSum
  defuzzifier: Bisector 500
  default: 0.5
  lock-previous: false
  term: lo Triangle 0 0.2 0.5 0.5
  term: hi Gaussian 0.8 -0.1
  term: mid Bell 0.5 0.2 2
OutputVariable: z
  range: 0 1
  lock-range: false
  aggregation: AlgebraicSum
  defuzzifier: Bisector 500
  default: nan
  lock-previous: false
  term: d Discrete 0 0 0.5 1 1 0
  term: e SemiEllipse 0.2 0.9 0.6
  term: s Sigmoid 0.5 -12
RuleBlock: rb
  conjunction: EinsteinProduct
  disjunction: NormalizedSum
  implication: AlgebraicProduct
  activation: General
  rule: if a is very tri and b is not somewhat pos then y is extremely lo and z is seldom d
  rule: if a is rect or a is rmp or a is ss then y is hi with 0.5
  rule: if (a is zs or a is pis) and b is neg then z is very e and y is mid
  rule: if a is cosn or a is spk or a is cc or a is g2 then z is s
  rule: if a is sd or a is sp or a is arc then y is not lo
  rule: if a is se or a is bin or a is dis then z is e and y is somewhat hi
  rule: if b is very any then y is mid with 0.1
  rule: if b is not any then z is d
"""


def test_mamdani_features_agree_and_map_as_documented(tmp_path: pathlib.Path) -> None:
    text = agrees_and_round_trips(MAMDANI, tmp_path)
    for line in ("fis mam {", "and = einstein", "or = normalized", "implication = prod", "aggregation = probor",
                 "defuzz = bisector", "resolution = 500", "tri = tri(0, 2.5, 5) height 0.8", "rect = rect(2, 6)",
                 "rmp = ramp(7, 3)", "ss = sshape(1, 4)", "zs = zshape(6, 9) height 0.7", "pis = pishape(1, 3, 5, 7)",
                 "cosn = cosine(5, 4)", "spk = spike(5, 3)", "cc = concave(3, 5)", "g2 = gauss2(3, 1, 6, 1.5)",
                 "sd = sigdiff(2, 3, 3, 7)", "sp = sigprod(2, 3, -3, 7)", "arc = arc(4, 8)", "se = semiellipse(2, 8)",
                 "bin = binary(5, -1)", "dis = discrete(0, 0, 5, 1, 10, 0.2)", "mid = gbell(0.4, 2, 0) height 0.9",
                 "output y [0, 1] default 0.5 {", "output z [0, 1] default nan unclipped {",
                 "hi = gauss(0.8, 0.1)", "e = semiellipse(0.2, 0.9) height 0.6", "s = sigmoid(-12, 0.5)",
                 # the hedges FuzzyLite applies: z's degree in rule 1 is seldom(extremely(degree))
                 "a is very tri and b is not somewhat pos => y is extremely lo, z is seldom extremely d",
                 "(a is zs or a is pis) and b is neg => y is very mid, z is very e",
                 "a is se or a is bin or a is dis => y is somewhat hi, z is e",
                 "always => y is mid weight 0.1", "not always => z is d"):
        assert line in text, line


# Tsukamoto: every monotone kind, a height, hedges, a non-General activation (pyfuzzylite runs it
# point by point), a weighted average and a weighted sum output of one rule block (two riskdsl
# blocks).
TSUKAMOTO = """\
Engine: tsu
InputVariable: x
  range: 0 1
  lock-range: false
  term: lo Ramp 1 0
  term: mid Triangle 0 0.5 1
  term: hi Ramp 0 1
OutputVariable: y
  range: 0 10
  lock-range: false
  aggregation: none
  defuzzifier: WeightedAverage Tsukamoto
  default: nan
  lock-previous: false
  term: r Ramp 0 10 0.9
  term: s Sigmoid 5 2
  term: c Concave 8 10
OutputVariable: w
  range: 0 10
  lock-range: true
  aggregation: none
  defuzzifier: WeightedSum Tsukamoto
  default: 2.5
  lock-previous: false
  term: ss SShape 0 10
  term: zz ZShape 0 10
  term: ar Arc 0 10
RuleBlock: rb
  conjunction: none
  disjunction: none
  implication: none
  activation: Highest 2
  rule: if x is lo then y is r and w is ss
  rule: if x is very mid then y is s and w is somewhat zz with 0.8
  rule: if x is hi then y is extremely c and w is ar
"""


def test_tsukamoto_features_agree_and_map_as_documented(tmp_path: pathlib.Path) -> None:
    text = agrees_and_round_trips(TSUKAMOTO, tmp_path, 300)
    for line in ("fis rb_wtaver {", "fis rb_wtsum {", "defuzz = wtsum", "activation = highest(2)",
                 "r = ramp(0, 10) height 0.9", "s = sigmoid(2, 5)", "c = concave(8, 10)", "ss = sshape(0, 10)",
                 "zz = zshape(0, 10)", "ar = arc(0, 10)", "output w [0, 10] default 2.5 {",
                 "x is very mid => y is s weight 0.8", "x is very mid => w is somewhat zz weight 0.8",
                 "x is hi => w is extremely ar"):  # y's hedge carried to w
        assert line in text, line


@pytest.mark.parametrize("activation", ["General", "First 2 0.1", "Last 1 0", "Lowest 2", "Proportional",
                                        "Threshold >= 0.25"])
def test_activation_methods_agree(activation: str, tmp_path: pathlib.Path) -> None:
    text = agrees_and_round_trips(TSUKAMOTO.replace("Highest 2", activation), tmp_path, 200)
    assert ("activation" in text) == (activation != "General")


TSK = """\
Engine: e
InputVariable: x
  range: 0 1
  lock-range: false
  term: lo Ramp 1 0
  term: hi Ramp 0 1
OutputVariable: y
  range: 0 1
  lock-range: false
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  lock-previous: false
  term: a Constant 0.2
  term: b Constant 0.8
RuleBlock: r
  conjunction: AlgebraicProduct
  disjunction: AlgebraicSum
  activation: General
  rule: if x is lo then y is a
  rule: if x is hi then y is b
"""


MAMDANI_Y = ("OutputVariable: y", "OutputVariable: m\n  range: 0 1\n  aggregation: Maximum\n  defuzzifier: Centroid\n"
             "  term: t Triangle 0 0.5 1\nOutputVariable: y")


@pytest.mark.parametrize(("change", "message", "where"), [
    # mapped (no error): every term kind, heights, hedges, activations, norms
    (("term: lo Ramp 1 0", "term: lo Spike 0 1"), "", None),
    (("term: lo Ramp 1 0", "term: lo Cosine 0 1"), "", None),
    (("term: lo Ramp 1 0", "term: lo Ramp 1 0 0.5"), "", None),
    (("if x is lo then", "if x is very lo then"), "", None),
    (("if x is lo then", "if x is seldom extremely somewhat not lo then"), "", None),
    (("activation: General", "activation: Highest 2"), "", None),
    (("activation: General", "activation: Proportional"), "", None),
    (("conjunction: AlgebraicProduct\n", "conjunction: HamacherProduct\n  rule: if x is lo and x is hi then y is a\n"),
     "", None),
    (("disjunction: AlgebraicSum\n", "disjunction: DrasticSum\n  rule: if x is lo or x is hi then y is a\n"), "", None),
    (("rule: if x is hi then y is b", "rule: if x is hi then y is b\n  rule: if x is not lo then y is b"),
     "", None),  # two rules concluding one term under aggregation none: the sum, mapped
    (("aggregation: none", "aggregation: Maximum"), "", None),  # one rule per term: the aggregation does not matter
    (("rule: if x is hi then y is b", "rule: if x is hi and x is lo then y is b"), "", None),
    (("conjunction: AlgebraicProduct", "conjunction: none"), "", None),  # unused
    (("lock-previous: false", "lock-previous: true"), "", None),  # a warning, below
    # not mapped
    (("term: lo Ramp 1 0", "term: lo Ramp 1 1"), "FuzzyLite gives NaN for a Ramp whose start equals its end", (5, 9)),
    (("term: lo Ramp 1 0", "term: lo Triangle 1 0 2"), "its vertices are not in increasing order", (5, 9)),
    (("term: lo Ramp 1 0", "term: lo Triangle 0 nan 1"), "term 'lo' has a NaN parameter", (5, 9)),
    (("term: lo Ramp 1 0", "term: lo Ramp 1 0 1.5"), "has the height 1.5: riskdsl's heights lie in [0, 1]", (5, 21)),
    (("then y is a\n", "then y is any\n"), "the hedge 'any' in a consequent (a rule that concludes at degree 1) is "
     "not mapped", (20, 30)),
    (("term: a Constant 0.2", "term: a Function 2*x"), "Function term 'a' (2*x) is not mapped: the engine has a "
     "variable named 'x'", (14, 11)),
    (("term: a Constant 0.2", "term: a Linear 1 2 3"), "Linear term 'a' has 3 coefficients; the engine has 1 input "
     "variables", (14, 9)),
    ((MAMDANI_Y[0], MAMDANI_Y[1].replace("Triangle 0 0.5 1", "Linear 1 0")),
     "a Linear term in the Mamdani output 'm' (term 't') is not mapped: it reads the input variables", (11, 11)),
    (("defuzzifier: WeightedAverage TakagiSugeno", "defuzzifier: Bisector 100"),
     "output variable 'y' is Mamdani (Bisector) and has no aggregation (FuzzyLite fails on it)", (10, 16)),
    (("defuzzifier: WeightedAverage TakagiSugeno", "defuzzifier: Bisector 100"),
     "the rule block 'r' concludes a Mamdani output and has no implication (FuzzyLite fails on it)", (16, 12)),
    ((MAMDANI_Y[0], MAMDANI_Y[1].replace("Triangle 0 0.5 1", "Function 1 - x * x")),
     "Function term 't' of the Mamdani output 'm' (1 - x * x) is not mapped: the engine has a variable named 'x', "
     "which FuzzyLite's Function terms reserve (it fails on them)", (11, 11)),
    (("defuzzifier: WeightedAverage TakagiSugeno", "defuzzifier: WeightedAverage Tsukamoto"),
     "output variable 'y' (WeightedAverage Tsukamoto) has terms Constant: a mix of Takagi-Sugeno and Tsukamoto terms",
     (11, 16)),
    (("defuzzifier: WeightedAverage TakagiSugeno", "defuzzifier: WeightedAverage Automatic\n  term: t Triangle 0 0.5 1"),
     "FuzzyLite evaluates Triangle at the activation degree (inverse Tsukamoto)", (11, 16)),
    (("default: nan", "default: inf"), "an infinite default is not mapped", (12, 12)),
    (("rule: if x is hi then y is b", "rule: if x is hi then y is b with 1.5"),
     "rule weight 1.5 is outside [0, 1], which riskdsl's weights lie in (not mapped)", (21, 37)),
    (("rule: if x is hi then y is b", "rule: if x is hi then x is b"), "'x' is an input variable", (21, 25)),
    (("rule: if x is hi then y is b", "rule: if y is b then y is b"), "the condition reads the Takagi-Sugeno output "
     "variable 'y' (FuzzyLite's chaining on the degrees the earlier rules gave its terms), which is not mapped", (21, 12)),
    (("rule: if x is hi then y is b", "rule: if x is hi then y is c"), "unknown term 'c' of output variable 'y'",
     (21, 30)),
    (("rule: if x is hi then y is b", "rule: if w is hi then y is b"), "unknown variable 'w'", (21, 12)),
    (("rule: if x is hi then y is b", "rule: x is hi then y is b"), "expected a rule 'if ... then ...'", (21, 9)),
    (("rule: if x is hi then y is b", "rule: if x is hi then y is b\nRuleBlock: more\n  conjunction: AlgebraicProduct\n"
      "  activation: Highest 1\n  rule: if x is lo then y is b"),
     "rule blocks 'r' and 'more' conclude the same output with different activations", (22, 12)),
    (("  range: 0 1\n  lock-range: false\n  term: lo", "  range: 0 inf\n  lock-range: false\n  term: lo"),
     "needs a finite range", (3, 10)),
    (("InputVariable: x", "InputVariable: x\n  colour: blue"), "'colour' is not a property of InputVariable", (3, 3)),
    (("InputVariable: x", "InputVariable: x\n  nonsense"), "expected 'key: value'", (3, 3)),
    (("OutputVariable: y", "InputVariable: y2\n  range: 0 1\n  term: t Ramp 0 1\nOutputVariable: x"),
     "a variable named 'x' is already declared", (10, 17)),
])
def test_constructs_that_do_not_map_are_located_errors(change: tuple[str, str], message: str,
                                                      where: tuple[int, int] | None, tmp_path: pathlib.Path) -> None:
    old, new = change
    assert old in TSK
    text = TSK.replace(old, new, 1)
    if not message:  # mapped, and the same values as pyfuzzylite's
        agrees_and_round_trips(text, tmp_path, 300)
        return
    with pytest.raises(ImportError_) as info:
        import_fll_text(text, "e.fll")
    assert message in str(info.value), str(info.value)
    first = next(d for d in info.value.diagnostics if message in d.message)
    assert first.span is not None and where is not None
    assert (first.span.line, first.span.col) == where, first.render()
    assert first.render().startswith(f"e.fll:{where[0]}:{where[1]}: error: ")


def test_hedges_in_takagi_sugeno_conclusions_weight_their_values(tmp_path: pathlib.Path) -> None:
    # FuzzyLite hedges the degree a Takagi-Sugeno value is weighted with, and applies m's `very`
    # to y's degree too (one running degree): the import writes both on y's conclusion.
    text = (TSK.replace(*MAMDANI_Y).replace("activation: General", "implication: Minimum\n  activation: General")
            .replace("then y is a", "then m is very t and y is seldom a"))
    risk = agrees_and_round_trips(text, tmp_path, 300)
    assert "y is seldom very a" in risk


def test_aggregation_that_matters_is_an_error() -> None:
    text = TSK.replace("aggregation: none", "aggregation: Maximum").replace(
        "rule: if x is hi then y is b", "rule: if x is hi then y is b\n  rule: if x is lo then y is b")
    with pytest.raises(ImportError_, match=r"e.fll:7:17: error: output variable 'y': FuzzyLite joins the rules that "
                                           r"conclude 'y is b' \(lines 21, 22\) before weighing them, with the "
                                           r"aggregation max; riskdsl weighs each rule on its own \(not mapped\)"):
        import_fll_text(text, "e.fll")


def test_mixed_defuzzifiers_are_blocks_and_mixed_operators_are_errors(tmp_path: pathlib.Path) -> None:
    two = TSK.replace("OutputVariable: y", "OutputVariable: w\n  range: 0 1\n  defuzzifier: WeightedSum\n"
                      "  term: c Constant 1\nOutputVariable: y").replace("then y is a", "then y is a and w is c")
    text = agrees_and_round_trips(two, tmp_path, 300)
    assert "fis r_wtaver {" in text and "fis r_wtsum {" in text
    blocks = TSK + ("RuleBlock: more\n  conjunction: Minimum\n  rule: if x is lo and x is hi then y is a\n")
    blocks = blocks.replace("rule: if x is hi then y is b", "rule: if x is hi and x is lo then y is b")
    with pytest.raises(ImportError_, match="e.fll:22:12: error: the rule blocks 'r' and 'more' conclude the same output "
                                           "and join 'and' with different operators: riskdsl has one per block"):
        import_fll_text(blocks, "e.fll")


def test_what_riskdsl_states_differently_is_a_located_warning(tmp_path: pathlib.Path) -> None:
    text = TSK.replace("lock-previous: false", "lock-previous: true").replace(
        "range: 0 1\n  lock-range: false\n  aggregation", "range: 0.3 0.5\n  lock-range: false\n  aggregation")
    imported = import_fll_text(text, "e.fll")
    shown = [w.render().splitlines()[0] for w in imported.warnings]
    assert shown == [
        "e.fll:13:18: warning: output variable 'y': lock-previous: true keeps the previous value where no rule fires, "
        "which depends on the order of evaluation; riskdsl evaluates every point on its own (not mapped) and gives "
        "the default there",
        "e.fll:7:17: warning: output 'y': its range [0.3, 0.5] is widened to [0.2, 0.8] to hold its constants and "
        "default, as riskdsl's checker wants; FuzzyLite does not clip it, nor does riskdsl (unclipped), so no value "
        "changes"]
    assert "output y [0.2, 0.8] default nan unclipped {" in imported.text
    # The rest agrees: pyfuzzylite without lock-previous, at every point.
    model = load_text(imported.text, tmp_path)
    values = points(fl.FllImporter().from_string(text), 500, np.random.default_rng(1))
    fresh = fl.FllImporter().from_string(text.replace("lock-previous: true", "lock-previous: false"))
    assert_close(evaluate(model, values), run(fresh, values))


def test_names_riskdsl_cannot_take_are_renamed_with_a_warning(tmp_path: pathlib.Path) -> None:
    text = (TSK.replace("InputVariable: x", "InputVariable: not").replace("x is", "not is")
            .replace("Engine: e", "Engine: y").replace("term: lo Ramp", "term: weight Ramp").replace("is lo", "is weight")
            .replace("term: a Constant", "term: always Constant").replace("y is a", "y is always"))
    text += "InputVariable: 2fast\n  range: 0 1\n  term: t Ramp 0 1\n"
    imported = import_fll_text(text, "e.fll")
    model = load_text(imported.text, tmp_path)
    assert set(model.signals) == {"not_", "_2fast"} and "fis y {" in imported.text
    assert "input _2fast [0, 1] = _2fast" in imported.text
    assert "not_ is weight_ => y is always_" in imported.text
    renames = [w.message for w in imported.warnings if "is named" in w.message]
    assert len(renames) == 4, renames  # not, weight, always, 2fast
    engine = fl.FllImporter().from_string(text)
    values = points(engine, 300, np.random.default_rng(2))
    got = model.evaluator({"not_": values["not"], "_2fast": values["_2fast"]})["y.y"]
    assert_close({"y": got}, {"y": run(engine, values)["y"]})


def test_disabled_output_is_left_out_with_a_warning() -> None:
    text = TSK + "OutputVariable: unused\n  enabled: false\n  defuzzifier: Centroid\n  term: t Triangle 0 1 2\n"
    text = text.replace("then y is b", "then y is b and unused is t")
    imported = import_fll_text(text, "e.fll")
    assert "unused" not in imported.text.split("# docs")[1]
    assert any("is disabled (enabled: false): not imported" in w.message for w in imported.warnings)


# --------------------------------------------------------------------------- exports of a model's blocks


def test_matrix_block_runs_in_pyfuzzylite() -> None:
    model = riskdsl.load(ROOT / "rules/levels.risk")
    exported = export_fll(model.ir).text
    engine = fl.FllImporter().from_string(exported)
    values = points(engine, 3000, np.random.default_rng(0), outside=0.2)
    got = model.evaluator({"likelihood": values["likelihood"], "severity": values["severity"]})["level"]
    assert_close({"level": got}, run(engine, values))


@pytest.mark.parametrize("block", ["collision", "collision.level"])
def test_factor_blocks_run_in_pyfuzzylite(block: str) -> None:
    model = riskdsl.load(ROOT / "rules/panda/collision.risk")
    exported = export_fll(model.ir, block).text
    assert "input d is bound to obstacle_distance in the .risk file" in exported or block.endswith("level")
    engine = fl.FllImporter().from_string(exported)
    rng = np.random.default_rng(5)
    n = 2000
    signals = {"obstacle_distance": rng.uniform(-0.2, 1.7, n), "approach_velocity": rng.uniform(-2.5, 2.5, n),
               "ee_speed": rng.uniform(0, 2, n)}
    env = model.evaluator.environment(signals)
    step = next(s for s in model.ir.steps if isinstance(s, FisStep) and s.name == block)
    values = {iv.name: env[fi.key] for iv, fi in zip(engine.input_variables, step.inputs)}
    want = {ov.name: env[fo.key] for ov, fo in zip(engine.output_variables, step.outputs)}
    assert_close(run(engine, values), want)


def test_a_fis_block_with_params_and_expressions(tmp_path: pathlib.Path) -> None:
    (tmp_path / "m.risk").write_text("""
param k = 0.5 in [0, 1]
signal s
signal t "the second one"
let u = 2 * t
fis f {
  and = min
  or = max
  input x [0, 1] = s { lo = lshoulder(0.2, 0.8)  hi = rshoulder(0.2, 0.8)  at = singleton(0.5)  edge = lshoulder(0.4, 0.4) }
  input v [0, 2] = u { g = gauss(1, 0.3)  b = gbell(0.5, 2, 1.5)  sg = sigmoid(4, 1) }
  output y [-1, 3] default 0.5 {
    a = 0
    b = k * x + 2 * (v - 1) / 4 + 1
    c = -(x - v) * 0.5
    unused = 2.5
  }
  rules {
    x is lo and v is g => y is a
    not (x is hi or v is not b) => y is b weight 0.5
    x is at or x is edge => y is c
    not (not (v is sg)) => y is b
    always => y is a weight 0.01
  }
}
fis other { input z [0, 1] = f.y { t = tri(0, 0.5, 1) } output w [0, 1] { o = 1 } rules { z is t => w is o } }
""")
    model = riskdsl.load(tmp_path / "m.risk")
    with pytest.raises(ImportError_, match=r"has 2 blocks \(f, other\): choose one with --block NAME"):
        export_fll(model.ir)
    with pytest.raises(ImportError_, match="has no block 'g'"):
        export_fll(model.ir, "g")
    result = export_model(model.ir, "fll", "f")
    assert [w.message for w in result.warnings] == [
        "param 'k' is exported as its default 0.5: FLL consequents read only the engine's inputs"]
    assert "# input x is bound to s in the .risk file" in result.text
    assert "# input v is bound to u in the .risk file" in result.text
    assert "description: the second one" not in result.text  # v reads a let, not the signal t
    assert "term: unused Constant 2.5" in result.text
    assert "term: b Linear 0.5 0.5 0.5" in result.text
    engine = fl.FllImporter().from_string(result.text)
    rng = np.random.default_rng(9)
    s, t = rng.uniform(-0.5, 1.5, 3000), rng.uniform(-0.5, 1.5, 3000)
    env = model.evaluator.environment({"s": s, "t": t})
    assert_close(run(engine, {"x": env["f.x"], "v": env["f.v"]}), {"y": env["f.y"]})
    assert "f.z" not in env  # nothing from the other block
    other = export_fll(model.ir, "other").text
    assert "# input z is bound to f.y in the .risk file" in other


def test_not_of_a_compound_needs_dual_operators(tmp_path: pathlib.Path) -> None:
    (tmp_path / "m.risk").write_text("""
signal s
fis f {
  and = prod
  or = max
  input x [0, 1] = s { lo = lshoulder(0.2, 0.8)  hi = rshoulder(0.2, 0.8) }
  output y [0, 1] { a = 0  b = 1 }
  rules {
    x is lo => y is a
    not (x is lo and x is hi) => y is b
  }
}
""")
    model = riskdsl.load(tmp_path / "m.risk")
    with pytest.raises(ImportError_) as info:
        export_fll(model.ir)
    d = info.value.diagnostics[0]
    assert "'not' of a compound condition cannot be written in FLL" in d.message and "and = prod, or = max" in d.message
    assert d.span is not None and d.span.line == 10


def test_a_consequent_that_is_not_affine_is_a_function(tmp_path: pathlib.Path) -> None:
    risk = """
signal s
fis f {
  input u [0, 1] = s { lo = lshoulder(0.2, 0.8)  hi = rshoulder(0.2, 0.8) }
  output y [0, 1] { a = u * u  b = exp(u) / 2 - 0.5 }
  rules { u is lo => y is a  u is hi => y is b }
}
"""
    model = load_text(risk, tmp_path)
    exported = export_fll(model.ir).text
    assert "term: a Function ( u * u )" in exported and "term: b Function ( ( exp( u ) / 2.0 ) - 0.5 )" in exported
    values = points(fl.FllImporter().from_string(exported), 500, np.random.default_rng(3), outside=0.3)
    got = model.evaluator({"s": values["u"]})["f.y"]
    assert_close({"y": got}, run(fl.FllImporter().from_string(exported), values))
    with pytest.raises(ImportError_, match="'min' cannot be exported: pyfuzzylite's min takes numbers, not the arrays"):
        export_fll(load_text(risk.replace("u * u", "min(u, 0.5)"), tmp_path, "min.risk").ir)


def test_names_fuzzylite_reads_as_words_are_export_errors(tmp_path: pathlib.Path) -> None:
    (tmp_path / "m.risk").write_text("""
signal s
fis f {
  input max [0, 1] = s { very = lshoulder(0.2, 0.8)  hi = rshoulder(0.2, 0.8) }
  output y [0, 1] { a = 0  then = 1 }
  rules { max is very => y is a  max is hi => y is then }
}
""")
    with pytest.raises(ImportError_) as info:
        export_fll(riskdsl.load(tmp_path / "m.risk").ir)
    messages = [d.message for d in info.value.diagnostics]
    assert messages == [
        "FuzzyLite's rules read 'max' as a keyword, hedge or function: rename input 'max' to export it",
        "FuzzyLite's rules read 'very' as a keyword, hedge or function: rename term 'very' of input 'max' to export it",
        "FuzzyLite's rules read 'then' as a keyword, hedge or function: rename term 'then' of output 'y' to export it"]


@pytest.mark.parametrize(("default", "locked"), [("nan", "false"), ("0", "false"), ("0.5", "false"), ("-1", "true"),
                                               ("0.5", "true")])
def test_a_weighted_sum_gives_the_default_where_no_rule_fires(default: str, locked: str, tmp_path: pathlib.Path) -> None:
    # lo and hi are both 0 outside [0, 1]: inputs there fire no rule (riskdsl clamps its inputs,
    # so the exported engine locks them; the raw one does not).
    text = (TSK.replace("defuzzifier: WeightedAverage TakagiSugeno", "defuzzifier: WeightedSum TakagiSugeno")
            .replace("default: nan", f"default: {default}")
            .replace("term: lo Ramp 1 0", "term: lo Triangle 0 0.2 0.4")
            .replace("term: hi Ramp 0 1", "term: hi Triangle 0.6 0.8 1")
            .replace("range: 0 1\n  lock-range: false\n  aggregation",
                     f"range: 0 1\n  lock-range: {locked}\n  aggregation"))
    imported = import_fll_text(text, "e.fll")
    assert not [w for w in imported.warnings if "weighted sum" in w.message]
    agrees_and_round_trips(text, tmp_path, 300)


def test_hedges_of_several_conclusions_export_as_fuzzylite_reads_them(tmp_path: pathlib.Path) -> None:
    """riskdsl hedges each conclusion's degree on its own; FuzzyLite carries a rule's hedges from
    one conclusion to the next: the export orders the conclusions so that each adds its own, or
    writes the rule once per conclusion (General activation; otherwise an error)."""
    risk = """
signal x
fis two {
  defuzz = centroid
  input x [0, 1] = x { lo = ramp(1, 0)  hi = ramp(0, 1) }
  output a [0, 1] default nan { s = tri(0, 0.3, 0.6)  b = tri(0.4, 0.7, 1) }
  output c [0, 1] default nan { s = tri(0, 0.3, 0.6)  b = tri(0.4, 0.7, 1) }
  rules {
    x is lo => c is very s, a is somewhat b
    x is hi => a is seldom s, c is very seldom b
    x is hi => a is not b, c is b
  }
}
"""
    model = load_text(risk, tmp_path)
    exported = export_fll(model.ir).text
    assert exported.split("activation: General\n")[1].splitlines() == [
        "  rule: if x is lo then c is very s", "  rule: if x is lo then a is somewhat b",
        "  rule: if x is hi then a is seldom s and c is very b", "  rule: if x is hi then c is b and a is not b"]
    values = {"x": np.linspace(-0.2, 1.2, 301)}
    assert_close(evaluate(model, values), run(fl.FllImporter().from_string(exported), values))
    with pytest.raises(ImportError_, match="the rule's consequent hedges cannot be written as one FuzzyLite rule"):
        export_fll(load_text(risk.replace("defuzz = centroid", "defuzz = centroid\n  activation = first(2)"),
                             tmp_path, "first.risk").ir)


def test_a_tsukamoto_term_concluded_twice_round_trips(tmp_path: pathlib.Path) -> None:
    """riskdsl adds a Tsukamoto term's degrees, as FuzzyLite does under `aggregation: none`: the
    export of such a block imports back (the reviewer's case was refused) and agrees."""
    path = tmp_path / "t.risk"
    path.write_text("signal s\nfis t {\n  input x [0, 1] = s { lo = lshoulder(0.2, 0.8)  hi = rshoulder(0.2, 0.8) }\n"
                    "  output y [0, 10] { down = ramp(10, 0)  up = sshape(0, 10) }\n"
                    "  rules { x is lo => y is down   x is hi => y is up  x is hi => y is down weight 0.3 }\n}\n",
                    encoding="utf-8")
    exported = export_fll(riskdsl.load(path).ir).text
    agrees_and_round_trips(exported, tmp_path, 200)
