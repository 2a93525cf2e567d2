"""BarrierShield and VectorBarrierShield on SafeExo-v0: the guarantee, the flags, the config."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
from safe_exo_env.exo import CERTIFICATE_PATH
from shields import (
    BarrierShield,
    Certificate,
    CertificateMismatchError,
    InvalidStateError,
    SampledDataError,
    ShieldConfigError,
    VectorBarrierShield,
)
from shields.configure import rounding_error
from shields.interface import LinearActionMap
from shields.logic import INFO_KEYS


class ActionRecorder(gym.Wrapper):
    """Below the shield: records what actually reaches the env (and changes nothing)."""

    shield_transparent = True

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.received: list[np.ndarray] = []

    def step(self, action: Any):
        self.received.append(np.array(action, dtype=float))
        return self.env.step(action)


def tracker(obs: np.ndarray, gain: float = 4.0) -> np.ndarray:
    """An unsafe tracker of the previewed reference: it asks for |y| > 1 when the ref does."""
    return np.clip([gain * (obs[2] - obs[0]) + obs[2]], -1.0, 1.0).astype(np.float32)


def run(env: gym.Env, policy, steps: int, seed: int, options: dict | None = None) -> dict:
    obs, info = env.reset(seed=seed, options=options)
    rng = np.random.default_rng(seed)
    out: dict[str, list] = {"B": [], "B_hat": [], "cost": [], "active": [], "sent": []}
    cert = env.certificate if isinstance(env, BarrierShield) else None
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(policy(obs, rng))
        out["cost"].append(info["cost"])
        if cert is not None:
            out["B"].append(float(cert.norm(info["privileged"]["x"])) - 1.0)
            out["B_hat"].append(info["shield"]["B_hat"])
            out["active"].append(info["shield"]["active"])
            out["sent"].append(info["shield"]["applied_action"])
        if term or trunc:
            break
    return {k: np.array(v) for k, v in out.items()}


POLICIES = {
    "tracker": lambda obs, rng: tracker(obs),
    "random": lambda obs, rng: rng.uniform(-1, 1, 1).astype(np.float32),
    "outward": lambda obs, rng: np.array([1.0 if obs[0] >= 0 else -1.0], np.float32),
}


@pytest.mark.parametrize("policy", sorted(POLICIES))
@pytest.mark.parametrize("kh", [4.0, 12.0])
def test_shielded_runs_never_violate_and_bound_holds(policy: str, kh: float) -> None:
    env = BarrierShield(gym.make("SafeExo-v0", reference="paper"))
    r = run(env, POLICIES[policy], 1000, seed=3, options={"kh": kh})
    assert r["cost"].sum() == 0.0
    assert np.all(r["B_hat"] >= r["B"] - 1e-12)
    assert np.all(r["B"] <= 0.0)


def test_the_same_unsafe_tracker_violates_without_the_shield() -> None:
    r = run(
        gym.make("SafeExo-v0", reference="paper"),
        POLICIES["tracker"],
        1000,
        seed=3,
        options={"kh": 8.0},
    )
    assert r["cost"].sum() > 0.0


def test_starts_in_backup_and_hands_over_after_the_transient() -> None:
    """With the paper's ε̄0 = 1 ("starts anywhere in Ω_c") the backup acts first."""
    env = BarrierShield(gym.make("SafeExo-v0", reference="paper"), eps0_bound=1.0)
    _, info = env.reset(seed=0, options={"kh": 8.0})
    assert info["shield"]["active"] and info["shield"]["B_hat"] == pytest.approx(0.0)
    r = run(env, lambda obs, rng: np.zeros(1, np.float32), 100, seed=0, options={"kh": 8.0})
    handover = int(np.argmin(r["active"]))
    assert r["active"][0] and not r["active"][-1] and not r["active"][handover:].any()
    # B̂ = e^{-αt} − 1 + d_k at rest: hand-over once it is below the return threshold.
    t = (handover + 1) * env.unwrapped.dt
    assert np.exp(-env.certificate.alpha * t) - 1.0 <= env.core.margin.b_lower + 1e-12


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1.5, -3.0])
def test_bad_proposals_are_replaced_by_the_backup_and_flagged(bad: float) -> None:
    inner = ActionRecorder(gym.make("SafeExo-v0"))
    env = BarrierShield(inner)
    env.reset(seed=1, options={"state": np.array([0.3, 2.0])})
    for _ in range(200):  # long enough to be in nominal mode
        _, _, _, _, info = env.step(np.array([0.0], np.float32))
    assert not info["shield"]["active"]
    core_y = env.core.y
    _, _, _, _, info = env.step(np.array([bad], np.float32))
    sent = inner.received[-1]
    assert np.all(np.isfinite(sent)) and np.all(np.abs(sent) <= 1.0)
    assert info["shield"]["overridden"] and info["shield"]["invalid_proposal"]
    expected = env.certificate.k * core_y / env.interface.u_max
    assert sent[0] == pytest.approx(expected, rel=1e-6)


