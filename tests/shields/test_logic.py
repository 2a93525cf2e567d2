"""The one shield core: batch rows are independent envs, the switch, the reset and the report."""

from __future__ import annotations

import copy
import dataclasses
import math
import pickle

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shields import Certificate, InvalidStateError, ShieldConfigError, ShieldCore
from shields.estimator import EstimatorModel
from shields.interface import LinearActionMap
from shields.logic import INFO_KEYS
from shields.margin import GrowthBounds, sampled_data_margin

FIXTURE_OK = [HealthCheck.function_scoped_fixture]


@pytest.fixture(scope="module")
def growth(paper_certificate: Certificate) -> GrowthBounds:
    return GrowthBounds.compute(paper_certificate)


def _core(
    cert: Certificate, growth: GrowthBounds | None, num_envs: int | None = 1, **kw
) -> ShieldCore:
    """A core at h = 0.02 s, ū = 1.2; ``num_envs=None``: one env in Python floats."""
    model = EstimatorModel.build(cert, 0.02)
    margin = sampled_data_margin(model, b_upper=-0.01, b_lower=-0.02, growth=growth)
    return ShieldCore(
        model, margin, u_max=cert.u_max if growth is None else 1.2, num_envs=num_envs, **kw
    )


def _signals(seed: int, steps: int, num: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    ys = np.cumsum(rng.normal(0, 0.02, (steps + 1, num)), axis=0) * rng.uniform(0.1, 3.0, num)
    props = rng.uniform(-1.5, 1.5, (steps, num))
    props[rng.random((steps, num)) < 0.05] = np.nan
    return ys, props


def _drive(core: ShieldCore, ys: np.ndarray, props: np.ndarray) -> list[dict]:
    core.reset(ys[0])
    out = []
    for k in range(len(props)):
        d = core.decide(props[k])
        core.observe(d.u, ys[k + 1])
        out.append({key: np.array(v) for key, v in core.report(d, np.zeros(core.num_envs)).items()})
    return out


def _assert_same_reports(batch: list[dict], i: int, other: list[dict], j: int | None) -> None:
    """Env ``i`` of ``batch``'s reports equals ``other``'s (its env ``j``; None: one env's
    scalars), every key over every step: one comparison per key, whose index is the step."""
    for key in INFO_KEYS:
        got = np.array([b[key][i] for b in batch])
        want = np.array([o[key] if j is None else o[key][j] for o in other])
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14, err_msg=f"{key} by step")


@settings(max_examples=15, deadline=None, suppress_health_check=FIXTURE_OK)
@given(seed=st.integers(0, 2**31 - 1), num=st.integers(2, 6))
def test_a_batch_is_independent_envs(
    paper_certificate: Certificate, growth: GrowthBounds, seed: int, num: int
) -> None:
    """Row ``i`` of a batch of ``num`` does exactly what a batch of one does with row i's data."""
    ys, props = _signals(seed, 300, num)
    batch = _drive(_core(paper_certificate, growth, num), ys, props)
    for i in range(num):
        single = _drive(_core(paper_certificate, growth, 1), ys[:, i : i + 1], props[:, i : i + 1])
        assert len(single) == len(batch)
        _assert_same_reports(batch, i, single, 0)


def test_switch_has_hysteresis_at_the_effective_thresholds(
    paper_certificate: Certificate, growth: GrowthBounds
) -> None:
    core = _core(paper_certificate, growth, 1)
    lo, hi = core.margin.b_lower, core.margin.b_upper
    core.reset(np.zeros(1))
    modes = []
    for b in (0.0, (lo + hi) / 2, lo, math.nextafter(lo, -1), (lo + hi) / 2, hi, hi, lo + 1e-9):
        core.b_hat = np.array([b])
        core._switch()
        modes.append(bool(core.backup[0]))
    # backup stays while B̂ > B_; nominal stays while B̂ < B̄
    assert modes == [True, True, False, False, False, True, True, True]


def test_decide_passes_valid_proposals_and_replaces_the_rest(
    paper_certificate: Certificate, growth: GrowthBounds
) -> None:
    amap = LinearActionMap(1.2)
    core = _core(paper_certificate, growth, 4, action_map=amap, action_bounds=(-1.0, 1.0))
    core.reset(np.array([0.1, -0.2, 0.3, 0.4]))
    core.backup = np.array([False, False, False, True])
    d = core.decide(np.array([0.5, np.nan, 1.5, 0.5]))
    assert d.valid.tolist() == [True, False, False, True]
    assert d.backup.tolist() == [False, True, True, True]
    assert d.overridden.tolist() == [False, True, True, True]
    backup_u = np.clip(paper_certificate.k * core.y, -1.2, 1.2)
    np.testing.assert_allclose(d.u, [0.6, *backup_u[1:]], rtol=1e-15)
    np.testing.assert_allclose(d.applied, d.u / 1.2, rtol=1e-15)


