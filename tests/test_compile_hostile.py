"""Code generation from hostile input: paths that try to inject C or break Python, names that
collide with C/C++ keywords and standard macros, huge expressions; the generated code built with
every warning as an error, as C99 and as C++, and run under the address and UB sanitizers on
edge inputs, against the numpy evaluator as the oracle."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import riskdsl
from riskdsl.compile.codegen import build_c_library, generate_c, generate_python
from riskdsl.lang.errors import EvalError

ROOT = Path(__file__).resolve().parent.parent
LEVELS = (ROOT / "rules" / "levels.risk").read_text(encoding="utf-8")
CC = shutil.which("cc")
CXX = shutil.which("c++") or shutil.which("g++")
STRICT = ("-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror")

needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler")

# Object-like macros of the C standard headers, C and C++ keywords.
MACROS = ["NAN", "INFINITY", "HUGE_VAL", "NULL", "RAND_MAX", "EXIT_FAILURE", "EXIT_SUCCESS", "FP_NAN", "EOF",
          "math_errhandling", "errno", "stdin", "BUFSIZ", "EDOM", "CHAR_BIT", "INT_MAX", "M_PI", "I", "complex"]
KEYWORDS = ["auto", "double", "int", "return", "static", "struct", "new", "this", "template", "bool", "true",
            "false", "class", "delete", "namespace", "operator", "private", "typename", "nullptr", "and", "or",
            "not", "xor", "_Bool", "asm", "restrict"]


def _hostile_dir(tmp: Path) -> Path:
    """A folder whose path, pasted into a C string, would run a shell command on load."""
    payload = 'a??/";__attribute__((constructor)) static void f(void){system("touch PWNED");} static char*s="'
    d = tmp.joinpath(*payload.split("/"), r"b\N{x}", '"""', "c*/d", "é??=")
    d.mkdir(parents=True)
    return d


@needs_cc
def test_hostile_path_does_not_inject_c(tmp_path: Path) -> None:
    d = _hostile_dir(tmp_path)
    rules = d / "levels.risk"
    rules.write_text(LEVELS, encoding="utf-8")
    model = riskdsl.load(rules)
    source, header = generate_c(model.ir, "levels")
    assert "??" not in source and "??" not in header  # no trigraph anywhere
    work = tmp_path / "build"
    lib = build_c_library(model.ir, work, "levels", flags=("-O1", *STRICT[1:]))  # -std=c99 is always given
    assert not (Path.cwd() / "PWNED").exists() and not (work / "PWNED").exists()
    # The source path survives byte for byte in the library's string.
    import ctypes

    src = ctypes.c_char.in_dll(lib.lib, "riskdsl_levels_source")
    assert ctypes.string_at(ctypes.addressof(src)).decode("utf-8") == model.ir.file
    out = lib({"likelihood": np.array([0.95]), "severity": np.array([0.9])})
    assert out["level"][0] == 6.0


def test_hostile_path_python_module_imports(tmp_path: Path) -> None:
    d = _hostile_dir(tmp_path)
    rules = d / "levels.risk"
    rules.write_text(LEVELS, encoding="utf-8")
    model = riskdsl.load(rules)
    path = tmp_path / "gen.py"
    path.write_text(generate_python(model.ir, "gen"), encoding="utf-8")
    spec = importlib.util.spec_from_file_location("gen_hostile", path)
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.SOURCE == model.ir.file
    assert mod.evaluate({"likelihood": 0.95, "severity": 0.9})["level"] == 6.0


def test_header_name_must_be_a_plain_file_name(tmp_path: Path) -> None:
    model = riskdsl.load(ROOT / "rules" / "levels.risk")
    with pytest.raises(EvalError, match="must be a plain file name"):
        generate_c(model.ir, 'x"; #include </etc/passwd')


