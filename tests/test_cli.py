"""Tests of the moc command line: help, examples, errors."""

from __future__ import annotations

import subprocess
import sys

import pytest

from moc.cli import COMMANDS, build_parser, main


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "moc", *args], capture_output=True, text=True, timeout=120
    )


def test_help_lists_every_subcommand_with_an_example() -> None:
    result = _run("--help")
    assert result.returncode == 0
    for command in COMMANDS:
        assert command.words[0] in result.stdout
        assert command.example in result.stdout


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: " ".join(c.words))
def test_each_subcommand_help_shows_its_example(command: object) -> None:
    words = command.words  # type: ignore[attr-defined]
    result = _run(*words, "--help")
    assert result.returncode == 0, result.stderr
    assert "example:" in result.stdout
    assert command.example in result.stdout  # type: ignore[attr-defined]


def test_unknown_subcommand_is_a_usage_error() -> None:
    result = _run("frobnicate")
    assert result.returncode == 2
    assert "invalid choice" in result.stderr
    assert "sim" in result.stderr


def test_missing_required_argument_names_it(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["sim", "snapshot", "--out", "x.png"])
    assert exc.value.code == 2
    assert "--object" in capsys.readouterr().err


def test_validate_of_missing_folder_is_a_clear_error(
    tmp_path: object, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["model", "validate", str(tmp_path) + "/does-not-exist"])
    assert code == 2
    err = capsys.readouterr().err
    assert "does-not-exist" in err