def test_backup_is_rounded_to_the_action_type_and_applied_as_sent(
    paper_certificate: Certificate, growth: GrowthBounds
) -> None:
    core = _core(
        paper_certificate,
        growth,
        1,
        action_map=LinearActionMap(1.2),
        action_bounds=(-1.0, 1.0),
        action_dtype=np.float32,
    )
    core.reset(np.array([0.123456789]))
    d = core.decide(np.array([np.nan]))
    sent = np.float32(d.applied[0])
    assert d.applied[0] == float(sent)  # representable in float32: what the env receives
    assert d.u[0] == float(sent) * 1.2  # and the force the estimator is told about


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_measurement_raises_and_leaves_the_state(
    paper_certificate: Certificate, growth: GrowthBounds, bad: float
) -> None:
    core = _core(paper_certificate, growth, 2)
    core.reset(np.array([0.1, 0.2]))
    core.observe(np.array([0.3, 0.3]), np.array([0.12, 0.2]))
    before = (core.b_hat.copy(), core.backup.copy(), core.estimator.theta.copy())
    with pytest.raises(InvalidStateError, match="not finite"):
        core.observe(np.array([0.3, 0.3]), np.array([0.1, bad]))
    np.testing.assert_array_equal(core.b_hat, before[0])
    np.testing.assert_array_equal(core.backup, before[1])
    np.testing.assert_array_equal(core.estimator.theta, before[2])
    with pytest.raises(InvalidStateError, match="not finite"):
        core.reset(np.array([bad, 0.0]))


def test_a_masked_reset_restarts_only_those_envs(
    paper_certificate: Certificate, growth: GrowthBounds
) -> None:
    ys, props = _signals(3, 100, 3)
    core = _core(paper_certificate, growth, 3)
    ref = _core(paper_certificate, growth, 3)
    _drive(core, ys, props)
    _drive(ref, ys, props)
    core.reset(np.array([0.0, 0.5, 0.0]), np.array([False, True, False]))
    assert core.estimator.steps.tolist() == [100, 0, 100]
    assert core.steps.tolist() == [100, 0, 100] and core.backup[1]
    np.testing.assert_array_equal(core.estimator.theta[[0, 2]], ref.estimator.theta[[0, 2]])
    assert core.b_hat[1] == pytest.approx(core.model.eps0_bound - 1.0 + core.model.foh_table[0])


def test_report_counts_only_the_counted_envs(
    paper_certificate: Certificate, growth: GrowthBounds
) -> None:
    core = _core(paper_certificate, growth, 2, always_backup=True)
    core.reset(np.zeros(2))
    d = core.decide(np.array([0.5, 0.5]))
    core.observe(d.u, np.zeros(2))
    core.reset(np.zeros(2), np.array([False, True]))  # as a vector env's autoreset step
    rep = core.report(d, np.zeros(2), counted=np.array([True, False]))
    assert set(rep) == set(INFO_KEYS)
    assert rep["active"].tolist() == [True, False]
    assert rep["episode_steps"].tolist() == [1, 0]
    assert rep["episode_backup_steps"].tolist() == [1, 0]


def test_core_survives_pickle_and_deepcopy(
    paper_certificate: Certificate, growth: GrowthBounds
) -> None:
    """Search-based attackers clone env and shield mid-episode: a clone must go on identically."""
    ys, props = _signals(9, 200, 1)
    core = _core(paper_certificate, growth, 1)
    _drive(core, ys[:101], props[:100])
    clones = [pickle.loads(pickle.dumps(core)), copy.deepcopy(core)]
    for k in range(100, 200):
        outs = []
        for c in (core, *clones):
            d = c.decide(props[k])
            outs.append((c.observe(d.u, ys[k + 1]).copy(), d.u.copy(), c.backup.copy()))
        for other in outs[1:]:
            for a, b in zip(outs[0], other, strict=True):
                np.testing.assert_array_equal(a, b)


def _drive_single(core: ShieldCore, ys: np.ndarray, props: np.ndarray) -> list[dict]:
    core.reset(float(ys[0, 0]))
    out = []
    for k in range(len(props)):
        d = core.decide(float(props[k, 0]))
        core.observe(d.u, float(ys[k + 1, 0]))
        out.append(core.report(d, 0.0))
    return out


