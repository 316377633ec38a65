"""pyfuzzylite as the oracle of riskdsl's FLL and .fis translations (tests/test_interop_*.py).

What is here never uses riskdsl's interop code: random Takagi-Sugeno engines are drawn as specs
and written by the test's own writers (FLL for pyfuzzylite; .fis by MATLAB's documented
conventions, with its FLL twin evaluated the way MATLAB evaluates a Sugeno system), and engines
are evaluated by pyfuzzylite 8 itself.

pyfuzzylite 8 declares numpy<2 but runs on numpy 2; it is installed without its dependencies
(`pip install --no-deps pyfuzzylite==8.0.6`, as .ci/run does), so it is not a test extra.
"""

from __future__ import annotations

import importlib
import importlib.resources
import math
import pathlib
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pytest

try:
    import fuzzylite as fl
except ImportError:  # never a skip: the tests need their oracle
    pytest.fail("pyfuzzylite 8 is the oracle of the interop tests and is missing: "
                "pip install --no-deps pyfuzzylite==8.0.6 (.ci/run installs it so; benchmarks/README.md says why "
                "--no-deps)", pytrace=False)

__all__ = ["EXAMPLES", "Spec", "example_files", "fl", "points", "python_engine", "random_spec", "raw_engine",
           "read_fld", "rel", "run", "spec_fis", "spec_fll"]

Array = np.ndarray

EXAMPLES = pathlib.Path(str(importlib.resources.files("fuzzylite") / "examples"))
"""The example engines shipped inside the installed pyfuzzylite package (read there, never copied)."""


def example_files() -> list[pathlib.Path]:
    return sorted(EXAMPLES.rglob("*.fll"))


def rel(path: pathlib.Path) -> str:
    return path.relative_to(EXAMPLES).as_posix()


def python_engine(fll: pathlib.Path) -> fl.Engine | None:
    """The same engine built by the example's own .py module beside the .fll (None if none)."""
    py = fll.with_suffix(".py")
    if not py.exists():
        return None
    module = importlib.import_module("fuzzylite.examples." + rel(py)[:-3].replace("/", "."))
    for value in vars(module).values():
        if isinstance(value, type) and value.__module__ == module.__name__:
            instance = value()
            engine = getattr(instance, "engine", None)
            if isinstance(engine, fl.Engine):
                return engine
    return None


def run(engine: fl.Engine, values: Mapping[str, Array]) -> dict[str, Array]:
    """pyfuzzylite's outputs for the inputs' values (vectorised, one process())."""
    for iv in engine.input_variables:
        iv.value = np.asarray(values[iv.name], dtype=float)
    engine.process()
    n = len(next(iter(values.values())))
    return {ov.name: np.broadcast_to(np.asarray(ov.value, dtype=float), (n,)).copy() for ov in engine.output_variables}


def raw_engine(text: str) -> fl.Engine:
    """The engine with every default NaN and no lock-previous: NaN exactly where no rule fires."""
    engine = fl.FllImporter().from_string(text)
    for ov in engine.output_variables:
        ov.default_value = math.nan
        ov.lock_previous = False
    return engine


def points(engine: fl.Engine, n: int, rng: np.random.Generator, outside: float = 0.0) -> dict[str, Array]:
    """``n`` random values per input within its range (``outside``: that share of the width beyond
    both ends too), plus both ends and every finite term parameter within the range."""
    out = {}
    for iv in engine.input_variables:
        lo, hi = iv.minimum, iv.maximum
        pad = outside * (hi - lo)
        special = [lo, hi] + [p for t in iv.terms for p in _params(t) if lo <= p <= hi]
        x = np.concatenate([np.array(special, dtype=float), rng.uniform(lo - pad, hi + pad, n)])
        out[iv.name] = x
    m = max(len(v) for v in out.values())
    return {k: np.resize(rng.permutation(v), m) for k, v in out.items()}


def _params(term: fl.Term) -> list[float]:
    names = ("left", "top", "right", "vertex_a", "vertex_b", "vertex_c", "vertex_d", "start", "end", "mean", "center",
             "inflection", "bottom_left", "top_left", "top_right", "bottom_right")
    return [float(getattr(term, n)) for n in names if isinstance(getattr(term, n, None), float)
            and math.isfinite(getattr(term, n))]


# --------------------------------------------------------------------------- random Takagi-Sugeno engines


