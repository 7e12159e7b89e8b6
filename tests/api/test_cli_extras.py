"""Issue 15 item 3: each command that needs an optional extra says which, in one ``Error:``
line, when the extra is not installed (simulated by blocking its modules)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import api.cli  # noqa: F401  (registers every command)
from api.cli.common import cli


def _block(monkeypatch: pytest.MonkeyPatch, *roots: str) -> None:
    """Make ``import ROOT`` (and its submodules) fail as if the package were absent."""
    for name in list(sys.modules):
        if name.partition(".")[0] in roots:
            monkeypatch.delitem(sys.modules, name)
    for root in roots:
        monkeypatch.setitem(sys.modules, root, None)


def _run(args: list[str]) -> tuple[int, list[str]]:
    res = CliRunner().invoke(cli, args, prog_name="shapelib")
    assert "Traceback" not in res.output + res.stderr
    return res.exit_code, [ln for ln in res.stderr.splitlines() if ln.strip()]


@pytest.fixture
def cloud(tmp_path: Path) -> Path:
    import shapelib

    p = tmp_path / "c.xyz"
    shapelib.save_points(p, shapelib.generate(size=[1, 0.6, 0.4], eps=[0.5, 1], n=400, seed=0))
    return p


@pytest.fixture
def image(tmp_path: Path) -> Path:
    p = tmp_path / "disc.pgm"  # a white disc on black, as a binary PGM (no imaging library)
    yy, xx = np.mgrid[:64, :64]
    px = (((yy - 32) ** 2 + (xx - 32) ** 2) < 400).astype(np.uint8) * 255
    p.write_bytes(b"P5 64 64 255\n" + px.tobytes())
    return p


def _assert_extra(code: int, lines: list[str], command: str, extra: str) -> None:
    assert code == 1, lines
    assert len(lines) == 1 and lines[0].startswith("Error:"), lines
    assert f"shapelib {command}" in lines[0] and f"shapelib[{extra}]" in lines[0], lines[0]


def test_plot_names_the_plot_extra(monkeypatch: pytest.MonkeyPatch, cloud: Path,
                                   tmp_path: Path) -> None:
    _block(monkeypatch, "matplotlib")
    code, lines = _run(["plot", str(cloud), "-o", str(tmp_path / "f.png")])
    _assert_extra(code, lines, "plot", "plot")


def test_fit_outline_names_the_image_extra(monkeypatch: pytest.MonkeyPatch,
                                           image: Path) -> None:
    _block(monkeypatch, "skimage")
    code, lines = _run(["fit", "--outline", str(image)])
    _assert_extra(code, lines, "fit", "image")


def test_serve_names_the_web_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    _block(monkeypatch, "uvicorn", "fastapi")
    code, lines = _run(["serve"])
    assert code == 1 and len(lines) == 1 and lines[0].startswith("Error:"), lines
    assert "shapelib[web]" in lines[0]


def test_ingest_dask_names_the_dask_extra(monkeypatch: pytest.MonkeyPatch, cloud: Path,
                                          tmp_path: Path) -> None:
    _block(monkeypatch, "distributed", "dask")
    code, lines = _run(["ingest", str(cloud), "--executor", "dask", "--db",
                        str(tmp_path / "d.db")])
    assert code == 1 and len(lines) == 1 and lines[0].startswith("Error:"), lines
    assert "shapelib[dask]" in lines[0]


def test_postgres_url_names_the_postgres_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    _block(monkeypatch, "psycopg")
    code, lines = _run(["list", "--db", "postgresql+psycopg://u@127.0.0.1:1/x"])
    _assert_extra(code, lines, "list", "postgres")


def test_a_missing_required_module_is_not_dressed_up() -> None:
    from api.cli.common import missing_extra_message

    assert missing_extra_message(ModuleNotFoundError("x", name="numpy")) is None
