"""Issue 12 items 5 and 6 (interop), FuzzyLite side: pyfuzzylite 8 is the oracle.

* Every example engine shipped inside the installed pyfuzzylite package (all 61) is read from
  there (never copied), imports, evaluates with riskdsl's numpy evaluator and agrees with
  pyfuzzylite (the .fll through its FllImporter, and the engine its .py builds) to 1e-9 on random
  points within the ranges, NaN exactly where pyfuzzylite gives NaN, and with the .fld reference
  file beside them to its printed precision; import -> export -> import is a fixed point (FLL,
  and .fis where the engine is one Mamdani or Sugeno block .fis can say); pyfuzzylite runs the
  exported FLL to riskdsl's values. takagi_sugeno/approximation's lock-previous (state kept from
  one evaluation to the next) is compared with it turned off, and the engine as it is equals that
  wherever the unlocked value is a number (``LOCK_PREVIOUS``; docs/interop.md, Known differences).
* Random seeded engines of every feature (every term kind with heights, norm, hedge in
  antecedents and consequents, ``any``, activation method, defuzzifier and resolution, Mamdani,
  Tsukamoto and Takagi-Sugeno with Function consequents, NaN and numeric defaults, lock-range,
  weights, nesting) agree with pyfuzzylite; engines whose activation is not General are run by
  pyfuzzylite point by point (it refuses vectors there).
"""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest
from interop_oracle import (
    example_files, fl, points, python_engine, random_fll, raw_engine, read_fld, rel, run, run_rows,
)

import riskdsl
from riskdsl.interop import ImportError_
from riskdsl.interop.fis import export_fis, import_fis_text
from riskdsl.interop.fll import export_fll, import_fll, import_fll_text
from riskdsl.lang.ir import FisStep

TOL = 1e-9
FLD_TOL = 5.000001e-10  # .fld values are printed with 9 decimals

# The examples with lock-previous: true, and the warning their import gives (riskdsl evaluates
# every point on its own: the value FuzzyLite keeps from the previous evaluation is not there).
LOCK_PREVIOUS = {"takagi_sugeno/approximation.fll": ("outputFx", "trueFx")}
# terms/discrete: its .fld was written by discrete.py, whose Discrete coordinates have full
# precision; the .fll prints them with 3 decimals (FuzzyLite's exporter), so the two engines
# differ by up to 7.6e-5 (measured; /tmp/fl_semantics.md section 0). riskdsl imports the .fll.
COARSE = {"terms/discrete.fll": 7.7e-5}

SUPPORTED = example_files()
# The 5 that map since chaining, values reading earlier outputs, fn terms and comparisons did.
NEWEST = ("mamdani/laundry.fll", "mamdani/simple_dimmer_chained.fll", "mamdani/simple_dimmer_inverse.fll",
          "takagi_sugeno/approximation.fll", "terms/function.fll")


def test_every_example_is_here() -> None:
    found = {rel(f) for f in example_files()}
    assert len(found) == 61 and set(NEWEST) | set(LOCK_PREVIOUS) | set(COARSE) <= found, len(found)


def load_text(text: str, tmp: pathlib.Path, name: str = "m.risk") -> riskdsl.RiskModel:
    path = tmp / name
    path.write_text(text, encoding="utf-8")
    return riskdsl.load(path)


def outputs_of(model: riskdsl.RiskModel) -> dict[str, str]:
    """FLL output name -> riskdsl output key (``BLOCK.OUT``), over every block."""
    return {o.key.split(".", 1)[1]: o.key for s in model.ir.steps if isinstance(s, FisStep) for o in s.outputs}


