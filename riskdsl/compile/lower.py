"""Checked model -> the one lowered program every backend prints or interprets.

The semantics of the language live here and nowhere else: :func:`lower` turns a checked
:class:`~riskdsl.lang.ir.Model` into a straight-line :class:`Program` of assignments whose
right-hand sides are small trees of :class:`Op` nodes over :class:`Const` numbers and
:class:`Ref` s to earlier assignments. Membership functions, hedges, norms, activation methods,
weighted averages, Tsukamoto inverses, Mamdani outputs (:class:`Mamdani`, with the numpy
runtime :data:`NUMPY_MAMDANI`), the global risk, objectives and constraints are all spelt in the
operations of :data:`OPS`.

The backends are printers or interpreters of that program:

* :mod:`riskdsl.compile.codegen` prints it as numpy source (the generated module, and the
  in-process evaluator of :mod:`riskdsl.compile.numpy_eval`, which execs that source) and as C99;
* :mod:`riskdsl.compile.casadi_expr` interprets it into CasADi expressions, exact or smoothed.

Adding a membership kind or a norm touches :func:`membership_node` (or the norm tables) only;
adding an operation touches :data:`OPS` and one entry per printer (a test checks that every
printer spells every operation).

Some operations carry a *role* as well as a value, for the backends that need it: ``unit``
(a membership's clamp to [0, 1]), ``step`` (a vertical edge), ``spike`` (a singleton),
``fmin``/``fmax`` (fuzzy and/or), ``clamp_in``/``clip_out`` (range locks) are exact everywhere
except in CasADi's smoothed form, which rounds exactly these; ``carry`` (a value that must be
NaN where another is) is the identity wherever min/max propagate NaN (numpy, the C helpers) and
restores the NaN where they drop it (CasADi's ``fmin``/``fmax``).
"""

from __future__ import annotations

import keyword
import math
import re
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from riskdsl.lang import ir
from riskdsl.lang.errors import Span

__all__ = [
    "Bind", "Const", "Mamdani", "NUMPY_MAMDANI", "NUMPY_RUNTIME", "Node", "OPS", "Op", "Program", "Ref",
    "Section", "Slot", "eval_node", "expr_node", "fold", "grid", "hedge", "inverse_node", "lower",
    "membership_node", "refs", "runtime", "snorm", "tnorm", "where",
]

# --------------------------------------------------------------------------- nodes


@dataclass(frozen=True, slots=True)
class Const:
    """A number known when the model is compiled."""

    value: float


@dataclass(frozen=True, slots=True)
class Ref:
    """The value an earlier :class:`Bind` (or a signal or param slot) gave ``name``."""

    name: str


@dataclass(frozen=True, slots=True)
class Op:
    """``fn(*args)``; ``meta`` holds the compile-time settings of role operations."""

    fn: str
    args: tuple[Node, ...]
    meta: tuple[object, ...] = ()


Node = Const | Ref | Op


@dataclass(frozen=True, slots=True)
class OpInfo:
    """An operation: its arity (``None``: two or more) and its value, as the numpy reference
    the printers must agree with (used to fold constants at compile time)."""

    arity: int | None
    doc: str
    numpy: Callable[..., object]


def _unit(t: object) -> object:
    return np.maximum(np.minimum(t, 1.0), 0.0)


_CMP: dict[str, Callable[[object, object], object]] = {
    "<": np.less, "<=": np.less_equal, "==": np.equal, "!=": np.not_equal, ">=": np.greater_equal, ">": np.greater,
}


def eval_node(n: Node, env: Mapping[str, object]) -> object:
    """``n``'s value from the numpy reference of :data:`OPS` (``env``: name -> value)."""
    if isinstance(n, Const):
        return np.float64(n.value)
    if isinstance(n, Ref):
        return env[n.name]
    with np.errstate(all="ignore"):
        return OPS[n.fn].numpy(*(eval_node(a, env) for a in n.args), *n.meta)


#: The numpy functions printed numpy code calls (the generated module holds this text, the
#: in-process evaluator execs it) and, exec'd here, the references of the operations they spell:
#: one definition of each.
NUMPY_RUNTIME = '''
def _wtaver(num, den, default):
    # Weighted average; `default` where no rule fires. NaN strengths compare False and stay NaN.
    num, den = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    y = num / den
    idle = den == 0.0
    if idle.any():
        y = np.array(y, copy=True)
        y[idle] = default
    return y


def _min(*xs):
    # np.minimum folded left; one call however many arguments (Python's parenthesis limit).
    out = xs[0]
    for x in xs[1:]:
        out = np.minimum(out, x)
    return out


def _max(*xs):
    out = xs[0]
    for x in xs[1:]:
        out = np.maximum(out, x)
    return out


def _fill(y, den, default):
    # `default` where y has no value though the degrees (den) are numbers; NaN where one is NaN.
    y, den = np.asarray(y, dtype=float), np.asarray(den, dtype=float)
    return np.where(np.isnan(den), den, np.where(np.isnan(y), default, y))


def _time_mean(x):
    # (1/T) * integral over uniform samples of the last axis, trapezoidal; a constant (a param,
    # a number) is its own mean.
    x = np.asarray(x, dtype=float)
    if x.ndim == 0:
        return x
    n = x.shape[-1]
    if n == 1:
        return x[..., 0]
    return (x.sum(axis=-1) - 0.5 * (x[..., 0] + x[..., -1])) / (n - 1)


def _time_max(x):
    x = np.asarray(x, dtype=float)
    return x if x.ndim == 0 else np.max(x, axis=-1)


def _time_min(x):
    x = np.asarray(x, dtype=float)
    return x if x.ndim == 0 else np.min(x, axis=-1)
'''


@dataclass(frozen=True, slots=True)
class Mamdani:
    """What a Mamdani output computes from its rules' degrees ``d_r`` (the node's arguments).

    The output's fuzzy set on FuzzyLite's grid (the midpoints of ``resolution`` equal cells of
    ``[lo, hi]``: :data:`NUMPY_MAMDANI`'s ``_grid``) starts at 0; each rule ``r`` in order
    updates it, ``acc = aggregation(acc, implication(d_r, T_r(y)))``, where ``T_r`` is the
    rule's term tabulated on the grid: ``tables[r] = (i0, values)`` holds ``T_r`` on
    ``ys[i0:i0 + len(values)]``, and ``T_r`` is exactly 0 elsewhere, where no t-norm/s-norm
    pair changes ``acc``. ``implication`` and ``aggregation`` are nodes over
    ``Ref("$d")``/``Ref("$t")`` and ``Ref("$acc")``/``Ref("$c")``. ``method`` defuzzifies the
    set; the value is NaN where it is all 0.
    """

    method: str
    lo: float
    hi: float
    resolution: int
    tables: tuple[tuple[int, tuple[float, ...]], ...]
    implication: Node
    aggregation: Node
    sparse: bool = True  # degrees lie in [0, 1]: a rule of degree 0 changes nothing (C skips it)


