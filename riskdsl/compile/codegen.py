"""The lowered program -> standalone Python (numpy only) and C99 source, through jinja2 templates.

:func:`riskdsl.compile.lower.lower` gives the target-neutral straight-line program (one
assignment per clamped input, membership degree, rule degree, accumulator update and output,
each tagged with the `.risk` ``FILE:LINE`` it came from). A printer per target
(:class:`_PyPrinter`, :class:`_CPrinter`) spells its operations, one method per operation of
``lower.OPS``; :func:`printed` gives what the templates in ``templates/`` lay out. The numpy
evaluator execs the numpy printer's text, so the generated module computes what it computes;
C agrees to rounding of libm, NaN propagation included (C's ``fmin``/``fmax`` drop NaN, so the C
code uses its own ``rd_min``/``rd_max``). C's batch entry runs blocks of :data:`C_BLOCK` points
whose statements compilers vectorise.

Generation is deterministic: no timestamps, no absolute paths beyond the spans' own, numbers
printed with ``repr`` (shortest round-trip), everything in model order.
"""

from __future__ import annotations

import ctypes
import math
import os
import re
import subprocess
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from riskdsl.compile import lower as lower_
from riskdsl.lang import ir
from riskdsl.lang.errors import EvalError, did_you_mean

if TYPE_CHECKING:
    import jinja2

#: Points per block of the C batch entry (a multiple of every SIMD width up to AVX-512's 8 doubles).
C_BLOCK = 8

__all__ = ["C_BLOCK", "CLibrary", "Program", "build_c_library", "generate_c", "generate_python", "model_name", "printed"]

Array = NDArray[np.float64]

# --------------------------------------------------------------------------- what the templates read


@dataclass(frozen=True, slots=True)
class Stmt:
    """``target = code``; ``kind`` as :class:`riskdsl.compile.lower.Bind`'s."""

    kind: Literal["def", "acc", "set", "use"]
    target: str
    code: str
    comment: str
    free: tuple[str, ...] = ()  # Python: names no later statement reads, deleted after this one


@dataclass(frozen=True, slots=True)
class Section:
    comment: str
    stmts: tuple[Stmt, ...]


@dataclass(frozen=True, slots=True)
class ParamInfo:
    name: str
    ident: str
    ident_t: str  # the param broadcast over time, inside an objective's aggregates (Python)
    index: int
    default: str
    lo: str
    hi: str
    default_py: str
    lo_py: str
    hi_py: str
    comment: str


@dataclass(frozen=True, slots=True)
class Reduced:
    """A per-trajectory value spelt for the target: Python reduces arrays in place; C reads the
    time aggregates of ``Program.aggregates``."""

    name: str
    code: str
    comment: str


@dataclass(frozen=True, slots=True)
class Aggregate:
    """A time aggregate (C only): ``ident`` reduces ``inner`` (per sample, spelt in the point
    evaluator's scope) over the samples of a trajectory with ``kind``."""

    ident: str
    kind: Literal["mean", "max", "min"]
    inner: str
    index: int
    comment: str


@dataclass(frozen=True, slots=True)
class Program:
    """A lowered model printed for one target: what the templates render."""

    name: str
    source: str
    signals: tuple[lower_.Slot, ...]
    params: tuple[ParamInfo, ...]
    outputs: tuple[lower_.Slot, ...]
    sections: tuple[Section, ...]
    objective: Reduced | None
    constraints: tuple[Reduced, ...]
    trajectory_keys: tuple[lower_.Slot, ...]  # per-sample values the reductions read (Python)
    aggregates: tuple[Aggregate, ...]  # (C)
    units: tuple[tuple[str, str], ...]
    helpers: tuple[str, ...] = ()  # top-level definitions the statements call (Mamdani outputs)
    block: tuple[Section, ...] = ()  # (C) the statements over a block of points, per lane [j]


def model_name(stem: str) -> str:
    """A C/Python/CasADi identifier made from a file stem (``My-Rules`` -> ``my_rules``)."""
    # CasADi also wants no runs of underscores.
    name = re.sub(r"[\W_]+", "_", stem, flags=re.ASCII).strip("_").lower() or "model"
    return f"m_{name}" if name[0].isdigit() else name


def _comment_text(text: str) -> str:
    """Any text (a path, a unit, a name) made safe inside a C block comment or a Python comment.

    The `.risk` file's path and its units are input, so: one line; ASCII only, every other
    character spelt as ``\\xNN``/``\\uNNNN`` text (no NUL, no control character, no byte that is
    not valid UTF-8); no ``*/`` to close the comment early; and no ``??``, whose trigraphs
    (``??/`` is a backslash in C99) could splice a line.
    """
    out = " ".join(text.split())
    out = "".join(c if " " <= c <= "~" else (f"\\x{ord(c):02x}" if ord(c) < 0x100 else f"\\u{ord(c):04x}")
                  for c in out)
    return re.sub(r"\?(?=\?)", "?\\\\", out.replace("*/", "* /"))


def _doc_text(text: str) -> str:
    """Text safe inside a Python (non-raw) docstring: a comment's text with its backslashes and
    quotes escaped (``\\N`` would start a named escape, ``\"\"\"`` end the docstring)."""
    return _comment_text(text).replace("\\", "\\\\").replace('"', '\\"')


_C_KEYWORDS = lower_._C_KEYWORDS
_Namer = lower_.Namer

# --------------------------------------------------------------------------- printers


def _py_num(v: float) -> str:
    if math.isnan(v):
        return "np.nan"
    if math.isinf(v):
        return "np.inf" if v > 0 else "(-np.inf)"
    s = repr(float(v))
    return f"({s})" if s.startswith("-") else s


def _c_num(v: float) -> str:
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "HUGE_VAL" if v > 0 else "(-HUGE_VAL)"
    s = repr(float(v))
    return f"({s})" if s.startswith("-") else s