@dataclass
class Spec:
    """A random engine: everything both writers need."""

    name: str
    inputs: list[tuple[str, float, float, list[tuple[str, str, tuple[float, ...]]]]]  # name, lo, hi, terms (MATLAB kinds)
    outputs: list[tuple[str, float, float, list[tuple[str, tuple[float, ...]]]]]  # name, lo, hi, terms (coeffs..., const)
    rules: list[tuple[str, list[int], list[int], float]] = field(default_factory=list)  # conn, input codes, output codes, w
    and_op: str = "prod"
    or_op: str = "probor"
    defuzz: str = "wtaver"


def _r(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.round(rng.uniform(lo, hi), 3))


def _mf(rng: np.random.Generator, lo: float, hi: float, name: str) -> tuple[str, str, tuple[float, ...]]:
    w = hi - lo
    kind = rng.choice(["trimf", "trapmf", "gaussmf", "gbellmf", "sigmf", "linsmf", "linzmf"])
    if kind in ("trimf", "trapmf"):
        k = 3 if kind == "trimf" else 4
        p = sorted(_r(rng, lo - 0.3 * w, hi + 0.3 * w) for _ in range(k))
        if rng.random() < 0.25:
            p[1] = p[0]  # a vertical edge
        return name, str(kind), tuple(p)
    if kind == "gaussmf":
        return name, "gaussmf", (_r(rng, 0.05 * w, 0.5 * w) or 0.1, _r(rng, lo, hi))
    if kind == "gbellmf":
        return name, "gbellmf", (_r(rng, 0.05 * w, 0.5 * w) or 0.1, _r(rng, 0.5, 4), _r(rng, lo, hi))
    if kind == "sigmf":
        return name, "sigmf", (float(np.round(_r(rng, 0.5, 10) / w, 4) or 0.5) * int(rng.choice([-1, 1])),
                               _r(rng, lo, hi))
    a = _r(rng, lo, hi - 0.2 * w)
    return name, str(kind), (a, a + (_r(rng, 0.05 * w, 0.6 * w) or 0.1))


def random_spec(rng: np.random.Generator, index: int, *, flat: bool) -> Spec:
    """A random engine; ``flat`` rules (one connective, an input at most once) are what .fis says."""
    inputs = []
    for i in range(int(rng.integers(1, 4))):
        lo = _r(rng, -10, 5)
        hi = lo + (_r(rng, 0.5, 20) or 1.0)
        mfs = [_mf(rng, lo, hi, f"t{j}") for j in range(int(rng.integers(1, 5)))]
        inputs.append((f"in{i}", lo, hi, mfs))
    n = len(inputs)
    outputs = []
    for k in range(int(rng.integers(1, 3))):
        lo = _r(rng, -5, 5)
        hi = lo + (_r(rng, 1, 10) or 1.0)
        terms = []
        for j in range(int(rng.integers(1, 5))):
            if rng.random() < 0.5:
                terms.append((f"c{j}", (0.0,) * n + (_r(rng, lo, hi),)))
            else:
                terms.append((f"l{j}", tuple(_r(rng, -2, 2) for _ in range(n)) + (_r(rng, -3, 3),)))
        outputs.append((f"out{k}", lo, hi, terms))
    rules = []
    for _ in range(int(rng.integers(1, 7))):
        codes = [0] * n
        for i in rng.permutation(n)[: int(rng.integers(0 if flat else 1, n + 1))]:
            codes[i] = int(rng.integers(1, len(inputs[i][3]) + 1)) * int(rng.choice([1, 1, -1]))
        outs = [0] * len(outputs)
        for k in rng.permutation(len(outputs))[: int(rng.integers(1, len(outputs) + 1))]:
            outs[k] = int(rng.integers(1, len(outputs[k][3]) + 1))
        w = 1.0 if rng.random() < 0.6 else float(np.round(rng.uniform(0.05, 1), 3))
        rules.append((str(rng.choice(["and", "or"])), codes, outs, w))
    return Spec(f"rand{index}", inputs, outputs, rules, str(rng.choice(["prod", "min"])),
                str(rng.choice(["probor", "max"])), str(rng.choice(["wtaver", "wtsum"])))


