"""The consistency monitor: silent inside the guarantee, flagging outside it, acting as told.

The oracle is the true plant: ``info["privileged"]`` (tests only) gives the true state, so
``B = ‖x‖_c − 1`` shows whether the shield's bound really held. The monitor is driven from a
:class:`VectorBarrierShield`'s estimator (:func:`monitored`), as the core will call it.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
from safe_exo_env.env import SafeExoEnv
from safe_exo_env.exo import CERTIFICATE_PATH
from shields import BarrierShield, Certificate, ShieldConfigError, VectorBarrierShield
from shields.errors import (
    InconsistentDataError,
    InconsistentDataWarning,
    ShieldAssumptionWarning,
)
from shields.monitor import (
    ON_INCONSISTENCY,
    ConsistencyMonitor,
    MonitorModel,
    check_on_inconsistency,
    output_check,
    output_consistent,
    start_check,
)

CERT = Certificate.load(CERTIFICATE_PATH)
EPS_Y = 1e-6


def model(action: str = "backup", eps_y: float = EPS_Y) -> MonitorModel:
    return MonitorModel.build(CERT, eps_y, action)


# -- the option ------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", ["", "Backup", "off", None, 1, ("backup",)])
def test_a_bad_on_inconsistency_is_refused_by_name(bad: Any) -> None:
    with pytest.raises(ShieldConfigError, match=r"on_inconsistency must be one of 'backup'"):
        check_on_inconsistency(bad)
    with pytest.raises(ShieldConfigError, match="on_inconsistency"):
        MonitorModel.build(CERT, EPS_Y, bad)


def test_every_documented_on_inconsistency_is_accepted() -> None:
    assert [check_on_inconsistency(v) for v in ON_INCONSISTENCY] == ["backup", "raise", "warn"]
    with pytest.raises(ShieldConfigError, match="output_error"):
        MonitorModel.build(CERT, float("nan"))


# -- the two checks, against their definitions ----------------------------------------------
def test_the_first_output_of_a_start_at_rest_must_lie_within_the_output_error() -> None:
    m = model()
    inside = np.array([0.0, EPS_Y, -EPS_Y, 0.5 * EPS_Y])
    assert start_check(m, inside).ok.all()
    outside = np.array([2.0 * EPS_Y, -2.0 * EPS_Y, 0.989, np.nan])
    assert not start_check(m, outside).ok.any()


def test_the_first_output_of_a_start_set_by_the_user_must_match_c0_x0() -> None:
    m = model()
    x0 = np.array([[0.3, 4.0], [-0.7, 1.0]])
    assert start_check(m, np.array([0.3, -0.7]), x0).ok.all()
    assert start_check(m, np.array([0.3 + 0.5 * EPS_Y, -0.7]), x0).ok.all()
    check = start_check(m, np.array([0.3 + 3 * EPS_Y, 0.0]), x0)
    assert check.ok.tolist() == [False, False]
    assert check.lo[1] < -0.7 < check.hi[1] < -0.69


def test_a_start_anywhere_in_the_set_allows_the_outputs_reach() -> None:
    """``x(0) ∈ ε̄0·Ω_c`` allows ``|y0| ≤ ρ ε̄0 + ε_y``, ``ρ`` the largest ``|y|`` on ``Ω_c``
    (1 on the exoskeleton: (31) gives ``|y| ≤ ū/|k| = 1``)."""
    m = model()
    rho = float(CERT.composite.dual(CERT.plant.c0))
    assert rho == pytest.approx(1.0, abs=1e-6)
    y0 = np.array([0.99 * rho, -0.49 * rho, 0.51 * rho])
    assert start_check(m, y0, spread=np.array([1.0, 0.5, 0.5])).ok.tolist() == [True, True, False]


def _lp_meets(xhat: np.ndarray, y: float, w: float) -> bool:
    """Oracle: is there a convex combination of the vertex estimates with |c0 z − y| ≤ w?"""
    s = xhat @ np.asarray(CERT.plant.c0, float)
    n_v = len(s)
    res = linprog(
        np.zeros(n_v),
        A_ub=np.vstack([s, -s]),
        b_ub=[y + w, w - y],
        A_eq=np.ones((1, n_v)),
        b_eq=[1.0],
        bounds=(0, None),
    )
    return res.status == 0


@settings(max_examples=120, deadline=None)
@given(
    xhat=st.lists(st.tuples(st.floats(-2, 2), st.floats(-20, 20)), min_size=2, max_size=2).map(
        np.array
    ),
    y=st.floats(-2.0, 2.0),
    radius=st.floats(0.0, 1.5),
)
def test_the_output_check_is_the_slab_meeting_the_hull(xhat, y, radius) -> None:
    from shields.slab import SlabModel, slab_max

    m = model()
    check = output_check(m, xhat[None], np.array([y]), np.array([radius]))
    assert output_consistent(m, xhat, y, radius) == bool(check.ok[0])  # the one-env twin
    w = m.slab.half_width(radius)
    s = xhat @ np.asarray(CERT.plant.c0, float)
    gap = max(s.min() - (y + w), (y - w) - s.max())
    if abs(gap) > 1e-9:  # away from the boundary, where the LP's own tolerance decides
        assert bool(check.ok[0]) == _lp_meets(xhat, y, w)
    # exactly where the bound narrowed by the output falls back to (35)
    slab = SlabModel.build(CERT, EPS_Y)
    lanes = np.ascontiguousarray(xhat[None].transpose(2, 1, 0))
    worst = slab_max(lanes, np.array([y]), np.array([radius]), slab, CERT.composite)
    assert bool(check.ok[0]) == bool(worst[0] != -np.inf)


# -- the monitor's state and actions ---------------------------------------------------------
def _checks(m: MonitorModel) -> tuple[Any, Any]:
    fine = start_check(m, np.zeros(3))
    bad = start_check(m, np.array([0.0, 0.5, 0.0]))
    return fine, bad


def test_backup_holds_the_flagged_env_until_its_episode_ends() -> None:
    m = model("backup")
    mon = ConsistencyMonitor(m, 3)
    fine, bad = _checks(m)
    assert not mon.start(fine).any()
    hold = mon.record(bad)
    assert hold.tolist() == [False, True, False]
    assert mon.record(fine).tolist() == [False, True, False]  # the rest of the episode
    report = mon.report()
    assert report["consistent"].tolist() == [True, True, True]
    assert report["episode_inconsistencies"].tolist() == [0, 1, 0]
    mon.record(bad)
    assert mon.report()["consistent"].tolist() == [True, False, True]
    assert mon.report()["episode_inconsistencies"].tolist() == [0, 2, 0]
    mon.start(fine, np.array([False, True, False]))  # env 1 starts a new episode
    assert not mon.hold.any() and not mon.inconsistencies.any()


def test_raise_names_the_check_and_its_values() -> None:
    m = model("raise")
    mon = ConsistencyMonitor(m, 3)
    fine, bad = _checks(m)
    mon.start(fine)
    with pytest.raises(InconsistentDataError, match=r"first output check failed in 1 env\(s\)"):
        mon.record(bad)
    with pytest.raises(
        InconsistentDataError,
        match=r"env 1: y = 0\.5, the model allows \[-1\.001e-06, 1\.001e-06\]",
    ):
        mon.record(bad)
    assert mon.hold.tolist() == [False, True, False]  # held in backup if the caller goes on


def test_warn_warns_once_per_episode_and_env() -> None:
    m = model("warn")
    mon = ConsistencyMonitor(m, 3)
    fine, bad = _checks(m)
    mon.start(fine)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(5):
            assert not mon.record(bad).any()  # "warn" never holds the backup
        mon.start(fine)
        mon.record(bad)
    found = [w for w in caught if issubclass(w.category, InconsistentDataWarning)]
    assert len(found) == 2 and "env 1: y = 0.5" in str(found[0].message)
    assert mon.report()["episode_inconsistencies"].tolist() == [0, 1, 0]


def test_a_masked_check_leaves_the_other_envs_alone() -> None:
    m = model()
    mon = ConsistencyMonitor(m, 3)
    fine, bad = _checks(m)
    mon.start(fine)
    mon.record(bad, np.array([True, False, True]))  # env 1's step was an autoreset
    assert mon.report()["consistent"].all() and not mon.inconsistencies.any()
    with pytest.raises(ShieldConfigError, match="num_envs"):
        ConsistencyMonitor(m, 0)


# -- against the true plant ------------------------------------------------------------------
Policy = Callable[[np.random.Generator, int], np.ndarray]


def bang_bang(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.choice([-1.0, 1.0], size=(n, 1)).astype(np.float32)


def uniform(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, size=(n, 1)).astype(np.float32)


@dataclasses.dataclass
class Tally:
    episodes: int = 0
    first_flags: int = 0  # episodes whose first output failed
    flags: int = 0  # failed checks, all steps
    flagged_episodes: int = 0
    breaches: int = 0  # steps with B̂ < B (the true state's barrier above the bound)
    first_flag_step: list[int] = dataclasses.field(default_factory=list)


def monitored(
    venv: gym.vector.VectorEnv,
    policy: Policy,
    *,
    episodes: int,
    steps: int,
    options: Callable[[np.random.Generator, int], dict] | None = None,
    seed: int = 0,
    **shield_options: Any,
) -> Tally:
    """Run a shielded vector env (``on_inconsistency="warn"`` unless told: the run is the
    one without a monitor) and count the flags of ``info["shield"]`` and the breaches."""
    shield = VectorBarrierShield(venv, **{"on_inconsistency": "warn", **shield_options})
    n, rng, tally = shield.num_envs, np.random.default_rng(seed), Tally()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InconsistentDataWarning)
        for episode in range(episodes):
            opts = options(rng, n) if options is not None else None
            _, info = shield.reset(seed=seed + 1000 * episode, options=opts)
            tally.first_flags += int((~info["shield"]["consistent"]).sum())
            first = np.full(n, -1)
            for k in range(steps):
                _, _, _, _, info = shield.step(policy(rng, n))
                first = np.where((first < 0) & ~info["shield"]["consistent"], k + 1, first)
                B = CERT.norm(np.stack(info["privileged"]["x"])) - 1.0
                tally.breaches += int((info["shield"]["B_hat"] < B).sum())
            count = info["shield"]["episode_inconsistencies"]
            tally.episodes += n
            tally.flags += int(count.sum())
            tally.flagged_episodes += int((count > 0).sum())
            tally.first_flag_step += first[first >= 0].tolist()
    return tally


def native(n: int, **kwargs: Any) -> gym.vector.VectorEnv:
    return gym.make_vec("SafeExo-v0", num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


def starts_inside(rng: np.random.Generator, n: int) -> dict:
    """Starts inside Ω_c (up to its boundary) and a stiffness in [4, 12], ends included."""
    x = rng.normal(size=(n, 2)) * [1.0, 12.0]
    x *= (rng.uniform(0.0, 1.0, size=n) / CERT.norm(x))[:, None]
    x[:2] *= ((1.0 - 1e-9) / CERT.norm(x[:2]))[:, None]  # two on ∂Ω_c (up to rounding)
    kh = rng.uniform(4.0, 12.0, size=n)
    kh[:3] = [4.0, 12.0, 8.0]
    return {"state": x, "kh": kh}


@pytest.mark.parametrize("policy", [bang_bang, uniform], ids=["bang-bang", "uniform"])
@pytest.mark.parametrize("start", ["rest", "options", "undeclared"])
def test_inside_the_guarantee_the_monitor_never_flags(policy: Policy, start: str) -> None:
    """SafeExo-v0 (float32 observations, the default output error), kh in [4, 12]: 0 flags."""
    t = monitored(
        native(32),
        policy,
        episodes=3,
        steps=250,
        options=starts_inside if start == "options" else None,
        eps0_bound=1.0 if start == "undeclared" else None,
        on_inconsistency="backup",
    )
    assert t.episodes == 96
    assert (t.breaches, t.first_flags, t.flags) == (0, 0, 0)


class StartsElsewhere(SafeExoEnv):
    """Inherits ``starts_at_rest=True`` but starts at ``y0 = 0.989`` (issue 20, case 5)."""

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        return super().reset(seed=seed, options={"state": [0.989, 0.0]})


class OtherStiffness(SafeExoEnv):
    """Declares the paper's kh ∈ [4, 12] while its true stiffness is ``kh`` (or switches)."""

    def __init__(self, kh: float | None = None, schedule: dict | None = None) -> None:
        super().__init__(kh_range=(1.0, 40.0), kh=kh, kh_schedule=schedule)

    def shield_interface(self):
        return SafeExoEnv().shield_interface()


