"""Training, comparison and verification tooling of safe-exo: the ``safe-exo`` console script
(:mod:`agents.cli`) and the modules behind its subcommands.

:class:`SB3VecEnv` (from :mod:`agents.training.sb3_vec`) turns a Gymnasium vector env into a
stable-baselines3 ``VecEnv``; it is imported on first use, so ``import agents`` stays light.
"""

from __future__ import annotations

from typing import Any

__all__ = ["SB3VecEnv"]


def __getattr__(name: str) -> Any:
    if name == "SB3VecEnv":
        from agents.training.sb3_vec import SB3VecEnv

        return SB3VecEnv
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
