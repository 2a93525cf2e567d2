"""What the shield offers the learner above it: extra observations and a shaped reward.

Neither changes what the shield lets through; both only change what a learner sees, so a
policy can learn to stay clear of the shield instead of being overridden by it.

* **Observing the shield** (``observe_shield``): the observation gains the shield's own
  quantities, in the order of :data:`SHIELD_FEATURES` (whichever are asked for):
  ``B_hat``, the barrier bound ``B̂`` (35) at the current sample; ``mode``, 1.0 when the
  shield is in backup mode for the next step (the hysteresis of Fig. 3), else 0.0; and
  ``filters``, the identifier's filter state ``θ`` (``2n`` numbers, (9)-(10)). A real
  controller computes all of them from ``u`` and ``y``, so they are not privileged.
* **Shaping the reward**: ``intervention_penalty`` per overridden step plus
  ``correction_penalty`` per unit of ``|a_applied − a_proposed|`` (in action units), so that a
  small correction costs little and a large one much (:func:`shaped_reward`).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import gymnasium as gym
import numpy as np

from shields.errors import ShieldConfigError

#: The shield quantities a learner may observe, in the order they are appended.
SHIELD_FEATURES = ("B_hat", "mode", "filters")


def check_features(names: Iterable[str] | str | None) -> tuple[str, ...]:
    """Validate ``observe_shield`` and put it in the order of :data:`SHIELD_FEATURES`.

    :param names: names from :data:`SHIELD_FEATURES` (None or empty: observe nothing).
    :return: the distinct names, in canonical order.
    :raises ShieldConfigError: for a bare string, an unknown or a repeated name.
    """
    if names is None:
        return ()
    if isinstance(names, str):
        raise ShieldConfigError(
            f"observe_shield must be a sequence of names from {list(SHIELD_FEATURES)}, got the "
            f"string {names!r}; write ({names!r},)"
        )
    try:
        names = list(names)
    except TypeError:  # not a sequence at all
        raise ShieldConfigError(
            f"observe_shield must be a sequence of names from {list(SHIELD_FEATURES)}, got "
            f"{names!r}"
        ) from None
    unknown = [n for n in names if n not in SHIELD_FEATURES]
    if unknown or len(set(names)) != len(names):
        raise ShieldConfigError(
            f"observe_shield must hold distinct names from {list(SHIELD_FEATURES)}, got {names!r}"
        )
    return tuple(n for n in SHIELD_FEATURES if n in names)


def observed_space(space: gym.Space, names: tuple[str, ...], n_filters: int) -> gym.Space:
    """The observation space with the shield's features appended.

    :param space: the env's (single) observation space; a 1-D ``Box`` when features are added.
    :param names: the features (from :func:`check_features`).
    :param n_filters: the length of the filter state ``θ`` (``2n``).
    :return: ``space`` itself when ``names`` is empty, else the longer ``Box``.
    :raises ShieldConfigError: when features are asked of a space that is not a 1-D ``Box``.
    """
    if not names:
        return space
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise ShieldConfigError(
            f"observe_shield={names!r} appends to a one-dimensional Box observation, but the "
            f"env's observation space is {space!r}"
        )
    bounds = {"B_hat": ([-1.0], [np.inf]), "mode": ([0.0], [1.0])}
    bounds["filters"] = ([-np.inf] * n_filters, [np.inf] * n_filters)
    low = np.concatenate([space.low, *(bounds[n][0] for n in names)])
    high = np.concatenate([space.high, *(bounds[n][1] for n in names)])
    return gym.spaces.Box(low.astype(space.dtype), high.astype(space.dtype), dtype=space.dtype)


def append_features(
    obs: np.ndarray, names: tuple[str, ...], b_hat: Any, backup: Any, theta: np.ndarray
) -> np.ndarray:
    """``obs`` with the shield's features appended along its last axis.

    One rule for one env (``obs (d,)``, ``b_hat`` a float, ``theta (2n,)``) and for a batch
    (``obs (N, d)``, ``b_hat (N,)``, ``theta (N, 2n)``).

    :param obs: the env's observation(s).
    :param names: the features (from :func:`check_features`); empty: ``obs`` unchanged.
    :param b_hat: ``B̂`` at the current sample.
    :param backup: the shield's mode for the next step (True: backup).
    :param theta: the filter state(s).
    :return: the observation(s), in ``obs``'s dtype.
    """
    if not names:
        return obs
    lead = np.shape(obs)[:-1]
    columns = {
        "B_hat": np.reshape(b_hat, (*lead, 1)),
        "mode": np.reshape(backup, (*lead, 1)),
        "filters": np.reshape(theta, (*lead, -1)),
    }
    return np.concatenate([obs, *(columns[n] for n in names)], axis=-1).astype(obs.dtype)


def shaped_reward(
    reward: Any,
    decision: Any,
    intervention_penalty: float,
    correction_penalty: float,
    width: float,
) -> Any:
    """The learner's reward: ``r − c_o·[overridden] − c_a·|a_applied − a_proposed|``.

    A proposal that was not a number counts as the largest correction, ``width``. Works on
    one env's floats and on a batch's arrays alike.

    :param reward: the env's reward(s).
    :param decision: the step's :class:`shields.logic.Decision`.
    :param intervention_penalty: ``c_o``, per overridden step.
    :param correction_penalty: ``c_a``, per unit of correction in action units.
    :param width: the width of the action box, ``high − low``.
    :return: the shaped reward(s).
    """
    if intervention_penalty:
        reward = reward - intervention_penalty * decision.overridden
    if correction_penalty:
        # fmin drops the NaN of an invalid proposal in favour of the width.
        correction = np.fmin(np.abs(decision.applied - decision.proposed), width)
        reward = reward - correction_penalty * correction
    return reward