#: The numpy definition of FuzzyLite's integration grid, of the integral defuzzifiers and of a
#: Mamdani output (the reference of the ``mamdani`` operation): the numpy printer emits this text
#: into the generated module and the in-process evaluator execs it, so there is one of each.
NUMPY_MAMDANI = '''
def _grid(lo, hi, n):
    # FuzzyLite's integration grid: the midpoints of n equal cells of the output's range.
    return lo + (np.arange(n) + 0.5) * ((hi - lo) / n)


def _defuzzify(method, mu, ys):
    # FuzzyLite's integral defuzzifiers of fuzzy sets mu (rows) sampled at ys; NaN where a set is
    # all 0 (or NaN anywhere).
    total = mu.sum(axis=-1)
    if method == "centroid":
        return (mu * ys).sum(axis=-1) / total
    if method == "bisector":  # the cumulative sum normalised by its last value, as FuzzyLite
        c = np.cumsum(mu, axis=-1)
        a = np.abs(c / c[..., -1:] - 0.5)
        best = a == a.min(axis=-1, keepdims=True)
        return np.where(np.isnan(total), np.nan, (best * ys).sum(axis=-1) / best.sum(axis=-1))
    top = mu.max(axis=-1, keepdims=True)
    at = (mu > 0.0) & (mu == top)
    count = at.sum(axis=-1)
    if method == "mom":
        out = (at * ys).sum(axis=-1) / count
    elif method == "som":
        out = ys[np.argmax(at, axis=-1)]
    else:  # lom
        out = ys[len(ys) - 1 - np.argmax(at[..., ::-1], axis=-1)]
    return np.where((count == 0) | np.isnan(top[..., 0]), np.nan, out)


def _mamdani(degrees, method, ys, tables, impl, agg, scratch):
    # The rules' cuts of their terms (impl, into a buffer) joined (agg, in place) on the grid,
    # then defuzzified, a few rows at a time: the buffers (and impl's and agg's `scratch` ones)
    # stay small enough for the cache, where whole-batch temporaries would each be a fresh
    # allocation of megabytes.
    d = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in degrees))
    shape, flat = d[0].shape, [x.reshape(-1) for x in d]
    n = flat[0].size
    out = np.empty(n)
    rows = max(1, (1 << 16) // len(ys))
    acc, cut = np.empty((min(rows, n), len(ys))), np.empty((min(rows, n), len(ys)))
    buffers = np.empty((scratch, min(rows, n), len(ys)))
    with np.errstate(all="ignore"):
        for s in range(0, n, rows):
            e = min(n, s + rows)
            a = acc[:e - s]
            a.fill(0.0)
            for x, (i0, t) in zip(flat, tables):
                if t.size:
                    part = a[:, i0:i0 + t.size]
                    c = cut[:e - s, :t.size]
                    b = buffers[:, :e - s, :t.size]
                    impl(x[s:e, None], t, c, b)
                    agg(part, c, part, b)
            out[s:e] = _defuzzify(method, a, ys)
    return out.reshape(shape)


def _minmax_centroid(degrees, ys, tables):
    # The centroid of max_r min(d_r, T_r(y)) on the grid ys, without building the set: with the
    # rules sorted by degree, d(1) >= ... >= d(R) >= d(R+1) = 0, the set above a level l in
    # (d(k+1), d(k)] is where the envelope E_k = max(T(1), ..., T(k)) exceeds l, so
    #   sum_i mu_i = sum_k G_k(d(k)) - G_k(d(k+1)),  G_k(l) = sum_i min(E_k(i), l),
    # and likewise with y_i mu_i; G is read off the envelope's sorted values and prefix sums
    # (one table per subset of rules). Same sums as the grid, added in another order.
    d = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in degrees))
    shape = d[0].shape
    dd = np.stack([x.reshape(-1) for x in d], axis=1)
    n, rules = dd.shape
    res = len(ys)
    if n < 16 << rules:  # building the 2^rules tables costs more than a few points on the grid
        return _mamdani(degrees, "centroid", ys, tables, lambda d, t, out, s: np.minimum(d, t, out=out),
                        lambda a, c, out, s: np.maximum(a, c, out=out), 0)
    terms = np.zeros((rules, res))
    for r, (i0, t) in enumerate(tables):
        terms[r, i0:i0 + t.size] = t
    env = np.zeros((1 << rules, res))
    for mask in range(1, 1 << rules):
        low = (mask & -mask).bit_length() - 1
        env[mask] = np.maximum(env[mask & (mask - 1)], terms[low])
    order = np.argsort(env, axis=1, kind="stable")
    e = np.take_along_axis(env, order, axis=1)
    y = ys[order]
    zero = np.zeros((1 << rules, 1))
    p0 = np.concatenate([zero, np.cumsum(e, axis=1)], axis=1)
    p1 = np.concatenate([zero, np.cumsum(e * y, axis=1)], axis=1)
    cy = np.concatenate([zero, np.cumsum(y, axis=1)], axis=1)
    with np.errstate(all="ignore"):
        rank = np.argsort(-dd, axis=1, kind="stable")
        hi = np.take_along_axis(dd, rank, axis=1)
        lo = np.concatenate([hi[:, 1:], np.zeros((n, 1))], axis=1)
        subset = np.cumsum(1 << rank, axis=1)
        s0 = np.zeros(n)
        s1 = np.zeros(n)
        for mask in np.unique(subset):
            rows, k = np.nonzero(subset == mask)
            for level, sign in ((hi[rows, k], 1.0), (lo[rows, k], -1.0)):
                j = np.searchsorted(e[mask], level, side="right")
                g0 = p0[mask, j] + level * (res - j)
                g1 = p1[mask, j] + level * (cy[mask, -1] - cy[mask, j])
                s0[rows] += sign * g0  # a row meets each subset once (one more rule each step)
                s1[rows] += sign * g1
        out = s1 / s0
        out[np.isnan(dd).any(axis=1)] = np.nan
    return out.reshape(shape)
'''
_RUNTIME: dict[str, Any] = {"np": np}
exec(NUMPY_RUNTIME + NUMPY_MAMDANI, _RUNTIME)  # noqa: S102 - the constants above


def runtime() -> dict[str, Any]:
    """A fresh namespace holding numpy and :data:`NUMPY_RUNTIME`'s and :data:`NUMPY_MAMDANI`'s
    functions: what printed numpy code reads besides its arguments."""
    return dict(_RUNTIME)


def grid(lo: float, hi: float, n: int) -> np.ndarray:
    """FuzzyLite's integration grid of ``[lo, hi]``: the midpoints of ``n`` equal cells."""
    return _RUNTIME["_grid"](lo, hi, n)  # type: ignore[operator,no-any-return]


def _mamdani_reference(m: Mamdani, degrees: tuple[object, ...]) -> object:
    tables = [(i0, np.asarray(t, dtype=float)) for i0, t in m.tables]
    return _RUNTIME["_mamdani"](  # type: ignore[operator]
        degrees, m.method, grid(m.lo, m.hi, m.resolution), tables,
        lambda d, t, out, s: np.copyto(out, eval_node(m.implication, {"$d": d, "$t": t})),
        lambda acc, c, out, s: np.copyto(out, eval_node(m.aggregation, {"$acc": acc, "$c": c})), 0)


#: Every operation of the lowered program. ``meta`` entries are listed in the doc.
OPS: dict[str, OpInfo] = {
    "add": OpInfo(2, "a + b", np.add),
    "sub": OpInfo(2, "a - b", np.subtract),
    "mul": OpInfo(2, "a * b", np.multiply),
    "div": OpInfo(2, "a / b (IEEE: x/0 is +-inf or NaN)", np.divide),
    "pow": OpInfo(2, "a ^ b (IEEE pow)", np.power),
    "neg": OpInfo(1, "-a", np.negative),
    "sq": OpInfo(1, "a * a", np.square),
    "abs": OpInfo(1, "|a|", np.abs),
    "sqrt": OpInfo(1, "sqrt(a)", np.sqrt),
    "exp": OpInfo(1, "e^a", np.exp),
    "log": OpInfo(1, "ln(a)", np.log),
    "min": OpInfo(None, "minimum, left to right; NaN in any argument gives NaN", lambda *a: _RUNTIME["_min"](*a)),
    "max": OpInfo(None, "maximum, left to right; NaN in any argument gives NaN", lambda *a: _RUNTIME["_max"](*a)),
    "pmin": OpInfo(2, "minimum of two values that are NaN together or not at all", np.minimum),
    "unit": OpInfo(1, "a membership's ramp clamped to [0, 1] (role: smoothed)", _unit),
    "step": OpInfo(1, "vertical edge: 1 where x >= edge (up) or x <= edge, else 0; NaN where x is "
                      "NaN; meta (edge, up, lo, hi, scale) (role: smoothed)",
                   lambda x, edge, up, lo, hi, scale: ((x >= edge) if up else (x <= edge)) + 0.0 * x),
    "spike": OpInfo(1, "singleton: 1 where x == v else 0; NaN where x is NaN; meta (v, scale) (role: smoothed)",
                    lambda x, v, scale: (x == v) + 0.0 * x),
    "fmin": OpInfo(2, "fuzzy and = min (role: smoothed)", np.minimum),
    "fmax": OpInfo(2, "fuzzy or = max (role: smoothed)", np.maximum),
    "clamp_in": OpInfo(1, "an input's range lock: min(max(x, lo), hi); meta (lo, hi, scale, can_bind) "
                          "(role: smoothed where it can bind)",
                       lambda x, lo, hi, scale, can_bind: np.minimum(np.maximum(x, lo), hi)),
    "clip_out": OpInfo(1, "an output's range lock: max(min(y, hi), lo); meta (lo, hi, can_bind) "
                          "(role: smoothed where it can bind)",
                       lambda y, lo, hi, can_bind: np.maximum(np.minimum(y, hi), lo)),
    "wtaver": OpInfo(2, "num / den, or meta (default,) where den == 0 (no rule fired); NaN den stays NaN",
                     lambda *a: _RUNTIME["_wtaver"](*a)),
    "carry": OpInfo(2, "a, NaN where b is NaN (identity where min/max propagate NaN)", lambda a, b: a + 0.0 * b),
    "cos": OpInfo(1, "cos(a)", np.cos),
    "log10": OpInfo(1, "log10(a)", np.log10),
    "sin": OpInfo(1, "sin(a)", np.sin),
    "tan": OpInfo(1, "tan(a)", np.tan),
    "asin": OpInfo(1, "asin(a)", np.arcsin),
    "acos": OpInfo(1, "acos(a)", np.arccos),
    "atan": OpInfo(1, "atan(a)", np.arctan),
    "sinh": OpInfo(1, "sinh(a)", np.sinh),
    "cosh": OpInfo(1, "cosh(a)", np.cosh),
    "tanh": OpInfo(1, "tanh(a)", np.tanh),
    "floor": OpInfo(1, "floor(a)", np.floor),
    "ceil": OpInfo(1, "ceil(a)", np.ceil),
    "atan2": OpInfo(2, "atan2(a, b): the angle of (b, a)", np.arctan2),
    "fmod": OpInfo(2, "fmod(a, b): a - b trunc(a / b), the sign of a (C's fmod)", np.fmod),
    "select": OpInfo(4, "x where `a CMP b` holds else y; meta (CMP,), CMP one of < <= == != >= > (IEEE: a "
                        "comparison with NaN is false, but != is true)", lambda a, b, x, y, cmp: np.where(_CMP[cmp](a, b), x, y)),
    "ifzero": OpInfo(2, "meta (value,) where b == 0, else a; NaN where b is NaN", lambda a, b, v: np.where(b == 0.0, v, a)),
    "fill": OpInfo(2, "NaN where b is NaN, else meta (value,) where a is NaN, else a (an output's default "
                      "where its defuzzifier has no value though the rules' degrees are numbers)",
                   lambda *a: _RUNTIME["_fill"](*a)),
    "mamdani": OpInfo(None, "a Mamdani output from its rules' degrees (see :class:`Mamdani`); meta (Mamdani,)",
                      lambda *a: _mamdani_reference(a[-1], a[:-1])),
    "time_mean": OpInfo(1, "trapezoidal mean over the last axis (time), eq. (5)", lambda x: _RUNTIME["_time_mean"](x)),
    "time_max": OpInfo(1, "maximum over the last axis (time)", lambda x: _RUNTIME["_time_max"](x)),
    "time_min": OpInfo(1, "minimum over the last axis (time)", lambda x: _RUNTIME["_time_min"](x)),
}

