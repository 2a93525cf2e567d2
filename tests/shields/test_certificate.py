"""Certificate: file round trip, refusal of bad files, atomic save, plant matching, the norm."""

from __future__ import annotations

import dataclasses
import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from safe_exo_env.exo import exo_plant
from shields import Certificate
from shields.errors import CertificateError, CertificateFileError, CertificateMismatchError
from shields.norms import CompositeNorm
from shields.plant import UncertainPlant

SHIPPED = Path(__file__).resolve().parents[2] / "safe_exo_env" / "data" / "exo_certificate.json"


@pytest.fixture(scope="module")
def cert() -> Certificate:
    return Certificate.load(SHIPPED)


@pytest.fixture
def saved(cert: Certificate, tmp_path: Path) -> Path:
    return cert.save(tmp_path / "cert.json")


def write(path: Path, data: Any) -> Path:
    path.write_text(json.dumps(data))
    return path


# -- round trip ------------------------------------------------------------------------------------
def test_save_load_round_trip_is_exact(cert: Certificate, saved: Path) -> None:
    back = Certificate.load(saved)
    for Q1, Q2 in zip(cert.Q, back.Q, strict=True):
        assert np.array_equal(Q1, Q2)
    for name in ("a_hat", "A0", "directions"):
        assert np.array_equal(getattr(cert, name), getattr(back, name))
    assert (back.alpha, back.alpha0, back.k, back.u_max) == (
        cert.alpha,
        cert.alpha0,
        cert.k,
        cert.u_max,
    )
    assert back.rho == cert.rho and isinstance(back.Q, list)
    assert back.plant.same_polytope(cert.plant) and back.plant.name == cert.plant.name
    assert np.array_equal(back.spec.F, cert.spec.F) and back.spec.u_max == cert.spec.u_max
    assert Certificate.from_dict(cert.to_dict()).to_dict() == cert.to_dict()


def test_file_has_schema_and_version(saved: Path) -> None:
    data = json.loads(saved.read_text())
    assert data["schema"] == "safe-exo/certificate" and data["schema_version"] == 1


def test_certificate_is_immutable(cert: Certificate) -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        cert.alpha = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        cert.Q[0][0, 0] = 5.0


# -- refusing bad files ----------------------------------------------------------------------------
def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.json"
    with pytest.raises(CertificateFileError, match=r"nope\.json does not exist"):
        Certificate.load(path)


