"""The single-env float kernel does exactly what the batched numpy core does."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shields import Certificate
from shields.core import ShieldCore
from shields.fastpath import BatchOfOne, ScalarShield
from shields.margin import GrowthBounds


@pytest.fixture(scope="module")
def growth(paper_certificate: Certificate) -> GrowthBounds:
    return GrowthBounds.compute(paper_certificate)


def _drive(kernel, ys: np.ndarray, us: np.ndarray) -> list[tuple]:
    kernel.reset(float(ys[0]))
    out = []
    for k in range(len(us)):
        u, backup, valid = kernel.decide(float(us[k]))
        b_hat = kernel.observe(u, float(ys[k + 1]))
        out.append((u, backup, valid, b_hat, kernel.backup))
    return out


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(seed=st.integers(0, 2**31 - 1), dt=st.sampled_from([0.005, 0.02, 0.05]))
def test_scalar_kernel_matches_the_numpy_core(
    paper_certificate: Certificate, growth: GrowthBounds, seed, dt
) -> None:
    rng = np.random.default_rng(seed)
    steps = 400
    ys = np.cumsum(rng.normal(0, 0.02, steps + 1)) * rng.uniform(0.1, 3.0)
    us = rng.uniform(-1.5, 1.5, steps)  # some proposals beyond ū = 1.2 (invalid)
    us[rng.random(steps) < 0.02] = np.nan
    fast = ScalarShield.from_core(ShieldCore(paper_certificate, dt, u_max=1.2, growth=growth))
    ref = BatchOfOne(ShieldCore(paper_certificate, dt, u_max=1.2, growth=growth))
    assert fast is not None
    for a, b in zip(_drive(fast, ys, us), _drive(ref, ys, us), strict=True):
        assert a[1:3] == b[1:3] and a[4] == b[4]
        assert a[0] == pytest.approx(b[0], rel=1e-12, abs=1e-15)
        assert a[3] == pytest.approx(b[3], rel=1e-9, abs=1e-12)


def test_no_closed_form_in_three_dimensions(third_order_certificate: Certificate) -> None:
    core = ShieldCore(third_order_certificate, 0.02, u_max=third_order_certificate.u_max)
    assert ScalarShield.from_core(core) is None
