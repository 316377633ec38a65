"""Memberships are exactly 1 on their core and at their vertices and exactly 0 outside their
support, in every backend: the vertex bug (``(x - a) * (1 / (b - a))`` gives 1 - 2^-53 at x = b
for about one span in seven) sat in numpy, CasADi and the generated C and Python alike, so the
backends' agreement could not see it; the exact values are the oracle here."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import riskdsl
from riskdsl.compile.casadi_expr import function
from riskdsl.compile.codegen import build_c_library, generate_python
from riskdsl.lang import membership

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False, allow_subnormal=False)


def _sorted(n: int) -> st.SearchStrategy[tuple[float, ...]]:
    return st.lists(finite, min_size=n, max_size=n).map(lambda v: tuple(sorted(v)))


def _exact(kind: str, p: tuple[float, ...]) -> list[tuple[float, float]]:
    """(x, membership) pairs the definition fixes exactly."""
    if kind == "trap":
        a, b, c, d = p
    elif kind == "tri":
        a, b, d = p
        c = b
    elif kind == "lshoulder":
        a = b = -np.inf
        c, d = p
    else:  # rshoulder
        a, b = p
        c = d = np.inf
    pts = [(x, 1.0) for x in (b, c, (b + c) / 2) if np.isfinite(x)]
    if a < b and np.isfinite(a):
        pts += [(a, 0.0), (a - 1.0, 0.0)]
    if c < d and np.isfinite(d):
        pts += [(d, 0.0), (d + 1.0, 0.0)]
    return pts


@settings(max_examples=300)
@given(st.sampled_from(["trap", "tri", "lshoulder", "rshoulder"]).flatmap(
    lambda k: _sorted({"trap": 4, "tri": 3, "lshoulder": 2, "rshoulder": 2}[k]).map(lambda p: (k, p))))
def test_numpy_membership_is_exact_at_vertices_core_and_outside(term: tuple[str, tuple[float, ...]]) -> None:
    kind, p = term
    for x, want in _exact(kind, p):
        assert float(membership.evaluate(kind, p, np.array([x]))[0]) == want, (kind, p, x)


def test_reported_case_rshoulder_0_49() -> None:
    # rshoulder(0, 49) at its vertex was 0.9999999999999999, so `x is not hi` fired with 1.1e-16.
    assert membership.evaluate("rshoulder", (0.0, 49.0), np.array([49.0]))[0] == 1.0


RULE_FILE = """
signal s 1
fis f {
  defuzz = wtsum
  input x [-2000, 2000] = s { TERMS }
  output y [0, 1] { one = 1 }
  OUTPUTS
  rules { RULES }
}
fis g {
  input x [0, 100] = s { hi = rshoulder(0, 49) }
  output y [0, 10] default 5 { big = 10 }
  rules { x is not hi => y is big }
}
"""


@pytest.fixture(scope="module")
def terms() -> list[tuple[str, tuple[float, ...]]]:
    rng = np.random.default_rng(11)
    out = []
    for i in range(40):
        kind = ["trap", "tri", "lshoulder", "rshoulder"][i % 4]
        n = {"trap": 4, "tri": 3, "lshoulder": 2, "rshoulder": 2}[kind]
        out.append((kind, tuple(sorted(float(v) for v in np.round(rng.uniform(-900, 900, n), int(rng.integers(0, 4)))))))
    return out


@pytest.fixture(scope="module")
def model(terms: list[tuple[str, tuple[float, ...]]], tmp_path_factory: pytest.TempPathFactory) -> riskdsl.RiskModel:
    body = "  ".join(f"t{i} = {k}({', '.join(repr(v) for v in p)})" for i, (k, p) in enumerate(terms))
    outputs = "\n  ".join(f"output y{i} [0, 1] {{ one = 1 }}" for i in range(len(terms)))
    rules = "  ".join(f"x is t{i} => y{i} is one" for i in range(len(terms)))
    path = tmp_path_factory.mktemp("mf") / "mf.risk"
    path.write_text(RULE_FILE.replace("TERMS", body).replace("OUTPUTS", outputs).replace("RULES", rules),
                    encoding="utf-8")
    return riskdsl.load(path)


def _points(terms: list[tuple[str, tuple[float, ...]]]) -> tuple[np.ndarray, list[list[tuple[int, float]]]]:
    xs: list[float] = []
    want: list[list[tuple[int, float]]] = []
    for kind, p in terms:
        rows = []
        for x, mu in _exact(kind, p):
            rows.append((len(xs), mu))
            xs.append(x)
        want.append(rows)
    return np.array(xs), want


def _check(values: dict[str, np.ndarray], terms: list[tuple[str, tuple[float, ...]]], backend: str) -> None:
    _, want = _points(terms)
    for i, rows in enumerate(want):
        for k, mu in rows:
            assert values[f"f.y{i}"][k] == mu, (backend, terms[i], k)


def test_every_backend_is_exact(model: riskdsl.RiskModel, terms: list[tuple[str, tuple[float, ...]]],
                                tmp_path: Path) -> None:
    xs, _ = _points(terms)
    _check(model.evaluator({"s": xs}), terms, "numpy")
    gen = tmp_path / "mfgen.py"
    gen.write_text(generate_python(model.ir, "mfgen"), encoding="utf-8")
    spec = importlib.util.spec_from_file_location("mfgen", gen)
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    _check(mod.evaluate({"s": xs}), terms, "python")
    f = function(model.ir)
    cas = {k: np.array([float(f(s=x)[k]) for x in xs]) for k in model.ir.outputs}
    _check(cas, terms, "casadi")
    if shutil.which("cc") is None:
        pytest.skip("no C compiler")
    lib = build_c_library(model.ir, tmp_path / "c", "mf")
    _check(lib({"s": xs}), terms, "c")


def test_not_at_the_vertex_keeps_the_rule_silent(model: riskdsl.RiskModel) -> None:
    y = model.evaluator({"s": np.array([48.99999, 49.0, 49.00001])})["g.y"]
    # Below the vertex `not hi` is the only rule and fires: its value. At and above: no rule, the default.
    np.testing.assert_array_equal(y, [10.0, 5.0, 5.0])
    f = function(model.ir, outputs=["g.y"])
    assert float(f(s=49.0)["g.y"]) == 5.0


# --------------------------------------------------------------------------- every kind

# Some coordinates with 3 decimals, as engines are written: 1.158 - (-0.61) is not 2 * 0.884.
coord = st.floats(-100, 100, allow_nan=False, allow_infinity=False, allow_subnormal=False) | \
    st.floats(-100, 100).map(lambda v: round(v, 3))
width = st.floats(0.01, 50, allow_nan=False, allow_infinity=False)


def _ordered(n: int, strict: tuple[int, ...] = ()) -> st.SearchStrategy[tuple[float, ...]]:
    """``n`` sorted coordinates, with p[i] < p[i + 1] for each i in ``strict``."""
    return _sorted_coords(n).filter(lambda p: all(p[i] < p[i + 1] for i in strict))


def _sorted_coords(n: int) -> st.SearchStrategy[tuple[float, ...]]:
    return st.lists(coord, min_size=n, max_size=n).map(lambda v: tuple(sorted(v)))


def _two_apart() -> st.SearchStrategy[tuple[float, ...]]:
    return st.tuples(coord, coord).filter(lambda p: p[0] != p[1])


def _discrete() -> st.SearchStrategy[tuple[float, ...]]:
    return st.lists(st.tuples(coord, st.floats(0, 1)), min_size=1, max_size=5, unique_by=lambda t: t[0]).map(
        lambda pts: tuple(v for x, y in sorted(pts) for v in (x, y)))


PARAMS: dict[str, st.SearchStrategy[tuple[float, ...]]] = {
    "trap": _ordered(4), "tri": _ordered(3), "lshoulder": _ordered(2), "rshoulder": _ordered(2),
    "gauss": st.tuples(coord, width), "gbell": st.tuples(width, st.floats(0.5, 5), coord),
    "sigmoid": st.tuples(st.floats(0.05, 20) | st.floats(-20, -0.05), coord), "singleton": st.tuples(coord),
    "rect": _ordered(2), "ramp": _two_apart(), "sshape": _ordered(2, (0,)), "zshape": _ordered(2, (0,)),
    "pishape": _ordered(4, (0, 2)), "cosine": st.tuples(coord, width), "concave": _two_apart(),
    "spike": st.tuples(coord, width), "gauss2": st.tuples(coord, width, coord, width),
    "sigdiff": st.tuples(coord, st.floats(0.05, 20), st.floats(0.05, 20), coord),
    "sigprod": st.tuples(coord, st.floats(0.05, 20), st.floats(-20, -0.05), coord),
    "arc": _two_apart(), "semiellipse": _ordered(2, (0,)), "binary": st.tuples(coord, st.sampled_from([-1.0, 1.0])),
    "discrete": _discrete(),
}


def _claims(kind: str, p: tuple[float, ...]) -> tuple[list[float], list[float]]:
    """(points where the definition says exactly 1, points where it says exactly 0)."""
    below, above = (lambda v: v - 1.0 - abs(v)), (lambda v: v + 1.0 + abs(v))
    if kind in ("trap", "tri", "rect", "pishape"):
        a, b, c, d = (p[0], p[1], p[1], p[2]) if kind == "tri" else (p[0], p[0], p[1], p[1]) if kind == "rect" else p
        # a rectangle is 1 at its ends, a ramp side 0 at its foot
        ends = [a] * (a < b) + [d] * (c < d)
        return [b, c, b / 2 + c / 2], [below(a), above(d), *ends]
    if kind == "lshoulder":
        return [p[0], below(p[0])], [p[1], above(p[1])] if p[0] < p[1] else [above(p[1])]
    if kind == "rshoulder":
        return [p[1], above(p[1])], [p[0], below(p[0])] if p[0] < p[1] else [below(p[0])]
    if kind in ("gauss", "cosine", "spike", "singleton"):
        zeros = [p[0] - p[1] / 2 - 1, p[0] + p[1] / 2 + 1] if kind == "cosine" else \
            [p[0] + 1.0, p[0] - 1.0] if kind == "singleton" else []
        return [p[0]], zeros
    if kind == "gbell":
        return [p[2]], []
    if kind in ("ramp", "arc", "concave"):
        s, e = p
        beyond = above(e) if s < e else below(e)
        before = below(s) if s < e else above(s)
        # An arc's start is FuzzyLite's sqrt(r^2 - (x - c)^2): ~1e-8 where that rounds above 0.
        return [e, beyond], {"ramp": [s, before], "arc": [before], "concave": []}[kind]
    if kind == "sshape":
        return [p[1], above(p[1])], [p[0], below(p[0])]
    if kind == "zshape":
        return [p[0], below(p[0])], [p[1], above(p[1])]
    if kind == "gauss2":
        return ([p[0], p[2], p[0] / 2 + p[2] / 2] if p[0] <= p[2] else []), []
    if kind == "semiellipse":  # its ends as FuzzyLite computes them: ~1e-8 or 0 (never NaN)
        return [], [below(p[0]), above(p[1])]
    if kind == "binary":
        inside, outside = (above(p[0]), below(p[0])) if p[1] > 0 else (below(p[0]), above(p[0]))
        return [p[0], inside], [outside]
    if kind == "discrete":
        xs, ys = p[0::2], p[1::2]
        return [x for x, y in zip(xs, ys) if y == 1.0], [x for x, y in zip(xs, ys) if y == 0.0]
    return [], []  # sigmoid, sigdiff, sigprod: never exactly 0 or 1 by definition


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(sorted(PARAMS)).flatmap(lambda k: PARAMS[k].map(lambda p: (k, p))), st.lists(coord, max_size=6))
def test_every_kind_is_exact_and_bounded(term: tuple[str, tuple[float, ...]], extra: list[float]) -> None:
    """Every kind: exactly 1 where its definition says 1 (core, vertices), exactly 0 where it says
    0 (outside its support, at its ends), and a number in [0, 1] at every finite point (its
    breakpoints and their neighbours included): semiellipse was NaN at its end, where
    r^2 - (x - c)^2 rounds below 0."""
    kind, p = term
    if membership.KINDS[kind].check(p) is not None:
        return
    ones, zeros = _claims(kind, p)
    probes = [*membership.breakpoints(kind, p), *ones, *zeros, *extra]
    probes += [np.nextafter(x, s) for x in list(probes) for s in (-np.inf, np.inf)]
    values = membership.evaluate(kind, p, np.array(probes, dtype=float))
    assert np.all((values >= 0.0) & (values <= 1.0)), (kind, p, [(x, v) for x, v in zip(probes, values) if not 0 <= v <= 1])
    assert all(v == 1.0 for v in membership.evaluate(kind, p, np.array(ones, dtype=float))), (kind, p, ones)
    assert all(v == 0.0 for v in membership.evaluate(kind, p, np.array(zeros, dtype=float))), (kind, p, zeros)


def test_semiellipse_is_not_nan_at_its_ends() -> None:
    """Found by the interop tests' random engines: r^2 - (x - c)^2 rounds to -1.1e-16 at 1.158,
    and the membership was NaN there; at (1, 1.438) it rounds above 0 (FuzzyLite's ~3e-8)."""
    assert membership.evaluate("semiellipse", (-0.61, 1.158), np.array([1.158, -0.61])).tolist() == [0.0, 0.0]
    assert 0.0 <= membership.evaluate("semiellipse", (1.0, 1.438), np.array([1.438]))[0] < 1e-7


@pytest.mark.parametrize(("kind", "params"), [("semiellipse", (0.0, 2.3e-161)), ("arc", (0.0, 2.6e-171)),
                                              ("arc", (1e-160, 0.0))])
def test_a_circle_whose_radius_squared_underflows_is_rejected(kind: str, params: tuple[float, ...]) -> None:
    """sqrt(r^2) / r is not 1 when r^2 is subnormal (semiellipse(0, 2.3e-161) was 1.004 at its
    middle, arc(0, 2.6e-171) 0 at its top): the checker refuses the parameters."""
    problem = membership.KINDS[kind].check(params)
    assert problem is not None and "underflows" in problem