def _fll_term(kind: str, p: tuple[float, ...]) -> str:
    """A MATLAB membership function as the FuzzyLite term of the same values (MATLAB's
    parameter orders: gaussmf [sigma c], gbellmf [a b c], sigmf [a c]; linsmf/linzmf [a b])."""
    if kind == "trimf":
        return "Triangle " + " ".join(map(repr, p))
    if kind == "trapmf":
        return "Trapezoid " + " ".join(map(repr, p))
    if kind == "gaussmf":
        return f"Gaussian {p[1]!r} {p[0]!r}"
    if kind == "gbellmf":
        return f"Bell {p[2]!r} {p[0]!r} {p[1]!r}"
    if kind == "sigmf":
        return f"Sigmoid {p[1]!r} {p[0]!r}"
    if kind == "linsmf":
        return f"Ramp {p[0]!r} {p[1]!r}"
    return f"Ramp {p[1]!r} {p[0]!r}"  # linzmf


def spec_fll(s: Spec, *, matlab: bool, rng: np.random.Generator | None = None) -> str:
    """The engine in FLL. ``matlab``: as MATLAB evaluates the .fis twin (outputs unclipped, the
    middle of the range where no rule fires); else random lock-range and defaults, and rule
    conditions that are not flat (parentheses, not/any hedges) when ``rng`` is given."""
    lines = [f"Engine: {s.name}"]
    for name, lo, hi, mfs in s.inputs:
        lines += [f"InputVariable: {name}", "  enabled: true", f"  range: {lo!r} {hi!r}", "  lock-range: false"]
        lines += [f"  term: {t} {_fll_term(kind, p)}" for t, kind, p in mfs]
    kind = "WeightedAverage" if s.defuzz == "wtaver" else "WeightedSum"
    for name, lo, hi, terms in s.outputs:
        if matlab or rng is None:
            lock, default = "false", repr(lo / 2 + hi / 2)
        else:
            lock = str(rng.choice(["true", "false"]))
            default = str(rng.choice(["nan", repr(_r(rng, lo, hi)), repr(_r(rng, hi, hi + 3))]))
        lines += [f"OutputVariable: {name}", "  enabled: true", f"  range: {lo!r} {hi!r}", f"  lock-range: {lock}",
                  "  aggregation: none", f"  defuzzifier: {kind} TakagiSugeno", f"  default: {default}",
                  "  lock-previous: false"]
        for t, p in terms:
            lines.append(f"  term: {t} Constant {p[-1]!r}" if not any(p[:-1]) else
                         f"  term: {t} Linear {' '.join(map(repr, p))}")
    conj = {"prod": "AlgebraicProduct", "min": "Minimum"}[s.and_op]
    disj = {"probor": "AlgebraicSum", "max": "Maximum"}[s.or_op]
    lines += ["RuleBlock: rules", "  enabled: true", f"  conjunction: {conj}", f"  disjunction: {disj}",
              "  implication: none", "  activation: General"]
    first = s.inputs[0][0]
    for conn, codes, outs, w in s.rules:
        props = [f"{s.inputs[i][0]} is {'not ' if c < 0 else ''}{s.inputs[i][3][abs(c) - 1][0]}"
                 for i, c in enumerate(codes) if c]
        if not props:  # MATLAB: every input "don't care" is 1 under AND, 0 under OR
            ante = f"{first} is any" if conn == "and" else f"{first} is not any"
        elif rng is not None and not matlab and len(props) > 1 and rng.random() < 0.5:
            # a nested condition: (p0 or p1) and p2 ..., with an `any` thrown in
            ante = f"( {props[0]} or {props[1]} ) and " + f" {conn} ".join(props[2:] + [f"{first} is any"])
        else:
            ante = f" {conn} ".join(props)
        cons = " and ".join(f"{s.outputs[k][0]} is {s.outputs[k][3][o - 1][0]}" for k, o in enumerate(outs) if o)
        lines.append(f"  rule: if {ante} then {cons}" + (f" with {w!r}" if w != 1.0 else ""))
    return "\n".join(lines) + "\n"