def _nominal_shield() -> tuple[BarrierShield, ActionRecorder]:
    inner = ActionRecorder(gym.make("SafeExo-v0"))
    env = BarrierShield(inner)
    env.reset(seed=1, options={"state": np.array([0.3, 2.0])})
    for _ in range(200):
        _, _, _, _, info = env.step(np.array([0.0], np.float32))
    assert not info["shield"]["active"]
    return env, inner


@pytest.mark.parametrize(
    "action",
    [
        np.array([0.25], np.float32),
        np.array([0.25]),
        np.float32(0.25),
        0.25,
        [0.25],
        (0.25,),
        np.array([1], np.int64),
    ],
    ids=["f32", "f64", "np-scalar", "float", "list", "tuple", "int"],
)
def test_any_single_number_is_a_proposal_and_passes_unchanged(action: Any) -> None:
    env, inner = _nominal_shield()
    _, _, _, _, info = env.step(action)
    assert not info["shield"]["overridden"] and not info["shield"]["invalid_proposal"]
    assert info["shield"]["proposed_action"] == float(np.reshape(action, -1)[0])
    assert inner.received[-1] is action or np.array_equal(inner.received[-1], action)


@pytest.mark.parametrize(
    "action",
    [np.array([0.1, 0.2], np.float32), np.array([]), "one", [None], np.array([1j])],
    ids=["two", "empty", "str", "none", "complex"],
)
def test_anything_but_one_real_number_is_an_invalid_proposal(action: Any) -> None:
    env, inner = _nominal_shield()
    _, _, _, _, info = env.step(action)
    assert info["shield"]["overridden"] and info["shield"]["invalid_proposal"]
    sent = inner.received[-1]
    assert sent.shape == (1,) and np.isfinite(sent).all() and abs(sent[0]) <= 1.0


def test_backup_action_is_k_times_measured_output() -> None:
    inner = ActionRecorder(gym.make("SafeExo-v0"))
    env = BarrierShield(inner, eps0_bound=1.0)  # B̂(0) = 0: in backup mode at the start
    obs, _ = env.reset(seed=2, options={"state": np.array([0.6, 5.0]), "kh": 5.0})
    y = obs[0] * env.interface.output_map.scale
    _, _, _, _, info = env.step(np.array([0.9], np.float32))
    assert info["shield"]["active"] and info["shield"]["overridden"]
    assert inner.received[-1][0] == pytest.approx(env.certificate.k * y / 1.2, rel=1e-6)


def test_wrapper_contract() -> None:
    base = gym.make("SafeExo-v0")
    env = BarrierShield(base, b_upper=-0.05, b_lower=-0.1, intervention_penalty=0.5, eps0_bound=1.0)
    assert env.action_space == base.action_space
    assert env.spec is not None
    kwargs = env.spec.additional_wrappers[-1].kwargs
    assert kwargs["b_upper"] == -0.05 and kwargs["intervention_penalty"] == 0.5
    assert isinstance(env.certificate, Certificate)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.array([1.0], np.float32))
    assert info["shield"]["overridden"]  # backup during the start-up transient
    assert reward == pytest.approx(info["shield"]["raw_reward"] - 0.5)
    for key in (
        "active",
        "overridden",
        "B_hat",
        "proposed_action",
        "applied_action",
        "margin",
        "episode_interventions",
    ):
        assert key in info["shield"]


