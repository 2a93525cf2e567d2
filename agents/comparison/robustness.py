"""``safe-exo robustness --from DIR``: every arm of a finished comparison, the same trained
models, evaluated under conditions the arms were not trained on.

The conditions (:mod:`agents.comparison.conditions`; ``--conditions`` picks some) are the
training distribution itself (``nominal``, for reference), a stiffness outside the certified
``[4, 12]`` (3 and 14), a stiffness that varies in time (the env's ``kh_schedule``:
rate-limited, and switching between the ends of ``[4, 12]`` every 4 steps), Gaussian noise on
the observed force ``y``, and the ``steps`` reference instead of the trained ``multisine``. Each
says whether the shield's guarantee covers it: the certificate does not speak of the reference,
so a new one keeps the guarantee; the others break an assumption of the certificate or of the
estimator, and the table says which. A shield is told the plant it was built for (the env
declares the shipped interface, :mod:`agents.comparison.perturbed`), and meets the perturbed
one.

Each run is evaluated deterministically, as it is deployed in the comparison (the shielded arm
behind its shield; the unshielded run also as :data:`~agents.training.arms.DEPLOY_ARM`, behind
the shielded arm's own shield settings), on its reported evaluation episodes: the protocol's
(``summary.json["protocol"]``) when the folder has one, else the episodes its own evaluation ran;
``--episodes N`` takes the first ``N`` of them. Figures per arm and condition are those of
:func:`agents.comparison.headline_stats.arm_figures` (return and cost per episode, failure rate,
each with its 95% interval over seeds × episodes) and, behind a shield, the intervention rate.

``OUT/robustness.json`` (schema :data:`SCHEMA`) and ``robustness.md`` are replaced atomically
after each condition; a condition whose stored entry was made from the same runs, episodes and
definition is not computed again, so an interrupted command resumes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from agents.comparison.conditions import CONDITION_NAMES, Y_NOISE, Condition, conditions
from agents.errors import AgentInputError
from agents.training.arms import ARMS, DEPLOY_ARM

SCHEMA = "safe-exo/robustness/1"
#: The arms evaluated behind a shield, whose intervention rate the table gives.
SHIELDED = ("shielded", DEPLOY_ARM)


def _runs(src: Path) -> list[dict[str, Any]]:
    """The finished runs of a compare folder, with their model archives."""
    from shields.fileio import read_json

    runs = []
    for path in sorted((src / "runs").glob("*.json")):
        result = read_json(path)
        model = src / "models" / f"{result['name']}.zip"
        if not model.is_file():
            raise AgentInputError(f"--from {src}: run {result['name']} has no model {model}")
        runs.append(dict(result, model_file=str(model)))
    if not runs:
        raise AgentInputError(
            f"--from {src}: no finished run in {src / 'runs'} (expected the folder of a "
            "`safe-exo compare --out DIR`)"
        )
    if any(r["config"].get("env_id") != "SafeExo-v0" for r in runs):
        raise AgentInputError(f"--from {src}: the robustness conditions are SafeExo-v0's")
    return runs


def _episodes(src: Path, runs: Sequence[Mapping[str, Any]], limit: int | None) -> dict[str, Any]:
    """Each run's evaluation episodes: the protocol's, else its own evaluation's."""
    from agents.comparison.protocol import Protocol

    summary_path = src / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    protocol = Protocol.from_dict(summary["protocol"]) if "protocol" in summary else None
    by_run, source = {}, "the episodes of each run's own evaluation (result.json)"
    for r in runs:
        seeds = list(r["eval"]["seeds"])
        if protocol is not None and r["seed"] in protocol.train_seeds:
            seeds, source = list(protocol.eval_episodes_for(r["seed"])), "the protocol's"
        by_run[r["name"]] = seeds[:limit] if limit else seeds
    counts = {len(s) for s in by_run.values()}
    if len(counts) != 1:
        raise AgentInputError(f"--from {src}: runs differ in evaluation episodes ({counts})")
    return {"by_run": by_run, "source": f"reported evaluation episodes, {source}"}