def spec_fis(s: Spec) -> str:
    """The engine as a MATLAB .fis file, written from MATLAB's documented format."""
    lines = ["% a random Sugeno system", "[System]", f"Name='{s.name}'", "Type='sugeno'", "Version=2.0",
             f"NumInputs={len(s.inputs)}", f"NumOutputs={len(s.outputs)}", f"NumRules={len(s.rules)}",
             f"AndMethod='{s.and_op}'", f"OrMethod='{s.or_op}'", "ImpMethod='prod'", "AggMethod='sum'",
             f"DefuzzMethod='{s.defuzz}'", ""]
    for i, (name, lo, hi, mfs) in enumerate(s.inputs, 1):
        lines += [f"[Input{i}]", f"Name='{name}'", f"Range=[{lo!r} {hi!r}]", f"NumMFs={len(mfs)}"]
        lines += [f"MF{j}='{t}':'{kind}',[{' '.join(map(repr, p))}]" for j, (t, kind, p) in enumerate(mfs, 1)]
        lines.append("")
    for k, (name, lo, hi, terms) in enumerate(s.outputs, 1):
        lines += [f"[Output{k}]", f"Name='{name}'", f"Range=[{lo!r} {hi!r}]", f"NumMFs={len(terms)}"]
        for j, (t, p) in enumerate(terms, 1):
            lines.append(f"MF{j}='{t}':'constant',[{p[-1]!r}]" if not any(p[:-1]) and j % 2 else
                         f"MF{j}='{t}':'linear',[{' '.join(map(repr, p))}]")
        lines.append("")
    lines.append("[Rules]")
    for conn, codes, outs, w in s.rules:
        lines.append(f"{' '.join(map(str, codes))}, {' '.join(map(str, outs))} ({w!r}) : {1 if conn == 'and' else 2}")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- .fld reference files


def read_fld(path: pathlib.Path, engine: fl.Engine) -> tuple[dict[str, Array], dict[str, Array], float]:
    """A .fld file's inputs and outputs by name, the inputs made exact again.

    FuzzyLite writes each input on a uniform grid over its range, ``lo + i (hi - lo) / (n - 1)``,
    printed with 9 decimals: the grid value nearest each printed input is the exact input (it is
    checked to print the same). Returns the worst difference between printed and grid inputs.
    """
    lines = [ln.split() for ln in path.read_text().split("\n") if ln.strip()]
    head, rows = lines[0], np.array([[float(v) for v in ln] for ln in lines[1:]])
    cols = {name: rows[:, i] for i, name in enumerate(head)}
    inputs, worst = {}, 0.0
    for iv in engine.input_variables:
        printed = cols[iv.name]
        values = np.unique(printed)
        grid = iv.minimum + np.arange(len(values)) * ((iv.maximum - iv.minimum) / (len(values) - 1))
        exact = grid[np.searchsorted(values, printed)]
        worst = max(worst, float(np.max(np.abs(exact - printed))))
        inputs[iv.name] = exact
    outputs = {ov.name: cols[ov.name] for ov in engine.output_variables}
    return inputs, outputs, worst


# --------------------------------------------------------------------------- random engines of every feature


FL_TNORMS = ("Minimum", "AlgebraicProduct", "BoundedDifference", "DrasticProduct", "EinsteinProduct",
             "HamacherProduct", "NilpotentMinimum")
FL_SNORMS = ("Maximum", "AlgebraicSum", "BoundedSum", "DrasticSum", "EinsteinSum", "HamacherSum", "NilpotentMaximum",
             "NormalizedSum", "UnboundedSum")
FL_INTEGRAL = ("Centroid", "Bisector", "MeanOfMaximum", "SmallestOfMaximum", "LargestOfMaximum")
FL_KINDS = ("Triangle", "Trapezoid", "Rectangle", "Ramp", "Bell", "Gaussian", "GaussianProduct", "Sigmoid",
            "SigmoidDifference", "SigmoidProduct", "SShape", "ZShape", "PiShape", "Spike", "Cosine", "Concave", "Arc",
            "SemiEllipse", "Binary", "Discrete")
FL_MONOTONIC = ("Ramp", "Sigmoid", "SShape", "ZShape", "Concave", "Arc")
FL_HEDGES = ("not", "very", "somewhat", "extremely", "seldom")
FL_ACTIVATIONS = ("General", "First", "Last", "Highest", "Lowest", "Proportional", "Threshold")


