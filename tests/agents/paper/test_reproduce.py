"""``safe-exo reproduce``: the paper's figures, Fig. 5 on disk, and what its panels must show."""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path
from typing import Any

import matplotlib.image as mpimg
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.linalg import eigh

from agents.cli import main
from agents.paper.fig5 import backup_intervals, ellipse_boundary, hull_boundary
from shields import Certificate

# Section V of He, Thomas & Sentis (ACC 2020), typed from the paper's text.
PAPER_ALPHA = 0.68
PAPER_A_HAT = (13.60, 18.68)
PAPER_ALPHA0 = 0.50
SHIPPED = Path(__file__).parents[3] / "safe_exo_env" / "data" / "exo_certificate.json"


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("reproduce")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        status = main(["reproduce", "--out", str(out)])
    data = json.loads((out / "reproduce.json").read_text())
    traces = dict(np.load(out / "traces.npz"))
    return {"status": status, "stdout": buf.getvalue(), "out": out, "json": data, "tr": traces}


def _row(stdout: str, name: str) -> list[str]:
    rows = [line.split() for line in stdout.splitlines() if line.split()[:1] == [name]]
    assert len(rows) == 1, f"expected one printed row {name!r} in:\n{stdout}"
    return rows[0][1:]


def composite_norm_upper(X: np.ndarray, Q: list[np.ndarray], grid: int = 4001) -> np.ndarray:
    """Oracle for two ellipsoids: min over a γ grid of xᵀ(γQ1 + (1−γ)Q2)⁻¹x, square-rooted.

    A grid minimum is never below the true minimum, so this bounds ‖x‖_c from above.
    """
    g = np.linspace(0.0, 1.0, grid)[:, None, None]
    P = g * Q[0] + (1.0 - g) * Q[1]  # (grid, 2, 2)
    det = P[:, 0, 0] * P[:, 1, 1] - P[:, 0, 1] ** 2
    x1, x2 = X[:, 0][None, :], X[:, 1][None, :]
    quad = P[:, 1, 1, None] * x1**2 - 2 * P[:, 0, 1, None] * x1 * x2 + P[:, 0, 0, None] * x2**2
    return np.sqrt((quad / det[:, None]).min(axis=0))


def test_command_succeeds_and_writes_every_file(run: dict[str, Any]) -> None:
    assert run["status"] == 0
    for name in ("fig5.png", "fig5.pdf", "reproduce.json", "traces.npz"):
        assert (run["out"] / name).is_file()
    assert not list(run["out"].glob(".tmp-*"))  # atomic writes left no temporaries


def test_printed_figures_match_the_paper(run: dict[str, Any]) -> None:
    out = run["stdout"]
    ours, paper = (float(v) for v in _row(out, "α"))
    assert round(ours, 2) == PAPER_ALPHA and paper == PAPER_ALPHA
    for name, ref in zip(("â1", "â2"), PAPER_A_HAT, strict=True):
        ours_a, paper_a = (float(v) for v in _row(out, name))
        assert paper_a == ref and np.isfinite(ours_a) and ours_a > 0
    assert float(_row(out, "α0")[0]) == PAPER_ALPHA0
    for name in ("ρ_1", "ρ_2"):
        value, paper_rho = _row(out, name)
        assert float(value) > 0 and paper_rho == "n/a"
    assert re.search(r"paper's â = \(13\.60, 18\.68\).*-> feasible", out)
    assert re.search(r"margin at dt = 0\.02 s", out)


def test_printed_alpha_is_the_rate_of_the_printed_estimator(run: dict[str, Any]) -> None:
    """Independent check of (34): α is the decay rate of A0(â) in every ‖·‖_qj."""
    ours = run["json"]["figures"]["ours"]
    Q = [np.array(Qj) for Qj in ours["Q"]]

    def rate(a_hat: tuple[float, float]) -> float:
        A0 = np.array([[-a_hat[0], 1.0], [-a_hat[1], 0.0]])
        return min(eigh(-(A0 @ Qj + Qj @ A0.T), 2 * Qj, eigvals_only=True).min() for Qj in Q)

    assert rate(tuple(ours["a_hat"])) == pytest.approx(ours["alpha"], rel=1e-6)
    # The paper's â reaches our α too (the optimum of (34) is flat), within the printed slack.
    assert rate(PAPER_A_HAT) >= ours["alpha"] - 1e-3
    assert run["json"]["figures"]["paper_a_hat_check"]["feasible"] is True