def _colliding_model(tmp: Path) -> riskdsl.RiskModel:
    lines = ["scale a [0, 1] { lo = lshoulder(0.3, 0.7)  hi = rshoulder(0.3, 0.7) }",
             "scale b [0, 1] { lo = lshoulder(0.3, 0.7)  hi = rshoulder(0.3, 0.7) }",
             "param x = 0.25 in [0, 1]", "param x_default = 0.75 in [0, 1]", "param X = 0.5 in [0, 1]",
             "signal s 1", "let unused = 2 * s + x_default", "require sane: max(s) <= 1 + x + X"]
    for name in MACROS + KEYWORDS:
        lines.append(f"matrix {name}(a, b) -> [0, 1] {{\n  lo hi\n  lo 0 0.5\n  hi 0.5 1\n}}")
    path = tmp / "collide.risk"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return riskdsl.load(path)


@needs_cc
def test_names_that_are_keywords_or_macros_compile_as_c_and_cpp(tmp_path: Path) -> None:
    model = _colliding_model(tmp_path)
    source, header = generate_c(model.ir, "collide")
    (tmp_path / "collide.c").write_text(source, encoding="utf-8")
    (tmp_path / "collide.h").write_text(header, encoding="utf-8")
    # Every standard header a user might include beside ours, before and after it.
    user = ("#include <math.h>\n#include <stdlib.h>\n#include <stdio.h>\n#include <errno.h>\n#include <limits.h>\n"
            "#include <float.h>\n#include \"collide.h\"\nint main(void) { riskdsl_collide_outputs o; "
            "double s[RISKDSL_COLLIDE_N_SIGNALS + 1] = {0.4, 0.9, 0.2}; "
            "return riskdsl_collide_eval_point(s, NULL, &o) + (int)(o.f_NAN * 0); }\n")
    (tmp_path / "user.c").write_text(user, encoding="utf-8")
    done = subprocess.run([CC, *STRICT, "-O2", "-c", "collide.c", "-o", "collide.o"], cwd=tmp_path,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    done = subprocess.run([CC, *STRICT, "-O2", "user.c", "collide.o", "-lm", "-o", "user"], cwd=tmp_path,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    if CXX is not None:
        for args in (["-x", "c++", "-std=c++17", "collide.c"], ["-x", "c++", "-std=c++17", "user.c"]):
            done = subprocess.run([CXX, "-Wall", "-Wextra", "-pedantic", "-Werror", "-c", *args, "-o", "/dev/null"],
                                  cwd=tmp_path, capture_output=True, text=True)
            assert done.returncode == 0, done.stderr
    # Distinct macros: a param and its neighbour's default no longer share a name.
    defines = [line.split()[1] for line in header.splitlines() if line.startswith("#define ")]
    assert len(defines) == len(set(defines))
    assert "RISKDSL_COLLIDE_PARAM_X_DEFAULT 0.25" in header  # x's default, as its name says


@needs_cc
def test_colliding_names_evaluate_like_numpy(tmp_path: Path) -> None:
    model = _colliding_model(tmp_path)
    lib = build_c_library(model.ir, tmp_path / "c", "collide", flags=("-O2", *STRICT[1:]))
    rng = np.random.default_rng(0)
    sig = {k: rng.uniform(0, 1, 50) for k in model.signals}
    want = model.evaluator(sig)
    got = lib(sig)
    for k in want:
        np.testing.assert_allclose(got[k], want[k], rtol=0, atol=1e-12)
    sig_t = {k: v.reshape(5, 10) for k, v in sig.items()}
    _, want_v = model.evaluator.score(sig_t)
    _, got_v = lib.score(sig_t)
    np.testing.assert_allclose(got_v["sane"], want_v["sane"], rtol=0, atol=1e-12)


def test_long_sums_and_many_arguments_import_in_python(tmp_path: Path) -> None:
    terms = " + ".join(f"{i % 7} * s" for i in range(250))  # > 200: Python's parenthesis limit
    args = ", ".join(f"s + {i}" for i in range(300))
    path = tmp_path / "long.risk"
    path.write_text(f"signal s 1\nlet big = {terms} - s\nlet low = min({args})\n"
                    "scale a [0, 1] { lo = lshoulder(0.3, 0.7)  hi = rshoulder(0.3, 0.7) }\n"
                    "scale b [0, 1] { lo = lshoulder(0.3, 0.7)  hi = rshoulder(0.3, 0.7) }\n"
                    "matrix m(a, b) -> [0, 1] {\n  lo hi\n  lo 0 1\n  hi 1 1\n}\n"
                    "require r: max(big) + max(low) <= 1e9\n", encoding="utf-8")
    model = riskdsl.load(path)
    gen = tmp_path / "long_gen.py"
    gen.write_text(generate_python(model.ir, "long_gen"), encoding="utf-8")
    spec = importlib.util.spec_from_file_location("long_gen", gen)
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sig = {"s": np.array([[0.5, 2.0]]), "a": np.array([[0.1, 0.9]]), "b": np.array([[0.2, 0.8]])}
    np.testing.assert_allclose(mod.violations(sig)["r"], model.evaluator.score(sig)[1]["r"], rtol=0, atol=1e-9)


EDGES = [0.0, -0.0, 1.0, 0.5, 1e308, -1e308, float("inf"), float("-inf"), float("nan"), 5e-324, -5e-324, 0.3, 0.7]


@needs_cc
def test_sanitizers_on_edge_inputs_against_numpy(tmp_path: Path) -> None:
    model = riskdsl.load(ROOT / "rules" / "panda" / "offline.risk")
    source, header = generate_c(model.ir, "off")
    (tmp_path / "off.c").write_text(source, encoding="utf-8")
    (tmp_path / "off.h").write_text(header, encoding="utf-8")
    n_sig = len(model.signals)
    rng = np.random.default_rng(1)
    rows = np.array(EDGES)[rng.integers(0, len(EDGES), (64, n_sig))]
    rows[:13] = np.array(EDGES)[:, None]  # every edge in every signal at once too
    values = ", ".join(repr(float(v)).replace("inf", "INFINITY").replace("nan", "NAN") for v in rows.ravel())
    driver = (f'#include <math.h>\n#include <stdio.h>\n#include "off.h"\n'
              f"static const double v[] = {{{values}}};\n"
              "int main(void) {\n  riskdsl_off_outputs o; double viol[RISKDSL_OFF_N_CONSTRAINTS + 1]; double obj;\n"
              f"  const double *cols[{n_sig}]; double col[{n_sig}][64]; int i, j;\n"
              f"  for (i = 0; i < 64; ++i) {{\n    if (riskdsl_off_eval_point(v + {n_sig} * i, NULL, &o)) return 2;\n"
              "    printf(\"%.17g\\n\", o.risk);\n"
              f"    for (j = 0; j < {n_sig}; ++j) col[j][i] = v[{n_sig} * i + j];\n  }}\n"
              f"  for (j = 0; j < {n_sig}; ++j) cols[j] = col[j];\n"
              "  if (riskdsl_off_score(64, cols, NULL, &obj, viol)) return 3;\n"
              "  printf(\"%.17g\\n\", obj);\n  return 0;\n}\n")
    (tmp_path / "driver.c").write_text(driver, encoding="utf-8")
    # -g1: line tables only, which is what a sanitizer's report needs (file:line of every frame).
    # Full -g spent half of this build (~22 of ~47 s, gcc 12) tracking where each variable of the
    # generated eval_block lives; the code built and the checks inserted are the same.
    flags = [*STRICT, "-O1", "-g1", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
    done = subprocess.run([CC, *flags, "driver.c", "off.c", "-lm", "-o", "driver"], cwd=tmp_path,
                          capture_output=True, text=True)
    if done.returncode != 0 and "sanitize" in done.stderr:
        pytest.skip(f"no sanitizer runtime: {done.stderr[:200]}")
    assert done.returncode == 0, done.stderr
    run = subprocess.run(["./driver"], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    got = np.array([float(x) for x in run.stdout.split()])
    sig = {k: rows[:, i] for i, k in enumerate(model.signals)}
    want = model.evaluator(sig, outputs=(model.ir.risk,))[model.ir.risk]
    np.testing.assert_allclose(got[:64], want, rtol=0, atol=1e-12, equal_nan=True)
    obj = model.evaluator.score({k: v[None] for k, v in sig.items()})[0][0]
    np.testing.assert_allclose(got[64], obj, rtol=0, atol=1e-12, equal_nan=True)