def fl_term(rng: np.random.Generator, kind: str, lo: float, hi: float, height: bool = True) -> str:
    """A random FuzzyLite term of ``kind`` over [lo, hi] whose parameters riskdsl accepts."""
    w = hi - lo

    def pts(k: int, pad: float = 0.2) -> list[float]:
        while True:
            p = sorted(_r(rng, lo - pad * w, hi + pad * w) for _ in range(k))
            if len(set(p)) == k:
                return p

    def width(a: float = 0.05, b: float = 0.5) -> float:
        return _r(rng, a * w, b * w) or round(0.1 * w, 3) or 0.1

    if kind == "Triangle":
        p = pts(3)
    elif kind in ("Trapezoid", "PiShape"):
        p = pts(4)
    elif kind in ("Rectangle", "SShape", "ZShape", "SemiEllipse"):
        p = pts(2, 0.0)
    elif kind == "Ramp":
        p = pts(2, 0.0)
        if rng.random() < 0.5:
            p = p[::-1]
    elif kind == "Bell":
        p = [_r(rng, lo, hi), width(), _r(rng, 0.5, 4)]
    elif kind == "Gaussian":
        p = [_r(rng, lo, hi), width()]
    elif kind == "GaussianProduct":
        a, b = pts(2, 0.0)
        p = [a, width(0.02, 0.3), b, width(0.02, 0.3)]
    elif kind == "Sigmoid":
        p = [_r(rng, lo, hi), float(np.round(_r(rng, 1, 20) / w, 4) or 1.0) * int(rng.choice([-1, 1]))]
    elif kind in ("SigmoidDifference", "SigmoidProduct"):
        a, b = pts(2, 0.0)
        s = float(np.round(_r(rng, 2, 20) / w, 4) or 1.0)
        p = [a, s, s * (1 if kind == "SigmoidDifference" else -1), b]
    elif kind in ("Spike", "Cosine"):
        p = [_r(rng, lo, hi), width(0.1, 0.8)]
    elif kind in ("Concave", "Arc"):
        p = pts(2, 0.0)
        if rng.random() < 0.5:
            p = p[::-1]
    elif kind == "Binary":
        p = [_r(rng, lo, hi), float(rng.choice([math.inf, -math.inf]))]
    else:  # Discrete
        n = int(rng.integers(2, 6))
        xs = pts(n, 0.0)
        p = [v for x in xs for v in (x, _r(rng, 0, 1))]
    text = f"{kind} " + " ".join(repr(float(x)) for x in p)
    if height and rng.random() < 0.3:
        text += f" {_r(rng, 0.3, 1.0)!r}"
    return text


def _proposition(rng: np.random.Generator, name: str, terms: list[str]) -> str:
    hedges = [str(rng.choice(FL_HEDGES)) for _ in range(int(rng.choice([0, 0, 1, 1, 2])))]
    if rng.random() < 0.08:
        return f"{name} is {' '.join(hedges + ['any'])}"
    return f"{name} is {' '.join(hedges + [str(rng.choice(terms))])}"


