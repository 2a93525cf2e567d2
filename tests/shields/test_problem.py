"""The TOML plant format of :mod:`shields.problem`: strict keys, types and shapes, documented
defaults, and a round trip from the values a user writes to the problem they describe."""

from __future__ import annotations

import copy
import tempfile
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shields.errors import PlantSpecError
from shields.plant import SafetySpec, UncertainPlant, canonical_form
from shields.problem import (
    DEFAULT_ALPHA0,
    TABLE_KEYS,
    SynthesisProblem,
    load_problem,
    plant_file_from_dict,
    problem_from_dict,
    read_plant_file,
    suggest_directions,
)

EXO = {
    "name": "exo",
    "plant": {
        "vertices": [{"a": [12.0, 4.0], "b": [0.0, 4.0]}, {"a": [12.0, 12.0], "b": [0.0, 12.0]}]
    },
    "backup": {"k": -1.2},
    "constraints": {"u_max": 1.2, "F": [[-1.0, 1.0 / 12.0]]},
    "synthesis": {"directions": [[1.0, 0.0], [1.0, 12.0]], "alpha0": 0.5},
}
BOX = {
    "plant": {"a": [[6.0, 7.0], [11.0, 12.0], [5.0, 6.0]], "b": [[0, 0], [0, 0], [10, 14]]},
    "backup": {"k": -0.5},
    "constraints": {"u_max": 1.0, "F": [[-1 / 6, 1 / 36, 0.0]]},
    "synthesis": {"directions": [[1.0, 0.0, 0.0], [1.0, 6.0, 11.0]], "alpha0": 0.3},
}