def test_png_is_a_real_four_panel_figure(run: dict[str, Any]) -> None:
    img = mpimg.imread(run["out"] / "fig5.png")[..., :3]
    h, w = img.shape[:2]
    assert h >= 600 and w >= 1200
    assert img.std() > 0.1  # not one flat colour

    def pixels_near(rgb: tuple[float, float, float]) -> int:
        return int((np.abs(img - np.array(rgb)).max(axis=-1) < 0.08).sum())

    assert pixels_near((0.122, 0.467, 0.706)) > 2000  # tab:blue: x and B
    assert pixels_near((0.839, 0.153, 0.157)) > 2000  # tab:red: B̂ and the edges of X
    assert pixels_near((0.0, 0.0, 0.0)) > 2000  # the hull Ω_c, axes and text


def test_pdf_is_a_complete_pdf(run: dict[str, Any]) -> None:
    data = (run["out"] / "fig5.pdf").read_bytes()
    assert data.startswith(b"%PDF") and data.rstrip().endswith(b"%%EOF")
    assert len(data) > 10_000


def test_summaries_show_what_fig5_shows(run: dict[str, Any]) -> None:
    a, b = run["json"]["experiments"]["a"], run["json"]["experiments"]["b"]
    for exp in (a, b):
        assert exp["min_gap_b_hat_minus_b"] >= 0.0  # B̂ above B throughout (35)
        assert exp["cost_total"] == 0.0  # no constraint violated, between samples included
    assert a["backup_fraction"] == 1.0 and a["steps"] == 200
    assert 0.95 <= a["initial_norm_c"] <= 1.0 and a["final_norm_c"] < 0.5 * a["initial_norm_c"]
    assert b["steps"] == 1000 and 0.0 < b["backup_fraction"] < 1.0
    assert b["max_abs_y"] <= 1.0 and 0.9 <= b["max_norm_c"] <= 1.0  # held near ∂Ω_c
    assert b["unshielded_max_abs_y"] > 1.0 and b["unshielded_cost_total"] > 0  # unsafe tracker


def test_traces_satisfy_the_barrier_bound_by_an_independent_norm(run: dict[str, Any]) -> None:
    tr = run["tr"]
    Q = [np.array(Qj) for Qj in run["json"]["figures"]["ours"]["Q"]]
    for name, seconds in (("a", 4.0), ("b", 20.0)):
        t, x, b_hat = tr[f"{name}_t"], tr[f"{name}_x"], tr[f"{name}_b_hat"]
        assert t[0] == 0.0 and t[-1] == pytest.approx(seconds)
        assert x.shape == (len(t), 2) and b_hat.shape == (len(t),)
        assert tr[f"{name}_x_hat"].shape == (len(t), 2, 2)
        b_upper = composite_norm_upper(x, Q) - 1.0  # ≥ the true B
        assert np.all(b_hat >= b_upper - 1e-9)
    x_b, ref_b = tr["b_x"], tr["b_ref"]
    assert np.abs(ref_b).max() > 1.19  # the reference asks for |y| > 1 ...
    assert np.abs(x_b[:, 0]).max() <= 1.0  # ... and the shielded force stays within 1
    assert np.abs(tr["b_unshielded_x"][:, 0]).max() > 1.0


def test_unwritable_out_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    target = tmp_path / "not-a-dir"
    target.write_text("x")
    assert main(["reproduce", "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("safe-exo: error:") and str(target) in err


@given(st.lists(st.booleans(), max_size=60))
def test_backup_intervals_cover_exactly_the_active_steps(active: list[bool]) -> None:
    act = np.array(active, dtype=bool)
    t = 0.02 * np.arange(len(act) + 1)
    covered = np.zeros(len(act), dtype=bool)
    prev_end = -1.0
    for a, b in backup_intervals(act, t):
        assert prev_end < a < b  # disjoint, ordered, maximal (never touching)
        covered |= (t[:-1] >= a - 1e-12) & (t[:-1] < b - 1e-12)
        prev_end = b
    assert np.array_equal(covered, act)


def test_drawn_boundaries_lie_where_the_norms_say() -> None:
    cert = Certificate.load(SHIPPED)
    hull = hull_boundary(cert)
    assert composite_norm_upper(hull, cert.Q) == pytest.approx(np.ones(len(hull)), abs=1e-5)
    for Qj in cert.Q:
        e = ellipse_boundary(Qj)
        assert np.einsum("ki,ij,kj->k", e, np.linalg.inv(Qj), e) == pytest.approx(1.0)
        assert np.all(composite_norm_upper(e, cert.Q) <= 1.0 + 1e-9)  # Ω_pj ⊆ Ω_c