def random_fll(rng: np.random.Generator, index: int, kind: str) -> str:
    """A random engine of ``kind`` ('mamdani', 'tsukamoto', 'tsk') in FLL, drawing every term
    kind, norm, hedge (antecedent and, but for Takagi-Sugeno, consequent), activation method,
    defuzzifier, height, NaN and numeric defaults, lock-range, weights and nesting."""
    lines = [f"Engine: feat{index}"]
    inputs = []
    for i in range(int(rng.integers(1, 4))):
        lo = _r(rng, -10, 5)
        hi = lo + (_r(rng, 1, 20) or 1.0)
        terms = [(f"t{j}", fl_term(rng, str(rng.choice(FL_KINDS)), lo, hi)) for j in range(int(rng.integers(2, 5)))]
        inputs.append((f"in{i}", lo, hi, terms))
        lines += [f"InputVariable: in{i}", "  enabled: true", f"  range: {lo!r} {hi!r}", "  lock-range: false"]
        lines += [f"  term: {t} {body}" for t, body in terms]
    outputs = []
    for k in range(int(rng.integers(1, 3))):
        lo = _r(rng, -5, 5)
        hi = lo + (_r(rng, 1, 10) or 1.0)
        default = str(rng.choice(["nan", repr(_r(rng, lo, hi))]))
        lock = str(rng.choice(["true", "false"]))
        if kind == "mamdani":
            terms = [(f"o{j}", fl_term(rng, str(rng.choice(FL_KINDS)), lo, hi)) for j in range(int(rng.integers(2, 5)))]
            agg = str(rng.choice(FL_SNORMS))
            dz = f"{rng.choice(FL_INTEGRAL)} {int(rng.choice([100, 257, 1000]))}"
        elif kind == "tsukamoto":
            terms = [(f"o{j}", fl_term(rng, str(rng.choice(FL_MONOTONIC)), lo, hi)) for j in range(int(rng.integers(3, 6)))]
            agg, dz = "none", f"{rng.choice(['WeightedAverage', 'WeightedSum'])} Tsukamoto"
        else:
            terms = []
            n = len(inputs)
            for j in range(int(rng.integers(2, 5))):
                r = rng.random()
                if r < 0.4:
                    terms.append((f"c{j}", f"Constant {_r(rng, lo, hi)!r}"))
                elif r < 0.75:
                    terms.append((f"l{j}", "Linear " + " ".join(repr(_r(rng, -2, 2)) for _ in range(n + 1))))
                else:
                    a, b = inputs[0][0], inputs[-1][0]
                    terms.append((f"f{j}", str(rng.choice([
                        f"Function {a} * {b} + {abs(_r(rng, lo, hi))!r}", f"Function fabs({a}) ^ 0.5 - ~{b}",
                        f"Function exp(~ fabs({b}) / 5) * {abs(_r(rng, lo, hi))!r}", f"Function sqrt(fabs({a} * {b}))",
                        f"Function ({a} - {b}) / 3 + pow({b}, 2) / 10"]))))
            agg, dz = "none", f"{rng.choice(['WeightedAverage', 'WeightedSum'])} TakagiSugeno"
        outputs.append((f"out{k}", terms))
        lines += [f"OutputVariable: out{k}", "  enabled: true", f"  range: {lo!r} {hi!r}", f"  lock-range: {lock}",
                  f"  aggregation: {agg}", f"  defuzzifier: {dz}", f"  default: {default}", "  lock-previous: false"]
        lines += [f"  term: {t} {body}" for t, body in terms]
    act = str(rng.choice(FL_ACTIVATIONS, p=[0.5, 0.1, 0.1, 0.08, 0.08, 0.07, 0.07]))
    params = {"General": "", "Proportional": "", "First": f" {int(rng.integers(1, 3))} {_r(rng, 0, 0.4)!r}",
              "Last": f" {int(rng.integers(1, 3))} {_r(rng, 0, 0.4)!r}", "Highest": f" {int(rng.integers(1, 3))}",
              "Lowest": f" {int(rng.integers(1, 3))}",
              "Threshold": f" {rng.choice(['<', '<=', '==', '!=', '>=', '>'])} {_r(rng, 0, 0.6)!r}"}[act]
    lines += ["RuleBlock: rules", "  enabled: true", f"  conjunction: {rng.choice(FL_TNORMS)}",
              f"  disjunction: {rng.choice(FL_SNORMS)}", f"  implication: {rng.choice(FL_TNORMS)}",
              f"  activation: {act}{params}"]
    n_rules = int(rng.integers(2, 7))
    if kind == "tsukamoto":  # FuzzyLite inverts a term at the joined degree of its rules: one rule per term
        n_rules = min(len(t) for _, t in outputs)
    for r in range(n_rules):
        props = [_proposition(rng, name, [t for t, _ in terms]) for name, _, _, terms in inputs
                 if rng.random() < 0.7] or [_proposition(rng, inputs[0][0], [t for t, _ in inputs[0][3]])]
        ante = props[0]
        for p in props[1:]:
            ante = f"{ante} {rng.choice(['and', 'or'])} {p}"
        if len(props) > 2 and rng.random() < 0.5:
            ante = f"{props[0]} and ( {props[1]} or {' and '.join(props[2:])} )"
        cons = []
        for name, terms in outputs:
            if kind == "tsukamoto":
                cons.append(f"{name} is {terms[r][0]}")
            elif kind == "mamdani":
                hedges = [str(rng.choice(FL_HEDGES)) for _ in range(int(rng.choice([0, 0, 1, 2])))]
                cons.append(f"{name} is {' '.join(hedges + [str(rng.choice([t for t, _ in terms]))])}")
            else:
                cons.append(f"{name} is {terms[int(rng.integers(len(terms)))][0]}")
        w = "" if rng.random() < 0.6 else f" with {float(np.round(rng.uniform(0.05, 1), 3))!r}"
        lines.append(f"  rule: if {ante} then {' and '.join(cons)}{w}")
    return "\n".join(lines) + "\n"


def _n(v: float) -> str:
    """A number in a FuzzyLite formula (which has no unary '-': '~' negates)."""
    return repr(v) if v >= 0 else f"(~ {-v!r})"


