"""FuzzyLite Language (``.fll``) <-> riskdsl.

``import_fll(path)`` reads an engine as pyfuzzylite 8's ``FllImporter`` does and gives `.risk`
text; ``export_fll(model, block)`` writes blocks of a checked model as an engine that pyfuzzylite
evaluates to the same values. docs/interop.md has the mapping (chaining on an output's terms,
Function terms of Mamdani outputs and Takagi-Sugeno Functions reading earlier outputs included);
what does not map (a Function reading x in a Takagi-Sugeno output or a later output, numpy's
boolean arithmetic, inverse Tsukamoto outputs, ...) is an error at the construct's line and column.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field, replace
from decimal import Decimal
from pathlib import Path

from riskdsl.interop.tsk import (
    AST, MAMDANI, Block, Engine, ImportError_, Input, Issues, OutTerm, Output, Rule, Term, Translation, Undual,
    block_engine, chained, finish_import, fmt, make_blocks, name_scopes, nnf, read_source, settle_outputs,
    undual_message, valid_name,
)
from riskdsl.lang import ir
from riskdsl.lang.errors import Span

__all__ = ["export_fll", "import_fll", "read_fll", "write_fll"]

TOOL = "FuzzyLite"

# FuzzyLite's membership classes and their number of parameters before the optional height.
_TERMS: dict[str, int] = {
    "Triangle": 3, "Trapezoid": 4, "Ramp": 2, "Gaussian": 2, "Bell": 3, "Sigmoid": 2, "Rectangle": 2,
    "GaussianProduct": 4, "SigmoidDifference": 4, "SigmoidProduct": 4, "SShape": 2, "ZShape": 2, "PiShape": 4,
    "Cosine": 2, "Concave": 2, "Spike": 2, "Arc": 2, "SemiEllipse": 2, "Binary": 2,
}
_TSK_TERMS = ("Constant", "Linear", "Function")
_MONOTONIC = ("Arc", "Concave", "Ramp", "Sigmoid", "SShape", "ZShape")  # FuzzyLite's is_monotonic()
TNORMS = {"Minimum": "min", "AlgebraicProduct": "prod", "BoundedDifference": "bounded", "DrasticProduct": "drastic",
          "EinsteinProduct": "einstein", "HamacherProduct": "hamacher", "NilpotentMinimum": "nilpotent"}
SNORMS = {"Maximum": "max", "AlgebraicSum": "probor", "BoundedSum": "bounded", "DrasticSum": "drastic",
          "EinsteinSum": "einstein", "HamacherSum": "hamacher", "NilpotentMaximum": "nilpotent",
          "NormalizedSum": "normalized", "UnboundedSum": "sum"}
DEFUZZIFIERS = {"Centroid": "centroid", "Bisector": "bisector", "MeanOfMaximum": "mom", "SmallestOfMaximum": "som",
                "LargestOfMaximum": "lom", "WeightedAverage": "wtaver", "WeightedSum": "wtsum"}
_ACTIVATIONS = {"General": "general", "First": "first", "Last": "last", "Highest": "highest", "Lowest": "lowest",
                "Proportional": "proportional", "Threshold": "threshold"}
_COMPARATORS = ("<", "<=", "==", "!=", ">=", ">")
_HEDGES = ("any", "extremely", "not", "seldom", "somewhat", "very")
_SECTIONS = ("Engine", "InputVariable", "OutputVariable", "RuleBlock")
_KEYS = {
    "Engine": {"description"},
    "InputVariable": {"description", "enabled", "range", "lock-range", "term"},
    "OutputVariable": {"description", "enabled", "range", "lock-range", "term", "aggregation", "defuzzifier",
                       "default", "lock-previous"},
    "RuleBlock": {"description", "enabled", "conjunction", "disjunction", "implication", "activation", "rule"},
}


# --------------------------------------------------------------------------- reading


@dataclass
class _Line:
    key: str
    value: str
    span: Span  # of the value (or of the key when the value is empty)
    line: int
    col: int  # 1-based column of the value's first character


@dataclass
class _Section:
    kind: str
    head: _Line
    lines: list[_Line] = field(default_factory=list)

    def get(self, key: str) -> _Line | None:
        found = [ln for ln in self.lines if ln.key == key]
        return found[-1] if found else None


def _split(text: str, file: str, issues: Issues) -> list[_Section]:
    sections: list[_Section] = []
    for n, raw in enumerate(text.split("\n"), 1):
        line = raw.split("#", 1)[0].rstrip("\r")
        if not line.strip():
            continue
        key, sep, value = line.partition(":")
        start = len(line) - len(line.lstrip())
        if not sep:
            issues.error(Span(file, n, start + 1, n, len(line) + 1), f"expected 'key: value', found '{line.strip()}'")
            continue
        key = key.strip()
        vstart = len(key) + start + 1
        vstart += len(value) - len(value.lstrip())
        value = value.strip()
        span = Span(file, n, vstart + 1, n, vstart + 1 + len(value)) if value else Span(file, n, start + 1, n, start + 1 + len(key))
        item = _Line(key, value, span, n, vstart + 1)
        if key in _SECTIONS:
            sections.append(_Section(key, item))
        elif not sections:
            issues.error(span, f"'{key}' before any Engine, InputVariable, OutputVariable or RuleBlock")
        elif key not in _KEYS[sections[-1].kind]:
            issues.error(Span(file, n, start + 1, n, start + 1 + len(key)),
                         f"'{key}' is not a property of {sections[-1].kind}")
        else:
            sections[-1].lines.append(item)
    return sections


def _bool(ln: _Line | None, default: bool, issues: Issues) -> bool:
    if ln is None:
        return default
    if ln.value in ("true", "false"):
        return ln.value == "true"
    issues.error(ln.span, f"{ln.key}: expected true or false, got '{ln.value}'")
    return default


def _float(text: str, span: Span, issues: Issues) -> float:
    try:
        return float(text)
    except ValueError:
        issues.error(span, f"'{text}' is not a number")
        return math.nan


def _words(ln: _Line) -> list[tuple[str, Span]]:
    """The whitespace-separated words of a value, each with its span."""
    return [(m.group(), Span(ln.span.file, ln.line, ln.col + m.start(), ln.line, ln.col + m.end()))
            for m in re.finditer(r"\S+", ln.value)]


def _range(ln: _Line | None, span: Span, issues: Issues) -> tuple[float, float]:
    if ln is None:
        return -math.inf, math.inf  # FuzzyLite's default
    words = _words(ln)
    if len(words) != 2:
        issues.error(ln.span, f"range: expected two numbers, got '{ln.value}'")
        return math.nan, math.nan
    return _float(*words[0], issues), _float(*words[1], issues)




def _membership(ln: _Line, issues: Issues, owner: str) -> Term | None:
    """A membership term line (``NAME KIND p1 ... [height]``) as a riskdsl term (None: reported)."""
    words = _words(ln)
    if len(words) < 2:
        issues.error(ln.span, f"expected 'term: NAME KIND PARAMETERS', got '{ln.value}'")
        return None
    (name, span), (kind, kspan) = words[0], words[1]
    if kind in _TSK_TERMS:
        issues.error(kspan, f"a {kind} term (term '{name}' of {owner}) is a Takagi-Sugeno consequent: it belongs to an "
                     "output variable with a WeightedAverage or WeightedSum defuzzifier, or (a Function or Constant) "
                     "to a Mamdani output, whose fn terms riskdsl has (not mapped here)")
        return None
    values = [_float(w, s, issues) for w, s in words[2:]]
    if kind == "Discrete":
        if len(values) < 2:
            issues.error(ln.span, f"Discrete (term '{name}') needs at least one pair x y")
            return None
        height = values.pop() if len(values) % 2 else 1.0
        p = values
    elif kind in _TERMS:
        need = _TERMS[kind]
        if len(values) not in (need, need + 1):
            issues.error(ln.span, f"{kind} takes {need} parameters (or {need + 1} with the height), got {len(values)}")
            return None
        height = values[need] if len(values) > need else 1.0
        p = values[:need]
    else:
        issues.error(kspan, f"unknown term kind '{kind}' (term '{name}')")
        return None
    if any(math.isnan(x) for x in p) or math.isnan(height):
        issues.error(ln.span, f"term '{name}' has a NaN parameter")
        return None
    if not 0.0 <= height <= 1.0:
        issues.error(words[-1][1], f"term '{name}' has the height {fmt(height)}: riskdsl's heights lie in [0, 1] "
                     "(not mapped)")
        return None
    mapped = _map_term(kind, p)
    if isinstance(mapped, str):
        issues.error(ln.span, f"{kind} {' '.join(fmt(x) for x in p)} (term '{name}') is not mapped: {mapped}")
        return None
    return Term(name, mapped[0], mapped[1], span, height)


def _map_term(kind: str, p: list[float]) -> tuple[str, tuple[float, ...]] | str:
    """A FuzzyLite term as a riskdsl membership with the same values (a string: why none has them)."""
    inf = math.inf
    fin = all(math.isfinite(x) for x in p)
    if kind == "Triangle":
        a, b, c = p
        if not a <= b <= c:
            return "its vertices are not in increasing order"
        if fin:
            return "tri", (a, b, c)
        if a == -inf and math.isfinite(b) and math.isfinite(c):
            return "lshoulder", (b, c)  # FuzzyLite: 1 below the top when the left vertex is -inf
        if c == inf and math.isfinite(a) and math.isfinite(b):
            return "rshoulder", (a, b)
        return _INF
    if kind == "Trapezoid":
        a, b, c, d = p
        if not a <= b <= c <= d:
            return "its vertices are not in increasing order"
        if fin:
            return "trap", (a, b, c, d)
        if a == -inf and math.isfinite(c) and math.isfinite(d):
            return "lshoulder", (c, d)
        if d == inf and math.isfinite(a) and math.isfinite(b):
            return "rshoulder", (a, b)
        return _INF
    if kind == "Binary":
        start, direction = p
        if not math.isfinite(start):
            return _INF
        if direction == start:
            return "FuzzyLite's Binary whose direction equals its start is 0 everywhere"
        return "binary", (start, 1.0 if direction > start else -1.0)
    if kind == "Discrete":
        xs, ys = p[0::2], p[1::2]
        if not fin:
            return _INF
        if any(b <= a for a, b in zip(xs, xs[1:])):
            return "riskdsl's discrete needs x strictly increasing"
        if any(not 0 <= y <= 1 for y in ys):
            return "riskdsl's discrete needs every y in [0, 1]"
        return "discrete", tuple(p)
    if not fin:
        return _INF
    if kind == "Rectangle":
        return "rect", (min(p), max(p))
    if kind == "Ramp":
        start, end = p
        return ("ramp", (start, end)) if start != end else "FuzzyLite gives NaN for a Ramp whose start equals its end"
    if kind == "Gaussian":
        mean, sd = p
        return ("gauss", (mean, abs(sd))) if sd != 0 else "a standard deviation of 0 is not a riskdsl term"
    if kind == "GaussianProduct":
        m1, s1, m2, s2 = p
        return ("gauss2", (m1, abs(s1), m2, abs(s2))) if s1 and s2 else "a standard deviation of 0 is not a riskdsl term"
    if kind == "Bell":
        center, width, slope = p
        return ("gbell", (abs(width), slope, center)) if width != 0 and slope > 0 else \
            "riskdsl's gbell needs a width other than 0 and a slope above 0"
    if kind == "Sigmoid":
        inflection, slope = p
        return ("sigmoid", (slope, inflection)) if slope != 0 else "a sigmoid of slope 0 is not a riskdsl term"
    if kind == "SigmoidDifference":
        return "sigdiff", tuple(p)
    if kind == "SigmoidProduct":
        return "sigprod", tuple(p)
    if kind in ("SShape", "ZShape"):
        return ((kind[0].lower() + "shape"), tuple(p)) if p[0] < p[1] else f"riskdsl's {kind[0].lower()}shape needs start < end"
    if kind == "PiShape":
        return "pishape", tuple(p)
    if kind == "Cosine":
        return ("cosine", tuple(p)) if p[1] > 0 else "riskdsl's cosine needs a width above 0"
    if kind == "Spike":
        return ("spike", (p[0], abs(p[1]))) if p[1] != 0 else "a spike of width 0 is not a riskdsl term"
    if kind == "Concave":
        return ("concave", tuple(p)) if p[0] != p[1] else "riskdsl's concave needs its inflection other than its end"
    if kind == "Arc":
        return ("arc", tuple(p)) if p[0] != p[1] else "FuzzyLite's Arc whose start equals its end is 0 everywhere"
    if kind == "SemiEllipse":
        return ("semiellipse", (min(p), max(p))) if p[0] != p[1] else "a SemiEllipse needs start other than end"
    return f"unknown kind {kind}"


_INF = "an infinite parameter maps only as the open side of a shoulder (Triangle -inf b c, Trapezoid a b c inf)"


# --------------------------------------------------------------------------- Function terms


_FN = {"fabs": "abs", "abs": "abs", "sqrt": "sqrt", "exp": "exp", "log": "log", "log10": "log10", "sin": "sin",
       "cos": "cos", "tan": "tan", "asin": "asin", "acos": "acos", "atan": "atan", "sinh": "sinh", "cosh": "cosh",
       "tanh": "tanh", "floor": "floor", "ceil": "ceil"}
_FN2 = {"atan2": "atan2", "pow": "pow", "fmod": "fmod"}  # two arguments
_FL_FUNCTIONS = ("acos", "asin", "atan", "ceil", "cos", "cosh", "floor", "log10", "round", "sin", "sinh", "tan",
                 "tanh", "log1p", "acosh", "asinh", "atanh", "gt", "ge", "eq", "neq", "le", "lt", "min", "max", "atan2",
                 "fmod", "pi", "pow", *_FN, *_FN2)
_BINARY = {"^": (90, True), "**": (90, True), "*": (80, False), "/": (80, False), "%": (80, False),
           "+": (70, False), "-": (70, False), "and": (60, False), "or": (50, False)}


class _FnError(Exception):
    pass


_COMPARE = ("lt", "le", "gt", "ge", "eq", "neq")
# FuzzyLite's eq, neq, ge, le (numpy's isclose), `!`, `and`, `or` give numpy booleans, which
# numpy adds as a logical or, cannot subtract or negate, and passes to abs, sqrt, exp, ... in
# half precision (float16); floor, ceil and a product of two keep them booleans.
_BOOL_CALLS = ("le", "ge", "eq", "neq")
_HALF = ("abs", "sqrt", "exp", "log", "log10", "sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh")


@dataclass(frozen=True)
class _Scope:
    """What a Function formula may read: ``inputs`` (name -> engine input); ``earlier``, the
    outputs defuzzified before the formula's own (name -> engine output; a Takagi-Sugeno value
    reads their values of this evaluation); ``outputs``, every output's name; ``x``: the engine
    output whose fn term the formula is (a Mamdani output: FuzzyLite's x is the point of its
    range), None for a Takagi-Sugeno value (x is the rule's activation degree there)."""

    inputs: dict[str, int]
    earlier: dict[str, int]
    outputs: set[str]
    x: int | None = None
    own: str = ""


def _function(formula: str, scope: _Scope) -> AST:
    """A FuzzyLite Function formula as an expression (tokenised as FuzzyLite does: no unary '-',
    ``~`` negates); _FnError says what does not map."""
    if "x" in scope.inputs or "x" in scope.outputs:
        raise _FnError("the engine has a variable named 'x', which FuzzyLite's Function terms reserve (it fails on "
                       "them)")
    spaced = re.sub(r"(\*\*|\.-|\.\+|[!~^*/%+\-(),])", r" \1 ", formula)
    toks = spaced.split()
    pos = 0

    def peek() -> str | None:
        return toks[pos] if pos < len(toks) else None

    def take() -> str:
        nonlocal pos
        if pos >= len(toks):
            raise _FnError("the formula ends too early")
        pos += 1
        return toks[pos - 1]

    def expr(min_prec: int) -> AST:
        left = unary()
        while True:
            op = peek()
            if op not in _BINARY:
                return left
            prec, right_assoc = _BINARY[op]
            if prec < min_prec:
                return left
            take()
            if op == "%":
                raise _FnError("the operator '%' (numpy's remainder, the divisor's sign) has no riskdsl equivalent "
                               "(riskdsl's fmod takes the dividend's)")
            right = expr(prec if right_assoc else prec + 1)
            if op == "and":  # numpy's logical_and: both other than 0
                left = ("bin", "*", ("call", "neq", (left, ("num", 0.0))), ("call", "neq", (right, ("num", 0.0))))
            elif op == "or":  # numpy's logical_or: not both 0 (|a| + |b| != 0; a boolean is its own |.|)
                a, b = (x if _is_bool(x) else ("call", "abs", (x,)) for x in (left, right))
                if _is_bool(a) and _is_bool(b):
                    a = ("bin", "*", a, ("num", 1.0))  # a number: numpy adds two booleans as a logical or
                left = ("call", "neq", (("bin", "+", a, b), ("num", 0.0)))
            else:
                left = ("bin", "^" if op == "**" else op, left, right)

    def unary() -> AST:
        tok = take()
        if tok in ("~", ".-"):
            return ("neg", expr(100 if tok == "~" else 90))
        if tok == ".+":
            return expr(90)
        if tok == "!":  # numpy's logical_not: 1 where 0
            return ("call", "eq", (expr(100), ("num", 0.0)))
        if tok == "(":
            inner = expr(0)
            if take() != ")":
                raise _FnError("expected ')'")
            return inner
        if tok == "pi" and peek() != "(":
            return ("num", math.pi)
        if peek() == "(" and tok in _FL_FUNCTIONS:
            take()
            args: list[AST] = []
            if peek() != ")":
                args.append(expr(0))
                while peek() == ",":
                    take()
                    args.append(expr(0))
            if take() != ")":
                raise _FnError("expected ')'")
            if tok == "pow" and len(args) == 2:
                return ("bin", "^", args[0], args[1])
            if tok == "pi" and not args:
                return ("num", math.pi)
            if tok in _FN and len(args) == 1:
                return ("call", _FN[tok], tuple(args))
            if tok in _FN2 and len(args) == 2:
                return ("call", _FN2[tok], tuple(args))
            if tok in _COMPARE and len(args) == 2:
                return ("call", tok, tuple(args))
            raise _FnError(f"the function '{tok}' has no riskdsl equivalent (riskdsl has "
                           f"{', '.join(sorted({*_FN.values(), *_FN2, *_COMPARE}))} and ^)")
        if tok in _BINARY or tok in (")", ","):
            raise _FnError(f"unexpected '{tok}'")
        try:
            return ("num", float(tok))
        except ValueError:
            pass
        if tok == "x":
            if scope.x is None:
                raise _FnError("it reads x, which a Takagi-Sugeno Function sees as the rule's activation degree")
            return ("out", scope.x)
        if scope.x is not None and (tok in scope.inputs or tok in scope.outputs):
            what = "input" if tok in scope.inputs else "output"
            raise _FnError(f"it reads the {what} variable '{tok}', and a function term of a Mamdani output reads x "
                           f"(the point of its range; riskdsl tabulates fn({scope.own}) on the range when the model "
                           "is compiled) and numbers only")
        if tok in scope.earlier:
            return ("out", scope.earlier[tok])
        if tok in scope.outputs:
            raise _FnError(f"it reads the output variable '{tok}', which is not defuzzified before this one (FuzzyLite "
                           "would read its value of the previous evaluation, or NaN); a riskdsl value reads the "
                           "outputs declared before its own")
        if tok in scope.inputs:
            return ("in", scope.inputs[tok])
        raise _FnError(f"unknown variable '{tok}'")

    tree = expr(0)
    if peek() is not None:
        raise _FnError(f"unexpected '{peek()}'")
    _numpy_bool(tree, True)
    return tree


def _is_bool(a: AST) -> bool:
    """Whether FuzzyLite computes ``a`` as a numpy boolean (see _BOOL_CALLS)."""
    if a[0] == "call":
        args = a[2]
        if a[1] in _BOOL_CALLS:
            return True
        return a[1] in ("floor", "ceil") and _is_bool(args[0])  # type: ignore[index, arg-type]
    if a[0] == "bin" and a[1] == "*":
        return _is_bool(a[2]) and _is_bool(a[3])  # type: ignore[arg-type]
    return False


def _numpy_bool(a: AST, importing: bool) -> str | None:
    """Where FuzzyLite's arithmetic on numpy booleans differs from riskdsl's on 1 and 0: the
    first such place (importing: raised as _FnError), None if none."""
    tag = a[0]
    problem = None
    if tag == "neg" and _is_bool(a[1]):  # type: ignore[arg-type]
        problem = "negates a numpy boolean (FuzzyLite fails on it)"
    elif tag == "bin" and a[1] in "+-" and _is_bool(a[2]) and _is_bool(a[3]):  # type: ignore[arg-type, operator]
        problem = ("adds two numpy booleans, which numpy does as a logical or" if a[1] == "+" else
                   "subtracts two numpy booleans (FuzzyLite fails on it)")
    elif tag == "call" and ((a[1] in _HALF and _is_bool(a[2][0])) or  # type: ignore[index, arg-type]
                            (a[1] in _FN2.values() and all(_is_bool(x) for x in a[2]))):  # type: ignore[union-attr, arg-type]
        problem = f"passes a numpy boolean to {a[1]}, which numpy computes in half precision (float16)"
    if problem is not None:
        if importing:
            raise _FnError(f"it {problem}: eq, neq, ge, le, '!', 'and' and 'or' give numpy booleans")
        return problem
    kids = a[2] if tag == "call" else a[1:] if tag == "neg" else a[2:] if tag == "bin" else ()
    for kid in kids:  # type: ignore[union-attr]
        found = _numpy_bool(kid, importing)  # type: ignore[arg-type]
        if found is not None:
            return found
    return None


def _tsk_term(ln: _Line, scope: _Scope, issues: Issues) -> OutTerm | None:
    words = _words(ln)
    if len(words) < 2:
        issues.error(ln.span, f"expected 'term: NAME KIND PARAMETERS', got '{ln.value}'")
        return None
    (name, span), (kind, kspan) = words[0], words[1]
    n = len(scope.inputs)
    if kind == "Function":
        formula = ln.value[kspan.end_col - ln.col:].strip()
        try:
            tree = _function(formula, scope)
        except _FnError as err:
            issues.error(kspan, f"Function term '{name}' ({formula}) is not mapped: {err}")
            return None
        return OutTerm(name, (0.0,) * n, 0.0, span, tree)
    values = [_float(w, s, issues) for w, s in words[2:]]
    if any(math.isnan(v) or math.isinf(v) for v in values):
        issues.error(ln.span, f"term '{name}' has a parameter that is not a finite number")
        return None
    if kind == "Constant":
        if len(values) != 1:
            issues.error(ln.span, f"Constant takes 1 parameter, got {len(values)}")
            return None
        return OutTerm(name, (0.0,) * n, values[0], span)
    if len(values) not in (n, n + 1):
        issues.error(ln.span, f"Linear term '{name}' has {len(values)} coefficients; the engine has {n} "
                     f"input variables: FuzzyLite needs one per input, then an optional constant")
        return None
    return OutTerm(name, tuple(values[:n]), values[n] if len(values) > n else 0.0, span)


def _fn_term(ln: _Line, scope: _Scope, issues: Issues) -> Term | None:
    """A Function or Constant term of a Mamdani output as riskdsl's ``fn`` term (None: reported)."""
    words = _words(ln)
    (name, span), (kind, kspan) = words[0], words[1]
    if kind == "Linear":
        issues.error(kspan, f"a Linear term in the Mamdani output '{scope.own}' (term '{name}') is not mapped: it "
                     "reads the input variables, and riskdsl's function terms of a Mamdani output read the point of "
                     "its range (fn) only")
        return None
    formula = ln.value[kspan.end_col - ln.col:].strip()
    if kind == "Constant":
        c = _float(formula, ln.span, issues)
        return Term(name, "fn", (), span, 1.0, ("num", c)) if math.isfinite(c) else None
    try:
        tree = _function(formula, scope)
    except _FnError as err:
        issues.error(kspan, f"Function term '{name}' of the Mamdani output '{scope.own}' ({formula}) is not mapped: "
                     f"{err}")
        return None
    return Term(name, "fn", (), span, 1.0, tree)


# --------------------------------------------------------------------------- the engine


@dataclass
class _Var:
    name: str
    section: _Section
    enabled: bool
    index: int  # into the engine's inputs or outputs (-1: a disabled or unmapped output)
    is_input: bool
    terms: list[str]  # FuzzyLite's term names in order (rules find the last of a name)
    kind: str = ""  # outputs: 'tsk', 'tsukamoto', 'mamdani'


def _output(var: _Var, n_in: int, scope: _Scope, issues: Issues) -> Output | None:
    """The output variable ``var`` (``scope``: what its Function terms may read)."""
    sec, head = var.section, var.section.head
    dz = sec.get("defuzzifier")
    words = dz.value.split() if dz else []
    name = words[0] if words else "none"
    where = dz.span if dz else head.span
    lo, hi = _range(sec.get("range"), head.span, issues)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        issues.error((sec.get("range") or head).span, f"output variable '{var.name}' needs a finite range, got "
                     f"{fmt(lo)} {fmt(hi)}")
        return None
    term_lines = [ln for ln in sec.lines if ln.key == "term"]
    kinds = [ln.value.split()[1] if len(ln.value.split()) > 1 else "" for ln in term_lines]
    var.terms = [ln.value.split()[0] for ln in term_lines if ln.value.split()]
    agg_ln = sec.get("aggregation")
    agg = agg_ln.value if agg_ln and agg_ln.value else "none"
    out = Output(var.name, lo, hi, math.nan, [], _bool(sec.get("lock-range"), False, issues), head.span)
    if name not in DEFUZZIFIERS:
        issues.error(where, f"output variable '{var.name}' has " + (
            "no defuzzifier" if name == "none" else f"the unknown defuzzifier '{name}'"))
        return None
    out.defuzz = DEFUZZIFIERS[name]
    if out.defuzz in MAMDANI:
        out.kind = "mamdani"
        if len(words) > 1:
            try:
                out.resolution = int(words[1])
            except ValueError:
                issues.error(where, f"the resolution of {name} is a whole number, got '{words[1]}'")
            if out.resolution < 2:
                issues.error(where, f"a resolution of {out.resolution}: riskdsl's is at least 2 (not mapped)")
        if agg not in SNORMS:
            issues.error(agg_ln.span if agg_ln else head.span, f"output variable '{var.name}' is Mamdani ({name}) and "
                         + ("has no aggregation (FuzzyLite fails on it)" if agg == "none" else
                            f"has the unknown aggregation '{agg}'"))
        else:
            out.aggregation = SNORMS[agg]
        out.mterms = [t for ln, k in zip(term_lines, kinds)
                      if (t := _fn_term(ln, scope, issues) if k in _TSK_TERMS else
                          _membership(ln, issues, f"output '{var.name}'"))]
    else:
        wtype = words[1] if len(words) > 1 else "Automatic"
        if wtype not in ("Automatic", "TakagiSugeno", "Tsukamoto"):
            issues.error(where, f"unknown type '{wtype}' of {name}")
        ts = [k in _TSK_TERMS for k in kinds]
        mono = [k in _MONOTONIC for k in kinds]
        if all(ts) and wtype != "Tsukamoto":
            out.kind = "tsk"
            values = replace(scope, x=None)  # x is the rule's activation degree there
            out.terms = [t for ln in term_lines if (t := _tsk_term(ln, values, issues))]
        elif all(mono) and wtype != "TakagiSugeno":
            out.kind = "tsukamoto"
            out.mterms = [t for ln in term_lines if (t := _membership(ln, issues, f"output '{var.name}'"))]
        else:
            others = sorted(set(kinds) - set(_TSK_TERMS) - (set() if wtype == "TakagiSugeno" else set(_MONOTONIC)))
            issues.error(where, f"output variable '{var.name}' ({name} {wtype}) has terms "
                         f"{', '.join(sorted(set(kinds)))}: " + (
                             "a mix of Takagi-Sugeno and Tsukamoto terms" if not others else
                             f"FuzzyLite evaluates {', '.join(others)} at the activation degree (inverse Tsukamoto)")
                         + " (not mapped; Tsukamoto outputs take Arc, Concave, Ramp, Sigmoid, SShape, ZShape)")
            return None
        if out.kind == "tsk" or agg in ("none", "UnboundedSum"):
            out.aggregation = "sum"
        elif agg in SNORMS:
            out.aggregation = SNORMS[agg]
        else:
            issues.error(agg_ln.span if agg_ln else head.span, f"unknown aggregation '{agg}'")
        if out.kind == "tsk" and agg in SNORMS:
            out.aggregation = SNORMS[agg]
    dflt = sec.get("default")
    out.default = math.nan if dflt is None else _float(dflt.value, dflt.span, issues)
    out.default_span = dflt.span if dflt else None
    if math.isinf(out.default):
        issues.error(dflt.span if dflt else head.span, "an infinite default is not mapped")
    lp = sec.get("lock-previous")
    if _bool(lp, False, issues):
        assert lp is not None
        issues.warning(lp.span, f"output variable '{var.name}': lock-previous: true keeps the previous value where "
                       "no rule fires, which depends on the order of evaluation; riskdsl evaluates every point on "
                       "its own (not mapped) and gives the default there")
    var.kind = out.kind
    return out


def read_fll(text: str, file: str) -> tuple[Engine, Issues]:
    """Parse FLL text into an :class:`Engine` (names as written; not yet settled)."""
    issues = Issues()
    sections = _split(text, file, issues)
    engine = Engine("", [], [], [])
    variables: dict[str, _Var] = {}
    raw_blocks: list[_Section] = []

    def declare(var: _Var) -> None:
        if var.name in variables:
            issues.error(var.section.head.span, f"a variable named '{var.name}' is already declared at "
                         f"{variables[var.name].section.head.span}")
        variables[var.name] = var

    for sec in sections:
        head = sec.head
        if sec.kind == "Engine":
            engine.name, engine.span = head.value, head.span
        elif sec.kind == "InputVariable":
            lo, hi = _range(sec.get("range"), head.span, issues)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                issues.error((sec.get("range") or head).span, f"input variable '{head.value}' needs a finite range "
                             f"with its minimum below its maximum, got {fmt(lo)} {fmt(hi)}")
            terms = [t for ln in sec.lines if ln.key == "term"
                     and (t := _membership(ln, issues, f"input '{head.value}'"))]
            names = [ln.value.split()[0] for ln in sec.lines if ln.key == "term" and ln.value.split()]
            doc = (sec.get("description") or _Line("", "", head.span, 0, 0)).value
            var = _Var(head.value, sec, _bool(sec.get("enabled"), True, issues), len(engine.inputs), True, names)
            declare(var)
            engine.inputs.append(Input(head.value, lo, hi, terms, doc, head.span))
        elif sec.kind == "OutputVariable":
            declare(_Var(head.value, sec, _bool(sec.get("enabled"), True, issues), -1, False, []))
        else:
            raw_blocks.append(sec)
    n_in = len(engine.inputs)
    input_index = {v.name: v.index for v in variables.values() if v.is_input}
    output_names = {v.name for v in variables.values() if not v.is_input}
    earlier: dict[str, int] = {}  # the outputs FuzzyLite defuzzifies before the next (declared before it)
    # Outputs after every input: a Linear term has one coefficient per input variable.
    for var in list(variables.values()):
        if var.is_input:
            continue
        if not var.enabled:
            issues.warning(var.section.head.span, f"output variable '{var.name}' is disabled (enabled: false): not "
                           "imported")
            var.terms = [ln.value.split()[0] for ln in var.section.lines if ln.key == "term" and ln.value.split()]
            continue
        scope = _Scope(input_index, dict(earlier), output_names, len(engine.outputs), var.name)
        out = _output(var, n_in, scope, issues)
        if out is not None:
            var.index = len(engine.outputs)
            engine.outputs.append(out)
            earlier[var.name] = var.index

    blocks: list[Block] = []
    for sec in raw_blocks:
        if not _bool(sec.get("enabled"), True, issues):
            issues.warning(sec.head.span, f"rule block '{sec.head.value}' is disabled (enabled: false): not imported")
            continue
        block = Block(sec.head.value, [], [], span=sec.head.span)
        block.activation = _activation(sec.get("activation"), issues)
        used: dict[str, Span] = {}
        for ln in sec.lines:
            if ln.key != "rule":
                continue
            parsed = _RuleParser(ln, variables, engine, issues).rule()
            if parsed is None:
                continue
            rule, uses_and, uses_or = parsed
            for span, word in ((uses_and, "and"), (uses_or, "or")):
                if span is not None:
                    used.setdefault(word, span)
            if rule is not None:
                block.rules.append(rule)
        for key, table, word, attr in (("conjunction", TNORMS, "and", "and_op"), ("disjunction", SNORMS, "or", "or_op")):
            norm = sec.get(key)
            name = norm.value if norm and norm.value else "none"
            where = norm.span if norm else sec.head.span
            if name in table:
                setattr(block, attr, table[name])
            elif word not in used:
                continue  # a norm no rule uses does not matter
            elif name == "none":
                issues.error(used[word], f"this rule uses '{word}' but its rule block has no {key} (FuzzyLite fails on "
                             "it)")
            else:
                issues.error(where, f"unknown {key} '{name}'")
        if any(engine.outputs[k].kind == "mamdani" for r in block.rules for k, _, _ in r.consequents):
            impl = sec.get("implication")
            name = impl.value if impl and impl.value else "none"
            if name in TNORMS:
                block.implication = TNORMS[name]
            elif name == "none":
                block.implication = "none"
            else:
                issues.error(impl.span if impl else sec.head.span, f"unknown implication '{name}'")
        blocks.append(block)
    _check_grouping(engine, blocks, variables, issues)
    make_blocks(engine, blocks, issues, TOOL)
    return engine, issues


def _activation(ln: _Line | None, issues: Issues) -> ir.Activation:
    if ln is None or not ln.value or ln.value == "none":
        return ir.Activation()  # FuzzyLite would fail without one; every rule is what it would mean
    words = ln.value.split()
    name, args = words[0], words[1:]
    kind = _ACTIVATIONS.get(name)
    if kind is None:
        issues.error(ln.span, f"unknown activation method '{name}'")
        return ir.Activation()
    try:
        if kind in ("first", "last"):
            if args and len(args) != 2:
                raise ValueError
            return ir.Activation(kind, int(args[0]), float(args[1])) if args else ir.Activation(kind)  # type: ignore[arg-type]
        if kind in ("highest", "lowest"):
            if len(args) > 1:
                raise ValueError
            return ir.Activation(kind, int(args[0])) if args else ir.Activation(kind)  # type: ignore[arg-type]
        if kind == "threshold":
            if args and (len(args) != 2 or args[0] not in _COMPARATORS):
                raise ValueError
            return ir.Activation("threshold", 1, float(args[1]), args[0]) if args else ir.Activation("threshold")
        if args:
            raise ValueError
        return ir.Activation(kind)  # type: ignore[arg-type]
    except ValueError:
        issues.error(ln.span, f"activation {name}: unexpected parameters '{' '.join(args)}'")
        return ir.Activation()


def _check_grouping(engine: Engine, blocks: list[Block], variables: dict[str, _Var], issues: Issues) -> None:
    """FuzzyLite 8 joins the activations of rules that conclude the same term of a weighted
    output before it weighs it: with the output's aggregation (none: their sum). riskdsl weighs
    every Takagi-Sugeno rule on its own, the same for a sum, and adds a Tsukamoto term's
    degrees, as that sum does: any other aggregation does not map."""
    for k, out in enumerate(engine.outputs):
        if out.kind == "mamdani":
            continue
        counts: dict[int, list[Span | None]] = {}
        for b in blocks:
            for r in b.rules:
                for o, j, _ in r.consequents:
                    if o == k:
                        counts.setdefault(j, []).append(r.span)
        twice = next(((j, spans) for j, spans in counts.items() if len(spans) > 1), None)
        if twice is None or out.aggregation == "sum":
            continue
        lines = ", ".join(str(s.line) for s in twice[1] if s)
        issues.error(out.span, f"output variable '{out.name}': FuzzyLite joins the rules that conclude "
                     f"'{out.name} is {out.term_names()[twice[0]]}' (lines {lines}) before weighing them, with "
                     f"the aggregation {out.aggregation}; riskdsl "
                     + ("adds their degrees (aggregation: none)" if out.kind == "tsukamoto" else
                        "weighs each rule on its own") + " (not mapped)")


class _RuleParser:
    """``if ANTECEDENT then CONSEQUENT [with WEIGHT]``, with FuzzyLite's precedence (``and``
    before ``or``, left to right, parentheses) and its hedges (read before the term)."""

    def __init__(self, ln: _Line, variables: dict[str, _Var], engine: Engine, issues: Issues) -> None:
        self.ln, self.variables, self.engine, self.issues = ln, variables, engine, issues
        self.toks = [(m.group(), Span(ln.span.file, ln.line, ln.col + m.start(), ln.line, ln.col + m.end()))
                     for m in re.finditer(r"[()]|[^\s()]+", ln.value)]
        self.i = 0
        self.uses_and: Span | None = None
        self.uses_or: Span | None = None
        self.failed = False

    def peek(self) -> str | None:
        return self.toks[self.i][0] if self.i < len(self.toks) else None

    def span(self) -> Span:
        return self.toks[min(self.i, len(self.toks) - 1)][1] if self.toks else self.ln.span

    def fail(self, message: str, span: Span | None = None) -> None:
        if not self.failed:
            self.issues.error(span or self.span(), message)
        self.failed = True

    def take(self) -> tuple[str, Span]:
        tok = self.toks[self.i]
        self.i += 1
        return tok

    def rule(self) -> tuple[Rule | None, Span | None, Span | None] | None:
        if self.peek() != "if":
            self.fail("expected a rule 'if ... then ...'")
            return None
        self.take()
        ante = self.disj()
        if self.failed:
            return None
        if self.peek() != "then":
            self.fail("expected 'and', 'or' or 'then'" if self.peek() else "expected 'then'")
            return None
        self.take()
        cons = self.consequents()
        weight = 1.0
        if not self.failed and self.peek() == "with":
            self.take()
            if self.peek() is None:
                self.fail("expected the rule's weight after 'with'")
            else:
                word, span = self.take()
                try:
                    weight = float(word)
                except ValueError:
                    self.fail(f"'{word}' is not a weight", span)
                if not self.failed and not 0.0 <= weight <= 1.0:
                    self.fail(f"rule weight {fmt(weight)} is outside [0, 1], which riskdsl's weights lie in (not mapped)",
                              span)
        if not self.failed and self.peek() is not None:
            self.fail(f"unexpected '{self.peek()}'")
        if self.failed or ante is None:
            return None
        span = Span(self.ln.span.file, self.ln.line, self.ln.col, self.ln.line, self.ln.span.end_col)
        rule = Rule(ante, cons, weight, span) if cons else None
        return rule, self.uses_and, self.uses_or

    def disj(self) -> ir.Antecedent | None:
        left = self.conj()
        while not self.failed and self.peek() == "or":
            _, span = self.take()
            self.uses_or = self.uses_or or span
            right = self.conj()
            if left is None or right is None:
                return None
            left = ir.OrA(left, right, span)
        return left

    def conj(self) -> ir.Antecedent | None:
        left = self.atom()
        while not self.failed and self.peek() == "and":
            _, span = self.take()
            self.uses_and = self.uses_and or span
            right = self.atom()
            if left is None or right is None:
                return None
            left = ir.AndA(left, right, span)
        return left

    def atom(self) -> ir.Antecedent | None:
        tok = self.peek()
        if tok is None:
            self.fail("the condition ends too early")
            return None
        if tok == "(":
            self.take()
            inner = self.disj()
            if self.peek() != ")":
                self.fail("expected ')'")
                return None
            self.take()
            return inner
        name, span = self.take()
        var = self.variables.get(name)
        if var is None:
            self.fail(f"unknown variable '{name}'", span)
            return None
        if self.peek() != "is":
            self.fail("expected 'is'")
            return None
        self.take()
        hedges, any_ = self.hedges()
        if self.failed:
            return None
        if not var.is_input and var.enabled and not any_:
            if var.index < 0:  # an output reported as not mappable: so is the condition
                self.failed = True
                return None
            if var.kind == "tsk":
                self.fail(f"the condition reads the Takagi-Sugeno output variable '{name}' (FuzzyLite's chaining on "
                          "the degrees the earlier rules gave its terms), which is not mapped: riskdsl's conditions "
                          "read the terms of Mamdani and Tsukamoto outputs only", span)
                return None
        if any_:
            negated = hedges.count("not") % 2 == 1  # every other hedge keeps 0 and 1
            if not var.enabled:
                return ir.NotA(ir.Always(span), span)
            return ir.NotA(ir.Always(span), span) if negated else ir.Always(span)
        if self.peek() is None:
            self.fail("expected a term")
            return None
        term, tspan = self.take()
        if term not in var.terms:
            self.fail(f"unknown term '{term}' of {'input' if var.is_input else 'output'} variable '{name}'", tspan)
            return None
        j = _last(var.terms, term)  # FuzzyLite's rules read the last term of a name
        if not var.enabled:  # a disabled variable's propositions are 0 in FuzzyLite
            return ir.NotA(ir.Always(span), span)
        negated = bool(hedges) and hedges[0] == "not"
        rest = tuple(hedges[1:] if negated else hedges)
        where = Span(span.file, span.line, span.col, tspan.end_line, tspan.end_col)
        if not var.is_input:  # FuzzyLite's chaining: the degree the rules so far gave the term
            return ir.IsOut(var.index, j, negated, where, rest)
        return ir.IsIdx(var.index, j, negated, where, rest)

    def hedges(self) -> tuple[list[str], bool]:
        """The hedges before a term as written, and whether ``any`` closes the list."""
        out: list[str] = []
        while self.peek() in _HEDGES:
            word, _ = self.take()
            if word == "any":
                return out, True
            out.append(word)
        return out, False

    def consequents(self) -> list[tuple[int, int, tuple[str, ...]]]:
        """The conclusions, each with the hedges FuzzyLite applies to its degree: its own and those
        of every earlier conclusion of an enabled output in the rule (pyfuzzylite's
        Consequent.modify hedges one running degree, so `then a is very x and b is somewhat y`
        gives b somewhat(very(degree))), in written order."""
        out: list[tuple[int, int, tuple[str, ...]]] = []
        carried: tuple[str, ...] = ()
        while not self.failed:
            if self.peek() is None:
                self.fail("expected a consequent 'OUTPUT is TERM'")
                break
            name, span = self.take()
            var = self.variables.get(name)
            if var is None:
                self.fail(f"unknown variable '{name}'", span)
                break
            if var.is_input:
                self.fail(f"'{name}' is an input variable: a consequent concludes an output", span)
                break
            if self.peek() != "is":
                self.fail("expected 'is'")
                break
            self.take()
            hspan = self.span()
            hedges, any_ = self.hedges()
            if any_:
                self.fail("the hedge 'any' in a consequent (a rule that concludes at degree 1) is not mapped", hspan)
                break
            if self.peek() is None:
                self.fail("expected a term")
                break
            term, tspan = self.take()
            if var.enabled:
                carried = (*hedges, *carried)
                hedges = list(carried)
            if var.index >= 0:  # an output reported as not mappable (or disabled) concludes nothing here
                if term not in var.terms:
                    self.fail(f"unknown term '{term}' of output variable '{name}'", tspan)
                    break
                k = var.index
                j = _last(var.terms, term)
                if any(o == k for o, _, _ in out):
                    self.fail(f"output variable '{name}' is concluded twice in one rule (not mapped)", span)
                    break
                out.append((k, j, tuple(hedges)))
            if self.peek() == "and":
                self.take()
                continue
            break
        return out


def _last(names: list[str], name: str) -> int:
    return len(names) - 1 - names[::-1].index(name)


def _dedupe_terms(engine: Engine, issues: Issues) -> None:
    """FuzzyLite allows two terms of one name and its rules read the last one: the earlier ones
    are kept (no rule can reach them) under new names, with a warning."""
    owners: list[tuple[str, list[Term] | list[OutTerm]]] = [(f"input '{i.name}'", i.terms) for i in engine.inputs]
    owners += [(f"output '{o.name}'", o.terms if o.kind == "tsk" else o.mterms) for o in engine.outputs]
    for owner, terms in owners:
        names = [t.name for t in terms]
        taken = set(names)
        for name in dict.fromkeys(n for n in names if names.count(n) > 1):
            renamed = []
            for t in terms[:_last(names, name)]:
                if t.name == name:
                    t.name = valid_name(f"{name}_unused", taken)
                    renamed.append(t.name)
            first = next(t for t in terms if t.name == renamed[0])
            issues.warning(first.span, f"{owner} has {len(renamed) + 1} terms named '{name}': FuzzyLite's rules read the "
                           f"last one; the others are kept as {', '.join(repr(n) for n in renamed)}, which no rule reads")


def import_fll(path: str | os.PathLike[str]) -> Translation:
    """Translate a ``.fll`` file into `.risk` text (checked by riskdsl's checker).

    Raises:
        ImportError_: The file cannot be read, is malformed, or uses what does not map (every
            problem at once, located).
    """
    file, text = read_source(path)
    return import_fll_text(text, file)


def import_fll_text(text: str, file: str) -> Translation:
    engine, issues = read_fll(text, file)
    issues.raise_errors()
    _dedupe_terms(engine, issues)
    settle_outputs(engine, issues, symmetric=False, tool=TOOL)
    name_scopes(engine, issues, re.sub(r"\W", "_", Path(file).stem))
    for inp in engine.inputs:
        if not inp.terms:  # riskdsl inputs need a term: one that no rule reads, over the range
            inp.terms.append(Term("_all", "rect", (inp.lo, inp.hi), inp.span))
    return finish_import(engine, issues, "A FuzzyLite Language engine (.fll) imported by `riskdsl import`.")


# --------------------------------------------------------------------------- writing


_KIND_FLL = {"tri": "Triangle", "trap": "Trapezoid", "rect": "Rectangle", "ramp": "Ramp", "sigdiff": "SigmoidDifference",
             "sigprod": "SigmoidProduct", "sshape": "SShape", "zshape": "ZShape", "pishape": "PiShape",
             "cosine": "Cosine", "concave": "Concave", "spike": "Spike", "arc": "Arc", "semiellipse": "SemiEllipse",
             "discrete": "Discrete"}


def term_fll(t: Term) -> str:
    """A riskdsl membership term as FuzzyLite's of the same values."""
    p = t.params
    if t.kind == "lshoulder":  # the Triangle that reads back as the shoulder (a Ramp reads back as a ramp)
        body = f"Triangle -inf {fmt(p[0])} {fmt(p[1])}"
    elif t.kind == "rshoulder":
        body = f"Triangle {fmt(p[0])} {fmt(p[1])} inf"
    elif t.kind == "gauss":
        body = f"Gaussian {fmt(p[0])} {fmt(p[1])}"
    elif t.kind == "gauss2":
        body = f"GaussianProduct {' '.join(fmt(x) for x in p)}"
    elif t.kind == "gbell":
        a, b, c = p
        body = f"Bell {fmt(c)} {fmt(a)} {fmt(b)}"
    elif t.kind == "sigmoid":
        a, c = p
        body = f"Sigmoid {fmt(c)} {fmt(a)}"
    elif t.kind == "singleton":
        body = f"Rectangle {fmt(p[0])} {fmt(p[0])}"
    elif t.kind == "binary":
        body = f"Binary {fmt(p[0])} {'inf' if p[1] > 0 else '-inf'}"
    else:
        body = f"{_KIND_FLL[t.kind]} {' '.join(fmt(x) for x in p)}"
    if t.height != 1.0:
        body += f" {fmt(t.height)}"
    return f"{t.name} {body}"


def _plain(x: float) -> str:
    """A number FuzzyLite's Function reads back exactly: no exponent (``1e-3`` splits at '-')."""
    text = format(Decimal(repr(float(x))), "f")
    return text


def _floatify(a: AST) -> AST:
    """``a`` with ``* 1`` after each numpy boolean (eq, neq, ge, le) FuzzyLite would add to another,
    subtract, negate or pass to a function in half precision (see _numpy_bool): the same values
    as riskdsl's 1 and 0 then."""
    tag = a[0]
    if tag == "call":
        args = [_floatify(x) for x in a[2]]  # type: ignore[union-attr, arg-type]
        if (a[1] in _HALF and _is_bool(args[0])) or (a[1] in _FN2.values() and all(map(_is_bool, args))):
            args[0] = ("bin", "*", args[0], ("num", 1.0))
        return ("call", a[1], tuple(args))
    if tag == "neg":
        arg = _floatify(a[1])  # type: ignore[arg-type]
        return ("neg", ("bin", "*", arg, ("num", 1.0)) if _is_bool(arg) else arg)
    if tag == "bin":
        left, right = _floatify(a[2]), _floatify(a[3])  # type: ignore[arg-type]
        if a[1] in ("+", "-") and _is_bool(left) and _is_bool(right):
            right = ("bin", "*", right, ("num", 1.0))
        return ("bin", a[1], left, right)
    return a


def _function_fll(a: AST, names: list[str], issues: Issues, span: Span | None, outs: list[str] | None = None,
                  x: int | None = None) -> str:
    """An expression as a FuzzyLite Function formula (``outs``: the outputs' names; ``x``: the
    output a fn term belongs to, written as FuzzyLite's ``x``)."""
    def text(n: AST) -> str:
        tag = n[0]
        if tag == "num":
            v = float(n[1])  # type: ignore[arg-type]
            return _plain(v) if v >= 0 else f"( ~ {_plain(-v)} )"
        if tag == "in":
            return names[int(n[1])]  # type: ignore[arg-type]
        if tag == "out":
            return "x" if n[1] == x else (outs or [])[int(n[1])]  # type: ignore[arg-type]
        if tag == "neg":
            return f"( ~ {text(n[1])} )"  # type: ignore[arg-type]
        if tag == "call":
            fn = str(n[1])
            args = [text(y) for y in n[2]]  # type: ignore[union-attr, arg-type]
            if fn in ("min", "max", "clip"):
                issues.error(span, f"'{fn}' cannot be exported: pyfuzzylite's {fn} takes numbers, not the arrays it "
                             "evaluates (not mapped)", once=False)
            return f"{'fabs' if fn == 'abs' else fn}( {' , '.join(args)} )"
        return f"( {text(n[2])} {n[1]} {text(n[3])} )"  # type: ignore[arg-type]

    return text(_floatify(a))


def _ante_fll(a: ir.Antecedent, e: Engine) -> tuple[str, int]:
    if isinstance(a, ir.IsIdx):
        inp = e.inputs[a.input]
        words = (["not"] if a.negated else []) + list(getattr(a, "hedges", ())) + [inp.terms[a.term].name]
        return f"{inp.name} is {' '.join(words)}", 3
    if isinstance(a, ir.IsOut):  # FuzzyLite's chaining reads the same degrees
        out = e.outputs[a.output]
        words = (["not"] if a.negated else []) + list(a.hedges) + [out.term_names()[a.term]]
        return f"{out.name} is {' '.join(words)}", 3
    if isinstance(a, ir.Always):
        return f"{e.inputs[0].name} is any", 3
    if isinstance(a, ir.NotA):  # only `not always` is left after nnf
        return f"{e.inputs[0].name} is not any", 3
    assert isinstance(a, ir.AndA | ir.OrA)
    prec = 2 if isinstance(a, ir.AndA) else 1
    left, lp = _ante_fll(a.left, e)
    right, rp = _ante_fll(a.right, e)
    word = "and" if prec == 2 else "or"
    return f"{left if lp >= prec else f'( {left} )'} {word} {right if rp > prec else f'( {right} )'}", prec


# Words FuzzyLite's rule parser takes for keywords, hedges or functions wherever they stand.
_FLL_WORDS = frozenset({
    "if", "then", "with", "is", "and", "or", *_HEDGES, "abs", "acos", "acosh", "asin", "asinh", "atan", "atan2",
    "atanh", "ceil", "cos", "cosh", "eq", "exp", "fabs", "floor", "fmod", "ge", "gt", "le", "log", "log10", "log1p",
    "lt", "max", "min", "neq", "pi", "pow", "round", "sin", "sinh", "sqrt", "tan", "tanh"})

_TNORM_FLL = {v: k for k, v in TNORMS.items()}
_SNORM_FLL = {v: k for k, v in SNORMS.items()}
_DEFUZZ_FLL = {v: k for k, v in DEFUZZIFIERS.items()}
_ACTIVATION_FLL = {v: k for k, v in _ACTIVATIONS.items()}


def _activation_fll(a: ir.Activation) -> str:
    name = _ACTIVATION_FLL[a.kind]
    if a.kind in ("first", "last"):
        return f"{name} {a.count} {fmt(a.threshold)}"
    if a.kind in ("highest", "lowest"):
        return f"{name} {a.count}"
    if a.kind == "threshold":
        return f"{name} {a.op} {fmt(a.threshold)}"
    return name


_Conclusion = tuple[int, int, tuple[str, ...]]  # (engine output, term, hedges as written)


def _carried_hedges(consequents: list[_Conclusion]) -> list[list[_Conclusion]]:
    """A rule's conclusions as FuzzyLite rules that give each its own hedges: FuzzyLite hedges
    one running degree, conclusion after conclusion (pyfuzzylite's Consequent.modify), so the
    conclusions are written by their number of hedges, each with what it adds to the previous
    one's; a conclusion whose hedges do not end with the previous one's starts another rule
    (the same condition and weight: the same under General activation)."""
    groups: list[list[_Conclusion]] = []
    carried: tuple[str, ...] = ()
    for k, j, h in sorted(consequents, key=lambda c: len(c[2])):
        h = tuple(h)
        if not groups or h[len(h) - len(carried):] != carried:
            groups.append([])
            carried = ()
        groups[-1].append((k, j, h[:len(h) - len(carried)]))
        carried = h
    return groups


def write_fll(e: Engine, issues: Issues) -> str:
    """The engine in FLL, as pyfuzzylite 8 reads it: inputs with ``lock-range: true`` (riskdsl
    clamps inputs), outputs locked unless unclipped, one rule block per riskdsl block."""
    owners: list[tuple[str, str, Span | None, list[str]]] = [("input", i.name, i.span, [t.name for t in i.terms])
                                                             for i in e.inputs]
    owners += [("output", o.name, o.span, o.term_names()) for o in e.outputs]
    for what, name, span, terms in owners:
        for word, of in [(name, f"{what} '{name}'")] + [(t, f"term '{t}' of {what} '{name}'") for t in terms]:
            if word in _FLL_WORDS:
                issues.error(span, f"FuzzyLite's rules read '{word}' as a keyword, hedge or function: rename {of} to "
                             "export it", once=False)
    names = [i.name for i in e.inputs]
    outs = [o.name for o in e.outputs]
    functions = [t.span for o in e.outputs for t in [*o.terms, *o.mterms] if t.expr is not None]
    if functions and "x" in names + outs:
        issues.error(functions[0], "FuzzyLite's Function terms reserve the name 'x' (the point of a Mamdani output's "
                     "range, a rule's activation degree): rename the variable 'x' to export this engine")
    lines = [f"# {note}" for note in e.notes]
    lines.append(f"Engine: {e.name}")
    for inp in e.inputs:
        lines.append(f"InputVariable: {inp.name}")
        if inp.doc:
            if "#" in inp.doc or "\n" in inp.doc:
                issues.warning(inp.span, f"the description of input '{inp.name}' is left out: FLL descriptions are one "
                               "line without '#'")
            else:
                lines.append(f"  description: {inp.doc}")
        lines += ["  enabled: true", f"  range: {fmt(inp.lo)} {fmt(inp.hi)}", "  lock-range: true"]
        lines += [f"  term: {term_fll(t)}" for t in inp.terms]
    for out in e.outputs:
        if out.kind == "mamdani":
            agg, dz = _SNORM_FLL[out.aggregation], f"{_DEFUZZ_FLL[out.defuzz]} {out.resolution}"
        else:
            agg = "none"
            dz = f"{_DEFUZZ_FLL[out.defuzz]} {'TakagiSugeno' if out.kind == 'tsk' else 'Tsukamoto'}"
        default = out.default
        lines += [f"OutputVariable: {out.name}", "  enabled: true", f"  range: {fmt(out.lo)} {fmt(out.hi)}",
                  f"  lock-range: {'true' if out.locked else 'false'}", f"  aggregation: {agg}",
                  f"  defuzzifier: {dz}", f"  default: {fmt(default)}", "  lock-previous: false"]
        if out.kind != "tsk":
            k = e.outputs.index(out)
            for t in out.mterms:
                if t.expr is None:
                    lines.append(f"  term: {term_fll(t)}")
                    continue
                formula = _function_fll(t.expr, names, issues, t.span, outs, k)
                if t.height != 1.0:  # FuzzyLite's Function has no height
                    formula = f"{_plain(t.height)} * ( {formula} )"
                lines.append(f"  term: {t.name} Function {formula}")
            continue
        for t in out.terms:
            if t.expr is not None:
                lines.append(f"  term: {t.name} Function {_function_fll(t.expr, names, issues, t.span, outs)}")
            elif t.constant:
                lines.append(f"  term: {t.name} Constant {fmt(t.const)}")
            else:
                lines.append(f"  term: {t.name} Linear {' '.join(fmt(c) for c in t.coeffs)} {fmt(t.const)}")
    for b in e.blocks:
        mamdani = b.defuzz(e) in MAMDANI
        lines += [f"RuleBlock: {b.name}", "  enabled: true", f"  conjunction: {_TNORM_FLL[b.and_op]}",
                  f"  disjunction: {_SNORM_FLL[b.or_op]}",
                  f"  implication: {_TNORM_FLL[b.implication] if mamdani else 'none'}",
                  f"  activation: {_activation_fll(b.activation)}"]
        for r in b.rules:
            try:
                ante = nnf(r.antecedent, b.and_op, b.or_op)
            except Undual as err:
                issues.error(err.span, undual_message("FLL", b.and_op, b.or_op), once=False)
                continue
            if not e.inputs:
                issues.error(r.span, "an engine without inputs cannot say 'always' in FLL")
                continue
            groups = _carried_hedges(r.consequents)
            reads = {(c.output, c.term) for c in chained(r.antecedent)}
            if any((k, j) in reads for g in groups[:-1] for k, j, _ in g):
                issues.error(r.span, "the rule's consequent hedges need it written as several FuzzyLite rules (FuzzyLite "
                             "applies the hedges of a rule's earlier conclusions to its later ones), and its condition "
                             "reads a term that one of them concludes: the later ones would read it (not mapped)",
                             once=False)
                continue
            if len(groups) > 1 and b.activation.kind != "general":
                issues.error(r.span, "the rule's consequent hedges cannot be written as one FuzzyLite rule (FuzzyLite "
                             "applies the hedges of a rule's earlier conclusions to its later ones) nor as several "
                             "under a non-General activation", once=False)
                continue
            weight = f" with {fmt(r.weight)}" if r.weight != 1.0 else ""
            for group in groups:
                cons = " and ".join(f"{e.outputs[k].name} is {' '.join([*h, e.outputs[k].term_names()[j]])}"
                                    for k, j, h in group)
                lines.append(f"  rule: if {_ante_fll(ante, e)[0]} then {cons}{weight}")
    issues.raise_errors()
    return "\n".join(lines) + "\n"


def export_fll(model: ir.Model, block: str | None = None) -> Translation:
    """Blocks of a checked model as FLL text (see :func:`riskdsl.interop.tsk.block_engine`).

    Raises:
        ImportError_: No such block (or several that are not one engine and none chosen), or
            something FLL cannot say.
    """
    issues = Issues()
    e = block_engine(model, block, issues, "FLL")
    which = f"Block '{e.blocks[0].name}'" if len(e.blocks) == 1 else f"Blocks {', '.join(b.name for b in e.blocks)}"
    e.notes.append(f"{which} of {model.file}, exported by `riskdsl export` (docs/interop.md).")
    for inp in e.inputs:
        if inp.binding:
            e.notes.append(f"input {inp.name} is bound to {inp.binding} in the .risk file; the engine takes its value")
    return Translation(write_fll(e, issues), tuple(issues.warnings))


__all__ += ["import_fll_text", "ImportError_", "term_fll", "TNORMS", "SNORMS", "DEFUZZIFIERS"]
