"""``python -m benchmarks [--quick] [--out DIR] [--only NAME ...]``: run the benchmark suites
(:mod:`benchmarks.runner`) and write a JSON and a Markdown table of ratios.

Run it from the repository root: ``benchmarks`` is not an installed package.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from benchmarks import runner
from benchmarks.report import render_markdown


def build_parser() -> argparse.ArgumentParser:
    """The options of ``python -m benchmarks``.

    :return: the parser.
    """
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks",
        description="Run the benchmark suites in one process; write benchmarks.json and a "
        "Markdown table of ratios, each between two figures measured side by side.",
    )
    parser.add_argument("--quick", action="store_true", help="short runs (about a minute)")
    parser.add_argument(
        "--out",
        type=Path,
        default=runner.DEFAULT_OUT,
        metavar="DIR",
        help=f"where to write benchmarks.json/.md (default {runner.DEFAULT_OUT})",
    )
    parser.add_argument(
        "--only",
        nargs="+",
        choices=list(runner.SUITES),
        metavar="NAME",
        help=f"run only these suites, of: {', '.join(runner.SUITES)}",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the suites, print the table, return the exit status.

    :param argv: the arguments (None: ``sys.argv[1:]``).
    :return: 0 if every suite ran, 1 if one is missing or failed.
    """
    args = build_parser().parse_args(argv)
    parts = ["python -m benchmarks"] + (["--quick"] if args.quick else [])
    if args.out != runner.DEFAULT_OUT:
        parts += ["--out", str(args.out)]
    if args.only:
        parts += ["--only", *args.only]
    report, status = runner.run_benchmarks(
        args.only, quick=args.quick, out=args.out, command=" ".join(parts)
    )
    print(render_markdown(report))
    print(f"wrote {Path(args.out) / 'benchmarks.json'} and {Path(args.out) / 'benchmarks.md'}")
    if report["failed"]:
        print(f"failed: {', '.join(report['failed'])}", file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())