def _fn_formula(rng: np.random.Generator, lo: float, hi: float) -> str:
    """A random FuzzyLite Function of a Mamdani output's x with comparisons (and !, and, or),
    numbers in [0, 1] where the formula is a membership, never NaN on the range."""
    w = hi - lo
    a, b, c = sorted(_r(rng, lo + 0.05 * w, hi - 0.05 * w) for _ in range(3))
    if a == c:
        c = a + 0.1 * w
    b = b if a < b < c else (a + c) / 2
    h = _r(rng, 0.3, 1.0)
    return str(rng.choice([
        f"lt(x, {_n(b)}) * (x - {_n(a)}) / ({_n(b)} - {_n(a)}) * ge(x, {_n(a)}) + ge(x, {_n(b)}) * le(x, {_n(c)}) * ({_n(c)} - x) / "
        f"({_n(c)} - {_n(b)})",
        f"{h!r} * exp(~ (((x - {_n(b)}) / {0.2 * w!r}) ^ 2))",
        f"gt(x, {_n(a)}) * lt(x, {_n(c)}) * {h!r} + eq(x, {_n(b)}) * 0.1",
        f"le(x, {_n(b)}) * 0.4 + gt(x, {_n(b)}) * {h!r}",
        f"{h!r} * (! lt(x, {_n(b)}))",
        f"0.2 * ((x - {_n(a)}) and gt(x, {_n(b)})) + 0.5 * (lt(x, {_n(a)}) or gt(x, {_n(c)}))",
        f"fabs(x - {_n(b)}) / {w!r} + neq(floor(x), {_n(float(math.floor(b)))}) * 0.25",
    ]))


_NOT_SEMIELLIPSE = tuple(k for k in FL_KINDS if k != "SemiEllipse")


