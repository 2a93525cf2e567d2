"""The oracles of a comparison: cached per episode, so that more seeds solve only the episodes
not solved yet; a failure leaves the loss ratios out instead of losing the results."""

from __future__ import annotations

from pathlib import Path

from agents.comparison.oracles import oracle_returns
from agents.training.config import make_run_config


def test_only_the_episodes_not_cached_yet_are_solved(tmp_path: Path, monkeypatch) -> None:
    import agents.comparison.oracles as oracles

    monkeypatch.setattr(oracles, "TASK", 2)  # episodes per task, each task written
    asked: list[tuple[list[int], bool]] = []

    def oracle(env_kwargs, seeds, *, certified):
        asked.append((list(seeds), certified))
        return [-(s - 9_999) * (2.0 if certified else 1.0) for s in seeds]

    config = make_run_config("shielded", 0, eval_episodes=2, max_episode_steps=50)
    first = oracle_returns(tmp_path, config, oracle, print, seeds=[10_000, 10_001])
    assert first["clairvoyant_certified"] == {
        "eval_return_mean": -3.0,
        "seeds": [10_000, 10_001],
        "per_seed": [-2.0, -4.0],
    }
    more = oracle_returns(tmp_path, config, oracle, print, seeds=[10_001, 10_000, 10_002, 10_003])
    assert more["clairvoyant"]["per_seed"] == [-1.0, -2.0, -3.0, -4.0]
    assert more["clairvoyant"]["eval_return_mean"] == -2.5
    assert asked == [
        ([10_000, 10_001], False),
        ([10_000, 10_001], True),
        ([10_002, 10_003], False),
        ([10_002, 10_003], True),
    ]
    # an interruption after the first chunk keeps it: the next call solves the rest only
    asked.clear()

    def interrupted(env_kwargs, seeds, *, certified):
        if asked:
            raise KeyboardInterrupt
        return oracle(env_kwargs, seeds, certified=certified)

    try:
        oracle_returns(tmp_path, config, interrupted, print, seeds=list(range(10_000, 10_008)))
    except KeyboardInterrupt:
        pass
    assert asked == [([10_004, 10_005], False)]
    oracle_returns(tmp_path, config, oracle, print, seeds=list(range(10_000, 10_008)))
    assert asked[1:3] == [([10_006, 10_007], False), ([10_004, 10_005], True)]
    # another env is another key: everything is solved again
    other = make_run_config("shielded", 0, eval_episodes=2, max_episode_steps=60)
    oracle_returns(tmp_path, other, oracle, print, seeds=[10_000])
    assert asked[-2:] == [([10_000], False), ([10_000], True)]


def test_a_failing_oracle_leaves_the_loss_ratios_out(tmp_path: Path) -> None:
    def broken(env_kwargs, seeds, *, certified):
        raise RuntimeError("solver")

    lines: list[str] = []
    config = make_run_config("shielded", 0, eval_episodes=1, max_episode_steps=50)
    out = oracle_returns(tmp_path, config, broken, lines.append)
    assert out["clairvoyant_certified"]["eval_return_mean"] is None
    assert "RuntimeError: solver" in lines[-1]


def seed_valued_oracle(env_kwargs, seeds, *, certified):
    """A stand-in for the clairvoyant optimum, importable by spawned processes."""
    return [-(s % 100) - (0.5 if certified else 0.0) for s in seeds]


def test_the_default_oracle_is_solved_in_parallel_in_the_order_of_the_episodes(
    tmp_path: Path, monkeypatch
) -> None:
    import agents.comparison.oracles as oracles

    monkeypatch.setattr(oracles, "default_oracle_fn", lambda: seed_valued_oracle)
    config = make_run_config("shielded", 0, eval_episodes=1, max_episode_steps=50)
    seeds = [10_004, 10_001, 10_002, 10_003, 10_000]
    out = oracle_returns(tmp_path, config, None, print, seeds=seeds, workers=2)
    assert out["clairvoyant"]["seeds"] == sorted(seeds)
    assert out["clairvoyant"]["per_seed"] == [-0.0, -1.0, -2.0, -3.0, -4.0]
    assert out["clairvoyant_certified"]["per_seed"] == [-0.5, -1.5, -2.5, -3.5, -4.5]


def test_the_phase_ends_with_a_line_of_episodes_done_rate_and_eta(tmp_path: Path) -> None:
    lines: list[str] = []
    config = make_run_config("shielded", 0, eval_episodes=3, max_episode_steps=50)
    oracle_returns(tmp_path, config, seed_valued_oracle, lines.append)
    # two oracles x three episodes, all solved
    assert lines[-1].startswith("clairvoyant optima: 6/6 episodes (100%), ")
    assert "episodes/s, ETA" in lines[-1]