_CHAINS = {"add": ("+", "add sub"), "sub": ("-", "add sub"), "mul": ("*", "mul")}


class _Printer:
    """Spells nodes of the lowered program as source text; one method per operation of
    :data:`riskdsl.compile.lower.OPS` (``op_<fn>``, arguments already spelt)."""

    num: Callable[[float], str] = staticmethod(_py_num)

    def __init__(self, ref: Callable[[str], str] = lambda name: name) -> None:
        self.ref = ref
        self.helpers: list[str] = []  # top-level definitions the printed code calls

    def __call__(self, n: lower_.Node) -> str:
        if isinstance(n, lower_.Const):
            return self.num(n.value)
        if isinstance(n, lower_.Ref):
            return self.ref(n.name)
        if n.fn in _CHAINS:
            # A left-leaning chain of one precedence prints flat, `(a + b - c + d)`: it evaluates
            # in the same order as its nested form (both languages associate left) and keeps a
            # 200-term sum under Python's limit of 200 nested parentheses.
            group = _CHAINS[n.fn][1].split()
            rights: list[tuple[str, lower_.Node]] = []
            left: lower_.Node = n
            while isinstance(left, lower_.Op) and left.fn in group:
                rights.append((_CHAINS[left.fn][0], left.args[1]))
                left = left.args[0]
            code = self(left)
            for op, r in reversed(rights):
                code += f" {op} {self(r)}"
            return f"({code})"
        method = getattr(self, f"op_{n.fn}")
        return method(*(self(a) for a in n.args), *n.meta)

    # -- shared spellings
    def op_div(self, a: str, b: str) -> str:
        return f"({a} / {b})"

    def op_neg(self, a: str) -> str:
        return f"(-{a})"

    def op_carry(self, a: str, b: str) -> str:
        return a  # min/max propagate NaN in both targets (the C helpers by construction)


def _minmax_centroid(spec: lower_.Mamdani, rules: int) -> bool:
    """Whether numpy may take the level-set centroid (lower.NUMPY_MAMDANI's ``_minmax_centroid``)
    for ``spec``: min implication, max aggregation, degrees in [0, 1], no NaN in the tables, and
    few enough rules for its 2^rules envelopes (beyond 6 rules it costs more than the grid)."""
    fmin = lower_.Op("fmin", (lower_.Ref("$d"), lower_.Ref("$t")))
    fmax = lower_.Op("fmax", (lower_.Ref("$acc"), lower_.Ref("$c")))
    return (spec.method == "centroid" and spec.implication == fmin and spec.aggregation == fmax and spec.sparse
            and rules <= 6 and not any(math.isnan(v) for _, t in spec.tables for v in t))


#: The numpy ufunc of each operation that is one (what :meth:`_PyPrinter.into` can write in place).
_UFUNCS = {"add": "np.add", "sub": "np.subtract", "mul": "np.multiply", "div": "np.divide", "neg": "np.negative",
           "sq": "np.square", "abs": "np.abs", "sqrt": "np.sqrt", "exp": "np.exp", "log": "np.log", "cos": "np.cos",
           "min": "np.minimum", "max": "np.maximum", "pmin": "np.minimum", "fmin": "np.minimum", "fmax": "np.maximum"}


