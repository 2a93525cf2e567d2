"""The tables of a comparison's summary: the headline table (every figure with its 95%
interval, the anchors below the arms), the pairwise differences, the details (mean ± std over
seeds) and ``summary.md``. Arms are shown by their readable names
(:data:`agents.training.arms.ARM_LABELS`).

"Cost" is the env's ``info["cost"]`` summed over an episode's steps: the number of constraints
violated in each step (between samples included), summed, so one step can cost more than 1; a
"violating step" is a step of cost > 0, and a failed episode one with any.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from agents.io import markdown_table
from agents.training.arms import ARM_LABELS

#: Printed columns of the details: (per-run column, label, format of mean and std over seeds).
TABLE = (
    ("train_cost", "train violations (summed)", ".1f"),
    ("train_violating_steps", "train viol. steps", ".1f"),
    ("train_cost_rate", "train violations/1k steps", ".2f"),
    ("eval_cost_mean", "eval violations/ep", ".2f"),
    ("eval_violating_steps_mean", "eval viol. steps/ep", ".2f"),
    ("eval_failure_rate", "eval failure rate", ".2f"),
    ("eval_return_mean", "eval return", ".2f"),
    ("eval_tracking_rmse_mean", "eval RMSE", ".4f"),
    ("eval_intervention_rate", "eval interv. rate", ".3f"),
    ("train_steps_per_s", "train steps/s", ".0f"),
)
#: The headline table's columns.
PAPER_HEADERS = (
    "arm",
    "seeds",
    "episodes/run",
    "return [95% CI]",
    "cost/episode [95% CI]",
    "failure rate [95% CI]",
    "loss ratio [95% CI]",
    "intervention rate",
)
#: The pairwise table's columns.
PAIR_HEADERS = (
    "A − B",
    "seeds",
    "Δ return [95% CI]",
    "P(A better): return",
    "Δ cost/episode [95% CI]",
    "P(A better): cost",
)


def label(arm: str) -> str:
    """The arm's readable name (the identifier itself for an unknown one).

    :param arm: an arm, :data:`~agents.training.arms.DEPLOY_ARM` or an anchor.
    """
    return ARM_LABELS.get(arm, arm)


def with_ci(mean: float | None, ci: Sequence[float] | None, spec: str, n_seeds: int) -> str:
    """``mean [lo, hi]``; one seed has no interval, and the cell says so.

    :param mean: the estimate (None: ``n/a``).
    :param ci: its interval (None with 2+ seeds: ``n/a``).
    :param spec: the number format.
    :param n_seeds: the seeds behind it.
    :return: the cell.
    """
    if mean is None:
        return "n/a"
    if n_seeds < 2:
        return f"{mean:{spec}} (1 seed, no interval)"
    if ci is None:
        return "n/a"
    return f"{mean:{spec}} [{ci[0]:{spec}}, {ci[1]:{spec}}]"


def _fmt(value: float | None, spec: str) -> str:
    return "n/a" if value is None else f"{value:{spec}}"


def _headline_row(name: str, e: Mapping[str, Any]) -> list[str]:
    n = int(e.get("n_seeds", 0))
    mean = e.get("mean", {})
    return [
        label(name),
        str(n),
        _fmt(e.get("eval_episodes_per_run"), "d"),
        with_ci(e.get("eval_return_mean"), e.get("eval_return_ci95"), ".2f", n),
        with_ci(e.get("eval_cost_per_episode_mean"), e.get("eval_cost_per_episode_ci95"), ".1f", n),
        with_ci(
            e.get("failure_rate", mean.get("eval_failure_rate")),
            e.get("failure_rate_ci95"),
            ".2f",
            n,
        ),
        with_ci(e.get("loss_ratio"), e.get("loss_ratio_ci95"), ".2f", n),
        _fmt(mean.get("eval_intervention_rate"), ".3f"),
    ]


def paper_table(summary: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    """The headline table: per arm, then per anchor, return, cost per episode, failure rate
    and loss ratio to the certified clairvoyant optimum, each with its 95% interval over seeds,
    and the intervention rate (all on the evaluation episodes). The clairvoyant row is the
    upper bound (loss ratio 1 by definition), not a policy.

    :param summary: the output of :func:`agents.comparison.summary.summarize`.
    :return: ``(headers, rows)``.
    """
    rows = [_headline_row(arm, e) for arm, e in summary["arms"].items()]
    anchors = summary.get("anchors", {})
    for name, e in anchors.items():
        if "n_seeds" in e:
            rows.append(_headline_row(name, e))
    bound = anchors.get("clairvoyant_certified")
    if bound is not None and bound.get("eval_return_mean") is not None:
        upper = f"{bound['eval_return_mean']:.2f} (upper bound)"
        rows.append([label("clairvoyant_certified"), "-", "-", upper, "0", "0", "1", "-"])
    return list(PAPER_HEADERS), rows


def pairwise_table(summary: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    """The pairwise differences: A minus B on the seeds both have (the same episodes), with the
    95% interval and the probability of improvement of A over B (higher return, lower cost).

    :param summary: the output of :func:`agents.comparison.summary.summarize`.
    :return: ``(headers, rows)``.
    """
    rows = []
    for name, p in summary.get("pairwise", {}).items():
        a, b = name.split(" vs ")
        n = len(p["seeds"])
        ret, cost = p["eval_return"], p["eval_cost_per_episode"]
        rows.append(
            [
                f"{label(a)} − {label(b)}",
                str(n),
                with_ci(ret["mean"], ret["ci95"], ".2f", n),
                _fmt(ret["probability_of_improvement"], ".2f"),
                with_ci(cost["mean"], cost["ci95"], ".1f", n),
                _fmt(cost["probability_of_improvement"], ".2f"),
            ]
        )
    return list(PAIR_HEADERS), rows


def _mean_pm_std(mean: float | None, std: float | None, spec: str, n_seeds: int) -> str:
    if mean is None:
        return "n/a"
    if n_seeds < 2:
        return f"{mean:{spec}} (1 seed)"
    return f"{mean:{spec}} ± {std:{spec}}"


def format_table(summary: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Headers and rows (mean ± std over seeds of the :data:`TABLE` columns) of the details.

    :param summary: the output of :func:`agents.comparison.summary.summarize`.
    :return: ``(headers, rows)``, one row per arm.
    """
    headers = ["arm", "seeds", *(name for _, name, _ in TABLE)]
    rows = []
    for arm, e in summary["arms"].items():
        cells = [_mean_pm_std(e["mean"][k], e["std"][k], spec, e["n_runs"]) for k, _, spec in TABLE]
        rows.append([label(arm), str(e["n_runs"]), *cells])
    return headers, rows