def test_explicit_configuration_equals_the_env_interface(paper_certificate: Certificate) -> None:
    iface = gym.make("SafeExo-v0").unwrapped.shield_interface()
    a = BarrierShield(gym.make("SafeExo-v0", reference="paper"))
    b = BarrierShield(
        gym.make("SafeExo-v0", reference="paper"),
        certificate=CERTIFICATE_PATH,  # a path, loaded afresh: the same decisions
        plant=iface.plant,
        dt=iface.dt,
        u_max=iface.u_max,
        action_map=iface.action_map,
        output_map=iface.output_map,
    )
    ra = run(a, POLICIES["tracker"], 400, seed=5)
    rb = run(b, POLICIES["tracker"], 400, seed=5)
    np.testing.assert_array_equal(ra["sent"], rb["sent"])


def test_mismatched_certificate_is_refused() -> None:
    with pytest.raises(CertificateMismatchError, match="outside the certificate's polytope"):
        BarrierShield(
            gym.make("SafeExo-v0", kh_range=(2.0, 20.0)),
            certificate=gym.make("SafeExo-v0").unwrapped.shield_interface().certificate,
        )
    with pytest.raises(ShieldConfigError, match="ships none"):
        BarrierShield(gym.make("SafeExo-v0", kh_range=(2.0, 20.0)))


def test_env_without_interface_needs_explicit_pieces() -> None:
    env = gym.make("Pendulum-v1")
    with pytest.raises(ShieldConfigError, match="pass plant, dt, u_max, action_map, output_map"):
        BarrierShield(env)


@pytest.mark.parametrize("dt", [0.005, 0.02, 0.05])
def test_holds_at_several_periods(dt: float) -> None:
    steps = round(8.0 / dt)
    env = BarrierShield(gym.make("SafeExo-v0", dt=dt, reference="paper", max_episode_steps=steps))
    r = run(env, POLICIES["outward"], steps, seed=7, options={"kh": 12.0})
    assert r["cost"].sum() == 0.0 and np.all(r["B_hat"] >= r["B"] - 1e-12)


def test_refuses_a_period_without_sound_margin() -> None:
    with pytest.raises(SampledDataError, match="too long"):
        BarrierShield(gym.make("SafeExo-v0", dt=0.2))


def test_vector_shield_equals_single_shields() -> None:
    num, steps, seed = 3, 1100, 11  # crosses an episode end (autoreset)
    venv = VectorBarrierShield(
        gym.make_vec(
            "SafeExo-v0", num_envs=num, vectorization_mode="vector_entry_point", reference="paper"
        )
    )
    singles = [BarrierShield(gym.make("SafeExo-v0", reference="paper")) for _ in range(num)]
    vobs, _ = venv.reset(seed=seed)
    sobs = [e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]
    rng = np.random.default_rng(0)
    for t in range(steps):
        actions = rng.uniform(-1.2, 1.2, (num, 1)).astype(np.float32)
        actions[rng.random((num, 1)) < 0.01] = np.nan
        vobs, _, _, _, vinfo = venv.step(actions)
        for i, e in enumerate(singles):
            if sobs[i] is None:  # the vector env autoresets on the step after an end
                sobs[i], _ = e.reset()
                continue
            sobs[i], _, term, trunc, info = e.step(actions[i])
            np.testing.assert_allclose(vobs[i], sobs[i], rtol=0, atol=1e-6, err_msg=f"t={t}")
            assert vinfo["shield"]["B_hat"][i] == pytest.approx(info["shield"]["B_hat"], abs=1e-9)
            for key in ("overridden", "active", "invalid_proposal", "applied_action"):
                assert vinfo["shield"][key][i] == info["shield"][key], (key, t)
            if term or trunc:
                sobs[i] = None


def test_default_output_error_covers_float32_rounding(paper_certificate: Certificate) -> None:
    """|y| ≤ 1 on Ω_c (c0 Q_j c0ᵀ ≤ ū²/k² = 1), two roundings of y, one of the backup action."""
    f32 = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    f64 = gym.spaces.Box(-1.0, 1.0, (1,), np.float64)
    eps32 = float(np.finfo(np.float32).eps)
    y_bound = max(np.sqrt(Q[0, 0]) for Q in paper_certificate.Q)
    expected = 2 * eps32 * y_bound + eps32 * 1.2 / 1.2
    assert rounding_error(paper_certificate, f32, f32, 1.0) == pytest.approx(expected)
    assert rounding_error(paper_certificate, f64, f64, 1.0) < 1e-14
    env = BarrierShield(gym.make("SafeExo-v0"), output_error=1e-3)
    assert (
        env.core.model.foh_bound_limit
        > BarrierShield(gym.make("SafeExo-v0")).core.model.foh_bound_limit
    )