class _PyPrinter(_Printer):
    """numpy spelling (same ufuncs, in the same order, as the reference in lower.OPS)."""

    def __init__(self, ref: Callable[[str], str] = lambda name: name, over_time: Mapping[str, str] | None = None
                 ) -> None:
        super().__init__(ref)
        self.over_time = over_time  # param ident -> its ident broadcast over the samples

    def _time(self, fn: str, n: lower_.Node) -> str:
        if self.over_time is None:
            return self(n)
        saved = self.ref
        self.ref = lambda name: self.over_time.get(name, saved(name))  # type: ignore[union-attr]
        try:
            return self(n)
        finally:
            self.ref = saved

    def __call__(self, n: lower_.Node) -> str:
        if isinstance(n, lower_.Op) and n.fn.startswith("time_"):
            inner = self._time(n.fn, n.args[0])
            return f"_{n.fn}({inner})"
        return super().__call__(n)

    def into(self, n: lower_.Node) -> tuple[list[str], int]:
        """Statements computing ``n`` into the array ``out``, every operation writing into a
        scratch buffer ``s[k]`` (no temporary of the result's size: those are fresh
        allocations), a shared operand once; and how many buffers they use."""
        lines: list[str] = []
        slot: dict[lower_.Node, str] = {}

        def emit(m: lower_.Node, target: str | None = None) -> str:
            if not isinstance(m, lower_.Op):
                return self(m)
            if m in slot:
                return slot[m]
            args = [emit(a) for a in m.args]
            dest = target or f"s[{len(slot)}]"
            if m.fn in _UFUNCS and (m.fn not in ("min", "max") or len(args) == 2):
                lines.append(f"{_UFUNCS[m.fn]}({', '.join(args)}, out={dest})")
            else:
                lines.append(f"np.copyto({dest}, {getattr(self, f'op_{m.fn}')(*args, *m.meta)})")
            slot[m] = dest
            return dest

        root = emit(n, "out")
        if root != "out":  # a name or a number
            lines.append(f"np.copyto(out, {root})")
        return lines, sum(1 for v in slot.values() if v != "out")

    def op_pow(self, a: str, b: str) -> str: return f"np.power({a}, {b})"
    def op_sq(self, a: str) -> str: return f"{a} ** 2"
    def op_abs(self, a: str) -> str: return f"np.abs({a})"
    def op_sqrt(self, a: str) -> str: return f"np.sqrt({a})"
    def op_exp(self, a: str) -> str: return f"np.exp({a})"
    def op_log(self, a: str) -> str: return f"np.log({a})"

    def op_min(self, *a: str) -> str:
        # One call however many arguments (Python's parenthesis limit).
        return f"np.minimum({a[0]}, {a[1]})" if len(a) == 2 else f"_min({', '.join(a)})"

    def op_max(self, *a: str) -> str:
        return f"np.maximum({a[0]}, {a[1]})" if len(a) == 2 else f"_max({', '.join(a)})"

    def op_pmin(self, a: str, b: str) -> str: return f"np.minimum({a}, {b})"
    def op_fmin(self, a: str, b: str) -> str: return f"np.minimum({a}, {b})"
    def op_fmax(self, a: str, b: str) -> str: return f"np.maximum({a}, {b})"
    def op_unit(self, a: str) -> str: return f"np.maximum(np.minimum({a}, 1.0), 0.0)"

    def op_step(self, x: str, edge: float, up: bool, lo: float, hi: float, scale: float) -> str:
        return f"(({x} {'>=' if up else '<='} {self.num(edge)}) + 0.0 * {x})"

    def op_spike(self, x: str, v: float, scale: float) -> str:
        return f"(({x} == {self.num(v)}) + 0.0 * {x})"

    def op_clamp_in(self, x: str, lo: float, hi: float, scale: float, can_bind: bool) -> str:
        return f"np.minimum(np.maximum({x}, {self.num(lo)}), {self.num(hi)})"

    def op_clip_out(self, y: str, lo: float, hi: float, can_bind: bool) -> str:
        return f"np.maximum(np.minimum({y}, {self.num(hi)}), {self.num(lo)})"

    def op_wtaver(self, num: str, den: str, default: float) -> str:
        return f"_wtaver({num}, {den}, {self.num(default)})"

    def op_cos(self, a: str) -> str: return f"np.cos({a})"
    def op_log10(self, a: str) -> str: return f"np.log10({a})"
    def op_sin(self, a: str) -> str: return f"np.sin({a})"
    def op_tan(self, a: str) -> str: return f"np.tan({a})"
    def op_asin(self, a: str) -> str: return f"np.arcsin({a})"
    def op_acos(self, a: str) -> str: return f"np.arccos({a})"
    def op_atan(self, a: str) -> str: return f"np.arctan({a})"
    def op_sinh(self, a: str) -> str: return f"np.sinh({a})"
    def op_cosh(self, a: str) -> str: return f"np.cosh({a})"
    def op_tanh(self, a: str) -> str: return f"np.tanh({a})"
    def op_floor(self, a: str) -> str: return f"np.floor({a})"
    def op_ceil(self, a: str) -> str: return f"np.ceil({a})"
    def op_atan2(self, a: str, b: str) -> str: return f"np.arctan2({a}, {b})"
    def op_fmod(self, a: str, b: str) -> str: return f"np.fmod({a}, {b})"

    def op_select(self, a: str, b: str, x: str, y: str, cmp: str) -> str:
        return f"np.where({a} {cmp} {b}, {x}, {y})"

    def op_ifzero(self, a: str, b: str, v: float) -> str:
        return f"np.where({b} == 0.0, {self.num(v)}, {a})"

    def op_fill(self, a: str, b: str, v: float) -> str:
        return f"_fill({a}, {b}, {self.num(v)})"

    def op_mamdani(self, *a: object) -> str:
        *degrees, spec = a
        assert isinstance(spec, lower_.Mamdani)
        k = len(self.helpers)
        tables = ", ".join(f"({i0}, np.array([{', '.join(map(self.num, t))}]))" for i0, t in spec.tables)
        if _minmax_centroid(spec, len(degrees)):
            self.helpers.append(
                f"_M{k} = (  # centroid of min-max cuts over {spec.resolution} points, by level sets\n"
                f"    _grid({self.num(spec.lo)}, {self.num(spec.hi)}, {spec.resolution}),\n"
                f"    ({tables}{',' if len(spec.tables) == 1 else ''}),\n)")
            return f"_minmax_centroid(({', '.join(map(str, degrees))}{',' if len(degrees) == 1 else ''}), *_M{k})"
        impl, n_impl = _PyPrinter(ref={"$d": "d", "$t": "t"}.__getitem__).into(spec.implication)
        agg, n_agg = _PyPrinter(ref={"$acc": "acc", "$c": "c"}.__getitem__).into(spec.aggregation)
        body = "\n".join(f"    {line}" for line in impl)
        self.helpers.append(f"def _M{k}_implication(d, t, out, s):\n{body}")
        body = "\n".join(f"    {line}" for line in agg)
        self.helpers.append(f"def _M{k}_aggregation(acc, c, out, s):  # out is acc itself\n{body}")
        self.helpers.append(
            f"_M{k} = (  # {spec.method} over {spec.resolution} points; each rule's term on its support\n"
            f"    {spec.method!r},\n    _grid({self.num(spec.lo)}, {self.num(spec.hi)}, {spec.resolution}),\n"
            f"    ({tables}{',' if len(spec.tables) == 1 else ''}),\n"
            f"    _M{k}_implication,\n    _M{k}_aggregation,\n    {max(n_impl, n_agg)},  # scratch buffers\n)")
        return f"_mamdani(({', '.join(map(str, degrees))}{',' if len(degrees) == 1 else ''}), *_M{k})"