#: Operations a constant argument list must not fold (their value depends on the time axis).
_NO_FOLD = frozenset({"time_mean", "time_max", "time_min", "mamdani"})


def fold(fn: str, args: tuple[Node, ...], meta: tuple[object, ...] = ()) -> Node:
    """``Op(fn, args, meta)``, or its value when every argument is a constant (computed with the
    numpy reference of :data:`OPS`, in float64, so every backend sees the same number)."""
    if fn not in _NO_FOLD and all(isinstance(a, Const) for a in args):
        with np.errstate(all="ignore"):
            v = OPS[fn].numpy(*(np.float64(a.value) for a in args), *meta)  # type: ignore[union-attr]
        return Const(float(np.asarray(v, dtype=float)))
    return Op(fn, args, meta)


def refold(n: Node) -> Node:
    """``n`` with every subtree of constants folded (nodes built with ``Op`` rather than
    :func:`fold`, as memberships and inverses are, may hold some once a degree is a constant):
    no printer meets an operation on numbers (Python's ``1.0 / 0.0`` raises)."""
    if not isinstance(n, Op):
        return n
    args = tuple(refold(a) for a in n.args)
    return fold(n.fn, args, n.meta) if args != n.args or all(isinstance(a, Const) for a in args) else n


def refs(n: Node) -> Iterator[str]:
    """The names ``n`` reads."""
    if isinstance(n, Ref):
        yield n.name
    elif isinstance(n, Op):
        for a in n.args:
            yield from refs(a)


# --------------------------------------------------------------------------- program


@dataclass(frozen=True, slots=True)
class Bind:
    """``target = node``: ``def`` defines a value; ``acc`` starts an accumulator and ``set``
    updates it (C declares the first mutable). (The C printer marks what nothing reads as
    used: explanations read every value, so the program computes values no output needs.)"""

    kind: Literal["def", "acc", "set"]
    target: str
    node: Node
    comment: str


@dataclass(frozen=True, slots=True)
class Section:
    """The assignments of one step, headed by a comment naming the step and its source."""

    comment: str
    binds: tuple[Bind, ...]


@dataclass(frozen=True, slots=True)
class Slot:
    """A named value of the model as the program sees it: ``key`` is the model's name for it,
    ``ident`` the program's identifier (valid in C and Python), ``index`` its position."""

    key: str
    ident: str
    index: int
    comment: str


@dataclass(frozen=True, slots=True)
class ParamSlot:
    key: str
    ident: str
    index: int
    default: float
    lo: float
    hi: float
    comment: str


@dataclass(frozen=True, slots=True)
class Reduced:
    """A per-trajectory value (the objective, a constraint's violation or margin): a node whose
    ``time_*`` operations reduce per-sample values over the samples of one trajectory."""

    name: str
    node: Node
    comment: str


@dataclass(frozen=True, slots=True)
class Program:
    """A model lowered once, for every backend.

    Attributes:
        source: The model's root file.
        signals: Input slots, in the model's signal order.
        params: Param slots, in declaration order.
        outputs: Output slots, in the model's output order.
        sections: The straight-line program, one section per step.
        keyed: Every value a caller may read by key (signals, params, inputs and their raw
            bindings, memberships, rule strengths, lets, outputs): what
            ``Evaluator.environment`` returns. Keys of the lowering's own are documented in
            :func:`lower`.
        objective: The objective, if declared.
        violations: Each constraint's violation, in declaration order.
        margins: Each constraint's signed margin, in declaration order.
        units: Unit of each signal and output that has one.
    """

    source: str
    signals: tuple[Slot, ...]
    params: tuple[ParamSlot, ...]
    outputs: tuple[Slot, ...]
    sections: tuple[Section, ...]
    keyed: tuple[tuple[str, Ref | Const], ...]
    objective: Reduced | None
    violations: tuple[Reduced, ...]
    margins: tuple[Reduced, ...]
    units: tuple[tuple[str, str], ...]


def where(span: Span) -> str:
    return f"{span.file}:{span.line}"


_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int long "
    "register restrict return short signed sizeof static struct switch typedef union unsigned void volatile "
    "while _Bool _Complex _Imaginary".split())
# Names the printers' own code uses (the numpy module's imports and helpers, C's math.h).
_TAKEN = frozenset("np math difflib Any Mapping annotations shape given named values param_values signals params "
                   "E P S out agg p s n i exp log pow sqrt fabs".split())


class Namer:
    """Unique identifiers, valid in C and in Python, for keys and temporaries."""

    def __init__(self) -> None:
        self.used: set[str] = set(_TAKEN)

    def __call__(self, hint: str) -> str:
        base = re.sub(r"\W+", "_", hint, flags=re.ASCII).strip("_") or "t"
        if base[0].isdigit():
            base = f"t_{base}"
        name, i = base, 2
        while name in self.used or keyword.iskeyword(name) or name in _C_KEYWORDS or name.startswith("rd_"):
            name, i = f"{base}_{i}", i + 1
        self.used.add(name)
        return name


# --------------------------------------------------------------------------- text for comments


def input_label(key: str) -> str:
    """``level:likelihood`` / ``collision.d`` -> ``likelihood`` / ``d``."""
    return re.split(r"[.:]", key, maxsplit=1)[-1]


def ante_text(a: ir.Antecedent, step: ir.FisStep) -> str:
    if isinstance(a, ir.IsIdx | ir.IsOut):
        var = step.inputs[a.input] if isinstance(a, ir.IsIdx) else step.outputs[a.output]
        hedges = "".join(f"{h} " for h in a.hedges)
        return f"{input_label(var.key)} is {'not ' * a.negated}{hedges}{var.terms[a.term].ident.name}"
    if isinstance(a, ir.Always):
        return "always"
    if isinstance(a, ir.NotA):
        return f"not ({ante_text(a.arg, step)})"
    if isinstance(a, ir.AndA):
        return f"({ante_text(a.left, step)} and {ante_text(a.right, step)})"
    if isinstance(a, ir.OrA):
        return f"({ante_text(a.left, step)} or {ante_text(a.right, step)})"
    raise TypeError(a)


def expr_text(e: ir.Expr) -> str:
    if isinstance(e, ir.Num):
        return f"{e.value:g}"
    if isinstance(e, ir.Var):
        return input_label(e.key) if e.kind == "input" else e.key
    if isinstance(e, ir.Neg):
        return f"-{expr_text(e.arg)}"
    if isinstance(e, ir.BinOp):
        return f"({expr_text(e.left)} {e.op} {expr_text(e.right)})"
    if isinstance(e, ir.Call):
        return f"{e.fn}({', '.join(expr_text(a) for a in e.args)})"
    raise TypeError(e)


# --------------------------------------------------------------------------- expressions

_BINOPS = {"+": "add", "-": "sub", "*": "mul", "/": "div", "^": "pow"}


def expr_node(e: ir.Expr, ref: Callable[[str], Node]) -> Node:
    """A checked expression as a node; ``ref`` maps a model key to the node that holds it."""
    if isinstance(e, ir.Num):
        return Const(float(e.value))
    if isinstance(e, ir.Var):
        return ref(e.key)
    if isinstance(e, ir.Neg):
        return fold("neg", (expr_node(e.arg, ref),))
    if isinstance(e, ir.BinOp):
        return fold(_BINOPS[e.op], (expr_node(e.left, ref), expr_node(e.right, ref)))
    if isinstance(e, ir.Call):
        args = tuple(expr_node(a, ref) for a in e.args)
        if e.fn == "clip":
            return fold("min", (fold("max", (args[0], args[1])), args[2]))
        if e.fn in ("min", "max") and len(args) == 1:
            return args[0]
        if e.fn in _COMPARE:
            return _compare(e.fn, *args)
        return fold(e.fn, args)
    raise TypeError(f"unresolved expression {e!r}")  # the checker resolves every name


_COMPARE = {"lt": "<", "le": "<=", "gt": ">", "ge": ">=", "eq": "==", "neq": "!="}


def _compare(fn: str, a: Node, b: Node) -> Node:
    """``lt(a, b)`` ... ``neq(a, b)``: 1 where the comparison holds, 0 where it does not, NaN
    where a side is NaN (an IEEE comparison would give 0 or 1 there and hide the NaN). Only
    ordered comparisons are selected on: a pair holding none of <, ==, > is unordered (NaN)."""
    one, zero, nan = Const(1.0), Const(0.0), Const(math.nan)
    if fn in ("eq", "neq"):
        yes, no = (one, zero) if fn == "eq" else (zero, one)
        return _sel(a, "==", b, yes, _sel(a, "<", b, no, _sel(a, ">", b, no, nan)))
    inverse = {"<": ">=", "<=": ">", ">": "<=", ">=": "<"}[_COMPARE[fn]]
    return _sel(a, _COMPARE[fn], b, one, _sel(a, inverse, b, zero, nan))


# --------------------------------------------------------------------------- memberships


def _rise(x: Node, a: float, b: float, edge: tuple[float, float, float]) -> Node:
    """The rising side of a trapezoid, unclamped (a step where a == b). Ramps divide by their
    span: ``(b - a) / (b - a)`` is exactly 1 at the vertex, where multiplying by the reciprocal
    gives 1 - 2^-53 for about one span in seven."""
    if a == b:
        return Op("step", (x,), (b, True, *edge))
    return Op("div", (Op("sub", (x, Const(a))), Const(b - a)))


def _fall(x: Node, c: float, d: float, edge: tuple[float, float, float]) -> Node:
    if c == d:
        return Op("step", (x,), (c, False, *edge))
    return Op("div", (Op("sub", (Const(d), x)), Const(d - c)))