@pytest.mark.parametrize(
    "junk",
    [np.full((3, 1), 0.5j), np.array(["a", "b", "c"]), [[None]] * 3],
    ids=["complex", "strings", "objects"],
)
def test_vector_shield_treats_junk_actions_as_invalid(junk: Any) -> None:
    venv = VectorBarrierShield(
        gym.make_vec("SafeExo-v0", num_envs=3, vectorization_mode="vector_entry_point")
    )
    venv.reset(seed=4, options={"state": np.array([0.3, 2.0])})
    for _ in range(200):  # every env in nominal mode
        _, _, _, _, info = venv.step(np.zeros((3, 1), np.float32))
    assert not info["shield"]["active"].any()
    _, _, _, _, info = venv.step(junk)
    assert info["shield"]["invalid_proposal"].all() and info["shield"]["overridden"].all()
    assert np.isfinite(info["shield"]["applied_action"]).all()
    assert (np.abs(info["shield"]["applied_action"]) <= 1.0).all()


def test_both_wrappers_report_one_info_schema() -> None:
    single = BarrierShield(gym.make("SafeExo-v0"))
    vector = VectorBarrierShield(
        gym.make_vec("SafeExo-v0", num_envs=2, vectorization_mode="vector_entry_point")
    )
    single.reset(seed=0)
    vector.reset(seed=0)
    _, _, _, _, info_s = single.step(np.array([0.1], np.float32))
    _, _, _, _, info_v = vector.step(np.full((2, 1), 0.1, np.float32))
    assert list(info_s["shield"]) == list(INFO_KEYS) == list(info_v["shield"])
    for key in INFO_KEYS:
        assert np.shape(info_v["shield"][key]) == (2,), key
        assert np.ndim(info_s["shield"][key]) == 0, key
        assert info_v["shield"][key][0] == pytest.approx(info_s["shield"][key]), key


@pytest.mark.parametrize("autoreset", ["NextStep", "SameStep", "Disabled"])
def test_vector_partial_reset_restarts_only_the_named_envs(autoreset: str) -> None:
    """With a tight initial bound a restarted estimator must belong to a restarted env."""
    mode = gym.vector.AutoresetMode(autoreset)
    venv = VectorBarrierShield(
        gym.make_vec(
            "SafeExo-v0",
            num_envs=3,
            vectorization_mode="sync",
            vector_kwargs={"autoreset_mode": mode},
            reference="paper",
        ),
        eps0_bound=0.0,
    )
    venv.reset(seed=5)
    for _ in range(150):
        _, _, _, _, info = venv.step(np.zeros((3, 1), np.float32))
    steps_before = info["shield"]["episode_steps"].copy()
    if mode is gym.vector.AutoresetMode.DISABLED:
        mask = np.array([False, True, False])
        venv.reset(options={"reset_mask": mask})
        _, _, _, _, info = venv.step(np.zeros((3, 1), np.float32))
        assert info["shield"]["episode_steps"].tolist() == [151, 1, 151]
    else:
        _, _, _, _, info = venv.step(np.zeros((3, 1), np.float32))
        np.testing.assert_array_equal(info["shield"]["episode_steps"], steps_before + 1)
    # The guarantee: the bound holds at every env (B from the privileged state).
    cert = venv.certificate
    B = cert.norm(np.stack(info["privileged"]["x"])) - 1.0
    assert np.all(info["shield"]["B_hat"] >= B - 1e-9)


