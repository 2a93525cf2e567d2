"""``safe-exo check-plant``: the canonical coordinates against the state-space equations, and
the constraint rows of plants written from physics (exoskeleton, mass-spring-damper, a
third-order mass-spring-damper with an actuator lag) read back as the limits they came from."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.cli import main
from agents.verification.check_plant import add_check_plant_parser, coordinate_map
from shields.plant import canonical_form
from tests.plants import paper_toml

EXO_TOML = paper_toml()


def msd_toml(c: str, *, pos: float = 0.8, vel: float = 2.0, c_nominal: float = 4.0) -> str:
    """m ẍ + c ẋ + k_s x = u, y = x, m = 1: a = (c, k_s), b = (0, 1); limits |y|, |ẏ|.

    x1 = y and x2 = ẏ + c y, so ẏ = x2 - c x1: |ẏ| <= vel is the row (-c/vel, 1/vel).
    """
    return f"""
name = "msd"
[plant]
a = [{c}, [2.0, 6.0]]
b = [[0.0, 0.0], [1.0, 1.0]]
[backup]
k = -2.0
[constraints]
u_max = 2.0
F = [[{1 / pos!r}, 0.0], [{-c_nominal / vel!r}, {1 / vel!r}]]
"""


# Third order: an actuator lag 1/(0.5 s + 1) before m = 1, c = 3, k_s = 2:
# 2 / ((s + 2)(s^2 + 3 s + 2)) = 2 / (s^3 + 5 s^2 + 8 s + 4), a = (5, 8, 4), b = (0, 0, 2).
# x1 = y, x2 = ẏ + 5 y, x3 = ÿ + 5 ẏ + 8 y, so ẏ = x2 - 5 x1 and ÿ = x3 - 5 x2 + 17 x1.
THIRD_TOML = """
name = "msd-lag"
[plant]
a = [[5.0, 5.0], [8.0, 8.0], [4.0, 4.0]]
b = [[0.0, 0.0], [0.0, 0.0], [2.0, 2.0]]
[backup]
k = -0.5
[constraints]
u_max = 1.0
F = [[0.6666666666666666, 0.0, 0.0], [-1.6666666666666667, 0.3333333333333333, 0.0],
     [1.7, -0.5, 0.1]]