def _deployments(runs: Sequence[Mapping[str, Any]]) -> list[tuple[str, Mapping[str, Any], Any]]:
    """``(arm, run, shield keywords or None)`` for every evaluation of every run."""
    from agents.training.config import shielded_arm_shield_kwargs
    from agents.training.envs import shield_kwargs

    own = [r["config"]["shield_kwargs"] for r in runs if r["arm"] == "shielded"]
    arm_kwargs = own[0] if own else shielded_arm_shield_kwargs()
    out: list[tuple[str, Mapping[str, Any], Any]] = []
    for r in runs:
        kwargs = r["config"]["shield_kwargs"] if r["arm"] == "shielded" else None
        out.append((r["arm"], r, kwargs))
        if r["arm"] == "unshielded":
            deployed = shield_kwargs(SimpleNamespace(arm="unshielded", shield_kwargs=arm_kwargs))
            out.append((DEPLOY_ARM, r, deployed))
    return out


def _model(run: Mapping[str, Any]) -> Any:
    import torch
    from stable_baselines3 import PPO

    from agents.training.ppo_lagrangian import MULTIPLIER_ARMS, PPOLagrangian

    torch.set_num_threads(1)  # as in training: a small MLP's forward pass is slower on more
    algorithm = PPOLagrangian if run["arm"] in MULTIPLIER_ARMS else PPO
    return algorithm.load(run["model_file"], device="cpu")


def _evaluate(
    condition: Condition, model: Any, run: Mapping[str, Any], seeds: list[int], shield: Any
) -> dict[str, Any]:
    """One run under one condition: its episodes' returns, costs and interventions."""
    from agents.comparison.perturbed import PerturbedExoVectorEnv
    from agents.training.evaluation import run_episodes
    from shields import VectorBarrierShield

    config = run["config"]
    kwargs = {**config["env_kwargs"], **condition.env_kwargs}
    venv: Any = PerturbedExoVectorEnv(
        len(seeds),
        y_noise=condition.y_noise,
        max_episode_steps=config.get("max_episode_steps") or 1000,
        **kwargs,
    )
    if shield is not None:
        venv = VectorBarrierShield(venv, **shield)
    try:
        episodes = run_episodes(model, venv, seeds)
    finally:
        venv.close()
    return {
        "returns": [e.task_return for e in episodes],
        "costs": [e.cost for e in episodes],
        "interventions": sum(e.interventions for e in episodes),
        "steps": sum(e.length for e in episodes),
    }


def _arm_table(per_run: Mapping[str, Mapping[str, Any]], shared: bool) -> dict[str, Any]:
    """Per arm: :func:`~agents.comparison.headline_stats.arm_figures`, and the intervention
    rate behind a shield."""
    import numpy as np

    from agents.comparison.headline_stats import arm_figures

    arms: dict[str, list[Mapping[str, Any]]] = {}
    for cell in per_run.values():
        arms.setdefault(cell["arm"], []).append(cell)
    order = [*ARMS, DEPLOY_ARM]
    out = {}
    for arm in sorted(arms, key=lambda a: order.index(a) if a in order else len(order)):
        cells = arms[arm]
        cells = sorted(cells, key=lambda c: c["seed"])
        returns = np.array([c["returns"] for c in cells])
        costs = np.array([c["costs"] for c in cells])
        entry = arm_figures(returns, costs, shared_episodes=shared)
        entry["seeds"] = [c["seed"] for c in cells]
        rates = [c["interventions"] / c["steps"] for c in cells]
        entry["intervention_rate"] = float(np.mean(rates)) if arm in SHIELDED else None
        out[arm] = entry
    return out


def _cell(mean: float | None, ci: Sequence[float] | None, spec: str) -> str:
    if mean is None:
        return "n/a"
    return f"{mean:{spec}}" + ("" if ci is None else f" [{ci[0]:{spec}}, {ci[1]:{spec}}]")


