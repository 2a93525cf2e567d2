"""The settings of the held-out evaluation curve (:mod:`agents.training.eval_curve`), in a
module that imports nothing heavy, so that :mod:`agents.comparison.protocol` (which keeps the
curve's episodes disjoint from every other set) and ``--help`` read them without numpy or
torch."""

from __future__ import annotations

from dataclasses import dataclass

from agents.errors import AgentInputError

#: Training env steps between two points of the curve: a 600k-step run (the YAML's) gets 13
#: points (its start, 11 on the way, the end).
CURVE_EVERY = 50_000
#: The first env seed of the curve's episodes: a range of its own, disjoint from the tuning
#: episodes (20000..), the reported evaluation episodes (10000..) and every training env seed.
CURVE_EPISODE_START = 30_000
#: Episodes of each point: one batch of the native vector env.
CURVE_EPISODES = 16


@dataclass(frozen=True)
class CurveSettings:
    """When and on what a run's held-out curve is measured.

    :param every: training env steps between points, >= 0 (0: no curve).
    :param episode_start: the env seed of the first episode, >= 0.
    :param episodes: episodes of each point (env seeds ``episode_start ..``), >= 1.
    :raises AgentInputError: for a value out of range, naming it.
    """

    every: int = CURVE_EVERY
    episode_start: int = CURVE_EPISODE_START
    episodes: int = CURVE_EPISODES

    def __post_init__(self) -> None:
        for name, low in (("every", 0), ("episode_start", 0), ("episodes", 1)):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= low):
                raise AgentInputError(f"curve {name} must be an int >= {low}, got {value!r}")

    @property
    def seeds(self) -> tuple[int, ...]:
        """The env seeds of the curve's episodes."""
        return tuple(range(self.episode_start, self.episode_start + self.episodes))