"""


def check(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, text: str, status: int = 0
) -> tuple[dict, str]:
    """check-plant in both formats, with the exit status ``status`` (1: synthesize refuses)."""
    path = tmp_path / "plant.toml"
    path.write_text(text)
    assert main(["check-plant", str(path), "--json"]) == status
    info = json.loads(capsys.readouterr().out)
    assert main(["check-plant", str(path)]) == status
    return info, capsys.readouterr().out


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 5), st.data())
def test_coordinates_agree_with_the_state_space_derivatives(n: int, data: st.DataObject) -> None:
    """x = Y (y, ẏ, ...) + U (u, u̇, ...) for any state and input derivatives, where the
    derivatives are computed independently from ẋ = A x + b u, y = c0 x."""
    vals = st.floats(-5, 5, allow_nan=False, allow_subnormal=False)
    a, b, x, u = (np.array(data.draw(st.lists(vals, min_size=n, max_size=n))) for _ in range(4))
    A, bu, c0 = canonical_form(a, b)
    # y^(d) = c0 A^d x + sum_{i<d} c0 A^(d-1-i) b u^(i)
    P = [np.linalg.matrix_power(A, d) for d in range(n)]
    y = np.array(
        [c0 @ P[d] @ x + sum(c0 @ P[d - 1 - i] @ bu * u[i] for i in range(d)) for d in range(n)]
    )
    Y, U = coordinate_map(a, b)
    scale = (1 + np.abs(a).max() + np.abs(b).max()) ** n * (1 + np.abs(x).max() + np.abs(u).max())
    np.testing.assert_allclose(Y @ y + U @ u, x, atol=1e-10 * scale)
    assert np.allclose(np.diag(Y), 1.0) and np.allclose(np.triu(Y, 1), 0.0)


def test_exoskeleton_in_physical_terms(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    info, text = check(capsys, tmp_path, EXO_TOML)
    assert info["coefficients"] == {"a1": [12, 12], "a2": [4, 12], "b1": [0, 0], "b2": [4, 12]}
    assert info["vertices"] == [{"a": [12, 4], "b": [0, 4]}, {"a": [12, 12], "b": [0, 12]}]
    (row,) = info["constraints"]
    # F = [[-1, 1/12]] is |ẏ| <= 12, because x2 = ẏ + 12 y
    assert row["kind"] == "limit" and row["limit"]["derivative"] == 1
    assert row["limit"]["bound"] == pytest.approx(12.0, rel=1e-12)
    assert info["output_limit"] == pytest.approx(1.0)  # ū/|k| = 1.2/1.2, (31)
    assert info["closed_loop"]["decays_at_alpha0"] is True
    # the paper's directions: y = 1 moving at ẏ = -12, and y = 1 at rest
    assert [d["y_derivatives_at_zero_input"] for d in info["directions"]] == [
        [[1, 1], [-12, -12]],
        [[1, 1], [0, 0]],
    ]
    assert "|ẏ| <= 12" in text and "x2 = ẏ + a1 y - b1 u  =  ẏ + 12·y" in text
    assert "a2 = [4, 12]" in text and "|y| <= ū/|k| = 1 (31)" in text
    assert "P(s) = (b1 s + b2) / (s^2 + a1 s + a2)" in text
    assert "x_1 = [1, 0]: y = 1, ẏ = -12" in text and "x_2 = [1, 12]: y = 1, ẏ = 0" in text


def test_mass_spring_damper_position_and_velocity(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    info, text = check(capsys, tmp_path, msd_toml("[4.0, 4.0]"))
    pos, vel = info["constraints"]
    assert (pos["kind"], pos["limit"]["derivative"]) == ("limit", 0)
    assert pos["limit"]["bound"] == pytest.approx(0.8)
    assert (vel["kind"], vel["limit"]["derivative"]) == ("limit", 1)
    assert vel["limit"]["bound"] == pytest.approx(2.0)
    assert (
        "|y| <= 0.8" in text and "|ẏ| <= 2" in text and "x2 = ẏ + a1 y - b1 u  =  ẏ + 4·y" in text
    )
    assert "directions = [[1, 0], [1, 4]]" in text  # suggested: rest at y = 1 is x2 = 4


def test_a_row_that_moves_with_the_uncertain_damping_is_said_so(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    info, text = check(capsys, tmp_path, msd_toml("[3.0, 5.0]"))
    pos, vel = info["constraints"]
    assert pos["kind"] == "limit"  # x1 = y does not depend on c
    # -2 x1 + 0.5 x2 = 0.5 ẏ + (0.5 c - 2) y with c in [3, 5]
    assert vel["kind"] == "uncertain" and "a1" in vel["note"] and "a2" not in vel["note"]
    np.testing.assert_allclose(vel["y_coefficients"], [[-0.5, 0.5], [0.5, 0.5]])
    assert "|0.5·ẏ + [-0.5, 0.5]·y| <= 1" in text and "differs across the plant's vertices" in text


def test_third_order_limits(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    info, text = check(capsys, tmp_path, THIRD_TOML)
    assert info["order"] == 3
    bounds = [
        (r["kind"], r["limit"]["derivative"], r["limit"]["bound"]) for r in info["constraints"]
    ]
    assert [b[:2] for b in bounds] == [("limit", 0), ("limit", 1), ("limit", 2)]
    np.testing.assert_allclose([b[2] for b in bounds], [1.5, 3.0, 10.0], rtol=1e-12)
    assert "|ÿ| <= 10" in text and "x3 = ÿ + a1 ẏ + a2 y - b1 u̇ - b2 u  =  ÿ + 5·ẏ + 8·y" in text
    assert info["output_limit"] == pytest.approx(2.0)


def test_a_row_through_the_input_is_said_so(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    # b1 = 0.5 != 0: x2 = ẏ + 5 y - 0.5 u, so a limit on x2 is not one on y, ẏ alone
    text = THIRD_TOML.replace(
        "[0.0, 0.0], [0.0, 0.0], [2.0, 2.0]", "[0.5, 0.5], [0.0, 0.0], [2.0, 2.0]"
    )
    text = text.split("F = ")[0] + "F = [[0.0, 0.2, 0.0]]\n"
    info, out = check(capsys, tmp_path, text)
    (row,) = info["constraints"]
    assert row["kind"] == "input" and row["u_coefficients"][0] == [-0.1, -0.1]
    assert "|0.2·ẏ + y - 0.1·u| <= 1" in out and "involves the input" in out


def refused(capsys: pytest.CaptureFixture[str], tmp_path: Path, text: str) -> tuple[dict, str]:
    return check(capsys, tmp_path, text, status=1)


def synthesize_refusal(tmp_path: Path) -> str:
    from shields.errors import InfeasibleSynthesisError
    from shields.problem import load_problem
    from shields.synthesis import synthesize

    with pytest.raises(InfeasibleSynthesisError) as err:
        synthesize(load_problem(tmp_path / "plant.toml"))
    return str(err.value)


def test_a_slow_backup_is_refused_as_synthesize_refuses_it(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    # closed loop s^2 + 12 s + 2.2 kh; at kh = 4 its slow pole -0.785 is above -alpha0 = -1
    info, text = refused(capsys, tmp_path, EXO_TOML.replace("alpha0 = 0.5", "alpha0 = 1.0"))
    assert info["closed_loop"]["decays_at_alpha0"] is False
    slow = 6 - np.sqrt(36 - 4 * 2.2)
    assert max(info["closed_loop"]["slowest_pole_real_part"]) == pytest.approx(-slow)
    assert "(33) is infeasible" in text
    assert info["refusal"] == synthesize_refusal(tmp_path)
    assert f"change k or lower alpha0 below {slow:.6g}" in info["refusal"]


def test_alpha0_3_is_a_refusal_with_exit_status_1(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    info, text = refused(capsys, tmp_path, EXO_TOML.replace("alpha0 = 0.5", "alpha0 = 3.0"))
    assert "(33) is infeasible" in text and "REFUSED" in text
    assert info["refusal"] == synthesize_refusal(tmp_path)


def test_a_destabilising_backup_is_told_to_change_k(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    # u = +4 y: s^2 + 12 s + kh (1 - 4) has a positive pole; no alpha0 > 0 can be certified
    info, text = refused(capsys, tmp_path, EXO_TOML.replace("k = -1.2", "k = 4.0"))
    assert info["refusal"] == synthesize_refusal(tmp_path)
    assert "change k" in info["refusal"] and "lower alpha0" not in info["refusal"]
    assert "lower alpha0" not in text


def test_vertices_are_numbered_as_synthesize_numbers_them(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    # at alpha0 = 1 only the first vertex (kh = 4, slow pole -0.785) is too slow
    _, text = refused(capsys, tmp_path, EXO_TOML.replace("alpha0 = 0.5", "alpha0 = 1.0"))
    named = synthesize_refusal(tmp_path).split("closed-loop vertex ")[1].split(" ")[0]
    # the vertex synthesize names is listed under the same number, with its a and b
    assert f"vertex {named}: a = [12, 4]  b = [0, 4]" in text
    assert "vertex 1: a = [12, 12]  b = [0, 12]" in text


def test_a_typo_exits_2_naming_the_key(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = tmp_path / "plant.toml"
    path.write_text(EXO_TOML.replace("u_max", "umax"))
    assert main(["check-plant", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == (
        f"safe-exo: error: {path}: unknown key 'umax' in [constraints]; did you mean 'u_max'? "
        "(valid keys: u_max, F)\n"
    )


def test_every_option_help_shows_its_default() -> None:
    parser = add_check_plant_parser(argparse.ArgumentParser().add_subparsers())
    actions = [a for a in parser._actions if a.dest != "help"]
    assert {a.dest for a in actions} == {"plant", "json"}
    for action in actions:
        assert action.help and ("(default: " in action.help or "(required)" in action.help)
