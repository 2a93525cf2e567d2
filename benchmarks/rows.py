"""The table's rows: one comparison of two figures measured side by side in the same run.

A row is ``suite, what, a_label, a, b_label, b, unit, ratio = a / b`` and optionally ``goal,
meets_goal, note`` (see :func:`make_row`). A benchmark module may return ``{"rows": [...]}`` in
this format; the modules that return another shape have an adapter here, named after the
suite, and :func:`generic_rows` covers any other result.
"""

from __future__ import annotations

from typing import Any

Row = dict[str, Any]


def make_row(
    suite: str,
    what: str,
    a: tuple[str, float | None],
    b: tuple[str, float | None],
    unit: str,
    *,
    ratio: float | None = None,
    goal: str | None = None,
    meets_goal: bool | None = None,
    note: str | None = None,
) -> Row:
    """One table row comparing ``a = (label, value)`` with ``b``.

    :param suite: the suite's name.
    :param what: what is measured.
    :param a: the first figure, ``(label, value)`` (value None: not measured).
    :param b: the second figure, measured side by side with ``a``.
    :param unit: the unit of both values.
    :param ratio: the ratio, used only when a value is missing (else ``a / b``).
    :param goal: the stated goal, as text (e.g. ``"≤ 2×"``).
    :param meets_goal: whether this run met it.
    :param note: a remark for the table.
    :return: the row.
    """
    if a[1] is not None and b[1] is not None:
        ratio = float(a[1]) / float(b[1])
    return {
        "suite": suite,
        "what": what,
        "a_label": a[0],
        "a": a[1],
        "b_label": b[0],
        "b": b[1],
        "unit": unit,
        "ratio": ratio,
        "goal": goal,
        "meets_goal": meets_goal,
        "note": note,
    }


# -- adapters: a module's result -> table rows ---------------------------------------------------
def env_rows(r: dict[str, Any]) -> list[Row]:
    """Rows of SafeExo-v0 vs Pendulum-v1 and the vector env (:mod:`benchmarks.bench_env`).

    :param r: the module's result.
    :return: the table rows.
    """
    claims = r.get("claims", {})
    rows = [
        make_row(
            "env",
            "SafeExo-v0 step vs Pendulum-v1 step (gymnasium.make)",
            ("SafeExo-v0", r["safeexo_us"]),
            ("Pendulum-v1", r["pendulum_us"]),
            "µs/step",
            goal="≤ 1×",
            meets_goal=claims.get("step_no_dearer_than_pendulum"),
            note=f"one reset {r['safeexo_reset_us']:.0f} µs",
        )
    ]
    for n, v in r["vector"].items():
        at_goal = int(n) == 64
        rows.append(
            make_row(
                "env",
                f"single env vs native vector env per env-step, N = {n}, episode resets included",
                ("single", r.get("safeexo_with_resets_us", r["safeexo_us"])),
                ("vector", v["us_per_env_step"]),
                "µs/env-step",
                goal="≥ 10×" if at_goal else None,
                meets_goal=claims.get("vector64_at_least_10x") if at_goal else None,
                note=(
                    f"without resets {v['speedup_vs_single_steady']:.3g}×"
                    if "speedup_vs_single_steady" in v
                    else None
                ),
            )
        )
    return rows


def shield_rows(r: dict[str, Any]) -> list[Row]:
    """Rows of the single-env shield (:func:`benchmarks.bench_shield.run_single`).

    :param r: the module's result.
    :return: the table rows.
    """
    t = r["third_order"]
    return [
        make_row(
            "shield",
            "shielded SafeExo-v0 step vs Pendulum-v1 step, single env (gymnasium.make)",
            ("shielded", r["shielded_us_per_step"]),
            ("Pendulum-v1", r["pendulum_us_per_step"]),
            "µs/step",
            goal=f"≤ {r['ratio_goal']:g}×",
            meets_goal=r["meets_goal"],
            note=(
                f"unshielded SafeExo-v0 {r['unshielded_us_per_step']:.3g} µs/step, so the "
                f"shield costs {r['ratio']:.2f}× it; clock {r['clock']}; by wall clock "
                f"{r['wall']['ratio_to_pendulum']:.2f}×"
            ),
        ),
        make_row(
            "shield",
            "shielded vs unshielded step, the third-order example (16 vertices, n = 3)",
            ("shielded", t["shielded_us_per_step"]),
            ("unshielded", t["unshielded_us_per_step"]),
            "µs/step",
            goal=f"≤ {t['ratio_goal']:.3g}× (2× the generated kernel's 2.22×)",
            meets_goal=t["meets_goal"],
            note=f"adds {t['added_us_per_step']:.3g} µs/step; clock {t['clock']}",
        ),
    ]


def vector_rows(r: dict[str, Any]) -> list[Row]:
    """Rows of the vector shield (:func:`benchmarks.bench_shield.run_vector`).

    :param r: the module's result.
    :return: the table rows.
    """
    goal, rows = r["goal"], []
    for c in r["cases"]:
        at_goal = c["num_envs"] == goal["num_envs"]
        rows.append(
            make_row(
                "vector",
                f"vector shield vs vector env, N = {c['num_envs']}",
                ("shield", c["shield_us_per_env_step"]),
                ("env", c["env_us_per_env_step"]),
                "µs/env-step",
                goal=f"≤ {goal['added_us_goal']:g} µs added" if at_goal else None,
                meets_goal=goal["meets_goal"] if at_goal else None,
                note=f"adds {c['added_us_per_env_step']:.3g} µs/env-step; clock {c['clock']}",
            )
        )
    return rows


