"""Golden error messages of broken `.risk` files.

Each ``tests/data/bad/X.risk`` holds one mistake (its first comment says which) and
``X.err`` the exact stderr of ``riskdsl check tests/data/bad/X.risk`` run from the repository
root. Regenerate the goldens after a deliberate change of wording with::

    RISKDSL_REGEN=1 pytest tests/test_lang_errors.py

then read every changed ``.err`` (``git diff tests/data/bad``) before committing it.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

import riskdsl
from riskdsl import cli

ROOT = Path(__file__).resolve().parent.parent
BAD = ROOT / "tests" / "data" / "bad"
GOOD = ROOT / "tests" / "data" / "good"
BAD_FILES = sorted(BAD.glob("*.risk"))
REGEN = os.environ.get("RISKDSL_REGEN") == "1"

# `FILE:LINE:COL: error: MESSAGE`, the source line, the caret line.
DIAG = re.compile(r"^(?P<file>[^:\n]+\.risk):(?P<line>\d+):(?P<col>\d+): (?P<sev>error|warning): (?P<msg>.+)$")


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


# One BLAS thread: each process only imports numpy, and thread pools cost start-up time.
_ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _check(*paths: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "riskdsl", "check", *map(_rel, paths)], cwd=ROOT, env=_ENV,
                          capture_output=True, text=True, timeout=120)


def _one_by_one() -> dict[str, subprocess.CompletedProcess[str]]:
    """``riskdsl check FILE`` for each bad file, one process each (in parallel)."""
    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        return dict(zip((p.name for p in BAD_FILES), pool.map(_check, BAD_FILES)))


def _split(run: subprocess.CompletedProcess[str]) -> dict[str, subprocess.CompletedProcess[str]] | None:
    """A ``riskdsl check`` of every bad file at once, cut into each file's part of stderr: its
    diagnostics and its own summary line ``FILE: N errors``, which ends it (test_check_several_files:
    a check of several files prints each one's errors in turn). None when the cut fails."""
    if "Traceback" in run.stderr:
        return None
    parts, pos = {}, 0
    for path in BAD_FILES:
        summary = re.compile(rf"^{re.escape(_rel(path))}: \d+ errors?\n", re.M).search(run.stderr, pos)
        if summary is None:
            return None
        parts[path.name] = subprocess.CompletedProcess(run.args, run.returncode, run.stdout,
                                                       run.stderr[pos:summary.end()])
        pos = summary.end()
    return parts if pos == len(run.stderr) else None


@pytest.fixture(scope="module")
def runs() -> dict[str, subprocess.CompletedProcess[str]]:
    """``riskdsl check`` on every bad file, in a real process: one ``riskdsl check`` of all of them,
    each file's part of its stderr compared with the file's golden (0.8 s; a process per file took
    ~40 s of CPU, almost all of it starting Python and importing riskdsl 58 times). The exit status
    is that of the whole check, 1 as for each file alone; a file that checked would print ``ok`` on
    stdout, which every test requires to be empty. When the output cannot be cut (a crash), and to
    regenerate the goldens (the stderr of each file's own check, as the module's doc says), every
    file is checked in a process of its own."""
    done = None if REGEN else _split(_check(*BAD_FILES))
    if done is None:
        done = _one_by_one()
    if REGEN:
        for path in BAD_FILES:
            path.with_suffix(".err").write_text(done[path.name].stderr, encoding="utf-8")
    return done


def test_enough_distinct_bad_files() -> None:
    assert len(BAD_FILES) >= 18
    goldens = [p.with_suffix(".err").read_text(encoding="utf-8") for p in BAD_FILES]
    first_messages = [g.splitlines()[0].split(": error: ", 1)[-1] for g in goldens]
    assert len(set(first_messages)) == len(first_messages), "two bad files fail with the same message"


def test_every_golden_has_its_file() -> None:
    orphans = [p.name for p in BAD.glob("*.err") if not p.with_suffix(".risk").exists()]
    assert not orphans


@pytest.mark.parametrize("path", BAD_FILES, ids=lambda p: p.stem)
def test_check_matches_golden(path: Path, runs: dict[str, subprocess.CompletedProcess[str]]) -> None:
    run = runs[path.name]
    golden = path.with_suffix(".err").read_text(encoding="utf-8")
    assert run.returncode == 1, run.stderr
    assert "Traceback" not in run.stderr + run.stdout
    assert run.stdout == ""
    assert run.stderr == golden


@pytest.mark.parametrize("path", BAD_FILES, ids=lambda p: p.stem)
def test_golden_shape(path: Path) -> None:
    """Every diagnostic is `FILE:LINE:COL: error: MESSAGE`, its source line and a caret under
    the culprit, and the summary counts them."""
    lines = path.with_suffix(".err").read_text(encoding="utf-8").splitlines()
    heads = [i for i, text in enumerate(lines) if DIAG.match(text)]
    assert heads
    assert lines[-1] == f"{_rel(path)}: {len(heads)} error{'s' * (len(heads) > 1)}"
    for i in heads:
        m = DIAG.match(lines[i])
        assert m is not None
        assert m["sev"] == "error"
        source = (ROOT / m["file"]).read_text(encoding="utf-8").splitlines()
        line, col = int(m["line"]), int(m["col"])
        assert lines[i + 1] == "  " + source[line - 1]
        caret = lines[i + 2]
        assert re.fullmatch(r" *\^+", caret), caret
        assert caret.index("^") == col + 1  # two spaces of indent, 1-based column


@pytest.mark.parametrize("path", BAD_FILES, ids=lambda p: p.stem)
def test_library_raises_the_same_errors(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`riskdsl.load` raises one RiskCheckError that renders as the golden, summary aside;
    `check_file` returns the same errors and no model."""
    monkeypatch.chdir(ROOT)
    golden = path.with_suffix(".err").read_text(encoding="utf-8")
    body = golden.rsplit("\n", 2)[0]
    with pytest.raises(riskdsl.RiskCheckError) as info:
        riskdsl.load(_rel(path))
    assert str(info.value) == body
    result = riskdsl.check_file(_rel(path))
    assert result.model is None
    assert "\n".join(d.render() for d in result.errors) == body


def test_check_reports_every_error_at_once() -> None:
    golden = (BAD / "multiple_errors.err").read_text(encoding="utf-8")
    assert golden.count(": error: ") == 6


def test_check_several_files(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(ROOT)
    status = cli.main(["check", "rules/levels.risk", "tests/data/bad/unknown_term.risk", "tests/data/good/tree.risk"])
    out, err = capsys.readouterr()
    assert status == 1
    assert "rules/levels.risk: ok (1 output, 2 signals)" in out
    assert "tests/data/good/tree.risk: ok" in out
    assert err == (BAD / "unknown_term.err").read_text(encoding="utf-8")


def test_check_good_files_exit_0(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(ROOT)
    files = ["rules/levels.risk", *(_rel(p) for p in sorted(GOOD.glob("*.risk")))]
    assert cli.main(["check", *files]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    assert out.count(": ok (") == len(files)


def test_check_missing_file(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(ROOT)
    assert cli.main(["check", "tests/data/bad/no_such_file.risk"]) == 1
    err = capsys.readouterr().err
    assert err == ("error: cannot read 'tests/data/bad/no_such_file.risk': No such file or directory\n"
                   "tests/data/bad/no_such_file.risk: 1 error\n")


def test_check_usage_error_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        cli.main(["check"])
    assert info.value.code == 2
    assert "Traceback" not in capsys.readouterr().err


def test_deep_nesting_is_an_error_not_a_crash(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    # `x + x + ...` nests one level per `+` (parentheses alone add no tree level).
    Path("deep.risk").write_text("signal x\nlet a = " + " + ".join(["x"] * 3000) + "\n", encoding="utf-8")
    with pytest.raises(riskdsl.RiskCheckError) as info:
        riskdsl.load("deep.risk")
    # At the expression, not at 1:1 (issue 14).
    assert str(info.value).startswith("deep.risk:2:9: error: expression nested too deeply: more than 256 levels")
    Path("ok.risk").write_text("signal x\nlet a = " + " + ".join(["x"] * 250) + "\n", encoding="utf-8")
    riskdsl.load("ok.risk")


def test_escapes_in_strings_never_crash(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    Path("s.risk").write_text('signal t degC "Température \\x1 \\"hot\\" a\\\\b\\tc"\n', encoding="utf-8")
    result = riskdsl.check_file("s.risk")
    assert result.diagnostics == ()
    from riskdsl.lang.parse import parse_text

    doc = parse_text(Path("s.risk").read_text(encoding="utf-8"), "s.risk").decls[0].doc  # type: ignore[union-attr]
    assert doc == 'Température x1 "hot" a\\b\tc'