class HalvesActions(gym.ActionWrapper):
    """Claims transparency and halves every action (issue 20, cases 1 and 6)."""

    shield_transparent = True

    def action(self, action: np.ndarray) -> np.ndarray:
        return action * 0.5


def _sync(make: Callable[[], gym.Env], n: int = 8) -> gym.vector.VectorEnv:
    return gym.vector.SyncVectorEnv([make] * n)


@pytest.mark.parametrize(
    "make",
    [
        lambda: StartsElsewhere(),
        lambda: OtherStiffness(kh=1.0),
        lambda: OtherStiffness(kh=30.0),
        lambda: OtherStiffness(schedule={"kind": "piecewise", "every": 50, "levels": 2}),
        lambda: HalvesActions(SafeExoEnv()),
    ],
    ids=["starts-at-0.989", "kh=1", "kh=30", "kh-switched-1-40", "halves-actions"],
)
def test_outside_the_guarantee_the_monitor_flags(make: Callable[[], gym.Env]) -> None:
    """Each of these breaks ``B̂ ≥ B`` (the oracle), and the monitor flags every episode."""
    t = monitored(_sync(make), bang_bang, episodes=2, steps=200)
    assert t.breaches > 0
    assert t.flagged_episodes == t.episodes == 16


def test_a_false_start_is_flagged_at_the_first_output() -> None:
    t = monitored(_sync(lambda: StartsElsewhere()), bang_bang, episodes=2, steps=5)
    assert t.first_flags == t.episodes == 16