def _sel(a: Node, cmp: str, b: Node, x: Node, y: Node) -> Node:
    return fold("select", (a, Const(b) if isinstance(b, float) else b, x, y), (cmp,))  # type: ignore[arg-type]


def _gaussian(x: Node, m: float, s: float) -> Node:
    return Op("exp", (Op("div", (Op("neg", (Op("sq", (Op("sub", (x, Const(m))),)),)), Const(2.0 * s * s))),))


def _sigmoid(x: Node, slope: float, center: float) -> Node:
    z = Op("mul", (Const(-slope), Op("sub", (x, Const(center)))))
    return Op("div", (Const(1.0), Op("add", (Const(1.0), Op("exp", (z,))))))


def _s_curve(x: Node, s: float, e: float, rising: bool) -> Node:
    """FuzzyLite's SShape (``rising``) and ZShape: two parabolas meeting at the midpoint."""
    span, mid = e - s, 0.5 * (s + e)
    low = Op("mul", (Const(2.0), Op("sq", (Op("div", (Op("sub", (x, Const(s))), Const(span))),))))
    high = Op("mul", (Const(2.0), Op("sq", (Op("div", (Op("sub", (x, Const(e))), Const(span))),))))
    if rising:  # 0 | 2((x-s)/span)^2 up to the midpoint (inclusive) | 1 - 2((x-e)/span)^2 | 1
        inner = _sel(x, "<", Const(e), Op("sub", (Const(1.0), high)), Const(1.0))
        return _sel(x, "<=", Const(s), Const(0.0), _sel(x, "<=", Const(mid), low, inner))
    inner = _sel(x, "<", Const(e), high, Const(0.0))
    return _sel(x, "<=", Const(s), Const(1.0), _sel(x, "<", Const(mid), Op("sub", (Const(1.0), low)), inner))


def _root(r: float, c: float, x: Node) -> Node:
    """FuzzyLite's ``sqrt(r^2 - (x - c)^2)`` (its value, to the bit), but 0 where rounding takes
    the difference below 0 at the circle's ends (semiellipse(-0.61, 1.158) was NaN at 1.158:
    -1.1e-16). Where it rounds above 0 instead, the end is ~1e-8, as in FuzzyLite (sqrt of the
    rounding error): exactly 0 only strictly outside. NaN where x is."""
    return Op("sqrt", (Op("max", (Const(0.0), Op("sub", (Const(r * r), Op("sq", (Op("sub", (x, Const(c))),)))))),))


def _nan_of(node: Node, x: Node) -> Node:
    """``node`` made NaN where ``x`` is: a select (np.where, ?:) forgets that x was NaN."""
    return Op("add", (node, Op("mul", (Const(0.0), x))))


def membership_node(kind: str, p: tuple[float, ...], x: Node, lo: float = -math.inf, hi: float = math.inf,
                    scale: float = 1.0, height: float = 1.0) -> Node:
    """The membership degree of ``x`` in ``kind(p) height H``: the definition of every term kind
    (FuzzyLite's formulas, operation for operation, for the kinds it shares).

    ``lo``/``hi`` are the range ``x`` is clamped to and ``scale`` [x's units] its narrowest ramp
    (:func:`input_scale`): only the smoothed CasADi form reads them.
    """
    node = _shape(kind, p, x, lo, hi, scale)
    return node if height == 1.0 else Op("mul", (Const(height), node))


def _shape(kind: str, p: tuple[float, ...], x: Node, lo: float, hi: float, scale: float) -> Node:
    edge = (lo, hi, scale)
    if kind in ("trap", "tri"):
        a, b, c, d = p if kind == "trap" else (p[0], p[1], p[1], p[2])
        return Op("unit", (Op("pmin", (_rise(x, a, b, edge), _fall(x, c, d, edge))),))
    if kind == "rect":
        return _shape("trap", (p[0], p[0], p[1], p[1]), x, lo, hi, scale)
    if kind == "lshoulder":
        c, d = p
        return _fall(x, c, d, edge) if c == d else Op("unit", (_fall(x, c, d, edge),))
    if kind == "rshoulder":
        a, b = p
        return _rise(x, a, b, edge) if a == b else Op("unit", (_rise(x, a, b, edge),))
    if kind == "ramp":  # FuzzyLite's Ramp: a shoulder either way (start == end is rejected)
        s, e = p
        return _shape("rshoulder", (s, e), x, lo, hi, scale) if s < e else _shape("lshoulder", (e, s), x, lo, hi, scale)
    if kind == "gauss":
        return _gaussian(x, p[0], p[1])
    if kind == "gauss2":  # FuzzyLite's GaussianProduct: 1 between the means
        m1, s1, m2, s2 = p
        left = _sel(x, "<", Const(m1), _gaussian(x, m1, s1), Const(1.0))
        right = _sel(x, ">", Const(m2), _gaussian(x, m2, s2), Const(1.0))
        return _nan_of(Op("mul", (left, right)), x)
    if kind == "gbell":
        a, b, c = p
        core = Op("pow", (Op("abs", (Op("div", (Op("sub", (x, Const(c))), Const(a))),)), Const(2.0 * b)))
        return Op("div", (Const(1.0), Op("add", (Const(1.0), core))))
    if kind == "sigmoid":
        return _sigmoid(x, p[0], p[1])
    if kind in ("sigdiff", "sigprod"):  # FuzzyLite's (left, rising, falling, right)
        left, rising, falling, right = p
        a, b = _sigmoid(x, rising, left), _sigmoid(x, falling, right)
        return Op("abs", (Op("sub", (a, b)),)) if kind == "sigdiff" else Op("mul", (a, b))
    if kind == "singleton":
        return Op("spike", (x,), (p[0], scale))
    if kind in ("sshape", "zshape"):
        return _nan_of(_s_curve(x, p[0], p[1], kind == "sshape"), x)
    if kind == "pishape":
        a, b, c, d = p
        return _nan_of(Op("mul", (_s_curve(x, a, b, True), _s_curve(x, c, d, False))), x)
    if kind == "cosine":
        c, w = p
        wave = Op("mul", (Const(0.5), Op("add", (Const(1.0), Op("cos", (
            Op("mul", (Const(2.0 / w * math.pi), Op("sub", (x, Const(c))))),))))))
        return _nan_of(_sel(x, ">=", Const(c - 0.5 * w), _sel(x, "<=", Const(c + 0.5 * w), wave, Const(0.0)),
                            Const(0.0)), x)
    if kind == "spike":
        c, w = p
        return Op("exp", (Op("neg", (Op("abs", (Op("mul", (Const(10.0 / w), Op("sub", (x, Const(c))))),)),)),))
    if kind == "concave":
        i, e = p
        if i < e:
            v = Op("div", (Const(e - i), Op("sub", (Const(2.0 * e - i), x))))
            return _nan_of(_sel(x, "<", Const(e), v, Const(1.0)), x)
        v = Op("div", (Const(i - e), Op("add", (Const(i - 2.0 * e), x))))
        return _nan_of(_sel(x, ">", Const(e), v, Const(1.0)), x)
    if kind == "arc":  # a quarter circle centred on (end, 0) (FuzzyLite computes the centre as s + r)
        s, e = p
        r = e - s
        c = s + r
        circle = Op("div", (_root(r, c, x), Const(abs(r))))
        if s < e:
            v = _sel(x, ">=", Const(s), _sel(x, "<=", Const(c), circle, Const(1.0)), Const(0.0))
        else:
            v = _sel(x, "<=", Const(s), _sel(x, ">=", Const(c), circle, Const(1.0)), Const(0.0))
        return _nan_of(v, x)
    if kind == "semiellipse":
        s, e = min(p), max(p)
        r = (e - s) / 2.0
        c = s + r
        half = Op("div", (_root(r, c, x), Const(r)))
        return _nan_of(_sel(x, ">=", Const(s), _sel(x, "<=", Const(e), half, Const(0.0)), Const(0.0)), x)
    if kind == "binary":
        start, direction = p
        return Op("step", (x,), (start, direction > 0, lo, hi, scale))
    if kind == "discrete":  # numpy.interp's formula, constant beyond the ends
        xs, ys = p[0::2], p[1::2]
        v: Node = Const(ys[-1])
        for j in range(len(xs) - 2, -1, -1):
            slope = (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j])
            seg = Op("add", (Op("mul", (Const(slope), Op("sub", (x, Const(xs[j]))))), Const(ys[j])))
            v = _sel(x, "<", Const(xs[j + 1]), seg, v)
        return _nan_of(_sel(x, "<", Const(xs[0]), Const(ys[0]), v), x)
    raise ValueError(f"unknown membership function {kind!r}")  # the checker rejects these first


