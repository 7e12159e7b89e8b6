"""Tests of the core CLI commands (``generate``, ``fit``, ``demo``) and of every command's help."""

from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np
import pytest
from click.testing import CliRunner

import shapelib
from api.cli import cli


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()


def _assert_clean_failure(result) -> None:
    """Non-zero exit, exactly one line on stderr starting with ``Error:``, no traceback."""
    assert result.exit_code != 0, result.output
    assert "Traceback" not in result.output and "Traceback" not in result.stderr
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("Error:"), lines[0]
    assert result.exception is None or isinstance(result.exception, SystemExit)


@pytest.fixture
def cloud_file(tmp_path: Path, runner: CliRunner) -> Path:
    out = tmp_path / "cloud.xyz"
    res = runner.invoke(cli, ["generate", "-n", "800", "--seed", "3", "-o", str(out)])
    assert res.exit_code == 0, res.output
    return out


# ------------------------------------------------------------------------------------------
# generate


def test_generate_writes_a_3d_cloud(tmp_path: Path, runner: CliRunner) -> None:
    out = tmp_path / "c.xyz"
    res = runner.invoke(cli, ["generate", "--size", "1.0", "--size", "0.5", "--size", "0.3",
                              "--eps", "0.5", "--eps", "1.5", "-n", "500", "--seed", "1",
                              "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "500" in res.stdout and str(out) in res.stdout
    pts = shapelib.load_points(out)
    assert pts.shape == (500, 3)
    # the file holds exactly what the library generates with the same arguments
    expected = shapelib.generate(size=(1.0, 0.5, 0.3), eps=(0.5, 1.5), n=500, seed=1)
    np.testing.assert_allclose(pts, expected, rtol=1e-12)


def test_generate_writes_a_2d_cloud_and_json_truth(tmp_path: Path, runner: CliRunner) -> None:
    out = tmp_path / "c.csv"
    res = runner.invoke(cli, ["generate", "--model", "superellipse", "--size", "1.0",
                              "--size", "0.4", "--eps", "0.6", "-n", "300", "--json",
                              "-o", str(out)])
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert info["n_points"] == 300 and info["model"] == "superellipse"
    np.testing.assert_allclose(info["truth"]["size"], [1.0, 0.4])
    assert shapelib.load_points(out).shape == (300, 2)


def test_generate_bad_arguments_fail_cleanly(tmp_path: Path, runner: CliRunner) -> None:
    res = runner.invoke(cli, ["generate", "--size", "1", "--size", "2", "-o",
                              str(tmp_path / "x.xyz")])  # 2 sizes for a 3D model
    _assert_clean_failure(res)
    res = runner.invoke(cli, ["generate", "--outliers", "1.5", "-o", str(tmp_path / "x.xyz")])
    _assert_clean_failure(res)


# ------------------------------------------------------------------------------------------
# fit


def test_fit_json_is_exactly_to_dict(cloud_file: Path, runner: CliRunner) -> None:
    res = runner.invoke(cli, ["fit", str(cloud_file), "--json", "--seed", "2"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)  # stdout is JSON and nothing else
    lib = shapelib.fit(shapelib.load_points(cloud_file), seed=2).to_dict()
    assert list(d) == list(lib)
    assert set(d["params"]) == {"size", "eps", "rotation", "translation"}
    np.testing.assert_allclose(d["params"]["size"], lib["params"]["size"], rtol=1e-12)
    assert d["config"]["seed"] == 2 and "shapelib" in d["provenance"]
    assert d["n_points"] == 800


def test_fit_json_2d(tmp_path: Path, runner: CliRunner) -> None:
    pts = shapelib.generate("superellipse", size=(1.0, 0.5), eps=(0.5,), n=400, seed=0)
    f = tmp_path / "outline.csv"
    shapelib.save_points(f, pts)
    res = runner.invoke(cli, ["fit", str(f), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["model"] == "superellipse" and d["dim"] == 2
    assert len(d["params"]["size"]) == 2


def test_fit_prints_a_summary(cloud_file: Path, runner: CliRunner) -> None:
    res = runner.invoke(cli, ["fit", str(cloud_file)])
    assert res.exit_code == 0, res.output
    out = res.stdout
    for word in ("size", "eps", "translation", "eof", "volume", cloud_file.name):
        assert word in out
    with pytest.raises(json.JSONDecodeError):
        json.loads(out)


def test_fit_options_are_passed_on(cloud_file: Path, runner: CliRunner) -> None:
    res = runner.invoke(cli, ["fit", str(cloud_file), "--json", "--eof", "radial",
                              "--robust", "off", "--seed", "7"])
    assert res.exit_code == 0, res.output
    cfg = json.loads(res.stdout)["config"]
    assert cfg["eof"] == "radial" and cfg["robust"] is False and cfg["seed"] == 7


def test_fit_orthogonal_eof_for_extended_outlines(tmp_path: Path, runner: CliRunner) -> None:
    out = tmp_path / "o.csv"
    pts = shapelib.generate("superellipse", size=(1.0, 0.5), eps=(0.7,), n=300, seed=4)
    np.savetxt(out, pts, delimiter=",")
    res = runner.invoke(cli, ["fit", str(out), "--model", "extended", "--eof", "orthogonal",
                              "--control-points", "1", "3", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["config"]["eof"] == "orthogonal"
    # a plain fit has no orthogonal EOF: one clean line, no traceback
    _assert_clean_failure(runner.invoke(cli, ["fit", str(out), "--eof", "orthogonal"]))


def _bad_files(tmp_path: Path) -> dict[str, Path]:
    files = {"missing": tmp_path / "nope.xyz"}
    files["empty"] = tmp_path / "empty.xyz"
    files["empty"].write_bytes(b"")
    files["garbage"] = tmp_path / "garbage.xyz"
    files["garbage"].write_bytes(b"\x00\x01\xffnot a cloud\x89PNG" * 20)
    files["garbage-ply"] = tmp_path / "garbage.ply"
    files["garbage-ply"].write_bytes(b"ply\nformat nonsense\n" + b"\x00" * 50)
    rows = np.random.default_rng(0).normal(size=(100, 3))
    rows[10] = np.nan
    files["nan"] = tmp_path / "nan.xyz"
    files["nan"].write_text("\n".join(" ".join(repr(float(v)) for v in r) for r in rows))
    files["extension"] = tmp_path / "cloud.foo"
    files["extension"].write_text("1 2 3\n4 5 6\n")
    files["collinear"] = tmp_path / "line.xyz"
    files["collinear"].write_text("\n".join(f"{t} {2 * t} {3 * t}" for t in range(50)))
    return files


@pytest.mark.parametrize("kind", ["missing", "empty", "garbage", "garbage-ply", "nan",
                                  "extension", "collinear"])
def test_fit_bad_files_fail_cleanly(tmp_path: Path, runner: CliRunner, kind: str) -> None:
    path = _bad_files(tmp_path)[kind]
    res = runner.invoke(cli, ["fit", str(path)])
    _assert_clean_failure(res)
    assert res.stdout == ""
    msg = res.stderr.lower()
    expected = {"missing": "not found", "empty": "empty", "nan": "nan", "extension": "foo",
                "collinear": "collinear"}
    if kind in expected:
        assert expected[kind] in msg, msg


def test_fit_directory_is_a_usage_error(tmp_path: Path, runner: CliRunner) -> None:
    # click rejects it before the command runs (dir_okay=False): usage text plus one Error line
    d = tmp_path / "dir.xyz"
    d.mkdir()
    res = runner.invoke(cli, ["fit", str(d)])
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert [ln for ln in res.stderr.splitlines() if ln.startswith("Error:")]


def test_fit_bad_option_combination_fails_cleanly(cloud_file: Path, runner: CliRunner) -> None:
    res = runner.invoke(cli, ["fit", str(cloud_file), "--control-points", "3", "6"])
    _assert_clean_failure(res)
    assert "--model extended" in res.stderr


def test_fit_superellipse_on_3d_file_fails_cleanly(cloud_file: Path, runner: CliRunner) -> None:
    res = runner.invoke(cli, ["fit", str(cloud_file), "--model", "superellipse"])
    _assert_clean_failure(res)
    assert "superellipse" in res.stderr


# ------------------------------------------------------------------------------------------
# demo


def test_demo_json(runner: CliRunner, tmp_path) -> None:
    res = runner.invoke(cli, ["demo", "-n", "2", "--json", "--db", str(tmp_path / "demo.db")])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    rows = out["specimens"]
    assert [r["specimen"] for r in rows] == [0, 1]
    for r in rows:
        assert r["surface_error_rel"] < 0.01
        assert len(r["fit_size"]) == 3 and len(r["true_eps"]) == 2
    lib = out["library"]
    assert lib["specimens"] == 36 and lib["stored"] == 36
    assert lib["rerun"]["match"] is True
    assert lib["precision_at_k"] >= 0.9  # issue #5 target on the six-class library
    assert len(lib["query"]["results"]) == 5
    # the main job is idempotent: a second run stores nothing new
    again = runner.invoke(cli, ["demo", "-n", "1", "--json", "--db", str(tmp_path / "demo.db")])
    assert again.exit_code == 0, again.output
    assert json.loads(again.stdout)["library"]["exists"] == 36


# ------------------------------------------------------------------------------------------
# help


def _all_commands(group: click.Group, prefix: tuple[str, ...] = ()):
    for name, cmd in sorted(group.commands.items()):
        yield (*prefix, name), cmd
        if isinstance(cmd, click.Group):
            yield from _all_commands(cmd, (*prefix, name))


COMMANDS = list(_all_commands(cli))


def test_core_commands_are_registered() -> None:
    names = {path[0] for path, _ in COMMANDS}
    assert {"fit", "generate", "demo"} <= names


def test_root_help_lists_every_command(runner: CliRunner) -> None:
    res = runner.invoke(cli, ["--help"])
    assert res.exit_code == 0
    for name in cli.commands:
        assert name in res.stdout


@pytest.mark.parametrize(("path", "cmd"), COMMANDS, ids=[" ".join(p) for p, _ in COMMANDS])
def test_every_command_help_mentions_every_option(runner: CliRunner, path, cmd) -> None:
    res = runner.invoke(cli, [*path, "--help"])
    assert res.exit_code == 0, res.output
    assert "Traceback" not in res.output
    assert cmd.help, f"{' '.join(path)} has no docstring"
    for param in cmd.params:
        if isinstance(param, click.Option):
            for opt in param.opts:
                assert opt in res.stdout, f"{' '.join(path)} --help does not mention {opt}"