@settings(max_examples=20, deadline=None, suppress_health_check=FIXTURE_OK)
@given(
    seed=st.integers(0, 2**31 - 1),
    always=st.booleans(),
    dtype=st.sampled_from([np.float32, np.float64]),
    scale=st.sampled_from([1.0, 1.2, -0.7]),
)
def test_one_env_in_floats_equals_a_batch_of_one(
    paper_certificate: Certificate,
    growth: GrowthBounds,
    seed: int,
    always: bool,
    dtype: type,
    scale: float,
) -> None:
    kw = dict(
        always_backup=always,
        action_map=LinearActionMap(scale, 0.05),
        action_bounds=(-1.0, 1.0),
        action_dtype=dtype,
    )
    ys, props = _signals(seed, 300, 1)
    batch = _drive(_core(paper_certificate, growth, 1, **kw), ys, props)
    single = _drive_single(_core(paper_certificate, growth, None, **kw), ys, props)
    # The rules are the same code; the matrix products of numpy's vector and matrix kernels
    # may round differently in the last bit, hence the tolerance on the numbers.
    assert len(single) == len(batch)
    for s in single:
        assert list(s) == list(INFO_KEYS)
        assert all(type(s[key]) in (bool, int, float) for key in INFO_KEYS), s
    _assert_same_reports(batch, 0, single, None)


def test_floats_equal_arrays_on_a_third_order_plant(
    third_order_certificate: Certificate,
) -> None:
    """16 vertices, n = 3: the filter and vertex-estimate arithmetic in every dimension."""
    cert = third_order_certificate
    ys, props = _signals(4, 200, 1)
    ys *= 0.2

    batch = _drive(_core(cert, None, 1), ys, props * cert.u_max)
    single = _drive_single(_core(cert, None, None), ys, props * cert.u_max)
    for b, s in zip(batch, single, strict=True):
        assert b["B_hat"][0] == pytest.approx(s["B_hat"], rel=1e-12, abs=1e-14)
        assert bool(b["active"][0]) is s["active"]


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_one_env_refuses_non_finite_measurements(
    paper_certificate: Certificate, growth: GrowthBounds, bad: float
) -> None:
    core = _core(paper_certificate, growth, None)
    core.reset(0.1)
    core.observe(0.2, 0.11)
    before = (core.b_hat, core.backup, core.theta.tolist())
    with pytest.raises(InvalidStateError, match="not finite"):
        core.observe(0.2, bad)
    assert (core.b_hat, core.backup, core.theta.tolist()) == before
    with pytest.raises(InvalidStateError, match="not finite"):
        core.reset(bad)


def _banded(core: ShieldCore, band: float) -> ShieldCore:
    # The band as the margin would have computed it (skips the SDPs of backup_band).
    core.margin = dataclasses.replace(core.margin, band=band)
    return core


def test_in_backup_mode_a_banded_proposal_is_clipped_into_the_band(
    paper_certificate: Certificate, growth: GrowthBounds
) -> None:
    core = _banded(_core(paper_certificate, growth, 4, always_backup=True), 0.3)
    core.reset(np.array([0.5, 0.5, 0.5, 0.5]))
    k_y = paper_certificate.k * 0.5  # −0.6
    d = core.decide(np.array([-0.5, 0.2, -1.1, np.nan]))
    np.testing.assert_allclose(d.u, [-0.5, k_y + 0.3, k_y - 0.3, k_y])
    assert d.overridden.tolist() == [False, True, True, True]
    assert d.applied[0] == -0.5  # passes as sent


@settings(max_examples=15, deadline=None, suppress_health_check=FIXTURE_OK)
@given(seed=st.integers(0, 2**31 - 1), band=st.sampled_from([0.2, 0.7, 1.5]))
def test_floats_equal_arrays_with_a_band(
    paper_certificate: Certificate, growth: GrowthBounds, seed: int, band: float
) -> None:
    ys, props = _signals(seed, 200, 1)
    batch = _drive(_banded(_core(paper_certificate, growth, 1), band), ys, props)
    one = _banded(_core(paper_certificate, growth, None), band)
    single = _drive_single(one, ys, props)
    assert len(single) == len(batch)
    _assert_same_reports(batch, 0, single, None)


def test_a_batch_of_no_envs_is_refused(
    paper_certificate: Certificate, growth: GrowthBounds
) -> None:
    with pytest.raises(ShieldConfigError, match="num_envs"):
        _core(paper_certificate, growth, 0)