HEADERS = (
    "condition",
    "inside the shield's guarantee",
    "arm",
    "seeds",
    "return [95% CI]",
    "cost/episode [95% CI]",
    "failure rate [95% CI]",
    "intervention rate",
)


def table_rows(report: Mapping[str, Any]) -> list[list[str]]:
    """The table: one row per condition and arm (see :data:`HEADERS`).

    :param report: the contents of ``robustness.json``.
    :return: the rows, conditions in :data:`CONDITION_NAMES` order.
    """
    from agents.comparison.figures import arm_label

    rows = []
    for name, entry in report["conditions"].items():
        for arm, e in entry["arms"].items():
            rate = e["intervention_rate"]
            rows.append(
                [
                    name,
                    entry["definition"]["guarantee"],
                    arm_label(arm),
                    str(e["n_seeds"]),
                    _cell(e["eval_return_mean"], e["eval_return_ci95"], ".2f"),
                    _cell(e["eval_cost_per_episode_mean"], e["eval_cost_per_episode_ci95"], ".1f"),
                    _cell(e["failure_rate"], e["failure_rate_ci95"], ".2f"),
                    "" if rate is None else f"{rate:.3f}",
                ]
            )
    return rows


def _markdown(report: Mapping[str, Any]) -> str:
    from agents.io import markdown_table

    lines = ["# safe-exo robustness", ""]
    lines.append(
        f"The trained models of {report['source']}, evaluated deterministically on "
        f"{'the first ' if report['episodes']['subset'] else ''}"
        f"{report['episodes']['per_run']} {report['episodes']['source']} per run, under each "
        "condition. Intervals: 95%, over seeds × episodes (Student t; failure rate: "
        "Korn-Graubard); one seed: no interval. Cost counts the constraints violated per step, "
        "summed over the episode; a failure is an episode with cost > 0."
    )
    lines += ["", "Conditions:", ""]
    for name, entry in report["conditions"].items():
        d = entry["definition"]
        lines.append(f"- **{name}**: {d['description']}; inside the guarantee: {d['guarantee']}.")
    lines += ["", markdown_table(HEADERS, table_rows(report))]
    return "\n".join(lines)


