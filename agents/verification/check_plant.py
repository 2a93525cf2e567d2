"""``safe-exo check-plant FILE``: a plant file in physical terms, before any synthesis.

A plant file (:mod:`shields.problem`) states its constraint rows ``F`` and directions in the
observable canonical coordinates (4)-(5), ``A = [[-a1, 1, 0, ...], [-a2, 0, 1, ...], ...]``,
``bu = b``, ``c0 = e1``. Reading ``ẋ_m = -a_m x1 + x_{m+1} + b_m u`` from the top,
``x1 = y`` and ``x_{m+1} = ẋ_m + a_m y - b_m u``, so by induction

    ``x_m = y^(m-1) + a1 y^(m-2) + ... + a_{m-1} y - b1 u^(m-2) - ... - b_{m-1} u``

(:func:`coordinate_map`). A row ``f`` of ``F`` is then ``|Σ_d c_d y^(d) + Σ_d e_d u^(d)| <= 1``
with ``c = f Y`` and ``e = f U``, which this command prints as a limit on ``y``, ``ẏ``, ...
when it is one, and says so honestly when the coefficients move with the uncertain plant or
the row involves the input. It also prints the implied output limit ``|y| <= ū/|k|`` of (31)
and the closed-loop poles of the backup, all without a solver.

It is a gate: whatever ``safe-exo synthesize`` refuses before solving (a pole of a closed-loop
vertex above ``-alpha0``, an all-zero row of ``F``, an order-1 plant) is reported with
synthesize's own message and advice, and the command exits with 1. Vertices are numbered from
0, as ``[plant] vertices[i]`` of the file and synthesize's messages number them.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # imported by the command, so that --help starts fast
    import numpy as np

    from shields.problem import PlantFile

#: Relative size below which a coefficient of a row is a rounding residue, taken as zero.
ZERO_RTOL = 1e-9


def coordinate_map(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The canonical state in terms of the output and input derivatives, batched over vertices.

    ``x = Y @ (y, ẏ, ..., y^(n-1)) + U @ (u, u̇, ..., u^(n-1))`` along every trajectory of the
    observable canonical realisation of ``b(s)/a(s)``; ``Y`` is unit lower triangular.

    :param a: denominator coefficients ``(..., n)``.
    :param b: numerator coefficients ``(..., n)``.
    :return: ``(Y, U)``, each ``(..., n, n)``: ``Y[m, d] = a_{m-d}`` (``a_0 = 1``) for
        ``d <= m`` and ``U[m, d] = -b_{m-d}`` for ``d < m`` (0-based ``m``, ``d``).
    """
    import numpy as np

    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n = a.shape[-1]
    a0 = np.concatenate([np.ones((*a.shape[:-1], 1)), a], axis=-1)
    Y = np.zeros((*a.shape[:-1], n, n))
    U = np.zeros((*a.shape[:-1], n, n))
    for m in range(n):
        for d in range(m + 1):
            Y[..., m, d] = a0[..., m - d]
            if d < m:
                U[..., m, d] = -b[..., m - d - 1]
    return Y, U


def derivative_name(symbol: str, d: int) -> str:
    """``y``, ``ẏ``, ``ÿ``, ``y^(3)``, ...: the ``d``-th derivative of ``symbol``.

    :param symbol: ``"y"`` or ``"u"``.
    :param d: the order of the derivative.
    """
    if d <= 2:  # precomposed letters where Unicode has them (ẏ, ÿ, ü), so text search finds them
        return {"y": ("y", "\u1e8f", "\u00ff"), "u": ("u", "u\u0307", "\u00fc")}[symbol][d]
    return f"{symbol}^({d})"


def _g(v: float) -> str:
    return f"{v:.6g}"


def _interval(values: np.ndarray, scale: float = 0.0) -> list[float]:
    """``[min, max]`` of ``values``, with rounding residues below ``ZERO_RTOL * scale`` (and
    below that of the values themselves) snapped to zero and to a single point."""
    import numpy as np

    lo, hi = float(np.min(values)), float(np.max(values))
    tol = ZERO_RTOL * max(scale, abs(lo), abs(hi))
    lo, hi = (0.0 if abs(lo) <= tol else lo), (0.0 if abs(hi) <= tol else hi)
    return [lo, lo] if hi - lo <= tol else [lo, hi]