def inverse_node(kind: str, p: tuple[float, ...], y: Node, height: float = 1.0) -> Node:
    """The value ``z`` whose degree in the monotone term ``kind(p) height H`` is ``y``: a
    Tsukamoto rule's output (FuzzyLite's ``tsukamoto()``; not clipped, inf at degree 0 for
    sigmoid and concave)."""
    h = Const(height)
    if kind == "ramp":
        s, e = p
        return Op("add", (Const(s), Op("div", (Op("mul", (Const(e - s), y)), h))))
    if kind == "sigmoid":
        slope, center = p
        return Op("add", (Const(center), Op("div", (Op("log", (Op("sub", (Op("div", (h, y)), Const(1.0))),)),
                                                     Const(-slope)))))
    if kind in ("sshape", "zshape"):
        s, e = p
        lo_part = Op("mul", (Const(e - s), Op("sqrt", (Op("div", (y, Const(2.0 * height))),))))
        hi_part = Op("mul", (Const(e - s), Op("sqrt", (Op("div", (Op("sub", (h, y)), Const(2.0 * height))),))))
        if kind == "sshape":
            return _sel(y, "<=", Const(height / 2.0), Op("add", (Const(s), lo_part)), Op("sub", (Const(e), hi_part)))
        return _sel(y, "<=", Const(height / 2.0), Op("sub", (Const(e), lo_part)), Op("add", (Const(s), hi_part)))
    if kind == "concave":
        i, e = p
        return Op("add", (Op("div", (Op("mul", (h, Const(i - e))), y)), Const(2.0 * e - i)))
    if kind == "arc":
        s, e = p
        r = e - s
        c = s + r
        root = Op("sqrt", (Op("sub", (Const(r * r), Op("sq", (Op("div", (Op("mul", (y, Const(r))), h)),)))),))
        return Op("add", (Const(c), Op("mul", (Const(-1.0 if s < e else 1.0), root))))
    raise ValueError(f"membership function {kind!r} has no inverse")  # the checker rejects these first


def tnorm(name: str, a: Node, b: Node) -> Node:
    """FuzzyLite's t-norms (``a``, ``b`` are names or numbers: several read them twice)."""
    if name == "min":
        return fold("fmin", (a, b))
    if name == "prod":
        return fold("mul", (a, b))
    if name == "bounded":
        return fold("max", (Const(0.0), fold("sub", (fold("add", (a, b)), Const(1.0)))))
    if name == "drastic":
        return fold("select", (fold("max", (a, b)), Const(1.0), fold("min", (a, b)), Const(0.0)), ("==",))
    ab = fold("mul", (a, b))
    if name == "einstein":
        return fold("div", (ab, fold("sub", (Const(2.0), fold("sub", (fold("add", (a, b)), ab))))))
    if name == "hamacher":
        s = fold("add", (a, b))
        return fold("select", (s, Const(0.0), fold("div", (ab, fold("sub", (s, ab)))), Const(0.0)), ("!=",))
    if name == "nilpotent":
        return fold("select", (fold("add", (a, b)), Const(1.0), fold("min", (a, b)), Const(0.0)), (">",))
    raise ValueError(f"unknown t-norm {name!r}")  # the checker rejects these first


def snorm(name: str, a: Node, b: Node) -> Node:
    """FuzzyLite's s-norms (``a``, ``b`` are names or numbers: several read them twice)."""
    if name == "max":
        return fold("fmax", (a, b))
    if name == "probor":
        return fold("sub", (fold("add", (a, b)), fold("mul", (a, b))))
    if name == "bounded":
        return fold("min", (Const(1.0), fold("add", (a, b))))
    if name == "drastic":
        return fold("select", (fold("min", (a, b)), Const(0.0), fold("max", (a, b)), Const(1.0)), ("==",))
    if name == "einstein":
        return fold("div", (fold("add", (a, b)), fold("add", (Const(1.0), fold("mul", (a, b))))))
    if name == "hamacher":
        ab = fold("mul", (a, b))
        v = fold("div", (fold("sub", (fold("add", (a, b)), fold("mul", (Const(2.0), ab)))), fold("sub", (Const(1.0), ab))))
        return fold("select", (ab, Const(1.0), v, Const(1.0)), ("!=",))
    if name == "nilpotent":
        return fold("select", (fold("add", (a, b)), Const(1.0), fold("max", (a, b)), Const(1.0)), ("<",))
    if name == "normalized":
        s = fold("add", (a, b))
        return fold("div", (s, fold("max", (Const(1.0), s))))
    if name == "sum":
        return fold("add", (a, b))
    raise ValueError(f"unknown s-norm {name!r}")  # the checker rejects these first


def hedge(name: str, m: Node) -> Node:
    """FuzzyLite's hedges of a degree ``m`` (a name or a number: some read it twice)."""
    if name == "not":
        return fold("sub", (Const(1.0), m))
    if name == "very":
        return fold("sq", (m,))
    if name == "somewhat":
        return fold("sqrt", (m,))
    if name == "extremely":
        lo = fold("mul", (Const(2.0), fold("sq", (m,))))
        hi = fold("sub", (Const(1.0), fold("mul", (Const(2.0), fold("sq", (fold("sub", (Const(1.0), m)),))))))
        return fold("select", (m, Const(0.5), lo, hi), ("<=",))
    if name == "seldom":
        lo = fold("sqrt", (fold("mul", (Const(0.5), m)),))
        hi = fold("sub", (Const(1.0), fold("sqrt", (fold("mul", (Const(0.5), fold("sub", (Const(1.0), m)))),))))
        return fold("select", (m, Const(0.5), lo, hi), ("<=",))
    raise ValueError(f"unknown hedge {name!r}")  # the checker rejects these first


def input_scale(inp: ir.FisInput) -> float:
    """The narrowest ramp of the input's terms [input units] (the range if none has one): the
    smoothed form rounds the input's clamp, vertical edges and singletons over ``w`` times this,
    so smoothing never blurs a term more than its own ramps are rounded."""
    widths = [inp.hi - inp.lo]
    for t in inp.terms:
        k, p = t.mf.kind, t.mf.params
        if k == "trap":
            widths += [p[1] - p[0], p[3] - p[2]]
        elif k == "tri":
            widths += [p[1] - p[0], p[2] - p[1]]
        elif k in ("lshoulder", "rshoulder"):
            widths.append(p[1] - p[0])
        elif k == "gauss":
            widths.append(p[1])
        elif k == "gbell":
            widths.append(p[0])
        elif k == "sigmoid":
            widths.append(1.0 / abs(p[0]))
    return min(x for x in widths if x > 0)


# --------------------------------------------------------------------------- the lowering


@dataclass
class _Unbounded:
    """A block whose degrees can leave [0, 1]: ``or = sum`` (or a chain joined by a sum) adds
    them up, and hamacher's s-norm rounds a hair above 1 (hamacher(1, 0.49) = 1 + 2^-52), so a
    hedge or norm of one can be NaN or infinite from numbers (seldom of it). ``deps``: per
    rule, the inputs its degree reads, directly or through the chained terms it reads;
    ``zeros``: for each such set, 0 that is NaN where one of them is."""

    xs: list[Ref | Const]
    keys: list[str]
    deps: list[frozenset[int]]
    zeros: dict[frozenset[int], Node] = field(default_factory=dict)

    @classmethod
    def of(cls, step: ir.FisStep, xs: list[Ref | Const], chained: set[tuple[int, int]], join: str) -> _Unbounded | None:
        if not (step.or_op in ("sum", "hamacher") or chained and join in ("sum", "hamacher")):
            return None
        deps: list[frozenset[int]] = []
        by_term: dict[tuple[int, int], frozenset[int]] = {}  # the inputs behind a chained term so far
        for r in step.rules:
            props = list(ir.propositions(r.antecedent))
            d = frozenset(p.input for p in props if isinstance(p, ir.IsIdx)).union(
                *(by_term.get((p.output, p.term), frozenset()) for p in props if isinstance(p, ir.IsOut)))
            deps.append(d)
            for k, j, _ in r.fuzzy:
                by_term[(k, j)] = by_term.get((k, j), frozenset()) | d
        return cls(xs, [inp.key for inp in step.inputs], deps)


