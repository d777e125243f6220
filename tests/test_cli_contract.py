"""The CLI contract of issue 10: exit codes, --help, --version, the error boundary."""
from __future__ import annotations

import re

import pytest

import wipcas
from wipcas.cli import exitcodes
from wipcas.cli.app import DESCRIPTION, build_parser, main


def test_version(capsys):
    assert main(["--version"]) == 0
    out = capsys.readouterr().out.strip()
    assert out == f"wipcas {wipcas.__version__}"
    assert re.fullmatch(r"\d+\.\d+\.\d+\S*", wipcas.__version__)


def test_help_documents_exit_codes_and_a_whole_description(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for code, words in ((0, "completed"), (2, "usage or configuration"), (3, "fell"),
                        (4, "diverged"), (130, "interrupted")):
        assert re.search(rf"^\s*{code}\s+.*{words}", out, re.M), (code, out)
    assert DESCRIPTION.rstrip().endswith(".") and " ".join(DESCRIPTION.split()) in " ".join(out.split())
    assert "sim" in out and "claims" in out


def test_usage_error_returns_2_without_raising(capsys):
    assert main(["sim"]) == 2                      # --config/--out missing
    assert main(["nonsense"]) == 2
    assert "Traceback" not in capsys.readouterr().err


def test_outcome_exit_codes():
    assert [exitcodes.for_outcome(o) for o in ("settled", "completed", "fell", "diverged")] == [0, 0, 3, 4]
    with pytest.raises(ValueError, match="outcome"):
        exitcodes.for_outcome("exploded")


def test_every_subcommand_has_help():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert {"sim", "claims"} <= set(sub.choices)
    for name, p in sub.choices.items():
        assert p.description, name


def test_bad_format_names_the_option(tmp_path, capsys):
    rc = main(["sim", "--config", "scenarios/line_rk.toml", "--out", str(tmp_path / "r"),
               "--format", "gif"])
    assert rc == 2
    assert "--format = 'gif'" in capsys.readouterr().err