#: The C runtime of Mamdani outputs: FuzzyLite's grid and integral defuzzifiers, as
#: lower.NUMPY_MAMDANI defines them (sums run left to right: they agree with numpy's pairwise
#: sums to rounding; ties are exact comparisons of the same operations, so they fall alike).
C_MAMDANI: dict[str, str] = {
    "grid": """/* FuzzyLite's integration grid: the midpoint of cell i of n equal cells of [lo, hi]. */
static double rd_grid(int i, int n, double lo, double hi) { return lo + ((double)i + 0.5) * ((hi - lo) / (double)n); }""",
    "centroid": """static double rd_centroid(const double *mu, int n, double lo, double hi)
{
    double num = 0.0, den = 0.0;
    int i;
    for (i = 0; i < n; ++i) {
        num += mu[i] * rd_grid(i, n, lo, hi);
        den += mu[i];
    }
    return num / den;
}""",
    "bisector": """static double rd_bisector(const double *mu, int n, double lo, double hi)
{
    double total = 0.0, c = 0.0, best = HUGE_VAL, sum = 0.0;
    int i, count = 0;
    for (i = 0; i < n; ++i) total += mu[i];
    if (total != total) return total;
    for (i = 0; i < n; ++i) {
        double a;
        c += mu[i];
        a = fabs(c / total - 0.5);
        if (a < best) {
            best = a;
            sum = rd_grid(i, n, lo, hi);
            count = 1;
        } else if (a == best) {
            sum += rd_grid(i, n, lo, hi);
            ++count;
        }
    }
    return sum / (double)count;
}""",
    "of_max": """/* Smallest (0), mean (1) or largest (2) of the maximum: NaN when the set is 0 everywhere. */
static double rd_of_max(const double *mu, int n, double lo, double hi, int which)
{
    double top = 0.0, sum = 0.0, first = NAN, last = NAN;
    int i, count = 0;
    for (i = 0; i < n; ++i) {
        if (mu[i] != mu[i]) return mu[i];
        if (mu[i] > top) top = mu[i];
    }
    for (i = 0; i < n; ++i) {
        if (mu[i] > 0.0 && mu[i] == top) {
            const double y = rd_grid(i, n, lo, hi);
            if (count == 0) first = y;
            last = y;
            sum += y;
            ++count;
        }
    }
    if (count == 0) return NAN;
    return which == 0 ? first : which == 2 ? last : sum / (double)count;
}""",
    "som": "static double rd_som(const double *mu, int n, double lo, double hi) { return rd_of_max(mu, n, lo, hi, 0); }",
    "mom": "static double rd_mom(const double *mu, int n, double lo, double hi) { return rd_of_max(mu, n, lo, hi, 1); }",
    "lom": "static double rd_lom(const double *mu, int n, double lo, double hi) { return rd_of_max(mu, n, lo, hi, 2); }",
}


def _c_mamdani_runtime(methods: set[str]) -> str:
    """The parts of :data:`C_MAMDANI` that ``methods`` call (C warns of unused static functions)."""
    keys = ["grid"] + [m for m in ("centroid", "bisector") if m in methods]
    if methods & {"som", "mom", "lom"}:
        keys += ["of_max"] + [m for m in ("som", "mom", "lom") if m in methods]
    return "\n\n".join(C_MAMDANI[k] for k in keys)