def norm_rows(r: dict[str, Any]) -> list[Row]:
    """Rows of the composite norm vs the SDP oracle (:mod:`benchmarks.bench_norms`).

    :param r: the module's result.
    :return: the table rows.
    """
    rows = []
    for x in r["rows"]:
        # The budget of the redesign: three or more ellipsoids at batch 1 (the README's case).
        at_goal = x["case"] == GENERAL_GOAL_CASE and x["batch"] == 1
        us = x["us_per_call_into"] / x["batch"]
        rows.append(
            make_row(
                "norms",
                f"SDP oracle vs CompositeNorm.into, {x['case']}, batch {x['batch']}",
                ("oracle", 1e6 / x["oracle_evals_per_s"]),
                ("CompositeNorm", us),
                "µs/eval",
                goal=f"CompositeNorm ≤ {GENERAL_GOAL_US:g} µs" if at_goal else None,
                meets_goal=bool(us <= GENERAL_GOAL_US) if at_goal else None,
                note=f"max rel. error {x['max_rel_err_vs_oracle']:.1e}",
            )
        )
    return rows


#: The general composite norm (three ellipsoids) at batch 1 within this many µs.
GENERAL_GOAL_US = 20.0
GENERAL_GOAL_CASE = "hand n=3 N=3 auto"


def synthesis_rows(r: dict[str, Any]) -> list[Row]:
    """Rows of the synthesis times (:mod:`benchmarks.bench_synthesis`).

    :param r: the module's result.
    :return: the table rows.
    """
    p, t = r["paper"], r["third_order"]
    return [
        make_row(
            "synthesis",
            "synthesis time, third-order box plant vs the paper's plant",
            ("third order", t["median_s"]),
            ("paper", p["median_s"]),
            "s",
            note=f"{t['vertices']} vs {p['vertices']} vertices; first call {r['warmup_s']:.2f} s",
        )
    ]


def training_rows(r: dict[str, Any]) -> list[Row]:
    """Rows of PPO training throughput (:mod:`benchmarks.bench_training`): shielded vs
    unshielded on the training path (the goal), and the two training paths side by side. For
    a result of paired runs (it has ``ratio_ci95``) each row's ratio is the module's median of
    the pairs' ratios, and the note gives the pairs and the interval.

    :param r: the module's result.
    :return: the table rows.
    """
    sh, un = r["shielded_steps_per_s"], r["unshielded_steps_per_s"]
    row = make_row(
        "training",
        "PPO training throughput, shielded vs unshielded (SB3VecEnv path)",
        ("shielded", sh),
        ("unshielded", un),
        "steps/s",
        goal=f"≥ {r['ratio_goal']}×",
        meets_goal=r["meets_goal"],
    )
    if "ratio_ci95" in r:
        # Paired runs: the verdict is the median of the pairs' ratios, which the ratio of the
        # two median throughputs only approximates; the row shows the verdict's own figure.
        lo, hi = r["ratio_ci95"]
        row["ratio"] = r["ratio_shielded_over_unshielded"]
        row["note"] = (
            f"median of {r['rounds']} back-to-back pairs, 95% CI {lo:.3f}–{hi:.3f}×; "
            "throughputs are medians"
        )
    rows = [row]
    if "ratio_bookkeeping_over_unshielded" in r:
        spread = r["ratio_bookkeeping_spread"]
        row = make_row(
            "training",
            "PPO training throughput, the shield's bookkeeping alone (a fixed info['shield'], "
            "no arithmetic) vs unshielded (SB3VecEnv path)",
            ("bookkeeping", r["bookkeeping_steps_per_s"]),
            ("unshielded", un),
            "steps/s",
            note=f"the floor of any shield with this info schema; median of "
            f"{spread['pairs']} pairs, 95% CI {spread['ci95'][0]:.3f}–{spread['ci95'][1]:.3f}×",
        )
        row["ratio"] = r["ratio_bookkeeping_over_unshielded"]
        rows.append(row)
    by_path = r.get("steps_per_s")
    if isinstance(by_path, dict) and {"vector", "dummy"} <= set(by_path):
        for arm in ("shielded", "unshielded"):
            row = make_row(
                "training",
                f"PPO training throughput, {arm}: SB3VecEnv vs DummyVecEnv of single envs",
                ("SB3VecEnv", by_path["vector"][arm]),
                ("DummyVecEnv", by_path["dummy"][arm]),
                "steps/s",
            )
            if "ratio_ci95" in r:
                row["ratio"] = r["speedup_vector_over_dummy"][arm]
                row["note"] = "median of the rounds' ratios"
            rows.append(row)
    return rows


def generic_rows(suite: str, result: dict[str, Any]) -> list[Row]:
    """Rows in the table's format if the module gives them, else every ratio-like number.

    :param suite: the suite's name.
    :param result: the module's result.
    :return: the table rows.
    """
    given = result.get("rows")
    if (
        isinstance(given, list)
        and given
        and all(isinstance(x, dict) and {"what", "a", "b"} <= set(x) for x in given)
    ):
        return [
            make_row(
                suite,
                str(x["what"]),
                (str(x.get("a_label", "A")), x["a"]),
                (str(x.get("b_label", "B")), x["b"]),
                str(x.get("unit", "")),
                goal=x.get("goal"),
                meets_goal=x.get("meets_goal"),
                note=x.get("note"),
            )
            for x in given
        ]
    rows: list[Row] = []

    def walk(obj: Any, path: str) -> None:
        if isinstance(obj, dict):
            for k, v in obj.items():
                walk(v, f"{path}.{k}" if path else str(k))
        elif isinstance(obj, int | float) and not isinstance(obj, bool):
            if any(w in path.rsplit(".", 1)[-1].lower() for w in ("ratio", "speedup")):
                rows.append(make_row(suite, path, ("A", None), ("B", None), "", ratio=obj))

    walk(result, "")
    return rows