def _coef_text(iv: list[float]) -> str:
    return _g(iv[0]) if iv[0] == iv[1] else f"[{_g(iv[0])}, {_g(iv[1])}]"


Term = tuple[int, list[float], str]


def _combination(terms: list[Term]) -> str:
    """``[4, 12]·y + ẏ - 0.5·u``: a linear combination with interval coefficients."""
    out = ""
    for _, (lo, hi), name in terms:
        if lo == hi and lo < 0:
            sign, text = " - ", "" if lo == -1 else _g(-lo) + "·"
        else:
            sign, text = " + ", "" if lo == hi == 1 else _coef_text([lo, hi]) + "·"
        out += sign + text + name
    if not out:
        return "0"
    return out[3:] if out.startswith(" + ") else "-" + out[3:]


def _terms(coefs: np.ndarray, symbol: str, scale: np.ndarray | None = None) -> list[Term]:
    """The non-zero terms ``(d, interval, name)`` of coefficients ``(V, n)`` over the vertices.

    With ``scale`` (the size of the products that were summed into each coefficient), a
    coefficient below ``ZERO_RTOL * scale`` is a cancellation residue and dropped.
    """
    import numpy as np

    keep = []
    for d in range(coefs.shape[1]):
        size = float(np.abs(coefs[:, d]).max())
        if size > (0.0 if scale is None else ZERO_RTOL * float(scale[d])):
            keep.append((d, _interval(coefs[:, d]), derivative_name(symbol, d)))
    return keep


def _row(f: np.ndarray, Y: np.ndarray, U: np.ndarray, uncertain: list[str]) -> dict[str, Any]:
    """One constraint row ``|f x| <= 1`` (28) in physical terms."""
    import numpy as np

    c, e = f @ Y, f @ U  # (V, n): coefficients of y^(d) and u^(d) at each vertex
    y_terms = _terms(c, "y", (np.abs(f) @ np.abs(Y)).max(axis=0))
    u_terms = _terms(e, "u", (np.abs(f) @ np.abs(U)).max(axis=0))
    terms = y_terms[::-1] + u_terms[::-1]
    varies = any(iv[0] != iv[1] for _, iv, _ in terms)
    # x_m contains a_1..a_{m-1} and b_1..b_{m-1}: the row sees those up to its last non-zero x_m.
    top = int(np.nonzero(f)[0].max()) if np.any(f) else 0
    depends = [name for name in uncertain if int(name[1:]) <= top]
    text = f"|{_combination(terms)}| <= 1"
    limit = None
    if not terms:
        kind, note = "empty", "constrains nothing"
    elif varies:
        kind = "uncertain"
        note = (
            f"its coefficients depend on the uncertain {', '.join(depends)}: not one fixed "
            "limit on y and its derivatives, it differs across the plant's vertices"
        )
        if u_terms:
            note += ", and it involves the input"
    elif u_terms:
        kind = "input"
        note = (
            "it involves the input (numerator coefficients b enter these coordinates): a limit "
            "on the state, not on y and its derivatives alone"
        )
    elif len(y_terms) == 1:
        d, iv, name = y_terms[0]
        kind, limit = "limit", {"derivative": d, "bound": 1.0 / abs(iv[0])}
        text, note = f"|{name}| <= {_g(limit['bound'])}", f"a limit on {name}"
    else:
        kind, note = "combination", "a joint limit on a combination of y and its derivatives"
    return {
        "f": f.tolist(),
        "kind": kind,
        "text": text,
        "note": note,
        "limit": limit,
        "y_coefficients": [_interval(c[:, d]) for d in range(c.shape[1])],
        "u_coefficients": [_interval(e[:, d]) for d in range(e.shape[1])],
    }


def _symbolic(m: int) -> str:
    """``x_{m+1}`` in the plant's letters: ``ÿ + a1 ẏ + a2 y - b1 u̇ - b2 u``."""
    ys = [("" if d == m else f"a{m - d} ") + derivative_name("y", d) for d in range(m, -1, -1)]
    us = [f" - b{m - d} {derivative_name('u', d)}" for d in range(m - 1, -1, -1)]
    return " + ".join(ys) + "".join(us)


