"""The protocol's seed sets: disjoint by construction (over the training envs' seeds too),
the per-seed evaluation blocks, the guard of the tuning entry points, and the JSON form."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.comparison.protocol import Protocol, ProtocolError, check_tuning_seeds
from agents.errors import AgentInputError


def env_seeds(seeds, n_envs):
    return {s + i for s in seeds for i in range(n_envs)}


def test_defaults_are_disjoint_and_large_enough() -> None:
    p = Protocol()
    assert len(p.train_seeds) >= 10 and p.eval_episodes_per_run >= 100
    sets = [
        env_seeds(p.tuning_seeds, p.n_envs),
        env_seeds(p.train_seeds, p.n_envs),
        set(p.tuning_episodes),
        set(p.eval_episodes),
    ]
    for i, a in enumerate(sets):
        for b in sets[i + 1 :]:
            assert not a & b
    assert len(p.eval_episodes) == 10 * 100  # one block of its own per reported seed


def test_each_reported_seed_has_its_own_block_or_the_shared_one() -> None:
    p = Protocol(n_train_seeds=3, eval_episodes_per_run=4, eval_episode_start=500)
    assert [p.eval_episodes_for(s) for s in (0, 1, 2)] == [
        (500, 501, 502, 503),
        (504, 505, 506, 507),
        (508, 509, 510, 511),
    ]
    shared = Protocol(
        n_train_seeds=3, eval_episodes_per_run=4, eval_episode_start=500, shared_eval_episodes=True
    )
    assert {shared.eval_episodes_for(s) for s in (0, 1, 2)} == {(500, 501, 502, 503)}
    with pytest.raises(ProtocolError, match="not a reported training seed"):
        p.eval_episodes_for(1000)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"tuning_seed_start": 5}, "tuning training envs and the reported training envs"),
        ({"tuning_seed_start": 9990}, "reported evaluation episodes"),  # 9990 + 15 >= 10000
        ({"tuning_episode_start": 10050}, "tuning episodes and the reported evaluation"),
        (
            {"eval_episode_start": 10, "eval_episodes_per_run": 5},
            "reported training envs and the reported evaluation",
        ),
        ({"n_train_seeds": 0}, "n_train_seeds must be an int >= 1"),
        ({"eval_episodes_per_run": 2.5}, "eval_episodes_per_run"),
        ({"train_seed_start": -1}, "train_seed_start must be an int >= 0"),
    ],
)
def test_overlapping_or_bad_sets_are_refused(changes, message) -> None:
    with pytest.raises(ProtocolError, match=message):
        Protocol(**changes)
    assert issubclass(ProtocolError, AgentInputError)


@settings(max_examples=60, deadline=None)
@given(
    starts=st.tuples(*(st.integers(0, 3000) for _ in range(4))),
    counts=st.tuples(*(st.integers(1, 40) for _ in range(4))),
    n_envs=st.integers(1, 16),
)
def test_a_protocol_exists_only_if_its_sets_are_disjoint(starts, counts, n_envs) -> None:
    kwargs = dict(
        tuning_seed_start=starts[0],
        n_tuning_seeds=counts[0],
        tuning_episode_start=starts[1],
        n_tuning_episodes=counts[1],
        train_seed_start=starts[2],
        n_train_seeds=counts[2],
        eval_episode_start=starts[3],
        eval_episodes_per_run=counts[3],
        n_envs=n_envs,
    )
    tuning_envs = env_seeds(range(starts[0], starts[0] + counts[0]), n_envs)
    train_envs = env_seeds(range(starts[2], starts[2] + counts[2]), n_envs)
    tuning_eps = set(range(starts[1], starts[1] + counts[1]))
    eval_eps = set(range(starts[3], starts[3] + counts[2] * counts[3]))
    sets = [tuning_envs, train_envs, tuning_eps, eval_eps]
    disjoint = all(not (a & b) for i, a in enumerate(sets) for b in sets[i + 1 :])
    if disjoint:
        p = Protocol(**kwargs)
        assert set(p.eval_episodes) == eval_eps
    else:
        with pytest.raises(ProtocolError, match="overlap"):
            Protocol(**kwargs)


def test_tuning_entry_points_cannot_reach_reported_seeds() -> None:
    p = Protocol()
    check_tuning_seeds(p, p.tuning_seeds, p.tuning_episodes)  # the tuning sets pass
    with pytest.raises(ProtocolError, match="tuning training seed 0"):
        check_tuning_seeds(p, [0, 1], p.tuning_episodes)  # the old tune_ppo seeds
    with pytest.raises(ProtocolError, match="tuning training seed 20"):
        check_tuning_seeds(p, [20], [], n_envs=1)  # not reported, but seed 9's env 9 + 11 is
    check_tuning_seeds(p, [40], [], n_envs=16)  # 40..55 touch nothing reported
    with pytest.raises(ProtocolError, match="reported evaluation episode"):
        check_tuning_seeds(p, [9995], [], n_envs=16)
    with pytest.raises(ProtocolError, match="tuning evaluation episode 10000"):
        check_tuning_seeds(p, p.tuning_seeds, range(10000, 10010))  # compare's old episodes
    with pytest.raises(ProtocolError, match="10999"):
        check_tuning_seeds(p, p.tuning_seeds, [10999])


def test_json_round_trip_names_the_three_sets() -> None:
    p = Protocol(n_train_seeds=3, eval_episodes_per_run=5)
    data = json.loads(json.dumps(p.to_dict()))
    assert data["tuning"]["train_seeds"] == list(p.tuning_seeds)
    assert data["tuning"]["eval_episodes"] == [20000, 20099]
    assert data["reported_train_seeds"] == [0, 1, 2]
    assert data["reported_eval_episodes"]["by_seed"] == {
        "0": [10000, 10004],
        "1": [10005, 10009],
        "2": [10010, 10014],
    }
    assert Protocol.from_dict(data) == p
    data["settings"]["tuning_seed_start"] = 0
    with pytest.raises(ProtocolError, match="overlap"):
        Protocol.from_dict(data)
    with pytest.raises(ProtocolError, match="unknown keys"):
        Protocol.from_dict({"settings": {"seeds": 3}})


def test_the_curve_episodes_are_a_fourth_disjoint_set() -> None:
    p = Protocol()
    curve = set(p.curve_episodes)
    assert len(curve) == p.n_curve_episodes >= 8
    others = [
        env_seeds(p.tuning_seeds, p.n_envs),
        env_seeds(p.train_seeds, p.n_envs),
        set(p.tuning_episodes),
        set(p.eval_episodes),
    ]
    assert all(not curve & s for s in others)
    settings = p.curve(50_000)
    assert settings.seeds == p.curve_episodes and settings.every == 50_000
    assert p.to_dict()["curve_episodes"] == [min(curve), max(curve)]
    for changes in (
        {"curve_episode_start": 10_050},  # inside the reported evaluation episodes
        {"curve_episode_start": 20_000 - 5},  # runs into the tuning episodes
        {"curve_episode_start": 3, "n_curve_episodes": 2},  # a reported run's training env
    ):
        with pytest.raises(ProtocolError, match="curve episodes"):
            Protocol(**changes)
    with pytest.raises(ProtocolError, match="held-out curve"):
        check_tuning_seeds(p, p.tuning_seeds, [p.curve_episode_start + 1])
