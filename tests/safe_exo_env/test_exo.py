"""The exoskeleton of Section V lives in safe_exo_env.exo, and nowhere in shields."""

from __future__ import annotations

import numpy as np

import shields
import shields.problem
from safe_exo_env import exo
from safe_exo_env.config import ExoConfig


def test_the_env_defaults_are_the_section_v_constants() -> None:
    cfg = ExoConfig()
    assert (cfg.me, cfg.be, cfg.kh_range) == (exo.PAPER_ME, exo.PAPER_BE, exo.PAPER_KH_RANGE)
    assert (cfg.u_max, cfg.y_max, cfg.ydot_max) == (
        exo.PAPER_U_MAX,
        exo.PAPER_Y_MAX,
        exo.PAPER_YDOT_MAX,
    )
    assert cfg.is_paper_plant and not ExoConfig(ydot_max=10.0).is_paper_plant


def test_the_preset_problem_states_the_force_rate_limit() -> None:
    p = exo.paper_problem()
    # f x = (x2 - (be/me) x1) / ẏ_max = ẏ / ẏ_max: with x = (y, ẏ + 12 y), |f x| <= 1 is |ẏ| <= 12.
    rng = np.random.default_rng(0)
    y, ydot = rng.normal(size=(2, 50))
    x = np.stack([y, ydot + exo.PAPER_BE / exo.PAPER_ME * y], axis=1)
    np.testing.assert_allclose(x @ p.spec.F[0], ydot / exo.PAPER_YDOT_MAX, atol=1e-14)
    assert p.spec.u_max == exo.PAPER_U_MAX and p.k == exo.PAPER_K
    assert p.alpha0 == exo.PAPER_ALPHA0
    assert p.plant.same_polytope(exo.exo_plant(exo.PAPER_KH_RANGE))
    assert exo.CERTIFICATE_PATH.is_file()


def test_shields_hold_no_exoskeleton_constant() -> None:
    assert not hasattr(shields, "paper_problem")
    names = set(dir(shields.problem))
    assert not {n for n in names if n.startswith("PAPER_")}
    assert "exo_plant" not in names and "paper_problem" not in names
    assert shields.problem.DEFAULT_ALPHA0 == 0.5
