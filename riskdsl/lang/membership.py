"""Membership functions: their parameters, their meaning, and the value a term stands for.

This is the catalogue of membership functions (parameters, checks, cores, breakpoints); what
each one computes is defined once, in the lowering (:func:`riskdsl.compile.lower.membership_node`).

NaN inputs give NaN memberships (every operation below propagates NaN), so a NaN signal makes
every output that depends on it NaN instead of silently looking safe.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class MfKind:
    """A membership function kind: parameter names and a validity check. ``pairs``: the
    parameters repeat, as ``params`` (``discrete(x1, y1, x2, y2, ...)``), at least once."""

    params: tuple[str, ...]
    doc: str
    check: Callable[[tuple[float, ...]], str | None]
    pairs: bool = False


def arity_problem(kind: MfKind, name: str, count: int) -> str | None:
    """Why ``count`` parameters do not fit ``kind`` (None if they do)."""
    if kind.pairs:
        n = len(kind.params)
        if count >= n and count % n == 0:
            return None
        listed = ", ".join(f"{p}{i}" for i in (1, 2) for p in (q.rstrip("1") for q in kind.params))
        return f"'{name}' takes pairs of parameters ({listed}, ...), at least one, got {count}"
    if count == len(kind.params):
        return None
    return f"'{name}' takes {len(kind.params)} parameters ({', '.join(kind.params)}), got {count}"


def _ordered(names: str, slopes: tuple[tuple[int, int], ...]) -> Callable[[tuple[float, ...]], str | None]:
    def check(p: tuple[float, ...]) -> str | None:
        if any(a > b for a, b in zip(p, p[1:])):
            return f"parameters must satisfy {' <= '.join(names)}, got {', '.join(_fmt(x) for x in p)}"
        # A slope from p[i] to p[j] is (x - p[i]) / (p[j] - p[i]): exact for the tiniest span,
        # but a span that overflows gives a slope of 0 everywhere (and inf / inf = NaN).
        for i, j in slopes:
            n1, n2, a, b = names[i], names[j], p[i], p[j]
            problem = gap_problem(b - a)
            if problem:
                return f"{n2} - {n1} = {_fmt(b - a)} {problem}: the parameters are too far apart"
        return None

    return check


def gap_problem(width: float) -> str | None:
    """Why a width ``hi - lo >= 0`` cannot be divided by (None if it can): it overflows."""
    if not math.isfinite(width):
        return "overflows"
    return None


def _gauss_check(p: tuple[float, ...]) -> str | None:
    sigma = p[1]
    if not sigma > 0:
        return f"sigma must be > 0, got {_fmt(sigma)}"
    # Evaluated as exp(-(x - mean)^2 / (2 sigma^2)): 2 sigma^2 must be a positive finite number
    # (0 gives 0 / 0 = NaN at the mean; inf gives inf / inf = NaN far from it).
    if not 0.0 < 2.0 * sigma * sigma < math.inf:
        return f"sigma = {_fmt(sigma)} is too {'small' if sigma < 1 else 'large'}: 2 sigma^2 {'underflows to 0' if sigma < 1 else 'overflows'}"
    return None


def _positive(index: int, what: str) -> Callable[[tuple[float, ...]], str | None]:
    def check(p: tuple[float, ...]) -> str | None:
        return None if p[index] > 0 else f"{what} must be > 0, got {_fmt(p[index])}"

    return check


def _nonzero(index: int, what: str) -> Callable[[tuple[float, ...]], str | None]:
    def check(p: tuple[float, ...]) -> str | None:
        return None if p[index] != 0 else f"{what} must not be 0"

    return check


def _gbell_check(p: tuple[float, ...]) -> str | None:
    return _positive(0, "width a")(p) or _positive(1, "slope b")(p)


def _in_order(names: tuple[str, ...], strict: bool = False, spans: tuple[tuple[int, int], ...] = ()
              ) -> Callable[[tuple[float, ...]], str | None]:
    """``p`` non-decreasing (increasing when ``strict``), and the spans ``p[j] - p[i]`` it
    divides by computable."""
    op = " < " if strict else " <= "

    def check(p: tuple[float, ...]) -> str | None:
        if any(a >= b if strict else a > b for a, b in zip(p, p[1:])):
            return f"parameters must satisfy {op.join(names)}, got {', '.join(_fmt(x) for x in p)}"
        for i, j in spans:
            problem = gap_problem(p[j] - p[i])
            if problem:
                return f"{names[j]} - {names[i]} = {_fmt(p[j] - p[i])} {problem}: the parameters are too far apart"
        return None

    return check


def _apart(what: str, circle: bool = False) -> Callable[[tuple[float, ...]], str | None]:
    """``p[0] != p[1]`` (either order), their distance computable and squarable (and, for a
    ``circle``, its square not 0: sqrt(r^2 - (x - c)^2) / r would be 0 at the top)."""
    def check(p: tuple[float, ...]) -> str | None:
        if p[0] == p[1]:
            return f"{what} must differ, got {_fmt(p[0])} twice"
        r = p[1] - p[0]
        if not math.isfinite(r * r):
            return f"{what} are too far apart: ({_fmt(p[1])} - {_fmt(p[0])})^2 overflows"
        if circle and abs(r * r) < sys.float_info.min:  # subnormal: sqrt(r^2) / r is not 1
            return f"{what} are too close: ({_fmt(p[1])} - {_fmt(p[0])})^2 underflows"
        return None

    return check


def _semiellipse_check(p: tuple[float, ...]) -> str | None:
    if not p[0] < p[1]:
        return f"parameters must satisfy start < end, got {_fmt(p[0])}, {_fmt(p[1])}"
    r = (p[1] - p[0]) / 2.0
    if not math.isfinite(r * r):
        return f"start and end are too far apart: the radius {_fmt(r)} squared overflows"
    if r * r < sys.float_info.min:  # subnormal: the middle's sqrt(r^2) / r is not 1
        return f"start and end are too close: the radius {_fmt(r)} squared underflows"
    return None


def _width_check(p: tuple[float, ...]) -> str | None:
    if not p[1] > 0:
        return f"width must be > 0, got {_fmt(p[1])}"
    return None


def _spike_check(p: tuple[float, ...]) -> str | None:
    # exp(-|10 / width * (x - center)|): 10 / width must be finite (inf * 0 = NaN at the centre).
    return _width_check(p) or (None if math.isfinite(10.0 / p[1]) else f"width {_fmt(p[1])} is too small: 10 / width overflows")


def _gauss2_check(p: tuple[float, ...]) -> str | None:
    for mean, sigma, which in ((p[0], p[1], "1"), (p[2], p[3], "2")):
        problem = _gauss_check((mean, sigma))
        if problem:
            return problem.replace("sigma", f"sigma{which}", 1)
    return None


def _binary_check(p: tuple[float, ...]) -> str | None:
    return None if p[1] in (1.0, -1.0) else f"direction must be 1 (1 from start up) or -1 (1 from start down), got {_fmt(p[1])}"


def _discrete_check(p: tuple[float, ...]) -> str | None:
    xs, ys = p[0::2], p[1::2]
    for a, b in zip(xs, xs[1:]):
        if not a < b:
            return f"the x values must increase strictly, got {_fmt(a)} then {_fmt(b)}"
    for y in ys:
        if not 0.0 <= y <= 1.0:
            return f"the y values must be in [0, 1], got {_fmt(y)}"
    return None


def _fmt(x: float) -> str:
    return f"{x:g}"


KINDS: dict[str, MfKind] = {
    "trap": MfKind(("a", "b", "c", "d"), "trapezoid: 0 up to a, rising to 1 at b, 1 to c, 0 from d", _ordered("abcd", ((0, 1), (2, 3)))),
    "tri": MfKind(("a", "b", "c"), "triangle: 0 at a, 1 at b, 0 at c", _ordered("abc", ((0, 1), (1, 2)))),
    "lshoulder": MfKind(("c", "d"), "open left shoulder: 1 up to c, falling to 0 at d", _ordered("cd", ((0, 1),))),
    "rshoulder": MfKind(("a", "b"), "open right shoulder: 0 up to a, rising to 1 at b and beyond", _ordered("ab", ((0, 1),))),
    "gauss": MfKind(("mean", "sigma"), "Gaussian exp(-(x-mean)^2 / (2 sigma^2))", _gauss_check),
    "gbell": MfKind(("a", "b", "c"), "generalised bell 1 / (1 + |(x-c)/a|^(2b))", _gbell_check),
    "sigmoid": MfKind(("a", "c"), "sigmoid 1 / (1 + exp(-a (x-c)))", _nonzero(0, "slope a")),
    "singleton": MfKind(("v",), "1 exactly at v, 0 elsewhere", lambda p: None),
    # FuzzyLite's terms (their names in FuzzyLite in parentheses); formulas in docs/language.md.
    "rect": MfKind(("start", "end"), "rectangle (Rectangle): 1 on [start, end], 0 elsewhere",
                   _in_order(("start", "end"))),
    "ramp": MfKind(("start", "end"), "ramp (Ramp): 0 at start, rising linearly to 1 at end, either direction",
                   _apart("start and end")),
    "sshape": MfKind(("start", "end"), "S-shape (SShape): 0 up to start, a smooth S to 1 at end",
                     _in_order(("start", "end"), strict=True, spans=((0, 1),))),
    "zshape": MfKind(("start", "end"), "Z-shape (ZShape): 1 up to start, a smooth Z to 0 at end",
                     _in_order(("start", "end"), strict=True, spans=((0, 1),))),
    "pishape": MfKind(("a", "b", "c", "d"), "pi-shape (PiShape): sshape(a, b) times zshape(c, d)",
                      _in_order(("a", "b", "c", "d"), spans=((0, 1), (2, 3)))),
    "cosine": MfKind(("center", "width"), "raised cosine (Cosine): 1 at center, 0 from center -+ width/2",
                     _width_check),
    "concave": MfKind(("inflection", "end"), "concave (Concave): 1 from end on, 0.5 at inflection, either direction",
                      _apart("inflection and end")),
    "spike": MfKind(("center", "width"), "spike (Spike): exp(-|10 (x - center) / width|)", _spike_check),
    "gauss2": MfKind(("mean1", "sigma1", "mean2", "sigma2"),
                     "two-sided Gaussian (GaussianProduct): gauss(mean1, sigma1) left of mean1, 1 between, "
                     "gauss(mean2, sigma2) right of mean2", _gauss2_check),
    "sigdiff": MfKind(("left", "rising", "falling", "right"),
                      "difference of sigmoids (SigmoidDifference): |s(rising, left) - s(falling, right)|",
                      lambda p: None),
    "sigprod": MfKind(("left", "rising", "falling", "right"),
                      "product of sigmoids (SigmoidProduct): s(rising, left) s(falling, right)", lambda p: None),
    "arc": MfKind(("start", "end"), "quarter circle (Arc): 0 at start, 1 at end and beyond, either direction",
                  _apart("start and end", circle=True)),
    "semiellipse": MfKind(("start", "end"), "half ellipse (SemiEllipse) over [start, end], 1 at its middle",
                          _semiellipse_check),
    "binary": MfKind(("start", "direction"), "step (Binary): 1 for x >= start (direction 1) or x <= start (-1)",
                     _binary_check),
    "discrete": MfKind(("x1", "y1"), "points (Discrete): linear between (x, y) points, y1 before the first, yn after the last",
                       _discrete_check, pairs=True),
}

#: The kinds a Tsukamoto output's terms may have: monotone, with an inverse.
MONOTONE = ("ramp", "sigmoid", "sshape", "zshape", "concave", "arc")


def evaluate(kind: str, p: tuple[float, ...], x: Array, height: float = 1.0) -> Array:
    """Membership degree of ``x`` (any shape) in ``kind(p) height H``, in [0, H]; NaN stays NaN.

    The definition is :func:`riskdsl.compile.lower.membership_node`, the one every backend
    compiles; this evaluates it with the numpy printer.
    """
    from riskdsl.compile.numpy_eval import membership_function  # compile reads lang, not the reverse

    return membership_function(kind, tuple(p), height)(x)


def core(kind: str, p: tuple[float, ...], lo: float, hi: float) -> tuple[float, float]:
    """The interval where the membership is (closest to) 1, clipped to the range [lo, hi]
    (a term's ``height`` does not change it)."""
    if kind == "trap":
        a, b = p[1], p[2]
    elif kind == "tri":
        a = b = p[1]
    elif kind in ("lshoulder", "zshape"):
        a, b = lo, p[0]
    elif kind in ("rshoulder", "sshape"):
        a, b = p[1], hi
    elif kind in ("gauss", "cosine", "spike"):
        a = b = p[0]
    elif kind == "gbell":
        a = b = p[2]
    elif kind == "sigmoid":
        a = b = hi if p[0] > 0 else lo
    elif kind == "rect":
        a, b = min(p), max(p)
    elif kind in ("ramp", "concave", "arc"):  # 1 from `end` on, in the direction from the first parameter
        a, b = (p[1], hi) if p[0] < p[1] else (lo, p[1])
    elif kind == "pishape":
        a, b = p[1], p[2]
    elif kind == "gauss2":
        m1, s1, m2, s2 = p
        if m1 <= m2:
            a, b = m1, m2
        else:  # no plateau: the product of the two tails peaks between the means
            a = b = (m1 * s2 * s2 + m2 * s1 * s1) / (s1 * s1 + s2 * s2)
    elif kind == "semiellipse":
        a = b = p[0] / 2.0 + p[1] / 2.0
    elif kind == "binary":
        a, b = (p[0], hi) if p[1] > 0 else (lo, p[0])
    elif kind == "discrete":
        a, b = _discrete_core(p, lo, hi)
    elif kind in ("sigdiff", "sigprod"):
        a, b = _peak(kind, p, lo, hi)
    else:  # singleton
        a = b = p[0]
    a, b = min(max(a, lo), hi), min(max(b, lo), hi)
    return a, b


def _discrete_core(p: tuple[float, ...], lo: float, hi: float) -> tuple[float, float]:
    """The first run of points at the largest y (the function holds y1 before the first point
    and yn after the last)."""
    xs, ys = p[0::2], p[1::2]
    top = max(ys)
    i = ys.index(top)
    j = i
    while j + 1 < len(ys) and ys[j + 1] == top:
        j += 1
    return (lo if i == 0 else xs[i]), (hi if j == len(ys) - 1 else xs[j])


def _peak(kind: str, p: tuple[float, ...], lo: float, hi: float) -> tuple[float, float]:
    """Where ``kind(p)`` is largest over [lo, hi], on a grid: the first run of grid points
    within 1e-9 of the maximum (sigmoid differences and products have no closed form)."""
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        middle = p[0] / 2.0 + p[3] / 2.0
        return middle, middle
    xs = np.linspace(lo, hi, 4001)
    with np.errstate(all="ignore"):
        ys = np.nan_to_num(np.asarray(evaluate(kind, p, xs), dtype=float), nan=-1.0)
    near = ys >= ys.max() - 1e-9
    i = int(np.argmax(near))
    j = i
    while j + 1 < len(xs) and near[j + 1]:
        j += 1
    return float(xs[i]), float(xs[j])


def representative(kind: str, p: tuple[float, ...], lo: float, hi: float) -> float:
    """The crisp value a term stands for as a rule consequent: the middle of its core."""
    a, b = core(kind, p, lo, hi)
    middle = (a + b) / 2.0
    # a + b overflows for a core near the float limit; halving first is exact there.
    return middle if math.isfinite(middle) else a / 2.0 + b / 2.0


def breakpoints(kind: str, p: tuple[float, ...]) -> tuple[float, ...]:
    """Abscissae where the function's shape changes (used to probe coverage)."""
    if kind in ("gauss", "gbell", "sigmoid"):
        return ()
    if kind in ("sshape", "zshape", "semiellipse"):
        return (p[0], p[0] / 2.0 + p[1] / 2.0, p[1])
    if kind == "pishape":
        return (p[0], p[0] / 2.0 + p[1] / 2.0, p[1], p[2], p[2] / 2.0 + p[3] / 2.0, p[3])
    if kind == "cosine":
        return (p[0] - p[1] / 2.0, p[0], p[0] + p[1] / 2.0)
    if kind == "spike":
        return (p[0],)
    if kind == "gauss2":
        return (p[0], p[2])
    if kind in ("sigdiff", "sigprod"):
        return (p[0], p[3])
    if kind == "binary":
        return (p[0],)
    if kind == "discrete":
        return tuple(p[0::2])
    return p
