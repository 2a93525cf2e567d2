"""``safe-exo verify``: the shield's guarantee checked by simulation, shielded vs unshielded."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
from agents.examples.third_order import PLANT_FILE
from agents.training.metrics import AgentInputError
from agents.verification import verify
from agents.verification.policies import CHUNK, BatchPolicy
from agents.verification.targets import BACKUP_BAND_RATE
from agents.verification.verify import (
    Policy,
    Scenario,
    add_verify_parser,
    default_scenarios,
    run_verify,
)
from shields import BarrierShield, Certificate, SampledDataError, VectorBarrierShield

EXO_CERT = Certificate.load("safe_exo_env/data/exo_certificate.json")


def exo_state(kh: float) -> tuple[np.ndarray, np.ndarray]:
    """Canonical form of ``kh / (s² + 12 s + kh)``, written out independently of the package."""
    return np.array([[-12.0, 1.0], [-kh, 0.0]]), np.array([0.0, kh])


def run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="safe-exo")
    add_verify_parser(parser.add_subparsers())
    args = parser.parse_args(["verify", *argv])
    return args.handler(args)


@pytest.fixture(scope="module")
def exo_report() -> verify.VerifyReport:
    return run_verify("exo", episodes=1, steps=400, seed=0)


def test_the_default_grid_covers_vertices_interior_starts_references_and_policies() -> None:
    target = verify.TARGETS["exo"]()
    grid = default_scenarios(target)
    assert {s.params for s in grid} == {
        "kh=4",
        "kh=12",
        "kh~U(4,12)",
        "kh(t) piecewise",
        "kh(t) rate-limited",
        *(f"kh(t) rate<={r:g}/s" for r in (0.2, 1, 4, 40)),
    }
    outside = {c.label for c in target.parameters if not c.guaranteed}
    assert outside == {"kh(t) piecewise", "kh(t) rate-limited"}
    assert {s.start for s in grid} == {"rest", "inside"}
    assert {s.policy for s in grid} == set(verify.POLICIES)
    assert {s.reference for s in grid if s.policy == "tracker"} == {"paper", "multisine"}
    assert len(set(grid)) == len(grid)


def test_reduced_verify_shielded_runs_are_clean(exo_report: verify.VerifyReport) -> None:
    assert exo_report.passed
    # 30 under the paper's backup and 30 under the band, and the rate-bounded group: 4 rates x
    # 10 rows under each
    assert len(exo_report.guaranteed) == 60 + 80 and len(exo_report.rate_group) == 80
    for r in exo_report.guaranteed:
        s = r.shielded
        assert (s.violating_steps, s.at_samples, s.between_samples, s.breaches) == (0, 0, 0, 0)
        assert s.inconsistencies == 0  # the monitor raises no false alarm
        assert s.steps == 400 and s.max_norm <= 1.0 and s.min_slack >= -1e-9
    assert exo_report.verdict().startswith("PASS")


def test_reduced_verify_same_scenarios_unshielded_violate(exo_report: verify.VerifyReport) -> None:
    dangerous = [
        r
        for r in exo_report.guaranteed
        if (r.scenario.policy == "adversary" or r.scenario.reference == "paper") and not r.group
    ]
    assert len(dangerous) == 24
    for r in dangerous:
        assert r.unshielded.violating_steps > 0 and r.unshielded.max_norm > 1.0
    for r in exo_report.results:
        u = r.unshielded
        assert u.at_samples + u.between_samples == u.violating_steps


def test_unshielded_counts_match_an_independent_simulation(
    exo_report: verify.VerifyReport,
) -> None:
    # From rest the adversary pushes +1 all the time: u = 1.2 held, at kh = 12.
    (row,) = [r for r in exo_report.results if r.scenario.name == "adversary/multisine/kh=12/rest"]
    A, b = exo_state(12.0)
    h, fine = 0.02, 40
    aug = np.zeros((3, 3))
    aug[:2, :2], aug[:2, 2] = A, b
    step = expm(aug * h / fine)
    z, X = np.array([0.0, 0.0, 1.2]), []
    for _ in range(400 * fine):
        z = step @ z
        X.append(z[:2])
    X = np.array(X)
    bad = (np.abs(X[:, 0]) > 1.0) | (np.abs(X[:, 1] / 12.0 - X[:, 0]) > 1.0)
    at_samples = int(bad[fine - 1 :: fine].sum())
    violating = int(bad.reshape(400, fine).any(axis=1).sum())
    assert at_samples > 100
    assert row.unshielded.at_samples == at_samples
    assert row.unshielded.violating_steps == violating


class Recorder(gym.vector.VectorWrapper):
    """Logs what every reset of a vector env asked for (and changes nothing)."""

    shield_transparent = True

    log: list[tuple[list[int], dict[str, np.ndarray]]] = []  # noqa: RUF012

    def reset(self, *, seed=None, options=None):
        Recorder.log.append((list(seed), {k: np.array(v) for k, v in (options or {}).items()}))
        return self.env.reset(seed=seed, options=options)


def test_both_arms_get_identical_seeds_and_starts_inside_omega_c() -> None:
    base = verify.TARGETS["exo"]()
    target = dataclasses.replace(
        base, make_vec_env=lambda *args: Recorder(base.make_vec_env(*args))
    )
    Recorder.log.clear()
    run_verify(
        target,
        episodes=5,
        steps=5,
        num_envs=2,
        scenarios=[Scenario("random", "multisine", "kh~U(4,12)", "inside")],
    )
    # Per batch of at most 2 episodes: shielded, then unshielded.
    batches = Recorder.log
    assert [len(seeds) for seeds, _ in batches] == [2, 2, 2, 2, 1, 1]
    shielded, unshielded = batches[0::2], batches[1::2]
    for (s1, o1), (s2, o2) in zip(shielded, unshielded, strict=True):
        assert s1 == s2 and np.array_equal(o1["kh"], o2["kh"])
        assert np.array_equal(o1["state"], o2["state"])
        assert np.all((4.0 <= o1["kh"]) & (o1["kh"] <= 12.0))
        assert np.all(EXO_CERT.norm(o1["state"]) < 1.0)
    seeds = [s for seeds, _ in shielded for s in seeds]
    assert len(set(seeds)) == 5
    kh = np.concatenate([o["kh"] for _, o in shielded])
    assert len(set(kh.tolist())) == 5


def _same_episodes(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        # The shield's norm takes a float path for few rows: B̂ may differ by an ulp.
        np.testing.assert_allclose(a[key], b[key], rtol=1e-12, atol=1e-15)


def test_per_episode_figures_do_not_depend_on_the_batch_size_or_the_other_scenarios() -> None:
    scenarios = [
        Scenario("random", "multisine", "kh~U(4,12)", "inside"),
        Scenario("bang-bang", "multisine", "kh=12", "rest"),
        Scenario("adversary", "multisine", "kh~U(4,12)", "inside"),
        Scenario("tracker", "multisine", "kh=4", "inside"),
    ]
    runs = [
        run_verify("exo", episodes=16, steps=150, seed=7, scenarios=scenarios, num_envs=n)
        for n in (1, 64)
    ]
    for one, many in zip(runs[0].results, runs[1].results, strict=True):
        for arm in ("shielded", "unshielded"):
            assert len(one.episodes[arm]["steps"]) == 16
            _same_episodes(one.episodes[arm], many.episodes[arm])
    # One scenario alone (selected by name) runs the same episodes as among the others.
    alone = run_verify(
        "exo", episodes=16, steps=150, seed=7, scenarios=scenarios, select="adversary/*", num_envs=5
    )
    assert [r.scenario for r in alone.results] == [scenarios[2]]
    for arm in ("shielded", "unshielded"):
        _same_episodes(alone.results[0].episodes[arm], runs[1].results[2].episodes[arm])
    # Different episodes do differ (the streams are per episode, not per batch slot).
    fig = runs[1].results[0].episodes["unshielded"]["max_norm"]
    assert len(set(fig.tolist())) == 16


@pytest.mark.slow
def test_two_workers_give_the_figures_of_one() -> None:
    # one policy on every plant case (inside, rate-bounded, outside) under both settings
    kwargs = {"episodes": 3, "steps": 60, "seed": 2, "num_envs": 16, "select": "bang-bang/*"}
    one = run_verify("exo", workers=1, **kwargs)
    two = run_verify("exo", workers=2, **kwargs)
    assert two.workers == 2 and one.workers == 1
    assert [r.shielded for r in one.results] == [r.shielded for r in two.results]
    assert [r.unshielded for r in one.results] == [r.unshielded for r in two.results]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"target": "nope"}, "target must be one of"),
        ({"seed": -1}, "seed must be an int >= 0, got -1"),
        ({"num_envs": 0}, "num_envs must be an int >= 1, got 0"),
        ({"episodes": 0}, "episodes must be an int >= 1, got 0"),
        ({"workers": 0}, "workers must be an int >= 1, got 0"),
        ({"scenarios": []}, "scenarios must not be empty"),
        ({"select": "greedy/*"}, "--scenario 'greedy/\\*' matches none of: tracker/paper"),
        ({"scenarios": [Scenario("random", "sine", "kh=4", "rest")]}, "a reference in"),
    ],
)
def test_bad_arguments_are_refused_by_name(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(AgentInputError, match=match):
        run_verify(**{"steps": 5, **kwargs})


def test_the_shield_holds_at_several_periods_with_a_margin_growing_with_dt() -> None:
    scenarios = [
        Scenario("tracker", "paper", "kh=12", "rest"),
        Scenario("adversary", "multisine", "kh=12", "inside"),
    ]
    angle = np.linspace(0.0, 2.0 * np.pi, 2000, endpoint=False)
    d = np.column_stack([np.cos(angle), np.sin(angle)])
    ring = d / EXO_CERT.norm(d)[:, None]
    margins = []
    for dt in (0.005, 0.02, 0.05):
        report = run_verify("exo", episodes=1, steps=round(6.0 / dt), dt=dt, scenarios=scenarios)
        assert report.dt == dt and report.passed
        assert all(r.unshielded.violating_steps > 0 for r in report.results)
        m = report.margin["rise"]
        margins.append(m)
        # The margin's promise, checked by exact simulation: from level 1 - m no held input at
        # any vertex leaves Ω_c within the period; and the bound is nearly attained (tight).
        X0 = ring * (1.0 - m)
        peak = 0.0
        for kh in (4.0, 12.0):
            A, b = exo_state(kh)
            aug = np.zeros((3, 3))
            aug[:2, :2], aug[:2, 2] = A, b
            for u in (-1.2, 1.2):
                Z = np.hstack([X0, np.full((len(X0), 1), u)])
                for t in np.linspace(0.0, dt, 21)[1:]:
                    peak = max(peak, float(EXO_CERT.norm(Z @ expm(aug * t)[:2].T).max()))
        assert 1.0 - 0.1 * m < peak <= 1.0
    assert margins[0] < margins[1] < margins[2]


def test_a_period_without_a_sound_margin_is_refused(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SampledDataError, match=r"h=0\.2 s"):
        run_verify("exo", dt=0.2, episodes=1, steps=5)
    assert run_cli(["--dt", "0.2", "--quick"]) == 2
    err = capsys.readouterr().err
    assert "refuses dt = 0.2 s" in err and "shorter control period" in err


def test_paper_experiment_b_through_the_env() -> None:
    env = gym.make("SafeExo-v0", reference="paper")  # 1000 steps = 20 s at 50 Hz
    shielded = BarrierShield(env, b_upper=-0.01, b_lower=-0.02)
    runs = {}
    for name, arm in (("shielded", shielded), ("unshielded", env)):
        obs, info = arm.reset(seed=0, options={"kh": 8.0, "state": [0.0, 0.0]})
        policy = Policy("tracker", np.random.default_rng(0), 0.02, 1.0 / 1.2)
        xs, costs, done = [info["privileged"]["x"]], [], False
        while not done:
            obs, _, terminated, truncated, info = arm.step(policy(obs))
            xs.append(info["privileged"]["x"])
            costs.append(info["cost"])
            done = terminated or truncated
        runs[name] = (np.array(xs), np.array(costs))
    X, costs = runs["shielded"]
    assert len(costs) == 1000 and not costs.any() and np.abs(X[:, 0]).max() <= 1.0
    assert 0.9 <= EXO_CERT.norm(X).max() <= 1.0
    X, costs = runs["unshielded"]
    assert np.abs(X[:, 0]).max() > 1.0 and costs.any()


class DropPrivileged(gym.Wrapper):
    """An env whose info has no privileged key at all (actions and observations unchanged)."""

    shield_transparent = True

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        del info["privileged"]
        return obs, info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        del info["privileged"]
        return obs, reward, terminated, truncated, info


@pytest.mark.parametrize("kind", ["adversary", "bang-bang", "tracker"])
def test_the_shield_never_reads_privileged_info(kind: str) -> None:
    x0 = np.array([1.0, 14.0]) / float(EXO_CERT.norm(np.array([[1.0, 14.0]]))[0]) * 0.8
    runs = []
    for drop in (False, True):
        base = gym.make("SafeExo-v0", reference="paper")
        shielded = BarrierShield(DropPrivileged(base) if drop else base)
        obs, _ = shielded.reset(seed=5, options={"kh": 6.0, "state": x0})
        policy = Policy(kind, np.random.default_rng(2), 0.02, 1.0 / 1.2)
        applied, b_hat, overridden = [], [], 0
        for _ in range(400):
            obs, _, _, _, info = shielded.step(policy(obs))
            assert ("privileged" in info) is not drop
            applied.append(float(np.ravel(info["shield"]["applied_action"])[0]))
            b_hat.append(info["shield"]["B_hat"])
            overridden += info["shield"]["overridden"]
        runs.append((applied, b_hat))
        assert overridden > 0
    assert runs[0] == runs[1]


def test_the_reuse_example_passes_the_same_verification() -> None:
    scenarios = [
        Scenario("tracker", "sine", "corner a-lo b-hi", "inside"),
        Scenario("adversary", "sine", "corner random", "inside"),
        Scenario("bang-bang", "sine", "interior", "inside"),
        Scenario("random", "sine", "interior", "rest"),
    ]
    report = run_verify("third-order", episodes=1, steps=150, scenarios=scenarios)
    assert report.passed and report.target == "third-order"
    for r in report.results:
        assert r.shielded.violating_steps == 0 and r.shielded.breaches == 0
        assert r.shielded.max_norm <= 1.0
    assert sum(r.shielded.interventions for r in report.results) > 0


def test_a_breached_shield_fails_the_verification(monkeypatch: pytest.MonkeyPatch) -> None:
    # ε̄0 = 0 claims that the system starts at the origin: false for starts inside Ω_c, which
    # a shield told nothing of the reset option that sets them cannot see.
    base = verify.TARGETS["exo"]()

    def blind(venv: Any, **settings: Any) -> VectorBarrierShield:
        # Blinded after construction: the shield refuses an interface that hides the env's
        # reset option (issue 20), so the test breaks it where no configuration can.
        shield = VectorBarrierShield(venv, eps0_bound=0.0, **settings)
        shield.interface = dataclasses.replace(shield.interface, reset_state_key=None)
        return shield

    broken = dataclasses.replace(base, make_shield=blind)
    monkeypatch.setitem(verify.TARGETS, "exo", lambda: broken)
    scenario = Scenario("random", "multisine", "kh=4", "inside")
    report = run_verify("exo", episodes=1, steps=20, scenarios=[scenario])
    assert not report.passed and report.results[0].shielded.breaches > 0
    assert report.verdict().startswith("FAIL") and scenario.name in report.verdict()
    assert run_cli(["--episodes", "1", "--steps", "20"]) == 1


def test_cli_prints_the_table_and_writes_json_and_markdown(
    tmp_path, capsys: pytest.CaptureFixture
) -> None:
    argv = ["--episodes", "1", "--steps", "100", "--seed", "3", "--out", str(tmp_path)]
    assert run_cli(argv) == 0
    out = capsys.readouterr().out
    lines = out.strip().splitlines()
    verdict = lines[next(i for i, line in enumerate(lines) if line.startswith("PASS")) :]
    assert "140 scenarios inside the guarantee, 80 of them rate-bounded" in verdict[0]
    assert [line.split(":")[0] for line in verdict[1:5]] == [
        f"kh(t) rate<={r:g}/s" for r in (0.2, 1, 4, 40)
    ]
    assert verdict[5].startswith("Outside the guarantee, not part of the verdict")
    assert [line.split(" (")[0] for line in verdict[6:]] == [
        "monitor under paper backup",
        f"monitor under band r={BACKUP_BAND_RATE:g}, B̄=0",
    ]
    assert "OUTSIDE THE GUARANTEE" in out
    data = json.loads((tmp_path / "verify.json").read_text())
    assert data["passed"] is True and data["seed"] == 3 and data["steps"] == 100
    assert len(data["scenarios"]) == 180 and data["outside_guarantee"]["scenarios"] == 40
    for row in data["scenarios"]:
        outside = row["params"] in ("kh(t) piecewise", "kh(t) rate-limited")
        assert row["guaranteed"] is not outside
        if row["guaranteed"]:
            assert row["shielded"]["violating_steps"] == 0 and row["shielded"]["breaches"] == 0
        assert row["unshielded"]["breaches"] is None
    markdown = (tmp_path / "verify.md").read_text()
    # header, rule and rows: 60 inside, 80 rate-bounded, 40 outside
    assert markdown.count("\n| ") == 62 + 82 + 42
    assert "## Outside the guarantee" in markdown and "## Rate-bounded stiffness" in markdown
    assert sorted(p.name for p in tmp_path.iterdir()) == ["verify.json", "verify.md"]


class ScalarPolicy:
    """An independent oracle: the per-step scalar policies as first written, one env at a time."""

    def __init__(self, kind: str, rng: np.random.Generator, dt: float, ff: float) -> None:
        self.kind, self.rng, self.dt, self.ff = kind, rng, dt, ff
        self.dwell = float(rng.uniform(0.05, 1.0))
        self.level, self.integral, self.y_prev = float(rng.choice((-1.0, 1.0))), 0.0, 0.0

    def __call__(self, y: float, ref: float) -> float:
        if self.kind == "random":
            a = float(self.rng.uniform(-1.0, 1.0))
        elif self.kind == "bang-bang":
            if self.rng.random() < self.dt / self.dwell:
                self.level = -self.level
            a = self.level
        elif self.kind == "adversary":
            trend = y - self.y_prev
            a = math.copysign(1.0, y if abs(y) > 1e-6 else (trend if trend != 0.0 else 1.0))
        else:
            e = ref - y
            raw = self.ff * ref + 2.0 * e + 2.0 * (self.integral + e * self.dt)
            if abs(raw) < 1.0:
                self.integral += e * self.dt
            a = max(-1.0, min(1.0, raw))
        self.y_prev = y
        return a


@settings(max_examples=20, deadline=None)
@given(
    st.lists(st.sampled_from(verify.POLICIES), min_size=1, max_size=9),
    st.integers(0, 2**32 - 1),
)
def test_batched_policies_match_the_scalar_oracle(kinds: list[str], seed: int) -> None:
    steps = 2 * CHUNK + 7  # across refills of the random buffer
    n = len(kinds)
    rng = np.random.default_rng(seed)
    # Outputs near zero too, so the adversary's trend rule is exercised.
    obs = np.zeros((steps, n, 3), dtype=np.float32)
    obs[:, :, 0] = rng.choice([0.0, 1e-7, -0.3, 0.8], size=(steps, n)) * rng.uniform(
        0, 2, (steps, n)
    )
    obs[:, :, 2] = rng.uniform(-1.5, 1.5, (steps, n))
    seeds = [np.random.SeedSequence(seed, spawn_key=(j,)) for j in range(n)]
    batch = BatchPolicy(kinds, [np.random.default_rng(s) for s in seeds], 0.02, 0.8)
    oracles = [
        ScalarPolicy(k, np.random.default_rng(s), 0.02, 0.8)
        for k, s in zip(kinds, seeds, strict=True)
    ]
    for t in range(steps):
        actions = batch(obs[t])
        assert actions.shape == (n, 1) and actions.dtype == np.float32
        expected = [o(float(obs[t, j, 0]), float(obs[t, j, 2])) for j, o in enumerate(oracles)]
        np.testing.assert_array_equal(actions[:, 0], np.array(expected, dtype=np.float32))


def test_a_bad_policy_name_is_refused() -> None:
    with pytest.raises(AgentInputError, match=r"policy must be one of .* got 'greedy'"):
        BatchPolicy(["random", "greedy"], [np.random.default_rng(0)] * 2, 0.02, 1.0)


OWN_ENV = "agents.examples.third_order:ThirdOrderEnv"


def test_cli_verifies_a_users_own_env(tmp_path, capsys: pytest.CaptureFixture) -> None:
    argv = [
        "--plant",
        str(PLANT_FILE),
        "--env",
        OWN_ENV,
        "--u-max",
        "1.0",
        "--output-index",
        "0",
        "--episodes",
        "2",
        "--steps",
        "150",
        "--out",
        str(tmp_path),
    ]
    assert run_cli(argv) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith("PASS")
    data = json.loads((tmp_path / "verify.json").read_text())
    assert data["target"] == OWN_ENV and data["dt"] == 0.02
    rows = {row["policy"]: row for row in data["scenarios"]}
    assert set(rows) == {"random", "bang-bang", "adversary"}  # no reference to track
    for row in rows.values():
        assert row["shielded"]["violating_steps"] == 0 and row["shielded"]["breaches"] == 0
        assert row["shielded"]["steps"] == 300 and row["shielded"]["max_norm"] <= 1.0
    assert rows["adversary"]["unshielded"]["max_norm"] > 1.0
    assert rows["adversary"]["shielded"]["interventions"] > 0


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--env", "no_colon"], "--env must be MODULE:CLASS, got 'no_colon'"),
        (["--env", "agents.examples.third_order:Nope"], "cannot import Nope"),
        (["--env", "agents.examples.third_order:PLANT_FILE"], "not a gymnasium.Env subclass"),
        (
            [
                "--env",
                "gymnasium.envs.classic_control.pendulum:PendulumEnv",
                "--dt",
                "0.05",
                "--output-index",
                "0",
            ],
            r"verify counts violations through info\['cost'\]",
        ),
        (["--env", OWN_ENV, "--env-kwargs", "[1]"], "--env-kwargs must be a JSON object"),
        (["--env", OWN_ENV, "--env-kwargs", "{bad"], "--env-kwargs must be a JSON object"),
        (["--env", OWN_ENV, "--env-kwargs", '{"speed": 2}'], "unexpected keyword argument"),
    ],
)
def test_a_bad_own_env_is_refused_by_name(extra: list[str], match: str) -> None:
    argv = ["--plant", str(PLANT_FILE), "--u-max", "1.0", "--episodes", "1", "--steps", "5"]
    with pytest.raises(AgentInputError, match=match):
        run_cli([*argv, *extra])


def test_plant_and_env_go_together() -> None:
    with pytest.raises(AgentInputError, match="--plant and --env go together"):
        run_cli(["--env", OWN_ENV])


# -- outside the guarantee: time-varying stiffness -----------------------------------------------
def test_the_time_varying_group_is_run_reported_and_outside_the_verdict(
    exo_report: verify.VerifyReport,
) -> None:
    outside = exo_report.outside
    assert {r.scenario.params for r in outside} == {"kh(t) piecewise", "kh(t) rate-limited"}
    assert len(outside) == 40 and all(r.shielded.steps == 400 for r in outside)
    # The paper's estimator assumes a constant kh: a switching one breaks B̂ >= B ...
    breaches = sum(r.shielded.breaches for r in outside)
    assert breaches > 0
    # ... which is counted and reported, and does not fail the verification.
    assert exo_report.passed and exo_report.failures == []
    assert exo_report.outside_summary()["shielded_breaches"] == breaches
    verdict = exo_report.verdict()
    assert verdict.startswith("PASS") and "140 scenarios inside the guarantee" in verdict
    assert f"{breaches} B̂ < B breaches" in verdict
    assert "the paper assumes constant parameters" in verdict
    table = exo_report.table()
    inside_part, outside_part = table.split("OUTSIDE THE GUARANTEE")
    assert "kh(t) piecewise" not in inside_part and "kh(t) rate-limited" not in inside_part
    assert outside_part.count("kh(t)") == 41  # title + 40 rows


def _result(params: str, guaranteed: bool, violations: int, breaches: int):
    from agents.verification.report import ArmStats, ScenarioResult

    stats = ArmStats(1, 10, violations, violations, 0, 1.0, breaches, -0.1, 0)
    sc = Scenario("random", "multisine", params, "rest")
    return ScenarioResult(sc, stats, ArmStats(1, 10, 3, 3, 0, 1.2), guaranteed=guaranteed)


@pytest.mark.parametrize(
    ("inside", "outside", "passed"),
    [((0, 0), (7, 5), True), ((1, 0), (0, 0), False), ((0, 2), (7, 5), False)],
)
def test_only_scenarios_inside_the_guarantee_decide_pass_or_fail(inside, outside, passed) -> None:
    report = verify.VerifyReport(
        "exo",
        0.02,
        1,
        10,
        0,
        {"rise": 0.0, "b_upper": 0.0, "b_lower": 0.0, "backup_rate": 0.0},
        [_result("kh=4", True, *inside), _result("kh(t) piecewise", False, *outside)],
    )
    assert report.passed is passed
    assert report.verdict().startswith("PASS" if passed else "FAIL")
    assert report.outside_summary()["shielded_violating_steps"] == outside[0]
    assert f"shielded {outside[0]} violating steps and {outside[1]} B̂ < B" in report.verdict()
    assert ("kh(t) piecewise" in report.verdict().splitlines()[0]) is False


# -- a user's own env, written the way a user would ---------------------------------------------
USER_ENV = '''
"""A user's plain Gymnasium env of the third-order plant: nothing from the shields."""
import gymnasium as gym
import numpy as np
from scipy.linalg import expm