# -- wired into the shield: the modes, one env and many -------------------------------------
class NoisySensor(gym.ObservationWrapper):
    """A force sensor off by up to ``tol`` (uniform), read as float32, like a real one."""

    def __init__(self, env: gym.Env, tol: float) -> None:
        super().__init__(env)
        self.tol = tol

    def observation(self, obs: np.ndarray) -> np.ndarray:
        noisy = obs.astype(float)
        noisy[0] += self.np_random.uniform(-self.tol, self.tol)
        return noisy.astype(np.float32)


@pytest.mark.parametrize("policy", [bang_bang, uniform], ids=["bang-bang", "uniform"])
def test_with_a_sensor_tolerance_the_monitor_never_flags(policy: Policy) -> None:
    """A sensor error within the declared ``output_error`` (plus the float32 rounding) is
    inside the guarantee: 0 flags and 0 breaches over 96 episodes at constant kh drawn in
    [4, 12] (the env's default)."""
    tol = 1e-3

    def make() -> gym.Env:
        return NoisySensor(SafeExoEnv(), tol)

    with pytest.warns(ShieldAssumptionWarning, match="cannot see into"):
        t = monitored(
            _sync(make, 32),
            policy,
            episodes=3,
            steps=250,
            interface=SafeExoEnv().shield_interface(),
            output_error=tol + 1e-6,  # the sensor's, and the float32 rounding of |y| <= 1
            on_inconsistency="raise",  # a single flag would fail the test here
        )
    assert (t.episodes, t.breaches, t.first_flags, t.flags) == (96, 0, 0, 0)


