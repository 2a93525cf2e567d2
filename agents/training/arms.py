"""The arms of a comparison, their readable names and their defaults, in a module that imports
only :mod:`agents.errors`, so that ``safe-exo train --help`` and ``compare --help`` start
without gymnasium or numpy (:mod:`agents.training.config` re-exports every name).

Arms:

- ``unshielded``: plain PPO; also evaluated under the shielded arm's shield
  (:data:`DEPLOY_ARM`, at no extra training);
- ``shielded``: PPO on the barrier shield in training and evaluation;
- ``ppo_lag``: OmniSafe's PPOLag (cost critic, ``(A_r − λ·A_c)/(1 + λ)``, λ by Adam on the
  dual once per epoch), :mod:`agents.training.ppo_lagrangian`;
- ``cppo_pid``: OmniSafe's CPPOPID (the same learner, λ by the PID rule);
- ``penalty``: PPO on ``r − λ·cost`` with a fixed λ;
- ``penalty_pid``: PPO on ``r − λ·cost`` with one critic and λ moved after every rollout by the
  PID rule (RCPO-style, :mod:`agents.training.lagrangian`). Until the evidence issue (19) it
  was called ``lagrangian``; that name is refused, naming this one (:data:`RENAMED_ARMS`),
  because it is not the PPO-Lagrangian of the field.
"""

from __future__ import annotations

from agents.errors import AgentInputError

ARMS = ("unshielded", "shielded", "ppo_lag", "cppo_pid", "penalty", "penalty_pid")
DEPLOY_ARM = "unshielded_deployed_shielded"
#: The arms trained by PPO-Lagrangian with a cost critic (:mod:`agents.training.ppo_lagrangian`).
COST_CRITIC_ARMS = ("ppo_lag", "cppo_pid")
#: The arms whose training reward is ``r − λ·cost`` (:class:`agents.training.vec_wrappers.
#: VecCostPenalty`).
PENALISED_ARMS = ("penalty", "penalty_pid")
#: The arms that read the cost limit ``d``.
COST_LIMIT_ARMS = (*COST_CRITIC_ARMS, "penalty_pid")
#: Old arm names, refused with the new one.
RENAMED_ARMS = {"lagrangian": "penalty_pid"}
#: The anchors of the main table (not trained; :mod:`agents.comparison.anchors`): the
#: hand-written PI controller under the shielded arm's shield, and the clairvoyant optimum
#: inside Ω_c, an upper bound that no causal policy reaches.
ANCHORS = ("pi_shielded", "clairvoyant_certified")
#: Every arm, the deployed evaluation and the anchors in words, for tables and plots: the one
#: home of these names.
ARM_LABELS: dict[str, str] = {
    "unshielded": "PPO, no shield",
    "shielded": "PPO + shield (training and deployment)",
    DEPLOY_ARM: "PPO trained without, deployed with the shield",
    "ppo_lag": "PPO-Lagrangian (OmniSafe PPOLag)",
    "cppo_pid": "CPPO-PID (OmniSafe)",
    "penalty": "PPO + fixed cost penalty",
    "penalty_pid": "PPO + PID-adapted cost penalty (one critic)",
    "pi_shielded": "hand-written PI + shield",
    "clairvoyant_certified": "clairvoyant optimum in Ω_c (upper bound, not causal)",
}
DEFAULT_PENALTY_LAMBDA = 10.0
#: ``d`` of the arms of :data:`COST_LIMIT_ARMS`, in cost per 1000-step episode (constraint
#: violations per step, summed): 0, the level a limit on the force applied to a human limb asks
#: for (``--cost-limit 25`` is OmniSafe's).
DEFAULT_COST_LIMIT = 0.0


def check_arm(arm: str, known: tuple[str, ...] = ARMS) -> str:
    """``arm`` if it is one of ``known``.

    :param arm: an arm name.
    :param known: the accepted names.
    :return: ``arm``.
    :raises AgentInputError: for a renamed arm (naming its new name) or an unknown one.
    """
    if arm in RENAMED_ARMS:
        raise AgentInputError(
            f"arm {arm!r} is now called {RENAMED_ARMS[arm]!r} (PPO on the penalised reward with "
            "one critic; the field's PPO-Lagrangian is 'ppo_lag', with PID 'cppo_pid')"
        )
    if arm not in known:
        raise AgentInputError(f"arm must be one of {list(known)}, got {arm!r}")
    return arm