# -- a minimal TOML writer for the tests (the project only reads TOML) --------------------------
def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)  # the shortest repr round-trips exactly, and is valid TOML
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def to_toml(data: dict[str, Any]) -> str:
    lines = [f"{k} = {_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for name, table in data.items():
        if isinstance(table, dict):
            lines.append(f"[{name}]")
            lines += [f"{k} = {_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def _error(data: Any, source: str = "plant.toml") -> str:
    with pytest.raises(PlantSpecError) as exc:
        problem_from_dict(data, source=source)
    return str(exc.value)


# -- strategies ----------------------------------------------------------------------------------
num = st.floats(-20, 20, allow_nan=False, allow_subnormal=False)
pos = st.floats(0.1, 20, allow_nan=False, allow_subnormal=False)


@st.composite
def plant_files(draw: st.DrawFn) -> dict[str, Any]:
    """A valid plant file as the dict ``tomllib`` would give, every optional key maybe left out."""
    n = draw(st.integers(1, 4))
    data: dict[str, Any] = {}
    if draw(st.booleans()):
        data["name"] = draw(st.text("abc-_ xyz", min_size=1, max_size=8))
    if draw(st.booleans()):
        a = [sorted(draw(st.lists(num, min_size=2, max_size=2))) for _ in range(n)]
        b = [sorted(draw(st.lists(num, min_size=2, max_size=2))) for _ in range(n - 1)]
        b.append(sorted(draw(st.lists(pos, min_size=2, max_size=2))))  # bn > 0: b never zero
        data["plant"] = {"a": a, "b": b}
    else:
        nv = draw(st.integers(1, 3))
        vecs = st.lists(num, min_size=n, max_size=n)
        data["plant"] = {
            "vertices": [
                {"a": draw(vecs), "b": [*draw(st.lists(num, min_size=n - 1, max_size=n - 1)), p]}
                for p in draw(st.lists(pos, min_size=nv, max_size=nv))
            ]
        }
    k = draw(pos) * draw(st.sampled_from([-1.0, 1.0]))
    data["backup"] = {"k": k}
    rows = st.lists(st.lists(num, min_size=n, max_size=n), max_size=3)
    data["constraints"] = {"u_max": draw(pos), "F": draw(rows)}
    syn: dict[str, Any] = {}
    if draw(st.booleans()):
        vec = st.lists(num, min_size=n, max_size=n).filter(lambda v: any(x != 0 for x in v))
        syn["directions"] = draw(st.lists(vec, min_size=1, max_size=3))
    if draw(st.booleans()):
        syn["alpha0"] = draw(st.floats(0, 5, allow_subnormal=False))
    if syn or draw(st.booleans()):
        data["synthesis"] = syn
    return data


def _expected(data: dict[str, Any], stem: str) -> SynthesisProblem:
    """The problem, built from the file's values with the constructors directly."""
    name = data.get("name", stem)
    p = data["plant"]
    if "vertices" in p:
        plant = UncertainPlant.from_vertices([(v["a"], v["b"]) for v in p["vertices"]], name=name)
    else:
        plant = UncertainPlant.from_intervals(p["a"], p["b"], name=name)
    n = plant.order
    syn = data.get("synthesis", {})
    return SynthesisProblem(
        plant=plant,
        spec=SafetySpec(
            F=np.array(data["constraints"]["F"], dtype=float).reshape(-1, n),
            u_max=data["constraints"]["u_max"],
        ),
        k=data["backup"]["k"],
        directions=syn.get("directions", suggest_directions(plant)),
        alpha0=syn.get("alpha0", DEFAULT_ALPHA0),
    )


# -- round trip ------------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(plant_files())
def test_valid_files_round_trip_to_the_same_problem(data: dict[str, Any]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "my-plant.toml"
        path.write_text(to_toml(data), encoding="utf-8")
        pf = read_plant_file(path)
        assert load_problem(path).to_dict() == pf.problem.to_dict()
    assert pf.problem.to_dict() == _expected(data, "my-plant").to_dict()
    syn = data.get("synthesis", {})
    expected_defaults = {"synthesis.alpha0"} - ({"synthesis.alpha0"} if "alpha0" in syn else set())
    expected_defaults |= set() if "directions" in syn else {"synthesis.directions"}
    assert set(pf.defaults) == expected_defaults
    assert pf.uncertainty == ("vertices" if "vertices" in data["plant"] else "intervals")


def test_exo_file_is_the_paper_problem() -> None:
    from safe_exo_env.exo import paper_problem

    got = problem_from_dict(EXO).to_dict()
    want = paper_problem().to_dict()
    assert got["spec"] == want["spec"] and got["k"] == want["k"]
    assert got["directions"] == want["directions"] and got["alpha0"] == want["alpha0"]
    assert problem_from_dict(EXO).plant.same_polytope(paper_problem().plant)


# -- unknown keys --------------------------------------------------------------------------------
TABLE_LABEL = {
    "": "top level",
    "plant": "[plant]",
    "backup": "[backup]",
    "constraints": "[constraints]",
    "synthesis": "[synthesis]",
    "plant.vertices": "[plant] vertices[0]",
}
bare_keys = st.from_regex(r"[A-Za-z_][A-Za-z0-9_-]{0,10}", fullmatch=True)


@settings(max_examples=80, deadline=None)
@given(st.sampled_from(sorted(TABLE_LABEL)), bare_keys, st.sampled_from([1, "x", [1.0], {}]))
def test_any_unknown_key_in_any_table_is_refused_and_named(
    table: str, key: str, value: Any
) -> None:
    valid = set(TABLE_KEYS[table])
    if key in valid:
        return
    data = copy.deepcopy(EXO)
    target = {
        "": data,
        "plant.vertices": data["plant"]["vertices"][0],
    }.get(table) or data[table]
    target[key] = value
    msg = _error(data)
    assert f"'{key}'" in msg and TABLE_LABEL[table] in msg and msg.startswith("plant.toml: ")
    assert msg.count("plant.toml") == 1


@pytest.mark.parametrize(
    ("table", "typo", "meant"),
    [
        ("constraints", "f", "F"),
        ("constraints", "U_MAX", "u_max"),
        ("constraints", "umax", "u_max"),
        ("backup", "K", "k"),
        ("synthesis", "alpha_0", "alpha0"),
        ("synthesis", "Alpha0", "alpha0"),
        ("synthesis", "direction", "directions"),
        ("plant", "Vertices", "vertices"),
        ("", "Plant", "plant"),
        ("", "constraint", "constraints"),
        ("", "synth", "synthesis"),
    ],
)
def test_a_typo_gets_the_nearest_valid_key(table: str, typo: str, meant: str) -> None:
    data = copy.deepcopy(EXO)
    (data if table == "" else data[table])[typo] = {} if table == "" else 1.0
    assert f"did you mean '{meant}'?" in _error(data)


def test_a_key_of_another_table_says_where_it_belongs() -> None:
    data = copy.deepcopy(EXO)
    data["backup"]["u_max"] = 3.0
    assert "'u_max' belongs in [constraints]" in _error(data)


def test_the_issue_cases_are_refused() -> None:
    """Issue 13: ``f`` for ``F``, ``alpha_0`` for ``alpha0`` and an extra section."""
    text = to_toml(EXO)
    for bad, needle in [
        (text.replace("F = ", "f = "), "unknown key 'f' in [constraints]; did you mean 'F'?"),
        (text.replace("alpha0 =", "alpha_0 ="), "did you mean 'alpha0'?"),
        (text + "[extra]\nx = 1\n", "unknown table 'extra' at top level"),
    ]:
        assert needle in _error(tomllib.loads(bad))


# -- wrong types and shapes ----------------------------------------------------------------------
SCALARS = [("backup", "k"), ("constraints", "u_max"), ("synthesis", "alpha0")]
LISTS = [
    ("constraints", "F"),
    ("synthesis", "directions"),
    ("plant", "vertices"),
    ("plant", "a"),
    ("plant", "b"),
    ("plant] vertices[0", "a"),  # labelled "[plant] vertices[0] a"
]
wrong = st.sampled_from(["abc", True, {"x": 1}, ["a", "b"], [[True]]])


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(SCALARS + LISTS), wrong)
def test_a_wrong_type_names_the_key_table_expected_type_and_what_was_found(
    where: tuple[str, str], value: Any
) -> None:
    table, key = where
    data = copy.deepcopy(BOX if (table, key) in {("plant", "a"), ("plant", "b")} else EXO)
    if table.startswith("plant] vertices"):
        data["plant"]["vertices"][0][key] = value
    else:
        data[table][key] = value
    msg = _error(data)
    assert f"[{table}] {key}" in msg and "must be" in msg
    found = {str: "(str)", bool: "(bool)", dict: "(table)"}
    if type(value) in found:
        assert found[type(value)] in msg
    if (table, key) in SCALARS:
        assert "must be a number" in msg


@pytest.mark.parametrize(
    ("value", "needle"),
    [
        ("abc", '[backup] k must be a number, got "abc" (str)'),
        (True, "[backup] k must be a number, got true (bool)"),
        (float("nan"), "[backup] k must be a finite number, got nan"),
    ],
)
def test_backup_gain_type(value: Any, needle: str) -> None:
    data = copy.deepcopy(EXO)
    data["backup"]["k"] = value
    assert needle in _error(data)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 5).filter(lambda m: m != 2), st.sampled_from(["F", "directions"]))
