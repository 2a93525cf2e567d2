"""Shared fixtures: certificates synthesized once per test session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

from safe_exo_env.exo import paper_problem
from shields import Certificate, load_problem, synthesize

# CI draws the same examples on every run, so a red build always reproduces locally with
# HYPOTHESIS_PROFILE=ci; local runs keep exploring new ones.
settings.register_profile("ci", derandomize=True, print_blob=True)
settings.load_profile(
    os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "default")
)

ROOT = Path(__file__).resolve().parents[1]
THIRD_ORDER_TOML = ROOT / "agents" / "examples" / "third_order.toml"


@pytest.fixture(scope="session")
def paper_certificate() -> Certificate:
    """The exoskeleton certificate of Section V, synthesized afresh (not the shipped file)."""
    return synthesize(paper_problem())


@pytest.fixture(scope="session")
def third_order_certificate() -> Certificate:
    """A third-order plant with box uncertainty (16 vertices) and two ellipsoids."""
    return synthesize(load_problem(THIRD_ORDER_TOML))
