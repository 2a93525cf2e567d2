"""Shared fixtures: certificates synthesized once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest

from shields import Certificate, load_problem, paper_problem, synthesize

ROOT = Path(__file__).resolve().parents[1]
THIRD_ORDER_TOML = ROOT / "examples" / "third_order.toml"


@pytest.fixture(scope="session")
def paper_certificate() -> Certificate:
    """The exoskeleton certificate of Section V, synthesized afresh (not the shipped file)."""
    return synthesize(paper_problem())


@pytest.fixture(scope="session")
def third_order_certificate() -> Certificate:
    """A third-order plant with box uncertainty (16 vertices) and two ellipsoids."""
    return synthesize(load_problem(THIRD_ORDER_TOML))