def random_chain_fll(rng: np.random.Generator, index: int, kind: str) -> str:
    """A random engine of ``kind`` whose constructs came with issue 12's last five examples:
    'mamdani' and 'tsukamoto': conditions on the block's output terms (FuzzyLite's chaining; hedges
    and ``any`` on them, terms read before any rule concluded them or never concluded, weights,
    every aggregation); Mamdani outputs with Function terms of x (comparisons, !, and, or);
    'tsk': Takagi-Sugeno values (Function) reading the outputs declared before their own, clipped
    or not, with a numeric or NaN default, and comparisons of the inputs. Inputs are u0, u1 (FuzzyLite
    reserves x in Function terms); one rule block, General activation (chaining needs it)."""
    lines = [f"Engine: chain{index}"]
    inputs = []
    for i in range(int(rng.integers(1, 3))):
        lo = _r(rng, -10, 5)
        hi = lo + (_r(rng, 1, 20) or 1.0)
        # No SemiEllipse: at an end where r^2 - (x - c)^2 rounds below 0 it is NaN in both, and
        # FuzzyLite makes a NaN rule degree 0 (Activated.degree) where riskdsl keeps the NaN.
        terms = [(f"t{j}", fl_term(rng, str(rng.choice(_NOT_SEMIELLIPSE)), lo, hi)) for j in range(int(rng.integers(2, 4)))]
        inputs.append((f"u{i}", lo, hi, terms))
        lines += [f"InputVariable: u{i}", "  enabled: true", f"  range: {lo!r} {hi!r}", "  lock-range: false"]
        lines += [f"  term: {t} {body}" for t, body in terms]
    outputs: list[tuple[str, list[str]]] = []
    agg = str(rng.choice(FL_SNORMS))
    dz = f"{rng.choice(FL_INTEGRAL)} {int(rng.choice([100, 257, 1000]))}"
    weighted = str(rng.choice(["WeightedAverage", "WeightedSum"]))
    nan_before = False
    for k in range(int(rng.integers(2, 4))):
        lo = _r(rng, -5, 5)
        hi = lo + (_r(rng, 1, 10) or 1.0)
        default = str(rng.choice(["nan", repr(_r(rng, lo, hi))]))
        if kind == "tsk" and nan_before:
            # A value reading a NaN output is NaN where its rule fires: FuzzyLite then gives the
            # default, riskdsl NaN (docs/interop.md, Known differences; tests/test_interop_chain.py)
            default = "nan"
        nan_before = nan_before or default == "nan"
        lock = str(rng.choice(["true", "false"]))
        if kind == "mamdani":
            terms = [(f"o{j}", f"Function {_fn_formula(rng, lo, hi)}" if rng.random() < 0.35 else
                      fl_term(rng, str(rng.choice(FL_KINDS)), lo, hi)) for j in range(int(rng.integers(2, 4)))]
            head = [f"  aggregation: {agg}", f"  defuzzifier: {dz}"]
        elif kind == "tsukamoto":
            terms = [(f"o{j}", fl_term(rng, str(rng.choice(FL_MONOTONIC)), lo, hi)) for j in range(int(rng.integers(2, 4)))]
            head = ["  aggregation: none", f"  defuzzifier: {weighted} Tsukamoto"]
        else:
            u, v = inputs[0][0], inputs[-1][0]
            earlier = [f"out{m}" for m in range(k)]
            forms = [f"Constant {_r(rng, lo, hi)!r}", f"Linear {' '.join(repr(_r(rng, -2, 2)) for _ in range(len(inputs) + 1))}",
                     f"Function lt({u}, {_n(_r(rng, inputs[0][1], inputs[0][2]))}) * {v} + ge({u}, 1) * 0.5"]
            for m in earlier:
                forms += [f"Function {m} * 0.5 + {u}", f"Function fabs({m} - {earlier[0]}) + lt({v}, 0) * 2",
                          f"Function ({m} - {_n(_r(rng, -2, 2))}) ^ 2 / 10 - {v}"]
            terms = [(f"f{j}", str(rng.choice(forms[3:] if j == 0 and earlier else forms)))
                     for j in range(int(rng.integers(2, 4)))]
            head = ["  aggregation: none", f"  defuzzifier: {weighted} TakagiSugeno"]
        outputs.append((f"out{k}", [t for t, _ in terms]))
        lines += [f"OutputVariable: out{k}", "  enabled: true", f"  range: {lo!r} {hi!r}", f"  lock-range: {lock}",
                  *head, f"  default: {default}", "  lock-previous: false"]
        lines += [f"  term: {t} {body}" for t, body in terms]
    lines += ["RuleBlock: rules", "  enabled: true", f"  conjunction: {rng.choice(FL_TNORMS)}",
              f"  disjunction: {rng.choice(FL_SNORMS)}", f"  implication: {rng.choice(FL_TNORMS)}",
              "  activation: General"]
    unused = {name: list(terms) for name, terms in outputs}  # Tsukamoto: one rule per term
    done: dict[str, list[str]] = {name: [] for name, _ in outputs}  # the terms concluded so far
    for r in range(int(rng.integers(3, 8))):
        props = [_proposition(rng, name, [t for t, _ in terms]) for name, _, _, terms in inputs if rng.random() < 0.6]
        if kind != "tsk":
            # Tsukamoto reads concluded terms only: a degree that is 0 whatever the inputs (a term
            # no rule concluded yet) crashes riskdsl's Tsukamoto inverse of a sigmoid or concave
            # (1.0 / 0.0 at compile time; reported with a reproducer, /tmp/w/tsuk0.risk).
            readable = [(name, terms if kind == "mamdani" else done[name]) for name, terms in outputs]
            readable = [(name, terms) for name, terms in readable if terms]
            read = [readable[int(m)] for m in rng.permutation(len(readable))[: int(rng.integers(1, 3))]]
            props += [_proposition(rng, name, terms) for name, terms in read]
        props = [str(p) for p in rng.permutation(props)] or [_proposition(rng, inputs[0][0], ["t0"])]
        ante = props[0]
        for p in props[1:]:
            ante = f"{ante} {rng.choice(['and', 'or'])} {p}"
        cons = []
        for name, terms in outputs:
            if rng.random() < 0.4 and cons:
                continue
            if kind == "tsukamoto":
                if not unused[name]:
                    continue
                done[name].append(unused[name].pop(int(rng.integers(len(unused[name])))))
                cons.append(f"{name} is {done[name][-1]}")
                continue
            hedges = [str(rng.choice(FL_HEDGES)) for _ in range(int(rng.choice([0, 0, 1])))] if kind == "mamdani" else []
            cons.append(f"{name} is {' '.join(hedges + [str(rng.choice(terms))])}")
        if not cons:
            break
        w = "" if rng.random() < 0.6 else f" with {float(np.round(rng.uniform(0.05, 1), 3))!r}"
        lines.append(f"  rule: if {ante} then {' and '.join(cons)}{w}")
    return "\n".join(lines) + "\n"


def run_rows(engine: fl.Engine, values: Mapping[str, Array]) -> dict[str, Array]:
    """pyfuzzylite's outputs point by point: its activation methods other than General refuse
    vectors (activation.py's assert_is_not_vector)."""
    n = len(next(iter(values.values())))
    out = {ov.name: np.empty(n) for ov in engine.output_variables}
    for i in range(n):
        for iv in engine.input_variables:
            iv.value = float(values[iv.name][i])
        engine.process()
        for ov in engine.output_variables:
            out[ov.name][i] = float(np.asarray(ov.value, dtype=float).reshape(-1)[-1])
    return out


__all__ += ["FL_ACTIVATIONS", "FL_HEDGES", "FL_INTEGRAL", "FL_KINDS", "FL_SNORMS", "FL_TNORMS", "fl_term",
            "random_chain_fll", "random_fll", "run_rows"]