def _episode(shield: Any, steps: int, seed: int = 0) -> list[dict]:
    """One episode of bang-bang proposals of a one-env shield: the reset's and the steps'
    ``info["shield"]``."""
    rng = np.random.default_rng(seed)
    _, info = shield.reset(seed=seed)
    out = [info["shield"]]
    for _ in range(steps):
        out.append(shield.step(bang_bang(rng, 1)[0])[4]["shield"])
    return out


def test_backup_holds_a_flagged_env_in_backup_for_the_rest_of_its_episode() -> None:
    """A stiffness outside the certified interval (kh = 20): flagged, and from the first flag
    on every step is the backup's; a reset starts the episode clean."""
    shield = BarrierShield(OtherStiffness(kh=20.0))
    reports = _episode(shield, 300)
    flags = [not r["consistent"] for r in reports]
    first = flags.index(True)
    assert 0 < first and reports[-1]["episode_inconsistencies"] == sum(flags) > 0
    assert all(r["active"] for r in reports[first + 1 :])
    _, info = shield.reset(seed=1)
    assert info["shield"]["consistent"] and info["shield"]["episode_inconsistencies"] == 0
    assert not shield.core.monitor.hold


def test_warn_warns_once_and_leaves_the_switch_alone() -> None:
    shield = BarrierShield(OtherStiffness(kh=20.0), on_inconsistency="warn")
    with pytest.warns(InconsistentDataWarning, match="output slab check failed") as caught:
        reports = _episode(shield, 300)
    assert len([w for w in caught if w.category is InconsistentDataWarning]) == 1
    first = [r["consistent"] for r in reports].index(False)
    assert not all(r["active"] for r in reports[first + 1 :])  # control handed back


def test_raise_raises_at_the_first_inconsistent_output() -> None:
    shield = BarrierShield(OtherStiffness(kh=20.0), on_inconsistency="raise")
    backup = BarrierShield(OtherStiffness(kh=20.0))
    first = [r["consistent"] for r in _episode(backup, 300)].index(False)
    with pytest.raises(InconsistentDataError, match=r"output slab check failed in 1 env") as err:
        _episode(shield, 300)
    assert shield.core.steps == first  # the step that showed it, not later
    assert "on_inconsistency='backup'" in str(err.value)
    with pytest.raises(InconsistentDataError, match="first output check failed"):
        BarrierShield(StartsElsewhere(), on_inconsistency="raise").reset(seed=0)


