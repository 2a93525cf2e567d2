"""The ``safe-exo`` dispatch: one registration shape, one ``handler``, a description for every
subcommand, errors as one line with exit status 2."""

from __future__ import annotations

import argparse
import inspect
from pathlib import Path

import pytest

from agents import cli
from agents.errors import AgentInputError

CONTRACT = {"synthesize", "reproduce", "train", "compare", "verify"}


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


def test_every_subcommand_has_a_description_and_one_handler() -> None:
    subs = _subparsers(cli.build_parser())
    assert CONTRACT <= set(subs)
    assert "bench" not in subs  # benchmarks are not installed: `python -m benchmarks`
    for name, parser in subs.items():
        assert parser.description and len(parser.description) > 20, name
        handler = parser.get_default("handler")
        assert callable(handler), name
        assert list(inspect.signature(handler).parameters) == ["args"], name


def test_registration_functions_share_one_shape() -> None:
    for add in cli.SUBCOMMANDS:
        assert add.__name__.startswith("add_") and add.__name__.endswith("_parser")
        assert list(inspect.signature(add).parameters) == ["subparsers"], add.__name__


@pytest.mark.parametrize("name", sorted(CONTRACT))
def test_help_prints_the_description(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    description = _subparsers(cli.build_parser())[name].description
    with pytest.raises(SystemExit) as exc:
        cli.main([name, "--help"])
    assert exc.value.code == 0
    # argparse rewraps the text: compare it with whitespace normalised
    assert " ".join(description.split()) in " ".join(capsys.readouterr().out.split())


def test_agent_errors_are_one_line_with_status_2(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def bad(args: argparse.Namespace) -> int:
        raise AgentInputError("seed must be an int >= 0, got -1")

    parser = cli.build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    _subparsers(parser)["train"].set_defaults(handler=bad)
    assert cli.main(["train"]) == 2
    err = capsys.readouterr().err
    assert err == "safe-exo: error: seed must be an int >= 0, got -1\n"


def test_unknown_subcommand_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["bench"])
    assert exc.value.code == 2
    assert "invalid choice: 'bench'" in capsys.readouterr().err


def test_every_option_with_a_default_shows_it_in_help() -> None:
    import argparse

    from agents.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        text = " ".join(p.format_help().split())
        assert "``" not in text and ":class:" not in text, name
        for action in p._actions:
            if action.default is None or action.default is False or not action.option_strings:
                continue
            if action.default == argparse.SUPPRESS:
                continue
            assert "default" in (p._get_formatter()._get_help_string(action) or ""), (
                name,
                action.option_strings,
            )


@pytest.mark.parametrize("command", ["reproduce", "verify"])
def test_an_out_folder_that_cannot_be_used_is_refused_before_any_work(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from agents.cli import main

    afile = tmp_path / "a-file"
    afile.write_text("keep me")
    for out in (afile, afile / "below"):
        argv = [command, "--out", str(out)] + (["--quick"] if command == "verify" else [])
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("error:") == 1 and str(afile) in err
    assert afile.read_text() == "keep me" and sorted(tmp_path.iterdir()) == [afile]


HEAVY = ("torch", "stable_baselines3", "cvxpy")

_PROBE = """
import json, sys
from agents.cli import main
try:
    main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "heavy": [m for m in %r if m in sys.modules]}))
"""


@pytest.mark.parametrize("command", [None, *sorted(_subparsers(cli.build_parser()))])
def test_help_imports_no_torch_sb3_or_solver(command: str | None) -> None:
    """``safe-exo --help`` and every subcommand's ``--help`` leave the heavy libraries
    unimported: they are imported inside the commands (a fresh interpreter, so nothing this
    test session imported counts)."""
    import json
    import subprocess
    import sys

    argv = [*([command] if command else []), "--help"]
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run(
        [sys.executable, "-c", _PROBE % (HEAVY,), *argv],
        capture_output=True,
        text=True,
        check=True,
        cwd=root,
        env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
    )
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report == {"code": 0, "heavy": []}
    assert "usage: safe-exo" in done.stdout


def test_ctrl_c_in_any_command_is_one_line_and_status_130(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = cli.build_parser()
    for name, sub in _subparsers(parser).items():

        def interrupted(_args: argparse.Namespace) -> int:
            raise KeyboardInterrupt

        sub.set_defaults(handler=interrupted)
        monkeypatch.setattr(cli, "build_parser", lambda: parser)
        argv = {
            "check-plant": ["x.toml"],
            "synthesize": ["--preset", "paper"],
            "robustness": ["--from", "x"],
        }.get(name, [])
        assert cli.main([name, *argv]) == 130, name
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"safe-exo {name}: interrupted; "), err