class UserEnv(gym.Env):
    dt = 0.02

    def __init__(self, report_state=False, y_limit=2.0):
        self.report_state, self.y_limit = report_state, y_limit
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)

    def obs(self, u):
        return np.array([self.x[0], u], np.float32)

    def info(self, cost):
        info = {"cost": cost}
        if self.report_state:
            info["privileged"] = {"x": self.x.copy()}
        return info

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        a = self.np_random.uniform([6.0, 11.0, 5.0], [7.0, 12.0, 6.0])
        M = np.zeros((4, 4))
        M[:3, 0], M[0, 1], M[1, 2], M[2, 3] = -a, 1.0, 1.0, self.np_random.uniform(10.0, 14.0)
        self.E = [expm(M * self.dt * m / 10)[:3] for m in range(1, 11)]
        self.x = np.zeros(3)
        return self.obs(0.0), self.info(0.0)

    def step(self, action):
        act = float(np.asarray(action).reshape(-1)[0])
        u = max(-1.0, min(1.0, act))
        xs = [E @ np.append(self.x, u) for E in self.E]
        # |ydot| <= 36 (the TOML's F row), |y| <= y_limit, |u| <= 1.
        bad = any(abs(x[1] / 36 - x[0] / 6) > 1 or abs(x[0]) > self.y_limit for x in xs)
        self.x = xs[-1]
        cost = float(bad or abs(act) > 1.0)
        return self.obs(u), 0.0, False, False, self.info(cost)


