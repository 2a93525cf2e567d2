"""The options of ``safe-exo compare`` that name runs: ``--seeds`` and ``--arms``
(re-exported by :mod:`agents.comparison.compare`)."""

from __future__ import annotations

from collections.abc import Sequence

from agents.errors import AgentInputError
from agents.training.arms import ARMS, DEPLOY_ARM, RENAMED_ARMS


def parse_seeds(text: str | int | Sequence[int]) -> list[int]:
    """The seeds of ``--seeds``: one number is a count >= 1 (``"3"`` -> ``[0, 1, 2]``); a
    comma-separated list gives the seeds themselves (``"0,4,7"``; ``"7,"`` or ``"0,"`` for one).

    :param text: a count or a comma-separated list (or an int count, or a sequence of seeds).
    :return: distinct seeds >= 0, at least one.
    :raises AgentInputError: for anything else, saying which form was read.
    """
    usage = "a count >= 1 like '5' (seeds 0..4) or a list like '0,3,5' ('0,' for seed 0 alone)"
    if isinstance(text, str) and "," not in text:
        try:
            text = int(text.strip())
        except ValueError:
            raise AgentInputError(f"--seeds must be {usage}, got {text!r}") from None
    if isinstance(text, int):
        if text < 1:
            raise AgentInputError(
                f"--seeds {text} is read as a count of seeds, which must be >= 1; for seed "
                f"{text} alone write '{text},' (--seeds is {usage})"
            )
        return list(range(text))
    try:
        items = (
            [int(p) for p in (p.strip() for p in text.split(",")) if p]
            if isinstance(text, str)
            else [int(s) for s in text]
        )
    except ValueError:
        raise AgentInputError(f"--seeds must be {usage}, got {text!r}") from None
    if not items or any(s < 0 for s in items) or len(set(items)) != len(items):
        raise AgentInputError(
            f"--seeds as a list must give distinct seeds >= 0 (at least one), got {text!r}"
        )
    return items


def parse_arms(text: str | Sequence[str]) -> list[str]:
    """The training arms of ``--arms`` (``DEPLOY_ARM`` comes with ``unshielded``).

    :param text: comma-separated names from :data:`~agents.training.config.ARMS` (or a sequence).
    :return: the distinct arms, in the order given.
    :raises AgentInputError: for an unknown, renamed (naming the new name), repeated or
        missing arm.
    """
    arms = [a.strip() for a in text.split(",")] if isinstance(text, str) else list(text)
    arms = [a for a in arms if a]
    renamed = [a for a in arms if a in RENAMED_ARMS]
    if renamed:
        new = [RENAMED_ARMS[a] for a in renamed]
        raise AgentInputError(
            f"--arms: {renamed} renamed {new} (PPO on the penalised reward with one critic; the "
            "field's PPO-Lagrangian is ppo_lag, and cppo_pid with the PID multiplier)"
        )
    bad = [a for a in arms if a not in ARMS]
    if not arms or bad or len(set(arms)) != len(arms):
        raise AgentInputError(
            f"--arms must be distinct names from {list(ARMS)} (the {DEPLOY_ARM!r} evaluation is "
            f"added with 'unshielded'), got {text!r}"
        )
    return arms
