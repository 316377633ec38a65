"""Mamdani engines: riskdsl's numpy evaluator and generated C against pyfuzzylite 8.

Mamdani engines that ship inside pyfuzzylite (read from the installed package) are imported with
``riskdsl.interop.import_file`` and evaluated on the same random points within their input
ranges by:

* riskdsl's numpy evaluator (the lowered program's numpy source: the fuzzy sets are built on
  FuzzyLite's grid in chunks of rows);
* the generated C (``cc -O2``, one ctypes call over the batch; each output's set in a stack
  buffer);
* pyfuzzylite 8's vectorised engine (one ``process()`` over the batch, as its own API does it).

Each is timed as the median of a few repetitions in this run; the ratio to pyfuzzylite is the
figure (machines here are noisy: read ratios, not times). The values must agree to 1e-9.

    python benchmarks/mamdani.py [--points 100000] [--repeat 3]

pyfuzzylite is installed with ``pip install --no-deps pyfuzzylite==8.0.6`` (see README.md).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
from evaluator import median_s  # benchmarks/, this script's folder, is on sys.path

ROOT = Path(__file__).resolve().parents[1]
FLOOR = 3.0  # numpy / pyfuzzylite on 100k points (issue 12)
ENGINES = ("mamdani/simple_dimmer", "mamdani/matlab/tipper", "mamdani/matlab/mam21", "mamdani/matlab/tank",
           "mamdani/octave/investment_portfolio",
           # chaining: rules read the degrees earlier rules gave an output's terms
           "mamdani/simple_dimmer_chained", "mamdani/laundry")


def run(name: str, points: int, repeat: int, work: Path) -> dict[str, float | str]:
    import fuzzylite as fl

    import riskdsl
    from riskdsl.compile.codegen import build_c_library
    from riskdsl.interop import import_file

    path = Path(fl.__file__).parent / "examples" / f"{name}.fll"
    risk = work / f"{path.stem}.risk"
    risk.write_text(import_file(path).text, encoding="utf-8")
    model = riskdsl.load(risk)
    engine = fl.FllImporter().from_file(path)
    rng = np.random.default_rng(0)
    values = {v.name: rng.uniform(v.minimum, v.maximum, points) for v in engine.input_variables}
    signals = {s: values[s] for s in model.ir.signals}
    outputs = [v.name for v in engine.output_variables]
    keys = {o: next(k for k in model.ir.outputs if k.endswith(f".{o}")) for o in outputs}

    def run_fl() -> dict[str, np.ndarray]:
        for v in engine.input_variables:
            v.value = values[v.name]
        engine.process()
        return {o: np.broadcast_to(np.asarray(engine.output_variable(o).value, dtype=float), (points,)) for o in outputs}

    ev = model.evaluator
    lib = build_c_library(model.ir, work / path.stem, path.stem)
    theirs, ours, c = run_fl(), ev(signals), lib(signals)
    diff = max(float(np.nanmax(np.abs(theirs[o] - ours[keys[o]]), initial=0.0)) for o in outputs)
    c_diff = max(float(np.nanmax(np.abs(c[keys[o]] - ours[keys[o]]), initial=0.0)) for o in outputs)
    nan_same = all(np.array_equal(np.isnan(theirs[o]), np.isnan(ours[keys[o]])) for o in outputs)
    fl_s = median_s(run_fl, repeat)
    np_s = median_s(lambda: ev(signals), repeat)
    c_s = median_s(lambda: lib(signals), repeat)
    step = next(s for s in model.ir.steps if getattr(s, "defuzz", "") in ("centroid", "bisector", "mom", "som", "lom"))
    return {"engine": name, "rules": len(step.rules), "resolution": step.resolution,
            "pyfuzzylite_s": fl_s, "numpy_s": np_s, "c_s": c_s,
            "ratio_numpy_vs_pyfuzzylite": fl_s / np_s, "ratio_c_vs_pyfuzzylite": fl_s / c_s,
            "max_abs_diff": diff, "c_max_abs_diff": c_diff, "nan_same": nan_same}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in ENGINES:
            r = run(name, args.points, args.repeat, Path(tmp))
            results.append(r)
            print(f"{name:38s} {r['rules']:3d} rules  pyfuzzylite {r['pyfuzzylite_s']:.3f} s  numpy {r['numpy_s']:.3f} s "
                  f"({r['ratio_numpy_vs_pyfuzzylite']:.1f}x)  C {r['c_s']:.3f} s ({r['ratio_c_vs_pyfuzzylite']:.1f}x)  "
                  f"|diff| <= {r['max_abs_diff']:.1e}, C {r['c_max_abs_diff']:.1e}, NaN alike {r['nan_same']}")
    worst = min(float(r["ratio_numpy_vs_pyfuzzylite"]) for r in results)
    ok = worst >= FLOOR and all(float(r["max_abs_diff"]) <= 1e-9 and r["nan_same"] for r in results)
    print(f"{args.points} points each; slowest numpy / pyfuzzylite = {worst:.1f} (floor {FLOOR})")
    print(json.dumps({"points": args.points, "engines": results, "worst_numpy_ratio": worst, "floor": FLOOR,
                      "floor_met": ok}))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