def describe(pf: PlantFile) -> dict[str, Any]:
    """Everything ``check-plant`` prints, as plain JSON data.

    :param pf: the plant file as read by :func:`shields.problem.read_plant_file`.
    :return: ``file``, ``name``, ``order``, ``transfer_function``, ``coefficients`` (interval
        of each ``a_i``, ``b_i``), ``uncertainty``, ``vertices``, ``coordinates``,
        ``constraints``, ``u_max``, ``k``, ``output_limit`` (ū/|k| of (31)), ``closed_loop``,
        ``alpha0``, ``directions``, ``defaults`` and ``refusal`` (synthesize's reason to refuse
        the plant before solving, None if there is none).
    """
    import numpy as np

    from shields.errors import ShieldError
    from shields.synthesis import precheck

    p = pf.problem
    try:
        # synthesize's own checks: one rule, so the two commands cannot disagree
        precheck(p)
        refusal = None
    except ShieldError as exc:
        refusal = str(exc)
    plant, n = p.plant, p.plant.order
    names = [f"a{i + 1}" for i in range(n)] + [f"b{i + 1}" for i in range(n)]
    vals = np.hstack([plant.a, plant.b])
    coefficients = {name: _interval(vals[:, i]) for i, name in enumerate(names)}
    uncertain = [name for name, iv in coefficients.items() if iv[0] != iv[1]]
    Y, U = coordinate_map(plant.a, plant.b)
    coords = [
        {
            "state": f"x{m + 1}",
            "symbolic": _symbolic(m),
            "numeric": _combination(_terms(Y[:, m], "y")[::-1] + _terms(U[:, m], "u")[::-1]),
        }
        for m in range(n)
    ]
    poles = np.linalg.eigvals(plant.closed_loop(p.k))
    slowest = poles.real.max(axis=1)
    directions = []
    for x in p.directions:
        yv = np.linalg.solve(Y, np.broadcast_to(x, (plant.n_vertices, n))[..., None])[..., 0]
        scale = float(np.abs(x).max() * np.abs(Y).max())
        directions.append(
            {
                "x": x.tolist(),
                "y_derivatives_at_zero_input": [_interval(yv[:, d], scale) for d in range(n)],
                "text": ", ".join(
                    f"{derivative_name('y', d)} = {_coef_text(_interval(yv[:, d], scale))}"
                    for d in range(n)
                ),
            }
        )
    return {
        "file": pf.source,
        "name": plant.name,
        "order": n,
        "transfer_function": _transfer_text(n),
        "coefficients": coefficients,
        "uncertainty": pf.uncertainty,
        "vertices": [
            {"a": a.tolist(), "b": b.tolist()} for a, b in zip(plant.a, plant.b, strict=True)
        ],
        "coordinates": coords,
        "constraints": [_row(f, Y, U, uncertain) for f in p.spec.F],
        "u_max": p.spec.u_max,
        "k": p.k,
        "output_limit": p.spec.u_max / abs(p.k),
        "closed_loop": {
            "slowest_pole_real_part": slowest.tolist(),
            "decays_at_alpha0": bool(np.all(slowest < -p.alpha0)),
        },
        "alpha0": p.alpha0,
        "directions": directions,
        "defaults": list(pf.defaults),
        "refusal": refusal,
    }


def _transfer_text(n: int) -> str:
    def poly(c: str, lead: bool) -> str:
        parts = [("s" if n == 1 else f"s^{n}")] if lead else []
        for i in range(1, n + 1):
            power = n - i
            s = "" if power == 0 else (" s" if power == 1 else f" s^{power}")
            parts.append(f"{c}{i}{s}")
        return " + ".join(parts)

    return f"P(s) = ({poly('b', False)}) / ({poly('a', True)})"