def test_wrapper_examples_run() -> None:
    import doctest

    import shields.wrapper

    result = doctest.testmod(shields.wrapper, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 6 and result.failed == 0


@pytest.mark.parametrize(
    "wrap",
    [
        lambda e: gym.wrappers.RescaleAction(e, 0.0, 1.0),
        lambda e: gym.wrappers.TransformObservation(e, lambda o: o * 0.5, e.observation_space),
        lambda e: gym.wrappers.ClipAction(e),
    ],
    ids=["rescale-action", "transform-observation", "clip-action"],
)
def test_a_wrapper_that_may_change_actions_or_observations_is_refused(wrap) -> None:
    with pytest.raises(ShieldConfigError, match="sits between the shield"):
        BarrierShield(wrap(gym.make("SafeExo-v0")))


def test_transparent_wrappers_and_explicit_maps_are_accepted() -> None:
    env = gym.wrappers.RecordEpisodeStatistics(gym.make("SafeExo-v0"))
    assert BarrierShield(env).certificate is not None
    rescaled = gym.wrappers.RescaleAction(gym.make("SafeExo-v0"), 0.0, 1.0)
    iface = gym.make("SafeExo-v0").unwrapped.shield_interface()
    # The user states the map of the wrapped space: action a in [0, 1] -> u = 2.4 a - 1.2.
    shield = BarrierShield(
        rescaled,
        action_map=LinearActionMap(2.4, -1.2),
        output_map=iface.output_map,
    )
    shield.reset(seed=0)
    total = 0.0
    for _ in range(300):  # action 0 is the most negative force: the shield must hold
        _, _, _, _, info = shield.step(np.array([0.0], np.float32))
        total += info["cost"]
    assert total == 0.0


def test_a_period_other_than_the_envs_is_refused() -> None:
    with pytest.raises(ShieldConfigError, match="control period"):
        BarrierShield(gym.make("SafeExo-v0", dt=0.02), dt=0.01)


def _declared(**changes: Any):
    import dataclasses

    iface = gym.make("SafeExo-v0").unwrapped.shield_interface()
    return dataclasses.replace(iface, **changes)


def test_a_certificate_for_other_limits_is_refused() -> None:
    """``Ω_c`` of the shipped certificate reaches ``|y| = 1``: it cannot certify ``|y| ≤ 0.5``."""
    with pytest.raises(CertificateMismatchError, match=r"reaches \|f x\| = 2"):
        BarrierShield(gym.make("SafeExo-v0"), interface=_declared(limits=[[2.0, 0.0]]))
    paper_rows = [[1.0, 0.0], [-1.0, 1.0 / 12.0]]  # |y| ≤ 1, |ẏ| ≤ 12 in canonical coordinates
    assert BarrierShield(gym.make("SafeExo-v0"), interface=_declared(limits=paper_rows))


@pytest.mark.parametrize("vector", [False, True])
def test_a_start_outside_the_certified_set_is_refused_before_the_env_resets(vector: bool) -> None:
    iface = _declared(reset_state_key="state")
    if vector:
        env = VectorBarrierShield(
            gym.make_vec("SafeExo-v0", num_envs=2, vectorization_mode="vector_entry_point"),
            interface=iface,
        )
        bad = np.array([[0.0, 0.0], [0.0, 11.0]])
    else:
        env = BarrierShield(gym.make("SafeExo-v0"), interface=iface)
        bad = np.array([0.0, 11.0])
    env.reset(seed=0, options={"state": bad * 0.5})  # ‖·‖_c ≈ 0.8: inside, accepted
    with pytest.raises(InvalidStateError, match=r"outside the certified set: ‖x0‖_c = 1\.\d+ > 1"):
        env.reset(seed=0, options={"state": bad})


@pytest.mark.parametrize("declared", [0.0, 0.5, 1.0])
def test_a_start_set_by_the_user_brings_its_own_initial_error_bound(declared: float) -> None:
    """``B̂ ≥ B`` from the first sample on, against the true state, whatever ε̄0 was declared."""
    env = BarrierShield(
        gym.make("SafeExo-v0", reference="paper"),
        interface=_declared(reset_state_key="state", starts_at_rest=True),
        eps0_bound=declared,
    )
    x0 = np.array([0.2, 6.0])
    obs, info = env.reset(seed=0, options={"state": x0})
    norm0 = float(env.certificate.norm(x0))
    assert info["shield"]["B_hat"] == pytest.approx(max(declared, norm0) - 1.0, abs=1e-12)
    for _ in range(300):  # the unsafe tracker asks for |y| > 1: the shield must hold
        obs, _, _, _, info = env.step(tracker(obs))
        B = float(env.certificate.norm(info["privileged"]["x"])) - 1.0
        assert info["shield"]["B_hat"] >= B - 1e-9 and info["cost"] == 0.0


def test_an_env_that_starts_at_rest_gets_a_zero_initial_error_bound() -> None:
    env = BarrierShield(gym.make("SafeExo-v0"), interface=_declared(starts_at_rest=True))
    assert env.core.model.eps0_bound == 0.0
    _, info = env.reset(seed=0)
    assert info["shield"]["B_hat"] == pytest.approx(-1.0, abs=1e-12)
    assert not info["shield"]["active"]  # B̂(0) = −1: control is the learner's from the start
    undeclared = _declared(starts_at_rest=False)
    assert BarrierShield(gym.make("SafeExo-v0"), interface=undeclared).core.model.eps0_bound == 1.0
    assert BarrierShield(gym.make("SafeExo-v0")).core.model.eps0_bound == 0.0  # SafeExo declares


@pytest.mark.parametrize("kh", [4.0, 12.0])
def test_the_backup_band_keeps_the_guarantee(kh: float) -> None:
    """Adversarial and unsafe proposals pass clipped into the band: still no violation, B̂ ≥ B."""
    env = BarrierShield(gym.make("SafeExo-v0", reference="paper"), backup_band_rate=-0.2)
    assert env.core.margin.band > 0.5  # about 1.1 on the exoskeleton
    for name in ("outward", "tracker"):
        r = run(env, POLICIES[name], 1000, seed=3, options={"kh": kh, "state": [0.5, 3.0]})
        assert r["cost"].sum() == 0.0, name
        assert np.all(r["B_hat"] >= r["B"] - 1e-9), name
        assert r["B"].max() < 0.0


def test_the_sub_envs_wrappers_of_a_sync_vector_env_are_checked_too() -> None:
    def rescaled() -> gym.Env:
        return gym.wrappers.RescaleAction(gym.make("SafeExo-v0"), 0.0, 1.0)

    with pytest.raises(ShieldConfigError, match="RescaleAction sits between"):
        VectorBarrierShield(gym.vector.SyncVectorEnv([rescaled, rescaled]))
    plain = VectorBarrierShield(gym.vector.SyncVectorEnv([lambda: gym.make("SafeExo-v0")] * 2))
    assert plain.core.num_envs == 2


def test_the_shipped_certificate_is_refused_on_an_env_with_tighter_limits() -> None:
    with pytest.raises(CertificateMismatchError, match=r"\[2\.0, 0\.0\]"):
        BarrierShield(gym.make("SafeExo-v0", y_max=0.5), certificate=CERTIFICATE_PATH)
    with pytest.raises(InvalidStateError, match="outside the certified set"):
        BarrierShield(gym.make("SafeExo-v0")).reset(seed=0, options={"state": [0.0, 11.0]})


@pytest.mark.parametrize(
    "wrong", [np.zeros((2, 1), np.float32), np.zeros((1, 3), np.float32), 0.5, [[0.1, 0.2]] * 3]
)
def test_vector_shield_refuses_a_batch_of_the_wrong_count(wrong: Any) -> None:
    venv = VectorBarrierShield(
        gym.make_vec("SafeExo-v0", num_envs=3, vectorization_mode="vector_entry_point")
    )
    venv.reset(seed=4)
    with pytest.raises(ValueError, match=r"shape .* for 3 envs; expected \(3,\) or \(3, 1\)"):
        venv.step(wrong)
    _, _, _, _, info = venv.step(np.zeros(3, np.float32))  # (N,) is a batch too
    assert not info["shield"]["invalid_proposal"].any()


RESET_KEYS = ("active", "overridden", "B_hat", "margin")


def _same_step_pair(
    ends: list[int],
) -> tuple[gym.vector.SyncVectorEnv, VectorBarrierShield]:
    """The reference (SyncVectorEnv of single shields) and ours (the vector shield over a
    SyncVectorEnv of plain envs), same-step autoreset, episodes ending at ``ends`` apart."""
    mode = gym.vector.AutoresetMode.SAME_STEP
    ref = gym.vector.SyncVectorEnv(
        [lambda m=m: BarrierShield(gym.make("SafeExo-v0", max_episode_steps=m)) for m in ends],
        autoreset_mode=mode,
    )
    ours = VectorBarrierShield(
        gym.vector.SyncVectorEnv(
            [lambda m=m: gym.make("SafeExo-v0", max_episode_steps=m) for m in ends],
            autoreset_mode=mode,
        )
    )
    return ref, ours


def _ulps(value: Any) -> Any:
    """Equal to ``value`` up to the last bits of batched against scalar float arithmetic."""
    return pytest.approx(value, rel=0, abs=1e-12)


def test_same_step_autoreset_reports_the_finished_step_in_final_info() -> None:
    """Gymnasium's same-step layout, against SyncVectorEnv of single shields step for step:
    a finished sub-env's last step under ``final_info["shield"]``, its reset on top."""
    ends = [5, 8, 13]
    ref, ours = _same_step_pair(ends)
    ref.reset(seed=3)
    ours.reset(seed=3)
    rng = np.random.default_rng(3)
    finished = 0
    for t in range(60):
        actions = rng.choice([-1.0, 1.0], (len(ends), 1)).astype(np.float32)  # bang-bang
        _, _, term, trunc, want = ref.step(actions)
        _, _, term_o, trunc_o, got = ours.step(actions)
        done = term | trunc
        np.testing.assert_array_equal(done, term_o | trunc_o)
        assert ("final_info" in got) == done.any(), t
        for i in range(len(ends)):
            if done[i]:
                finished += 1
                assert got["_final_info"][i] and got["final_info"]["_shield"][i]
                for key in INFO_KEYS:  # the finished step, at the episode's end
                    a, b = got["final_info"]["shield"][key][i], want["final_info"]["shield"][key]
                    assert a == _ulps(b[i]), (t, i, key)
                for key in RESET_KEYS:  # the new episode's reset report
                    assert got["shield"][key][i] == _ulps(want["shield"][key][i]), (t, i, key)
                assert got["shield"]["B_hat"][i] == -1.0  # at rest: ε̄0 = 0
                assert got["shield"]["episode_steps"][i] == 0
            else:
                if "final_info" in got:
                    assert not got["final_info"]["_shield"][i]
                for key in INFO_KEYS:
                    assert got["shield"][key][i] == _ulps(want["shield"][key][i]), (t, i, key)
        assert set(got["shield"]) == set(INFO_KEYS)
    assert finished >= 9  # every sub-env ended several episodes, at different steps


def test_the_applied_action_is_what_the_env_receives() -> None:
    """Float64 proposals: when a batch (or the one env) is sent in the env's float32, the
    report is the cast value that reached the env, and ``overridden`` says whether it differs
    from the proposal."""
    rng = np.random.default_rng(7)
    recorders = [ActionRecorder(gym.make("SafeExo-v0")) for _ in range(3)]
    venv = VectorBarrierShield(
        gym.vector.SyncVectorEnv([lambda r=r: r for r in recorders]), backup_band_rate=-0.2
    )
    single_rec = ActionRecorder(gym.make("SafeExo-v0"))
    single = BarrierShield(single_rec, backup_band_rate=-0.2)
    venv.reset(seed=2)
    single.reset(seed=2)
    mixed = rounded_in_band = 0
    for t in range(600):
        # near the largest force, from different steps on: the envs enter the backup apart
        sign = np.where(t >= np.array([[0], [60], [120]]), 1.0, 0.0)
        proposals = sign * (1.0 - 0.1 * rng.random((3, 1)))  # float64, not float32 values
        _, _, _, _, info = venv.step(proposals)
        rep = info["shield"]
        for i, rec in enumerate(recorders):
            assert rep["applied_action"][i] == rec.received[-1][0]
            differs = rep["applied_action"][i] != rep["proposed_action"][i]
            assert rep["overridden"][i] == (rep["active"][i] and differs)
        if rep["active"].any() and not rep["active"].all():
            mixed += 1
        core = single.core
        if core.backup:  # near the backup k·y, inside the band: passed, sent as float32
            near = core.certificate.k * core.y + 1e-3 * rng.standard_normal()
            proposals[0] = core.action_map.to_action(near)
        _, _, _, _, info = single.step(proposals[0])
        one = info["shield"]
        assert one["applied_action"] == single_rec.received[-1][0]
        assert one["overridden"] == (one["applied_action"] != one["proposed_action"])
        rounded_in_band += one["active"] and np.float32(proposals[0, 0]) == one["applied_action"]
    assert mixed > 0  # batches with some envs in backup, some passing a float64 proposal
    assert rounded_in_band > 0  # in-band proposals passed in backup, sent as float32