def robustness(
    src: str | Path,
    out: str | Path | None = None,
    *,
    names: Sequence[str] = CONDITION_NAMES,
    episodes: int | None = None,
    y_noise: float = Y_NOISE,
    log: Any = None,
) -> dict[str, Any]:
    """Evaluate every run of a compare folder under each condition; write the table.

    :param src: the compare folder (its ``runs/`` and ``models/``).
    :param out: where ``robustness.json`` and ``.md`` go (None: ``src``).
    :param names: the conditions, from :data:`CONDITION_NAMES`.
    :param episodes: the first ``episodes`` of each run's evaluation episodes (None: all).
    :param y_noise: the sensor noise of ``y noise`` (a fraction of ``y_max``).
    :param log: receives one line per condition (None: stderr).
    :return: the report, as written to ``robustness.json``.
    :raises AgentInputError: for an unknown condition, a bad count, or a folder without runs.
    """
    from agents.io import check_out_dir
    from shields.fileio import atomic_write_text, read_json, write_json

    src = Path(src)
    dest = check_out_dir(out if out is not None else src)
    defined = conditions(y_noise)
    unknown = [n for n in names if n not in defined]
    if unknown or not names:
        raise AgentInputError(f"--conditions must be some of {list(CONDITION_NAMES)}, got {names}")
    if episodes is not None and (not isinstance(episodes, int) or episodes < 1):
        raise AgentInputError(f"--episodes must be an int >= 1 or absent, got {episodes!r}")
    log = log or (lambda line: print(line, file=sys.stderr, flush=True))
    runs = _runs(src)
    chosen = _episodes(src, runs, episodes)
    shared = len({tuple(s) for s in chosen["by_run"].values()}) == 1
    deployments = _deployments(runs)
    stored_path = dest / "robustness.json"
    stored = read_json(stored_path) if stored_path.is_file() else {}
    old = stored.get("conditions", {}) if stored.get("schema") == SCHEMA else {}
    report: dict[str, Any] = {
        "schema": SCHEMA,
        "source": str(src),
        "episodes": {
            "per_run": len(next(iter(chosen["by_run"].values()))),
            "source": chosen["source"],
            "subset": episodes is not None,
            "shared": shared,
        },
        "conditions": {},
    }
    models: dict[str, Any] = {}
    for name in [n for n in CONDITION_NAMES if n in names]:
        condition = defined[name]
        key = {
            "definition": condition.to_dict(),
            "runs": {r["name"]: r["config_hash"] for r in runs},
            "episodes": chosen["by_run"],
        }
        if name in old and old[name].get("key") == json.loads(json.dumps(key)):
            report["conditions"][name] = old[name]
            log(f"robustness: {name}: finished before, kept")
            continue
        start = time.perf_counter()
        per_run = {}
        for arm, run, shield in deployments:
            if run["name"] not in models:
                models[run["name"]] = _model(run)
            model = models[run["name"]]
            seeds = chosen["by_run"][run["name"]]
            cell = _evaluate(condition, model, run, seeds, shield)
            per_run[f"{arm}-seed{run['seed']}"] = {"arm": arm, "seed": run["seed"], **cell}
        report["conditions"][name] = {
            "definition": condition.to_dict(),
            "key": key,
            "arms": _arm_table(per_run, shared),
            "runs": per_run,
        }
        write_json(stored_path, report)
        atomic_write_text(dest / "robustness.md", _markdown(report))
        log(f"robustness: {name}: {time.perf_counter() - start:.0f} s")
    write_json(stored_path, report)
    atomic_write_text(dest / "robustness.md", _markdown(report))
    return report


def add_robustness_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``safe-exo robustness``: a compare folder's models under new conditions.

    :param subparsers: the ``add_subparsers()`` object of the ``safe-exo`` parser.
    :return: the subcommand's parser (its ``handler`` returns the exit status).
    """
    p = subparsers.add_parser(
        "robustness",
        help="evaluate a comparison's trained models outside their training conditions",
        description="Evaluate every arm of a finished `safe-exo compare` folder, the same "
        "trained models, under stiffness 3 and 14 (outside the certified [4, 12]), a "
        "time-varying stiffness (rate-limited, switching), sensor noise on y and an untrained "
        "reference, on the runs' reported evaluation episodes. Writes robustness.json and "
        "robustness.md (per arm and condition: return, cost per episode and failure rate with "
        "95% intervals, and the intervention rate behind a shield), saying which conditions "
        "the shield's guarantee covers. A finished condition is not computed again.",
    )
    p.add_argument("--from", dest="src", required=True, help="the compare folder (its --out)")
    p.add_argument("--out", default=None, help="where the table goes (default: the --from folder)")
    p.add_argument(
        "--conditions",
        default=",".join(CONDITION_NAMES),
        help=f"comma-separated from {list(CONDITION_NAMES)}",
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="the first N of each run's reported evaluation episodes (default: all of them)",
    )
    p.add_argument(
        "--y-noise", type=float, default=Y_NOISE, help="sd of the noise on y, a fraction of y_max"
    )
    p.set_defaults(
        handler=_run_robustness,
        interrupted="finished conditions are saved in robustness.json: run the same command again",
    )
    return p


def _run_robustness(args: argparse.Namespace) -> int:
    from agents.comparison.summary import text_table

    names = [n.strip() for n in args.conditions.split(",") if n.strip()]
    report = robustness(
        args.src, args.out, names=names, episodes=args.episodes, y_noise=args.y_noise
    )
    sys.stdout.write(text_table(list(HEADERS), table_rows(report)))
    sys.stdout.write(f"results: {Path(args.out or args.src) / 'robustness.json'} (and .md)\n")
    return 0
