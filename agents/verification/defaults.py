"""The defaults of ``safe-exo verify`` that its ``--help`` shows, in a module that imports
nothing, so that the help text starts without the shields, the env or a solver."""

from __future__ import annotations

#: The built-in targets, by name (:data:`agents.verification.targets.TARGETS` maps them to
# factories).
TARGET_NAMES = ("exo", "third-order")
#: Sub-envs per batch by default: large enough that numpy's per-call cost is amortised.
NUM_ENVS = 1024
#: Below this many env-steps (both arms) a second worker costs more than it saves.
PARALLEL_STEPS = 4_000_000