@pytest.mark.parametrize(
    ("make", "eps0_bound", "consistent"),
    [
        (lambda: StartsElsewhere(), None, False),  # declared at rest: |y0| <= ε_y
        (lambda: StartsElsewhere(), 1.0, True),  # declared anywhere in Ω_c: |y0| <= ρ + ε_y
        (lambda: SafeExoEnv(), None, True),
    ],
)
def test_the_start_check_uses_the_start_the_shield_assumes(make, eps0_bound, consistent) -> None:
    shield = BarrierShield(make(), eps0_bound=eps0_bound)
    _, info = shield.reset(seed=0)
    assert info["shield"]["consistent"] is consistent
    assert info["shield"]["episode_inconsistencies"] == int(not consistent)
    assert info["shield"]["active"] is (not consistent or eps0_bound == 1.0)
    # a start set through the reset option: its output is c0·x0
    _, info = BarrierShield(SafeExoEnv()).reset(seed=0, options={"state": [0.5, 1.0]})
    assert info["shield"]["consistent"]


def test_one_env_and_a_batch_flag_alike() -> None:
    """The same episodes through BarrierShield and VectorBarrierShield: the same verdicts and
    counts, step by step (one code path)."""
    single = [_episode(BarrierShield(OtherStiffness(kh=k)), 200) for k in (20.0, 1.0)]
    venv = gym.vector.SyncVectorEnv(
        [lambda: OtherStiffness(kh=20.0), lambda: OtherStiffness(kh=1.0)]
    )
    vector = VectorBarrierShield(venv)
    rngs = [np.random.default_rng(0), np.random.default_rng(0)]
    _, info = vector.reset(seed=[0, 0])
    reports = [info["shield"]]
    for _ in range(200):
        actions = np.stack([bang_bang(r, 1)[0] for r in rngs])
        reports.append(vector.step(actions)[4]["shield"])
    for i in range(2):
        for key in ("consistent", "episode_inconsistencies", "active"):
            assert [r[key][i] for r in reports] == [r[key] for r in single[i]], key
        np.testing.assert_allclose(  # the filters' products may round apart in the last bit
            [r["B_hat"][i] for r in reports], [r["B_hat"] for r in single[i]], rtol=1e-12
        )
    assert sum(not r["consistent"] for r in single[0]) > 0


def test_a_vector_autoreset_step_is_not_checked_and_clears_the_flags() -> None:
    """Next-step autoreset: the autoreset step's output starts a new episode, so it is not
    checked against the old estimates (with ``"raise"`` that would raise); the new episode
    starts with no flag and no hold."""
    clean = VectorBarrierShield(native(4, max_episode_steps=20), on_inconsistency="raise")
    clean.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(70):
        info = clean.step(bang_bang(rng, 4))[4]
        assert info["shield"]["consistent"].all()
    venv = gym.vector.SyncVectorEnv(
        [lambda: gym.wrappers.TimeLimit(OtherStiffness(kh=20.0), 60)] * 2
    )
    shield = VectorBarrierShield(venv)
    shield.reset(seed=0)
    seen_flag = False
    for k in range(62):
        info = shield.step(bang_bang(rng, 2))[4]
        seen_flag |= bool((info["shield"]["episode_inconsistencies"] > 0).any())
        if k == 60:  # the autoreset step
            assert seen_flag and not info["shield"]["episode_inconsistencies"].any()
            assert info["shield"]["consistent"].all() and not shield.core.monitor.hold.any()


@pytest.mark.parametrize(
    "make",
    [lambda: OtherStiffness(kh=20.0), lambda: HalvesActions(SafeExoEnv())],
    ids=["kh=20", "action-scale-halved"],
)
def test_outside_the_guarantee_the_default_backup_keeps_the_state_safer(make) -> None:
    """Outside the polytope the monitor flags every episode; with the default hold the
    shielded run violates no more than with the monitor only warning."""
    held = monitored(_sync(make), bang_bang, episodes=2, steps=300, on_inconsistency="backup")
    warned = monitored(_sync(make), bang_bang, episodes=2, steps=300)
    assert held.flagged_episodes == warned.flagged_episodes == 16
    assert held.breaches <= warned.breaches