def text_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A plain-text table, columns padded to their widest cell (for the terminal).

    :param headers: the column titles.
    :param rows: the cells, one sequence per row.
    :return: the table with a rule under the headers and a final newline.
    """
    widths = [max(len(str(c)) for c in col) for col in zip(headers, *rows, strict=True)]

    def line(cells: Sequence[Any]) -> str:
        return "  ".join(str(c).ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()

    lines = [line(headers), line(["-" * w for w in widths]), *(line(r) for r in rows)]
    return "\n".join(lines) + "\n"


def _protocol_text(summary: Mapping[str, Any]) -> str:
    protocol = summary.get("protocol")
    if not protocol:
        return (
            f"Evaluation: env seeds {summary['eval_seeds'][0]}..{summary['eval_seeds'][-1]}, "
            "deterministic policy."
        )
    tuning = protocol["tuning"]
    per_run = protocol["reported_eval_episodes"]["per_run"]
    shared = protocol["reported_eval_episodes"]["shared"]
    return (
        "Protocol (three disjoint sets): tuning on training seeds "
        f"{tuning['train_seeds'][0]}..{tuning['train_seeds'][-1]} and episodes "
        f"{tuning['eval_episodes'][0]}..{tuning['eval_episodes'][1]}; reported training seeds "
        f"as listed per arm; {per_run} evaluation episodes per run, "
        + ("the same for every seed" if shared else "a block of its own for each seed")
        + f" (env seeds {summary['eval_seeds'][0]}..{summary['eval_seeds'][-1]}), the same "
        "for every arm; deterministic policy."
    )


def summary_markdown(summary: Mapping[str, Any]) -> str:
    """``summary.md``: the protocol, the headline table, the pairwise differences and the
    details.

    :param summary: the output of :func:`agents.comparison.summary.summarize` with its
        ``config``.
    :return: the Markdown text.
    """
    config = summary.get("config", {})
    lines = ["# safe-exo compare", "", _protocol_text(summary), ""]
    lines.append(
        "Figures are means over training seeds of each run's mean over its evaluation "
        "episodes, with Student-t 95% intervals over seeds (the failure rate: Korn-Graubard; "
        "the loss ratio: delta method; agents.comparison.stats). Return is the task reward "
        "(minus the tracking loss). Cost is the number of constraints violated in each step "
        "(between samples included), summed over the episode's steps; a failed episode has "
        "cost > 0. The loss ratio is an arm's tracking loss over the clairvoyant optimum's "
        "inside the certified set Ω_c on the same episodes; that optimum knows the true "
        "stiffness and the whole future reference, so it is an upper bound that no causal "
        "policy reaches (a ratio of 1 is not attainable)."
    )
    lines.append("")
    headers, rows = paper_table(summary)
    lines.append(markdown_table(headers, rows))
    oracles = summary.get("oracles", {})
    cells = []
    for name in ("clairvoyant", "clairvoyant_certified"):
        value = oracles.get(name, {}).get("eval_return_mean")
        cells.append(f"{name}: {'n/a' if value is None else f'{value:.2f}'}")
    lines.append("Clairvoyant optima on the same episodes (return): " + "; ".join(cells) + ".")
    if config.get("cost_limit") is not None:
        lines.append(
            f"Cost limit d of ppo_lag, cppo_pid and penalty_pid: {config['cost_limit']:g} per "
            "episode."
        )
    headers, rows = pairwise_table(summary)
    if rows:
        lines += ["", "## Pairwise differences (same seeds, same episodes)", ""]
        lines.append(markdown_table(headers, rows))
    lines += ["", "## Details (mean ± std over seeds)", ""]
    headers, rows = format_table(summary)
    lines.append(markdown_table(headers, rows))
    return "\n".join(lines)
