"""The ``safe-exo`` console script.

Every subcommand lives in its own module, which exposes one function of one shape,
``add_<name>_parser(subparsers) -> ArgumentParser``: it registers the subcommand's parser, with
a description for ``--help``, and sets ``handler``, a function of the parsed arguments that
returns the exit status. Heavy imports (torch, stable-baselines3) happen inside the handlers,
so a fast command such as ``safe-exo synthesize`` never pays for them. To add a subcommand,
write its ``add_<name>_parser`` and append it to :data:`SUBCOMMANDS`.

Errors of :mod:`shields` and :mod:`agents` (and unreadable files) are printed as
``safe-exo: error: <message>`` on stderr with exit status 2, without a traceback. Ctrl-C gives
one line, ``safe-exo <command>: interrupted; <what was kept>`` (the subcommand's
``interrupted`` default, if it sets one), and exit status 130.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable, Sequence
from typing import Any

from agents.comparison.compare import add_compare_parser
from agents.comparison.robustness import add_robustness_parser
from agents.errors import AgentError
from agents.paper.reproduce import add_reproduce_parser
from agents.paper.synthesize import add_synthesize_parser
from agents.training.train import add_train_parser
from agents.verification.check_plant import add_check_plant_parser
from agents.verification.verify import add_verify_parser

#: The subcommands, in the order ``--help`` lists them.
SUBCOMMANDS: tuple[Callable[[argparse._SubParsersAction], object], ...] = (
    add_synthesize_parser,
    add_check_plant_parser,
    add_reproduce_parser,
    add_train_parser,
    add_compare_parser,
    add_robustness_parser,
    add_verify_parser,
)


class _HelpFormatter(argparse.HelpFormatter):
    """Appends ``(default: X)`` to an option's help, unless the help already speaks of its
    default or there is none to show (None, False)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        nothing = action.default is None or action.default is False
        if nothing or action.default == argparse.SUPPRESS or "default" in text:
            return text
        return f"{text} (default: %(default)s)"


def _plain(text: str) -> str:
    """Docstring markup (````code````, ``:role:`x```) as plain text for a terminal."""
    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", text)
    return text.replace("``", "")


class _SubcommandParser(argparse.ArgumentParser):
    """Every subcommand's ``--help``: a plain-text description and each option's default.

    :param args: positional arguments of :class:`argparse.ArgumentParser`.
    :param kwargs: its keyword arguments.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        if kwargs.get("description"):
            kwargs["description"] = _plain(kwargs["description"])
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    """The ``safe-exo`` parser with every subcommand of :data:`SUBCOMMANDS`.

    :return: the parser; a parsed namespace carries the subcommand's ``handler``.
    """
    parser = argparse.ArgumentParser(
        prog="safe-exo",
        description="Estimator-based barrier shields for a human-exoskeleton benchmark.",
    )
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=_SubcommandParser
    )
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``safe-exo``.

    :param argv: the arguments (None: ``sys.argv[1:]``).
    :return: the exit status (argparse usage errors exit with 2).
    """
    args = build_parser().parse_args(argv)
    from shields.errors import ShieldError  # after parsing: --help imports no solver

    try:
        return args.handler(args)
    except (ShieldError, AgentError, OSError) as exc:
        print(f"safe-exo: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        kept = getattr(args, "interrupted", None) or "nothing more was written"
        print(f"\nsafe-exo {args.command}: interrupted; {kept}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
