"""The arms of a comparison and their defaults, in a module that imports nothing, so that
``safe-exo train --help`` and ``compare --help`` start without gymnasium or numpy
(:mod:`agents.training.config` re-exports every name)."""

from __future__ import annotations

ARMS = ("unshielded", "shielded", "penalty", "lagrangian")
DEPLOY_ARM = "unshielded_deployed_shielded"
DEFAULT_PENALTY_LAMBDA = 10.0
#: ``d`` of the lagrangian arm: OmniSafe's default, 25 (violating steps) per 1000-step episode.
DEFAULT_COST_LIMIT = 25.0