def render(info: dict[str, Any]) -> str:
    """The text report of :func:`describe`'s data.

    :param info: the output of :func:`describe`.
    :return: the lines to print.
    """
    n = info["order"]
    default = set(info["defaults"])
    lines = [
        f"plant '{info['name']}' from {info['file']}: order {n}, "
        f"{len(info['vertices'])} vertices ("
        + ("listed" if info["uncertainty"] == "vertices" else "corners of the intervals")
        + ")",
        f"transfer function (1): {info['transfer_function']}",
        "  " + "   ".join(f"{k} = {_coef_text(iv)}" for k, iv in info["coefficients"].items()),
        "vertices, numbered from 0 as in the file (the true plant is any convex combination):",
    ]
    lines += [
        f"  vertex {i}: a = [{', '.join(map(_g, v['a']))}]  b = [{', '.join(map(_g, v['b']))}]"
        for i, v in enumerate(info["vertices"])
    ]
    lines.append("observable canonical coordinates (4)-(5), in which F and the directions live:")
    lines += [f"  {c['state']} = {c['symbolic']}  =  {c['numeric']}" for c in info["coordinates"]]
    lines.append("state constraints |f_i x| <= 1 (28):")
    if not info["constraints"]:
        lines.append("  none (F = []): only the output limit of (31) below")
    for i, row in enumerate(info["constraints"]):
        lines.append(
            f"  f_{i + 1} = [{', '.join(map(_g, row['f']))}]: {row['text']}  ({row['note']})"
        )
    lines += [
        f"input bound (29): |u| <= ū = {_g(info['u_max'])}",
        f"backup u = k y with k = {_g(info['k'])}: the certified set keeps |y| <= ū/|k| = "
        f"{_g(info['output_limit'])} (31), so the backup never asks for more than ū",
    ]
    slowest = max(info["closed_loop"]["slowest_pole_real_part"])
    alpha0 = f"α0 = {_g(info['alpha0'])}" + (" (default)" if "synthesis.alpha0" in default else "")
    verdict = (
        "each vertex alone decays faster than α0 (necessary; (33) also needs one quadratic "
        "Lyapunov function common to all vertices, which synthesis checks)"
        if info["closed_loop"]["decays_at_alpha0"]
        else "some vertex is slower than α0, so (33) is infeasible (see below)"
    )
    lines.append(
        f"backup loop: slowest closed-loop pole real part {_g(slowest)} over the vertices; "
        f"{alpha0}: {verdict}"
    )
    head = "directions x_j of (32)"
    if "synthesis.directions" in default:
        rows = ", ".join(f"[{', '.join(map(_g, d['x']))}]" for d in info["directions"])
        head += f" (none given; suggested: [synthesis] directions = [{rows}])"
    lines.append(head + ", in physical terms with u = 0:")
    lines += [
        f"  x_{j + 1} = [{', '.join(map(_g, d['x']))}]: {d['text']}"
        for j, d in enumerate(info["directions"])
    ]
    if info["refusal"] is not None:
        lines.append(f"REFUSED: synthesize would refuse this plant: {info['refusal']}")
    return "\n".join(lines)


def add_check_plant_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``safe-exo check-plant FILE.toml [--json]``.

    :param subparsers: the ``add_subparsers()`` object of the ``safe-exo`` parser.
    :return: the subcommand's parser (its ``handler`` returns the exit status).
    """
    p = subparsers.add_parser(
        "check-plant",
        help="check a plant file and print it in physical terms (no synthesis)",
        description=(
            "Read a plant file strictly and print the plant in physical terms: the transfer "
            "function with each coefficient's interval, the vertices, the observable canonical "
            "coordinates, each constraint row of F as a limit on y, ẏ, ..., the input bound, "
            "the output limit ū/|k| of (31) and the directions. The plant file guide is under "
            "docs. Exit status: 0 if synthesize's checks before solving pass, 1 if synthesize "
            "would refuse the plant (its reason and advice are printed), 2 for an unreadable file."
        ),
    )
    p.add_argument("plant", type=Path, metavar="FILE.toml", help="the plant file (required)")
    p.add_argument(
        "--json", action="store_true", help="print one JSON object instead (default: text)"
    )
    p.set_defaults(handler=_run_check_plant)
    return p


def _run_check_plant(args: argparse.Namespace) -> int:
    from shields.problem import read_plant_file

    info = describe(read_plant_file(args.plant))
    print(json.dumps(info, ensure_ascii=False) if args.json else render(info))
    return 0 if info["refusal"] is None else 1