@pytest.mark.parametrize("text", ["not json {", "", '{"schema": "safe-exo/certificate", "Q": [1, '])
def test_corrupt_file(tmp_path: Path, text: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(CertificateFileError, match=r"bad\.json is not valid JSON"):
        Certificate.load(path)


def test_truncated_file(saved: Path) -> None:
    text = saved.read_text()
    saved.write_text(text[: len(text) // 2])
    with pytest.raises(CertificateFileError, match=r"cert\.json is not valid JSON"):
        Certificate.load(saved)


def test_non_finite_number_in_file(saved: Path) -> None:
    saved.write_text(saved.read_text().replace('"alpha": 0.', '"alpha": NaN, "x": 0.', 1))
    with pytest.raises(CertificateFileError, match="non-finite number NaN"):
        Certificate.load(saved)


@pytest.mark.parametrize(
    ("edit", "cls", "pattern"),
    [
        (lambda d: d.update(schema="other/thing"), CertificateFileError, "not a safe-exo cert"),
        (lambda d: d.update(schema_version=2), CertificateFileError, "unsupported schema_vers"),
        (lambda d: d.pop("alpha"), CertificateFileError, r"missing keys \['alpha'\]"),
        (lambda d: d.update(alpha="fast"), CertificateFileError, "malformed"),
        (
            lambda d: d["Q"].__setitem__(0, [[1.0, 2.0], [2.0, 1.0]]),
            CertificateError,
            r"Q\[0\] must be positive definite",
        ),
        (
            lambda d: d["Q"].__setitem__(0, [[1.0, 0.5], [0.4, 10.0]]),
            CertificateError,
            r"Q\[0\] is not symmetric",
        ),
        (
            lambda d: d["Q"].__setitem__(0, np.eye(3).tolist()),
            CertificateError,
            r"Q\[0\] must be a finite 2x2 matrix",
        ),
        (lambda d: d["rho"].pop(), CertificateError, "rho must hold 2"),
        (
            lambda d: d.update(directions=[[1.0, 0.0]]),
            CertificateError,
            r"directions must have shape \(2, 2\)",
        ),
        (lambda d: d.update(a_hat=[1.0, 2.0, 3.0]), CertificateError, "a_hat must hold 2"),
        (lambda d: d["A0"][0].__setitem__(1, 2.0), CertificateError, "canonical form"),
        (lambda d: d.update(u_max=2.0), CertificateError, "differs from spec.u_max"),
        (lambda d: d["plant"].update(a=[[12.0]]), CertificateError, "invalid plant .* same shape"),
        # PD and well-formed, but the LMIs no longer hold:
        (
            lambda d: d["Q"].__setitem__(0, (1.04 * np.array(d["Q"][0])).tolist()),
            CertificateError,
            r"LMI \(31\) c0 Q_0 c0ᵀ .* fails: largest eigenvalue 0\.04",
        ),
        (lambda d: d.update(alpha=0.9), CertificateError, r"LMI \(34\) .* fails"),
        (lambda d: d.update(alpha0=0.9), CertificateError, r"LMI \(33\) .* fails"),
        (lambda d: d["spec"].update(F=[[-1.0, 1.0]]), CertificateError, r"LMI \(30\)"),
        (lambda d: d["rho"].__setitem__(1, 0.5), CertificateError, r"LMI \(32\)"),
        (lambda d: d.update(k=-2.0), CertificateError, r"LMI \(31\)"),
    ],
)
def test_tampered_file(saved: Path, edit: Any, cls: type, pattern: str) -> None:
    data = json.loads(saved.read_text())
    edit(data)
    write(saved, data)
    with pytest.raises(CertificateError) as err:
        Certificate.load(saved)
    assert type(err.value) is cls
    assert str(saved) in str(err.value)
    assert re.search(pattern, str(err.value))


def test_check_names_failing_lmi_and_eigenvalue(cert: Certificate) -> None:
    bad = dataclasses.replace(cert, alpha=cert.alpha + 0.1)
    with pytest.raises(CertificateError, match=r"\(34\) A0 Q_0 .* largest eigenvalue [0-9.e-]+ >"):
        bad.check()
    cert.check()


# -- atomic save -----------------------------------------------------------------------------------
@pytest.mark.parametrize("target", ["fsync", "replace"])
def test_crash_mid_save_keeps_old_file(
    cert: Certificate, saved: Path, monkeypatch: pytest.MonkeyPatch, target: str
) -> None:
    before = saved.read_bytes()
    other = dataclasses.replace(cert, alpha=cert.alpha / 2)

    def boom(*args: Any, **kwargs: Any) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, target, boom)  # the data is written, not yet made durable/visible
    with pytest.raises(OSError, match="disk full"):
        other.save(saved)
    monkeypatch.undo()
    assert saved.read_bytes() == before
    assert sorted(p.name for p in saved.parent.iterdir()) == ["cert.json"]
    assert Certificate.load(saved).alpha == cert.alpha


def test_save_creates_parent_dirs_and_overwrites(cert: Certificate, tmp_path: Path) -> None:
    path = tmp_path / "a" / "b" / "c.json"
    cert.save(path)
    dataclasses.replace(cert, alpha=cert.alpha / 2).save(path)
    assert Certificate.load(path).alpha == cert.alpha / 2


# -- plant matching --------------------------------------------------------------------------------
@settings(max_examples=30, deadline=None)
@given(st.floats(4.0, 12.0), st.floats(4.0, 12.0))
def test_sub_polytope_matches(cert: Certificate, k1: float, k2: float) -> None:
    plant = exo_plant((min(k1, k2), max(k1, k2)))
    assert cert.matches(plant)
    cert.require_matches(plant, u_max=1.2)


@settings(max_examples=30, deadline=None)
@given(st.floats(0.5, 3.9), st.floats(4.0, 30.0))
def test_wider_polytope_does_not_match(cert: Certificate, lo: float, hi: float) -> None:
    plant = exo_plant((lo, hi))
    assert not cert.matches(plant)
    with pytest.raises(CertificateMismatchError, match=rf"a = \[12.0, {lo}\]"):
        cert.require_matches(plant)


def test_other_mismatches(cert: Certificate) -> None:
    assert cert.matches(cert.plant, u_max=1.2) and cert.matches(cert.plant, u_max=5.0)
    assert not cert.matches(cert.plant, u_max=1.0)
    with pytest.raises(CertificateMismatchError, match=r"inputs up to ū = 1\.2 .* u_max = 1\.0"):
        cert.require_matches(cert.plant, u_max=1.0)
    third = UncertainPlant.from_vertices([((1.0, 2.0, 3.0), (0.0, 0.0, 1.0))], name="p3")
    with pytest.raises(CertificateMismatchError, match="order 2, the given plant 'p3' has order 3"):
        cert.require_matches(third)
    # same a, different damping: outside
    assert not cert.matches(exo_plant((4.0, 12.0), be=10.0))


# -- the composite norm ----------------------------------------------------------------------------
def oracle_norm(Qs: list[np.ndarray], x: np.ndarray) -> float:
    """sqrt(min_γ xᵀ (γ Q0 + (1-γ) Q1)⁻¹ x) by bounded scalar minimisation (two ellipsoids)."""

    def f(g: float) -> float:
        return float(x @ np.linalg.solve(g * Qs[0] + (1 - g) * Qs[1], x))

    res = minimize_scalar(f, bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-12})
    return float(np.sqrt(min(res.fun, f(0.0), f(1.0))))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.floats(-5, 5), st.floats(-50, 50)), min_size=1, max_size=12))
def test_norm_matches_oracle_batched(cert: Certificate, rows: list[tuple[float, float]]) -> None:
    X = np.array(rows)
    got = cert.norm(X)
    assert got.shape == (len(rows),)
    want = [oracle_norm(cert.Q, x) for x in X]
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-9)


def test_norm_of_directions_and_composite_cached(cert: Certificate) -> None:
    assert isinstance(cert.composite, CompositeNorm) and cert.composite is cert.composite
    for x, rho in zip(cert.directions, cert.rho, strict=True):
        assert cert.norm(x) <= np.sqrt(rho) * (1 + 1e-9)
    # the unit ball lies in X ∩ {|y| <= ū/|k|} (26): its extreme points along f and c0 are <= 1
    for v in (cert.spec.F[0], cert.plant.c0 * abs(cert.k) / cert.u_max):
        assert cert.composite.dual(v) <= 1 + 1e-9
