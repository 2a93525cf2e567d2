"""What a lane rule's constants cost: Python floats against 0-d arrays (``in_kinds``).

Run ``python -m benchmarks.bench_lanes [--quick]``. A batch's lane rules combine ``(N,)``
arrays with constants (a norm's matrix, the slab's width, the switch's thresholds). Numpy
converts a Python float operand on every call; a read-only 0-d float64 array is an array
operand, and the IEEE result is the same. So the rules read their constants through
:func:`shields.lane_constants.in_kinds`, 0-d arrays for a batch. This measures, side by side and
alternating (ABAB blocks, medians of the blocks):

* one multiplication of an ``(N,)`` array by a constant, both kinds, at N = 32 (the training
  batch) and N = 512;
* the composite norm of the exoskeleton's certificate over 64 lanes (what the slab bound
  evaluates each step at N = 32: both ends of its edge), with the constants of each kind.

Each pair of results is checked equal bit for bit before it is timed. Goal: the 0-d kind
costs less (ratio below 1), else the two kinds are not worth having.
"""

from __future__ import annotations

import argparse
import json
import statistics
import timeit
from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks.bench_norms import exo_ellipsoids
from benchmarks.rows import make_row
from shields.edge import edge_value, edge_weight
from shields.lane_algebra import matvec
from shields.lane_constants import in_kinds
from shields.norms import CompositeNorm

SIZES = (32, 512)
NORM_LANES = 64
#: The 0-d kind must cost less than this fraction of the Python-float kind.
RATIO_GOAL = 1.0


def _alternating(a: Callable[[], Any], b: Callable[[], Any], blocks: int) -> tuple[float, float]:
    """Median µs per call of ``a`` and ``b``, timed in alternating blocks."""
    a(), b()
    number = 2000
    ta: list[float] = []
    tb: list[float] = []
    for _ in range(blocks):
        ta.append(timeit.timeit(a, number=number) / number * 1e6)
        tb.append(timeit.timeit(b, number=number) / number * 1e6)
    return statistics.median(ta), statistics.median(tb)


def _same(x: Any, y: Any) -> None:
    if not np.array_equal(np.asarray(x), np.asarray(y)):
        raise AssertionError("the two kinds of constants gave different results")


def _row(
    what: str,
    unit: str,
    kinds: tuple[Callable[[], Any], Callable[[], Any]],
    labels: tuple[str, str],
    blocks: int,
    note: str | None = None,
) -> tuple[dict[str, Any], dict[str, float]]:
    """One rule run with either kind of constants: checked equal, timed alternating.

    :param what: the row's measurement.
    :param unit: its unit.
    :param kinds: the rule with Python-float constants, and with 0-d arrays.
    :param labels: the two kinds' names, in that order.
    :param blocks: timed blocks of each.
    :param note: the row's remark.
    :return: the table row (the 0-d kind over the Python floats) and the two figures.
    """
    with_floats, with_arrays = kinds
    _same(with_floats(), with_arrays())
    t_float, t_array = _alternating(with_floats, with_arrays, blocks)
    row = make_row(
        "lanes",
        what,
        (labels[1], t_array),
        (labels[0], t_float),
        unit,
        goal=f"< {RATIO_GOAL:g}×",
        meets_goal=t_array < RATIO_GOAL * t_float,
        note=note,
    )
    return row, {"float": t_float, "zero_d": t_array}


def run(quick: bool = False) -> dict[str, Any]:
    """Both measurements, as table rows.

    :param quick: fewer blocks.
    :return: ``{"rows": [...], "figures": {...}}``.
    """
    blocks = 5 if quick else 21
    rng = np.random.default_rng(0)
    rows, figures = [], {}
    c_float, c_array = in_kinds(1.2345)
    for n in SIZES:
        x = rng.normal(size=n)
        row, figures[f"multiply_{n}"] = _row(
            f"(N,) array times a constant, N = {n}",
            "µs/op",
            (lambda x=x: x * c_float, lambda x=x: x * c_array),
            ("Python float", "0-d array"),
            blocks,
        )
        rows.append(row)
    norm = CompositeNorm(exo_ellipsoids())
    floats, arrays = norm._pair  # its (T, edge parameters) in each kind: what squared_lanes reads
    closed = norm._closed
    lanes = [rng.normal(size=NORM_LANES), rng.normal(size=NORM_LANES)]

    def squared(constants: Any) -> Any:
        T, edge = constants
        w = matvec(T, lanes)
        return edge_value(w, edge, edge_weight(w, edge, closed))[0]

    row, figures["pair_norm_64"] = _row(
        f"composite norm (two ellipsoids) of {NORM_LANES} lanes, its constants as",
        "µs",
        (lambda: squared(floats), lambda: squared(arrays)),
        ("Python floats", "0-d arrays"),
        blocks,
        note="the slab bound's norm at N = 32 (both ends of the exoskeleton's edge)",
    )
    rows.append(row)
    return {"rows": rows, "figures": figures}


def main() -> None:
    """``python -m benchmarks.bench_lanes [--quick]``: print the rows."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer blocks")
    result = run(quick=parser.parse_args().quick)
    print(json.dumps(result["figures"], indent=2))
    for row in result["rows"]:
        print(
            f"{row['what']}: {row['a_label']} {row['a']:.3g} {row['unit']}, "
            f"{row['b_label']} {row['b']:.3g}, ratio {row['ratio']:.2f}"
        )


if __name__ == "__main__":
    main()