@dataclass
class _Lowerer:
    model: ir.Model
    names: Namer = field(default_factory=Namer)
    idents: dict[str, str] = field(default_factory=dict)  # model key -> identifier
    keyed: list[tuple[str, Ref | Const]] = field(default_factory=list)
    sections: list[Section] = field(default_factory=list)
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)  # block output key -> its range
    unbounded: _Unbounded | None = None  # the block being lowered, when its degrees can leave [0, 1]
    consts: dict[str, Const] = field(default_factory=dict)  # identifiers bound to a number

    def ref(self, key: str) -> Node:
        # A value known when compiling is read as that number: no printed operation is then on
        # numbers only (Python's 0.0 / 0.0 raises where numpy's gives NaN).
        name = self.idents[key]
        return self.consts.get(name, Ref(name))

    def expr(self, e: ir.Expr) -> Node:
        return expr_node(e, self.ref)

    def bind(self, binds: list[Bind], hint: str, node: Node, comment: str, key: str | None = None) -> Ref | Const:
        """``name = node`` (defined even when it is a number: ``key``'s readers, explanations);
        what reads it: the name, or the number it is."""
        name = self.names(hint)
        node = refold(node)
        if isinstance(node, Const):
            self.consts[name] = node
        binds.append(Bind("def", name, node, comment))
        if key is not None:
            self.idents[key] = name
            self.keyed.append((key, Ref(name)))
        return self.consts.get(name, Ref(name))

    def named(self, binds: list[Bind], hint: str, node: Node, comment: str, key: str) -> Ref | Const:
        """``node`` under ``key``: bound to a new name unless it is a name or a number."""
        node = refold(node)
        if isinstance(node, Ref | Const):
            self.keyed.append((key, node))
            return node
        return self.bind(binds, hint, node, comment, key=key)

    def name(self, binds: list[Bind], hint: str, node: Node, comment: str) -> Ref | Const:
        """``node`` bound to a new name unless it is a name or a number (for readers that use
        it more than once)."""
        node = refold(node)
        return node if isinstance(node, Ref | Const) else self.bind(binds, hint, node, comment)

    def hedged(self, m: Node, hedges: tuple[str, ...], binds: list[Bind], hint: str, comment: str) -> Node:
        """``h1(h2(...hk(m)))``: FuzzyLite applies a proposition's hedges right to left."""
        for h in reversed(hedges):
            m = hedge(h, self.name(binds, hint, m, comment))
        return m

    def activated(self, d: Node, n: int, binds: list[Bind], hint: str, comment: str) -> Node:
        """Rule ``n``'s degree ``d`` as it concludes a term: FuzzyLite's ``Activated.degree``
        counts NaN as 0, +inf as 1 and -inf as 0. Such degrees come from numbers only where
        degrees can leave [0, 1] (see :class:`_Unbounded`), and only there is this done; where
        an input the rule reads is NaN, it stays NaN."""
        u = self.unbounded
        if u is None or isinstance(d, Const) and math.isfinite(d.value):
            return d
        d = self.name(binds, hint, d, comment)
        deps = u.deps[n - 1]
        if deps not in u.zeros:
            # 0 * x is NaN where x is (numpy, C); CasADi folds 0 * x to 0, so carry says it too.
            zero: Node = Const(0.0)
            for i in sorted(deps):
                zero = fold("add", (zero, Op("mul", (Const(0.0), u.xs[i]))))
            for i in sorted(deps):
                zero = Op("carry", (zero, u.xs[i]))
            names = ", ".join(input_label(u.keys[i]) for i in sorted(deps))
            u.zeros[deps] = self.name(binds, "zero", zero, f"0, NaN where {names or 'nothing'} is NaN")
        inf = Const(math.inf)
        return _sel(d, "<=", inf, _sel(d, "<", inf, _sel(d, ">", Const(-math.inf), d, Const(0.0)), Const(1.0)),
                    u.zeros[deps])

    def strength(self, a: ir.Antecedent, step: ir.FisStep, mu: Mapping[tuple[int, int], Node],
                 binds: list[Bind], chain: Mapping[tuple[int, int], Node]) -> Node:
        """A condition's degree; ``mu``: the memberships (input, term) -> node; ``chain``: the
        degrees the rules so far gave output terms (output, term) -> node (0 where none did)."""
        if isinstance(a, ir.IsIdx | ir.IsOut):
            m0 = mu[(a.input, a.term)] if isinstance(a, ir.IsIdx) else chain.get((a.output, a.term), Const(0.0))
            m = self.hedged(m0, a.hedges, binds, f"h_{step.name}", f"{where(a.span)}: hedged")
            return fold("sub", (Const(1.0), m)) if a.negated else m
        if isinstance(a, ir.Always):
            return Const(1.0)
        if isinstance(a, ir.NotA):
            return fold("sub", (Const(1.0), self.strength(a.arg, step, mu, binds, chain)))
        left = self.strength(a.left, step, mu, binds, chain)  # type: ignore[union-attr]
        right = self.strength(a.right, step, mu, binds, chain)  # type: ignore[union-attr]
        is_and = isinstance(a, ir.AndA)
        norm = step.and_op if is_and else step.or_op
        if norm in ("min", "prod", "max", "sum"):  # each side read once
            return tnorm(norm, left, right) if is_and else snorm(norm, left, right)
        # The others read a side more than once: name the non-trivial ones once.
        x, y = (self.name(binds, f"t_{step.name}", side, f"{where(a.span)}: operand of "
                          f"'{'and' if is_and else 'or'}'") for side in (left, right))
        return tnorm(norm, x, y) if is_and else snorm(norm, x, y)

    def activate(self, step: ir.FisStep, ws: list[Ref | Const], binds: list[Bind]) -> tuple[list[Node], list[Node]]:
        """The rules' degrees after the block's activation method (ir.Activation), and whether
        each rule takes part (1 or 0): one that does not has degree 0, and its consequent's
        hedges must not raise that (FuzzyLite never reaches its consequent)."""
        act = step.activation
        zero, one = Const(0.0), Const(1.0)
        what = f"{where(step.span)}: activation {act.kind}"
        hint = f"a_{step.name}"
        takes: list[Node]
        if act.kind == "threshold":
            takes = [_sel(w, act.op, Const(act.threshold), one, zero) for w in ws]
        elif act.kind == "proportional":
            takes = [_sel(w, ">", zero, one, zero) for w in ws]
            pos = [_sel(w, ">", zero, w, zero) for w in ws]
            total: Node = pos[0]
            for p_ in pos[1:]:
                total = fold("add", (total, p_))
            t = self.name(binds, f"{hint}_sum", total, f"{what}: sum of the positive degrees")
            return [_sel(w, ">", zero, fold("div", (w, t)), zero) for w in ws], takes
        elif act.kind in ("first", "last"):
            takes = [zero] * len(ws)
            count: Node = zero
            order = range(len(ws)) if act.kind == "first" else range(len(ws) - 1, -1, -1)
            for r in order:
                w = ws[r]
                takes[r] = self.name(binds, f"{hint}_{r + 1}", _sel(w, ">", zero, _sel(w, ">=", Const(act.threshold), _sel(
                    count, "<", Const(float(act.count)), one, zero), zero), zero), f"{what}: rule {r + 1} takes part")
                count = self.name(binds, f"{hint}_n", fold("add", (count, takes[r])), f"{what}: rules taken so far")
        else:
            # highest / lowest: rule r takes part when its degree is > 0 and fewer than `count`
            # rules rank before it (a better degree, or the same one earlier).
            better = ">" if act.kind == "highest" else "<"
            takes = []
            for r, w in enumerate(ws):
                rank: Node = zero
                for j, v in enumerate(ws):
                    if j == r:
                        continue
                    ahead = _sel(v, better, w, _sel(v, ">", zero, one, zero), zero)
                    if j < r:
                        ahead = fold("add", (ahead, _sel(v, "==", w, one, zero)))
                    rank = fold("add", (rank, ahead))
                rk = self.name(binds, f"{hint}_rank_{r + 1}", rank, f"{what}: rule {r + 1}'s rank")
                takes.append(_sel(w, ">", zero, _sel(rk, "<", Const(float(act.count)), one, zero), zero))
        takes = [self.name(binds, f"{hint}_takes_{r + 1}", t, f"{what}: rule {r + 1} takes part")
                 for r, t in enumerate(takes)]
        # A rule of NaN degree does not take part (NaN > 0 is false), as in FuzzyLite, whose
        # degrees are NaN only by arithmetic on finite inputs (or = sum, then seldom, say).
        return [_sel(t, ">", zero, w, zero) for t, w in zip(takes, ws)], takes

    def fis(self, step: ir.FisStep) -> None:
        binds: list[Bind] = []
        xs: list[Ref | Const] = []
        scales = [input_scale(inp) for inp in step.inputs]
        for inp, scale in zip(step.inputs, scales):
            b = inp.binding
            # A clamp that cannot bind (a block output whose range lies within the input's) is
            # exact in every form: smoothing it would only bias values at the range's edges.
            can_bind = not (isinstance(b, ir.Var) and b.key in self.ranges
                            and inp.lo <= self.ranges[b.key][0] and self.ranges[b.key][1] <= inp.hi)
            raw = self.named(binds, f"r_{inp.key}", self.expr(b), f"{where(inp.span)}: input {input_label(inp.key)}"
                             f" before clamping = {expr_text(b)}", f"{inp.key}@raw")
            xs.append(self.bind(binds, f"x_{inp.key}", fold("clamp_in", (raw,), (inp.lo, inp.hi, scale, can_bind)),
                                f"{where(inp.span)}: input {input_label(inp.key)} [{inp.lo:g}, {inp.hi:g}]"
                                f" = {expr_text(b)}, clamped", key=inp.key))
        mu: dict[tuple[int, int], Node] = {}
        for i, j in ir.used_terms(step):
            inp, term = step.inputs[i], step.inputs[i].terms[j]
            mf = term.mf
            node = membership_node(mf.kind, mf.params, xs[i], inp.lo, inp.hi, scales[i], mf.height)
            args = ", ".join(repr(v) for v in mf.params)
            height = f" height {mf.height:g}" if mf.height != 1.0 else ""
            mu[(i, j)] = self.bind(binds, f"mu_{inp.key}_{term.ident.name}", Op("carry", (node, xs[i])),
                                   f"{where(term.span)}: {input_label(inp.key)} is {term.ident.name}"
                                   f" = {mf.kind}({args}){height}", key=f"{inp.key}@{term.ident.name}")
        # Each rule's degree, its weight included, before the activation method; each rule's
        # statements apart, so that a Takagi-Sugeno block with every rule active accumulates
        # each one right after it (its temporaries then die early).
        texts, degrees, per_rule = [], [], []
        # FuzzyLite's chaining: a condition on an output's term reads the degrees the rules
        # before it gave that term (after their consequents' hedges), joined by the output's
        # aggregation (Tsukamoto's: added); only under General activation (checked).
        chained = ir.chained_terms(step)
        join = step.aggregation if step.defuzz in ir.MAMDANI else "sum"
        chain: dict[tuple[int, int], Node] = {}
        concluded: dict[tuple[int, int], Node] = {}  # (rule, output) -> a chained conclusion's degree
        self.unbounded = _Unbounded.of(step, xs, chained, join)
        for n, r in enumerate(step.rules, 1):
            rb: list[Bind] = []
            per_rule.append(rb)
            degree = self.strength(r.antecedent, step, mu, rb, chain)
            cons = [f"{input_label(step.outputs[k].key)} = {expr_text(v)}" for k, v in r.consequents]
            cons += [f"{input_label(step.outputs[k].key)} is {' '.join(h)}{' ' * bool(h)}"
                     f"{step.outputs[k].terms[j].ident.name}" for k, j, h in r.fuzzy]
            weight = f" weight {r.weight:g}" if r.weight != 1.0 else ""
            text = f"{where(r.span)}: rule {n}: {ante_text(r.antecedent, step)} => {', '.join(cons)}{weight}"
            texts.append(text)
            if not r.consequents and not r.fuzzy:  # only explanations and `expect fires` read it
                self.named(rb, f"d_{step.name}_{n}", degree, f"{text}: degree", f"{step.name}#{n}")
                degrees.append(Const(0.0))
                continue
            if r.weight != 1.0:
                degree = self.named(rb, f"d_{step.name}_{n}", degree, f"{text}: degree", f"{step.name}#{n}")
                degrees.append(self.bind(rb, f"w_{step.name}_{n}", fold("mul", (degree, Const(r.weight))), text))
            else:
                degrees.append(self.named(rb, f"w_{step.name}_{n}", degree, text, f"{step.name}#{n}"))
            for k, j, hedges in r.fuzzy:
                if (k, j) in chained:
                    term = f"{input_label(step.outputs[k].key)} is {step.outputs[k].terms[j].ident.name}"
                    d = self.hedged(degrees[-1], hedges, rb, f"h_{step.name}_{n}", f"{text}: hedged degree")
                    d = self.name(rb, f"h_{step.name}_{n}", self.activated(d, n, rb, f"h_{step.name}_{n}", text),
                                  f"{text}: degree of {term}")
                    concluded[(n, k)] = d
                    chain[(k, j)] = d if (k, j) not in chain else self.bind(
                        rb, f"g_{step.name}", snorm(join, chain[(k, j)], d), f"{text}: degree of {term} so far")
        takes: list[Node] | None = None
        if step.activation.kind == "general":
            ws = degrees
        else:
            for rb in per_rule:
                binds.extend(rb)
            per_rule = [[] for _ in per_rule]
            active, takes = self.activate(step, degrees, binds)
            ws = [self.named(binds, f"w_{step.name}_{n}_act", w, f"{texts[n - 1]}: degree after activation",
                             f"{step.name}#{n}:active") for n, w in enumerate(active, 1)]
        if step.defuzz in ir.MAMDANI or any(o.terms for o in step.outputs):
            for rb in per_rule:
                binds.extend(rb)
            if step.defuzz in ir.MAMDANI:
                self.mamdani(step, ws, takes, texts, binds, concluded)
            else:
                self.tsukamoto(step, ws, takes, texts, binds, concluded)
        else:
            self.sugeno(step, ws, takes, per_rule, binds)
        ops = f"and={step.and_op}, or={step.or_op}, defuzz={step.defuzz}"
        if step.defuzz in ir.MAMDANI:
            ops += f", implication={step.implication}, aggregation={step.aggregation}, resolution={step.resolution}"
        if step.activation.kind != "general":
            ops += f", activation={step.activation.kind}"
        self.sections.append(Section(f"{where(step.span)}: block {step.name} ({ops})", tuple(binds)))

    def output(self, binds: list[Bind], out: ir.FisOutput, y: Node, how: str, can_bind: bool = True) -> None:
        if out.clip:
            y = Op("clip_out", (y,), (out.lo, out.hi, can_bind))
            how += f", clipped to [{out.lo:g}, {out.hi:g}]"
        self.bind(binds, f"v_{out.key}", y, f"{where(out.span)}: {out.key} = {how}", key=out.key)
        self.ranges[out.key] = (out.lo, out.hi)

    def sugeno(self, step: ir.FisStep, ws: list[Ref | Const], takes: list[Node] | None, per_rule: list[list[Bind]],
               binds: list[Bind]) -> None:
        """Takagi-Sugeno outputs: the weighted average (or sum) of the rules' values
        (``per_rule``: each rule's statements not yet emitted). Rule by rule, each rule's values
        accumulated right after its degree; output by output when a value reads an output
        declared before its own (FuzzyLite's order: it defuzzifies the outputs in turn)."""
        nums, dens = [], []
        for out in step.outputs:
            nums.append(self.names(f"num_{out.key}"))
            dens.append(self.names(f"den_{out.key}"))

        def start(k: int) -> None:
            what = f"{where(step.outputs[k].span)}: output {step.outputs[k].key}"
            binds.append(Bind("acc", nums[k], Const(0.0), f"{what}: sum of strength * value"))
            binds.append(Bind("acc", dens[k], Const(0.0), f"{what}: sum of strengths"))

        def accumulate(n: int, only: int | None) -> None:
            r, w0 = step.rules[n - 1], ws[n - 1]
            for c, (k, value) in enumerate(r.consequents):
                if only is not None and k != only:
                    continue
                w: Node = w0
                hedges = r.hedges[c] if r.hedges else ()
                if hedges:  # FuzzyLite hedges the degree this consequent is weighted with
                    w = self.hedged(w0, hedges, binds, f"h_{step.name}_{n}", f"{where(r.span)}: hedged degree")
                    if takes is not None:
                        w = _sel(takes[n - 1], ">", Const(0.0), w, Const(0.0))
                if hedges or self.unbounded is not None:
                    w = self.activated(w, n, binds, f"w_{step.name}_{n}_{c + 1}", f"{where(r.span)}: hedged degree")
                    w = self.name(binds, f"w_{step.name}_{n}_{c + 1}", w, f"{where(r.span)}: hedged degree")
                v = self.named(binds, f"c_{step.name}_{n}", self.expr(value),
                               f"{where(r.span)}: rule {n}'s value of {input_label(step.outputs[k].key)}",
                               f"{step.name}#{n}.{step.outputs[k].key}")
                num, den = Ref(nums[k]), Ref(dens[k])
                # The first update reads the accumulators' 0.0 as a constant (0 + x folds to x in
                # CasADi, as numpy's 0.0 + x is x): the same operations in every backend.
                binds.append(Bind("set", nums[k], Op("add", (num, fold("mul", (w, v)))), where(r.span)))
                binds.append(Bind("set", dens[k], Op("add", (den, w)), where(r.span)))

        def finish(k: int) -> None:
            out = step.outputs[k]
            num, den = Ref(nums[k]), Ref(dens[k])
            if step.defuzz == "wtaver":
                y: Node = Op("wtaver", (num, den), (out.default,))
                how = f"weighted average (default {out.default:g} when no rule fires)"
            else:
                # A NaN strength times a 0 value must still give NaN.
                y = Op("ifzero", (Op("carry", (num, den)), den), (out.default,))
                how = f"weighted sum (default {out.default:g} when no rule fires)"
            # A weighted average of constants within the range never leaves it.
            inside = step.defuzz == "wtaver" and step.or_op != "sum" and all(  # weights >= 0
                isinstance(v, ir.Num) and out.lo <= v.value <= out.hi
                for r in step.rules for j, v in r.consequents if j == k)
            self.output(binds, out, y, how, not inside)

        keys = {out.key for out in step.outputs}
        if any(x.key in keys for r in step.rules for _, v in r.consequents for x in ir.expr_vars(v)):
            for rb in per_rule:
                binds.extend(rb)
            for k in range(len(step.outputs)):
                start(k)
                for n in range(1, len(step.rules) + 1):
                    accumulate(n, k)
                finish(k)
            return
        for k in range(len(step.outputs)):
            start(k)
        for n in range(1, len(step.rules) + 1):
            binds.extend(per_rule[n - 1])
            accumulate(n, None)
        for k in range(len(step.outputs)):
            finish(k)

    def grouped(self, step: ir.FisStep, k: int, ws: list[Ref | Const], takes: list[Node] | None, texts: list[str],
                binds: list[Bind], concluded: Mapping[tuple[int, int], Node]) -> list[tuple[int, Node, Node | None]]:
        """Output ``k``'s (term, degree, whether the rule takes part) per rule concluding it, the
        consequent's hedges applied to the degree of each rule that takes part (``takes``; None:
        every rule does); ``concluded``: the degrees chaining has computed already."""
        out = []
        for n, (r, w) in enumerate(zip(step.rules, ws), 1):
            for kk, j, hedges in r.fuzzy:
                if kk == k and (n, k) in concluded:  # a chained term: General activation
                    out.append((j, concluded[(n, k)], None))
                elif kk == k:
                    d = self.hedged(w, hedges, binds, f"h_{step.name}_{n}", f"{texts[n - 1]}: hedged degree")
                    if hedges and takes is not None:
                        d = _sel(takes[n - 1], ">", Const(0.0), d, Const(0.0))
                    d = self.activated(d, n, binds, f"h_{step.name}_{n}", f"{texts[n - 1]}: hedged degree")
                    out.append((j, d, None if takes is None else takes[n - 1]))
        return out

    def tsukamoto(self, step: ir.FisStep, ws: list[Ref | Const], takes: list[Node] | None, texts: list[str],
                  binds: list[Bind], concluded: Mapping[tuple[int, int], Node]) -> None:
        """Tsukamoto outputs: rules concluding the same term add their degrees (FuzzyLite groups
        them), the term's inverse at that degree is the value, weighted by it."""
        for k, out in enumerate(step.outputs):
            groups: dict[int, Node] = {}
            present: dict[int, Node | None] = {}  # whether a rule of the group takes part (None: all do)
            for j, d, take in self.grouped(step, k, ws, takes, texts, binds, concluded):
                groups[j] = d if j not in groups else fold("add", (groups[j], d))
                present[j] = take if j not in present or take is None else fold("max", (present[j], take))  # type: ignore[arg-type]
            num: Node = Const(0.0)
            den: Node = Const(0.0)
            for j, d in groups.items():
                term = out.terms[j]
                g = self.name(binds, f"g_{out.key}_{term.ident.name}", d,
                              f"{where(term.span)}: degree of {input_label(out.key)} is {term.ident.name}")
                z = self.name(binds, f"z_{out.key}_{term.ident.name}",
                              inverse_node(term.mf.kind, term.mf.params, g, term.mf.height),
                              f"{where(term.span)}: the value where {term.ident.name} has that degree")
                gz: Node = fold("mul", (g, z))
                p_ = present[j]
                if p_ is not None:  # a group no rule of which takes part adds nothing (not 0 * inf)
                    gz = _sel(p_, ">", Const(0.0), gz, Const(0.0))
                num = fold("add", (num, gz))
                den = fold("add", (den, g))
            num_, den_ = (self.name(binds, f"{h}_{out.key}", v, f"{where(out.span)}: {what}")
                          for h, v, what in (("num", num, "sum of degree * value"), ("den", den, "sum of degrees")))
            how = f"Tsukamoto weighted {'average' if step.defuzz == 'wtaver' else 'sum'}"
            # FuzzyLite's value is NaN where no rule fires, and where a rule of degree 0 has an
            # infinite inverse (0 * inf): the default there, unless a degree is NaN.
            y = fold("div", (num_, den_)) if step.defuzz == "wtaver" else \
                Op("ifzero", (Op("carry", (num_, den_)), den_), (out.default,))
            self.output(binds, out, Op("fill", (y, den_), (out.default,)), how)

    def mamdani(self, step: ir.FisStep, ws: list[Ref | Const], takes: list[Node] | None, texts: list[str],
                binds: list[Bind], concluded: Mapping[tuple[int, int], Node]) -> None:
        """Mamdani outputs: see :class:`Mamdani`; the default where no rule fires."""
        res = step.resolution
        for k, out in enumerate(step.outputs):
            # FuzzyLite's integration grid: the midpoints of `res` equal cells of the range.
            ys = grid(out.lo, out.hi, res)
            y_ref = Ref("$y")
            raw, degrees = [], []
            for j, d, _ in self.grouped(step, k, ws, takes, texts, binds, concluded):
                mf = out.terms[j].mf
                if mf.expr is not None:  # fn(EXPR): FuzzyLite's Function, its value as it is
                    node = expr_node(mf.expr, lambda key: y_ref)
                    node = node if mf.height == 1.0 else Op("mul", (Const(mf.height), node))
                else:
                    node = membership_node(mf.kind, mf.params, y_ref, out.lo, out.hi, height=mf.height)
                raw.append(np.broadcast_to(np.asarray(eval_node(node, {"$y": ys}), dtype=float), ys.shape))
                degrees.append(self.name(binds, f"d_{out.key}", d, f"{where(out.span)}: a rule's degree"))
            # Only for degrees and term values within [0, 1] (not _Unbounded; a function term
            # may leave it) is a cut at degree 0 empty and every t-norm 0 where the term is 0
            # (bounded(2, 0) = 1, einstein(2, 0) = 0 / 0, min(0, -0.3) = -0.3), so that rules of
            # degree 0 and the cells where a term is 0 can be skipped.
            sparse = self.unbounded is None and all(bool(np.all((t >= 0.0) & (t <= 1.0))) for t in raw)
            tables = []
            for t in raw:
                if sparse:
                    # Subnormal values (a Gaussian's far tail) are flushed to 0: they change no
                    # sum a defuzzifier forms by a bit, and arithmetic on them is ~100x slower.
                    t = np.where(np.abs(t) < np.finfo(float).tiny, 0.0, t)
                    nz = np.flatnonzero(t != 0.0)  # NaN is not 0
                    i0, i1 = (int(nz[0]), int(nz[-1]) + 1) if nz.size else (0, 0)
                else:
                    i0, i1 = 0, res
                tables.append((i0, tuple(float(v) for v in t[i0:i1])))
            if not degrees:
                self.output(binds, out, Const(out.default), "no rule concludes it: its default")
                continue
            spec = Mamdani(step.defuzz, out.lo, out.hi, res, tuple(tables),
                           tnorm(step.implication, Ref("$d"), Ref("$t")), snorm(step.aggregation, Ref("$acc"), Ref("$c")),
                           sparse)
            total: Node = degrees[0]
            for d in degrees[1:]:
                total = fold("add", (total, d))
            den = self.name(binds, f"den_{out.key}", total, f"{where(out.span)}: sum of the degrees")
            what = f"{where(out.span)}: {step.defuzz} of the aggregated set over {res} points"
            if all(isinstance(d, Const) for d in degrees):  # known when compiling: no backend's loop
                # meets constants (CasADi's unrolled set dropped a constant NaN degree: 0, not NaN)
                value = np.asarray(eval_node(Op("mamdani", tuple(degrees), (spec,)), {}), dtype=float)
                fuzzy: Node = Const(float(value.reshape(-1)[0]))
            else:
                fuzzy = self.bind(binds, f"f_{out.key}", Op("mamdani", tuple(degrees), (spec,)), what)
            self.output(binds, out, Op("fill", (fuzzy, den), (out.default,)),
                        f"{step.defuzz} (default {out.default:g} where the set is empty)")

    def let(self, step: ir.LetStep) -> None:
        binds: list[Bind] = []
        self.bind(binds, f"v_{step.key}", self.expr(step.expr),
                  f"{where(step.span)}: let {step.key} = {expr_text(step.expr)}", key=step.key)
        self.sections.append(Section(f"{where(step.span)}: let {step.key}", tuple(binds)))

    def risk(self, step: ir.RiskStep) -> None:
        binds: list[Bind] = []
        levels = [self.ref(k) for k in step.levels]
        # Shifted by the largest level, so no level range can overflow exp.
        m = self.bind(binds, f"m_{step.key}", levels[0] if len(levels) == 1 else Op("max", tuple(levels)),
                      f"{where(step.span)}: largest level, the shift of logsumexp")
        total: Node = Op("exp", (Op("sub", (levels[0], m)),))
        for lv in levels[1:]:
            total = Op("add", (total, Op("exp", (Op("sub", (lv, m)),))))
        node: Node = Op("add", (m, Op("log", (total,))))
        if step.base is not None:
            node = Op("mul", (node, Const(1.0 / float(np.log(step.base)))))
        base = "e" if step.base is None else f"{step.base:g}"
        self.bind(binds, f"v_{step.key}", node,
                  f"{where(step.span)}: {step.key} = logsumexp({', '.join(step.levels)}), base {base}", key=step.key)
        self.sections.append(Section(f"{where(step.span)}: global risk {step.key}", tuple(binds)))


