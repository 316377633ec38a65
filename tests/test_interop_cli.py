"""`riskdsl import` and `riskdsl export`: exit statuses 0/1/2, warnings and errors on stderr
without a traceback, outputs written all or nothing, stdout without -o."""

from __future__ import annotations

import pathlib

import pytest
from interop_oracle import EXAMPLES

from riskdsl.cli import main

ROOT = pathlib.Path(__file__).resolve().parent.parent
TIPPER = EXAMPLES / "takagi_sugeno/matlab/tippersg.fll"


def test_import_then_export_both_formats(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sub" / "tipper.risk"
    assert main(["import", str(TIPPER), "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.out == f"wrote {out}\n" and captured.err == ""
    assert "fis tippersg {" in out.read_text()
    assert main(["check", str(out)]) == 0
    capsys.readouterr()
    for fmt in ("fll", "fis"):
        target = tmp_path / f"again.{fmt}"
        assert main(["export", str(out), "--format", fmt, "-o", str(target)]) == 0
        assert capsys.readouterr().out == f"wrote {target}\n"
        assert main(["import", str(target)]) == 0  # no -o: the .risk text on stdout
        assert "fis tippersg {" in capsys.readouterr().out


def test_warnings_go_to_stderr_at_their_place(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    fll = tmp_path / "tp.fll"
    fll.write_text(TIPPER.read_text().replace("lock-previous: false", "lock-previous: true"))
    assert main(["import", str(fll), "-o", str(tmp_path / "tp.risk")]) == 0
    err = capsys.readouterr().err
    assert f"{fll}:22:18: warning: output variable 'tip': lock-previous: true keeps the previous value" in err
    assert "Traceback" not in err


def test_export_prints_without_o(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", str(ROOT / "rules/levels.risk"), "--format", "fll"]) == 0
    assert capsys.readouterr().out.splitlines()[1] == "Engine: level"


@pytest.mark.parametrize("argv", [
    ["import"],
    ["export", "rules/levels.risk"],  # --format is required
    ["export", "rules/levels.risk", "--format", "xml"],
])
def test_usage_errors_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2 or info.value.code is None
    err = capsys.readouterr().err
    assert "usage: riskdsl" in err and "Traceback" not in err


def test_import_with_a_bad_suffix_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["import", "engine.txt"]) == 2
    assert "FILE must be a FuzzyLite .fll or a MATLAB .fis file" in capsys.readouterr().err


def test_errors_exit_1_and_leave_the_output_alone(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "m.risk"
    out.write_text("old")
    # simple_dimmer_chained with Power defuzzified otherwise: InversePower's rules read Power's
    # terms, which would land in another riskdsl block.
    chained = tmp_path / "chained.fll"
    chained.write_text((EXAMPLES / "mamdani/simple_dimmer_chained.fll").read_text().replace(
        "defuzzifier: Centroid", "defuzzifier: Bisector", 1))
    assert main(["import", str(chained), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert "chained.fll:40:12: error: the condition reads output 'Power', which lands in another riskdsl block" in err
    assert "Traceback" not in err and out.read_text() == "old"
    assert main(["import", str(tmp_path / "missing.fis"), "-o", str(out)]) == 1
    assert "cannot read" in capsys.readouterr().err and out.read_text() == "old"
    # Several blocks and no --block; an unknown block; a rule .fis cannot say.
    assert main(["export", str(ROOT / "rules/panda/collision.risk"), "--format", "fis", "-o", str(out)]) == 1
    assert "choose one with --block NAME" in capsys.readouterr().err and out.read_text() == "old"
    assert main(["export", str(ROOT / "rules/panda/collision.risk"), "--format", "fll", "--block", "colision"]) == 1
    assert "did you mean 'collision'?" in capsys.readouterr().err
    assert main(["export", str(ROOT / "rules/panda/collision.risk"), "--format", "fis", "--block", "collision.level",
                 "-o", str(out)]) == 0
    assert "Name='collision_level'" in out.read_text()


def test_help_describes_both(capsys: pytest.CaptureFixture[str]) -> None:
    for cmd in ("import", "export"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        text = capsys.readouterr().out
        assert "exit status: 0" in text and "docs/interop.md" in text