class _CPrinter(_Printer):
    """C99 spelling, scalar; the rd_* helpers of model.c.j2 give np.minimum/np.maximum's NaN
    semantics (C's fmin/fmax drop NaN)."""

    num = staticmethod(_c_num)

    def __init__(self, ref: Callable[[str], str] = lambda name: name, portable: bool = False) -> None:
        super().__init__(ref)
        # The lanes of a block use the rd_v* helpers: the same values as the SSE2 ones, spelt as
        # comparisons a vectoriser turns into blends (intrinsics would stop it).
        self.v = "v" if portable else ""

    def __call__(self, n: lower_.Node) -> str:
        if isinstance(n, lower_.Op) and n.fn in ("min", "max") or isinstance(n, lower_.Op) and n.fn.startswith("time_"):
            if n.fn.startswith("time_"):
                raise ValueError("time aggregates are lowered to Program.aggregates for C")  # _c_reduced
            # Folded left; a constant side (never NaN) takes the cheaper one-sided helper.
            out, out_const = self(n.args[0]), isinstance(n.args[0], lower_.Const)
            for a in n.args[1:]:
                code, const = self(a), isinstance(a, lower_.Const)
                v = self.v
                if const and not out_const:
                    out = f"rd_{v}{n.fn}c({out}, {code})"
                elif out_const and not const:
                    out = f"rd_{v}{n.fn}c({code}, {out})"
                else:
                    out = f"rd_{v}{n.fn}({out}, {code})"
                out_const = False
            return out
        return super().__call__(n)

    def op_pow(self, a: str, b: str) -> str: return f"pow({a}, {b})"
    def op_sq(self, a: str) -> str: return f"rd_sq({a})"
    def op_abs(self, a: str) -> str: return f"fabs({a})"
    def op_sqrt(self, a: str) -> str: return f"sqrt({a})"
    def op_exp(self, a: str) -> str: return f"exp({a})"
    def op_log(self, a: str) -> str: return f"log({a})"
    def op_pmin(self, a: str, b: str) -> str: return f"rd_{self.v}min2({a}, {b})"
    def op_fmin(self, a: str, b: str) -> str: return f"rd_{self.v}min({a}, {b})"
    def op_fmax(self, a: str, b: str) -> str: return f"rd_{self.v}max({a}, {b})"
    def op_unit(self, a: str) -> str: return f"rd_{self.v}maxc(rd_{self.v}minc({a}, 1.0), 0.0)"

    def op_step(self, x: str, edge: float, up: bool, lo: float, hi: float, scale: float) -> str:
        return f"((double)({x} {'>=' if up else '<='} {self.num(edge)}) + 0.0 * {x})"

    def op_spike(self, x: str, v: float, scale: float) -> str:
        return f"((double)({x} == {self.num(v)}) + 0.0 * {x})"

    def op_clamp_in(self, x: str, lo: float, hi: float, scale: float, can_bind: bool) -> str:
        return f"rd_{self.v}minc(rd_{self.v}maxc({x}, {self.num(lo)}), {self.num(hi)})"

    def op_clip_out(self, y: str, lo: float, hi: float, can_bind: bool) -> str:
        return f"rd_{self.v}maxc(rd_{self.v}minc({y}, {self.num(hi)}), {self.num(lo)})"

    def op_wtaver(self, num: str, den: str, default: float) -> str:
        return f"rd_wtaver({num}, {den}, {self.num(default)})"

    def op_cos(self, a: str) -> str: return f"cos({a})"
    def op_log10(self, a: str) -> str: return f"log10({a})"
    def op_sin(self, a: str) -> str: return f"sin({a})"
    def op_tan(self, a: str) -> str: return f"tan({a})"
    def op_asin(self, a: str) -> str: return f"asin({a})"
    def op_acos(self, a: str) -> str: return f"acos({a})"
    def op_atan(self, a: str) -> str: return f"atan({a})"
    def op_sinh(self, a: str) -> str: return f"sinh({a})"
    def op_cosh(self, a: str) -> str: return f"cosh({a})"
    def op_tanh(self, a: str) -> str: return f"tanh({a})"
    def op_floor(self, a: str) -> str: return f"floor({a})"
    def op_ceil(self, a: str) -> str: return f"ceil({a})"
    def op_atan2(self, a: str, b: str) -> str: return f"atan2({a}, {b})"
    def op_fmod(self, a: str, b: str) -> str: return f"fmod({a}, {b})"

    def op_select(self, a: str, b: str, x: str, y: str, cmp: str) -> str:
        return f"(({a} {cmp} {b}) ? {x} : {y})"

    def op_ifzero(self, a: str, b: str, v: float) -> str:
        return f"({b} == 0.0 ? {self.num(v)} : {a})"

    def op_fill(self, a: str, b: str, v: float) -> str:
        return f"rd_fill({a}, {b}, {self.num(v)})"

    def op_mamdani(self, *a: object) -> str:
        """A call of a static function that holds the output's fuzzy set in a fixed buffer of
        ``resolution`` doubles on the stack (nothing is allocated)."""
        *degrees, spec = a
        assert isinstance(spec, lower_.Mamdani)
        k = len(self.helpers)
        f, n = f"rd_mamdani_{k}", spec.resolution
        lines = []
        for r, (i0, t) in enumerate(spec.tables):
            if t:
                lines.append(f"static const double {f}_t{r}[{len(t)}] = {{{', '.join(map(self.num, t))}}};")
        args = ", ".join(f"double d{r}" for r in range(len(degrees)))
        lines += [f"/* {spec.method} of a Mamdani output over {n} points of [{spec.lo!r}, {spec.hi!r}] */",
                  f"static double {f}({args})", "{", f"    double mu[{n}];", "    int i;",
                  f"    for (i = 0; i < {n}; ++i) mu[i] = 0.0;"]
        for r, (i0, t) in enumerate(spec.tables):
            if not t:
                lines.append(f"    (void)d{r};  /* its term is 0 on the whole grid */")
                continue
            impl = _CPrinter(ref={"$d": f"d{r}", "$t": f"{f}_t{r}[i]"}.__getitem__)(spec.implication)
            agg = _CPrinter(ref={"$acc": f"mu[{i0} + i]", "$c": "c"}.__getitem__)(spec.aggregation)
            # A rule of degree 0 cuts every term to 0, which changes no aggregation (NaN passes),
            # where degrees stay in [0, 1] (spec.sparse).
            body = [f"for (i = 0; i < {len(t)}; ++i) {{", f"    const double c = {impl};",
                    f"    mu[{i0} + i] = {agg};", "}"]
            if spec.sparse:
                lines += [f"    if (d{r} != 0.0) {{", *(f"        {b}" for b in body), "    }"]
            else:
                lines += [f"    {b}" for b in body]
        lines += [f"    return rd_{spec.method}(mu, {n}, {self.num(spec.lo)}, {self.num(spec.hi)});", "}"]
        self.helpers.append("\n".join(lines))
        return f"{f}({', '.join(map(str, degrees))})"


def _code(n: lower_.Node, p: _Printer) -> str:
    """A statement's right-hand side, a chain's outer parentheses dropped."""
    code = p(n)
    return code[1:-1] if isinstance(n, lower_.Op) and n.fn in _CHAINS else code


def _stmts(sec: lower_.Section, p: _Printer, unread: set[str] | None = None) -> tuple[Stmt, ...]:
    """The section's statements spelt by ``p``; each value of ``unread`` marked used after its
    definition (C warns of a variable nothing reads)."""
    out = []
    for b in sec.binds:
        out.append(Stmt(b.kind, b.target, _code(b.node, p), b.comment))
        if unread is not None and b.kind == "def" and b.target in unread:
            out.append(Stmt("use", b.target, "", "read by explanations, not by an output"))
    return tuple(out)


def _unread(prog: lower_.Program, also: set[str]) -> set[str]:
    """The values no statement, output or reduction (nor ``also``) reads."""
    read = set(also) | {o.ident for o in prog.outputs}
    for sec in prog.sections:
        for b in sec.binds:
            read.update(lower_.refs(b.node))
    for r in ([prog.objective] if prog.objective else []) + list(prog.violations):
        read.update(lower_.refs(r.node))
    return {b.target for sec in prog.sections for b in sec.binds} - read


def _trajectory_keys(n: lower_.Node, params: set[str], out: list[str]) -> None:
    """The per-sample identifiers (not params) ``n`` reads, added to ``out`` in first-use order."""
    for name in lower_.refs(n):
        if name not in params and name not in out:
            out.append(name)