def _output_info(model: ir.Model, units: Mapping[str, str]) -> dict[str, str]:
    """Key -> ``FILE:LINE: [lo, hi] unit`` for the comments next to each output."""
    info: dict[str, str] = {}
    for step in model.steps:
        if isinstance(step, ir.FisStep):
            for o in step.outputs:
                unit = f" {units[o.key]}" if units.get(o.key) else ""
                info[o.key] = f"{where(o.span)}: [{o.lo:g}, {o.hi:g}]{unit}"
        elif isinstance(step, ir.RiskStep):
            info[step.key] = f"{where(step.span)}: global risk"
        else:
            info[step.key] = f"{where(step.span)}: let"
    return info


def lower(model: ir.Model) -> Program:
    """Lower a checked model once.

    Besides the model's own keys (signals, params, ``BLOCK.INPUT``, lets, outputs, the risk),
    ``Program.keyed`` names what explanations and property tests read:
    ``BLOCK.INPUT@raw`` (the binding before clamping), ``BLOCK.INPUT@TERM`` (a membership
    degree, its height included), ``BLOCK#N`` (rule N's degree, before its weight),
    ``BLOCK#N:active`` (under an activation method other than general: its degree, weight
    included, after the method; 0 when it does not take part) and ``BLOCK#N.OUTPUT`` (its
    Takagi-Sugeno consequent's value).
    """
    low = _Lowerer(model)
    units = dict(model.units)
    signals = []
    for i, s in enumerate(model.signals):
        ident = low.names(f"s_{s}")
        low.idents[s] = ident
        low.keyed.append((s, Ref(ident)))
        unit = f" [{units[s]}]" if units.get(s) else ""
        signals.append(Slot(s, ident, i, f"signal {s}{unit}"))
    params = []
    for i, prm in enumerate(model.params):
        name = prm.ident.name
        ident = low.names(f"p_{name}")
        low.idents[name] = ident
        low.keyed.append((name, Ref(ident)))
        unit = f" {prm.unit}" if prm.unit else ""
        params.append(ParamSlot(name, ident, i, prm.default, prm.lo, prm.hi,
                                f"{where(prm.span)}: param {name} = {prm.default:g} in [{prm.lo:g}, {prm.hi:g}]{unit}"))
    for step in model.steps:
        if isinstance(step, ir.FisStep):
            low.fis(step)
        elif isinstance(step, ir.LetStep):
            low.let(step)
        else:
            low.risk(step)
    info = _output_info(model, units)
    outputs = tuple(Slot(k, low.idents[k], i, info.get(k, "")) for i, k in enumerate(model.outputs))
    objective = None
    if model.objective is not None:
        o = model.objective
        objective = Reduced(o.ident.name, low.expr(o.expr),
                            f"{where(o.span)}: objective {o.ident.name} = {expr_text(o.expr)}")
    violations, margins = [], []
    for c in model.constraints:
        how = "at every sample" if c.per_sample else "over the trajectory"
        violations.append(Reduced(c.name, low.expr(c.violation),
                                  f"{where(c.span)}: require {c.name}, {how}: violation = {expr_text(c.violation)}"))
        margins.append(Reduced(c.name, low.expr(c.margin),
                               f"{where(c.span)}: require {c.name}, {how}: margin = {expr_text(c.margin)}"))
    return Program(model.file, tuple(signals), tuple(params), outputs, tuple(low.sections), tuple(low.keyed),
                   objective, tuple(violations), tuple(margins), model.units)