def test_rows_must_have_length_n(m: int, key: str) -> None:
    data = copy.deepcopy(EXO)
    table = "constraints" if key == "F" else "synthesis"
    data[table][key] = [[1.0, 0.5], [1.0] * m]
    msg = _error(data)
    assert f"[{table}] {key}[1] must be a list of numbers of length 2" in msg
    assert f"of length {m})" in msg


def test_a_flat_F_says_how_to_write_it() -> None:
    data = copy.deepcopy(EXO)
    data["constraints"]["F"] = [-1.0, 0.5]
    assert "write F = [[-1.0, 0.5]]" in _error(data)


def test_both_intervals_and_vertices_is_refused() -> None:
    data = copy.deepcopy(BOX)
    data["plant"]["vertices"] = EXO["plant"]["vertices"]
    assert "give one of the two" in _error(data)


def test_semantic_errors_of_the_plant_name_the_table() -> None:
    data = copy.deepcopy(BOX)
    data["plant"]["a"][0] = [7.0, 6.0]
    assert "[plant] a_bounds[0] has lower bound 7.0 above upper bound 6.0" in _error(data)


# -- missing keys ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("table", "key", "needle"),
    [
        ("", "plant", "missing table [plant]"),
        ("", "backup", "missing table [backup]"),
        ("", "constraints", "missing table [constraints]"),
        ("backup", "k", "[backup] needs a key 'k'"),
        ("constraints", "u_max", "[constraints] needs a key 'u_max'"),
        ("constraints", "F", "[constraints] needs a key 'F'"),
        ("plant", "b", "[plant] needs a key 'b'"),
    ],
)
def test_a_missing_required_key_names_its_path_once(
    tmp_path: Path, table: str, key: str, needle: str
) -> None:
    data = copy.deepcopy(BOX)
    del (data if table == "" else data[table])[key]
    path = tmp_path / "user.toml"
    path.write_text(to_toml(data))
    with pytest.raises(PlantSpecError) as exc:
        load_problem(path)
    msg = str(exc.value)
    assert needle in msg and msg.count(str(path)) == 1 and msg.startswith(f"{path}: ")


def test_optional_keys_take_the_documented_defaults() -> None:
    data = copy.deepcopy(EXO)
    del data["synthesis"], data["name"]
    pf = plant_file_from_dict(data, source="dir/my-exo.toml")
    assert pf.problem.alpha0 == DEFAULT_ALPHA0 == 0.5
    assert pf.problem.plant.name == "my-exo"
    # the paper's own directions: the output axis and the rest state y = 1, ẏ = 0 (x2 = ẏ + 12 y)
    assert pf.problem.directions.tolist() == [[1.0, 0.0], [1.0, 12.0]]
    assert pf.defaults == ("synthesis.alpha0", "synthesis.directions")


def test_missing_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(PlantSpecError, match="does not exist"):
        load_problem(tmp_path / "none.toml")
    with pytest.raises(PlantSpecError, match="is a directory"):
        load_problem(tmp_path)
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant\na = 1")
    with pytest.raises(PlantSpecError, match="not valid TOML"):
        load_problem(bad)


# -- suggested directions ----------------------------------------------------------------------
@settings(max_examples=50, deadline=None)
@given(plant_files())
def test_suggested_directions_are_the_output_axis_and_the_rest_state(data: dict) -> None:
    plant = _expected(data, "p").plant
    n = plant.order
    dirs = suggest_directions(plant)
    assert dirs[0].tolist() == np.eye(n)[0].tolist()
    if len(dirs) == 1:
        return
    # Oracle: at the middle coefficients and no input, y^(d) = c0 A^d x, so the rest direction
    # has y = 1 and every derivative of y zero.
    mid = (plant.a.min(axis=0) + plant.a.max(axis=0)) / 2
    A, _, c0 = canonical_form(mid, np.zeros(n))
    x = dirs[1]
    derivs = [c0 @ np.linalg.matrix_power(A, d) @ x for d in range(n)]
    scale = 1 + np.abs(mid).max() ** n
    np.testing.assert_allclose(derivs, np.eye(n)[0], atol=1e-9 * scale)