def _c_reduced(n: lower_.Node, p: _CPrinter, aggregates: list[Aggregate], names: _Namer) -> str:
    """A per-trajectory node for C: each time aggregate becomes one :class:`Aggregate` that the
    trajectory loop accumulates (the same aggregate twice, max(risk) in two places, is one)."""
    if isinstance(n, lower_.Op) and n.fn.startswith("time_"):
        kind = n.fn.removeprefix("time_")
        inner = p(n.args[0])
        for a in aggregates:
            if a.kind == kind and a.inner == inner:
                return a.ident
        ident = names(f"g_{kind}")
        aggregates.append(Aggregate(ident, kind, inner, len(aggregates), f"{kind} over time"))  # type: ignore[arg-type]
        return ident
    if isinstance(n, lower_.Op):
        return p(lower_.Op(n.fn, tuple(lower_.Ref(_c_reduced(a, p, aggregates, names)) if isinstance(a, lower_.Op)
                                       else a for a in n.args), n.meta))
    return p(n)


def _free_dead(sections: Sequence[lower_.Section], printed: Sequence[Section], keep: set[str]) -> tuple[Section, ...]:
    """The sections with each temporary deleted after the last statement that reads it.

    A numpy temporary of a large batch is megabytes; kept alive to the end of the function,
    every one of them is a fresh allocation (page faults included), which made the generated
    module 1.6-1.9x slower than freeing them step by step.
    """
    flat = [b for sec in sections for b in sec.binds]
    last: dict[str, int] = {}
    for k, b in enumerate(flat):
        last.setdefault(b.target, k)
        for name in lower_.refs(b.node):
            if name in last:
                last[name] = k
    free: dict[int, list[str]] = {}
    for name, k in last.items():
        if name not in keep:
            free.setdefault(k, []).append(name)
    out, k = [], 0
    for sec in printed:
        stmts = []
        for st in sec.stmts:
            stmts.append(Stmt(st.kind, st.target, st.code, st.comment, tuple(sorted(free.get(k, ())))))
            k += 1
        out.append(Section(sec.comment, tuple(stmts)))
    return tuple(out)


def _params(prog: lower_.Program, names: _Namer) -> tuple[ParamInfo, ...]:
    return tuple(ParamInfo(p.key, p.ident, names(f"{p.ident}_t"), p.index, _c_num(p.default), _c_num(p.lo),
                           _c_num(p.hi), _py_num(p.default), _py_num(p.lo), _py_num(p.hi), p.comment)
                 for p in prog.params)


def printed(prog: lower_.Program, target: Literal["python", "c"], name: str, *,
            keep: set[str] | None = None) -> Program:
    """The lowered program spelt for ``target`` (``keep``: Python identifiers no ``del`` may
    free besides the outputs and the values the reductions read)."""
    names = _Namer()
    names.used.update(b.target for sec in prog.sections for b in sec.binds)
    names.used.update(s.ident for s in (*prog.signals, *prog.params))
    params = _params(prog, names)
    if target == "python":
        over_time = {p.ident: p.ident_t for p in params}
        py = _PyPrinter()
        sections = tuple(Section(sec.comment, _stmts(sec, py)) for sec in prog.sections)
        red = _PyPrinter(over_time=over_time)
        objective = None if prog.objective is None else \
            Reduced(prog.objective.name, red(prog.objective.node), prog.objective.comment)
        constraints = tuple(Reduced(c.name, red(c.node), c.comment) for c in prog.violations)
        param_idents = {p.ident for p in params}
        traj: list[str] = []
        for r in ([prog.objective] if prog.objective else []) + list(prog.violations):
            _trajectory_keys(r.node, param_idents, traj)
        key_of = {n.name: key for key, n in prog.keyed if isinstance(n, lower_.Ref)}
        traj_keys = tuple(lower_.Slot(key_of[t], t, i, "") for i, t in enumerate(traj))
        sections = _free_dead(prog.sections, sections, {o.ident for o in prog.outputs} | set(traj) | (keep or set()))
        return Program(name, prog.source, prog.signals, params, prog.outputs, sections, objective, constraints,
                       traj_keys, (), prog.units, tuple(py.helpers))
    c = _CPrinter()
    unread = _unread(prog, set())
    sections = tuple(Section(sec.comment, _stmts(sec, c, unread)) for sec in prog.sections)
    # The batch entry runs the same statements over blocks of C_BLOCK points, every value an
    # array of lanes (params are shared): loops a compiler vectorises (min/max and selects
    # become blends). Printed again with lanes; the helpers it names are the ones printed above.
    shared = {p.ident for p in params}
    lanes = _CPrinter(ref=lambda name: name if name in shared else f"{name}[j]", portable=True)
    block = tuple(Section(sec.comment, _stmts(sec, lanes, unread)) for sec in prog.sections)
    aggregates: list[Aggregate] = []
    objective = None if prog.objective is None else \
        Reduced(prog.objective.name, _c_reduced(prog.objective.node, c, aggregates, names), prog.objective.comment)
    constraints = tuple(Reduced(r.name, _c_reduced(r.node, c, aggregates, names), r.comment) for r in prog.violations)
    return Program(name, prog.source, prog.signals, params, prog.outputs, sections, objective, constraints,
                   (), tuple(aggregates), prog.units, tuple(c.helpers), block)


# --------------------------------------------------------------------------- rendering


def _cq(text: str) -> str:
    """A C string literal of ``text``'s UTF-8 bytes: printable ASCII as itself, every other
    byte, and ``\\``, ``"`` and ``?`` (no trigraph can form), as a three-digit octal escape
    (three digits, so a following digit is never read into it)."""
    data = text.encode("utf-8", "surrogateescape")
    return '"' + "".join(chr(b) if 0x20 <= b < 0x7F and b not in b'\\"?' else f"\\{b:03o}" for b in data) + '"'


def _env() -> jinja2.Environment:
    import jinja2  # only to write a module: every CLI command imports this file (0.12 s saved)

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("riskdsl.compile", "templates"),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )
    env.filters["q"] = repr
    env.filters["cq"] = _cq
    env.filters["c_comment"] = _comment_text
    env.filters["py_doc"] = _doc_text
    return env


def _version() -> str:
    import riskdsl

    return riskdsl.__version__


