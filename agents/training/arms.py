"""The arms of a comparison and their defaults, in a module that imports nothing, so that
``safe-exo train --help`` and ``compare --help`` start without gymnasium or numpy
(:mod:`agents.training.config` re-exports every name)."""

from __future__ import annotations

ARMS = ("unshielded", "shielded", "penalty", "lagrangian")
DEPLOY_ARM = "unshielded_deployed_shielded"
DEFAULT_PENALTY_LAMBDA = 10.0
#: ``d`` of the lagrangian arm: OmniSafe's default, 25 (violating steps) per 1000-step episode.
DEFAULT_COST_LIMIT = 25.0
#: Every arm, the deployed evaluation and the anchors of the main table in words, for tables
#: and plots: the one home of these names (arms ``ppo_lag``, ``cppo_pid`` and ``penalty_pid``,
#: the new name of ``lagrangian``, and the anchor ``pi_shielded`` are being added).
ARM_LABELS: dict[str, str] = {
    "unshielded": "PPO, no shield",
    "shielded": "PPO + shield (training and deployment)",
    DEPLOY_ARM: "PPO trained without, deployed with the shield",
    "ppo_lag": "PPO-Lagrangian (OmniSafe PPOLag)",
    "cppo_pid": "CPPO-PID (OmniSafe)",
    "penalty": "PPO + fixed cost penalty",
    "penalty_pid": "PPO + PID-adapted cost penalty (one critic)",
    "lagrangian": "PPO + PID-adapted cost penalty (one critic)",
    "pi_shielded": "hand-written PI + shield",
    "clairvoyant_certified": "clairvoyant optimum in Ω_c (upper bound, not causal)",
}
