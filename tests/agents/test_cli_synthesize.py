"""``safe-exo synthesize``: JSON and text output, ``--out``, ``--plant`` TOML files, errors.

The plant format itself (keys, types, defaults) is tested in tests/shields/test_problem.py.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.cli import main
from shields import Certificate
from tests.plants import paper_toml

PAPER_TOML = paper_toml("exo-by-vertices")

BOX_TOML = """
[plant]
a = [[6.0, 7.0], [11.0, 12.0], [5.0, 6.0]]
b = [[0.0, 0.0], [0.0, 0.0], [5.0, 7.0]]
[backup]
k = -0.5
[constraints]
u_max = 1.0
F = [[0.0, 0.5, 0.0]]
[synthesis]
directions = [[1.0, 0.0, 0.0], [1.0, 1.0, 1.0]]
alpha0 = 0.3
"""


def run_json(capsys: pytest.CaptureFixture[str], *args: str) -> dict:
    assert main(["synthesize", *args, "--json"]) == 0
    out = capsys.readouterr().out
    return json.loads(out)  # exactly one JSON document, nothing else on stdout


def test_paper_preset_json(capsys: pytest.CaptureFixture[str]) -> None:
    data = run_json(capsys, "--preset", "paper")
    assert {"alpha", "alpha0", "a_hat", "Q", "rho", "k"} <= data.keys()
    assert round(data["alpha"], 2) == 0.68
    assert data["alpha0"] == 0.5 and data["k"] == -1.2
    assert data["paper"] == {"a_hat": [13.6, 18.68], "alpha": 0.68}
    Q = np.array(data["Q"])
    assert Q.shape == (2, 2, 2) and len(data["a_hat"]) == 2 and len(data["rho"]) == 2
    for Qj, x, rho in zip(Q, data["directions"], data["rho"], strict=True):
        assert np.linalg.eigvalsh(Qj).min() > 0 and Qj[0, 0] <= 1.0 + 1e-12  # (31): ū/|k| = 1
        assert rho == pytest.approx(float(np.array(x) @ np.linalg.solve(Qj, x)), rel=1e-9)


def test_paper_preset_text(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["synthesize", "--preset", "paper"]) == 0
    out = capsys.readouterr().out
    # numbered from 1, as in the paper and in `safe-exo reproduce`
    assert "x_1 = [1, 0]   ρ_1 = 1.04" in out and "x_2 = [1, 12]   ρ_2 = 1.04" in out
    assert "Q_1 |" in out and "Q_2 |" in out
    assert "ρ_0" not in out and "x_0" not in out and "Q_0" not in out
    assert "(paper: [13.6, 18.68])" in out and "α = 0.68" in out and "(paper: 0.68)" in out


def test_out_writes_loadable_certificate(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    path = tmp_path / "sub" / "cert.json"
    data = run_json(capsys, "--preset", "paper", "--out", str(path))
    cert = Certificate.load(path)
    assert cert.alpha == data["alpha"] and cert.a_hat.tolist() == data["a_hat"]
    assert [Q.tolist() for Q in cert.Q] == data["Q"]


def test_plant_toml_by_vertices_equals_preset(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    toml = tmp_path / "exo.toml"
    toml.write_text(PAPER_TOML)
    from_file = run_json(capsys, "--plant", str(toml))
    preset = run_json(capsys, "--preset", "paper")
    assert from_file["plant"]["name"] == "exo-by-vertices" and "paper" not in from_file
    assert from_file["alpha"] == pytest.approx(preset["alpha"], rel=1e-9)
    np.testing.assert_allclose(from_file["Q"], preset["Q"], rtol=1e-9)


def test_plant_toml_box(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    toml = tmp_path / "box.toml"
    toml.write_text(BOX_TOML)
    out = tmp_path / "box.json"
    data = run_json(capsys, "--plant", str(toml), "--out", str(out))
    cert = Certificate.load(out)
    assert cert.plant.n_vertices == 16 and np.array(data["Q"]).shape == (2, 3, 3)
    assert data["alpha"] >= 0.3


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[plant\na = 1", "not valid TOML"),
        (BOX_TOML.replace("[backup]\nk = -0.5\n", ""), "missing table [backup]"),
        (BOX_TOML.replace("[6.0, 7.0]", "[7.0, 6.0]"), "a_bounds[0] has lower bound 7.0"),
        (BOX_TOML.replace("alpha0 = 0.3", "alpha0 = 5.0"), "cannot decay at rate alpha0 = 5"),
        (BOX_TOML.replace("u_max = 1.0", "u_max = -1.0"), "u_max must be finite and > 0"),
        (BOX_TOML.replace("F = ", "f = "), "unknown key 'f' in [constraints]; did you mean 'F'?"),
        (BOX_TOML.replace("k = -0.5", 'k = "abc"'), '[backup] k must be a number, got "abc"'),
        (BOX_TOML.replace("k = -0.5\n", ""), "[backup] needs a key 'k'"),
    ],
)
def test_bad_plant_file_exits_2(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, text: str, needle: str
) -> None:
    toml = tmp_path / "bad.toml"
    toml.write_text(text)
    assert main(["synthesize", "--plant", str(toml), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("safe-exo: error: ") and needle in captured.err
    assert "Traceback" not in captured.err
    if needle != "cannot decay at rate alpha0 = 5":
        assert captured.err.count(str(toml)) == 1
    assert captured.err.count("\n") == 1  # one line


def test_defaults_are_announced_on_stderr(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    toml = tmp_path / "exo.toml"
    toml.write_text(PAPER_TOML.split("[synthesis]")[0])
    data = run_json(capsys, "--plant", str(toml))  # stdout stays one JSON document
    # no directions given: the output axis and the rest state y = 1, ẏ = 0, i.e. x2 = ẏ + 12 y
    assert data["directions"] == [[1.0, 0.0], [1.0, 12.0]] and data["alpha0"] == 0.5
    assert main(["synthesize", "--plant", str(toml)]) == 0
    err = capsys.readouterr().err
    assert "[synthesis] alpha0 not given: using the default α0 = 0.5" in err
    assert (
        "[synthesis] directions not given: using the suggested directions = [[1, 0], [1, 12]]"
        in err
    )


def test_third_order_plant_without_directions_synthesizes(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    toml = tmp_path / "box.toml"
    toml.write_text(BOX_TOML.split("[synthesis]")[0] + "[synthesis]\nalpha0 = 0.3\n")
    data = run_json(capsys, "--plant", str(toml))
    assert data["directions"] == [[1.0, 0.0, 0.0], [1.0, 6.5, 11.5]]  # rest at mid a1, a2
    assert data["alpha"] > 0 and len(data["rho"]) == 2


def _spy_synthesis(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    import shields.synthesis

    calls: list[int] = []
    real = shields.synthesis.synthesize

    def spy(*a: object, **kw: object) -> Certificate:
        calls.append(1)
        return real(*a, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(shields.synthesis, "synthesize", spy)
    return calls


@pytest.mark.parametrize("json_flag", [[], ["--json"]])
def test_out_at_a_directory_is_refused_before_any_work(
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
    json_flag: list[str],
) -> None:
    calls = _spy_synthesis(monkeypatch)
    assert main(["synthesize", "--preset", "paper", "--out", str(tmp_path), *json_flag]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and calls == []
    assert captured.err == (
        f"safe-exo: error: --out {tmp_path} is a directory; give a file name, e.g. "
        f"--out {tmp_path / 'cert.json'}\n"
    )


def test_out_under_a_file_is_refused_before_any_work(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    calls = _spy_synthesis(monkeypatch)
    blocker = tmp_path / "notes.txt"
    blocker.write_text("x")
    out = blocker / "sub" / "cert.json"
    assert main(["synthesize", "--preset", "paper", "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and calls == []
    assert f"--out {out} cannot be written: {blocker} is a file, not a folder" in captured.err
    assert blocker.read_text() == "x"


def test_out_replaces_an_existing_file_and_says_so(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = tmp_path / "cert.json"
    out.write_text("old")
    assert main(["synthesize", "--preset", "paper", "--out", str(out)]) == 0
    assert f"wrote certificate to {out} (replaced the previous file)" in capsys.readouterr().out
    assert Certificate.load(out).alpha == pytest.approx(0.68, abs=0.005)


def test_every_option_help_shows_its_default() -> None:
    from agents.paper.synthesize import add_synthesize_parser

    parser = add_synthesize_parser(argparse.ArgumentParser().add_subparsers())
    options = [a for a in parser._actions if a.option_strings and a.dest != "help"]
    assert {a.dest for a in options} == {"preset", "plant", "json", "out"}
    for action in options:
        assert action.help and "(default: " in action.help, action.dest


def test_missing_plant_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["synthesize", "--plant", str(tmp_path / "none.toml")]) == 2
    assert "none.toml does not exist" in capsys.readouterr().err


def test_source_is_required(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as err:
        main(["synthesize", "--json"])
    assert err.value.code == 2
    assert "one of the arguments --preset --plant is required" in capsys.readouterr().err


def test_synthesize_does_not_import_torch(tmp_path: Path) -> None:
    code = (
        "import sys, io, contextlib\n"
        "from agents.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    rc = main(['synthesize', '--preset', 'paper', '--json'])\n"
        "heavy = sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules)\n"
        "print(rc, heavy)\n"
    )
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "0 []"