# Names a struct field must not take: C and C++ keywords, and the lowercase object-like macros of
# standard headers a user may include beside ours (a name with an uppercase letter or a leading
# underscore is mangled anyway: NAN, INFINITY, NULL, EXIT_FAILURE, _Bool ...).
_RESERVED_FIELDS = _C_KEYWORDS | frozenset(
    "alignas alignof and and_eq asm bitand bitor bool catch char8_t char16_t char32_t class compl concept "
    "const_cast consteval constexpr constinit co_await co_return co_yield decltype delete dynamic_cast explicit "
    "export false friend mutable namespace new noexcept not not_eq nullptr operator or or_eq private protected "
    "public reinterpret_cast requires static_assert static_cast template this thread_local throw true try typeid "
    "typename using virtual wchar_t xor xor_eq complex imaginary errno math_errhandling stdin stdout stderr "
    "noreturn thread_local unreachable".split())

# Macro suffixes the header defines itself: no model name may take one.
_FIXED_MACROS = ("H", "VERSION", "N_SIGNALS", "N_PARAMS", "N_OUTPUTS", "N_CONSTRAINTS", "N_AGGREGATES", "OK",
                 "EPARAM", "ENULL", "ESIZE")


def _c_names(prog: Program) -> dict[str, list[str]]:
    """Every macro suffix and struct field of the C header, from one namespace each.

    Macros: ``SIGNAL_<K>``, ``PARAM_<K>``, ``PARAM_<K>_DEFAULT``, ``OUTPUT_<K>``,
    ``CONSTRAINT_<K>`` share one namer with the fixed ones, so ``param x`` beside ``param
    x_default`` gives ``PARAM_X_DEFAULT`` (x's default) and ``PARAM_X_DEFAULT_2`` (the other's
    index) instead of one macro defined twice. Fields keep the output key where it is a plain
    lowercase C identifier that no keyword or standard macro takes; others become ``f_<key>``.
    """
    macros = _Namer()
    macros.used.update(_FIXED_MACROS)

    def macro(kind: str, key: str, suffix: str = "") -> str:
        return macros(f"{kind}_{re.sub(r'[^A-Za-z0-9]+', '_', key).strip('_').upper()}{suffix}")

    out: dict[str, list[str]] = {"signal_macros": [], "param_macros": [], "param_default_macros": [],
                                 "output_macros": [], "constraint_macros": []}
    for sig in prog.signals:
        out["signal_macros"].append(macro("SIGNAL", sig.key))
    for prm in prog.params:
        out["param_macros"].append(macro("PARAM", prm.name))
        out["param_default_macros"].append(macro("PARAM", prm.name, "_DEFAULT"))
    for o in prog.outputs:
        out["output_macros"].append(macro("OUTPUT", o.key))
    for c in prog.constraints:
        out["constraint_macros"].append(macro("CONSTRAINT", c.name))
    fields = _Namer()
    fields.used.update(_RESERVED_FIELDS)
    out["fields"] = []
    for o in prog.outputs:
        plain = re.sub(r"\W+", "_", o.key, flags=re.ASCII)
        safe = re.fullmatch(r"[a-z][a-z0-9_]*", plain) is not None and plain not in _RESERVED_FIELDS
        out["fields"].append(fields(plain if safe else f"f_{plain}"))
    return out


def _header_name(name: str) -> str:
    """``name.h``, which the source #includes: quotes cannot be escaped in an #include, so the
    output stem must be a plain file name.

    Raises:
        EvalError: The stem holds other characters.
    """
    if re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.+-]*", name) is None:
        raise EvalError(f"the C output name {name!r} must be a plain file name (letters, digits, '_', '.', "
                        "'+', '-'): the source #includes its header by that name")
    return f"{name}.h"


def generate_python(model: ir.Model, name: str) -> str:
    """The standalone numpy module for ``model`` (``name``: the module's file stem)."""
    prog = printed(lower_.lower(model), "python", model_name(name))
    runtime = lower_.NUMPY_RUNTIME + (lower_.NUMPY_MAMDANI if prog.helpers else "")
    return _env().get_template("module.py.j2").render(prog=prog, version=_version(), runtime=runtime.strip("\n"))


def generate_c(model: ir.Model, name: str) -> tuple[str, str]:
    """The C99 source and header for ``model``.

    Symbols are prefixed ``riskdsl_<model_name(name)>_``, macros ``RISKDSL_<NAME>_``, and the
    source includes its header as ``"<name>.h"`` (``name``: the output file stem).
    """
    prog = printed(lower_.lower(model), "c", model_name(name))
    ctx = dict(
        prog=prog,
        block=C_BLOCK,
        version=_version(),
        prefix=f"riskdsl_{prog.name}",
        macro=f"RISKDSL_{prog.name.upper()}",
        header=_header_name(name),
        **_c_names(prog),
    )
    env = _env()
    return env.get_template("model.c.j2").render(
        **ctx, mamdani=_c_mamdani_runtime({m for m in ("centroid", "bisector", "som", "mom", "lom")
                                           if any(f"rd_{m}(mu" in h for h in prog.helpers)}) if prog.helpers else ""), \
        env.get_template("model.h.j2").render(**ctx)


# --------------------------------------------------------------------------- building and loading C


