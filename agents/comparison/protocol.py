"""The evaluation protocol: three disjoint seed sets, so that no choice is made on what is
reported.

- **Tuning**: training seeds and evaluation episodes on which every tuned choice (PPO's
  settings, the shield's options, the Lagrangian arms' gains) is made.
- **Reported training seeds**: the runs whose figures are reported.
- **Reported evaluation episodes**: env seeds of episodes drawn i.i.d. from the task's
  distribution (``reset(seed=e)``), on which the reported runs are scored. With
  ``shared_eval_episodes=False`` (the default, the design :mod:`agents.comparison.stats`
  recommends) the
  reported seed at index ``k`` gets its own block ``start + k·E .. start + (k+1)·E − 1``; with
  ``True`` every reported seed runs the same ``E`` episodes. Arms are paired on the same seed
  index, hence on the same episodes, either way.
- **Curve episodes**: the few episodes of the held-out evaluation curve during training
  (:mod:`agents.training.eval_curve`), the same for every run, so that the curve is measured
  neither on a reported nor on a tuning episode.

Training seeds and episode seeds share one namespace: a run with seed ``s`` seeds its ``n_envs``
training envs ``s .. s + n_envs − 1``, and a training env reset with seed ``x`` starts with
evaluation episode ``x``. So disjointness is checked over the training envs' seeds too: no
tuning run shares a training env seed with a reported run, and no training env seed is an
evaluation episode. Every set is a range ``start, count``; :class:`Protocol` refuses
overlapping ranges (:class:`ProtocolError`), and :func:`check_tuning_seeds` is the guard of the
tuning entry points.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from typing import Any

from agents.errors import AgentInputError
from agents.training.curve_settings import CURVE_EPISODE_START, CURVE_EPISODES, CurveSettings

__all__ = ["Protocol", "ProtocolError", "check_tuning_seeds"]


class ProtocolError(AgentInputError):
    """The seed sets of a protocol overlap, or a tuning command was given a reported seed."""


@dataclass(frozen=True)
class Protocol:
    """The seed sets of a comparison (see the module docstring).

    :param tuning_seed_start: the first tuning training seed.
    :param n_tuning_seeds: tuning training seeds, >= 1.
    :param tuning_episode_start: the first tuning evaluation episode (env seed).
    :param n_tuning_episodes: tuning evaluation episodes, >= 1.
    :param train_seed_start: the first reported training seed.
    :param n_train_seeds: reported training seeds, >= 1 (default 10).
    :param eval_episode_start: the first reported evaluation episode (env seed).
    :param eval_episodes_per_run: evaluation episodes of each reported run, >= 1 (default 100).
    :param shared_eval_episodes: every reported seed runs the same episodes.
    :param n_envs: training envs per run (their seeds are ``seed .. seed + n_envs − 1``), >= 1.
    :param curve_episode_start: the first episode (env seed) of the held-out curve.
    :param n_curve_episodes: the curve's episodes, >= 1.
    :raises ProtocolError: for a count < 1, a negative start or overlapping sets.
    """

    tuning_seed_start: int = 1000
    n_tuning_seeds: int = 5
    tuning_episode_start: int = 20000
    n_tuning_episodes: int = 100
    train_seed_start: int = 0
    n_train_seeds: int = 10
    eval_episode_start: int = 10000
    eval_episodes_per_run: int = 100
    shared_eval_episodes: bool = False
    n_envs: int = 16
    curve_episode_start: int = CURVE_EPISODE_START
    n_curve_episodes: int = CURVE_EPISODES

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if name == "shared_eval_episodes":
                if not isinstance(value, bool):
                    raise ProtocolError(f"shared_eval_episodes must be a bool, got {value!r}")
                continue
            low = 0 if name.endswith("_start") else 1
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= low):
                raise ProtocolError(f"{name} must be an int >= {low}, got {value!r}")
        sets = {
            "tuning training envs": _envs(self.tuning_seeds, self.n_envs),
            "reported training envs": _envs(self.train_seeds, self.n_envs),
            "tuning episodes": set(self.tuning_episodes),
            "reported evaluation episodes": set(self.eval_episodes),
            "curve episodes": set(self.curve_episodes),
        }
        names = list(sets)
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                common = sets[a] & sets[b]
                if common:
                    raise ProtocolError(
                        f"the {a} and the {b} overlap (e.g. seed {min(common)}); the protocol's "
                        "sets must be disjoint"
                    )

    @property
    def tuning_seeds(self) -> tuple[int, ...]:
        """The tuning training seeds."""
        return tuple(range(self.tuning_seed_start, self.tuning_seed_start + self.n_tuning_seeds))

    @property
    def tuning_episodes(self) -> tuple[int, ...]:
        """The tuning evaluation episodes (env seeds)."""
        start = self.tuning_episode_start
        return tuple(range(start, start + self.n_tuning_episodes))

    @property
    def train_seeds(self) -> tuple[int, ...]:
        """The reported training seeds."""
        return tuple(range(self.train_seed_start, self.train_seed_start + self.n_train_seeds))

    @property
    def eval_episodes(self) -> tuple[int, ...]:
        """Every reported evaluation episode (env seeds), over all reported seeds."""
        blocks = 1 if self.shared_eval_episodes else self.n_train_seeds
        start = self.eval_episode_start
        return tuple(range(start, start + blocks * self.eval_episodes_per_run))

    @property
    def curve_episodes(self) -> tuple[int, ...]:
        """The episodes (env seeds) of the held-out evaluation curve."""
        start = self.curve_episode_start
        return tuple(range(start, start + self.n_curve_episodes))

    def curve(self, every: int) -> CurveSettings:
        """The curve settings of a reported run: a point every ``every`` steps on
        :attr:`curve_episodes`.

        :param every: training env steps between points (0: no curve).
        :return: the settings (:attr:`agents.training.config.RunConfig.curve`).
        """
        return CurveSettings(every, self.curve_episode_start, self.n_curve_episodes)

    def eval_episodes_for(self, seed: int) -> tuple[int, ...]:
        """The evaluation episodes of the reported run with training seed ``seed``.

        :param seed: a reported training seed.
        :return: its episodes' env seeds (the same for every arm).
        :raises ProtocolError: if ``seed`` is not a reported training seed.
        """
        if seed not in self.train_seeds:
            raise ProtocolError(
                f"seed {seed!r} is not a reported training seed ({self.train_seed_start}.."
                f"{self.train_seed_start + self.n_train_seeds - 1})"
            )
        block = 0 if self.shared_eval_episodes else seed - self.train_seed_start
        start = self.eval_episode_start + block * self.eval_episodes_per_run
        return tuple(range(start, start + self.eval_episodes_per_run))

    def to_dict(self) -> dict[str, Any]:
        """The protocol as JSON data, for ``summary.json["protocol"]``: the settings and the
        three sets spelled out.

        :return: ``{"settings": {...}, "tuning": {"train_seeds", "eval_episodes"},
            "reported_train_seeds": [...], "reported_eval_episodes": {"per_run", "shared",
            "by_seed": {seed: [first, last]}}, "curve_episodes": [first, last],
            "disjoint": True}``.
        """
        by_seed = {}
        for s in self.train_seeds:
            episodes = self.eval_episodes_for(s)
            by_seed[str(s)] = [episodes[0], episodes[-1]]
        return {
            "settings": asdict(self),
            "tuning": {
                "train_seeds": list(self.tuning_seeds),
                "eval_episodes": [self.tuning_episodes[0], self.tuning_episodes[-1]],
            },
            "reported_train_seeds": list(self.train_seeds),
            "reported_eval_episodes": {
                "per_run": self.eval_episodes_per_run,
                "shared": self.shared_eval_episodes,
                "by_seed": by_seed,
            },
            "curve_episodes": [self.curve_episodes[0], self.curve_episodes[-1]],
            "disjoint": True,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Protocol:
        """The protocol of :meth:`to_dict` (its ``settings``; the sets are re-derived and
        checked).

        :param data: a :meth:`to_dict` mapping.
        :return: the protocol.
        :raises ProtocolError: for unknown settings or overlapping sets.
        """
        settings = dict(data["settings"])
        unknown = sorted(set(settings) - set(cls.__dataclass_fields__))
        if unknown:
            raise ProtocolError(f"protocol settings: unknown keys {unknown}")
        return cls(**settings)


def _envs(seeds: Iterable[int], n_envs: int) -> set[int]:
    return {s + i for s in seeds for i in range(n_envs)}


def check_tuning_seeds(
    protocol: Protocol,
    train_seeds: Iterable[int],
    eval_episodes: Iterable[int],
    *,
    n_envs: int | None = None,
) -> None:
    """Refuse a tuning run that would touch what the protocol reports: a training seed whose
    training envs share a seed with a reported run's, or one that is a reported evaluation
    episode, or an evaluation episode that is a reported one or a curve episode.

    :param protocol: the protocol.
    :param train_seeds: the tuning command's training seeds.
    :param eval_episodes: the tuning command's evaluation episodes (env seeds).
    :param n_envs: training envs per tuning run (None: the protocol's).
    :raises ProtocolError: naming the first offending seed.
    """
    n_envs = protocol.n_envs if n_envs is None else n_envs
    reported_envs = _envs(protocol.train_seeds, protocol.n_envs)
    reported_episodes = set(protocol.eval_episodes)
    for seed in train_seeds:
        envs = _envs([seed], n_envs)
        if envs & reported_envs:
            raise ProtocolError(
                f"tuning training seed {seed} reaches the reported runs' training envs "
                f"(seeds {protocol.train_seed_start}..{max(reported_envs)}); use the tuning "
                f"seeds {protocol.tuning_seeds[0]}..{protocol.tuning_seeds[-1]}"
            )
        if envs & reported_episodes:
            raise ProtocolError(
                f"tuning training seed {seed} seeds a training env with a reported evaluation "
                f"episode ({min(envs & reported_episodes)})"
            )
    for episode in eval_episodes:
        if episode in reported_episodes:
            raise ProtocolError(
                f"tuning evaluation episode {episode} is a reported evaluation episode "
                f"({protocol.eval_episodes[0]}..{protocol.eval_episodes[-1]}); use the tuning "
                f"episodes {protocol.tuning_episodes[0]}..{protocol.tuning_episodes[-1]}"
            )
        if episode in protocol.curve_episodes:
            raise ProtocolError(
                f"tuning evaluation episode {episode} is an episode of the reported runs' "
                f"held-out curve ({protocol.curve_episodes[0]}..{protocol.curve_episodes[-1]})"
            )