def evaluate(model: riskdsl.RiskModel, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """riskdsl's outputs by the FLL output's name."""
    out = model.evaluator({s: values[s] for s in model.signals})
    return {name: np.asarray(out[key], dtype=float) for name, key in outputs_of(model).items()}


def assert_close(got: dict[str, np.ndarray], want: dict[str, np.ndarray], tol: float = TOL) -> float:
    """Equal to ``tol``, NaN exactly where ``want`` is NaN; the worst difference."""
    worst = 0.0
    for k, w in want.items():
        g = np.broadcast_to(got[k], w.shape)
        nan = np.isnan(w)
        assert np.array_equal(np.isnan(g), nan), (k, "NaN at other points", np.flatnonzero(np.isnan(g) != nan)[:5])
        inf = np.isinf(w)
        assert np.array_equal(g[inf], w[inf]), (k, "infinite at other points")
        fin = ~nan & ~inf
        err = float(np.max(np.abs(g[fin] - w[fin]), initial=0.0))
        assert err <= tol, (k, err)
        worst = max(worst, err)
    return worst


# --------------------------------------------------------------------------- the shipped examples


def unlocked(engine: fl.Engine) -> fl.Engine:
    """The engine with lock-previous turned off on every output (riskdsl's evaluation)."""
    for ov in engine.output_variables:
        ov.lock_previous = False
    return engine


def kept_previous(values: np.ndarray) -> np.ndarray:
    """FuzzyLite's lock-previous over one vector from a fresh engine: each NaN replaced by the
    last number before it (NaN before the first)."""
    out, last = values.copy(), math.nan
    for i, v in enumerate(values):
        if math.isnan(v):
            out[i] = last
        else:
            last = v
    return out


def check_lock_previous(path: pathlib.Path, locked: dict[str, np.ndarray], free: dict[str, np.ndarray]) -> np.ndarray:
    """pyfuzzylite's values with lock-previous as the file has it equal those without it wherever
    the latter is a number, and exactly FuzzyLite's rule elsewhere: the locked outputs keep the last
    number before, and approximation's diffFx (not locked) is |outputFx - trueFx| of those. The
    points where some output differs."""
    assert set(LOCK_PREVIOUS[rel(path)]) == {"outputFx", "trueFx"}  # the rule below is approximation's
    want = {k: kept_previous(free[k]) for k in LOCK_PREVIOUS[rel(path)]}
    want["diffFx"] = np.where(np.isnan(free["diffFx"]), np.abs(want["outputFx"] - want["trueFx"]), free["diffFx"])
    differ = np.zeros(len(free["diffFx"]), dtype=bool)
    for k, y in locked.items():
        fin = np.isfinite(free[k])
        assert np.array_equal(y[fin], free[k][fin]), k  # the same wherever riskdsl's value is a number
        assert np.array_equal(y, want[k], equal_nan=True), k
        differ |= ~fin & ~np.isnan(y)
    return differ


@pytest.mark.parametrize("path", SUPPORTED, ids=rel)
def test_example_agrees_with_pyfuzzylite(path: pathlib.Path, tmp_path: pathlib.Path) -> None:
    text = path.read_text()
    imported = import_fll(path)
    model = load_text(imported.text, tmp_path)
    engine = fl.FllImporter().from_string(text)
    values = points(engine, 1500, np.random.default_rng(12))
    got = evaluate(model, values)
    py = python_engine(path)
    assert py is not None
    if rel(path) in LOCK_PREVIOUS:
        warned = [w.message for w in imported.warnings if "lock-previous: true" in w.message]
        assert len(warned) == len(LOCK_PREVIOUS[rel(path)]), warned
        locked, locked_py = run(engine, values), run(py, values)
        engine, py = unlocked(engine), unlocked(python_engine(path))  # type: ignore[arg-type]
        free = run(engine, values)
        # They differ only where riskdsl's value is NaN: x = 0 (sin(x)/x, and no NEAR term fires) and
        # x = 10 (no NEAR term fires), each twice among these 1,530 points, none of them first.
        differ = check_lock_previous(path, locked, free)
        assert sorted(values["inputX"][differ].tolist()) == [0.0, 0.0, 10.0, 10.0]
        assert np.array_equal(check_lock_previous(path, locked_py, run(py, values)), differ)
    assert assert_close(got, run(engine, values)) <= TOL
    assert_close(got, run(py, values), COARSE.get(rel(path), TOL))


@pytest.mark.parametrize("path", SUPPORTED, ids=rel)
def test_example_agrees_with_its_fld_file(path: pathlib.Path, tmp_path: pathlib.Path) -> None:
    model = load_text(import_fll(path).text, tmp_path)
    engine = fl.FllImporter().from_file(path)
    inputs, outputs, worst_input = read_fld(path.with_suffix(".fld"), engine)
    assert worst_input <= FLD_TOL  # the grid is what was printed
    got = evaluate(model, inputs)
    if rel(path) in LOCK_PREVIOUS:
        # The .fld was written in order from a fresh engine: its first row (x = 0) is NaN (nothing
        # before it), its last (x = 10, where no NEAR term fires) keeps the row before's outputFx,
        # 0.04, and diffFx follows. riskdsl gives NaN there (lock-previous is not mapped): that
        # row is compared with FuzzyLite's rule instead, every other row as it is.
        last = np.flatnonzero(inputs["inputX"] == 10.0)
        assert last.tolist() == [len(inputs["inputX"]) - 1]
        assert np.isnan(got["outputFx"][last]).all() and np.isnan(got["diffFx"][last]).all()
        assert outputs["outputFx"][last[0]] == outputs["outputFx"][last[0] - 1] == 0.04
        assert abs(outputs["diffFx"][last[0]] - abs(0.04 - got["trueFx"][last[0]])) <= FLD_TOL
        for k in ("outputFx", "diffFx"):
            got[k][last] = outputs[k][last]
    for k, y in outputs.items():
        nan, inf = np.isnan(y), np.isinf(y)
        assert np.array_equal(np.isnan(got[k]), nan), k
        assert np.array_equal(got[k][inf], y[inf]), k
        fin = ~nan & ~inf
        tol = COARSE.get(rel(path), FLD_TOL + 1e-13 * float(np.max(np.abs(y[fin]), initial=0.0)))
        assert np.max(np.abs(got[k][fin] - y[fin]), initial=0.0) <= tol, k
    if rel(path) in COARSE:  # the .py engine the .fld came from does reproduce it to the print
        py = python_engine(path)
        assert py is not None
        for k, y in run(py, inputs).items():
            nan = np.isnan(outputs[k])
            assert np.max(np.abs(y[~nan] - outputs[k][~nan]), initial=0.0) <= FLD_TOL


def _fis_reason(path: pathlib.Path) -> str | None:
    """Why an example cannot be written as .fis (None: it can)."""
    text = path.read_text()
    if text.count("RuleBlock:") > 1:
        return "a .fis system is one rule block"
    engine = fl.FllImporter().from_string(text)
    outputs = {ov.name for ov in engine.output_variables}
    for rule in (r for b in engine.rule_blocks for r in b.rules):
        words = rule.antecedent.text.split()
        if {w for w, nxt in zip(words, words[1:]) if nxt == "is"} & outputs:
            return r"FuzzyLite's chaining\): a .fis rule reads the inputs only"
    if " Function " in text:
        return (r"is a function term \(fn, FuzzyLite's Function\)" if "Centroid" in text else
                r"term 'diff' of output 'diffFx' reads output 'outputFx'")
    if "Tsukamoto" in text or "tsukamoto" in rel(path):
        return "Tsukamoto block"
    for kind in ("Arc", "SemiEllipse"):
        if f" {kind} " in text:
            return "which has no .fis membership function"
    return None


@pytest.mark.parametrize("path", SUPPORTED, ids=rel)
def test_example_round_trips(path: pathlib.Path, tmp_path: pathlib.Path) -> None:
    first = import_fll(path).text
    model = load_text(first, tmp_path)
    exported = export_fll(model.ir).text
    assert import_fll_text(exported, "exported.fll").text == first  # a fixed point
    # pyfuzzylite runs the exported engine to riskdsl's values (both clamp the inputs).
    engine = fl.FllImporter().from_string(exported)
    values = points(engine, 600, np.random.default_rng(3), outside=0.3)
    assert_close(evaluate(model, values), run(engine, values))
    # And through MATLAB's .fis where .fis can say the engine: a fixed point from there on, the
    # same values where a rule fires (MATLAB's default is the middle of the range).
    reason = _fis_reason(path)
    if reason is not None:
        with pytest.raises(ImportError_, match=reason):
            export_fis(model.ir)
        return
    fis_text = import_fis_text(export_fis(model.ir).text, "exported.fis").text
    fis_model = load_text(fis_text, tmp_path, "via_fis.risk")
    assert import_fis_text(export_fis(fis_model.ir).text, "again.fis").text == fis_text
    inside = points(engine, 600, np.random.default_rng(4))
    raw = run(raw_engine(exported), inside)
    via = evaluate(fis_model, inside)
    for k, y in raw.items():
        fired = np.isfinite(y)
        assert np.max(np.abs(via[k][fired] - y[fired]), initial=0.0) <= TOL


# --------------------------------------------------------------------------- random engines of every feature


def _oracle(text: str, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    engine = fl.FllImporter().from_string(text)
    if "activation: General" in text:
        return run(engine, values)
    return run_rows(engine, values)


def _random_cases() -> list[object]:
    cases: list[object] = []
    for seed in range(25):
        for kind in ("mamdani", "tsukamoto", "tsk"):
            cases.append(pytest.param(kind, seed, id=f"{seed}-{kind}"))
    return cases


@pytest.mark.parametrize(("kind", "seed"), _random_cases())
def test_random_engine_of_every_feature_agrees(kind: str, seed: int, tmp_path: pathlib.Path) -> None:
    rng = np.random.default_rng(1000 * seed + len(kind))
    text = random_fll(rng, seed, kind)
    imported = import_fll_text(text, f"random_{kind}{seed}.fll")
    model = load_text(imported.text, tmp_path)
    engine = fl.FllImporter().from_string(text)
    n = 300 if "activation: General" in text else 40
    values = _defined(engine, points(engine, n, rng))
    assert_close(evaluate(model, values), _oracle(text, values))
    exported = export_fll(model.ir).text
    assert import_fll_text(exported, "exported.fll").text == imported.text
    wide = _defined(engine, points(fl.FllImporter().from_string(exported), n, rng, outside=0.5))
    assert_close(evaluate(model, wide), _oracle(exported, wide))


def _defined(engine: fl.Engine, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``values`` without the points where one of pyfuzzylite's input terms is NaN at a number: a
    SemiEllipse or Arc at its very end, where its sqrt(r^2 - (x - c)^2) rounds below 0 (riskdsl's
    term is 0 there; docs/interop.md, Known differences). Only those terms, only at their ends."""
    keep = np.ones(len(next(iter(values.values()))), dtype=bool)
    for iv in engine.input_variables:
        x = values[iv.name]
        for t in iv.terms:
            with np.errstate(all="ignore"):
                bad = np.isnan(np.asarray(t.membership(np.clip(x, iv.minimum, iv.maximum)), dtype=float)) & ~np.isnan(x)
            if bad.any():
                assert isinstance(t, fl.SemiEllipse | fl.Arc), (iv.name, t)
                ends = np.clip(np.array([t.start, t.end]), iv.minimum, iv.maximum)
                assert np.isin(np.clip(x[bad], iv.minimum, iv.maximum), ends).all(), (iv.name, t, x[bad])
                keep &= ~bad
    return {k: v[keep] for k, v in values.items()}


def test_the_random_engines_cover_every_feature() -> None:
    """The 75 engines above draw every term kind, norm, hedge, activation and defuzzifier."""
    from interop_oracle import FL_ACTIVATIONS, FL_HEDGES, FL_INTEGRAL, FL_KINDS, FL_SNORMS, FL_TNORMS

    texts = [random_fll(np.random.default_rng(1000 * s + len(k)), s, k)
             for k in ("mamdani", "tsukamoto", "tsk") for s in range(25)]
    words = set(" ".join(texts).split())
    for name in (*FL_KINDS, *FL_TNORMS, *FL_SNORMS, *FL_INTEGRAL, *FL_ACTIVATIONS, *FL_HEDGES, "any", "Function",
                 "Linear", "Constant", "WeightedSum", "WeightedAverage", "Tsukamoto", "nan", "with"):
        assert name in words, name
    assert any("then" in t and any(f"is {h} o" in t for h in FL_HEDGES) for t in texts)  # consequent hedges
    assert math.isfinite(len(texts))