class CLibrary:
    """A generated C model built as a shared library and called through ctypes.

    ``lib(signals, params)`` evaluates a batch (one call into C for the whole batch) and returns
    every output, like the numpy evaluator (signals broadcast together; params are scalars).

    Attributes:
        lib: The loaded ``ctypes.CDLL``.
        c_eval: ``riskdsl_<name>_eval`` with its ctypes signature, for callers that prepare
            their own pointer arrays (no conversion per call).
        version: The riskdsl version that generated the library.
    """

    def __init__(self, path: Path, model: ir.Model, name: str) -> None:
        self.path = path
        self.model = model
        self.name = model_name(name)
        self.lib = ctypes.CDLL(str(path))
        self.c_eval = getattr(self.lib, f"riskdsl_{self.name}_eval")
        dp = ctypes.POINTER(ctypes.c_double)
        self.c_eval.argtypes = [ctypes.c_size_t, ctypes.POINTER(dp), dp, ctypes.POINTER(dp)]
        self.c_eval.restype = ctypes.c_int
        self.outputs = model.outputs
        self.c_score = getattr(self.lib, f"riskdsl_{self.name}_score")
        self.c_score.argtypes = [ctypes.c_size_t, ctypes.POINTER(dp), dp, dp, dp]
        self.c_score.restype = ctypes.c_int
        # A char array, not a pointer: read the bytes at its address.
        version = ctypes.c_char.in_dll(self.lib, f"riskdsl_{self.name}_version")
        self.version = ctypes.string_at(ctypes.addressof(version)).decode()

    def __call__(self, signals: Mapping[str, ArrayLike], params: Mapping[str, float] | None = None,
                 ) -> dict[str, Array]:
        """Evaluate every output over a batch.

        Raises:
            EvalError: A signal is missing, a param is unknown, or C reports a param out of range.
        """
        missing = [s for s in self.model.signals if s not in signals]
        if missing:
            raise EvalError(f"missing signal{'s' * (len(missing) > 1)}: {', '.join(missing)}")
        arrays = [np.ascontiguousarray(a, dtype=float).ravel()
                  for a in np.broadcast_arrays(*(np.asarray(signals[s], dtype=float) for s in self.model.signals))]
        n = arrays[0].size if arrays else 1
        pvals = self._params(params)
        outs = [np.empty(n) for _ in self.outputs]
        dp = ctypes.POINTER(ctypes.c_double)
        sig = (dp * max(len(arrays), 1))(*(a.ctypes.data_as(dp) for a in arrays))
        out = (dp * max(len(outs), 1))(*(o.ctypes.data_as(dp) for o in outs))
        rc = self.c_eval(n, sig, pvals.ctypes.data_as(dp), out)
        if rc != 0:
            raise EvalError(f"riskdsl_{self.name}_eval failed with code {rc} (1: a param is outside its range)")
        shape = np.broadcast_shapes(*(np.shape(signals[s]) for s in self.model.signals)) if arrays else ()
        return {k: o.reshape(shape) for k, o in zip(self.outputs, outs)}


    def score(self, signals: Mapping[str, ArrayLike], params: Mapping[str, float] | None = None
              ) -> tuple[Array, dict[str, Array]]:
        """The objective (NaN if the model has none) and each constraint's violation of a batch
        of trajectories sampled uniformly along the last axis: one ``_score`` call per trajectory.

        Raises:
            EvalError: As for ``__call__``, or the signals have no time axis.
        """
        missing = [s for s in self.model.signals if s not in signals]
        if missing:
            raise EvalError(f"missing signal{'s' * (len(missing) > 1)}: {', '.join(missing)}")
        given = [np.asarray(signals[s], dtype=float) for s in self.model.signals]
        shape = np.broadcast_shapes(*(np.shape(a) for a in given)) if given else (1,)
        if not shape:
            raise EvalError("the objective and constraints reduce the last axis (time) of the signals: "
                            "give arrays, not scalars")
        rows = [np.ascontiguousarray(np.broadcast_to(a, shape), dtype=float).reshape(-1, shape[-1]) for a in given]
        batch = int(np.prod(shape[:-1], dtype=int))
        pvals = self._params(params)
        objective = np.empty(batch)
        viol = np.empty((batch, max(len(self.model.constraints), 1)))
        dp = ctypes.POINTER(ctypes.c_double)
        for b in range(batch):
            row = [r[b] for r in rows]
            sig = (dp * max(len(row), 1))(*(r.ctypes.data_as(dp) for r in row))
            rc = self.c_score(shape[-1], sig, pvals.ctypes.data_as(dp), objective[b:].ctypes.data_as(dp),
                              viol[b].ctypes.data_as(dp))
            if rc != 0:
                raise EvalError(f"riskdsl_{self.name}_score failed with code {rc} (1: a param is outside its range)")
        names = [c.name for c in self.model.constraints]
        return objective.reshape(shape[:-1]), {k: viol[:, i].reshape(shape[:-1]) for i, k in enumerate(names)}

    def _params(self, params: Mapping[str, float] | None) -> Array:
        names = [p.ident.name for p in self.model.params]
        pvals = np.array([p.default for p in self.model.params] + [0.0], dtype=float)
        for k, v in (params or {}).items():
            if k not in names:
                raise EvalError(f"unknown param '{k}'{did_you_mean(k, names)}")
            pvals[names.index(k)] = float(v)
        return pvals


def build_c_library(model: ir.Model, workdir: str | os.PathLike[str], name: str = "model", *,
                    cc: str | None = None, flags: Sequence[str] = ("-O2",)) -> CLibrary:
    """Generate ``model`` as C, build it with ``cc FLAGS -shared -fPIC`` in ``workdir`` and load it.

    Args:
        model: The checked model.
        workdir: Directory for the sources and the shared library (created if missing).
        name: Output stem (symbol prefix ``riskdsl_<name>_``).
        cc: The C compiler; default ``$CC`` or ``cc``.
        flags: Extra compiler flags (default ``-O2``).

    Raises:
        RuntimeError: The compiler failed (its output is in the message).
    """
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    source, header = generate_c(model, name)
    (work / f"{name}.c").write_text(source, encoding="utf-8")
    (work / f"{name}.h").write_text(header, encoding="utf-8")
    lib = work / f"lib{model_name(name)}.so"
    cmd = [cc or os.environ.get("CC", "cc"), "-std=c99", *flags, "-shared", "-fPIC", "-o", str(lib),
           str(work / f"{name}.c"), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stdout}{done.stderr}")
    return CLibrary(lib, model, name)