@settings(max_examples=40, deadline=None, suppress_health_check=FIXTURE_OK)
@given(
    seed=st.integers(0, 2**31 - 1),
    band=st.sampled_from([0.0, 0.3, 1.5]),
    always=st.booleans(),
    dtype=st.sampled_from([np.float32, np.float64]),
)
def test_decide_on_floats_is_decide_on_arrays_bit_for_bit(
    paper_certificate: Certificate,
    growth: GrowthBounds,
    seed: int,
    band: float,
    always: bool,
    dtype: type,
) -> None:
    """The one decide, run on a float lane and on an array lane, chooses the same bits, but
    for the one difference of what is sent: a batch with an env in backup is sent whole in the
    env's type, so its passed proposals are rounded to it, where one env's pass unrounded."""
    rng = np.random.default_rng(seed)
    n = 16
    kw = dict(
        always_backup=always,
        action_map=LinearActionMap(1.2, 0.01),
        action_bounds=(-1.0, 1.0),
        action_dtype=dtype,
    )
    batch = _banded(_core(paper_certificate, growth, n, **kw), band)
    props = rng.uniform(-1.3, 1.3, n)
    props[rng.random(n) < 0.2] = np.nan
    batch.y = rng.uniform(-1.5, 1.5, n)
    batch.backup = rng.random(n) < 0.5
    got = batch.decide(props)
    for i in range(n):
        one = _banded(_core(paper_certificate, growth, None, **kw), band)
        one.y, one.backup = float(batch.y[i]), bool(batch.backup[i])
        d = one.decide(float(props[i]))
        if got.backup.any() and not got.backup[i]:
            sent = float(np.dtype(dtype).type(d.applied))
            d = d._replace(applied=sent, u=one.action_map.to_u(sent))
        for field, a in zip(d._fields, d, strict=True):
            b = getattr(got, field)[i]
            assert type(a) in (bool, float), field
            assert np.array(a).tobytes() == np.array(b, dtype=type(a)).tobytes(), (field, a, b)


def test_x_hat_is_the_vertex_estimates_of_the_filter_state(
    paper_certificate: Certificate, growth: GrowthBounds
) -> None:
    """``x̂_i = M_i θ`` (13), for one env and for a batch, handed out as a copy."""
    ys, props = _signals(5, 50, 2)
    batch = _core(paper_certificate, growth, 2)
    one = _core(paper_certificate, growth, None)
    _drive(batch, ys, props)
    _drive_single(one, ys, props)
    M, n = batch.model.M, paper_certificate.n
    for core, theta in ((one, one.theta), (batch, batch.theta)):
        expected = (theta @ M.T).reshape(*np.shape(theta)[:-1], -1, n)
        np.testing.assert_allclose(core.x_hat, expected, rtol=1e-13, atol=1e-15)
        got = core.x_hat
        got[...] = np.nan
        assert np.isfinite(core.x_hat).all()
    assert one.x_hat.shape == (paper_certificate.plant.n_vertices, n)


def test_the_reported_raw_reward_is_a_copy(
    paper_certificate: Certificate, growth: GrowthBounds
) -> None:
    """A learner that shapes the returned reward in place must not change the report."""
    core = _core(paper_certificate, growth, 2)
    core.reset(np.zeros(2))
    d = core.decide(np.array([0.1, 0.2]))
    core.observe(d.u, np.zeros(2))
    reward = np.array([-1.0, -2.0])
    rep = core.report(d, reward)
    reward -= 5.0
    assert rep["raw_reward"].tolist() == [-1.0, -2.0]


def test_the_monitor_s_hold_is_per_env_and_a_masked_reset_clears_only_its_own(
    paper_certificate: Certificate, growth: GrowthBounds
) -> None:
    """Outputs that contradict the model hold those envs in backup (``"backup"``) until their
    own reset; the mode comes from the hold, not from ``B̂``."""
    model = EstimatorModel.build(paper_certificate, 0.02, eps0_bound=0.0, output_error=1e-6)
    margin = sampled_data_margin(model, b_upper=-0.01, b_lower=-0.02, growth=growth)
    core = ShieldCore(model, margin, u_max=1.2, num_envs=3)  # starts at rest: |y0| <= ε_y
    core.reset(np.zeros(3))
    core.observe(np.zeros(3), np.array([0.0, 0.2, 0.0]))  # no force, and y jumps: impossible
    assert core.monitor.consistent.tolist() == [True, False, True]
    assert core.backup.tolist() == [False, True, False]
    assert core.b_hat[1] < core.margin.b_lower  # held by the monitor, not switched by B̂
    for _ in range(5):
        d = core.decide(np.zeros(3))
        core.observe(d.u, np.zeros(3))
    rep = core.report(d, np.zeros(3))
    assert rep["active"].tolist() == [False, True, False]
    assert rep["episode_inconsistencies"].tolist() == [0, 1, 0]
    core.reset(np.zeros(3), np.array([False, True, False]))
    assert not core.monitor.hold.any() and core.reset_report()["episode_inconsistencies"][1] == 0
    assert not core.backup.any()
    core.reset(np.array([0.5, 0.0, 0.0]), np.array([True, False, False]))  # not at rest
    assert core.monitor.hold.tolist() == [True, False, False]
    assert core.backup.tolist() == [True, False, False]
