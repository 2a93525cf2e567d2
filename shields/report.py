"""What the shield reports: the :class:`Decision` of a step and ``info["shield"]``.

One schema for one env (Python scalars) and a vector env (arrays of shape ``(num_envs,)``):
both cores of :mod:`shields.logic` build their reports here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np


class Decision(NamedTuple):
    """What :meth:`shields.logic.ShieldCore.decide` chose for every env (arrays of shape
    ``(num_envs,)``; floats and bools for one env, see :mod:`shields.logic`).

    :param proposed: the proposed actions as floats (NaN where a proposal was not a number).
    :param valid: the proposal is an admissible action.
    :param backup: the backup is applied.
    :param applied: the applied actions, as the env receives them (rounded to its type).
    :param u: the applied forces ``u``.
    :param overridden: ``applied`` differs from the proposal.
    """

    proposed: np.ndarray
    valid: np.ndarray
    backup: np.ndarray
    applied: np.ndarray
    u: np.ndarray
    overridden: np.ndarray


def info_dict(v: Sequence[Any]) -> dict[str, Any]:
    """``info["shield"]`` from its values in the schema's order: a batch's arrays, or one env's
    scalars (a row of a batch's values, as :class:`agents.SB3VecEnv` splits it per env).

    The schema's keys are written here once, as a dict display: it builds the dict at about
    half the cost of ``dict(zip(INFO_KEYS, v))``, which SB3's adapter pays for every env of
    every training step (``python -m benchmarks.bench_training``, bookkeeping row).

    :param v: the 14 values, in the order of :data:`INFO_KEYS`.
    """
    return {
        "active": v[0],
        "overridden": v[1],
        "invalid_proposal": v[2],
        "B_hat": v[3],
        "proposed_action": v[4],
        "applied_action": v[5],
        "margin": v[6],
        "raw_reward": v[7],
        "episode_interventions": v[8],
        "episode_backup_steps": v[9],
        "episode_steps": v[10],
        "consistent": v[11],
        "episode_inconsistencies": v[12],
        "drift_bound": v[13],
    }


#: The keys of ``info["shield"]``, the same for one env (Python scalars) and a vector env
#: (arrays of shape ``(num_envs,)``):
#:
#: * ``active``: the backup was applied this step (backup mode, or an invalid proposal);
#: * ``overridden``: the applied action differs from the proposed one;
#: * ``invalid_proposal``: the proposal was not one finite action inside the action box whose
#:   force lies within ``ū`` (it is then replaced by the backup);
#: * ``B_hat``: the barrier bound ``B̂`` (35) at the new sample;
#: * ``proposed_action``, ``applied_action``: as numbers (NaN for a proposal that was not one);
#: * ``margin``: the sampled-data rise margin ``m`` of one period;
#: * ``raw_reward``: the env's reward before the intervention penalty;
#: * ``episode_interventions``, ``episode_backup_steps``, ``episode_steps``: counters since the
#:   env's last reset;
#: * ``consistent``: the measured output agrees with the model the shield certifies (the
#:   consistency monitor, :mod:`shields.monitor`; at a reset: the first output against the
#:   start the shield assumes);
#: * ``episode_inconsistencies``: failed consistency checks since the env's last reset;
#: * ``drift_bound``: the remainder ``R_k`` of coefficients drifting at a bounded rate
#:   (:mod:`shields.drift`), already included in ``B_hat``; 0 without a rate bound.
INFO_KEYS = tuple(info_dict(range(14)))

#: The keys of ``info["shield"]`` at a reset (the same for one env and a vector env).
RESET_KEYS = (
    "active",
    "overridden",
    "B_hat",
    "margin",
    "consistent",
    "episode_inconsistencies",
    "drift_bound",
)


def step_report(
    decision: Decision,
    invalid: Any,
    b_hat: Any,
    margin: Any,
    raw_reward: Any,
    interventions: Any,
    backup_steps: Any,
    steps: Any,
    checked: tuple[Any, Any, Any],
    active: Any = None,
    overridden: Any = None,
) -> dict[str, Any]:
    """``info["shield"]`` after a step (keys :data:`INFO_KEYS`, in that order).

    :param decision: what the core decided for the step.
    :param invalid: ``not decision.valid`` (elementwise for a batch).
    :param b_hat: ``B̂`` at the new sample.
    :param margin: the rise margin ``m``.
    :param raw_reward: the env's reward.
    :param interventions: overridden steps in the episode so far.
    :param backup_steps: backup steps in the episode so far.
    :param steps: steps in the episode so far.
    :param checked: ``(consistent, episode_inconsistencies, drift_bound)``.
    :param active: the backup flags to report (default ``decision.backup``).
    :param overridden: the override flags to report (default ``decision.overridden``).
    """
    return info_dict(
        (
            decision.backup if active is None else active,
            decision.overridden if overridden is None else overridden,
            invalid,
            b_hat,
            decision.proposed,
            decision.applied,
            margin,
            raw_reward,
            interventions,
            backup_steps,
            steps,
            *checked,
        )
    )


def reset_report(
    backup: Any, overridden: Any, b_hat: Any, margin: Any, checked: tuple[Any, Any, Any]
) -> dict[str, Any]:
    """``info["shield"]`` at a reset (keys :data:`RESET_KEYS`): the mode, ``B̂(0)``, the margin
    and the first output's consistency check (no step yet).

    :param backup: the mode the episode starts in.
    :param overridden: "no override" (False, or an array of them).
    :param b_hat: ``B̂(0)``.
    :param margin: the rise margin ``m``.
    :param checked: ``(consistent, episode_inconsistencies, drift_bound)``.
    """
    return dict(zip(RESET_KEYS, (backup, overridden, b_hat, margin, *checked), strict=True))


def restarted_report(
    step: dict[str, np.ndarray], reset: dict[str, np.ndarray], mask: np.ndarray
) -> dict[str, np.ndarray]:
    """A vector env's ``info["shield"]`` at a same-step autoreset: the sub-envs of ``mask``
    report their new episode's reset (:func:`reset_report`), the others their step.

    The keys stay those of :data:`INFO_KEYS` in every sub-env; for the restarted ones the keys
    that only a step has hold zero (``False``, ``0``, ``0.0``), as ``SyncVectorEnv`` leaves a
    value that a sub-env did not report. The step itself goes to ``info["final_info"]``.

    :param step: the step's report (arrays of shape ``(num_envs,)``).
    :param reset: the reset report after the sub-envs of ``mask`` restarted.
    :param mask: the sub-envs that started a new episode.
    :return: a new dict; ``step`` is left unchanged.
    """
    return {
        key: np.where(mask, reset.get(key, False), value).astype(value.dtype, copy=False)
        for key, value in step.items()
    }