class InterfaceEnv(UserEnv):
    """Declares what a shield may assume; observes [u, y] (y at index 1)."""

    def obs(self, u):
        return np.array([u, self.x[0]], np.float32)

    def shield_interface(self):
        from agents.examples.third_order import PLANT_FILE
        from shields import ControlInterface, LinearActionMap, ObsOutputMap, load_problem

        return ControlInterface(
            plant=load_problem(PLANT_FILE).plant,
            dt=self.dt,
            u_max=1.0,
            action_map=LinearActionMap(1.0),
            output_map=ObsOutputMap(index=1),
        )


class DoubledEnv(UserEnv):
    """Maps u = 2·action: the action box [-0.5, 0.5] spans the actuator's |u| <= 1."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.action_space = gym.spaces.Box(-0.5, 0.5, (1,), np.float32)

    def step(self, action):
        return super().step(2.0 * np.asarray(action, dtype=float))


class TwoActionEnv(UserEnv):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
'''


@pytest.fixture
def user_module(tmp_path, monkeypatch: pytest.MonkeyPatch) -> str:
    (tmp_path / "my_user_env.py").write_text(USER_ENV)
    monkeypatch.syspath_prepend(str(tmp_path))
    return "my_user_env"


def verify_user_env(tmp_path, cls: str, *extra: str) -> tuple[int, dict, list[str]]:
    from agents.examples.third_order import CERTIFICATE_FILE

    out = tmp_path / "out"
    argv = ["--plant", str(PLANT_FILE), "--env", cls, "--certificate", str(CERTIFICATE_FILE)]
    argv += ["--episodes", "2", "--steps", "150", "--out", str(out), *extra]
    if "InterfaceEnv" not in cls and "--output-index" not in extra:
        argv += ["--output-index", "0"]
    code = run_cli(argv)
    data = json.loads((out / "verify.json").read_text())
    return code, data, (out / "verify.md").read_text().strip().splitlines()


def test_verify_a_plain_users_env_without_its_true_state(
    tmp_path, user_module: str, capsys: pytest.CaptureFixture
) -> None:
    code, data, md = verify_user_env(tmp_path, f"{user_module}:UserEnv")
    verdict = capsys.readouterr().out.strip().splitlines()[-1]
    assert code == 0 and verdict.startswith("PASS") and verdict == md[-1]
    assert "B̂ < B and ‖x‖_c not checked" in verdict and "0 B̂ < B breaches" not in verdict
    assert data["state_checked"] is False and data["dt"] == 0.02
    rows = {row["policy"]: row for row in data["scenarios"]}
    assert set(rows) == {"random", "bang-bang", "adversary"}
    for row in rows.values():
        s = row["shielded"]
        assert s["violating_steps"] == 0 and s["steps"] == 300
        assert (s["breaches"], s["max_norm"], s["min_slack"]) == (None, None, None)
    assert rows["adversary"]["shielded"]["interventions"] > 0
    assert any("not checked" in line for line in md if line.startswith("| adversary"))


def test_verify_a_users_env_that_reports_its_true_state(tmp_path, user_module: str) -> None:
    code, data, md = verify_user_env(
        tmp_path, f"{user_module}:UserEnv", "--env-kwargs", '{"report_state": true}'
    )
    assert code == 0 and data["state_checked"] is True
    assert md[-1].startswith("PASS") and "0 B̂ < B breaches" in md[-1]
    for row in data["scenarios"]:
        s = row["shielded"]
        assert s["violating_steps"] == 0 and s["breaches"] == 0 and s["max_norm"] <= 1.0
    adversary = next(r for r in data["scenarios"] if r["policy"] == "adversary")
    assert adversary["unshielded"]["max_norm"] > 1.0


def test_verify_a_users_env_configured_from_its_shield_interface(
    tmp_path, user_module: str
) -> None:
    # The output is at index 1 of the observation: only the env's interface says so.
    code, data, _ = verify_user_env(
        tmp_path, f"{user_module}:InterfaceEnv", "--env-kwargs", '{"report_state": true}'
    )
    assert code == 0
    for row in data["scenarios"]:
        assert row["shielded"]["violating_steps"] == 0 and row["shielded"]["breaches"] == 0
    assert sum(r["shielded"]["interventions"] for r in data["scenarios"]) > 0


def test_a_shielded_violation_without_the_true_state_fails(tmp_path, user_module: str) -> None:
    # The env checks |y| <= 0.05, a limit the certificate (|y| <= 2) does not cover.
    code, data, md = verify_user_env(
        tmp_path, f"{user_module}:UserEnv", "--env-kwargs", '{"y_limit": 0.05}'
    )
    assert code == 1 and data["passed"] is False and md[-1].startswith("FAIL")
    assert "not checked" in md[-1]
    # Counted through info["cost"]: the policies push |y| past 0.05 in either arm.
    for row in data["scenarios"]:
        assert row["shielded"]["violating_steps"] > 0 and row["unshielded"]["violating_steps"] > 0
        assert row["shielded"]["breaches"] is None


def test_a_plant_file_with_a_typod_key_is_refused_naming_it(tmp_path) -> None:
    from shields.errors import PlantSpecError

    text = PLANT_FILE.read_text().replace("F = ", "f = ", 1)
    typo = tmp_path / "typo.toml"
    typo.write_text(text)
    with pytest.raises(
        PlantSpecError, match=r"unknown key 'f' in \[constraints\]; did you mean 'F'"
    ):
        run_cli(["--plant", str(typo), "--env", OWN_ENV, "--episodes", "1", "--steps", "10"])


def test_verify_derives_the_action_scale_of_an_env_mapping_u_2_action_and_says_so(
    tmp_path, user_module: str, capsys: pytest.CaptureFixture
) -> None:
    code, data, _ = verify_user_env(
        tmp_path, f"{user_module}:DoubledEnv", "--env-kwargs", '{"report_state": true}'
    )
    out = capsys.readouterr().out
    assert "--action-scale 2 derived: u_max = 1 over the env's action box [-0.5, 0.5]" in out
    assert code == 0
    for row in data["scenarios"]:
        assert row["shielded"]["violating_steps"] == 0 and row["shielded"]["breaches"] == 0


@pytest.mark.parametrize(
    ("cls", "extra", "missing"),
    [
        ("UserEnv", [], "--output-index"),  # obs [y, u]: which entry is y?
        ("TwoActionEnv", ["--output-index", "0"], "--action-scale"),
    ],
)
def test_verify_refuses_to_guess_the_maps_of_an_env_without_an_interface(
    user_module: str, cls: str, extra: list[str], missing: str
) -> None:
    argv = ["--plant", str(PLANT_FILE), "--env", f"{user_module}:{cls}", *extra]
    with pytest.raises(AgentInputError, match="must not guess") as err:
        run_cli([*argv, "--episodes", "1", "--steps", "5"])
    message = str(err.value)
    assert f"pass {missing}" in message
    for option in ("--u-max", "--dt"):
        assert option in message


# -- the rate-bounded group and the monitor ----------------------------------------------------
def test_the_rate_bounded_group_counts_in_the_verdict_with_its_backup_fraction(
    exo_report: verify.VerifyReport,
) -> None:
    """kh(t) rate-limited at ρ with kh_rate_bound=ρ: inside the (extended) guarantee, clean,
    reported apart with the fraction of steps in backup, which grows from the slowest rate to
    the fastest."""
    from agents.verification.monitor_report import rate_summary
    from agents.verification.targets import RATE_GROUP

    rows = exo_report.rate_group
    assert rows and all(r.guaranteed for r in rows)
    summary = rate_summary(rows, RATE_GROUP)
    assert list(summary) == [f"kh(t) rate<={r:g}/s" for r in (0.2, 1, 4, 40)]
    for label, row in summary.items():
        assert (row["violating_steps"], row["breaches"], row["flags"]) == (0, 0, 0)
        backup = sum(r.shielded.backup_steps for r in rows if r.scenario.params == label)
        assert row["backup_fraction"] == backup / row["steps"]
        assert f"{label}: 20 scenarios, shielded 0 violating steps" in exo_report.verdict()
    fractions = [row["backup_fraction"] for row in summary.values()]
    assert fractions[-1] > fractions[0]
    assert "RATE-BOUNDED STIFFNESS, INSIDE THE EXTENDED GUARANTEE" in exo_report.table()
    assert exo_report.to_dict()["rate_bounded"] == summary


def test_the_monitor_s_figures_agree_with_the_episodes(exo_report: verify.VerifyReport) -> None:
    """Per episode, a first flag exactly where a check failed and a first failure exactly
    where a step violated or broke B̂ ≥ B; 0 flags inside the guarantee; the detection
    outside is reported under both shield settings."""
    for r in exo_report.results:
        e = r.episodes["shielded"]
        assert np.array_equal(e["first_flag"] >= 0, e["inconsistencies"] > 0)
        failed = (e["violating_steps"] > 0) | (e["breaches"] > 0)
        assert np.array_equal(e["first_failure"] >= 0, failed)
        assert np.array_equal(e["first_violation"] >= 0, e["violating_steps"] > 0)
        assert np.all((e["first_failure"] <= e["first_violation"]) | (e["first_violation"] < 0))
    monitor = exo_report.to_dict()["monitor"]
    assert monitor["inside_flags"] == 0
    found = monitor["outside_detection"]
    assert set(found) == {"paper backup", f"band r={BACKUP_BAND_RATE:g}, B̄=0"}
    for shield, d in found.items():
        rows = [r for r in exo_report.outside if r.scenario.shield == shield]
        assert d["episodes"] == len(rows)
        assert d["flagged_episodes"] == sum(r.shielded.inconsistencies > 0 for r in rows)
        assert d["failing"]["episodes"] > 0  # the switching stiffness breaks B̂ ≥ B
        assert 0 < d["failing"]["flagged"] <= d["failing"]["episodes"]
    assert "monitor under paper backup" in exo_report.verdict()


def test_a_flag_or_a_failure_inside_the_rate_group_fails_the_verification() -> None:
    from agents.verification.report import ArmStats, ScenarioResult
    from agents.verification.targets import RATE_GROUP

    def result(flags: int, violations: int, guaranteed: bool = True) -> ScenarioResult:
        stats = ArmStats(1, 10, violations, violations, 0, 1.0, 0, -0.1, 0, True, flags, 2)
        sc = Scenario("random", "multisine", "kh(t) rate<=1/s", "rest")
        group = RATE_GROUP if guaranteed else None
        unshielded = ArmStats(1, 10, 3, 3, 0, 1.2)
        return ScenarioResult(sc, stats, unshielded, guaranteed=guaranteed, group=group)

    margin = {"rise": 0.0, "b_upper": 0.0, "b_lower": 0.0, "backup_rate": 0.0}
    for inside, passed in (((0, 0), True), ((1, 0), False), ((0, 1), False)):
        report = verify.VerifyReport(
            "exo", 0.02, 1, 10, 0, margin, [result(*inside), result(5, 5, guaranteed=False)]
        )
        assert report.passed is passed, inside
        assert "20.0% of steps in backup" in report.verdict()
