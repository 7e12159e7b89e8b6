"""The README's walkthrough, run as a user would: every ``bash`` block of its walkthrough
section, in order, in a fresh directory, through the ``shapelib`` entry point; each command
must succeed."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
BLOCK = re.compile(r"^```bash\n(.*?)^```", re.S | re.M)


def walkthrough() -> str:
    """The README's walkthrough section (from its heading to the next ``## `` heading)."""
    text = README.read_text()
    start = text.index("## Five-minute walkthrough")
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else None]


def blocks(text: str) -> list[str]:
    """The ``bash`` code blocks of a markdown page."""
    return [m.group(1) for m in BLOCK.finditer(text)]


def test_walkthrough_has_the_steps_the_issue_asks_for() -> None:
    script = "\n".join(blocks(walkthrough()))
    for step in ("shapelib ingest", "--labels", "shapelib query", "shapelib show",
                 "shapelib rerun", "shapelib label", "shapelib check"):
        assert step in script, step
    assert "shapelib serve" in walkthrough()


@pytest.mark.shared_data
@pytest.mark.slow
def test_walkthrough_runs(shared_data: Path, tmp_path: Path) -> None:
    if not (shared_data / "specimens" / "primate-molars" / "labels.csv").is_file():
        pytest.skip("primate molars absent")
    entry = f"{sys.executable} -c 'import sys; from api.cli import main; main(sys.argv[1:])'"
    script = "\n".join(blocks(walkthrough())).replace(
        "M=../shared/data/", f"M={shared_data}/")
    lines = [ln for ln in script.splitlines() if ln.strip()]
    prelude = f"set -euo pipefail\nshapelib() {{ {entry} \"$@\"; }}\n"
    res = subprocess.run(["bash", "-c", prelude + "\n".join(lines)], cwd=tmp_path,
                         capture_output=True, text=True, env={"PYTHONPATH": str(REPO),
                                                              "PATH": "/usr/bin:/bin"},
                         timeout=1800)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "59 stored, 0 already stored, 0 failed" in res.stdout
    assert "1 of 1 reruns match" in res.stdout and "ok: 59 specimens" in res.stdout
    # the stored Mirza file finds itself first, at distance 0
    assert re.search(r"^\s+1\s+0\s+fit \d+ .*\[Mirza\]$", res.stdout, re.M), res.stdout
